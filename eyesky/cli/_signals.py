"""Ctrl-C and SIGTERM during a long run stop it at the next frame boundary, not mid-update.

A ``KeyboardInterrupt`` raised inside the estimator's bookkeeping (between a solver update and
the state it records) can leave the window unusable, and then its frames cannot be flushed.
:func:`stop_between_frames` defers the first SIGINT/SIGTERM to :meth:`Deferred.check`, which
the run calls once per frame; a second signal stops at once (a user who insists).
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like Ctrl-C: outputs flushed, the frames in hand written, exit 143."""


class Deferred:
    def __init__(self) -> None:
        self.signum: int | None = None

    def handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is not None:  # the second one: now
            self._raise(signum)
        self.signum = signum

    def check(self) -> None:
        """Raise the deferred signal's exception, if one came."""
        if self.signum is not None:
            self._raise(self.signum)

    @staticmethod
    def _raise(signum: int) -> None:
        raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt


@contextmanager
def stop_between_frames() -> Iterator[Deferred]:
    deferred = Deferred()
    try:
        old = {s: signal.signal(s, deferred.handle) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread: signals stay as they are
        yield deferred
        return
    try:
        yield deferred
    finally:
        for s, h in old.items():
            signal.signal(s, h)
