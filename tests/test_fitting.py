"""Fitting families to the orientation field under r_min (cam/fitting.py, paper §2.3)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import shapely

from cam.fitting import (FitOptions, InfeasibleFit, alignment_eq5, family_spans, fit_cache_key, fit_families,
                         fit_family_file, fit_layers, offset_min_radii)
from cam.fitting.problem import _Problem
from cam.fitting.solvers import _back_off
from geometry.bezier import Spline
from geometry.families import Family, FamilySet, KnotLink
from geometry.family_file import read_families, write_families
from geometry.field import OrientationField, load_field
from geometry.parts import read_too, too_outline

from tests.conftest import FIXTURES

MBB = FIXTURES / "mbb"


def straight_set(n_left=2, n_right=2, length=30.0, knots=4) -> FamilySet:
    xs = np.linspace(0.0, length, knots)
    h = length / (knots - 1) / 3
    root = Spline(np.column_stack([xs, np.zeros(knots)]), np.zeros(knots), np.full(knots, h), np.full(knots, h))
    return FamilySet([Family.open_family(root, 0.9, n_left, n_right, id="line")])


def arc_set(radius=8.0, n=2, knots=5, span=np.pi) -> FamilySet:
    """An open root along a half circle (counter-clockwise) around the origin, offsets -n..n."""
    ang = np.linspace(-span / 2, span / 2, knots)
    pts = radius * np.column_stack([np.cos(ang), np.sin(ang)])
    h = 4.0 / 3.0 * np.tan(span / (knots - 1) / 4) * radius
    root = Spline(pts, ang + np.pi / 2, np.full(knots, h), np.full(knots, h))
    return FamilySet([Family.open_family(root, 0.9, n, n, id="arc")])


def circular_field(center=(0.0, 0.0), extent=20.0) -> OrientationField:
    """Road direction tangent to circles around ``center`` (mm)."""
    cx, cy = center
    return OrientationField.from_function(lambda p: np.arctan2(p[:, 1] - cy, p[:, 0] - cx) + np.pi / 2,
                                          (cx - extent, cy - extent, cx + extent, cy + extent), 0.25)


def eq5_reference(fs: FamilySet, field, n=16) -> float:
    """Eq. 5 straight from Family.offset / Spline.evaluate, independent of the fitter's sampling code."""
    dots = []
    for fam in fs.families:
        for k in fam.offsets:
            off = fam.offset(k)
            u = (np.arange(off.n_segments)[:, None] + (np.arange(n) + 0.5)[None, :] / n).ravel()
            d1 = off.evaluate(u, 1)
            t = d1 / np.linalg.norm(d1, axis=1)[:, None]
            dots.append(np.abs(np.sum(t * field.direction(off.evaluate(u)), axis=1)))
    return float(np.concatenate(dots).mean())


@pytest.fixture(scope="module")
def mbb():
    fs = read_families(MBB / "families.json")
    field = load_field(MBB / "too.npz")
    outline = too_outline(read_too(MBB / "too.npz"))
    return fs, field, outline


@pytest.fixture(scope="module")
def mbb_fit(mbb):
    fs, field, outline = mbb
    return fit_families(fs, field, FitOptions(), outline)


# ----------------------------------------------------------------------------- objective and gradients
@pytest.mark.parametrize("alpha", [-0.45, 0.3, 0.6])
def test_straight_family_turns_to_uniform_field(alpha):
    fs = straight_set()
    field = OrientationField.uniform(alpha)
    fitted, rep = fit_families(fs, field, FitOptions(min_radius=3.0))
    assert rep.f_before == pytest.approx(abs(math.cos(alpha)), abs=1e-9)
    assert rep.f_after > 0.999
    assert rep.constraint_satisfied
    ang = fitted.families[0].root.angles
    assert np.allclose(np.mod(ang - alpha + np.pi / 2, np.pi) - np.pi / 2, 0.0, atol=0.05)


def test_reported_f_is_eq5_exactly(mbb_fit, mbb):
    fs, field, _ = mbb
    fitted, rep = mbb_fit
    assert rep.f_before == pytest.approx(eq5_reference(fs, field), abs=1e-12)
    assert rep.f_after == pytest.approx(eq5_reference(fitted, field), abs=1e-12)
    assert rep.f_after == pytest.approx(alignment_eq5(fitted, field), abs=1e-15)


def gradient_cases():
    a = Spline([[0, 0], [10, 3], [20, 2], [30, 6]], [0.2, 0.1, 0.3, 0.2], [3, 4, 3, 3], [3, 3, 4, 3])
    b = Spline([[30, 6], [20, 2], [12, -6]], [0.2 + np.pi, 0.3 + np.pi, -2.4], [3, 3, 3], [3, 3, 3])
    fs = FamilySet([Family.open_family(a, 0.9, 2, 2, id="a"), Family(b, 0.9, (1, 2), id="b")],
                   [KnotLink(("a", 3), ("b", 0), True), KnotLink(("a", 2), ("b", 1), True)]).synchronize()
    field = OrientationField.from_function(lambda p: 0.03 * p[:, 0] + 0.05 * p[:, 1] + 0.002 * p[:, 0] * p[:, 1],
                                           (-10, -15, 45, 20), 0.7)
    poly = shapely.Polygon([(-1, -3), (31, -1), (32, 9), (14, -7), (8, -8), (-2, 4)]).buffer(1.0)
    return fs, field, poly


