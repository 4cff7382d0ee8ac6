"""The continuity bound (tools/bound_continuity.py) on cases counted by hand: a constant strip needs no interior
end, a taper too narrow to turn back in loses one end per lane it sheds, a dead end keeps the #8 nest count, and
the DP agrees with enumerating every lane-count profile of a small member."""

import itertools
import math

import numpy as np
import pytest
from shapely.geometry import box

from tools.bound_continuity import (BoundOptions, Member, bound, combine, lane_capacity, layer_model, least_ends,
                                    member_front, nest_ends)

OPT = BoundOptions(road_width=0.9, min_radius=3.0)


def strip(length, r0, r1=None, free_start=False, free_end=False, step=0.5):
    """A straight member from x = 0 to ``length`` (mm), half-width r0 → r1 linearly."""
    k = int(round(length / step)) + 1
    x = np.linspace(0.0, length, k)
    r = np.linspace(r0, r0 if r1 is None else r1, k)
    return Member(np.stack([x, np.zeros(k)], axis=1), r, np.diff(x), free_start, free_end)


def full_area(m, opt=OPT):
    n = lane_capacity(m.radius, opt)
    return float((np.maximum(n[1:], n[:-1]) * opt.road_width * m.ds).sum())


def test_capacity_counts_lanes_of_width_w():
    # 9 mm holds 10 centre lines w apart, each w/2 from the flanks; 8.99 mm only 9
    assert list(lane_capacity(np.array([4.5, 4.495, 0.45, 0.4]), OPT)) == [10, 9, 1, 0]


def test_constant_strip_between_nodes_needs_no_interior_end():
    m = strip(100.0, 4.5)
    front = member_front(m, OPT)
    assert least_ends(front, full_area(m)) == 0


def test_narrow_taper_sheds_one_end_per_lane():
    # 6.3 mm → 2.7 mm: 7 lanes → 3, and 2 r_min = 6 mm of turn never fits beside a lane (room ≤ 5.4 mm)
    m = strip(60.0, 3.15, 1.35)
    n = lane_capacity(m.radius, OPT)
    assert (n[0], n[-1]) == (7, 3)
    front = member_front(m, OPT)
    assert least_ends(front, full_area(m)) == 4
    # giving up the lanes that would end costs area: each dropped lane saves its end
    assert least_ends(front, 0.5 * full_area(m)) < 4


def test_dead_end_keeps_the_nest_count():
    # #8: lanes turn back only in nests whose innermost pair is ≥ 2 r_min apart; at r_min 3, w 0.9 the 6 lanes
    # inside it end. A 9 mm member (10 lanes) fully covered up to its free end: 10 − 2·2 = 6 ends.
    m = strip(40.0, 4.5, free_end=True)
    assert least_ends(member_front(m, OPT), full_area(m)) == 6
    assert nest_ends(10, 0, 9.0 - 0.9, OPT) == 6
    # at r_min 0.25 every pair of neighbours turns back: 10 lanes, no end
    small = BoundOptions(road_width=0.9, min_radius=0.25)
    assert least_ends(member_front(m, small), full_area(m, small)) == 0


def test_wide_taper_turns_lanes_back_in_nests():
    # 12.15 mm → 2.7 mm (13 → 3 lanes). Full cover follows the capacity down one lane a step: 10 ends. Giving up
    # 3 % of the area lets the wide part shed lanes in pairs at once (a nest: 6 + 2 (j − 1)·0.9 + stay·0.9 mm of
    # room ≤ 11.25 mm), which saves ends; fewer ends never need more area
    m = strip(80.0, 6.075, 1.35)
    front = member_front(m, OPT)
    assert nest_ends(6, 3, 11.25, OPT) == 2  # 3 lanes go on, 2 pairs turn back in 6 + 1.8 + 2.7 = 10.5 mm
    full, eased = least_ends(front, full_area(m)), least_ends(front, 0.97 * full_area(m))
    assert full == 10 and eased < full
    ends = [least_ends(front, s * full_area(m)) for s in np.linspace(0.5, 1.0, 11)]
    assert ends == sorted(ends)


def _brute(m, opt, required):
    n = lane_capacity(m.radius, opt)
    w = opt.road_width
    best = None
    for prof in itertools.product(*[range(k + 1) for k in n]):
        area = sum(max(prof[k], prof[k + 1]) * w * m.ds[k] for k in range(len(n) - 1))
        if area < required - 1e-9:
            continue
        room = 2 * m.radius - 2 * opt.inset * w
        ends = 0
        for k in range(len(n) - 1):
            r = room[k] if n[k] >= n[k + 1] else room[k + 1]
            ends += nest_ends(abs(prof[k] - prof[k + 1]), min(prof[k], prof[k + 1]), r, opt)
        if m.free_end:
            ends += nest_ends(prof[-1], 0, room[-1], opt)
        best = ends if best is None else min(best, ends)
    return best


@pytest.mark.parametrize("free_end", [False, True])
def test_dp_matches_enumeration(free_end):
    # five stations, 2..4 lanes, a window wider than the member (every station sees the widest room)
    opt = BoundOptions(road_width=0.9, min_radius=1.0)
    m = Member(np.stack([np.arange(5.0), np.zeros(5)], axis=1), np.array([1.8, 1.4, 0.95, 1.4, 1.8]),
               np.ones(4), False, free_end)
    front = member_front(m, opt)
    for share in (0.3, 0.6, 0.8, 1.0):
        req = share * full_area(m, opt)
        assert least_ends(front, req) == _brute(m, opt, req)


def test_combine_is_the_best_split_of_ends():
    a, b = np.array([1.0, 5.0, 6.0]), np.array([2.0, 2.5, 9.0])
    c = combine([a, b])
    for e in range(len(c)):
        best = max(a[i] + b[e - i] for i in range(len(a)) if 0 <= e - i < len(b))
        assert c[e] == pytest.approx(max(best, c[e - 1] if e else -math.inf))


def test_rectangle_strip_from_its_medial_axis():
    # a 120 × 9 mm strip: one member 10 lanes wide with two free ends; full cover costs each dead end its 6
    model = layer_model(box(0, 0, 120, 9), OPT)
    assert len(model.members) == 1
    m = model.members[0]
    assert lane_capacity(np.median(m.radius)[None], OPT)[0] == 10
    assert m.free_start and m.free_end
    # the whole slice at share 0.99: the members must hold nearly all of it, so both dead ends pay
    got = bound([model], 0.99, OPT)
    assert got["ends"] is not None and got["ends"] >= 12
    # at share 0.3 four lanes suffice, and four turn back as one nest of two (6 + 0.9·2 ≤ 8.1 mm): no end; at 0.6
    # six lanes must reach each free end, of which 2 end beside that nest
    assert bound([model], 0.3, OPT)["ends"] == 0
    assert nest_ends(6, 0, 8.1, OPT) == 2
    assert bound([model], 0.6, OPT)["ends"] == 4


def test_capped_front_never_raises_the_bound():
    # a member whose all-lanes profile has more ends than the DP tracks: the cap grants the whole capacity
    # past it, so the least ends read from the front can only drop below the uncapped answer
    m = strip(60.0, 3.15, 1.35)
    exact = member_front(m, OPT)
    capped = member_front(m, BoundOptions(road_width=0.9, min_radius=3.0, max_ends=2))
    for share in (0.5, 0.8, 0.95, 1.0):
        req = share * full_area(m)
        assert least_ends(capped, req) <= least_ends(exact, req)
