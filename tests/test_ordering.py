"""Ordering: the paper's pruned graph (§2.4), greedy vs improved TSP, turns under r_min, layer links."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely

from cam.ordering import (
    GreedyTSP,
    ImprovedTSP,
    OrderingOptions,
    build_graph,
    can_continue,
    discrete_turning_radii,
    link_layers,
    order_layer,
    rotate_starts,
    skip_sequences,
    strand_travel,
)
from cam.seeding import family_strands
from cam.strands import Strand
from geometry.bezier import Spline
from geometry.families import Family, FamilySet, KnotLink

TOL = 0.01  # mm, chord tolerance


def polyline_spline(pts, angles=None) -> Spline:
    """Open spline through ``pts`` with handles a third of the neighbouring chords."""
    pts = np.asarray(pts, float)
    if angles is None:
        d = np.gradient(pts, axis=0)
        angles = np.arctan2(d[:, 1], d[:, 0])
    seg = np.hypot(*np.diff(pts, axis=0).T)
    return Spline(pts, angles, np.r_[seg, seg[-1]] / 3, np.r_[seg[0], seg] / 3)


def straight_family(n_offsets: int, w: float, length: float = 30.0) -> Family:
    root = polyline_spline(np.c_[np.linspace(0, length, 4), np.zeros(4)])
    return Family(root, w, tuple(range(n_offsets)), "bar")


def mbb_like() -> FamilySet:
    """Two chords and two diagonals of a truss sharing knots (paper Fig. 5), plus a lone post."""
    xs = np.arange(0, 101, 20.0)
    bot = Family(polyline_spline(np.c_[xs, 0 * xs]), 1.0, (0, 1), "bot")
    top = Family(polyline_spline(np.c_[xs, 0 * xs + 30]), 1.0, (-1, 0), "top")
    a = math.atan2(30, 40)
    d1 = Family(polyline_spline([[20, 0], [40, 15], [60, 30]], [0, a, 0]), 1.0, (0, 1), "d1")
    d2 = Family(polyline_spline([[40, 30], [60, 15], [80, 0]], [0, -a, 0]), 1.0, (-1, 0), "d2")
    ys = np.arange(-30, 51, 10.0)
    post = Family(polyline_spline(np.c_[-5 + 0 * ys, ys]), 1.0, (0,), "post")
    links = [KnotLink(("bot", 1), ("d1", 0)), KnotLink(("top", 3), ("d1", 2)),
             KnotLink(("top", 2), ("d2", 0)), KnotLink(("bot", 4), ("d2", 2))]
    return FamilySet([bot, top, d1, d2, post], links).synchronize()


def rings(n_inward: int, w: float, radius: float = 20.0, center=(0.0, 0.0), fid="ring") -> Family:
    return Family.closed_family(Spline.circle(center, radius, 8), w, n_inward=n_inward, id=fid)


def chord_error(strand: Strand, spline: Spline, u0: float | None = None, u1: float | None = None,
                n: int = 4000) -> float:
    """Largest distance from dense samples of ``spline`` (parameter range) to the strand's polyline."""
    u0 = 0.0 if u0 is None else u0
    u1 = spline.n_segments if u1 is None else u1
    q = spline.evaluate(np.linspace(u0, u1, n))
    return float(shapely.distance(shapely.points(q), shapely.LineString(strand.path())).max())


# ------------------------------------------------------------------------------------- graph


def test_unpruned_graph_is_complete_and_pruning_keeps_roads_and_connections():
    fs = mbb_like()
    full = build_graph(fs, pruned=False)
    pruned = build_graph(fs, pruned=True)
    n = full.number_of_nodes()
    assert full.number_of_edges() == n * (n - 1) // 2 == full.graph["edge_counts"]["total"]
    assert pruned.graph["edge_counts"]["total"] == pruned.number_of_edges() < full.number_of_edges()
    for kind in ("road", "connection"):
        assert pruned.graph["edge_counts"][kind] == full.graph["edge_counts"][kind]
    # shared knots are one node: 5 families' knots minus the merged ones
    members = sum(len(d["members"]) for _, d in full.nodes(data=True))
    assert members == sum(len(f.offsets) * f.root.n_knots for f in fs.families) > n
    # rule 1: exactly the end knots of every open offset are travel nodes
    ends = {(fi, k, i) for fi, f in enumerate(fs.families) for k in f.offsets for i in (0, f.root.n_knots - 1)}
    tnodes = set(pruned.graph["travel_nodes"])
    for c, d in pruned.nodes(data=True):
        assert (c in tnodes) == any(m in ends for m in d["members"])
    weights = {d["kind"]: set() for _, _, d in pruned.edges(data=True)}
    for a, b, d in pruned.edges(data=True):
        weights[d["kind"]].add(d["weight"])
    assert weights["road"] == {-1.0} and weights["connection"] == {0.0}
    a, b, d = next((a, b, d) for a, b, d in pruned.edges(data=True) if d["kind"] == "travel")
    assert d["weight"] == pytest.approx(np.hypot(*(pruned.nodes[a]["pos"] - pruned.nodes[b]["pos"])))


def test_closed_travel_node_rules():
    lone = rings(2, 1.0)
    G = build_graph(FamilySet([lone]))
    far = max(abs(k) for k in lone.offsets)
    assert sorted(G.graph["travel_nodes"]) == sorted((0, k, i) for k in lone.offsets if abs(k) == far
                                                    for i in range(8))
    # two closed families touching at one shared knot: only that knot, on the most-offset ring
    a = Family.closed_family(Spline.circle((0, 0), 20, 8), 1.0, n_outward=2, id="a")
    b = Family.closed_family(Spline.circle((40, 0), 20, 8, phase=math.pi), 1.0, n_outward=2, id="b")
    fs = FamilySet([a, b], [KnotLink(("a", 0), ("b", 0), reversed=True)]).synchronize()
    G = build_graph(fs)
    keys = {m for c in G.graph["travel_nodes"] for m in G.nodes[c]["members"]}
    far_a = max(abs(k) for k in a.offsets)
    assert {(0, k, i) for k in a.offsets for i in range(8) if abs(k) == far_a} & keys == \
        {(0, k, 0) for k in a.offsets if abs(k) == far_a}


