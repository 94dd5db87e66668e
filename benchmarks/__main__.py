"""``python -m benchmarks [NAME ...]``: run the named benchmarks (default: all; each prints its
figures next to a baseline measured in the same run)."""

from __future__ import annotations

import sys

from benchmarks import (
    ablation,
    backend,
    detector,
    faults,
    frontend,
    map3d,
    memory,
    motion,
    pipeline,
    telemetry,
    tracking,
)

BENCHMARKS = {
    "backend": backend.main,
    "ablation": ablation.main,
    "frontend": frontend.main,
    "pipeline": pipeline.main,
    "memory": memory.main,
    "tracking": tracking.main,
    "motion": motion.main,
    "telemetry": telemetry.main,
    "map3d": map3d.main,
    "detector": detector.main,
    "faults": faults.main,
}

if __name__ == "__main__":
    names = sys.argv[1:] or list(BENCHMARKS)
    for name in names:
        BENCHMARKS[name]([])
