"""The void the fiber roads leave (the slice minus their footprint, mm²; :func:`void_parts`) and the
contour-parallel loops of width w laid where it is at least 2 w across (mm).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from cam.gapfill.options import GapFillOptions
from cam.metrics import road_footprint
from cam.strands import Strand


def _polygons(geom) -> list[Polygon]:
    """Polygon parts of a shapely geometry, in GEOS order (repaired with make_valid if invalid)."""
    if geom is None or geom.is_empty:
        return []
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    return [g for g in shapely.get_parts(geom) if isinstance(g, Polygon) and not g.is_empty]


def _union(polys: list[Polygon]):
    return MultiPolygon(polys) if len(polys) > 1 else polys[0]


def void_parts(polygon, strands: Sequence[Strand], road_width: float, min_area: float = 0.0,
               footprint=None) -> list[Polygon]:
    """Components of the slice ``polygon`` not covered by the roads, with area ≥ ``min_area`` mm².

    The roads' footprint is :func:`cam.metrics.road_footprint` (strands buffered by half their
    width, ``road_width`` mm for those without one, flat caps) unless ``footprint`` is given.
    """
    if footprint is None:
        footprint = road_footprint(strands, road_width)
    void = polygon if footprint.is_empty else shapely.difference(polygon, footprint)
    return [p for p in _polygons(void) if p.area >= min_area]


def _loops(parts: list[Polygon], opts: GapFillOptions) -> list[np.ndarray]:
    """Contour-parallel loops of width w in every part at least 2w wide (module docstring, step
    2): closed (M, 2) paths, mm, without the repeated end point, inner loops after outer ones."""
    w = opts.road_width
    arr = np.array(parts, dtype=object)
    rings: list[np.ndarray] = []
    k = 0
    while len(arr):
        core = shapely.buffer(shapely.buffer(arr, -(k + 1) * w), 0.5 * w)
        live = ~shapely.is_empty(core)
        for poly in (p for g in core[live] for p in _polygons(g)):
            for ring in (poly.exterior, *poly.interiors):
                if ring.length >= opts.min_length:
                    rings.append(np.asarray(ring.coords)[:-1, :2])
        arr = arr[live]  # a part with no room for loop k has none for loop k + 1
        k += 1
    return rings
