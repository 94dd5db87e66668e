"""The map of a run in 3D (open3d): ground, camera path, object tracks and their uncertainty.

:func:`build_map` turns a run folder into a :class:`MapScene` of open3d geometries:

- ``ground``: one patch per plane of ``ground.json`` (FORMATS.md "ground.json", read with
  :func:`~eyesky.io.outputs.read_ground`; a light-grey triangle mesh) and a grid on it for
  scale (``ground_grid``).  A plane is the height field through its ``point``
  ``(east0, north0, up0)`` with unit up-normal ``n``::

      up(e, n) = up0 - (n_e (e - east0) + n_n (n - north0)) / n_up

  drawn over its ``extent`` only (a local plane: its 12 m cell), or, without one (the flat
  model), over the objects and the camera path.  Where a region has several planes (time
  spans), its newest is drawn.  A plane too steep to be drawn as a height field
  (n_up < 0.1) is skipped with a warning.  The legacy renderer has no transparency, so the
  ground is opaque (and drawn unlit in the PNG).
- ``camera_path`` (line set through ``camera.tum``) and ``frustums`` (a few schematic
  pyramids along it: 60° wide, 4:3, the optical axis as their height).
- ``tracks``: each object's positions from ``objects.csv`` in frame order, a polyline in the
  track's colour (:mod:`eyesky.viz.colours`, the same as in the overlay video), and
  ``track_points`` (a point where a track has a single estimate, and each track's last one).
- ``uncertainty``: 1-σ ellipsoids (axes sigma_east, sigma_north, sigma_up — the diagonal
  ``objects.csv`` stores) at a few positions per track, where all σ are finite, drawn as
  their three principal ellipses in a lighter shade of the track's colour (a full
  wireframe would hide the track it surrounds; the legacy renderer has no transparency).

Labels: open3d's legacy renderer has no 3D text, so :class:`MapScene` carries the track ids
as :class:`Label` points (above each track's last position) and :func:`render_png` draws them
into the picture after rendering, projected with the very camera open3d rendered with.  The
interactive :func:`show` window has no labels (it logs the ids and colours instead).

open3d is imported inside the functions, never at module import: it needs the system
library libusb-1.0-0, and a missing one must be a clear :class:`DependencyError`.
Headless rendering uses the legacy ``Visualizer`` with a hidden window, which open3d-cpu
0.20 backs with Mesa's EGL when there is no display (``OffscreenRenderer`` is far slower
on CPU-only machines and is not used).
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eyesky.errors import DependencyError, EyeskyError
from eyesky.io.outputs import GroundMap, GroundPlaneRecord, read_ground, read_objects, read_tum
from eyesky.records import Trajectory
from eyesky.viz.colours import CAMERA_RGB, GRID_RGB, GROUND_RGB, track_colour

logger = logging.getLogger(__name__)

LIBUSB_HINT = "open3d needs the system library libusb-1.0-0: apt-get install libusb-1.0-0"
EGL_HINT = (
    "open3d cannot open a hidden render window: without a display it renders through Mesa "
    "EGL (apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1); with DISPLAY set, "
    "check that the X server is reachable, or unset DISPLAY"
)
FRUSTUM_RGB: tuple[float, float, float] = (0.15, 0.25, 0.65)
#: Frustums drawn along the camera path (first and last pose included).
N_FRUSTUMS = 6
#: Uncertainty ellipsoids drawn per track (evenly spaced over its estimates, last included).
N_ELLIPSOIDS = 6
#: Vertical field of view of the rendering camera [deg] and its elevation above the
#: horizon [deg] (oblique, from above and behind the camera path).
VIEW_VFOV_DEG = 45.0
VIEW_ELEVATION_DEG = 50.0
VIEW_AZIMUTH_DEG = 35.0
#: At most this many object and camera positions steer the view fit.
N_FOCUS = 4000


def _open3d() -> Any:
    """``import open3d``, turning a missing system library into a :class:`DependencyError`."""
    try:
        import open3d
    except (OSError, ImportError) as e:
        if "libusb" in str(e):
            raise DependencyError(None, LIBUSB_HINT) from None
        raise DependencyError(None, f"open3d cannot be imported ({e})") from None
    return open3d


@dataclass(frozen=True)
class Label:
    """A text to draw at a world point: ``world_p`` (3,) ENU [m], ``rgb`` in [0, 1]."""

    text: str
    world_p: np.ndarray
    rgb: tuple[float, float, float]


@dataclass(frozen=True)
class View:
    """A viewpoint: the camera at ``eye`` looking at ``lookat``, ``up`` roughly world up [m]."""

    eye: np.ndarray
    lookat: np.ndarray
    up: np.ndarray
    vfov_deg: float = VIEW_VFOV_DEG

    def cam_T_world(self) -> np.ndarray:
        """4×4 world -> camera (OpenCV optical: x right, y down, z forward), as open3d wants."""
        z = self.lookat - self.eye
        z = z / np.linalg.norm(z)
        x = np.cross(z, self.up)
        if np.linalg.norm(x) < 1e-9:  # looking straight along up: any right vector will do
            x = np.cross(z, np.array([0.0, 1.0, 0.0]))
        x = x / np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z])  # rows: camera axes in world
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = -R @ self.eye
        return T


@dataclass(frozen=True)
class MapScene:
    """A run's map: open3d geometries by name, labels, and a viewpoint that fits them.

    ``geometries``: name -> open3d geometry (names in the module docstring; a name is absent
    when there is nothing to draw).  ``track_ids``: the tracks drawn.  ``bounds``: (2, 3)
    min and max ENU corner of the objects and the camera path [m]; ``focus``: (M, 3) those
    positions (at most ``N_FOCUS``), which the view fits.  ``back``: (3,) unit
    vector from the scene towards the viewer (above and behind the camera path).
    ``spacing``: the sampling step used by :func:`sample_points` for lines [m].
    """

    geometries: dict[str, Any]
    labels: tuple[Label, ...]
    track_ids: tuple[int, ...]
    bounds: np.ndarray
    focus: np.ndarray
    back: np.ndarray
    spacing: float
    info: dict[str, Any] = field(default_factory=dict)

    def view(self, width: int = 1280, height: int = 720) -> View:
        """The oblique view that fits :attr:`focus` in a ``width`` × ``height`` picture."""
        return fit_view(self.focus, self.back, width / height)


# --- building ----------------------------------------------------------------------------------


def build_map(run_dir: str | Path) -> MapScene:
    """Read a run folder (``objects.csv``, ``camera.tum``, ``ground.json``) into a scene.

    ``objects.csv`` and ``camera.tum`` are required; without ``ground.json`` the ground is
    the plane up = 0 (with a warning).  Raises :class:`EyeskyError` for missing or bad
    files (a bad ``ground.json`` included) or a run with neither object estimates nor
    camera poses, and :class:`DependencyError` when open3d cannot be imported.
    """
    o3d = _open3d()
    run = Path(run_dir)
    if not run.is_dir():
        raise EyeskyError(run, "run folder not found")
    objects = read_objects(run / "objects.csv")
    traj = read_tum(run / "camera.tum")
    ground_path = run / "ground.json"
    if ground_path.is_file():
        ground = read_ground(ground_path)
    else:
        logger.warning("%s not found: drawing the ground as the plane up = 0", ground_path)
        ground = GroundMap.flat(0.0, 0.0, 0.0)

    tracks: dict[int, list[tuple[int, np.ndarray, np.ndarray]]] = {}
    for o in objects:
        if np.all(np.isfinite(o.world_p_obj)):
            tracks.setdefault(o.id, []).append((o.frame, o.world_p_obj, o.sigma))
    for rows in tracks.values():
        rows.sort(key=lambda r: r[0])
    obj_p = (
        np.array([p for rows in tracks.values() for _, p, _ in rows])
        if tracks
        else np.zeros((0, 3))
    )
    content = np.concatenate([obj_p, traj.world_p_cam]).reshape(-1, 3)
    if len(content) == 0:
        raise EyeskyError(run, "nothing to map: no object estimates and no camera poses")
    bounds = np.stack([content.min(axis=0), content.max(axis=0)])
    diag = max(float(np.linalg.norm(bounds[1] - bounds[0])), 10.0)
    spacing = diag / 2000.0

    geoms: dict[str, Any] = {}
    mesh, grid, n_planes = _ground(o3d, ground, content, diag, where=ground_path)
    if mesh is not None:
        geoms["ground"] = mesh
        geoms["ground_grid"] = grid
    if len(traj) >= 2:
        geoms["camera_path"] = _polyline(o3d, traj.world_p_cam, CAMERA_RGB)
    if len(traj) >= 1:
        geoms["frustums"] = _frustums(o3d, traj, size=0.03 * diag)

    labels: list[Label] = []
    segs_p: list[np.ndarray] = []
    segs_c: list[tuple[float, float, float]] = []
    point_p: list[np.ndarray] = []
    point_c: list[tuple[float, float, float]] = []
    ell_p: list[np.ndarray] = []
    ell_l: list[np.ndarray] = []
    ell_c: list[np.ndarray] = []
    unit_p, unit_l = _unit_rings()
    n_ell_points = 0
    for tid in sorted(tracks):
        rows = tracks[tid]
        rgb = track_colour(tid)
        p = np.array([r[1] for r in rows])
        sig = np.array([r[2] for r in rows])
        if len(p) >= 2:
            segs_p.append(p)
            segs_c.append(rgb)
        point_p.append(p[-1])
        point_c.append(rgb)
        labels.append(Label(str(tid), p[-1] + np.array([0.0, 0.0, 0.02 * diag]), rgb))
        pick = np.unique(np.linspace(0, len(p) - 1, min(N_ELLIPSOIDS, len(p))).round().astype(int))
        light = tuple(0.6 * c + 0.4 for c in rgb)
        for i in pick:
            s = sig[i]
            if not (np.all(np.isfinite(s)) and np.all(s > 0)):
                continue
            ell_p.append(unit_p * s + p[i])
            ell_l.append(unit_l + n_ell_points)
            ell_c.append(np.tile(light, (len(unit_l), 1)))
            n_ell_points += len(unit_p)
    if segs_p:
        geoms["tracks"] = _polylines(o3d, segs_p, segs_c)
    if point_p:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(point_p)))
        pc.colors = o3d.utility.Vector3dVector(np.array(point_c))
        geoms["track_points"] = pc
    if ell_p:
        ls = o3d.geometry.LineSet(
            o3d.utility.Vector3dVector(np.concatenate(ell_p)),
            o3d.utility.Vector2iVector(np.concatenate(ell_l)),
        )
        ls.colors = o3d.utility.Vector3dVector(np.concatenate(ell_c))
        geoms["uncertainty"] = ls

    back = _view_direction(traj, bounds)
    info = {
        "objects": len(objects),
        "tracks": len(tracks),
        "camera_poses": len(traj),
        "ground_planes": n_planes,
        "ellipsoids": len(ell_p),
    }
    logger.debug("%s: map %s", run, info)
    return MapScene(
        geometries=geoms,
        labels=tuple(labels),
        track_ids=tuple(sorted(tracks)),
        bounds=bounds,
        focus=_focus(content),
        back=back,
        spacing=spacing,
        info=info,
    )


def _focus(content: np.ndarray) -> np.ndarray:
    """At most ``N_FOCUS`` of ``content`` (M, 3), always keeping each axis's extremes."""
    if len(content) <= N_FOCUS:
        return content.copy()
    keep = np.r_[content.argmin(axis=0), content.argmax(axis=0)]
    stride = content[:: math.ceil(len(content) / (N_FOCUS - 6))]
    return np.concatenate([stride, content[keep]])


