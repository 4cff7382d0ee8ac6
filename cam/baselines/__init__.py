"""Baseline toolpath planners from the literature, for the paper's §3.3 comparison.

The planners turn one slice (a shapely Polygon/MultiPolygon, mm) and an orientation field
(:class:`geometry.field.OrientationField`) into the same data as the spline planner — a list of
:class:`cam.strands.Strand` for the layer — so they share the G-code writer and the metrics:

- :func:`plan_streamlines` — evenly spaced streamlines (Jobard–Lefer) through the
  ``evenlyspacedstreamlines`` package on a triangulation of the slice;
- :func:`plan_poisson` — analytic integration (the paper's ref. [20]): a scalar φ whose gradient
  best matches the field's unit normal (a Poisson equation), with isocontours of φ every road
  width as roads;
- :func:`plan_concentric` — concentric rings joined into spirals that keep r_min, as commercial
  concentric fiber fills lay them: the reference for how few cuts a layer can have.

Lengths are mm, angles radians. All are deterministic (seeded) and record their stage times in
seconds in an optional ``timings`` dict.
"""

from __future__ import annotations

import numpy as np
import shapely

from cam.strands import FIBER, Strand

__all__ = ["plan_streamlines", "plan_poisson", "plan_concentric", "plan_baseline", "StreamlineOptions",
           "PoissonOptions", "ConcentricOptions", "PLANNERS",
           "clip_polylines"]


def clip_polylines(
    lines: list[np.ndarray], polygon, min_length: float, source: str, kind: str = FIBER
) -> list[Strand]:
    """Clip polylines to a slice and keep the pieces at least ``min_length`` mm long, as strands.

    Args:
        lines: polylines, each (M, 2) mm; a polyline whose last point equals its first is closed.
        polygon: the slice, shapely Polygon/MultiPolygon, mm.
        min_length: shortest piece kept, mm.
        source: provenance written into each strand's ``source``.
        kind: strand kind for every piece.

    Returns:
        The pieces inside the slice in input order (a polyline cut by the boundary gives its pieces in
        order along it). A closed polyline that lies wholly inside stays one closed strand.
    """
    out: list[Strand] = []
    if not lines:
        return out
    # Prepared geometry makes the many within/intersection tests cheap.
    shapely.prepare(polygon)
    geoms = [shapely.LineString(np.asarray(p, dtype=float)) for p in lines]
    inside = shapely.within(geoms, polygon)
    for line, whole in zip(geoms, inside):
        coords = shapely.get_coordinates(line)
        if whole:
            closed = len(coords) > 3 and np.allclose(coords[0], coords[-1])
            pieces = [coords[:-1] if closed else coords]
            closed_flags = [closed]
        else:
            parts = [g for g in shapely.get_parts(shapely.intersection(line, polygon))
                     if g.geom_type == "LineString" and not g.is_empty]
            # GEOS may return the pieces of one line in any order; order them along the line.
            parts.sort(key=lambda g: line.project(shapely.Point(g.coords[0])))
            pieces = [shapely.get_coordinates(g) for g in parts]
            # A cut closed polyline whose seam lies inside: the last piece runs on into the first.
            if (len(pieces) > 1 and np.allclose(coords[0], coords[-1])
                    and np.allclose(pieces[0][0], coords[0]) and np.allclose(pieces[-1][-1], coords[0])):
                pieces = [np.vstack([pieces[-1], pieces[0][1:]])] + pieces[1:-1]
            closed_flags = [False] * len(pieces)
        for pts, closed in zip(pieces, closed_flags):
            if len(pts) < 2:
                continue
            length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
            if closed:
                length += float(np.linalg.norm(pts[-1] - pts[0]))
            if length >= min_length:
                out.append(Strand(pts, kind=kind, closed=closed, source=source))
    return out


from cam.baselines.concentric import ConcentricOptions, plan_concentric  # noqa: E402
from cam.baselines.poisson import PoissonOptions, plan_poisson  # noqa: E402
from cam.baselines.streamlines import StreamlineOptions, plan_streamlines  # noqa: E402

#: Planner name (as in ``fiberslice plan --planner``) -> function(polygon, field, road_width, ...).
PLANNERS = {"streamlines": plan_streamlines, "poisson": plan_poisson, "concentric": plan_concentric}


def plan_baseline(name: str, polygon, field, road_width: float, *, min_radius: float,
                  timings: dict | None = None) -> list[Strand]:
    """One slice's strands by baseline ``name`` with the process's fiber r_min (mm) where the planner
    honours it (``concentric``); the paper's baselines ignore it, as they do in the paper."""
    if name == "concentric":
        return plan_concentric(polygon, field, road_width, ConcentricOptions(min_radius=min_radius), timings=timings)
    return PLANNERS[name](polygon, field, road_width, timings=timings)


def sequence_strands(strands: list[Strand], start=None) -> list[Strand]:
    """Print order for independent strands: nearest next start, either direction.

    The baselines give unconnected roads; each becomes its own deposition, so
    only the travel between them can be shortened. Greedy nearest neighbour
    from ``start`` (default: the lower-left corner of all points), reversing
    open strands when their far end is nearer. Ties break on input order, so
    the result is deterministic.

    Args:
        strands: roads in any order (mm).
        start: (2,) nozzle position before the layer, mm.
    """
    if not strands:
        return []
    ends = np.array([[s.points[0], s.points[-1]] for s in strands])  # (n, 2, 2)
    pos = np.asarray(start, dtype=float) if start is not None else ends.reshape(-1, 2).min(axis=0)
    left = np.ones(len(strands), dtype=bool)
    out: list[Strand] = []
    for _ in range(len(strands)):
        d = np.linalg.norm(ends - pos, axis=2)  # (n, 2): to each strand's start / end
        for i, s in enumerate(strands):
            if s.closed:
                d[i, 1] = np.inf  # a closed strand starts where it is stored
        d[~left] = np.inf
        i, which = np.unravel_index(int(np.argmin(d)), d.shape)
        s = strands[i]
        if which == 1:
            s = Strand(s.points[::-1].copy(), kind=s.kind, closed=False,
                       connections=sorted(len(s.points) - 1 - c for c in s.connections), source=s.source)
        out.append(s)
        left[i] = False
        pos = s.end
    return out
