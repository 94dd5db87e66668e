"""Scene layout: terrain, static occluders and moving objects, all placed around the view.

Everything is placed relative to where the camera looks during the video (the drone path is
drawn first), so objects are in view and ranges follow the scene.  Objects move on smooth
paths sampled at the video's frame times:

- pedestrians: constant speed, heading with a smooth random turn rate and a gentle pull
  back into their area (``steer``), avoiding buildings and the billboard;
- cars and buses: constant speed along the lanes of a straight road (parked cars: still);
- one pedestrian walks behind the billboard at mid-video: the billboard's width is chosen
  (bisection on a geometric line-of-sight test) so that it is fully hidden for ~1.5 s.

An object's position (FORMATS "An object's position") is the ground point under its centre;
people stand upright on it, vehicles are tilted onto the local ground plane.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eyesky.records import Camera
from eyesky.sim.drone import DronePath
from eyesky.sim.render import BoxShape, PersonShape, Shape
from eyesky.sim.scenes import SceneParams
from eyesky.sim.terrain import Plateau, Ramp, Terrain
from eyesky.sim.texture import TextureFeatures

Array = NDArray[np.float64]

PEDESTRIAN, CAR, BUS = 1, 4, 9  # VisDrone categories
STATIC_ID0 = 1000
SIZES: dict[int, tuple[float, float, float]] = {
    PEDESTRIAN: (0.5, 0.5, 1.75),
    CAR: (4.5, 1.8, 1.5),
    BUS: (11.0, 2.5, 3.2),
}


def _rgb(*c: float) -> Array:
    return np.array(c[::-1], float)  # RGB -> BGR


SHIRTS = [_rgb(0.85, 0.1, 0.1), _rgb(0.1, 0.3, 0.85), _rgb(0.95, 0.85, 0.1), _rgb(0.95, 0.95, 0.95),
          _rgb(0.1, 0.7, 0.3), _rgb(0.9, 0.45, 0.05), _rgb(0.6, 0.1, 0.7), _rgb(0.05, 0.05, 0.05),
          _rgb(0.2, 0.8, 0.85), _rgb(0.95, 0.4, 0.6)]  # fmt: skip
TROUSERS = [_rgb(0.1, 0.12, 0.3), _rgb(0.08, 0.08, 0.08), _rgb(0.6, 0.55, 0.4), _rgb(0.3, 0.3, 0.3)]
HAIR = [_rgb(0.1, 0.07, 0.05), _rgb(0.35, 0.22, 0.1), _rgb(0.75, 0.6, 0.3), _rgb(0.5, 0.5, 0.5)]
CAR_PAINT = [_rgb(0.8, 0.05, 0.05), _rgb(0.9, 0.9, 0.92), _rgb(0.1, 0.1, 0.12), _rgb(0.2, 0.3, 0.7),
             _rgb(0.55, 0.57, 0.6), _rgb(0.95, 0.75, 0.1)]  # fmt: skip
BUS_PAINT = [_rgb(0.95, 0.7, 0.05), _rgb(0.85, 0.1, 0.1), _rgb(0.9, 0.9, 0.9)]


@dataclass(frozen=True)
class Actor:
    """A moving (or parked) object over the video's frames.

    ``id``: ground-truth id (>= 1).  ``category``: VisDrone number.  ``size``: (length,
    width, height) [m].  ``xy``: (F, 2) ENU [m] of the ground point under its centre per
    frame (index k-1 for frame k).  ``yaw``: (F,) heading [rad, ENU from east].
    ``colours``: (3, 3) BGR palette (people: trousers, shirt, hair; vehicles: paint ×3).
    ``role``: "walker", "hider", "driver", "parked".
    """

    id: int
    category: int
    size: tuple[float, float, float]
    xy: Array
    yaw: Array
    colours: Array
    role: str

    def world_p(self, terrain: Terrain) -> Array:
        """(F, 3) true positions: the ground point under the centre [m ENU]."""
        return np.column_stack([self.xy, terrain.height(self.xy[:, 0], self.xy[:, 1])])

    def shape(self, k: int, terrain: Terrain) -> Shape:
        """The 3D shape at frame index ``k`` (0-based)."""
        x, y = self.xy[k]
        z = float(terrain.height(x, y))
        if self.category == PEDESTRIAN:
            return PersonShape(
                np.array([x, y, z]),
                self.size[0] / 2,
                self.size[2],
                self.colours,
                float(self.yaw[k]),
            )
        n = terrain.normal(x, y)
        fwd = np.array([np.cos(self.yaw[k]), np.sin(self.yaw[k]), 0.0])
        fx = fwd - n * (fwd @ n)
        fx /= np.linalg.norm(fx)
        R = np.column_stack([fx, np.cross(n, fx), n])
        hz = self.size[2] / 2
        # centre straight above the ground point with the bottom face in the tangent plane
        c = np.array([x, y, z + hz / n[2]])
        paint = "car" if self.category == CAR else "bus"
        half = np.array(self.size) / 2
        return BoxShape(c, R, half, paint, self.colours[0], seed=self.id)


@dataclass(frozen=True)
class Static:
    """A static occluder: ``id`` (>= 1000), ``kind`` (building, billboard), the box."""

    id: int
    kind: str
    box: BoxShape

    def to_dict(self) -> dict[str, Any]:
        R = self.box.world_R_obj
        return {
            "id": self.id,
            "kind": self.kind,
            "centre": self.box.world_p_centre.tolist(),
            "yaw": float(np.arctan2(R[1, 0], R[0, 0])),
            "size": (2 * self.box.half).tolist(),
            "corners": self.box.hull().tolist(),
        }


@dataclass(frozen=True)
class Layout:
    """Everything static and moving in one simulated flight."""

    terrain: Terrain
    actors: tuple[Actor, ...]
    statics: tuple[Static, ...]
    features: TextureFeatures
    extent: tuple[float, float, float, float]  # x0, y0, x1, y1 [m] of the textured ground
    hide: dict[str, Any]

    def shapes(self, k: int) -> list[tuple[int, Shape]]:
        """(id, shape) of everything at frame index ``k`` (0-based)."""
        out: list[tuple[int, Shape]] = [(s.id, s.box) for s in self.statics]
        out += [(a.id, a.shape(k, self.terrain)) for a in self.actors]
        return out


# -- geometry helpers ---------------------------------------------------------------------------


def _ground_hits(o: Array, d: Array, max_horiz: float = 150.0) -> Array:
    """Intersections of rays (N, 3) from ``o`` with z = 0 (horizontal range clipped)."""
    dz = np.minimum(d[:, 2], -1e-6)
    t = -o[2] / dz
    horiz = t * np.linalg.norm(d[:, :2], axis=1)
    t = np.where(
        horiz > max_horiz, max_horiz / np.maximum(np.linalg.norm(d[:, :2], axis=1), 1e-9), t
    )
    return o[:2] + t[:, None] * d[:, :2]


def _in_view(cam: Camera, R: Array, o: Array, p: Array, margin: float = 0.08) -> NDArray[np.bool_]:
    """Which world points (N, 3) project inside the image (minus a relative margin)."""
    c = (p - o) @ R
    ok = c[:, 2] > 0.5
    uv = cam.project(np.where(ok[:, None], c, 1.0))
    mu, mv = margin * cam.width, margin * cam.height
    return (
        ok
        & (uv[:, 0] > mu)
        & (uv[:, 0] < cam.width - mu)
        & (uv[:, 1] > mv)
        & (uv[:, 1] < cam.height - mv)
    )


def _seg_box_hit(o: Array, p: Array, box: BoxShape) -> NDArray[np.bool_]:
    """Whether the segments o -> p (p: (..., 3)) pass through ``box``."""
    R = box.world_R_obj
    lo = (o - box.world_p_centre) @ R
    ld = (p - o) @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-box.half - lo) / ld
        t2 = (box.half - lo) / ld
    tmin = np.nan_to_num(np.minimum(t1, t2), nan=-np.inf).max(axis=-1)
    tmax = np.nan_to_num(np.maximum(t1, t2), nan=np.inf).min(axis=-1)
    return (tmin <= tmax) & (tmax > 0) & (tmin < 1.0)


def _box_on_ground(
    terrain: Terrain, c: Array, yaw: float, size: tuple[float, float, float], paint: str,
    colour: Array, seed: int, sink: float = 0.3,
) -> BoxShape:  # fmt: skip
    """An upright box of ``size`` (x, y, z) [m] standing on the terrain (base sunk)."""
    R = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1.0]])
    hx, hy = size[0] / 2, size[1] / 2
    g = np.array([[i, j] for i in np.linspace(-hx, hx, 5) for j in np.linspace(-hy, hy, 5)])
    pts = c[:2] + g @ R[:2, :2].T
    zs = terrain.height(pts[:, 0], pts[:, 1])
    z0 = float(zs.min()) - sink
    zt = float(zs.max()) + size[2] - sink
    centre = np.array([c[0], c[1], (z0 + zt) / 2])
    half = np.array([hx, hy, (zt - z0) / 2])
    return BoxShape(centre, R, half, paint, colour, seed)


def _footprint_dist(box: BoxShape, xy: Array) -> Array:
    """Horizontal distance from points (N, 2) to the box's footprint (0 inside) [m]."""
    R = box.world_R_obj[:2, :2]
    loc = (xy - box.world_p_centre[:2]) @ R
    q = np.abs(loc) - box.half[:2]
    return np.hypot(np.maximum(q[:, 0], 0), np.maximum(q[:, 1], 0))


