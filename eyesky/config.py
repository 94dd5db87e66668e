"""Configuration as frozen dataclasses, loaded from YAML by one strict loader.

:func:`from_dict` turns a mapping into a (nested) frozen dataclass, rejecting unknown keys and
values of the wrong type with a one-line :class:`ConfigError` naming the file, the key and what
was expected.  The same loader reads ``flight.yaml`` (:mod:`eyesky.io.flight`) and
``configs/*.yaml`` (the pipeline config below).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeVar, get_args, get_origin, get_type_hints

import yaml

from eyesky.errors import ConfigError

if TYPE_CHECKING:
    from eyesky.tracking.clustering import ClusterConfig
    from eyesky.tracking.tracklets import TrackletConfig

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
class TrackerConfig:
    """Which tracker ``eyesky run`` uses (``tnt``: :class:`TntConfig`), and the settings of the
    IoU tracker (:mod:`eyesky.tracking.iou`)."""

    method: Literal["tnt", "iou"] = "tnt"
    iou_threshold: float = 0.3
    max_age: int = 15
    min_hits: int = 3
    min_score: float = 0.1


@dataclass(frozen=True)
class TntConfig:
    """TNT's settings.  Defaults: the paper's where it gives one (IoU 0.3, Eq. 12 at 0.2);
    ``link_p0``, ``gate_*`` and ``max_passes`` checked on MDMT training sequences (26-2, 48-2,
    52-1, 61-2, 71-1), ``max_gap`` on the simulated flights' 1.5 s occlusions; the appearance
    weights are a guess, not tuned (MDMT has no images).

    Tracklets: ``iou_threshold`` (paper 0.3), ``ambiguity``, ``max_hist_distance``,
    ``min_score`` (see :class:`TrackletConfig`).  Edges: ``max_gap`` [frames], ``gate_base``,
    ``gate_rate`` (see :class:`ClusterConfig`), ``link_p0`` (TrackletNet probability at which
    an edge is cost-neutral), ``lam`` (weight of non-consecutive pairs in a cluster),
    ``max_passes`` (local-search sweeps; 0: the exact chain cover alone),
    ``max_per_tracklet`` (edges per tracklet, see :class:`ClusterConfig`).
    Tracks: ``min_length`` (detections; fewer: dropped), ``min_mean_score`` (lower: dropped),
    ``interpolate`` (fill gaps), ``low_score`` / ``smooth_k`` (Eq. 12).  Cues:
    ``appearance_weight``, ``appearance_ref``, ``world_max_speed`` [m/s], ``fps``,
    ``world_penalty``.  Online: ``window``, ``lag``, ``step`` [frames].  ``weights``:
    TrackletNet state_dict (None: the shipped one).
    """

    iou_threshold: float = 0.3
    ambiguity: float = 0.1
    max_hist_distance: float = 0.45
    min_score: float = 0.1
    max_gap: int = 60
    gate_base: float = 1.5
    gate_rate: float = 0.2
    link_p0: float = 0.5
    lam: float = 0.3
    max_passes: int = 2
    max_per_tracklet: int = 0
    min_length: int = 5
    min_mean_score: float = 0.3
    interpolate: bool = True
    low_score: float = 0.2
    smooth_k: int = 5
    appearance_weight: float = 4.0
    appearance_ref: float = 0.3
    world_max_speed: float = 15.0
    fps: float = 30.0
    world_penalty: float = 20.0
    window: int = 96
    lag: int = 32
    step: int = 16
    weights: str | None = None

    def __post_init__(self) -> None:
        if self.lag < 0 or self.step < 1 or self.lag + self.step > self.window:
            raise ValueError(
                f"TntConfig needs lag >= 0, step >= 1, lag + step <= window; got lag={self.lag}, "
                f"step={self.step}, window={self.window}"
            )

    @property
    def tracklets(self) -> TrackletConfig:
        from eyesky.tracking.tracklets import TrackletConfig

        return TrackletConfig(
            self.iou_threshold, self.ambiguity, self.max_hist_distance, self.min_score
        )

    @property
    def cluster(self) -> ClusterConfig:
        from eyesky.tracking.clustering import ClusterConfig

        return ClusterConfig(
            self.max_gap,
            self.gate_base,
            self.gate_rate,
            self.link_p0,
            self.lam,
            self.max_passes,
            self.max_per_tracklet,
        )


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
class EstimatorConfig:
    """The joint estimator (:mod:`eyesky.backend.estimator`): noise models and the window."""

    lag_s: float = 3.0
    marginalize_every_s: float = 1.0
    keyframe_interval_s: float = 0.1
    sigma_baro: float = 0.2
    sigma_baro_bias: float = 0.3
    baro_bias_rate: float = 0.05
    sigma_tilt_deg: float = 0.5
    sigma_yaw_deg: float = 5.0
    gps_sigma_horizontal: float = 2.5
    gps_sigma_vertical: float = 5.0
    telemetry_delta_rot: float = 0.01
    telemetry_delta_trans: float = 0.1
    telemetry_delta_vertical: float = 0.3
    vo_gate_m: float = 1.0
    vo_gate_rel: float = 0.5
    vo_gate_deg: float = 3.0
    drone_max_speed: float = 15.0
    drone_max_turn_rate: float = 1.5
    footpoint_sigma_px: float = 2.0
    footpoint_sigma_box: float = 0.03
    footpoint_robust_k: float = 2.0
    on_ground_sigma: float = 0.1
    ground_sigma_normal: float = 0.02
    ground_sigma_height: float = 0.1
    ground_robust_k: float = 2.0
    ground_max_tilt_deg: float = 20.0
    ground_gate_deg: float = 5.0
    ground_gate_m: float = 0.5
    ground_gate_rel: float = 0.03
    gauge_sigma_heading: float = 0.01
    gauge_sigma_along: float = 0.1
    home_ground_sigma_tilt_deg: float = 0.05
    home_ground_sigma_height: float = 0.05
    birth_velocity_sigma: float = 5.0
    max_link_gap_s: float = 2.0
    vertical_q: float = 1.0
    link_gate_m: float = 2.0
    link_gate_range: float = 0.05
    relinearize_threshold: float = 0.1
    relinearize_skip: int = 1
    partial_relinearization: bool = True
    factorization: Literal["QR", "CHOLESKY"] = "CHOLESKY"
    reuse_factor_slots: bool = True
    covariances: bool = True
    covariance_every_s: float = 0.5


@dataclass(frozen=True)
class OutputConfig:
    summary_every: int = 30


@dataclass(frozen=True)
class FrontendConfig:
    """The image frontend (:mod:`eyesky.frontend`): visual odometry and ground planes.

    The few settings a user tunes; the rest are the modules' own defaults
    (:class:`eyesky.frontend.vo.VoConfig`, :class:`eyesky.frontend.ground.GroundConfig`).
    """

    vo: bool = True
    vo_max_features: int = 250
    ground: bool = True
    ground_every: int = 5
    ground_window: int = 30


@dataclass(frozen=True)
class PipelineConfig:
    """Everything ``eyesky run`` needs beyond the flight itself."""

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
