"""Test-bed layouts (issue 11): a road up a long ramp, a plaza with a terrace step, a flat field.

:func:`eyesky.sim.actors.make_layout` hands a scene with a :class:`~eyesky.sim.scenes.BedLayout`
to :func:`make_testbed_layout`.  The paper scenes' billboard and hider are left out; what each
test bed needs is placed around where the camera looks, as in :mod:`eyesky.sim.actors`:

- ``road_ramp``: a slope band across the view, uphill away from the camera, starting
  ``ramp_ahead_m`` ahead of the mid-video camera and ``ramp_length_m`` long.  A two-lane road
  runs along the view and up the ramp; vehicles drive both lanes (one speed per lane, so
  nobody overtakes), parked cars stand on the road's parking strip on both sides of the
  ramp's foot and in a car park on the level part, pedestrians walk the road's sidewalks,
  buildings stand beside it (one on the level, one on the ramp).
- ``plaza_terrace``: a paved plaza.  A terrace (a plateau with a steep edge ``step_edge_m``
  wide) beside the early view, and beyond it a ramp band rising 2-3 m to an upper level that
  the view reaches later.  People walk on the lower level, on the terrace top and on the ramp
  and the upper level; none crosses the terrace's edge (they turn back at it).
- ``flat_field``: a meadow, flat everywhere; people walk where the camera looks over the
  video (with yaw swings the view sweeps, so they spread around the course).

An object's position is the ground point under its centre, on the true terrain (FORMATS "An
object's position"), as for the paper scenes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from eyesky.records import Camera
from eyesky.sim.actors import (
    BUS,
    BUS_PAINT,
    CAR,
    CAR_PAINT,
    HAIR,
    PEDESTRIAN,
    SHIRTS,
    SIZES,
    STATIC_ID0,
    TROUSERS,
    Actor,
    Layout,
    Static,
    _box_on_ground,
    _ground_hits,
)
from eyesky.sim.drone import DronePath
from eyesky.sim.scenes import BedLayout, SceneParams
from eyesky.sim.terrain import Plateau, Ramp, Terrain
from eyesky.sim.texture import TextureFeatures

Array = NDArray[np.float64]

FLAT_RADIUS = 6.0  # [m] flat ground around home, as the paper scenes
ROAD_WIDTH = 7.0  # [m] as the paper scenes' road (two 3.5 m lanes)


@dataclass(frozen=True)
class _View:
    """Where the camera looks: per frame (F,) ``Rs`` (F, 3, 3), ``Os`` (F, 3), ``centre`` (F, 2)
    the optical axis on z = 0 [m]; at mid-video (frame ``kmid``) the horizontal ``heading``
    and ``right`` unit vectors and ``half_w`` the half width of the footprint's bottom edge."""

    t: Array
    Rs: Array
    Os: Array
    centre: Array
    kmid: int
    heading: Array
    right: Array
    half_w: float
    corners: Array

    @classmethod
    def of(cls, path: DronePath, camera: Camera, frame_times: Array) -> _View:
        Rs = path.world_R_cam(frame_times)
        Os = path.position(frame_times)
        F = len(frame_times)
        C = np.stack([_ground_hits(Os[k], Rs[k][None, :, 2])[0] for k in range(F)])
        kmid = F // 2
        fw = Rs[kmid][:2, 2]
        heading = fw / np.linalg.norm(fw)
        right = np.array([heading[1], -heading[0]])
        W, H = camera.width - 1.0, camera.height - 1.0
        corners = np.array([[0, 0], [W, 0], [W, H], [0, H]], float)
        foot = _ground_hits(Os[kmid], camera.rays(corners) @ Rs[kmid].T)
        half_w = float(np.linalg.norm(foot[2] - foot[3]) / 2)
        return cls(frame_times, Rs, Os, C, kmid, heading, right, half_w, corners)