def test_pruned_graph_gives_fewer_strands_than_unpruned_on_mbb_like_set():
    fs = mbb_like()
    strands, rep = GreedyTSP(OrderingOptions(start_point=(0.0, 0.0), compare_unpruned=True)).order_with_report(fs)
    assert rep.unpruned_strands is not None and rep.strands < rep.unpruned_strands
    assert rep.edges["total"] < rep.edges_unpruned["total"]
    assert rep.strands == len(strands) and rep.cuts == len(strands) - 1
    # every road is printed: each offset's samples lie on some strand
    lines = shapely.MultiLineString([s.path() for s in strands])
    for f in fs.families:
        for k in f.offsets:
            q = f.offset(k).evaluate(np.linspace(0, f.root.n_segments, 800))
            assert shapely.distance(shapely.points(q), lines).max() <= TOL + 1e-9


# ------------------------------------------------------------------------------------- turns


@pytest.mark.parametrize("n_offsets", [2, 5])
def test_serpentine_with_wide_spacing_is_one_strand_with_half_spacing_uturns(n_offsets):
    w, r_min = 6.0, 3.0
    fam = straight_family(n_offsets, w)
    # the paper's serpentine: its U-turns cost alignment, so the default budget (f −0.01) is lifted
    strands, rep = GreedyTSP(OrderingOptions(r_min=r_min, budget_alignment=None)).order_with_report(FamilySet([fam]))
    assert len(strands) == 1 and rep.policy == "direct"
    s = strands[0]
    assert len(s.connections) == n_offsets - 1 == len(rep.turns)
    assert all(t.kind == "semicircle" and t.radius == pytest.approx(w / 2) for t in rep.turns)
    r = discrete_turning_radii(s.points)
    assert r.min() == pytest.approx(w / 2, rel=0.01)
    for k in fam.offsets:
        assert chord_error(s, fam.offset(k)) <= TOL + 1e-9


def test_tight_spacing_policies():
    w, r_min = 1.0, 1.5  # neighbours 1 mm apart, U-turn needs 3 mm
    fam = straight_family(10, w)
    fs = FamilySet([fam])
    box = shapely.box(0, 0, 30, 9)
    out = {}
    for pol in ("loop", "skip", "cut", "auto"):
        opts = OrderingOptions(r_min=r_min, turn_policy=pol, boundary=box, compare_unpruned=False)
        out[pol] = GreedyTSP(opts).order_with_report(fs)
    for pol, (strands, rep) in out.items():
        for s in strands:
            r = discrete_turning_radii(s.points)
            assert r.size == 0 or r.min() >= r_min * 0.99, pol
        lines = shapely.MultiLineString([s.path() for s in strands])
        for k in fam.offsets:  # every offset printed, within the chord tolerance
            q = shapely.points(fam.offset(k).evaluate(np.linspace(0, 3, 1500)))
            assert shapely.distance(q, lines).max() <= TOL + 1e-9, (pol, k)
    strands, rep = out["loop"]
    assert len(strands) == 1 and {t.kind for t in rep.turns} == {"omega"}
    assert all(t.radius == pytest.approx(r_min) for t in rep.turns)
    assert all(t.outside > r_min for t in rep.turns)  # an omega bulges beyond the part's ends
    strands, rep = out["skip"]
    assert len(strands) == 1 and {t.kind for t in rep.turns} == {"semicircle"}
    spans = [abs(t.offsets[1] - t.offsets[0]) * w for t in rep.turns]
    assert min(spans) >= 2 * r_min and len(rep.turns) == 9
    assert sorted({k for t in rep.turns for k in t.offsets}) == list(fam.offsets)
    strands, rep = out["cut"]
    assert len(strands) == 10 and not rep.turns
    # the roads end on the part's edge, so every turn leaves it: the guarded auto takes only the turns
    # the layer's budget pays for, and the layer keeps the budget
    from cam.metrics import alignment, coverage

    strands, rep = out["auto"]
    assert rep.guarded and len(strands) <= len(out["cut"][0])
    assert all(v["limit"] is None or v["spent"] <= v["limit"] + 1e-9
               for v in (rep.budget[n] for n in ("overlap", "outside", "alignment")))
    assert sum(row["dropped"].get("budget", 0) for row in rep.connections.values()) > 0
    ref, got = coverage(out["cut"][0], box, w), coverage(strands, box, w)
    assert got["overlap"] <= ref["overlap"] + 0.03 and got["outside"] <= ref["outside"] + 0.02
    along = type("Along", (), {"direction": staticmethod(lambda xy: np.tile([1.0, 0.0], (len(xy), 1)))})()
    assert alignment(strands, along) >= alignment(out["cut"][0], along) - 0.01
    # unguarded, auto ranks the policies by strands, then by how far they leave the part
    strands, rep = GreedyTSP(OrderingOptions(r_min=r_min, boundary=box, compare_unpruned=False,
                                             guard=False)).order_with_report(fs)
    assert len(strands) == 1 and rep.policy in ("skip", "loop") and not rep.guarded
    tried = rep.policies_tried
    assert tried["cut"]["strands"] == 10 and rep.strands == min(v["strands"] for v in tried.values())
    # auto keeps the policy that leaves the part least among the one-strand ones
    assert rep.policy == min(("skip", "loop"), key=lambda p: tried[p]["excursion"])


def test_skip_sequences_visit_every_offset_with_wide_gaps():
    for n, gap in ((10, 3.0), (7, 2.0), (12, 4.0)):
        seqs = skip_sequences(np.arange(n, dtype=float), gap)
        flat = [j for s in seqs for j in s]
        assert sorted(flat) == list(range(n))
        assert all(abs(a - b) >= gap for s in seqs for a, b in zip(s, s[1:]))
        assert len(seqs) == 1
    # three offsets 1 apart cannot all be joined by 2 mm turns: the middle one is alone
    seqs = skip_sequences([0.0, 1.0, 2.0], 2.0)
    assert sorted(len(s) for s in seqs) == [1, 2]


