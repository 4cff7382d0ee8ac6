"""Tests for geometry.field: doubled-angle interpolation, stresses, fills, files, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from geometry.errors import InputError
from geometry.field import (
    OrientationField,
    check_overlap,
    contour_field,
    load_field,
    plot_field,
    principal_direction,
    wrap_axis_angle,
)


def axis_diff(a, b):
    """Smallest angle between axes a and b (radians, modulo π)."""
    d = np.mod(np.asarray(a) - np.asarray(b), np.pi)
    return np.minimum(d, np.pi - d)


def write_csv(path, header, rows):
    lines = [header] + [",".join(repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------ doubled angle
def test_near_vertical_axes_average_to_vertical_not_horizontal():
    # Columns at +89.5° and −89.5°: nearly the same axis. Averaging θ gives 0°,
    # the perpendicular; the doubled angle gives 90°.
    th = np.deg2rad([[89.5, -89.5], [89.5, -89.5]])
    f = OrientationField.from_grid([0.0, 1.0], [0.0, 1.0], th)
    mid = f.theta([[0.5, 0.5], [0.5, 0.0]])
    assert np.all(axis_diff(mid, np.pi / 2) < 1e-9)
    naive = th.mean()  # what interpolating θ itself would give
    assert axis_diff(naive, np.pi / 2) > 1.0
    assert np.all((mid >= -np.pi / 2) & (mid < np.pi / 2))


def test_directions_10_and_170_degrees_average_to_horizontal():
    # 170° is the axis −10°: the average is 0°, while averaging the raw
    # angles gives 90°.
    th = np.deg2rad([[10.0, 170.0], [10.0, 170.0]])
    f = OrientationField.from_grid([0.0, 2.0], [0.0, 2.0], th)
    assert axis_diff(f.theta([[1.0, 1.0]]), 0.0)[0] < 1e-9
    assert axis_diff(th.mean(), 0.0) > 1.0


def test_179_and_minus_179_degrees_as_directions_give_the_x_axis():
    th = np.deg2rad([[179.0, -179.0], [179.0, -179.0]])
    f = OrientationField.from_grid([0.0, 1.0], [0.0, 1.0], th)
    d = f.direction([[0.5, 0.5]])[0]
    assert abs(abs(d[0]) - 1.0) < 1e-12 and abs(d[1]) < 1e-9
    assert axis_diff(f.theta([[0.5, 0.5]]), np.pi)[0] < 1e-9


def test_doubled_is_not_renormalised_and_direction_is_unit():
    th = np.array([[0.0, np.pi / 2]])  # perpendicular neighbours: (1, 0) and (-1, 0)
    f = OrientationField.from_grid([0.0, 1.0], [0.0], th)
    c, s = f.doubled([[0.25, 0.0]])
    assert np.isclose(c[0], 0.5) and np.isclose(s[0], 0.0)
    assert np.allclose(np.linalg.norm(f.direction(np.random.default_rng(0).uniform(-1, 2, (20, 2))), axis=1), 1.0)


def test_theta_range_and_wrap():
    a = np.array([-np.pi / 2, np.pi / 2, 3 * np.pi / 4, -1e-20, np.pi, 7.0])
    w = wrap_axis_angle(a)
    assert np.all((w >= -np.pi / 2) & (w < np.pi / 2))
    assert np.all(axis_diff(w, a) < 1e-12)
    f = OrientationField.uniform(np.pi / 2)
    assert f.theta([[3.0, 4.0]])[0] == pytest.approx(-np.pi / 2)


def test_uniform_field_everywhere_with_zero_gradient():
    f = OrientationField.uniform(0.7)
    pts = np.random.default_rng(1).uniform(-1e3, 1e3, (50, 2))
    assert np.allclose(f.theta(pts), 0.7)
    out = f.doubled(pts, grad=True)
    assert all(np.allclose(g, 0.0) for g in out[2:])
    assert f.bounds == (-math.inf, -math.inf, math.inf, math.inf)
    fb = OrientationField.uniform(-0.3, bounds=(0, 0, 10, 5))
    assert fb.bounds == (0, 0, 10, 5) and np.allclose(fb.theta([[20.0, 20.0]]), -0.3)


def test_evaluation_keeps_leading_shape():
    f = OrientationField.uniform(0.2)
    pts = np.zeros((3, 4, 2))
    assert f.theta(pts).shape == (3, 4)
    assert f.direction(pts).shape == (3, 4, 2)
    assert all(v.shape == (3, 4) for v in f.doubled(pts, grad=True))


# ----------------------------------------------------------- principal directions
def test_principal_direction_known_tensors():
    th = principal_direction([0.0, -3.0, 5.0, 0.0], [0.0, 1.0, 1.0, 2.0], [1.0, 0.0, 0.0, 0.0])
    assert th[0] == pytest.approx(np.pi / 4)  # pure shear: tension along 45°
    assert th[1] == pytest.approx(0.0)  # |−3| > |1|: the compressed x axis
    assert th[2] == pytest.approx(0.0)
    assert th[3] == pytest.approx(-np.pi / 2)  # only y loaded: the y axis


def test_principal_direction_follows_tensor_rotation():
    rng = np.random.default_rng(2)
    alpha = rng.uniform(-np.pi, np.pi, 200)
    l1 = rng.uniform(1.0, 10.0, 200) * rng.choice([-1.0, 1.0], 200)
    l2 = l1 * rng.uniform(-0.9, 0.9, 200)  # strictly smaller magnitude
    ca, sa = np.cos(alpha), np.sin(alpha)
    # R diag(l1, l2) Rᵀ
    sxx = l1 * ca**2 + l2 * sa**2
    syy = l1 * sa**2 + l2 * ca**2
    sxy = (l1 - l2) * ca * sa
    th = principal_direction(sxx, syy, sxy)
    assert np.all(axis_diff(th, alpha) < 1e-9)
    assert np.all((th >= -np.pi / 2) & (th < np.pi / 2))


# -------------------------------------------------------------- bilinear, gradient
def test_bilinear_is_exact_for_bilinear_components():
    x = np.array([0.0, 1.0, 3.0, 3.5, 7.0])  # non-uniform on purpose
    y = np.array([-2.0, 0.0, 4.0, 5.0])
    X, Y = np.meshgrid(x, y)

    def cfun(px, py):
        return 0.1 + 0.05 * px - 0.03 * py + 0.01 * px * py

    def sfun(px, py):
        return -0.2 + 0.02 * px + 0.04 * py - 0.005 * px * py

    f = OrientationField.from_doubled(x, y, cfun(X, Y), sfun(X, Y))
    pts = np.random.default_rng(3).uniform([0, -2], [7, 5], (300, 2))
    c, s, cx, cy, sx, sy = f.doubled(pts, grad=True)
    px, py = pts[:, 0], pts[:, 1]
    assert np.allclose(c, cfun(px, py), atol=1e-12)
    assert np.allclose(s, sfun(px, py), atol=1e-12)
    assert np.allclose(cx, 0.05 + 0.01 * py) and np.allclose(cy, -0.03 + 0.01 * px)
    assert np.allclose(sx, 0.02 - 0.005 * py) and np.allclose(sy, 0.04 - 0.005 * px)


def test_clamped_outside_the_grid():
    x = np.array([0.0, 1.0, 2.0])
    y = np.array([0.0, 1.0])
    th = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    f = OrientationField.from_grid(x, y, th)
    out = np.array([[-5.0, 0.0], [10.0, 1.0], [2.0, 9.0], [-1.0, -1.0]])
    edge = np.array([[0.0, 0.0], [2.0, 1.0], [2.0, 1.0], [0.0, 0.0]])
    assert np.allclose(f.theta(out), f.theta(edge))
    _, _, cx, cy, sx, sy = f.doubled(np.array([[-5.0, 0.5], [0.5, 7.0]]), grad=True)
    assert cx[0] == 0 and sx[0] == 0 and cy[1] == 0 and sy[1] == 0
    assert cy[0] != 0 and cx[1] != 0  # the in-range axis keeps its slope


def test_gradient_matches_finite_differences():
    f = OrientationField.from_function(
        lambda p: 0.4 * np.sin(p[:, 0] / 7.0) + 0.3 * np.cos(p[:, 1] / 5.0) + 0.02 * p[:, 0],
        bounds=(0, 0, 40, 30),
        spacing=2.0,
    )
    rng = np.random.default_rng(4)
    # Points well inside cells: the interpolant's gradient jumps across grid lines.
    cells = rng.integers(0, [20, 15], (200, 2))
    frac = rng.uniform(0.1, 0.9, (200, 2))
    pts = (cells + frac) * 2.0
    c, s, cx, cy, sx, sy = f.doubled(pts, grad=True)
    h = 1e-6
    ex, ey = np.array([h, 0.0]), np.array([0.0, h])
    cpx, spx = f.doubled(pts + ex)
    cmx, smx = f.doubled(pts - ex)
    cpy, spy = f.doubled(pts + ey)
    cmy, smy = f.doubled(pts - ey)
    assert np.allclose(cx, (cpx - cmx) / (2 * h), atol=1e-7)
    assert np.allclose(sx, (spx - smx) / (2 * h), atol=1e-7)
    assert np.allclose(cy, (cpy - cmy) / (2 * h), atol=1e-7)
    assert np.allclose(sy, (spy - smy) / (2 * h), atol=1e-7)
    assert np.abs(np.concatenate([cx, cy, sx, sy])).max() > 1e-2  # a real slope was checked


# ---------------------------------------------------------------- density fill
def test_low_density_cells_take_the_nearest_dense_value():
    x = np.arange(10.0)
    y = np.arange(3.0)
    th = np.full((3, 10), -1.2)  # junk in the void
    density = np.zeros((3, 10))
    density[:, :2] = 1.0
    th[:, :2] = 0.3  # left member
    density[:, 8:] = 0.9
    th[:, 8:] = -0.6  # right member
    th[1, 5] = np.nan  # void cells may hold no angle at all
    f = OrientationField.from_grid(x, y, th, density=density)
    nodes_left = np.array([[2.0, 1.0], [3.0, 0.0], [4.0, 2.0]])
    nodes_right = np.array([[5.0, 1.0], [6.0, 0.0], [7.0, 2.0]])
    assert np.allclose(f.theta(nodes_left), 0.3)
    assert np.allclose(f.theta(nodes_right), -0.6)
    # Without the density the junk stays, so the fill is what changed it.
    th_plain = np.where(np.isnan(th), -1.2, th)
    g = OrientationField.from_grid(x, y, th_plain)
    assert np.allclose(g.theta(nodes_left), -1.2)
    # A higher threshold removes the 0.9 member; its cells then copy the left one.
    h = OrientationField.from_grid(x, y, np.where(np.isnan(th), 0.0, th), density=density, threshold=0.95)
    assert np.allclose(h.theta([[9.0, 1.0]]), 0.3)


def test_npz_roundtrip_with_descending_axes(tmp_path):
    x = np.linspace(0, 20, 11)
    y = np.linspace(0, 10, 6)
    X, Y = np.meshgrid(x, y)
    th = wrap_axis_angle(0.05 * X + 0.1 * Y)
    p = tmp_path / "field.npz"
    np.savez(p, x=x[::-1], y=y[::-1], theta=th[::-1, ::-1], density=np.ones_like(th))
    f = load_field(p)
    nodes = np.column_stack([X.ravel(), Y.ravel()])
    assert np.all(axis_diff(f.theta(nodes), th.ravel()) < 1e-12)
    assert f.bounds == pytest.approx((-1.0, -1.0, 21.0, 11.0))  # half a cell beyond the centres


# ------------------------------------------------------------------ scattered CSV
def smooth_theta(p):
    return wrap_axis_angle(0.6 + 0.03 * p[:, 0] - 0.02 * p[:, 1] + 0.2 * np.sin(p[:, 1] / 8.0))


def test_csv_scattered_points_resample_to_the_field(tmp_path):
    rng = np.random.default_rng(5)
    pts = rng.uniform(0, 50, (500, 2))
    path = write_csv(tmp_path / "pts.csv", "x,y,theta", np.column_stack([pts, smooth_theta(pts)]))
    f = load_field(path)
    probe = rng.uniform(5, 45, (400, 2))  # inside the hull
    err = axis_diff(f.theta(probe), smooth_theta(probe))
    assert err.max() < 0.03
    # Outside the hull the nearest sample is used: a point far off takes the corner sample's value.
    corner = pts[np.argmin(np.linalg.norm(pts - [60.0, 60.0], axis=1))]
    far = f.theta([[200.0, 200.0]])[0]
    assert axis_diff(far, smooth_theta(corner[None])[0]) < 0.05
    assert f.region.contains(shapely.Point(25, 25)) and not f.region.contains(shapely.Point(-1, 25))


def test_csv_stress_columns_use_major_principal_direction(tmp_path):
    rng = np.random.default_rng(6)
    pts = rng.uniform(0, 30, (300, 2))
    a = smooth_theta(pts)
    l1, l2 = -5.0, 2.0  # compression dominates: the major direction is a
    sxx = l1 * np.cos(a) ** 2 + l2 * np.sin(a) ** 2
    syy = l1 * np.sin(a) ** 2 + l2 * np.cos(a) ** 2
    sxy = (l1 - l2) * np.cos(a) * np.sin(a)
    path = write_csv(tmp_path / "stress.csv", "x,y,sxx,syy,sxy", np.column_stack([pts, sxx, syy, sxy]))
    f = load_field(path)
    probe = rng.uniform(4, 26, (200, 2))
    assert axis_diff(f.theta(probe), smooth_theta(probe)).max() < 0.03


def test_csv_density_column_drops_light_rows(tmp_path):
    pts = np.array([[0, 0], [10, 0], [0, 10], [10, 10], [5, 5]], dtype=float)
    theta = np.array([0.2, 0.2, 0.2, 0.2, -1.0])
    density = np.array([1, 1, 1, 1, 0.1])
    path = write_csv(tmp_path / "d.csv", "x,y,theta,density", np.column_stack([pts, theta, density]))
    assert np.allclose(load_field(path).theta([[5.0, 5.0]]), 0.2)


def test_csv_per_layer_fields_grouped_by_z(tmp_path):
    g = np.array([[x, y] for x in (0.0, 5.0, 10.0) for y in (0.0, 5.0, 10.0)])
    rows = []
    for z, ang in ((0.1, 0.0), (0.3, np.pi / 4), (0.30000000000000004, np.pi / 4), (0.9, -1.0)):
        rows += [[px, py, z, ang] for px, py in g]
    path = write_csv(tmp_path / "layers.csv", "x,y,z,theta", rows)
    f = load_field(path)
    assert f.is_layered and f.zs == pytest.approx((0.1, 0.3, 0.9))
    probe = [[5.0, 5.0]]
    assert f.for_z(0.12).theta(probe)[0] == pytest.approx(0.0)
    assert f.for_z(0.25).theta(probe)[0] == pytest.approx(np.pi / 4)
    assert f.for_z(0.2).theta(probe)[0] == pytest.approx(0.0)  # half-way: the lower layer
    assert f.for_z(5.0).theta(probe)[0] == pytest.approx(-1.0)
    assert f.for_z(-5.0).theta(probe)[0] == pytest.approx(0.0)
    assert f.theta(probe)[0] == pytest.approx(0.0)  # a layered field evaluates as its lowest layer
    assert not f.for_z(0.3).is_layered
    two_d = OrientationField.uniform(0.4)
    assert two_d.for_z(12.0) is two_d


def test_from_points_degenerate_inputs():
    one = OrientationField.from_points([3.0], [4.0], [0.5])
    assert np.allclose(one.theta([[0.0, 0.0], [9.0, 9.0]]), 0.5)
    line = OrientationField.from_points([0.0, 1.0, 2.0], [0.0, 0.0, 0.0], [0.1, 0.2, 0.3])  # collinear
    assert line.theta([[0.0, 5.0]])[0] == pytest.approx(0.1)
    dup = OrientationField.from_points([0, 0, 1, 0, 1], [0, 0, 0, 1, 1], np.deg2rad([89.0, -89.0, 0, 0, 0]))
    assert axis_diff(dup.theta([[0.0, 0.0]]), np.pi / 2)[0] < 1e-9  # duplicates averaged on the doubled angle


# ----------------------------------------------------------------- overlap checks
def test_overlap_and_check(tmp_path):
    f = OrientationField.uniform(0.0, bounds=(0, 0, 10, 10))
    inside = shapely.box(2, 2, 4, 4)
    half = shapely.box(5, 0, 15, 10)
    away = shapely.box(20, 20, 30, 30)
    assert f.overlaps(inside) and f.overlaps(half) and not f.overlaps(away)
    assert f.overlap_fraction(inside) == pytest.approx(1.0)
    assert f.overlap_fraction(half) == pytest.approx(0.5)
    assert f.overlap_fraction(away) == 0.0
    check_overlap(f, half, tmp_path / "f.npz")
    with pytest.raises(InputError, match="field does not overlap the part") as exc:
        check_overlap(f, away, tmp_path / "f.npz")
    assert str(tmp_path / "f.npz") in str(exc.value) and "\n" not in str(exc.value)
    assert OrientationField.uniform(0.0).overlaps(away)


def test_plot_field_draws_segments_along_the_field():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    try:
        lc = plot_field(ax, OrientationField.uniform(np.pi / 6), bounds=(0, 0, 10, 5), spacing=1.0)
        seg = np.asarray(lc.get_segments())
        assert seg.shape == (50, 2, 2)
        d = seg[:, 1] - seg[:, 0]
        assert np.allclose(np.arctan2(d[:, 1], d[:, 0]), np.pi / 6)
    finally:
        plt.close(fig)


# ------------------------------------------------------------------- bad inputs
def _npz(path, **arrays):
    np.savez(path, **arrays)
    return path


GOOD_X = np.arange(3.0)
GOOD_Y = np.arange(2.0)
GOOD_T = np.zeros((2, 3))


BAD_INPUTS = {
    "missing file": (lambda d: d / "nope.npz", "not found"),
    "unknown extension": (lambda d: (d / "f.txt").write_text("x,y,theta\n0,0,0\n") and d / "f.txt", "extension"),
    "unreadable npz": (lambda d: (d / "junk.npz").write_bytes(b"not a zip") and d / "junk.npz", "cannot read"),
    "npz missing key": (lambda d: _npz(d / "k.npz", x=GOOD_X, y=GOOD_Y), "missing key"),
    "npz shape mismatch": (lambda d: _npz(d / "s.npz", x=GOOD_X, y=GOOD_Y, theta=GOOD_T.T), "shape"),
    "npz density shape": (
        lambda d: _npz(d / "ds.npz", x=GOOD_X, y=GOOD_Y, theta=GOOD_T, density=np.ones((3, 3))),
        "density has shape",
    ),
    "npz nan theta": (
        lambda d: _npz(d / "n.npz", x=GOOD_X, y=GOOD_Y, theta=np.where(GOOD_T == 0, np.nan, 0)),
        "NaN",
    ),
    "npz inf density": (
        lambda d: _npz(d / "i.npz", x=GOOD_X, y=GOOD_Y, theta=GOOD_T, density=np.full((2, 3), np.inf)),
        "NaN or infinite",
    ),
    "npz nan x": (lambda d: _npz(d / "nx.npz", x=np.array([0, np.nan, 2]), y=GOOD_Y, theta=GOOD_T), "x contains"),
    "npz non-monotonic x": (
        lambda d: _npz(d / "m.npz", x=np.array([0.0, 2.0, 1.0]), y=GOOD_Y, theta=GOOD_T),
        "not strictly monotonic",
    ),
    "npz repeated y": (
        lambda d: _npz(d / "r.npz", x=GOOD_X, y=np.array([1.0, 1.0]), theta=GOOD_T),
        "not strictly monotonic",
    ),
    "npz 2-D x": (lambda d: _npz(d / "x2.npz", x=np.zeros((3, 1)), y=GOOD_Y, theta=GOOD_T), "1-D"),
    "npz nothing dense": (
        lambda d: _npz(d / "e.npz", x=GOOD_X, y=GOOD_Y, theta=GOOD_T, density=np.full((2, 3), 0.2)),
        "no cell has density",
    ),
    "npz density out of range": (
        lambda d: _npz(d / "o.npz", x=GOOD_X, y=GOOD_Y, theta=GOOD_T, density=np.full((2, 3), 2.0)),
        "[0, 1]",
    ),
    "csv empty file": (lambda d: (d / "e.csv").write_text("") or d / "e.csv", "empty CSV"),
    "csv header only": (lambda d: (d / "h.csv").write_text("x,y,theta\n") and d / "h.csv", "no data rows"),
    "csv no header": (lambda d: (d / "nh.csv").write_text("0,0,0\n1,1,0\n") and d / "nh.csv", "no header"),
    "csv missing columns": (lambda d: (d / "mc.csv").write_text("x,y,angle\n0,0,0\n") and d / "mc.csv", "missing columns"),
    "csv missing x": (lambda d: (d / "mx.csv").write_text("u,y,theta\n0,0,0\n") and d / "mx.csv", "missing column"),
    "csv nan": (lambda d: (d / "nan.csv").write_text("x,y,theta\n0,0,0\n1,nan,0\n") and d / "nan.csv", "row 2"),
    "csv inf stress": (
        lambda d: (d / "inf.csv").write_text("x,y,sxx,syy,sxy\n0,0,inf,0,0\n") and d / "inf.csv",
        "sxx",
    ),
    "csv non-numeric": (lambda d: (d / "t.csv").write_text("x,y,theta\n0,0,abc\n") and d / "t.csv", "malformed"),
    "csv ragged": (lambda d: (d / "rg.csv").write_text("x,y,theta\n0,0,0\n1,1\n") and d / "rg.csv", "malformed"),
    "csv nothing dense": (
        lambda d: (d / "nd.csv").write_text("x,y,theta,density\n0,0,0,0.1\n") and d / "nd.csv",
        "no row has density",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_raises_input_error_naming_the_file(tmp_path, case):
    make, fragment = BAD_INPUTS[case]
    path = make(tmp_path)
    with pytest.raises(InputError) as exc:
        load_field(path)
    msg = str(exc.value)
    assert str(path) in msg
    assert fragment in msg
    assert "\n" not in msg


def test_directory_is_not_a_field(tmp_path):
    d = tmp_path / "dir.npz"
    d.mkdir()
    with pytest.raises(InputError, match="not a file"):
        load_field(d)


# ------------------------------------------------------------------------ contour field
def _annulus(r_in=5.0, r_out=15.0):
    c = shapely.Point(0.0, 0.0)
    return c.buffer(r_out, quad_segs=64).difference(c.buffer(r_in, quad_segs=64))


def test_contour_field_of_a_long_rectangle_runs_along_it():
    rect = shapely.box(0.0, 0.0, 40.0, 10.0)
    fld = contour_field(rect)
    # the middle band, away from the short ends (a short end is nearest within 5 mm of it)
    xs, ys = np.meshgrid(np.linspace(6.0, 34.0, 57), np.linspace(0.2, 9.8, 25))
    xy = np.column_stack([xs.ravel(), ys.ravel()])
    assert np.abs(np.cos(fld.theta(xy))).min() > 0.99
    # near a short end the nearest wall is that end: across
    near_end = np.column_stack([np.full(9, 0.5), np.linspace(3.0, 7.0, 9)])
    assert np.abs(np.sin(fld.theta(near_end))).min() > 0.99
    th = fld.theta(xy)
    assert th.min() >= -np.pi / 2 and th.max() < np.pi / 2
    assert fld.overlaps(rect) and not fld.overlaps(shapely.box(50.0, 0.0, 60.0, 10.0))
    assert fld.overlap_fraction(rect) == pytest.approx(1.0)


def test_contour_field_of_an_annulus_is_tangential():
    fld = contour_field(_annulus())
    a = np.linspace(0.0, 2 * np.pi, 97)[:-1]
    for r in (7.0, 10.0, 13.0):
        xy = np.column_stack([r * np.cos(a), r * np.sin(a)])
        radial = xy / r
        assert np.abs((fld.direction(xy) * radial).sum(axis=1)).max() < 0.05, r


def test_contour_field_follows_every_region_and_hole_of_a_multipolygon():
    # two squares side by side, the right one with a square hole; and an L whose corner bisector divides the field
    left = shapely.box(0.0, 0.0, 10.0, 10.0)
    right = shapely.box(20.0, 0.0, 40.0, 20.0).difference(shapely.box(26.0, 6.0, 34.0, 14.0))
    fld = contour_field(shapely.MultiPolygon([left, right]))
    # between the hole's top side and the outer top side: along x; beside the hole's left side: along y
    assert abs(math.cos(fld.theta(np.array([[30.0, 16.0]]))[0])) > 0.99
    assert abs(math.sin(fld.theta(np.array([[23.0, 10.0]]))[0])) > 0.99
    assert abs(math.cos(fld.theta(np.array([[5.0, 1.0]]))[0])) > 0.99


def test_contour_field_is_deterministic_and_respects_spacing_and_cap():
    poly = _annulus()
    f1, f2 = contour_field(poly), contour_field(poly)
    xy = np.random.default_rng(3).uniform(-16.0, 16.0, size=(500, 2))
    np.testing.assert_array_equal(f1.theta(xy), f2.theta(xy))
    np.testing.assert_array_equal(f1._values, f2._values)
    # default spacing 0.5 mm and a 3-spacing margin: 30 mm + 3 mm over 0.5 mm = 67 nodes per axis
    assert f1._values.shape[:2] == (67, 67)
    big = shapely.box(0.0, 0.0, 1000.0, 300.0)
    nodes = contour_field(big)._values.shape[:2]
    assert max(nodes) <= 400 and min(nodes) > 100
    coarse = contour_field(poly, spacing=2.0, margin=0.0)
    assert coarse.bounds[0] == pytest.approx(-15.0 - 2.0, abs=1e-3)  # region = polygon buffered one spacing
    with pytest.raises(ValueError):
        contour_field(shapely.Polygon())
    with pytest.raises(ValueError):
        contour_field(poly, spacing=0.0)


@pytest.mark.parametrize("uniform", [True, False])
def test_small_batches_interpolate_bit_for_bit_like_large_ones(uniform):
    """doubled() takes a plain-float path for a few points (the seeder's streamline steps); it must give the
    very bits of the array path, on grid lines and beyond the grid (clamped) included."""
    from geometry.field.grid import SMALL_BATCH

    rng = np.random.default_rng(7)
    x = np.linspace(0.0, 12.0, 13) if uniform else np.sort(rng.uniform(0.0, 12.0, 13))
    y = np.linspace(-2.0, 4.0, 7) if uniform else np.sort(rng.uniform(-2.0, 4.0, 7))
    f = OrientationField.from_grid(x, y, rng.uniform(-np.pi / 2, np.pi / 2, (7, 13)))
    pts = rng.uniform([-3.0, -5.0], [15.0, 7.0], (600, 2))
    pts[:50, 0] = x[rng.integers(0, 13, 50)]
    pts[50:100, 1] = y[rng.integers(0, 7, 50)]
    c, s = f.doubled(pts)
    d = f.direction(pts)
    assert len(pts) > SMALL_BATCH
    for k in (1, 3, SMALL_BATCH):
        for a in range(0, len(pts), k):
            ck, sk = f.doubled(pts[a:a + k])
            assert np.array_equal(ck, c[a:a + k]) and np.array_equal(sk, s[a:a + k])
            assert np.array_equal(f.direction(pts[a:a + k]), d[a:a + k])
    assert f.direction(pts[0]).shape == (2,) and np.array_equal(f.direction(pts[0]), d[0])
    # the plain-float copies stay out of a pickle (worker processes) and come back on first use
    import pickle

    g = pickle.loads(pickle.dumps(f))
    assert g._small is None and np.array_equal(g.direction(pts[:2]), d[:2])
