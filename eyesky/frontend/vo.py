"""Semi-direct monocular visual odometry after SVO (Forster et al. 2014), in numpy + OpenCV.

Per frame (paper Sec. 3.2):

1. **Sparse image alignment** (SVO Eq. 1 / the paper's Eq. 1): the pose ``cur_T_prev`` that
   minimises the photometric error of 4×4 patches around the previous frame's features of known
   depth, ``Σ_i Σ_patch ρ_huber(I_cur(π(T · p_i) + o) − I_prev(u_i + o))``, by inverse-
   compositional Gauss–Newton over SE(3) (patch Jacobians precomputed once per pyramid level),
   coarse to fine, Huber weights with a MAD scale.  A patch is shifted in the image rather than
   warped (SVO's approximation: small inter-frame motion).
2. **Feature alignment**: each feature's 2D position refined by pyramidal Lucas–Kanade
   (``cv2.calcOpticalFlowPyrLK``) started at its projection under the aligned pose.
3. **Pose refinement**: Gauss–Newton with Huber weights on the reprojection error of the map
   points [px]; its inverse Hessian (times the pixel variance) is the reported covariance.
4. **Keyframes** when the camera moved ``kf_translation_ratio`` of the median scene depth or too
   few features remain; new FAST corners (one per free grid cell) start **depth filters**
   (:mod:`eyesky.frontend._depthfilter`, Gaussian × uniform inlier model, Vogiatzis &
   Hernández 2011) that are tracked by LK and updated with the triangulated depth every frame;
   a converged seed becomes a map point.

**Initialisation**: FAST corners tracked by LK until their median disparity passes
``init_min_parallax_deg`` (shift over focal length, the shift the logged attitude's turn
explains taken off: a pure rotation triangulates nothing); then the essential matrix
(``cv2.findEssentialMat`` + ``recoverPose``),
triangulation, and the **metric scale from the barometer**: the camera's height above the
robust (RANSAC) plane through the triangulated points equals the barometric height (the take-off
ground is the barometer's zero).  The logged attitude ``world_R_cam`` of the first frame fixes
the world orientation (ENU); the first camera centre is ``(0, 0, baro_alt)`` in the VO's world.
Of the essential-matrix solutions only those whose rotation agrees with the attitude's are
kept (over a plane the mirrored homography decomposition often has more inliers).

**Motion prior**: constant velocity in translation (σ ``align_velocity_sigma`` per frame) and
no rotation, in both the alignment and the refinement.  Over near-planar ground a rotation
about the image x axis and a translation along y look alike (a condition number ~10⁴); without
the prior the estimate slid along that valley and diverged within ~40 frames.

**Failure**: too few inliers or a high photometric residual mark the frame ``VoStatus.LOST``
(``relative=None``: the backend bridges the gap with telemetry) and re-initialise from it.
Nothing here raises on a bad image; ``ValueError`` only for a wrong shape or dtype.

Deviations from SVO: features are tracked frame to frame (no reprojection of the whole map
into new frames, no local bundle adjustment), and seeds are matched by LK instead of an
epipolar search (the ground module does the epipolar ZNCC search).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from enum import StrEnum

import cv2
import numpy as np

from eyesky.frames import make_T
from eyesky.frontend._depthfilter import Seeds, inverse_depth_tau2
from eyesky.frontend._geometry import (
    inv_T,
    rotation_angle_deg,
    se3_exp,
    skew,
    transform,
    triangulate_depth,
)
from eyesky.frontend._image import patch_offsets, sample
from eyesky.frontend._plane import fit_plane
from eyesky.frontend.config import VoConfig
from eyesky.records import Array, Camera, RelativePose

logger = logging.getLogger(__name__)

__all__ = [
    "VisualOdometry",
    "VoConfig",
    "VoFrame",
    "VoStatus",
    "detect_features",
    "match_sift",
    "refine_matches",
    "refine_pose",
    "sparse_image_alignment",
    "to_gray",
]


class VoStatus(StrEnum):
    """What the VO did with a frame (a ``str``: ``VoStatus.LOST == "lost"``).

    ``INIT``: initialising (no pose yet, or a map seeded here); ``OK``: tracked;
    ``LOST``: tracking failed on this frame, the VO re-initialises from the next.
    """

    INIT = "init"
    OK = "ok"
    LOST = "lost"


@dataclass
class _InitTracks:
    """A two-view initialisation in progress: the first frame's corners tracked by LK.

    ``uv0``, ``uv_prev``, ``uv``: (N, 2) the surviving corners in the first, the previous and
    the last frame [px]; ``gray``: the last image; ``world_R_cam0``: (3, 3) the first frame's
    attitude (None without one); ``baro0``: its barometric height [m] (None without one);
    ``frames``: frames tracked since the first.
    """

    uv0: Array
    uv_prev: Array
    uv: Array
    gray: np.ndarray
    world_R_cam0: Array | None
    baro0: float | None
    frames: int = 0


@dataclass(frozen=True)
class VoFrame:
    """The VO result for one frame.

    ``relative``: the previous frame -> this frame (``prev_T_cur``, optical frames) with its
    covariance, or None while initialising or when lost.  ``status``: a :class:`VoStatus`.
    ``keyframe``: a keyframe was made here.  ``n_tracked``: inlier map points
    (or init tracks).  ``world_T_cam``: (4, 4) the VO's own pose in its world (ENU axes from
    the first attitude, metric scale from the barometer), None until initialised.
    ``photometric``: mean |residual| of the sparse image alignment [grey levels] (NaN if none).
    """

    relative: RelativePose | None
    status: VoStatus
    keyframe: bool
    n_tracked: int
    world_T_cam: Array | None
    photometric: float = math.nan


def to_gray(image: np.ndarray) -> np.ndarray:
    """uint8 grey (H, W) or BGR (H, W, 3) -> uint8 grey (H, W); ValueError otherwise."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise ValueError(
            f"image must be a uint8 numpy array, got {getattr(image, 'dtype', type(image))}"
        )
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    raise ValueError(f"image must be (H, W) grey or (H, W, 3) BGR, got shape {image.shape}")


