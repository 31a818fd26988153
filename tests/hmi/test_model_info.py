"""What the HMI page shows about the model: its command box, force range and the chain its
file records."""

from __future__ import annotations

from flexmpc.hmi.options import model_info
from flexmpc.runtime.model_file import load_model, model_chain


def test_the_page_shows_the_chain_the_model_file_records(small_model_file):
    net = load_model(small_model_file)
    info = model_info(small_model_file, net)
    assert info["file"] == str(small_model_file)
    # the default twin: delay 1, a lag below what 10 ms resolves, its own filter of 0 s
    assert info["chain"] == model_chain(net)
    assert info["chain"].startswith("loop delay 1 period(s); dominant lag inner < 3.3 ms")
    assert info["chain"].endswith("sensor filter 0.0 ms (the twin's load-cell filter)")
    assert model_info(None, None) == {"file": None}
    assert model_chain(object()) is None
