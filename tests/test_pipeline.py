"""End to end through the pipeline functions: part → layers → strands → G-code, report and preview."""

from __future__ import annotations

import json
import math

import pytest

from cam.gcode import build_gcode
from cam.pipeline import PlanOptions, load_inputs, plan, toolpath_layers
from cam.process import load_process
from geometry.errors import InputError
from geometry.slicing import SliceOptions
from tests.conftest import FIXTURES, run_cli

MBB = FIXTURES / "mbb" / "too.npz"


@pytest.fixture(scope="module")
def poisson_plan():
    process = load_process("cfc_marlin")
    inputs = load_inputs(str(MBB))
    return plan(inputs, SliceOptions(layer_height=1.0, first_layer_height=1.0), process,
                PlanOptions(planner="poisson")), process


def test_baseline_plan_reuses_identical_slices_and_reports_metrics(poisson_plan):
    result, _ = poisson_plan
    assert len(result.layers) == 2 and result.same_as == [0, 0]
    assert result.layers[1].reused_from == 0
    assert [len(lp.strands) for lp in result.layers] == [len(result.layers[0].strands)] * 2
    m = result.layers[0].metrics
    assert m["alignment"] > 0.95 and m["covered"] > 0.85 and m["strands"] > 10
    # Identical layers stack their seams and gaps completely.
    assert result.layers[1].metrics["stacked_seams"] == pytest.approx(1.0)  # fiber strands' seams
    assert result.layers[1].metrics["stacked_seams_roads"] == pytest.approx(1.0)  # every road's
    assert result.layers[0].metrics["fiber_strands"] < result.layers[0].metrics["strands"]  # short ones print plastic
    report = json.loads(json.dumps(result.report()))
    assert report["totals"]["strands"] == sum(lp.metrics["strands"] for lp in result.layers)


def test_gap_fill_adds_plastic_roads_after_the_planned_ones_and_fills_the_voids(poisson_plan):
    """Gap fill (on by default) only adds plastic roads: the planned roads, their alignment and counts
    are those of a plan without it, and the void shrinks."""
    import dataclasses

    from cam.strands import PLASTIC

    result, process = poisson_plan
    off_process = dataclasses.replace(process, process=dataclasses.replace(process.process, gap_fill=False))
    off = plan(load_inputs(str(MBB)), SliceOptions(layer_height=1.0, first_layer_height=1.0), off_process,
               PlanOptions(planner="poisson"))
    assert "gap_fill" in result.stages_run and "gap_fill" not in off.stages_run
    w = process.process.road_width
    for lp, lo in zip(result.layers, off.layers):
        fill = lp.gap_fill
        assert fill and all(s.kind == PLASTIC for s in fill)
        assert all(0.4 * w - 1e-9 <= s.width <= 1.5 * w + 1e-9 for s in fill)
        assert lp.strands[len(lp.planned):] == fill  # printed after the planner's roads
        assert [s.points.tolist() for s in lp.planned] == [s.points.tolist() for s in lo.strands]
        m, mo = lp.metrics, lo.metrics
        assert m["alignment"] == mo["alignment"] and m["strands"] == mo["strands"] and m["cuts"] == mo["cuts"]
        assert m["void_planned"] == mo["void"] and m["void"] < 0.6 * mo["void"]  # Poisson: 6.5 % -> 3.3 %
        assert m["gap_fill_roads"] == len(fill) and mo["gap_fill_roads"] == 0
        assert m["overlap"] <= mo["overlap"] + 0.02 and m["outside"] <= mo["outside"] + 0.01
    # The stacking of what stays empty: without gap fill it is the planned roads' stacking; identical
    # layers stack their remaining voids completely either way.
    up, up_off = result.layers[1].metrics, off.layers[1].metrics
    assert up_off["stacked_gaps_printed"] == up_off["stacked_gaps"] == pytest.approx(1.0)
    assert up["stacked_gaps"] == pytest.approx(1.0) and up["stacked_gaps_printed"] == pytest.approx(1.0)
    assert result.totals["stacked_gaps_printed"] == up["stacked_gaps_printed"]