def make_testbed_layout(
    scene: SceneParams,
    path: DronePath,
    camera: Camera,
    frame_times: Array,
    rng: np.random.Generator,
) -> Layout:
    """Draw the terrain and objects of a test-bed scene (see the module doc)."""
    bed = scene.testbed
    if bed is None:
        raise ValueError(f"scene {scene.name!r} is not a test bed")
    view = _View.of(path, camera, frame_times)
    extra = np.zeros((0, 2))
    if bed.kind == "road_ramp":
        terrain, actors, statics, feats = _road_ramp(scene, bed, view, rng)
        # the view reaches past 120 m here: texture (and height grid) up the whole ramp, so
        # the ground seen near the horizon is the terrain's own, not the grid's border
        (r,) = terrain.ramps
        ur, top = _unit(r.azimuth), r.start + r.length + r.blend
        O = view.Os[view.kmid][:2]
        base = O + ur * (top - float(O @ ur))
        extra = base + np.outer([-1.0, 1.0], view.right) * (top - float(O @ ur))
    elif bed.kind == "plaza_terrace":
        terrain, actors, statics, feats = _plaza_terrace(scene, bed, view, camera, rng)
    elif bed.kind == "flat_field":
        terrain = Terrain((), (), flat_radius=FLAT_RADIUS)
        actors = _field_walkers(scene, view, camera, rng)
        statics, feats = [], TextureFeatures()
    else:
        raise ValueError(f"unknown test-bed kind {bed.kind!r}")
    return Layout(terrain, tuple(actors), tuple(statics), feats,
                  _extent(view, camera, actors, extra), {})  # fmt: skip


# -- helpers ----------------------------------------------------------------------------------


def _unit(angle: float) -> Array:
    return np.array([np.cos(angle), np.sin(angle)])


def _angle(v: Array) -> float:
    return float(np.arctan2(v[1], v[0]))


def _person_colours(rng: np.random.Generator) -> Array:
    return np.stack([TROUSERS[int(rng.integers(len(TROUSERS)))],
                     SHIRTS[int(rng.integers(len(SHIRTS)))],
                     HAIR[int(rng.integers(len(HAIR)))]])  # fmt: skip


def _paint(rng: np.random.Generator, pal: list[Array]) -> Array:
    return np.stack([pal[int(i)] for i in rng.integers(0, len(pal), 3)])


