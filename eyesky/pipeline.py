"""``eyesky run``: the paper's Fig. 2 as a short list of stages, streamed frame by frame.

    (no detection file) ──> detect_frames      RetinaNet, every frame, up front (eyesky/detect/)
    frames + telemetry ─┬─> Frontend.track      semi-direct VO     (eyesky/frontend/stage.py)
                        ├─> Frontend.ground     planes under the detections
    detections ─────────┴─> Tracker.step        TNT / IoU tracks   (eyesky/tracking/stage.py)
    (tracks final) ───────> Frontend.measure    FrameMeasurements  (footpoints, regions)
                       ───> Localizer.add       flat / online iSAM2 / batch (backend/localizers)
                       ───> RunWriter.estimate  tracks.txt, objects.csv, camera.tum (io/outputs)

The tracker may finalise a frame's tracks frames after reading it (TNT's window), so each
frame's :class:`~eyesky.frontend.stage.FrameContext` waits in :class:`RunState` until then.
Outputs are appended as each frame is final (a killed run keeps every frame already written)
and ``summary.json`` records how far the run got.

``workers`` (``run.workers``, ``eyesky run --workers``) 2 or 3 runs VO + ground, and with 3 the
tracker, in worker processes beside this loop's (:mod:`eyesky.workers`), with the same outputs.

A flight without a detection file is detected first, the whole video before the first frame
is tracked (offline TNT clusters the whole flight at once, so it needs every frame's boxes
before it starts), into the run folder's ``detections.txt``: the run is then the same run as
on a flight that came with that file.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from eyesky import __version__
from eyesky.backend.localizers import Localizer, make_localizer
from eyesky.config import PipelineConfig, to_dict
from eyesky.errors import EyeskyError
from eyesky.frontend.stage import FrameContext, Frontend
from eyesky.io.checks import without_missing_sensors
from eyesky.io.flight import Flight, FrameTelemetry, frame_telemetry, load_flight
from eyesky.io.outputs import (
    ComponentsSummary,
    RunResult,
    RunStatus,
    RunSummary,
    RunWriter,
    TelemetrySummary,
    ground_map,
)
from eyesky.io.video import open_frames
from eyesky.records import Boxes, FrameEstimate
from eyesky.tracking.stage import FinalTracks, Tracker
from eyesky.workers import TrackerClient, Workers, resolve_workers

logger = logging.getLogger(__name__)

#: progress(frames_done, frames_total, info) — info holds e.g. "objects" in view and each
#: stage's share of the stage time so far ("vo": "17%", RunState.stage_shares).
Progress = Callable[[int, int, dict[str, Any]], None]

#: the stages timed in summary.json, in the order they run
STAGES = ("read_frames", "vo", "ground", "tracking", "localization", "write")
#: the stages' names in the progress bar's postfix (kept short: it shares the line)
SHORT_STAGE_NAMES = dict(
    zip(STAGES, ("read", "vo", "ground", "track", "loc", "write"), strict=True)
)


def run_flight(
    flight_dir: str | Path,
    out_dir: str | Path,
    config: PipelineConfig | None = None,
    progress: Progress | None = None,
    offline: bool = False,
    detector: str | Path | None = None,
    detect_progress: Progress | None = None,
    workers: int | str | None = None,
) -> RunResult:
    """Run the pipeline over a flight folder and write the run folder (FORMATS.md).

    ``offline``: the whole flight solved at once (batch LM) when the video ends instead of the
    sliding window (measurements are written as they come); nothing changes with ``flat``.
    ``detector``: weights to detect the flight with (:func:`eyesky.detect.load_detector`),
    whatever detection file it has; without it, the manifest's ``detector:`` runs where the
    flight has no detection file.  ``detect_progress``: the detection pass's progress.
    ``workers``: 1, 2, 3 or ``"auto"`` (:mod:`eyesky.workers`; None: ``config.run.workers``);
    the summary's ``config.run.workers`` says how many ran.
    """
    config = config or PipelineConfig()
    n_workers = resolve_workers(config.run.workers if workers is None else workers)
    config = dataclasses.replace(config, run=dataclasses.replace(config.run, workers=n_workers))
    started = time.perf_counter()
    detected = detect_flight(flight_dir, out_dir, config, detector, detect_progress)
    if detected is not None:  # the track confidence on this detector's score scale
        tnt = dataclasses.replace(config.tnt, min_confidence=config.detector.track_min_confidence)
        config = dataclasses.replace(config, tnt=tnt)
    flight = load_flight(flight_dir, detections=None if detected is None else detected.boxes)
    config = without_missing_sensors(flight.warnings, config)
    frames = open_frames(flight.root / flight.manifest.video, fps=flight.manifest.fps)
    dets_by_frame = flight.detections.by_frame()
    with RunWriter(out_dir) as writer:
        run = RunState.start(flight, config, len(frames), frames.fps, offline, writer, started)
        if detected is not None:
            run.detector = detected.name
            run.timings_s = {"detect": detected.seconds, **run.timings_s}
            run.load_s -= detected.seconds  # the detection pass ran before the load
        try:
            if run.workers is not None:  # the same steps, in worker processes
                run.workers.run(run, frames, dets_by_frame, progress)
            else:
                for k in range(1, len(frames) + 1):
                    with run.timed("read_frames"):
                        image = frames.read(k)
                    dets = dets_by_frame.get(k, Boxes.empty())
                    with run.timed("vo"):
                        ctx = run.frontend.track(k, image)
                    with run.timed("ground"):
                        run.held.append(run.frontend.ground(ctx, image, dets))
                    with run.timed("tracking"):
                        final = run.tracker.step(dets, image)
                    run.localize(final)
                    run.end_frame(k, len(frames), {"objects": len(dets)}, progress)
            run.localize(run.tracker.finish())
            with run.timed("localization"):
                estimates = run.localizer.finish()
            run.write(estimates)
            run.status = "complete"
        except EyeskyError as e:
            run.status, run.error = "failed", str(e)
            raise
        except KeyboardInterrupt:
            run.status, run.error = "interrupted", "interrupted by the user"
            if run.localizer.mode != "online":
                run.error += "; its measurements are kept: `eyesky reoptimize` solves them"
            raise
        except Exception as e:  # a bug or the system (a full disk): recorded, then raised
            run.status = "failed"
            run.error = f"{type(e).__name__}: {' '.join(str(e).split())[:300]}"
            raise
        finally:
            try:
                if run.status != "complete":
                    run.salvage()
                run.write_progress(final=True)
            finally:
                run.close()
    return run.result()


@dataclass(frozen=True)
class Detected:
    """A detection pass over a flight: its ``boxes``, the detector's ``name``, ``seconds``."""

    boxes: Boxes
    name: str
    seconds: float


