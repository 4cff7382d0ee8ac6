"""Road footprints and how they fill a slice: covered, void, overlap and outside fractions.

Lengths mm, areas mm², angles radians; the definitions are :mod:`cam.metrics`'s docstring. The overlap
count cuts every strand into pieces at corners turning more than :data:`SHARP_TURN`, wherever the
accumulated turning passes :data:`PIECE_TURN` and at vertices tighter than :data:`TIGHT_FACTOR` · w/2;
paths are first simplified to :data:`SIMPLIFY` · w.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely

from cam.metrics.paths import _clean_path
from cam.metrics.radii import _open_turning_radii
from cam.strands import Strand


#: A vertex turning more than this (radians) is a corner: pieces for the overlap count split there.
SHARP_TURN = math.radians(20.0)
#: Largest accumulated turning (radians) of one piece of a strand in the overlap count.
PIECE_TURN = math.pi / 2
#: A vertex whose turning radius (window w/2) is below this × w/2 is tight: cut into single segments.
TIGHT_FACTOR = 0.9


def _split(paths: Sequence[np.ndarray], halves: np.ndarray):
    """Cut paths for the overlap count (see the module doc), all at once.

    Each path is cut at sharp vertices, every PIECE_TURN of accumulated turning and around every
    segment that turns tighter than w/2 (``halves`` are the paths' w/2, mm). Paths are (P, 2) mm
    with P >= 2 and no zero-length segment.

    Returns:
        ``(points, starts, counts, cuts)``: the paths with the smooth cuts' midpoints inserted,
        concatenated (N, 2) mm; where each path starts in it and its vertex count; and the indices
        of the cut vertices in ``points``, ascending (so grouped by path, in path order).
    """
    counts = np.array([len(p) for p in paths], dtype=np.intp)
    path = np.concatenate(paths)
    starts = np.r_[0, np.cumsum(counts)[:-1]].astype(np.intp)
    owner = np.repeat(np.arange(len(paths)), counts)
    pos = np.arange(len(path)) - starts[owner]
    inner = np.flatnonzero((pos > 0) & (pos < counts[owner] - 1))  # interior vertices, grouped by path
    if not len(inner):
        return path, starts, counts, np.zeros(0, dtype=np.intp)
    io = owner[inner]
    # absolute turning at each interior vertex, radians in [0, π] (angles across two paths are not used)
    d = np.diff(path, axis=0)
    ang = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs((ang[inner] - ang[inner - 1] + np.pi) % (2 * np.pi) - np.pi)
    sharp = turn > SHARP_TURN
    # Accumulated smooth turning, restarted after each sharp vertex so a corner does not shift the
    # split points of the smooth run that follows it. Each path's sum is its own (as one sum over
    # all paths would round differently); runs are numbered across all paths.
    smooth = np.where(sharp, 0.0, turn)
    head = inner == starts[io] + 1  # first interior vertex of its path
    run = np.cumsum(head | np.r_[False, sharp[:-1]])
    acc = np.empty(len(inner))
    bounds = np.r_[np.flatnonzero(head), len(inner)]
    for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
        np.cumsum(smooth[a:b], out=acc[a:b])
    run_first = np.flatnonzero(np.r_[True, np.diff(run) != 0])
    run_start = np.where(head[run_first], 0.0, acc[run_first - 1])
    bucket = np.floor((acc - run_start[run - 1]) / PIECE_TURN)
    crosses = np.r_[False, (np.diff(bucket) > 0) & (np.diff(run) == 0)]
    # Where the road turns tighter than w/2 its inner offset folds over, and GEOS, which builds
    # flat-capped buffers from that offset, drops area near the caps; such stretches are cut into
    # single segments (exact rectangles). 10 % slack keeps a turn of radius exactly w/2 (offset
    # collapsing to a point, no real overlap) in one piece. The radius window is w/2.
    big = counts >= 3
    radii = np.full(len(path), np.inf)
    on = np.flatnonzero(big[owner])
    radii[on] = _open_turning_radii(path[on], np.r_[0, np.cumsum(counts[big])[:-1]].astype(np.intp),
                                    counts[big], halves[big] / 2)
    tight = radii[inner] < TIGHT_FACTOR * halves[io]
    corner = inner[sharp | tight]
    # A smooth run is cut in the middle of the segment after the crossing vertex: both flat caps
    # are then square to the same segment and abut exactly, adding no overlap.
    smooth_cut = inner[crosses & ~sharp & ~tight]
    mids = 0.5 * (path[smooth_cut] + path[smooth_cut + 1])
    points = np.insert(path, smooth_cut + 1, mids, axis=0)

    def moved(i):  # where vertex i of path is in points
        return i + np.searchsorted(smooth_cut, i, side="left")

    cuts = np.sort(np.r_[moved(corner), smooth_cut + 1 + np.arange(len(smooth_cut))])
    new_starts = moved(starts)
    new_counts = np.diff(np.r_[new_starts, len(points)])
    return points, new_starts, new_counts, cuts


def _pieces(path: np.ndarray, half_width: float) -> list[np.ndarray]:
    """One path's pieces for the overlap count (see :func:`_split`), each (Q, 2) mm."""
    if len(path) < 3:
        return [path]
    points, _, _, cuts = _split([path], np.array([half_width]))
    bounds = np.r_[0, cuts, len(points) - 1]
    return [points[a : b + 1] for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


#: Coverage works on each path simplified (Douglas–Peucker) to this fraction of the road width:
#: areas change by far less than rounding, and tight turns keep a bounded number of segments.
SIMPLIFY = 1 / 200


def _coverage_path(strand: Strand, road_width: float) -> np.ndarray:
    path = _clean_path(strand.points, strand.closed)
    if len(path) < 3:
        return path
    simple = shapely.simplify(shapely.LineString(path), road_width * SIMPLIFY, preserve_topology=False)
    coords = shapely.get_coordinates(simple)
    path = coords if len(coords) >= 2 else path
    if strand.closed and len(path) > 3:
        # Start a loop in the middle of its first segment, where it does not turn, so the pieces
        # meeting at the start abut exactly.
        mid = 0.5 * (path[0] + path[1])
        path = np.vstack([mid, path[1:-1], path[:1], mid])
    return path


def _road_parts(strands: Sequence[Strand], road_width: float, cap: str,
                memo: dict | None = None) -> tuple[list, list]:
    """The pieces (flat-capped buffers) and join discs whose union is the road footprint.

    Each strand is buffered by half of its own width (:attr:`Strand.width`, default ``road_width``).
    Roads are assembled from pieces (flat-capped) plus discs where pieces meet, which are the round
    joins there; round caps add discs at the strand's ends. One construction serves both the
    footprint and the overlap count. All strands are cut (:func:`_split`) and buffered together, in
    one vectorised GEOS call each (the same buffers as one call per piece). ``memo`` (a dict owned
    by the caller, for one ``road_width`` and ``cap``) keeps each strand's geometry so that strand
    sets sharing strands build them once.
    """
    memo = {} if memo is None else memo
    todo = list({id(s): s for s in strands if id(s) not in memo}.values())
    for s in todo:
        memo[id(s)] = (s, [], [])
    halves = np.array([s.road_width(road_width) / 2 for s in todo])
    paths = [_coverage_path(s, 2 * h) for s, h in zip(todo, halves.tolist())]
    # a lone point (one distinct vertex) is a disc with round caps, nothing with flat ones
    for s, p, h in zip(todo, paths, halves.tolist()):
        if len(p) == 1 and cap == "round":
            memo[id(s)][2].append(shapely.Point(p[0]).buffer(h))
    lined = [k for k, p in enumerate(paths) if len(p) >= 2]
    if lined:
        points, starts, counts, cuts = _split([paths[k] for k in lined], halves[lined])
        ends = starts + counts - 1
        # Piece i runs from its start (the path's start or a cut) to its end (a cut or the path's end).
        first = np.sort(np.r_[starts, cuts])
        last = np.sort(np.r_[cuts, ends])
        owner = np.searchsorted(starts, first, side="right") - 1
        size = last - first + 1
        idx = np.repeat(first - np.r_[0, np.cumsum(size)[:-1]], size) + np.arange(size.sum())
        lines = shapely.linestrings(points[idx], indices=np.repeat(np.arange(len(first)), size))
        # quad_segs 16 as LineString.buffer; the join discs below keep shapely.buffer's 8
        pieces = shapely.buffer(lines, halves[lined][owner], quad_segs=16, cap_style="flat",
                                join_style="round")
        # Join discs of each path: at its cuts, then where a closed path starts or, with round caps,
        # at its ends.
        closed = np.array([todo[k].closed for k in lined])
        cut_owner = np.searchsorted(starts, cuts, side="right") - 1
        centre = [points[cuts]]
        at = [cut_owner]
        if closed.any():
            centre.append(points[starts[closed]])
            at.append(np.flatnonzero(closed))
        if cap == "round" and (~closed).any():
            centre += [points[starts[~closed]], points[ends[~closed]]]
            at += [np.flatnonzero(~closed)] * 2
        at = np.concatenate(at)
        order = np.argsort(at, kind="stable")
        centre, at = np.concatenate(centre)[order], at[order]
        discs = shapely.buffer(shapely.points(centre), halves[lined][at])
        p0 = np.searchsorted(owner, np.arange(len(lined) + 1))
        d0 = np.searchsorted(at, np.arange(len(lined) + 1))
        for j, k in enumerate(lined):
            memo[id(todo[k])][1].extend(pieces[p0[j] : p0[j + 1]])
            memo[id(todo[k])][2].extend(discs[d0[j] : d0[j + 1]])
    pieces, joins = [], []
    for s in strands:
        pieces += memo[id(s)][1]
        joins += memo[id(s)][2]
    return pieces, joins


def _check_road_args(road_width: float, cap: str) -> None:
    if road_width <= 0:
        raise ValueError(f"road width must be > 0 mm, not {road_width}")
    if cap not in ("flat", "round"):
        raise ValueError(f"cap must be 'flat' or 'round', not {cap!r}")


def road_footprint(strands: Sequence[Strand], road_width: float, cap: str = "flat"):
    """The area the roads deposit: union of every strand buffered by half its width, mm².

    The same construction as :func:`coverage` (pieces with flat caps, round joins, see the module
    docstring), so a void computed from it is the void :func:`coverage` reports.

    Args:
        strands: the roads; a strand's :attr:`~cam.strands.Strand.width` (mm) is used when set.
        road_width: w, mm, for strands without a width.
        cap: ``"flat"`` (default) or ``"round"`` road ends.

    Returns:
        shapely (Multi)Polygon, mm (empty Polygon when there is no road).
    """
    _check_road_args(road_width, cap)
    return _union(*_road_parts(strands, road_width, cap))


def coverage(
    strands: Sequence[Strand],
    polygon,
    road_width: float,
    cap: str = "flat",
    min_void_area: float | None = None,
) -> dict:
    """How the roads of a layer fill its slice (definitions in the module docstring).

    Args:
        strands: the roads of the layer (all kinds).
        polygon: the slice, shapely Polygon/MultiPolygon, mm.
        road_width: w, mm; each road is its strand buffered by half its width: the strand's
            :attr:`~cam.strands.Strand.width` when set (variable-width gap fill), else w/2.
        cap: ``"flat"`` (default) or ``"round"`` road ends.
        min_void_area: void components smaller than this (mm²) are left out of ``void_geometry``
            (numerical slivers between abutting roads); default (w/20)².

    Returns:
        dict with ``covered``, ``void``, ``overlap``, ``outside`` (fractions, see module doc),
        ``slice_area`` and ``deposited_area`` (mm², footprint of the union of roads) and
        ``void_geometry`` (shapely, slice minus roads, slivers dropped). Fractions are NaN when the
        denominator is zero (empty slice or no road).
    """
    return coverages([strands], polygon, road_width, cap, min_void_area)[0]


def coverages(
    strand_sets: Sequence[Sequence[Strand]],
    polygon,
    road_width: float,
    cap: str = "flat",
    min_void_area: float | None = None,
    deposits: Sequence | None = None,
) -> list[dict]:
    """:func:`coverage` of several sets of roads on one slice (mm), each strand's road built once.

    A plan measures its planned roads and then the same roads with the gap fill added; the roads
    the sets share are buffered once. Each result is the one :func:`coverage` gives for that set.

    Args:
        strand_sets: the sets of roads; a strand may be in several.
        polygon, road_width, cap, min_void_area: as for :func:`coverage` (mm, mm², shared by all sets).
        deposits: per set, its :func:`road_footprint` (same ``road_width`` and ``cap``) if already
            computed, e.g. by the gap fill, or None: the union is most of the cost.

    Returns:
        one :func:`coverage` dict per set, in order.
    """
    _check_road_args(road_width, cap)
    if min_void_area is None:
        min_void_area = (road_width / 20) ** 2
    memo: dict = {}
    # Predicates against the slice are much faster on a prepared geometry; the caller's stays as it was.
    prepared = shapely.is_prepared(polygon)
    shapely.prepare(polygon)
    try:
        # Each footprint is the union of all its set's pieces and joins, as in road_footprint: adding
        # the gap fill to the planned roads' union instead would be quicker, but GEOS then splits the
        # void into slightly different components and a few slivers pass min_void_area or not.
        deposits = deposits or [None] * len(strand_sets)
        return [_coverage(*_road_parts(strands, road_width, cap, memo), polygon, min_void_area, deposit)
                for strands, deposit in zip(strand_sets, deposits)]
    finally:
        if not prepared:
            shapely.destroy_prepared(polygon)


def _union(pieces: list, joins: list):
    return shapely.union_all(pieces + joins) if pieces or joins else shapely.Polygon()


def _coverage(pieces: list, joins: list, polygon, min_void_area: float, deposit=None) -> dict:
    deposit = _union(pieces, joins) if deposit is None else deposit
    slice_area = float(polygon.area)
    deposited_area = float(deposit.area)
    inside = float(shapely.intersection(deposit, polygon).area)
    overlap_area = _overlap_area(pieces, polygon)

    # The parts of the difference are disjoint polygons: those kept form a valid multipolygon as they are.
    parts = [g for g in shapely.get_parts(shapely.difference(polygon, deposit)) if g.area >= min_void_area]
    void_geom = (parts[0] if len(parts) == 1 else shapely.MultiPolygon(parts)) if parts else shapely.Polygon()

    def frac(a, b):
        return a / b if b > 0 else math.nan

    covered = frac(inside, slice_area)
    return {
        "covered": covered,
        "void": 1.0 - covered,
        "overlap": frac(overlap_area, slice_area),
        "outside": frac(deposited_area - inside, deposited_area),
        "slice_area": slice_area,
        "deposited_area": deposited_area,
        "void_geometry": void_geom,
    }


def _overlap_area(pieces: list, polygon) -> float:
    """Area inside ``polygon`` covered by two or more of the road pieces, mm²: the union of their
    pairwise intersections.

    Pieces that meet end to end only touch (flat caps), so any area two pieces share is a second
    pass of material. Join discs are left out: they add the outer side of a corner, laid once.
    """
    if len(pieces) < 2:
        return 0.0
    arr = np.array(pieces, dtype=object)
    i, j = shapely.STRtree(arr).query(arr, predicate="intersects")
    keep = i < j
    inter = shapely.get_parts(shapely.intersection(arr[i[keep]], arr[j[keep]]))
    # Pieces that touch meet in lines and points, which have no area; GEOS unions polygons alone far
    # faster than collections mixing them with lines.
    inter = inter[(shapely.get_type_id(inter) == shapely.GeometryType.POLYGON) & (shapely.area(inter) > 0)]
    if not len(inter):
        return 0.0
    # Most intersections meet no other one: they are parts of the union as they are, and only the
    # rest need the (costly) union.
    a, b = shapely.STRtree(inter).query(inter, predicate="intersects")
    meets = np.zeros(len(inter), dtype=bool)
    meets[a[a != b]] = True
    shapes = inter[~meets]
    if meets.any():
        try:
            merged = shapely.union_all(inter[meets])
        except shapely.errors.GEOSException:
            # GEOS's floating noder can fail on near-coincident slivers (a road set shared by near-identical
            # slices met one); snap rounding to 1e-6 mm cannot, and moves the area by far less than it rounds
            merged = shapely.union_all(inter[meets], grid_size=1e-6)
        shapes = np.concatenate([shapes, shapely.get_parts(merged)])
    # Clip to the slice only what is not inside it (coverages prepares the slice for this test).
    inside = shapely.contains_properly(polygon, shapes)
    clipped = shapely.intersection(shapes[~inside], polygon)
    return float(shapely.area(shapes[inside]).sum() + shapely.area(clipped).sum())