#: Every constraint aggregation, and the paper's exact problem, for the gradient checks.
GRADIENT_OPTIONS = [FitOptions(min_radius=4), FitOptions(min_radius=4, constraint="sample"),
                    FitOptions(min_radius=4, constraint="family"), FitOptions(min_radius=4, paper_exact=True)]
GRADIENT_IDS = ["segment", "sample", "family", "paper_exact"]


def assert_gradients_match_central_differences(prob: _Problem, x: np.ndarray, h: float = 1e-6) -> None:
    """The analytic objective gradient and constraint Jacobian at x equal central differences (rel. 1e-6)."""
    g = np.zeros(prob.V)
    prob.objective(x, g)
    m = prob.n_constraints()
    c, J = np.zeros(m), np.zeros((m, prob.V))
    prob.constraints(c, x, J)
    gf, Jf = np.zeros(prob.V), np.zeros((m, prob.V))
    for i in range(prob.V):
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        gf[i] = (prob.objective(xp, np.zeros(0)) - prob.objective(xm, np.zeros(0))) / (2 * h)
        cp, cm = np.zeros(m), np.zeros(m)
        prob.constraints(cp, xp, np.zeros(0))
        prob.constraints(cm, xm, np.zeros(0))
        Jf[:, i] = (cp - cm) / (2 * h)
    assert np.abs(g).max() > 0 and np.abs(J).max() > 0
    assert np.abs(g - gf).max() <= 1e-6 * np.abs(gf).max()
    assert np.abs(J - Jf).max() <= 1e-6 * np.abs(Jf).max()


@pytest.mark.parametrize("opts", GRADIENT_OPTIONS, ids=GRADIENT_IDS)
def test_analytic_gradients_match_finite_differences(opts):
    """Objective (alignment + outside penalty) and all constraints, through shared reversed knots."""
    fs, field, poly = gradient_cases()
    prob = _Problem(fs, field, opts, poly)
    x = prob.x0 + np.random.default_rng(0).normal(0.0, 0.01, prob.V)
    assert_gradients_match_central_differences(prob, x)


@pytest.mark.parametrize("opts", GRADIENT_OPTIONS + [FitOptions(min_radius=4, constraint="offset")],
                         ids=GRADIENT_IDS + ["offset"])
def test_jacobian_written_in_place_has_the_dense_bincount_floats(opts):
    """The constraint Jacobian is written block by block into the caller's array: every cell is written
    (whatever the array held before) and each block has, bit for bit and signed zeros included, the floats of
    the dense ``np.bincount`` the fitter built before (NLopt's path depends on every bit)."""
    fs, field, poly = gradient_cases()
    fs = with_spans(fs, {"a": SPANS_A, "b": SPANS_B})
    prob = _Problem(fs, field, opts, poly)
    x = prob.x0 + np.random.default_rng(2).normal(0.0, 0.01, prob.V)
    m = prob.n_constraints()
    c, J = np.zeros(m), np.full((m, prob.V), np.nan)
    prob.constraints(c, x, J)
    J2 = np.full((m, prob.V), 7.0)
    prob.constraints(np.zeros(m), x, J2)
    assert np.array_equal(J, J2) and np.array_equal(np.signbit(J), np.signbit(J2))
    # Each block against the dense bincount of its values, for the values of this point and for random ones.
    rng = np.random.default_rng(3)
    seg = prob.fold_segs
    for vals in (rng.normal(size=(seg.size, 8)), np.zeros((seg.size, 8))):
        for negate in (False, True):
            idx = prob.seg_vars[seg]
            keep = idx >= 0
            dense = np.bincount((np.arange(seg.size)[:, None] * prob.V + idx)[keep], vals[keep], seg.size * prob.V)
            dense = (-dense if negate else dense).reshape(seg.size, prob.V)
            out = np.full((seg.size, prob.V), np.nan)
            prob._jac_into(out, f"test{negate}", vals, seg, np.arange(seg.size), negate=negate)
            assert np.array_equal(out, dense) and np.array_equal(np.signbit(out), np.signbit(dense))
    rows = prob.inst_grp
    vals = rng.normal(size=(prob.I, 8))
    idx = prob.seg_vars[prob.inst_seg]
    keep = idx >= 0
    dense = np.bincount((rows[:, None] * prob.V + idx)[keep], vals[keep], prob.n_grp * prob.V).reshape(-1, prob.V)
    out = np.full(dense.shape, np.nan)
    prob._jac_into(out, "test-groups", vals, prob.inst_seg, rows)  # several values per cell: summed in order
    assert np.array_equal(out, dense)


SPANS_A = {"-2": [[0.3, 2.6]], "-1": [[0.0, 1.4], [1.8, 3.0]], "0": [[0.0, 3.0]], "1": [[0.5, 2.2]],
           "2": [[1.1, 1.9]]}
SPANS_B = {"1": [[0.2, 1.7]], "2": [[0.0, 2.0]]}


