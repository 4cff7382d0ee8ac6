"""Ordering roads into strands: the paper's pruned graph and TSP (§2.4), with turning-radius-aware turns.

Units: mm and radians throughout.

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

**Walk** (:class:`GreedyTSP`, the paper's greedy): from the current node take the cheapest edge
that leads on to unprinted road: an unprinted road (−1) whose direction continues the current one,
else a connection (0) to a node whose road continues the turn, else the shortest travel (a cut).
The paper visits each node once; we cover each road edge once instead (otherwise a ring's closing
segment, or the far side of a shared knot, would never be printed), which is the same rule on
graphs without those cases. A travel from a node that has no travel edge (pruned graph) still
goes to the nearest viable travel node; only when no viable node has road left does it fall back
to any node (counted as ``fallback_travels``).

**Turns** respect the minimum turning radius r_min. A U-turn between ends ``s`` mm apart is a
semicircle of radius s/2 when s ≥ 2·r_min. Tighter neighbours follow ``turn_policy``:
``"loop"`` (an omega: three arcs of radius r_min, bulging beyond the ends and possibly out of the
part), ``"skip"`` (each family's offsets are visited in an interleaved order whose consecutive
offsets are ≥ 2·r_min apart, so every turn is a semicircle of radius ≥ r_min; the turns of one end
then cross each other beyond the ends), ``"cut"`` (no turn: the strand ends), or ``"auto"``: every
candidate of every kind (U-turns of both kinds, lanes, bridges, joins, links) is realised and priced
— overlap with other roads, area outside the slice, misalignment — and the connections are admitted
cheapest first while the walk that uses them keeps within the layer's damage budget
(``OrderingOptions.budget_*``: overlap +3 % of the slice, outside +2 %, alignment f −0.004); r_min is
kept by every connection. (Unguarded, ``"auto"`` is the policy with the fewest strands whose turns all
respect r_min, then the smallest excursion beyond the part or beyond the ends.) Lane changes between rings of closed families are cosine-profile
blends of the two offsets, long enough that the added lateral curvature stays within r_min; the blend
covers the road that follows it in the walk, so the budget prices each lane as the walk builds it.

**Strands** are polylines sampled from the splines with chord error ≤ ``chord_tol`` (0.01 mm),
adaptively in curvature (interval subdivision until the largest sagitta is within the tolerance);
arcs are sampled analytically.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, replace

import networkx as nx
import numpy as np
import shapely

from cam.strands import FIBER, Strand
from geometry.bezier import eval_at
from geometry.families import FamilySet

__all__ = [
    "POLICIES",
    "OrderingOptions",
    "TurnInfo",
    "OrderingReport",
    "build_graph",
    "offset_pieces",
    "graph_edge_counts",
    "skip_sequences",
    "OrderingStrategy",
    "GreedyTSP",
    "ImprovedTSP",
    "STRATEGIES",
    "order_layer",
    "sample_adaptive",
    "discrete_turning_radii",
    "strand_travel",
    "rotate_starts",
    "can_continue",
    "ContinuationReport",
    "link_layers",
]

#: Turn policies for neighbouring offsets closer than 2·r_min.
POLICIES = ("auto", "loop", "skip", "cut")
#: Alignment f (paper eq. 5) a layer's connections may give up for fewer fiber cuts, by default. Measured on
#: the MBB half-beam, default ``loops,field`` plan (README, "Alignment budget"): 0.01 gave f 0.978, 0.004
#: gives f 0.981 with about as many fiber strands and 3 % less fiber. 0 would give f 0.984 on the MBB but
#: no lane changes: concentric rings would no longer spiral into one strand (tests/test_ordering.py).
DEFAULT_ALIGNMENT_BUDGET = 0.004
#: Relative slack on r_min when deciding whether a turn is tight (numerical, 1 %).
RADIUS_SLACK = 0.01
#: A road may continue another through a node only if their directions differ by less than 60°.
_COS_CONTINUE = 0.5
#: Travel graphs with more travel nodes than this keep travel edges as counts only (memory).
MAX_MATERIALIZED_TRAVEL_NODES = 400
_MERGE_TOL = 1e-6  # mm: linked knots' offsets closer than this are one node
_EPS = 1e-12


# ---------------------------------------------------------------------------------------------
# options and reports


@dataclass
class OrderingOptions:
    """How a layer is ordered. Lengths mm.

    Attributes:
        r_min: minimum turning radius of the fiber, mm; ``None`` leaves turns unconstrained (the
            paper's plain ordering: every U-turn is a semicircle between neighbouring offsets).
        turn_policy: ``"auto"``, ``"loop"``, ``"skip"`` or ``"cut"`` for neighbours closer than
            2·r_min (see the module docstring).
        pruned: use the paper's pruned travel nodes (``False``: every node is a travel node).
        chord_tol: largest distance between the sampled polyline and the spline/arc, mm.
        boundary: optional shapely (Multi)Polygon of the slice; turns are reported with their
            distance outside it and ``"auto"`` prefers the policy that leaves it least.
        start_point: where the nozzle is before the layer (the walk starts at the viable node
            nearest to it); default the lower-left corner of the nodes' bounding box.
        compare_unpruned: also order the unpruned graph and put its result in the report.
        max_starts: :class:`ImprovedTSP` tries at most this many start nodes.
        kind: strand kind to emit, ``"fiber"`` or ``"plastic"``.
        use_spans: families with ``tags["spans"]`` (kept pieces from :mod:`cam.seeding`) are printed
            only along their pieces (``False``: whole offsets, as for families without spans).
        stagger: largest along-road offset, mm, between two piece ends joined by a U-turn (the shorter
            piece is prolonged straight by up to this much); default 1.5·w of the family.
        bridge_length: longest stretch of offset, mm, a piece may be prolonged to reach a knot it shares
            with another family (a *bridge* into that family); default 6·w of the family.
        join_gap: longest gap, mm, between consecutive pieces of one offset that a *join* prints over
            (the offset itself is printed across the gap); default 2·w.
        link_length: longest *link*, mm: a smooth cubic from a piece end to the start of another
            piece (any family) that it meets nearly head-on; default 2·r_min (4·w without r_min).
        guard: audit every candidate connection before the walk and spend the layer's damage budget
            (``budget_*``) on them: each connection is priced by what its own road adds (overlap with
            other roads and with itself, area outside ``boundary``, misalignment), connections are
            admitted cheapest first and the walk keeps the most that fit the budget together (their
            roads' overlap with each other included); every connection also keeps r_min (−1 %).
            Default (``None``): on for ``"auto"``, off for an explicit policy, whose radius rule is
            still audited.
        max_connection_overlap: optional cap, mm², on the area one connection may share with roads
            other than the two it joins (and with itself); a connection above it is dropped whatever
            the budget. Default ``None``: no cap, the budget alone decides.
        max_connection_outside: optional cap, mm², on one connection's road outside ``boundary``.
        budget_overlap: with ``guard``, the overlap the connections may add to the layer, as a fraction
            of the slice area (``boundary``; without it, of the roads' own area) — the figure
            :func:`cam.metrics.coverage` reports, roads of width w; default 0.03; ``None``: unlimited.
        budget_outside: with ``guard``, the share of the deposited area the connections may add
            outside ``boundary`` (:func:`cam.metrics.coverage`'s ``outside``); default 0.02.
        budget_alignment: with ``guard``, how much the connections may lower the alignment f (paper
            eq. 5, :func:`cam.metrics.alignment`) of the roads; default :data:`DEFAULT_ALIGNMENT_BUDGET`
            (0.004). A U-turn is about (1 − 2/π)·π·r ≈ 1.1·r mm of misalignment, so 0.004 allows roughly
            one per 275·r mm of road:
            on short serpentines ``None`` (or ``guard=False``) keeps the paper's turns.
        field: orientation field (``direction(xy) -> (N, 2)``) the alignment budget is measured in;
            default ``None``: the direction of the nearest road (the roads follow the field).
    """

    r_min: float | None = None
    turn_policy: str = "auto"
    pruned: bool = True
    chord_tol: float = 0.01
    boundary: object | None = None
    start_point: tuple[float, float] | None = None
    compare_unpruned: bool = True
    max_starts: int = 64
    kind: str = FIBER
    use_spans: bool = True
    stagger: float | None = None
    bridge_length: float | None = None
    join_gap: float | None = None
    link_length: float | None = None
    guard: bool | None = None
    max_connection_overlap: float | None = None
    max_connection_outside: float | None = None
    budget_overlap: float | None = 0.03
    budget_outside: float | None = 0.02
    budget_alignment: float | None = DEFAULT_ALIGNMENT_BUDGET
    field: object | None = None

    def __post_init__(self) -> None:
        if self.turn_policy not in POLICIES:
            raise ValueError(f"turn_policy must be one of {POLICIES}, not {self.turn_policy!r}")
        if self.r_min is not None and not self.r_min > 0:
            raise ValueError(f"r_min must be > 0 mm, not {self.r_min}")
        if not self.chord_tol > 0:
            raise ValueError(f"chord_tol must be > 0 mm, not {self.chord_tol}")
        for name in ("budget_overlap", "budget_outside", "budget_alignment"):
            if getattr(self, name) is not None and not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, not {getattr(self, name)}")


@dataclass
class TurnInfo:
    """One passage from an offset to another inside a strand.

    Attributes:
        kind: ``"semicircle"``, ``"omega"`` (loop) or ``"lane"`` (lane change, same direction).
        family: family id; offsets: (from k, to k).
        radius: smallest turning radius of the turn, mm (analytic for arcs; for lanes and sampled
            connections the metrics' windowed estimate, :func:`cam.metrics.turning_radii`).
        reach: how far the turn extends beyond the offsets' end along the road direction, mm
            (0 for lane changes).
        outside: largest distance of the turn's samples outside ``OrderingOptions.boundary``, mm
            (``None`` without a boundary).
        strand: index of the strand in the layer; point: index of the turn's first point.
    """

    kind: str
    family: str
    offsets: tuple[int, int]
    radius: float
    reach: float
    outside: float | None
    strand: int = -1
    point: int = -1


@dataclass
class OrderingReport:
    """Figures of one ordered layer (lengths mm).

    ``strands`` counts continuous depositions, so a layer needs ``strands`` fiber cuts when no strand
    continues into the next layer (the last cut of the layer included): strands = cuts between
    strands + 1. ``edges`` / ``edges_unpruned`` count graph edges by kind. ``connections`` tells per
    connection kind (``semicircle``, ``omega``, ``skip``, ``lane``, ``bridge``, ``join``, ``link``)
    how many the graph offered (``candidates``), why the audit dropped the others (``dropped``:
    ``radius``, ``unreachable``, ``budget`` — priced out of the layer's damage budget —, and
    ``overlap``/``outside`` under the optional per-connection caps) and how many strands use
    (``used``: each saves at most one cut); ``guarded`` whether the budget was spent. ``budget`` (guarded
    only) gives per budget (``overlap`` and ``outside`` mm², ``alignment`` mm of misalignment, see
    :class:`OrderingOptions`) the ``limit`` and what the used connections ``spent``, and the roads' own
    ``reference_f``, ``road_length`` mm, ``slice_area`` and ``deposited_area`` mm², and which ``field``.
    """

    strategy: str
    policy: str
    strands: int
    travel_length: float
    extruded_length: float
    min_radius: float
    edges: dict
    turns: list[TurnInfo] = field(default_factory=list)
    fallback_travels: int = 0
    policies_tried: dict = field(default_factory=dict)
    edges_unpruned: dict | None = None
    unpruned_strands: int | None = None
    unpruned_travel_length: float | None = None
    guarded: bool = False
    connections: dict = field(default_factory=dict)
    budget: dict | None = None

    @property
    def cuts(self) -> int:
        """Cuts between strands within the layer (strands − 1, 0 for an empty layer)."""
        return max(self.strands - 1, 0)

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("strategy", "policy", "strands", "travel_length",
                                           "extruded_length", "min_radius", "edges", "fallback_travels",
                                           "policies_tried", "edges_unpruned", "unpruned_strands",
                                           "unpruned_travel_length", "guarded", "connections", "budget")}
        d["cuts"] = self.cuts
        d["turns"] = {
            "count": len(self.turns),
            "by_kind": {k: sum(t.kind == k for t in self.turns) for k in sorted({t.kind for t in self.turns})},
            "min_radius": min((t.radius for t in self.turns), default=math.inf),
            "max_reach": max((t.reach for t in self.turns), default=0.0),
            "max_outside": max((t.outside for t in self.turns if t.outside is not None), default=None),
        }
        # A layer of straight roads, or one without turns, has radii of inf and budgets without a limit:
        # null in the report (JSON has no inf; writing the report failed on such a layer, issue #18).
        from cam.outputs import finite_or_none

        return finite_or_none(d)


# ---------------------------------------------------------------------------------------------
# sampling and radii


_QUARTERS = np.array([0.25, 0.5, 0.75])
_START_PARAMS: dict = {}  # (u0, u1, n0) -> read-only np.linspace(u0, u1, n0 + 1)


def sample_adaptive(f, u0: float, u1: float, tol: float, n0: int = 8, max_rounds: int = 24):
    """Sample a planar curve ``f(u) -> (n, 2)`` mm on [u0, u1] until every chord is within ``tol`` mm.

    Intervals whose curve points at 1/4, 1/2 and 3/4 stray more than ``tol`` from the chord are
    halved, all at once per round (vectorised), so samples gather where the curvature is high.
    Returns (points (M, 2) mm, parameters (M,)), both ends included.
    """
    # Called tens of thousands of times on a few dozen points (every road and lane blend the audit
    # realises), so the fixed costs are trimmed: the start parameters are built once per (u0, u1, n0)
    # and the halving inserts by mask; every float is the one np.linspace / np.diff / np.insert gives.
    key = (u0, u1, n0)
    u = _START_PARAMS.get(key)
    if u is None:
        u = np.linspace(u0, u1, n0 + 1)
        u.setflags(write=False)
        if len(_START_PARAMS) < 256:
            _START_PARAMS[key] = u
    p = np.asarray(f(u), dtype=float)
    fr = _QUARTERS
    for _ in range(max_rounds):
        du = u[1:] - u[:-1]
        uq = (u[:-1, None] + du[:, None] * fr[None, :]).ravel()
        pq = np.asarray(f(uq), dtype=float).reshape(-1, 3, 2)
        a, b = p[:-1], p[1:]
        d = b - a
        ln = np.hypot(d[:, 0], d[:, 1])
        rel = pq - a[:, None, :]
        cross = np.abs(d[:, None, 0] * rel[..., 1] - d[:, None, 1] * rel[..., 0])
        dist = np.where(ln[:, None] > _EPS, cross / np.maximum(ln[:, None], _EPS),
                        np.hypot(rel[..., 0], rel[..., 1]))
        bad = dist.max(axis=1) > tol
        if not bad.any():
            break
        idx = np.flatnonzero(bad)
        # np.insert(u, idx + 1, mid): the midpoints land after their interval's start, shifted by the
        # midpoints inserted before them
        at = idx + 1 + np.arange(len(idx))
        old = np.ones(len(u) + len(idx), dtype=bool)
        old[at] = False
        u2 = np.empty(len(old))
        u2[old], u2[at] = u, uq[3 * idx + 1]
        p2 = np.empty((len(old), 2))
        p2[old], p2[at] = p, pq[idx, 1]
        u, p = u2, p2
    return p, u


def discrete_turning_radii(points, closed: bool = False) -> np.ndarray:
    """Radius (mm) of the circle through each vertex and its two neighbours, (M,) or (M-2,) values.

    The polyline's consecutive duplicate points are dropped first. Collinear triples give ``inf``.
    For a closed polyline every vertex is measured (wrapping); for an open one the interior ones.
    This is the turning radius a nozzle following the samples makes, so it catches kinks too.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) > 1:
        keep = np.r_[True, np.hypot(*np.diff(p, axis=0).T) > 1e-9]
        p = p[keep]
    if closed and len(p) > 2:
        if np.hypot(*(p[-1] - p[0])) <= 1e-9:
            p = p[:-1]
        a, b, c = np.roll(p, 1, axis=0), p, np.roll(p, -1, axis=0)
    else:
        if len(p) < 3:
            return np.full(0, np.inf)
        a, b, c = p[:-2], p[1:-1], p[2:]
    ab = np.hypot(*(b - a).T)
    bc = np.hypot(*(c - b).T)
    ca = np.hypot(*(a - c).T)
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ab * bc * ca / (2.0 * cross)
    r[~np.isfinite(r) | (cross <= 1e-14 * np.maximum(ab * bc, _EPS))] = np.inf
    return r


def strand_travel(strands) -> float:
    """Sum of straight travel moves between consecutive strands, mm (end of one to start of the next)."""
    if len(strands) < 2:
        return 0.0
    e = np.array([s.end for s in strands[:-1]])
    s = np.array([t.start for t in strands[1:]])
    return float(np.hypot(*(s - e).T).sum())


def _arc_points(center, radius, a0, a1, tol):
    """Points on a circular arc from angle a0 to a1 (radians, signed sweep), excluding the start."""
    sweep = a1 - a0
    step = 2.0 * math.acos(max(-1.0, 1.0 - tol / radius)) if radius > tol else math.pi / 2
    n = max(2, int(math.ceil(abs(sweep) / max(step, 1e-6))))
    a = a0 + sweep * np.arange(1, n + 1) / n
    return np.asarray(center) + radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def _staggered_uturn(e0, e1, v, r_min, loop: bool, tol: float):
    """U-turn from e0 (arriving along unit v) to e1 (leaving along -v) when e1 is not level with e0:
    the end that lies behind is prolonged straight (along v) to the other's level, then :func:`_uturn`.
    Returns (points excluding e0, kind, radius)."""
    e0, e1, v = np.asarray(e0, float), np.asarray(e1, float), np.asarray(v, float)
    delta = float((e1 - e0) @ v)
    if abs(delta) <= 1e-6:
        return _uturn(e0, e1, v, r_min, loop, tol)
    front = max(delta, 0.0)
    a = e0 + front * v
    b = e1 + (front - delta) * v
    pts, kind, rad = _uturn(a, b, v, r_min, loop, tol)
    parts = [a[None, :]] if front > 1e-9 else []
    parts.append(pts)
    if front - delta > 1e-9:
        parts.append(e1[None, :])
    return np.vstack(parts), kind, rad


def _uturn(e0, e1, v, r_min, loop: bool, tol: float):
    """U-turn from end e0 (arriving along unit v) to end e1 (leaving along -v).

    A semicircle on the chord e0–e1 when it is at least 2·r_min (or no r_min / no loop); otherwise,
    with ``loop``, an omega of three arcs of radius r_min. Returns (points excluding e0, kind, radius).
    """
    e0, e1, v = np.asarray(e0, float), np.asarray(e1, float), np.asarray(v, float)
    chord = e1 - e0
    s = float(np.hypot(*chord))
    uy = chord / s if s > _EPS else np.array([-v[1], v[0]])
    # the semicircle's side is along v; make (v, uy) orthonormal in case v is not exactly normal
    vx = v - uy * float(v @ uy)
    vx /= max(float(np.hypot(*vx)), _EPS)
    if r_min is None or not loop or s >= 2.0 * r_min * (1.0 - RADIUS_SLACK):
        rho = s / 2.0
        c = e0 + chord / 2.0
        phi = np.arange(1, 1 + max(2, int(math.ceil(math.pi / (2.0 * math.acos(max(-1.0, 1.0 - tol / max(rho, tol))))))))
        phi = math.pi * phi / phi[-1]
        pts = c + rho * (-uy[None, :] * np.cos(phi)[:, None] + vx[None, :] * np.sin(phi)[:, None])
        pts[-1] = e1
        return pts, "semicircle", rho
    r = float(r_min)

    def world(q):
        q = np.atleast_2d(q)
        return e0 + q[:, :1] * vx + q[:, 1:2] * uy

    # local frame: x along v, y toward e1; arcs: right turn around C1, left around C2, right around C3
    c1 = np.array([0.0, -r])
    c3 = np.array([0.0, s + r])
    c2 = np.array([math.sqrt(max(4 * r * r - (r + s / 2.0) ** 2, 0.0)), s / 2.0])
    t1 = 0.5 * (c1 + c2)
    t2 = 0.5 * (c2 + c3)
    ang = lambda c, p: math.atan2(p[1] - c[1], p[0] - c[0])  # noqa: E731
    a10, a11 = math.pi / 2, ang(c1, t1)
    if a11 > a10:
        a11 -= 2 * math.pi  # clockwise
    a20, a21 = ang(c2, t1), ang(c2, t2)
    while a21 <= a20:
        a21 += 2 * math.pi  # counter-clockwise
    a30, a31 = ang(c3, t2), -math.pi / 2
    while a31 >= a30:
        a31 -= 2 * math.pi  # clockwise
    loc = np.vstack([_arc_points(c1, r, a10, a11, tol), _arc_points(c2, r, a20, a21, tol),
                     _arc_points(c3, r, a30, a31, tol)])
    pts = world(loc)
    pts[-1] = e1
    return pts, "omega", r


# ---------------------------------------------------------------------------------------------
# the graph


def _tight(gap: float, r_min: float | None) -> bool:
    return r_min is not None and gap < 2.0 * r_min * (1.0 - RADIUS_SLACK)


def skip_sequences(positions, min_gap: float, node_budget: int = 20000) -> list[list[int]]:
    """Order offsets so consecutive ones are at least ``min_gap`` mm apart, visiting all.

    ``positions`` are the offsets' signed distances (mm). Returns index sequences covering every
    offset once: one sequence when a Hamiltonian path exists (depth-first search, fewest onward
    choices first, then the smallest gap — compact turns), else a greedy cover whose every extra
    sequence costs a cut. Deterministic.
    """
    pos = np.asarray(positions, dtype=float)
    n = len(pos)
    if n == 0:
        return []
    ok = np.abs(pos[:, None] - pos[None, :]) >= min_gap * (1.0 - 1e-9)
    gap = np.abs(pos[:, None] - pos[None, :])
    order = np.argsort(pos, kind="stable")
    budget = [node_budget]

    def dfs(path, used):
        if len(path) == n:
            return path
        if budget[0] <= 0:
            return None
        budget[0] -= 1
        last = path[-1]
        cand = [j for j in np.flatnonzero(ok[last] & ~used)]
        cand.sort(key=lambda j: (int((ok[j] & ~used).sum()), gap[last, j], j))
        for j in cand:
            used[j] = True
            path.append(int(j))
            res = dfs(path, used)
            if res is not None:
                return res
            path.pop()
            used[j] = False
        return None

    for start in list(order[:1]) + list(order[-1:]) + list(order[1:-1]):
        used = np.zeros(n, bool)
        used[start] = True
        res = dfs([int(start)], used)
        if res is not None:
            return [res]
        if budget[0] <= 0:
            break
    used = np.zeros(n, bool)
    out = []
    for start in order:
        if used[start]:
            continue
        seq = [int(start)]
        used[start] = True
        while True:
            cand = np.flatnonzero(ok[seq[-1]] & ~used)
            if not cand.size:
                break
            j = int(cand[np.argmin(gap[seq[-1], cand] + 1e-9 * cand)])
            seq.append(j)
            used[j] = True
        out.append(seq)
    return out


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


def graph_edge_counts(G: nx.Graph) -> dict:
    """Edges by kind (road, connection, travel) and in total, plus node and travel-node counts."""
    return dict(G.graph["edge_counts"])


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


class _CachedSpline:
    """A Spline's ``evaluate`` and ``tangents`` with its control points and knot tangents computed once
    (``Spline.evaluate`` rebuilds the control points on every call): the same computation, so the same
    numbers bit for bit."""

    def __init__(self, sp):
        self._sp, self._cp, self._tan = sp, sp.control_points(), sp.tangents()

    def evaluate(self, u, deriv: int = 0) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        seg, t = self._sp._split_param(u.ravel())
        return eval_at(self._cp, seg, t, deriv).reshape(u.shape + (2,))

    def tangents(self) -> np.ndarray:
        return self._tan


def _has_spans(fam, use_spans: bool) -> bool:
    return bool(use_spans) and isinstance(fam.tags, dict) and fam.tags.get("spans") is not None


def _ukey(fi: int, k: int, u: float, S: int, closed: bool):
    """Node key of parameter u on offset k: the knot index when u is a knot, else u itself (float)."""
    if closed:
        u = u % S
    r = round(u)
    if abs(u - r) < 1e-7:
        return (fi, int(k), int(r) % S if closed else int(r))
    return (fi, int(k), float(u))


def _unit(v):
    v = np.asarray(v, float)
    n = np.hypot(v[..., 0], v[..., 1])
    return v / np.maximum(n, _EPS)[..., None]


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
        smax = 1.5 * w if stagger is None else float(stagger)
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
            blen = 6.0 * fam.spacing if bridge_length is None else float(bridge_length)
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
        gmax = 2.0 * fam.spacing if join_gap is None else float(join_gap)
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
        lmax = (2.0 * r_min if r_min is not None else 4.0 * max(f.spacing for f in fs.families)) \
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


def _uturn_steps(w: float, r_min: float | None, policy: str | None, max_dk: int) -> set:
    """Offset-index steps a U-turn between piece ends may make under ``policy``."""
    if not _tight(w, r_min):
        return {1}
    if policy == "cut":
        return set()
    if policy in ("skip", "auto"):
        m = int(math.ceil(2.0 * r_min * (1.0 - RADIUS_SLACK) / w - 1e-9))
        return set(range(m, min(max_dk, 2 * m + 1) + 1)) | ({1} if policy == "auto" else set())
    return {1}


def _same_piece(pcs, ua: float, ub: float) -> bool:
    """Whether root parameters ua and ub are the two ends of one piece in ``pcs``."""
    lo, hi = min(ua, ub), max(ua, ub)
    return any(abs(a - lo) < 1e-9 and abs(b - hi) < 1e-9 for a, b in pcs)


def _cubic(cp, t):
    """Points (n, 2) of the cubic Bézier with control points ``cp`` (4, 2) at parameters t."""
    t = np.asarray(t, float)[:, None]
    m = 1.0 - t
    return m ** 3 * cp[0] + 3 * m * m * t * cp[1] + 3 * m * t * t * cp[2] + t ** 3 * cp[3]


# ---------------------------------------------------------------------------------------------
# the walk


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


# ---------------------------------------------------------------------------------------------
# geometry of a walk


def _lane_length(span: float, r_min: float | None, kappa: float) -> float | None:
    """Arc length (mm) of a cosine lane change by ``span`` mm keeping radius ≥ r_min on a road of
    curvature up to ``kappa`` (1/mm): lateral curvature span·π²/(2L²) ≤ 0.75·(1/r_min − κ) (the margin
    keeps the windowed radius of :func:`cam.metrics.turning_radii` within r_min too)."""
    r = r_min if r_min is not None else max(span, 1e-3)
    room = 1.0 / r - kappa
    if room <= 0.0:
        return None
    return math.sqrt(span * math.pi ** 2 / 2.0 / (0.75 * room))


def _outside(points: np.ndarray, boundary) -> float | None:
    if boundary is None or not len(points):
        return None
    pts = shapely.points(points)
    d = shapely.distance(pts, boundary)
    inside = shapely.covers(boundary, pts)
    return float(np.max(np.where(inside, 0.0, d)))


class _Curve:
    """Adapter giving a cached position function the ``evaluate(u)`` of a Spline."""

    def __init__(self, f):
        self.evaluate = f


class _Realiser:
    def __init__(self, ctx: _Ctx, opts: OrderingOptions):
        self.ctx, self.opts = ctx, opts
        self.r_min = ctx.G.graph["r_min"] if ctx.G.graph["r_min"] is not None else opts.r_min
        self.loop = ctx.G.graph["turn_policy"] in ("loop", "auto", None) and opts.r_min is not None
        self._kappa: dict = {}
        self._seglen: dict = {}
        self._curves: dict = {}
        self._segs: dict = {}
        self._at: dict = {}   # (road, forwards, offset, parameter bytes) -> points (see _road_at)
        self._arc: dict = {}  # (road, forwards[, parameter bytes]) -> arc lengths (see _blend_arc)

    def kappa(self, key) -> float:
        if key not in self._kappa:
            k = np.abs(self.ctx.offsets[key].segment_curvatures(16))
            self._kappa[key] = float(np.nanmax(k)) if k.size else 0.0
        return self._kappa[key]

    def seglen(self, key) -> np.ndarray:
        if key not in self._seglen:
            self._seglen[key] = self.ctx.offsets[key].segment_lengths()
        return self._seglen[key]

    def curve(self, key):
        """Position function u -> (n, 2) mm of offset ``key`` with its control points cached."""
        if key not in self._curves:
            sp = self.ctx.offsets[key]
            cp = sp.control_points()

            def f(u, sp=sp, cp=cp):
                seg, t = sp._split_param(np.asarray(u, float).ravel())
                return eval_at(cp, seg, t)

            self._curves[key] = f
        return self._curves[key]

    def _road_at(self, e, fwd: bool, t: np.ndarray, k=None) -> np.ndarray:
        """Points (n, 2) mm of offset ``k`` (default: road ``e``'s own) at road ``e``'s local parameters
        ``t`` (n,) in [0, 1], walked forwards or backwards; memoised by ``t``'s bytes, read-only.

        The audit realises every lane as a blend over the roads it covers, and :func:`sample_adaptive`
        starts every one of them at the same parameters, so the same evaluations come back again and
        again; memoised, they are the very floats the evaluation gives (same array in, same array out)."""
        fi, k_own, _s, _ja, _jb, ua, ub = self.ctx.road[e][:7]
        k = k_own if k is None else k
        memo = (e, fwd, k, t.tobytes())
        pts = self._at.get(memo)
        if pts is None:
            du = ub - ua
            pts = self.curve((fi, k))(ua + du * t if fwd else ub - du * t)
            pts.setflags(write=False)
            self._at[memo] = pts
        return pts

    def _road_arc(self, e, fwd: bool) -> tuple[np.ndarray, np.ndarray]:
        """(65 evenly spaced local parameters, arc length (mm) along road ``e`` walked ``fwd`` or not at
        each): the lane blend's measure of how far along the road it is; cached."""
        base = self._arc.get((e, fwd))
        if base is None:
            tt = np.linspace(0.0, 1.0, 65)
            q = self._road_at(e, fwd, tt)
            base = self._arc[(e, fwd)] = (tt, np.r_[0.0, np.cumsum(np.hypot(*np.diff(q, axis=0).T))])
        return base

    def _blend_arc(self, e, fwd: bool, t: np.ndarray) -> np.ndarray:
        """:meth:`_road_arc` interpolated at local parameters ``t`` (n,), mm; memoised like
        :meth:`_road_at`."""
        memo = (e, fwd, t.tobytes())
        s = self._arc.get(memo)
        if s is None:
            s = np.interp(t, *self._road_arc(e, fwd))
            s.setflags(write=False)
            self._arc[memo] = s
        return s

    def segment(self, e, frm, blend=None):
        """Points of road ``e`` walked from node ``frm`` (first point included)."""
        fwd = frm == self.ctx.road[e][3]
        tol = self.opts.chord_tol
        if blend is None:
            key = (e, fwd)
            if key not in self._segs:
                pts, _ = sample_adaptive(lambda t: self._road_at(e, fwd, t), 0.0, 1.0, tol)
                self._segs[key] = pts
            return self._segs[key]
        k_src = blend["from"]
        s0, L = blend["done"], blend["length"]

        def f(t):
            t = np.asarray(t, float)
            sig = np.clip((s0 + self._blend_arc(e, fwd, t)) / L, 0.0, 1.0)
            sig = 0.5 * (1.0 - np.cos(math.pi * sig))
            a, b = self._road_at(e, fwd, t, k_src), self._road_at(e, fwd, t)
            return a + sig[:, None] * (b - a)

        pts, _ = sample_adaptive(f, 0.0, 1.0, tol)
        blend["done"] += float(self._road_arc(e, fwd)[1][-1])
        return pts

    def strand(self, start, steps, index, measure: bool = True):
        """Strand ``index`` of a walk: (Strand, its TurnInfo list); ``measure=False`` leaves the turns
        unmeasured (sampled connections' radii inf, every ``outside`` None), for callers that judge the
        points themselves and drop the turns (the audit's trial strands)."""
        ctx = self.ctx
        chunks = [ctx.pos[start][None, :]]
        n_pts = 1
        conns: list[int] = []
        turns: list[TurnInfo] = []
        blend = None
        fams = self.ctx.fs.families
        used: list = []
        # (turn, first, last raw point index) of sampled connections, measured once the strand is whole
        sampled: list[tuple[TurnInfo, int, int]] = []
        boundary = self.opts.boundary if measure else None  # None: _outside gives None at no cost
        for si, st in enumerate(steps):
            if st[0] == "road":
                _, e, frm, to = st
                fi, k = ctx.road[e][:2]
                if (fi, k) not in used:
                    used.append((fi, k))
                b = blend if (blend is not None and blend["family"] == fi and blend["to"] == k) else None
                pts = self.segment(e, frm, b)
                if b is not None:
                    b["points"].append(pts)
                    if b["done"] >= b["length"] - 1e-9:
                        self._finish_lane(b, turns, sampled, boundary)
                        blend = None
                elif blend is not None:
                    self._finish_lane(blend, turns, sampled, boundary)
                    blend = None
                chunks.append(pts[1:])
                n_pts += len(pts) - 1
                continue
            _, frm, to, d = st
            conns.append(n_pts - 1)
            fi = d["family"]
            k_from, k_to = d["offsets"] if self._on(frm, fi, d["offsets"][0]) else d["offsets"][::-1]
            if "ends" in d:
                k_from, k_to = d["ends"][ctx.nodes[frm]], d["ends"][ctx.nodes[to]]
            if "bridge" in d:
                br = d["bridge"]
                fwd = ctx.nodes[frm] == br["from"]
                if "points" in br:
                    pts = br["points"] if fwd else br["points"][::-1]
                    pts = pts[1:].copy()
                else:
                    ua, ub = (br["ua"], br["ub"]) if fwd else (br["ub"], br["ua"])
                    S = fams[br["family"]].root.n_segments
                    f = self.curve((br["family"], br["offset"]))
                    if fams[br["family"]].closed:
                        f = (lambda u, g=f, S=S: g(np.mod(u, S)))
                    pts, _ = sample_adaptive(f, ua, ub, self.opts.chord_tol)
                    pts = pts[1:]
                pts[-1] = ctx.pos[to]
                turns.append(TurnInfo(d["turn"], fams[fi].id, (k_from, k_to), math.inf,
                                      0.0, _outside(pts, boundary), index, n_pts - 1))
                sampled.append((turns[-1], n_pts - 1, n_pts - 1 + len(pts)))
                chunks.append(pts)
                n_pts += len(pts)
            elif d["turn"] == "uturn":
                prev = np.vstack(chunks[-2:]) if len(chunks) > 1 else chunks[-1]
                e0 = prev[-1]
                v = self._arrival(steps, si)
                pts, kind, rad = _staggered_uturn(e0, ctx.pos[to], v, self.r_min, self.loop, self.opts.chord_tol)
                reach = float(np.max((pts - e0) @ v))
                turns.append(TurnInfo(kind, fams[fi].id, (k_from, k_to), rad, max(reach, 0.0),
                                      _outside(pts, boundary), index, n_pts - 1))
                chunks.append(pts)
                n_pts += len(pts)
            else:
                L = self.lane_cover(steps, si, fi, k_from, k_to)[1]
                blend = {"family": fi, "from": k_from, "to": k_to, "length": max(L, 1e-6), "done": 0.0,
                         "points": [], "start": n_pts - 1, "strand": index, "fid": fams[fi].id}
        if blend is not None:
            self._finish_lane(blend, turns, sampled, boundary)
        pts = np.vstack(chunks)
        keep = np.concatenate(([True], np.hypot(*np.diff(pts, axis=0).T) > 1e-9))
        # connection indices refer to kept points
        remap = np.cumsum(keep) - 1
        pts = pts[keep]
        conns = [int(remap[c]) for c in conns]
        for t in turns:
            t.point = int(remap[min(t.point, len(remap) - 1)])
        if sampled and measure:
            _measure_sampled_turns(pts, [(t, int(remap[min(a, len(remap) - 1)]), int(remap[min(b, len(remap) - 1)]))
                                         for t, a, b in sampled])
        closed = (not conns and len(used) == 1 and len(pts) > 2 and steps[-1][3] == start
                  and ctx.offsets[used[0]].closed
                  and len(steps) == ctx.offsets[used[0]].n_segments)
        if closed:
            pts = pts[:-1]
        src = "; ".join(f"{fams[fi].id} k={k}" for fi, k in used)
        return Strand(pts, kind=self.opts.kind, closed=bool(closed), connections=conns, source=src), turns

    def _on(self, j, fi, k) -> bool:
        return any(m[0] == fi and m[1] == k for m in self.ctx.G.nodes[self.ctx.nodes[j]]["members"])

    def _arrival(self, steps, si) -> np.ndarray:
        """Unit arrival direction of the road step before step ``si``."""
        _, e, frm, to = steps[si - 1]
        for e2, other, leave, arrive in self.ctx.node_roads[frm]:
            if e2 == e:
                return arrive / max(float(np.hypot(*arrive)), _EPS)
        raise AssertionError("road step not found")

    def lane_cover(self, steps, si, fi, k_from, k_to) -> tuple[tuple, float]:
        """The lane change at step ``si`` of ``steps`` (family ``fi``, offset k_from -> k_to) as
        :meth:`strand` builds it: (the road edges its blend covers, the blend's length, mm). The blend is
        :func:`_lane_length` long, cut to the run of road on k_to that follows; where that length does not
        exist (the offsets bend tighter than r_min somewhere) it spans the whole run. The blend, hence
        its damage, depends on these two alone, so the audit's price of a lane holds for a walk whose
        cover is the one audited (:func:`_spent`)."""
        key_to = (fi, k_to)
        kap = max(self.kappa(key_to), self.kappa((fi, k_from)))
        need = _lane_length(steps[si][3]["span"], self.r_min, kap)
        avail, cover = 0.0, []  # the run's length, and the roads the blend reaches into
        for st in steps[si + 1:]:
            if st[0] != "road" or self.ctx.road[st[1]][:2] != key_to:
                break
            if need is None or avail < need:  # road past the blend's end is printed plainly
                cover.append(st[1])
            avail += float(self.ctx.road[st[1]][7])
        return tuple(cover), (avail if need is None else min(need, avail))

    def _finish_lane(self, b, turns, sampled, boundary):
        pts = np.vstack(b["points"]) if b["points"] and boundary is not None else np.zeros((0, 2))
        turns.append(TurnInfo("lane", b["fid"], (b["from"], b["to"]), math.inf,
                              0.0, _outside(pts, boundary), b["strand"], b["start"]))
        sampled.append((turns[-1], b["start"], b["start"] + sum(max(len(p) - 1, 0) for p in b["points"])))

    def run(self, walk: _Walk):
        strands, turns = [], []
        for i, (start, steps) in enumerate(walk.strands):
            s, t = self.strand(start, steps, i)
            strands.append(s)
            turns.extend(t)
        return strands, turns


# ---------------------------------------------------------------------------------------------
# connection audit (guard)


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
    from cam.metrics import ALIGNMENT_SPACING, sample_polyline

    verdict, only_from, footprint, kinds, damage, lane_cover = {}, {}, {}, {}, {}, {}
    r_min = real.r_min
    fps = tree = inside = None
    sections = []  # (key, from node, section points, overlap, outside)
    if guard:
        fps, tree = _road_footprints(ctx, real)
        if opts.boundary is not None:
            # a prepared copy (the caller's boundary is left as it is) to skip the difference for footprints
            # strictly inside it: they have no area outside, exactly 0
            inside = shapely.from_wkb(shapely.to_wkb(opts.boundary))
            shapely.prepare(inside)
    conns = [(a, b, d) for a, b, d in G.edges(data=True) if d["kind"] == "connection"]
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
        reasons, good = [], []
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
        done_x: set = set()
        for x, y, (start, steps) in probes:
            if x in done_x:
                continue
            strand, _ = real.strand(start, steps, -1, measure=False)  # radius judged below, on the points
            P = strand.points
            n_in = len(real.segment(steps[0][1], steps[0][2]))
            i0 = n_in - 1
            if d["turn"] == "lane":
                i1 = len(P) - 1
            else:
                n_out = len(real.segment(steps[2][1], steps[2][2]))
                i1 = max(len(P) - n_out, i0 + 1)
            sec = P[i0:i1 + 1]
            if r_min is not None:
                if _radius_near(P, [(i0, min(i1, len(P) - 1))])[0] < r_min * (1.0 - RADIUS_SLACK):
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
                ov = _section_overlap(fp, sec, w, steps, tree, fps)
                if opts.max_connection_overlap is not None and ov > opts.max_connection_overlap:
                    reasons.append("overlap")
                    continue
                out = _section_outside(fp, inside, opts.boundary)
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
        smp = [sample_polyline(q, ALIGNMENT_SPACING) for q in road_pts]
        lens = np.array([float(np.hypot(*np.diff(q, axis=0).T).sum()) for q in road_pts])
        nsm = np.array([len(x) for x, _ in smp])
        xy = np.concatenate([x for x, _ in smp]) if len(smp) else np.zeros((0, 2))
        tg = np.concatenate([t for _, t in smp]) if len(smp) else np.zeros((0, 2))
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
            smp = [sample_polyline(sec, ALIGNMENT_SPACING) for _, _, sec, _, _ in sections]
            slen = np.array([float(np.hypot(*np.diff(sec, axis=0).T).sum()) for _, _, sec, _, _ in sections])
            nsm = np.array([len(x) for x, _ in smp])
            xy = np.concatenate([x for x, _ in smp])
            tg = np.concatenate([t for _, t in smp])
            dots = np.abs(np.einsum("ij,ij->i", tg, fld.direction(xy))) * np.repeat(slen / np.maximum(nsm, 1), nsm)
            integral = np.add.reduceat(dots, np.r_[0, np.cumsum(nsm)[:-1]]) if len(dots) else np.zeros(len(nsm))
            integral = np.where(nsm > 0, integral, 0.0)
            for (key, node, _sec, ov, out), L, A in zip(sections, slen, integral):
                damage[(key, node)] = np.array([ov, out, (f0 - (opts.budget_alignment or 0.0)) * L - A])
        lanes = _LanePricer(ctx, real, opts, fps, tree, inside, f0, fld, lane_cover)
        return _Audit(verdict, only_from, footprint, kinds, damage, budget, lanes=lanes)
    return _Audit(verdict, only_from, footprint, kinds, damage, budget)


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


def _apply_audit(G: nx.Graph, audit: _Audit, extra_drop=()) -> None:
    """Drop from G the connections the audit rejected (and ``extra_drop``); mark one-way lanes."""
    drop = []
    for a, b, d in G.edges(data=True):
        if d["kind"] != "connection":
            continue
        key = frozenset((a, b))
        if audit.verdict.get(key, "ok") != "ok" or key in extra_drop:
            drop.append((a, b))
        elif key in audit.only_from:
            d["only_from"] = audit.only_from[key]
    G.remove_edges_from(drop)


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


# ---------------------------------------------------------------------------------------------
# strategies


def _windowed_min_radius(points, closed: bool = False) -> float:
    """Smallest turning radius of a polyline (mm) by :func:`cam.metrics.turning_radii` with the
    metrics' window: the estimate the audit drops connections by and the report's metrics print, so
    the ordering report agrees with both (vertex-to-vertex radii read sampling noise as kinks:
    2.67 mm on the MBB where the windowed radius is 2.98 mm)."""
    from cam.metrics import RADIUS_WINDOW, turning_radii

    r = turning_radii(points, closed, RADIUS_WINDOW) if len(points) > 2 else np.zeros(0)
    return float(r.min()) if r.size else math.inf


def _radius_near(points: np.ndarray, ranges) -> list[float]:
    """For each (first, last) point index range of an open polyline (mm), the smallest windowed
    turning radius (:func:`cam.metrics.turning_radii`, the metrics' window) over the range and half a
    window either side, mm; inf where none is measured. The audit drops connections by it and the
    report gives it for every sampled connection, so both agree with the metrics."""
    from cam.metrics import RADIUS_WINDOW, turning_radii

    rad = turning_radii(points, window=RADIUS_WINDOW)
    if len(rad) != len(points):
        return [math.inf] * len(ranges)
    s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))))
    out = []
    for a, b in ranges:
        near = (s >= s[a] - RADIUS_WINDOW / 2) & (s <= s[max(a, b)] + RADIUS_WINDOW / 2)
        out.append(float(rad[near].min()) if near.any() else math.inf)
    return out


