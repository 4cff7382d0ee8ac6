"""Toolpath quality metrics: alignment (paper eq. 5), coverage, turning radius, strand counts, stacking.

All lengths are mm, areas mm², angles radians. A *strand* is :class:`cam.strands.Strand` (a polyline
``points`` (M, 2) mm, printed in order); a *slice* is a shapely Polygon/MultiPolygon (mm); a *field* is
anything with ``direction(xy (N, 2)) -> (N, 2)`` unit vectors (:class:`geometry.field.OrientationField`).

Definitions (the README's metrics section repeats them for users):

- **alignment f** — the paper's eq. 5: the mean over samples of ``|t̂ · v|``, t̂ the unit road direction,
  v the unit field direction at the sample. Samples are taken every ``spacing`` mm of arc length
  (segment midpoints of a uniform subdivision) rather than uniformly in each Bézier segment's parameter,
  so that every millimetre of road weighs the same whatever planner made it.
- **roads** — each strand buffered by half its width (``Strand.width`` when set, as on variable-width
  plastic gap fill, else the process road width w) with round joins and flat caps (``cap="flat"``, default:
  a strand ending on the slice edge deposits up to the edge, as the fiber is cut there) or round caps.
- **covered** — area(slice ∩ union of roads) / area(slice); **void** = 1 − covered.
- **overlap** — area inside the slice covered by two or more roads / area(slice). A strand's own
  passes count separately: every strand is split into *pieces*, each buffered by w/2 with flat caps,
  and the overlap is the union of the pairwise intersections of all pieces of all strands. Cuts go
  (a) at sharp vertices (turning > :data:`SHARP_TURN`): the inside of such a corner is laid by both
  legs and counts, ``(w/2)² tan(δ/2)`` for a corner turning δ; (b) in the middle of a segment
  wherever the accumulated smooth turning passes another :data:`PIECE_TURN` — a piece turning less
  than a right angle cannot fold back onto itself, so hairpins, loops and spirals are counted, while
  the two flat caps are square to the same segment and abut exactly, so a smooth curve gains
  nothing; (c) at every vertex where the road turns tighter than ``TIGHT_FACTOR · w/2`` (see
  :func:`turning_radii`, window w/2), making single-segment pieces whose rectangles overlap on the
  inside of the turn, as the material does. Closed strands start in the middle of a segment.
  The union of the pieces and of discs at the cut points (round joins) is the road footprint.
  Paths are first simplified (Douglas–Peucker) to ``w · SIMPLIFY`` (w/200), which bounds the work
  on densely sampled strands and moves areas by far less than the reported rounding.
- **outside** — area(union of roads − slice) / area(union of roads): the share of the deposited
  footprint that lies outside the slice.
- **kinds** — coverage, overlap and outside count every strand, fiber and plastic: all deposit
  material. Alignment f and the minimum turning radius of :func:`layer_metrics` are properties of the
  fiber roads (eq. 5 and the r_min constraint are about fiber): they are taken over the layer's fiber
  strands, so plastic gap fill (matrix only, turning as tight as its void) does not enter them; a layer
  with no fiber strand at all (fiber disabled, every planned road printed as plastic) is measured
  over all its strands. The functions themselves take an optional ``kind``. In :func:`strand_stats`
  ``strands`` counts every strand, ``fiber_strands`` and ``cuts`` fiber only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from scipy.spatial import cKDTree

from cam.strands import FIBER, Strand

#: A vertex turning more than this (radians) is a corner: pieces for the overlap count split there.
SHARP_TURN = math.radians(20.0)
#: Largest accumulated turning (radians) of one piece of a strand in the overlap count.
PIECE_TURN = math.pi / 2
#: A vertex whose turning radius (window w/2) is below this × w/2 is tight: cut into single segments.
TIGHT_FACTOR = 0.9
#: Default sample spacing for alignment, mm of arc length.
ALIGNMENT_SPACING = 0.5
#: Default arc-length window of the turning-radius estimate, mm (neighbours at ±window/2).
RADIUS_WINDOW = 1.0
#: Endpoints within this many road widths of one in the layer below count as a stacked seam.
SEAM_RADIUS_FACTOR = 2.0

_EPS = 1e-12


# ---------------------------------------------------------------------------------------------
# polylines


def _clean_path(points: np.ndarray, closed: bool) -> np.ndarray:
    """The polyline as printed, (P, 2) mm, without zero-length segments; closed paths repeat the start."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) > 1:
        keep = np.r_[True, np.linalg.norm(np.diff(p, axis=0), axis=1) > _EPS]
        p = p[keep]
    if closed and len(p) > 2:
        if np.linalg.norm(p[-1] - p[0]) <= _EPS:
            p = p[:-1]
        p = np.vstack([p, p[:1]])
    return p