def with_spans(fs: FamilySet, spans: dict) -> FamilySet:
    out = fs.copy()
    for f in out.families:
        if f.id in spans:
            f.tags["spans"] = spans[f.id]
    return out


@pytest.mark.parametrize("opts", GRADIENT_OPTIONS, ids=GRADIENT_IDS)
def test_analytic_gradients_with_spans_and_length_term(opts):
    """Span-masked objective, length term and constraints, through shared reversed knots."""
    fs, field, poly = gradient_cases()
    fs = with_spans(fs, {"a": SPANS_A, "b": SPANS_B})
    prob = _Problem(fs, field, opts, poly)
    whole = _Problem(fs, field, dataclasses.replace(opts, use_spans=False), poly)
    assert 0 < prob.wm.sum() < whole.wm.sum() and prob.I < whole.I
    if not opts.paper_exact:
        assert prob.length_term
    x = prob.x0 + np.random.default_rng(1).normal(0.0, 0.05, prob.V)
    if prob.length_term:  # some offsets shorter than at the start: the length term is active
        assert np.any(prob.evaluate(x)["L"] < prob.L0)
    assert_gradients_match_central_differences(prob, x)


def test_eq5_with_spans_counts_only_samples_inside_them():
    fs, field, _ = gradient_cases()
    fs = with_spans(fs, {"a": SPANS_A})  # b has no spans: whole offsets
    n = 16
    dots = []
    for fam in fs.families:
        spans = fam.tags.get("spans")
        for k in fam.offsets:
            off = fam.offset(k)
            u = (np.arange(off.n_segments)[:, None] + (np.arange(n) + 0.5)[None, :] / n).ravel()
            if spans is not None:
                u = u[[any(a <= v <= b for a, b in spans.get(str(k), [])) for v in u]]
            d1 = off.evaluate(u, 1)
            t = d1 / np.linalg.norm(d1, axis=1)[:, None]
            dots.append(np.abs(np.sum(t * field.direction(off.evaluate(u)), axis=1)))
    assert alignment_eq5(fs, field) == pytest.approx(float(np.concatenate(dots).mean()), abs=1e-12)
    assert alignment_eq5(fs, field, use_spans=False) == pytest.approx(eq5_reference(fs, field), abs=1e-12)
    assert family_spans(fs.families[1]) is None
    assert set(family_spans(fs.families[0])) == set(fs.families[0].offsets)


def test_field_outside_the_spans_does_not_change_the_fit():
    """Only the kept pieces are fitted: a field that differs only away from them gives the same fit,
    and the spans (root parameters) come back unchanged on the fitted set."""
    fs = straight_set(n_left=1, n_right=1)
    spans = {"-1": [[0.0, 1.0]], "0": [[0.0, 1.2]], "1": [[0.2, 0.9]]}
    fs.families[0].tags["spans"] = spans
    base = OrientationField.from_function(lambda p: 0.2 + 0.01 * p[:, 1], (-15, -15, 45, 15), 0.5)
    wild = OrientationField.from_function(lambda p: np.where(p[:, 0] > 27.0, 1.4, 0.2 + 0.01 * p[:, 1]),
                                          (-15, -15, 45, 15), 0.5)
    a, ra = fit_families(fs, base, FitOptions(min_radius=3.0))
    b, rb = fit_families(fs, wild, FitOptions(min_radius=3.0))
    assert np.array_equal(a.families[0].root.params(), b.families[0].root.params())
    assert ra.f_after == rb.f_after > 0.99 > ra.f_before
    assert a.families[0].tags["spans"] == spans
    # whole offsets do see the far field
    c, _ = fit_families(fs, wild, FitOptions(min_radius=3.0, use_spans=False))
    assert not np.allclose(c.families[0].root.params(), a.families[0].root.params())


def test_length_term_keeps_free_ends_from_sliding_inward():
    """eq. 5 is a mean: with a noisy field beyond x = 20 mm the fit drops road by pulling the free end
    in; the length term keeps every offset at its seed length."""
    fs = straight_set(n_left=1, n_right=1)

    def theta(p):
        noise = np.mod(np.sin(p[:, 0] * 12.9898 + p[:, 1] * 78.233) * 43758.5453, 1.0) * np.pi - np.pi / 2
        return np.where(p[:, 0] > 20.0, noise, 0.0)

    field = OrientationField.from_function(theta, (-15, -15, 45, 15), 0.5)
    L0 = np.array([fs.families[0].offset(k).length() for k in fs.families[0].offsets])
    # The property is the objective's, so both fits use MMA: its conservative steps slide along the
    # noisy field, where L-BFGS's line search (the default AUGLAG_LBFGS) stops at once.
    free, _ = fit_families(fs, field, FitOptions(min_radius=3.0, length_weight=0.0, algorithm="LD_MMA"))
    kept, _ = fit_families(fs, field, FitOptions(min_radius=3.0, algorithm="LD_MMA"))
    L_free = np.array([free.families[0].offset(k).length() for k in free.families[0].offsets])
    L_kept = np.array([kept.families[0].offset(k).length() for k in kept.families[0].offsets])
    assert np.all(L_free < 0.98 * L0)
    assert np.all(L_kept > 0.995 * L0)


