"""Raw branches to output: evenly resampled, smoothed centre lines with their radii (mm), the graph, and
the cycles around holes.
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import shapely
from shapely.geometry import Polygon

from geometry.medial_axis.chains import _path_length
from geometry.medial_axis.model import CHAIN, Branch, Cycle, MedialAxis, MedialAxisConfig
from geometry.medial_axis.voronoi import _RawBranch


def _resample_smooth(xy: np.ndarray, spacing: float, passes: int, cyclic: bool) -> np.ndarray:
    """Even spacing (ends kept), then Laplacian smoothing of interior points (all points of a
    junction-free loop, which has no fixed point)."""
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n_seg = max(int(math.ceil(s[-1] / spacing)), 3 if cyclic or np.allclose(xy[0], xy[-1]) else 2)
    t = np.linspace(0.0, s[-1], n_seg + 1)
    pts = np.column_stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])])
    lam = 0.5
    for _ in range(passes):
        if cyclic:
            ring = pts[:-1]
            ring = ring + lam * (0.5 * (np.roll(ring, 1, axis=0) + np.roll(ring, -1, axis=0)) - ring)
            pts = np.vstack([ring, ring[:1]])
        else:
            pts[1:-1] += lam * (0.5 * (pts[:-2] + pts[2:]) - pts[1:-1])
    return pts


def _assemble(raw: list[_RawBranch], polygon, parts: list[Polygon], cfg: MedialAxisConfig) -> MedialAxis:
    # Longest first within each part; stable for ties, so the output is deterministic.
    raw = sorted(raw, key=lambda b: (b.part, -round(_path_length(b.xy), 9)))
    smooth = [_resample_smooth(b.xy, cfg.resolution, cfg.smoothing_passes, b.cyclic) for b in raw]

    # Key (end/junction/anchor) nodes get the first ids, in order of first appearance; every
    # resampled branch has an interior point, so no two branches share an edge.
    key_ids: dict[tuple[int, int], int] = {}
    for b in raw:
        for k in b.key:
            key_ids.setdefault((b.part, k), len(key_ids))
    n_nodes = len(key_ids) + sum(len(p) - 2 for p in smooth)
    node_xy = np.zeros((n_nodes, 2))
    node_kind = np.full(n_nodes, CHAIN, dtype=object)
    node_part = np.zeros(n_nodes, dtype=int)
    paths = []
    next_id = len(key_ids)
    for b, pts in zip(raw, smooth):
        a, z = key_ids[(b.part, b.key[0])], key_ids[(b.part, b.key[1])]
        ids = np.concatenate([[a], np.arange(next_id, next_id + len(pts) - 2), [z]]).astype(int)
        next_id += len(pts) - 2
        node_xy[ids] = pts
        node_kind[[a, z]] = b.kinds
        node_part[ids] = b.part
        paths.append(ids)

    # The exact inscribed radius: distance to the unsimplified boundary of the point's part.
    node_r = np.zeros(n_nodes)
    for part_index, part in enumerate(parts):
        sel = np.flatnonzero(node_part == part_index)
        if len(sel):
            node_r[sel] = shapely.distance(shapely.points(node_xy[sel]), part.boundary)

    graph = nx.Graph()
    graph.add_nodes_from((i, {"xy": node_xy[i].copy(), "radius": float(node_r[i]), "kind": str(node_kind[i]),
                              "part": int(node_part[i])}) for i in range(n_nodes))
    branches: list[Branch] = []
    for idx, (b, ids) in enumerate(zip(raw, paths)):
        pts = node_xy[ids]
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        graph.add_edges_from((int(u), int(v), {"branch": idx, "length": float(d)})
                             for u, v, d in zip(ids[:-1], ids[1:], seg))
        branches.append(Branch(index=idx, nodes=tuple(int(i) for i in ids), points=pts, radius=node_r[ids],
                               start_kind=b.kinds[0], end_kind=b.kinds[1], length=float(seg.sum()),
                               part=b.part))
    return MedialAxis(graph=graph, branches=branches, cycles=_cycles(branches), polygon=polygon, config=cfg)


def _signed_area(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _cycles(branches: list[Branch]) -> list[Cycle]:
    """Bounded faces of the (planar) branch graph, found by a half-edge face walk; a face with
    positive area is a cycle, and branches walked both ways in it (dangling trees) are dropped."""
    if not branches:
        return []
    # Half-edge h = 2*b (+1, start->end) or 2*b+1 (-1, end->start).
    origin, target, angle = [], [], []
    for b in branches:
        p = b.points
        for o, t, d in ((b.start_node, b.end_node, p[1] - p[0]), (b.end_node, b.start_node, p[-2] - p[-1])):
            origin.append(o)
            target.append(t)
            angle.append(math.atan2(d[1], d[0]))
    origin, target, angle = np.array(origin), np.array(target), np.array(angle)
    # Outgoing half-edges at each node in counter-clockwise order.
    order = np.lexsort((angle, origin))
    pos = np.empty(len(order), dtype=int)
    pos[order] = np.arange(len(order))
    first = {}
    count = {}
    for rank, h in enumerate(order):
        first.setdefault(origin[h], rank)
        count[origin[h]] = count.get(origin[h], 0) + 1

    def next_half(h: int) -> int:
        twin = h ^ 1
        v = origin[twin]
        # The edge just clockwise of the twin keeps the face on the left: faces run CCW.
        rank = first[v] + (pos[twin] - first[v] - 1) % count[v]
        return int(order[rank])

    seen = np.zeros(len(origin), dtype=bool)
    cycles = []
    for h0 in range(len(origin)):
        if seen[h0]:
            continue
        face = []
        h = h0
        while not seen[h]:
            seen[h] = True
            face.append(h)
            h = next_half(h)
        pts = np.concatenate([_half_points(branches, h)[:-1] for h in face])
        area = _signed_area(pts)
        if area <= 0:
            continue
        walked = np.bincount([h >> 1 for h in face], minlength=len(branches))
        face = [h for h in face if walked[h >> 1] == 1]
        if not face:
            continue
        start = int(np.argmin([h >> 1 for h in face]))
        face = face[start:] + face[:start]
        pts = np.concatenate([_half_points(branches, h)[:-1] for h in face])
        rad = np.concatenate([_half_radius(branches, h)[:-1] for h in face])
        closed = np.vstack([pts, pts[:1]])
        cycles.append(Cycle(branches=tuple(h >> 1 for h in face),
                            directions=tuple(-1 if h & 1 else 1 for h in face),
                            points=pts, radius=rad, length=_path_length(closed), area=_signed_area(pts)))
    cycles.sort(key=lambda c: c.branches)
    return cycles


def _half_points(branches, h):
    p = branches[h >> 1].points
    return p[::-1] if h & 1 else p


def _half_radius(branches, h):
    r = branches[h >> 1].radius
    return r[::-1] if h & 1 else r
