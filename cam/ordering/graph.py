"""The paper's ordering graph of one layer (§2.4, Fig. 6c/7): nodes, roads, connections, pruned travel nodes.

**Graph** (:func:`build_graph`). Nodes are the knots of every listed offset of every family, keyed
``(family_index, offset_index k, knot_index i)``. Knots that a :class:`~geometry.families.KnotLink`
makes one control point are one node, on every offset that lands on the same spot (offset ``k`` of
family a and offset ``±k`` of family b when the spacings agree), so a shared segment is one road
printed once, and a strand may run from one family into the next through a shared knot. Edges:

- *road* (weight −1): consecutive knots of an offset (one Bézier segment);
- *connection* (weight 0): the same knot on neighbouring offsets of a family (adjacent entries of its
  sorted offset list). At an end knot of an open family it is a U-turn; anywhere else (closed rings,
  or the middle of an open family) a lane change in the same direction of travel;
- *travel* (weight = distance, mm): between every pair of viable travel nodes. Pruned (the paper's
  three rules): both end knots of every open offset; on a closed family that shares knots with
  another closed family only those shared knots, on its most-offset ring(s) (largest |k|); on a
  closed family sharing nothing with another closed family, every knot of its most-offset ring(s).
  Unpruned: every node is a travel node (a complete graph).

Families with ``tags["spans"]`` (kept pieces from :mod:`cam.seeding`) are represented by their pieces
(:func:`offset_pieces`), whose ends also get U-turns, bridges, joins and links.

Units: mm; node keys' parameters are root parameters (segments).
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np

from cam.ordering.connectors import _tight, _uturn_steps, skip_sequences
from cam.ordering.options import (
    _EPS,
    _MERGE_TOL,
    BRIDGE_WIDTHS,
    JOIN_WIDTHS,
    LINK_RADII,
    LINK_WIDTHS,
    MAX_MATERIALIZED_TRAVEL_NODES,
    RADIUS_SLACK,
    STAGGER_WIDTHS,
)
from cam.ordering.sampling import _CachedSpline, _cubic, _unit, sample_adaptive
from geometry.families import FamilySet


def offset_pieces(fam, use_spans: bool = True) -> dict[int, list[tuple[float, float]]]:
    """The kept pieces of every listed offset as root-parameter ranges ``(u0, u1)``, sorted and merged.

    From ``tags["spans"]`` (:mod:`cam.seeding`; u the global root parameter in [0, S], S the number of
    root segments). A closed family's ranges start in [0, S) and may run past S (they wrap); a whole
    ring is ``(0, S)``. Families without spans (or ``use_spans=False``) give every offset whole.
    """
    S = fam.root.n_segments
    spans = fam.tags.get("spans") if use_spans and isinstance(fam.tags, dict) else None
    out: dict[int, list[tuple[float, float]]] = {}
    for k in fam.offsets:
        if spans is None:
            out[int(k)] = [(0.0, float(S))]
            continue
        rng = []
        for u0, u1 in spans.get(str(k), []):
            u0, u1 = float(u0), float(u1)
            if u1 - u0 <= 1e-9:
                continue
            if fam.closed:
                if u1 - u0 >= S - 1e-9:
                    rng = [(0.0, float(S))]
                    break
                sh = math.floor(u0 / S) * S
                u0, u1 = u0 - sh, u1 - sh
            else:
                u0, u1 = max(0.0, u0), min(float(S), u1)
            rng.append((u0, u1))
        rng.sort()
        merged: list[list[float]] = []
        for u0, u1 in rng:
            if merged and u0 <= merged[-1][1] + 1e-9:
                merged[-1][1] = max(merged[-1][1], u1)
            else:
                merged.append([u0, u1])
        if fam.closed and len(merged) > 1 and merged[-1][1] >= merged[0][0] + S - 1e-9:
            last = merged.pop()
            first = merged.pop(0)
            merged.append([last[0], max(last[1], first[1] + S)])
        if fam.closed and any(b - a >= S - 1e-9 for a, b in merged):
            merged = [[0.0, float(S)]]
        out[int(k)] = [(float(a), float(b)) for a, b in merged]
    return out


def _has_spans(fam, use_spans: bool) -> bool:
    return bool(use_spans) and isinstance(fam.tags, dict) and fam.tags.get("spans") is not None


def _same_piece(pcs, ua: float, ub: float) -> bool:
    """Whether root parameters ua and ub are the two ends of one piece in ``pcs``."""
    lo, hi = min(ua, ub), max(ua, ub)
    return any(abs(a - lo) < 1e-9 and abs(b - hi) < 1e-9 for a, b in pcs)


def _ukey(fi: int, k: int, u: float, S: int, closed: bool):
    """Node key of parameter u on offset k: the knot index when u is a knot, else u itself (float)."""
    if closed:
        u = u % S
    r = round(u)
    if abs(u - r) < 1e-7:
        return (fi, int(k), int(r) % S if closed else int(r))
    return (fi, int(k), float(u))


def _merge_map(fs: FamilySet) -> dict:
    """Node key -> canonical key for knots that links make one control point (on every offset)."""
    idx = {f.id: i for i, f in enumerate(fs.families)}
    rep: dict = {}
    for group in fs.knot_groups():
        buckets: dict = {}
        for fid, knot, rev in group:
            fi = idx[fid]
            fam = fs.families[fi]
            for k in fam.offsets:
                sd = k * fam.spacing * (-1.0 if rev else 1.0)
                buckets.setdefault(round(sd / _MERGE_TOL), []).append((fi, int(k), int(knot)))
        for keys in buckets.values():
            canon = min(keys)
            for key in keys:
                rep[key] = canon
    return rep


def _closed_shared_knots(fs: FamilySet) -> dict:
    """Per family index: the knots it shares with another closed family (it being closed)."""
    idx = {f.id: i for i, f in enumerate(fs.families)}
    shared: dict = {i: set() for i in range(len(fs.families))}
    for group in fs.knot_groups():
        closed_members = [(idx[fid], knot) for fid, knot, _ in group if fs.families[idx[fid]].closed]
        fams = {fi for fi, _ in closed_members}
        if len(fams) > 1:
            for fi, knot in closed_members:
                shared[fi].add(int(knot))
    return shared


def _travel_keys(fs: FamilySet, include=None) -> set:
    """Viable travel node keys (before merging) under the paper's three rules (families in ``include``)."""
    shared = _closed_shared_knots(fs)
    keys = set()
    for fi, fam in enumerate(fs.families):
        if include is not None and not include[fi]:
            continue
        n = fam.root.n_knots
        if not fam.closed:
            for k in fam.offsets:
                keys.add((fi, int(k), 0))
                keys.add((fi, int(k), n - 1))
        else:
            far = max(abs(k) for k in fam.offsets)
            knots = sorted(shared[fi]) if shared[fi] else range(n)
            for k in fam.offsets:
                if abs(k) == far:
                    keys.update((fi, int(k), int(i)) for i in knots)
    return keys


