"""One-way object tracks, smoothed outside the camera and ground graph.

With ``object_coupling: one-way`` (:mod:`eyesky.factors.standing_footpoint`) an object informs
neither the camera nor the ground: its factors only *use* them.  Given the camera and the
ground, each footpoint is then a measurement of the object's ground point itself (the
residual's root, :func:`~eyesky.factors.standing_footpoint.observed_points`, with information
``Jᵀ Σ⁻¹ J``), and the constant-velocity model (:mod:`eyesky.factors.motion`, the same
``Q(dt)``) makes each track segment a linear-Gaussian chain, whose normal equations are
block-tridiagonal: one banded Cholesky solve each (:func:`smooth`).  The same posterior iSAM2
reached when the objects were variables in the window, at a fraction of the cost (the object
states were 99 % of the window's variables on a crowded flight).

Online (:class:`ObjectSmoother`), fixed lag like the camera's window: when a keyframe leaves
the window, every segment seen there is smoothed over its observations in the window, each
re-read through the camera and ground as estimated *now*; the keyframe's filtered state then
becomes the segment's prior (its older observations are folded in, as the window's
marginalisation did).  All segments go through :func:`smooth` together, in stacked arrays.

Robust: the footpoint's Huber kernel (``footpoint_robust_k``, on the whitened 3-vector
residual, as gtsam's robust noise model) by iteratively reweighted passes.

Interpolated boxes (the tracker's gap fills, ``TrackObservation.interpolated``): with
``interpolated_boxes: predict`` a step of the chain without a footpoint, so the object's
output there is the smoothed state between its detections; a segment never starts at one.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np
import scipy.linalg

from eyesky import factors
from eyesky.backend.config import EstimatorConfig
from eyesky.records import Array, Camera, Category, TrackObservation

__all__ = ["ObjectSmoother", "SmoothedObject", "filter_step", "smooth"]

_UNKNOWN = 1e6  # prior variance [m²] of a new segment's position: the first footpoint sets it


def _transition(dt: Array, q: Array) -> tuple[Array, Array]:
    """``F`` (B, 6, 6) and ``Q(dt)`` (B, 6, 6) of the white-acceleration model, per row."""
    B = len(dt)
    F = np.tile(np.eye(6), (B, 1, 1))
    F[:, 0, 3] = F[:, 1, 4] = F[:, 2, 5] = dt
    Q = np.zeros((B, 6, 6))
    for i in range(3):
        Q[:, i, i] = dt**3 / 3.0 * q[:, i]
        Q[:, i, i + 3] = Q[:, i + 3, i] = dt**2 / 2.0 * q[:, i]
        Q[:, i + 3, i + 3] = dt * q[:, i]
    return F, Q


def filter_step(
    x0: Array, P0: Array, dt: Array, z: Array, R: Array, seen: Array, q: Array
) -> tuple[Array, Array]:
    """One Kalman step for ``B`` chains at once: predict ``x0`` (B, 6), ``P0`` (B, 6, 6) by
    ``dt`` (B,), then update with the position measurements ``z`` (B, 3), ``R`` (B, 3, 3)
    where ``seen`` (B,).  Returns the filtered state and covariance."""
    F, Q = _transition(dt, q)
    x = np.einsum("bij,bj->bi", F, x0)
    P = F @ P0 @ np.transpose(F, (0, 2, 1)) + Q
    S = P[:, :3, :3] + np.where(seen[:, None, None], R, np.eye(3))
    K = np.linalg.solve(S, P[:, :3, :]).transpose(0, 2, 1) * seen[:, None, None]
    x = x + np.einsum("bij,bj->bi", K, z - x[:, :3])
    P = P - K @ P[:, :3, :]
    return x, 0.5 * (P + np.transpose(P, (0, 2, 1)))


_KD = 11  # half-bandwidth of a chain's information matrix: two 6-wide blocks


def _band_index(N: int) -> tuple[Array, Array, Array, Array, Array, Array, Array, Array]:
    """Where the entries of the diagonal blocks (lower triangle) and of the sub-diagonal
    blocks of a (6N, 6N) block-tridiagonal matrix go in LAPACK's lower band storage."""
    a, b = np.tril_indices(6)
    j = np.arange(N)[:, None]
    d_rows, d_cols = np.broadcast_to(a - b, (N, len(a))), 6 * j + b
    a2, b2 = np.divmod(np.arange(36), 6)
    j2 = np.arange(1, N)[:, None]
    l_rows, l_cols = np.broadcast_to(6 + a2 - b2, (N - 1, 36)), 6 * (j2 - 1) + b2
    return d_rows, d_cols, a, b, l_rows, l_cols, a2, b2


