"""Plastic roads along the voids' axis: free ends prolonged to the wall, the width 2r averaged over ±w/2,
clipped to [``min_width``, ``max_width``] and cut into pieces of about ``piece_length`` (mm).
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from shapely.geometry import Polygon

from cam.gapfill.options import _END, _EPS, _JUNCTION, GapFillOptions
from cam.gapfill.skeleton import _Axis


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
