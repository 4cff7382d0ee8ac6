"""The raw skeleton of one polygon part: dense boundary samples (mm), the Voronoi diagram restricted to the
interior as a graph with inscribed radii, its main components, pruned and chained into raw branches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, cKDTree
from shapely.geometry import Polygon

from geometry.medial_axis.chains import graph_chains
from geometry.medial_axis.model import ANCHOR, END, JUNCTION, MedialAxisConfig
from geometry.medial_axis.pruning import _prune, _trim_tips


def _boundary_samples(poly: Polygon, spacing: float) -> np.ndarray:
    """Points along every ring at most ``spacing`` apart (original vertices kept), (n, 2) mm."""
    dense = shapely.segmentize(poly, spacing)
    rings = [dense.exterior, *dense.interiors]
    # Drop each ring's closing vertex: duplicated generators confuse Qhull.
    return np.concatenate([np.asarray(r.coords)[:-1, :2] for r in rings])


@dataclass
class _RawBranch:
    xy: np.ndarray  # (K, 2) raw Voronoi vertex positions
    key: tuple[int, int]  # raw ids of its end vertices, namespaced per part
    kinds: tuple[str, str]
    part: int
    cyclic: bool  # junction-free loop (its anchor is arbitrary)


def _part_branches(part: Polygon, part_index: int, cfg: MedialAxisConfig) -> list[_RawBranch]:
    tol = cfg.simplify_tolerance
    simple = part.simplify(tol, preserve_topology=True) if tol > 0 else part
    if simple.is_empty or simple.area <= 0:
        return []
    spacing = cfg.resolution
    perimeter = simple.length
    if perimeter / spacing > cfg.max_samples:
        spacing = perimeter / cfg.max_samples
    samples = _boundary_samples(simple, spacing)
    if len(samples) < 4:
        return []

    verts, ridges = _voronoi(samples)
    shapely.prepare(simple)
    inside = shapely.contains_xy(simple, verts[:, 0], verts[:, 1])
    ridges = ridges[inside[ridges[:, 0]] & inside[ridges[:, 1]]]
    # Both ends inside is not enough: next to a narrow notch a ridge can jump across it.
    segments = shapely.linestrings(verts[ridges].reshape(-1, 2), indices=np.repeat(np.arange(len(ridges)), 2))
    ridges = ridges[shapely.contains_properly(simple, segments)]
    if len(ridges) == 0:
        return []

    # Cocircular samples (parallel edges sampled alike) give several Delaunay triangles with
    # one circumcentre, joined by zero-length ridges; merging them keeps junctions honest.
    used = np.unique(ridges)
    grid = np.round(verts[used] / (spacing * 1e-6)).astype(np.int64)
    _, first, inverse = np.unique(grid, axis=0, return_index=True, return_inverse=True)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = inverse.ravel()
    xy = verts[used][first]
    edges = np.sort(remap[ridges], axis=1)
    edges = np.unique(edges[edges[:, 0] != edges[:, 1]], axis=0)

    radius = cKDTree(samples).query(xy)[0]
    edges = _keep_main_components(xy, radius, edges, cfg.resolution)
    edges = _prune(xy, radius, edges, cfg)

    out = []
    deg = np.bincount(edges.ravel(), minlength=len(xy))
    for path, cyclic in graph_chains(len(xy), edges):
        kinds = tuple(ANCHOR if cyclic else (END if deg[v] == 1 else JUNCTION) for v in (path[0], path[-1]))
        path = _trim_tips(path, kinds, radius, 0.5 * cfg.resolution)
        out.append(_RawBranch(xy=xy[path], key=(int(path[0]), int(path[-1])), kinds=kinds,
                              part=part_index, cyclic=cyclic))
    return out


def _voronoi(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Finite Voronoi diagram as (vertices (m, 2), ridges (k, 2) vertex-index pairs), built
    from the Delaunay triangulation (circumcentres joined across shared triangle edges),
    which is all-numpy and quicker than scipy's Voronoi bookkeeping."""
    tri = Delaunay(samples)
    a, b, c = (samples[tri.simplices[:, i]] for i in range(3))
    # Circumcentre relative to a, for numerical stability with large coordinates.
    ab, ac = b - a, c - a
    d = 2.0 * (ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    ab2, ac2 = (ab ** 2).sum(axis=1), (ac ** 2).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (ac[:, 1] * ab2 - ab[:, 1] * ac2) / d
        uy = (ab[:, 0] * ac2 - ac[:, 0] * ab2) / d
    verts = a + np.column_stack([ux, uy])
    finite = np.isfinite(verts).all(axis=1)
    nb = tri.neighbors
    i = np.repeat(np.arange(len(nb)), 3)
    j = nb.ravel()
    keep = (j > i)
    ridges = np.column_stack([i[keep], j[keep]])
    ridges = ridges[finite[ridges[:, 0]] & finite[ridges[:, 1]]]
    verts = np.where(finite[:, None], verts, 0.0)
    return verts, ridges


def _keep_main_components(xy, radius, edges, resolution) -> np.ndarray:
    """Drop skeleton fragments shorter than the resolution (sampling debris), but always keep
    the fragment reaching the largest inscribed radius (a disc's skeleton is tiny)."""
    n = len(xy)
    if len(edges) == 0:
        return edges
    adj = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    ncomp, label = connected_components(adj, directed=False)
    if ncomp == 1:
        return edges
    seg = np.linalg.norm(xy[edges[:, 0]] - xy[edges[:, 1]], axis=1)
    comp_len = np.bincount(label[edges[:, 0]], weights=seg, minlength=ncomp)
    keep = comp_len >= resolution
    used = np.flatnonzero(np.bincount(edges.ravel(), minlength=n) > 0)
    keep[label[used[np.argmax(radius[used])]]] = True
    return edges[keep[label[edges[:, 0]]]]
