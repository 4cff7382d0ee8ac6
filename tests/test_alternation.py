"""Tests for cam.alternation: configuration patterns and the half-spacing phase shift of offsets."""

from __future__ import annotations

import numpy as np
import pytest

from cam.alternation import (CHECK_STEP, layer_configurations, layer_phase, phase_shift_families, shift_signs,
                             trim_spans_to_slice)
from geometry.bezier import Spline
from geometry.errors import InputError
from geometry.families import Family, FamilySet, KnotLink, offset_spline

W = 0.9
AVAILABLE = ("branches", "loops")


# ------------------------------------------------------------------- patterns
@pytest.mark.parametrize("pattern,expected", [
    ("A", ["branches"] * 5),
    ("AB", ["branches", "loops"] * 2 + ["branches"]),
    ("BA", ["loops", "branches"] * 2 + ["loops"]),
    ("AAB", ["branches", "branches", "loops", "branches", "branches"]),
    ("loops", ["loops"] * 5),
    ("loops,branches", ["loops", "branches"] * 2 + ["loops"]),
])
def test_patterns_cycle_over_the_layers(pattern, expected):
    assert layer_configurations(5, pattern, AVAILABLE) == expected


@pytest.mark.parametrize("pattern,message", [
    ("", "empty"), ("ABC", "letters A–B"), ("ab", "neither letters"), ("A1", "neither letters"),
    ("loops,spirals", "unknown configuration"),
])
def test_bad_patterns_are_one_line_input_errors(pattern, message):
    with pytest.raises(InputError, match=message) as err:
        layer_configurations(3, pattern, AVAILABLE)
    assert "\n" not in str(err.value)


def test_the_seeder_offers_three_configurations():
    from cam.seeding import CONFIGURATIONS

    assert layer_configurations(4, "ABC", CONFIGURATIONS) == ["branches", "loops", "field", "branches"]
    assert layer_configurations(2, "loops,field", CONFIGURATIONS) == ["loops", "field"]


def test_phase_alternates_only_when_enabled():
    assert [layer_phase(i, True) for i in range(5)] == [0, 1, 0, 1, 0]
    assert [layer_phase(i, False) for i in range(5)] == [0] * 5


# ---------------------------------------------------------------- phase shift
def wavy(n=5):
    """A gentle open curve (mm) whose radius of curvature stays far above the offsets used here."""
    x = np.arange(n) * 10.0
    y = 2.0 * np.sin(x / 12.0)
    ang = np.arctan(2.0 / 12.0 * np.cos(x / 12.0))
    return Spline(np.stack([x, y], 1), ang, np.full(n, 3.3), np.full(n, 3.3))


def test_even_layers_are_an_unchanged_copy():
    fs = FamilySet([Family.open_family(wavy(), W, 2, 2, id="a")])
    same = phase_shift_families(fs, 4, W)
    assert same is not fs and same.families[0].root is not fs.families[0].root
    assert np.array_equal(same.families[0].root.params(), fs.families[0].root.params())
    assert "phase" not in same.tags


def test_every_offset_moves_by_half_a_spacing():
    fam = Family(wavy(), W, (-2, -1, 0, 1), id="a")
    fs = FamilySet([fam])
    shifted = phase_shift_families(fs, 1, W)
    g = shifted.families[0]
    side = np.sign(g.tags["phase_shift_mm"])
    assert g.offsets == fam.offsets and abs(g.tags["phase_shift_mm"]) == pytest.approx(W / 2)
    assert shifted.tags["phase"] == 0.5 and fs.families[0].tags == {}  # the input is untouched
    u = np.linspace(0.0, fam.root.n_segments, 81)
    for k in fam.offsets:
        # Offsetting the shifted root by k w is the original root offset by (k ± 1/2) w ...
        expect = offset_spline(fam.root, (k + side * 0.5) * W)
        assert np.allclose(g.offset(k).params(), expect.params(), atol=1e-9)
        # ... and the road really lies half a spacing from the unshifted road, on that side.
        p_old, p_new = fam.offset(k).evaluate(u), g.offset(k).evaluate(u)
        nearest = np.min(np.linalg.norm(p_new[:, None, :] - fam.offset(k).sample(64)[0][None], axis=2), axis=1)
        assert np.allclose(nearest[5:-5], W / 2, atol=0.02 * W)
        t, v = fam.offset(k).evaluate(u, 1), p_new - p_old
        assert np.all(side * (t[:, 0] * v[:, 1] - t[:, 1] * v[:, 0])[5:-5] > 0)


