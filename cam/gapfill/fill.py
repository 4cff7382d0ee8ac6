""":func:`fill_gaps`: loops and axis roads of every void, short roads dropped, in a nearest-neighbour order
from ``start`` (mm).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import shapely

from cam.gapfill.options import GapFillOptions
from cam.gapfill.pieces import _axis_pieces
from cam.gapfill.skeleton import _skeleton
from cam.gapfill.voids import _loops, _polygons, _union, void_parts
from cam.metrics import road_footprint
from cam.strands import PLASTIC, Strand


def _order(units: list[list[Strand]], start: np.ndarray) -> list[Strand]:
    """Nearest-neighbour chain from ``start`` (mm) over units: a closed loop (one strand), entered
    at its nearest vertex (rotated), or a run of open pieces each starting where the one before
    ends, entered at its nearer end (reversed, pieces and points, if need be). Ties go to the lower
    index."""
    if not units:
        return []
    heads = np.array([u[0].points[0] for u in units])
    tails = np.array([u[-1].points[-1] for u in units])
    loop_ids = np.flatnonzero([u[0].closed for u in units])
    loop_pts = np.concatenate([units[i][0].points for i in loop_ids]) if len(loop_ids) else np.zeros((0, 2))
    loop_start = np.r_[0, np.cumsum([len(units[i][0].points) for i in loop_ids])[:-1]].astype(int)
    left = np.ones(len(units), dtype=bool)
    pos = np.asarray(start, dtype=float)
    out: list[Strand] = []
    for _ in range(len(units)):
        d_head = np.linalg.norm(heads - pos, axis=1)
        d_tail = np.linalg.norm(tails - pos, axis=1)
        d = np.minimum(d_head, d_tail)
        if len(loop_ids):
            d[loop_ids] = np.minimum.reduceat(np.linalg.norm(loop_pts - pos, axis=1), loop_start)
        d[~left] = np.inf
        i = int(np.argmin(d))
        left[i] = False
        unit = units[i]
        if unit[0].closed:
            r = unit[0]
            j = int(np.argmin(np.linalg.norm(r.points - pos, axis=1)))
            unit = [dataclasses.replace(r, points=np.roll(r.points, -j, axis=0))]
            pos = unit[0].points[0]
        else:
            if d_tail[i] < d_head[i]:
                unit = [dataclasses.replace(r, points=r.points[::-1].copy()) for r in unit[::-1]]
            pos = unit[-1].points[-1]
        out += unit
    return out


def fill_gaps(polygon, strands: Sequence[Strand], options: GapFillOptions | None = None, *,
              footprint=None, start=None) -> list[Strand]:
    """Plastic roads filling the voids that ``strands`` leave in the slice ``polygon``.

    Args:
        polygon: the slice, shapely Polygon/MultiPolygon with holes, mm.
        strands: the layer's roads (usually fiber), each of its own ``width`` or ``road_width``.
        options: :class:`GapFillOptions` (default: w = 0.9 mm and the derived defaults).
        footprint: the roads' footprint if already computed (:func:`cam.metrics.road_footprint`
            of ``strands`` with ``options.road_width``), mm².
        start: (2,) mm where the printing order starts; default the end of the last strand, or the
            slice's lower-left bound corner when there is none.

    Returns:
        Plastic strands (``kind="plastic"``, ``width`` set, mm; loops ``closed``), in printing order
        (method in the module docstring); empty when no void qualifies.
    """
    opts = (options or GapFillOptions()).resolved()
    void = void_parts(polygon, strands, opts.road_width, opts.min_area, footprint)
    units: list[list[Strand]] = []
    if opts.loops and void:
        loops = [Strand(r, kind=PLASTIC, closed=True, source="gap fill loop", width=opts.road_width)
                 for r in _loops(void, opts)]
        units += [[s] for s in loops]
        if loops:
            laid = road_footprint(loops, opts.road_width)
            void = [p for p in _polygons(shapely.difference(_union(void), laid)) if p.area >= opts.min_area]
    if void:
        for run in _axis_pieces(_skeleton(void, opts), void, opts):
            units.append([Strand(pts, kind=PLASTIC, source="gap fill", width=wd) for pts, wd in run])
    if start is None:
        if strands:
            start = strands[-1].end
        else:
            b = polygon.bounds if not polygon.is_empty else (0.0, 0.0, 0.0, 0.0)
            start = (b[0], b[1])
    return _order(units, np.asarray(start, dtype=float))