def _measure_sampled_turns(points: np.ndarray, turns) -> None:
    """Set each sampled connection's radius (``turns``: (TurnInfo, first, last point index) into the
    assembled strand ``points``) to the audit's measure (:func:`_radius_near`)."""
    for (t, _, _), r in zip(turns, _radius_near(points, [(a, b) for _, a, b in turns])):
        t.radius = r


def _min_radius(strands) -> float:
    rs = [_windowed_min_radius(s.points, s.closed) for s in strands]
    return min(rs, default=math.inf)


def _tight_anywhere(fs: FamilySet, r_min: float | None, use_spans: bool = True) -> bool:
    if r_min is None:
        return False
    for fam in fs.families:
        if (not fam.closed or _has_spans(fam, use_spans)) and any(_tight((b - a) * fam.spacing, r_min) for a, b in zip(fam.offsets, fam.offsets[1:])):
            return True
    return False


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
        lim = audit.budget.limits() + 1e-9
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
            graphs = {str(p): build_graph(fs, pruned, r_min=opts.r_min, turn_policy=p, use_spans=opts.use_spans,
                                          stagger=opts.stagger, bridge_length=opts.bridge_length,
                                          join_gap=opts.join_gap, link_length=opts.link_length) for p in pols}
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


def _reverse(s: Strand) -> Strand:
    m = len(s.points)
    if s.closed:
        pts = np.vstack([s.points[:1], s.points[:0:-1]])
        conns = sorted((m - c) % m for c in s.connections)
    else:
        pts = s.points[::-1]
        conns = sorted(m - 1 - c for c in s.connections)
    return replace(s, points=pts.copy(), connections=conns)


