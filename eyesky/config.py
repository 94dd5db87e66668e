"""Configuration as frozen dataclasses, loaded from YAML by one strict loader.

:func:`from_dict` turns a mapping into a (nested) frozen dataclass, rejecting unknown keys and
values of the wrong type with a one-line :class:`ConfigError` naming the file, the key and what
was expected.  The same loader reads ``flight.yaml`` (:mod:`eyesky.io.flight`) and
``configs/*.yaml`` (the pipeline config below).

One rule for the pipeline config: each component owns its frozen config, in its package's
dependency-free ``config.py`` (:mod:`eyesky.frontend.config`, :mod:`eyesky.tracking.config`,
:mod:`eyesky.backend.config`), and :class:`PipelineConfig` composes them by nesting, so a YAML
key is the path to the field: ``frontend.vo.max_features`` is
``PipelineConfig().frontend.vo.max_features``.  This module holds the loader, the run-level
choices (:class:`LocalizerConfig`, :class:`OutputConfig`) and the composition; it imports no
component code.  ``configs/default.yaml`` documents every key with its default (tested).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

from eyesky.backend.config import EstimatorConfig
from eyesky.errors import ConfigError
from eyesky.frontend.config import DepthConfig, FrontendConfig, GroundConfig, VoConfig
from eyesky.tracking.config import ClusterConfig, TntConfig, TrackerConfig, TrackletConfig

__all__ = [
    "ClusterConfig",
    "DepthConfig",
    "EstimatorConfig",
    "FrontendConfig",
    "GroundConfig",
    "LocalizerConfig",
    "OutputConfig",
    "PipelineConfig",
    "TntConfig",
    "TrackerConfig",
    "TrackletConfig",
    "VoConfig",
    "default_config_path",
    "from_dict",
    "load_config",
    "load_yaml",
    "to_dict",
]

T = TypeVar("T")


def _type_name(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is Literal:
        return " or ".join(repr(a) for a in get_args(tp))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in get_args(tp))
    if origin is tuple:
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_type_name(args[0])}"
        return f"a list of {len(args)}: " + ", ".join(_type_name(a) for a in args)
    if tp is type(None):
        return "null"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return {float: "a number", int: "an integer", str: "a string", bool: "true/false"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _convert(value: Any, tp: Any, key: str, where: str) -> Any:
    """Check/convert one value to type ``tp``; raise ConfigError naming ``key``."""
    origin = get_origin(tp)

    def bad() -> ConfigError:
        return ConfigError(where, f"key '{key}': expected {_type_name(tp)}, got {value!r}")

    if origin in (typing.Union, types.UnionType):
        for arg in get_args(tp):
            try:
                return _convert(value, arg, key, where)
            except ConfigError:
                continue
        raise bad()
    if origin is Literal:
        if value in get_args(tp):
            return value
        raise bad()
    if tp is type(None):
        if value is None:
            return None
        raise bad()
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise bad()
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise bad()
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise bad()
    if tp is str:
        if isinstance(value, str):
            return value
        raise bad()
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise bad()
        args = get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:  # tuple[X, ...]
            args = (args[0],) * len(value)
        elif len(value) != len(args):  # tuple[X, Y]: exactly that many
            raise bad()
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_convert(v, a, f"{key}[{i}]", where) for i, (v, a) in pairs)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, where, prefix=key)  # type: ignore[arg-type]
    raise TypeError(f"unsupported config type {tp!r}")


def from_dict(cls: type[T], data: Any, where: str | Path, prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a mapping; unknown keys are errors."""
    where = str(where)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(where, f"key '{prefix or '<top>'}': expected a mapping, got {data!r}")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        name = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ConfigError(
            where, f"unknown key '{name}' (known: {', '.join(sorted(fields)) or 'none'})"
        )
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], key, where)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(where, f"missing required key '{key}' ({_type_name(hints[name])})")
    try:
        return cls(**kwargs)
    except ValueError as e:  # a check across keys (__post_init__)
        raise ConfigError(where, f"{prefix or '<top>'}: {e}") from None


def to_dict(obj: Any) -> Any:
    """A config dataclass back to plain YAML/JSON-able data."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, tuple | list):
        return [to_dict(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file with a one-line error for a missing file or bad YAML."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(path, "file not found")
    try:
        with open(path, encoding="utf-8") as f:
            return yaml.safe_load(f)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(path, f"not valid YAML{at}: {getattr(e, 'problem', e)}") from None


# --- the pipeline configuration (configs/default.yaml documents every key) -------------------


@dataclass(frozen=True)
class LocalizerConfig:
    """How 3D positions are made: ``joint`` (the factor graph, :mod:`eyesky.backend`) or
    ``flat`` (the paper's ``Det+Flat_Ground_Asmp`` back-projection,
    :mod:`eyesky.frontend.flatground`, also the joint estimator's initial guess)."""

    method: Literal["joint", "flat"] = "joint"
    ground_height: float = 0.0
    max_range: float = 500.0
    min_depression_deg: float = 1.0


@dataclass(frozen=True)
class OutputConfig:
    """The run folder's writers (:mod:`eyesky.io.outputs`)."""

    summary_every: int = 30


@dataclass(frozen=True)
class PipelineConfig:
    """Everything ``eyesky run`` needs beyond the flight itself: the components' configs
    nested, one key path per field (``configs/default.yaml``)."""

    frontend: FrontendConfig = field(default_factory=FrontendConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    tnt: TntConfig = field(default_factory=TntConfig)
    localizer: LocalizerConfig = field(default_factory=LocalizerConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    output: OutputConfig = field(default_factory=OutputConfig)


def default_config_path() -> Path:
    """The shipped ``configs/default.yaml``."""
    return Path(str(resources.files("eyesky.configs").joinpath("default.yaml")))


def load_config(path: str | Path | None = None) -> PipelineConfig:
    """Load a pipeline config: the default merged with ``path`` (a partial YAML file)."""
    base = load_yaml(default_config_path()) or {}
    cfg = from_dict(PipelineConfig, base, default_config_path())
    if path is None:
        return cfg
    override = load_yaml(path) or {}
    merged = _merge(to_dict(cfg), override, str(path))
    return from_dict(PipelineConfig, merged, path)


def _merge(base: dict[str, Any], over: Any, where: str) -> dict[str, Any]:
    if not isinstance(over, dict):
        raise ConfigError(where, f"expected a mapping at the top, got {over!r}")
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v, where)
        else:
            out[k] = v
    return out
