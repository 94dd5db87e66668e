"""Issue 14: the rule ``python -m benchmarks.faults`` scores each sensor fault by (the runs
themselves are minutes, so they live in the benchmark): the before / during / 2 s after
windows, "back" as the after-window's error within the clean flight's + 10 %, and a fault
reported where summary.json names it over its window."""

from __future__ import annotations

import json
import math

from eyesky.sim.faults import FAULT_KINDS


def test_every_simulated_fault_is_in_the_benchmark(bench):
    assert set(bench.FAULTS) == set(FAULT_KINDS) == set(bench.EXPECTED)
    assert bench.FAULTS["baro_dropout"][0] == 5.0 and bench.FAULTS["gps_glitch"] == (2.0, 100.0)
    assert bench.FAULTS["dropped_frames"][0] * 30 == 30  # 30 frames at 30 fps


def test_windows_are_before_during_and_the_2_s_after(bench):
    w = bench.windows("gps_glitch", 4.0, 30.0, 480)
    assert w == {"before": (0.0, 4.0), "during": (4.0, 6.0), "after": (6.0, 8.0)}
    clock = bench.windows("clock_offset", 0.0, 30.0, 480)
    assert clock["during"] == (0.0, 16.0) and math.isnan(clock["after"][0])


def test_back_is_within_ten_percent_of_the_clean_error(bench):
    def row(after: float) -> object:
        return bench.Row("baro_step", 0, {"after": after}, {"after": 2.0}, True, 1.0)

    assert row(2.2).back and row(1.0).back
    assert not row(2.21).back and not row(math.nan).back


def test_reported_needs_the_named_fault_over_the_window(bench, tmp_path):
    faults = [{"sensor": "gps", "kind": "jump", "start_s": 4.1, "end_s": 5.9}]
    (tmp_path / "summary.json").write_text(json.dumps({"faults": faults}))
    assert bench.reported(tmp_path, "gps_glitch", (4.0, 6.0))
    assert not bench.reported(tmp_path, "gps_glitch", (10.0, 12.0))
    assert not bench.reported(tmp_path, "baro_step", (4.0, 6.0))
