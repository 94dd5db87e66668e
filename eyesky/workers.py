"""``eyesky run --workers 2|3`` (``run.workers``): the run's stages in worker processes.

gtsam holds the GIL through an iSAM2 update (a Python thread beside one ran at 4 % of its
rate), so the stages run in spawned processes, not threads::

    run's process:  read frame k ─┬─> [vo+ground worker]   Frontend.track, Frontend.ground
                                  └─> [tracking worker]    Tracker.step           (workers 3)
                    frame k's replies, in frame order ──> Frontend.apply, Tracker.step (workers
                    2), Frontend.measure, Localizer.add, RunWriter: as the sequential loop

Each stage's state lives in one process and sees its frames in order, and the run's own
:class:`~eyesky.frontend.stage.Frontend` takes the worker's
:class:`~eyesky.frontend.stage.FrontendUpdate` before it measures frame k, so the outputs are
the sequential run's byte for byte (tests/test_workers.py).  At most ``run.queue_frames``
frames are in flight, read and not yet localised (back-pressure: a slow stage holds the
reading back, memory stays bounded).

Failures stop the run where the sequential loop would stop: a stage that raises at frame k is
a :class:`StageError` naming the stage and the frame, raised once frames 1 .. k-1 are localised
and written; a worker that dies (killed, out of memory) is noticed within :data:`POLL_S` (two
polls), never waited for.  A Ctrl-C between frames lets the frames already in flight finish
and be written, then the run stops as the sequential one does; a second one stops at once.
Workers ignore SIGINT and SIGTERM (a terminal or ``timeout`` signals the whole process group:
the run's process decides) and leave when it is gone.
"""

from __future__ import annotations

import logging
import logging.handlers
import multiprocessing as mp
import os
import pickle
import queue
import signal
import time
import traceback
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from multiprocessing.reduction import ForkingPickler
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from eyesky.errors import EyeskyError, StageError
from eyesky.records import Boxes

if TYPE_CHECKING:  # the stages are imported where they run: a worker imports only its own
    from eyesky.config import PipelineConfig
    from eyesky.frontend.config import FrontendConfig
    from eyesky.frontend.stage import FrameContext, Frontend, FrontendUpdate
    from eyesky.io.flight import FrameTelemetry
    from eyesky.io.video import FrameSource
    from eyesky.pipeline import Progress, RunState
    from eyesky.records import Camera
    from eyesky.tracking.stage import FinalTracks, Tracker

__all__ = [
    "FrontendStage",
    "FrontendStep",
    "StageError",
    "StageWorker",
    "TrackerClient",
    "TrackerStage",
    "Workers",
    "auto_workers",
    "resolve_workers",
]

logger = logging.getLogger(__name__)

#: [s] how often a wait for a worker checks that it is alive (a dead one is found in two polls)
POLL_S = 0.1
#: [s] how long a stopping worker may take to finish its frame before it is terminated
CLOSE_S = 2.0