@pytest.mark.parametrize("reverse", [False, True])
def test_rings_move_away_from_their_centre_so_the_tightest_ring_loosens(reverse):
    root = Spline.circle((0.0, 0.0), 6.0, n_segments=8)
    ring = Family.closed_family(root.reversed() if reverse else root, W, n_inward=4)
    shifted = phase_shift_families(FamilySet([ring]), 3, W).families[0]
    for k in ring.offsets:
        r_old = np.linalg.norm(ring.offset(k).sample(32)[0], axis=1)
        r_new = np.linalg.norm(shifted.offset(k).sample(32)[0], axis=1)
        # Outward, whichever way the ring runs; Tiller–Hansen on 8 segments is within 2 % of w.
        assert np.allclose(r_new, r_old + W / 2, atol=0.02 * W)
    tightest = min(shifted.offset(k).min_radius() for k in ring.offsets)
    assert tightest > min(ring.offset(k).min_radius() for k in ring.offsets) + 0.4 * W


def linked_set():
    """A through family and two strokes merging on its middle knot: one plain, one reversed link."""
    trunk = Family.open_family(Spline(np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]]), np.zeros(3),
                                      np.full(3, 3.0), np.full(3, 3.0)), W, 2, 2, id="trunk")
    plain = Family.open_family(Spline(np.array([[0.0, -8.0], [10.0, 0.0]]), np.array([0.6, 0.0]),
                                      np.full(2, 4.0), np.full(2, 4.0)), W, 1, 1, id="plain")
    rev = Family.open_family(Spline(np.array([[20.0, 8.0], [10.0, 0.0]]), np.array([np.pi + 0.6, np.pi]),
                                    np.full(2, 4.0), np.full(2, 4.0)), W, 1, 1, id="rev")
    loose = Family.open_family(Spline(np.array([[0.0, 20.0], [20.0, 20.0]]), np.zeros(2), np.full(2, 6.0),
                                      np.full(2, 6.0)), W, 0, 3, id="loose")
    links = [KnotLink(("trunk", 1), ("plain", 1)), KnotLink(("trunk", 1), ("rev", 1), reversed=True)]
    return FamilySet([trunk, plain, rev, loose], links).synchronize()


def test_linked_families_move_together_and_keep_their_shared_knots_shared():
    fs = linked_set()
    signs, conflicts = shift_signs(fs, W)
    # Plain links move with the trunk, reversed ones the other way round; the straight loose one goes left.
    assert signs["plain"] == signs["trunk"] == -signs["rev"] and signs["loose"] == 1 and conflicts == 0
    shifted = phase_shift_families(fs, 1, W)
    roots = {f.id: f.root for f in shifted.families}
    # The shared knot moved half a spacing across the trunk and is one point with one tangent line.
    assert np.allclose(roots["trunk"].knots[1], [10.0, signs["trunk"] * W / 2])
    assert np.array_equal(roots["plain"].knots[1], roots["trunk"].knots[1])
    assert np.array_equal(roots["rev"].knots[1], roots["trunk"].knots[1])
    assert roots["plain"].angles[1] == roots["trunk"].angles[1]
    assert np.isclose(np.cos(roots["rev"].angles[1] - roots["trunk"].angles[1]), -1.0)
    assert shifted.knot_groups() == fs.knot_groups()
    # Re-synchronising changes nothing: the shift already kept linked values equal.
    again = shifted.copy().synchronize()
    for a, b in zip(again.families, shifted.families):
        assert np.array_equal(a.root.params(), b.root.params())
    # Every family's offsets moved by w/2, linked or not.
    for f, g in zip(fs.families, shifted.families):
        d = g.tags["phase_shift_mm"]
        assert abs(d) == pytest.approx(W / 2)
        assert np.allclose(g.root.knots, f.root.knots + d * f.root.normals(), atol=1e-12)


def test_contradicting_link_orientations_are_counted_and_synchronised():
    fs = linked_set()
    # A plain link between the strokes contradicts the two links through the trunk (plain vs reversed).
    fs.links.append(KnotLink(("plain", 0), ("rev", 0)))
    fs.synchronize()
    signs, conflicts = shift_signs(fs, W)
    assert conflicts == 1
    shifted = phase_shift_families(fs, 1, W)
    assert shifted.tags["phase_conflicts"] == 1
    for group in shifted.knot_groups():
        pts = np.array([shifted.family(fid).root.knots[k] for fid, k, _ in group])
        assert np.array_equal(pts, np.broadcast_to(pts[0], pts.shape))


# ------------------------------------------------------- shifted roads kept inside the slice
MARGIN = 0.1 * W


def straight(x0, x1, y, n=3):
    """A straight open root from (x0, y) to (x1, y), mm."""
    x = np.linspace(x0, x1, n)
    h = (x1 - x0) / (n - 1) / 3
    return Spline(np.stack([x, np.full(n, y)], 1), np.zeros(n), np.full(n, h), np.full(n, h))