def test_offset_control_points_are_affine_in_distance():
    """The fitter's cp0 + d·E equals the Tiller–Hansen offset of geometry.families for every offset."""
    fs, field, _ = gradient_cases()
    prob = _Problem(fs, field, FitOptions(), None)
    prob.evaluate(prob.x0)
    geo = prob._geo
    cp = geo["cp0"][prob.inst_seg] + prob.inst_d[:, None, None] * geo["E"][prob.inst_seg]
    expected = np.concatenate([fam.offset(k).control_points() for fam in fs.families for k in fam.offsets])
    assert np.allclose(cp, expected, atol=1e-12)


# ------------------------------------------------------------------------------------------ constraint
def corner_field(blend=1.0) -> OrientationField:
    """Roads along x below the line x + y = 0 and along y above it, switching within ``blend`` mm."""
    def theta(p):
        return 0.5 * np.pi * np.clip(0.5 + (p[:, 0] + p[:, 1]) / (2 * blend), 0.0, 1.0)
    return OrientationField.from_function(theta, (-20, -10, 10, 25), 0.25)


def corner_set() -> FamilySet:
    """An L: along y = 0 to the corner at the origin, then up x = 0; the corner is rounded at ~2 mm."""
    knots = np.array([[-15.0, 0.0], [-2.0, 0.0], [0.0, 2.0], [0.0, 15.0]])
    ang = np.array([0.0, 0.0, np.pi / 2, np.pi / 2])
    h = np.array([4.0, 1.1, 4.0, 4.0])
    root = Spline(knots, ang, h, np.r_[4.0, 4.0, 1.1, 4.0])
    return FamilySet([Family.open_family(root, 0.9, 1, 1, id="corner")])


def test_turn_tighter_than_r_min_is_held_to_r_min():
    fs = corner_set()  # inner offset starts at a radius of about 2 mm
    field = corner_field()
    r_min = 6.0
    free, rep_free = fit_families(fs, field, FitOptions(min_radius=0.0))
    fitted, rep = fit_families(fs, field, FitOptions(min_radius=r_min))
    assert rep.constraint_satisfied, rep.message
    for k in fitted.families[0].offsets:  # every offset, densely sampled
        assert fitted.families[0].offset(k).min_radius(256) >= r_min * 0.99
    assert offset_min_radii(free, 256)["corner"][0] < 0.8 * r_min  # the field asks for a tighter turn
    assert rep.f_after < rep_free.f_after - 1e-3


def test_fixed_tangents_and_knots_stay_fixed(mbb_fit, mbb):
    fs, _, _ = mbb
    fitted, _ = mbb_fit
    n_fixed = 0
    for f0, f1 in zip(fs.families, fitted.families):
        ft, fk = f0.root.fixed_tangent, f0.root.fixed_knot
        n_fixed += int(ft.sum() + fk.sum())
        assert np.array_equal(f1.root.angles[ft], f0.root.angles[ft])
        assert np.array_equal(f1.root.knots[fk], f0.root.knots[fk])
        assert np.array_equal(f1.root.fixed_tangent, ft)
    assert n_fixed >= 6
    # ...while the free ones did move.
    moved = [np.abs(f1.root.angles - f0.root.angles)[~f0.root.fixed_tangent].max()
             for f0, f1 in zip(fs.families, fitted.families)]
    assert max(moved) > 1e-3


def test_fixed_tangent_on_straight_family_in_uniform_field():
    fs = straight_set()
    fs.families[0].root.fixed_tangent[0] = True
    fitted, rep = fit_families(fs, OrientationField.uniform(0.3), FitOptions(min_radius=2.0))
    assert fitted.families[0].root.angles[0] == 0.0
    assert rep.f_after > 0.99 > rep.f_before
    assert rep.constraint_satisfied


def _polygon_turns(spline: Spline) -> np.ndarray:
    """Turn (rad) of every segment's control polygon at both handle ends."""
    cp = spline.control_points()
    leg = np.arctan2(*(cp[:, 2] - cp[:, 1])[:, ::-1].T)
    ends = spline.angles[(np.arange(spline.n_segments) + 1) % spline.n_knots]
    wrap = lambda a: np.abs(np.mod(a + np.pi, 2 * np.pi) - np.pi)  # noqa: E731
    return np.r_[wrap(leg - spline.angles[:spline.n_segments]), wrap(ends - leg)]


@pytest.mark.parametrize("eps", [1e-12, 1e-9, 1e-6])
def test_fit_does_not_depend_on_the_last_bits(eps):
    """Knots moved by eps (what another CPU's rounding does to a fit's path) give the same quality:
    before the polygon-turn constraint, 4 of 8 such fits folded a segment's control polygon back
    (turn ≈ π), whose Tiller–Hansen offsets then had a cusp (radius 0.0002 mm at 1024 samples)
    between the constraint samples, and the back-off left f at 0.983-0.988 instead of 0.999."""
    rng = np.random.default_rng(7)
    opts = FitOptions(min_radius=2.0)
    for _ in range(4):
        fs = straight_set()
        fs.families[0].root.fixed_tangent[0] = True
        fs.families[0].root.knots[:] += rng.normal(0.0, eps, fs.families[0].root.knots.shape)
        fitted, rep = fit_families(fs, OrientationField.uniform(0.3), opts)
        assert rep.backed_off == 0 and rep.constraint_satisfied
        # 0.9992-0.9994 measured over 31 perturbed starts; 0.998 leaves room for another path.
        assert rep.f_after > 0.998
        # The radius between the report's 64 samples too (a cusp is a spike narrower than 1/64).
        dense = offset_min_radii(fitted, 1024)["line"][0]
        assert dense >= opts.min_radius * (1 - opts.radius_tolerance)
        assert _polygon_turns(fitted.families[0].root).max() <= opts.max_polygon_turn + 1e-3