def available_cores() -> int:
    """The cores this process may run on (its affinity where the system tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def auto_workers(cores: int | None = None) -> int:
    """``run.workers: auto``: 1 on two cores or fewer (measured: on two shared cores the
    pipelined run is no faster, benchmarks/pipeline.py), else ``min(3, cores - 1)`` (a core
    left for the system and the frame decoding's threads)."""
    n = available_cores() if cores is None else cores
    return 1 if n <= 2 else min(3, n - 1)


def resolve_workers(workers: int | str) -> int:
    """1, 2 or 3 from ``run.workers`` / ``--workers`` (``"auto"``: :func:`auto_workers`);
    ``ValueError`` for anything else."""
    if workers == "auto":
        return auto_workers()
    if isinstance(workers, bool) or workers not in (1, 2, 3):
        raise ValueError(f"workers must be 1, 2, 3 or 'auto', got {workers!r}")
    return int(workers)


# --- the stages as a worker runs them ---------------------------------------------------------


@dataclass(frozen=True)
class FrontendStep:
    """One frame through :class:`FrontendStage`: its context, the frontend's update for the
    run's copy, and the seconds VO and ground took [s]."""

    context: FrameContext
    update: FrontendUpdate
    vo_s: float
    ground_s: float


class FrontendStage:
    """The frontend's frame step for a worker: ``step(frame, image, boxes)`` runs the VO, then
    the ground under the frame's detections, as the sequential loop does."""

    def __init__(self, camera: Camera, config: FrontendConfig, telemetry: FrameTelemetry) -> None:
        from eyesky.frontend.stage import Frontend

        self.frontend: Frontend = Frontend(camera, config, telemetry)

    def step(self, frame: int, image: np.ndarray, boxes: Boxes) -> FrontendStep:
        t0 = time.perf_counter()
        ctx = self.frontend.track(frame, image)
        t1 = time.perf_counter()
        ctx = self.frontend.ground(ctx, image, boxes)
        t2 = time.perf_counter()
        return FrontendStep(ctx, self.frontend.update(), t1 - t0, t2 - t1)


class TrackerStage:
    """The tracker for a worker: ``step`` returns the final tracks and its seconds [s]."""

    def __init__(
        self, config: PipelineConfig, detections: Boxes, offline: bool, fps: float
    ) -> None:
        from eyesky.tracking.stage import Tracker

        self.tracker: Tracker = Tracker(config, detections, offline, fps)

    def step(self, dets: Boxes, image: np.ndarray | None) -> tuple[FinalTracks, float]:
        tic = time.perf_counter()
        final = self.tracker.step(dets, image)
        return final, time.perf_counter() - tic

    def finish(self) -> FinalTracks:
        return self.tracker.finish()


# --- one stage in one process -----------------------------------------------------------------

Reply = tuple[Literal["ok", "error"], Any]


@dataclass(frozen=True)
class _Failure:
    """An exception raised in a worker, as the run's process rebuilds it."""

    kind: str
    message: str
    where: str | None  # an EyeskyError's own
    problem: str | None
    traceback: str


def _failure(e: BaseException) -> _Failure:
    where = problem = None
    if isinstance(e, EyeskyError):
        where, problem = e.where, e.problem
    text = " ".join(str(e).split())[:300]
    return _Failure(type(e).__name__, text, where, problem, traceback.format_exc())


def _pack(obj: Any) -> bytes:
    """Pickled here, in the sending thread: an object that cannot be pickled is an error
    where it is sent (a queue's feeder thread would drop it, and its reader wait forever)."""
    return bytes(ForkingPickler.dumps(obj, pickle.HIGHEST_PROTOCOL))


def _serve(
    factory: Callable[..., Any],
    args: tuple[Any, ...],
    inbox: mp.Queue,
    outbox: mp.Queue,
    stop: Any,
    log_queue: mp.Queue,
    log_level: int,
) -> None:
    """A worker process's loop: build the stage, then answer requests in order.

    A request is ``(frame, method, args)``; the reply ``("ok", result)`` or ``("error",
    _Failure)``.  After an error the stage's state is suspect: the ``step`` requests still
    queued get no reply (the client knows), other calls (``finish``) still get one."""
    for s in (signal.SIGINT, signal.SIGTERM):  # the run's process handles them
        signal.signal(s, signal.SIG_IGN)
    root = logging.getLogger()
    root.handlers[:] = [logging.handlers.QueueHandler(log_queue)]
    root.setLevel(log_level)
    parent = mp.parent_process()
    stage: Any = None
    failed = False
    try:
        stage = factory(*args)
    except Exception as e:  # noqa: BLE001 - sent to the run's process, which raises it
        outbox.put(_pack(("error", _failure(e))))
        failed = True
    while not stop.is_set():
        try:
            request = inbox.get(timeout=POLL_S)
        except queue.Empty:
            if parent is not None and not parent.is_alive():
                break
            continue
        _, method, call_args = pickle.loads(request)
        if failed and method == "step":
            continue
        try:
            if stage is None:
                raise RuntimeError("the stage did not start")
            reply = _pack(("ok", getattr(stage, method)(*call_args)))
        except Exception as e:  # noqa: BLE001 - as above
            reply = _pack(("error", _failure(e)))
            failed = True
        outbox.put(reply)
    outbox.cancel_join_thread()  # nobody may read what is left
    log_queue.close()
    log_queue.join_thread()  # the records logged so far reach the run's process
    # Everything this process made went through the queues: skip the interpreter's teardown
    # (a second with torch and gtsam loaded, and the run's process waits for it).
    os._exit(0)


class StageWorker:
    """One stage object in a spawned process: :meth:`send` a request, :meth:`receive` the
    replies in the order sent; :meth:`call` both at once.  ``stage`` names it in errors,
    ``where`` (the flight) is their file."""

    def __init__(
        self,
        stage: str,
        where: str | Path,
        factory: Callable[..., Any],
        args: tuple[Any, ...],
        log_queue: mp.Queue,
        depth: int,
    ) -> None:
        ctx = mp.get_context("spawn")  # never fork a process holding gtsam/torch threads
        self.stage = stage
        self.where = str(where)
        self._inbox: mp.Queue = ctx.Queue(maxsize=depth + 2)
        self._outbox: mp.Queue = ctx.Queue()
        self._stop = ctx.Event()
        self._log_queue = log_queue  # held until the child has it (a freed one is unlinked)
        #: frames of the requests sent and not answered, oldest first
        self.pending: deque[tuple[int, str]] = deque()
        self.broken = False  # a wait was interrupted: the queues may hold half a message
        level = logging.getLogger("eyesky").getEffectiveLevel()
        self.process = ctx.Process(
            target=_serve,
            args=(factory, args, self._inbox, self._outbox, self._stop, log_queue, level),
            name=f"eyesky-{stage}",
            daemon=True,
        )
        self.process.start()

    def send(self, frame: int, method: str, *args: Any) -> None:
        """Queue a request (``frame``: the frame it is about, for errors)."""
        self._check_usable(frame)
        request = _pack((frame, method, args))
        while True:
            try:
                self._inbox.put(request, timeout=POLL_S)
                break
            except queue.Full:
                if not self.process.is_alive():
                    raise self._died(frame) from None
            except BaseException:
                self.broken = True
                raise
        self.pending.append((frame, method))

    def receive(self) -> Any:
        """The reply to the oldest request; :class:`StageError` if it failed or the worker
        died."""
        frame, _ = self.pending[0]
        self._check_usable(frame)
        try:
            status, payload = self._get(frame)
        except StageError:
            self.pending.clear()
            raise
        except BaseException:
            self.broken = True
            raise
        self.pending.popleft()
        if status == "error":  # the worker drops the steps still queued
            self.pending = deque(p for p in self.pending if p[1] != "step")
            raise self._error(frame, payload)
        return payload

    def call(self, method: str, *args: Any, frame: int = 0) -> Any:
        """Send a request and wait for its reply (the pending replies before it first, which
        are dropped: use :meth:`receive` for those that matter)."""
        self.send(frame, method, *args)
        while len(self.pending) > 1:
            try:
                self.receive()
            except StageError:
                if not self.pending:
                    raise
        return self.receive()

    def _get(self, frame: int) -> Reply:
        while True:
            try:
                reply: Reply = pickle.loads(self._outbox.get(timeout=POLL_S))
                return reply
            except queue.Empty:
                if not self.process.is_alive():
                    try:  # what it sent just before it died
                        reply = pickle.loads(self._outbox.get(timeout=POLL_S))
                        return reply
                    except queue.Empty:
                        raise self._died(frame) from None

    def _check_usable(self, frame: int) -> None:
        if self.broken:
            raise StageError(self.where, f"the {self.stage} worker was stopped (frame {frame})")

    def _died(self, frame: int) -> StageError:
        code = self.process.exitcode
        how = f"exit code {code}"
        if code is not None and code < 0:
            try:
                how = f"killed by {signal.Signals(-code).name}"
            except ValueError:
                how = f"killed by signal {-code}"
        self.broken = True
        return StageError(
            self.where,
            f"frame {frame}: the {self.stage} worker (pid {self.process.pid}) died ({how})",
        )

    def _error(self, frame: int, f: _Failure) -> StageError:
        logger.debug("the %s worker failed at frame %d:\n%s", self.stage, frame, f.traceback)
        what = f"frame {frame}" if frame else "at its start"
        if f.problem is not None:  # an EyeskyError: its own one line, then where it came from
            return StageError(f.where, f"{f.problem} (the {self.stage} stage, {what})")
        return StageError(
            self.where, f"{what}: the {self.stage} stage failed: {f.kind}: {f.message}"
        )

    def stop(self) -> None:
        """Ask the worker to leave after the request in hand (:meth:`close` waits for it)."""
        self._stop.set()

    def close(self) -> None:
        """Stop the worker (it finishes the request in hand, or is terminated after
        :data:`CLOSE_S`) and free its queues."""
        self._stop.set()
        self.process.join(CLOSE_S)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(CLOSE_S)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        for q in (self._inbox, self._outbox):
            q.cancel_join_thread()  # what is left in them is for nobody
            q.close()
        self.broken = True


class TrackerClient:
    """The run's tracker in a worker, with :class:`~eyesky.tracking.stage.Tracker`'s
    interface (``name``, ``step``, ``finish``), and :meth:`send_step` / :meth:`step_result`
    to run ahead of the frames being localised."""

    def __init__(self, worker: StageWorker, name: str) -> None:
        self.worker = worker
        from eyesky.tracking.stage import Tracker

        self.name = name
        self.uses_images = Tracker.uses_images_for(name)
        self._k = 0  # steps sent: the frame of the next is _k + 1

    def send_step(self, dets: Boxes, image: np.ndarray | None) -> None:
        self._k += 1
        self.worker.send(self._k, "step", dets, image if self.uses_images else None)

    def step_result(self) -> tuple[FinalTracks, float]:
        result: tuple[FinalTracks, float] = self.worker.receive()
        return result

    def step(self, dets: Boxes, image: np.ndarray | None) -> FinalTracks:
        self.send_step(dets, image)
        return self.step_result()[0]

    def finish(self) -> FinalTracks:
        """The steps still in flight (a run stopping early), then the tracker's finish."""
        out: FinalTracks = []
        while self.worker.pending:
            try:
                out.extend(self.step_result()[0])
            except StageError as e:
                logger.warning("%s", e)
                break
        out.extend(self.worker.call("finish"))
        return out


# --- the workers of one run -------------------------------------------------------------------


class _Forward(logging.Handler):
    """A worker's log record, handled by the run's process's logger of the same name."""

    def emit(self, record: logging.LogRecord) -> None:
        target = logging.getLogger(record.name)
        if target.isEnabledFor(record.levelno):
            target.handle(record)


class Workers:
    """The worker processes of one run: ``frontend`` (VO + ground) and, with 3, ``tracker``.

    :meth:`start` them, :meth:`run` the frames through them, :meth:`close` them (always)."""

    def __init__(
        self,
        frontend: StageWorker,
        tracker: TrackerClient | None,
        logs: logging.handlers.QueueListener,
    ) -> None:
        self.frontend = frontend
        self.tracker = tracker
        self._logs = logs

    @classmethod
    def start(
        cls,
        n: int,
        where: str | Path,
        camera: Camera,
        config: PipelineConfig,
        telemetry: FrameTelemetry,
        detections: Boxes,
        offline: bool,
        fps: float,
    ) -> Workers:
        """``n`` (2 or 3) processes' worth of stages: the frontend's worker, and with 3 the
        tracker's; they start (import, build their stage) while the run's process goes on."""
        if n not in (2, 3):
            raise ValueError(f"workers must be 2 or 3 here, got {n}")
        log_queue: mp.Queue = mp.get_context("spawn").Queue()
        logs = logging.handlers.QueueListener(log_queue, _Forward())
        logs.start()
        depth = config.run.queue_frames
        started: list[StageWorker] = []
        try:
            fargs = (camera, config.frontend, telemetry)
            started.append(StageWorker("vo+ground", where, FrontendStage, fargs, log_queue, depth))
            tracker = None
            if n == 3:
                targs = (config, detections, offline, fps)
                started.append(
                    StageWorker("tracking", where, TrackerStage, targs, log_queue, depth)
                )
                from eyesky.tracking.stage import Tracker

                tracker = TrackerClient(started[1], Tracker.name_for(config, offline))
        except BaseException:
            for w in started:
                w.close()
            logs.stop()
            raise
        return cls(started[0], tracker, logs)

    def close(self) -> None:
        workers = [self.frontend] + ([self.tracker.worker] if self.tracker else [])
        for w in workers:
            w.stop()  # all at once: they finish their frames side by side
        for w in workers:
            w.close()
        self._logs.stop()

    def run(
        self,
        run: RunState,
        frames: FrameSource,
        dets_by_frame: Mapping[int, Boxes],
        progress: Progress | None,
    ) -> None:
        """The frames through the workers: what the sequential loop of
        :func:`eyesky.pipeline.run_flight` does, frame by frame, with up to ``queue_frames``
        frames in flight."""
        n, depth = len(frames), run.config.run.queue_frames
        in_flight: dict[int, tuple[Boxes, np.ndarray | None]] = {}  # sent, not localised
        read_failed: tuple[int, Exception] | None = None  # raised when its frame is reached
        sent = 0
        for k in range(1, n + 1):
            while read_failed is None and sent < min(n, k - 1 + depth):
                sent += 1
                try:
                    in_flight[sent] = self._send(run, frames, sent, dets_by_frame)
                except Exception as e:  # noqa: BLE001 - the sequential run would meet it there
                    read_failed = (sent, e)
            if read_failed is not None and read_failed[0] == k:
                raise read_failed[1]
            dets, image = in_flight.pop(k)
            self._localize(run, k, dets, image)
            try:
                run.end_frame(k, n, {"objects": len(dets)}, progress)
            except KeyboardInterrupt:
                self._drain(run, k, in_flight, n)
                raise

    def _send(
        self, run: RunState, frames: FrameSource, k: int, dets_by_frame: Mapping[int, Boxes]
    ) -> tuple[Boxes, np.ndarray | None]:
        with run.timed("read_frames"):
            image = frames.read(k)
        dets = dets_by_frame.get(k, Boxes.empty())
        self.frontend.send(k, "step", k, image, dets)
        if self.tracker is not None:
            self.tracker.send_step(dets, image)
            return dets, None
        return dets, image  # the tracker, in this process, needs it

    def _localize(self, run: RunState, k: int, dets: Boxes, image: np.ndarray | None) -> None:
        step: FrontendStep = self.frontend.receive()
        if step.context.frame != k:  # one worker, one queue: never
            raise RuntimeError(f"the frontend worker returned frame {step.context.frame}, not {k}")
        run.timings_s["vo"] += step.vo_s
        run.timings_s["ground"] += step.ground_s
        run.frontend.apply(step.update)
        run.held.append(step.context)
        if self.tracker is None:
            with run.timed("tracking"):
                final = run.tracker.step(dets, image)
        else:
            final, seconds = self.tracker.step_result()
            run.timings_s["tracking"] += seconds
        run.localize(final)

    def _drain(
        self,
        run: RunState,
        k: int,
        in_flight: dict[int, tuple[Boxes, np.ndarray | None]],
        n: int,
    ) -> None:
        """After a Ctrl-C at frame ``k``: the frames in flight localised and written, so the
        run stops at a frame boundary with nothing computed thrown away."""
        if in_flight:
            logger.info("stopping: finishing the %d frames in flight", len(in_flight))
        try:
            for j in sorted(in_flight):
                dets, image = in_flight.pop(j)
                self._localize(run, j, dets, image)
                run.end_frame(j, n, {"objects": len(dets)}, None)
        except Exception as e:  # noqa: BLE001 - the interrupt is what the run reports
            logger.warning("could not finish the frames in flight: %s", e)