def test_concentric_rings_spiral_into_one_strand_within_r_min():
    w, r_min = 0.9, 3.0
    fam = rings(5, w)
    # the guard judges lanes per direction, which leaves the greedy one strand short of the spiral here
    guarded, grep = GreedyTSP(OrderingOptions(r_min=r_min)).order_with_report(FamilySet([fam]))
    assert len(guarded) <= 2 and grep.connections["lane"]["used"] >= len(fam.offsets) - 2
    strands, rep = GreedyTSP(OrderingOptions(r_min=r_min, guard=False)).order_with_report(FamilySet([fam]))
    assert len(strands) == 1
    s = strands[0]
    assert len(s.connections) == len(fam.offsets) - 1
    assert {t.kind for t in rep.turns} == {"lane"}
    assert discrete_turning_radii(s.points).min() >= r_min * 0.99
    # every ring is printed: away from the lane-change segment it lies on the strand
    for k in fam.offsets:
        off = fam.offset(k)
        errs = [chord_error(s, off, u, u + 1, n=300) for u in range(8)]
        assert sorted(errs)[-2] <= TOL + 1e-9  # at most the one blended segment differs
    # a single ring is a closed strand
    single = Family.closed_family(Spline.circle((0, 0), 20, 8), w, id="one")
    strands, _ = GreedyTSP(OrderingOptions(r_min=r_min)).order_with_report(FamilySet([single]))
    assert len(strands) == 1 and strands[0].closed
    assert chord_error(strands[0], single.root) <= TOL + 1e-9
    assert discrete_turning_radii(strands[0].points, closed=True).min() == pytest.approx(20.0, rel=0.01)


# ------------------------------------------------------------------------------ strategies


def scattered_set() -> FamilySet:
    fams = [straight_family(3, 1.0).__class__(polyline_spline(np.c_[np.linspace(x, x + 25, 4),
                                                                     np.full(4, y)]), 1.0, (0, 1, 2), f"s{i}")
            for i, (x, y) in enumerate([(0, 0), (60, 40), (5, 50), (70, -10), (30, 20)])]
    fams.append(rings(2, 1.0, radius=12, center=(40, -30), fid="r"))
    return FamilySet(fams)


@pytest.mark.parametrize("make", [mbb_like, scattered_set])
def test_improved_is_never_worse_than_greedy(make):
    fs = make()
    opts = OrderingOptions(r_min=0.5, compare_unpruned=False)
    sg, rg = GreedyTSP(opts).order_with_report(fs)
    si, ri = ImprovedTSP(opts).order_with_report(fs)
    assert ri.strands <= rg.strands
    assert ri.strands < rg.strands or ri.travel_length <= rg.travel_length + 1e-9
    assert ri.travel_length == pytest.approx(strand_travel(si))
    # turns still point at their strand's connections after reordering and reversals
    assert all(t.point in si[t.strand].connections for t in ri.turns)
    assert sum(len(s.connections) for s in si) == len(ri.turns)
    lines = shapely.MultiLineString([s.path() for s in si])
    for f in fs.families:
        for k in f.offsets:
            q = f.offset(k).evaluate(np.linspace(0, f.root.n_segments, 400))
            # a spiral's lane change leaves one wedge up to a road spacing wide
            assert shapely.distance(shapely.points(q), lines).max() <= f.spacing + TOL


def test_ordering_is_deterministic():
    fs = mbb_like()
    a, ra = order_layer(fs, "improved", OrderingOptions(r_min=0.5))
    b, rb = order_layer(mbb_like(), "improved", OrderingOptions(r_min=0.5))
    assert len(a) == len(b) and ra.to_dict() == rb.to_dict()
    for s, t in zip(a, b):
        assert np.array_equal(s.points, t.points) and s.connections == t.connections


def test_graph_input_equals_family_set_input():
    fs = mbb_like()
    G = build_graph(fs, pruned=True)
    a = GreedyTSP(OrderingOptions(compare_unpruned=False)).order(G)
    b = GreedyTSP(OrderingOptions(compare_unpruned=False)).order(fs)
    assert [s.points.tolist() for s in a] == [s.points.tolist() for s in b]


# ------------------------------------------------------------------------- seams and layers


def test_rotate_starts_moves_closed_seams_by_fraction_of_length():
    single = Family.closed_family(Spline.circle((0, 0), 20, 8), 1.0, id="one")
    strands, _ = GreedyTSP().order_with_report(FamilySet([single]))
    s = strands[0]
    rot = rotate_starts(strands, layer_index=3, fraction=0.25)[0]  # 0.75 of the way round
    assert rot.closed and rot.length == pytest.approx(s.length, rel=1e-9)
    path = s.path()
    cum = np.r_[0, np.cumsum(np.hypot(*np.diff(path, axis=0).T))]
    target = 0.75 * cum[-1]
    j = np.searchsorted(cum, target) - 1
    expect = path[j] + (target - cum[j]) / (cum[j + 1] - cum[j]) * (path[j + 1] - path[j])
    assert np.allclose(rot.start, expect)
    assert shapely.LinearRing(rot.points).hausdorff_distance(shapely.LinearRing(s.points)) < 1e-9
    assert rotate_starts(strands, 4, 0.25)[0] is strands[0]  # a whole turn: unchanged


def test_layer_continuation_rule_and_cut_counts():
    r_min, h = 3.0, 0.3
    a = Strand(np.c_[np.linspace(0, 20, 21), np.zeros(21)])
    ahead = Strand(np.c_[np.linspace(20.2, 40, 21), np.zeros(21)])    # starts just ahead, same way
    back = Strand(np.c_[np.linspace(40, 20.2, 21), np.zeros(21)])     # same road the other way
    across = Strand(np.c_[np.full(21, 20.0), np.linspace(0, 20, 21)])  # turns 90° in place
    far = Strand(np.c_[np.linspace(30, 50, 21), np.zeros(21)])
    assert can_continue(a, ahead, r_min, h)
    assert not can_continue(a, back, r_min, h)
    assert not can_continue(a, across, r_min, h)
    assert not can_continue(a, far, r_min, h)   # 10 mm gap > 2·r_min
    layers = [[far, a], [across, back], [a]]
    new, rep = link_layers(layers, r_min, h)
    assert new[0][-1].continues_to_next_layer
    assert np.allclose(new[1][0].start, [20.2, 0.0])  # 'back' reversed and moved first
    assert rep.continuations == 1 and rep.cuts_per_layer == [1, 2, 1] and rep.cuts_total == 4
    _, off = link_layers(layers, r_min, h, enabled=False)
    assert off.continuations == 0 and off.cuts_total == 5


# ------------------------------------------------------------------------- kept pieces (spans)


