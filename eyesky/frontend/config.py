"""The image frontend's settings: one frozen dataclass per component, nested in
:class:`FrontendConfig` (``frontend:`` in ``configs/default.yaml``).

Dependency-free on purpose (no numpy, cv2): :mod:`eyesky.config` composes these into the
pipeline config without importing the image code, and :mod:`eyesky.frontend.vo`,
:mod:`~eyesky.frontend.depth` and :mod:`~eyesky.frontend.ground` import their config from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from eyesky._validate import at_least, fraction, in_range, non_negative, positive

__all__ = ["DepthConfig", "FrontendConfig", "GroundConfig", "SemiDenseConfig", "VoConfig"]


@dataclass(frozen=True)
class VoConfig:
    """Visual odometry settings (:mod:`eyesky.frontend.vo`; pixels at full resolution unless
    stated).  ``enabled``: ``eyesky run`` runs the VO (the odometry itself ignores it)."""

    enabled: bool = True
    pyramid_levels: int = 5  # levels built (0 = full resolution)
    align_max_level: int = 4  # sparse image alignment starts here (coarsest) ...
    align_min_level: int = 1  # ... and stops here (SVO stops at level 2 on 752×480)
    align_max_iter: int = 30  # Gauss–Newton iterations per level
    patch_size: int = 4  # square patch side for the photometric error [px]
    huber_k: float = 1.345  # Huber threshold in robust σ (MAD) of the photometric residual
    align_velocity_sigma: float = 0.005  # σ of the translation's change per frame [m] (prior)
    refine_velocity_sigma: float = 0.005  # the same prior in pose refinement [m per px]
    max_features: int = 250  # map points + seeds kept at most
    grid_cell: int = 32  # one new corner per free cell of this size [px]
    fast_threshold: int = 12  # cv2.FastFeatureDetector threshold [grey levels]
    lk_window: int = 15  # Lucas–Kanade window side [px]
    lk_levels: int = 2  # LK pyramid levels for feature alignment
    lk_max_shift: float = 4.0  # feature alignment may move a feature this far from its prediction
    reproj_outlier_px: float = 3.0  # map points further than this after refinement are dropped
    refine_iter: int = 8  # pose refinement Gauss–Newton iterations
    px_sigma: float = 1.0  # pixel noise for covariances and depth filters [px]
    cov_inflation: float = 0.15  # × this: LK is ~0.2 px on the simulated flights (calibrated)
    min_tracked: int = 25  # fewer inliers than this: tracking lost
    max_photometric: float = 40.0  # mean |residual| [grey levels] above this: tracking lost
    kf_translation_ratio: float = 0.08  # new keyframe after this fraction of the median depth
    kf_min_tracked: int = 120  # new keyframe when fewer map points are tracked
    seed_convergence: float = 200.0  # seed converged when σ_ρ < ρ_range / this (SVO)
    seed_max_age: int = 60  # frames a seed may live without converging
    # Median corner shift to attempt the two-view init, as an angle (shift / focal length):
    # 25 px at 960 px wide (f 626 px); a pixel threshold never fired at 480 px on a 25 m flight.
    init_min_parallax_deg: float = 2.3
    init_min_inliers: int = 60  # essential-matrix inliers needed
    # Restart the initialisation after this many frames.  Flying forward over far ground the
    # corners near the focus of expansion barely move: on the ramp test bed (25 m up, ground
    # 40-120 m ahead, 2 m/s) the median shift reaches 2.3 deg after ~95 frames; at 90 the
    # tracks were thrown away each time and the VO started at frame ~265 of 300.
    init_max_frames: int = 150
    init_max_rotation_dev_deg: float = 3.0  # two-view rotation must agree with the attitude's
    scale_window: int = 8  # keyframes in the barometric scale check
    scale_tolerance: float = 0.005  # rescale when the median ratio is off by more
    # Fraction of the scale error corrected at once; 0 = off (default): over raised terrain
    # (the grass scene's plateau) the map's ground is not the barometer's zero and the
    # correction drove the scale 14 % off, where the initial estimate was 2 % off.
    scale_gain: float = 0.0

    def __post_init__(self) -> None:
        at_least(self, "pyramid_levels", 1, 12)
        at_least(self, "align_max_level", 0)
        at_least(self, "align_min_level", 0)
        if self.align_min_level > self.align_max_level:
            raise ValueError(
                f"align_min_level ({self.align_min_level}) must be <= align_max_level "
                f"({self.align_max_level})"
            )
        for name in ("align_max_iter", "patch_size", "max_features", "grid_cell", "refine_iter"):
            at_least(self, name, 1)
        at_least(self, "fast_threshold", 0, 255)
        at_least(self, "lk_window", 3)  # OpenCV's LK needs a window larger than 2 px
        at_least(self, "lk_levels", 0, 10)
        at_least(self, "min_tracked", 3)  # a pose needs three points
        at_least(self, "kf_min_tracked", 0)
        at_least(self, "seed_max_age", 1)
        at_least(self, "init_min_inliers", 5)  # the five-point essential matrix
        at_least(self, "init_max_frames", 1)
        at_least(self, "scale_window", 1)
        positive(
            self,
            "huber_k",
            "align_velocity_sigma",
            "refine_velocity_sigma",
            "lk_max_shift",
            "reproj_outlier_px",
            "px_sigma",
            "cov_inflation",
            "max_photometric",
            "kf_translation_ratio",
            "seed_convergence",
            "init_max_rotation_dev_deg",
        )
        non_negative(self, "init_min_parallax_deg", "scale_tolerance")
        fraction(self, "scale_gain")


@dataclass(frozen=True)
class DepthConfig:
    """Depth search settings (:mod:`eyesky.frontend.depth`)."""

    patch: int = 7  # ZNCC patch side [px]
    n_samples: int = 64  # inverse-depth samples along the epipolar segment
    depth_min: float = 2.0  # search range [m]
    depth_max: float = 150.0
    zncc_min: float = 0.7  # a measurement needs at least this score
    min_texture: float = 2.0  # reference patches with a grey-level std below this are untextured
    min_parallax_px: float = 3.0  # frames whose search segment is shorter are skipped
    px_sigma: float = 1.0  # pixel noise of a measurement along the epipolar line [px]
    converge_ratio: float = 50.0  # a depth is accepted when σ_ρ < ρ_range / this ...
    min_measurements: int = 2  # ... and at least this many frames measured it
    propagation_passes: int = 2

    def __post_init__(self) -> None:
        at_least(self, "patch", 2)  # one pixel has no ZNCC
        at_least(self, "n_samples", 2)
        at_least(self, "min_measurements", 1)
        at_least(self, "propagation_passes", 0)
        positive(self, "depth_min", "px_sigma", "converge_ratio")
        if not self.depth_max > self.depth_min:
            raise ValueError(f"depth_max ({self.depth_max}) must be > depth_min ({self.depth_min})")
        positive(self, "depth_max")  # finite
        in_range(self, "zncc_min", -1.0, 1.0)
        non_negative(self, "min_texture", "min_parallax_px")


@dataclass(frozen=True)
class SemiDenseConfig:
    """Semi-dense ground depth over the whole image (:mod:`eyesky.frontend.ground`, paper
    Sec. 3.3): ZNCC epipolar search on a sparse grid of pixels, object boxes masked out, so
    ground cells far from the boxes and the drone get planes too.  The points of a cell are
    kept ``keep_frames`` frames (the terrain does not move) and fitted with the cell's other
    points (robust plane, covariance from the inliers' scatter, the same floors)."""

    enabled: bool = False
    every: int = 10  # search depth every this many frames (amortises the cost)
    # Rows, columns of pixels: columns even across the image, rows even in distance along the
    # ground (a far cell is a few pixels tall).
    grid: tuple[int, int] = (16, 24)
    # Earlier frames each depth is searched in: far ground needs baselines of metres, and the
    # simulated drones fly 2 m/s.
    offsets: tuple[int, ...] = (15, 30, 45, 60, 90)
    # Depths are searched only where the ray meets the band of heights ±height_band_m about
    # the take-off ground (z = 0), not over depth_min..depth_max: a shorter segment, fewer
    # samples, fewer ambiguous matches.
    height_band_m: float = 10.0
    box_margin: float = 0.25  # boxes are grown by this fraction of their size each side
    max_rel_sigma: float = 0.15  # depths with σ_d / d above this are not used
    # The depth filter's convergence (σ_ρ < ρ_hi / this): the band is narrow, so ρ_hi is no
    # outlier range as 1/depth_min is; max_rel_sigma decides which depths are kept.
    converge_ratio: float = 10.0
    # A cell holding semi-dense points takes plane inliers within this fraction of the
    # points' median depth (at least GroundConfig's); 0.01 kept tilted planes on the flat field.
    ransac_rel_threshold: float = 0.005
    # ... and needs this many points (at least GroundConfig's min_points): a 12 m cell from
    # 39 points tilted 3.4° on the simulated flat field (0.7 m at its corner).
    min_points: int = 50
    # A cell short of 2 · min_points is fitted with the semi-dense points of the cells within
    # this many cells (1: a local plane 3 cells wide centred on it); 0: its own points only.
    neighbours: int = 0
    keep_frames: int = 90  # frames a cell keeps its semi-dense points
    # Emit a plane observation for every cell with a plane (all) or only for cells under
    # this frame's boxes (boxes); the planes of all cells still steer the ray casting.
    observe_all: bool = False

    def __post_init__(self) -> None:
        at_least(self, "every", 1)
        at_least(self, "keep_frames", 1)
        at_least(self, "min_points", 3)
        at_least(self, "neighbours", 0)
        if len(self.grid) != 2 or any(isinstance(g, bool) or g < 1 for g in self.grid):
            raise ValueError(f"grid must be two counts >= 1 (rows, columns), got {self.grid}")
        if not self.offsets or any(isinstance(o, bool) or o < 1 for o in self.offsets):
            raise ValueError(f"offsets must be a non-empty list of frames >= 1, got {self.offsets}")
        positive(self, "height_band_m", "max_rel_sigma", "converge_ratio")
        non_negative(self, "box_margin", "ransac_rel_threshold")


@dataclass(frozen=True)
class GroundConfig:
    """Ground-plane estimation settings (:mod:`eyesky.frontend.ground`).  ``enabled``:
    ``eyesky run`` estimates ground planes (needs the VO; the estimator ignores it)."""

    enabled: bool = True
    window: int = 30  # frames kept for depth (the paper's N)
    offsets: tuple[int, ...] = (6, 12, 18, 24, 30)  # earlier frames each depth is searched in
    every: int = 5  # estimate planes every this many frames (depth is the costly part)
    grid: tuple[int, int] = (3, 6)  # rows, columns of pixels sampled in each ground patch
    min_patch_px: float = 4.0  # patches thinner than this [px] are skipped
    cell_m: float = 12.0  # region cell side [m]
    # Planes also from the VO's converged map points over the whole image (object boxes
    # masked out), for every cell they cover, not only the patches under the boxes.  Off: at
    # 480x270 the map holds ~120 points over ~40 cells, 6-15 inliers a cell, and no plane
    # passed min_points on the ramp flight (same result, more time); it needs denser depth.
    map_points: bool = False
    # A box's cell: its footpoint ray cast onto the planes fitted so far, not only z = 0.
    ray_cast: bool = True
    ransac_threshold: float = 0.10  # plane inlier distance [m], at least ...
    ransac_rel_threshold: float = 0.005  # ... this fraction of the points' median depth
    max_rel_sigma: float = 0.04  # depths with σ_d / d above this are not used
    max_height_dev_rel: float = 0.15  # planes standing higher or lower than the take-off
    max_height_dev_m: float = 2.0  # ground by rel · max(camera z, distance) + m are rejected
    ransac_iters: int = 150
    min_points: int = 25  # points a region needs for a plane
    min_extent_m: float = 2.0  # the inliers must spread this far (both directions) [m]
    max_tilt_deg: float = 35.0  # planes steeper than this (w.r.t. up) are rejected
    max_range: float = 120.0  # footpoints further than this [m] are ignored
    sigma_normal_floor: float = 0.02  # covariance floors [rad], [m]: the fit's own σ is ~5×
    # too small (neighbouring depths share errors), these match the simulated errors
    # Height: the fit's scatter says centimetres, but with VO poses the plane heights are off
    # by 0.2-0.8 m (median; benchmarks/frontend.py), and a too-confident height drags the
    # camera sideways along a slope (sin(slope) m of height per metre): on six simulated
    # flights 0.3 m lowered the camera and object errors of every one (issue 3/4 notes).
    sigma_height_floor: float = 0.3
    seed: int = 0
    depth: DepthConfig = field(default_factory=DepthConfig)
    semidense: SemiDenseConfig = field(default_factory=SemiDenseConfig)

    def __post_init__(self) -> None:
        for name in ("window", "every", "ransac_iters"):
            at_least(self, name, 1)  # every: 0 divides by zero
        at_least(self, "min_points", 3)  # a plane needs three points
        at_least(self, "seed", 0)
        if not self.offsets or any(isinstance(o, bool) or o < 1 for o in self.offsets):
            raise ValueError(f"offsets must be a non-empty list of frames >= 1, got {self.offsets}")
        if len(self.grid) != 2 or any(isinstance(g, bool) or g < 1 for g in self.grid):
            raise ValueError(f"grid must be two counts >= 1 (rows, columns), got {self.grid}")
        positive(
            self,
            "cell_m",
            "ransac_threshold",
            "max_rel_sigma",
            "max_range",
            "sigma_normal_floor",
            "sigma_height_floor",
        )
        non_negative(
            self,
            "min_patch_px",
            "ransac_rel_threshold",
            "max_height_dev_rel",
            "max_height_dev_m",
            "min_extent_m",
        )
        in_range(self, "max_tilt_deg", 0.0, 90.0)


@dataclass(frozen=True)
class FrontendConfig:
    """The image frontend (:mod:`eyesky.frontend`): visual odometry and ground planes."""

    vo: VoConfig = field(default_factory=VoConfig)
    ground: GroundConfig = field(default_factory=GroundConfig)
