"""Helpers on the medial axis: junction groups, branch ends paired through junctions, and strokes
(chains of branches through paired ends), with the offsets a member's half-width holds. Units: mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cam.seeding.options import SeedOptions
from cam.seeding.roots import _cum, _unit
from geometry.medial_axis import END, MedialAxis


@dataclass
class _Groups:
    """Junction groups of a skeleton: centre, radius, and which branch ends touch each."""

    node_group: dict[int, int]
    centre: list[np.ndarray]
    radius: list[float]
    internal: set[int]


def _junction_groups(ma: MedialAxis) -> _Groups:
    groups = ma.junction_groups()
    node_group: dict[int, int] = {}
    centre, radius = [], []
    for gi, nodes in enumerate(groups):
        for n in nodes:
            node_group[n] = gi
        rs = [ma.radius(n) for n in nodes]
        best = nodes[int(np.argmax(rs))]
        centre.append(np.mean([ma.xy(n) for n in nodes], axis=0) if len(nodes) > 1 else ma.xy(best).copy())
        radius.append(float(max(rs)))
    internal = set()
    for b in ma.branches:
        ga, gb = node_group.get(b.start_node), node_group.get(b.end_node)
        if ga is not None and ga == gb and not b.is_loop and b.length < 2.0 * radius[ga]:
            internal.add(b.index)
    return _Groups(node_group, centre, radius, internal)


def _end_direction(points: np.ndarray, at_start: bool, centre: np.ndarray, reach: float) -> np.ndarray:
    """Direction leaving a junction along a branch, from the junction centre to the branch
    point ``reach`` mm from that end."""
    p = points if at_start else points[::-1]
    s = _cum(p)
    i = int(np.searchsorted(s, min(reach, 0.5 * s[-1])))
    i = min(max(i, 1), len(p) - 1)
    return _unit(p[i] - centre)


def _trim_polyline(p: np.ndarray, r: np.ndarray, start_cut: float, end_cut: float):
    """Drop ``start_cut`` mm at the start and ``end_cut`` mm at the end of a polyline."""
    s = _cum(p)
    keep = (s >= start_cut) & (s <= s[-1] - end_cut)
    return p[keep], r[keep]


def _pair_ends(ma: MedialAxis, grp: _Groups, field, opts: SeedOptions, allowed: set[int]):
    """Pair branch ends through each junction group: {(branch, at_start): (branch, at_start)}."""
    ends_at: dict[int, list[tuple[int, bool]]] = {}
    for b in ma.branches:
        if b.index in grp.internal or b.index not in allowed:
            continue
        for at_start, node in ((True, b.start_node), (False, b.end_node)):
            g = grp.node_group.get(node)
            if g is not None:
                ends_at.setdefault(g, []).append((b.index, at_start))
    partner: dict[tuple[int, bool], tuple[int, bool]] = {}
    cos_max = math.cos(opts.junction_turn)
    for g in sorted(ends_at):
        ends = ends_at[g]
        c = grp.centre[g]
        reach = max(1.5 * grp.radius[g], 2.0)
        dirs = [_end_direction(ma.branches[b].points, s, c, reach) for b, s in ends]
        if field is not None:
            probe = np.array([c + reach * d for d in dirs])
            v = field.direction(probe)
            agree = np.abs(np.sum(np.array(dirs) * v, axis=1))
        else:
            agree = np.ones(len(ends))
        scored = []
        for i in range(len(ends)):
            for j in range(i + 1, len(ends)):
                straight = -float(np.dot(dirs[i], dirs[j]))
                if straight < cos_max:
                    continue
                score = straight + (0.5 * (agree[i] + agree[j]) if field is not None else 0.0)
                scored.append((-score, i, j))
        used = set()
        for _, i, j in sorted(scored):
            if i in used or j in used:
                continue
            used.update((i, j))
            partner[ends[i]] = ends[j]
            partner[ends[j]] = ends[i]
    return partner, ends_at


def _strokes(ma: MedialAxis, partner, allowed: set[int], grp: _Groups):
    """Chains of (branch, forward) through paired ends; returns [(chain, closed)]."""
    seen = set()
    out = []
    order = [b.index for b in ma.branches if b.index in allowed and b.index not in grp.internal]

    def walk(b, forward):
        chain = []
        while True:
            chain.append((b, forward))
            seen.add(b)
            exit_end = (b, not forward)  # leaving through the end (at_start=False when forward)
            nxt = partner.get(exit_end)
            if nxt is None:
                return chain, False
            nb, at_start = nxt
            if nb in seen:
                return chain, nb == chain[0][0]
            b, forward = nb, at_start

    for b in order:
        if b in seen:
            continue
        # Find a chain end: walk backwards from b until an unpaired end.
        cur, fwd = b, True
        visited = {b}
        while True:
            prev = partner.get((cur, fwd))  # entering end of cur
            if prev is None:
                break
            pb, p_at_start = prev
            if pb in visited:
                break
            visited.add(pb)
            cur, fwd = pb, not p_at_start
        out.append(walk(cur, fwd))
    return out


def _branch_points(ma: MedialAxis, b: int, clearance: float):
    br = ma.branches[b]
    if END in (br.start_kind, br.end_kind):
        return ma.extended_branch(b, clearance)
    return br.points, br.radius


def _offset_count(radius: np.ndarray, w: float, cap: int) -> int:
    if radius.size == 0:
        return 0
    r = float(np.quantile(radius, 0.9))
    return int(min(cap, max(0, math.ceil(r / w))))