def detect_flight(
    flight_dir: str | Path,
    out_dir: str | Path,
    config: PipelineConfig,
    detector: str | Path | None = None,
    progress: Progress | None = None,
) -> Detected | None:
    """Detect every frame of the flight into ``out_dir/detections.txt`` (VisDrone-MOT) when
    ``detector`` is given, or when the flight has no detection file and its manifest names a
    ``detector:``; None (nothing done) otherwise.  ``detector`` is relative to the current
    folder, the manifest's weights to the flight folder."""
    from eyesky.io.flight import load_manifest

    root = Path(flight_dir)
    m = load_manifest(root)
    if detector is None:
        if m.detector is None or not m.needs_detector(root):
            return None
        weights: str | Path = m.detector.weights
        base: Path | None = root
    else:
        weights, base = detector, None
    from eyesky.detect.detector import load_detector
    from eyesky.detect.frames import detect_frames
    from eyesky.io.detections import write_detections

    tic = time.perf_counter()
    det = load_detector(weights, config.detector, base=base)  # bad weights fail here, at once
    frames = open_frames(root / m.video, fps=m.fps)
    boxes = detect_frames(frames, det, progress)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_detections(out / "detections.txt", boxes, format="visdrone")
    logger.info("%s: %d detections in %d frames by %s", out, len(boxes), len(frames), det.name)
    return Detected(boxes, det.name, time.perf_counter() - tic)