def test_gcode_of_a_plan_agrees_with_the_report(poisson_plan):
    result, process = poisson_plan
    program = build_gcode(toolpath_layers(result), process, summary=result.totals)
    stats = program.stats
    assert stats.layers == 2
    assert stats.extruded_length == pytest.approx(result.totals["extruded_mm"], rel=1e-3)
    assert program.text.count(";LAYER:") == 2
    again = build_gcode(toolpath_layers(result), process, summary=result.totals)
    assert again.text == program.text


def test_planning_without_a_field_is_a_clear_error():
    from tests.conftest import PARTS

    inputs = load_inputs(str(PARTS / "plate_hole.stl"))
    with pytest.raises(InputError, match="needs an orientation field"):
        plan(inputs, SliceOptions(layer_height=1.0), load_process(None), PlanOptions(planner="poisson"))


def test_cli_plan_with_a_baseline_writes_identical_gcode_twice(tmp_path):
    outs = []
    for run in ("a", "b"):
        res = run_cli("-q", "plan", MBB, "--planner", "poisson", "--layer-height", "1.0", "--config", "cfc_marlin",
                      "--out-dir", tmp_path / run, "--jobs", "2")
        assert res.returncode == 0, res.stderr
        outs.append((tmp_path / run / "too.gcode").read_bytes())
    assert outs[0] == outs[1] and len(outs[0]) > 10000
    report = json.loads((tmp_path / "a" / "too.report.json").read_text())
    assert report["gcode"]["layers"] == len(report["layers"])
    assert "gcode" in report["stages_run"]


def test_turn_policies_are_the_ordering_stage_policies():
    """The CLI and the pipeline repeat cam.ordering.POLICIES (so --help imports no stage); they agree, and
    an unknown policy is a clear input error."""
    import cam.cli
    import cam.pipeline
    from cam.ordering import DEFAULT_ALIGNMENT_BUDGET, POLICIES, OrderingOptions

    assert cam.cli.TURN_POLICIES == cam.pipeline.TURN_POLICIES == POLICIES
    assert cam.cli.PLANNERS == cam.pipeline.PLANNERS
    assert (cam.cli.DEFAULT_ALIGNMENT_BUDGET == cam.pipeline.DEFAULT_ALIGNMENT_BUDGET == DEFAULT_ALIGNMENT_BUDGET
            == OrderingOptions().budget_alignment)
    assert PlanOptions(turn_policy="cut").turn_policy == "cut"
    with pytest.raises(InputError, match="turn policy"):
        PlanOptions(turn_policy="zigzag")
    assert PlanOptions().alignment_budget == DEFAULT_ALIGNMENT_BUDGET and PlanOptions(alignment_budget=None).alignment_budget is None
    with pytest.raises(InputError, match="alignment-budget"):
        PlanOptions(alignment_budget=-0.1)
    from cam.joining import DEFAULT_CUT_COST, JoinOptions
    from cam.pipeline.options import DEFAULT_CUT_COST as PIPELINE_CUT_COST

    assert cam.cli.DEFAULT_CUT_COST == PIPELINE_CUT_COST == DEFAULT_CUT_COST == JoinOptions().cut_cost
    assert PlanOptions().cut_cost == DEFAULT_CUT_COST
    with pytest.raises(InputError, match="cut-cost"):
        PlanOptions(cut_cost=-1.0)


@pytest.fixture(scope="module")
def spline_plan():
    process = load_process("cfc_marlin")
    inputs = load_inputs(str(MBB))
    return plan(inputs, SliceOptions(layer_height=1.0, first_layer_height=1.0), process,
                PlanOptions(planner="splines", alternate="AB")), process


