"""Fixtures of the reliability tests: the benchmark modules whose rules they check."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _benchmark(name: str) -> Iterator[ModuleType]:
    """``benchmarks/<name>.py`` loaded from its file (``benchmarks`` is not installed)."""
    module = f"benchmarks_{name}"
    spec = importlib.util.spec_from_file_location(module, ROOT / "benchmarks" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[module] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    yield mod
    del sys.modules[module]


@pytest.fixture(scope="module")
def bench() -> Iterator[ModuleType]:
    """``benchmarks.faults``."""
    yield from _benchmark("faults")


@pytest.fixture(scope="module")
def fuzz() -> Iterator[ModuleType]:
    """``benchmarks.fuzz``."""
    yield from _benchmark("fuzz")
