"""Forks: a member that branches off a through stroke nearly straight takes its lanes out of the shared member
instead of ending at the junction (paper Fig. 5: families that share a member and part at a truss node).

At a junction where the stroke T passes from member M into member P and member Q ends (no partner), but Q
continues M within ``fork_turn``, the stroke of Q is extended backwards along T's members on M's side (the
shared part) into a fork family F. F lays only the lanes of M on Q's side (as many as Q holds) and is packed
before T, so on the shared part T's lanes there are blocked whole; past the junction each family's root is
moved sideways so that its lanes on M centre on its own member (F's on Q, T's remaining ones on P): the lanes
bend through the node instead of ending at the other family's roads. Units: mm.
"""

from __future__ import annotations

import math

import numpy as np

from cam.seeding.options import SeedOptions
from cam.seeding.roots import _cum
from cam.seeding.skeleton import _Groups, _end_direction
from geometry.medial_axis import MedialAxis

#: With ``fork_trim``, a fork's lanes stop this many w beyond the rim of the node at Q's far end.
#: More leaves a longer stretch of Q to Q's own stroke (which threads the node), less a shorter one; the
#: standoff must exceed the packer's clearance (about w) for Q's own lanes to start in line behind the fork's.
FORK_TRIM_STANDOFF = 2.0


def _lanes(branch_radius: np.ndarray, w: float) -> int:
    """Roads a member holds side by side (its median width over w)."""
    return int(round(2.0 * float(np.median(branch_radius)) / w)) if branch_radius.size else 0


def _lanes_at(ma: MedialAxis, grp: _Groups, end: tuple[int, bool], g: int, w: float) -> int:
    """Roads member ``end`` = (branch, at_start) holds where it meets group ``g``: its median width over
    the stretch from the node's rim out to two node radii beyond it (a member may flare into a node)."""
    br = ma.branches[end[0]]
    p, r = (br.points, br.radius) if end[1] else (br.points[::-1], br.radius[::-1])
    s = _cum(p)
    rim = grp.radius[g]
    near = (s >= rim) & (s <= 3.0 * max(rim, w))
    return _lanes(r[near], w) if near.sum() >= 2 else _lanes(br.radius, w)


def _uncross(ma: MedialAxis, grp: _Groups, partner: dict, ends_at: dict, opts: SeedOptions) -> dict:
    """``partner`` without the weaker of two pairs that cross at a junction (members a, b paired and c, d
    paired, alternating round the node: an X). The packer cuts the later stroke of an X across the whole
    width of the earlier one; unpaired, its members end at the node or fork off the through stroke."""
    if opts.fork_turn <= 0:
        return partner
    partner = dict(partner)
    for g in sorted(ends_at):
        ends = [e for e in ends_at[g] if e in partner]
        if len(ends) < 4:
            continue
        c = grp.centre[g]
        reach = max(1.5 * grp.radius[g], 2.0)
        dirs = {e: _end_direction(ma.branches[e[0]].points, e[1], c, reach) for e in ends}
        ang = {e: math.atan2(d[1], d[0]) for e, d in dirs.items()}
        pairs = sorted({tuple(sorted((e, partner[e]))) for e in ends if partner[e] in dirs},
                       key=lambda ab: float(np.dot(dirs[ab[0]], dirs[ab[1]])))  # straightest first
        kept: list = []
        cos_f = math.cos(opts.fork_turn)
        for a, b in pairs:
            lo, hi = sorted((ang[a], ang[b]))
            crosses = any((lo < ang[x] < hi) != (lo < ang[y] < hi) for x, y in kept)
            # Only where one of the pair can then fork off a kept stroke: an end freed for nothing
            # ends at the node all the same and loses its stroke's continuity besides.
            forks = any(-float(np.dot(dirs[e], dirs[m])) >= cos_f for e in (a, b) for pair in kept for m in pair)
            if crosses and forks:
                partner.pop(a, None)
                partner.pop(b, None)
            else:
                kept.append((a, b))
    return partner


