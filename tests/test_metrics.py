"""Toolpath metrics on geometry with known answers (mm, radians)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import shapely

from cam import metrics
from cam.metrics import (
    alignment,
    alignment_per_strand,
    coverage,
    coverages,
    layer_metrics,
    min_turning_radius,
    road_footprint,
    sample_polyline,
    stacked_gaps,
    stacked_seams,
    strand_stats,
    total_metrics,
    turning_radii,
)
from cam.metrics.footprints import _coverage_path, _overlap_area, _pieces, _road_parts
from cam.metrics.paths import _arc_length, _clean_path
from cam.metrics.radii import _circum_radius, _open_turning_radii
from cam.strands import PLASTIC, Strand

W = 0.9  # road width, mm


class UniformStandIn:
    """Minimal field with the OrientationField.direction contract: one direction everywhere."""

    def __init__(self, angle: float):
        self.v = np.array([math.cos(angle), math.sin(angle)])

    def direction(self, xy):
        return np.tile(self.v, (len(np.asarray(xy).reshape(-1, 2)), 1))


def _real_uniform(angle):
    field = pytest.importorskip("geometry.field")
    return field.OrientationField.uniform(angle)


FIELDS = [pytest.param(UniformStandIn, id="stand-in"), pytest.param(_real_uniform, id="OrientationField")]


def raster(n: int, spacing: float, length: float, x0: float = 0.0) -> list[Strand]:
    """n strands along x from x0 to x0 + length, the first at y = w/2, then every `spacing` mm."""
    return [Strand([[x0, W / 2 + k * spacing], [x0 + length, W / 2 + k * spacing]]) for k in range(n)]


def hairpin(spacing: float, leg: float = 10.0, n_arc: int = 200) -> np.ndarray:
    """Two legs along x, `spacing` apart, joined at x = leg by a semicircle of radius spacing/2."""
    a = np.linspace(-np.pi / 2, np.pi / 2, n_arc)
    arc = np.c_[leg + spacing / 2 * np.cos(a), spacing / 2 + spacing / 2 * np.sin(a)]
    return np.vstack([[0.0, 0.0], arc, [0.0, spacing]])


def circle(radius: float, n: int, centre=(0.0, 0.0)) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[np.cos(t), np.sin(t)] * radius + np.asarray(centre)


BIG = shapely.box(-30, -30, 30, 30)


# --- sampling ------------------------------------------------------------------------------------


def test_sample_polyline_uniform_on_curve_with_unit_tangents():
    pts = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])  # L = 7
    xy, t = sample_polyline(pts, 0.3)
    assert len(xy) == math.ceil(7 / 0.3)
    s = xy[:, 0] + xy[:, 1]  # arc length on this L-shaped path
    gaps = np.diff(s)
    assert np.allclose(gaps, 7 / len(xy)) and gaps.max() <= 0.3
    assert np.allclose(np.linalg.norm(t, axis=1), 1.0)
    on_first = xy[:, 1] == 0.0
    assert np.allclose(t[on_first], [1, 0]) and np.allclose(t[~on_first], [0, 1])


def test_sample_polyline_closed_includes_closing_side_and_empty_for_a_point():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    xy, t = sample_polyline(square, 0.1, closed=True)
    assert len(xy) == 40
    assert np.sum(np.all(np.isclose(t, [0, -1]), axis=1)) == 10  # the side back to the start
    xy, t = sample_polyline([[2.0, 2.0], [2.0, 2.0]], 0.1)
    assert xy.shape == (0, 2) and t.shape == (0, 2)


# --- alignment -------------------------------------------------------------------------------------


@pytest.mark.parametrize("make_field", FIELDS)
@pytest.mark.parametrize("angle", [0.0, 0.3, -1.0, math.pi / 2, 2.5])
def test_alignment_of_x_strands_in_uniform_field_is_abs_cos(make_field, angle):
    strands = raster(5, W, 20.0)
    strands[1] = Strand(strands[1].points[::-1])  # printing direction does not matter
    assert alignment(strands, make_field(angle)) == pytest.approx(abs(math.cos(angle)), abs=1e-9)


def test_alignment_per_strand_and_length_weighting():
    along_x = Strand([[0.0, 0.0], [30.0, 0.0]])
    along_y = Strand([[0.0, 0.0], [0.0, 10.0]])
    field = UniformStandIn(0.0)
    per = alignment_per_strand([along_x, along_y, Strand([[1.0, 1.0]])], field)
    assert per[0] == pytest.approx(1.0) and per[1] == pytest.approx(0.0, abs=1e-12) and np.isnan(per[2])
    # Every millimetre weighs the same: 30 mm aligned, 10 mm across.
    assert alignment([along_x, along_y], field) == pytest.approx(0.75)
    assert math.isnan(alignment([], field))


# --- coverage --------------------------------------------------------------------------------------


def test_raster_at_road_width_fills_rectangle_exactly():
    n, length = 12, 25.0
    rect = shapely.box(0, 0, length, n * W)
    cov = coverage(raster(n, W, length), rect, W)
    assert cov["covered"] == pytest.approx(1.0, abs=1e-9)
    assert cov["void"] == pytest.approx(0.0, abs=1e-9)
    assert cov["overlap"] == pytest.approx(0.0, abs=1e-9)
    assert cov["outside"] == pytest.approx(0.0, abs=1e-9)
    assert cov["void_geometry"].is_empty
    assert cov["deposited_area"] == pytest.approx(rect.area)


@pytest.mark.parametrize("spacing", [W / 2, 2 * W / 3, 0.8 * W])
def test_overlap_of_tight_raster(spacing):
    # Neighbouring roads share a strip w - s wide: m strips in a slice of height w + m s.
    m, length = 10, 20.0
    height = W + m * spacing
    rect = shapely.box(0, 0, length, height)
    cov = coverage(raster(m + 1, spacing, length), rect, W)
    assert cov["covered"] == pytest.approx(1.0, abs=1e-9)
    assert cov["overlap"] == pytest.approx(m * (W - spacing) / height, rel=1e-6)
    assert cov["outside"] == pytest.approx(0.0, abs=1e-9)


def test_half_spacing_overlap_tends_to_whole_slice_and_two_thirds_to_half():
    # Overlap is an area fraction: at s = w/2 every point away from the two edge strips is laid
    # twice; at s = 2w/3 the shared strips are w/3 of every 2w/3 pitch.
    m, length = 60, 10.0
    for spacing, expect in ((W / 2, 1.0), (2 * W / 3, 0.5)):
        rect = shapely.box(0, 0, length, W + m * spacing)
        assert coverage(raster(m + 1, spacing, length), rect, W)["overlap"] == pytest.approx(expect, abs=0.04)


def test_strand_half_outside():
    slab = shapely.box(0, -W / 2, 10, W / 2)
    cov = coverage([Strand([[-10.0, 0.0], [10.0, 0.0]])], slab, W)
    assert cov["outside"] == pytest.approx(0.5)
    assert cov["covered"] == pytest.approx(1.0)
    cov = coverage([Strand([[5.0, 0.0], [15.0, 0.0]])], slab, W)
    assert cov["outside"] == pytest.approx(0.5)
    assert cov["covered"] == pytest.approx(0.5) and cov["void"] == pytest.approx(0.5)
    assert cov["void_geometry"].symmetric_difference(shapely.box(0, -W / 2, 5, W / 2)).area < 1e-9


def test_round_caps_add_half_discs():
    slab = shapely.box(-20, -20, 20, 20)
    line = [Strand([[0.0, 0.0], [10.0, 0.0]])]
    flat = coverage(line, slab, W)["deposited_area"]
    rnd = coverage(line, slab, W, cap="round")["deposited_area"]
    assert flat == pytest.approx(10 * W)
    assert rnd - flat == pytest.approx(math.pi * (W / 2) ** 2, rel=0.02)  # polygonal discs


def test_sharp_corner_counts_its_inside_twice():
    for angle in (math.pi / 2, math.pi / 3, math.pi / 6):
        corner = Strand([[-10.0, 0.0], [0.0, 0.0], [10 * math.cos(angle), 10 * math.sin(angle)]])
        cov = coverage([corner], BIG, W)
        assert cov["overlap"] * BIG.area == pytest.approx((W / 2) ** 2 * math.tan(angle / 2), rel=1e-6)


@pytest.mark.parametrize("n_arc", [20, 200, 2000])
def test_hairpin_self_overlap(n_arc):
    # Legs s = w/2 apart share a strip w/2 wide over the 10 mm legs; the tight turn adds a little.
    cov = coverage([Strand(hairpin(W / 2, 10.0, n_arc))], BIG, W)
    area = cov["overlap"] * BIG.area
    assert 10 * W / 2 <= area <= 10 * W / 2 + 0.1 * W**2
    # Legs 1.5 w apart never touch: nothing is laid twice.
    assert coverage([Strand(hairpin(1.5 * W, 10.0, n_arc))], BIG, W)["overlap"] * BIG.area < 1e-6


def test_second_pass_over_a_smooth_loop_is_all_overlap():
    # Twice round a circle of radius 10 (≫ w): no tight turn anywhere, yet every point is laid twice.
    twice = Strand(np.vstack([circle(10.0, 400), circle(10.0, 400)]))
    cov = coverage([twice], BIG, W)
    assert cov["overlap"] * BIG.area == pytest.approx(2 * math.pi * 10.0 * W, rel=0.01)


def test_smooth_loop_has_no_overlap_and_annulus_area():
    loop = Strand(circle(10.0, 2000), closed=True)
    cov = coverage([loop], BIG, W)
    assert cov["overlap"] * BIG.area < 1e-6
    assert cov["deposited_area"] == pytest.approx(2 * math.pi * 10.0 * W, rel=1e-3)


def test_crossing_strands_overlap_is_their_square():
    cross = [Strand([[-10.0, 0.0], [10.0, 0.0]]), Strand([[0.0, -10.0], [0.0, 10.0]])]
    assert coverage(cross, BIG, W)["overlap"] * BIG.area == pytest.approx(W * W)


def test_slice_with_hole():
    n, length = 10, 20.0
    hole = shapely.box(5, 3, 9, 6)
    part = shapely.box(0, 0, length, n * W).difference(hole)
    cov = coverage(raster(n, W, length), part, W)
    assert cov["covered"] == pytest.approx(1.0)
    assert cov["outside"] == pytest.approx(hole.area / (length * n * W))


def test_void_geometry_is_the_gap():
    # Two roads leave a 1 mm gap between them.
    strands = [Strand([[0.0, W / 2], [10.0, W / 2]]), Strand([[0.0, 1.5 * W + 1.0], [10.0, 1.5 * W + 1.0]])]
    rect = shapely.box(0, 0, 10, 2 * W + 1.0)
    cov = coverage(strands, rect, W)
    assert cov["void_geometry"].symmetric_difference(shapely.box(0, W, 10, W + 1.0)).area < 1e-9
    assert cov["void"] == pytest.approx(10.0 / rect.area)


# --- turning radius --------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [60, 600, 6000])
def test_circle_radius_within_one_percent_at_any_density(n):
    r = turning_radii(circle(7.0, n), closed=True)
    assert len(r) == n
    assert np.all(np.abs(r / 7.0 - 1) < 0.01)
    arc = turning_radii(circle(7.0, n)[: n // 3])
    assert np.isinf(arc[0]) and np.isinf(arc[-1])
    assert np.all(np.abs(arc[1:-1] / 7.0 - 1) < 0.01)


def test_radius_robust_to_dense_noisy_sampling():
    # 0.002 mm spacing with 2 µm noise: neighbouring vertices alone would give nonsense radii.
    rng = np.random.default_rng(0)
    pts = circle(10.0, 30000) + rng.normal(0, 2e-6, (30000, 2))
    r = turning_radii(pts, closed=True)
    assert np.all(np.abs(r / 10.0 - 1) < 0.01)
    naive = turning_radii(pts, closed=True, window=1e-6)
    assert np.min(naive) < 5.0  # the same estimate without a window is fooled by the noise


def test_corners_and_straight_lines():
    corner = turning_radii([[-50.0, 0.0], [0.0, 0.0], [0.0, 50.0]], window=1.0)
    assert corner[1] == pytest.approx(0.5 / math.sqrt(2))
    # A hairpin between long legs is tight, not half its leg length.
    pin = turning_radii([[-50.0, 0.0], [0.0, 0.0], [0.0, 0.9], [-50.0, 0.9]], window=1.0)
    assert np.max(pin[1:-1]) < 1.0
    assert np.all(np.isinf(turning_radii([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [5.0, 5.0]])))


def test_min_turning_radius_over_strands():
    strands = [
        Strand(circle(7.0, 400), closed=True),
        Strand(circle(3.0, 400, centre=(20, 0))[:150], kind=PLASTIC),
        Strand([[0.0, 0.0], [10.0, 0.0]]),
    ]
    assert min_turning_radius(strands) == pytest.approx(3.0, rel=1e-3)
    assert min_turning_radius(strands, kind="fiber") == pytest.approx(7.0, rel=1e-3)
    assert math.isinf(min_turning_radius([Strand([[0.0, 0.0], [1.0, 0.0]])]))


def test_min_turning_radii_batched_are_each_strands_own():
    # the viewer and the report measure every road at once: each strand must get the very float its own
    # turning_radii call gives, closed rings (measured on their tripled ring), 2- and 1-point roads included
    from cam.metrics.radii import _min_turning_radii

    rng = np.random.default_rng(2)
    strands = [Strand(circle(7.0, 400), closed=True), Strand(circle(3.0, 400, centre=(20, 0))[:150]),
               Strand(hairpin(0.9) + rng.normal(0, 1e-3, (202, 2))), Strand(circle(2.0, 5), closed=True),
               Strand([[0.0, 0.0], [10.0, 0.0]]), Strand([[1.0, 1.0]]), Strand(np.zeros((0, 2))),
               Strand([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]], closed=True)]
    for window in (0.45, 1.0, 4.0):
        want = [float(r.min()) if len(r) else math.inf for r in (turning_radii(s.points, s.closed, window)
                                                                   for s in strands)]
        assert _min_turning_radii(strands, window).tolist() == want
        assert _min_turning_radii([], window).shape == (0,)


def test_coverages_with_a_known_deposit_are_those_without():
    # measure takes the planned roads' footprint from the gap fill instead of building the union again
    strands = raster(4, 0.8, 10.0) + [Strand(circle(2.0, 80, centre=(5, 2)), closed=True)]
    rect = shapely.box(0, 0, 10, 4.0)
    more = strands + [Strand([[0.0, 3.6], [10.0, 3.6]], kind=PLASTIC, width=0.5)]
    plain = coverages([strands, more], rect, W)
    given = coverages([strands, more], rect, W, deposits=[road_footprint(strands, W), None])
    for a, b in zip(plain, given):
        assert {k: v for k, v in a.items() if k != "void_geometry"} == {k: v for k, v in b.items() if k != "void_geometry"}
        assert a["void_geometry"].equals_exact(b["void_geometry"], 0.0)
    # and the deposit given is the one measured (two of the five roads: about half the slice void)
    fewer = coverages([strands], rect, W, deposits=[road_footprint(strands[:2], W)])[0]
    assert fewer["void"] > plain[0]["void"] + 0.3


# --- counts ----------------------------------------------------------------------------------------


def test_strand_stats():
    strands = [
        Strand([[0.0, 0.0], [10.0, 0.0]]),
        Strand([[10.0, 3.0], [10.0, 7.0]], kind=PLASTIC),
        Strand([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]], closed=True, continues_to_next_layer=True),
    ]
    st = strand_stats(strands)
    assert st["strands"] == 3 and st["fiber_strands"] == 2 and st["cuts"] == 1
    assert st["extruded_length"] == pytest.approx(10 + 4 + 14)
    assert st["fiber_length"] == pytest.approx(10 + 14)  # the plastic road carries no fiber
    assert st["travel_length"] == pytest.approx(3.0 + math.hypot(10, 7))
    empty = {"strands": 0, "fiber_strands": 0, "cuts": 0, "extruded_length": 0.0, "fiber_length": 0.0,
             "travel_length": 0.0}
    assert strand_stats([]) == empty


# --- stacking --------------------------------------------------------------------------------------


def _gappy_layer(dx: float = 0.0, dy: float = 0.0):
    strands = [Strand([[dx, dy + W / 2], [dx + 10, dy + W / 2]]), Strand([[dx + 10, dy + 2.5 * W], [dx, dy + 2.5 * W]])]
    rect = shapely.box(-5, -5, 20, 10)
    return strands, coverage(strands, rect, W)["void_geometry"]


def test_identical_layers_stack_fully():
    strands, void = _gappy_layer()
    assert stacked_seams(strands, strands, W) == 1.0
    assert stacked_gaps(void, void) == pytest.approx(1.0)


def test_shifted_layers_do_not_stack():
    below, void_below = _gappy_layer()
    above, void_above = _gappy_layer(dx=3 * W)
    assert stacked_seams(below, above, W) == 0.0
    # Voids only: a slab split into disjoint pieces, the upper layer filling where the lower has void.
    void_a = shapely.box(0, 0, 5, 1)
    void_b = shapely.box(5, 0, 10, 1)
    assert stacked_gaps(void_a, void_b) == 0.0
    assert stacked_gaps(void_a, shapely.box(2.5, 0, 7.5, 1)) == pytest.approx(0.5)
    assert stacked_gaps(void_a, shapely.Polygon()) == 0.0
    assert stacked_gaps(None, void_b) == 0.0


def test_seam_fraction_on_constructed_example():
    below = [Strand([[0.0, 0.0], [20.0, 0.0]]), Strand([[40.0, 0.0], [60.0, 0.0]])]  # seams x = 0, 20, 40, 60
    above = [
        Strand([[1.0, 1.0], [19.0, 5.0]]),  # both within 2 w = 1.8 mm of a seam below? 1.41 yes, 5.1 no
        Strand(circle(1.0, 64, centre=(41.0, 0.5)), closed=True),  # one seam at (42, 0.5): 2.06 mm away
        Strand([[60.5, 1.5], [30.0, 0.0]]),  # 1.58 yes, 10 no
    ]
    assert stacked_seams(below, above, W) == pytest.approx(2 / 5)
    assert stacked_seams(below, above, W, radius_factor=3.0) == pytest.approx(3 / 5)
    # A strand carried over the layer change leaves no seam there.
    below[1].continues_to_next_layer = True  # its end at x = 60 is not a seam
    carried = [Strand([[60.0, 0.0], [55.0, 5.0]])] + above
    assert stacked_seams(below, carried, W) == pytest.approx(1 / 6)
    assert stacked_seams(below, [], W) == 0.0


# --- report ----------------------------------------------------------------------------------------


def test_layer_metrics_json_and_consistent():
    n, length = 6, 15.0
    rect = shapely.box(0, 0, length, n * W + 1.0)  # 1 mm left unfilled on top
    strands = raster(n, W, length)
    field = UniformStandIn(0.2)
    d = layer_metrics(strands, rect, field, W)
    json.dumps(d, allow_nan=False)
    cov = coverage(strands, rect, W)
    assert d["alignment"] == pytest.approx(math.cos(0.2), abs=1e-5)
    assert d["covered"] == pytest.approx(cov["covered"], abs=1e-5)
    assert d["void"] == pytest.approx(1.0 / (n * W + 1.0), abs=1e-5)
    assert d["min_turning_radius_mm"] is None  # straight roads
    assert d["strands"] == n and d["cuts"] == n
    assert d["extruded_mm"] == pytest.approx(n * length)
    assert d["travel_mm"] == pytest.approx((n - 1) * math.hypot(length, W), abs=1e-3)
    assert "stacked_seams" not in d
    up = layer_metrics(strands, rect, field, W, below=(strands, cov["void_geometry"]), cov=cov)
    assert up["stacked_seams"] == 1.0 and up["stacked_gaps"] == 1.0
    json.dumps(up, allow_nan=False)


def test_total_metrics_pool_samples_and_areas():
    rect = shapely.box(0, 0, 20, 3 * W)
    a = raster(3, W, 20.0)
    b = [Strand([[0.0, W / 2], [20.0, W / 2 + 2 * W]])]
    field = UniformStandIn(0.0)
    la, lb = layer_metrics(a, rect, field, W), layer_metrics(b, rect, field, W)
    tot = total_metrics([la, lb])
    json.dumps(tot, allow_nan=False)
    assert tot["layers"] == 2 and tot["strands"] == 4
    assert tot["alignment"] == pytest.approx(alignment(a + b, field), abs=1e-5)
    assert tot["covered"] == pytest.approx((la["covered"] + lb["covered"]) / 2, abs=1e-5)
    assert tot["extruded_mm"] == pytest.approx(la["extruded_mm"] + lb["extruded_mm"])


# --- strand widths and kinds -------------------------------------------------------------------------


def test_coverage_uses_each_strands_width():
    slab = shapely.box(0, 0, 10, 0.45)
    narrow = Strand([[0.0, 0.225], [10.0, 0.225]], kind=PLASTIC, width=0.45)
    cov = coverage([narrow], slab, W)
    assert cov["deposited_area"] == pytest.approx(10 * 0.45)
    assert cov["covered"] == pytest.approx(1.0) and cov["outside"] == pytest.approx(0.0, abs=1e-12)
    # the same line at the process width spills half its area out of the slab
    wide = coverage([Strand(narrow.points)], slab, W)
    assert wide["deposited_area"] == pytest.approx(10 * W) and wide["outside"] == pytest.approx(0.5)
    # two half-width roads side by side fill one road's width without overlap
    pair = [Strand([[0.0, y], [10.0, y]], width=W / 2) for y in (W / 4, 3 * W / 4)]
    cov = coverage(pair, shapely.box(0, 0, 10, W), W)
    assert cov["covered"] == pytest.approx(1.0) and cov["overlap"] == pytest.approx(0.0, abs=1e-12)
    assert road_footprint(pair, W).area == pytest.approx(10 * W)


def test_width_equal_to_road_width_changes_nothing():
    rect = shapely.box(0, 0, 12.0, 4 * W)
    plain = raster(4, 0.8 * W, 12.0) + [Strand(circle(1.5, 200, (6.0, 2.0)), closed=True)]
    explicit = [Strand(s.points, closed=s.closed, width=W) for s in plain]
    a, b = coverage(plain, rect, W), coverage(explicit, rect, W)
    for key in ("covered", "void", "overlap", "outside", "deposited_area"):
        assert a[key] == b[key]
    assert road_footprint(plain, W).equals(road_footprint(explicit, W))


def test_alignment_and_radius_are_over_fiber_roads():
    field = UniformStandIn(0.0)
    rect = shapely.box(0, -5, 15, 5)
    fiber = raster(3, W, 15.0)
    plastic = [Strand([[7.0, -4.0], [7.0, 4.0]], kind=PLASTIC, width=0.5),
               Strand(circle(0.6, 100, (3.0, -3.0)), kind=PLASTIC, closed=True, width=0.4)]
    mixed = fiber + plastic
    d = layer_metrics(mixed, rect, field, W)
    assert d["alignment"] == pytest.approx(1.0)  # the plastic cross road and ring left out
    assert d["min_turning_radius_mm"] is None  # straight fiber; the 0.6 mm ring is plastic
    assert d["strands"] == 5 and d["fiber_strands"] == 3 and d["cuts"] == 3
    assert d["alignment_samples"] == len(sample_polyline(fiber[0].points, 0.5)[0]) * 3
    # coverage counts every road
    assert d["covered"] == pytest.approx(coverage(mixed, rect, W)["covered"], abs=1e-5)
    assert alignment(mixed, field) < 1.0
    assert alignment(mixed, field, kind="fiber") == pytest.approx(1.0)
    assert alignment(mixed, field, kind="plastic") < 0.5
    # a layer with no fiber (fiber disabled) is measured over all its strands
    all_plastic = [Strand(s.points, kind=PLASTIC, closed=s.closed) for s in mixed]
    p = layer_metrics(all_plastic, rect, field, W)
    assert p["alignment"] == pytest.approx(alignment(all_plastic, field), abs=1e-5)
    assert p["min_turning_radius_mm"] == pytest.approx(0.6, rel=0.02)


# --- the batched road construction is the per-strand one ---------------------------------------------
# cam.metrics cuts and buffers all strands of a layer at once; road_footprint feeds gap fill, so the
# pieces must be the very floats one strand at a time gives. The reference below is that per-strand
# construction (the pieces' definition in the module docstring, one numpy pass per path).


def _reference_pieces(path: np.ndarray, half_width: float) -> list[np.ndarray]:
    if len(path) < 3:
        return [path]
    d = np.diff(path, axis=0)
    a = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs((np.diff(a) + np.pi) % (2 * np.pi) - np.pi)
    sharp = turn > metrics.SHARP_TURN
    smooth = np.where(sharp, 0.0, turn)
    run = np.cumsum(np.r_[0, sharp[:-1]])
    acc = np.cumsum(smooth)
    run_start = np.r_[0.0, acc][np.r_[0, np.flatnonzero(np.diff(run)) + 1]]
    bucket = np.floor((acc - run_start[run]) / metrics.PIECE_TURN)
    crosses = np.r_[False, (np.diff(bucket) > 0) & (np.diff(run) == 0)]
    tight = turning_radii(path, window=half_width)[1:-1] < metrics.TIGHT_FACTOR * half_width
    corner = np.flatnonzero(sharp | tight) + 1
    smooth_cut = np.flatnonzero(crosses & ~sharp & ~tight) + 1
    mids = 0.5 * (path[smooth_cut] + path[smooth_cut + 1])
    path = np.insert(path, smooth_cut + 1, mids, axis=0)
    corner = corner + np.searchsorted(smooth_cut, corner, side="left")
    smooth_cut = smooth_cut + 1 + np.arange(len(smooth_cut))
    bounds = np.r_[0, np.sort(np.r_[corner, smooth_cut]), len(path) - 1]
    return [path[a : b + 1] for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def _reference_road_parts(strands, road_width, cap):
    pieces, joins = [], []
    for s in strands:
        half = s.road_width(road_width) / 2
        path = _coverage_path(s, 2 * half)
        if len(path) == 1 and cap == "round":
            joins.append(shapely.Point(path[0]).buffer(half))
        if len(path) < 2:
            continue
        parts = _reference_pieces(path, half)
        pieces += [shapely.LineString(q).buffer(half, cap_style="flat", join_style="round") for q in parts]
        ends = [q[-1] for q in parts[:-1]]
        if s.closed:
            ends.append(path[0])
        elif cap == "round":
            ends += [path[0], path[-1]]
        joins += list(shapely.buffer(shapely.points(np.array(ends).reshape(-1, 2)), half))
    return pieces, joins


def random_strands(rng: np.random.Generator, n: int) -> list[Strand]:
    """Open walks with smooth bends, sharp corners and turns tighter than w/2 at steps from 0.02 to
    2 mm, small and large loops, two-point and one-point strands, some with their own width."""
    out = []
    for k in range(n):
        kind = k % 5
        if kind == 3:
            r = rng.uniform(0.2, 3.0)
            pts = circle(r, int(rng.integers(5, 120)), rng.uniform(-5, 5, 2)) + rng.normal(0, 0.01 * r, (1, 2))
            out.append(Strand(pts, closed=True, width=rng.choice([None, 0.5])))
            continue
        if kind == 4:
            m = int(rng.integers(1, 3))
            out.append(Strand(rng.uniform(-5, 5, (m, 2)), width=rng.choice([None, 0.3])))
            continue
        m = int(rng.integers(3, 80))
        step = rng.uniform(0.02, 2.0) * rng.uniform(0.5, 1.5, m)
        turn = rng.normal(0, [0.05, 0.4, 1.5][kind], m)
        turn[rng.random(m) < 0.1] += rng.choice([-1, 1]) * rng.uniform(0.5, 3.0)
        heading = np.cumsum(turn)
        pts = np.cumsum(np.c_[np.cos(heading), np.sin(heading)] * step[:, None], axis=0)
        out.append(Strand(pts + rng.uniform(-5, 5, 2), width=rng.choice([None, W * 0.6, W * 1.2])))
    return out


def _reference_turning_radii(points, closed=False, window=metrics.RADIUS_WINDOW):
    """turning_radii as it was written before it ran through the batched code, step for step."""
    h = window / 2
    path = _clean_path(points, closed)
    if closed and len(path) > 3:
        core = path[:-1]
        n = len(core)
        ext = np.vstack([core, core, core, core[:1]])
        s = _arc_length(ext)
        centres = np.arange(n, 2 * n)
    else:
        n = len(path)
        if n < 3:
            return np.full(n, np.inf)
        ext, s, centres = path, _arc_length(path), np.arange(n)
    sc = s[centres]
    seg_len = np.diff(s)

    def neighbour(target, side):
        target = np.clip(target, s[0], s[-1])
        if side < 0:
            v = np.searchsorted(s, target, side="right") - 1
            snap = (sc - s[v]) <= 2 * h
        else:
            v = np.minimum(np.searchsorted(s, target, side="left"), len(s) - 1)
            snap = (s[v] - sc) <= 2 * h
        seg = np.clip(np.searchsorted(s, target, side="right") - 1, 0, len(s) - 2)
        frac = (target - s[seg]) / seg_len[seg]
        interp = ext[seg] + (ext[seg + 1] - ext[seg]) * frac[:, None]
        return np.where(snap[:, None], ext[v], interp)

    return _circum_radius(neighbour(sc - h, -1), ext[centres], neighbour(sc + h, +1))


@pytest.mark.parametrize("seed", range(4))
def test_turning_radii_are_the_reference_floats_open_and_closed(seed):
    rng = np.random.default_rng(seed)
    strands = random_strands(rng, 40)
    checked = 0
    for st in strands:
        for closed in (False, True):
            for window in (0.2, 1.0, 5.0):
                got = turning_radii(st.points, closed, window)
                want = _reference_turning_radii(st.points, closed, window)
                assert got.tobytes() == want.tobytes()
                checked += len(got)
    assert checked > 1000
    for pts in ([[0.0, 0.0]], [[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]):  # few vertices
        for closed in (False, True):
            assert turning_radii(pts, closed).tobytes() == _reference_turning_radii(pts, closed).tobytes()


@pytest.mark.parametrize("seed", range(4))
def test_batched_turning_radii_are_the_per_polyline_floats(seed):
    rng = np.random.default_rng(seed)
    paths = [_coverage_path(s, W) for s in random_strands(rng, 60)]
    paths = [p for p in paths if len(p) >= 3]
    h = rng.uniform(0.1, 1.0, len(paths))
    counts = np.array([len(p) for p in paths])
    got = _open_turning_radii(np.concatenate(paths), np.r_[0, np.cumsum(counts)[:-1]], counts, h)
    want = np.concatenate([turning_radii(p, window=2 * hk) for p, hk in zip(paths, h)])
    assert np.array_equal(got, want)
    assert np.isfinite(want).any() and np.isinf(want).any()  # curved and straight stretches both met


@pytest.mark.parametrize("seed", range(4))
def test_batched_road_parts_are_the_per_strand_ones(seed):
    strands = random_strands(np.random.default_rng(seed), 40)
    for cap in ("flat", "round"):
        got, want = _road_parts(strands, W, cap), _reference_road_parts(strands, W, cap)
        for g, r in zip(got, want):
            assert len(g) == len(r)
            assert all(shapely.equals_exact(a, b, tolerance=0.0) for a, b in zip(g, r))
    cut = [len(_reference_pieces(_coverage_path(s, s.road_width(W)), s.road_width(W) / 2))
           for s in strands if len(s.points) > 2]
    assert max(cut) > 3  # the walks are cut (sharp, tight and smooth cuts), not taken whole
    # one path alone is cut as in the batch
    s = strands[1]
    path = _coverage_path(s, s.road_width(W))
    for a, b in zip(_pieces(path, s.road_width(W) / 2), _reference_pieces(path, s.road_width(W) / 2)):
        assert np.array_equal(a, b)


def test_overlap_area_is_the_union_of_pairwise_intersections_in_the_slice():
    rng = np.random.default_rng(7)
    strands = random_strands(rng, 10)
    box = shapely.box(-6, -6, 4, 4)  # cuts through many roads
    pieces, _ = _road_parts(strands, W, "flat")
    arr = np.array(pieces, dtype=object)
    i, j = shapely.STRtree(arr).query(arr)  # every pair whose boxes meet (the others share nothing)
    i, j = i[i < j], j[i < j]
    inter = shapely.intersection(arr[i], arr[j])
    want = shapely.intersection(shapely.union_all(inter[shapely.area(inter) > 0]), box).area
    got = _overlap_area(pieces, box)
    assert want > 1.0 and got == pytest.approx(want, rel=1e-10)
    assert coverage(strands, box, W)["overlap"] * box.area == pytest.approx(want, rel=1e-10)


def test_overlap_area_survives_a_failing_geos_noder(monkeypatch):
    # GEOS's floating noder threw a TopologyException on one layer of the drafted boss planned with
    # --slice-tolerance 0.1; the snap-rounded retry gives the same area to far better than the metric's 5 digits
    rng = np.random.default_rng(7)
    pieces, _ = _road_parts(random_strands(rng, 10), W, "flat")
    box = shapely.box(-6, -6, 4, 4)
    want = _overlap_area(pieces, box)
    union_all = shapely.union_all

    def failing(geoms, grid_size=None, **kw):
        if grid_size is None:
            raise shapely.errors.GEOSException("TopologyException: found non-noded intersection")
        return union_all(geoms, grid_size=grid_size, **kw)

    monkeypatch.setattr(shapely, "union_all", failing)
    assert want > 1.0 and _overlap_area(pieces, box) == pytest.approx(want, rel=1e-6)


def test_coverages_of_planned_and_filled_sets_are_each_sets_coverage():
    rng = np.random.default_rng(3)
    planned = random_strands(rng, 12)
    fill = [Strand(s.points, kind=PLASTIC, width=0.4) for s in random_strands(rng, 8)]
    box = shapely.box(-8, -8, 8, 8)
    both = planned[:8] + fill + planned[8:]  # gap fill goes among the planned roads' order
    got = coverages([planned, both], box, W)
    for cov, strands in zip(got, (planned, both)):
        want = coverage(strands, box, W)
        for key in ("covered", "void", "overlap", "outside", "slice_area", "deposited_area"):
            assert cov[key] == want[key]
        assert cov["void_geometry"].equals(want["void_geometry"])
    assert got[1]["covered"] > got[0]["covered"]
    assert not shapely.is_prepared(box)  # the slice is prepared for the call only
    shapely.prepare(box)
    coverages([planned], box, W)
    assert shapely.is_prepared(box)


def test_layer_metrics_with_a_memo_equal_those_without():
    rng = np.random.default_rng(5)
    strands = random_strands(rng, 10)
    box = shapely.box(-8, -8, 8, 8)
    field = UniformStandIn(0.3)
    cov = coverage(strands, box, W)
    plain = layer_metrics(strands, box, field, W, below=(strands[::-1], cov["void_geometry"]), cov=cov)
    memo: dict = {}
    for _ in range(2):  # the second call reads every per-strand value from the memo
        m = layer_metrics(strands, box, field, W, below=(strands[::-1], cov["void_geometry"]), cov=cov,
                          memo=memo)
        assert m == plain
    assert any(k[0] == "stacked_gaps" for k in memo) and any(k[0] == "length" for k in memo)
    # a strand built anew (another object at possibly the same id) is not taken from the memo
    moved = [Strand(s.points + 1.0, kind=s.kind, closed=s.closed, width=s.width) for s in strands]
    assert layer_metrics(moved, box, field, W, memo=memo) == layer_metrics(moved, box, field, W)


def test_a_path_doubling_back_turns_at_zero_radius():
    from cam.metrics import turning_radii

    r = turning_radii(np.array([[0.0, 0.0], [50.0, 0.0], [0.0, 0.0]]))
    assert r[1] == 0.0 and np.isinf(r[0]) and np.isinf(r[2])
    dense = np.c_[np.r_[np.linspace(0, 50, 51), np.linspace(49, 0, 50)], np.zeros(101)]
    assert turning_radii(dense).min() == 0.0
    assert np.isinf(turning_radii(np.c_[np.linspace(0, 50, 51), np.zeros(51)])).all()  # straight stays straight
