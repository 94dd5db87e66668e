"""Pictures of a run: the overlay video (paper Fig. 7) and the open3d map in 3D.

Usage::

    from eyesky.viz.overlay import render_overlay
    from eyesky.viz.map3d import build_map, export_ply, render_png

    render_overlay("out")                       # out/overlay.mp4: boxes, ids, ranges
    scene = build_map("out")                    # ground, camera path, tracks, 1-sigma ellipsoids
    export_ply(scene, "out/map.ply")
    render_png(scene, "out/map.png")            # headless (Mesa EGL) where there is no display

Nothing here is imported by ``import eyesky.viz``: OpenCV and open3d load inside the
submodules that need them (open3d only inside the functions of :mod:`eyesky.viz.map3d`).
"""

from __future__ import annotations