def build_graph(family_set: FamilySet, pruned: bool = True, *, r_min: float | None = None,
                turn_policy: str | None = None, travel_edges: bool | None = None, use_spans: bool = True,
                stagger: float | None = None, bridge_length: float | None = None, join_gap: float | None = None,
                link_length: float | None = None) -> nx.Graph:
    """The paper's ordering graph of one layer (§2.4, Fig. 6c/7).

    Args:
        family_set: the layer's families, links = shared knots. A family with ``tags["spans"]`` is
            represented by its kept pieces only (see :func:`offset_pieces` and the module docstring).
        pruned: travel edges only between the viable travel nodes of the paper's three rules;
            ``False`` makes every node a travel node.
        r_min: minimum turning radius, mm; with ``turn_policy`` it decides the U-turn connections
            of open families whose neighbouring offsets are closer than 2·r_min.
        turn_policy: ``None`` or ``"loop"`` (keep neighbour U-turns; realised as omegas when tight),
            ``"skip"`` (U-turn connections between consecutive offsets of :func:`skip_sequences`; for
            pieces, between offsets at least 2·r_min apart), ``"cut"`` (no tight U-turn connection),
            ``"auto"`` (the candidates of both ``"loop"`` and ``"skip"``, for an audited walk).
        travel_edges: materialise travel edges (default: when there are at most
            :data:`MAX_MATERIALIZED_TRAVEL_NODES` travel nodes); their count is reported either way.
        use_spans: honour ``tags["spans"]`` (``False``: whole offsets for every family).
        stagger: largest along-road offset (mm) of two piece ends joined by a U-turn; default 1.5·w.
        bridge_length: longest prolongation (mm) of a piece to a knot shared with another family;
            default 6·w.
        join_gap: longest gap (mm) between consecutive pieces of one offset printed over by a *join*;
            default 2·w.
        link_length: longest *link* (mm), a cubic from a piece end to another piece's end that it
            meets nearly head-on within the radius rule; default 2·r_min (4·w without r_min).

    Returns:
        ``networkx.Graph``; nodes carry ``pos`` (mm), ``members`` (merged keys) and ``travel``;
        edges carry ``kind`` and ``weight`` (road −1, connection 0, travel = distance mm), roads
        ``family``/``offset``/``segment``/``start`` (node at the road's start), ``u0``/``u1`` (root
        parameters at start and end), ``t0``/``t1`` (unit tangents there, in the start→end direction)
        and ``length`` (mm); connections ``family``/``offsets``/``knot``/``turn`` (``"uturn"``,
        ``"lane"``, ``"bridge"``, ``"join"`` or ``"link"``)/``span`` (mm) and ``ends`` (node -> offset
        index); bridges, joins and links also ``bridge`` (``from`` node, ``leave``/``arrive`` unit
        directions, and the offset stretch ``family``/``offset``/``ua``/``ub`` or the ``points``).
        Node keys are ``(family, k, knot)`` for knots and ``(family, k, u)`` (u a float) for piece
        ends between knots. ``G.graph`` holds ``family_set``, ``pruned``, ``r_min``, ``turn_policy``,
        ``travel_nodes`` (sorted), ``edge_counts``, ``skip_sequences`` and ``pieces``.
    """
    if turn_policy not in (None, "loop", "skip", "cut", "auto"):
        raise ValueError(f"build_graph needs a turn policy (loop, skip, cut, auto) or None, not {turn_policy!r}")
    fs = family_set
    rep = _merge_map(fs)
    canon = lambda key: rep.get(key, key)  # noqa: E731
    G = nx.Graph()
    offsets: dict = {}
    fast: dict = {}  # the offsets' evaluators, control points computed once (see _CachedSpline)
    pieces: dict = {}
    spanned = [_has_spans(f, use_spans) for f in fs.families]
    on_road: dict = {}      # (fi, k) -> {knot: role} with role "lo" (piece starts), "hi" (ends), "in"
    piece_ends: list = []   # (fi, k, u, role, node key) of piece ends of span families

    def add_node(key, pos):
        c = canon(key)
        if c not in G:
            G.add_node(c, pos=None, members=[], travel=False)
        if key not in G.nodes[c]["members"]:
            G.nodes[c]["members"].append(key)
        if G.nodes[c]["pos"] is None or c == key:
            G.nodes[c]["pos"] = np.asarray(pos, float).copy()
        return c

    n_road = n_conn = 0
    for fi, fam in enumerate(fs.families):
        S = fam.root.n_segments
        pcs = offset_pieces(fam, spanned[fi])
        pieces[fi] = pcs
        for k in fam.offsets:
            sp = fam.offset(k)
            offsets[(fi, int(k))] = sp
            fast[(fi, int(k))] = _CachedSpline(sp)
        for k in fam.offsets:
            sp = fast[(fi, int(k))]
            roles = on_road.setdefault((fi, int(k)), {})
            for u0, u1 in pcs[int(k)]:
                whole_ring = fam.closed and u1 - u0 >= S - 1e-9
                inner = np.arange(math.floor(u0 + 1e-7) + 1, math.ceil(u1 - 1e-7))
                brk = np.r_[u0, inner, u1].astype(float)
                pos = sp.evaluate(np.mod(brk, S) if fam.closed else brk)
                d1 = _unit(sp.evaluate(np.mod(brk, S) if fam.closed else brk, 1))
                keys = [_ukey(fi, k, u, S, fam.closed) for u in brk]
                tan = sp.tangents()
                for j, key in enumerate(keys):  # at knots: the knot's own tangent, exactly
                    if not isinstance(key[2], float):
                        d1[j] = tan[key[2]]
                nodes = [add_node(key, p) for key, p in zip(keys, pos)]
                for j, key in enumerate(keys):
                    if isinstance(key[2], int) and not isinstance(key[2], bool):
                        role = "in" if (whole_ring or 0 < j < len(keys) - 1) else ("lo" if j == 0 else "hi")
                        if role == "in" or roles.get(key[2], role) != role:
                            roles[key[2]] = "in"
                        else:
                            roles[key[2]] = role
                if spanned[fi] and not whole_ring:
                    piece_ends.append((fi, int(k), u0, "lo", nodes[0], pos[0], d1[0]))
                    piece_ends.append((fi, int(k), u1, "hi", nodes[-1], pos[-1], d1[-1]))
                for j in range(len(brk) - 1):
                    a, b = nodes[j], nodes[j + 1]
                    if a == b or G.has_edge(a, b):
                        continue  # shared segment: one road, printed once
                    ua, ub = brk[j], brk[j + 1]
                    seg = int(math.floor(ua + 1e-9)) % S if fam.closed else min(int(math.floor(ua + 1e-9)), S - 1)
                    q = sp.evaluate(np.linspace(ua, ub, 9) % S if fam.closed else np.linspace(ua, ub, 9))
                    length = float(np.hypot(*np.diff(q, axis=0).T).sum())
                    G.add_edge(a, b, kind="road", weight=-1.0, family=fi, offset=int(k), segment=seg, start=a,
                               u0=float(ua), u1=float(ub), t0=d1[j].copy(), t1=d1[j + 1].copy(), length=length)
                    n_road += 1
    for c in G.nodes:  # a canonical key may belong to an offset built later
        fi, k, i = c
        if isinstance(i, int) and (fi, k) in offsets:
            G.nodes[c]["pos"] = offsets[(fi, k)].knots[i].copy()

    def add_conn(fi, k1, k2, a, b, i, turn, span, extra=None):
        if a == b or G.has_edge(a, b) or a not in G or b not in G:
            return 0
        d = dict(kind="connection", weight=0.0, family=fi, offsets=(k1, k2), knot=i, turn=turn, span=span,
                 ends={a: k1, b: k2})
        if extra:
            d.update(extra)
        G.add_edge(a, b, **d)
        return 1

    skip_seq: dict = {}
    for fi, fam in enumerate(fs.families):
        ks = list(fam.offsets)
        n = fam.root.n_knots
        if spanned[fi]:
            continue
        ends = () if fam.closed else (0, n - 1)
        needs_skip = (turn_policy in ("skip", "auto") and not fam.closed and len(ks) > 1
                      and any(_tight((b - a) * fam.spacing, r_min) for a, b in zip(ks, ks[1:])))
        for a_k, b_k in zip(ks, ks[1:]):
            tight = _tight((b_k - a_k) * fam.spacing, r_min)
            for i in range(n):
                is_end = i in ends
                if is_end and ((needs_skip and turn_policy == "skip") or (tight and turn_policy == "cut")):
                    continue
                n_conn += add_conn(fi, a_k, b_k, canon((fi, a_k, i)), canon((fi, b_k, i)), i,
                                   "uturn" if is_end else "lane", abs(b_k - a_k) * fam.spacing)
        if needs_skip:
            seqs = skip_sequences([k * fam.spacing for k in ks], 2.0 * r_min * (1.0 - RADIUS_SLACK))
            skip_seq[fam.id] = [[ks[j] for j in seq] for seq in seqs]
            for seq in skip_seq[fam.id]:
                for k1, k2 in zip(seq, seq[1:]):
                    for i in ends:
                        n_conn += add_conn(fi, k1, k2, canon((fi, k1, i)), canon((fi, k2, i)), i, "uturn",
                                           abs(k2 - k1) * fam.spacing)
    # ---- span families: lane changes at corresponding knots, U-turns between matching piece ends
    ends_by_fam: dict = {}
    for e in piece_ends:
        ends_by_fam.setdefault(e[0], []).append(e)
    for fi, fam in enumerate(fs.families):
        if not spanned[fi]:
            continue
        w = fam.spacing
        ks = list(fam.offsets)
        allowed = _uturn_steps(w, r_min, turn_policy, max(ks) - min(ks) if ks else 0)
        for a_k, b_k in zip(ks, ks[1:]):
            if b_k - a_k != 1:
                continue
            ra, rb = on_road.get((fi, a_k), {}), on_road.get((fi, b_k), {})
            for i in sorted(set(ra) & set(rb)):
                same_end = ra[i] == rb[i] and ra[i] != "in"
                if same_end and 1 not in allowed:
                    continue
                if turn_policy == "auto" and ra[i] == rb[i] == "in" and not (
                        pieces[fi][a_k] == [(0.0, float(fam.root.n_segments))] == pieces[fi][b_k]):
                    continue  # a mid-road lane (other than a spiral's) blends over road still to print
                n_conn += add_conn(fi, a_k, b_k, canon((fi, a_k, i)), canon((fi, b_k, i)), i,
                                   "uturn" if same_end else "lane", w)
        E = ends_by_fam.get(fi, [])
        if len(E) < 2 or not allowed:
            continue
        smax = STAGGER_WIDTHS * w if stagger is None else float(stagger)
        K = np.array([e[1] for e in E])
        hi = np.array([e[3] == "hi" for e in E])
        P = np.array([e[5] for e in E])
        T = np.array([e[6] for e in E]) * np.where(hi, 1.0, -1.0)[:, None]  # arrival direction
        dk = np.abs(K[:, None] - K[None, :])
        D = P[None, :, :] - P[:, None, :]
        along = np.einsum("ijc,ic->ij", D, T)
        lat = np.abs(D[..., 0] * T[:, None, 1] - D[..., 1] * T[:, None, 0])
        par = np.einsum("ic,jc->ij", T, T)
        ok = (hi[:, None] == hi[None, :]) & np.isin(dk, list(allowed)) & (np.abs(along) <= smax)
        ok &= (np.abs(lat - dk * w) <= 0.35 * w) & (par > 0.9)
        ok = np.triu(ok, 1)
        for i, j in zip(*np.nonzero(ok)):
            A, B = E[i], E[j]
            n_conn += add_conn(fi, A[1], B[1], A[4], B[4], None, "uturn", float(dk[i, j] * w))
    # ---- bridges: a piece ending near a knot shared with another family carries on to that knot
    idx = {f.id: i for i, f in enumerate(fs.families)}
    for group in fs.knot_groups():
        for fid, knot, _rev in group:
            fa = idx[fid]
            if not spanned[fa]:
                continue
            fam = fs.families[fa]
            S = fam.root.n_segments
            blen = BRIDGE_WIDTHS * fam.spacing if bridge_length is None else float(bridge_length)
            for (ef, ek, eu, role, node, epos, etan) in ends_by_fam.get(fa, []):
                # the piece must face the knot: its upper end below the knot, or its lower end above
                du = (knot - eu) if role == "hi" else (eu - knot)
                if fam.closed:
                    du = du % S
                if not 0 < du <= 3.0:
                    continue
                target = canon((fa, ek, knot))
                if target not in G or target == node:
                    continue
                # the knot must be on road of another offset (filling a gap of this one would overlap)
                if not any(G.edges[target, y]["kind"] == "road"
                           and (G.edges[target, y]["family"], G.edges[target, y]["offset"]) != (fa, ek)
                           for y in G.neighbors(target)):
                    continue
                ub = eu + du if role == "hi" else eu - du
                sp = fast[(fa, ek)]
                uu = np.linspace(eu, ub, 17)
                q = sp.evaluate(np.mod(uu, S) if fam.closed else uu)
                if float(np.hypot(*np.diff(q, axis=0).T).sum()) > blen:
                    continue
                sgn = 1.0 if role == "hi" else -1.0
                tend = _unit(sp.evaluate(np.array([ub % S if fam.closed else ub]), 1))[0] * sgn
                n_conn += add_conn(fa, ek, ek, node, target, knot, "bridge", 0.0,
                                   {"bridge": {"from": node, "family": fa, "offset": ek, "ua": float(eu),
                                               "ub": float(ub), "leave": etan * sgn, "arrive": tend}})
    # ---- joins: consecutive pieces of one offset across a short gap, printed along the offset
    for fi, fam in enumerate(fs.families):
        if not spanned[fi]:
            continue
        S = fam.root.n_segments
        gmax = JOIN_WIDTHS * fam.spacing if join_gap is None else float(join_gap)
        for k in fam.offsets:
            pcs = pieces[fi][int(k)]
            if len(pcs) < 2 and not (fam.closed and len(pcs) == 1 and pcs[0][1] - pcs[0][0] < S - 1e-9):
                continue
            by_u = {(e[2], e[3]): e for e in ends_by_fam.get(fi, []) if e[1] == int(k)}
            pairs = list(zip(pcs, pcs[1:]))
            if fam.closed and pcs[-1][1] - pcs[0][0] < S - 1e-9:
                pairs.append((pcs[-1], (pcs[0][0] + S, pcs[0][1] + S)))
            for (a0, a1), (b0, b1) in pairs:
                A, B = by_u.get((a1, "hi")), by_u.get((b0 - S if b0 >= S else b0, "lo"))
                if A is None or B is None or b0 <= a1:
                    continue
                sp = fast[(fi, int(k))]
                uu = np.linspace(a1, b0, 17)
                q = sp.evaluate(np.mod(uu, S) if fam.closed else uu)
                gap = float(np.hypot(*np.diff(q, axis=0).T).sum())
                if gap > gmax:
                    continue
                n_conn += add_conn(fi, int(k), int(k), A[4], B[4], None, "join", gap,
                                   {"bridge": {"from": A[4], "family": fi, "offset": int(k), "ua": float(a1),
                                               "ub": float(b0), "leave": np.asarray(A[6], float),
                                               "arrive": np.asarray(B[6], float)}})
    # ---- links: a piece end to another piece's end it meets nearly head-on, by a smooth cubic
    allE = [e for fi in range(len(fs.families)) for e in ends_by_fam.get(fi, [])]
    if allE:
        lmax = (LINK_RADII * r_min if r_min is not None else LINK_WIDTHS * max(f.spacing for f in fs.families)) \
            if link_length is None else float(link_length)
        P = np.array([e[5] for e in allE])
        O = _unit(np.array([e[6] for e in allE]) * np.where([e[3] == "hi" for e in allE], 1.0, -1.0)[:, None])
        D = P[None, :, :] - P[:, None, :]
        dist = np.hypot(D[..., 0], D[..., 1])
        C = D / np.maximum(dist, _EPS)[..., None]
        out_ok = np.einsum("ic,ijc->ij", O, C)            # leaving end i along its outward direction
        in_ok = -np.einsum("jc,ijc->ij", O, C)            # entering end j against its outward direction
        ang = np.arccos(np.clip(out_ok, -1, 1)) + np.arccos(np.clip(in_ok, -1, 1))
        rr = r_min if r_min is not None else 0.0
        ok = (dist > 1e-6) & (dist <= lmax) & (out_ok > 0.7) & (in_ok > 0.7) & (ang * rr <= dist)
        for i in range(len(allE)):
            js = np.flatnonzero(ok[i])
            js = js[np.argsort(dist[i, js], kind="stable")][:3]
            for j in js:
                A, B = allE[i], allE[int(j)]
                if A[4] == B[4] or G.has_edge(A[4], B[4]):
                    continue
                if A[0] == B[0] and A[1] == B[1] and _same_piece(pieces[A[0]][A[1]], A[2], B[2]):
                    continue
                h = dist[i, j] / 3.0
                cp = np.array([P[i], P[i] + O[i] * h, P[int(j)] + O[int(j)] * h, P[int(j)]])
                pts, _ = sample_adaptive(lambda t, cp=cp: _cubic(cp, t), 0.0, 1.0, 0.01)
                n_conn += add_conn(A[0], A[1], B[1], A[4], B[4], None, "link", float(dist[i, j]),
                                   {"bridge": {"from": A[4], "points": pts, "leave": O[i].copy(),
                                               "arrive": -O[int(j)]},
                                    "ends": {A[4]: A[1], B[4]: B[1]}})
    # ---- travel nodes
    tkeys = set()
    if pruned:
        tkeys = _travel_keys(fs, [not s for s in spanned])
        for fi, fam in enumerate(fs.families):
            if not spanned[fi]:
                continue
            tkeys.update(e[4] for e in ends_by_fam.get(fi, []))
            if fam.closed:
                rings = [k for k, p in pieces[fi].items() if p and p[0][1] - p[0][0] >= fam.root.n_segments - 1e-9]
                if rings:
                    far = max(abs(k) for k in rings)
                    shared = _closed_shared_knots(fs).get(fi, set())
                    knots = sorted(shared) if shared else range(fam.root.n_knots)
                    for k in rings:
                        if abs(k) == far:
                            tkeys.update((fi, int(k), int(i)) for i in knots)
    else:
        tkeys = {m for c in G.nodes for m in G.nodes[c]["members"]}
    tnodes = sorted({canon(k) for k in tkeys if canon(k) in G and G.degree(canon(k)) > 0})
    for c in tnodes:
        G.nodes[c]["travel"] = True
    Tn = len(tnodes)
    adjacent = sum(1 for a, b in G.edges if G.nodes[a]["travel"] and G.nodes[b]["travel"])
    n_travel = Tn * (Tn - 1) // 2 - adjacent
    if travel_edges is None:
        travel_edges = Tn <= MAX_MATERIALIZED_TRAVEL_NODES
    if travel_edges and Tn > 1:
        P = np.array([G.nodes[c]["pos"] for c in tnodes])
        D = np.hypot(P[:, None, 0] - P[None, :, 0], P[:, None, 1] - P[None, :, 1])
        iu, ju = np.triu_indices(Tn, 1)
        G.add_edges_from((tnodes[i], tnodes[j], {"kind": "travel", "weight": float(D[i, j])})
                         for i, j in zip(iu, ju) if not G.has_edge(tnodes[i], tnodes[j]))
    G.graph.update(family_set=fs, pruned=bool(pruned), r_min=r_min, turn_policy=turn_policy,
                   spacing={fi: f.spacing for fi, f in enumerate(fs.families)},
                   travel_nodes=tnodes, skip_sequences=skip_seq, offsets=offsets, pieces=pieces,
                   edge_counts={"nodes": G.number_of_nodes(), "travel_nodes": Tn, "road": n_road,
                                "connection": n_conn, "travel": n_travel,
                                "total": n_road + n_conn + n_travel})
    return G


def graph_edge_counts(G: nx.Graph) -> dict:
    """Edges by kind (road, connection, travel) and in total, plus node and travel-node counts."""
    return dict(G.graph["edge_counts"])


def _tight_anywhere(fs: FamilySet, r_min: float | None, use_spans: bool = True) -> bool:
    if r_min is None:
        return False
    for fam in fs.families:
        if (not fam.closed or _has_spans(fam, use_spans)) and any(_tight((b - a) * fam.spacing, r_min) for a, b in zip(fam.offsets, fam.offsets[1:])):
            return True
    return False