def _roll(s: Strand, j: int) -> Strand:
    m = len(s.points)
    return replace(s, points=np.roll(s.points, -j, axis=0), connections=sorted((c - j) % m for c in s.connections))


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


# ---------------------------------------------------------------------------------------------
# seams and layer continuation


def rotate_starts(strands, layer_index: int, fraction: float) -> list[Strand]:
    """Rotate every closed strand's start by ``layer_index · fraction`` of its length (mod 1).

    The hook the alternation stage uses to stagger seams: ``fraction = 0.5`` puts the seams of
    consecutive layers on opposite sides of each ring. A point is inserted at the new start, so
    the geometry is unchanged; open strands (including spirals through several rings) are
    returned as they are. Returns new strands.
    """
    out = []
    phase = float(layer_index) * float(fraction) % 1.0
    for s in strands:
        if not s.closed or len(s.points) < 3 or phase == 0.0:
            out.append(s)
            continue
        path = s.path()
        cum = np.r_[0.0, np.cumsum(np.hypot(*np.diff(path, axis=0).T))]
        target = phase * cum[-1]
        j = int(np.clip(np.searchsorted(cum, target, side="right") - 1, 0, len(path) - 2))
        frac = (target - cum[j]) / max(cum[j + 1] - cum[j], _EPS)
        p = path[j] + frac * (path[j + 1] - path[j])
        pts = np.vstack([p, path[j + 1:-1], path[: j + 1]])
        if np.hypot(*(pts[-1] - pts[0])) <= 1e-9 or np.hypot(*(pts[1] - pts[0])) <= 1e-9:
            pts = np.vstack([path[j + 1:-1], path[: j + 1]]) if frac >= 1 - 1e-9 else pts[:-1]
        m = len(s.points)
        conns = sorted((c - (j + 1) + 1) % len(pts) for c in s.connections) if m else []
        out.append(replace(s, points=pts, connections=conns))
    return out


