"""The README's step-by-step walkthrough, command by command, as a new user would type it."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

from eyesky.cli.main import main
from eyesky.io.outputs import read_json

README = Path(__file__).resolve().parents[2] / "README.md"


def walkthrough() -> list[list[str]]:
    text = README.read_text(encoding="utf-8")
    block = re.search(r"<!-- walkthrough -->\s*```bash\n(.*?)```", text, re.S)
    assert block, "README has no walkthrough block"
    cmds = []
    for line in block.group(1).splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            argv = shlex.split(line)
            assert argv[0] == ".venv/bin/eyesky", line
            cmds.append(argv[1:])
    return cmds


def test_readme_walkthrough_runs_end_to_end(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    cmds = walkthrough()
    assert [c[0] for c in cmds] == [
        "simulate",
        "run",
        "eval",
        "overlay",
        "view",
        "reoptimize",
        "eval",
        "bench",
    ]
    for argv in cmds:
        code = main(["-q", *argv])
        assert code == 0, f"eyesky {' '.join(argv)}: {capsys.readouterr().err}"
    assert read_json(tmp_path / "out" / "summary.json")["status"] == "complete"
    assert (tmp_path / "out" / "overlay.mp4").stat().st_size > 10_000
    assert (tmp_path / "out" / "map.png").stat().st_size > 10_000
    assert read_json(tmp_path / "out_batch" / "summary.json")["status"] == "complete"
    table = (tmp_path / "table2" / "table2.md").read_text()
    assert "Joint offline" in table and (tmp_path / "table2" / "table2.png").exists()