def test_shared_segments_stay_identical(mbb_fit):
    fitted, _ = mbb_fit
    shared = fitted.shared_segments()
    assert shared
    for (fa, sa), (fb, sb), rev in shared:
        ca = fitted.family(fa).root.control_points()[sa]
        cb = fitted.family(fb).root.control_points()[sb]
        assert np.allclose(ca, cb[::-1] if rev else cb, atol=1e-9)


def test_infeasible_radius_names_family_and_reachable_radius(tmp_path):
    """A ring in a disc cannot reach a radius larger than the disc allows."""
    ring = Spline.circle((0.0, 0.0), 3.0, 6)
    fs = FamilySet([Family.closed_family(ring, 0.9, 1, 1, id="ring")])
    field = circular_field()
    disc = shapely.Point(0.0, 0.0).buffer(5.0, quad_segs=64)
    fitted, rep = fit_families(fs, field, FitOptions(min_radius=8.0, max_eval=120), disc)
    assert not rep.constraint_satisfied
    fr = rep.families[0]
    assert "'ring'" in rep.message and "8 mm" in rep.message
    assert fr.reachable_radius is not None and f"{fr.reachable_radius:.3g}" in rep.message
    # Growing the ring is possible (inner offset 2.1 mm now) but the disc caps it below r_min.
    assert fr.min_radius_before < fr.reachable_radius < 8.0
    # The file front end refuses to write a bad toolpath.
    src = tmp_path / "ring.json"
    write_families(src, fs)
    np.savez(tmp_path / "field.npz", x=np.linspace(-20, 20, 81), y=np.linspace(-20, 20, 81),
             theta=np.arctan2(*np.meshgrid(np.linspace(-20, 20, 81), np.linspace(-20, 20, 81))[::-1]) + np.pi / 2)
    out = tmp_path / "out.json"
    with pytest.raises(InfeasibleFit, match="ring"):
        fit_family_file(src, tmp_path / "field.npz", out, min_radius=8.0, boundary=disc)
    assert not out.exists()


def test_infeasible_without_reachable_radius_search_reports_only_what_was_reached():
    ring = Spline.circle((0.0, 0.0), 3.0, 6)
    fs = FamilySet([Family.closed_family(ring, 0.9, 1, 1, id="ring")])
    disc = shapely.Point(0.0, 0.0).buffer(5.0, quad_segs=64)
    _, rep = fit_families(fs, circular_field(), FitOptions(min_radius=8.0, max_eval=120, reachable_radius=False), disc)
    assert not rep.constraint_satisfied and "'ring'" in rep.message and "reachable" not in rep.message
    assert rep.families[0].reachable_radius is None


def cut_corner_set() -> FamilySet:
    """The L bracket's loops-configuration corner (layer 5, family p0t0, offsets 0..6, 4 decimals): a
    root turning 90° at ~4 mm whose inner offsets 4..6 (3.6–5.4 mm in) are cut by the seeder's spans
    short of the turn, their kept pieces starting 0.015 root parameters after knot 7."""
    knots = np.array([[6.0132, 21.487], [6.2549, 13.444], [6.6832, 11.3806], [7.3994, 9.5589], [7.8875, 8.7796],
                      [8.4741, 8.1101], [9.1679, 7.5666], [9.9777, 7.1656], [25.5513, 5.9999], [41.5012, 5.9999]])
    angles = np.array([-1.5701, -1.428, -1.2929, -1.0809, -0.9357, -0.7618, -0.5643, -0.3565, 0.0, 0.0])
    dp = np.array([2.0411, 0.7208, 0.681, 0.313, 0.3011, 0.2942, 0.296, 4.9847, 5.3166, 5.3166])
    dm = np.array([4.0823, 2.8832, 0.681, 0.626, 0.3011, 0.2942, 0.296, 0.3097, 4.9392, 5.3166])
    spans = {"0": [[0.0, 9.0]], "1": [[0.0, 6.3333], [6.6667, 9.0]], "2": [[0.0, 4.25], [6.8889, 9.0]],
             "3": [[0.0, 3.1429], [7.0, 9.0]], "4": [[0.0, 3.1429], [7.0147, 9.0]],
             "5": [[0.0, 2.4615], [7.0147, 9.0]], "6": [[0.0, 2.3077], [7.0147, 9.0]]}
    root = Spline(knots, angles, dp, dm)
    return FamilySet([Family(root, 0.9, tuple(range(7)), "corner", {"spans": spans})])


