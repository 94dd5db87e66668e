"""Configuration as frozen dataclasses, loaded from YAML by one strict loader.

:func:`from_dict` turns a mapping into a (nested) frozen dataclass, rejecting unknown keys and
values of the wrong type with a one-line :class:`ConfigError` naming the file, the key and what
was expected.  The same loader reads ``flight.yaml`` (:mod:`eyesky.io.flight`) and
``configs/*.yaml`` (the pipeline config below).

One rule for the pipeline config: each component owns its frozen config, in its package's
dependency-free ``config.py`` (:mod:`eyesky.frontend.config`, :mod:`eyesky.tracking.config`,
:mod:`eyesky.backend.config`, :mod:`eyesky.detect.config`), and :class:`PipelineConfig`
composes them by nesting, so a YAML key is the path to the field: ``frontend.vo.max_features`` is
``PipelineConfig().frontend.vo.max_features``.  This module holds the loader, the run-level
choices (:class:`LocalizerConfig`, :class:`OutputConfig`, :class:`RunConfig`) and the
composition; it imports no component code.  ``configs/default.yaml`` documents every key with
its default (tested).
"""

from __future__ import annotations

import dataclasses
import difflib
import types
import typing
from collections.abc import Iterable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

from eyesky._validate import at_least, in_range, positive, real, short_repr, short_text
from eyesky.backend.config import EstimatorConfig
from eyesky.detect.config import DetectorConfig
from eyesky.errors import ConfigError
from eyesky.frontend.config import DepthConfig, FrontendConfig, GroundConfig, VoConfig
from eyesky.tracking.config import ClusterConfig, TntConfig, TrackerConfig, TrackletConfig