def _dir(a, b) -> np.ndarray | None:
    v = np.asarray(b, float) - np.asarray(a, float)
    n = float(np.hypot(*v))
    return v / n if n > 1e-9 else None


def _end_tangent(s: Strand) -> np.ndarray | None:
    p = s.path()
    for i in range(len(p) - 1, 0, -1):
        t = _dir(p[i - 1], p[-1])
        if t is not None:
            return t
    return None


def _start_tangent(s: Strand) -> np.ndarray | None:
    p = s.path()
    for i in range(1, len(p)):
        t = _dir(p[0], p[i])
        if t is not None:
            return t
    return None


def _angle(a, b) -> float:
    return math.acos(float(np.clip(a @ b, -1.0, 1.0)))


def can_continue(prev: Strand, nxt: Strand, r_min: float, layer_height: float, tol: float | None = None) -> bool:
    """Whether ``nxt`` (next layer) can carry on from ``prev``'s end without a cut.

    Rule: the XY distance d from prev's end to nxt's start is ≤ ``tol`` (default 2·r_min, the
    writer's own limit), and the turning from prev's end direction through the join to nxt's start
    direction is at most ℓ / r_min, with ℓ = max(d, layer_height) the length over which the fiber
    bends at the layer change: a turn no tighter than r_min on average. Lengths mm.
    """
    if prev.kind != FIBER or nxt.kind != FIBER or len(prev.points) < 2 or len(nxt.points) < 2:
        return False
    tol = 2.0 * r_min if tol is None else tol
    d = float(np.hypot(*(nxt.start - prev.end)))
    if d > tol:
        return False
    t1, t2 = _end_tangent(prev), _start_tangent(nxt)
    if t1 is None or t2 is None:
        return False
    j = _dir(prev.end, nxt.start)
    turn = _angle(t1, t2) if j is None else _angle(t1, j) + _angle(j, t2)
    return turn * r_min <= max(d, float(layer_height)) + 1e-12


