"""Tests for cam.alternation: configuration patterns and the half-spacing phase shift of offsets."""

from __future__ import annotations

import numpy as np
import pytest

from cam.alternation import layer_configurations, layer_phase, phase_shift_families, shift_signs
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