def _unit_rings(segments: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """The unit sphere's three principal circles (EN, EU, NU planes): points and lines."""
    a = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    c, s, z = np.cos(a), np.sin(a), np.zeros(segments)
    p = np.concatenate([np.stack([c, s, z], 1), np.stack([c, z, s], 1), np.stack([z, c, s], 1)])
    k = np.arange(segments)
    ring = np.stack([k, (k + 1) % segments], axis=1)
    lines = np.concatenate([ring + r * segments for r in range(3)]).astype(np.int32)
    return p, lines


def _polyline(o3d: Any, p: np.ndarray, rgb: tuple[float, float, float]) -> Any:
    return _polylines(o3d, [p], [rgb])


def _polylines(o3d: Any, parts: list[np.ndarray], rgbs: list[tuple[float, float, float]]) -> Any:
    """One line set holding several polylines, each in its own colour."""
    pts, lines, cols = [], [], []
    n = 0
    for p, rgb in zip(parts, rgbs, strict=True):
        k = np.arange(len(p) - 1)
        pts.append(p)
        lines.append(np.stack([k, k + 1], axis=1) + n)
        cols.append(np.tile(rgb, (len(p) - 1, 1)))
        n += len(p)
    ls = o3d.geometry.LineSet(
        o3d.utility.Vector3dVector(np.concatenate(pts)),
        o3d.utility.Vector2iVector(np.concatenate(lines).astype(np.int32)),
    )
    ls.colors = o3d.utility.Vector3dVector(np.concatenate(cols))
    return ls


def _frustums(o3d: Any, traj: Trajectory, size: float) -> Any:
    """Schematic camera pyramids (60° wide, 4:3) at a few poses along the path."""
    idx = np.unique(np.linspace(0, len(traj) - 1, min(N_FRUSTUMS, len(traj))).round().astype(int))
    tx = math.tan(math.radians(30.0))
    corners = np.array([[-tx, -0.75 * tx, 1], [tx, -0.75 * tx, 1], [tx, 0.75 * tx, 1]])
    corners = np.vstack([corners, [-tx, 0.75 * tx, 1]]) * size
    edges = np.array([[0, 1], [0, 2], [0, 3], [0, 4], [1, 2], [2, 3], [3, 4], [4, 1]])
    R = traj.world_R_cam
    pts, lines = [], []
    for j, i in enumerate(idx):
        cam = np.vstack([np.zeros(3), corners])
        pts.append(cam @ R[i].T + traj.world_p_cam[i])
        lines.append(edges + 5 * j)
    ls = o3d.geometry.LineSet(
        o3d.utility.Vector3dVector(np.concatenate(pts)),
        o3d.utility.Vector2iVector(np.concatenate(lines).astype(np.int32)),
    )
    ls.paint_uniform_color(FRUSTUM_RGB)
    return ls


def _nice_step(length: float) -> float:
    """A round grid step (1, 2 or 5 × 10^k) giving about ten lines over ``length`` [m]."""
    raw = max(length / 10.0, 1e-3)
    mag = 10.0 ** math.floor(math.log10(raw))
    for m in (1.0, 2.0, 5.0, 10.0):
        if raw <= m * mag:
            return m * mag
    return 10.0 * mag


def _newest_per_region(planes: tuple[GroundPlaneRecord, ...]) -> list[int]:
    """The index of each region's newest plane (largest ``t_end``; the later one on a tie)."""
    newest: dict[int, int] = {}
    for k, p in enumerate(planes):
        j = newest.get(p.region)
        if j is None or p.t_end >= planes[j].t_end:
            newest[p.region] = k
    return sorted(newest.values())


def _uncovered(box: np.ndarray, extents: list[np.ndarray]) -> list[np.ndarray]:
    """Rectangles (2, 2) that tile ``box`` (2, 2) [[e0, n0], [e1, n1]] outside every extent.

    The extents' edges cut the box into a rectilinear grid; a grid cell is kept when its
    centre lies in no extent, and the kept cells of one east column are merged along north.
    """
    if not extents:
        return [box]
    ext = np.array(extents)  # (P, 2, 2)
    es = np.unique(np.clip(np.r_[box[:, 0], ext[:, :, 0].ravel()], box[0, 0], box[1, 0]))
    ns = np.unique(np.clip(np.r_[box[:, 1], ext[:, :, 1].ravel()], box[0, 1], box[1, 1]))
    ce, cn = (es[:-1] + es[1:]) / 2.0, (ns[:-1] + ns[1:]) / 2.0
    covered = np.zeros((len(ce), len(cn)), bool)
    for (e0, n0), (e1, n1) in ext:
        covered |= ((ce >= e0) & (ce <= e1))[:, None] & ((cn >= n0) & (cn <= n1))[None, :]
    out = []
    for i in range(len(ce)):
        j = 0
        while j < len(cn):
            if covered[i, j]:
                j += 1
                continue
            j1 = j
            while j1 + 1 < len(cn) and not covered[i, j1 + 1]:
                j1 += 1
            out.append(np.array([[es[i], ns[j]], [es[i + 1], ns[j1 + 1]]]))
            j = j1 + 1
    return out


def _ground(
    o3d: Any, ground: GroundMap, content: np.ndarray, diag: float, where: Path
) -> tuple[Any, Any, int]:
    """Ground patches (one mesh) and their grid (one line set); (None, None, 0) if none.

    Each plane is the rectangle of its ``extent`` lifted onto the plane (4 vertices, 2
    triangles).  A plane without an extent holds everywhere else: over the objects and the
    camera path with a margin (at least 10 m × 10 m), less the extents of the other planes
    (the take-off ground among local planes would otherwise cut through every sloped cell).
    One grid step serves every patch, so grid lines are world lines (multiples of the step)
    that continue from one cell to the next.
    """
    planes = ground.planes
    if not planes:
        logger.warning("%s: no planes; drawing the ground as the plane up = 0", where)
        planes = GroundMap.flat(0.0, 0.0, 0.0).planes
    xy = content[:, :2]
    margin = max(0.1 * float(np.ptp(xy, axis=0).max()), 2.0)
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    centre_xy = (lo + hi) / 2.0
    half = np.maximum((hi - lo) / 2.0, 5.0)  # at least a 10 m × 10 m patch
    everywhere = np.array([centre_xy - half, centre_xy + half])
    newest = _newest_per_region(planes)
    # A steep plane that is skipped still leaves its hole: the ground there is not the
    # fallback's.
    extents: list[np.ndarray] = []
    for k in newest:
        extent = planes[k].extent
        if extent is not None:
            extents.append(np.reshape(np.asarray(extent), (2, 2)))
    drawn: list[tuple[int, GroundPlaneRecord, np.ndarray]] = []
    for k in newest:
        plane = planes[k]
        if plane.normal[2] < 0.1:
            logger.warning(
                "%s: plane %d (region %d) is too steep to draw as ground; skipped",
                where,
                k,
                plane.region,
            )
            continue
        if plane.extent is not None:
            box = np.reshape(plane.extent, (2, 2))
            if np.all(box[1] > box[0]):  # an empty extent has nothing to draw
                drawn.append((k, plane, box))
        else:
            drawn += [(k, plane, box) for box in _uncovered(everywhere, extents)]
    if not drawn:
        return None, None, 0
    # The step from whole planes' areas (the fallback's pieces can be slivers).
    boxes = np.array([everywhere if p.extent is None else b for _, p, b in drawn])  # (P, 2, 2)
    span = float(np.max(boxes[:, 1].max(axis=0) - boxes[:, 0].min(axis=0)))
    # About ten lines over the whole ground, but two or three across the smallest patch (a
    # 12 m cell: 5 m), or a map of many cells shows cells without a line; at most ~100 lines
    # over the whole ground, or a map kilometres wide turns grey.
    smallest = float(np.min(np.max(boxes[:, 1] - boxes[:, 0], axis=1)))
    whole = _nice_step(span)
    step = max(min(whole, _nice_step(2.5 * smallest)), whole / 10.0)
    verts: list[np.ndarray] = []
    tris: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    grid_p: list[np.ndarray] = []
    for j, (k, plane, box) in enumerate(drawn):
        ce = np.array([box[0, 0], box[1, 0], box[1, 0], box[0, 0]])
        cn = np.array([box[0, 1], box[0, 1], box[1, 1], box[1, 1]])
        verts.append(np.stack([ce, cn, plane.up_at(ce, cn)], axis=1))
        tris.append(np.array([[0, 1, 2], [0, 2, 3]]) + 4 * j)
        shade = 1.0 - 0.04 * (k % 3)  # neighbouring local planes in slightly different greys
        cols.append(np.tile(np.array(GROUND_RGB) * shade, (4, 1)))
        lift = 0.002 * diag * plane.normal  # just above the surface, against z-fighting
        for e in np.arange(math.ceil(box[0, 0] / step) * step, box[1, 0] + 1e-9, step):
            a, b = np.array([e, e]), np.array([box[0, 1], box[1, 1]])
            grid_p.append(np.stack([a, b, plane.up_at(a, b)], axis=1) + lift)
        for north in np.arange(math.ceil(box[0, 1] / step) * step, box[1, 1] + 1e-9, step):
            a, b = np.array([box[0, 0], box[1, 0]]), np.array([north, north])
            grid_p.append(np.stack([a, b, plane.up_at(a, b)], axis=1) + lift)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.concatenate(verts)),
        o3d.utility.Vector3iVector(np.concatenate(tris).astype(np.int32)),
    )
    mesh.vertex_colors = o3d.utility.Vector3dVector(np.concatenate(cols))
    mesh.compute_vertex_normals()
    grid = o3d.geometry.LineSet(
        o3d.utility.Vector3dVector(np.concatenate(grid_p) if grid_p else np.zeros((0, 3))),
        o3d.utility.Vector2iVector(np.arange(2 * len(grid_p)).reshape(-1, 2).astype(np.int32)),
    )
    grid.paint_uniform_color(GRID_RGB)
    return mesh, grid, len({k for k, _, _ in drawn})