def spanned(fam: Family, spans: dict) -> Family:
    f = fam.copy()
    f.tags["spans"] = {str(k): v for k, v in spans.items()}
    f.offsets = tuple(sorted(int(k) for k in spans))
    return f


def piece_points(fam: Family, n: int = 400, margin: float = 0.3):
    """Dense samples of every kept piece, and of the stretches of the offsets farther than ``margin``
    (root parameter) from every piece."""
    S = fam.root.n_segments
    on, off = [], []
    for k in fam.offsets:
        sp = fam.offset(k)
        u = np.linspace(0.0, S, n * S + 1)
        inside = np.zeros(u.size, bool)
        near = np.zeros(u.size, bool)
        for u0, u1 in fam.tags["spans"][str(k)]:
            for sh in ((-S, 0, S) if fam.closed else (0,)):
                inside |= (u + sh >= u0) & (u + sh <= u1)
                near |= (u + sh >= u0 - margin) & (u + sh <= u1 + margin)
        on.append(sp.evaluate(u[inside]))
        off.append(sp.evaluate(u[~near]))
    return np.vstack(on), np.vstack(off)


def test_whole_spans_order_like_no_spans():
    w = 6.0
    fam = straight_family(4, w)
    whole = spanned(fam, {k: [[0.0, 3.0]] for k in fam.offsets})
    opts = OrderingOptions(r_min=3.0, compare_unpruned=False, budget_alignment=None)
    a, ra = GreedyTSP(opts).order_with_report(FamilySet([fam]))
    b, rb = GreedyTSP(opts).order_with_report(FamilySet([whole]))
    assert len(a) == len(b) == 1
    assert [s.points.tolist() for s in a] == [s.points.tolist() for s in b]
    assert ra.edges == rb.edges


def test_pieces_are_printed_and_nothing_else():
    """Offsets cut into pieces: strands run along the pieces only, joined by U-turns between
    piece ends of neighbouring offsets that end at about the same root parameter."""
    w, r_min = 6.0, 3.0
    fam = spanned(straight_family(4, w), {0: [[0.0, 3.0]], 1: [[0.0, 3.0]], 2: [[0.0, 1.0], [2.1, 3.0]],
                                          3: [[0.0, 1.1], [2.0, 3.0]]})
    G = build_graph(FamilySet([fam]), r_min=r_min, turn_policy="loop")
    floats = sorted(c for c in G.nodes if isinstance(c[2], float))
    assert floats == [(0, 2, 2.1), (0, 3, 1.1)]  # piece ends between knots are nodes...
    ends = {(0, k, i) for k in range(4) for i in (0, 3)} | set(floats) | {(0, 2, 1), (0, 3, 2)}
    assert set(G.graph["travel_nodes"]) == ends                # ... and the viable travel nodes
    # semicircles only: no join over the gaps (they would print there), no alignment budget
    strands, rep = GreedyTSP(OrderingOptions(r_min=r_min, compare_unpruned=False, budget_alignment=None,
                                             join_gap=1.0)).order_with_report(FamilySet([fam]))
    assert len(strands) == 2
    assert {t.kind for t in rep.turns} == {"semicircle"} and len(rep.turns) == 4
    assert all(t.radius >= r_min for t in rep.turns)
    on, off = piece_points(fam, margin=0.45)
    lines = shapely.MultiLineString([s.path() for s in strands])
    assert shapely.distance(shapely.points(on), lines).max() <= TOL + 1e-9  # every piece printed
    assert len(off) and shapely.distance(shapely.points(off), lines).min() > 1.0  # no road in the gaps
    # pieces + semicircles of radius w/2 + the straight prolongation of staggered ends (1 mm each here)
    pieces = sum(s.length for s in family_strands(FamilySet([fam])))
    assert pieces + 4 * math.pi * w / 2 - 0.01 <= sum(s.length for s in strands) <= pieces + 4 * (
        math.pi * w / 2 + 1.0) + 0.01


def test_tight_pieces_keep_r_min_with_every_policy():
    w, r_min = 0.9, 3.0
    n = 10
    fam = spanned(straight_family(n, w), {k: [[0.15 + 0.02 * (k % 3), 2.9 - 0.03 * (k % 2)]] for k in range(n)})
    fs = FamilySet([fam])
    box = shapely.box(-5, -5, 35, 15)
    out = {}
    for pol in ("loop", "skip", "cut", "auto"):
        out[pol] = GreedyTSP(OrderingOptions(r_min=r_min, turn_policy=pol, boundary=box,
                                             compare_unpruned=False)).order_with_report(fs)
    on, _ = piece_points(fam)
    for pol, (strands, rep) in out.items():
        for s in strands:
            r = discrete_turning_radii(s.points)
            assert r.size == 0 or r.min() >= r_min * 0.99, pol
        lines = shapely.MultiLineString([s.path() for s in strands])
        assert shapely.distance(shapely.points(on), lines).max() <= TOL + 1e-9, pol
    assert len(out["cut"][0]) == n
    assert len(out["loop"][0]) == 1 and {t.kind for t in out["loop"][1].turns} == {"omega"}
    # skip: turns only between offsets >= 2 r_min apart (7 offsets of 0.9 mm)
    assert all(abs(t.offsets[1] - t.offsets[0]) * w >= 2 * r_min * 0.99 for t in out["skip"][1].turns)
    assert len(out["skip"][0]) < n
    # guarded auto: each skip turn costs ~1.1 r_min mm of misalignment, more than the default budget
    # (f −0.01 of 272 mm of road): it cuts like "cut" and says why
    auto = out["auto"][1]
    assert auto.guarded and auto.strands == out["cut"][1].strands
    assert auto.connections["skip"]["dropped"]["budget"] == auto.connections["skip"]["candidates"]
    # without the alignment budget: skip turns, no omega (three arcs of r_min overlap the neighbours'
    # turns), fewer strands than cut, within the overlap and outside budgets
    free, rep = GreedyTSP(OrderingOptions(r_min=r_min, boundary=box, compare_unpruned=False,
                                          budget_alignment=None)).order_with_report(fs)
    assert rep.connections["omega"]["used"] == 0 and rep.connections["skip"]["used"] > 0
    assert len(free) < out["cut"][1].strands
    assert all(rep.budget[n]["spent"] <= rep.budget[n]["limit"] for n in ("overlap", "outside"))
    assert rep.budget["alignment"]["limit"] is None and rep.budget["alignment"]["spent"] > 0.01 * 271.7


