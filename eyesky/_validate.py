"""Bounds checks for the frozen config dataclasses, and a bounded ``repr`` for error messages.

Dependency-free (the standard library only): every component's ``config.py`` calls these from
its ``__post_init__``.  Each check raises ``ValueError`` naming the field, the bound and the
value; :func:`eyesky.config.from_dict` turns it into a one-line ``ConfigError`` naming the file
and the section (``estimator: sigma_baro must be > 0, got -1.0``).
"""

from __future__ import annotations

import math
import numbers
import reprlib
from typing import Any

__all__ = [
    "at_least",
    "fraction",
    "in_range",
    "non_negative",
    "positive",
    "real",
    "short_repr",
    "short_text",
]

_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 6
_REPR.maxstring = _REPR.maxother = 60
_REPR.maxlong = 40


def short_repr(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to about ``limit`` characters, in time and memory bounded by the cut
    (a YAML alias bomb is a small file whose value has 10^9 leaves: a plain ``repr`` of it
    takes minutes and then runs out of memory)."""
    s = _REPR.repr(value)
    return s if len(s) <= limit else s[: limit - 3] + "..."


def short_text(text: str, limit: int = 120) -> str:
    """``text`` on one line (whitespace runs collapsed), cut to about ``limit`` characters."""
    s = " ".join(text[: 4 * limit].split())
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _number(cfg: Any, name: str) -> float:
    v = getattr(cfg, name)
    if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {short_repr(v)}")
    return float(v)


def real(cfg: Any, *names: str) -> None:
    """Each field is a finite number."""
    for name in names:
        _number(cfg, name)


def positive(cfg: Any, *names: str) -> None:
    """Each field is finite and > 0 (a noise sigma, a rate, a distance scale)."""
    for name in names:
        if not _number(cfg, name) > 0:
            raise ValueError(f"{name} must be > 0, got {getattr(cfg, name)!r}")


def non_negative(cfg: Any, *names: str) -> None:
    """Each field is finite and >= 0 (a gate or weight where 0 means off)."""
    for name in names:
        if not _number(cfg, name) >= 0:
            raise ValueError(f"{name} must be >= 0, got {getattr(cfg, name)!r}")


def fraction(cfg: Any, *names: str) -> None:
    """Each field is in [0, 1] (an IoU, a probability-like threshold)."""
    for name in names:
        in_range(cfg, name, 0.0, 1.0)


def in_range(cfg: Any, name: str, lo: float, hi: float) -> None:
    """``lo <= field <= hi``, finite."""
    v = _number(cfg, name)
    if not lo <= v <= hi:
        raise ValueError(f"{name} must be in [{lo:g}, {hi:g}], got {getattr(cfg, name)!r}")


def at_least(cfg: Any, name: str, lo: int, hi: int | None = None) -> None:
    """An integer count or period: ``lo <= field`` (and ``<= hi`` when given)."""
    v = getattr(cfg, name)
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {short_repr(v)}")
    if v < lo or (hi is not None and v > hi):
        bound = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
        raise ValueError(f"{name} must be {bound}, got {v}")
