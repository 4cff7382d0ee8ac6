"""The joining stage (cam.joining) and its Dubins connectors (geometry.dubins): joins where a connector at r_min
fits, never over a road or out of the part, and the cut ledger's reasons."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from cam.joining import CUT_REASONS, JoinOptions, join_strands
from cam.ordering import discrete_turning_radii
from cam.strands import Strand
from geometry.dubins import dubins_words

W, R = 0.9, 3.0


class _Along:
    """A uniform field along x."""

    def direction(self, xy):
        xy = np.asarray(xy, dtype=float)
        return np.stack([np.ones(xy.shape[:-1]), np.zeros(xy.shape[:-1])], axis=-1)


def _lane(x0, x1, y, n=60):
    return Strand(np.column_stack([np.linspace(x0, x1, n), np.full(n, y)]))


def _opts(cut_cost=8.0, **kw):
    return JoinOptions(cut_cost=cut_cost, r_min=R, road_width=W, min_fiber_length=30.0, **kw)


def test_every_dubins_word_reaches_the_goal_pose_at_the_radius():
    rng = np.random.default_rng(0)
    for _ in range(300):
        start = (*rng.uniform(-10, 10, 2), rng.uniform(0, 2 * math.pi))
        goal = (*rng.uniform(-10, 10, 2), rng.uniform(0, 2 * math.pi))
        words = dubins_words(start, goal, 2.5)
        assert len(words) >= 4  # the four CSC words always exist
        assert [p.length for p in words] == sorted(p.length for p in words)
        for p in words:
            x, y, th = p.end()
            assert math.hypot(x - goal[0], y - goal[1]) < 1e-9
            assert abs(math.remainder(th - goal[2], 2 * math.pi)) < 1e-9
    # a U-turn between lanes 2R apart is the semicircle
    assert dubins_words((0, 0, 0), (0, 6, math.pi), 3.0)[0].length == pytest.approx(3 * math.pi)


def test_lanes_two_radii_apart_join_by_a_turn_back_that_keeps_r_min_and_stays_inside():
    region = box(0, -5, 80, 15)  # room beyond the lane ends for the turn
    lanes = [_lane(5, 60, 0.0), _lane(60, 5, 6.5)]
    out, rep = join_strands(lanes, region, _Along(), _opts(cut_cost=20.0))
    assert rep["joins"] == 1 and len(out) == 1
    s = out[0]
    assert s.length == pytest.approx(2 * 55 + rep["connector_mm"], abs=0.5)
    radii = discrete_turning_radii(s.points)
    assert np.nanmin(radii) >= R * 0.99  # r_min kept on the connector
    assert region.buffer(1e-9).contains(Polygon(np.vstack([s.points, s.points[:1]])).convex_hull.exterior)
    assert rep["fiber_strands_before"] == 2 and rep["fiber_strands_after"] == 1
    assert len(rep["cut_ledger"]) == 2  # the chain's two ends


def test_no_join_when_the_turn_would_cross_a_road_or_leave_the_part():
    lanes = [_lane(5, 60, 0.0), _lane(60, 5, 6.5)]
    # a (plastic) road across the turn's way beyond the right ends; the left ends sit on the part's edge,
    # where even cut back by r_min the turn would leave the part
    blocker = Strand(np.column_stack([np.full(50, 63.0), np.linspace(-4, 12, 50)]), kind="plastic")
    out, rep = join_strands(lanes + [blocker], box(5.0, -5, 80, 15), _Along(), _opts(cut_cost=20.0))
    assert rep["joins"] == 0 and len(out) == 3
    assert {e["reason"] for e in rep["cut_ledger"]} == {"free_edge", "crossing"}
    assert {e["reason"] for e in rep["cut_ledger"]} <= set(CUT_REASONS)


def test_ends_at_a_free_edge_are_cut_back_so_the_turn_back_fits_inside():
    lanes = [_lane(5, 60, 0.0), _lane(60, 5, 6.5)]
    region = box(4.5, -5, 60.5, 15)  # no room at either end as the lanes are
    out, rep = join_strands(lanes, region, _Along(), _opts(cut_cost=20.0))
    assert rep["joins"] == 1 and rep["cut_back_mm"] == pytest.approx(2 * 1.02 * R, rel=0.01)
    assert out[0].points[:, 0].min() >= 4.5 + 0.35 * W  # the turn stays inside, clear of the edge
    assert np.nanmin(discrete_turning_radii(out[0].points)) >= R * 0.99


def test_the_cut_cost_prices_misalignment():
    lanes = [_lane(5, 60, 0.0), _lane(60, 5, 6.5)]
    region = box(0, -5, 80, 15)
    # the semicircle at 1.02 r_min costs about (π − 2)·r ≈ 3.5 mm of misalignment
    _, cheap = join_strands(lanes, region, _Along(), _opts(cut_cost=2.0))
    assert cheap["joins"] == 0 and cheap["cuts_by_reason"]["budget"] == 4
    _, dear = join_strands(lanes, region, _Along(), _opts(cut_cost=5.0))
    assert dear["joins"] == 1 and 3.0 < dear["misalignment_mm"] < 4.5
    _, off = join_strands(lanes, region, _Along(), _opts(cut_cost=0.0))
    assert off["joins"] == 0


def test_a_short_piece_joins_a_fiber_strand_and_short_pieces_start_a_new_one_when_it_pays_its_cut():
    region = box(0, -5, 100, 15)
    # collinear, a gap of 3 mm: a straight connector, no misalignment
    out, rep = join_strands([_lane(5, 50, 0.0), _lane(53, 70, 0.0)], region, _Along(), _opts())
    assert rep["joins"] == 1 and out[0].length == pytest.approx(65, abs=0.1)
    pieces = [_lane(5, 20, 0.0), _lane(23, 40, 0.0)]  # 15 and 17 mm: plastic each, 35 mm joined
    out, rep = join_strands(pieces, region, _Along(), _opts(cut_cost=8.0))
    assert rep["joins"] == 1 and rep["fiber_strands_before"] == 0 and rep["fiber_strands_after"] == 1
    out, rep = join_strands(pieces, region, _Along(), _opts(cut_cost=40.0))  # a cut dearer than 35 mm of fiber
    assert rep["joins"] == 0 and rep["fiber_strands_after"] == 0
    # three pieces that only together carry fiber: the first join (still too short) is kept for the second
    out, rep = join_strands([_lane(5, 15, 0.0), _lane(17, 27, 0.0), _lane(29, 39, 0.0)], region, _Along(), _opts())
    assert rep["joins"] == 2 and len(out) == 1 and out[0].length == pytest.approx(34, abs=0.1)


def test_joined_strands_keep_every_point_of_the_roads_they_join():
    lanes = [_lane(5, 60, 0.0), _lane(60, 5, 6.5), _lane(5, 60, 13.0)]
    out, rep = join_strands(lanes, box(0, -5, 80, 20), _Along(), _opts(cut_cost=20.0))
    assert rep["joins"] >= 1
    pts = np.vstack([s.points for s in out])
    for lane in lanes:
        d = np.min(np.linalg.norm(pts[None, :, :] - lane.points[:, None, :], axis=2), axis=1)
        assert d.max() < 1e-6  # no road lost: joining only adds connectors


def test_a_connector_meets_a_strand_that_bends_at_its_end_without_a_kink():
    """End headings are read off the polyline: where a strand bends at its end, the junction is checked."""
    t = np.linspace(-math.pi / 2, 0.0, 40)
    bend = np.column_stack([40 + 3.2 * np.cos(t), 3.2 + 3.2 * np.sin(t)])  # a quarter turn at 3.2 mm
    a = Strand(np.vstack([np.column_stack([np.linspace(5, 40, 40)[:-1], np.zeros(39)]), bend]))
    b = _lane(60, 5, 14.0)
    out, rep = join_strands([a, b], box(0, -5, 80, 25), _Along(), _opts(cut_cost=40.0))
    for s in out:
        assert np.nanmin(discrete_turning_radii(s.points)) >= R * 0.99


def test_batched_word_sampling_and_junction_radii_give_each_word_its_own_floats():
    """best_many samples every word of every pair at once and checks their junction radii at once (issue 21):
    the points, tangents, arc lengths and verdicts are bit for bit those of one word at a time."""
    from cam.joining.connectors import ConnectorFinder, End, _sample_words, _word_arc_lengths

    rng = np.random.default_rng(3)
    words, pairs, owner = [], [], []
    for _ in range(150):
        a = (*rng.uniform(-20, 20, 2), rng.uniform(0, 2 * math.pi))
        b = (*rng.uniform(-20, 20, 2), rng.uniform(-7, 7))
        inner_a = tuple(map(tuple, np.array(a[:2]) - np.outer(np.arange(1, 4) * 0.3, [math.cos(a[2]), math.sin(a[2])])))
        pairs.append((End(0, True, a[:2], a[2], 0.0, inner_a), End(1, False, b[:2], b[2] - math.pi, 0.0, ())))
        for p in dubins_words(a, b, R)[:4]:
            words.append(p)
            owner.append(len(pairs) - 1)
    pts, tans, counts = _sample_words(words, 0.25)
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    s = _word_arc_lengths(pts, starts, counts)
    finder = ConnectorFinder([np.array([[100.0, 100.0], [101.0, 100.0]])], None, None,
                             JoinOptions(road_width=W, r_min=R))
    which = rng.random(len(words)) < 0.8
    smooth = finder._smooth_many(pairs, owner, pts, starts, counts, which)
    for k, p in enumerate(words):
        q, t = p.sample(0.25)
        sl = slice(starts[k], starts[k] + counts[k])
        assert np.array_equal(pts[sl], q) and np.array_equal(tans[sl], t)
        assert np.array_equal(s[sl], np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
        a, b = pairs[owner[k]]
        assert smooth[k] == (bool(which[k]) and finder._smooth_junctions(a, q, b))
