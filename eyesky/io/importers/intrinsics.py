"""Camera intrinsics from the files calibration tools write: OpenCV, ROS, COLMAP.

- OpenCV ``cv::FileStorage`` YAML or XML (``calibrate_camera`` samples, ``cv2.FileStorage``):
  ``camera_matrix`` (or ``cameraMatrix``, ``K``), ``distortion_coefficients`` (or
  ``dist_coeffs``, ``distCoeffs``, ``D``), ``image_width``/``image_height`` (or
  ``image_size``/``imageSize``).
- ROS ``camera_info`` YAML (camera_calibration_parsers): ``image_width``, ``image_height``,
  ``camera_matrix: {rows, cols, data}``, ``distortion_model`` (``plumb_bob`` or
  ``rational_polynomial``), ``distortion_coefficients: {data}``.
- COLMAP ``cameras.txt``: ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS...``, the first camera, of
  model SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV or FULL_OPENCV.  COLMAP puts
  the centre of the top-left pixel at (0.5, 0.5); eyesky (OpenCV) at (0, 0): cx, cy are
  shifted by -0.5.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eyesky.errors import FlightError

__all__ = ["Intrinsics", "read_intrinsics"]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics [px] (0-based pixel centres) and OpenCV distortion (4, 5 or 8)."""

    width: int | None
    height: int | None
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def to_manifest(self) -> dict[str, Any]:
        """The ``camera:`` entry of flight.yaml."""
        d: dict[str, Any] = {}
        if self.width is not None and self.height is not None:
            d.update(width=int(self.width), height=int(self.height))
        d.update(fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy)
        d["distortion"] = [float(v) for v in self.distortion]
        return d


def _distortion(d: Any, path: Path) -> tuple[float, ...]:
    v = tuple(float(x) for x in np.asarray(d, dtype=float).ravel()) if d is not None else ()
    if not v:
        return (0.0, 0.0, 0.0, 0.0, 0.0)
    if len(v) not in (4, 5, 8):
        if len(v) > 8 and not any(v[8:]):
            return v[:8]
        raise FlightError(path, f"distortion has {len(v)} coefficients (eyesky takes 4, 5 or 8)")
    return v


def _from_k(k: Any, path: Path) -> tuple[float, float, float, float]:
    a = np.asarray(k, dtype=float)
    if a.size != 9:
        raise FlightError(path, f"camera matrix must be 3x3, got {a.size} numbers")
    a = a.reshape(3, 3)
    if not (a[0, 0] > 0 and a[1, 1] > 0 and np.all(np.isfinite(a))):
        raise FlightError(path, "camera matrix has a non-positive or non-finite focal length")
    return float(a[0, 0]), float(a[1, 1]), float(a[0, 2]), float(a[1, 2])


def _colmap(path: Path) -> Intrinsics:
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            model, w, h = parts[1], int(parts[2]), int(parts[3])
            p = [float(x) for x in parts[4:]]
        except (IndexError, ValueError):
            raise FlightError(path, f"line {n}: not CAMERA_ID MODEL WIDTH HEIGHT PARAMS") from None
        need = {
            "SIMPLE_PINHOLE": 3,
            "PINHOLE": 4,
            "SIMPLE_RADIAL": 4,
            "RADIAL": 5,
            "OPENCV": 8,
            "FULL_OPENCV": 12,
        }
        if model not in need:
            raise FlightError(path, f"line {n}: COLMAP model {model} is not supported")
        if len(p) != need[model]:
            raise FlightError(path, f"line {n}: {model} has {need[model]} parameters, got {len(p)}")
        if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
            fx = fy = p[0]
            cx, cy = p[1], p[2]
            k = p[3:]
            dist = (k + [0.0] * 4)[:2] + [0.0, 0.0, 0.0]
        else:
            fx, fy, cx, cy = p[:4]
            dist = [0.0] * 5 if model == "PINHOLE" else p[4:]
            if model == "OPENCV":
                dist = dist + [0.0]
        return Intrinsics(w, h, fx, fy, cx - 0.5, cy - 0.5, tuple(dist))
    raise FlightError(path, "no camera line in this COLMAP cameras.txt")


# cv2.FileStorage's parser can loop forever on a damaged file, inside C where no signal or
# exception stops it (benchmarks.fuzz found "%Y%YAML:1.5" followed by a list): it runs in a
# child process that is killed past this many seconds.
OPENCV_TIMEOUT_S = 20.0


