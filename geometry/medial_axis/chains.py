"""Degree-2 chains of a graph (:func:`graph_chains`): the skeleton's branches between junctions and ends,
and their length (mm).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, depth_first_order


def graph_chains(n: int, edges: np.ndarray) -> list[tuple[np.ndarray, bool]]:
    """Contract degree-2 chains of a graph (n vertices, unique (E, 2) edges): vertex paths between
    non-degree-2 vertices, plus junction-free loops (flagged True, closed: first == last).
    Vectorised (one depth-first walk for all chains); the gap fill's skeleton uses it too."""
    if len(edges) == 0:
        return []
    deg = np.bincount(edges.ravel(), minlength=n)
    key = deg != 2
    e0, e1 = edges[:, 0], edges[:, 1]
    k0, k1 = key[e0], key[e1]
    paths: list[tuple[np.ndarray, bool]] = [(np.array(e), False) for e in edges[k0 & k1]]

    inner = ~k0 & ~k1
    adj = coo_matrix((np.ones(int(inner.sum())), (e0[inner], e1[inner])), shape=(n, n)).tocsr()
    adj = adj + adj.T
    _, label = connected_components(adj, directed=False)

    att = k0 ^ k1  # edges from a chain vertex to a key vertex
    chain_v = np.where(k0[att], e1[att], e0[att])
    key_v = np.where(k0[att], e0[att], e1[att])
    order = np.lexsort((key_v, chain_v, label[chain_v]))
    chain_v, key_v = chain_v[order], key_v[order]
    att_label = label[chain_v]

    chain_labels = np.unique(label[deg == 2])
    starts = np.searchsorted(att_label, chain_labels, side="left")
    stops = np.searchsorted(att_label, chain_labels, side="right")
    if len(chain_labels) == 0:
        return paths
    if np.any((stops - starts != 0) & (stops - starts != 2)):  # pragma: no cover
        raise AssertionError("malformed skeleton chain")
    # One depth-first walk for all chains: a virtual root tied to the first vertex of every
    # chain (its first attachment, or the lowest vertex of a junction-free loop) makes each
    # chain come out contiguous and in path order.
    deg2 = np.flatnonzero(deg == 2)
    lowest = np.full(label.max() + 1, n)
    np.minimum.at(lowest, label[deg2], deg2)
    loop = stops == starts
    first = lowest[chain_labels]
    first[~loop] = chain_v[starts[~loop]]
    root = n
    rows = np.concatenate([e0[inner], np.full(len(first), root)])
    cols = np.concatenate([e1[inner], first])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n + 1, n + 1)).tocsr()
    walk = depth_first_order(graph, root, directed=False, return_predecessors=False)[1:]
    cut = np.flatnonzero(np.diff(label[walk])) + 1
    pieces = {int(label[p[0]]): p for p in np.split(walk, cut)}
    for lab, a, is_loop, start in zip(chain_labels, starts, loop, first):
        piece = pieces[int(lab)]
        if is_loop:
            paths.append((np.append(piece, start), True))
        else:
            paths.append((np.concatenate([[key_v[a]], piece, [key_v[a + 1]]]), False))
    return paths


def _path_length(xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