def test_partial_rings_serpentine_into_one_strand():
    w, r_min = 4.0, 1.5
    ring = Family.closed_family(Spline.circle((0, 0), 30, 8), w, n_inward=3, id="ring")
    fam = spanned(ring, {k: [[6.5, 13.5]] for k in ring.offsets})  # arcs running past S = 8 (wrap)
    strands, rep = GreedyTSP(OrderingOptions(r_min=r_min, compare_unpruned=False, budget_alignment=None)
                             ).order_with_report(FamilySet([fam]))
    assert len(strands) == 1 and not strands[0].closed
    assert {t.kind for t in rep.turns} == {"semicircle"} and len(rep.turns) == len(fam.offsets) - 1
    on, off = piece_points(fam)
    lines = shapely.MultiLineString([s.path() for s in strands])
    assert shapely.distance(shapely.points(on), lines).max() <= TOL + 1e-9
    assert shapely.distance(shapely.points(off), lines).min() >= w / 2 - 1e-9


def test_piece_ending_near_a_shared_knot_flows_into_the_other_family():
    """A stroke merging into a member (paper Fig. 5, as the seeder makes them) stops short of the
    knot it shares; a bridge along its offset carries the strand into the member."""
    a_root = polyline_spline(np.c_[np.linspace(0, 40, 5), np.zeros(5)])
    b_root = Spline(np.array([[-10.0, 14.0], [6.0, 5.0], [20.0, 0.0]]), np.array([-0.6, -0.45, 0.0]),
                    np.array([6.0, 5.0, 4.0]), np.array([4.0, 5.0, 4.0]))
    a = Family(a_root, 1.0, (0,), "member", {"spans": {"0": [[2.0, 4.0]]}})
    b = Family(b_root, 1.0, (0,), "stroke", {"spans": {"0": [[0.0, 1.6]]}})
    fs = FamilySet([a, b], [KnotLink(("member", 2), ("stroke", 2))]).synchronize()
    opts = OrderingOptions(r_min=3.0, compare_unpruned=False)
    strands, rep = GreedyTSP(opts).order_with_report(fs)
    assert len(strands) == 1
    bridges = [t for t in rep.turns if t.kind == "bridge"]
    assert len(bridges) == 1 and bridges[0].radius >= 3.0 * 0.99
    # without the bridge the two pieces are two strands
    no_bridge, _ = GreedyTSP(replace(opts, bridge_length=0.1, link_length=0.1)).order_with_report(fs)
    assert len(no_bridge) == 2
    # the bridge is the stroke's own offset between its piece end and the shared knot
    q = fs.family("stroke").offset(0).evaluate(np.linspace(1.6, 2.0, 50))
    assert shapely.distance(shapely.points(q), shapely.LineString(strands[0].path())).max() <= TOL + 1e-9


# ------------------------------------------------------------------- the MBB fixture, seeded and fitted


@pytest.fixture(scope="module")
def mbb_layer():
    """Layer 0 of the MBB fixture through the real pipeline: slice, seed (r_min 3 mm, road 0.9 mm), fit."""
    from cam.fitting import FitOptions, fit_families
    from cam.pipeline import load_inputs, run_slicing
    from cam.seeding import SeedOptions, seed_layer
    from geometry.slicing import SliceOptions

    inp = load_inputs("fixtures/mbb/too.npz")
    layer = run_slicing(inp, SliceOptions()).layers[0].layer
    field = inp.field.for_z(layer.z)
    res = seed_layer(layer.polygon, field, SeedOptions(road_width=0.9, min_radius=3.0), quality=False)
    name = sorted(res.configurations)[0]
    fitted, _ = fit_families(res.configurations[name], field, FitOptions(min_radius=3.0), boundary=layer.polygon)
    opts = OrderingOptions(r_min=3.0, boundary=layer.polygon, kind="fiber", compare_unpruned=True, field=field)
    strands, rep = order_layer(fitted, "improved", opts)
    zero = replace(opts, budget_overlap=0.0, budget_outside=0.0, budget_alignment=0.0, compare_unpruned=False)
    free_strands, _ = order_layer(fitted, "improved", zero)
    return dict(polygon=layer.polygon, field=field, fitted=fitted, strands=strands, report=rep,
                zero_damage=free_strands)


def test_mbb_pruned_graph_gives_fewer_strands_than_unpruned(mbb_layer):
    rep = mbb_layer["report"]
    assert rep.guarded and rep.strands == len(mbb_layer["strands"])
    assert rep.strands < rep.unpruned_strands
    # A used connection saves at most one cut against printing each kept piece on its own (a bridge into
    # the middle of another family's piece splits that piece between two walks, saving none).
    pieces = len(family_strands(mbb_layer["fitted"]))
    used = sum(row["used"] for row in rep.connections.values())
    assert pieces - used <= rep.strands < pieces and rep.strands <= pieces - used + 2


def test_mbb_strands_keep_r_min_including_turns(mbb_layer):
    from cam.metrics import min_turning_radius

    # the metrics' windowed radius over whole strands, so every turn, join, link and bridge is included
    assert min_turning_radius(mbb_layer["strands"]) >= 3.0 * 0.99
    assert sum(len(s.connections) for s in mbb_layer["strands"]) == len(mbb_layer["report"].turns) > 0
    # the report measures radius as the metrics do, so it says so too (it read 2.67 mm from vertex noise)
    rep = mbb_layer["report"]
    assert rep.min_radius == pytest.approx(min_turning_radius(mbb_layer["strands"]))
    assert min(t.radius for t in rep.turns) >= 3.0 * 0.99
    assert all(row["radius_ok"] for row in rep.policies_tried.values())


