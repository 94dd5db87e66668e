"""Reading telemetry: :func:`eyesky.io.telemetry.load_telemetry` against pymavlink's bare decode.

    .venv/bin/python -m benchmarks.telemetry [--repeat 3] [--tlog-minutes 10]

Moved here from a wall-clock assert in ``tests/io/test_telemetry.py`` (the biggest real .bin
had to load in under 3 s), which a loaded machine could fail for no fault of the code.

Per log: the best of ``--repeat`` wall times of ``load_telemetry`` and of the **baseline**,
pymavlink reading the same messages one by one with nothing done to them (``DFReader`` for a
.bin: BARO, ATT, GPS, CAM; ``mavlogfile`` for a .tlog: SCALED_PRESSURE, ATTITUDE,
GPS_RAW_INT, GLOBAL_POSITION_INT, HOME_POSITION, CAMERA_TRIGGER), measured in the same run, and
their ratio (what eyesky's indexed reading, cleaning and ENU conversion cost over a bare read).

Logs: the six real ArduCopter dataflash logs in ``../shared/data/ardupilot_erle_flight_logs``
(where present), and a synthetic ``--tlog-minutes`` .tlog written with
:class:`eyesky.io.tlog_writer.TlogWriter` (50 Hz baro and attitude, 5 Hz GPS, as the simulator
writes).
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np

from benchmarks._timing import best
from eyesky.io.telemetry import load_telemetry, pressure_at_altitude
from eyesky.io.tlog_writer import TlogWriter

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
ERLE = SHARED / "ardupilot_erle_flight_logs"
OLD_LIMIT_S = 3.0  # the test's former bound, for the biggest .bin


def bare_bin(path: Path) -> int:
    """pymavlink's dataflash reader over the kinds eyesky reads; the message count."""
    from pymavlink import DFReader

    log = DFReader.DFReader_binary(str(path))
    n = 0
    while log.recv_match(type=["BARO", "ATT", "GPS", "CAM"]) is not None:
        n += 1
    log.close()
    return n


def bare_tlog(path: Path) -> int:
    """pymavlink's sequential .tlog reader over the kinds eyesky reads; the message count."""
    from pymavlink import mavutil

    from eyesky.io.telemetry import _TLOG_TYPES

    kinds = list(_TLOG_TYPES)  # the very kinds eyesky's reader asks for
    log = mavutil.mavlogfile(str(path))
    n = 0
    while log.recv_match(type=kinds) is not None:
        n += 1
    log.close()
    return n


def write_tlog(path: Path, minutes: float, seed: int = 0) -> None:
    """A synthetic flight: 50 Hz SCALED_PRESSURE + ATTITUDE, 5 Hz GPS, a home position."""
    rng = np.random.default_rng(seed)
    n = int(minutes * 60 * 50)
    t0 = 1_700_000_000.0
    home = (47.3977, 8.5456, 488.0)
    with TlogWriter(path) as w:
        w.heartbeat(t0)
        w.home(t0, *home)
        for i in range(n):
            t = t0 + i * 0.02
            h = 30.0 + 5.0 * math.sin(i * 1e-3)
            w.baro(t, float(pressure_at_altitude(h, 1009.0)))
            w.attitude(t, *rng.normal(0.0, 0.05, 2), (i * 1e-3) % (2 * math.pi) - math.pi)
            if i % 10 == 0:
                w.gps(t, home[0] + 1e-6 * i / 50, home[1], home[2] + h, h, satellites=12)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="benchmarks.telemetry")
    ap.add_argument("--repeat", type=int, default=3, help="runs per timing (best is kept)")
    ap.add_argument("--tlog-minutes", type=float, default=10.0, help="synthetic .tlog length")
    args = ap.parse_args(argv)

    logs: list[Path] = sorted(ERLE.glob("*.[bB][iI][nN]")) if ERLE.is_dir() else []
    if not logs:
        print(f"(no real logs at {ERLE}: only the synthetic .tlog is timed)")
    with tempfile.TemporaryDirectory() as tmp:
        tlog = Path(tmp) / "synthetic.tlog"
        write_tlog(tlog, args.tlog_minutes)
        print("# telemetry reading: eyesky load_telemetry against a bare pymavlink decode\n")
        print("| log | size [MB] | messages | eyesky [s] | pymavlink bare [s] | ratio |")
        print("|---|---|---|---|---|---|")
        for path in [*logs, tlog]:
            bare = bare_tlog if path.suffix == ".tlog" else bare_bin
            n = bare(path)
            ours = best(lambda p=path: load_telemetry(p), args.repeat)
            base = best(lambda p=path, b=bare: b(p), args.repeat)
            name = path.name if path != tlog else f"synthetic {args.tlog_minutes:g} min .tlog"
            print(
                f"| {name} | {path.stat().st_size / 2**20:.2f} | {n} | {ours:.3f} | "
                f"{base:.3f} | {ours / base:.2f} |",
                flush=True,
            )
    print(
        "\nratio: eyesky's time over the bare decode's (above 1: the cost of its checks, "
        "cleaning, de-duplication and ENU conversion). "
        f"The unit test's former bound: {OLD_LIMIT_S:g} s for the biggest .bin."
    )


if __name__ == "__main__":
    main()
