"""The pruning rule of :mod:`geometry.medial_axis` (a leaf whose tip disc lies inside a grown core disc goes),
the blob's spanning pair of leaves kept, and tips under ``resolution / 2`` trimmed. Lengths and radii mm.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import cdist

from geometry.medial_axis.chains import graph_chains
from geometry.medial_axis.model import END, MedialAxisConfig


def _prune(xy: np.ndarray, radius: np.ndarray, edges: np.ndarray, cfg: MedialAxisConfig) -> np.ndarray:
    """Iteratively remove spurious leaf branches (rule in the module docstring)."""
    n = len(xy)
    while len(edges):
        deg = np.bincount(edges.ravel(), minlength=n)
        leaves = []  # paths oriented junction -> free end
        for path, cyclic in graph_chains(n, edges):
            if cyclic:
                continue
            d0, d1 = deg[path[0]], deg[path[-1]]
            if d0 == 1 and d1 >= 3:
                leaves.append(path[::-1])
            elif d1 == 1 and d0 >= 3:
                leaves.append(path)
        if not leaves:
            break
        core = deg > 0
        for path in leaves:
            core[path[1:]] = False
        tips = np.array([p[-1] for p in leaves])
        failing = _covered_tips(xy[tips], radius[tips], xy[core], radius[core], cfg)
        if not failing.any():
            break
        doomed = [p for p, f in zip(leaves, failing) if f]
        doomed = _spare_spanning_pair(xy, radius, edges, doomed)
        if not doomed:
            break
        dead = np.zeros(n, dtype=bool)
        for path in doomed:
            dead[path[1:]] = True
        edges = edges[~(dead[edges[:, 0]] | dead[edges[:, 1]])]
    return edges


def _covered_tips(tip_xy, tip_r, core_xy, core_r, cfg: MedialAxisConfig) -> np.ndarray:
    """True where a tip disc lies inside some core disc grown by max(prune_ratio * r, floor)."""
    reach = core_r + np.maximum(cfg.prune_ratio * core_r, cfg.protrusion_floor)
    out = np.zeros(len(tip_xy), dtype=bool)
    if len(core_xy) == 0:
        return out
    step = max(1, 4_000_000 // len(core_xy))  # bounded memory for huge skeletons
    for lo in range(0, len(tip_xy), step):
        d = cdist(tip_xy[lo:lo + step], core_xy)
        d -= reach[None, :]
        out[lo:lo + step] = (d.min(axis=1) + tip_r[lo:lo + step]) < 0
    return out


def _spare_spanning_pair(xy, radius, edges, doomed: list[np.ndarray]) -> list[np.ndarray]:
    """Keep blob-like parts from losing their skeleton: where pruning would leave a component
    shorter than half its largest inscribed radius (a disc, a square, a triangle), spare the
    two doomed leaves that make the straightest path through its widest point (a square keeps
    a diagonal, a disc a diameter). Returns the leaves still to remove."""
    n = len(xy)
    adj = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, label = connected_components(adj, directed=False)
    seg = np.linalg.norm(xy[edges[:, 0]] - xy[edges[:, 1]], axis=1)
    total = np.bincount(label[edges[:, 0]], weights=seg, minlength=label.max() + 1)
    dead = np.zeros(n, dtype=bool)
    for path in doomed:
        dead[path[1:]] = True
    gone = dead[edges[:, 0]] | dead[edges[:, 1]]
    lost = np.bincount(label[edges[gone, 0]], weights=seg[gone], minlength=len(total))
    used = np.bincount(edges.ravel(), minlength=n) > 0
    r_max = np.zeros_like(total)
    np.maximum.at(r_max, label[used], radius[used])
    keep: set[int] = set()
    for comp in np.flatnonzero((lost > 0) & (total - lost < 0.5 * r_max)):
        members = [k for k, p in enumerate(doomed) if label[p[0]] == comp]
        rest = np.flatnonzero(used & (label == comp) & ~dead)
        centre = xy[rest[np.argmax(radius[rest])]]
        d = np.array([xy[doomed[k][-1]] - centre for k in members])
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        cos = d @ d.T
        np.fill_diagonal(cos, np.inf)
        if len(members) == 1:
            keep.add(members[0])
            continue
        i, k = np.unravel_index(int(np.argmin(cos)), cos.shape)
        keep.update((members[i], members[k]))
    return [p for k, p in enumerate(doomed) if k not in keep]


def _trim_tips(path: np.ndarray, kinds, radius: np.ndarray, min_radius: float) -> np.ndarray:
    """Cut free-end tips whose inscribed radius is below ``min_radius`` (corners the sampling
    cannot resolve); a branch that would keep fewer than two points is left whole."""
    ok = radius[path] >= min_radius
    if not ok.any():
        return path
    lo = int(np.argmax(ok)) if kinds[0] == END else 0
    hi = len(path) - int(np.argmax(ok[::-1])) if kinds[1] == END else len(path)
    return path[lo:hi] if hi - lo >= 2 else path