def test_spline_plan_of_the_mbb_keeps_r_min_and_its_gcode_agrees_with_the_report(spline_plan):
    """The default planner end to end on the default part: both configurations, every strand (turns and
    connections included) at r_min or wider, and the G-code's accounting equals the report's."""
    from cam.metrics import min_turning_radius

    result, process = spline_plan
    r_min = process.fiber.min_turning_radius
    assert [lp.info["configuration"] for lp in result.layers] == ["branches", "loops"]
    for lp in result.layers:
        assert lp.info["fit"]["constraint_satisfied"]
        assert min_turning_radius(lp.planned) >= 0.99 * r_min
        # a strand carried into the next layer stays the layer's last, gap fill goes before it
        assert not any(s.continues_to_next_layer for s in lp.strands[:-1])
        m = lp.metrics
        assert m["alignment"] >= 0.96 and m["outside"] <= 0.03 and m["overlap"] <= 0.05, m
    program = build_gcode(toolpath_layers(result), process, summary=result.totals)
    assert program.stats.layers == 2 and program.text.count(";LAYER:") == 2
    assert program.stats.extruded_length == pytest.approx(result.totals["extruded_mm"], rel=1e-3)
    # short fiber strands are plastic in the plan already, so the report counts the cuts the printer makes
    threshold = max(process.fiber.dead_length, process.fiber.min_strand_length)
    assert all(s.length >= threshold or s.continues_to_next_layer for lp in result.layers for s in lp.strands
               if s.kind == "fiber")
    assert program.stats.plastic_fallback == 0 and program.stats.cuts == result.totals["cuts"] > 0
    assert result.totals["fiber_strands"] < result.totals["strands"]
    again = build_gcode(toolpath_layers(result), process, summary=result.totals)
    assert again.text == program.text
    fiber = sum(s.length for lp in result.layers for s in lp.strands if s.kind == "fiber")
    assert result.totals["fiber_mm"] == pytest.approx(fiber, abs=0.01) and 0 < fiber < result.totals["extruded_mm"]
    # the gap fill fills most of the voids the two configurations share
    up = result.layers[1].metrics
    assert up["stacked_gaps_printed"] < 0.6 * up["stacked_gaps"], up


def test_phase_shift_moves_the_odd_layers_roads_by_half_a_spacing():
    """With the phase shift the odd layer's roads lie between the even layer's (about w/2 from them); a
    warm start from the unshifted fit used to undo the shift."""
    import numpy as np
    from scipy.spatial import cKDTree

    from cam.metrics import sample_polyline

    process = load_process("cfc_marlin")
    inputs = load_inputs(str(MBB))
    result = plan(inputs, SliceOptions(layer_height=1.0, first_layer_height=1.0), process,
                  PlanOptions(planner="splines", alternate="A", phase_shift=True, rotate_seams=False))
    w = process.process.road_width
    assert result.layers[1].info["phase_shift"] == pytest.approx(0.5)
    pts = [np.vstack([sample_polyline(s.points, 0.3, s.closed)[0] for s in lp.planned]) for lp in result.layers]
    d, _ = cKDTree(pts[0]).query(pts[1])
    assert np.median(d) == pytest.approx(w / 2, abs=0.15 * w)


def _two_layer_plan(process, short_fiber: bool = True):
    """A hand-built two-layer plan on a 60 x 12 mm slab: six 58 mm lanes per layer (spaced 1.3 w, so
    there are gaps to fill), layer 0's last lane carried into layer 1, plus a 10 mm fiber strand."""
    import dataclasses

    import numpy as np
    import shapely

    from cam.pipeline import Inputs, LayerPlan, Plan
    from cam.strands import Strand
    from geometry.field import OrientationField
    from geometry.parts import Part
    from geometry.slicing import Layer

    w, h = process.process.road_width, process.process.layer_height
    lanes = [Strand(np.array([[1.0, w / 2 + 1.3 * w * k], [59.0, w / 2 + 1.3 * w * k]])[:: -1 if k % 2 else 1])
             for k in range(6)]
    lanes[-1] = dataclasses.replace(lanes[-1], continues_to_next_layer=True)
    below = lanes[:-1] + ([Strand([[5.0, 11.5], [15.0, 11.5]])] if short_fiber else []) + lanes[-1:]
    above = [Strand(lanes[-1].points[::-1].copy())] + lanes[:-1]
    slab = shapely.box(0, 0, 60, 12)
    part = Part(source="slab", kind="mesh", mesh=None, too=None, outline=slab)
    inputs = Inputs(part=part, field=OrientationField.uniform(0.0), field_source=None)
    result = Plan(inputs, [LayerPlan(Layer(0, h / 2, h, slab), below), LayerPlan(Layer(1, 1.5 * h, h, slab), above)],
                  [0, 1])
    result.continuation = {"enabled": True, "continuations": 1, "cuts_per_layer": [6, 5], "cuts": 11}
    return result