def test_mbb_ordering_keeps_overlap_outside_and_alignment(mbb_layer):
    from cam.metrics import layer_metrics

    args = (mbb_layer["polygon"], mbb_layer["field"], 0.9)
    ordered = layer_metrics(mbb_layer["strands"], *args)
    fitted = layer_metrics(family_strands(mbb_layer["fitted"]), *args)
    assert ordered["overlap"] <= fitted["overlap"] + 0.03
    assert ordered["outside"] <= fitted["outside"] + 0.02
    assert ordered["alignment"] >= fitted["alignment"] - 0.01
    # the report's accounting agrees with the metrics: its overlap and outside err on the safe side,
    # its misalignment is the f drop
    b = mbb_layer["report"].budget
    assert b["field"] == "given" and all(b[n]["spent"] <= b[n]["limit"] + 1e-9 for n in ("overlap", "outside", "alignment"))
    assert ordered["overlap"] - fitted["overlap"] <= b["overlap"]["spent"] / b["slice_area"] + 0.002
    assert ordered["outside"] - fitted["outside"] <= b["outside"]["spent"] / b["deposited_area"] + 0.002
    assert ordered["alignment"] - fitted["alignment"] == pytest.approx(-b["alignment"]["spent"] / b["road_length"],
                                                                        abs=0.002)


def test_mbb_budget_buys_cuts_that_zero_damage_cannot(mbb_layer):
    rep, pieces = mbb_layer["report"], len(family_strands(mbb_layer["fitted"]))
    zero = len(mbb_layer["zero_damage"])
    assert rep.strands < zero <= pieces
    # measured at the default budget (f -0.004): 82 pieces -> 69 strands (f -0.01: 64)
    assert rep.strands <= 0.9 * pieces
    assert sum(row["dropped"].get("budget", 0) for row in rep.connections.values()) > 0
    assert rep.connections["link"]["used"] > 0


# ------------------------------------------------------------------------------------- speed helpers


def _or_opt_reference(S, E, p0, length):
    """One run at a time, as the Or-opt loop priced runs before blocks: the first gaining (p, g, reversed)."""
    n = len(S)

    def dist(a, b):
        d = b - a
        return np.hypot(d[..., 0], d[..., 1])

    for p in range(p0, n - length + 1):
        r0, r1 = S[p], E[p + length - 1]
        removal = (float(dist(E[p - 1], r0)) if p > 0 else 0.0) + \
            (float(dist(r1, S[p + length])) if p + length < n else 0.0)
        if 0 < p and p + length < n:
            removal -= float(dist(E[p - 1], S[p + length]))
        Er, Sr = np.concatenate((E[:p], E[p + length:])), np.concatenate((S[:p], S[p + length:]))
        best = (1e-9, None, None)
        for rev, (a, z) in ((False, (r0, r1)), (True, (r1, r0))):
            add = np.zeros(n - length + 1)
            add[1:] += dist(Er, a)
            add[:-1] += dist(z, Sr)
            add[1:-1] -= dist(Er[:-1], Sr[1:])
            add[p] = np.inf
            g = int(np.argmin(add))
            if removal - add[g] > best[0]:
                best = (removal - add[g], g, rev)
        if best[1] is not None:
            return p, best[1], best[2]
    return None