__all__ = [
    "ClusterConfig",
    "DepthConfig",
    "DetectorConfig",
    "EstimatorConfig",
    "FrontendConfig",
    "GroundConfig",
    "LocalizerConfig",
    "OutputConfig",
    "PipelineConfig",
    "RunConfig",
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
        return ConfigError(
            where, f"key '{key}': expected {_type_name(tp)}, got {short_repr(value)}"
        )

    if origin in (typing.Union, types.UnionType):
        inner = [a for a in get_args(tp) if a is not type(None)]
        if value is not None and len(inner) == 1 and dataclasses.is_dataclass(inner[0]):
            # an optional section given: its own error names the key inside it
            return _convert(value, inner[0], key, where)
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
            try:
                return float(value)
            except OverflowError:  # an integer beyond float range (10**400)
                raise bad() from None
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


#: Longest list of known keys an unknown-key message spells out; past it, the closest ones.
MAX_KNOWN_LISTED = 300


def _known_keys(name: str, known: Iterable[str]) -> str:
    """The keys a message about the unknown ``name`` suggests: all of them where they fit on
    a line, else the closest few (the estimator alone has 40 keys: 1 kB of names)."""
    keys = sorted(known)
    listed = ", ".join(keys)
    if len(listed) <= MAX_KNOWN_LISTED:
        return f"known: {listed or 'none'}"
    close = difflib.get_close_matches(name, keys, n=5, cutoff=0.5)
    nearest = f"; closest: {', '.join(close)}" if close else ""
    return f"{len(keys)} known keys{nearest}"


def from_dict(cls: type[T], data: Any, where: str | Path, prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a mapping; unknown keys are errors."""
    where = str(where)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            where, f"key '{prefix or '<top>'}': expected a mapping, got {short_repr(data)}"
        )
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        name = short_text(f"{prefix}.{unknown[0]}" if prefix else unknown[0], 60)
        raise ConfigError(where, f"unknown key '{name}' ({_known_keys(unknown[0], fields)})")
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


#: Larger YAML files are refused unread: a config or a manifest is a few kB.
MAX_YAML_BYTES = 1 << 20
#: Most nodes a document may expand to, its aliases counted as copies (an alias bomb: a
#: 1 kB file of nested ``&a [*b, *b, ...]`` lists expands to 10^9 values).
MAX_YAML_NODES = 100_000


def _expanded_nodes(root: yaml.Node) -> int:
    """The nodes ``root`` stands for with every alias expanded, counted without expanding (a
    node reached again is counted from memory); a cycle counts as too many."""
    sizes: dict[int, int] = {}
    busy: set[int] = set()

    def size(node: yaml.Node) -> int:
        k = id(node)
        if k in sizes:
            return sizes[k]
        if k in busy:  # a node inside itself: infinite
            return MAX_YAML_NODES + 1
        busy.add(k)
        n = 1
        if isinstance(node, yaml.SequenceNode):
            children: list[yaml.Node] = list(node.value)
        elif isinstance(node, yaml.MappingNode):
            children = [x for pair in node.value for x in pair]
        else:
            children = []
        for c in children:
            n += size(c)
            if n > MAX_YAML_NODES:
                break
        busy.discard(k)
        sizes[k] = n
        return n

    return size(root)


def _safe_load(text: str) -> Any:
    """``yaml.safe_load`` that refuses documents expanding to more than MAX_YAML_NODES nodes
    before constructing anything."""
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_nodes(node) > MAX_YAML_NODES:
            raise ValueError(
                f"expands to more than {MAX_YAML_NODES} values (aliases repeated: an alias bomb?)"
            )
        return loader.construct_document(node)
    finally:
        loader.dispose()


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file with a one-line error for a missing file or bad YAML."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(path, "file not found")
    try:
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise ConfigError(path, f"too large for a YAML config ({size} bytes)")
        raw = path.read_bytes()
    except OSError as e:
        raise ConfigError(path, f"cannot read the file ({e.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[: e.start].count(b"\n") + 1
        raise ConfigError(path, f"line {line}: not UTF-8 text (byte {e.start})") from None
    try:
        return _safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        problem = short_text(str(getattr(e, "problem", None) or e))
        raise ConfigError(path, f"not valid YAML{at}: {problem}") from None
    except RecursionError:
        raise ConfigError(path, "not valid YAML: nested too deeply") from None
    except (ValueError, OverflowError) as e:  # a value YAML cannot build (a 13th month)
        raise ConfigError(path, f"not valid YAML: {short_text(str(e))}") from None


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

    def __post_init__(self) -> None:
        real(self, "ground_height")
        positive(self, "max_range")
        in_range(self, "min_depression_deg", 0.0, 89.0)  # 90: only straight down is kept


@dataclass(frozen=True)
class OutputConfig:
    """The run folder's writers (:mod:`eyesky.io.outputs`)."""

    summary_every: int = 30

    def __post_init__(self) -> None:
        at_least(self, "summary_every", 1)


@dataclass(frozen=True)
class RunConfig:
    """How ``eyesky run`` spreads its stages over processes (:mod:`eyesky.workers`).

    ``workers``: 1 runs every stage in turn in one process (the sequential loop); 2 runs VO +
    ground in a worker process beside the run's (which reads the frames, tracks, localises and
    writes); 3 the tracker in a second worker; ``"auto"``: :func:`eyesky.workers.auto_workers`
    (1 on two cores or fewer).  The outputs are the same whichever runs.  ``queue_frames``:
    frames in flight at most, read and not yet localised (the queues' bound).
    """

    workers: int | Literal["auto"] = 1
    queue_frames: int = 8

    def __post_init__(self) -> None:
        w = self.workers
        if isinstance(w, bool) or w not in (1, 2, 3, "auto"):
            raise ValueError(f"workers must be 1, 2, 3 or 'auto', got {short_repr(w)}")
        at_least(self, "queue_frames", 1)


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
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    run: RunConfig = field(default_factory=RunConfig)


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
        raise ConfigError(where, f"expected a mapping at the top, got {short_repr(over)}")
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v, where)
        else:
            out[k] = v
    return out