def _opencv(path: Path) -> Intrinsics | None:
    """The calibration in an OpenCV FileStorage file, None where cv2 cannot read one; parsed
    in a child process (spawned: no lock of this one's threads is inherited) that is killed
    after :data:`OPENCV_TIMEOUT_S`."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    recv, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_opencv_child, args=(str(path), send), daemon=True)
    child.start()
    send.close()
    try:
        if not recv.poll(OPENCV_TIMEOUT_S):
            raise FlightError(
                path, f"OpenCV's parser did not finish in {OPENCV_TIMEOUT_S:g} s: a damaged file?"
            )
        try:
            kind, value = recv.recv()
        except EOFError:  # the child died (a crash in cv2)
            return None
    finally:
        if child.is_alive():
            child.kill()
        child.join()
        recv.close()
    if kind == "error":
        raise FlightError(path, value)
    return value


def _opencv_child(path: str, conn: Any) -> None:
    """In the child: ("ok", Intrinsics | None) or ("error", the problem) back to the parent."""
    try:
        conn.send(("ok", _opencv_read(Path(path))))
    except FlightError as e:
        conn.send(("error", e.problem))
    finally:
        conn.close()


def _opencv_read(path: Path) -> Intrinsics | None:
    import cv2

    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError):  # cv2's parser errors surface as either
        return None
    if not fs.isOpened():
        return None
    try:
        return _opencv_nodes(fs, path)
    except cv2.error:  # a node of another type than asked (the root a list, not a map)
        return None
    finally:
        fs.release()


def _opencv_nodes(fs: Any, path: Path) -> Intrinsics | None:
    """The camera matrix, distortion and image size in an open cv2.FileStorage."""
    k = None
    for name in ("camera_matrix", "cameraMatrix", "K"):
        node = fs.getNode(name)
        if not node.empty() and node.isMap():
            k = node.mat()
            break
    if k is None:
        return None
    d = None
    for name in ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D"):
        node = fs.getNode(name)
        if not node.empty():
            d = node.mat()
            break
    w = h = None
    if not fs.getNode("image_width").empty():
        w, h = int(fs.getNode("image_width").real()), int(fs.getNode("image_height").real())
    else:
        for name in ("image_size", "imageSize"):
            node = fs.getNode(name)
            if not node.empty():
                m = node.mat()
                size = m.ravel() if m is not None else [node.at(i).real() for i in range(2)]
                w, h = int(size[0]), int(size[1])
                break
    fx, fy, cx, cy = _from_k(k, path)
    return Intrinsics(w, h, fx, fy, cx, cy, _distortion(d, path))


def _ros(path: Path) -> Intrinsics | None:
    import yaml

    try:
        d = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError):
        return None
    if not isinstance(d, dict) or not isinstance(d.get("camera_matrix"), dict):
        return None
    fx, fy, cx, cy = _from_k(d["camera_matrix"].get("data"), path)
    dist = d.get("distortion_coefficients") or {}
    model = d.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "rational_polynomial"):
        raise FlightError(path, f"ROS distortion_model {model!r} is not supported (plumb_bob)")
    w, h = d.get("image_width"), d.get("image_height")
    return Intrinsics(
        int(w) if w else None,
        int(h) if h else None,
        fx,
        fy,
        cx,
        cy,
        _distortion(dist.get("data") if isinstance(dist, dict) else dist, path),
    )


def read_intrinsics(path: str | Path) -> Intrinsics:
    """Read an OpenCV, ROS camera_info or COLMAP cameras.txt file (by content and name)."""
    path = Path(path)
    if not path.is_file():
        raise FlightError(path, "intrinsics file not found")
    if path.suffix.lower() == ".txt":
        return _colmap(path)
    if b"\0" in path.read_bytes():  # cv2.FileStorage loops forever on "%YAML:\0\0..."
        raise FlightError(
            path,
            "holds NUL bytes: not a text calibration (OpenCV YAML/XML, ROS camera_info or "
            "COLMAP cameras.txt)",
        )
    head = path.read_text(encoding="utf-8", errors="replace")[:200]
    got = _opencv(path) if head.lstrip().startswith(("%YAML", "<?xml", "<opencv")) else None
    if got is None:
        got = _ros(path)
    if got is None:
        got = _opencv(path)
    if got is None:
        raise FlightError(
            path,
            "not an OpenCV calibration (camera_matrix), ROS camera_info or COLMAP cameras.txt",
        )
    return got
