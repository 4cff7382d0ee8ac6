"""Tests for geometry.bezier: C¹ splines, eq. 3 curvature, sampling, lengths, gradients."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from geometry.bezier import Spline, bernstein, eval_segments, segment_curvature

SETTINGS = settings(max_examples=40, deadline=None)


@st.composite
def splines(draw, closed=None, tame=False):
    """Random splines (mm, rad). ``tame`` keeps handles short relative to the chords
    and tangents near the chord direction, so there are no cusps."""
    if closed is None:
        closed = draw(st.booleans())
    n = draw(st.integers(min_value=3 if closed else 2, max_value=7))
    seed = draw(st.integers(min_value=0, max_value=2**31 - 1))
    rng = np.random.default_rng(seed)
    if closed:
        # A star-shaped loop with wobbly radius keeps knots in cyclic order.
        phi = np.sort(rng.uniform(0, 2 * np.pi, n)) if not tame else np.arange(n) * 2 * np.pi / n
        r = rng.uniform(8.0, 20.0, n)
        knots = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1)
    else:
        steps = rng.uniform(4.0, 12.0, n - 1)
        heading = np.cumsum(rng.uniform(-0.8, 0.8, n - 1))
        knots = np.vstack([[0.0, 0.0], np.cumsum(np.stack([steps * np.cos(heading),
                                                           steps * np.sin(heading)], axis=1), axis=0)])
    prev = np.roll(knots, 1, axis=0)
    nxt = np.roll(knots, -1, axis=0)
    if not closed:
        prev[0], nxt[-1] = knots[0], knots[-1]
    chord = nxt - prev
    base = np.arctan2(chord[:, 1], chord[:, 0])
    if tame:
        angles = base + rng.uniform(-0.3, 0.3, n)
        seglen = np.linalg.norm(np.roll(knots, -1, axis=0) - knots, axis=1)
        inlen = np.roll(seglen, 1)
        if not closed:
            seglen[-1] = seglen[-2] if n > 2 else seglen[0]
            inlen[0] = seglen[0]
        d_plus = seglen * rng.uniform(0.2, 0.4, n)
        d_minus = inlen * rng.uniform(0.2, 0.4, n)
    else:
        angles = rng.uniform(-np.pi, np.pi, n)
        d_plus = rng.uniform(0.1, 15.0, n)
        d_minus = rng.uniform(0.1, 15.0, n)
    return Spline(knots, angles, d_plus, d_minus, closed=closed)


# ------------------------------------------------------------------ continuity
@SETTINGS
@given(splines())
def test_c1_continuity_at_every_knot(s):
    cp = s.control_points()
    p_end = eval_segments(cp, np.array([1.0]))[:, 0]
    p_start = eval_segments(cp, np.array([0.0]))[:, 0]
    v_end = eval_segments(cp, np.array([1.0]), 1)[:, 0]
    v_start = eval_segments(cp, np.array([0.0]), 1)[:, 0]
    nxt = np.arange(1, s.n_segments + 1) % s.n_segments
    pairs = np.arange(s.n_segments) if s.closed else np.arange(s.n_segments - 1)
    assert np.allclose(p_end[pairs], p_start[nxt[pairs]], atol=1e-9)
    a, b = v_end[pairs], v_start[nxt[pairs]]
    ua = a / np.linalg.norm(a, axis=1, keepdims=True)
    ub = b / np.linalg.norm(b, axis=1, keepdims=True)
    # Same direction, not merely parallel: equal and opposite handles.
    assert np.allclose(ua, ub, atol=1e-9)
    # And that direction is the stored tangent of the shared knot.
    assert np.allclose(ub, s.tangents()[(pairs + 1) % s.n_knots], atol=1e-9)


# ------------------------------------------------------------------- curvature
def _menger(p0, p1, p2):
    """Signed curvature of the circle through three points (finite-difference curvature)."""
    a = p1 - p0
    b = p2 - p1
    c = p2 - p0
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return 2.0 * cross / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1) * np.linalg.norm(c, axis=1))


@SETTINGS
@given(splines(tame=True))
def test_curvature_eq3_matches_finite_difference(s):
    # Curvature jumps at knots (the spline is C1, not C2): stay inside segments.
    t = np.linspace(0.01, 0.99, 25)
    u = (np.arange(s.n_segments)[:, None] + t[None, :]).ravel()
    h = 1e-4
    fd = _menger(s.evaluate(u - h), s.evaluate(u), s.evaluate(u + h))
    k = s.curvature(u)
    assert np.allclose(k, fd, rtol=1e-4, atol=1e-6)
    assert np.allclose(s.radius(u), 1.0 / np.abs(k))


def test_curvature_sign_and_straight_line():
    line = Spline([[0, 0], [10, 0]], [0.0, 0.0], [3.0, 3.0], [3.0, 3.0])
    assert np.all(line.curvature(np.linspace(0, 1, 11)) == 0.0)
    assert np.all(np.isinf(line.radius(np.linspace(0, 1, 11))))
    ccw = Spline.circle(radius=5.0)
    assert np.all(ccw.curvature(np.linspace(0, 4, 33)) > 0)
    assert np.all(ccw.reversed().curvature(np.linspace(0, 4, 33)) < 0)


def test_segment_curvature_matches_pointwise():
    s = Spline.circle(radius=3.0, n_segments=6)
    t = np.linspace(0, 1, 9)
    grid = segment_curvature(s.control_points(), t)
    u = np.arange(6)[:, None] + t[None, :]
    assert np.allclose(grid[:, :-1], s.curvature(u[:, :-1]))


# ---------------------------------------------------------------------- circle
@pytest.mark.parametrize("radius", [1.0, 12.5, 400.0])
def test_four_segment_circle_radius_error_below_0_03_percent(radius):
    c = Spline.circle(center=(3.0, -2.0), radius=radius, n_segments=4)
    p, _ = c.sample(256)
    r = np.linalg.norm(p - [3.0, -2.0], axis=1)
    assert np.max(np.abs(r - radius)) / radius < 3e-4
    assert abs(c.length() - 2 * np.pi * radius) / (2 * np.pi * radius) < 3e-4
    assert abs(c.signed_area() - np.pi * radius**2) / (np.pi * radius**2) < 6e-4
    assert c.reversed().signed_area() == pytest.approx(-c.signed_area())


# --------------------------------------------------------- sampling and length
@SETTINGS
@given(splines(tame=True), st.floats(min_value=0.3, max_value=3.0))
def test_arclength_sampling_spacing_within_1_percent(s, spacing):
    pts, u = s.sample_arclength(spacing)
    L = s.length()
    m = len(pts) - (0 if s.closed else 1)
    h = L / m
    # m = round(L / spacing), so the adjusted spacing is off by at most half a step shared over m.
    assert abs(h - spacing) <= 0.5 * spacing / m + 1e-12
    # Arc length between consecutive samples, measured independently with a
    # dense polyline, is the adjusted spacing within 1 %.
    ends = np.append(u, s.n_segments) if s.closed else u
    fine = np.linspace(ends[:-1], ends[1:], 200, axis=1)
    seg = np.linalg.norm(np.diff(s.evaluate(fine), axis=1), axis=2).sum(axis=1)
    assert np.all(np.abs(seg - h) <= 0.01 * h)
    assert np.all(np.diff(u) > 0)
    if not s.closed:
        assert np.allclose(pts[[0, -1]], s.knots[[0, -1]])


@SETTINGS
@given(splines())
def test_length_matches_dense_polyline(s):
    p, _ = s.sample(4000)
    if s.closed:
        p = np.vstack([p, p[:1]])
    poly = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
    # Wild random splines can have near-cusps where the speed has a kink, so
    # quadrature is only ~1e-4 there; smooth ones are checked tighter below.
    assert s.length() == pytest.approx(poly, rel=1e-3)
    assert s.segment_lengths().sum() == pytest.approx(s.length(), rel=1e-12)


def test_uniform_parameter_sampling_counts_and_knots():
    s = Spline([[0, 0], [5, 1], [9, -2]], [0.1, 0.0, -0.4], [1, 2, 1], [1, 1.5, 2])
    p, u = s.sample(8)
    assert p.shape == (17, 2) and u[0] == 0 and u[-1] == 2
    assert np.allclose(p[::8], s.knots)
    c = Spline.circle(n_segments=5)
    p, u = c.sample(8)
    assert p.shape == (40, 2)
    assert np.allclose(p[::8], c.knots)


# ------------------------------------------------- representation conversions
@SETTINGS
@given(splines())
def test_control_points_round_trip(s):
    back = Spline.from_control_points(s.control_points(), closed=s.closed)
    assert np.allclose(back.control_points(), s.control_points(), atol=1e-9)
    assert np.allclose(back.knots, s.knots)
    used = np.ones(s.n_knots, bool)
    if not s.closed:
        used_plus, used_minus = used.copy(), used.copy()
        used_plus[-1] = used_minus[0] = False
    else:
        used_plus = used_minus = used
    assert np.allclose(back.d_plus[used_plus], s.d_plus[used_plus])
    assert np.allclose(back.d_minus[used_minus], s.d_minus[used_minus])


def test_from_control_points_rejects_kinks_and_gaps():
    cp = Spline([[0, 0], [5, 0], [10, 3]], [0, 0, 0.5], [1, 1, 1], [1, 1, 1]).control_points()
    kinked = cp.copy()
    kinked[1, 1] += [0.0, 0.5]  # rotate one handle only
    with pytest.raises(ValueError, match="collinear"):
        Spline.from_control_points(kinked)
    projected = Spline.from_control_points(kinked, project=True)
    assert projected.n_knots == 3
    gapped = cp.copy()
    gapped[1, 0] += [0.1, 0.0]
    with pytest.raises(ValueError, match="join"):
        Spline.from_control_points(gapped)


@settings(max_examples=15, deadline=None)
@given(splines())
def test_control_point_jacobian_matches_finite_differences(s):
    J = s.control_point_jacobian().toarray()
    x = s.params()
    eps = 1e-6
    E = np.eye(x.size) * eps
    fd = np.stack([(s.with_params(x + e).control_points().ravel()
                    - s.with_params(x - e).control_points().ravel()) / (2 * eps) for e in E], axis=1)
    assert J.shape == (s.n_segments * 8, 5 * s.n_knots)
    assert np.allclose(J, fd, atol=1e-6)


def test_chain_rule_position_gradient():
    """bernstein() @ Jacobian gives d(sample position)/d(params): the fitter's chain rule."""
    s = Spline([[0, 0], [6, 2], [12, 0]], [0.3, 0.0, -0.3], [2, 2, 2], [2, 2, 2])
    t = np.array([0.25, 0.7])
    B = bernstein(t)  # (M,4)
    J = s.control_point_jacobian().toarray().reshape(s.n_segments, 4, 2, -1)
    grad = np.einsum("mj,sjcp->smcp", B, J)  # (S,M,2,P)
    x = s.params()
    eps = 1e-6
    for p in range(x.size):
        dx = np.zeros_like(x)
        dx[p] = eps
        fd = (eval_segments(s.with_params(x + dx).control_points(), t)
              - eval_segments(s.with_params(x - dx).control_points(), t)) / (2 * eps)
        assert np.allclose(grad[..., p], fd, atol=1e-7)


