"""The voids' medial axis: the Voronoi diagram of boundary samples restricted to the void, in one
Delaunay triangulation, ridges kept by :data:`AXIS_ARC_RATIO`, leaves pruned by :data:`LEAF_PRUNE_RATIO`,
branches resampled and smoothed; r the inscribed radius (mm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy.spatial import Delaunay, cKDTree
from shapely.geometry import Polygon

from cam.gapfill.options import AXIS_ARC_RATIO, LEAF_PRUNE_RATIO, _END, _JUNCTION, _LOOP, GapFillOptions
from cam.gapfill.voids import _union
from geometry.medial_axis import graph_chains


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
