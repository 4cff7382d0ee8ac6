"""Automatic seeding (cam/seeding.py): skeleton-following roots, shared knots at junctions,
closed concentric families, coverage targets on the fixtures, determinism, files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, Polygon, box

from cam.seeding import (
    CONFIGURATIONS,
    SeedOptions,
    family_strands,
    fit_root,
    plot_seed,
    seed_layer,
    seed_to_file,
)
from geometry.errors import InputError
from geometry.family_file import familyset_from_dict, read_families

REPO = Path(__file__).resolve().parents[1]
W = 0.9


def _field_for(name):
    from geometry.field import OrientationField, load_field
    from geometry.parts import load_part

    if name == "mbb":
        part = load_part(REPO / "fixtures" / "mbb" / "too.npz")
        t = part.too
        return part.outline, OrientationField.from_grid(t.x, t.y, t.theta, density=t.density)
    from geometry.slicing import slice_part

    part = load_part(REPO / "fixtures" / "parts" / f"{name}.stl")
    layers = slice_part(part)
    poly = layers[len(layers) // 2].polygon
    fld = load_field(REPO / "fixtures" / "plate_hole" / "field.npz") if name == "plate_hole" else None
    return poly, fld


@pytest.fixture(scope="module")
def fixture_seeds():
    return {name: (_field_for(name)[0], seed_layer(*_field_for(name))) for name in ("mbb", "plate_hole", "l_bracket")}


# ------------------------------------------------------------------------------ root fit


def test_fit_root_meets_tolerance_with_few_knots():
    s = np.linspace(0, 2 * math.pi, 400)
    pts = np.column_stack([20 * s, 3 * np.sin(s)])
    spline, _ = fit_root(pts, tolerance=0.05)
    dense = spline.evaluate(np.linspace(0, spline.n_segments, 4000))
    d = shapely.distance(shapely.points(pts), shapely.LineString(dense))
    assert d.max() <= 0.05 + 1e-3
    assert spline.n_knots <= 12  # one sine period needs a handful of cubic pieces, not 400
    straight, _ = fit_root(np.column_stack([np.linspace(0, 50, 100), np.zeros(100)]), tolerance=0.05)
    assert straight.n_knots <= 4


def test_fit_root_places_required_knots():
    pts = np.column_stack([np.linspace(0, 60, 200), np.zeros(200)])
    spline, where = fit_root(pts, tolerance=0.1, required=[12.0, 41.0])
    assert np.allclose(spline.knots[where, 0], [12.0, 41.0], atol=0.35)


# ------------------------------------------------------------------------------ shapes


def test_rectangle_family_follows_centre_line():
    rect = box(0, 0, 40, 6)
    res = seed_layer(rect, None, road_width=W)
    fs = res.configurations["branches"]
    assert len(fs.families) == 1
    fam = fs.families[0]
    pts, _ = fam.root.sample(32)
    # The corner branches of the skeleton are pruned: the root is the centre line y = 3,
    # reaching (nearly) both short sides.
    assert np.abs(pts[:, 1] - 3.0).max() <= SeedOptions().fit_tolerance + 0.05
    assert pts[:, 0].min() < 1.5 and pts[:, 0].max() > 38.5
    # Offsets fill the width symmetrically: 6 mm holds 6 roads; the family lists k = -3..3 minus
    # whatever does not fit, so it is symmetric about the root.
    ks = np.array(fam.offsets)
    assert ks.min() == -ks.max() and ks.max() >= 2
    assert res.quality["branches"]["covered"] >= 0.88


def _road_lines(fs):
    """Median y (mm) of every kept road piece, sorted."""
    return np.sort([float(np.median(st.points[:, 1])) for st in family_strands(fs)])


def test_strip_four_roads_wide_seeds_four_roads_filling_it():
    # Centred offsets at k·w hold only 3 roads (3 w of 4 w) in a strip 4 w wide; offsets at
    # ±w/2, ±3w/2 from its centre line fill it exactly.
    res = seed_layer(box(0, 0, 40, 4 * W), None, road_width=W, configurations="branches")
    fs = res.configurations["branches"]
    assert len(fs.families) == 1 and len(fs.families[0].offsets) == 4
    assert np.allclose(_road_lines(fs), W * np.array([0.5, 1.5, 2.5, 3.5]), atol=0.05)
    # The root itself is one of them: the centre line moved by w/2.
    pts, _ = fs.families[0].root.sample(16)
    assert np.abs(np.abs(pts[:, 1] - 2 * W) - W / 2).max() <= 0.05
    q = res.quality["branches"]
    assert q["covered"] >= 0.97 and q["outside"] <= 0.01


def test_strip_three_roads_wide_stays_centred():
    res = seed_layer(box(0, 0, 40, 3 * W), None, road_width=W, configurations="branches")
    fs = res.configurations["branches"]
    fam = fs.families[0]
    assert fam.offsets == (-1, 0, 1)
    pts, _ = fam.root.sample(16)
    assert np.abs(pts[:, 1] - 1.5 * W).max() <= SeedOptions().fit_tolerance
    assert np.allclose(_road_lines(fs), W * np.array([0.5, 1.5, 2.5]), atol=0.05)


def test_strip_model_of_road_phases():
    from cam.seeding.phase import _strip_cover

    m = 0.1 * W
    r = np.array([2 * W, 1.5 * W, 3.0 * W, 0.4 * W])
    phases = np.array([0.0, 0.2 * W, 0.5 * W, 0.8 * W])
    covered, outside = _strip_cover(r, phases, W, m, (-20, 20))
    # 2 w half-width: 3 centred roads cover 3 w, 4 roads at ±w/2, ±3w/2 all 4 w.
    assert covered[0, 0] == pytest.approx(3 * W) and covered[2, 0] == pytest.approx(4 * W)
    # 1.5 w: 3 centred roads fill 3 w exactly; a half phase leaves room for 2 only.
    assert covered[0, 1] == pytest.approx(3 * W) and covered[2, 1] == pytest.approx(2 * W)
    # Mirror symmetry: phase δ and w - δ lay the same roads mirrored.
    assert np.allclose(covered[1], covered[3]) and np.allclose(outside[1], outside[3])
    # Roads never overhang by more than w/2 - margin, nor cover more than the strip.
    assert np.all(outside <= 2 * (W / 2 - m) + 1e-12) and np.all(covered <= 2 * r + 1e-12)
    # A strip narrower than a road (0.8 w): one centred road covers all of it and hangs 0.2 w over; a half
    # phase puts no road centre inside it (|±w/2| > r − margin), so it lays none.
    assert covered[0, 3] == pytest.approx(2 * r[3]) and outside[0, 3] == pytest.approx(W - 2 * r[3])
    assert covered[2, 3] == 0.0


def test_phase_profile_per_member_is_continuous():
    from cam.seeding.phase import _phase_profile

    opts = SeedOptions(road_width=W)
    x1 = np.arange(0.0, 30.0, W / 2)
    x2 = np.arange(33.0, 63.0, W / 2)
    pieces = [np.column_stack([x1, np.zeros_like(x1)]), np.column_stack([x2, np.zeros_like(x2)])]
    radii = [np.full(len(x1), 2 * W), np.full(len(x2), 1.5 * W)]
    delta = _phase_profile(pieces, radii, False, opts, 3)
    # The 4-road member takes a half phase, the 3-road one none (w/2 and -w/2 are the same road set
    # as 0 shifted by one; the nearest representative of 0 is 0 or w: a step of w/2 either way).
    assert delta[0] == pytest.approx(W / 2) and abs(delta[-1] - W / 2) == pytest.approx(W / 2)
    x = np.r_[x1, x2]
    ramp = max(6 * W, 2 * opts.root_radius)
    # A cosine ramp centred on the gap: smooth, no steeper than (w/2)·pi/(2·ramp).
    slope = np.abs(np.diff(delta) / np.diff(x))
    assert slope.max() <= (W / 2) * math.pi / (2 * ramp) * 1.05
    mid = 0.5 * (x1[-1] + x2[0])  # arc length = x here
    assert np.all(delta[x <= mid - ramp / 2] == delta[0]) and np.all(delta[x >= mid + ramp / 2] == delta[-1])
    # A closed stroke keeps one phase (its root must close).
    closed = _phase_profile(pieces, radii, True, opts, 3)
    assert np.all(closed == closed[0])


def _truss_junction():
    chord = box(0, 0, 80, 6)
    direction = np.array([math.cos(math.radians(35)), math.sin(math.radians(35))])
    start = np.array([40.0, 3.0])
    diagonal = shapely.LineString([start, start + 45 * direction]).buffer(2.5, cap_style="flat")
    return shapely.union(chord, diagonal).buffer(0)


@pytest.mark.parametrize("min_radius", [3.0, 0.0])
def test_truss_junction_families_share_control_points(min_radius):
    poly = _truss_junction()
    res = seed_layer(poly, None, road_width=W, min_radius=min_radius)
    fs = res.configurations["branches"]
    assert len(fs.families) >= 2
    assert fs.links, "a member ending at the junction must share a knot with the through member"
    for lk in fs.links:
        fa, fb = fs.family(lk.a[0]), fs.family(lk.b[0])
        pa, pb = fa.root.knots[lk.a[1]], fb.root.knots[lk.b[1]]
        assert np.allclose(pa, pb)
        da = fa.root.angles[lk.a[1]] - fb.root.angles[lk.b[1]] - (math.pi if lk.reversed else 0.0)
        assert abs(math.remainder(da, 2 * math.pi)) < 1e-9
        # The shared knot lies in the junction, not somewhere along a member.
        assert Point(pa).distance(Point(40, 3)) < 8.0
    # The linked families stay one variable set for the fitter: shared knots are counted once.
    vm = fs.variables()
    n_free = sum(int(f.root.free_mask().sum()) for f in fs.families)
    assert vm.size < n_free
    if min_radius > 0:
        # The merge bend onto the shared knot is an arc no tighter than r_min, not a kink.
        for f in fs.families:
            assert f.root.min_radius(64) >= min_radius


def test_junction_links_hold_when_the_through_root_is_moved_by_its_phase():
    # A chord 4 w wide: its family takes a half phase, so the member merging at the junction
    # bends onto a knot of a root that runs w/2 off the chord's centre line.
    chord = box(0, 0, 80, 4 * W)
    d = np.array([math.cos(math.radians(35)), math.sin(math.radians(35))])
    start = np.array([40.0, 2 * W])
    diagonal = shapely.LineString([start, start + 45 * d]).buffer(2.5, cap_style="flat")
    poly = shapely.union(chord, diagonal).buffer(0)
    res = seed_layer(poly, None, road_width=W, configurations="branches")
    fs = res.configurations["branches"]
    assert fs.links
    for lk in fs.links:
        fa, fb = fs.family(lk.a[0]), fs.family(lk.b[0])
        assert np.array_equal(fa.root.knots[lk.a[1]], fb.root.knots[lk.b[1]])
        da = fa.root.angles[lk.a[1]] - fb.root.angles[lk.b[1]] - (math.pi if lk.reversed else 0.0)
        assert abs(math.remainder(da, 2 * math.pi)) < 1e-9
    for f in fs.families:
        assert f.root.min_radius(64) >= SeedOptions().min_radius
    # The chord's roads sit at w/2, 3w/2, ... (4 of them), not at the centre line.
    pts = [st.points[(st.points[:, 0] > 10) & (st.points[:, 0] < 25)] for st in family_strands(fs)]
    ys = np.sort([float(np.median(p[:, 1])) for p in pts if len(p) >= 5])
    assert len(ys) == 4 and np.allclose(ys, W * np.array([0.5, 1.5, 2.5, 3.5]), atol=0.08)
    q = res.quality["branches"]
    assert q["covered"] >= 0.92 and q["overlap"] <= 0.01 and q["outside"] <= 0.01
    from geometry.family_file import familyset_to_dict

    again = seed_layer(poly, None, road_width=W, configurations="branches").configurations["branches"]
    assert json.dumps(familyset_to_dict(again)) == json.dumps(familyset_to_dict(fs))


def test_annulus_seeds_one_closed_family_of_concentric_offsets():
    ring = Point(0, 0).buffer(20, 256).difference(Point(0, 0).buffer(10, 256))
    res = seed_layer(ring, None, road_width=W)
    fs = res.configurations["loops"]
    closed = [f for f in fs.families if f.closed]
    assert len(closed) == 1
    fam = closed[0]
    # A round hole gets rings stepping outwards from a first ring as close to it as the road
    # lets it (r_min is far below the hole's 10 mm radius): w/2 plus the edge margin.
    assert fam.tags["source"] == "hole"
    assert len({int(np.sign(k)) for k in fam.offsets if k}) == 1
    radii = []
    for st in family_strands(fs):
        if st.source.startswith(fam.id + " "):
            r = np.hypot(st.points[:, 0], st.points[:, 1])
            assert r.std() < 0.02  # concentric circles
            radii.append(r.mean())
    radii = np.sort(radii)
    steps = np.diff(radii)
    assert len(radii) >= 9 and np.allclose(steps, W, atol=0.02)
    assert abs(radii[0] - (10 + 0.6 * W)) < 0.02 and radii[-1] < 20 - 0.1 * W
    assert res.quality["loops"]["covered"] >= 0.9


def _hole_families(fs):
    return [f for f in fs.families if f.tags.get("source") == "hole"]


def test_a_small_round_hole_gets_rings_from_as_close_as_r_min_lets_them():
    # A 5 mm hole (radius 2.5) in a 14 mm block, r_min 3 mm: the first ring sits at the smallest
    # radius the fiber turns at, r_min (1 + ROOT_RADIUS_MARGIN) = 3.15 mm, the others at +w;
    # every printed ring keeps r_min.
    from cam.seeding import ROOT_RADIUS_MARGIN

    poly = box(-7, -7, 7, 7).difference(Point(0, 0).buffer(2.5, 128))
    res = seed_layer(poly, None, road_width=W, configurations="loops")
    fs = res.configurations["loops"]
    (fam,) = _hole_families(fs)
    assert fam.closed
    r_first = SeedOptions().min_radius * (1 + ROOT_RADIUS_MARGIN)
    radii = []
    for st in family_strands(fs):
        if st.source.startswith(fam.id + " ") and st.closed:
            r = np.hypot(st.points[:, 0], st.points[:, 1])
            assert r.std() < 0.03
            radii.append(r.mean())
    radii = np.sort(radii)
    # (The cubic ring fitted at exactly r_first turns at about 3.12 mm somewhere: it is pushed out
    # until its root keeps r_first.)
    assert len(radii) >= 4 and r_first - 0.01 < radii[0] < r_first + 0.05
    assert np.allclose(np.diff(radii), W, atol=0.03)
    assert min(_span_radii(fam)) >= SeedOptions().min_radius
    # The skeleton loop's rings towards the hole turn tighter than r_min and were cut there: it
    # covered 0.78 of the block, the hole's rings 0.88 (its corners stay to the gap fill).
    assert res.quality["loops"]["covered"] >= 0.85


def test_hole_rings_reach_the_far_side_of_an_off_centre_hole_and_a_faceted_one():
    # No field: the rings reach out to the part's farthest point nearer to this hole than to any
    # other, not just max_offsets rings (capped at 12 they hid the skeleton loop, which gave up,
    # and left the far side empty: 0.62 of this box). A 24-facet hole reads its edge radius from
    # a fitted ring, not from the facet corners, and gets rings too.
    res = seed_layer(box(-15, -10, 15, 10).difference(Point(-8, 3).buffer(2.5, 128)), None,
                     road_width=W, configurations="loops")
    (fam,) = _hole_families(res.configurations["loops"])
    far = np.hypot(15 + 8, 10 + 3) - 2.5  # the farthest corner from the hole's edge
    assert max(abs(k) for k in fam.offsets) * W > far - 3 * W
    assert res.quality["loops"]["covered"] >= 0.93
    faceted = box(-7, -7, 7, 7).difference(Point(0, 0).buffer(2.5, 6))
    res = seed_layer(faceted, None, road_width=W, configurations="loops")
    (fam,) = _hole_families(res.configurations["loops"])
    assert min(_span_radii(fam)) >= SeedOptions().min_radius
    assert res.quality["loops"]["covered"] >= 0.85


def test_hole_rings_need_a_round_hole_and_a_field_round_it_for_two_rings():
    from shapely import affinity

    from geometry.field import OrientationField

    # Without r_min every convex hole could have rings; a triangle with tips rounded to 1 mm
    # (edge radius against an inscribed radius of 5.8 mm: 0.05) keeps the skeleton loops, which
    # fill it better (0.94 against 0.91 with rings).
    tri = Polygon([(-10, -5.8), (10, -5.8), (0, 11.5)]).buffer(-1.0).buffer(1.0, 64)
    res = seed_layer(box(-16, -10, 16, 16).difference(tri), None, road_width=W, min_radius=0.0,
                     configurations="loops")
    assert not _hole_families(res.configurations["loops"])
    # A long smooth hole is round enough (an ellipse 32 x 12 mm: 0.375): rings, and more covered.
    ell = affinity.scale(Point(0, 0).buffer(1.0, 128), 16, 6)
    res = seed_layer(box(-24, -12, 24, 12).difference(ell), None, road_width=W, configurations="loops")
    assert len(_hole_families(res.configurations["loops"])) == 1
    assert res.quality["loops"]["covered"] >= 0.94
    # A field that runs round the 5 mm hole out to radius `hoop` only, along x beyond.
    xs = np.linspace(-20, 20, 161)
    X, Y = np.meshgrid(xs, xs)
    hole = box(-12, -12, 12, 12).difference(Point(0, 0).buffer(2.5, 128))
    counts = {}
    for hoop in (3.6, 4.5):  # rings at 3.15, 4.05, ... mm radius: one ring round, or two
        theta = np.where(np.hypot(X, Y) < hoop, np.arctan2(Y, X) + np.pi / 2, 0.0)
        res = seed_layer(hole, OrientationField.from_grid(xs, xs, theta), road_width=W, configurations="loops")
        counts[hoop] = [len(f.offsets) for f in _hole_families(res.configurations["loops"])]
    assert counts[3.6] == [] and counts[4.5] == [2]


def test_no_rings_round_a_sharp_hole_or_one_the_field_crosses():
    from geometry.field import OrientationField

    tri = Polygon([(-4, -3), (4, -3), (0, 4)])
    res = seed_layer(box(-9, -9, 9, 9).difference(tri), None, road_width=W, configurations="loops")
    assert not _hole_families(res.configurations["loops"])  # tips: the skeleton loops fill it
    round_hole = box(-15, -10, 15, 10).difference(Point(0, 0).buffer(4, 128))
    along_x = OrientationField.uniform(0.0, bounds=(-20, -20, 20, 20))
    res = seed_layer(round_hole, along_x, road_width=W, configurations="loops")
    assert not _hole_families(res.configurations["loops"])  # tension along x: no rings
    xs = np.linspace(-20, 20, 81)
    X, Y = np.meshgrid(xs, xs)
    hoop = OrientationField.from_grid(xs, xs, np.arctan2(Y, X) + np.pi / 2)
    res = seed_layer(round_hole, hoop, road_width=W, configurations="loops")
    (fam,) = _hole_families(res.configurations["loops"])
    assert len(fam.offsets) >= 5  # the field runs round the hole: rings out to the plate's edges


def test_loops_move_a_member_between_hole_and_boundary_to_fill_it():
    # A frame with two holes, every member 4 w wide. The outer members (on one cycle) are moved
    # w/2 towards their hole: the cycle's rings and the outer walk's lay 4 roads across, not 3;
    # the middle member (between the two holes) keeps its centre line and 3 roads.
    t, length, height = 4 * W, 20.0, 15.0
    poly = (box(0, 0, 3 * t + 2 * length, 2 * t + height)
            .difference(box(t, t, t + length, t + height))
            .difference(box(2 * t + length, t, 2 * t + 2 * length, t + height)))
    res = seed_layer(poly, None, road_width=W, configurations="loops")
    fs = res.configurations["loops"]

    def crossings(a, b, origin):
        cut = shapely.LineString([a, b])
        out = []
        for st in family_strands(fs):
            hit = shapely.LineString(st.points).intersection(cut)
            for g in getattr(hit, "geoms", [hit]):
                if not g.is_empty:
                    out.append(float(np.dot(np.array([g.x, g.y]) - origin, np.subtract(b, a)) / np.linalg.norm(np.subtract(b, a))))
        return np.sort(out)

    top = crossings((t + length / 2, t + height - 1), (t + length / 2, 2 * t + height + 1), np.array([0.0, t + height]))
    assert np.allclose(top, W * np.array([0.5, 1.5, 2.5, 3.5]), atol=0.05), top
    middle = crossings((t + length - 1, t + height / 2), (2 * t + length + 1, t + height / 2), np.array([t + length, 0.0]))
    assert np.allclose(middle, W * np.array([1.0, 2.0, 3.0]), atol=0.05), middle
    # The loops still share the moved pieces' knots (reversed links onto identical knots).
    assert fs.links
    for lk in fs.links:
        assert np.array_equal(fs.family(lk.a[0]).root.knots[lk.a[1]], fs.family(lk.b[0]).root.knots[lk.b[1]])
    q = res.quality["loops"]
    assert q["covered"] >= 0.85 and q["overlap"] <= 0.01 and q["outside"] <= 0.02


def test_narrow_slice_warns_and_seeds_nothing():
    res = seed_layer(box(0, 0, 30, 0.6), None, road_width=W)
    assert any("narrower than one road" in w for w in res.warnings)
    assert all(len(fs.families) == 0 for fs in res.configurations.values())


def test_empty_slice_and_bad_input():
    res = seed_layer(Polygon(), None)
    assert all(len(fs.families) == 0 for fs in res.configurations.values())
    with pytest.raises(InputError):
        seed_layer(shapely.LineString([(0, 0), (1, 1)]), None)
    with pytest.raises(InputError):
        SeedOptions(road_width=0)


def test_huge_boundary_is_simplified():
    t = np.linspace(0, 2 * math.pi, 20000, endpoint=False)
    r = 15 + 0.02 * np.sin(397 * t)
    noisy = Polygon(np.column_stack([r * np.cos(t), r * np.sin(t)])).difference(Point(0, 0).buffer(5))
    res = seed_layer(noisy, None, road_width=W, max_boundary_vertices=4000)
    assert any("simplified" in w for w in res.warnings)
    assert res.quality["loops"]["covered"] >= 0.85


# ------------------------------------------------------------------------------ fixtures


# Covered fraction the radius rule (r_min = 3 mm) leaves: the MBB holes have corners far
# tighter than 3 mm, and the rings of "loops" stepping towards them are cut there. The void fill
# (last pass, roads parallel to their neighbours in what is left) and the outer walks' extra
# rings lift MBB loops 0.848 -> 0.859; its hole tips and truss nodes are voids a few mm across in
# which few pieces >= 4 w keep r_min and the alignment fit. The L bracket's 5 mm holes are round:
# their rings step outwards from a first ring at 3.15 mm radius (0.885 -> 0.910).
# The MBB branches: alignment first by default (misaligned corner roads are not laid), which leaves
# the beam's two sharp corners partly void (0.888 -> 0.893 with the void fill); each member's
# offsets at the lateral phase that fills it best (4 roads at ±w/2, ±3w/2 in a member 4 w wide,
# not 3 centred ones) lift it to 0.904, over the 90 % target.
COVERED_MIN = {("mbb", "loops"): 0.855}


@pytest.mark.parametrize("name", ["mbb", "plate_hole", "l_bracket"])
def test_coverage_targets_on_fixtures(fixture_seeds, name):
    _poly, res = fixture_seeds[name]
    for config in CONFIGURATIONS:
        q = res.quality[config]
        assert q["covered"] >= COVERED_MIN.get((name, config), 0.90), (config, q)
        assert q["overlap"] <= 0.05, (config, q)
        assert q["outside"] <= 0.03, (config, q)
        assert q["families"] >= 1 and q["knots"] >= 2


def _span_radii(fam, n=64):
    """Smallest radius of curvature (mm) of every kept span of every offset, sampled n per
    root segment (0 at a cusp)."""
    S = fam.root.n_segments
    out = []
    for k in fam.offsets:
        off = fam.offset(k)
        for u0, u1 in fam.tags["spans"][str(k)]:
            u = np.linspace(u0, u1, max(int(math.ceil((u1 - u0) * n)), 2) + 1)
            kappa = np.abs(off.curvature(np.mod(u, S) if fam.closed else u))
            kappa = np.where(np.isfinite(kappa), kappa, np.inf)
            out.append(1.0 / kappa.max() if kappa.max() > 0 else math.inf)
    return out


@pytest.mark.parametrize("name", ["mbb", "plate_hole"])
def test_kept_spans_and_roots_keep_the_minimum_radius(fixture_seeds, name):
    _poly, res = fixture_seeds[name]
    r_min = SeedOptions().min_radius
    for config in CONFIGURATIONS:
        for fam in res.configurations[config].families:
            radii = _span_radii(fam)
            assert radii and min(radii) >= 0.99 * r_min, (config, fam.id, min(radii))
            # The root itself keeps the radius everywhere, spans or not (the fitter moves it).
            u = np.linspace(0, fam.root.n_segments, 64 * fam.root.n_segments + 1)
            kappa = np.abs(fam.root.curvature(u))
            assert np.all(np.isfinite(kappa)) and 1.0 / kappa.max() >= r_min, (config, fam.id)


def test_min_radius_zero_keeps_tight_seeds():
    poly, fld = _field_for("mbb")
    res = seed_layer(poly, fld, SeedOptions(min_radius=0.0))
    radii = [r for c in CONFIGURATIONS for f in res.configurations[c].families for r in _span_radii(f)]
    # Without the rule, merge bends, loop corners and inner rings at the holes turn far tighter
    # than any fiber can, and the coverage is the unconstrained one.
    assert min(radii) < 0.5
    for config in CONFIGURATIONS:
        assert res.quality[config]["covered"] >= COVERED_MIN.get(("mbb", config), 0.90), res.quality[config]
    with pytest.raises(InputError):
        SeedOptions(min_radius=-1.0)


def test_alignment_first_defaults_trade_corner_coverage_for_alignment(fixture_seeds):
    """Coverage-first options (misaligned corner stretches kept, plug anywhere) cover more of the MBB
    but align worse (eq. 5) than the defaults, which drop road more than 40° (45° in the plug pass)
    off the field. (Two-round packing lifted the coverage-first options too: f 0.894 -> 0.946.)"""
    from cam.fitting import alignment_eq5

    poly, fld = _field_for("mbb")
    _poly, default = fixture_seeds["mbb"]
    loose = seed_layer(poly, fld, SeedOptions(misaligned_keep=6.0, plug_misalignment=math.pi / 2))
    f_default = alignment_eq5(default.configurations["branches"], fld)
    f_loose = alignment_eq5(loose.configurations["branches"], fld)
    assert f_default >= f_loose + 0.02, (f_default, f_loose)
    assert f_default >= 0.95
    assert loose.quality["branches"]["covered"] >= 0.90 > default.quality["branches"]["covered"] - 0.02


def test_mbb_pieces_are_few_and_long(fixture_seeds):
    """Every kept piece is a strand (a fiber cut): the MBB seeds at most 90 / 125 pieces (117 /
    122 before two-round packing and the 4 w piece minimum; 79 / 111 before the void fill, which
    may add at most 15 %) while keeping the earlier coverage
    (0.89 / 0.855) and alignment (f, eq. 5, >= 0.955); no piece is shorter than the minimum."""
    from cam.fitting import alignment_eq5

    _poly, fld = _field_for("mbb")
    _p, res = fixture_seeds["mbb"]
    bound = {"branches": (90, 0.89), "loops": (125, 0.855)}
    for config, (most, covered) in bound.items():
        q = res.quality[config]
        assert q["pieces"] <= most, (config, q["pieces"])
        assert q["covered"] >= covered, (config, q["covered"])
        assert alignment_eq5(res.configurations[config], fld) >= 0.955, config  # 0.960 before the void fill
        lengths = [s.length for s in res.strands[config]]
        assert min(lengths) >= 0.99 * res.options.piece_min, (config, min(lengths))


def test_void_fill_covers_more_within_the_piece_and_alignment_budget(fixture_seeds):
    """The last pass lays roads in the voids left (parallel to the nearest kept road): more covered
    on the MBB and the L bracket, at most 15 % more pieces, alignment (eq. 5) within 0.005, no
    more overlap than the tolerance allows, r_min and the piece minimum kept (tests above)."""
    from cam.fitting import alignment_eq5

    for name in ("mbb", "l_bracket"):
        poly, fld = _field_for(name)
        _p, with_fill = fixture_seeds[name]
        without = seed_layer(poly, fld, void_fill_families=0)
        gained = 0.0
        for config in CONFIGURATIONS:
            q0, q1 = without.quality[config], with_fill.quality[config]
            assert q1["covered"] >= q0["covered"] - 1e-9, (name, config)
            assert q1["pieces"] <= 1.15 * q0["pieces"], (name, config, q0["pieces"], q1["pieces"])
            assert q1["overlap"] <= q0["overlap"] + 0.002, (name, config)
            if fld is not None:
                f0 = alignment_eq5(without.configurations[config], fld)
                f1 = alignment_eq5(with_fill.configurations[config], fld)
                assert f1 >= f0 - 0.005, (name, config, f0, f1)
            gained = max(gained, q1["covered"] - q0["covered"])
        # The L bracket's rings round its holes leave little for the fill (0.004 in each configuration).
        assert gained >= {"mbb": 0.005, "l_bracket": 0.003}[name], name


def test_road_directions_follow_the_nearest_kept_road():
    from cam.seeding.packer import _Packer, _Samples
    from cam.seeding.voidfill import _RoadDirections

    packer = _Packer(box(0, 0, 40, 40), SeedOptions(road_width=W), None)
    t = np.linspace(0, 1, 120)
    a = np.column_stack([5 + 30 * t, np.full_like(t, 5.0)])  # along x
    b = np.column_stack([np.full_like(t, 35.0), 10 + 25 * t])  # along y
    packer.commit(_Samples(np.vstack([a, b]), np.array(["a k=0"] * 120 + ["b k=0"] * 120, dtype=object)))
    d = _RoadDirections(packer).direction(np.array([[20.0, 7.0], [33.0, 25.0], [5.0, 5.0]]))
    assert np.allclose(np.abs(d), [[1, 0], [0, 1], [1, 0]], atol=1e-9)


def test_two_round_packing_trades_slivers_for_long_roads(fixture_seeds):
    """Long pieces of every family first, short ones after: fewer pieces on the MBB branches than
    packing each family in one go (long_piece 0), with no less coverage and alignment."""
    from cam.fitting import alignment_eq5

    poly, fld = _field_for("mbb")
    # without forks, which change the strokes both ways are packed from (with them: 103 -> 89 pieces)
    two = seed_layer(poly, fld, fork_turn=0.0)
    one = seed_layer(poly, fld, long_piece=0.0, fork_turn=0.0)
    q1, q2 = one.quality["branches"], two.quality["branches"]
    assert q2["pieces"] <= 0.85 * q1["pieces"], (q1["pieces"], q2["pieces"])
    assert q2["covered"] >= q1["covered"] - 0.002, (q1["covered"], q2["covered"])
    assert alignment_eq5(two.configurations["branches"], fld) >= alignment_eq5(one.configurations["branches"], fld) - 0.002


def test_placing_again_grows_kept_pieces_instead_of_adding_new_ones():
    """A family placed again with its earlier spans (``prior``) grows them into free room: the
    offset stays one piece, and only the new road is returned for committing."""
    from cam.seeding.packer import _Candidate, _Packer
    from geometry.bezier import Spline
    from geometry.families import Family

    strip = box(0, -3, 60, 3)
    opts = SeedOptions(road_width=W, min_radius=0.0)
    root = Spline(np.array([[2.0, 0.0], [58.0, 0.0]]), np.zeros(2), np.full(2, 18.0), np.full(2, 18.0))
    fam = Family(root, W, (0,), id="s")
    packer = _Packer(strip, opts, None)
    spans, length, kept = packer.place(_Candidate(fam, [0], "branch"))
    assert len(spans[0]) == 1 and length == pytest.approx(56.0, abs=0.5)
    # Only the middle third was kept (and committed) before.
    middle = {0: [(0.33, 0.66, False)]}
    packer2 = _Packer(strip, opts, None)
    mid_pts = kept.xy[(kept.xy[:, 0] >= 2 + 0.33 * 56) & (kept.xy[:, 0] <= 2 + 0.66 * 56)]
    packer2.commit(type(kept)(mid_pts, np.full(len(mid_pts), "s k=0", dtype=object)))
    grown, new_len, new = packer2.place(_Candidate(fam, [0], "branch"), prior=middle)
    assert len(grown[0]) == 1  # one piece over the whole offset, not three
    u0, u1, _ = grown[0][0]
    assert u0 < 0.01 and u1 > 0.99
    assert new_len == pytest.approx(56.0 * 2 / 3, rel=0.05)
    assert not np.any((new.xy[:, 0] > 2 + 0.34 * 56) & (new.xy[:, 0] < 2 + 0.65 * 56))
    # Without the prior spans the committed middle is an obstacle: two pieces either side.
    split, _, _ = packer2.place(_Candidate(fam, [0], "branch"))
    assert len(split[0]) == 2


def test_fit_root_limits_curvature_at_a_corner():
    # An L-shaped centre line: a right-angle corner the fit must round to >= min_radius.
    a = np.column_stack([np.linspace(0, 30, 121), np.zeros(121)])
    b = np.column_stack([np.full(120, 30.0), np.linspace(0.25, 30, 120)])
    pts = np.vstack([a, b])
    r_min = 3.15
    spline, _ = fit_root(pts, tolerance=0.1, min_radius=r_min)
    u = np.linspace(0, spline.n_segments, 200 * spline.n_segments + 1)
    assert 1.0 / np.abs(spline.curvature(u)).max() >= r_min
    # Away from the corner the root still follows the polyline within the tolerance.
    far = np.hypot(pts[:, 0] - 30, pts[:, 1]) > 3 * r_min
    dense = spline.evaluate(np.linspace(0, spline.n_segments, 4000))
    d = shapely.distance(shapely.points(pts[far]), shapely.LineString(dense))
    assert d.max() <= 0.1 + 0.02
    # ... and the corner is cut not much more than by a circular arc of r_min, r_min (sqrt(2) - 1)
    # (smoothing spreads the turn a little more than an arc between straight legs would).
    cut = shapely.distance(shapely.Point(30, 0), shapely.LineString(dense))
    assert r_min * (math.sqrt(2) - 1) <= cut <= 1.6 * r_min * (math.sqrt(2) - 1)
    # Without the limit the corner stays sharp.
    sharp, _ = fit_root(pts, tolerance=0.1)
    u = np.linspace(0, sharp.n_segments, 200 * sharp.n_segments + 1)
    assert 1.0 / np.nanmax(np.abs(sharp.curvature(u))) < r_min


def test_configurations_differ(fixture_seeds):
    _poly, res = fixture_seeds["mbb"]
    a, b, c = (res.configurations[n] for n in ("branches", "loops", "field"))
    assert len({x.tags["configuration"] for x in (a, b, c)}) == 3
    # The field configuration lays every road along the field (and the void fill along its roads):
    # no skeleton family at all.
    assert c.families and all(f.tags["source"] in ("field", "void") for f in c.families)
    assert any(f.tags["source"] != "field" for f in a.families)
    # Qualitatively different: loops around the holes against open branch families.
    n_closed = [sum(f.closed for f in fs.families) for fs in (a, b)]
    assert n_closed[1] > n_closed[0]
    assert {f.tags["source"] for f in b.families} - {f.tags["source"] for f in a.families}


def test_spans_and_strands_agree(fixture_seeds):
    poly, res = fixture_seeds["mbb"]
    fs = res.configurations["loops"]
    for f in fs.families:
        assert set(f.tags["spans"]) == {str(k) for k in f.offsets}
    strands = family_strands(fs)
    pts = np.vstack([s.points for s in strands])
    margin = SeedOptions().margin
    inside = shapely.contains_xy(poly.buffer(-margin + 1e-3), pts[:, 0], pts[:, 1])
    assert inside.mean() > 0.995
    # Whole offsets cover more than the kept spans and leave the slice more often.
    whole = family_strands(fs, use_spans=False)
    assert sum(s.length for s in whole) > sum(s.length for s in strands)


def test_field_aware_seeding_is_aligned(fixture_seeds):
    from cam.metrics import alignment

    _poly, fld = _field_for("plate_hole")
    _p, res = fixture_seeds["plate_hole"]
    plain = seed_layer(_p, None, road_width=W, quality=False)
    for config in CONFIGURATIONS:
        assert alignment(res.strands[config], fld) > alignment(plain.strands[config], fld)
    assert alignment(res.strands["branches"], fld) >= 0.95



def test_branches_of_a_wide_part_with_a_field_is_the_field_configuration_renamed(fixture_seeds):
    """Where every part is wide and there is a field, ``branches`` lays no stroke, so seeded with ``field`` it is
    copied from it, renamed: exactly (family file, strand points and sources, quality) what it is seeded alone."""
    from cam.seeding.configurations import _seeds_like_field
    from geometry.family_file import familyset_to_dict

    poly, fld = _field_for("plate_hole")
    _p, both = fixture_seeds["plate_hole"]
    assert _seeds_like_field([(None, None, None, True)], fld, SeedOptions())
    assert not _seeds_like_field([(None, None, None, True)], None, SeedOptions())
    assert not _seeds_like_field([(None, None, None, True), (None, None, None, False)], fld, SeedOptions())
    alone = seed_layer(poly, fld, configurations=["branches"])
    assert list(both.configurations) == list(CONFIGURATIONS)
    a, b = familyset_to_dict(alone.configurations["branches"]), familyset_to_dict(both.configurations["branches"])
    assert json.dumps(a) == json.dumps(b)
    assert all(f["id"].startswith("b") for f in a["families"]) and a["families"]
    sa, sb = alone.strands["branches"], both.strands["branches"]
    assert len(sa) == len(sb) > 0
    assert all(np.array_equal(x.points, y.points) and x.source == y.source for x, y in zip(sa, sb))
    assert alone.quality["branches"] == both.quality["branches"]
    # nothing shared with the field configuration it was copied from
    fam_b, fam_f = both.configurations["branches"].families[0], both.configurations["field"].families[0]
    assert fam_b.root.knots is not fam_f.root.knots and fam_b.tags["spans"] is not fam_f.tags["spans"]
    assert sb[0].points is not both.strands["field"][0].points

def test_deterministic():
    poly = _truss_junction()
    a = seed_layer(poly, None)
    b = seed_layer(poly, None)
    from geometry.family_file import familyset_to_dict

    for c in CONFIGURATIONS:
        assert json.dumps(familyset_to_dict(a.configurations[c])) == json.dumps(familyset_to_dict(b.configurations[c]))


# ------------------------------------------------------------------------------ files


def test_seed_to_file_writes_family_file_and_preview(tmp_path):
    out = tmp_path / "seed.families.json"
    png = tmp_path / "seed.png"
    res = seed_to_file(REPO / "fixtures" / "parts" / "l_bracket.stl", None, 2, "loops", out, png)
    fs = read_families(out)
    assert [f.id for f in fs.families] == [f.id for f in res.configurations["loops"].families]
    assert fs.tags["configuration"] == "loops" and fs.tags["layer"] == 2
    assert png.stat().st_size > 10_000
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind
    with pytest.raises(InputError):
        seed_to_file(REPO / "fixtures" / "parts" / "l_bracket.stl", None, 999, "loops", out, None)
    with pytest.raises(InputError):
        seed_to_file(REPO / "fixtures" / "parts" / "l_bracket.stl", None, 0, "nope", out, None)


def test_family_file_round_trip_keeps_spans():
    res = seed_layer(_truss_junction(), None)
    from geometry.family_file import familyset_to_dict

    fs = res.configurations["branches"]
    back = familyset_from_dict(json.loads(json.dumps(familyset_to_dict(fs))))
    assert [f.tags["spans"] for f in back.families] == [f.tags["spans"] for f in fs.families]


def test_plot_seed(tmp_path):
    res = seed_layer(_truss_junction(), None)
    out = plot_seed(tmp_path / "p.png", res.polygon, res, "branches")
    assert out.stat().st_size > 10_000


def test_speed_helpers_match_their_reference_computations_bit_for_bit():
    """The packer's merged obstacle trees answer exactly like one tree of all points, and the
    refinement's offset points are exactly offset_spline(...).evaluate(u) (speed work must not
    change the seed by even float noise)."""
    from scipy.spatial import cKDTree

    from cam.seeding.offsets import _offset_points
    from cam.seeding.packer import _TreeStack
    from geometry.families import offset_spline

    rng = np.random.default_rng(7)
    stack, parts = _TreeStack(), []
    for size in (40, 7, 90, 3, 3, 200, 15):
        pts = rng.uniform(0.0, 20.0, (size, 2))
        stack.add(pts)
        parts.append(pts)
    assert sum(t.n for t in stack.trees) == sum(len(p) for p in parts)
    assert len(stack.trees) < len(parts)  # merged, not one per addition
    q = rng.uniform(-1.0, 21.0, (500, 2))
    d, _ = cKDTree(np.vstack(parts)).query(q, distance_upper_bound=0.8)
    free = stack.free(q, 0.8)
    assert np.array_equal(free, d >= 0.8) and 0 < free.sum() < len(q)

    theta = np.linspace(0.0, 1.5 * math.pi, 40)
    root, _ = fit_root(np.column_stack([10 * np.cos(theta), 10 * np.sin(theta)]), min_radius=3.0)
    u = np.linspace(0.0, root.n_segments, 97)
    ds = [-2.7, -0.9, 0.9, 1.8, 4.5]
    for d, got in zip(ds, _offset_points(root, ds, u)):
        assert np.array_equal(got, offset_spline(root, d).evaluate(u))


def test_more_speed_helpers_match_the_library_bit_for_bit():
    """The seeder's batched splits, fused Bernstein bases, row norms, cached offsets and their
    evaluation reproduce geometry.bezier / geometry.families exactly (family files must stay
    byte-identical)."""
    from cam.seeding.offsets import _Offsets, _curvature_cp, _evaluate_cp, _split_halves
    from cam.seeding.packer import _gradient
    from cam.seeding.roots import _bases, _fit_segment, _fit_segment_batch, _resample, _rowdot, _rownorm, _tangents
    from geometry.bezier import bernstein
    from geometry.families import offset_spline, split_segments

    rng = np.random.default_rng(11)
    t = np.r_[0.0, 1.0, 0.5, rng.uniform(0.0, 1.0, 500)]
    for d, got in enumerate(_bases(t)):
        assert np.array_equal(got, bernstein(t, d))
    v = rng.normal(size=(300, 2)) * np.logspace(-6, 6, 300)[:, None]
    assert np.array_equal(_rownorm(v), np.linalg.norm(v, axis=1))
    a, b = rng.normal(size=(400, 2)), rng.normal(size=(3, 400, 2))
    a[::3], b[:, ::4] = -0.0, 0.0  # signed zeros: np.sum starts from +0.0
    assert _rowdot(a, b).tobytes() == np.sum(a * b, axis=-1).tobytes()
    for n in (2, 3, 50):
        arc = np.cumsum(rng.uniform(0.1, 1.0, n))
        assert np.array_equal(_gradient(arc), np.gradient(arc))
    theta = np.linspace(0.0, 1.7 * math.pi, 60)
    pts = np.column_stack([10 * np.cos(theta), 7 * np.sin(theta)])
    for closed in (False, True):
        root, _ = fit_root(pts[:-1] if closed else pts, closed, tolerance=0.05)
        assert root.n_segments >= 6
        for trial in range(10):
            segs = rng.choice(root.n_segments, size=rng.integers(1, root.n_segments + 1), replace=False)
            (ref, ref_map), (got, got_map) = split_segments(root, segs), _split_halves(root, segs)
            assert np.array_equal(ref_map, got_map)
            for name in ("knots", "angles", "d_plus", "d_minus", "fixed_tangent", "fixed_knot"):
                assert np.array_equal(getattr(ref, name), getattr(got, name)), name
        # Segment fits in one batch are the fits one at a time (wrapping segments included).
        q, arc = _resample(pts[:-1] if closed else pts, 0.25, closed)
        total = arc[-1] + (np.linalg.norm(q[0] - q[-1]) if closed else 0.0)
        tang = _tangents(q, arc, 1.0, closed, total)
        ends = [(0, 9), (9, 40), (40, 41), (41, len(q) - 1)] + ([(len(q) - 5, 7)] if closed else [])
        batch = _fit_segment_batch(q, arc, ends, tang[[a for a, _ in ends]], tang[[b for _, b in ends]],
                                   closed, total, len(q))
        for (ia, ib), got in zip(ends, batch):
            assert got == _fit_segment(q, arc, ia, ib, tang[ia], tang[ib], closed, total, len(q))
        offs = _Offsets(root)
        u = rng.uniform(0.0, root.n_segments, 400)
        for d in (-2.7, 0.0, 0.9, 4.5):
            ref = offset_spline(root, d)
            got = offs.spline(d)
            assert np.array_equal(ref.params(), got.params())
            cp = offs.control_points(d)
            assert np.array_equal(cp, ref.control_points())
            assert np.array_equal(_evaluate_cp(cp, closed, u), ref.evaluate(u))
            assert np.array_equal(_curvature_cp(cp, closed, u), ref.curvature(u))


def _limit_curvature_reference(q, closed, radius, max_iter=300):
    """The curvature limiter as first written (whole (M, 2) arrays each pass): the seeder's
    column form must give the same samples bit for bit."""
    from cam.seeding.roots import _dilate, _window_index

    q = np.array(q, dtype=float)
    n = len(q)
    h = float(np.median(np.linalg.norm(np.diff(q, axis=0), axis=1)))
    coarse = max(1, int(round(0.5 * radius / max(h, 1e-9))))
    for stride in sorted({coarse, max(1, coarse // 2), max(1, coarse // 4), 1}, reverse=True):
        stride = min(stride, max(1, (n - 1) // 2))
        for _ in range(max_iter):
            lo, hi = _window_index(n, stride, closed)
            ab, bc, ac = q - q[lo], q[hi] - q, q[hi] - q[lo]
            cross = np.abs(ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0])
            den = np.linalg.norm(ab, axis=1) * np.linalg.norm(bc, axis=1) * np.linalg.norm(ac, axis=1)
            bad = np.where(den > 1e-18, 2.0 * cross / np.maximum(den, 1e-18), 0.0) > 1.0 / radius
            if not closed:
                bad[0] = bad[-1] = False
            if not bad.any():
                break
            mask = _dilate(bad, stride, closed)
            if not closed:
                mask[0] = mask[-1] = False
            if closed:
                pad = np.vstack([q[n - stride:], q, q[:stride]])
                c = np.vstack([np.zeros((1, 2)), np.cumsum(pad, axis=0)])
                avg = (c[2 * stride + 1:] - c[:-2 * stride - 1]) / (2 * stride + 1)
            else:
                idx = np.arange(n)
                hw = np.minimum(stride, np.minimum(idx, n - 1 - idx))
                c = np.vstack([np.zeros((1, 2)), np.cumsum(q, axis=0)])
                avg = (c[idx + hw + 1] - c[idx - hw]) / (2 * hw + 1)[:, None]
            q[mask] = avg[mask]
    return q


def test_curvature_limiter_matches_its_reference_bit_for_bit():
    from cam.seeding.roots import _limit_curvature, _resample

    square = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 12.0], [0.0, 12.0]])
    zigzag = np.column_stack([np.linspace(0.0, 40.0, 9), [0.0, 4.0] * 4 + [0.0]])
    for line, closed in ((square, True), (square, False), (zigzag, False)):
        q, _ = _resample(line, 0.25, closed)
        got = _limit_curvature(q, closed, 3.36)
        assert not np.array_equal(got, q)  # the corners were smoothed
        assert got.tobytes() == _limit_curvature_reference(q, closed, 3.36).tobytes()


def test_field_fill_reuses_streamlines_exactly():
    """A streamline traced before and cut where roads committed since come too close is the
    streamline traced again from scratch, point for point."""
    from cam.seeding.fieldfill import _streamlines, _traced_lines
    from cam.seeding.packer import _Packer, _Samples
    from geometry.field import OrientationField

    plate = box(0, 0, 60, 20)
    field = OrientationField.uniform(math.radians(10.0))
    packer = _Packer(plate, SeedOptions(road_width=W), field)
    grid = np.array([[5.0, 4.0], [5.0, 10.0], [30.0, 16.0], [50.0, 3.0]])
    top = np.arange(len(grid))
    traced = {}
    first = _traced_lines(top, grid, traced, field, packer, W, 200)
    assert not any(closed for _, closed in first)  # straight streamlines: no orbit
    first = [line for line, _ in first]
    assert all(np.array_equal(a, b) for a, b in zip(first, _streamlines(grid, field, packer, W, 200)))
    wall = np.column_stack([np.full(60, 40.0), np.linspace(0.0, 20.0, 60)])  # a road across the lines
    packer.commit(_Samples(wall, np.full(len(wall), "wall k=0", dtype=object)))
    again = [line for line, _ in _traced_lines(top, grid, traced, field, packer, W, 200)]
    fresh = _streamlines(grid, field, packer, W, 200)
    assert all(a.tobytes() == b.tobytes() for a, b in zip(again, fresh))
    assert sum(len(a) for a in again) < sum(len(a) for a in first)  # the wall did cut them


def test_configurations_seeded_alone_match_seeded_together(fixture_seeds):
    """``configurations`` seeds only the named ones, and each is exactly (family file and strand
    points) what it is when seeded with the others; unknown names are input errors."""
    from geometry.family_file import familyset_to_dict

    poly, fld = _field_for("mbb")
    _p, both = fixture_seeds["mbb"]
    cheap = _truss_junction()
    cheap_both = seed_layer(cheap, None, quality=False)
    for config in CONFIGURATIONS:
        for alone, together in ((seed_layer(poly, fld, configurations=[config]), both),
                                (seed_layer(cheap, None, quality=False, configurations=config), cheap_both)):
            assert list(alone.configurations) == [config] == list(alone.strands)
            assert json.dumps(familyset_to_dict(alone.configurations[config])) == \
                json.dumps(familyset_to_dict(together.configurations[config]))
            a, b = alone.strands[config], together.strands[config]
            assert len(a) == len(b) > 0
            assert all(np.array_equal(x.points, y.points) and x.source == y.source for x, y in zip(a, b))
        assert alone.quality[config]["pieces"] == together.quality[config]["pieces"]
    assert list(seed_layer(cheap, None, configurations=("loops", "branches")).configurations) == ["branches", "loops"]
    for bad in (["branches", "spirals"], [], "nope"):
        with pytest.raises(InputError) as err:
            seed_layer(cheap, None, configurations=bad)
        if bad:
            assert repr(bad[-1] if isinstance(bad, list) else bad) in str(err.value)


def test_trim_spans_to_radius_restores_r_min_after_a_phase_shift(fixture_seeds):
    """Shifting the MBB loops by w/2 tightens inner offsets below r_min; re-cutting the spans keeps every
    printed piece at r_min again, dropping only a little road."""
    from cam.alternation import phase_shift_families
    from cam.seeding import trim_spans_to_radius

    _poly, res = fixture_seeds["mbb"]
    opts = SeedOptions()
    shifted = phase_shift_families(res.configurations["loops"], 1, opts.w)
    before = [r for f in shifted.families for r in _span_radii(f)]
    assert min(before) < 0.99 * opts.min_radius
    trimmed = trim_spans_to_radius(shifted, opts)
    after = [r for f in trimmed.families for r in _span_radii(f)]
    assert after and min(after) >= 0.99 * opts.min_radius
    kept = sum(len(p.points) for p in family_strands(trimmed)) / sum(len(p.points) for p in family_strands(shifted))
    assert 0.8 < kept < 1.0


# ------------------------------------------------------------------------------ closed orbits


def _tangential_field(half: float = 25.0, step: float = 0.5):
    """Directions round the origin (a contour field of a ring)."""
    from geometry.field import OrientationField

    x = np.arange(-half, half + step / 2, step)
    X, Y = np.meshgrid(x, x)
    theta = np.arctan2(Y, X) + math.pi / 2
    return OrientationField.from_grid(x, x, theta)


def test_orbit_return_finds_one_turn_of_a_closed_streamline():
    from cam.seeding.fieldfill import _orbit_return

    t = np.arange(0.0, 2.5 * 2 * math.pi, 0.09)  # 2.5 turns of r = 10 at 0.9 mm steps
    circle = np.c_[10 * np.cos(t), 10 * np.sin(t)]
    j = _orbit_return(circle, 0.9)
    assert j is not None and abs(t[j] - 2 * math.pi) < 0.09
    assert _orbit_return(np.c_[np.arange(0.0, 50.0, 0.9), np.zeros(56)], 0.9) is None
    # a spiral drifting 2 mm a turn never comes back within a step of its seed
    spiral = np.c_[(10 + t / math.pi) * np.cos(t), (10 + t / math.pi) * np.sin(t)]
    assert _orbit_return(spiral, 0.9) is None
    # a U-turn whose return arm passes 0.8 mm from the seed heads back: not an orbit
    arm = np.arange(0.0, 20.0, 0.9)
    u = np.r_[np.c_[arm, np.zeros_like(arm)], np.c_[arm[::-1], np.full_like(arm, 0.8)]]
    assert _orbit_return(u, 0.9) is None
    # a small orbit (r = 1.5 mm, 3 mm across) is found too, to be judged by its length
    ts = np.arange(0.0, 4 * math.pi, 0.9 / 1.5)
    assert _orbit_return(np.c_[1.5 * np.cos(ts), 1.5 * np.sin(ts)], 0.9) is not None


def test_self_clear_keeps_a_winding_streamline_off_itself():
    from scipy.spatial import cKDTree

    from cam.seeding.fieldfill import _self_clear

    t = np.arange(-3 * math.pi, 3 * math.pi, 0.05)
    spiral = np.c_[(10 + 0.08 * t) * np.cos(t), (10 + 0.08 * t) * np.sin(t)]  # turns 0.5 mm apart
    seed = int(np.argmin(np.abs(t)))
    kept = _self_clear(spiral, seed, 0.8)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(kept, axis=0).T))])
    pairs = cKDTree(kept).query_pairs(0.8, output_type="ndarray")
    assert not len(pairs) or np.all(np.abs(s[pairs[:, 1]] - s[pairs[:, 0]]) <= 2.4)
    assert any(np.allclose(p, spiral[seed]) for p in kept)  # grown round the seed
    assert 0.9 * 2 * math.pi * 10 < s[-1] < 1.05 * 2 * math.pi * 10.5  # about one turn
    line = np.c_[np.arange(0.0, 30.0, 0.5), np.zeros(60)]
    assert np.array_equal(_self_clear(line, 10, 0.8), line)  # a straight streamline is kept whole
    assert np.array_equal(_self_clear(line, 0, 0.8), line) and np.array_equal(_self_clear(line, 59, 0.8), line)
    # a hairpin whose arms are 0.75 mm apart with samples staggered by half a step: point-to-point
    # the arms are 0.87 mm apart, but a road on one lies 0.75 mm from the other's centre line
    x = np.arange(0.0, 20.0, 0.9)
    hairpin = np.r_[np.c_[x, np.zeros_like(x)], [[20.3, 0.375]], np.c_[x[::-1] + 0.45, np.full_like(x, 0.75)]]
    kept = _self_clear(hairpin, 5, 0.8)
    assert len(kept) < 0.6 * len(hairpin)  # one arm and the bend, not both arms


def test_field_fill_seeds_closed_rings_on_a_closed_orbit_field():
    ring = Point(0, 0).buffer(20, 256).difference(Point(0, 0).buffer(6, 256))
    res = seed_layer(ring, _tangential_field(), SeedOptions(road_width=W, min_radius=3.0),
                     configurations=["field"])
    fs = res.configurations["field"]
    closed = [f for f in fs.families if f.closed]
    assert closed, [f.id for f in fs.families]
    q = res.quality["field"]
    assert q["covered"] >= 0.85 and q["overlap"] <= 0.01 and q["outside"] <= 0.01
    for st in family_strands(fs):
        if st.closed:
            r = np.hypot(st.points[:, 0], st.points[:, 1])
            assert r.std() < 0.1  # concentric with the hole


def test_traced_orbits_reused_from_the_cache_equal_a_fresh_trace():
    """Closed orbits cut by a road committed since come back open, exactly as traced afresh."""
    from cam.seeding.fieldfill import _traced_lines
    from cam.seeding.packer import _Packer, _Samples

    ring = Point(0, 0).buffer(20, 256).difference(Point(0, 0).buffer(6, 256))
    field = _tangential_field()
    packer = _Packer(ring, SeedOptions(road_width=W), field)
    grid = np.array([[8.0, 0.0], [12.0, 0.0], [0.0, 15.0], [-17.0, 0.0]])
    top = np.arange(len(grid))
    traced = {}
    first = _traced_lines(top, grid, traced, field, packer, W, 400)
    assert all(closed for _, closed in first)
    wall = np.column_stack([np.linspace(6.5, 19.5, 40), np.full(40, -3.0)])  # a radial road
    packer.commit(_Samples(wall, np.full(len(wall), "wall k=0", dtype=object)))
    again = _traced_lines(top, grid, traced, field, packer, W, 400)
    fresh = _traced_lines(top, grid, {}, field, packer, W, 400)
    assert [c for _, c in again] == [c for _, c in fresh]
    assert all(a.tobytes() == b.tobytes() for (a, _), (b, _) in zip(again, fresh))
    assert not all(c for _, c in again)  # the wall opened the orbits it crosses


def test_hole_ring_roots_keep_the_root_radius_on_the_l_bracket(fixture_seeds):
    from cam.seeding import ROOT_RADIUS_MARGIN

    _poly, res = fixture_seeds["l_bracket"]
    fams = _hole_families(res.configurations["loops"])
    assert len(fams) == 2  # its two 5 mm holes
    for fam in fams:
        u = np.linspace(0, fam.root.n_segments, 64 * fam.root.n_segments + 1)
        r = 1.0 / np.abs(fam.root.curvature(u)).max()
        assert r >= SeedOptions().min_radius * (1 + ROOT_RADIUS_MARGIN) * 0.999, (fam.id, r)
        assert min(_span_radii(fam)) >= SeedOptions().min_radius


def test_packer_caches_do_not_outlive_a_reused_family_id():
    """The field fill names a candidate by the count of families added so far, so a rejected
    candidate's id comes back on the next, different family. The packer's caches are keyed by id:
    a closed family placed under an open one's id must be placed as a fresh packer places it
    (before the fix the open family's samples and means were reused: a shape mismatch on a NIST
    FTC slice, silently wrong spans where the sample counts agreed)."""
    from cam.seeding import fit_root
    from cam.seeding.packer import _Candidate, _Packer
    from geometry.families import Family
    from geometry.field import OrientationField

    plate = box(0, 0, 60, 60)
    field = OrientationField.uniform(0.0)
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    ring, _ = fit_root(np.column_stack([30 + 15 * np.cos(t), 30 + 15 * np.sin(t)]), closed=True)
    line, _ = fit_root(np.column_stack([np.linspace(5, 55, 50), np.full(50, 30.0)]))
    ks = [0, 1, -1]

    def place(packer, root):
        return packer.place(_Candidate(Family(root, W, tuple(ks), id="ff7"), ks, "field"))

    fresh = place(_Packer(plate, SeedOptions(road_width=W), field), ring)
    reused = _Packer(plate, SeedOptions(road_width=W), field)
    place(reused, line)  # not committed: as a rejected candidate
    again = place(reused, ring)
    assert again[0] == fresh[0]
    assert again[1] == pytest.approx(fresh[1], rel=1e-12)


def _fork_polygon():
    """A stem 8 roads wide that splits into two arms 4 roads wide, each 25° off straight."""
    stem = box(0, -3.6, 50, 3.6)
    arms = []
    for sgn in (1, -1):
        d = np.array([math.cos(math.radians(25)), sgn * math.sin(math.radians(25))])
        s = np.array([48.0, sgn * 1.8])
        arms.append(shapely.LineString([s, s + 45 * d]).buffer(1.8, cap_style="flat"))
    return shapely.union_all([stem] + arms).buffer(0)


def test_fork_threads_lanes_from_the_stem_into_both_arms():
    poly = _fork_polygon()
    got = {}
    for turn in (math.radians(40), 0.0):  # forks on (an option, off by default) and off
        res = seed_layer(poly, None, road_width=W, min_radius=3.0, fork_turn=turn, configurations=["branches"])
        st = res.strands["branches"]
        # Lanes that run unbroken from the stem's far end into the far half of each arm.
        up = sum(1 for s in st if s.points[:, 0].min() < 10 and s.points[:, 1].max() > 15)
        down = sum(1 for s in st if s.points[:, 0].min() < 10 and s.points[:, 1].min() < -15)
        got[turn > 0] = (len(st), up, down, res.quality["branches"]["covered"], res.configurations["branches"])
    n_on, up_on, down_on, cov_on, fs_on = got[True]
    n_off, up_off, down_off, cov_off, _fs = got[False]
    # Without forks the stem continues into one arm only; the other arm's lanes start at the junction.
    assert up_off == 0 and down_off >= 3
    # With a fork, lanes of the stem's upper half bend into the upper arm: more threads, fewer pieces.
    assert up_on >= 2 and up_on + down_on > up_off + down_off
    assert n_on < n_off
    assert cov_on >= cov_off - 0.005
    forks = [f for f in fs_on.families if f.tags.get("fork")]
    assert len(forks) == 1 and len(forks[0].offsets) == 4  # the upper arm's four lanes of the stem's eight
    for f in fs_on.families:
        assert min(_span_radii(f)) >= 0.99 * 3.0


def _fork_into_node_polygon():
    """A stem 8 roads wide into a lower arm (15° off straight, the through stroke's) and an upper arm Q
    (30°, 4 roads, the fork's); Q ends at a second node N2, where it bends 35° into a member R of its own
    width (Q's own stroke runs on through N2) and a narrower member S leaves upwards. Returns (polygon, N2,
    Q's direction, R's direction)."""
    parts = [box(0, -3.6, 50, 3.6)]
    dirs = {}
    for sgn, a in ((1, 30.0), (-1, 15.0)):
        d = np.array([math.cos(math.radians(a)), sgn * math.sin(math.radians(a))])
        s = np.array([48.0, sgn * 1.8])
        parts.append(shapely.LineString([s, s + 45 * d]).buffer(1.8, cap_style="flat"))
        dirs[sgn] = (s + 45 * d, d)
    n2, dq = dirs[1]
    dr = np.array([math.cos(math.radians(-5.0)), math.sin(math.radians(-5.0))])
    ds = np.array([math.cos(math.radians(80.0)), math.sin(math.radians(80.0))])
    for d, length, half in ((dr, 40.0, 1.8), (ds, 25.0, 1.35)):
        parts.append(shapely.LineString([n2 - d, n2 + length * d]).buffer(half, cap_style="flat"))
    parts.append(Point(n2).buffer(2.2))
    return shapely.union_all(parts).buffer(0), n2, dq, dr


def test_fork_trim_lets_q_own_lanes_thread_its_far_node():
    """With ``fork_trim`` the fork's lanes end on Q before Q's far node and Q's own stroke lays Q's lanes
    through that node into R; without it the fork bends onto the stroke there and Q's own lanes start past
    the node, so none crosses it (the MBB's node at x ≈ 92 mm, where the top chord's lanes ended)."""
    poly, n2, dq, dr = _fork_into_node_polygon()

    def crossings(st, at, d):
        # Pieces that cross the member's normal line through ``at`` within the member (2.2 mm of its axis).
        hits = 0
        for s in st:
            along = (s.points - at) @ d
            lateral = np.abs((s.points - at) @ np.array([-d[1], d[0]]))
            sign = np.sign(along)
            if np.any((sign[:-1] != sign[1:]) & (lateral[:-1] < 2.2)):
                hits += 1
        return hits

    got = {}
    for trim in (False, True):
        res = seed_layer(poly, None, road_width=W, min_radius=3.0, fork_trim=trim, configurations=["branches"])
        st = res.strands["branches"]
        # Unbroken through N2: one piece crosses Q 2 mm before the node and R 10 mm past it.
        through = sum(1 for s in st if crossings([s], n2 - 2.0 * dq, dq) and crossings([s], n2 + 10.0 * dr, dr))
        stem_up = sum(1 for s in st if s.points[:, 0].min() < 10 and s.points[:, 1].max() > 15)
        got[trim] = (through, stem_up, res.quality["branches"]["covered"], res.configurations["branches"])
    assert got[False][0] == 0
    assert got[True][0] >= 2  # of Q's 4 lanes
    assert got[True][1] >= got[False][1]  # the fork still carries the stem's lanes into Q
    assert got[True][2] >= got[False][2] - 0.005
    for f in got[True][3].families:
        assert min(_span_radii(f)) >= 0.99 * 3.0
