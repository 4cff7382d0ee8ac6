"""The greedy walk over a graph: the arrays it walks (:class:`_Ctx`) and the walk itself (:func:`_walk`).

**Walk** (the paper's greedy): from the current node take the cheapest edge that leads on to
unprinted road: an unprinted road (−1) whose direction continues the current one, else a connection
(0) to a node whose road continues the turn, else the shortest travel (a cut). The paper visits each
node once; we cover each road edge once instead (otherwise a ring's closing segment, or the far side
of a shared knot, would never be printed), which is the same rule on graphs without those cases. A
travel from a node that has no travel edge (pruned graph) still goes to the nearest viable travel
node; only when no viable node has road left does it fall back to any node (counted as
``fallback_travels``).

Units: mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np

from cam.ordering.options import _COS_CONTINUE
from geometry.families import FamilySet


class _Ctx:
    """Arrays for walking a graph: node indices, road edges with their end tangents, connections."""

    def __init__(self, G: nx.Graph):
        self.G = G
        self.fs: FamilySet = G.graph["family_set"]
        self.offsets: dict = G.graph["offsets"]
        self.nodes = sorted(G.nodes)
        self.index = {c: j for j, c in enumerate(self.nodes)}
        self.pos = np.array([G.nodes[c]["pos"] for c in self.nodes]).reshape(-1, 2)
        self.travel = np.array([G.nodes[c]["travel"] for c in self.nodes], dtype=bool)
        roads = sorted(((d["family"], d["offset"], d["u0"], a, b, d)
                        for a, b, d in G.edges(data=True) if d["kind"] == "road"), key=lambda r: r[:3])
        # (family, offset, segment, start node j, end node j, u at start, u at end, length mm)
        self.road = []
        self.node_roads: list[list[tuple[int, int, np.ndarray, np.ndarray]]] = [[] for _ in self.nodes]
        # The walk names directions by id into ``dirs`` (the very arrays above), so that the dot products
        # and road rankings it asks for again and again (every start, every budget attempt) are computed
        # once, bit for bit as the direct ``leave @ want`` would give them (see :meth:`ranked_roads`).
        self.dirs: list[np.ndarray] = []
        self.node_road_ids: list[list[tuple[int, int, int, int, int]]] = [[] for _ in self.nodes]
        self._half: list = []  # per road walked one way (h = 2·edge, +1 backwards): (end node, arrival id)
        for e, (fi, k, _u, a, b, d) in enumerate(roads):
            start = d["start"]
            ja, jb = self.index[start], self.index[b if start == a else a]
            t0, t1 = d["t0"], d["t1"]
            self.road.append((fi, k, d["segment"], ja, jb, d["u0"], d["u1"], d["length"]))
            # (edge, other end, leaving tangent, arriving tangent at the other end)
            fwd, bwd = (e, jb, t0, t1), (e, ja, -t1, -t0)
            self.node_roads[ja].append(fwd)
            self.node_roads[jb].append(bwd)
            for h, (j, (_e, other, leave, arrive)) in enumerate(((ja, fwd), (jb, bwd)), start=2 * e):
                self.node_road_ids[j].append((e, other, self._add_dir(leave), self._add_dir(arrive), h))
                self._half.append((other, self.node_road_ids[j][-1][3]))
        self.node_conns: list[list[tuple[float, int, dict]]] = [[] for _ in self.nodes]
        for a, b, d in sorted(G.edges(data=True), key=lambda x: (x[0], x[1])):
            if d["kind"] != "connection":
                continue
            ja, jb = self.index[a], self.index[b]
            self.node_conns[ja].append((d["span"], jb, d))
            self.node_conns[jb].append((d["span"], ja, d))
        for lst in self.node_conns:
            lst.sort(key=lambda x: (x[0], x[1]))
        # bridges: direction of leaving and of arriving, per node they are walked from
        self.bridge_dirs: dict = {}
        self.bridge_dir_ids: dict = {}
        for a, b, d in G.edges(data=True):
            if d["kind"] == "connection" and "bridge" in d:
                br = d["bridge"]
                src_ = self.index[br["from"]]
                dst = self.index[b if br["from"] == a else a]
                self.bridge_dirs[(src_, dst)] = (br["leave"], br["arrive"])
                self.bridge_dirs[(dst, src_)] = (-br["arrive"], -br["leave"])
                for pair in ((src_, dst), (dst, src_)):
                    self.bridge_dir_ids[pair] = tuple(self._add_dir(t) for t in self.bridge_dirs[pair])
        self.n_roads = len(self.road)
        self._neg: dict = {}
        self._dots: dict = {}
        self._ranked: dict = {}
        self._after: list = [None] * len(self._half)
        # travel nodes in index order, and each node's place among them (-1: not one)
        self.travel_nodes = np.flatnonzero(self.travel)
        self.travel_place = np.full(len(self.nodes), -1, dtype=int)
        self.travel_place[self.travel_nodes] = np.arange(len(self.travel_nodes))
        self.travel_place = self.travel_place.tolist()
        self._travel_rows: dict = {}

    def travel_row(self, j: int) -> np.ndarray:
        """Distances (mm) from node j to every travel node (``travel_nodes`` order), cached: a walk's cuts
        search them again from the same nodes on every start."""
        row = self._travel_rows.get(j)
        if row is None:
            row = self._travel_rows[j] = np.hypot(*(self.pos[self.travel_nodes] - self.pos[j]).T)
        return row

    def _add_dir(self, t: np.ndarray) -> int:
        self.dirs.append(t)
        return len(self.dirs) - 1

    def neg(self, d: int) -> int:
        """Id of the reversed direction ``-dirs[d]`` (negation is exact, so its dot products are too)."""
        n = self._neg.get(d)
        if n is None:
            n = self._neg[d] = self._add_dir(-self.dirs[d])
        return n

    def dot(self, a: int, b: int) -> float:
        """``float(dirs[a] @ dirs[b])``, cached (the walk's continuation test and ranking)."""
        key = (a, b)
        r = self._dots.get(key)
        if r is None:
            r = self._dots[key] = float(self.dirs[a] @ self.dirs[b])
        return r

    def ranked_roads(self, j: int, want: int | None, fo) -> list:
        """The roads at node j a walk arriving along direction id ``want`` (None: after a travel) may take,
        best first: the same offset ``fo`` first, then the straightest, then the lowest edge; entries
        ``(key, edge, other end, arrival direction id)``. Roads turning 60° or more are left out. The
        keys are unique (the edge), so the first unprinted entry is exactly the walk's choice; cached,
        as it does not depend on what is printed. Entries end with the walked road's id h (see
        :meth:`after`)."""
        ck = (j, want, fo)
        out = self._ranked.get(ck)
        if out is None:
            out = []
            for e, other, leave, arrive, h in self.node_road_ids[j]:
                dot = 1.0 if want is None else self.dot(leave, want)
                if want is not None and dot < _COS_CONTINUE:
                    continue
                out.append(((0 if self.road[e][:2] == fo else 1, -dot, e), e, other, arrive, h))
            out.sort(key=lambda x: x[0])
            self._ranked[ck] = out
        return out

    def after(self, h: int) -> list:
        """:meth:`ranked_roads` at the end of road h walked that way, for a strand continuing on the same
        offset (the walk's next choice after a road), cached per h."""
        out = self._after[h]
        if out is None:
            other, arrive = self._half[h]
            out = self._after[h] = self.ranked_roads(other, arrive, self.road[h >> 1][:2])
        return out

    def drop_connections(self, audit) -> None:
        """Keep only the connections the audit passed; mark one-way lanes (``only_from``). With a damage
        budget, each node's connections are tried cheapest first (share of the budget, then span)."""
        if not hasattr(self, "_all_conns"):
            self._all_conns = [list(lst) for lst in self.node_conns]
        # the budget's ranks depend on the audit's damage and budget only: kept while those are the same
        # objects (the budget search calls this once per attempt with one audit)
        src = getattr(self, "_rank_src", (None, None))
        if src[0] is not audit.damage or src[1] is not audit.budget:
            self._rank_src, self._ranks = (audit.damage, audit.budget), {}
        ranks = self._ranks
        for j, lst in enumerate(self._all_conns):
            keep = []
            for i, (span, y, d) in enumerate(lst):
                key = frozenset((self.nodes[j], self.nodes[y]))
                if audit.verdict.get(key, "ok") != "ok":
                    continue
                if key in audit.only_from:
                    d["only_from"] = audit.only_from[key]
                rank = span
                if audit.budget is not None:
                    rank = ranks.get((j, i))
                    if rank is None:
                        rank = ranks[(j, i)] = audit.budget.score(audit.damage_from(key, self.nodes[j]))
                keep.append((rank, y, d))
            keep.sort(key=lambda x: (x[0], x[1]))
            self.node_conns[j] = keep

    def default_start(self, start_point) -> int:
        if start_point is None:
            start_point = self.pos.min(axis=0) if len(self.pos) else np.zeros(2)
        cand = np.flatnonzero(self.travel) if self.travel.any() else np.arange(len(self.nodes))
        cand = cand[[bool(self.node_roads[j]) for j in cand]]
        if not cand.size:
            cand = np.array([j for j in range(len(self.nodes)) if self.node_roads[j]])
        d = np.hypot(*(self.pos[cand] - np.asarray(start_point, float)).T)
        return int(cand[np.argmin(d)])


@dataclass
class _Walk:
    strands: list  # each: (start node, [steps]); step = ("road", e, from, to) | ("conn", from, to, data)
    travel: float
    fallbacks: int
    spent: np.ndarray | None = None  # damage of the used connections (see _spent)


def _walk(ctx: _Ctx, start: int, bound: tuple | None = None) -> _Walk | None:
    """The paper's greedy (edge-covering form, see the module docstring) from node ``start``.

    With ``bound`` = (strands, travel mm) the walk gives up (returns None) as soon as it can no longer
    end at or below that key: both only grow along a walk."""
    # Directions are ids into ctx.dirs and the road choice at a node comes ranked from ctx (cached across
    # walks); ``printed`` and ``rem`` (unprinted roads per node) are Python lists for the per-step look-ups.
    # ``live_t`` marks the travel nodes with road left, so a cut's nearest-node search is one masked
    # argmin over a cached distance row: the same first minimum, in node order, as over the live pool.
    printed = [False] * ctx.n_roads
    rem = [len(r) for r in ctx.node_roads]
    place = ctx.travel_place
    live_t = np.array([rem[j] > 0 for j in ctx.travel_nodes], dtype=bool)
    n_live_t = int(live_t.sum())
    left = ctx.n_roads
    strands = []
    cur = start
    steps: list = []
    v = None            # direction id the next road must continue, None after a travel
    after_road = False  # the last step was a road (a connection may follow)
    travel = 0.0
    fallbacks = 0
    start_node = cur
    ranked, after, roads, nodes = ctx.ranked_roads, ctx.after, ctx.road, ctx.nodes
    # the roads at cur ranked for the walk's state: after a road by its end (ctx.after: same offset
    # first), after a connection by the direction alone, after a travel by edge order
    options = ranked(cur, None, None)

    def first_unprinted(items):
        for item in items:
            if not printed[item[1]]:
                return item
        return None

    def road_options(j, want, fo):
        return first_unprinted(ranked(j, want, fo))

    def run_length(j, want, cap=200):
        """Unprinted road (mm) a strand entering node j along ``want`` prints before it must turn."""
        total, seen = 0.0, set()
        while len(seen) < cap:
            nxt = road_options(j, want, None)
            if nxt is None or nxt[1] in seen:
                break
            _, e, other, arrive, _h = nxt
            seen.add(e)
            total += roads[e][7]
            j, want = other, arrive
        return total

    after_cache = ctx._after  # ctx.after's own list, read directly on the hot path
    while left > 0:
        # first_unprinted(options), inline: this loop runs once per road of every walk
        for best in options:
            if not printed[best[1]]:
                break
        else:
            best = None
        if best is not None:
            _, e, other, arrive, h = best
            options = after_cache[h]
            if options is None:
                options = after(h)
            steps.append(("road", e, cur, other))
            printed[e] = True
            left -= 1
            rem[cur] -= 1
            rem[other] -= 1
            # a travel node whose roads are all printed leaves the cut's pool (both ends, unrolled)
            if rem[cur] <= 0 and place[cur] >= 0 and live_t[place[cur]]:
                live_t[place[cur]] = False
                n_live_t -= 1
            if rem[other] <= 0 and place[other] >= 0 and live_t[place[other]]:
                live_t[place[other]] = False
                n_live_t -= 1
            v = arrive
            cur = other
            after_road = True
            continue
        taken = None  # [span, run length (computed only when a tie needs it), node, data, direction id]
        if after_road and v is not None:
            for span, y, d in ctx.node_conns[cur]:
                if rem[y] <= 0:
                    continue
                if "only_from" in d and nodes[cur] not in d["only_from"]:
                    continue
                if "bridge" in d:
                    leave, want = ctx.bridge_dir_ids[(cur, y)]
                    if ctx.dot(leave, v) < _COS_CONTINUE:
                        continue
                else:
                    want = ctx.neg(v) if d["turn"] == "uturn" else v
                if taken is not None and span > taken[0]:
                    break
                if road_options(y, want, None) is not None:
                    # among equally wide connections, the one that leads on along the most unprinted road
                    if taken is None:
                        taken = [span, None, y, d, want]
                        continue
                    if taken[1] is None:
                        taken[1] = run_length(taken[2], taken[4])
                    run = run_length(y, want)
                    if run > taken[1] + 1e-9:
                        taken = [span, run, y, d, want]
        if taken is not None:
            _, _, y, d, want = taken
            steps.append(("conn", cur, y, d))
            v = want
            cur = y
            options = ranked(cur, v, None)
            after_road = False
            continue
        # stuck: cut and travel to the nearest node that still has road
        strands.append((start_node, steps))
        steps = []
        if n_live_t:
            d = np.where(live_t, ctx.travel_row(cur), np.inf)
            i = int(np.argmin(d))
            j = int(ctx.travel_nodes[i])
            travel += float(d[i])
        else:
            pool = np.flatnonzero(np.array(rem) > 0)
            fallbacks += 1
            d = np.hypot(*(ctx.pos[pool] - ctx.pos[cur]).T)
            j = int(pool[np.argmin(d)])
            travel += float(d.min())
        if bound is not None and (len(strands) + 1, round(travel, 9)) > bound:
            return None
        cur = start_node = j
        v = None
        options = ranked(cur, None, None)
        after_road = False
    if steps:
        strands.append((start_node, steps))
    return _Walk(strands, travel, fallbacks)