def test_short_fiber_and_gap_fill_around_a_layer_continuation():
    """The short fiber strand prints plastic in the plan, the gap fill goes before the strand that carries
    on upwards, the writer accepts the continuation, and the report's cuts are the G-code's."""
    from cam.pipeline import apply_short_strand_policy, measure, run_gap_fill
    from cam.strands import FIBER, PLASTIC

    process = load_process("cfc_marlin")
    result = _two_layer_plan(process)
    apply_short_strand_policy(result, process)
    run_gap_fill(result, process)
    measure(result, process)
    below = result.layers[0]
    assert below.info["short_fiber"] == {"printed_plastic": 1, "dropped": 0}
    assert [s.kind for s in below.planned] == [FIBER] * 5 + [PLASTIC, FIBER]
    assert below.gap_fill and below.strands[-1].continues_to_next_layer and below.strands[-1].kind == FIBER
    assert below.strands[-1 - len(below.gap_fill):-1] == below.gap_fill  # fill just before the carried strand
    program = build_gcode(toolpath_layers(result), process, summary=result.totals)
    assert program.stats.continuations == 1 and program.stats.continuations_refused == 0
    assert program.stats.plastic_fallback == 0 and program.stats.cuts == result.totals["cuts"] == 11


def test_fiber_off_prints_every_planned_road_plastic():
    """A baseline plans fiber strands whatever the process; with fiber off they are counted as plastic."""
    import dataclasses

    from cam.pipeline import apply_short_strand_policy, measure

    neat = load_process("cfc_marlin")
    neat = dataclasses.replace(neat, fiber=dataclasses.replace(neat.fiber, enabled=False))
    result = _two_layer_plan(neat)
    apply_short_strand_policy(result, neat)
    measure(result, neat)
    assert all(s.kind == "plastic" and not s.continues_to_next_layer for lp in result.layers for s in lp.strands)
    assert result.totals["fiber_strands"] == result.totals["cuts"] == 0 and result.totals["strands"] == 13


def test_plan_with_a_contour_field_follows_the_walls_and_keeps_r_min():
    from cam.pipeline import CONTOUR_FIELD
    from tests.conftest import PARTS

    inputs = load_inputs(str(PARTS / "l_bracket.stl"), CONTOUR_FIELD)
    assert inputs.field is None and inputs.field_source == "contour"
    process = load_process(None)
    # "field": families seeded along the contour field's streamlines (one configuration keeps the test fast)
    result = plan(inputs, SliceOptions(layer_height=1.0, first_layer_height=1.0), process,
                  PlanOptions(alternate="field"))
    assert inputs.field is None  # the caller's inputs are left as they were: the plan holds its own copy
    fld = result.inputs.field
    assert fld is not None and len(fld.zs) == len(result.layers)
    # the field of a slice runs along the wall next to it: the L's bottom edge (y = 0) is along x
    lp = result.layers[0]
    assert abs(math.cos(fld.for_z(lp.layer.z).theta([[30.0, 1.0]])[0])) > 0.99
    r_min = process.fiber.min_turning_radius
    t = result.totals
    assert t["min_turning_radius_mm"] >= 0.99 * r_min
    assert t["alignment"] > 0.9 and t["fiber_strands"] > 0
    report = result.report()
    assert report["field"] == "contour"
    assert "field" in report["stages_run"]


def test_planning_without_a_field_names_the_contour_option():
    from tests.conftest import PARTS

    inputs = load_inputs(str(PARTS / "plate_hole.stl"))
    with pytest.raises(InputError, match="--field contour"):
        plan(inputs, SliceOptions(layer_height=1.0), load_process(None), PlanOptions(alternate="field"))


