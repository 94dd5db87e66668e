"""The one error family eyesky raises for bad input.

Every message names the file (or the option) and the problem in one line, so the CLI can
print it as it is and exit 1 without a traceback.
"""

from __future__ import annotations

from pathlib import Path


class EyeskyError(Exception):
    """A clear, user-facing error: ``"<where>: <problem>"``."""

    def __init__(self, where: str | Path | None, problem: str) -> None:
        self.where = str(where) if where is not None else None
        self.problem = problem
        super().__init__(f"{self.where}: {problem}" if self.where else problem)


class FlightError(EyeskyError):
    """A flight folder or its manifest is missing, malformed or inconsistent."""


class TelemetryError(EyeskyError):
    """A telemetry log cannot be read or holds no usable data."""


class DetectionsError(EyeskyError):
    """A detection, ground-truth or results text file is malformed."""


class ConfigError(EyeskyError):
    """A configuration file has unknown keys or values of the wrong type."""


class DependencyError(EyeskyError):
    """An optional system library is missing; the message says how to install it."""


class StageError(EyeskyError):
    """A stage of ``eyesky run --workers 2|3`` failed in its worker process, or the worker
    died (:mod:`eyesky.workers`): the message names the stage and the frame."""
