"""Simulate a flight, run eyesky on it and score it: the README's Python API, end to end.

.venv/bin/python examples/quickstart.py [OUT_DIR]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import eyesky


def main(out_dir: str | None = None, frames: int = 90, width: int = 960, height: int = 540) -> str:
    root = Path(out_dir or tempfile.mkdtemp(prefix="eyesky-"))
    eyesky.simulate_flight(
        root / "flight", scene="grass", seed=1, frames=frames, width=width, height=height
    )
    result = eyesky.run_flight(root / "flight", root / "out")
    print(result.frames_done, result.tracks, f"{result.fps:.0f} frames/s")
    report = eyesky.evaluate_run(root / "out", root / "flight")
    print(report.localization.absolute.overall)
    print(report.mot.idf1, report.mot.hota)
    text = report.to_markdown()
    print(text)
    return text


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else None)
