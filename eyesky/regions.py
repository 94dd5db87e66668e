"""Ground regions: the world's square cells, the unit the ground planes are estimated over.

A point at world (east, north) [m] lies in cell ``(floor(east / cell_m), floor(north /
cell_m))``; the cell's region id is :func:`region_of` of it (>= 1).  Region 0 is the take-off
ground, which is no cell.  The frontend (:mod:`eyesky.frontend.ground`), the simulator's oracle
(:mod:`eyesky.sim.oracle`) and ``ground.json``'s extents use these one set of ids.
"""

from __future__ import annotations

__all__ = ["cell_extent", "region_cell", "region_of", "regions_around"]


def region_of(ix: int, iy: int) -> int:
    """A cell's region id (>= 1; 0 stays the take-off ground's)."""
    return 1 + (ix + 5000) * 10000 + (iy + 5000)


def region_cell(region: int) -> tuple[int, int]:
    """The cell ``(ix, iy)`` of a region id: the inverse of :func:`region_of`.

    Cell ``(ix, iy)`` covers east ``[ix, ix + 1) · cell_m``, north ``[iy, iy + 1) · cell_m``.
    Region 0 (the take-off ground) is no cell: ``ValueError``.
    """
    if region < 1:
        raise ValueError(f"region {region} is no ground cell (cells are >= 1; 0 is take-off)")
    ix, iy = divmod(region - 1, 10000)
    return ix - 5000, iy - 5000


def regions_around(region: int, k: int = 1) -> list[int]:
    """The regions of the cells within ``k`` cells of ``region``'s, less its own (the 8 around
    it for ``k = 1``; a (2k + 1)² block less one); ``ValueError`` for region 0."""
    ix, iy = region_cell(region)
    return [
        region_of(ix + dx, iy + dy)
        for dx in range(-k, k + 1)
        for dy in range(-k, k + 1)
        if dx or dy
    ]


def cell_extent(region: int, cell_m: float) -> tuple[float, float, float, float]:
    """A region's cell as ``(east_min, north_min, east_max, north_max)`` [m] (world ENU).

    ``cell_m``: the cell side [m] (``GroundConfig.cell_m``).  ``ValueError`` for region 0.
    """
    ix, iy = region_cell(region)
    return (ix * cell_m, iy * cell_m, (ix + 1) * cell_m, (iy + 1) * cell_m)
