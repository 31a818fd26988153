"""``--plant`` takes a variant name as well as a TOML file."""

from __future__ import annotations

import json

from flexmpc.cli import main


def test_simulate_on_the_calibrated_variant_and_a_bad_name(tmp_path, capsys):
    out = tmp_path / "o.json"
    args = ["simulate", "--controller", "constant", "--u-V", "4.75", "1.0", "--duration-s",
            "0.3", "--json", str(out)]
    assert main([*args, "--plant", "calibrated"]) == 0
    assert json.loads(out.read_text())
    bad = tmp_path / "b.json"
    assert main([*args[:-1], str(bad), "--plant", "slow"]) == 2
    err = capsys.readouterr().err
    assert "slow" in err and "calibrated" in err
    assert not bad.exists()