def _view_direction(traj: Trajectory, bounds: np.ndarray) -> np.ndarray:
    """Unit vector from the scene towards the eye: above and behind the camera path.

    "Behind" is against the flight direction (first -> last camera position, on the ground
    plane); for a hovering camera, against its mean viewing direction; else from the south.
    The eye is turned ``VIEW_AZIMUTH_DEG`` to the left of straight behind: looking exactly
    over the camera's shoulder puts its path in front of the objects it looks at.
    """
    d = np.zeros(2)
    if len(traj) >= 2:
        d = traj.world_p_cam[-1, :2] - traj.world_p_cam[0, :2]
    if np.linalg.norm(d) < 1e-3 * max(float(np.linalg.norm(bounds[1] - bounds[0])), 1.0):
        d = traj.world_R_cam[:, :2, 2].mean(axis=0) if len(traj) else np.zeros(2)
    if np.linalg.norm(d) < 1e-6:
        d = np.array([0.0, 1.0])
    d = -d / np.linalg.norm(d)
    a = math.radians(VIEW_AZIMUTH_DEG)
    d = np.array(
        [d[0] * math.cos(a) + d[1] * math.sin(a), -d[0] * math.sin(a) + d[1] * math.cos(a)]
    )
    el = math.radians(VIEW_ELEVATION_DEG)
    return np.array([d[0] * math.cos(el), d[1] * math.cos(el), math.sin(el)])


