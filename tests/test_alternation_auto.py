"""Tests for ``--alternate auto`` (cam.alternation_auto, cam.pipeline.auto): the score, the seam rule, and the
choice on a ring planned through the spline planner.

The ring is small (outer radius 14 mm, inner 7, a hoop field as the Lamé solution of a pressurised ring
gives), two layers of one slice: every configuration is planned once, a few seconds on two shared cores.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from shapely.geometry import Point, box

from cam.alternation_auto import AutoOptions, choose, configuration_score, pattern_layers, staggers
from cam.strands import FIBER, PLASTIC, Strand

W = 0.9
OPTS = AutoOptions(cut_price=0.005)  # the price the plan derives from --cut-cost, given here


class _Along:
    """A field along x everywhere (unit directions, as OrientationField.direction returns)."""

    def direction(self, xy):
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.tile([1.0, 0.0], (len(xy), 1))


def _line(y: float, x0: float = 0.0, x1: float = 50.0, kind: str = FIBER) -> Strand:
    return Strand(np.array([[x0, y], [x1, y]]), kind)


def _sample(strands: dict, area: float = 100.0, weight: int = 1, polygon=None) -> dict:
    polygon = box(0, 0, area / 50, 50) if polygon is None else polygon  # 50 mm tall, ``area`` mm²
    return {"layer": 0, "weight": weight, "area": float(polygon.area), "polygon": polygon, "field": _Along(), "strands": strands,
            "why": {c: "no fit" for c, v in strands.items() if v is None}}


# ------------------------------------------------------------------------------------------------ the score
def test_score_is_fiber_cover_less_the_price_of_its_fiber_strands():
    # two 50 mm fiber roads and a 10 mm one: the short one prints plastic (shortest 30 mm) and is not counted
    s = _sample({"a": [_line(0), _line(1), _line(2, 0, 10)]}, polygon=box(0, -1, 50, 3))
    sc = configuration_score([s], "a", shortest=30.0, road_width=W, options=OPTS)
    assert sc["fiber_strands"] == 2
    assert sc["fiber_share"] == pytest.approx(100 * W / 200, rel=1e-4)
    assert sc["fiber_cover"] == pytest.approx(sc["fiber_share"], rel=1e-3)  # roads 1 mm apart: no overlap
    assert sc["alignment"] == pytest.approx(1.0)
    assert sc["score"] == pytest.approx(sc["fiber_cover"] - OPTS.cut_price * 2, abs=1e-4)


def test_overlapping_fiber_counts_once_in_the_cover():
    s = _sample({"a": [_line(0), _line(0.3)]}, polygon=box(0, -1, 50, 3))
    sc = configuration_score([s], "a", shortest=30.0, road_width=W, options=OPTS)
    assert sc["fiber_cover"] < 0.7 * sc["fiber_share"]


def test_a_configuration_without_a_fit_is_infeasible_and_says_why():
    sc = configuration_score([_sample({"a": None})], "a", 30.0, W, OPTS)
    assert sc == {"feasible": False, "why": "no fit"}


def test_plastic_roads_are_no_fiber():
    sc = configuration_score([_sample({"a": [_line(0, kind=PLASTIC)]})], "a", 30.0, W, OPTS)
    assert sc["fiber_strands"] == 0 and sc["fiber_share"] == 0 and sc["alignment"] is None


# ------------------------------------------------------------------------------------------------ seams
def test_identical_open_strands_stack_every_seam_and_moved_ones_none():
    same = {"a": [_line(y) for y in range(0, 20, 2)], "b": [_line(y, 20, 70) for y in range(0, 20, 2)]}
    s = _sample(same)
    alone = pattern_layers(["a"], [s], 30.0, W, rotate=True)
    assert alone["stacked_seams"] == 1.0 and alone["stacked_per_layer"] == 20
    assert not staggers(alone, OPTS)
    pair = pattern_layers(["a", "b"], [s], 30.0, W, rotate=True)  # ends 20 mm apart: none stacks
    assert pair["stacked_seams"] == 0.0 and staggers(pair, OPTS)


def test_one_strand_per_layer_is_allowed_its_two_stacked_ends():
    s = _sample({"a": [_line(0)]})
    st = pattern_layers(["a"], [s], 30.0, W, rotate=True)
    assert st["stacked_seams"] == 1.0 and st["stacked_per_layer"] == 2 and staggers(st, OPTS)


def test_rotated_rings_stagger_their_seams():
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    rings = [Strand(np.c_[r * np.cos(t), r * np.sin(t)], FIBER, closed=True) for r in (10, 12, 14, 16)]
    s = _sample({"a": rings})
    assert pattern_layers(["a"], [s], 30.0, W, rotate=True)["stacked_seams"] == 0.0
    assert pattern_layers(["a"], [s], 30.0, W, rotate=False)["stacked_seams"] == 1.0


# ------------------------------------------------------------------------------------------------ the choice
def test_the_best_staggering_pattern_is_chosen_and_every_configuration_scored():
    lanes = [_line(y) for y in range(0, 20, 2)]
    shifted = [_line(y, 20, 70) for y in range(0, 20, 2)]
    more = [_line(y) for y in range(0, 24, 2)]  # more fiber at the same cuts' price per mm: the best alone
    s = _sample({"a": more, "b": lanes, "c": shifted}, area=600.0)
    pattern, rec = choose([s], ("a", "b", "c"), 30.0, W, True, OPTS, "b,c")
    assert set(rec["scores"]) == {"a", "b", "c"}
    # alone each stacks every seam; a with b shares them too; a with c does not
    assert pattern == "a,c" and rec["chosen"] == ["a", "c"]
    good = {p: v["score"] for p, v in rec["patterns"].items() if v["staggers"]}
    assert rec["patterns"][pattern]["score"] == max(good.values())
    assert not rec["patterns"]["a"]["staggers"] and "a,c" in rec["reason"]


def test_when_no_pattern_keeps_f_and_staggers_stagger_comes_first_then_the_fixed_pair():
    lanes = [_line(y) for y in range(0, 20, 2)]
    tilted = [Strand(np.array([[20.0, y], [70.0, y + 20.0]]), FIBER) for y in range(0, 20, 2)]  # f 0.93
    pattern, rec = choose([_sample({"a": lanes, "b": tilted})], ("a", "b"), 30.0, W, True, OPTS, "x,y")
    assert set(pattern.split(",")) == {"a", "b"} and "keeps f" in rec["reason"]  # the one that staggers: f given up
    pattern, rec = choose([_sample({"a": lanes, "b": lanes[:5]})], ("a", "b"), 30.0, W, True, OPTS, "x,y")
    assert not any(v["staggers"] for v in rec["patterns"].values())  # b's ends are a's: every pattern stacks
    low = min(v["stacked_per_layer"] for v in rec["patterns"].values())
    assert rec["patterns"][pattern]["stacked_per_layer"] == low and "stacks fewest" in rec["reason"]
    # nothing to gain on the stagger: the fixed pair, when its configurations fit, measured as the others
    pattern, rec = choose([_sample({"a": lanes, "b": lanes[:5]})], ("a", "b"), 30.0, W, True, OPTS, "b,a")
    assert pattern == "b,a" and "fixed pair" in rec["reason"] and "b,a" in rec["patterns"]


def test_a_layer_carried_into_the_next_saves_its_cut():
    # one ring a layer: the ring above can start where this one ends, in the same direction
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    s = _sample({"a": [Strand(np.c_[10 * np.cos(t), 10 * np.sin(t)], FIBER, closed=True)]})
    assert pattern_layers(["a"], [s], 30.0, W, True, r_min=3.0, continuation=False)["cuts_per_layer"] == 1
    assert pattern_layers(["a"], [s], 30.0, W, True, r_min=3.0, continuation=True)["cuts_per_layer"] == 0


def test_no_feasible_configuration_prints_the_fixed_pair():
    pattern, rec = choose([_sample({"a": None, "b": None})], ("a", "b"), 30.0, W, True, OPTS, "a,b")
    assert pattern == "a,b" and "no configuration fits" in rec["reason"]


def test_a_configuration_far_below_the_best_alignment_is_not_a_candidate():
    aligned = [_line(y) for y in range(0, 20, 2)]
    tilted = [Strand(np.array([[0.0, y], [50.0, y + 20.0]]), FIBER) for y in range(0, 60, 2)]  # f 0.93, more fiber
    shifted = [_line(y, 20, 70) for y in range(0, 20, 2)]
    s = _sample({"a": aligned, "b": tilted, "c": shifted}, area=600.0)
    pattern, rec = choose([s], ("a", "b", "c"), 30.0, W, True, OPTS, "a,b")
    assert rec["scores"]["b"]["score"] > rec["scores"]["a"]["score"]
    assert not rec["scores"]["b"]["keeps_alignment"] and pattern == "a,c"
    assert all(not v["keeps_alignment"] for p, v in rec["patterns"].items() if "b" in p.split(","))


# ------------------------------------------------------------------------------------------------ a ring, planned
R_OUT, R_IN = 20.0, 10.0


def _ring_plan(alternate: str):
    """Two layers of one ring slice through the spline planner and the short-strand policy (as ``plan``)."""
    from cam.pipeline import Inputs, LayerPlan, Plan, PlanOptions, apply_short_strand_policy, run_splines
    from cam.process import load_process
    from geometry.field import OrientationField
    from geometry.slicing import Layer

    ring = Point(0, 0).buffer(R_OUT, 128).difference(Point(0, 0).buffer(R_IN, 128))
    x = y = np.linspace(-R_OUT - 2, R_OUT + 2, 64)
    X, Y = np.meshgrid(x, y)
    theta = np.arctan2(Y, X) + np.pi / 2  # hoop direction: the major principal stress of a pressurised ring
    field = OrientationField.from_grid(x, y, np.arctan(np.tan(theta)))
    process = load_process(None)
    part = SimpleNamespace(source="ring", kind="mesh", bounds=np.array([[-R_OUT, -R_OUT, 0], [R_OUT, R_OUT, 0.5]]),
                           height=0.5, repaired=[])
    layers = [LayerPlan(Layer(i, 0.125 + 0.25 * i, 0.25, ring)) for i in range(2)]
    plan = Plan(inputs=Inputs(part=part, field=field, field_source="ring"), layers=layers, same_as=[0, 0],
                options=PlanOptions(alternate=alternate))
    run_splines(plan, process, plan.options)
    apply_short_strand_policy(plan, process)
    return plan


@pytest.fixture(scope="module")
def ring_auto():
    return _ring_plan("auto")


def _fiber_per_layer(plan) -> float:
    return np.mean([sum(s.kind == FIBER for s in lp.strands) for lp in plan.layers])


def test_auto_on_a_ring_cuts_no_more_than_the_fixed_pair(ring_auto):
    fixed = _ring_plan("loops,field")
    assert "alternation" not in fixed.report()  # an explicit pattern: no choice recorded
    assert [lp.info["configuration"] for lp in fixed.layers] == ["loops", "field"]
    assert _fiber_per_layer(ring_auto) <= _fiber_per_layer(fixed)


def test_the_report_scores_every_configuration_and_the_chosen_pattern_best(ring_auto):
    from cam.seeding import CONFIGURATIONS

    rec = ring_auto.report()["alternation"]
    assert rec["mode"] == "auto" and set(rec["scores"]) == set(CONFIGURATIONS)
    chosen = ",".join(rec["chosen"])
    assert [lp.info["configuration"] for lp in ring_auto.layers] == [rec["chosen"][i % len(rec["chosen"])]
                                                                      for i in range(2)]
    good = [v["score"] for v in rec["patterns"].values() if v["staggers"]]
    assert rec["patterns"][chosen]["staggers"] and rec["patterns"][chosen]["score"] == max(good)
    assert rec["reason"] and rec["seconds"] >= 0


def test_auto_staggers_the_seams_it_prints(ring_auto):
    """The plan's own stacked seams (cam.metrics, fiber strands of layer 1 on layer 0) meet the rule auto
    chose by: at most half of a layer's seams stacked, or no more than the two ends of one strand."""
    from cam.metrics import stacked_seams

    below, above = ([s for s in lp.strands if s.kind == FIBER] for lp in ring_auto.layers)
    frac = stacked_seams(below, above, W)
    seams = sum(1 if s.closed else 2 for s in above)
    assert frac <= OPTS.max_stacked_seams or frac * seams <= OPTS.seam_allowance + 1e-9


def test_the_scored_slices_are_those_most_layers_print():
    from cam.pipeline.auto import scored_slices

    assert scored_slices([0, 0, 2, 2, 2, 5, 6, 6], 2) == [0, 2]  # 3 and 2 layers; 6 ties 0 and loses on index
    assert scored_slices([0, 1], 3) == [0, 1]


def test_with_fiber_off_auto_prints_the_fixed_pair_without_planning():
    from cam.alternation import STAGGERED_PAIR
    from cam.pipeline.auto import choose_pattern
    from cam.process import load_process, process_from_dict

    process = process_from_dict({"fiber": {"enabled": False}}, base=load_process(None))
    never = lambda *a, **k: pytest.fail("planned with fiber off")  # noqa: E731
    pattern, rec = choose_pattern(None, process, None, {}, never, never, {}, never, {})
    assert pattern == STAGGERED_PAIR and rec["chosen"] == STAGGERED_PAIR.split(",") and "fiber off" in rec["reason"]
