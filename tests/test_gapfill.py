"""Plastic gap fill (cam/gapfill.py): roads as wide as their gap, inside the slice, filling the void
the fiber roads leave; loops in thick voids; order; the MBB layer's void before and after."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import shapely

from cam.gapfill import GapFillOptions, fill_gaps, void_parts
from cam.metrics import coverage, road_footprint
from cam.strands import Strand

REPO = Path(__file__).resolve().parents[1]
W = 0.9


def _lanes(blocks):
    """Fiber strands along x over [0, 20] mm, stacked in y: ``blocks`` = [(roads, gap after), ...].
    Returns the strands, the slice (a rectangle just holding them) and the gaps as (y0, y1)."""
    strands, gaps, y = [], [], 0.0
    for n, gap in blocks:
        for _ in range(n):
            strands.append(Strand([[0.0, y + W / 2], [20.0, y + W / 2]]))
            y += W
        if gap:
            gaps.append((y, y + gap))
            y += gap
    return strands, shapely.box(0.0, 0.0, 20.0, y), gaps


def _outside(strands, polygon):
    return shapely.difference(road_footprint(strands, W), polygon).area


# ------------------------------------------------------------------------------ data


def test_strand_width_is_validated():
    assert Strand([[0, 0], [1, 0]]).width is None
    assert Strand([[0, 0], [1, 0]]).road_width(0.9) == 0.9
    assert Strand([[0, 0], [1, 0]], width=0.45).road_width(0.9) == 0.45
    for bad in (0.0, -0.1, math.nan, math.inf):
        with pytest.raises(ValueError):
            Strand([[0, 0], [1, 0]], width=bad)


def test_options_defaults_follow_the_road_width_and_are_checked():
    r = GapFillOptions(road_width=0.5).resolved()
    assert (r.min_width, r.max_width, r.min_area, r.min_length) == pytest.approx((0.2, 0.75, 0.25, 1.0))
    assert r.min_gap == pytest.approx(0.1) and r.resolution == pytest.approx(0.1)
    assert GapFillOptions(road_width=0.5, min_width=0.3).resolved().min_gap == pytest.approx(0.15)
    for bad in ({"road_width": 0.0}, {"min_width": 1.0, "max_width": 0.5}, {"min_gap": 0.5},
                {"width_step": 0.0}, {"min_area": -1.0}):
        with pytest.raises(ValueError):
            GapFillOptions(**bad)


# ------------------------------------------------------------------------------ synthetic slices


def test_parallel_gaps_get_one_road_each_as_wide_as_the_gap():
    strands, rect, gaps = _lanes([(3, 0.6), (3, 1.2), (3, 0.0)])
    fill = fill_gaps(rect, strands, GapFillOptions(road_width=W))
    assert fill and all(s.kind == "plastic" and s.width is not None for s in fill)
    for (y0, y1) in gaps:
        mine = [s for s in fill if np.all((s.points[:, 1] > y0) & (s.points[:, 1] < y1))]
        assert mine, (y0, y1)
        for s in mine:
            assert s.width == pytest.approx(y1 - y0, abs=0.05)
            assert np.abs(s.points[:, 1] - 0.5 * (y0 + y1)).max() < 0.05  # on the gap's centre line
        # the road runs the whole length, up to both ends of the gap
        assert sum(s.length for s in mine) == pytest.approx(20.0, abs=0.1)
    assert len(fill) == len(gaps)  # constant gaps: one piece each
    before = coverage(strands, rect, W)
    after = coverage(strands + fill, rect, W)
    assert before["void"] == pytest.approx(1.8 / 9.9, rel=1e-6)
    assert after["void"] < 1e-3 * before["void"]
    assert after["overlap"] < 1e-4
    assert _outside(fill, rect) < 1e-6


def test_wedge_gap_gets_pieces_whose_width_follows_the_gap():
    g0, g1, length = 0.4, 1.2, 20.0
    bottom = Strand([[0.0, W / 2], [length, W / 2]])
    top = Strand([[0.0, W + g0 + W / 2], [length, W + g1 + W / 2]])
    poly = shapely.Polygon([(0, 0), (length, 0), (length, 2 * W + g1), (0, 2 * W + g0)])
    fill = fill_gaps(poly, [bottom, top], GapFillOptions(road_width=W))
    widths = np.array([s.width for s in fill])
    assert 10 <= len(fill) <= 25  # about one piece per 0.05 mm of width change, not one per sample
    assert np.allclose(widths / 0.05, np.round(widths / 0.05), atol=1e-6)  # multiples of width_step
    cos = math.cos(math.atan((g1 - g0) / length))
    for s in fill:
        x = s.points[:, 0].mean()
        gap = (g0 + (g1 - g0) * x / length) * cos  # perpendicular gap at the piece's middle
        assert s.width == pytest.approx(gap, abs=0.06)
    # printed as one chain: each piece starts where the one before ended
    hops = [np.linalg.norm(b.start - a.end) for a, b in zip(fill[:-1], fill[1:])]
    assert max(hops) < 1e-9
    after = coverage([bottom, top] + fill, poly, W)
    assert after["void"] < 0.01 and after["overlap"] < 0.01
    assert _outside(fill, poly) < 1e-3 * poly.area


def test_narrow_gaps_are_left_or_printed_at_min_width():
    strands, rect, gaps = _lanes([(2, 0.1), (2, 0.27), (2, 0.0)])
    opts = GapFillOptions(road_width=W).resolved()
    assert gaps[0][1] - gaps[0][0] < opts.min_gap < gaps[1][1] - gaps[1][0] < opts.min_width
    fill = fill_gaps(rect, strands, GapFillOptions(road_width=W, min_area=0.0))
    assert fill
    y_mid = 0.5 * (gaps[1][0] + gaps[1][1])
    for s in fill:  # nothing in the 0.1 mm gap; the 0.27 mm gap printed min_width wide
        assert np.abs(s.points[:, 1] - y_mid).max() < 0.05
        assert s.width == pytest.approx(opts.min_width)


def test_thick_void_gets_nested_loops_that_do_not_overlap():
    rect = shapely.box(0.0, 0.0, 10.0, 6.0)
    fill = fill_gaps(rect, [], GapFillOptions(road_width=W))
    loops = [s for s in fill if s.closed]
    assert len(loops) == 3  # insets w/2, 3w/2, 5w/2 of a 6 mm wide void
    assert all(s.width == W for s in loops)
    # a (10 - 2d) x (6 - 2d) rectangle at inset d = (k + 1/2) w with corners rounded to radius w/2
    expect = [2 * (10 + 6) - 8 * W * (k + 0.5) - (8 - 2 * math.pi) * W / 2 for k in range(3)]
    assert sorted(s.length for s in loops) == pytest.approx(sorted(expect), abs=0.05)
    cov = coverage(fill, rect, W)
    assert cov["void"] < 0.05 and cov["overlap"] < 0.005
    assert _outside(fill, rect) < 1e-6


def test_nothing_to_fill():
    assert fill_gaps(shapely.Polygon(), []) == []
    strands, rect, _ = _lanes([(4, 0.0)])
    assert fill_gaps(rect, strands, GapFillOptions(road_width=W)) == []  # the roads fill it exactly


def test_void_parts_match_the_coverage_void():
    strands, rect, gaps = _lanes([(3, 0.6), (3, 1.2), (3, 0.0)])
    parts = void_parts(rect, strands, W)
    assert sum(p.area for p in parts) == pytest.approx(coverage(strands, rect, W)["void_geometry"].area, rel=1e-9)
    assert len(void_parts(rect, strands, W, min_area=0.6 * 20 + 1.0)) == 1  # only the 1.2 mm gap


def test_order_is_a_deterministic_nearest_neighbour_chain():
    strands, rect, gaps = _lanes([(2, 0.5), (2, 0.7), (2, 0.6), (2, 0.0)])
    start = np.array([20.0, 0.0])
    a = fill_gaps(rect, strands, GapFillOptions(road_width=W), start=start)
    b = fill_gaps(rect, strands, GapFillOptions(road_width=W), start=start)
    assert [(s.width, s.points.tobytes()) for s in a] == [(s.width, s.points.tobytes()) for s in b]
    # from (20, 0): the lowest gap first, entered at its x = 20 end, then zig-zag upwards
    mids = [s.points[:, 1].mean() for s in a]
    assert mids == sorted(mids)
    assert a[0].start[0] == pytest.approx(20.0, abs=0.1)
    for prev, nxt in zip(a[:-1], a[1:]):
        assert abs(nxt.start[0] - prev.end[0]) < 0.1  # entered at the nearer end
    # the default start is the end of the last given strand
    c = fill_gaps(rect, strands[::-1], GapFillOptions(road_width=W))
    assert np.linalg.norm(c[0].start - strands[0].end) < np.linalg.norm(c[-1].end - strands[0].end)


def test_a_hole_and_a_multipolygon_are_filled_inside_the_slice():
    ring = shapely.Point(0, 0).buffer(6.0).difference(shapely.Point(0, 0).buffer(2.0))
    other = shapely.box(10, -1, 14, 1)
    poly = shapely.union(ring, other)
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    fiber = [Strand(np.c_[r * np.cos(t), r * np.sin(t)], closed=True) for r in (2.45, 5.55)]
    fill = fill_gaps(poly, fiber, GapFillOptions(road_width=W))
    after = coverage(fiber + fill, poly, W)
    assert after["void"] < 0.06
    assert _outside(fill, poly) < 0.005 * poly.area


# ------------------------------------------------------------------------------ MBB


@pytest.fixture(scope="module")
def mbb_seeds():
    from cam.seeding import seed_layer
    from geometry.field import OrientationField
    from geometry.parts import load_part

    part = load_part(REPO / "fixtures" / "mbb" / "too.npz")
    t = part.too
    field = OrientationField.from_grid(t.x, t.y, t.theta, density=t.density)
    res = seed_layer(part.outline, field, quality=False)
    return part.outline, res.strands


# Measured on MBB layer 0 (w = 0.9 mm, defaults): branches void 9.6 % -> 2.2 %, loops 13.8 % -> 3.0 %;
# overlap added 0.49 % / 0.67 % of the slice (first measured: 11.2 % -> 2.0 %, 15.2 % -> 3.1 %, before the
# seeder's void fill and offset phase left less to fill).
@pytest.mark.parametrize("config", ["branches", "loops"])
def test_mbb_layer_void_after_gap_fill(mbb_seeds, config):
    poly, seeds = mbb_seeds
    fiber = seeds[config]
    fill = fill_gaps(poly, fiber, GapFillOptions(road_width=W))
    before = coverage(fiber, poly, W)
    after = coverage(fiber + fill, poly, W)
    assert before["void"] > 0.05  # the seeds leave real gaps to fill
    assert after["void"] <= 0.05
    assert after["overlap"] - before["overlap"] <= 0.01
    assert _outside(fill, poly) <= 0.01 * poly.area
    assert all(s.kind == "plastic" and 0.36 - 1e-9 <= s.width <= 1.35 + 1e-9 for s in fill)