def clearance(fs, polygon, n=400):
    """Smallest signed distance (mm, negative outside) of any kept road's centre line from the slice
    boundary, at ``n`` samples per root segment (far denser than the trim's own check)."""
    import shapely

    from cam.ordering import offset_pieces

    worst = np.inf
    for f in fs.families:
        for k, ranges in offset_pieces(f).items():
            for u0, u1 in ranges:
                p = f.offset(k).evaluate(np.linspace(u0, u1, max(int((u1 - u0) * n), 2)))
                d = shapely.distance(polygon.boundary, shapely.points(p))
                d[~shapely.contains_xy(polygon, p[:, 0], p[:, 1])] *= -1
                worst = min(worst, float(d.min()))
    return worst


def assert_spans_only_shrink(before, after):
    """Every kept piece of ``after`` lies inside a kept piece of the same offset of ``before``."""
    from cam.ordering import offset_pieces

    old = {f.id: (f, offset_pieces(f)) for f in before.families}
    for g in after.families:
        f, pieces = old[g.id]
        S = f.root.n_segments
        for k, ranges in offset_pieces(g).items():
            assert k in pieces
            for u0, u1 in ranges:
                inside = [a - 1e-9 <= u0 + s and u1 + s <= b + 1e-9
                          for a, b in pieces[k] for s in ((0.0, S, -S) if f.closed else (0.0,))]
                # A closed offset that was whole may be cut anywhere, its pieces wrapping past S.
                assert any(inside) or (f.closed and pieces[k] == [(0.0, float(S))] and u1 - u0 <= S)


@pytest.fixture(scope="module")
def seeded_plate():
    """A seeded 30 × 14 mm plate with a Ø6 hole, all three configurations (uniform field along x)."""
    from shapely.geometry import Point, box

    from cam.seeding import SeedOptions, seed_layer
    from geometry.field import OrientationField

    poly = box(0.0, 0.0, 30.0, 14.0).difference(Point(20.0, 7.0).buffer(3.0))
    return poly, seed_layer(poly, OrientationField.uniform(0.0), SeedOptions(road_width=W), quality=False)


def test_a_seeded_set_is_already_inside_and_comes_back_unchanged(seeded_plate):
    poly, res = seeded_plate
    for fs in res.configurations.values():
        same = trim_spans_to_slice(fs, poly, W)
        assert "slice_trimmed" not in same.tags
        assert [(f.id, f.offsets, f.tags) for f in same.families] == [(f.id, f.offsets, f.tags) for f in fs.families]
        assert same.links == fs.links


def test_shifted_seeded_roads_are_cut_back_inside_by_the_margin(seeded_plate):
    from cam.seeding import SeedOptions, trim_spans_to_radius

    poly, res = seeded_plate
    for name, fs in res.configurations.items():
        shifted = trim_spans_to_radius(phase_shift_families(fs, 1, W), SeedOptions(road_width=W))
        assert clearance(shifted, poly) < MARGIN  # the shift really pushes roads out: there is something to cut
        trimmed = trim_spans_to_slice(shifted, poly, W)
        assert trimmed.tags["slice_trimmed"] >= 1
        # Checked exactly on chords of at most w/10, a chord strays 1e-4 mm or less from these gentle roads.
        assert clearance(trimmed, poly) >= MARGIN - 1e-4, name
        assert_spans_only_shrink(shifted, trimmed)
        ids = {f.id for f in trimmed.families}
        assert all(lk.a[0] in ids and lk.b[0] in ids for lk in trimmed.links)


def test_a_ring_cut_once_keeps_one_piece_over_its_seam():
    """A ring pushed across a flat edge keeps the arc below the edge minus the margin, as one piece
    wrapping past u = S (the ring starts at angle 0, inside)."""
    from shapely.geometry import Point, box

    R, top = 8.0, 6.0
    poly = Point(0.0, 0.0).buffer(12.0, 256).intersection(box(-20.0, -20.0, 20.0, top))
    ring = Family(Spline.circle((0.0, 0.0), R, n_segments=8), W, (0,), id="ring")
    out = trim_spans_to_slice(FamilySet([ring]), poly, W)
    (u0, u1), = out.families[0].tags["spans"]["0"]
    S = ring.root.n_segments
    assert 0.0 < u0 < S < u1 < u0 + S
    # Kept arc: where R sin(phi) <= top - margin; the cut ends sit within one check step inside it.
    kept = R * (2 * np.pi - (np.pi - 2 * np.arcsin((top - MARGIN) / R)))
    length = ring.root.evaluate(np.linspace(u0, u1, 4000))
    length = np.linalg.norm(np.diff(length, axis=0), axis=1).sum()
    assert kept - 2 * CHECK_STEP * W - 0.02 <= length <= kept + 0.02
    assert clearance(out, poly) >= MARGIN - 1e-4