def test_guard_nodes_on_cut_away_road_do_not_break_the_fit():
    """The seed keeps r_min on its spans, but the constraint nodes guarding the span ends reach past
    them into the swallowtail of the cut inner offsets (a cusp: r ~ 1e-5 mm). Their penalty used to
    tear the kept turn apart (0.26 mm after 700 evaluations); they are dropped and the fit keeps r_min."""
    fs = cut_corner_set()
    r_min = 3.0
    opts = FitOptions(min_radius=r_min, reachable_radius=False)
    field = OrientationField.uniform(0.0)
    seed_r = offset_min_radii(fs)["corner"][0]
    assert seed_r >= r_min * (1 + opts.radius_margin)  # the seeder's promise holds on the spans
    prob = _Problem(fs, field, opts, None)
    assert prob.guards_dropped > 0
    assert prob.max_violation(prob.x0) <= 0.0  # so the start is feasible for the fitter too
    fitted, rep = fit_families(fs, field, opts)
    assert rep.constraint_satisfied, rep.message
    assert rep.backed_off == 0  # the solver itself ended within r_min
    assert rep.min_radius["corner"] >= r_min * (1 - opts.radius_tolerance)
    assert offset_min_radii(fitted, 256)["corner"][0] >= r_min * (1 - opts.radius_tolerance)
    assert rep.f_after >= rep.f_before


def test_constraint_rows_without_live_samples_have_no_gradient():
    """Segments whose every constraint node is masked (the dropped guards) are constant: zero Jacobian rows."""
    fs = cut_corner_set()
    prob = _Problem(fs, OrientationField.uniform(0.3), FitOptions(min_radius=3.0), None)
    dead = np.flatnonzero(~prob.cmask.any(axis=1))
    assert dead.size and prob.aggregation == "segment"
    x = prob.x0 + np.random.default_rng(2).normal(0.0, 0.01, prob.V)
    c, J = np.zeros(prob.n_constraints()), np.zeros((prob.n_constraints(), prob.V))
    prob.constraints(c, x, J)
    assert np.all(J[dead] == 0.0)
    assert_gradients_match_central_differences(prob, x)


def test_back_off_restores_r_min_on_the_broken_family_only():
    """A solver point that kinks one family (which started within r_min) is pulled back toward the start
    for that family; the other family keeps its fitted values."""
    fs = FamilySet(arc_set(radius=8.0).families + [straight_set().families[0]])
    field = OrientationField.uniform(0.3)
    opts = FitOptions(min_radius=3.0)
    prob = _Problem(fs, field, opts, None)
    good, rep = fit_families(fs, field, opts)
    assert rep.constraint_satisfied
    x = np.clip(good.variables().x0, prob.lb, prob.ub)  # the fitted set's variables, in the start's layout
    arc_cols = np.unique(prob.pidx[prob.k0[0]:prob.k0[0] + prob.roots[0].n_knots].ravel())
    arc_cols = arc_cols[arc_cols >= 0]
    angle_col = prob.pidx[prob.k0[0] + 2, 2]
    bad = x.copy()
    bad[angle_col] += 1.2  # the middle knot of the arc turns away: a kink far below r_min
    assert offset_min_radii(fs.with_variables(prob.vm, bad))["arc"][0] < 1.0
    out, n = _back_off(prob, fs, bad, opts)
    assert n == 1
    radii = offset_min_radii(fs.with_variables(prob.vm, out))
    need = opts.min_radius * (1 - opts.radius_tolerance)
    assert radii["arc"][0] >= need and radii["line"][0] >= need
    line = np.setdiff1d(np.arange(prob.V), arc_cols)
    assert np.array_equal(out[line], bad[line]) and not np.array_equal(out[line], prob.x0[line])
    assert prob.objective(out, np.zeros(0)) <= prob.objective(prob.x0, np.zeros(0))
    # A point that already keeps r_min is left alone.
    same, n0 = _back_off(prob, fs, x, opts)
    assert n0 == 0 and np.array_equal(same, x)


# --------------------------------------------------------------------------------------- the boundary
def test_stay_inside_pulls_roads_into_the_slice():
    """A uniform field at 30° would rotate a strip out of its rectangle; the boundary terms keep it in."""
    fs = straight_set(n_left=1, n_right=1)
    rect = shapely.box(-1.0, -2.0, 31.0, 2.0)
    field = OrientationField.uniform(0.5)
    out_fit, rep_out = fit_families(fs, field, FitOptions(stay_inside=False), rect)
    in_fit, rep_in = fit_families(fs, field, FitOptions(), rect)
    exact, rep_exact = fit_families(fs, field, FitOptions(paper_exact=True), rect)
    assert rep_out.outside_after > 0.3 and rep_exact.outside_after > 0.3
    assert rep_in.outside_after < 0.05
    for k in in_fit.families[0].root.knots:
        assert rect.buffer(1e-6).contains(shapely.Point(k))
    assert rep_in.f_after < rep_out.f_after


def test_mbb_fixture_reaches_f_098(mbb_fit):
    fitted, rep = mbb_fit
    assert rep.f_after >= 0.98
    assert rep.f_after > rep.f_before
    assert rep.constraint_satisfied, rep.message
    assert all(r >= 3.0 * 0.99 for r in rep.min_radius.values())
    assert rep.outside_after < rep.outside_before
    assert rep.iterations > 0 and rep.seconds > 0