def test_free_mask_excludes_fixed_and_unused():
    s = Spline([[0, 0], [5, 0], [10, 0]], [0, 0, 0], [1, 1, 1], [1, 1, 1],
               fixed_tangent=[1], fixed_knot=[0])
    m = s.free_mask()
    n = 3
    assert not m[0] and not m[1] and m[2:6].all()
    assert not m[2 * n + 1] and m[2 * n] and m[2 * n + 2]
    assert not m[3 * n + 2] and not m[4 * n]
    assert m.sum() == 5 * n - 2 - 1 - 2
    closed = Spline.circle()
    assert closed.free_mask().all()


# --------------------------------------------------------------- modification
@SETTINGS
@given(splines(), st.floats(min_value=0.05, max_value=0.95))
def test_split_keeps_the_curve(s, t):
    seg = s.n_segments // 2
    r = s.split(seg, t)
    assert r.n_segments == s.n_segments + 1
    # Map parameters of the split spline back to the original.
    v = np.linspace(0, r.n_segments, 301)
    rs, rt = np.minimum(np.floor(v).astype(int), r.n_segments - 1), None
    rt = v - rs
    u = np.where(rs < seg, v, np.where(rs == seg, seg + rt * t,
                                        np.where(rs == seg + 1, seg + t + rt * (1 - t), v - 1)))
    assert np.allclose(r.evaluate(v), s.evaluate(u), atol=1e-9)
    assert r.length() == pytest.approx(s.length(), rel=1e-3)