# -- the layout -----------------------------------------------------------------------------------


def make_layout(
    scene: SceneParams,
    path: DronePath,
    camera: Camera,
    frame_times: Array,
    rng: np.random.Generator,
) -> Layout:
    """Draw the terrain, occluders and objects for one flight (see the module doc).

    ``frame_times``: (F,) [s from the log start] of frames 1..F.  A test-bed scene
    (``scene.testbed``) draws its own layout (:func:`eyesky.sim.testbeds.make_testbed_layout`).
    """
    if scene.testbed is not None:
        from eyesky.sim.testbeds import make_testbed_layout

        return make_testbed_layout(scene, path, camera, frame_times, rng)
    F = len(frame_times)
    Rs = path.world_R_cam(frame_times)
    Os = path.position(frame_times)
    centre_ray = Rs[:, :, 2]
    C = np.stack([_ground_hits(Os[k], centre_ray[k : k + 1])[0] for k in range(F)])
    kmid = F // 2
    heading = Rs[kmid][:2, 2] / np.linalg.norm(Rs[kmid][:2, 2])
    right = np.array([heading[1], -heading[0]])
    side = float(rng.choice([-1.0, 1.0]))
    # view size at mid-video on flat ground: width of the footprint through its centre
    corners = np.array(
        [
            [0, 0],
            [camera.width - 1, 0],
            [camera.width - 1, camera.height - 1],
            [0, camera.height - 1],
        ],
        float,
    )
    cr = camera.rays(corners) @ Rs[kmid].T
    foot = _ground_hits(Os[kmid], cr)
    half_w = float(np.linalg.norm(foot[2] - foot[3]) / 2)  # bottom edge half width
    flat_r = 6.0

    # -- terrain
    Lr = float(rng.uniform(*scene.ramp_length_m))
    grade = float(np.tan(np.radians(rng.uniform(*scene.ramp_deg))))
    if scene.ramp_side == "side":
        az_v = right * side
        s_mid = float(C[kmid] @ az_v)
        start = max(s_mid + rng.uniform(3.0, 6.0), flat_r + 2.0)
    else:
        b = np.arctan2(C[kmid][1], C[kmid][0]) + rng.uniform(-0.6, 0.6)
        az_v = np.array([np.cos(b), np.sin(b)])
        s_mid = float(C[min(int(F * 0.55), F - 1)] @ az_v)
        start = max(s_mid - Lr / 2 + rng.uniform(-3.0, 3.0), flat_r + 2.0)
        grade *= float(rng.choice([-1.0, 1.0]))
    ramp = Ramp(float(np.arctan2(az_v[1], az_v[0])), float(start), Lr, grade, blend=4.0)

    ph = float(rng.uniform(*scene.plateau_height_m))
    phx, phy = rng.uniform(*scene.plateau_half_m, size=2)
    kp = int(F * 0.3)
    pc = (
        C[kp]
        + right
        * side
        * (scene.ramp_side == "side" and 1.0 or -1.0)
        * rng.uniform(0.5, 1.0)
        * half_w
    )
    if scene.ramp_side == "side":
        pc = pc + heading * rng.uniform(6.0, 12.0)
    plateau = Plateau(float(pc[0]), float(pc[1]), float(phx), float(phy),
                      float(rng.uniform(0, np.pi)), ph, edge=8.0, corner=3.0)  # fmt: skip
    # keep home flat: push the plateau out along home->centre
    for _ in range(50):
        if float(plateau.sdf(np.array(0.0), np.array(0.0))) > plateau.edge / 2 + flat_r:
            break
        dirn = pc / max(np.linalg.norm(pc), 1e-6)
        pc = pc + 2.0 * dirn
        plateau = Plateau(float(pc[0]), float(pc[1]), plateau.hx, plateau.hy, plateau.yaw,
                          plateau.height, plateau.edge, plateau.corner)  # fmt: skip
    terrain = Terrain((ramp,), (plateau,), flat_radius=flat_r)

    # -- features: road, court
    roads: list[tuple[tuple[float, float], tuple[float, float], float]] = []
    road_p = road_d = None
    if scene.road:
        ang = np.arctan2(heading[1], heading[0]) + np.pi / 2 + rng.uniform(-0.45, 0.45)
        road_d = np.array([np.cos(ang), np.sin(ang)])
        road_p = C[kmid] + heading * rng.uniform(-4.0, 6.0)
        roads.append(
            ((float(road_p[0]), float(road_p[1])), (float(road_d[0]), float(road_d[1])), 7.0)
        )
    court = None
    court_c = None
    if scene.court:
        court_c = C[kmid] - right * side * rng.uniform(3.0, 6.0) + heading * rng.uniform(-3, 3)
        court_yaw = float(np.arctan2(heading[1], heading[0]) + rng.uniform(-0.3, 0.3))
        court = ((float(court_c[0]), float(court_c[1])), court_yaw, 28.0, 15.0)

    # -- statics
    statics: list[Static] = []
    plazas: list[tuple[tuple[float, float], float, float, float]] = []
    sid = STATIC_ID0
    for i in range(scene.n_buildings):
        for _attempt in range(40):
            frac = 0.55 + 0.35 * i + rng.uniform(-0.1, 0.1)
            kb = int(np.clip(frac, 0, 1) * (F - 1))
            s = side * (-1) ** i
            if scene.court:
                size = (
                    float(rng.uniform(10, 14)),
                    float(rng.uniform(7, 10)),
                    float(rng.uniform(4, 6)),
                )
                off = rng.uniform(1.1, 1.6) * half_w + max(size) / 2
            else:
                size = (
                    float(rng.uniform(14, 22)),
                    float(rng.uniform(10, 15)),
                    float(rng.uniform(7, 12)),
                )
                off = rng.uniform(0.6, 1.1) * half_w + max(size) / 2
            c = C[kb] + right * s * off + heading * rng.uniform(0, 8)
            b_yaw = float(np.arctan2(heading[1], heading[0]) + rng.uniform(-0.3, 0.3))
            ok = np.linalg.norm(c) > max(size) + 4
            if road_p is not None and road_d is not None:
                rel = c - road_p
                ok &= abs(rel @ np.array([-road_d[1], road_d[0]])) > max(size) / 2 + 9
            if court_c is not None:
                ok &= np.linalg.norm(c - court_c) > max(size) / 2 + 17
            for st in statics:
                ok &= np.linalg.norm(c - st.box.world_p_centre[:2]) > max(size) + 6
            if ok:
                break
        colour = np.array(rng.choice([[0.75, 0.78, 0.8], [0.55, 0.6, 0.7], [0.7, 0.72, 0.62]]))
        box = _box_on_ground(
            terrain, np.array([c[0], c[1], 0.0]), b_yaw, size, "building", colour, sid
        )
        statics.append(Static(sid, "building", box))
        plazas.append(((float(c[0]), float(c[1])), b_yaw, size[0] / 2 + 3, size[1] / 2 + 3))
        sid += 1

    # -- the billboard and the pedestrian hiding behind it
    kh = F // 2
    o_h = Os[kh]
    for attempt in range(60):
        fwd_span = 2.0 + 0.25 * attempt  # widen the search when the view centre is taken
        ph_xy = C[kh] + right * rng.uniform(-0.35, 0.35) * half_w
        ph_xy = ph_xy + heading * rng.uniform(-fwd_span, fwd_span)
        ok = all(_footprint_dist(st.box, ph_xy[None])[0] > 4 for st in statics)
        if road_p is not None and road_d is not None:
            # off the road and away from the parking strip on its +normal side
            sd = float((ph_xy - road_p) @ np.array([-road_d[1], road_d[0]]))
            ok &= sd < -6.5 or sd > 16.0
        if ok:
            break
    los = ph_xy - o_h[:2]
    los /= np.linalg.norm(los)
    dist = float(np.linalg.norm(ph_xy - o_h[:2]))
    depression = np.arctan2(o_h[2] - float(terrain.height(*ph_xy)), dist)
    d_behind = 0.9
    Hb = float(min(1.75 + d_behind * np.tan(depression) + 0.7, 6.0))
    bb_yaw = float(np.arctan2(los[1], los[0]))
    walk_dir = np.array([-los[1], los[0]]) * float(rng.choice([-1.0, 1.0]))
    speed = float(rng.uniform(1.2, 1.5))
    dt = frame_times - frame_times[kh]
    hider_xy = ph_xy + los * d_behind + dt[:, None] * speed * walk_dir[None]
    hider_yaw = np.full(F, np.arctan2(walk_dir[1], walk_dir[0]))
    hider_pts = np.stack(
        [
            PersonShape(np.array([*hider_xy[k], float(terrain.height(*hider_xy[k]))]),
                        0.25, 1.75, np.zeros((3, 3))).hull(12)
            for k in range(F)
        ]
    )  # fmt: skip

    def billboard(width: float) -> BoxShape:
        colour = np.array([0.3, 0.3, 0.3])
        return _box_on_ground(terrain, np.array([*ph_xy, 0.0]), bb_yaw, (0.3, width, Hb),
                              "billboard", colour, sid, sink=0.1)  # fmt: skip

    def hidden_frames(width: float) -> int:
        box = billboard(width)
        hid = np.array([_seg_box_hit(Os[k], hider_pts[k], box).all() for k in range(F)])
        return int(hid.sum())

    target = int(round(1.5 * (F - 1) / max(frame_times[-1] - frame_times[0], 1e-9)))
    lo_w, hi_w = 0.8, 7.0
    for _ in range(14):
        mid = 0.5 * (lo_w + hi_w)
        if hidden_frames(mid) < target:
            lo_w = mid
        else:
            hi_w = mid
    bb_w = hi_w
    statics.append(Static(sid, "billboard", billboard(bb_w)))
    sid += 1

    # -- moving objects
    actors: list[Actor] = []
    next_id = 1

    def pick(pal: list[Array], n: int) -> Array:
        return np.stack([pal[int(i)] for i in rng.integers(0, len(pal), n)])

    def blocked(xy: Array, clearance: float) -> bool:
        return any(float(_footprint_dist(st.box, xy).min()) < clearance for st in statics)

    # the hider first, so its id is stable (1)
    actors.append(Actor(next_id, PEDESTRIAN, SIZES[PEDESTRIAN], hider_xy, hider_yaw,
                        np.stack([pick(TROUSERS, 1)[0], pick(SHIRTS, 1)[0], pick(HAIR, 1)[0]]),
                        "hider"))  # fmt: skip
    next_id += 1

    if road_p is not None and road_d is not None:
        nrm = np.array([-road_d[1], road_d[0]])
        lane_speed = {1: rng.uniform(*scene.car_speed_mps), -1: rng.uniform(*scene.car_speed_mps)}
        vehicles = [CAR] * scene.n_cars + [BUS] * scene.n_buses
        rng.shuffle(vehicles)
        lane_next = {1: rng.uniform(-25.0, -10.0), -1: rng.uniform(-25.0, -10.0)}
        t_rel = frame_times - frame_times[0]
        for j, cat in enumerate(vehicles):
            lane = 1 if j % 2 == 0 else -1
            sp = lane_speed[lane] if cat == CAR else min(lane_speed[lane], scene.bus_speed_mps[1])
            s0 = lane_next[lane]
            lane_next[lane] = s0 + SIZES[cat][0] + rng.uniform(6.0, 14.0)
            if cat == BUS:
                lane_speed[lane] = sp
            # lane +1 drives along road_d on the right-hand side
            s = s0 + sp * t_rel - sp * t_rel[-1] / 2
            xy = road_p + (-1.75 * lane) * nrm + (lane * s)[:, None] * road_d
            yaw = np.full(F, np.arctan2(lane * road_d[1], lane * road_d[0]))
            pal = CAR_PAINT if cat == CAR else BUS_PAINT
            actors.append(Actor(next_id, cat, SIZES[cat], xy, yaw, pick(pal, 3), "driver"))
            next_id += 1
        for _ in range(scene.n_parked_cars):
            s = rng.uniform(-20.0, 20.0)
            s = 2.7 * np.round(s / 2.7) + 1.35
            xy0 = road_p + (7.0 / 2 + 1.0 + 2.5) * nrm + s * road_d
            xy = np.repeat(xy0[None], F, axis=0)
            yaw = np.full(F, np.arctan2(nrm[1], nrm[0]) + (np.pi if rng.random() < 0.5 else 0.0))
            actors.append(Actor(next_id, CAR, SIZES[CAR], xy, yaw, pick(CAR_PAINT, 3), "parked"))
            next_id += 1

    # walkers
    t_rel = frame_times - frame_times[0]
    dtf = np.diff(t_rel, prepend=t_rel[0])
    placed: list[Array] = [hider_xy]
    for _ in range(scene.n_pedestrians - 1):
        best = None
        for _attempt in range(25):
            k0 = int(rng.integers(0, F))
            uv = np.array(
                [[rng.uniform(0.12, 0.88) * camera.width, rng.uniform(0.15, 0.9) * camera.height]]
            )
            near = rng.random() < scene.near_fraction
            if near:
                uv[0, 1] = rng.uniform(0.75, 0.95) * camera.height
            if near:
                start = _ground_hits(Os[k0], camera.rays(uv) @ Rs[k0].T)[0]
                area_c, area_r = start, 1e9
            elif scene.court and court_c is not None and rng.random() < 0.7:
                cc = court_c + (rng.random(2) - 0.5) * np.array([20.0, 11.0])
                start = cc
                area_c, area_r = court_c, 9.0
            else:
                start = _ground_hits(Os[k0], camera.rays(uv) @ Rs[k0].T)[0]
                area_c, area_r = C[k0], max(0.6 * half_w, 4.0)
            sp = rng.uniform(*scene.pedestrian_speed_mps)
            if scene.court:
                sp *= rng.choice([1.0, 1.0, 0.4])
            head = rng.uniform(-np.pi, np.pi)
            if near:  # along with the drone
                fw = Rs[k0][:2, 2]
                head = float(np.arctan2(fw[1], fw[0]) + rng.uniform(-0.4, 0.4))
                sp = max(sp, 0.9 * scene.speed_mps)
            turn_rms = 0.5 if scene.court else 0.2
            ff = rng.uniform(0.05, 0.4, 3)
            phs = rng.uniform(0, 2 * np.pi, 3)
            omega = turn_rms * np.sum(np.sin(2 * np.pi * ff[:, None] * t_rel + phs[:, None]), 0)
            xy = np.zeros((F, 2))
            yaw = np.zeros(F)
            # integrate forwards and backwards from frame k0
            for direction in (1, -1):
                p, h = start.copy(), head
                rng_k = range(k0, F) if direction == 1 else range(k0, -1, -1)
                for k in rng_k:
                    if k != k0:
                        dtk = dtf[k] if direction == 1 else dtf[k + 1]
                        to_c = area_c - p
                        dc = float(np.linalg.norm(to_c))
                        steer = 0.0
                        if dc > area_r:
                            want = (
                                np.arctan2(to_c[1], to_c[0])
                                if direction == 1
                                else np.arctan2(-to_c[1], -to_c[0])
                            )
                            steer = 0.6 * np.angle(np.exp(1j * (want - h)))
                        h = h + (omega[k] * direction + steer) * dtk
                        p = p + direction * sp * dtk * np.array([np.cos(h), np.sin(h)])
                    xy[k] = p
                    yaw[k] = h
            if blocked(xy, 0.8):
                continue
            sep = min(float(np.min(np.linalg.norm(xy - q, axis=1))) for q in placed)
            if road_p is not None and road_d is not None:
                # pedestrians cross the road but do not walk along it
                pass
            if best is None or sep > best[0]:
                best = (sep, xy, yaw)
            if sep > 1.0:
                break
        if best is None:
            continue
        _, xy, yaw = best
        placed.append(xy)
        cols = np.stack([pick(TROUSERS, 1)[0], pick(SHIRTS, 1)[0], pick(HAIR, 1)[0]])
        actors.append(Actor(next_id, PEDESTRIAN, SIZES[PEDESTRIAN], xy, yaw, cols, "walker"))
        next_id += 1

    # textured extent: every frame's footprint, plus a margin
    pts = [np.zeros((1, 2))]
    for k in range(0, F, max(F // 20, 1)):
        pts.append(_ground_hits(Os[k], camera.rays(corners) @ Rs[k].T, max_horiz=120.0))
    allp = np.concatenate(pts + [a.xy for a in actors])
    x0, y0 = allp.min(axis=0) - 15.0
    x1, y1 = allp.max(axis=0) + 15.0
    hide = {
        "actor_id": 1,
        "billboard_id": sid - 1,
        "frame_index": kh,
        "target_hidden_frames": target,
        "geometric_hidden_frames": hidden_frames(bb_w),
        "billboard_width_m": bb_w,
        "billboard_height_m": Hb,
    }
    feats = TextureFeatures(tuple(roads), court, tuple(plazas))
    return Layout(terrain, tuple(actors), tuple(statics), feats,
                  (float(x0), float(y0), float(x1), float(y1)), hide)  # fmt: skip