def test_short_pieces_empty_offsets_and_empty_families_are_dropped_with_their_links():
    from shapely.geometry import box

    poly = box(0.0, 0.0, 40.0, 10.0)
    # Offsets at y = 5 + k w: k = 5 is outside (9.5 mm, 0.5 from the top would do, so take 6: 10.4).
    main = Family(straight(2.0, 38.0, 5.0), W, (-2, -1, 0, 1, 6), id="main")
    # Only 2 mm of this road is inside: shorter than 4 w.
    stub = Family(straight(37.0, 60.0, 3.0), W, (0,), id="stub")
    gone = Family(straight(0.0, 40.0, 20.0), W, (0, 1), id="gone")
    fs = FamilySet([main, stub, gone], [KnotLink(("main", 2), ("gone", 0)), KnotLink(("main", 0), ("stub", 0))])
    out = trim_spans_to_slice(fs, poly, W)
    assert [f.id for f in out.families] == ["main"]
    assert out.families[0].offsets == (-2, -1, 0, 1) and out.links == []
    assert out.families[0].tags["spans"] == {str(k): [[0.0, 2.0]] for k in (-2, -1, 0, 1)}
    # With a 1 mm piece minimum the stub's 2 mm - margin inside is kept.
    kept = trim_spans_to_slice(fs, poly, W, piece_min=1.0)
    assert [f.id for f in kept.families] == ["main", "stub"] and len(kept.links) == 1
    (u0, u1), = kept.family("stub").tags["spans"]["0"]
    assert u0 == 0.0 and kept.family("stub").offset(0).evaluate(np.array([u1]))[0, 0] <= 40.0 - MARGIN


@pytest.mark.parametrize("gap,expect", [(0.62, "one more"), (0.55, "one fewer")])
def test_room_the_shift_leaves_takes_one_more_road_when_it_fits(gap, expect):
    """Roads gap·w from both long edges; the shift moves them w/2 up (left of +x). At 0.62 w every road
    stays ≥ 0.1 w inside and the room below takes one more; at 0.55 w the top road leaves and nothing
    fits below."""
    from shapely.geometry import box

    n = 3
    H = 2 * n * W + 2 * gap * W
    poly = box(0.0, 0.0, 40.0, H)
    fam = Family(straight(1.0, 39.0, H / 2), W, tuple(range(-n, n + 1)), id="f")
    shifted = phase_shift_families(FamilySet([fam]), 1, W)
    assert shifted.families[0].tags["phase_shift_mm"] == pytest.approx(W / 2)
    out = trim_spans_to_slice(shifted, poly, W, add_offsets=True)
    g = out.families[0]
    if expect == "one more":
        assert g.offsets == tuple(range(-n - 1, n + 1)) and out.tags["offsets_added"] == 1
        assert g.tags["spans"][str(-n - 1)] == [[0.0, float(fam.root.n_segments)]]
    else:
        assert g.offsets == tuple(range(-n, n)) and out.tags["offsets_added"] == 0
    assert clearance(out, poly) >= MARGIN - 1e-9
    # Without the option nothing is added.
    assert trim_spans_to_slice(shifted, poly, W).families[0].offsets == tuple(range(-n, n + (expect == "one more")))


def test_an_added_road_keeps_clear_of_other_families():
    """A second family runs where the added road would go on the right half: the added road stops short of it."""
    from shapely.geometry import box

    n, gap = 2, 0.62
    H = 2 * n * W + 2 * gap * W
    poly = box(0.0, -10.0, 40.0, H)
    fam = Family(straight(1.0, 39.0, H / 2), W, tuple(range(-n, n + 1)), id="f")
    # Its lowest road sits at y = gap w; after the shift one more fits at y = (gap - 1/2) w ... unless blocked.
    block = Family(straight(25.0, 39.0, (gap - 0.5) * W - 0.5 * W), W, (0,), id="block")
    shifted = phase_shift_families(FamilySet([fam, block]), 1, W)
    out = trim_spans_to_slice(shifted, poly, W, add_offsets=True)
    g = out.family("f")
    k_new = -n - 1
    assert k_new in g.offsets
    (u0, u1), = g.tags["spans"][str(k_new)]
    x_end = g.offset(k_new).evaluate(np.array([u1]))[0, 0]
    # The block (also shifted up by w/2) sits w/2 below the new road's line: the road stops before x = 25 - 0.88 w·cos.
    y_new = g.offset(k_new).evaluate(np.array([u0]))[0, 1]
    y_blk = out.family("block").offset(0).evaluate(np.array([0.0]))[0, 1]
    reach = np.sqrt(max((0.88 * W) ** 2 - (y_new - y_blk) ** 2, 0.0))
    assert x_end <= 25.0 - reach + 1e-9 and x_end >= 25.0 - reach - 2 * CHECK_STEP * W