@dataclass
class RunState:
    """One run in progress: its stages, the frames waiting for final tracks, and its counts."""

    flight: Flight
    config: PipelineConfig
    telemetry: FrameTelemetry
    frontend: Frontend
    tracker: Tracker | TrackerClient
    localizer: Localizer
    writer: RunWriter
    started: float
    frames_done: int = 0
    status: RunStatus = "running"
    error: str | None = None
    #: frames read whose tracks are not final yet, in frame order
    held: deque[FrameContext] = field(default_factory=deque)
    track_ids: set[int] = field(default_factory=set)
    timings_s: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))
    load_s: float = 0.0
    #: the detector that made the run's detections.txt (None: the flight's file)
    detector: str | None = None
    #: the worker processes running stages (None: every stage in this process)
    workers: Workers | None = None

    @classmethod
    def start(
        cls,
        flight: Flight,
        config: PipelineConfig,
        n_frames: int,
        fps: float,
        offline: bool,
        writer: RunWriter,
        started: float,
    ) -> RunState:
        """The stages for ``flight``; the run folder's ground.json and summary.json written.
        With ``config.run.workers`` 2 or 3 the worker processes are started (their stages built
        there) and this run's frontend only measures."""
        telemetry = frame_telemetry(flight, n_frames, fps)
        workers, n = None, resolve_workers(config.run.workers)
        if n > 1:
            workers = Workers.start(
                n,
                flight.root,
                flight.camera,
                config,
                telemetry,
                flight.detections,
                offline,
                fps,
            )
        try:
            client = workers.tracker if workers is not None else None
            run = cls(
                flight,
                config,
                telemetry,
                Frontend(flight.camera, config.frontend, telemetry),
                client if client is not None else Tracker(config, flight.detections, offline, fps),
                make_localizer(flight.camera, config, offline),
                writer,
                started,
                workers=workers,
            )
            run.write_progress()
        except BaseException:
            if workers is not None:
                workers.close()
            raise
        return run

    def __post_init__(self) -> None:
        self.load_s = time.perf_counter() - self.started
        missing = self.telemetry.missing
        if len(missing):
            flat = self.config.localizer.method == "flat"
            logger.warning(
                "%s: no barometer/attitude sample at %d of %d frames (first: %d): %s",
                self.flight.telemetry.source,
                len(missing),
                len(self.telemetry),
                missing[0] + 1,
                "no 3D there" if flat else "3D there only as far as VO carries the camera on",
            )

    @contextmanager
    def timed(self, stage: str) -> Iterator[None]:
        tic = time.perf_counter()
        try:
            yield
        finally:
            self.timings_s[stage] += time.perf_counter() - tic

    def end_frame(self, k: int, n: int, info: dict[str, Any], progress: Progress | None) -> None:
        """Frame ``k`` of ``n`` localised: counted, reported, the summary rewritten when due."""
        self.frames_done = k
        if progress is not None:
            progress(k, n, {**info, **self.stage_shares()})
        if k % self.config.output.summary_every == 0:
            self.write_progress()

    def stage_shares(self) -> dict[str, str]:
        """Each stage's share of the stage time so far, for the progress bar (``{"vo": "17%",
        ...}``, stages with no time left out; with workers, a worker's stages count their busy
        time there, so the shares say where the work goes, not what the run waits on)."""
        total = sum(self.timings_s.get(s, 0.0) for s in STAGES)
        if total <= 0:
            return {}
        return {
            SHORT_STAGE_NAMES[s]: f"{100.0 * self.timings_s[s] / total:.0f}%"
            for s in STAGES
            if self.timings_s.get(s, 0.0) > 0
        }

    def close(self) -> None:
        """Stop the worker processes, if any (what they computed is in the outputs)."""
        if self.workers is not None:
            self.workers.close()

    def localize(self, final: FinalTracks) -> None:
        """Frames whose tracks became final: measure, localise and write each."""
        for frame, tracks in final:
            ctx = self.held.popleft()
            if ctx.frame != frame:  # the tracker's frames are ours, in order
                raise RuntimeError(f"tracker returned frame {frame}, expected {ctx.frame}")
            with self.timed("localization"):
                m = self.frontend.measure(ctx, tracks)
                self.writer.measurement(m)
                estimates = self.localizer.add(m)
            self.write(estimates)
            self.track_ids.update(int(x) for x in tracks.id)

    def write(self, estimates: list[FrameEstimate]) -> None:
        with self.timed("write"):
            for fe in estimates:
                self.writer.estimate(fe, self.flight.telemetry.home)

    def salvage(self) -> None:
        """After a failure or an interrupt, keep what can still be estimated: the frames the
        tracker holds, as they stand, then what the localiser can solve from them."""
        steps = (
            ("finish the frames held by the tracker", self._finish_held),
            (
                "estimate the frames measured before the failure",
                lambda: self.write(self.localizer.salvage(self.status == "interrupted")),
            ),
        )
        for what, step in steps:
            try:
                step()
            except Exception as e:  # noqa: BLE001 - never lose the error that stopped us
                logger.warning("could not %s: %s: %s", what, type(e).__name__, e)
                logger.debug("salvage failed", exc_info=True)

    def _finish_held(self) -> None:
        if self.held:
            # a tracker in a worker may have run ahead of the frames measured here
            last = self.held[-1].frame
            self.localize([(f, t) for f, t in self.tracker.finish() if f <= last])

    def write_progress(self, final: bool = False) -> None:
        """ground.json and summary.json as the run stands.  ``final`` after a failure: a
        write that fails too (a full disk) is logged, never raised over the first error."""
        if final and self.status != "complete":
            try:
                self._write_progress()
            except OSError as e:
                logger.warning("could not write the run's summary: %s", e)
            return
        self._write_progress()

    def _write_progress(self) -> None:
        planes, times = self.writer.ground_planes, self.telemetry.times
        loc, cell_m = self.config.localizer, self.config.frontend.ground.cell_m
        self.writer.ground(
            ground_map(planes, times, cell_m, loc.ground_height, flat=loc.method == "flat")
        )
        self.writer.summary(self.summary())

    def summary(self) -> RunSummary:
        tel, home = self.flight.telemetry, self.flight.telemetry.home
        vo, ground = self.frontend.components
        return RunSummary(
            eyesky_version=__version__,
            flight=str(self.flight.root.resolve()),
            status=self.status,
            error=self.error,
            mode=self.localizer.mode,
            frames_done=self.frames_done,
            frames_total=len(self.telemetry),
            frames_written=self.writer.last_frame,
            tracks=len(self.track_ids),
            detections=len(self.flight.detections),
            telemetry=TelemetrySummary(
                source=str(tel.source),
                baro=len(tel.baro or ()),
                attitude=len(tel.attitude or ()),
                gps=len(tel.gps or ()),
                home=None if home is None else home.as_tuple(),
                frames_without_telemetry=len(self.telemetry.missing),
                clock_correction_s=self.flight.clock_correction_s,
            ),
            components=ComponentsSummary(
                vo=vo,
                ground=ground,
                vo_frames_lost=self.frontend.lost,
                tracker=self.tracker.name,
                localizer=self.config.localizer.method,
                camera=self.localizer.camera,
                detector=self.detector,
            ),
            estimator=self.localizer.summary(),
            timings_s={
                "load": self.load_s,
                **self.timings_s,
                "total": time.perf_counter() - self.started,
            },
            camera=self.flight.camera,
            config=to_dict(self.config),
            warnings=self.flight.warnings,
            faults=(*self.flight.faults, *self.frontend.faults()),
        )

    def result(self) -> RunResult:
        total = time.perf_counter() - self.started
        return RunResult(
            self.writer.out,
            self.frames_done,
            len(self.telemetry),
            len(self.track_ids),
            {"load": self.load_s, **self.timings_s, "total": total},
        )
