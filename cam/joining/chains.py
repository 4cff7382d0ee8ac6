"""Joining strand ends into chains: candidate pairs within reach, cheapest connector first, each end used
once and no chain closed on itself; chains too short to carry fiber are undone; then every remaining fiber
end gets its reason (the cut ledger) and the chains are merged into strands in travel order.

Units: mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.spatial import cKDTree

from cam.joining.connectors import Connector, ConnectorFinder, End, strand_ends, trimmed
from cam.joining.options import FREE_EDGE_WIDTHS, NEAREST_ENDS, TRIM_PRICE, TRIM_DEPTHS, JoinOptions
from cam.strands import Strand

#: Greedy passes: each undoes the chains that do not pay and tries again without their joins.
ROUNDS = 3

#: Why a fiber strand ends where it does (the cut ledger), cheapest fix last.
CUT_REASONS = {
    "free_edge": "the road runs into the part's edge and no connector turns back within r_min",
    "dead_end": "no other strand end within reach",
    "crossing": "other ends are within reach, but every connector at r_min would cross another road",
    "r_min": "other ends are within reach, but every connector at r_min leaves the part or is too long",
    "budget": "a connector exists, but its misalignment and cut-back fiber cost more than a cut (--cut-cost)",
    "taken": "its connectors went to cheaper joins, or would cross them",
    "short_piece": "its connectors reach only pieces too short to carry fiber with it",
}


def _cost(c: Connector) -> float:
    """A join's price, mm: the connector's misalignment and the fiber cut back for it."""
    return c.misalignment + TRIM_PRICE * (c.a.trim + c.b.trim)


def _trims(c_list) -> dict:
    return {(e.strand, e.tail): e.trim for c in c_list for e in (c.a, c.b) if e.trim > 0}


class _Links:
    """Union-find over strands, and each end's partner."""

    def __init__(self, n: int):
        self.parent = list(range(n))
        self.partner: dict[tuple[int, bool], tuple[Connector, bool]] = {}

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def free(self, e: End) -> bool:
        return (e.strand, e.tail) not in self.partner

    def link(self, c: Connector) -> None:
        self.partner[(c.a.strand, c.a.tail)] = (c, False)
        self.partner[(c.b.strand, c.b.tail)] = (c, True)
        self.parent[self.find(c.a.strand)] = self.find(c.b.strand)


@dataclass
class Chain:
    """Strands joined end to end: ``steps`` of (strand index, reversed) and the connector points (N, 2) mm
    after each step but the last."""

    steps: list[tuple[int, bool]] = field(default_factory=list)
    connectors: list[np.ndarray] = field(default_factory=list)
    misalignment: float = 0.0


def _chains(n: int, open_ids: list[int], links: _Links) -> list[Chain]:
    """Every open strand's chain, walked from its free end (strand order decides which free end)."""
    seen, out = set(), []
    for i in open_ids:
        if i in seen:
            continue
        # walk to one free end of i's chain
        j, tail = i, False
        hops = 0
        while (j, tail) in links.partner and hops <= n:
            c, is_b = links.partner[(j, tail)]
            other = c.a if is_b else c.b
            j, tail = other.strand, not other.tail
            hops += 1
        chain = Chain()
        # j's end ``tail`` is free: the chain starts there, so j runs reversed iff that free end is its tail
        cur, rev = j, tail
        while True:
            seen.add(cur)
            chain.steps.append((cur, rev))
            out_end = (cur, not rev)  # the end we leave through
            if out_end not in links.partner:
                break
            c, is_b = links.partner[out_end]
            pts = c.points[::-1] if is_b else c.points
            nxt = c.a if is_b else c.b
            chain.connectors.append(pts)
            chain.misalignment += c.misalignment
            cur, rev = nxt.strand, nxt.tail  # entering at its tail means it runs reversed
        out.append(chain)
    return out