def test_automatically_seeded_mbb_layer_fits_under_r_min(mbb):
    """Both seeded configurations of the MBB (hundreds of variables and constraints, where MMA's dual
    stalled for minutes) fit with r_min held on every family, no worse than the seed, in few evaluations."""
    from cam.seeding import SeedOptions, seed_layer

    _, field, outline = mbb
    seeds = seed_layer(outline, field, SeedOptions(min_radius=3.0), quality=False).configurations
    for name, seeded in seeds.items():
        _, rep = fit_families(seeded, field, FitOptions(min_radius=3.0), outline)
        assert rep.n_variables > 200 and rep.n_constraints > 100, name
        assert rep.constraint_satisfied, (name, rep.message)
        assert min(rep.min_radius.values()) >= 3.0 * 0.99, name
        assert rep.f_after >= rep.f_before - 1e-9 and rep.f_after >= 0.95, (name, rep.f_after)
        assert rep.iterations <= FitOptions().max_eval, name


def test_mbb_boundary_terms_cost_little_alignment(mbb, mbb_fit):
    fs, field, outline = mbb
    _, rep_in = mbb_fit
    _, rep_free = fit_families(fs, field, FitOptions(stay_inside=False), outline)
    assert rep_in.f_after >= rep_free.f_after - 0.005
    assert rep_in.outside_after < 0.25 * rep_free.outside_after


# ------------------------------------------------------------------------------ files, cache, layers
def test_fit_family_file_writes_fitted_families(tmp_path):
    fs = straight_set()
    src = tmp_path / "in.json"
    write_families(src, fs)
    np.savez(tmp_path / "f.npz", x=np.array([0.0, 40.0]), y=np.array([-10.0, 10.0]), theta=np.full((2, 2), 0.4))
    out = tmp_path / "sub" / "fitted.json"
    rep = fit_family_file(src, tmp_path / "f.npz", out, min_radius=2.5)
    assert rep.r_min == 2.5 and rep.constraint_satisfied
    back = read_families(out)
    assert back.tags["fit"]["f_after"] == pytest.approx(rep.f_after, abs=1e-6)
    assert alignment_eq5(back, OrientationField.uniform(0.4)) == pytest.approx(rep.f_after, abs=1e-12)
    assert [p.name for p in out.parent.iterdir()] == ["fitted.json"]  # no temp file left behind
    json.dumps(rep.to_dict())  # JSON-serialisable report


def test_cache_key_tracks_slice_configuration_and_parameters():
    fs = straight_set()
    rect = shapely.box(-1, -3, 31, 3)
    field = OrientationField.uniform(0.2)
    k = fit_cache_key(fs, rect, field, FitOptions())
    same = shapely.Polygon(list(rect.exterior.coords)[::-1])  # same square, other orientation and start
    assert fit_cache_key(fs.copy(), same, field, FitOptions()) == k
    spanned = fs.copy()  # the fit reads the kept pieces (tags["spans"]): other spans, another fit
    spanned.families[0].tags = {**spanned.families[0].tags, "spans": {"0": [[0.0, 0.5]]}}
    assert fit_cache_key(spanned, rect, field, FitOptions()) != k
    assert fit_cache_key(fs, shapely.box(-1, -3, 31, 3.1), field, FitOptions()) != k
    assert fit_cache_key(fs, rect, field, FitOptions(min_radius=4.0)) != k
    assert fit_cache_key(fs, rect, OrientationField.uniform(0.3), FitOptions()) != k
    moved = fs.copy().move_knot("line", 1, (10.0, 0.5))
    assert fit_cache_key(moved, rect, field, FitOptions()) != k


def test_fit_layers_reuses_identical_layers_and_does_not_depend_on_jobs():
    field = OrientationField.from_function(lambda p: 0.02 * p[:, 0], (-5, -10, 40, 10), 0.5)
    a = shapely.box(-1, -3, 31, 3)
    b = shapely.box(-1, -3, 31, 3.05)  # slightly different slice: warm-started from the one below
    base = straight_set(knots=3)
    other = straight_set(n_left=1, n_right=1, knots=3)  # another configuration
    layers = [(base, a), (other, a), (base, a), (base, b), (other, a)]
    opts = FitOptions(min_radius=2.0, max_eval=60)
    r1 = fit_layers(layers, field, opts, jobs=1)
    r2 = fit_layers(layers, field, opts, jobs=2)
    for (f1, p1), (f2, p2) in zip(r1, r2):
        assert np.array_equal(f1.families[0].root.params(), f2.families[0].root.params())
        assert p1.f_after == p2.f_after
    cached = [rep.cached for _, rep in r1]
    assert cached == [False, False, True, False, True]
    assert r1[3][1].warm_started and not r1[0][1].warm_started
    assert r1[3][1].warm_started_from == 0 and r1[0][1].warm_started_from is None  # the first layer of its chain
    assert r2[3][1].warm_started_from == 0
    assert np.array_equal(r1[2][0].families[0].root.params(), r1[0][0].families[0].root.params())


