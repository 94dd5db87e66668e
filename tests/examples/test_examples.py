"""Every example is an importable main() that runs headless."""

from __future__ import annotations

import importlib.util
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_quickstart_runs(tmp_path, capsys):
    text = _load("quickstart").main(str(tmp_path), frames=30, width=480, height=270)
    assert "HOTA" in text and "overall" in text
    assert (tmp_path / "out" / "tracks.txt").stat().st_size > 0
    assert "frames/s" in capsys.readouterr().out