@SETTINGS
@given(splines(tame=True))
def test_length_of_smooth_splines_is_tight(s):
    p, _ = s.sample(20000)
    if s.closed:
        p = np.vstack([p, p[:1]])
    poly = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
    assert s.length() == pytest.approx(poly, rel=1e-7)
    assert s.split(0, 0.37).length() == pytest.approx(s.length(), rel=1e-9)


@SETTINGS
@given(splines())
def test_reversed_is_same_curve(s):
    r = s.reversed()
    u = np.linspace(0, s.n_segments, 101)
    assert np.allclose(r.evaluate(s.n_segments - u), s.evaluate(u), atol=1e-9)
    inside = np.abs(u - np.round(u)) > 1e-6  # curvature is one-sided at knots
    assert np.allclose(r.curvature(s.n_segments - u[inside]), -s.curvature(u[inside]), rtol=1e-6, atol=1e-9)


def test_bad_shapes_raise():
    with pytest.raises(ValueError):
        Spline([[0, 0]], [0], [1], [1])
    with pytest.raises(ValueError):
        Spline([[0, 0], [1, 1]], [0], [1, 1], [1, 1])
    with pytest.raises(ValueError):
        Spline([[0, 0], [1, 1]], [0, 0], [1, 1], [1, 1], fixed_knot=[5])