def _solve_chains(ab: Array, rhs: Array) -> tuple[Array, Array, Array]:
    """Solve ``C`` independent banded SPD systems at once: ``ab`` (C, kd + 1, n) in LAPACK's
    lower band storage, ``rhs`` (C, n).  Returns the solutions (C, n), the inverse's last
    6 x 6 diagonal block of each (C, 6, 6), and which were positive definite (C,) (the rest
    NaN).

    Laid end to end the chains are one banded system (each band holds zeros past its chain's
    end, so they stay uncoupled): one Cholesky factorisation for all.  With ``A = L Lᵀ`` the
    inverse's last diagonal block is ``(L_nn L_nnᵀ)⁻¹``, ``L_nn`` the factor's last diagonal
    block (``L⁻¹`` is lower triangular), so a marginal costs no extra solve when its state is
    ordered last.  A chain that is not positive definite makes the joint factorisation fail:
    then each is factorised alone."""
    C, kd1, n = ab.shape
    x = np.full((C, n), np.nan)
    factor = np.zeros((C, kd1, n))
    ok = np.ones(C, bool)
    try:
        cb = scipy.linalg.cholesky_banded(
            ab.transpose(1, 0, 2).reshape(kd1, C * n), lower=True, check_finite=False
        )
        x[:] = scipy.linalg.cho_solve_banded(
            (cb, True), rhs.reshape(-1), check_finite=False
        ).reshape(C, n)
        factor[:] = cb.reshape(kd1, C, n).transpose(1, 0, 2)
    except np.linalg.LinAlgError:
        for i in range(C):
            try:
                cb = scipy.linalg.cholesky_banded(ab[i], lower=True, check_finite=False)
            except np.linalg.LinAlgError:  # not positive definite: no estimate for this chain
                ok[i] = False
                continue
            x[i] = scipy.linalg.cho_solve_banded((cb, True), rhs[i], check_finite=False)
            factor[i] = cb
    a, b = np.tril_indices(6)
    L_nn = np.zeros((C, 6, 6))
    L_nn[:, a, b] = factor[:, a - b, n - 6 + b]
    L_nn[~ok] = np.eye(6)
    L_inv = np.linalg.inv(L_nn)
    cov = np.transpose(L_inv, (0, 2, 1)) @ L_inv
    cov[~ok] = np.nan
    return x, cov, ok


