"""The comparison's fiber count under r_min (cam.compare.fiber_within_radius)."""

import math

import numpy as np

from cam.compare import fiber_within_radius
from cam.strands import Strand


def _circle(radius, n=400):
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    return np.c_[radius * np.cos(t), radius * np.sin(t)]


def test_a_ring_within_r_min_is_one_strand_and_a_tighter_one_none():
    count, length = fiber_within_radius([Strand(_circle(10.0), "fiber", closed=True)], 3.0, 30.0)
    assert count == 1 and abs(length - 2 * math.pi * 10.0) < 0.01
    # every vertex of a 2 mm ring turns tighter than 3 mm: cut everywhere, no piece left
    assert fiber_within_radius([Strand(_circle(2.0), "fiber", closed=True)], 3.0, 1.0) == (0, 0.0)


def test_sharp_corners_cut_a_closed_square_into_its_sides():
    square = np.array([[0, 0], [40, 0], [40, 40], [0, 40]], float)
    count, length = fiber_within_radius([Strand(square, "fiber", closed=True)], 3.0, 30.0)
    assert count == 4 and abs(length - 160.0) < 1e-9
    # an open L: one cut at the corner, two legs
    assert fiber_within_radius([Strand(square[:3], "fiber")], 3.0, 30.0) == (2, 80.0)


def test_pieces_shorter_than_the_fiber_minimum_and_plastic_roads_do_not_count():
    leg = np.c_[np.linspace(0, 40, 200), np.zeros(200)]
    up = np.c_[np.full(100, 40.0), np.linspace(0.2, 20, 100)]
    bent = Strand(np.r_[leg, up], "fiber")  # 40 mm, a corner, 20 mm
    count, length = fiber_within_radius([bent], 3.0, 30.0)
    assert count == 1 and 38.0 < length <= 40.0  # the 20 mm leg would print plastic
    assert fiber_within_radius([Strand(leg, "plastic")], 3.0, 30.0) == (0, 0.0)
    # within r_min nothing is cut: the whole strand counts once
    assert fiber_within_radius([Strand(leg, "fiber")], 3.0, 30.0) == (1, 40.0)


def test_closed_strands_cut_round_their_start_and_repeated_first_vertices():
    square = np.array([[20, 0], [40, 0], [40, 40], [0, 40], [0, 0]], float)  # starts mid-side
    assert fiber_within_radius([Strand(square, "fiber", closed=True)], 3.0, 30.0) == (4, 160.0)
    # the same ring written with its first vertex repeated at the end
    assert fiber_within_radius([Strand(np.vstack([square, square[:1]]), "fiber", closed=True)], 3.0, 30.0) == (4, 160.0)
    # one tight vertex on a ring: one cut, one strand of the whole length
    t = np.linspace(0.0, 2 * math.pi, 400, endpoint=False)
    ring = np.c_[10 * np.cos(t), 10 * np.sin(t)]
    ring[100] *= 1.05  # a kink
    count, length = fiber_within_radius([Strand(ring, "fiber", closed=True)], 3.0, 30.0)
    total = np.hypot(*np.diff(np.vstack([ring, ring[:1]]), axis=0).T).sum()
    # the kink reads tight over a few vertices; the rest, round the start, is one strand
    assert count == 1 and 0.95 * total < length < total


def test_a_hairpin_is_a_cut_not_a_straight_line():
    out_and_back = np.array([[0.0, 0.0], [50.0, 0.0], [0.0, 0.0]])
    assert fiber_within_radius([Strand(out_and_back, "fiber")], 3.0, 30.0) == (2, 100.0)
    assert fiber_within_radius([Strand(np.zeros((5, 2)), "fiber")], 3.0, 0.0) == (0, 0.0)  # no road at all