def _extent(
    view: _View, camera: Camera, actors: list[Actor], extra: Array
) -> tuple[float, float, float, float]:
    """The textured ground: every sampled frame's footprint (to 120 m), every path and the
    ``extra`` points (N, 2), plus 15 m."""
    F = len(view.t)
    pts = [np.zeros((1, 2)), extra]
    for k in range(0, F, max(F // 40, 1)):
        pts.append(_ground_hits(view.Os[k], camera.rays(view.corners) @ view.Rs[k].T, 120.0))
    allp = np.concatenate(pts + [a.xy for a in actors])
    x0, y0 = allp.min(axis=0) - 15.0
    x1, y1 = allp.max(axis=0) + 15.0
    return float(x0), float(y0), float(x1), float(y1)


def _walk(
    start: Array,
    k0: int,
    head: float,
    speed: float,
    t: Array,
    rng: np.random.Generator,
    area_c: Array,
    area_r: float,
    allowed: Callable[[Array], bool] | None = None,
    turn_rms: float = 0.2,
) -> tuple[Array, Array]:
    """A walker's (F, 2) path and (F,) heading, integrated both ways from frame ``k0``.

    Constant speed [m/s]; the heading turns with a smooth random rate [rad/s] and is pulled
    back towards ``area_c`` beyond ``area_r`` [m] (as the paper scenes' walkers).  A step
    that would leave ``allowed`` ground is not taken: the walker turns round instead.
    """
    F = len(t)
    t_rel = t - t[0]
    dt = np.diff(t_rel, prepend=t_rel[0])
    ff = rng.uniform(0.05, 0.4, 3)
    phs = rng.uniform(0, 2 * np.pi, 3)
    omega = turn_rms * np.sum(np.sin(2 * np.pi * ff[:, None] * t_rel + phs[:, None]), 0)
    xy = np.zeros((F, 2))
    yaw = np.zeros(F)
    for direction in (1, -1):
        p, h = np.array(start, float), float(head)
        for k in range(k0, F) if direction == 1 else range(k0, -1, -1):
            if k != k0:
                dtk = dt[k] if direction == 1 else dt[k + 1]
                to_c = area_c - p
                steer = 0.0
                if float(np.linalg.norm(to_c)) > area_r:
                    want = _angle(to_c if direction == 1 else -to_c)
                    steer = 0.6 * float(np.angle(np.exp(1j * (want - h))))
                h = h + (omega[k] * direction + steer) * dtk
                q = p + direction * speed * dtk * _unit(h)
                if allowed is not None and not allowed(q):
                    h += np.pi
                else:
                    p = q
            xy[k] = p
            yaw[k] = h
    return xy, yaw


def _image_ground_point(view: _View, camera: Camera, rng: np.random.Generator) -> tuple[int, Array]:
    """A random frame and the flat-ground point under a random pixel of it (as the paper
    scenes place their walkers: away from the image border)."""
    F = len(view.t)
    k0 = int(rng.integers(0, F))
    uv = np.array([[rng.uniform(0.12, 0.88) * camera.width,
                    rng.uniform(0.15, 0.9) * camera.height]])  # fmt: skip
    return k0, _ground_hits(view.Os[k0], camera.rays(uv) @ view.Rs[k0].T)[0]


def _separation(xy: Array, placed: list[Array]) -> float:
    if not placed:
        return np.inf
    return min(float(np.min(np.linalg.norm(xy - q, axis=1))) for q in placed)


# -- road_ramp --------------------------------------------------------------------------------


def _road_ramp(
    scene: SceneParams, bed: BedLayout, view: _View, rng: np.random.Generator
) -> tuple[Terrain, list[Actor], list[Static], TextureFeatures]:
    F = len(view.t)
    O = view.Os[view.kmid][:2]
    u = view.heading
    ahead = float(rng.uniform(*bed.ramp_ahead_m))
    length = float(rng.uniform(*scene.ramp_length_m))
    grade = float(np.tan(np.radians(rng.uniform(*scene.ramp_deg))))
    start = max(float(O @ u) + ahead, FLAT_RADIUS + 2.0)
    ramp = Ramp(_angle(u), start, length, grade, blend=4.0)
    terrain = Terrain((ramp,), (), flat_radius=FLAT_RADIUS)

    # the road, in its own coordinates: along a (unit d, 0 at the ramp's foot), left b (unit n)
    d = _unit(_angle(u) + float(rng.uniform(-0.1, 0.1)))
    n = np.array([-d[1], d[0]])
    p0 = O + u * (start - float(O @ u)) + view.right * float(rng.uniform(-8.0, 8.0))

    def at(a: Array | float, b: Array | float) -> Array:
        return p0 + np.multiply.outer(np.atleast_1d(a), d) + np.multiply.outer(np.atleast_1d(b), n)

    t_mid = view.t - view.t[view.kmid]
    actors: list[Actor] = []
    next_id = 1

    # traffic on both lanes: lane +1 drives along d on the right (-n) side
    vehicles = [CAR] * scene.n_cars + [BUS] * scene.n_buses
    rng.shuffle(vehicles)
    lanes = {1: [c for j, c in enumerate(vehicles) if j % 2 == 0],
             -1: [c for j, c in enumerate(vehicles) if j % 2 == 1]}  # fmt: skip
    for lane, cats in lanes.items():
        sp = float(rng.uniform(*scene.car_speed_mps))
        if BUS in cats:
            sp = min(sp, scene.bus_speed_mps[1])
        a_next = float(rng.uniform(-26.0, -20.0))  # where each is at mid-video, in turn
        for cat in cats:
            a0 = a_next + SIZES[cat][0] / 2
            a_next = a0 + SIZES[cat][0] / 2 + float(rng.uniform(5.0, 12.0))
            xy = at(a0 + lane * sp * t_mid, -1.75 * lane)
            yaw = np.full(F, _angle(lane * d))
            pal = CAR_PAINT if cat == CAR else BUS_PAINT
            actors.append(Actor(next_id, cat, SIZES[cat], xy, yaw, _paint(rng, pal), "driver"))
            next_id += 1

    # parked: the strip on the road's left, bays every 2.7 m over a in (-30, 30) (the
    # texture's bays), on both sides of the ramp's foot; and a car park on the level part
    n_lot = scene.n_parked_cars // 2
    n_strip = scene.n_parked_cars - n_lot
    bays = -30.0 + 1.35 + 2.7 * np.arange(22)
    level_bays, ramp_bays = bays[bays < -4.0], bays[bays > 4.0]
    picks = list(rng.choice(level_bays, (n_strip + 1) // 2, replace=False)) + list(
        rng.choice(ramp_bays, n_strip // 2, replace=False)
    )
    b_strip = ROAD_WIDTH / 2 + 1.0 + 2.5
    for a in picks:
        xy = np.tile(at(float(a), b_strip), (F, 1))
        flip = np.pi if rng.random() < 0.5 else 0.0
        yaw = np.full(F, _angle(n) + flip)
        actors.append(Actor(next_id, CAR, SIZES[CAR], xy, yaw, _paint(rng, CAR_PAINT), "parked"))
        next_id += 1
    lot_a, lot_b = float(rng.uniform(-22.0, -15.0)), b_strip + 2.5 + 1.5 + 6.5
    lot_half = (8.0, 6.5)
    spots = [(lot_a + s, lot_b + r) for s in np.arange(-6.75, 7.0, 2.7) for r in (-3.5, 3.5)]
    for j in rng.choice(len(spots), n_lot, replace=False):
        a, b = spots[int(j)]
        xy = np.tile(at(a, b), (F, 1))
        yaw = np.full(F, _angle(n if b > lot_b else -n))
        actors.append(Actor(next_id, CAR, SIZES[CAR], xy, yaw, _paint(rng, CAR_PAINT), "parked"))
        next_id += 1

    # pedestrians on the sidewalks, both ways, on the level and on the ramp
    for j in range(scene.n_pedestrians):
        b = -(ROAD_WIDTH / 2 + 1.2) if j % 2 == 0 else lot_b - lot_half[1] - 0.7
        b += float(rng.uniform(-0.4, 0.4))
        a0 = float(rng.uniform(-25.0, 40.0))
        sgn = float(rng.choice([-1.0, 1.0]))
        sp = float(rng.uniform(*scene.pedestrian_speed_mps))
        wob = 0.3 * np.sin(2 * np.pi * rng.uniform(0.05, 0.15) * t_mid + rng.uniform(0, 6.3))
        xy = at(a0 + sgn * sp * t_mid, b + wob)
        yaw = np.full(F, _angle(sgn * d))
        actors.append(Actor(next_id, PEDESTRIAN, SIZES[PEDESTRIAN], xy, yaw,
                            _person_colours(rng), "walker"))  # fmt: skip
        next_id += 1

    # buildings on the road's right, beyond the sidewalk: one on the level, one on the ramp
    statics: list[Static] = []
    plazas = [(tuple(at(lot_a, lot_b)[0]), _angle(d), lot_half[0], lot_half[1])]
    for i in range(scene.n_buildings):
        size = (float(rng.uniform(14, 22)), float(rng.uniform(10, 15)), float(rng.uniform(7, 12)))
        a = float(rng.uniform(-22.0, -10.0) if i % 2 == 0 else rng.uniform(12.0, 30.0))
        b = -(ROAD_WIDTH / 2 + 1.2 + 4.0 + size[1] / 2 + float(rng.uniform(0.0, 4.0)))
        c = at(a, b)[0]
        colour = np.array(rng.choice([[0.75, 0.78, 0.8], [0.55, 0.6, 0.7], [0.7, 0.72, 0.62]]))
        sid = STATIC_ID0 + i
        box = _box_on_ground(terrain, np.array([c[0], c[1], 0.0]), _angle(d), size, "building",
                             colour, sid)  # fmt: skip
        statics.append(Static(sid, "building", box))
        plazas.append(((float(c[0]), float(c[1])), _angle(d), size[0] / 2 + 2, size[1] / 2 + 2))
    roads = (((float(p0[0]), float(p0[1])), (float(d[0]), float(d[1])), ROAD_WIDTH),)
    return terrain, actors, statics, TextureFeatures(roads, None, tuple(plazas))


# -- plaza_terrace ----------------------------------------------------------------------------


def _plaza_terrace(
    scene: SceneParams, bed: BedLayout, view: _View, camera: Camera, rng: np.random.Generator
) -> tuple[Terrain, list[Actor], list[Static], TextureFeatures]:
    F = len(view.t)
    C = view.centre
    side = float(rng.choice([-1.0, 1.0]))
    edge = bed.step_edge_m

    # the terrace beside the early view, kept off home
    H = float(rng.uniform(*scene.plateau_height_m))
    hx, hy = (float(v) for v in rng.uniform(*scene.plateau_half_m, size=2))
    p_yaw = float(rng.uniform(0, np.pi))
    pc = C[int(F * 0.3)] + view.right * side * float(rng.uniform(0.2, 0.5)) * view.half_w
    for _ in range(60):
        pl = Plateau(float(pc[0]), float(pc[1]), hx, hy, p_yaw, H, edge=edge, corner=2.0)
        if float(pl.sdf(np.array(0.0), np.array(0.0))) > edge / 2 + FLAT_RADIUS:
            break
        pc = pc + 2.0 * pc / max(float(np.linalg.norm(pc)), 1e-6)

    # the ramp band up to the upper level: beyond the terrace along its direction
    rise = float(rng.uniform(*scene.plateau_height_m))
    grade = float(np.tan(np.radians(rng.uniform(*scene.ramp_deg))))
    length = rise / grade
    ur = _unit(_angle(view.heading) + float(rng.uniform(-0.4, 0.4)))
    start = float(C[min(int(F * 0.65), F - 1)] @ ur) - length / 2 + float(rng.uniform(-2.0, 2.0))
    clear = float(pc @ ur) + np.hypot(hx, hy) + edge / 2 + 2.0
    start = max(start, clear, FLAT_RADIUS + 2.0)
    ramp = Ramp(_angle(ur), start, length, grade, blend=3.0)
    terrain = Terrain((ramp,), (pl,), flat_radius=FLAT_RADIUS)

    def on_top(q: Array) -> bool:
        return float(pl.sdf(q[0], q[1])) < -(edge / 2 + 0.3)

    def off_terrace(q: Array) -> bool:
        return float(pl.sdf(q[0], q[1])) > edge / 2 + 0.3

    # people: a third on the terrace top, a third on the ramp and the upper level, the rest on
    # the lower level; each keeps to its side of the terrace's edge
    n = scene.n_pedestrians
    n_top = round(n / 3)
    n_up = round(n / 3)
    want = ["top"] * n_top + ["up"] * n_up + ["low"] * (n - n_top - n_up)
    actors: list[Actor] = []
    placed: list[Array] = []
    R_pl = np.array([[np.cos(p_yaw), -np.sin(p_yaw)], [np.sin(p_yaw), np.cos(p_yaw)]])
    for level in want:

        def draw(level: str = level) -> tuple[Array, Array] | None:
            if level == "top":
                m = edge / 2 + 1.0
                loc = rng.uniform([-hx + m, -hy + m], [hx - m, hy - m])
                start_xy = pc + R_pl @ loc
                k0 = int(rng.integers(0, F))
                area_c, area_r, allowed = pc, max(min(hx, hy) - m, 1.0), on_top
            else:
                k0, start_xy = _image_ground_point(view, camera, rng)
                h0 = float(terrain.height(*start_xy))
                if not off_terrace(start_xy) or (level == "up") != (h0 > 0.3):
                    return None
                area_c, area_r, allowed = start_xy, 5.0, off_terrace
            if not allowed(start_xy):
                return None
            sp = float(rng.uniform(*scene.pedestrian_speed_mps))
            head = float(rng.uniform(-np.pi, np.pi))
            return _walk(start_xy, k0, head, sp, view.t, rng, area_c, area_r, allowed, 0.3)

        _add_walker(actors, placed, _spread_walk(draw, placed, 60), rng)

    # paving: the plaza around the flight, the terrace top with its own joints
    cm = C[view.kmid]
    plazas = (
        ((float(cm[0]), float(cm[1])), _angle(view.heading), 40.0, 32.0),
        ((float(pc[0]), float(pc[1])), p_yaw, hx, hy),
    )
    return terrain, actors, [], TextureFeatures((), None, plazas)


# -- flat_field -------------------------------------------------------------------------------


def _field_walkers(
    scene: SceneParams, view: _View, camera: Camera, rng: np.random.Generator
) -> list[Actor]:
    actors: list[Actor] = []
    placed: list[Array] = []
    for _ in range(scene.n_pedestrians):

        def draw() -> tuple[Array, Array]:
            k0, start_xy = _image_ground_point(view, camera, rng)
            sp = float(rng.uniform(*scene.pedestrian_speed_mps))
            head = float(rng.uniform(-np.pi, np.pi))
            return _walk(start_xy, k0, head, sp, view.t, rng, start_xy, 5.0)

        _add_walker(actors, placed, _spread_walk(draw, placed, 25), rng)
    return actors


def _spread_walk(
    draw: Callable[[], tuple[Array, Array] | None], placed: list[Array], attempts: int
) -> tuple[Array, Array] | None:
    """Up to ``attempts`` candidate walks ``(xy, yaw)`` from ``draw`` (None: rejected): the
    first more than 1 m from every placed walker throughout, else the farthest; None if all
    were rejected."""
    best: tuple[float, Array, Array] | None = None
    for _attempt in range(attempts):
        walk = draw()
        if walk is None:
            continue
        xy, yaw = walk
        sep = _separation(xy, placed)
        if best is None or sep > best[0]:
            best = (sep, xy, yaw)
        if sep > 1.0:
            break
    return None if best is None else (best[1], best[2])


def _add_walker(
    actors: list[Actor],
    placed: list[Array],
    walk: tuple[Array, Array] | None,
    rng: np.random.Generator,
) -> None:
    """A pedestrian on ``walk`` (nothing if None), with its own clothes' colours."""
    if walk is None:
        return
    xy, yaw = walk
    placed.append(xy)
    actors.append(Actor(len(actors) + 1, PEDESTRIAN, SIZES[PEDESTRIAN], xy, yaw,
                        _person_colours(rng), "walker"))  # fmt: skip


__all__ = ["make_testbed_layout"]
