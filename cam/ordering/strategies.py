"""Ordering strategies behind one interface (:class:`OrderingStrategy`): the paper's greedy and the improved
one (greedy from many starts, then 2-opt and Or-opt on the strands), and :func:`order_layer`.

A strategy builds the graph(s) of a layer, audits the connections, spends the damage budget on them
(bisection over the cheapest-first admitted prefix), walks, realises and post-processes the strands,
and reports. Units: mm.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import replace

import networkx as nx
import numpy as np

from cam.ordering.audit import BUDGET_SLACK, _Audit, _audit_graph, _budget_summary, _connection_summary, _spent
from cam.ordering.graph import _tight_anywhere, build_graph, graph_edge_counts
from cam.ordering.layers import _reverse, _roll
from cam.ordering.options import RADIUS_SLACK, OrderingOptions
from cam.ordering.realiser import _Realiser
from cam.ordering.reports import OrderingReport
from cam.ordering.sampling import _min_radius, strand_travel
from cam.ordering.walk import _Ctx, _Walk, _walk
from cam.strands import Strand
from geometry.families import FamilySet


class OrderingStrategy(ABC):
    """Base class of ordering strategies: a layer's families (or their graph) -> strands.

    Subclasses implement :meth:`solve` (a walk over the graph) and may override :meth:`improve`
    (post-processing of the strands). :meth:`order` returns the strands; :meth:`order_with_report`
    also an :class:`OrderingReport`; :attr:`report` keeps the last one.
    """

    name = "base"

    def __init__(self, options: OrderingOptions | None = None):
        self.options = options or OrderingOptions()
        self.report: OrderingReport | None = None

    @abstractmethod
    def solve(self, ctx: _Ctx, options: OrderingOptions) -> _Walk:
        """Walk the graph into strands of steps."""

    def improve(self, strands: list[Strand], options: OrderingOptions) -> list[Strand]:
        """Post-process the realised strands (order, direction, closed starts); default: unchanged."""
        return strands

    def order(self, source, options: OrderingOptions | None = None) -> list[Strand]:
        """Order a :class:`FamilySet` or a graph from :func:`build_graph` into strands (mm)."""
        return self.order_with_report(source, options)[0]

    def _run(self, G: nx.Graph, opts: OrderingOptions, guard: bool = False, audit: "_Audit | None" = None,
             cache: dict | None = None):
        """Audit (radius always when r_min is set, overlap/outside with ``guard``), walk, re-walk without
        connections that conflict with each other, realise. Returns (strands, turns, walk, audit, ctx)."""
        ctx = _Ctx(G)
        if ctx.n_roads == 0:
            return [], [], _Walk([], 0.0, 0), audit, ctx
        real = _Realiser(ctx, opts)
        if cache is not None:
            real._segs = cache
        self._segment_cache = real._segs
        spend = audit is None and guard
        if audit is None and (guard or real.r_min is not None):
            audit = _audit_graph(G, ctx, real, opts, guard)
        if audit is not None:
            ctx.drop_connections(audit)
        if spend and audit.budget is not None:
            walk = self._spend_budget(ctx, opts, audit)
        else:
            walk = self.solve(ctx, opts)
        if audit is not None and audit.budget is not None:
            walk.spent = _spent(walk, ctx, audit)
        strands, turns = real.run(walk)
        return strands, turns, walk, audit, ctx

    def _spend_budget(self, ctx: _Ctx, opts: OrderingOptions, audit: _Audit) -> "_Walk":
        """Admit the audited connections cheapest first (share of the layer's budget per cut saved, see
        :meth:`_Budget.score`) and keep the longest prefix whose walk stays within the budget.

        The walk decides which admitted connections are used, so the prefix is found by bisection on
        walks from a few start nodes (``max(4, max_starts // 8)``), then walked in full; if that walk
        overspends, the best within-budget walk seen is kept. Connections left out are reported as
        dropped for ``"budget"``."""
        lim = audit.budget.limits() + BUDGET_SLACK
        ok = [k for k, v in audit.verdict.items() if v == "ok"]
        scores: dict = {}  # connection -> its directions' scores, in the damage table's order
        for (k2, _n), dm in audit.damage.items():
            scores.setdefault(k2, []).append(audit.budget.score(dm))
        cost = {k: min(scores.get(k, ()), default=0.0) for k in ok}
        order = sorted(ok, key=lambda k: (cost[k], tuple(sorted(k))))
        few = replace(opts, max_starts=max(4, opts.max_starts // 8))
        seen: list = []

        def attempt(p: int, o: OrderingOptions):
            for i, k in enumerate(order):
                audit.verdict[k] = "ok" if i < p else "budget"
            ctx.drop_connections(audit)
            walk = self.solve(ctx, o)
            fits = bool(np.all(_spent(walk, ctx, audit) <= lim))
            if fits:
                seen.append(((len(walk.strands), round(walk.travel, 9), -p), p, walk))
            return fits

        n = len(order)
        lo = hi = n
        if not attempt(n, few):
            lo = 0
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if attempt(mid, few):
                    lo = mid
                else:
                    hi = mid
        if few.max_starts < opts.max_starts or not seen:
            attempt(lo, opts)  # prefix 0 (no connection) always fits, so ``seen`` is not empty
        _, p, walk = min(seen, key=lambda s: s[0])
        for i, k in enumerate(order):
            audit.verdict[k] = "ok" if i < p else "budget"
        ctx.drop_connections(audit)
        return walk

    def _finish(self, strands, turns, opts):
        """:meth:`improve`, then renumber the turns' strand and point indices to the new order."""
        self.last_permutation = None
        out = self.improve(strands, opts)
        perm = self.last_permutation
        if perm is not None:
            where = {orig: (pos, rev) for pos, (orig, rev) in enumerate(perm)}
            for t in turns:
                pos, rev = where[t.strand]
                if rev:
                    t.point = len(out[pos].points) - 1 - t.point
                t.strand = pos
        return out

    def order_with_report(self, source, options: OrderingOptions | None = None):
        """Strands and an :class:`OrderingReport`; ``source`` is a FamilySet or a built graph.

        Every connection is audited first (see :class:`OrderingOptions`, ``guard``). With a FamilySet
        and ``turn_policy="auto"`` (guarded, the default) one graph holds every candidate connection —
        neighbour U-turns, skip U-turns, lane changes, bridges, joins and links — the audit keeps those
        that keep r_min and prices them, and the walk spends the layer's damage budget on the cheapest
        (:meth:`_spend_budget`); the report's ``budget`` says what was spent. With ``guard=False``, ``"auto"`` tries the skip, loop and cut
        graphs and keeps the best: turns that respect r_min (−1 %), then fewest strands, then the
        smallest distance outside ``boundary`` (or reach beyond the ends), then the shortest travel.
        """
        opts = options or self.options
        guard = opts.guard if opts.guard is not None else opts.turn_policy == "auto"
        if isinstance(source, nx.Graph):
            G = source.copy()
            graphs = {str(G.graph["turn_policy"]): G}
            fs = G.graph["family_set"]
            pruned = G.graph["pruned"]
        else:
            fs = source
            pruned = opts.pruned
            if _tight_anywhere(fs, opts.r_min, opts.use_spans):
                if opts.turn_policy == "auto":
                    pols = ("auto",) if guard else ("skip", "loop", "cut")
                else:
                    pols = (opts.turn_policy,)
            else:
                pols = ("loop",) if opts.r_min is not None else (None,)
            # no travel edges: the walk measures a cut's travel from the nodes' positions (_Ctx.travel_row), and
            # the complete graph over the travel nodes was most of the edges every pass over G.edges iterated
            graphs = {str(p): build_graph(fs, pruned, r_min=opts.r_min, turn_policy=p, use_spans=opts.use_spans,
                                          stagger=opts.stagger, bridge_length=opts.bridge_length,
                                          join_gap=opts.join_gap, link_length=opts.link_length, travel_edges=False)
                      for p in pols}
        results = {}
        for name, G in graphs.items():
            strands, turns, walk, audit, ctx = self._run(G, opts, guard)
            r_ok = all(t.radius >= opts.r_min * (1 - RADIUS_SLACK) for t in turns) if opts.r_min else True
            excursion = max((t.outside if t.outside is not None else t.reach for t in turns), default=0.0)
            results[name] = (strands, turns, walk, G, r_ok, excursion, audit, ctx)
        rank = {n: (not r[4], len(r[0]), round(r[5], 9), strand_travel(r[0]), i)
                for i, (n, r) in enumerate(results.items())}
        best = min(results, key=lambda n: rank[n])
        strands, turns, walk, G, _, _, audit, ctx = results[best]
        strands = self._finish(strands, turns, opts)
        rep = OrderingReport(
            strategy=self.name, policy="direct" if best in ("None",) or not _tight_anywhere(fs, opts.r_min, opts.use_spans) else best,
            strands=len(strands), travel_length=strand_travel(strands),
            extruded_length=float(sum(s.length for s in strands)), min_radius=_min_radius(strands),
            edges=graph_edge_counts(G), turns=turns, fallback_travels=walk.fallbacks,
            policies_tried={n: {"strands": len(r[0]), "radius_ok": r[4], "excursion": r[5],
                                "travel_length": strand_travel(r[0])} for n, r in results.items()},
            guarded=bool(guard), connections=_connection_summary(G, audit, walk, ctx),
            budget=_budget_summary(audit, walk))
        if opts.compare_unpruned and pruned:
            Gu = build_graph(fs, False, r_min=G.graph["r_min"], turn_policy=G.graph["turn_policy"],
                             travel_edges=False, use_spans=opts.use_spans, stagger=opts.stagger,
                             bridge_length=opts.bridge_length, join_gap=opts.join_gap, link_length=opts.link_length)
            au = None if audit is None else audit.copy()
            su, tu, _, _, _ = self._run(Gu, opts, guard, au, cache=self._segment_cache)
            su = self._finish(su, tu, opts)
            rep.edges_unpruned = graph_edge_counts(Gu)
            rep.unpruned_strands = len(su)
            rep.unpruned_travel_length = strand_travel(su)
        self.report = rep
        return strands, rep


class GreedyTSP(OrderingStrategy):
    """The paper's greedy TSP: from the start node, repeatedly the cheapest edge to unprinted road."""

    name = "greedy"

    def solve(self, ctx: _Ctx, options: OrderingOptions) -> _Walk:
        return _walk(ctx, ctx.default_start(options.start_point))


def _hypot(d: np.ndarray) -> np.ndarray:
    return np.hypot(d[..., 0], d[..., 1])


def _or_opt_first(S: np.ndarray, E: np.ndarray, p0: int, length: int, cells: int = 1 << 16):
    """The first Or-opt move of a run of ``length`` strands starting at p ≥ p0 that shortens travel.

    ``S``, ``E`` (n, 2) mm: start and end of the strands in order. The run seq[p:p+length] is taken out
    and put into the gap g (0..n−length) of the rest, as it is or reversed, where travel drops the most
    (more than 1e-9 mm; reversed only when strictly better; the first gap on ties). Returns (p, g,
    reversed) or None. All runs p of a block are priced at once, each figure by the same floating-point
    operations in the same order as pricing one run at a time, so the choice is the same bit for bit
    (blocks of at most ``cells`` gap prices bound the memory)."""
    n = len(S)
    m = n - length
    if m < 0:
        return None
    cap = max(1, cells // (n + 1))
    b0, step = p0, min(8, cap)  # blocks grow: moves come often early in the search, rarely late
    link = _hypot(S[1:] - E[:-1])  # travel between consecutive strands
    while b0 <= m:
        pp = np.arange(b0, min(b0 + step, m + 1))
        b0, step = b0 + step, min(2 * step, cap)
        rows = np.arange(len(pp))
        r0, r1 = S[pp], E[pp + length - 1]
        before, after = pp > 0, pp + length < n
        prev, nxt = E[np.maximum(pp - 1, 0)], S[np.minimum(pp + length, n - 1)]
        removal = np.where(before, _hypot(r0 - prev), 0.0) + np.where(after, _hypot(nxt - r1), 0.0)
        removal = np.where(before & after, removal - _hypot(nxt - prev), removal)
        # A gap of the rest is a gap G (0..n) of the whole order that does not touch the run: gap g < p
        # is G = g, g > p is G = g + length, and g = p (G from p to p + length) is the run's own place.
        # So the gaps are priced in the whole order, the run's own G set to inf, and G mapped back.
        cols = np.arange(n + 1)
        own = (cols[None, :] >= pp[:, None]) & (cols[None, :] <= pp[:, None] + length)
        gains = []
        for a, z in ((r0, r1), (r1, r0)):  # as it is, reversed
            add = np.zeros((len(pp), n + 1))
            add[:, 1:] += _hypot(a[:, None, :] - E[None, :, :])   # from the strand before the gap
            add[:, :-1] += _hypot(S[None, :, :] - z[:, None, :])  # to the strand after the gap
            add[:, 1:-1] -= link
            add[own] = np.inf  # its own place (a flip is 2-opt's job)
            G = np.argmin(add, axis=1)
            gains.append((removal - add[rows, G], np.where(G < pp, G, G - length)))
        (gf, g_f), (gr, g_r) = gains
        take_f = gf > 1e-9
        take_r = gr > np.where(take_f, gf, 1e-9)
        hit = np.flatnonzero(take_f | take_r)
        if hit.size:
            k = int(hit[0])
            return (int(pp[k]), int(g_r[k]), True) if take_r[k] else (int(pp[k]), int(g_f[k]), False)
    return None


class ImprovedTSP(OrderingStrategy):
    """Greedy from up to ``max_starts`` start nodes (fewest strands, then travel), then 2-opt and
    Or-opt on the strands' order and direction and the start vertex of closed strands.

    The paper's greedy from the default start is always among the candidates and the local search
    never lengthens travel, so the result is never worse than :class:`GreedyTSP`'s in
    (strands, travel) order.
    """

    name = "improved"

    def solve(self, ctx: _Ctx, options: OrderingOptions) -> _Walk:
        default = ctx.default_start(options.start_point)
        cand = [j for j in np.flatnonzero(ctx.travel) if ctx.node_roads[j]]
        if len(cand) > options.max_starts:
            pick = np.linspace(0, len(cand) - 1, options.max_starts).round().astype(int)
            cand = [cand[i] for i in sorted(set(pick.tolist()))]
        starts = [default] + [int(j) for j in cand if j != default]
        best = None
        for j in starts:
            w = _walk(ctx, j, None if best is None else best[0])
            if w is None:
                continue
            key = (len(w.strands), round(w.travel, 9))
            if best is None or key < best[0]:
                best = (key, w)
        return best[1]

    def improve(self, strands: list[Strand], options: OrderingOptions) -> list[Strand]:
        seq = list(strands)
        n = len(seq)
        ids = [(i, False) for i in range(n)]  # original index, reversed
        self.last_permutation = ids
        if n < 2:
            return seq

        def flip(run):
            return [(i, not r) for i, r in reversed(run)]

        def dist(a, b):
            # points are arrays already; elementwise hypot gives the same value for a pair in any batch
            return _hypot(b - a)

        def ends(seq):
            return np.array([s.start for s in seq]), np.array([s.end for s in seq])

        for _ in range(100):
            changed = False
            # closed strands start at the vertex nearest to their neighbours' ends
            for i, s in enumerate(seq):
                if not s.closed:
                    continue
                cost = np.zeros(len(s.points))
                if i > 0:
                    cost += dist(seq[i - 1].end, s.points)
                if i + 1 < n:
                    cost += dist(s.points, seq[i + 1].start)
                j = int(np.argmin(cost))
                if j != 0 and cost[j] < cost[0] - 1e-9:
                    seq[i] = _roll(s, j)
                    changed = True
            S, E = ends(seq)
            # 2-opt: reverse seq[p..q] in order and direction (p == q: flip one strand)
            for p in range(n):
                q = np.arange(p, n)
                nxt = np.minimum(q + 1, n - 1)
                tail = q + 1 < n
                old = np.where(tail, dist(E[q], S[nxt]), 0.0)
                new = np.where(tail, dist(S[p], S[nxt]), 0.0)
                if p > 0:
                    old = old + float(dist(E[p - 1], S[p]))
                    new = new + dist(E[p - 1], E[q])
                gain = old - new
                b = int(np.argmax(gain))
                if gain[b] > 1e-9:
                    qq = int(q[b])
                    seq[p:qq + 1] = [_reverse(s) for s in reversed(seq[p:qq + 1])]
                    ids[p:qq + 1] = flip(ids[p:qq + 1])
                    S, E = ends(seq)
                    changed = True
            # Or-opt: move a run of 1..3 strands to another gap, either direction; the runs are scanned in
            # order and the first that gains is moved (then the scan goes on after it, on the new order)
            for length in (1, 2, 3):
                p = 0
                while p + length <= n:
                    move = _or_opt_first(S, E, p, length)
                    if move is None:
                        break
                    p, g, rev = move
                    run, rid = seq[p:p + length], ids[p:p + length]
                    if rev:
                        run, rid = [_reverse(s) for s in reversed(run)], flip(rid)
                    others, oid = seq[:p] + seq[p + length:], ids[:p] + ids[p + length:]
                    seq = others[:g] + run + others[g:]
                    ids[:] = oid[:g] + rid + oid[g:]
                    S, E = ends(seq)
                    changed = True
                    p += 1
            if not changed:
                break
        self.last_permutation = ids
        return seq


STRATEGIES = {"greedy": GreedyTSP, "improved": ImprovedTSP}


def order_layer(family_set: FamilySet, strategy: str = "improved", options: OrderingOptions | None = None):
    """Order one layer's families with a named strategy; returns (strands, :class:`OrderingReport`)."""
    try:
        cls = STRATEGIES[strategy]
    except KeyError:
        raise ValueError(f"unknown ordering strategy {strategy!r}; choose from {sorted(STRATEGIES)}") from None
    return cls(options).order_with_report(family_set)