def test_warm_start_from_solution_converges_quickly():
    field = OrientationField.uniform(0.35)
    fs = straight_set()
    first, rep1 = fit_families(fs, field, FitOptions())
    again, rep2 = fit_families(fs, field, FitOptions(), start=first)
    assert rep2.warm_started
    assert rep2.iterations < rep1.iterations
    assert rep2.f_after >= rep1.f_after - 1e-6
    with pytest.raises(ValueError, match="family ids"):
        fit_families(arc_set(), field, FitOptions(), start=first)


def test_distance_grid_is_shared_between_fits_of_one_slice():
    """Two problems over the same slice and box share one grid, with the floats a grid built alone has; another
    box or slice gets its own."""
    from cam.fitting.measures import _GRIDS, _DistanceGrid, _distance_grid

    fs, field, poly = gradient_cases()
    a = _Problem(fs, field, FitOptions(min_radius=4), poly)
    b = _Problem(fs, field, FitOptions(min_radius=3), poly)
    assert a.grid is b.grid
    (_wkb, bounds, step), = [k for k, g in _GRIDS.items() if g is a.grid]
    alone = _DistanceGrid(poly, bounds, step)
    assert np.array_equal(a.grid.values, alone.values)
    with pytest.raises(ValueError):
        a.grid.values[0, 0] = 1.0  # read only: a shared grid cannot be changed under another fit
    assert _distance_grid(poly, (-5, -5, 40, 15), 0.45) is not a.grid
    assert _Problem(fs, field, FitOptions(min_radius=4), poly.buffer(0.5)).grid is not a.grid


def test_a_set_fitted_again_under_other_ids_reuses_the_fit(monkeypatch):
    """A family set that differs from one fitted lately only in its ids (the plates' ``branches`` and ``field``)
    gets that fit renamed, without solving again: the floats a fresh fit of it gives, bit for bit."""
    import cam.fitting.solvers as solvers

    fs, field, poly = gradient_cases()
    opts = FitOptions(min_radius=6.0, reachable_radius=False)
    renamed = FamilySet([Family(f.root.copy(), f.spacing, f.offsets, "z" + f.id, dict(f.tags)) for f in fs.families],
                        [KnotLink(("z" + lk.a[0], lk.a[1]), ("z" + lk.b[0], lk.b[1]), lk.reversed) for lk in fs.links],
                        dict(fs.tags))
    solvers._FITS.clear()
    first, rep1 = fit_families(fs, field, opts, poly)
    built = []
    monkeypatch.setattr(solvers, "_Problem", lambda *a, **k: built.append(1) or _Problem(*a, **k))
    again, rep2 = fit_families(renamed, field, opts, poly)
    assert not built  # reused
    solvers._FITS.clear()
    fresh, rep3 = fit_families(renamed, field, opts, poly)
    assert built  # solved
    assert [f.id for f in again.families] == [f.id for f in fresh.families] == ["za", "zb"]
    for a, b in zip(again.families, fresh.families):
        for name in ("knots", "angles", "d_plus", "d_minus"):
            assert np.array_equal(getattr(a.root, name), getattr(b.root, name))
    d2, d3 = rep2.to_dict(), rep3.to_dict()
    d2.pop("seconds"), d3.pop("seconds")
    assert d2 == d3 and d2["min_radius"].keys() == {"za", "zb"}
    assert rep1.iterations == rep3.iterations > 0
    # another field, or a set that differs in one float, is fitted afresh
    built.clear()
    moved = renamed.copy()
    moved.families[0].root.d_plus[1] += 1e-9
    fit_families(moved, field, opts, poly)
    fit_families(renamed, OrientationField.uniform(0.2), opts, poly)
    assert len(built) == 2


def test_a_reused_fit_names_its_infeasible_family_by_the_new_ids_even_when_they_swap():
    """The message of a fit reused under other ids names the family by its new id, renamed in one pass:
    with ids that swap (a -> b, b -> a) a rename one id after another would name the wrong family."""
    import dataclasses

    from cam.fitting.reports import FamilyFitReport, FitReport
    from cam.fitting.solvers import _renamed_report

    fams = [FamilyFitReport(id=i, f_before=0.9, f_after=0.95, min_radius_before=1.0, min_radius_after=r,
                            tightest_offset=0, feasible=r >= 3.0, reachable_radius=None)
            for i, r in (("a", 2.0), ("b", 5.0))]
    base = {f.name: None for f in dataclasses.fields(FitReport) if f.default is dataclasses.MISSING
            and f.default_factory is dataclasses.MISSING}
    rep = FitReport(**{**base, "min_radius": {"a": 2.0, "b": 5.0}, "families": fams,
                       "message": "family 'a' cannot keep a turning radius of 3 mm (largest 2 mm)"})
    out = _renamed_report(rep, ["a", "b"], ["b", "a"], 0.0)
    assert [(f.id, f.min_radius_after) for f in out.families] == [("b", 2.0), ("a", 5.0)]
    assert out.message == "family 'b' cannot keep a turning radius of 3 mm (largest 2 mm)"
    assert out.min_radius == {"b": 2.0, "a": 5.0}