def _pyramid(gray: np.ndarray, levels: int) -> list[np.ndarray]:
    """float32 pyramid; level L pixel x_L = x_0 / 2^L (cv2.pyrDown keeps even samples)."""
    pyr = [gray.astype(np.float32)]
    for _ in range(1, levels):
        if min(pyr[-1].shape) < 16:
            break
        pyr.append(cv2.pyrDown(pyr[-1]))
    return pyr


def detect_features(
    gray: np.ndarray,
    cell: int,
    threshold: int,
    max_new: int,
    occupied_uv: Array | None = None,
    border: int = 8,
) -> Array:
    """FAST corners, the strongest one per free grid cell -> (N, 2) pixels (strongest first).

    ``occupied_uv``: (M, 2) pixels whose cells are already taken.
    """
    h, w = gray.shape
    fast = cv2.FastFeatureDetector_create(threshold=int(threshold), nonmaxSuppression=True)
    kps = fast.detect(gray, None)
    if not kps:
        return np.zeros((0, 2))
    uv = np.array([k.pt for k in kps], float)
    resp = np.array([k.response for k in kps], float)
    ok = (uv[:, 0] >= border) & (uv[:, 0] < w - border) & (uv[:, 1] >= border)
    ok &= uv[:, 1] < h - border
    uv, resp = uv[ok], resp[ok]
    ncx = w // cell + 1
    cid = (uv[:, 1] // cell).astype(int) * ncx + (uv[:, 0] // cell).astype(int)
    order = np.argsort(-resp, kind="stable")
    uv, cid = uv[order], cid[order]
    _, first = np.unique(cid, return_index=True)
    keep = np.zeros(len(uv), bool)
    keep[first] = True
    if occupied_uv is not None and len(occupied_uv):
        occ = occupied_uv[np.all(np.isfinite(occupied_uv), axis=1)]
        occ_id = (occ[:, 1] // cell).astype(int) * ncx + (occ[:, 0] // cell).astype(int)
        keep &= ~np.isin(cid, occ_id)
    return uv[keep][: max(int(max_new), 0)]


def match_sift(
    gray0: np.ndarray, gray1: np.ndarray, ratio: float = 0.75, max_features: int = 4000
) -> tuple[Array, Array]:
    """SIFT matches between two grey images, Lowe's ratio test -> (uv0 (N, 2), uv1 (N, 2)).

    For wide-baseline pairs (re-initialisation, relocalisation) where LK cannot track.
    """
    sift = cv2.SIFT_create(nfeatures=int(max_features))
    k0, d0 = sift.detectAndCompute(to_gray(gray0), None)
    k1, d1 = sift.detectAndCompute(to_gray(gray1), None)
    if d0 is None or d1 is None or len(k0) < 2 or len(k1) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d0, d1, k=2)
    good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    uv0 = np.array([k0[m.queryIdx].pt for m in good], float).reshape(-1, 2)
    uv1 = np.array([k1[m.trainIdx].pt for m in good], float).reshape(-1, 2)
    return uv0, uv1


def refine_matches(
    gray0: np.ndarray,
    gray1: np.ndarray,
    uv0: Array,
    uv1_guess: Array,
    window: int = 21,
    levels: int = 2,
) -> tuple[Array, Array]:
    """Feature alignment: LK refinement of predicted positions ``uv1_guess`` of ``uv0``.

    Returns the refined pixels (N, 2) and a mask (N,) of features LK converged on.
    """
    if len(uv0) == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    g0, g1 = to_gray(gray0), to_gray(gray1)
    nxt, status, _ = cv2.calcOpticalFlowPyrLK(
        g0,
        g1,
        np.asarray(uv0, np.float32).reshape(-1, 1, 2),
        np.asarray(uv1_guess, np.float32).reshape(-1, 1, 2).copy(),
        winSize=(window, window),
        maxLevel=levels,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    uv = nxt.reshape(-1, 2).astype(float)
    h, w = g1.shape
    ok = (status.ravel() == 1) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0)
    return uv, ok & (uv[:, 1] < h)


def _proj_jac(p: Array, fx: float, fy: float) -> Array:
    """(N, 3) camera points -> (N, 2, 6): d(pixel)/d(ξ) for ``p ← Exp(ξ) · p``, ξ = [ω; v]."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    iz = 1.0 / z
    dpi = np.zeros((len(p), 2, 3))
    dpi[:, 0, 0] = fx * iz
    dpi[:, 0, 2] = -fx * x * iz * iz
    dpi[:, 1, 1] = fy * iz
    dpi[:, 1, 2] = -fy * y * iz * iz
    dp = np.concatenate([-skew(p), np.broadcast_to(np.eye(3), (len(p), 3, 3))], axis=2)
    return dpi @ dp


def sparse_image_alignment(
    ref_pyr: list[np.ndarray],
    cur_pyr: list[np.ndarray],
    ref_uv: Array,
    ref_p: Array,
    cur_T_ref: Array,
    camera: Camera,
    config: VoConfig,
    prior_t: Array | None = None,
    prior_sigma: float = math.inf,
) -> tuple[Array, float, int]:
    """Minimise the patch photometric error over ``cur_T_ref`` (SVO Eq. 1), coarse to fine.

    ``ref_pyr`` / ``cur_pyr``: float32 pyramids; ``ref_uv``: (N, 2) feature pixels in the
    reference image; ``ref_p``: (N, 3) their points in the reference camera frame [m];
    ``cur_T_ref``: (4, 4) initial guess.  Inverse compositional: the Jacobian of each patch
    pixel, ``∇I_ref · ∂π(Exp(ξ)·p)/∂ξ``, is fixed per level; each step solves
    ``(JᵀWJ) δ = JᵀW r`` with ``r = I_cur(π(T p) + o) − I_ref(u + o)`` and updates
    ``T ← T · Exp(−δ)``; a step that raises the Huber cost is undone and ends the level.

    ``prior_t``: (3,) an optional prior on the translation of ``cur_T_ref`` [m] with σ
    ``prior_sigma`` [m] (in units of the robust photometric σ).  Over a nearly planar scene a
    small rotation and a translation across the view move the image alike; the photometric
    cost is then a flat valley in which Gauss–Newton stops anywhere.  Camera shake rotates
    fast but the airframe's velocity changes slowly, so a constant-velocity prior on the
    translation alone picks the right point of the valley and leaves rotation to the image.

    Returns the aligned ``cur_T_ref``, the mean |residual| at the finest level [grey levels]
    and the number of patches used there.
    """
    T = cur_T_ref.copy()
    offs = patch_offsets(config.patch_size)
    half = config.patch_size / 2.0 + 1.0
    top = min(config.align_max_level, len(ref_pyr) - 1, len(cur_pyr) - 1)
    bottom = min(config.align_min_level, top)
    mean_abs, n_used = math.nan, 0
    if len(ref_uv) == 0:
        return T, mean_abs, 0
    for level in range(top, bottom - 1, -1):
        s = 0.5**level
        I_r, I_c = ref_pyr[level], cur_pyr[level]
        h, w = I_c.shape
        u = ref_uv * s
        inside = (u[:, 0] >= half) & (u[:, 0] < w - half) & (u[:, 1] >= half)
        inside &= (u[:, 1] < I_r.shape[0] - half) & (ref_p[:, 2] > 0)
        if inside.sum() < 6:
            continue
        u, p = u[inside], ref_p[inside]
        px, py = u[:, :1] + offs[:, 0], u[:, 1:] + offs[:, 1]  # (N, P)
        ref_patch = sample(I_r, px, py)
        gx = 0.5 * (sample(I_r, px + 1, py) - sample(I_r, px - 1, py))
        gy = 0.5 * (sample(I_r, px, py + 1) - sample(I_r, px, py - 1))
        Ju = _proj_jac(p, camera.fx * s, camera.fy * s)  # (N, 2, 6)
        J = gx[..., None] * Ju[:, None, 0, :] + gy[..., None] * Ju[:, None, 1, :]  # (N, P, 6)
        J = J.reshape(-1, 6)
        k_huber = None
        prev_cost = math.inf
        T_prev = T
        for _ in range(config.align_max_iter):
            q = transform(T, p)
            ok = q[:, 2] > 1e-6
            uc = np.where(ok[:, None], camera.project(np.where(ok[:, None], q, 1.0)) * s, -1e3)
            ok &= (uc[:, 0] >= half) & (uc[:, 0] < w - half) & (uc[:, 1] >= half)
            ok &= uc[:, 1] < h - half
            if ok.sum() < 6:
                break
            cur_patch = sample(I_c, uc[:, :1] + offs[:, 0], uc[:, 1:] + offs[:, 1])
            r = cur_patch - ref_patch
            valid = np.repeat(ok, len(offs))
            rv = r.ravel()
            if k_huber is None:
                sig = 1.4826 * float(np.median(np.abs(rv[valid]))) + 1e-3
                k_huber = config.huber_k * max(sig, 0.5)
            a = np.abs(rv)
            wts = np.where(a <= k_huber, 1.0, k_huber / np.maximum(a, 1e-12)) * valid
            rho = np.where(a <= k_huber, 0.5 * a * a, k_huber * (a - 0.5 * k_huber))
            cost = float(np.sum(rho * valid))
            use_prior = prior_t is not None and math.isfinite(prior_sigma)
            if use_prior:
                lam = (k_huber / config.huber_k) ** 2 / prior_sigma**2
                cost += 0.5 * lam * float(np.sum((T[:3, 3] - prior_t) ** 2))
            cost /= max(valid.sum(), 1)
            if cost > prev_cost:
                T = T_prev  # undo the step that made it worse
                break
            prev_cost = cost
            mean_abs = float(np.mean(a[valid]))
            n_used = int(ok.sum())
            Jw = J * wts[:, None]
            H = Jw.T @ J
            g = Jw.T @ rv
            if use_prior:
                # ‖t(T·Exp(−δ)) − t0‖² with t(T·Exp(−δ)) ≈ t − R·v, weighted in photometric σ².
                H[3:, 3:] += lam * np.eye(3)
                g[3:] += lam * (T[:3, :3].T @ (T[:3, 3] - prior_t))
            try:
                delta = np.linalg.solve(H + 1e-9 * np.eye(6), g)
            except np.linalg.LinAlgError:
                break
            T_prev = T
            T = T @ inv_T(se3_exp(delta))
            if float(np.linalg.norm(delta)) < 1e-6:
                break
    return T, mean_abs, n_used


def refine_pose(
    world_p: Array,
    uv: Array,
    cam_T_world: Array,
    camera: Camera,
    iterations: int = 8,
    huber_px: float = 1.5,
    prior_centre: Array | None = None,
    prior_sigma: float = math.inf,
) -> tuple[Array, Array, Array]:
    """Gauss–Newton with Huber weights on the reprojection error [px] of known points.

    ``world_p``: (N, 3) [m]; ``uv``: (N, 2) measured pixels; ``cam_T_world``: initial guess.
    Perturbation ``cam_T_world ← Exp(ξ) · cam_T_world`` (ξ = [ω; v]), which equals a right
    perturbation of ``world_T_cam`` by ``−ξ``: the returned (6, 6) inverse Hessian ``(JᵀWJ)⁻¹``
    [per px²] is thus the covariance of ``world_T_cam`` (and of ``prev_T_cur`` with the previous
    pose held) in gtsam's tangent for unit pixel noise.

    ``prior_centre``: (3,) an optional prior on the camera centre ``world_p_cam`` [m] with σ
    ``prior_sigma`` in metres per pixel of reprojection error.  Over a planar scene a rotation
    about the image x axis and a translation along y are nearly the same motion (a condition
    number ~10⁴ here), and small map errors drive the estimate along that valley; the constant-
    velocity centre fixes it (``c(Exp(ξ)·T) ≈ c − Rᵀv``).  The returned inverse Hessian then
    includes the prior's information (without it the valley's σ is ~10× the actual error).

    Returns (pose, residual norms (N,) [px], inverse Hessian).
    """
    T = cam_T_world.copy()
    Hinv = np.eye(6) * 1e6
    res = np.full(len(uv), np.inf)
    for it in range(iterations + 1):
        q = transform(T, world_p)
        ok = q[:, 2] > 1e-6
        qq = np.where(ok[:, None], q, 1.0)
        e = camera.project(qq) - uv  # (N, 2)
        res = np.where(ok, np.linalg.norm(e, axis=1), np.inf)
        if ok.sum() < 4:
            break
        wts = np.where(res <= huber_px, 1.0, huber_px / np.maximum(res, 1e-12)) * ok
        wts = np.where(np.isfinite(wts), wts, 0.0)
        Jm = _proj_jac(qq, camera.fx, camera.fy)  # (N, 2, 6)
        H = np.einsum("n,nij,nik->jk", wts, Jm, Jm)
        g = np.einsum("n,nij,ni->j", wts, Jm, np.where(ok[:, None], e, 0.0))
        if prior_centre is not None and math.isfinite(prior_sigma):
            lam = 1.0 / prior_sigma**2
            R, t = T[:3, :3], T[:3, 3]
            H[3:, 3:] += lam * np.eye(3)
            g[3:] += lam * (-R @ (-R.T @ t - prior_centre))
        try:
            Hinv = np.linalg.inv(H + 1e-9 * np.eye(6))
        except np.linalg.LinAlgError:
            break
        if it == iterations:
            break
        delta = -Hinv @ g
        T = se3_exp(delta) @ T
        if float(np.linalg.norm(delta)) < 1e-8:
            break
    return T, res, Hinv


def _one_per_cell(uv: Array, cell: int, max_n: int) -> np.ndarray:
    """Mask (N,): the first point of each grid cell, at most ``max_n`` (spatially even)."""
    cid = (uv[:, 1] // cell).astype(int) * 100000 + (uv[:, 0] // cell).astype(int)
    _, first = np.unique(cid, return_index=True)
    out = np.zeros(len(uv), bool)
    out[np.sort(first)[:max_n]] = True
    return out


def _ground_height(h: Array, rel_window: float) -> float | None:
    """The densest height among (N,) heights below the camera: the ground's [same units].

    Counts the heights within ``± rel_window · median`` of each candidate and returns the
    median of the best window (ties: the lowest ground, i.e. the largest height).
    """
    h = h[np.isfinite(h) & (h > 0)]
    if len(h) < 10:
        return None
    w = rel_window * float(np.median(h))
    hs = np.sort(h)
    lo = np.searchsorted(hs, hs - w)
    hi = np.searchsorted(hs, hs + w, side="right")
    counts = hi - lo
    best = np.flatnonzero(counts == counts.max())[-1]
    return float(np.median(hs[lo[best] : hi[best]]))


@dataclass
class _Features:
    """Every tracked feature: map points (``is_point``) and seeds, each with a depth filter.

    ``uv``: (F, 2) pixels in the previous frame; ``f``: (F, 3) unit bearings in the reference
    keyframe ``kf`` (F,); ``filt``: inverse depth along ``f``; ``age``: frames since creation.
    Map points keep being filtered after they converged (a structure-only refinement that
    replaces SVO's local bundle adjustment).
    """

    uv: Array
    f: Array
    kf: np.ndarray
    filt: Seeds
    is_point: np.ndarray
    age: np.ndarray

    @classmethod
    def empty(cls) -> _Features:
        return cls(
            np.zeros((0, 2)),
            np.zeros((0, 3)),
            np.zeros(0, int),
            Seeds.new(np.zeros(0), np.zeros(0)),
            np.zeros(0, bool),
            np.zeros(0, int),
        )

    def __len__(self) -> int:
        return len(self.uv)

    def select(self, keep: np.ndarray) -> _Features:
        return _Features(
            self.uv[keep],
            self.f[keep],
            self.kf[keep],
            self.filt.select(keep),
            self.is_point[keep],
            self.age[keep],
        )

    def concat(self, other: _Features) -> _Features:
        return _Features(
            np.r_[self.uv, other.uv],
            np.r_[self.f, other.f],
            np.r_[self.kf, other.kf],
            Seeds.concat(self.filt, other.filt),
            np.r_[self.is_point, other.is_point],
            np.r_[self.age, other.age],
        )


class VisualOdometry:
    """Semi-direct monocular VO: ``track(image, time, world_R_cam, baro_alt) -> VoFrame``.

    Images are undistorted on entry (``camera.distortion``); ``self.camera`` is the pinhole.

    Usage::

        vo = VisualOdometry(camera)
        for k, frame in enumerate(frames):
            out = vo.track(frame.image, frame.time, world_R_cam=R[k], baro_alt=baro[k])
            if out.relative is not None:
                ...  # a VO factor between frame k-1 and k
    """

    def __init__(self, camera: Camera, config: VoConfig | None = None) -> None:
        self.config = config or VoConfig()
        # Lens distortion is removed from the image once, so that all geometry is pinhole.
        self._undistort = None
        if camera.has_distortion:
            self._undistort = cv2.initUndistortRectifyMap(
                camera.K,
                np.array(camera.distortion),
                None,
                camera.K,
                (camera.width, camera.height),
                cv2.CV_16SC2,
            )
            camera = dataclasses.replace(camera, distortion=(0.0,) * 5)
        self.camera = camera
        self._rng = np.random.default_rng(0)
        self._px_angle = 2.0 * math.atan(1.0 / (2.0 * camera.fx)) * self.config.px_sigma
        self._last_world_p: Array | None = None  # last known camera centre (for re-init)
        self.n_align_fallbacks = 0  # frames where feature alignment restarted from the prior
        self.scale_corrections: list[float] = []  # factors applied by the scale correction
        self._reset()

    # --- state ------------------------------------------------------------------------------

    def _reset(self) -> None:
        self.state = VoStatus.INIT  # INIT until a map exists, then OK
        self._init: _InitTracks | None = None
        self._feat = _Features.empty()
        self._kf_poses: list[Array] = []
        self._prev_gray: np.ndarray | None = None
        self._prev_pyr: list[np.ndarray] = []
        self._prev_T: Array | None = None  # world_T_cam of the previous frame
        self._velocity = np.eye(4)  # prev_T_cur of the last step (constant-velocity prior)
        self._has_velocity = False
        self._skipped = 0  # frames skipped since the previous one (skip): the next step spans them
        self._scale_ratios: list[float] = []
        self._init_R0: Array | None = None  # the attitude that fixed the world axes

    def _world(self, feat: _Features) -> Array:
        """(F, 3) world positions of features at their filters' mean depth [m]."""
        out = np.zeros((len(feat), 3))
        for k in np.unique(feat.kf):
            m = feat.kf == k
            out[m] = transform(self._kf_poses[k], feat.f[m] / feat.filt.mu[m, None])
        return out

    @property
    def map_points(self) -> Array:
        """(M, 3) the current map points in the VO's world [m]."""
        return self._world(self._feat.select(self._feat.is_point))

    def _check(self, image: np.ndarray) -> np.ndarray:
        gray = to_gray(image)
        if gray.shape != (self.camera.height, self.camera.width):
            raise ValueError(
                f"image is {gray.shape[1]}×{gray.shape[0]}, camera is "
                f"{self.camera.width}×{self.camera.height}"
            )
        if self._undistort is not None:
            gray = cv2.remap(gray, *self._undistort, cv2.INTER_LINEAR)
        return gray

    # --- public -----------------------------------------------------------------------------

    def seed_map(
        self, image: np.ndarray, depth: float | np.ndarray, world_T_cam: Array | None = None
    ) -> VoFrame:
        """Start tracking from a known depth instead of two-view initialisation.

        ``depth``: a scalar (every feature at that depth along the optical axis [m]) or an
        (H, W) depth map [m] (NaN/≤0 where unknown); ``world_T_cam``: the pose of this frame
        (default identity).  Useful with a ground-plane prior, and for tests with known scale.
        """
        gray = self._check(image)
        self._reset()
        T = np.eye(4) if world_T_cam is None else np.asarray(world_T_cam, float)
        c = self.config
        uv = detect_features(gray, c.grid_cell, c.fast_threshold, c.max_features)
        if np.ndim(depth) == 0:
            z = np.full(len(uv), float(depth))
        else:
            d = np.asarray(depth, float)
            if d.shape != gray.shape:
                raise ValueError(f"depth map must be {gray.shape}, got {d.shape}")
            z = d[uv[:, 1].astype(int), uv[:, 0].astype(int)]
        ok = np.isfinite(z) & (z > 0)
        uv, z = uv[ok], z[ok]
        f = self.camera.rays(uv)
        dist = z / f[:, 2]
        self._kf_poses = [T.copy()]
        filt = Seeds.new(dist, 0.5 * np.full(len(dist), dist.min() if len(dist) else 1.0))
        filt.sigma2 = (0.01 * filt.mu) ** 2  # a known depth: 1 % σ
        self._feat = _Features(
            uv, f, np.zeros(len(uv), int), filt, np.ones(len(uv), bool), np.zeros(len(uv), int)
        )
        self._start_tracking(gray, T)
        return VoFrame(None, VoStatus.INIT, True, len(uv), T.copy())

    def track(
        self,
        image: np.ndarray,
        time: float,
        world_R_cam: Array | None = None,
        baro_alt: float | None = None,
    ) -> VoFrame:
        """Process one frame (uint8 grey or BGR at the camera's size) -> :class:`VoFrame`.

        ``time``: video time [s]; ``world_R_cam``: (3, 3) attitude-derived orientation (fixes
        the world axes at initialisation); ``baro_alt``: barometric height [m] (fixes scale).
        """
        gray = self._check(image)
        if world_R_cam is not None:
            world_R_cam = np.asarray(world_R_cam, float).reshape(3, 3)
            if not np.all(np.isfinite(world_R_cam)):
                world_R_cam = None
        if baro_alt is not None and not math.isfinite(float(baro_alt)):
            baro_alt = None
        try:
            if self.state is VoStatus.INIT:
                return self._initialise(gray, world_R_cam, baro_alt)
            return self._track(gray, baro_alt)
        except (cv2.error, np.linalg.LinAlgError, ValueError, FloatingPointError) as e:
            # Never crash on an image: mark the gap and start again.
            logger.warning("VO failed on the frame at %.3f s (%s): re-initialising", time, e)
            self._lose()
            return VoFrame(None, VoStatus.LOST, False, 0, None)

    def skip(self) -> None:
        """Pass over a frame that brings no new image (a stalled camera's copy of the last
        one): the next :meth:`track` aligns against the last image tracked, its motion prior
        the constant velocity over every frame since, and its ``relative`` spans them all.
        While initialising, the frame is simply not seen."""
        if self.state is not VoStatus.INIT:
            self._skipped += 1

    # --- initialisation ---------------------------------------------------------------------

    def restart(self) -> None:
        """Forget the map and initialise again from the next frame (the last camera centre is
        kept as the new map's origin): after a stretch without baseline (a hover while
        turning) the map holds only the few points that stayed in view, and its seeds could
        not triangulate."""
        self._lose()

    def _lose(self) -> None:
        if self._prev_T is not None:
            self._last_world_p = self._prev_T[:3, 3].copy()
        self._reset()

    def _initialise(
        self, gray: np.ndarray, world_R_cam: Array | None, baro_alt: float | None
    ) -> VoFrame:
        c = self.config
        st = self._init
        if st is None:
            uv0 = detect_features(gray, c.grid_cell // 2, c.fast_threshold, 4 * c.max_features)
            self._init = _InitTracks(uv0, uv0.copy(), uv0.copy(), gray, world_R_cam, baro_alt)
            return VoFrame(None, VoStatus.INIT, False, len(uv0), None)
        st.frames += 1
        if len(st.uv) < c.init_min_inliers:
            self._init = None
            return self._initialise(gray, world_R_cam, baro_alt)
        nxt, status, _ = cv2.calcOpticalFlowPyrLK(
            st.gray,
            gray,
            st.uv.astype(np.float32).reshape(-1, 1, 2),
            None,
            winSize=(c.lk_window, c.lk_window),
            maxLevel=3,
        )
        nxt = nxt.reshape(-1, 2).astype(float)
        ok = status.ravel() == 1
        ok &= (nxt[:, 0] >= 0) & (nxt[:, 0] < gray.shape[1]) & (nxt[:, 1] >= 0)
        ok &= nxt[:, 1] < gray.shape[0]
        st.uv0, st.uv_prev, st.uv = st.uv0[ok], st.uv[ok], nxt[ok]
        st.gray = gray
        n = len(st.uv)
        if n < c.init_min_inliers or st.frames > c.init_max_frames:
            self._init = None
            return self._initialise(gray, world_R_cam, baro_alt)
        if self._parallax(st, world_R_cam) < math.radians(c.init_min_parallax_deg):
            return VoFrame(None, VoStatus.INIT, False, n, None)
        out = self._two_view(gray, world_R_cam, baro_alt)
        if out is None:
            return VoFrame(None, VoStatus.INIT, False, n, None)
        return out

    def _parallax(self, st: _InitTracks, world_R_cam: Array | None) -> float:
        """The init tracks' median shift since the first frame that translation made [rad].

        A turn shifts every corner too, but a turn alone triangulates nothing (the essential
        matrix of a pure rotation is degenerate: a hovering drone that yaws would start a map
        of noise): with both attitudes the shift a pure rotation ``cam1_R_cam0`` would give,
        ``π(R · K⁻¹ u0)``, is taken off first.  Without them, the raw shift (shift / focal
        length)."""
        cam = self.camera
        if st.world_R_cam0 is None or world_R_cam is None:
            return float(np.median(np.linalg.norm(st.uv - st.uv0, axis=1))) / cam.fx
        f1 = cam.rays(st.uv0) @ (world_R_cam.T @ st.world_R_cam0).T
        ahead = f1[:, 2] > 1e-3
        if not ahead.any():
            return 0.0
        rotated = cam.project(f1[ahead])
        return float(np.median(np.linalg.norm(st.uv[ahead] - rotated, axis=1))) / cam.fx

    def _two_view(
        self, gray: np.ndarray, world_R_cam: Array | None, baro_alt: float | None
    ) -> VoFrame | None:
        c, st, K = self.config, self._init, self.camera.K
        assert st is not None
        uv0, uv1 = st.uv0, st.uv
        E_all, mask0 = cv2.findEssentialMat(uv0, uv1, K, cv2.RANSAC, 0.999, 1.0)
        if E_all is None or E_all.shape[1:] != (3,) or len(E_all) % 3:
            return None
        # The attitude as a prior where it helps: over a plane the five-point solver returns
        # the two decompositions of the plane's homography, and the one with most inliers is
        # often the mirrored one.  Keep solutions whose rotation agrees with the attitude.
        R_att = None
        if st.world_R_cam0 is not None and world_R_cam is not None:
            R_att = world_R_cam.T @ st.world_R_cam0  # cam1_R_cam0 from the log
        best = None
        for i in range(0, len(E_all), 3):
            n_in, R, t, mask = cv2.recoverPose(E_all[i : i + 3], uv0, uv1, K, mask=mask0.copy())
            dev = 0.0 if R_att is None else rotation_angle_deg(R.T @ R_att)
            if R_att is not None and dev > c.init_max_rotation_dev_deg:
                continue
            if best is None or n_in > best[0]:
                best = (n_in, R, t, mask)
        if best is None or best[0] < c.init_min_inliers:
            return None
        n_in, R, t, mask = best
        inl = mask.ravel() > 0
        P0 = K @ np.eye(3, 4)
        P1 = K @ np.c_[R, t]
        X = cv2.triangulatePoints(P0, P1, uv0[inl].T, uv1[inl].T)
        X = (X[:3] / X[3]).T
        X1 = X @ R.T + t.ravel()
        front = (X[:, 2] > 0) & (X1[:, 2] > 0)
        e0 = np.linalg.norm(
            self.camera.project(np.where(front[:, None], X, 1.0)) - uv0[inl], axis=1
        )
        e1 = np.linalg.norm(
            self.camera.project(np.where(front[:, None], X1, 1.0)) - uv1[inl], axis=1
        )
        good = front & (e0 < 2.0) & (e1 < 2.0)
        if good.sum() < c.init_min_inliers:
            return None
        X = X[good]
        uv0_g, uv1_g, uvp_g = uv0[inl][good], uv1[inl][good], st.uv_prev[inl][good]
        # Metric scale: the camera's height above the ground = the barometric height (its zero
        # is the take-off ground).  With the attitude, "up" is known and the ground is the
        # densest height among the points (roofs and slopes are minorities); without it, the
        # dominant RANSAC plane.
        R0 = st.world_R_cam0 if st.world_R_cam0 is not None else world_R_cam
        c1 = -R.T @ t.ravel()  # centre of camera 1 in camera 0
        med = float(np.median(X[:, 2]))
        scale = 1.0 / med  # no barometer: unit median depth
        h0: float | None = None
        if R0 is not None:
            up = R0.T @ np.array([0.0, 0.0, 1.0])
            h0 = _ground_height(-(X @ up), 0.01)
            n_up = up
        else:
            plane = fit_plane(X, 0.01 * med, 200, self._rng)
            if plane is not None and plane[2].mean() > 0.3:
                n, d = plane[0], plane[1]
                n_up = n if d > 0 else -n  # towards camera 0 (at the origin)
                h0 = abs(d)
        if h0 is not None and h0 > 0:
            # (barometric height, height over the plane in map units) of frames 0 and 1
            pairs = [(st.baro0, h0), (baro_alt, h0 + float(n_up @ c1))]
            used = [(b, h) for b, h in pairs if b is not None and b > 0]
            if used:
                scale = float(sum(b for b, _ in used) / sum(h for _, h in used))
        world_R_cam0 = R0 if R0 is not None else np.eye(3)
        self._init_R0 = R0
        if self._last_world_p is not None:
            origin = self._last_world_p.copy()
        else:
            origin = np.array([0.0, 0.0, st.baro0 if st.baro0 is not None else 0.0])
        world_T_cam0 = make_T(world_R_cam0, origin)
        world_T_cur = world_T_cam0 @ inv_T(make_T(R, t.ravel() * scale))
        world_X = transform(world_T_cam0, X * scale)
        # Refine the current pose and get the previous frame's pose from its tracks.
        cur_T_world, res_c, Hinv = refine_pose(world_X, uv1_g, inv_T(world_T_cur), self.camera)
        prev_T_world, _, _ = refine_pose(world_X, uvp_g, cur_T_world, self.camera)
        world_T_cur = inv_T(cur_T_world)
        keep = (res_c < c.reproj_outlier_px) & np.isfinite(res_c)
        keep &= _one_per_cell(uv1_g, c.grid_cell, c.max_features)
        # Map points are filters referenced to the first frame, seeded by the triangulation.
        f0 = self.camera.rays(uv0_g[keep])
        dist = np.linalg.norm(X[keep], axis=1) * scale
        self._kf_poses = [world_T_cam0]
        filt = Seeds.new(dist, np.full(len(dist), 0.5 * dist.min()))
        filt.sigma2 = inverse_depth_tau2(
            f0, dist, transform(inv_T(world_T_cam0), world_T_cur[:3, 3][None])[0], self._px_angle
        )
        k = int(keep.sum())
        self._feat = _Features(
            uv1_g[keep], f0, np.zeros(k, int), filt, np.ones(k, bool), np.zeros(k, int)
        )
        self._init = None
        rel = prev_T_world @ inv_T(cur_T_world)
        self._velocity = rel
        self._has_velocity = True
        self._start_tracking(gray, world_T_cur)
        logger.info("VO initialised: %d points, scale %.3f m per unit baseline", k, scale)
        return VoFrame(
            RelativePose(rel.copy(), self._covariance(2.0 * Hinv)),
            VoStatus.OK,
            True,
            k,
            world_T_cur.copy(),
        )

    def _start_tracking(self, gray: np.ndarray, world_T_cam: Array) -> None:
        self._prev_gray = gray
        self._prev_pyr = _pyramid(gray, self.config.pyramid_levels)
        self._prev_T = world_T_cam.copy()
        self._new_keyframe(gray, world_T_cam)
        self.state = VoStatus.OK

    # --- tracking ---------------------------------------------------------------------------

    def _covariance(self, Hinv: Array) -> Array:
        c = self.config
        cov = Hinv * c.px_sigma**2 * c.cov_inflation
        cov = 0.5 * (cov + cov.T)
        floor = np.r_[np.full(3, 1e-4**2), np.full(3, 1e-3**2)]
        return cov + np.diag(floor)

    def _track(self, gray: np.ndarray, baro_alt: float | None = None) -> VoFrame:
        c = self.config
        assert self._prev_T is not None and self._prev_gray is not None
        pyr = _pyramid(gray, c.pyramid_levels)
        prev_T_world = inv_T(self._prev_T)
        feat = self._feat
        Xall = self._world(feat)
        pts = feat.is_point
        # 1. sparse image alignment against the previous frame (constant-velocity start).
        # Each patch's point lies on the bearing of its measured pixel (SVO), at the map
        # point's distance, so patch and point agree even where they reproject apart.
        dist = np.linalg.norm(transform(prev_T_world, Xall[pts]), axis=1)
        # The motion prior: constant velocity in translation, no rotation.  Gimbal shake
        # reverses its rotation within a few frames, and extrapolating it started the
        # alignment on the wrong side of a flat valley (see refine_pose) that then diverged.
        steps, self._skipped = 1 + self._skipped, 0  # frames since the previous image
        prior = self._velocity.copy()
        prior[:3, :3] = np.eye(3)
        prior[:3, 3] *= steps
        cur_T_prev, photometric, n_used = sparse_image_alignment(
            self._prev_pyr,
            pyr,
            feat.uv[pts],
            self.camera.rays(feat.uv[pts]) * dist[:, None],
            inv_T(prior),
            self.camera,
            c,
            prior_t=inv_T(prior)[:3, 3] if self._has_velocity else None,
            prior_sigma=c.align_velocity_sigma * steps,
        )
        if n_used < c.min_tracked or not (photometric <= c.max_photometric):
            return self._lost(f"alignment: {n_used} patches, residual {photometric:.1f}")
        cur_T_world = cur_T_prev @ prev_T_world
        # 2. feature alignment: LK from the previous frame, started at the predictions
        # (seeds at their current mean depth).
        q = transform(cur_T_world, Xall)
        front = q[:, 2] > 1e-6
        pred = self.camera.project(np.where(front[:, None], q, 1.0))
        pred = np.where(front[:, None], pred, feat.uv)
        uv, ok = self._lk(self._prev_gray, gray, feat.uv, pred, c.lk_levels)
        shift = np.linalg.norm(uv - pred, axis=1)
        if ok.any() and float(np.median(shift[ok & pts])) > 0.5 * c.lk_max_shift:
            # The alignment settled in a wrong minimum: align features from the
            # constant-velocity prediction instead, over more pyramid levels.
            T_cv = inv_T(prior) @ prev_T_world
            q = transform(T_cv, Xall)
            front = q[:, 2] > 1e-6
            pred = np.where(
                front[:, None], self.camera.project(np.where(front[:, None], q, 1.0)), feat.uv
            )
            uv, ok = self._lk(self._prev_gray, gray, feat.uv, pred, c.lk_levels + 2)
            shift = np.zeros(len(uv))
            cur_T_world = T_cv
            self.n_align_fallbacks += 1
        ok &= front & (~pts | (shift < c.lk_max_shift))
        use = ok & pts
        if use.sum() < c.min_tracked:
            return self._lost(f"feature alignment: {use.sum()} features")
        # 3. pose refinement on the reprojection error, then outlier rejection.
        prior_c = (self._prev_T @ prior)[:3, 3] if self._has_velocity else None
        sig_c = c.refine_velocity_sigma * steps
        cur_T_world, res, Hinv = refine_pose(
            Xall[use], uv[use], cur_T_world, self.camera, c.refine_iter, 1.5, prior_c, sig_c
        )
        inl = np.zeros(len(feat), bool)
        inl[np.flatnonzero(use)] = res < c.reproj_outlier_px
        if inl.sum() < c.min_tracked:
            return self._lost(f"pose refinement: {inl.sum()} inliers")
        if inl.sum() < use.sum():
            cur_T_world, res, Hinv = refine_pose(
                Xall[inl], uv[inl], cur_T_world, self.camera, c.refine_iter, 1.5, prior_c, sig_c
            )
        world_T_cur = inv_T(cur_T_world)
        rel = prev_T_world @ world_T_cur
        self._velocity = rel.copy()
        self._velocity[:3, 3] /= steps  # per frame
        self._has_velocity = True
        # 4. depth filters of every feature, then keyframe selection.
        keep = (inl | (ok & ~pts)) & (feat.age < c.seed_max_age) | inl
        feat.uv = uv
        feat.age = feat.age + 1
        feat = feat.select(keep)
        self._update_filters(feat, cur_T_world)
        self._feat = feat
        pts = feat.is_point
        depths = transform(cur_T_world, self._world(feat.select(pts)))[:, 2]
        moved = float(np.linalg.norm(world_T_cur[:3, 3] - self._kf_poses[-1][:3, 3]))
        med = float(np.median(depths)) if len(depths) else 1.0
        kf = moved > c.kf_translation_ratio * med or int(pts.sum()) < c.kf_min_tracked
        if kf:
            world_T_cur = self._correct_scale(world_T_cur, baro_alt)
            self._new_keyframe(gray, world_T_cur)
        self._prev_gray, self._prev_pyr, self._prev_T = gray, pyr, world_T_cur
        return VoFrame(
            RelativePose(rel.copy(), self._covariance(Hinv)),
            VoStatus.OK,
            kf,
            int(inl.sum()),
            world_T_cur.copy(),
            photometric,
        )

    def _correct_scale(self, world_T_cam: Array, baro_alt: float | None) -> Array:
        """Barometric scale correction at a keyframe (the paper's scale correction).

        The camera's height above the densest height of the map points (the ground; world z
        is up) is compared with the barometric height; the median ratio over the last
        ``scale_window`` keyframes, once off by more than ``scale_tolerance``, rescales the
        map about the current camera by ``1 + scale_gain · (ratio − 1)``.  Assumes the ground
        seen is near the take-off ground's height (the barometer's zero).
        """
        c = self.config
        if baro_alt is None or baro_alt <= 0 or c.scale_gain <= 0 or self._init_R0 is None:
            return world_T_cam
        X = self._world(self._feat.select(self._feat.is_point))
        h = _ground_height(world_T_cam[2, 3] - X[:, 2], 0.01)
        if h is None:
            return world_T_cam
        self._scale_ratios.append(float(baro_alt) / h)
        self._scale_ratios = self._scale_ratios[-c.scale_window :]
        if len(self._scale_ratios) < min(3, c.scale_window):
            return world_T_cam
        r = float(np.median(self._scale_ratios))
        if abs(r - 1.0) < c.scale_tolerance:
            return world_T_cam
        self._rescale(1.0 + c.scale_gain * (r - 1.0), world_T_cam[:3, 3])
        return world_T_cam

    def rescale(self, s: float) -> None:
        """Multiply the map's scale by ``s`` about the current camera (its metric scale found
        off by ``1 / s``, e.g. against the GPS speed after a re-initialisation); the poses
        reported from the next frame on are at the new scale."""
        if self._prev_T is None or not (math.isfinite(s) and s > 0):
            return
        self._rescale(s, self._prev_T[:3, 3].copy())

    def _rescale(self, s: float, o: Array) -> None:
        for T in self._kf_poses:
            T[:3, 3] = o + s * (T[:3, 3] - o)
        self._feat.filt.mu /= s
        self._feat.filt.sigma2 /= s * s
        self._feat.filt.rho_range /= s
        self._velocity[:3, 3] *= s
        self._scale_ratios = [x / s for x in self._scale_ratios]
        self.scale_corrections.append(s)

    def _lost(self, why: str) -> VoFrame:
        logger.info("VO lost (%s): re-initialising", why)
        self._lose()
        return VoFrame(None, VoStatus.LOST, False, 0, None)

    def _lk(
        self, g0: np.ndarray, g1: np.ndarray, uv0: Array, guess: Array, levels: int
    ) -> tuple[Array, Array]:
        if len(uv0) == 0:
            return np.zeros((0, 2)), np.zeros(0, bool)
        c = self.config
        nxt, status, _ = cv2.calcOpticalFlowPyrLK(
            g0,
            g1,
            uv0.astype(np.float32).reshape(-1, 1, 2),
            guess.astype(np.float32).reshape(-1, 1, 2).copy(),
            winSize=(c.lk_window, c.lk_window),
            maxLevel=levels,
            flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
        )
        uv = nxt.reshape(-1, 2).astype(float)
        h, w = g1.shape
        ok = (status.ravel() == 1) & (uv[:, 0] >= 2) & (uv[:, 0] < w - 2)
        ok &= (uv[:, 1] >= 2) & (uv[:, 1] < h - 2)
        return uv, ok

    def _new_keyframe(self, gray: np.ndarray, world_T_cam: Array) -> None:
        """Add a keyframe and start seeds on FAST corners in the free grid cells."""
        c = self.config
        self._kf_poses.append(world_T_cam.copy())
        feat = self._feat
        if len(feat) >= c.max_features:
            return
        uv = detect_features(
            gray, c.grid_cell, c.fast_threshold, c.max_features - len(feat), feat.uv
        )
        if len(uv) == 0:
            return
        depths = transform(inv_T(world_T_cam), self._world(feat.select(feat.is_point)))[:, 2]
        depths = depths[depths > 0]
        d_mean = float(np.median(depths)) if len(depths) else 10.0
        d_min = float(np.min(depths)) if len(depths) else 1.0
        n = len(uv)
        new = _Features(
            uv,
            self.camera.rays(uv),
            np.full(n, len(self._kf_poses) - 1),
            Seeds.new(np.full(n, d_mean), np.full(n, 0.5 * d_min)),
            np.zeros(n, bool),
            np.zeros(n, int),
        )
        self._feat = feat.concat(new)

    def _update_filters(self, feat: _Features, cur_T_world: Array) -> None:
        """Depth-filter update of every feature from its reference keyframe (in place)."""
        c = self.config
        cur_f = self.camera.rays(feat.uv)
        for k in np.unique(feat.kf):
            idx = np.flatnonzero(feat.kf == k)
            cur_T_ref = cur_T_world @ self._kf_poses[k]
            ref_p_cur = inv_T(cur_T_ref)[:3, 3]
            if np.linalg.norm(ref_p_cur) < 1e-6:
                continue
            d, good = triangulate_depth(feat.f[idx], cur_f[idx], cur_T_ref)
            idx, d = idx[good], d[good]
            if len(idx) == 0:
                continue
            tau2 = inverse_depth_tau2(feat.f[idx], d, ref_p_cur, self._px_angle)
            feat.filt.update(1.0 / d, tau2, idx)
        conv = feat.filt.converged(c.seed_convergence) & (feat.filt.inlier_ratio() > 0.5)
        feat.is_point |= conv