def _chain_length(chain: Chain, lengths: list[float], trims: dict) -> float:
    conn = sum(float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) for p in chain.connectors)
    cut = sum(trims.get((i, False), 0.0) + trims.get((i, True), 0.0) for i, _ in chain.steps)
    return sum(lengths[i] for i, _ in chain.steps) + conn - cut


def _cut_back(points: np.ndarray, head: float, tail: float) -> np.ndarray:
    return trimmed(trimmed(points, head)[::-1], tail)[::-1]


def _merge(chain: Chain, strands: list[Strand], trims: dict) -> Strand:
    if len(chain.steps) == 1:
        i, rev = chain.steps[0]
        s = strands[i]
        if not rev:
            return s
        return _reversed(s)
    pts, conns, sources = [], [], []
    offset = 0
    for k, (i, rev) in enumerate(chain.steps):
        s = strands[i]
        p = _cut_back(s.points, trims.get((i, False), 0.0), trims.get((i, True), 0.0))
        cut = len(s.points) != len(p) or trims.get((i, False), 0.0) > 0
        p = p[::-1] if rev else p
        m = len(p)
        pts.append(p)
        if not cut:  # a cut-back strand's turn indices no longer hold; its joins are listed below
            conns.extend(offset + ((m - 1 - c) if rev else c) for c in s.connections)
        offset += m
        sources.append(s.source)
        if k < len(chain.connectors):
            c = chain.connectors[k][1:-1]  # its ends are the two strands' ends
            conns.append(offset - 1)
            pts.append(c)
            offset += len(c)
    first = strands[chain.steps[0][0]]
    return Strand(np.vstack(pts), kind=first.kind, closed=False, source="joined: " + " | ".join(sources),
                  width=first.width, role=first.role, connections=sorted(set(conns)))


def _reversed(s: Strand) -> Strand:
    m = len(s.points)
    return Strand(s.points[::-1].copy(), kind=s.kind, closed=False, source=s.source, width=s.width, role=s.role,
                  connections=sorted(m - 1 - c for c in s.connections),
                  continues_to_next_layer=s.continues_to_next_layer)


def _travel_order(units: list[tuple[int, Strand]]) -> list[Strand]:
    """The ordering's sequence kept: each unit where its first strand was (``units`` pairs that index with the
    strand); a joined open strand is run from whichever end is nearer the previous strand's end."""
    out: list[Strand] = []
    for _, s in sorted(units, key=lambda t: t[0]):
        if out and not s.closed and len(s.points) > 1:
            pos = out[-1].end
            if np.hypot(*(s.end - pos)) < np.hypot(*(s.start - pos)):
                s = _reversed(s)
        out.append(s)
    return out


def _match(candidates, rejected, n, lengths, L, options, finder, status, open_ids):
    """One greedy pass, cheapest connector first: (links, chains). A join of two pieces too short for fiber
    that stays too short is made while its connector costs less than a cut (it may grow into a strand);
    any other is made when it pays: ``cut_cost × cuts saved + fiber gained − misalignment − cut-back``."""
    links = _Links(n)
    finder.accepted, finder.accepted_tree = [], None
    chain_len = {i: lengths[i] for i in range(n)}  # by union-find root, mm
    for k, c in enumerate(candidates):
        if k in rejected:
            continue
        keys = [(e.strand, e.tail) for e in (c.a, c.b)]
        if not (links.free(c.a) and links.free(c.b)) or links.find(c.a.strand) == links.find(c.b.strand):
            for key in keys:
                status[key].add("taken")
            continue
        la, lb = chain_len[links.find(c.a.strand)], chain_len[links.find(c.b.strand)]
        after = la + lb + c.length - c.a.trim - c.b.trim
        if after < L:
            ok = _cost(c) <= options.cut_cost
        else:
            cuts_saved = (la >= L) + (lb >= L) - 1
            fiber_gained = after - c.length - (la >= L) * la - (lb >= L) * lb
            ok = options.cut_cost * cuts_saved + fiber_gained - c.misalignment > 0
        if not ok:
            for key in keys:
                status[key].add("budget" if la >= L and lb >= L else "short_piece")
            continue
        if not finder.still_feasible(c):
            for key in keys:
                status[key].add("taken")
            continue
        links.link(c)
        finder.accept(c)
        chain_len[links.find(c.a.strand)] = after
    return links, _chains(n, open_ids, links)