def smooth(
    x0: Array,
    P0: Array,
    dt: Array,
    z: Array,
    R: Array,
    seen: Array,
    q: Array,
    length: Array | None = None,
    robust_k: float | None = None,
    passes: int = 3,
    w0: Array | None = None,
) -> tuple[Array, Array, Array]:
    """The exact posterior of ``B`` constant-velocity chains of up to ``N`` steps, at once.

    Chain ``b`` starts from the state ``x0[b]`` (6,) (position, velocity) ± ``P0[b]`` (6, 6),
    ``dt[b, 0]`` [s] before its first step; step ``j`` follows step ``j − 1`` by
    ``dt[b, j]`` (> 0) and measures the position ``z[b, j]`` (3,) ± ``R[b, j]`` (3, 3) where
    ``seen[b, j]``; ``q[b]`` (3,) is its white-acceleration PSD; only its first ``length[b]``
    steps are real (default all ``N``).  ``robust_k``: a Huber kernel on each measurement's
    whitened residual, by up to ``passes`` reweighted solves, the first with the weights
    ``w0`` (B, N) if given (those of the last solve: the fixed point is the same, and is
    usually there already).

    Solved in information form: the chain's normal equations are block-tridiagonal, so each
    is one banded Cholesky solve (LAPACK, half-bandwidth 11), the same answer as a Kalman
    filter with a Rauch–Tung–Striebel pass at a fraction of the numpy calls.  Returns the
    smoothed states (B, N, 6) (NaN beyond ``length``), the first step's covariance
    (B, 6, 6), and the measurement weights used (B, N).
    """
    B, N = dt.shape
    length = np.full(B, N) if length is None else np.asarray(length)
    real = np.arange(N)[None, :] < length[:, None]
    seen = seen & real
    # The prior carried to the first step, as information.
    F0, Q0 = _transition(dt[:, 0], q)
    xp = np.einsum("bij,bj->bi", F0, x0)
    Lam0 = np.linalg.inv(F0 @ P0 @ np.transpose(F0, (0, 2, 1)) + Q0)
    # Motion between steps (padding: identity blocks, no coupling).
    D = np.zeros((B, N, 6, 6))
    L = np.zeros((B, max(N - 1, 0), 6, 6))
    eta = np.zeros((B, N, 6))
    D[:, 0] = Lam0
    eta[:, 0] = np.einsum("bij,bj->bi", Lam0, xp)
    if N > 1:
        link = real[:, 1:]
        F, Q = _transition(np.where(link, dt[:, 1:], 1.0).reshape(-1), np.repeat(q, N - 1, 0))
        Qi = np.linalg.inv(Q).reshape(B, N - 1, 6, 6) * link[..., None, None]
        F = F.reshape(B, N - 1, 6, 6)
        FT = np.transpose(F, (0, 1, 3, 2))
        D[:, :-1] += FT @ Qi @ F
        D[:, 1:] += Qi
        L[:] = -Qi @ F
    D[~real] = np.eye(6)
    W = np.zeros((B, N, 3, 3))
    W[seen] = np.linalg.inv(R[seen])
    Wz = np.einsum("bnij,bnj->bni", W, np.where(seen[..., None], z, 0.0))
    # Each chain is solved in reverse (its first step last, so its marginal comes with the
    # factor): the reversed matrix's diagonal blocks reversed, its sub-diagonal ones the
    # transposed ones, reversed.
    d_rows, d_cols, a, b, l_rows, l_cols, a2, b2 = _band_index(N)
    on_pos = (a < 3) & (b < 3)  # the band entries of the position block
    D_band = np.ascontiguousarray(D[:, ::-1][:, :, a, b])
    L_band = np.ascontiguousarray(np.transpose(L[:, ::-1], (0, 1, 3, 2))[:, :, a2, b2])
    W_band = np.ascontiguousarray(W[:, ::-1][:, :, a[on_pos], b[on_pos]])
    eta_r = np.ascontiguousarray(eta[:, ::-1])
    Wz_r = np.ascontiguousarray(Wz[:, ::-1])
    w = np.ones((B, N)) if w0 is None or robust_k is None else np.where(seen, w0, 1.0)
    todo = np.arange(B)
    xs = np.full((B, N, 6), np.nan)
    P_first = np.full((B, 6, 6), np.nan)
    for it in range(max(1, passes if robust_k is not None else 1)):
        w_r = w[todo, ::-1]
        Dm = D_band[todo]
        Dm[:, :, on_pos] += w_r[:, :, None] * W_band[todo]
        em = eta_r[todo]
        em[:, :, :3] += w_r[:, :, None] * Wz_r[todo]
        ab = np.zeros((len(todo), _KD + 1, 6 * N))
        ab[:, d_rows, d_cols] = Dm
        if N > 1:
            ab[:, l_rows, l_cols] = L_band[todo]
        sol, cov, _ = _solve_chains(ab, em.reshape(len(todo), -1))
        xs[todo] = sol.reshape(len(todo), N, 6)[:, ::-1]
        P_first[todo] = cov
        xs[~real] = np.nan
        if robust_k is None or it == passes - 1:
            break
        e = np.where(seen[..., None], z - xs[..., :3], 0.0)
        d2 = np.einsum("bni,bnij,bnj->bn", e, W, e)
        d = np.sqrt(np.maximum(np.nan_to_num(d2), 0.0))
        w_new = np.where(seen & (d > robust_k), robust_k / np.maximum(d, 1e-12), 1.0)
        changed = ~np.all(np.isclose(w_new, w, rtol=1e-3, atol=0.0), axis=1)
        if not changed.any():
            break  # the weights hold: the reweighted solution
        w = w_new
        todo = np.flatnonzero(changed)
    return xs, P_first, w


