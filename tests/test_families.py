"""Tests for geometry.families: Tiller–Hansen offsets, error/flip reports, refinement, sharing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry.bezier import Spline
from geometry.families import (Family, FamilySet, KnotLink, offset_params_jacobian, offset_spline,
                               split_segments)


def wavy(n=5, seed=0):
    """A gentle open S-curve (mm): radius of curvature well above a few mm."""
    rng = np.random.default_rng(seed)
    x = np.arange(n) * 10.0
    y = 3.0 * np.sin(x / 12.0)
    ang = np.arctan(0.25 * np.cos(x / 12.0)) + rng.uniform(-0.05, 0.05, n)
    return Spline(np.stack([x, y], 1), ang, np.full(n, 3.3), np.full(n, 3.3))


# ------------------------------------------------------------------- offsets
@pytest.mark.parametrize("radius,w,rings", [(20.0, 1.0, 3), (8.0, 0.9, 4)])
def test_circle_offsets_are_circles_within_tolerance(radius, w, rings):
    fam = Family.closed_family(Spline.circle((1.0, 2.0), radius), w, n_inward=rings, n_outward=rings)
    assert fam.inward_sign == 1
    refined, where = fam.refine()
    tol = 0.02 * w
    reports = refined.report()
    assert all(r.max_error <= tol for r in reports.values())
    assert all(r.valid for r in reports.values())
    assert np.array_equal(refined.root.knots[where], fam.root.knots)
    for k in refined.offsets:
        p, _ = refined.offset(k).sample(64)
        r = np.linalg.norm(p - [1.0, 2.0], axis=1)
        # Inward (left of a CCW root) is smaller: R - k w. The root circle's own
        # Bézier error (0.027 % of R) adds to the offset tolerance.
        assert np.max(np.abs(r - (radius - k * w))) <= tol + 3e-4 * radius


def test_unrefined_coarse_circle_offsets_are_reported_as_straying():
    fam = Family.closed_family(Spline.circle(radius=10.0), 1.0, n_inward=2)
    reps = fam.report()
    assert reps[1].max_error > 0.02  # Tiller–Hansen on a 90° polygon is crude...
    assert reps[2].max_error > reps[1].max_error  # ...and worse further out
    assert fam.segments_to_refine().tolist() == [0, 1, 2, 3]


def test_straight_line_offsets_are_exact():
    line = Spline([[0, 0], [10, 0], [20, 0]], [0, 0, 0], [3, 4, 3], [3, 4, 3])
    fam = Family.open_family(line, 0.8, n_left=2, n_right=2)
    assert fam.offsets == (-2, -1, 0, 1, 2)
    for k, rep in fam.report().items():
        assert rep.max_error < 1e-9
        off = fam.offset(k)
        assert np.allclose(off.knots[:, 1], 0.8 * k)
        assert np.allclose(off.d_plus, line.d_plus)


def test_offset_is_c1_spline_with_shifted_knots():
    root = wavy()
    off = offset_spline(root, 1.5)
    assert np.allclose(off.knots, root.knots + 1.5 * root.normals())
    assert np.array_equal(off.angles, root.angles)
    cp = off.control_points()
    # C1 at interior knots: handles on either side are collinear.
    a = cp[:-1, 3] - cp[:-1, 2]
    b = cp[1:, 1] - cp[1:, 0]
    assert np.allclose(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], 0.0, atol=1e-12)


def test_moving_a_root_control_point_moves_every_offset():
    fam = Family.open_family(wavy(), 1.0, n_left=2, n_right=1)
    before = {k: s.control_points() for k, s in fam.offset_splines().items()}
    fam.root.knots[2] += [0.5, -0.3]
    fam.root.angles[2] += 0.1
    after = fam.offset_splines()
    for k in fam.offsets:
        moved = np.abs(after[k].control_points() - before[k]).max(axis=(1, 2)) > 1e-9
        # Only the two segments touching knot 2 change (local control, §2.1).
        assert moved.tolist() == [False, True, True, False]


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 10_000), st.floats(-2.0, 2.0).filter(lambda d: abs(d) > 1e-3), st.booleans())
def test_offset_params_jacobian_matches_finite_differences(seed, d, closed):
    rng = np.random.default_rng(seed)
    if closed:
        root = Spline.circle(radius=rng.uniform(6, 15), n_segments=int(rng.integers(3, 7)))
        root.angles += rng.uniform(-0.2, 0.2, root.n_knots)
        root.d_plus *= rng.uniform(0.7, 1.3, root.n_knots)
    else:
        root = wavy(int(rng.integers(2, 6)), seed)
    J = offset_params_jacobian(root, d).toarray()
    x = root.params()
    eps = 1e-6
    fd = np.empty_like(J)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        fd[:, i] = (offset_spline(root.with_params(x + e), d).params()
                    - offset_spline(root.with_params(x - e), d).params()) / (2 * eps)
    assert np.allclose(J, fd, atol=1e-6)


def test_degenerate_middle_leg_offsets_like_a_triangle():
    # Handles meet in one point: the control polygon is a triangle, whose
    # offset legs meet in one point too (Tiller–Hansen), so both inner control
    # points of the offset coincide. (Near such a polygon the construction is
    # discontinuous, so no finite-difference check here.)
    root = Spline([[0, 0], [10, 10]], [0.0, np.pi / 2], [10.0, 5.0], [5.0, 10.0])
    off = offset_spline(root, 0.5).control_points()[0]
    assert np.allclose(off[1], off[2])
    assert np.allclose(off[1], [10.0 - 0.5, 0.5])
    assert np.isfinite(offset_params_jacobian(root, 0.5).toarray()).all()


@pytest.mark.parametrize("clockwise", [False, True])
def test_closed_family_inward_and_outward(clockwise):
    root = Spline.circle(radius=10.0, n_segments=8)
    if clockwise:
        root = root.reversed()
    fam = Family.closed_family(root, 1.0, n_inward=2, n_outward=1)
    areas = {k: abs(fam.offset(k).signed_area()) for k in fam.offsets}
    inward = [fam.inward_sign * 1, fam.inward_sign * 2]
    outward = -fam.inward_sign
    assert areas[inward[0]] < areas[0] and areas[inward[1]] < areas[inward[0]]
    assert areas[outward] > areas[0]
    assert len(fam.offsets) == 4


# ---------------------------------------------------------- flips & trimming
def test_inward_offsets_beyond_radius_are_flagged_and_trimmed():
    fam = Family.closed_family(Spline.circle(radius=2.0, n_segments=4), 1.0, n_inward=4)
    reps = fam.report()
    assert not reps[1].flipped.any()
    for k in (2, 3, 4):  # distance >= radius: the offset would turn inside out
        assert reps[k].flipped.all()
        assert fam.offset_pieces(k) == []
    assert len(fam.offset_pieces(1)) == 1 and fam.offset_pieces(1)[0].closed


def test_tight_bend_is_trimmed_not_looped():
    # A hairpin: straight, 180° turn of radius ~2.5 mm, straight back.
    r = 2.5
    h = 4.0 / 3.0 * np.tan(np.pi / 8) * r
    knots = [[-10, 0], [0, 0], [r, r], [0, 2 * r], [-10, 2 * r]]
    ang = [0.0, 0.0, np.pi / 2, np.pi, np.pi]
    root = Spline(knots, ang, [3, h, h, 3, 3], [3, 3, h, h, 3])
    fam = Family.open_family(root, 1.0, n_left=3)
    reps = fam.report()
    assert not reps[1].flipped.any() and not reps[2].flipped.any()
    assert reps[3].flipped[1] and reps[3].flipped[2]  # 3 mm > 2.5 mm radius, in the bend
    assert not reps[3].flipped[0] and not reps[3].flipped[3]
    pieces = fam.offset_pieces(3)
    assert [p.n_segments for p in pieces] == [1, 1]
    # No surviving piece runs backwards against the root.
    for p in pieces:
        assert p.min_radius() > 0.1


def test_crossing_offsets_are_reported_as_self_intersecting():
    # A peanut with a 3 mm waist: its 2 mm inward ring crosses itself at the
    # waist although no segment is curved tighter than 3 mm (no local flip).
    knots = [(-14, 0), (-8, -6), (0, -1.5), (8, -6), (14, 0), (8, 6), (0, 1.5), (-8, 6)]
    ang = [-np.pi / 2, 0, 0, 0, np.pi / 2, np.pi, np.pi, np.pi]
    root = Spline(knots, ang, [3.3, 3, 3, 3.3, 3.3, 3, 3, 3.3], [3.3, 3.3, 3, 3, 3.3, 3.3, 3, 3], closed=True)
    assert root.min_radius() >= 2.5
    fam = Family.closed_family(root, 1.0, n_inward=2)
    rep = fam.report()
    assert not rep[1].self_intersecting and rep[1].valid
    assert rep[2].self_intersecting and not rep[2].flipped.any()
    assert not rep[2].valid


def test_split_segments_mapping():
    root = wavy(6)
    new, mapping = split_segments(root, [1, 3])
    assert new.n_segments == root.n_segments + 2
    assert np.allclose(new.knots[mapping], root.knots)
    assert mapping.tolist() == [0, 1, 3, 4, 6, 7]


# -------------------------------------------------------------------- sharing
def two_trusses():
    a = Spline([[0, 0], [10, 0], [20, 0], [30, 5]], [0, 0, 0, 0.5], [3, 3, 3, 3], [3, 3, 3, 3])
    b = Spline([[0, 10], [10, 0.5], [20, 0.2], [25, -10]], [-0.7, 0.1, 0.2, -1], [2, 2, 2, 2], [2, 2, 2, 2])
    return FamilySet([Family(a, 1.0, (0, 1, 2), id="A"), Family(b, 1.0, (-1, 0), id="B")],
                     [KnotLink(("A", 1), ("B", 1)), KnotLink(("A", 2), ("B", 2))])


def test_shared_segment_has_identical_geometry():
    fs = two_trusses().synchronize()
    assert fs.shared_segments() == [(("A", 1), ("B", 1), False)]
    ca, cb = fs.family("A").root.control_points(), fs.family("B").root.control_points()
    assert np.array_equal(ca[1], cb[1])
    ka = fs.family("A").root.segment_curvatures(17)[1]
    kb = fs.family("B").root.segment_curvatures(17)[1]
    assert np.array_equal(ka, kb)
    # Unshared segments keep their own shape.
    assert not np.allclose(ca[0], cb[0])


def test_moving_a_shared_knot_moves_both_families():
    fs = two_trusses().synchronize()
    fs.move_knot("B", 2, [21.0, 1.5])
    assert np.array_equal(fs.family("A").root.knots[2], [21.0, 1.5])
    assert np.array_equal(fs.family("B").root.knots[2], [21.0, 1.5])
    fs.set_tangent("A", 1, 0.3)
    assert fs.family("B").root.angles[1] == 0.3
    # The offsets of both families follow.
    assert np.allclose(fs.family("A").offset(1).knots[2], [21.0, 1.5] + fs.family("A").root.normals()[2])
    assert np.array_equal(fs.family("A").root.control_points()[1], fs.family("B").root.control_points()[1])


def test_reversed_link_shares_the_segment_backwards():
    base = two_trusses()
    c = base.family("B").root.reversed()  # B's knots 1, 2 become 2, 1
    fs = FamilySet([base.family("A"), Family(c, 1.0, (0,), id="C")],
                   [KnotLink(("A", 1), ("C", 2), True), KnotLink(("A", 2), ("C", 1), True)]).synchronize()
    assert fs.shared_segments() == [(("A", 1), ("C", 1), True)]
    ca = fs.family("A").root.control_points()[1]
    cc = fs.family("C").root.control_points()[1]
    assert np.allclose(cc[::-1], ca, atol=1e-12)
    fs.move_knot("A", 1, [9.0, -1.0])
    assert np.array_equal(fs.family("C").root.knots[2], [9.0, -1.0])


def test_contradictory_or_dangling_links_raise():
    with pytest.raises(ValueError, match="contradictory"):
        FamilySet(two_trusses().families, [KnotLink(("A", 1), ("B", 1)), KnotLink(("A", 1), ("B", 1), True)]
                  ).synchronize()
    with pytest.raises(ValueError, match="unknown family"):
        FamilySet(two_trusses().families, [KnotLink(("A", 1), ("Z", 1))])
    with pytest.raises(ValueError, match="knot 9"):
        FamilySet(two_trusses().families, [KnotLink(("A", 9), ("B", 1))])


def test_variables_count_shared_once_and_skip_fixed():
    fs = two_trusses().synchronize()
    vm = fs.variables()
    # 2 open families x 4 knots x 5 params, minus 2 unused end handles each,
    # minus the shared knots' position+angle (2 x 3) and the shared segment's two handles.
    assert vm.size == 40 - 4 - 6 - 2
    fs.family("A").root.fixed_knot[0] = True
    fs.family("B").root.fixed_tangent[2] = True  # shared knot: fixes it for A too
    vm2 = fs.variables()
    assert vm2.size == vm.size - 2 - 1
    assert "A.k2.angle" not in vm2.names
    # Expanding the current values reproduces every family exactly.
    for f, p in zip(fs.families, vm2.expand(vm2.x0)):
        assert np.array_equal(p, f.root.params())
    # One shared variable drives both families.
    j = vm2.names.index("A.k1.x")
    x = vm2.x0.copy()
    x[j] += 0.25
    moved = fs.with_variables(vm2, x)
    assert moved.family("A").root.knots[1, 0] == moved.family("B").root.knots[1, 0] == 10.25
    assert moved.family("A").root.knots[0, 0] == 0.0


def test_fixed_knot_wins_in_synchronize():
    fs = two_trusses()
    fs.family("B").root.fixed_knot[1] = True
    fs.synchronize(("A", 1))
    assert np.array_equal(fs.family("A").root.knots[1], [10.0, 0.5])
    assert fs.family("A").root.fixed_knot[1]


def test_familyset_refine_keeps_shared_segments_identical():
    fs = two_trusses()
    fs.families[0] = Family(fs.family("A").root, 1.0, (0, 1, 2, 3), id="A")
    fs.family("A").root.angles[1] = 0.4  # bend the shared segment so offsets need refining
    fs.synchronize(("A", 1))
    out = fs.refine(tol=0.002)
    na, nb = out.family("A").root.n_segments, out.family("B").root.n_segments
    assert na > 3 and nb > 3
    shared = out.shared_segments()
    assert len(shared) >= 2
    for (fa, sa), (fb, sb), rev in shared:
        assert not rev
        assert np.array_equal(out.family(fa).root.control_points()[sa], out.family(fb).root.control_points()[sb])
    assert all(r.max_error <= 0.002 for f in out.families for r in f.report().values())