@dataclass
class ContinuationReport:
    """Layer continuations and the fiber cuts they leave.

    Attributes:
        continuations: number of layer changes printed without a cut.
        cuts_per_layer: fiber cuts issued in each layer (fiber strands not continuing).
        cuts_total: cuts for the whole part (sum of ``cuts_per_layer``).
        strands_per_layer: strands in each layer.
    """

    continuations: int
    cuts_per_layer: list[int]
    cuts_total: int
    strands_per_layer: list[int]


def link_layers(layers, r_min: float, layer_heights, tol: float | None = None, enabled: bool = True):
    """Let each layer's last strand carry on into the next layer where :func:`can_continue` allows.

    For each layer change the next layer's fiber strands are tried as printed, reversed (open ones)
    and started at their nearest vertex (closed ones); the feasible variant with the shortest join
    is moved to the front of the next layer and the previous strand gets
    ``continues_to_next_layer = True``. ``layers`` is a list of strand lists (not modified);
    ``layer_heights`` a float or one per layer (mm). ``enabled=False`` only counts cuts.
    Returns (new layers, :class:`ContinuationReport`).
    """
    out = [[replace(s, continues_to_next_layer=False) for s in layer] for layer in layers]
    hs = [float(layer_heights)] * len(out) if np.isscalar(layer_heights) else [float(h) for h in layer_heights]
    conts = 0
    for li in range(len(out) - 1):
        if not enabled or not out[li] or not out[li + 1]:
            continue
        prev = out[li][-1]
        if prev.kind != FIBER:
            continue
        best = None
        for j, s in enumerate(out[li + 1]):
            if s.kind != FIBER:
                continue
            variants = [s]
            if s.closed:
                k = int(np.argmin(np.hypot(*(s.points - prev.end).T)))
                variants.append(_roll(s, k))
            else:
                variants.append(_reverse(s))
            for v in variants:
                dd = float(np.hypot(*(v.start - prev.end)))
                if (best is None or dd < best[0] - 1e-12) and can_continue(prev, v, r_min, hs[li + 1], tol):
                    best = (dd, j, v)
        if best is None:
            continue
        _, j, v = best
        rest = out[li + 1][:j] + out[li + 1][j + 1:]
        out[li + 1] = [v] + rest
        out[li][-1] = replace(prev, continues_to_next_layer=True)
        conts += 1
    cuts = [sum(1 for s in layer if s.kind == FIBER and not s.continues_to_next_layer) for layer in out]
    return out, ContinuationReport(conts, cuts, int(sum(cuts)), [len(layer) for layer in out])
