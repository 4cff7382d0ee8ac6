"""The connection audit (guard): every connection realised on its own, judged by r_min and priced.

A connection's *damage* is the vector (overlap mm², outside mm², misalignment mm) its own road adds:
overlap with the roads other than the two it joins (and with itself), area outside the slice, and
misalignment against the orientation field measured so that the used connections' sum stays within
the alignment budget exactly when f(roads + connections) ≥ f₀ − ``budget_alignment``. The layer's
damage budget (:class:`_Budget`, ``OrderingOptions.budget_*``: overlap +3 % of the slice, outside
0 (none), alignment f −0.004) is what the walk spends (:meth:`OrderingStrategy._spend_budget`);
:func:`_spent` totals what a walk's connections spend, their roads' overlap with each other included.
Units: mm, mm².
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
import shapely

from cam.ordering.connectors import _lane_length, _tight
from cam.ordering.options import _COS_CONTINUE, _EPS, RADIUS_SLACK, OrderingOptions
from cam.ordering.realiser import _Realiser
from cam.ordering.sampling import _radius_near, _radius_near_many, _sample_polylines
from cam.ordering.walk import _Ctx, _Walk

#: What a walk may spend beyond a budget's limit (mm², mm) and still fit: float noise, not damage.
BUDGET_SLACK = 1e-9


@dataclass
class _Budget:
    """A layer's damage budget (:class:`OrderingOptions` ``budget_*``) in absolute units, and the roads' own
    figures it is measured against. A connection's damage is the vector (overlap mm², outside mm²,
    misalignment mm) of :func:`_audit_graph`; the limits are those of the whole layer."""

    overlap: float          # mm²: budget_overlap × slice area
    outside: float          # mm²: budget_outside × area deposited by the roads alone
    alignment: float        # mm: budget_alignment × road length (see _audit_graph for the misalignment)
    slice_area: float       # mm²
    deposited_area: float   # mm², roads alone
    road_length: float      # mm, roads alone
    reference_f: float      # alignment f of the roads alone
    field: str              # "given" (OrderingOptions.field) or "roads" (the roads' own directions)

    def limits(self) -> np.ndarray:
        return np.array([self.overlap, self.outside, self.alignment])

    def score(self, damage) -> float:
        """Share of the budget one connection spends: the sum over the three budgets of damage / limit,
        a connection printed along the field credited for the alignment it adds (never below 0)."""
        if damage is None:
            return 0.0
        dm = np.asarray(damage, float)
        lim = self.limits()
        return max(float(np.sum(np.where(dm != 0, dm / np.maximum(lim, _EPS), 0.0))), 0.0)


@dataclass
class _Audit:
    """Result of :func:`_audit_graph`: per connection edge its verdict and the footprint walked."""

    verdict: dict            # frozenset({a, b}) -> "ok" or the reason it was dropped
    only_from: dict          # frozenset -> nodes it may be taken from (direction-dependent lanes)
    footprint: dict          # (frozenset, from node) -> shapely polygon of the connection's road
    kinds: dict              # frozenset -> connection kind (turn, or "omega"/"semicircle" for U-turns)
    damage: dict = field(default_factory=dict)  # (frozenset, from node) -> (overlap mm², outside mm², misalignment mm)
    budget: _Budget | None = None
    # (id, id) of two footprints -> area they share, mm² (:func:`_spent`; the footprints live as long as this)
    pair_overlap: dict = field(default_factory=dict)
    # prices lanes as a walk realises them when that differs from the audited blend (:func:`_spent`)
    lanes: "_LanePricer | None" = None

    def damage_from(self, key, node):
        """Damage of connection ``key`` walked from ``node`` (U-turns are audited one way only: then
        the other way's)."""
        dm = self.damage.get((key, node))
        if dm is None:
            (other,) = key - {node} if len(key) == 2 else (node,)
            dm = self.damage.get((key, other))
        return dm

    def footprint_from(self, key, node):
        fp = self.footprint.get((key, node))
        if fp is None:
            (other,) = key - {node} if len(key) == 2 else (node,)
            fp = self.footprint.get((key, other))
        return fp

    def copy(self) -> "_Audit":
        return _Audit(dict(self.verdict), self.only_from, self.footprint, self.kinds, self.damage, self.budget,
                      self.pair_overlap, self.lanes)


class _RoadField:
    """Stand-in orientation field when none is given: the direction of the nearest road sample (the
    roads were fitted to the field, so near them this is the field up to their own misalignment)."""

    def __init__(self, xy: np.ndarray, tangents: np.ndarray):
        from scipy.spatial import cKDTree

        self._tree = cKDTree(xy)
        self._t = tangents

    def direction(self, xy) -> np.ndarray:
        _, i = self._tree.query(np.asarray(xy, float).reshape(-1, 2))
        return self._t[i]


def _overlap_areas(fp, others: np.ndarray) -> np.ndarray:
    """Area (mm²) footprint ``fp`` shares with each geometry of ``others``, (n,), as
    ``shapely.area(shapely.intersection(fp, others))`` gives it: the overlay runs only for those the
    (cheaper, exact) predicate finds intersecting, the others share nothing and get 0."""
    areas = np.zeros(len(others))
    if len(others):
        hit = shapely.intersects(fp, others)
        if hit.any():
            areas[hit] = shapely.area(shapely.intersection(fp, others[hit]))
    return areas


def _self_overlap(points: np.ndarray, w: float) -> float:
    """Area (mm²) a road of width w along ``points`` lays twice over itself, counted as
    :func:`cam.metrics.coverage` does: cut mid-segment each time the accumulated turning passes
    :data:`cam.metrics.PIECE_TURN`, flat-capped pieces, union of their pairwise intersections."""
    from cam.metrics import PIECE_TURN

    d = np.diff(points, axis=0)
    ok = np.hypot(d[:, 0], d[:, 1]) > 1e-9
    p = np.vstack([points[:1], points[1:][ok]])
    d = d[ok]
    if len(d) < 3:
        return 0.0
    a = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs((np.diff(a) + math.pi) % (2 * math.pi) - math.pi)
    pid = np.floor(np.concatenate(([0.0], np.cumsum(turn))) / PIECE_TURN).astype(int)  # per segment
    cuts = np.flatnonzero(np.diff(pid)) + 1
    if not cuts.size:
        return 0.0
    pieces, lo, start = [], 0, p[0][None, :]
    for c in cuts:
        mid = 0.5 * (p[c] + p[c + 1])
        pieces.append(np.vstack([start, p[lo + 1:c + 1], mid]))
        start, lo = mid[None, :], c
    pieces.append(np.vstack([start, p[lo + 1:]]))
    polys = shapely.buffer(np.array([shapely.LineString(q) for q in pieces], dtype=object), w / 2.0,
                           cap_style="flat", join_style="round")
    i, j = np.triu_indices(len(polys), 1)  # the pairs (i < j) in row order
    hit = shapely.intersects(polys[i], polys[j])
    inter = [g for g in shapely.intersection(polys[i[hit]], polys[j[hit]]) if g.area > 0]
    return float(shapely.union_all(inter).area) if inter else 0.0


def _section_footprint(sec: np.ndarray, w: float):
    """A connection's road: its points (mm) buffered by w/2, flat caps, round joins."""
    return shapely.LineString(sec).buffer(w / 2.0, cap_style="flat", join_style="round")


def _section_overlap(fp, sec: np.ndarray, w: float, steps, tree, fps) -> float:
    """Area (mm²) a connection's road ``fp`` shares with the roads other than those of its own walk
    ``steps`` (``fps``, indexed by ``tree``) and with itself."""
    own = {st[1] for st in steps if st[0] == "road"}
    near = [int(i) for i in tree.query(fp) if int(i) not in own]
    # summed, not united: the roads themselves barely overlap, and a sum errs on the safe side
    if len(near) > 1:
        shapely.prepare(fp)  # one footprint against several: the prepared predicate (same answers) is cheaper
    ov = _overlap_areas(fp, fps[near]).sum() if near else 0.0
    return float(ov) + _self_overlap(sec, w)


def _section_outside(fp, inside, boundary) -> float:
    """Area (mm²) of a connection's road outside ``boundary`` (None: 0); ``inside`` is the boundary
    prepared, so a road well inside skips the difference."""
    if boundary is None or shapely.contains_properly(inside, fp):
        return 0.0
    return float(shapely.difference(fp, boundary).area)


def _conn_kind(d, G) -> str:
    if d["turn"] != "uturn":
        return d["turn"]
    r_min = G.graph["r_min"]
    return "omega" if (_tight(d["span"], r_min) and G.graph["turn_policy"] in ("loop", "auto", None)) else \
        ("skip" if abs(d["offsets"][1] - d["offsets"][0]) > 1 else "semicircle")


def _road_footprints(ctx: _Ctx, real: "_Realiser"):
    """Flat-capped footprints (width w of the road's family) of every road edge, and their STRtree."""
    lines = []
    for e, (fi, k, _s, ja, _jb, *_rest) in enumerate(ctx.road):
        lines.append(shapely.LineString(real.segment(e, ja)))
    half = np.array([ctx.G.graph["spacing"][r[0]] / 2.0 for r in ctx.road])
    fps = shapely.buffer(np.array(lines, dtype=object), half, cap_style="flat", join_style="round")
    return fps, shapely.STRtree(fps)


def _probe_offsets(ctx: _Ctx, real: "_Realiser", x: int, y: int, d: dict) -> tuple[int, int]:
    """The offsets (k at x, k at y) connection (x, y) joins, walked from x."""
    fi = d["family"]
    key_x = d["ends"][ctx.nodes[x]] if "ends" in d else (
        d["offsets"][0] if real._on(x, fi, d["offsets"][0]) else d["offsets"][1])
    key_y = d["ends"][ctx.nodes[y]] if "ends" in d else (
        d["offsets"][1] if key_x == d["offsets"][0] else d["offsets"][0])
    return key_x, key_y


def _probe_steps(ctx: _Ctx, real: "_Realiser", x: int, y: int, d: dict, skip_roads=()):
    """Steps of a short strand that arrives at node x on a road, takes connection (x, y) and leaves y
    on the road the walk would take (for a lane, all the roads its blend covers); None when the
    connection cannot be walked from x."""
    fi = d["family"]
    key_x, key_y = _probe_offsets(ctx, real, x, y, d)
    bridge = "bridge" in d
    best = None
    for e, other, leave, _arrive in ctx.node_roads[x]:
        if e in skip_roads:
            continue
        v = -np.asarray(leave, float)
        if bridge:
            if float(v @ ctx.bridge_dirs[(x, y)][0]) < _COS_CONTINUE:
                continue
        rank = (0 if ctx.road[e][:2] == (fi, key_x) else 1, e)
        if not bridge and rank[0]:
            continue
        if best is None or rank < best[0]:
            best = (rank, e, other, v)
    if best is None:
        return None
    _, e_in, other, v = best
    v = v / max(float(np.hypot(*v)), _EPS)
    want = ctx.bridge_dirs[(x, y)][1] if bridge else (-v if d["turn"] == "uturn" else v)
    steps = [("road", e_in, other, x), ("conn", x, y, d)]
    cur, need = y, None
    if d["turn"] == "lane":
        kap = max(real.kappa((fi, key_x)), real.kappa((fi, key_y)))
        need = _lane_length(d["span"], real.r_min, kap) or 0.0
    done = 0.0
    for _ in range(64):
        nxt = None
        for e, o2, leave, arrive in ctx.node_roads[cur]:
            if float(leave @ want) < _COS_CONTINUE or any(s[0] == "road" and s[1] == e for s in steps):
                continue
            rank = (0 if (not bridge and ctx.road[e][:2] == (fi, key_y)) else 1, -float(leave @ want), e)
            if nxt is None or rank < nxt[0]:
                nxt = (rank, e, o2, arrive)
        if nxt is None:
            break
        _, e, o2, arrive = nxt
        steps.append(("road", e, cur, o2))
        done += ctx.road[e][7]
        cur, want = o2, arrive
        if need is None or done >= need or ctx.road[e][:2] != (fi, key_y):
            break
    if steps[-1][0] != "road":
        return None
    return other, steps


def _probe_section(real: "_Realiser", d: dict, start, steps):
    """A probe strand's points (mm), the first and last index of its connection among them, and an empty
    list for the radius the audit measures there (filled in by its batch)."""
    strand, _ = real.strand(start, steps, -1, measure=False)  # radius judged by the audit, on the points
    P = strand.points
    i0 = len(real.segment(steps[0][1], steps[0][2])) - 1
    if d["turn"] == "lane":
        i1 = len(P) - 1
    else:
        i1 = max(len(P) - len(real.segment(steps[2][1], steps[2][2])), i0 + 1)
    return P, i0, i1, []


def _audit_graph(G: nx.Graph, ctx: _Ctx, real: "_Realiser", opts: OrderingOptions, guard: bool) -> _Audit:
    """Realise every connection of G on its own (with the roads it joins), judge it and price it.

    A connection is dropped when it turns tighter than r_min (−1 %, :func:`cam.metrics.turning_radii`
    with the metrics' 1 mm window, over the connection and 0.5 mm either side). With ``guard`` each
    passing connection also gets its *damage*, measured on its own road (width w, flat caps, from the
    end of the road it leaves to the start of the road it enters):

    - overlap, mm²: area shared with every road other than the two it joins, plus what it lays twice
      over itself (:func:`_self_overlap`);
    - outside, mm²: area outside ``boundary``;
    - misalignment, mm: (f₀ − budget_alignment)·L − ∫|t̂·v| ds over its length L, f₀ the roads' own
      alignment (eq. 5), v ``OrderingOptions.field`` (default: the nearest road's direction). Summed
      over the used connections it must stay within budget_alignment × road length, which is exactly
      f(roads + connections) ≥ f₀ − budget_alignment (negative: a connection along the field).

    ``max_connection_overlap`` / ``max_connection_outside`` (when set) drop a connection outright.
    Lanes are judged per direction (a blend laid over the wrong neighbour is direction-dependent).
    """
    from cam.metrics import ALIGNMENT_SPACING

    verdict, only_from, footprint, kinds, damage, lane_cover = {}, {}, {}, {}, {}, {}
    r_min = real.r_min
    fps = tree = inside = None
    sections = []  # (key, from node, section points, overlap, outside)
    hopeless = math.inf  # mm²: a connection (not a lane) laying more than this outside can never be used
    if guard:
        fps, tree = _road_footprints(ctx, real)
        if opts.budget_outside is not None:
            hopeless = opts.budget_outside * float(np.sum(shapely.area(fps))) + BUDGET_SLACK
        if opts.boundary is not None:
            # a prepared copy (the caller's boundary is left as it is) to skip the difference for footprints
            # strictly inside it: they have no area outside, exactly 0
            inside = shapely.from_wkb(shapely.to_wkb(opts.boundary))
            shapely.prepare(inside)
    conns = [(a, b, d) for a, b, d in G.edges(data=True) if d["kind"] == "connection"]
    # Pass 1: every connection's probes, and the first probe from each end realised; their radii are then
    # checked in one batch (per-probe calls were mostly NumPy's fixed cost). A later probe from the same
    # end is realised only when the first fails (pass 2), as before, so the verdicts are the same.
    plans, first = [], []  # plans: (a, b, d, key, dirs, w, reasons, probes, {probe index: realised})
    for a, b, d in sorted(conns, key=lambda x: (x[0], x[1])):
        key = frozenset((a, b))
        kinds[key] = _conn_kind(d, G)
        ja, jb = ctx.index[a], ctx.index[b]
        if d["turn"] == "lane":
            dirs = [(ja, jb), (jb, ja)]
        elif "bridge" in d:
            src = ctx.index[d["bridge"]["from"]]
            dirs = [(src, jb if src == ja else ja)]
        else:
            dirs = [(ja, jb)]
        w = G.graph["spacing"][d["family"]]
        reasons = []
        probes = []
        for x, y in dirs:
            tried: set = set()
            for _ in range(2 if d["turn"] == "lane" else 1):  # a ring's lane: either sense of travel
                probe = _probe_steps(ctx, real, x, y, d, tried)
                if probe is None:
                    break
                tried.add(probe[1][0][1])
                probes.append((x, y, probe))
            if not tried:
                reasons.append("unreachable")
        realised, seen = {}, set()
        for pi, (x, _y, (start, steps)) in enumerate(probes):
            if x not in seen:
                seen.add(x)
                realised[pi] = _probe_section(real, d, start, steps)
                first.append(realised[pi])
        plans.append((a, b, d, key, dirs, w, reasons, probes, realised))
    if r_min is not None and first:
        for rec, r in zip(first, _radius_near_many([(P, i0, min(i1, len(P) - 1)) for P, i0, i1, _ in first])):
            rec[3].append(r)
    # Pass 2: judge and price each connection in order, exactly as one loop did.
    for a, b, d, key, dirs, w, reasons, probes, realised in plans:
        good = []
        done_x: set = set()
        for pi, (x, y, (start, steps)) in enumerate(probes):
            if x in done_x:
                continue
            P, i0, i1, rad = realised[pi] if pi in realised else _probe_section(real, d, start, steps)
            sec = P[i0:i1 + 1]
            if r_min is not None:
                r = rad[0] if rad else _radius_near(P, [(i0, min(i1, len(P) - 1))])[0]
                if r < r_min * (1.0 - RADIUS_SLACK):
                    reasons.append("radius")
                    continue
            if len(sec) < 2:
                good.append((x, None))
                done_x.add(x)
                if guard:
                    damage[(key, ctx.nodes[x])] = np.zeros(3)
                continue
            fp = _section_footprint(sec, w)
            if guard:
                out = _section_outside(fp, inside, opts.boundary)
                # Every walk that used it would overspend the outside budget (what connections spend outside
                # only adds up), so no walk the budget keeps can use it: dropped before the overlay with the
                # roads, and left out of the budget's bisection. Not a lane: a walk may lay another blend.
                if opts.drop_outside and d["turn"] != "lane" and out > hopeless:
                    reasons.append("budget")
                    continue
                ov = _section_overlap(fp, sec, w, steps, tree, fps)
                if opts.max_connection_overlap is not None and ov > opts.max_connection_overlap:
                    reasons.append("overlap")
                    continue
                if opts.max_connection_outside is not None and out > opts.max_connection_outside:
                    reasons.append("outside")
                    continue
                sections.append((key, ctx.nodes[x], sec, ov, out))
            good.append((x, fp))
            done_x.add(x)
            if d["turn"] == "lane":
                k_from, k_to = _probe_offsets(ctx, real, x, y, d)
                lane_cover[(key, ctx.nodes[x])] = real.lane_cover(steps, 1, d["family"], k_from, k_to)[0]
        if not good:
            verdict[key] = reasons[0] if reasons else "unreachable"
            continue
        verdict[key] = "ok"
        for x, fp in good:
            footprint[(key, ctx.nodes[x])] = fp
        if d["turn"] == "lane" and len(good) < len(dirs):
            only_from[key] = {ctx.nodes[x] for x, _ in good}
    budget = None
    if guard:
        # the roads alone: their alignment, length and deposited area, the budget's reference
        road_pts = [real.segment(e, r[3]) for e, r in enumerate(ctx.road)]
        xy, tg, nsm = _sample_polylines(road_pts, ALIGNMENT_SPACING)  # as sample_polyline, all at once
        lens = np.array([float(np.hypot(*np.diff(q, axis=0).T).sum()) for q in road_pts])
        fld = opts.field if opts.field is not None else _RoadField(xy, tg)
        per = np.repeat(lens / np.maximum(nsm, 1), nsm)  # mm of road each sample stands for
        L0 = float(lens.sum())
        f0 = float(np.sum(np.abs(np.einsum("ij,ij->i", tg, fld.direction(xy))) * per) / L0) if L0 > 0 else 1.0
        dep = float(np.sum(shapely.area(fps))) if fps is not None and len(fps) else 0.0  # (their overlap is ~0.1 %)
        area = float(opts.boundary.area) if opts.boundary is not None else dep
        lim = [math.inf if b is None else b * ref for b, ref in
               ((opts.budget_overlap, area), (opts.budget_outside, dep), (opts.budget_alignment, L0))]
        budget = _Budget(*lim, area, dep, L0, f0, "given" if opts.field is not None else "roads")
        if sections:
            xy, tg, nsm = _sample_polylines([sec for _, _, sec, _, _ in sections], ALIGNMENT_SPACING)
            slen = np.array([float(np.hypot(*np.diff(sec, axis=0).T).sum()) for _, _, sec, _, _ in sections])
            dots = np.abs(np.einsum("ij,ij->i", tg, fld.direction(xy))) * np.repeat(slen / np.maximum(nsm, 1), nsm)
            integral = np.add.reduceat(dots, np.r_[0, np.cumsum(nsm)[:-1]]) if len(dots) else np.zeros(len(nsm))
            integral = np.where(nsm > 0, integral, 0.0)
            for (key, node, _sec, ov, out), L, A in zip(sections, slen, integral):
                damage[(key, node)] = np.array([ov, out, (f0 - (opts.budget_alignment or 0.0)) * L - A])
        lanes = _LanePricer(ctx, real, opts, fps, tree, inside, f0, fld, lane_cover)
        return _Audit(verdict, only_from, footprint, kinds, damage, budget, lanes=lanes)
    return _Audit(verdict, only_from, footprint, kinds, damage, budget)


class _LanePricer:
    """Prices a lane change as a walk builds it. A lane's blend covers the run of road on the offset it
    changes to (:meth:`_Realiser.lane_cover`), so it depends on the walk that follows: the audit prices
    the blend of its probe, and a walk that covers other road (a longer run where the blend spans the
    whole run, a shorter one, the other sense of travel round a ring) lays a different road. Such a
    lane is realised from the walk's own steps and priced like the audit's sections (overlap with the
    roads other than its own, outside ``boundary``, misalignment), once per cover."""

    def __init__(self, ctx, real, opts, fps, tree, inside, f0, fld, cover):
        self.ctx, self.real, self.opts = ctx, real, opts
        self.fps, self.tree, self.inside, self.f0, self.fld = fps, tree, inside, f0, fld
        self.cover = cover      # (connection, from node) -> road edges the audited blend covers
        self._priced: dict = {}  # (connection, from node, cover) -> (damage, footprint)

    def price(self, ctx: _Ctx, steps, si: int):
        """(damage, footprint) of the lane at step ``si`` of a walk strand's ``steps``, or None when the
        audit's price holds (the walk's blend is the audited one) or cannot be checked here."""
        _, x, y, d = steps[si]
        if si == 0 or steps[si - 1][0] != "road" or (ctx is not self.ctx and ctx.road != self.ctx.road):
            return None
        key, node = frozenset((ctx.nodes[x], ctx.nodes[y])), ctx.nodes[x]
        real = self.real
        k_from, k_to = _probe_offsets(ctx, real, x, y, d)
        cover = real.lane_cover(steps, si, d["family"], k_from, k_to)[0]
        audited = self.cover.get((key, node))
        if audited is None or cover == audited:
            return None
        memo = (key, node, cover)
        if memo not in self._priced:
            self._priced[memo] = self._realise(steps[si - 1:si + 1 + len(cover)], d)
        return self._priced[memo]

    def _realise(self, steps, d):
        from cam.metrics import ALIGNMENT_SPACING, sample_polyline

        real, opts = self.real, self.opts
        strand, _ = real.strand(steps[0][2], steps, -1, measure=False)
        sec = strand.points[len(real.segment(steps[0][1], steps[0][2])) - 1:]
        if len(sec) < 2:
            return np.zeros(3), None
        w = self.ctx.G.graph["spacing"][d["family"]]
        fp = _section_footprint(sec, w)
        ov = _section_overlap(fp, sec, w, steps, self.tree, self.fps)
        out = _section_outside(fp, self.inside, opts.boundary)
        xy, tg = sample_polyline(sec, ALIGNMENT_SPACING)
        L = float(np.hypot(*np.diff(sec, axis=0).T).sum())
        A = float(np.sum(np.abs(np.einsum("ij,ij->i", tg, self.fld.direction(xy))))) * L / max(len(xy), 1)
        return np.array([ov, out, (self.f0 - (opts.budget_alignment or 0.0)) * L - A]), fp


def _spent(walk: "_Walk", ctx: _Ctx, audit: _Audit) -> np.ndarray:
    """Damage (overlap mm², outside mm², misalignment mm) of the connections a walk uses: their own
    (see :func:`_audit_graph`; a lane priced as this walk builds it, :class:`_LanePricer`) plus the area
    their roads share with each other."""
    total = np.zeros(3)
    fps = []
    for _start, steps in walk.strands:
        for si, st in enumerate(steps):
            if st[0] == "conn":
                key = frozenset((ctx.nodes[st[1]], ctx.nodes[st[2]]))
                priced = None
                if st[3]["turn"] == "lane" and audit.lanes is not None:
                    priced = audit.lanes.price(ctx, steps, si)
                if priced is not None:
                    dm, fp = priced
                else:
                    dm = audit.damage_from(key, ctx.nodes[st[1]])
                    fp = audit.footprint_from(key, ctx.nodes[st[1]])
                if dm is not None:
                    total += dm
                if fp is not None:
                    fps.append(fp)
    if len(fps) > 1:
        arr = np.array(fps, dtype=object)
        i, j = shapely.STRtree(arr).query(arr, predicate="intersects")
        keep = i < j
        if keep.any():
            # the budget search walks many times with mostly the same connections: each pair's overlay once
            pairs = [(id(arr[a]), id(arr[b])) for a, b in zip(i[keep], j[keep])]
            new = [k for k, key in enumerate(pairs) if key not in audit.pair_overlap]
            if new:
                ii, jj = i[keep][new], j[keep][new]
                for k, area in zip(new, shapely.area(shapely.intersection(arr[ii], arr[jj]))):
                    audit.pair_overlap[pairs[k]] = area
            total[0] += float(np.sum(np.array([audit.pair_overlap[key] for key in pairs])))
    return total


def _connection_summary(G: nx.Graph, audit: "_Audit | None", walk: "_Walk", ctx: _Ctx) -> dict:
    """Per connection kind: candidates, dropped by reason, used by the walk."""
    out: dict = {}
    for a, b, d in G.edges(data=True):
        if d["kind"] != "connection":
            continue
        key = frozenset((a, b))
        kind = audit.kinds.get(key, d["turn"]) if audit is not None else _conn_kind(d, G)
        row = out.setdefault(kind, {"candidates": 0, "dropped": {}, "used": 0})
        row["candidates"] += 1
        v = audit.verdict.get(key, "ok") if audit is not None else "ok"
        if v != "ok":
            row["dropped"][v] = row["dropped"].get(v, 0) + 1
    for _start, steps in walk.strands:
        for st in steps:
            if st[0] == "conn":
                key = frozenset((ctx.nodes[st[1]], ctx.nodes[st[2]]))
                kind = audit.kinds.get(key, st[3]["turn"]) if audit is not None else _conn_kind(st[3], G)
                out.setdefault(kind, {"candidates": 0, "dropped": {}, "used": 0})["used"] += 1
    return {k: out[k] for k in sorted(out)}


def _budget_summary(audit: "_Audit | None", walk: "_Walk") -> dict | None:
    """The report's ``budget``: limits and what the walk's connections spent (see :class:`_Budget`)."""
    if audit is None or audit.budget is None:
        return None
    b = audit.budget
    spent = walk.spent if walk.spent is not None else np.zeros(3)
    out = {name: {"limit": float(lim) if math.isfinite(lim) else None, "spent": float(sp)}
           for name, lim, sp in zip(("overlap", "outside", "alignment"), b.limits(), spent)}
    out.update(reference_f=b.reference_f, road_length=b.road_length, slice_area=b.slice_area,
               deposited_area=b.deposited_area, field=b.field)
    return out