def _arc_length(path: np.ndarray) -> np.ndarray:
    """Cumulative arc length at each vertex, (P,) mm, starting at 0."""
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]


def sample_polyline(points, spacing: float, closed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Near-uniform arc-length samples of a polyline and the unit tangent there.

    The polyline (length L mm) is cut into K = ceil(L / spacing) equal pieces and sampled at their
    midpoints, so samples never sit on a vertex (where the tangent is undefined) and are at most
    ``spacing`` mm apart.

    Args:
        points: (M, 2) vertices, mm, in printing order.
        spacing: largest distance between samples along the curve, mm (> 0).
        closed: the polyline returns from its last vertex to its first.

    Returns:
        ``(xy, tangents)``: (K, 2) sample positions, mm, and (K, 2) unit tangents in printing
        direction. Both are empty (0, 2) for a polyline of zero length.
    """
    if spacing <= 0:
        raise ValueError(f"spacing must be > 0 mm, not {spacing}")
    path = _clean_path(points, closed)
    if len(path) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    s = _arc_length(path)
    length = s[-1]
    k = max(1, math.ceil(length / spacing))
    sk = (np.arange(k) + 0.5) * (length / k)
    seg = np.clip(np.searchsorted(s, sk, side="right") - 1, 0, len(path) - 2)
    d = path[seg + 1] - path[seg]
    seg_len = s[seg + 1] - s[seg]
    xy = path[seg] + d * ((sk - s[seg]) / seg_len)[:, None]
    return xy, d / seg_len[:, None]


def _cached(memo: dict | None, tag, objs: tuple, compute):
    """``compute()``, or what it returned before for the same objects (by identity) when ``memo`` (a
    dict the caller keeps across the layers of one plan, where layers print the same strands) has it.
    The objects are kept with the value, so their ids stay theirs while the memo lives."""
    if memo is None:
        return compute()
    key = (tag, *map(id, objs))
    hit = memo.get(key)
    if hit is None or any(a is not b for a, b in zip(hit[0], objs)):
        hit = memo[key] = (objs, compute())
    return hit[1]


def _strand_samples(strands: Sequence[Strand], spacing: float, memo: dict | None = None):
    """Concatenated samples of all strands and the strand index of each sample."""
    xs, ts, owner = [], [], []
    for i, st in enumerate(strands):
        xy, t = _cached(memo, ("samples", spacing), (st,),
                        lambda: sample_polyline(st.points, spacing, st.closed))
        xs.append(xy)
        ts.append(t)
        owner.append(np.full(len(xy), i))
    if not xs:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=int)
    return np.vstack(xs), np.vstack(ts), np.concatenate(owner)


# ---------------------------------------------------------------------------------------------
# alignment


def _alignment_samples(strands, field, spacing, memo: dict | None = None):
    xy, t, owner = _strand_samples(strands, spacing, memo)
    if len(xy) == 0:
        return np.zeros(0), owner
    v = np.asarray(field.direction(xy), dtype=float).reshape(-1, 2)
    return np.abs(np.einsum("ij,ij->i", t, v)), owner


def alignment(
    strands: Sequence[Strand], field, spacing: float = ALIGNMENT_SPACING, kind: str | None = None
) -> float:
    """The paper's alignment f (eq. 5): mean of |t̂ · v| over samples every ``spacing`` mm of road.

    Args:
        strands: the roads of a layer.
        field: has ``direction(xy (N, 2)) -> (N, 2)`` unit vectors.
        spacing: sample spacing along each strand, mm.
        kind: only strands of this kind (``"fiber"`` or ``"plastic"``); None: all kinds.

    Returns:
        f in [0, 1] (1 = every road along the field), or NaN when there is no road.
    """
    if kind is not None:
        strands = [s for s in strands if s.kind == kind]
    dots, _ = _alignment_samples(strands, field, spacing)
    return float(dots.mean()) if len(dots) else math.nan


def alignment_per_strand(strands: Sequence[Strand], field, spacing: float = ALIGNMENT_SPACING) -> np.ndarray:
    """Alignment f (eq. 5) of each strand on its own, (n,) in [0, 1]; NaN for a zero-length strand.

    Sampling is that of :func:`alignment`, so the layer's f is the sample-count-weighted mean of these.
    """
    dots, owner = _alignment_samples(strands, field, spacing)
    n = len(strands)
    sums = np.bincount(owner, weights=dots, minlength=n)
    counts = np.bincount(owner, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


# ---------------------------------------------------------------------------------------------
# coverage


def _open_turning_radii(path: np.ndarray, starts: np.ndarray, counts: np.ndarray,
                        h: np.ndarray, at: slice = slice(None)) -> np.ndarray:
    """:func:`turning_radii` ``(p, window=2 h[k])`` of many open polylines at once, concatenated, mm.

    Polyline k is ``path[starts[k] : starts[k] + counts[k]]`` (mm, no zero-length segment, as
    :func:`_clean_path` and :func:`_coverage_path` give them, at least 3 vertices). :func:`turning_radii`
    is this on one polyline; batched, each polyline gets the floats it gets alone: every step is
    element-wise, and the two that are not, arc length and the neighbour search, run per polyline.
    ``at``: the vertices (of ``path``) whose radii are returned, e.g. a closed path's middle period.
    """
    n = len(path)
    sel = np.arange(n)[at]
    owner = np.repeat(np.arange(len(counts)), counts)[sel]
    hv = h[owner]
    first, last = starts[owner], (starts + counts - 1)[owner]
    d = np.linalg.norm(np.diff(path, axis=0), axis=1)  # entries across two polylines are not used
    s = np.empty(n)
    right_lo, left_hi, right_hi = (np.empty(len(sel), dtype=np.intp) for _ in range(3))
    s[starts] = 0.0
    for a, m in zip(starts.tolist(), counts.tolist()):
        np.cumsum(d[a : a + m - 1], out=s[a + 1 : a + m])
    sc = s[sel]
    # neighbours' arc lengths, clipped to the polyline
    lo = np.clip(sc - hv, s[first], s[last])
    hi = np.clip(sc + hv, s[first], s[last])
    group = np.searchsorted(sel, np.r_[starts, n]).tolist()  # each polyline's entries of sel
    for k, (a, m) in enumerate(zip(starts.tolist(), counts.tolist())):
        g = slice(group[k], group[k + 1])
        sk = s[a : a + m]
        right_lo[g] = sk.searchsorted(lo[g], side="right")
        left_hi[g] = sk.searchsorted(hi[g], side="left")
        right_hi[g] = sk.searchsorted(hi[g], side="right")
    seg_len = np.diff(s)

    def neighbour(target, v, snap, right):
        seg = np.clip(right - 1, first, last - 1)
        frac = (target - s[seg]) / seg_len[seg]
        interp = path[seg] + (path[seg + 1] - path[seg]) * frac[:, None]
        return np.where(snap[:, None], path[v], interp)

    v = first + right_lo - 1  # last vertex at or before s - h
    a = neighbour(lo, v, (sc - s[v]) <= 2 * hv, first + right_lo)
    v = np.minimum(first + left_hi, last)  # first vertex at or after s + h
    c = neighbour(hi, v, (s[v] - sc) <= 2 * hv, first + right_hi)
    return _circum_radius(a, path[sel], c)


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
) -> list[dict]:
    """:func:`coverage` of several sets of roads on one slice (mm), each strand's road built once.

    A plan measures its planned roads and then the same roads with the gap fill added; the roads
    the sets share are buffered once. Each result is the one :func:`coverage` gives for that set.

    Args:
        strand_sets: the sets of roads; a strand may be in several.
        polygon, road_width, cap, min_void_area: as for :func:`coverage` (mm, mm², shared by all sets).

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
        return [_coverage(*_road_parts(strands, road_width, cap, memo), polygon, min_void_area)
                for strands in strand_sets]
    finally:
        if not prepared:
            shapely.destroy_prepared(polygon)


def _union(pieces: list, joins: list):
    return shapely.union_all(pieces + joins) if pieces or joins else shapely.Polygon()


def _coverage(pieces: list, joins: list, polygon, min_void_area: float) -> dict:
    deposit = _union(pieces, joins)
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
        shapes = np.concatenate([shapes, shapely.get_parts(shapely.union_all(inter[meets]))])
    # Clip to the slice only what is not inside it (coverages prepares the slice for this test).
    inside = shapely.contains_properly(polygon, shapes)
    clipped = shapely.intersection(shapes[~inside], polygon)
    return float(shapely.area(shapes[inside]).sum() + shapely.area(clipped).sum())


# ---------------------------------------------------------------------------------------------
# turning radius


def turning_radii(points, closed: bool = False, window: float = RADIUS_WINDOW) -> np.ndarray:
    """Turning radius at each vertex of a polyline, (K,) mm, from circumscribed circles.

    At vertex i (arc length s) the radius is that of the circle through three points: the vertex
    and one neighbour on each side about h = window/2 away along the curve. Each neighbour is the
    nearest vertex at least h away when that vertex is within 2h (exact for vertices sampled on a
    curve, however dense), otherwise the point exactly h along the segment (so a corner between long
    segments reads as tight, h/√2 for a right angle, as the nozzle really turns there).
    Because the neighbours are chosen by arc length, dense sampling does not turn vertex noise into
    curvature noise. For an open polyline the end vertices, and neighbours that would fall beyond an
    end, use the end point; radii at the two ends are ``inf``.

    Args:
        points: (M, 2) vertices, mm.
        closed: the polyline returns to its first vertex.
        window: arc length spanned by the three points, mm; should be small against the radii of
            interest (the estimate averages curvature over it) and larger than the sampling noise.

    Returns:
        (K,) radii, mm, one per distinct vertex (K = M without repeated points); ``inf`` where the
        three points are collinear.
    """
    if window <= 0:
        raise ValueError(f"window must be > 0 mm, not {window}")
    path = _clean_path(points, closed)
    if closed and len(path) > 3:
        core = path[:-1]
        n = len(core)
        ext = np.vstack([core, core, core, core[:1]])  # three periods, the middle one is measured
        return _open_turning_radii(ext, np.array([0]), np.array([len(ext)]), np.array([window / 2]),
                                   at=slice(n, 2 * n))
    if len(path) < 3:
        return np.full(len(path), np.inf)
    return _open_turning_radii(path, np.array([0]), np.array([len(path)]), np.array([window / 2]))


def _circum_radius(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Radius (mm) of the circle through each row's three points; ``inf`` where they are collinear
    (cross ~ 0 relative to the triangle's size) or b coincides with a neighbour (a degenerate end),
    0 where the path doubles back on itself (a and c coincide: a hairpin, not a straight line)."""
    ab = np.linalg.norm(b - a, axis=1)
    bc = np.linalg.norm(c - b, axis=1)
    ca = np.linalg.norm(a - c, axis=1)
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ab * bc * ca / (2 * cross)
    r[~np.isfinite(r) | (cross <= 1e-12 * np.maximum(ab * bc, _EPS))] = np.inf
    r[ca <= 1e-9 * np.maximum(ab, bc)] = 0.0
    r[(ab <= _EPS) | (bc <= _EPS)] = np.inf
    return r


def min_turning_radius(
    strands: Sequence[Strand], window: float = RADIUS_WINDOW, kind: str | None = None
) -> float:
    """Smallest :func:`turning_radii` over the strands (optionally only one ``kind``), mm; inf if none."""
    return _min_turning_radius([s for s in strands if kind is None or s.kind == kind], window)


def _min_turning_radius(strands: Sequence[Strand], window: float, memo: dict | None = None) -> float:
    def smallest(s: Strand) -> float:
        r = turning_radii(s.points, s.closed, window)
        return float(r.min()) if len(r) else math.inf

    return min((_cached(memo, ("radius", window), (s,), lambda: smallest(s)) for s in strands),
               default=math.inf)


# ---------------------------------------------------------------------------------------------
# strand counts and lengths


def strand_stats(strands: Sequence[Strand], memo: dict | None = None) -> dict:
    """Counts and lengths of a layer's strands, in printing order.

    Returns:
        dict with ``strands`` (count), ``fiber_strands``, ``cuts`` (fiber strands that end with a cut:
        fiber strands minus those continuing into the next layer), ``extruded_length`` (mm of road),
        ``fiber_length`` (mm of it laid with fiber) and ``travel_length`` (mm, straight moves from each
        strand's end to the next one's start; travel before the first and after the last strand of the
        layer is not included).
        ``memo``: see :func:`layer_metrics`.
    """
    fiber = [s for s in strands if s.kind == FIBER]
    length = {id(s): _cached(memo, "length", (s,), lambda: s.length) for s in strands}
    extruded = float(sum(length[id(s)] for s in strands))
    if len(strands) > 1:
        ends = np.array([s.end for s in strands[:-1]])
        starts = np.array([s.start for s in strands[1:]])
        travel = float(np.linalg.norm(starts - ends, axis=1).sum())
    else:
        travel = 0.0
    return {
        "strands": len(strands),
        "fiber_strands": len(fiber),
        "cuts": len(fiber) - sum(1 for s in fiber if s.continues_to_next_layer),
        "extruded_length": extruded,
        "fiber_length": float(sum(length[id(s)] for s in fiber)),
        "travel_length": travel,
    }


# ---------------------------------------------------------------------------------------------
# stacking between consecutive layers


def _seams(strands: Sequence[Strand], drop_end_if_continues: bool, drop_first_start: bool) -> np.ndarray:
    """Seam points of a layer, (S, 2) mm: start and end of open strands, the start of closed ones."""
    pts = []
    for i, s in enumerate(strands):
        if len(s.points) == 0:
            continue
        if not (drop_first_start and i == 0):
            pts.append(s.start)
        if not s.closed and not (drop_end_if_continues and s.continues_to_next_layer):
            pts.append(s.end)
    return np.array(pts, dtype=float).reshape(-1, 2)


def stacked_seams(
    strands_below: Sequence[Strand],
    strands_above: Sequence[Strand],
    road_width: float,
    radius_factor: float = SEAM_RADIUS_FACTOR,
) -> float:
    """Fraction of the upper layer's seams that sit on a seam of the layer below.

    A seam is a strand's start or end (an open strand has two, a closed strand one: its start, where
    it also ends). An upper seam is stacked when a seam of the layer below lies within
    ``radius_factor × road_width`` mm (default 2 w). A strand carried across the layer change without
    a cut (``continues_to_next_layer``) leaves no seam there: its end below and the first upper
    strand's start are left out.

    Returns:
        stacked upper seams / upper seams, in [0, 1]; 0 when the upper layer has no seam.
    """
    carried = any(s.continues_to_next_layer for s in strands_below)
    below = _seams(strands_below, drop_end_if_continues=True, drop_first_start=False)
    above = _seams(strands_above, drop_end_if_continues=False, drop_first_start=carried)
    if len(above) == 0 or len(below) == 0:
        return 0.0
    dist, _ = cKDTree(below).query(above, k=1)
    return float(np.mean(dist <= radius_factor * road_width * (1 + 1e-9)))


def stacked_gaps(void_below, void_above) -> float:
    """Fraction of the upper layer's void area that lies over void of the layer below.

    Args:
        void_below, void_above: shapely void geometry (``coverage(...)["void_geometry"]``), mm², or None.

    Returns:
        area(void_below ∩ void_above) / area(void_above) in [0, 1]; 0 when the upper layer has no void.
    """
    if void_above is None or void_above.is_empty or void_above.area <= 0:
        return 0.0
    if void_below is None or void_below.is_empty:
        return 0.0
    return float(min(1.0, shapely.intersection(void_below, void_above).area / void_above.area))


# ---------------------------------------------------------------------------------------------
# report


def fiber_roads(strands: Sequence[Strand]) -> list[Strand]:
    """The strands alignment and turning radius are reported over: the fiber strands, or every strand
    when the layer has no fiber strand (a plastic-only print of the planned roads); see the module doc."""
    fiber = [s for s in strands if s.kind == FIBER]
    return fiber if fiber else list(strands)


def _json_number(x: float, digits: int):
    """Round for report.json; NaN and inf (no road, no curve) become None."""
    x = float(x)
    return round(x, digits) if math.isfinite(x) else None


def layer_metrics(
    strands: Sequence[Strand],
    polygon,
    field,
    road_width: float,
    *,
    below: tuple[Sequence[Strand], object] | None = None,
    cov: dict | None = None,
    spacing: float = ALIGNMENT_SPACING,
    window: float = RADIUS_WINDOW,
    cap: str = "flat",
    memo: dict | None = None,
) -> dict:
    """All per-layer metrics as a JSON-serialisable dict for report.json.

    Args:
        strands, polygon, field, road_width: as for :func:`alignment` and :func:`coverage` (mm).
        below: ``(strands_below, void_below)`` of the previous layer to add the stacking metrics
            (``void_below`` from ``coverage(...)["void_geometry"]``); None for the first layer.
        cov: this layer's :func:`coverage` result if already computed (keeps its void geometry for
            the next layer without computing it twice).
        spacing, window, cap: see :func:`alignment`, :func:`turning_radii`, :func:`coverage`.
        memo: a dict the caller keeps (empty at first) while it measures the layers of one plan:
            what is computed per strand (samples, radii, lengths) or per pair of void geometries
            (stacked gaps) is computed once for the layers that print the same strand objects. Only
            for strands and geometries not changed meanwhile.

    Alignment and the turning radius are over :func:`fiber_roads` (plastic gap fill left out, see the
    module docstring); coverage and counts over every strand.

    Returns:
        dict: ``alignment``, ``alignment_samples``, ``covered``, ``void``, ``overlap``, ``outside``
        (fractions, 5 decimals), ``slice_area_mm2``, ``min_turning_radius_mm``, ``strands``,
        ``fiber_strands``, ``cuts``, ``extruded_mm``, ``fiber_mm``, ``travel_mm`` (3 decimals), and with ``below``
        also ``stacked_seams`` and ``stacked_gaps``. Undefined values (no road, straight roads'
        radius) are None.
    """
    if cov is None:
        cov = coverage(strands, polygon, road_width, cap=cap)
    roads = fiber_roads(strands)
    dots, _ = _alignment_samples(roads, field, spacing, memo)
    stats = strand_stats(strands, memo)
    out = {
        "alignment": _json_number(dots.mean() if len(dots) else math.nan, 5),
        "alignment_samples": int(len(dots)),
        "covered": _json_number(cov["covered"], 5),
        "void": _json_number(cov["void"], 5),
        "overlap": _json_number(cov["overlap"], 5),
        "outside": _json_number(cov["outside"], 5),
        "slice_area_mm2": _json_number(cov["slice_area"], 3),
        "min_turning_radius_mm": _json_number(_min_turning_radius(roads, window, memo), 3),
        "strands": stats["strands"],
        "fiber_strands": stats["fiber_strands"],
        "cuts": stats["cuts"],
        "extruded_mm": _json_number(stats["extruded_length"], 3),
        "fiber_mm": _json_number(stats["fiber_length"], 3),
        "travel_mm": _json_number(stats["travel_length"], 3),
    }
    if below is not None:
        strands_below, void_below = below
        out["stacked_seams"] = _json_number(stacked_seams(strands_below, strands, road_width), 5)
        out["stacked_gaps"] = _json_number(_stacked_gaps(void_below, cov["void_geometry"], memo), 5)
    return out


def _stacked_gaps(void_below, void_above, memo: dict | None = None) -> float:
    return _cached(memo, "stacked_gaps", (void_below, void_above),
                   lambda: stacked_gaps(void_below, void_above))


def total_metrics(layers: Sequence[dict]) -> dict:
    """Whole-part totals from :func:`layer_metrics` dicts.

    Counts and lengths are summed; alignment (and ``alignment_fiber``) is the mean over all samples of
    all layers (eq. 5 over the part); covered / void / overlap / outside (and ``void_planned``) are
    weighted by slice area (outside approximately,
    by slice area rather than deposited area); the turning radius is the minimum; stacking metrics
    are averaged over the layer pairs that have them.
    """
    def vals(key):
        return [(d[key], d) for d in layers if d.get(key) is not None]

    out: dict = {"layers": len(layers)}
    for key in ("strands", "fiber_strands", "cuts"):
        out[key] = int(sum(d.get(key) or 0 for d in layers))
    for key in ("extruded_mm", "fiber_mm", "travel_mm"):
        out[key] = _json_number(sum(d.get(key) or 0.0 for d in layers), 3)
    out["alignment"] = _pooled(layers, "alignment")
    area = sum(d.get("slice_area_mm2") or 0.0 for d in layers)
    for key in ("covered", "void", "overlap", "outside"):
        out[key] = _area_weighted(vals(key))
    out["slice_area_mm2"] = _json_number(area, 3)
    radii = [v for v, _ in vals("min_turning_radius_mm")]
    out["min_turning_radius_mm"] = _json_number(min(radii) if radii else math.inf, 3)
    def pair_mean(key):  # stacking metrics: the mean over the layer pairs that have them
        pairs = vals(key)
        if pairs:
            out[key] = _json_number(sum(v for v, _ in pairs) / len(pairs), 5)

    for key in ("stacked_seams", "stacked_gaps"):
        pair_mean(key)
    # Keys a plan's report adds (cam.pipeline.measure), pooled by the same rules when present.
    if vals("void_planned"):
        out["void_planned"] = _area_weighted(vals("void_planned"))
    if any("alignment_fiber" in d for d in layers):
        out["alignment_fiber"] = _pooled(layers, "alignment_fiber")
    for key in ("stacked_seams_roads", "stacked_gaps_printed"):
        pair_mean(key)
    if any("gap_fill_roads" in d for d in layers):
        out["gap_fill_roads"] = int(sum(d.get("gap_fill_roads") or 0 for d in layers))
        out["gap_fill_mm"] = _json_number(sum(d.get("gap_fill_mm") or 0.0 for d in layers), 3)
    return out


def _pooled(layers: Sequence[dict], key: str):
    """Mean of ``key`` over all samples of all layers (``<key>_samples`` per layer), 5 decimals."""
    have = [d for d in layers if d.get(key) is not None]
    n = sum(d.get(f"{key}_samples", 0) for d in have)
    return _json_number(sum(d[key] * d[f"{key}_samples"] for d in have) / n if n else math.nan, 5)


def _area_weighted(pairs) -> float | None:
    """Slice-area-weighted mean of (value, layer dict) pairs, 5 decimals."""
    w = sum(d.get("slice_area_mm2") or 0.0 for _, d in pairs)
    return _json_number(sum(v * (d.get("slice_area_mm2") or 0.0) for v, d in pairs) / w if w else math.nan, 5)