def test_a_configuration_that_cannot_keep_r_min_is_replaced_by_one_of_its_slice_that_can():
    """A configuration whose fit cannot keep r_min (the L bracket's loops rings, before the fitter dropped the
    guard nodes on cut road) hands its layers to the slice's other configuration (recorded as a fallback);
    a slice with no feasible configuration prints its fit without the families that break r_min, never
    stops the plan (issue #18)."""
    from types import SimpleNamespace

    import numpy as np
    from shapely.geometry import box

    from cam.fitting import FamilyFitReport
    from cam.pipeline import _Fallback
    from cam.seeding import fit_root
    from geometry.families import Family, FamilySet

    slice_ = SimpleNamespace(layer=SimpleNamespace(polygon=box(0, 0, 40, 10), index=0))
    plan_ = SimpleNamespace(same_as=[0, 0, 0, 0], layers=[slice_] * 4)
    root, _ = fit_root(np.column_stack([np.linspace(2, 38, 20), np.full(20, 5.0)]))
    fs = FamilySet([Family(root, 0.9, (-1, 0, 1), id="a"), Family(root.copy(), 0.9, (0,), id="b")])

    def rep(ok):
        fams = [FamilyFitReport("a", 0.9, 0.9, 5.0, 5.0 if ok else 1.0, 0, ok, None if ok else 2.0),
                FamilyFitReport("b", 0.9, 0.9, 5.0, 5.0, 0, True)]
        return SimpleNamespace(constraint_satisfied=ok, message="" if ok else "family 'a' cannot keep a turning "
                               "radius of 3 mm", families=fams, r_min=3.0)

    fits = {(0, "field", 1): (fs, rep(True)), (0, "loops", 0): (fs, rep(False))}
    fb = _Fallback(plan_, ("branches", "loops", "field"))
    resolved, configs, phases = fb.fitted(fits, lambda keys: [], ["loops", "field", "loops", "field"], [0, 1, 0, 1], 0.9)
    assert configs == ["field"] * 4 and phases == [1, 1, 1, 1]
    for i in (0, 2):
        (e,) = fb.entries[i]
        assert e["reason"] == "configuration_infeasible" and "printed as field shifted" in e["message"]
        assert e["area_mm2"] == pytest.approx(400.0)
    assert fb.entries[1] == [] and fb.entries[3] == []
    # no feasible configuration on the slice: family 'a' is dropped, 'b' printed
    fb = _Fallback(plan_, ("branches", "loops", "field"))
    resolved, configs, phases = fb.fitted({(0, "loops", 0): (fs, rep(False))}, lambda keys: [], ["loops"] * 4,
                                          [0] * 4, 0.9)
    kept, _rep, unshifted, dropped = resolved[(0, "loops", 0)]
    assert [f.id for f in kept.families] == ["b"] and dropped == ["a"] and not unshifted
    (e,) = fb.entries[0]
    assert e["reason"] == "family_infeasible" and e["family"] == "a" and "2 mm reachable" in e["message"]
    # its roads: 36 mm long, three 0.9 mm offsets (the end caps of their buffers add a little)
    assert 3 * 36 * 0.9 <= e["area_mm2"] <= 3 * 37 * 0.9


def test_per_layer_warnings_are_one_line_per_kind():
    """A tall part's slices each warn alike (boundary simplified, with their own numbers): one line for
    them all, naming the layers; a kind seen on one layer keeps its own line (issue #18)."""
    from cam.pipeline import _grouped_warnings, _ranges

    assert _ranges([9, 3, 4, 5, 7]) == "3–5, 7, 9"
    lines = _grouped_warnings([(i, f"boundary with {5000 + i} vertices simplified (tolerance 0.113 mm) to {150 + i}")
                               for i in (6, 7, 8, 12)] + [(3, "something else")])
    assert len(lines) == 2
    assert lines[0].startswith("4 layers: boundary with 5006 vertices") and "layers 6–8, 12" in lines[0]
    assert lines[1] == "layer 3: something else"


def test_the_report_says_which_layers_were_warm_started_and_from_where():
    """Two slabs 1 % apart in one configuration: the upper slice's fit starts from the lower one's, and its
    report names that layer; the first layer of the chain starts cold."""
    import shapely

    from cam.pipeline import Inputs, LayerPlan, Plan
    from cam.pipeline.splines import run_splines
    from geometry.field import OrientationField
    from geometry.parts import Part
    from geometry.slicing import Layer

    process = load_process("cfc_marlin")
    h = process.process.layer_height
    slabs = [shapely.box(0, 0, 40, 12), shapely.box(0, 0, 40, 12.12)]
    part = Part(source="slabs", kind="mesh", mesh=None, too=None, outline=slabs[1])
    inputs = Inputs(part=part, field=OrientationField.uniform(0.0), field_source=None)
    result = Plan(inputs, [LayerPlan(Layer(i, (i + 0.5) * h, h, s)) for i, s in enumerate(slabs)], [0, 1])
    run_splines(result, process, PlanOptions(alternate="A"))
    fits = [lp.info["fit"] for lp in result.layers]
    assert not fits[0]["warm_started"] and fits[0]["warm_started_from"] is None
    assert fits[1]["warm_started"] and fits[1]["warm_started_from"] == 0