def test_or_opt_blocks_choose_the_move_one_run_at_a_time_would():
    from cam.ordering.strategies import _or_opt_first

    rng = np.random.default_rng(5)
    found = 0
    for trial in range(60):
        n = int(rng.integers(2, 40))
        # a chain of strands with small jumps, some shuffled: few gaining moves, found late or not at all
        S = np.cumsum(rng.normal(size=(n, 2)), axis=0)
        E = S + rng.normal(scale=0.3, size=(n, 2))
        if trial % 3 == 0:
            k = rng.permutation(n)[:2]
            S[k], E[k] = S[k[::-1]], E[k[::-1]]
        if trial % 5 == 0:
            S = np.round(S)  # exact ties between gaps
            E = np.round(E)
        for length in (1, 2, 3):
            for p0 in (0, n // 2):
                ref = _or_opt_reference(S, E, p0, length)
                found += ref is not None
                for cells in (1, 7, 1 << 16):  # one run per block, several, all
                    assert _or_opt_first(S, E, p0, length, cells) == ref
    assert found > 20


def test_overlap_areas_equal_the_plain_intersection_areas():
    from cam.ordering.audit import _overlap_areas

    lines = [shapely.LineString([(0, y), (10, y + 0.1 * y)]) for y in np.arange(0.0, 6.0, 0.9)]
    lines += [shapely.LineString([(20, 0), (30, 0)]), shapely.LineString([(4, -3), (4.5, 9)])]
    others = shapely.buffer(np.array(lines, dtype=object), 0.45, cap_style="flat", join_style="round")
    fp = shapely.LineString([(1, 1.5), (5, 2.2), (8, 0.4)]).buffer(0.45, cap_style="flat", join_style="round")
    got = _overlap_areas(fp, others)
    want = shapely.area(shapely.intersection(fp, others))
    assert np.array_equal(got, want)  # bit for bit, disjoint ones 0
    assert (got == 0).sum() >= 1 and (got > 0).sum() >= 3
    assert _overlap_areas(fp, others[:0]).shape == (0,)


# ------------------------------------------------------------------------- lanes priced as walked


def test_lane_is_priced_as_the_walk_builds_it():
    """A lane whose offsets bend tighter than r_min somewhere has no r_min length of its own: its blend
    spans the whole run of road that follows in the walk (here two 5 mm roads), while the audit's probe
    walks one. The source offset runs on past its piece outside the slice, so the longer blend lays about
    twice the outside area the probe did (5.0 vs 2.6 mm²); the budget must count what is laid."""
    xs = np.arange(0.0, 36.0, 5.0)
    # straight roads every 5 mm, and past the pieces a bend of radius ~2 mm < r_min (unprinted)
    root = polyline_spline(np.vstack([np.c_[xs, 0 * xs], [[37.0, 2.0]]]), np.r_[np.zeros(len(xs)), math.pi / 2])
    fam = spanned(Family(root, 1.0, (0, 1), "bar"), {0: [[0.0, 4.0]], 1: [[4.0, 6.0]]})
    fs = FamilySet([fam])
    roads = [shapely.LineString(s.points).buffer(0.5, cap_style="flat") for s in family_strands(fs)]
    boundary = shapely.union_all(roads).buffer(1e-6)  # the roads' own footprint: every excursion is outside

    def outside(strands):
        fp = shapely.union_all([shapely.LineString(s.points).buffer(0.5, cap_style="flat") for s in strands])
        return float(shapely.difference(fp, boundary).area)

    wide = OrderingOptions(r_min=3.0, boundary=boundary, budget_outside=0.5, compare_unpruned=False)
    strands, rep = order_layer(fs, "improved", wide)
    assert len(strands) == 1 and rep.connections["lane"]["used"] == 1
    laid = outside(strands)
    assert laid > 4.0  # the lane blends over 10 mm (over 5 mm it would lay about 2.6 mm²)
    assert rep.budget["outside"]["spent"] >= laid - 0.05
    # a budget between the probe's price and the laid area: the lane no longer fits
    tight = replace(wide, budget_outside=0.12)
    strands, rep = order_layer(fs, "improved", tight)
    assert outside(strands) <= rep.budget["outside"]["limit"] + 1e-9
    assert rep.budget["outside"]["spent"] >= outside(strands) - 0.05


# ------------------------------------------------------------------------- memoised road sampling


def _segment_reference(real, e, frm, blend=None):
    """The road sampling :meth:`_Realiser.segment` memoises, written out without any cache."""
    from cam.ordering import sample_adaptive
    from geometry.bezier import eval_at

    fi, k, _s, ja, _jb, ua, ub = real.ctx.road[e][:7]
    du = ub - ua

    def curve(kk):
        sp = real.ctx.offsets[(fi, kk)]
        cp = sp.control_points()

        def f(u):
            seg, t = sp._split_param(np.asarray(u, float).ravel())
            return eval_at(cp, seg, t)
        return f

    def par(t):
        return ua + du * t if frm == ja else ub - du * t

    own = curve(k)
    if blend is None:
        return sample_adaptive(lambda t: own(par(t)), 0.0, 1.0, real.opts.chord_tol)[0], None
    src = curve(blend["from"])
    tt = np.linspace(0.0, 1.0, 65)
    q = own(par(tt))
    cum = np.r_[0.0, np.cumsum(np.hypot(*np.diff(q, axis=0).T))]
    s0, L = blend["done"], blend["length"]

    def f(t):
        t = np.asarray(t, float)
        sig = np.clip((s0 + np.interp(t, tt, cum)) / L, 0.0, 1.0)
        sig = 0.5 * (1.0 - np.cos(math.pi * sig))
        a, b = src(par(t)), own(par(t))
        return a + sig[:, None] * (b - a)

    return sample_adaptive(f, 0.0, 1.0, real.opts.chord_tol)[0], s0 + float(cum[-1])


def test_memoised_road_sampling_is_bit_for_bit_the_uncached_one():
    """Roads and lane blends over them, sampled through the realiser's memo (twice: the second time
    from the memo), equal the uncached sampling exactly, and the memo's arrays cannot be written."""
    from cam.ordering.realiser import _Realiser
    from cam.ordering.walk import _Ctx

    fs = FamilySet([rings(3, 1.0, radius=12.0), straight_family(3, 1.0)])
    G = build_graph(fs, True, r_min=3.0, turn_policy="auto")
    real = _Realiser(_Ctx(G), OrderingOptions(r_min=3.0, chord_tol=TOL))
    offsets = {k for (_, k) in real.ctx.offsets}
    n_blend = 0
    for _ in range(2):
        for e, (fi, k, _s, ja, jb, *_r) in enumerate(real.ctx.road):
            for frm in (ja, jb):
                want, _ = _segment_reference(real, e, frm)
                got = real.segment(e, frm)
                assert np.array_equal(got, want)
                for k_src in sorted({k - 1, k + 1} & offsets):
                    if (fi, k_src) not in real.ctx.offsets:
                        continue
                    for done, length in ((0.0, 4.0), (1.3, 2.5)):
                        b = {"from": k_src, "done": done, "length": length}
                        want, done_want = _segment_reference(real, e, frm, dict(b))
                        got = real.segment(e, frm, b)
                        assert np.array_equal(got, want) and b["done"] == done_want
                        n_blend += 1
    assert n_blend > 20 and len(real._at) > len(real._segs)
    assert not any(a.flags.writeable for a in real._at.values())


def _sample_adaptive_reference(f, u0, u1, tol, n0=8, max_rounds=24):
    """:func:`cam.ordering.sample_adaptive` as first written (np.linspace, np.diff, np.insert)."""
    u = np.linspace(u0, u1, n0 + 1)
    p = np.asarray(f(u), dtype=float)
    fr = np.array([0.25, 0.5, 0.75])
    for _ in range(max_rounds):
        du = np.diff(u)
        uq = (u[:-1, None] + du[:, None] * fr[None, :]).ravel()
        pq = np.asarray(f(uq), dtype=float).reshape(-1, 3, 2)
        a, b = p[:-1], p[1:]
        d = b - a
        ln = np.hypot(d[:, 0], d[:, 1])
        rel = pq - a[:, None, :]
        cross = np.abs(d[:, None, 0] * rel[..., 1] - d[:, None, 1] * rel[..., 0])
        dist = np.where(ln[:, None] > 1e-12, cross / np.maximum(ln[:, None], 1e-12),
                        np.hypot(rel[..., 0], rel[..., 1]))
        bad = dist.max(axis=1) > tol
        if not bad.any():
            break
        idx = np.flatnonzero(bad)
        u = np.insert(u, idx + 1, uq.reshape(-1, 3)[idx, 1])
        p = np.insert(p, idx + 1, pq[idx, 1], axis=0)
    return p, u


def test_sample_adaptive_is_bit_for_bit_the_plain_insert_version():
    """The trimmed sampler gives the very points and parameters of the np.insert one, on curves that
    need no refinement, a little and a lot (a cusp), forwards and on a sub-range, and with the round
    limit hit."""
    from cam.ordering import sample_adaptive
    from cam.ordering.sampling import _cubic

    rng = np.random.default_rng(7)
    cases = [np.array([[0, 0], [1, 0], [2, 0], [3, 0.0]]), np.array([[0, 0], [4, 4], [0, 4], [4, 0.0]])]
    cases += [rng.uniform(-10, 10, (4, 2)) for _ in range(20)]
    refined = 0
    for cp in cases:
        def f(t, cp=cp):
            return _cubic(cp, t)
        for u0, u1, tol, rounds in ((0.0, 1.0, 0.01, 24), (0.2, 0.7, 0.001, 24), (0.0, 1.0, 1e-6, 3)):
            want = _sample_adaptive_reference(f, u0, u1, tol, max_rounds=rounds)
            got = sample_adaptive(f, u0, u1, tol, max_rounds=rounds)
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
            refined += len(got[1]) > 9
    assert refined > 40


def test_report_of_a_straight_road_is_valid_json():
    """One straight road has no turn and no curvature: its radii are unbounded. The report says null
    (JSON has no inf; writing a plan's report failed on such a layer, issue #18)."""
    import json

    from cam.seeding import fit_root
    from geometry.families import Family, FamilySet

    root, _ = fit_root(np.column_stack([np.linspace(0, 40, 30), np.full(30, 5.0)]))
    fs = FamilySet([Family(root, 0.9, (0,), id="a")])
    _strands, rep = order_layer(fs, "improved", OrderingOptions(r_min=3.0))
    d = rep.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["turns"]["min_radius"] is None and d["strands"] == 1


def test_by_default_no_connection_lays_fiber_outside_the_part():
    """Lanes that run to a free edge: the default budget lets no U-turn bulge beyond it (issue 19: no fiber
    outside the slice), while with room past the ends the same lanes do turn back."""
    w, r_min, n, length = 0.9, 3.0, 10, 200.0  # long lanes: 2 % of their deposit would buy four turns outside
    fam = spanned(straight_family(n, w, length), {k: [[0.0, 3.0]] for k in range(n)})
    fs = FamilySet([fam])
    lo, hi = -n * w, n * w  # the offsets lie on one side of the root, whichever: room across, none along
    tight = shapely.box(-0.5, lo, length + 0.5, hi)  # the lane ends 0.5 mm from the edges
    strands, rep = GreedyTSP(OrderingOptions(r_min=r_min, boundary=tight, compare_unpruned=False,
                                             budget_alignment=None)).order_with_report(fs)
    inside = tight.buffer(0.5 * w + 1e-6)
    assert all(inside.contains(shapely.LineString(s.path())) for s in strands if len(s.points) > 1)
    roomy = shapely.box(-10, lo - 10, length + 10, hi + 10)
    more, _ = GreedyTSP(OrderingOptions(r_min=r_min, boundary=roomy, compare_unpruned=False,
                                        budget_alignment=None)).order_with_report(fs)
    assert len(more) < len(strands)  # the turns exist; only the edge stops them


def test_the_audits_batched_radii_and_samples_are_each_polylines_own_floats():
    """The audit measures its probes' radii and samples its roads and connections in batches (issue 21): the
    floats are bit for bit those of one polyline at a time (repeated points and short polylines included)."""
    from cam.metrics import ALIGNMENT_SPACING, sample_polyline
    from cam.ordering.sampling import _radius_near, _radius_near_many, _sample_polylines

    rng = np.random.default_rng(7)
    polys = []
    for _ in range(300):
        m = int(rng.integers(0, 50))
        q = np.cumsum(rng.normal(size=(m, 2)) * rng.choice([0.02, 0.3, 2.0]), axis=0)
        if m > 3 and rng.random() < 0.3:
            q[2] = q[1]
        polys.append(q)
    xy, t, k = _sample_polylines(polys, ALIGNMENT_SPACING)
    at = np.r_[0, np.cumsum(k)]
    probes = [(q, int(rng.integers(0, len(q))), len(q) - 1) for q in polys if len(q)]
    radii = _radius_near_many(probes)
    for i, q in enumerate(polys):
        a, b = sample_polyline(q, ALIGNMENT_SPACING)
        assert np.array_equal(xy[at[i]:at[i + 1]], a) and np.array_equal(t[at[i]:at[i + 1]], b)
    for (q, a, b), r in zip(probes, radii):
        assert r == _radius_near(q, [(a, b)])[0]


def test_connections_laying_more_outside_than_the_budget_are_dropped_and_could_never_be_used(mbb_layer):
    """The audit drops a connection (not a lane) whose own road lays more outside the part than the layer's
    whole outside budget before pricing it (``drop_outside``). It agrees with the exact accounting: it drops
    exactly the connections whose exact damage is over that limit, leaves every other verdict and damage
    as it was, and any walk through such a connection overspends (what connections lay outside adds up)."""
    from cam.ordering.audit import BUDGET_SLACK, _audit_graph, _spent
    from cam.ordering.realiser import _Realiser
    from cam.ordering.walk import _Ctx, _Walk

    opts = OrderingOptions(r_min=3.0, boundary=mbb_layer["polygon"], kind="fiber", field=mbb_layer["field"],
                           drop_outside=False)

    def audit(o):
        G = build_graph(mbb_layer["fitted"], True, r_min=3.0, turn_policy="auto", travel_edges=False)
        ctx = _Ctx(G)
        return _audit_graph(G, ctx, _Realiser(ctx, o), o, True), ctx

    exact, ctx = audit(opts)
    quick, _ = audit(replace(opts, drop_outside=True))
    lim = exact.budget.limits() + BUDGET_SLACK
    hopeless = {k for (k, _n), dm in exact.damage.items() if exact.kinds[k] != "lane" and dm[1] > lim[1]}
    assert len(hopeless) >= 10  # U-turns off the beam's edges, links across its holes
    assert {k for k, v in quick.verdict.items() if v == "budget"} == hopeless
    for k, v in exact.verdict.items():
        if k not in hopeless:
            assert quick.verdict[k] == v
    for key, dm in exact.damage.items():
        if key[0] not in hopeless:
            assert np.array_equal(quick.damage[key], dm)  # one process: the same floats
    # walks through random sets of the audited connections: each one through a dropped connection overspends
    rng = np.random.default_rng(7)
    ok = sorted((k for k, v in exact.verdict.items() if v == "ok"), key=lambda k: sorted(k))
    data = {frozenset((a, b)): d for a, b, d in ctx.G.edges(data=True) if d["kind"] == "connection"}
    through = 0
    for _ in range(300):
        pick = [ok[i] for i in rng.choice(len(ok), size=int(rng.integers(1, 6)), replace=False)]
        steps = []
        for k in pick:
            a, b = sorted(k)
            x = next(n for (k2, n) in exact.damage if k2 == k)
            y = b if x == a else a
            steps.append(("conn", ctx.index[x], ctx.index[y], data[k]))
        spent = _spent(_Walk([(steps[0][1], steps)], 0.0, 0), ctx, exact)
        if hopeless & set(pick):
            through += 1
            assert spent[1] > lim[1]
    assert through >= 50
