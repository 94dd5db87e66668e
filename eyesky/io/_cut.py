"""A run file's last line cut short: the rule every reader of a run folder follows.

The run appends ``tracks.txt``, ``objects.csv``, ``camera.tum`` and ``measurements.jsonl`` line
by line; a run killed (SIGKILL) or a disk that fills mid-write can leave the last line without
its newline and half written.  A last line that lacks its newline and does not parse is that
cut: it is dropped with one warning naming the file and line, and the rest is read.  A bad
line anywhere else stays an error; a complete last line without a newline is kept.
"""

from __future__ import annotations

import logging
from pathlib import Path

logger = logging.getLogger(__name__)


def split_last_line(data: bytes) -> tuple[bytes, bytes, int]:
    """``data`` -> (every line up to its last newline, the line after it, that line's number).

    The second part is ``b""`` where ``data`` ends with a newline (nothing can be cut)."""
    i = data.rfind(b"\n") + 1
    return data[:i], data[i:], data.count(b"\n") + 1


def drop_cut_line(path: str | Path, lineno: int) -> None:
    """Log that line ``lineno`` of ``path``, its last, is cut short and dropped."""
    logger.warning(
        "%s: line %d, the last, is cut short (no newline: a run killed or a disk full while "
        "writing it); dropped",
        path,
        lineno,
    )