def _at_free_edge(e: End, boundary, inset, w: float) -> bool:
    """Whether ``e`` is within FREE_EDGE_WIDTHS·w of the region's ``boundary`` and heads out of ``inset`` (the
    region less w/4, prepared once per layer)."""
    if inset is None:
        return False
    if boundary.distance(shapely.Point(e.xy)) > FREE_EDGE_WIDTHS * w:
        return False
    ahead = (e.xy[0] + FREE_EDGE_WIDTHS * w * math.cos(e.heading), e.xy[1] + FREE_EDGE_WIDTHS * w * math.sin(e.heading))
    return not inset.contains(shapely.Point(ahead))


def join(strands: list[Strand], region, field, options: JoinOptions) -> tuple[list[Strand], dict]:
    """Join one layer's strands end to end (see the module). Returns the new strands, in travel order, and
    a report: joins made, connector length and misalignment (mm), fiber strands before and after, and the
    cut ledger (every fiber strand end left, with its reason from :data:`CUT_REASONS`)."""
    w = options.road_width
    lengths = [s.length for s in strands]
    fiber = [s.kind == "fiber" for s in strands]
    open_ids = [i for i, s in enumerate(strands) if not s.closed and len(s.points) >= 2 and lengths[i] > 0]
    report = {"cut_cost_mm": options.cut_cost, "joins": 0, "connector_mm": 0.0, "misalignment_mm": 0.0}
    long_enough = [lengths[i] >= options.min_fiber_length and fiber[i] for i in range(len(strands))]
    report["fiber_strands_before"] = int(sum(long_enough))
    ends: list[End] = []
    boundary = region.boundary if region is not None else None
    inset = None
    if region is not None:
        inset = region.buffer(-0.25 * w)
        shapely.prepare(inset)
    at_edge: dict[tuple[int, bool], bool] = {}  # each untrimmed end's verdict, for the trims and the ledger
    for i in open_ids:
        plain = strand_ends(i, strands[i].points)
        ends.extend(plain)
        edge = [at_edge.setdefault((e.strand, e.tail), _at_free_edge(e, boundary, inset, w)) for e in plain]
        for depth in TRIM_DEPTHS if any(edge) else ():
            t = depth * max(options.radius, w)
            if lengths[i] - 2 * t < w:
                break
            ends.extend(e for e, at in zip(strand_ends(i, strands[i].points, t), edge) if at)
    finder = ConnectorFinder([s.path() for s in strands], region, field, options)
    candidates: list[Connector] = []
    status: dict[tuple[int, bool], set] = {(e.strand, e.tail): set() for e in ends}
    if options.cut_cost > 0 and len(ends) > 1:
        xy = np.array([e.xy for e in ends])
        tree = cKDTree(xy)
        k = min(len(ends), NEAREST_ENDS + 1 + len(TRIM_DEPTHS))
        _, nbrs = tree.query(xy, k=k, distance_upper_bound=options.reach_mm)
        pairs = sorted({(min(p, q), max(p, q)) for p in range(len(ends)) for q in np.atleast_1d(nbrs[p])
                        if q < len(ends) and q != p})
        pairs = [(ends[p], ends[q]) for p, q in pairs
                 if ends[p].strand != ends[q].strand and fiber[ends[p].strand] and fiber[ends[q].strand]]
        for (a, b), (c, why) in zip(pairs, finder.best_many(pairs)):
            for e in (a, b):
                status[(e.strand, e.tail)].add("found" if c is not None else why)
            if c is not None:
                candidates.append(c)
        candidates.sort(key=lambda c: (_cost(c), c.length))
    L = options.min_fiber_length
    rejected: set[int] = set()
    for _round in range(ROUNDS):
        links, chains = _match(candidates, rejected, len(strands), lengths, L, options, finder, status, open_ids)
        # a chain still too short prints plastic: its connectors would be misaligned plastic for nothing;
        # a chain of pieces that were all too short is a new fiber strand: worth its cut only if it pays
        trims = _trims(c for c, _ in links.partner.values())
        bad = [ch for ch in chains if len(ch.steps) > 1 and (
            _chain_length(ch, lengths, trims) < L
            or (all(lengths[i] < L for i, _ in ch.steps)
                and _chain_length(ch, lengths, {}) - ch.misalignment <= options.cut_cost))]
        if not bad:
            break
        members = {i for ch in bad for i, _ in ch.steps}
        for k, c in enumerate(candidates):
            if c.a.strand in members and c.b.strand in members:
                rejected.add(k)
                for e in (c.a, c.b):
                    status[(e.strand, e.tail)].add("short_piece")
    else:  # still some after the last round: those print as they were
        for ch in bad:
            chains.remove(ch)
            chains.extend(Chain(steps=[(i, False)]) for i, _ in ch.steps)
            for i, _ in ch.steps:
                for tail in (False, True):
                    links.partner.pop((i, tail), None)
    trims = _trims(c for c, _ in links.partner.values())
    trims = {k: v for k, v in trims.items() if k[0] in {i for ch in chains if len(ch.steps) > 1 for i, _ in ch.steps}}
    merged = [_merge(ch, strands, trims) for ch in chains]
    units = [(min(i for i, _ in ch.steps), m) for ch, m in zip(chains, merged) if len(ch.steps) > 1]
    for ch in chains:
        for pts in ch.connectors:
            report["joins"] += 1
            report["connector_mm"] += float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    report["misalignment_mm"] = round(sum(ch.misalignment for ch in chains), 3)
    report["connector_mm"] = round(report["connector_mm"], 3)
    report["cut_back_mm"] = round(sum(trims.values()), 3)
    # the ledger: the fiber chains' free ends
    ledger = []
    end_of = {(e.strand, e.tail): e for e in ends if e.trim == 0}
    for ch, unit in zip(chains, merged):
        if not (fiber[ch.steps[0][0]] and unit.length >= options.min_fiber_length):
            continue
        (i0, r0), (i1, r1) = ch.steps[0], ch.steps[-1]
        # the chain starts at i0's head unless i0 runs reversed, and ends at i1's tail unless reversed
        for key in ((i0, r0), (i1, not r1)):
            e = end_of.get(key)
            if e is None:
                continue
            st = status[key]
            if "taken" in st:
                reason = "taken"
            elif "budget" in st:
                reason = "budget"
            elif "short_piece" in st:
                reason = "short_piece"
            elif at_edge[key]:
                reason = "free_edge"
            elif "overlap" in st:
                reason = "crossing"
            else:
                reason = "r_min" if st else "dead_end"
            ledger.append({"x": round(e.xy[0], 3), "y": round(e.xy[1], 3), "reason": reason})
    by_reason = {r: 0 for r in CUT_REASONS}
    for item in ledger:
        by_reason[item["reason"]] += 1
    report["fiber_strands_after"] = sum(1 for ch, u in zip(chains, merged)
                                        if fiber[ch.steps[0][0]] and u.length >= options.min_fiber_length)
    report["cut_ledger"] = ledger
    report["cuts_by_reason"] = by_reason
    if not units:  # nothing joined: the ordering's strands as they were
        return list(strands), report
    in_units = {i for ch in chains if len(ch.steps) > 1 for i, _ in ch.steps}
    units += [(i, s) for i, s in enumerate(strands) if i not in in_units]
    return _travel_order(units), report