def _fork_chains(ma: MedialAxis, grp: _Groups, partner: dict, ends_at: dict, chains: list, opts: SeedOptions):
    """Chains with the fork chains appended, and per chain index its fork role: {"role": "fork" | "through",
    "g": group, "shared": branch M, "diverge": the member this chain leaves g by (Q for F, P for T),
    "other": the other one, "n": lanes F takes of M}. A chain takes part in one fork at most."""
    if opts.fork_turn <= 0:
        return chains, {}
    cos_f = math.cos(opts.fork_turn)
    w = opts.w
    chains = [(list(c), closed) for c, closed in chains]
    where = {}  # branch -> chain index
    for ci, (c, _closed) in enumerate(chains):
        for b, _f in c:
            where.setdefault(b, ci)
    roles: dict[int, dict] = {}
    used = set()
    for g in sorted(ends_at):
        ends = [e for e in ends_at[g] if e[0] in where]
        c = grp.centre[g]
        reach = max(1.5 * grp.radius[g], 2.0)
        dirs = {e: _end_direction(ma.branches[e[0]].points, e[1], c, reach) for e in ends}
        best = None
        for q in ends:
            if q in partner:
                continue
            for m in ends:
                p = partner.get(m)
                if p is None or p not in dirs or m[0] == q[0]:
                    continue
                straight = -float(np.dot(dirs[q], dirs[m]))
                if straight >= cos_f and (best is None or straight > best[0]):
                    best = (straight, q, m, p)
        if best is None:
            continue
        _s, q, m, p = best
        ti, qi = where[m[0]], where[q[0]]
        if ti == qi or ti in used or qi in used or chains[qi][1] or chains[ti][1]:
            continue
        n_m = _lanes(ma.branches[m[0]].radius, w)
        n_q = _lanes(ma.branches[q[0]].radius, w)
        n_p = _lanes(ma.branches[p[0]].radius, w)
        if n_m <= n_p:
            continue  # P takes every lane of M: nothing to fork
        # The fork takes every lane Q holds (up to all of M's but one); giving P its full count
        # instead (min(n_q, n_m - n_p)) left the MBB branches 24 fiber strands a layer, not 22.
        n_f = min(n_q, n_m - 1)
        if n_f < 1:
            continue
        tchain = chains[ti][0]
        im = next(i for i, (b, _f) in enumerate(tchain) if b == m[0])
        # M is traversed towards g when T leaves it through the end at g: (M, not fwd) == m.
        if (tchain[im][0], not tchain[im][1]) == m:
            shared = tchain[:im + 1]
        else:
            shared = [(b, not f) for b, f in reversed(tchain[im:])]
        # The fork runs on into Q only (traversed away from g): Q's own stroke stays as it is and lays
        # whatever lanes Q has beyond the fork's, and the fork's lane ends at Q's far end meet that
        # stroke's lanes where they resume, end to end (a straight join).
        tail = [(q[0], q[1])]
        if q[0] in {b for b, _f in shared}:
            continue
        # Q's far end: how many lanes Q holds where it meets the node there (fork_trim's choice).
        br_q = ma.branches[q[0]]
        g_far = grp.node_group.get(br_q.end_node if q[1] else br_q.start_node)
        far_lanes = _lanes_at(ma, grp, (q[0], not q[1]), g_far, w) if g_far is not None else n_q
        chains.append((shared + tail, False))
        used.update((ti, qi))
        roles[len(chains) - 1] = {"role": "fork", "g": g, "shared": m[0], "other": p[0], "n": n_f, "diverge": q[0],
                                  "far_lanes": far_lanes}
        roles[ti] = {"role": "through", "g": g, "shared": m[0], "other": q[0], "n": n_f, "diverge": p[0]}
    return chains, roles


def _fork_end(role: dict | None) -> str | None:
    """How a fork ends at the node at its member Q's far end, with ``fork_trim`` (None: not a fork).

    "link": the fork carries every lane Q holds there, so its lanes are Q's own stroke's lanes: it ends on
    Q just before the node on a knot of Q's own stroke, shared, and Q's own stroke takes the lanes on
    through the node, in line through the fit (the cantilever's bottom chord). "cut": Q is wider at that
    node than the fork (its own stroke holds lanes beside the fork's there); the fork stops
    ``FORK_TRIM_STANDOFF`` w beyond the node's rim, unlinked, and leaves Q's own stroke every lane of Q
    through the node (the MBB's right-hand chord at x ≈ 92 mm, which flares from 5 lanes to 7 into the
    node). Either end alone lost on the other fixture (linked, the MBB lost 43 mm of fiber a layer and
    printed 0.57 more strands; cut, the cantilever's branches layers printed 3 more): see the design
    decisions."""
    if not role or role.get("role") != "fork":
        return None
    return "link" if role["n"] >= role["far_lanes"] else "cut"


def _fork_layout(role: dict, chain: list, pts_list: list, delta: np.ndarray, grp: _Groups, ma: MedialAxis,
                 w: float):
    """(extra lateral shift per sample, mm left of travel; F's kept lane positions on M or None) for one
    stroke with a fork ``role`` (see :func:`_fork_chains`); ``delta``: the stroke's phase per sample."""
    extra = np.zeros(len(delta))
    starts = np.cumsum([0] + [len(p) for p in pts_list])
    pos = {b: i for i, (b, _f) in enumerate(chain)}
    if role["shared"] not in pos or role["diverge"] not in pos:
        return extra, None
    im, iy = pos[role["shared"]], pos[role["diverge"]]
    pm = pts_list[im]
    if len(pm) < 2:
        return extra, None
    node_end = -1 if iy > im else 0
    tangent = pm[-1] - pm[-2] if node_end == -1 else pm[1] - pm[0]
    tangent = tangent / max(float(np.linalg.norm(tangent)), 1e-12)
    left = np.array([-tangent[1], tangent[0]])
    c = grp.centre[role["g"]]
    reach = max(1.5 * grp.radius[role["g"]], 2.0)

    def toward(b):
        br = ma.branches[b]
        at_start = grp.node_group.get(br.start_node) == role["g"]
        return c + reach * _end_direction(br.points, at_start, c, reach)

    # +1: the member F takes lies to the left of travel along M (F's own diverging member for F).
    fork_member = role["diverge"] if role["role"] == "fork" else role["other"]
    rest_member = role["other"] if role["role"] == "fork" else role["diverge"]
    side = 1.0 if float(np.dot(left, toward(fork_member) - toward(rest_member))) > 0 else -1.0
    d_m = float(delta[starts[im] + (len(pm) - 1 if node_end == -1 else 0)])
    n_m = _lanes(ma.branches[role["shared"]].radius, w)
    half = 0.5 * n_m * w - 0.5 * w + 0.05 * w
    ks = [k for k in range(-n_m - 2, n_m + 3) if abs(d_m + k * w) <= half]
    ks.sort(key=lambda k: side * (d_m + k * w))
    fork_ks = ks[len(ks) - role["n"]:] if role["n"] < len(ks) else ks
    kept = fork_ks if role["role"] == "fork" else [k for k in ks if k not in fork_ks]
    if not kept:
        return extra, None
    centre = float(np.mean([d_m + k * w for k in kept]))
    # Past the junction the root moves so that these lanes centre on the diverging member (in place of
    # that member's own phase: the fork, not the strip model, sets its lane count there).
    sl = slice(starts[iy], starts[iy + 1])
    extra[sl] = (d_m - centre) - delta[sl]
    return extra, (fork_ks if role["role"] == "fork" else None)