def fit_view(
    points: np.ndarray, back: np.ndarray, aspect: float, vfov_deg: float = VIEW_VFOV_DEG
) -> View:
    """The view along ``-back`` that just holds ``points`` (M, 3) [m], centred in the picture.

    ``aspect``: width / height.  A point ``p`` (relative to the look-at point) fits when
    ``|p·right| <= 0.9 tan(hfov/2) z`` and ``|p·down| <= 0.9 tan(vfov/2) z`` with depth
    ``z = p·forward + distance``, which bounds the distance from below; the look-at point is
    then moved so the points' image extent is centred, and the distance fitted again.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    back = back / np.linalg.norm(back)
    up = np.array([0.0, 0.0, 1.0])
    fwd = -back
    right = np.cross(fwd, up)
    right = right / np.linalg.norm(right) if np.linalg.norm(right) > 1e-9 else np.array([1, 0, 0])
    down = np.cross(fwd, right)
    tv = 0.9 * math.tan(math.radians(vfov_deg) / 2.0)
    th = tv * aspect
    lookat = (points.min(axis=0) + points.max(axis=0)) / 2.0
    floor = max(float(np.linalg.norm(np.ptp(points, axis=0))), 10.0) / 4.0 / tv
    dist = floor
    for _ in range(3):
        rel = points - lookat
        x, y, z = rel @ right, rel @ down, rel @ fwd
        dist = max(float(np.max(np.maximum(np.abs(x) / th, np.abs(y) / tv) - z)), floor)
        depth = z + dist
        u, v = x / depth, y / depth
        lookat = lookat + dist * (
            right * (u.min() + u.max()) / 2.0 + down * (v.min() + v.max()) / 2.0
        )
    return View(eye=lookat + dist * back, lookat=lookat, up=up, vfov_deg=vfov_deg)


# --- points (PLY) ------------------------------------------------------------------------------


def _sample_lines(ls: Any, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(ls.points)
    li = np.asarray(ls.lines)
    if len(li) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    c = np.asarray(ls.colors) if ls.has_colors() else np.full((len(li), 3), 0.5)
    a, b = p[li[:, 0]], p[li[:, 1]]
    n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / spacing).astype(int), 1)
    seg = np.repeat(np.arange(len(li)), n + 1)
    t = np.concatenate([np.linspace(0.0, 1.0, k + 1) for k in n])
    return a[seg] + t[:, None] * (b - a)[seg], c[seg]


def _sample_mesh(mesh: Any, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic barycentric grid on every triangle, vertex colours interpolated."""
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.triangles)
    vc = np.asarray(mesh.vertex_colors) if mesh.has_vertex_colors() else np.full_like(v, 0.5)
    pts, cols = [], []
    for tri in f:
        a, b, c = v[tri]
        m = int(
            min(
                max(
                    math.ceil(max(np.linalg.norm(b - a), np.linalg.norm(c - a)) / spacing),
                    1,
                ),
                600,
            )
        )
        i, j = np.meshgrid(np.arange(m + 1), np.arange(m + 1), indexing="ij")
        keep = i + j <= m
        u, w = i[keep] / m, j[keep] / m
        bary = np.stack([1.0 - u - w, u, w], axis=1)
        pts.append(bary @ v[tri])
        cols.append(bary @ vc[tri])
    return np.concatenate(pts), np.concatenate(cols)


