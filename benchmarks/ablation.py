"""The estimator's model changes, each switched off from the default, on the same flights.

``python -m benchmarks.ablation [--scenes ...] [--seeds 0 1] [--frames 150] [--work DIR]``
simulates each scene and seed once, runs ``eyesky run`` (the full system: VO, ground planes,
TNT, the joint estimator) under every variant below and scores it against the truth: mean
3D error absolute and relative to the camera, split into level and raised ground, and the
camera's error.  Same flights, same tracks, same code: the differences are the model's.

Variants: ``flat`` (the paper's Det+Flat_Ground_Asmp, the baseline), ``default``, and the
default with one change undone — ``no_yaw_bias``, ``no_gps_velocity``, ``no_extent`` (the
paper's point footpoint), ``box_0.03`` (the former footpoint noise), ``no_gps_bias``
(GPS as white noise), ``joint_coupling`` (objects informing the camera and the ground),
``terrain_continuity`` (neighbouring cells continue each other), ``interp_measure`` (the
tracker's interpolated boxes as footpoints), ``semidense`` /
``semidense_all`` (semi-dense ground depth over the image on; ``_nb``: sparse cells fitted
with their neighbours') — and ``old`` (the first four
undone); ``offline`` runs the default configuration with ``--offline`` (the whole flight at
once).  Each row also has ``cover95``, the share of matched estimates whose true position lies
inside their own 95 % horizontal ellipse (honest: about 0.95), and a table per flight ends the
report (each variant's camera-relative error against flat's, so a scene it hurts shows).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from eyesky.config import PipelineConfig, from_dict, to_dict
from eyesky.evaluation.run import evaluate_run
from eyesky.pipeline import run_flight
from eyesky.sim import simulate_flight

OLD = {
    "yaw_bias": False,
    "gps_velocity": False,
    "footpoint_extent": False,
    "footpoint_sigma_box": 0.03,
}
VARIANTS: dict[str, dict[str, Any]] = {
    "flat": {"localizer": {"method": "flat"}},
    "default": {},
    "no_yaw_bias": {"estimator": {"yaw_bias": False}},
    "no_gps_velocity": {"estimator": {"gps_velocity": False}},
    "no_extent": {"estimator": {"footpoint_extent": False}},
    "box_0.03": {"estimator": {"footpoint_sigma_box": 0.03}},
    "old": {"estimator": OLD},
    # GPS error as white noise per keyframe (no Gauss-Markov offset state).
    "no_gps_bias": {"estimator": {"gps_bias": False}},
    # The tracker's interpolated boxes taken as footpoints (not motion-model steps).
    "interp_measure": {"estimator": {"interpolated_boxes": "measure"}},
    # Objects coupled to the camera and the ground (the least-squares scale pull).
    "joint_coupling": {"estimator": {"object_coupling": "joint"}},
    # The terrain's continuity between neighbouring cells on (off by default).
    "terrain_continuity": {"estimator": {"terrain_continuity": True}},
    # Semi-dense ground depth over the whole image (issue 11): planes for the cells under the
    # boxes from it too, and (``_all``) an observation for every cell with a plane.
    "semidense": {"frontend": {"ground": {"semidense": {"enabled": True}}}},
    "semidense_all": {
        "frontend": {"ground": {"semidense": {"enabled": True, "observe_all": True}}}
    },
    # ... with far cells short of points fitted with their neighbours' (a 3-cell local plane).
    "semidense_nb": {"frontend": {"ground": {"semidense": {"enabled": True, "neighbours": 1}}}},
    "semidense_nb_all": {
        "frontend": {
            "ground": {"semidense": {"enabled": True, "neighbours": 1, "observe_all": True}}
        }
    },
}
FIGURES = ("rel", "abs", "abs_level", "abs_raised", "camera", "cover95")
# Variants that are another way of running, not another configuration.
OFFLINE = {"offline": {}}  # the default configuration, the whole flight at once (--offline)


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``over``'s values, nested sections merged (not replaced)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


def _config(over: dict[str, Any]) -> PipelineConfig:
    d = _merge(to_dict(PipelineConfig()), over)
    return from_dict(PipelineConfig, d, "benchmarks.ablation")


def _row(run: Path, flight: Path) -> dict[str, float]:
    r = evaluate_run(run, flight)
    loc = r.localization
    return {
        "rel": loc.relative.overall.mean,
        "abs": loc.absolute.overall.mean,
        "abs_level": loc.absolute_ground.level.mean,
        "abs_raised": loc.absolute_ground.raised.mean,
        "camera": r.trajectory["none"].rmse if r.trajectory else float("nan"),
        # The share of matched estimates inside their own 95 % horizontal ellipse.
        "cover95": r.ellipses.coverage if r.ellipses is not None else float("nan"),
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="benchmarks.ablation", description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["grass", "basketball", "campus"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--size", nargs=2, type=int, default=[480, 270], help="image width height")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=[*VARIANTS, *OFFLINE])
    ap.add_argument("--work", type=Path, default=Path("ablation_work"))
    args = ap.parse_args(argv)
    rows: dict[str, list[dict[str, float]]] = {v: [] for v in args.variants}
    flights: list[str] = []
    for scene in args.scenes:
        for seed in args.seeds:
            flight = args.work / f"{scene}{seed}"
            flights.append(f"{scene} {seed}")
            if not (flight / "flight.yaml").is_file():
                w, h = args.size
                simulate_flight(
                    flight, scene=scene, seed=seed, frames=args.frames, width=w, height=h
                )
            for name in args.variants:
                tic = time.perf_counter()
                out = args.work / f"{scene}{seed}_{name}"
                over = OFFLINE[name] if name in OFFLINE else VARIANTS[name]
                run_flight(flight, out, _config(over), offline=name in OFFLINE)
                row = _row(out, flight)
                rows[name].append(row)
                cells = " ".join(f"{k} {v:.2f}" for k, v in row.items())
                print(
                    f"{scene} {seed} {name}: {cells} ({time.perf_counter() - tic:.0f} s)",
                    flush=True,
                )
    n = len(args.scenes) * len(args.seeds)
    print(f"\nMean over {n} flights ({', '.join(args.scenes)}; seeds {args.seeds}) [m]:\n")
    print("| variant | " + " | ".join(FIGURES) + " | rel / flat |")
    print("|---|" + "---|" * (len(FIGURES) + 1))
    flat = np.nanmean([r["rel"] for r in rows.get("flat", [])]) if "flat" in rows else np.nan
    for name, rs in rows.items():
        means = {k: float(np.nanmean([r[k] for r in rs])) for k in FIGURES}
        ratio = means["rel"] / flat if np.isfinite(flat) and flat > 0 else float("nan")
        print(f"| {name} | " + " | ".join(f"{means[k]:.2f}" for k in FIGURES) + f" | {ratio:.2f} |")
    if "flat" in rows and len(rows) > 1:  # per flight: where a variant is worse than flat
        print("\nCamera-relative error per flight [m] (variant / flat):\n")
        names = [v for v in rows if v != "flat"]
        print("| flight | flat | " + " | ".join(names) + " |")
        print("|---|---|" + "---|" * len(names))
        for i, f in enumerate(flights):
            base = rows["flat"][i]["rel"]
            cells = [f"{rows[v][i]['rel']:.2f} ({rows[v][i]['rel'] / base:.2f})" for v in names]
            print(f"| {f} | {base:.2f} | " + " | ".join(cells) + " |")
    (args.work / "ablation.json").write_text(json.dumps(rows, indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
