"""``python -m benchmarks [NAME ...]``: run the named benchmarks (default: all)."""

from __future__ import annotations

import sys

from benchmarks import backend, tracking

BENCHMARKS = {"backend": backend.main, "tracking": tracking.main}

if __name__ == "__main__":
    names = sys.argv[1:] or list(BENCHMARKS)
    for name in names:
        BENCHMARKS[name]([])