def sample_points(scene: MapScene) -> tuple[np.ndarray, np.ndarray]:
    """Everything in the scene as points: (N, 3) ENU [m] and (N, 3) RGB in [0, 1].

    Lines are sampled every ``scene.spacing``; meshes (the ground) on a coarser grid
    (``10 × spacing``); point clouds are taken as they are.  Deterministic.
    """
    pts, cols = [], []
    for g in scene.geometries.values():
        kind = type(g).__name__
        if kind == "LineSet":
            p, c = _sample_lines(g, scene.spacing)
        elif kind == "TriangleMesh":
            p, c = _sample_mesh(g, 10.0 * scene.spacing)
        elif kind == "PointCloud":
            p = np.asarray(g.points)
            c = np.asarray(g.colors) if g.has_colors() else np.full_like(p, 0.5)
        else:
            continue
        pts.append(p)
        cols.append(c)
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3))
    return np.concatenate(pts), np.concatenate(cols)


def export_ply(scene: MapScene, path: str | Path) -> int:
    """Write the scene as a coloured PLY point cloud (binary); returns the number of points."""
    o3d = _open3d()
    path = Path(path)
    p, c = sample_points(scene)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    pc.colors = o3d.utility.Vector3dVector(np.clip(c, 0.0, 1.0))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise EyeskyError(path.parent, f"cannot create output folder ({e.strerror})") from None
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        ok = o3d.io.write_point_cloud(str(path), pc, write_ascii=False)
    if not ok:
        raise EyeskyError(path, "cannot write the PLY file")
    logger.info("%s: %d points", path, len(p))
    return len(p)