@dataclass
class _Obs:
    frame: int
    time: float
    uv: Array
    region: int
    sigma: float  # footpoint noise [px]
    ray: Array  # (3,) the footpoint's ray in the optical frame, K⁻¹ [u, v, 1]
    weight: float = 1.0  # its robust kernel's weight in the last solve
    measured: bool = True  # False: an interpolated box, a motion-model step without footpoint


@dataclass
class _Segment:
    """One object segment: a track's observations linked by the motion model."""

    track: int
    category: Category
    q: Array  # (3,) white-acceleration PSD
    radius: float
    birth_sigma: float  # prior sigma of the first state's velocity [m/s]
    obs: deque[_Obs] = field(default_factory=deque)  # in the window, oldest first
    prior: tuple[float, Array, Array] | None = None  # (time, x, P) at the last folded obs
    latest: tuple[float, Array, Array] | None = None  # filtered at the newest obs (gating)


@dataclass(frozen=True)
class SmoothedObject:
    """A segment's smoothed state at a finalised keyframe: ground point, velocity, and the
    position's (3, 3) covariance given the camera and the ground."""

    track: int
    world_p: Array
    velocity: Array
    covariance: Array


class ObjectSmoother:
    """The online smoother of every one-way object track (see the module's text).

    :meth:`add` takes a keyframe's box (linking it to its track, or starting a segment);
    :meth:`finalise` returns the smoothed states of a keyframe leaving the window.  The camera
    and the ground come in as lookups of their current estimates, by keyframe and region.
    """

    def __init__(self, camera: Camera, config: EstimatorConfig) -> None:
        self.cfg = config
        self.camera = camera
        self.segments: dict[int, _Segment] = {}  # segment id -> segment
        self.current: dict[int, int] = {}  # track id -> its current segment id
        self.by_frame: dict[int, list[int]] = {}  # keyframe -> segments seen there
        self.next_segment = 0
        self.gated = 0  # boxes too far from their track's prediction to link
        self.skipped = 0  # boxes whose ray met no ground, on no track to carry them
        self._now = -math.inf  # the newest keyframe's time

    def _ray(self, uv: Array) -> Array:
        cam = self.camera
        return np.array([(uv[0] - cam.cx) / cam.fx, (uv[1] - cam.cy) / cam.fy, 1.0])

    def _measure(
        self,
        poses: list[gtsam.Pose3],
        pose_index: Array,
        planes: list[gtsam.Pose3],
        plane_index: Array,
        obs: list[_Obs],
        radii: Array,
    ) -> tuple[Array, Array, Array]:
        """Each observation's point (M, 3), covariance (M, 3, 3) and validity (M,); its
        camera is ``poses[pose_index[i]]``, its ground ``planes[plane_index[i]]``."""
        cam = self.camera
        M = len(obs)
        Rs = np.array([np.asarray(T.rotation().matrix(), float) for T in poses])
        cs = np.array([np.asarray(T.translation(), float) for T in poses])
        ns = np.array([np.asarray(W.rotation().matrix(), float)[:, 2] for W in planes])
        origins = np.array([np.asarray(W.translation(), float) for W in planes])
        rays = np.array([ob.ray for ob in obs]).reshape(M, 3)
        p, J, ok = factors.observed_points(
            Rs[pose_index],
            cs[pose_index],
            ns[plane_index],
            origins[plane_index],
            rays,
            radii,
            cam.fx,
            cam.fy,
        )
        sig = np.array([ob.sigma for ob in obs])
        info = np.zeros((M, 3, 3))
        info[:, 0, 0] = info[:, 1, 1] = 1.0 / sig**2
        info[:, 2, 2] = 1.0 / self.cfg.on_ground_sigma**2
        cov = np.full((M, 3, 3), np.nan)
        if ok.any():
            Jk = J[ok]
            A = np.transpose(Jk, (0, 2, 1)) @ info[ok] @ Jk
            with np.errstate(all="ignore"):
                try:  # J is full rank where the ray meets the plane
                    cov[ok] = np.linalg.inv(A)
                except np.linalg.LinAlgError:
                    cov[ok] = np.linalg.pinv(A, hermitian=True)
            ok = ok & np.all(np.isfinite(cov), axis=(1, 2))
        return p, cov, ok

    # --- a keyframe's boxes ----------------------------------------------------------------
    def add(
        self,
        boxes: list[TrackObservation],
        frame: int,
        t: float,
        world_T_cam: gtsam.Pose3,
        plane_of: Callable[[int], gtsam.Pose3],
    ) -> None:
        """Link a keyframe's boxes to their tracks (or start segments), from the camera's
        first guess ``world_T_cam`` and the ground as estimated now."""
        self._now = t
        if not boxes:
            return
        cfg = self.cfg
        obs, radii = [], []
        for o in boxes:
            radius = cfg.footprint.radius(o.category.label) if cfg.footpoint_extent else 0.0
            sigma = max(cfg.footpoint_sigma_px, cfg.footpoint_sigma_box * float(o.ltwh[3]))
            uv = np.asarray(o.uv, float)
            measured = not (o.interpolated and cfg.interpolated_boxes == "predict")
            obs.append(_Obs(frame, t, uv, o.region, sigma, self._ray(uv), measured=measured))
            radii.append(radius)
        radii_a = np.array(radii)
        regions = sorted({ob.region for ob in obs})
        at = {r: i for i, r in enumerate(regions)}
        p, cov, ok = self._measure(
            [world_T_cam],
            np.zeros(len(obs), int),
            [plane_of(r) for r in regions],
            np.array([at[ob.region] for ob in obs]),
            obs,
            radii_a,
        )
        measured = np.array([ob.measured for ob in obs])
        c = np.asarray(world_T_cam.translation(), float)
        seen_here = self.by_frame.setdefault(frame, [])
        stepped: list[tuple[int, _Segment]] = []  # (box index, its segment)
        for i, o in enumerate(boxes):
            sid = self.current.get(o.id)
            seg = self.segments.get(sid) if sid is not None else None
            latest = seg.latest if seg is not None else None
            linked = latest is not None and t - latest[0] <= cfg.max_link_gap_s
            if linked and ok[i] and measured[i]:
                pred = latest[1][:3] + (t - latest[0]) * latest[1][3:]
                rng = float(np.linalg.norm(p[i] - c))
                if np.linalg.norm((p[i] - pred)[:2]) > max(
                    cfg.link_gate_m, cfg.link_gate_range * rng
                ):
                    linked = False  # an ID switch must not be welded on: a new segment
                    self.gated += 1
            if not linked:
                if not ok[i] or not measured[i]:  # (a segment starts at a detection)
                    self.skipped += 1
                    continue
                qx, qy, qz = factors.q_for(o.category.label)
                sid = self.next_segment
                self.next_segment += 1
                seg = _Segment(
                    o.id,
                    o.category,
                    np.array([qx, qy, max(qz, cfg.vertical_q)]),
                    float(radii_a[i]),
                    cfg.birth_velocity_sigma * birth_scale(o.category),
                )
                self.segments[sid] = seg
                self.current[o.id] = sid
            assert seg is not None and sid is not None
            seg.obs.append(obs[i])
            seen_here.append(sid)
            stepped.append((i, seg))
        if not stepped:
            return
        # Each segment's filtered state at this keyframe, all in one step: what the next
        # keyframe's boxes are gated against.
        B = len(stepped)
        x0, P0, dt = np.empty((B, 6)), np.empty((B, 6, 6)), np.empty(B)
        z, R = np.zeros((B, 3)), np.tile(np.eye(3), (B, 1, 1))
        seen = np.zeros(B, bool)
        for b, (i, seg) in enumerate(stepped):
            x0[b], P0[b], dt[b] = self._start(seg, seg.latest, t, p[i] if ok[i] else None)
            if ok[i] and measured[i]:
                z[b], R[b], seen[b] = p[i], cov[i], True
        xf, Pf = filter_step(x0, P0, dt, z, R, seen, np.array([s.q for _, s in stepped]))
        for b, (_, seg) in enumerate(stepped):
            seg.latest = (t, xf[b], Pf[b])

    def _start(
        self, seg: _Segment, state: tuple[float, Array, Array] | None, t: float, z: Array | None
    ) -> tuple[Array, Array, float]:
        """The chain's state before a step at ``t``, and the step's ``dt``: the given state,
        or a new segment's birth (position from its first footpoint, velocity ~ 0)."""
        if state is not None:
            return state[1], state[2], t - state[0]
        x0 = np.zeros(6)
        if z is not None:
            x0[:3] = z
        P0 = np.diag(np.r_[np.full(3, _UNKNOWN), np.full(3, seg.birth_sigma**2)])
        return x0, P0, 0.0

    # --- a keyframe leaves the window ------------------------------------------------------
    def finalise(
        self,
        frame: int,
        pose_of: Callable[[int], gtsam.Pose3 | None],
        plane_of: Callable[[int], gtsam.Pose3 | None],
        horizon_s: float | None = None,
    ) -> dict[int, SmoothedObject]:
        """The smoothed states (by track id) of keyframe ``frame``, over every observation in
        the window, read through the camera (``pose_of(frame)``) and ground (``plane_of(region)``)
        as estimated now; their older observations are then folded into each segment's prior.
        ``horizon_s``: only the observations this far after the keyframe (batch, where every
        observation of the flight is in; online the window bounds them)."""
        sids = [s for s in self.by_frame.pop(frame, []) if s in self.segments]
        if not sids:
            return {}
        segs = [self.segments[s] for s in sids]
        for seg in segs:  # the observation of this keyframe leads each segment's window
            while seg.obs and seg.obs[0].frame < frame:
                seg.obs.popleft()  # (only after a keyframe whose finalisation was skipped)
        t0 = segs[0].obs[0].time
        end = math.inf if horizon_s is None else t0 + horizon_s + 1e-9
        window = [[ob for ob in seg.obs if ob.time <= end] for seg in segs]
        N = max(len(w) for w in window)
        flat = [(b, j, ob) for b, w in enumerate(window) for j, ob in enumerate(w)]
        # Each keyframe's camera and each region's ground once (as estimated now).
        frames = sorted({ob.frame for _, _, ob in flat})
        regions = sorted({ob.region for _, _, ob in flat})
        poses = [pose_of(k) for k in frames]
        planes = [plane_of(r) for r in regions]
        f_at = {k: i for i, k in enumerate(frames)}
        r_at = {r: i for i, r in enumerate(regions)}
        pose_index = np.array([f_at[ob.frame] for _, _, ob in flat])
        plane_index = np.array([r_at[ob.region] for _, _, ob in flat])
        have = np.array([poses[i] is not None for i in pose_index]) & np.array(
            [planes[i] is not None for i in plane_index]
        )
        fallback = gtsam.Pose3()
        p, cov, ok = self._measure(
            [P if P is not None else fallback for P in poses],
            pose_index,
            [W if W is not None else fallback for W in planes],
            plane_index,
            [ob for _, _, ob in flat],
            np.array([segs[b].radius for b, _, _ in flat]),
        )
        ok &= have & np.array([ob.measured for _, _, ob in flat])
        B = len(segs)
        length = np.array([len(w) for w in window])
        bi = np.array([b for b, _, _ in flat])
        ji = np.array([j for _, j, _ in flat])
        times = np.zeros((B, N))
        times[bi, ji] = [ob.time for _, _, ob in flat]
        real = np.arange(N)[None, :] < length[:, None]
        dt = np.ones((B, N))  # (padding steps: any dt, they are not linked)
        dt[:, 1:] = np.where(real[:, 1:], times[:, 1:] - times[:, :-1], 1.0)
        z = np.zeros((B, N, 3))
        R = np.tile(np.eye(3), (B, N, 1, 1))
        seen = np.zeros((B, N), bool)
        z[bi[ok], ji[ok]] = p[ok]
        R[bi[ok], ji[ok]] = cov[ok]
        seen[bi[ok], ji[ok]] = True
        x0 = np.empty((B, 6))
        P0 = np.empty((B, 6, 6))
        for b, seg in enumerate(segs):
            first = seg.obs[0]
            x0[b], P0[b], dt[b, 0] = self._start(
                seg, seg.prior, first.time, z[b, 0] if seen[b, 0] else None
            )
        q = np.array([seg.q for seg in segs])
        w0 = np.ones((B, N))
        w0[bi, ji] = [ob.weight for _, _, ob in flat]
        xs, P_first, w = smooth(
            x0, P0, dt, z, R, seen, q, length, self.cfg.footpoint_robust_k, w0=w0
        )
        for b_, j_, ob in flat:
            ob.weight = float(w[b_, j_])
        # Each segment's filtered state at this keyframe (its footpoint weighted as in the
        # smoothed solution): the prior its later observations are smoothed from.
        xf, Pf = filter_step(
            x0, P0, dt[:, 0], z[:, 0], R[:, 0] / w[:, 0, None, None], seen[:, 0], q
        )
        out: dict[int, SmoothedObject] = {}
        for b, seg in enumerate(segs):
            if seg.prior is None and not seen[b, 0]:
                # Born here without a footpoint (the camera moved since): nothing known yet.
                pass
            elif np.all(np.isfinite(xs[b, 0])):
                out[seg.track] = SmoothedObject(
                    seg.track, xs[b, 0, :3].copy(), xs[b, 0, 3:].copy(), P_first[b, :3, :3].copy()
                )
            first = seg.obs.popleft()
            if seg.prior is not None or seen[b, 0]:
                seg.prior = (first.time, xf[b].copy(), Pf[b].copy())
        self._forget()
        return out

    def _forget(self) -> None:
        """Drop the segments with nothing left in the window that no box can link to any more
        (superseded by a newer segment of their track, or unseen for ``max_link_gap_s``)."""
        for sid, seg in list(self.segments.items()):
            if seg.obs:
                continue
            current = self.current.get(seg.track) == sid
            last = seg.latest[0] if seg.latest is not None else -math.inf
            if current and self._now - last <= self.cfg.max_link_gap_s:
                continue
            del self.segments[sid]
            if current:
                del self.current[seg.track]


_BIRTH_SCALE = {
    Category.CAR: 5.0,
    Category.VAN: 5.0,
    Category.TRUCK: 5.0,
    Category.BUS: 5.0,
    Category.MOTOR: 4.0,
    Category.BICYCLE: 2.0,
}


def birth_scale(category: Category) -> float:
    """Birth velocity sigma multipliers by class: vehicles may already be moving fast when
    first seen."""
    return _BIRTH_SCALE.get(category, 1.0)
