"""Plastic gap fill: variable-width matrix-only roads in the voids the fiber roads leave.

The spline planner's fiber roads leave voids (the paper, §3.2: "gaps between different spline
families"; thin slivers where truss members converge, triangles at junctions and corners) that
fiber cannot fill under its minimum turning radius. As PrusaSlicer's gap fill does, they are filled
with plastic roads as wide as the void, along its medial axis.

Method (lengths mm, areas mm²; w = ``GapFillOptions.road_width``):

1. **Void.** The slice minus the footprint of the given roads, built exactly as
   :func:`cam.metrics.coverage` builds it (:func:`cam.metrics.road_footprint`: each strand
   buffered by half its own width, flat caps), so the void filled is the void the metric reports.
   Components smaller than ``min_area`` are left.
2. **Thick voids: contour-parallel loops.** Where a void is at least 2w across, closed loops of
   width w go at insets w/2, 3w/2, ...: loop k is the boundary of (V ⊖ (k+1)w) ⊕ w/2 (⊖/⊕: erosion
   and dilation by a disc), a morphological opening, so a loop lies only where the void is at least
   2w wide and its two sides are at least w apart: loops neither leave the void nor lay material
   twice. (Below 2w a loop's two sides would overlap; such voids go to step 3, one road up to
   ``max_width`` wide.)
3. **Thin voids, and what the loops leave: medial-axis roads.** A road centred on the void's medial
   axis with the local width 2r (r the inscribed radius) touches both sides of the void: it fills
   the void there and overlaps nothing. The axis is the Voronoi diagram of boundary samples (every
   ``resolution`` mm) restricted to the void, computed for all void components in one Delaunay
   triangulation; r is the distance to the boundary. Pruning is that of
   :mod:`geometry.medial_axis` in two vectorised steps: a Voronoi ridge is kept only when its two
   generating samples are more than :data:`AXIS_ARC_RATIO` times their distance apart along the
   boundary (the void's two sides, not facet noise or the two legs of a blunt corner: a right-angle
   corner has ratio √2 and goes, a 60° wedge ratio 2 and stays), then leaves protruding less than
   max(:data:`LEAF_PRUNE_RATIO` r_J, resolution) beyond their junction's disc go. (One call of
   :func:`geometry.medial_axis.medial_axis` per void component cost ~10 ms each, 0.3–0.6 s per MBB
   layer; this skeleton costs about a tenth of that.) Free ends, where the axis stops short of the
   void's end wall, are prolonged along the end tangent up to the wall, by at most the end radius,
   so the flat cap reaches the wall.

   Along each branch the width 2r is averaged over ±w/2 of arc length (inside a junction's disc
   it takes the value just outside: the junction's radius is not the branch's width); stretches
   narrower than ``min_gap`` are left (a road much wider than its gap mostly lays material twice);
   the rest, clipped to [``min_width``, ``max_width``], is cut into pieces about ``piece_length``
   long, each printed at its length-weighted mean width rounded to ``width_step``, and
   neighbours of equal width are merged: pieces are few. Consecutive pieces meet in the middle of
   a segment, where both flat caps are square to it, so they abut exactly. Gaps narrower than
   ``min_width`` overlap their neighbours a little, voids wider than ``max_width`` (below 2w) keep
   a thin unfilled margin.
4. **Short roads** (a loop, or a connected network of medial-axis pieces, by its total length)
   under ``min_length`` are dropped.
5. **Order.** A nearest-neighbour chain from ``start`` (by default the end of the last given
   strand): an open road is entered at its nearer end, a loop at its nearest vertex.
   Deterministic: roads are generated in a fixed order and ties go to the lower index.

Numbers along the axis are computed with numpy over all branches at once; Python loops run over
roads and branches, never over samples.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, cKDTree
from shapely.geometry import MultiPolygon, Polygon

from cam.metrics import road_footprint
from geometry.medial_axis import graph_chains
from cam.strands import PLASTIC, Strand

__all__ = ["GapFillOptions", "fill_gaps", "void_parts", "AXIS_ARC_RATIO", "LEAF_PRUNE_RATIO"]

#: A skeleton ridge is kept when its two generating boundary samples are more than this many times
#: their straight distance apart along the boundary (module docstring, step 3).
AXIS_ARC_RATIO = 1.8
#: A skeleton leaf protruding less than this times its junction's inscribed radius is pruned.
LEAF_PRUNE_RATIO = 0.8
_EPS = 1e-9
_END, _JUNCTION, _LOOP = "end", "junction", "loop"


@dataclass(frozen=True)
class GapFillOptions:
    """Parameters of :func:`fill_gaps`. Lengths mm, areas mm²; None means the default named here.

    road_width: w, the process road width, mm: width of the loops in thick voids and of the given
        strands that carry no width of their own.
    min_width: narrowest plastic road, mm; default 0.4 w. Gaps between ``min_gap`` and this are
        printed this wide.
    max_width: widest plastic road, mm; default 1.5 w. Voids at least 2 w wide get loops of width
        w; between ``max_width`` and 2 w one road of ``max_width`` leaves a thin margin.
    min_gap: stretches of void narrower than this are not filled, mm; default ``min_width`` / 2.
    min_area: void components smaller than this are left, mm²; default w².
    min_length: roads (a loop, or a connected network of medial-axis pieces) shorter than this are
        dropped, mm; default 2 w.
    width_step: plastic widths are multiples of this, mm (0.05).
    piece_length: a medial-axis road is cut into pieces of about this length, each of its own
        width, mm; default w.
    resolution: boundary sample spacing of the medial axis, mm; default ``min_width`` / 2, so the
        narrowest road's gap is resolved.
    loops: lay contour-parallel loops in voids at least 2 w wide (False: medial-axis roads only).
    """

    road_width: float = 0.9
    min_width: float | None = None
    max_width: float | None = None
    min_gap: float | None = None
    min_area: float | None = None
    min_length: float | None = None
    width_step: float = 0.05
    piece_length: float | None = None
    resolution: float | None = None
    loops: bool = True

    def __post_init__(self) -> None:
        if not (self.road_width > 0 and math.isfinite(self.road_width)):
            raise ValueError(f"gap fill: road_width must be > 0 mm, not {self.road_width!r}")
        r = self.resolved()
        checks = [
            (r.min_width > 0, "min_width must be > 0 mm"),
            (r.max_width >= r.min_width, "max_width must be >= min_width"),
            (0 <= r.min_gap <= r.min_width, "min_gap must be in [0, min_width]"),
            (r.min_area >= 0, "min_area must be >= 0 mm²"),
            (r.min_length >= 0, "min_length must be >= 0 mm"),
            (self.width_step > 0, "width_step must be > 0 mm"),
            (r.piece_length > 0, "piece_length must be > 0 mm"),
            (r.resolution > 0, "resolution must be > 0 mm"),
        ]
        for ok, reason in checks:
            if not ok:
                raise ValueError(f"gap fill: {reason}")

    def resolved(self) -> GapFillOptions:
        """A copy with every None replaced by its default (see the class docstring)."""
        w = float(self.road_width)

        def pick(value, default):
            return float(default if value is None else value)

        min_width = pick(self.min_width, 0.4 * w)
        vals = {
            "min_width": min_width,
            "max_width": pick(self.max_width, 1.5 * w),
            "min_gap": pick(self.min_gap, 0.5 * min_width),
            "min_area": pick(self.min_area, w * w),
            "min_length": pick(self.min_length, 2.0 * w),
            "piece_length": pick(self.piece_length, w),
            "resolution": pick(self.resolution, 0.5 * min_width),
        }
        # Bypass __post_init__: the values are the validated defaults of a validated instance.
        out = object.__new__(GapFillOptions)
        for f in dataclasses.fields(self):
            object.__setattr__(out, f.name, vals.get(f.name, getattr(self, f.name)))
        return out


# ---------------------------------------------------------------------------------------------
# void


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


# ---------------------------------------------------------------------------------------------
# loops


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


# ---------------------------------------------------------------------------------------------
# skeleton


def _prune_leaves(xy, radius, edges, opts: GapFillOptions, rounds: int = 4):
    """Remove leaves (junction J to free end E, length L) whose tip protrudes less than
    max(LEAF_PRUNE_RATIO r_J, resolution) beyond J's inscribed disc: L + r_E − r_J below it.
    Returns the chains and the remaining edges."""
    n = len(xy)
    chains = graph_chains(n, edges)
    for _ in range(rounds):
        deg = np.bincount(edges.ravel(), minlength=n)
        dead = np.zeros(n, dtype=bool)
        for path, cyc in chains:
            d0, d1 = deg[path[0]], deg[path[-1]]
            if cyc or not ((d0 == 1 and d1 >= 3) or (d1 == 1 and d0 >= 3)):
                continue
            leaf = path if d1 == 1 else path[::-1]  # junction first
            length = float(np.linalg.norm(np.diff(xy[leaf], axis=0), axis=1).sum())
            if length + radius[leaf[-1]] - radius[leaf[0]] < max(LEAF_PRUNE_RATIO * radius[leaf[0]], opts.resolution):
                dead[leaf[1:]] = True
        if not dead.any():
            break
        edges = edges[~(dead[edges[:, 0]] | dead[edges[:, 1]])]
        chains = graph_chains(n, edges)
    return chains, edges


def _resample_smooth(paths: list[np.ndarray], spacing: float, passes: int = 3) -> list[np.ndarray]:
    """Every path resampled evenly at about ``spacing`` mm (ends kept), then Laplacian-smoothed
    with its ends fixed (Voronoi vertices zigzag by the sampling), all paths at once."""
    counts = np.array([len(q) for q in paths])
    owner = np.repeat(np.arange(len(paths)), counts)
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    xy = np.concatenate(paths)
    step = np.r_[0.0, np.linalg.norm(np.diff(xy, axis=0), axis=1)]
    step[starts] = 0.0
    s = np.cumsum(step)
    s = s - s[starts][owner]
    lens = s[np.r_[starts[1:] - 1, len(s) - 1]]
    n_seg = np.maximum(np.ceil(lens / spacing).astype(int), 1)
    # A global monotone key (path index, then arc length) interpolates all paths in one call.
    big = float(lens.max()) + 1.0
    key = owner * big + s
    t_owner = np.repeat(np.arange(len(paths)), n_seg + 1)
    t_first = np.r_[0, np.cumsum(n_seg + 1)[:-1]]
    rank = np.arange(len(t_owner)) - t_first[t_owner]
    t = t_owner * big + lens[t_owner] * rank / n_seg[t_owner]
    out = np.column_stack([np.interp(t, key, xy[:, 0]), np.interp(t, key, xy[:, 1])])
    fixed = np.zeros(len(out), dtype=bool)
    fixed[t_first] = True
    fixed[np.r_[t_first[1:] - 1, len(out) - 1]] = True
    free = np.flatnonzero(~fixed)
    for _ in range(passes):
        out[free] += 0.5 * (0.5 * (out[free - 1] + out[free + 1]) - out[free])
    return np.split(out, np.cumsum(n_seg + 1)[:-1])


@dataclass
class _Axis:
    """Skeleton branches of the void: per branch a polyline (K, 2) mm, the inscribed radius at its
    points (K,) mm, its end kinds ("end", "junction", "loop") and end node ids (shared by the
    branches meeting at a junction)."""

    paths: list[np.ndarray]
    radii: list[np.ndarray]
    kinds: list[tuple[str, str]]
    nodes: list[tuple[int, int]]


def _skeleton(void: list[Polygon], opts: GapFillOptions) -> _Axis:
    """Pruned Voronoi skeleton of all void parts at once (module docstring, step 3)."""
    empty = _Axis([], [], [], [])
    spacing = opts.resolution
    rings = shapely.get_rings(shapely.segmentize(np.array(void, dtype=object), spacing))
    coords, ring = shapely.get_coordinates(rings, return_index=True)
    same = ring[1:] == ring[:-1]
    seg = np.where(same, np.linalg.norm(np.diff(coords, axis=0), axis=1), 0.0)
    arc = np.r_[0.0, np.cumsum(seg)]
    arc = arc - arc[np.r_[0, np.flatnonzero(~same) + 1]][ring]
    perimeter = np.bincount(ring[1:], weights=seg, minlength=len(rings))
    closing = np.r_[~same, True]  # each ring's last point repeats its first
    pts, p_ring, p_arc = coords[~closing], ring[~closing], arc[~closing]
    if len(pts) < 4:
        return empty
    tri = Delaunay(pts)
    a, b, c = (pts[tri.simplices[:, i]] for i in range(3))
    ab, ac = b - a, c - a
    den = 2.0 * (ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    ab2, ac2 = (ab**2).sum(axis=1), (ac**2).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        centre = a + np.column_stack([(ac[:, 1] * ab2 - ab[:, 1] * ac2) / den, (ab[:, 0] * ac2 - ac[:, 0] * ab2) / den])
    finite = np.isfinite(centre).all(axis=1)
    centre[~finite] = 0.0
    geom = _union(void)
    shapely.prepare(geom)
    inside = finite & shapely.contains_xy(geom, centre[:, 0], centre[:, 1])
    # Voronoi ridges: triangle i and its neighbour j across the edge (p, q) opposite vertex k.
    i = np.repeat(np.arange(len(tri.simplices)), 3)
    k = np.tile(np.arange(3), len(tri.simplices))
    j = tri.neighbors.ravel()
    sel = (j > i) & inside[i] & inside[np.maximum(j, 0)]
    i, j, k = i[sel], j[sel], k[sel]
    p = tri.simplices[i, (k + 1) % 3]
    q = tri.simplices[i, (k + 2) % 3]
    along = np.abs(p_arc[p] - p_arc[q])
    along = np.minimum(along, perimeter[p_ring[p]] - along)
    chord = np.linalg.norm(pts[p] - pts[q], axis=1)
    keep = (p_ring[p] != p_ring[q]) | (along > AXIS_ARC_RATIO * chord)
    i, j = i[keep], j[keep]
    # Both ends inside is not enough: next to a narrow notch a ridge can jump across it.
    short = np.linalg.norm(centre[i] - centre[j], axis=1) < 1e-9
    inner = short | shapely.contains_properly(geom, shapely.linestrings(np.stack([centre[i], centre[j]], axis=1)))
    i, j = i[inner], j[inner]
    if len(i) == 0:
        return empty
    # Cocircular samples give several triangles with one circumcentre: merge them.
    used = np.unique(np.r_[i, j])
    grid = np.round(centre[used] / (spacing * 1e-6)).astype(np.int64)
    _, first, inverse = np.unique(grid, axis=0, return_index=True, return_inverse=True)
    remap = np.full(len(centre), -1, dtype=np.int64)
    remap[used] = inverse.ravel()
    xy = centre[used][first]
    circum = np.linalg.norm(centre - a, axis=1)[used][first]
    edges = np.sort(np.column_stack([remap[i], remap[j]]), axis=1)
    edges = np.unique(edges[edges[:, 0] != edges[:, 1]], axis=0)
    chains, edges = _prune_leaves(xy, circum, edges, opts)
    if not chains:
        return empty
    deg = np.bincount(edges.ravel(), minlength=len(xy))
    kinds = [(_LOOP, _LOOP) if cyc else tuple(_END if deg[v] == 1 else _JUNCTION for v in (path[0], path[-1]))
             for path, cyc in chains]
    nodes = [(-1, -1) if cyc else (int(path[0]), int(path[-1])) for path, cyc in chains]
    paths = _resample_smooth([xy[path] for path, _ in chains], spacing)
    # Inscribed radius: distance to the boundary sampled 4x denser, which errs by at most
    # (spacing/8)²/(2r), 1.4 µm at the narrowest gap filled, and costs far less than exact
    # point-segment distances.
    fine = shapely.get_coordinates(shapely.segmentize(rings, 0.25 * spacing))
    dist, _ = cKDTree(fine).query(np.concatenate(paths))
    radii = np.split(dist, np.cumsum([len(q) for q in paths])[:-1])
    return _Axis(paths, radii, kinds, nodes)


# ---------------------------------------------------------------------------------------------
# medial-axis roads


def _prolong_ends(axis: _Axis, void: list[Polygon], opts: GapFillOptions) -> dict[tuple[int, bool], np.ndarray]:
    """Points prolonging each free end along its end tangent towards the void's wall, by at most
    the end radius (module docstring, step 3), keyed by (branch, at_start), in outward order."""
    tips, tangents, tip_r, where = [], [], [], []
    for bi, (q, r, kd) in enumerate(zip(axis.paths, axis.radii, axis.kinds)):
        for at_start in (True, False):
            if kd[0 if at_start else 1] != _END:
                continue
            p = q[::-1] if at_start else q
            tips.append(p[-1])
            tangents.append(p[-1] - p[max(len(p) - 4, 0)])
            tip_r.append(r[0] if at_start else r[-1])
            where.append((bi, at_start))
    if not tips:
        return {}
    step = opts.resolution
    tips_a, r = np.array(tips), np.array(tip_r)
    t = np.array(tangents)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), _EPS)
    reach = r + 2 * step
    rays = shapely.linestrings(np.stack([tips_a, tips_a + reach[:, None] * t], axis=1))
    boundary = shapely.union_all(shapely.boundary(np.array(void, dtype=object)))
    hits = shapely.intersection(rays, boundary)
    dist = np.where(shapely.is_empty(hits), reach, shapely.distance(shapely.points(tips_a), hits))
    length = np.minimum(dist, r)
    out = {}
    for key, tip, tv, ln in zip(where, tips_a, t, length):
        if ln > 0.25 * step:
            n = max(int(math.ceil(ln / step)), 1)
            out[key] = tip + np.linspace(0.0, ln, n + 1)[1:, None] * tv
    return out


def _axis_arrays(axis: _Axis, void: list[Polygon], opts: GapFillOptions):
    """The branches, prolonged at their free ends, concatenated: ``xy`` (N, 2) mm, ``width``
    (N,) mm (2r, inside a junction's disc the value just outside it), ``branch`` (N,) ids."""
    ext = _prolong_ends(axis, void, opts)
    xs, ws, ids = [], [], []
    for bi, (q, r, kd) in enumerate(zip(axis.paths, axis.radii, axis.kinds)):
        head, tail = ext.get((bi, True)), ext.get((bi, False))
        pts, rad = [q], [r]
        # The prolongation runs between walls as far apart as at the tip: it keeps the tip width.
        if head is not None:
            pts.insert(0, head[::-1])
            rad.insert(0, np.full(len(head), r[0]))
        if tail is not None:
            pts.append(tail)
            rad.append(np.full(len(tail), r[-1]))
        pts, rad = np.concatenate(pts), np.concatenate(rad)
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
        # Inside a junction's disc the inscribed radius is the junction's, wider than the branch.
        outside = np.ones(len(pts), dtype=bool)
        if kd[0] == _JUNCTION:
            outside &= s >= r[0]
        if kd[1] == _JUNCTION:
            outside &= (s[-1] - s) >= r[-1]
        width = 2.0 * rad
        if outside.any() and not outside.all():
            k = np.flatnonzero(outside)
            width = width[k[np.clip(np.searchsorted(k, np.arange(len(pts))), 0, len(k) - 1)]]
        xs.append(pts)
        ws.append(width)
        ids.append(np.full(len(pts), bi))
    return np.concatenate(xs), np.concatenate(ws), np.concatenate(ids)


def _segment_ids(starts: np.ndarray) -> np.ndarray:
    """Ids 0, 1, ... of consecutive runs, from a mask of the elements that start a run."""
    f = starts.copy()
    f[0] = True
    return np.cumsum(f) - 1


def _axis_pieces(axis: _Axis, void: list[Polygon], opts: GapFillOptions) -> list[list[tuple[np.ndarray, float]]]:
    """Near-constant-width pieces along the skeleton (module docstring, steps 3 and 4), as runs:
    lists of consecutive ``(points (K, 2) mm, width mm)`` pieces, each starting where the one
    before it ends."""
    if not axis.paths:
        return []
    xy, width, branch = _axis_arrays(axis, void, opts)
    n = len(xy)
    new_branch = np.r_[True, branch[1:] != branch[:-1]]
    b_first = np.flatnonzero(new_branch)
    b_last = np.r_[b_first[1:], n] - 1
    seg = np.r_[0.0, np.linalg.norm(np.diff(xy, axis=0), axis=1)]
    seg[new_branch] = 0.0  # seg[i]: length from point i-1 to i within a branch

    # Width averaged over about ±w/2 of arc length: ±m samples, clamped to the branch.
    m = max(int(round(0.5 * opts.road_width / opts.resolution)), 1)
    idx = np.arange(n)
    lo = np.maximum(idx - m, b_first[branch])
    hi = np.minimum(idx + m, b_last[branch])
    cum = np.r_[0.0, np.cumsum(width)]
    smooth = (cum[hi + 1] - cum[lo]) / (hi - lo + 1)

    # Runs: stretches of one branch where the void is at least min_gap wide.
    fill = smooth >= opts.min_gap
    run_start = new_branch | np.r_[True, fill[1:] != fill[:-1]]
    run = _segment_ids(run_start)
    n_run = run[-1] + 1
    in_run = ~run_start[1:]  # segment i-1 -> i lies in one run
    seg_len = seg[1:] * in_run
    run_len = np.bincount(run[1:], weights=seg_len, minlength=n_run)
    run_fill = fill[np.flatnonzero(run_start)]

    # Roads: runs joined where they reach a shared junction node; too short networks go.
    run_first = np.flatnonzero(run_start)
    run_last = np.r_[run_first[1:], n] - 1
    run_branch = branch[run_first]
    at_start = run_first == b_first[run_branch]
    at_end = run_last == b_last[run_branch]
    nodes = np.array(axis.nodes, dtype=np.int64).reshape(-1, 2)
    kinds = np.array(axis.kinds, dtype=object).reshape(-1, 2)
    link_run, link_node = [], []
    for mask, col in ((at_start, 0), (at_end, 1)):
        ok = mask & run_fill & (kinds[run_branch, col] == _JUNCTION)
        link_run.append(np.flatnonzero(ok))
        link_node.append(nodes[run_branch[ok], col])
    link_run, link_node = np.concatenate(link_run), np.concatenate(link_node)
    node_ids, node_idx = np.unique(link_node, return_inverse=True)
    size = n_run + len(node_ids)
    graph = coo_matrix((np.ones(len(link_run)), (link_run, n_run + node_idx.ravel())), shape=(size, size))
    _, comp = connected_components(graph, directed=False)
    comp_len = np.bincount(comp[:n_run], weights=run_len * run_fill, minlength=comp.max() + 1)
    good_run = run_fill & (comp_len[comp[:n_run]] >= opts.min_length) & (run_len > 0)

    # Pieces: each run cut into equal chunks about piece_length long; a segment belongs to the
    # chunk holding its midpoint, a point to the chunk of the segment that ends there.
    clipped = np.clip(smooth, opts.min_width, opts.max_width)
    s = np.cumsum(seg)
    s_run = s - s[run_first][run]
    n_chunk = np.maximum(np.round(run_len / opts.piece_length), 1.0)
    mid = 0.5 * (s_run[1:] + s_run[:-1])
    r1 = run[1:]
    seg_chunk = np.minimum(np.floor(mid / np.maximum(run_len[r1], _EPS) * n_chunk[r1]), n_chunk[r1] - 1)
    chunk = np.r_[0.0, np.where(in_run, seg_chunk, 0.0)]
    piece_start = run_start | np.r_[True, chunk[1:] != chunk[:-1]]
    piece = _segment_ids(piece_start)
    n_piece = piece[-1] + 1
    num = np.bincount(piece[1:], weights=0.5 * (clipped[1:] + clipped[:-1]) * seg_len, minlength=n_piece)
    den = np.bincount(piece[1:], weights=seg_len, minlength=n_piece)
    pw = num / np.where(den > 0, den, 1.0)
    pw = np.clip(np.round(pw / opts.width_step) * opts.width_step, opts.min_width, opts.max_width)
    piece_run = run[np.flatnonzero(piece_start)]
    # Neighbours of one run that round to the same width are one piece.
    merge = np.r_[False, (piece_run[1:] == piece_run[:-1]) & np.isclose(pw[1:], pw[:-1], rtol=0, atol=1e-9)]
    group = _segment_ids(~merge)[piece]
    heads = np.flatnonzero(~merge)
    g_width, g_run = pw[heads], piece_run[heads]
    g_first = np.searchsorted(group, np.arange(len(heads)), side="left")
    g_stop = np.searchsorted(group, np.arange(len(heads)), side="right")

    out = []
    for a, b, ri, wd in zip(g_first, g_stop, g_run, g_width):
        if not good_run[ri]:
            continue
        # Consecutive pieces of a run meet in the middle of a segment, where both flat caps are
        # square to that segment: they abut exactly, neither overlapping nor leaving a wedge.
        pts = [xy[a:b]]
        if a > 0 and run[a - 1] == ri:
            pts.insert(0, 0.5 * (xy[a - 1] + xy[a])[None])
        if b < n and run[b] == ri:
            pts.append(0.5 * (xy[b - 1] + xy[b])[None])
        pts = np.concatenate(pts)
        if len(pts) >= 2:
            if not out or out[-1][0] != ri:
                out.append((ri, []))
            out[-1][1].append((pts, float(round(wd, 6))))
    return [pieces for _, pieces in out]


# ---------------------------------------------------------------------------------------------
# order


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


# ---------------------------------------------------------------------------------------------
# entry point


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
