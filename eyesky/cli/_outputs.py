"""The CLI's rule for output folders: an existing run is never replaced silently."""

from __future__ import annotations

from pathlib import Path

from eyesky.errors import EyeskyError

#: files whose presence marks a folder as a run folder (FORMATS.md "A run")
RUN_FILES = ("summary.json", "tracks.txt", "objects.csv", "measurements.jsonl")


def check_run_out(out: str | Path, force: bool) -> None:
    """Refuse ``out`` if it is a file, or a run folder already and ``force`` is not given."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise EyeskyError(out, "exists and is not a folder (--out names the run folder)")
    if not force and out.is_dir() and any((out / f).exists() for f in RUN_FILES):
        raise EyeskyError(
            out, "holds a run already; --force replaces it, or give another --out folder"
        )
