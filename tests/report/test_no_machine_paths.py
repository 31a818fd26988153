"""No output names a folder of the machine that wrote it: the reproduction's report and the
files and printout of ``reproduce --from-results`` (on the recorded results of
``test_story``), and the shipped and the recorded gains' tuning commands.  The demo's own
run is checked in ``tests/cli/test_demo.py`` with :func:`absolute_paths`."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from flexmpc.cli import main
from flexmpc.experiments.config import quick_config
from flexmpc.experiments.table4 import baselines_entry
from flexmpc.tuning.pid_tuner import SHIPPED_GAINS, load_gains, portable_command

RECORDED = Path(__file__).parent / "data" / "quick_results.json"

#: An absolute POSIX path (``/tmp/x``, ``/home/u/...``) or a Windows drive path, standing as
#: its own word (not the ``/`` of ``N/mm`` or ``inner / outer``, not a URL).
_ABSOLUTE = re.compile(r"(?:(?<=^)|(?<=[\s\"'(=:,\[]))(?:/(?!/)[\w.~-]+)+/?|\b[A-Za-z]:\\[\w\\.-]+")
_DATA_URI = re.compile(r"data:image/png;base64,[A-Za-z0-9+/=]+")


def absolute_paths(text: str, *extra: str | Path) -> list[str]:
    """The absolute paths in ``text`` (embedded PNGs skipped), and each of ``extra`` (the
    folders of this run, the home directory) wherever it appears."""
    text = _DATA_URI.sub("", text)
    found = [m.group(0) for m in _ABSOLUTE.finditer(text) if m.group(0).count("/") >= 2
             or "\\" in m.group(0)]
    found += [str(p) for p in extra if str(p) and str(p) in text]
    return found


def _outputs(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text("utf-8") for p in folder.rglob("*")
            if p.is_file() and p.suffix in (".md", ".html", ".json", ".txt", ".csv")}


@pytest.mark.parametrize("text, paths", [
    ("from /tmp/bl/gains.json", ["/tmp/bl/gains.json"]),
    ("--json=/home/u/g.json and (/root/x/y)", ["/home/u/g.json", "/root/x/y"]),
    ("C:\\Users\\u\\g.json", ["C:\\Users\\u\\g.json"]),
    ("inner / outer, 10 N/mm, 0.05/0.2, doi https://doi.org/10.1109/x", []),
])
def test_absolute_paths_finds_folders_and_only_them(text, paths):
    assert absolute_paths(text) == paths


def test_the_report_and_its_printout_name_no_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "results.json").write_text(RECORDED.read_text("utf-8"))
    assert main(["reproduce", "--from-results", "results.json", "--out", "report"]) == 0
    printed = capsys.readouterr()
    outputs = _outputs(tmp_path / "report")
    assert {"report.md", "report.html"} <= set(outputs)
    for name, text in {**outputs, "stdout": printed.out, "stderr": printed.err}.items():
        assert not absolute_paths(text, tmp_path, Path.home()), name
    assert "## Verdict" in outputs["report.md"]


def test_the_baselines_quote_their_tuning_command_without_its_folder():
    for variant in SHIPPED_GAINS:
        command = load_gains(variant)["command"]
        assert command.startswith("flexmpc tune-pid") and not absolute_paths(command), variant
    doc = json.loads(Path(SHIPPED_GAINS["fast"]).read_text("utf-8"))
    doc["command"] = "flexmpc tune-pid --json /tmp/bl/gains_cal.json --plant /home/u/p.toml"
    entry = baselines_entry(quick_config(pid_gains=doc))
    assert entry["command"] == "flexmpc tune-pid --json gains_cal.json --plant p.toml"


_word = st.text("abcdefgh_-", min_size=1, max_size=8).filter(lambda w: not w.startswith("-"))


@given(st.lists(_word, min_size=1, max_size=4), _word, st.sampled_from(["/tmp", "/home/u", "relative"]))
def test_portable_command_keeps_file_names_and_drops_folders(folders, name, root):
    path = "/".join([root, *folders, f"{name}.json"])
    command = portable_command(f"flexmpc tune-pid --json {path} --seeds 0,1")
    assert command == f"flexmpc tune-pid --json {name}.json --seeds 0,1"
    assert not absolute_paths(command)