# --- rendering ---------------------------------------------------------------------------------


def has_display() -> bool:
    """Whether an interactive window can be opened (DISPLAY or WAYLAND_DISPLAY set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def render_png(scene: MapScene, path: str | Path, width: int = 1280, height: int = 720) -> Path:
    """Render the scene offscreen from ``scene.view`` and write a PNG with the track labels.

    Uses open3d's legacy ``Visualizer`` with a hidden window (Mesa EGL without a display).
    Raises :class:`DependencyError` when no render context can be created.
    """
    import cv2

    if width < 16 or height < 16:
        raise ValueError(f"render size must be at least 16x16, got {width}x{height}")
    o3d = _open3d()
    path = Path(path)
    t0 = time.perf_counter()
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        vis = o3d.visualization.Visualizer()
        if not vis.create_window(
            window_name="eyesky map", width=width, height=height, visible=False
        ):
            raise DependencyError(None, EGL_HINT)
        try:
            for g in _render_geometries(o3d, scene):
                vis.add_geometry(g)
            opt = vis.get_render_option()
            opt.background_color = np.array([1.0, 1.0, 1.0])
            opt.point_size = max(2.0, 4.0 * height / 720.0)
            opt.line_width = max(1.0, 2.0 * height / 720.0)
            opt.mesh_show_back_face = True
            # Unlit: the camera-borne light burns a flat ground out to white near the eye.
            opt.light_on = False
            ctl = vis.get_view_control()
            params = ctl.convert_to_pinhole_camera_parameters()
            view = scene.view(width, height)
            f = (height / 2.0) / math.tan(math.radians(view.vfov_deg) / 2.0)
            params.intrinsic.set_intrinsics(
                width, height, f, f, width / 2.0 - 0.5, height / 2.0 - 0.5
            )
            params.extrinsic = view.cam_T_world()
            ctl.convert_from_pinhole_camera_parameters(params, allow_arbitrary=True)
            # open3d derives near/far from the bounding box about its own default eye;
            # ours sits farther out, so fix both planes to hold the whole scene.
            reach = float(np.linalg.norm(view.eye - view.lookat))
            ctl.set_constant_z_near(0.01 * reach)
            ctl.set_constant_z_far(3.0 * reach + 2000.0 * scene.spacing)
            vis.poll_events()
            vis.update_renderer()
            buf = np.asarray(vis.capture_screen_float_buffer(do_render=True))
            used = ctl.convert_to_pinhole_camera_parameters()
        finally:
            vis.destroy_window()
    if buf.ndim != 3 or buf.shape[0] == 0:
        raise DependencyError(None, EGL_HINT)
    rgb = (np.clip(buf, 0.0, 1.0) * 255.0).round().astype(np.uint8)
    bgr = np.ascontiguousarray(rgb[:, :, ::-1])
    _draw_labels(bgr, scene, np.asarray(used.intrinsic.intrinsic_matrix), used.extrinsic)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise EyeskyError(path.parent, f"cannot create output folder ({e.strerror})") from None
    if not cv2.imwrite(str(path), bgr):
        raise EyeskyError(path, "cannot write the image (unknown suffix or no permission)")
    logger.info("%s: %dx%d map rendered in %.2f s", path, width, height, time.perf_counter() - t0)
    return path


def _render_geometries(o3d: Any, scene: MapScene) -> list[Any]:
    """What to render: the scene, with tracks and camera path also as dense points.

    Legacy OpenGL draws lines one pixel wide whatever ``line_width`` says (core profile);
    points honour ``point_size``, so the lines that matter are doubled with their samples.
    """
    out = list(scene.geometries.values())
    for name in ("tracks", "camera_path"):
        g = scene.geometries.get(name)
        if g is not None:
            p, c = _sample_lines(g, 2.0 * scene.spacing)
            pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
            pc.colors = o3d.utility.Vector3dVector(c)
            out.append(pc)
    return out


def _draw_labels(bgr: np.ndarray, scene: MapScene, K: np.ndarray, cam_T_world: np.ndarray) -> None:
    """Track ids at their label points (projected as open3d rendered) and a one-line key."""
    import cv2

    h, w = bgr.shape[:2]
    unit = h / 720.0
    scale, thick = max(0.35, 0.6 * unit), max(1, round(1.5 * unit))
    font = cv2.FONT_HERSHEY_SIMPLEX
    for lab in scene.labels:
        pc = cam_T_world[:3, :3] @ lab.world_p + cam_T_world[:3, 3]
        if pc[2] <= 1e-6:
            continue
        u = K[0, 0] * pc[0] / pc[2] + K[0, 2]
        v = K[1, 1] * pc[1] / pc[2] + K[1, 2]
        if not (0 <= u < w and 0 <= v < h):
            continue
        colour = tuple(round(255 * c) for c in lab.rgb[::-1])
        org = (round(u) + 3, round(v) - 3)
        cv2.putText(bgr, lab.text, org, font, scale, (255, 255, 255), thick + 2, cv2.LINE_AA)
        cv2.putText(bgr, lab.text, org, font, scale, colour, thick, cv2.LINE_AA)
    parts = [f"{len(scene.track_ids)} tracks (ids at their last position)"]
    if scene.info.get("ellipsoids"):
        parts.append("1-sigma ellipsoids")
    parts.append("camera path in black")
    key = ", ".join(parts)
    cv2.putText(bgr, key, (8, h - 10), font, 0.8 * scale, (60, 60, 60), thick, cv2.LINE_AA)


def show(scene: MapScene) -> None:
    """Open an interactive open3d window (needs a display); labels are logged, not drawn."""
    o3d = _open3d()
    if not has_display():
        raise EyeskyError(None, "no display (DISPLAY/WAYLAND_DISPLAY unset); render a PNG instead")
    for lab in scene.labels:
        r, g, b = (round(255 * c) for c in lab.rgb)
        logger.info("track %s: colour #%02x%02x%02x", lab.text, r, g, b)
    v = scene.view()
    front = (v.eye - v.lookat) / np.linalg.norm(v.eye - v.lookat)
    o3d.visualization.draw_geometries(
        list(scene.geometries.values()),
        window_name="eyesky map",
        width=1280,
        height=720,
        lookat=v.lookat,
        front=front,
        up=v.up,
        zoom=0.7,
    )


__all__ = [
    "EGL_HINT",
    "LIBUSB_HINT",
    "Label",
    "MapScene",
    "View",
    "build_map",
    "export_ply",
    "fit_view",
    "has_display",
    "render_png",
    "sample_points",
    "show",
]
