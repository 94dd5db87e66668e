"""The paper's Table 2 on a small simulated flight: every method, pooled, written, plotted."""

from __future__ import annotations

import numpy as np
import pytest

from eyesky.cli.main import main
from eyesky.evaluation.localization import evaluate_localization
from eyesky.evaluation.table2 import COLUMNS, METHODS, Table2, flight_table, pool
from eyesky.records import Boxes, Trajectory
from eyesky.sim import simulate_flight


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    root = tmp_path_factory.mktemp("t2")
    simulate_flight(root / "grass", scene="grass", seed=1, frames=40, width=480, height=270)
    return root / "grass"


def test_every_method_on_one_flight(flight, tmp_path):
    rows = flight_table(flight, tmp_path / "run", ground="oracle", seed=1)
    assert tuple(rows) == METHODS
    for name, r in rows.items():
        assert r.coverage[0] > 0.5, name
        assert np.isfinite(r.absolute.overall.mean), name
    # On the sloped grass scene the estimated ground beats the flat-ground assumption
    # (relative to the camera, where the GPS error is taken out) — the paper's first step.
    flat = rows["Det+Flat_Ground_Asmp"].relative.overall.mean
    ours = rows["Det+Our_Ground_Est"].relative.overall.mean
    assert ours < flat
    table = Table2({"grass": {m: pool([r]) for m, r in rows.items()}}, (1,), "oracle")
    text = table.to_markdown()
    assert all(m in text for m in METHODS) and "Joint online / Det+Trk+Our_Ground_Est" in text
    png = table.plot(tmp_path / "t2.png")
    assert png.stat().st_size > 10_000


def test_pooled_level_and_raised_columns() -> None:
    """Two synthetic flights: level objects with 1 m error, raised ones (a 2.5 m terrace, a
    0.5 m kerb) with 4 m; pooled, the table holds both beside the range bins."""
    t = np.arange(0.0, 2.0, 0.1)
    cam = Trajectory(t, np.zeros((len(t), 3)), np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1)))

    def flight(world: list[list[float]], err: list[float]):
        n = len(world)
        ltwh = [[20.0 * i, 0.0, 10.0, 10.0] for i in range(n)]
        gt = Boxes.from_arrays(frame=[1] * n, id=np.arange(n), ltwh=ltwh, world=world)
        est = np.asarray(world) + np.column_stack([err, np.zeros(n), np.zeros(n)])
        pred = Boxes.from_arrays(frame=[1] * n, ltwh=ltwh, world=est)
        return evaluate_localization(gt, pred, cam, None, 10.0)

    a = flight([[5.0, 0.0, 0.0], [0.0, 30.0, 2.5]], [1.0, 4.0])
    b = flight([[0.0, 20.0, -0.1], [40.0, 0.0, 0.5]], [1.0, 4.0])
    pe = pool([a, b])
    level, raised = pe.ground_stats()
    assert (level.count, level.mean, raised.count, raised.mean) == (2, 1.0, 2, 4.0)
    assert len(pe.columns()) == len(COLUMNS) == 6
    text = Table2({"terrace": {m: pe for m in METHODS}}, (0, 1), "frontend").to_markdown()
    lines = text.splitlines()
    head = lines.index("## terrace: absolute") + 2
    assert lines[head] == "| method | overall | ≤10 m | ≤25 m | >25 m | level | raised | coverage |"
    assert lines[head + 1] == "|---" * 8 + "|"
    assert lines[head + 2].endswith("| 1.00 (0.00) | 4.00 (0.00) | 100.0 % |")
    ratios = lines[
        lines.index("## terrace: ratios of the mean error (absolute; targets in brackets)") + 2
    ]
    assert ratios == "| ratio | overall | ≤10 m | ≤25 m | >25 m | level | raised |"
    assert "within 0.3 m of the take-off ground" in text


def test_cli_bench_localization(tmp_path, capsys):
    code = main(
        [
            "-q",
            "bench",
            "localization",
            "--scenes",
            "basketball",
            "--seeds",
            "0",
            "--frames",
            "20",
            "--work",
            str(tmp_path / "work"),
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert code == 0, capsys.readouterr().err
    text = (tmp_path / "out" / "table2.md").read_text()
    assert "## basketball: absolute" in text and "| >25 m | level | raised | coverage |" in text
    assert (tmp_path / "out" / "table2.png").stat().st_size > 10_000
