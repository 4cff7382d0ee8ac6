"""Near-identical slices share a plan (geometry/slice_groups.py, cam/regions.py split_layers, issue 21)."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point, box

from geometry.slice_groups import group_slices, topology

D = 0.02  # mm a drafted wall moves per layer in the synthetic stacks


def _drafted(n: int, step: float = D, hole_from: int | None = None, split_from: int | None = None):
    """``n`` discs shrinking by ``step`` mm a layer (a drafted boss), with a bore; from ``hole_from`` a second
    hole, from ``split_from`` a second region."""
    out = []
    for k in range(n):
        poly = Point(0, 0).buffer(15 - k * step, quad_segs=32).difference(Point(0, 0).buffer(4 + k * step / 2,
                                                                                              quad_segs=32))
        if hole_from is not None and k >= hole_from:
            poly = poly.difference(Point(9, 0).buffer(1.0))
        if split_from is not None and k >= split_from:
            poly = poly.union(box(20, -2, 24, 2))
        out.append(poly)
    return out


def _sizes(source: list[int]) -> list[int]:
    return [source.count(s) for s in sorted(set(source))]


def test_drafted_slices_group_at_the_tolerance_and_not_below_it():
    slices = _drafted(12)
    same = list(range(12))
    # each layer is D from the next: below D nothing groups
    assert group_slices(slices, 0.95 * D, same).source == same
    # at D, pairs: a third layer would put the first 2 D from the common region
    g = group_slices(slices, 1.05 * D, same)
    assert _sizes(g.source) == [2] * 6
    g = group_slices(slices, 3.05 * D, same)
    assert _sizes(g.source) == [4] * 3
    # groups are runs of consecutive layers, each printing its first layer's plan
    assert all(g.source[i] <= i and g.source[i] in (g.source[i - 1] if i else 0, i) for i in range(12))
    # the reported distance is the Hausdorff distance to the common region: the wall's move, within
    # the discretisation of the discs (0.1 %) and the densified Hausdorff (1e-3 mm)
    assert max(g.distance) <= 3.05 * D + 1e-3
    assert g.distance[0] == pytest.approx(3 * D, abs=2e-3)


def test_topology_changes_split_groups():
    # a new hole at layer 5, a new region at layer 8: no group spans either, however large the tolerance
    slices = _drafted(12, hole_from=5, split_from=8)
    g = group_slices(slices, 1.0, list(range(12)))
    assert g.source == [0] * 5 + [5] * 3 + [8] * 4
    assert [topology(slices[i]) for i in (0, 5, 8)] == [(1, 1), (1, 2), (2, 2)]
    # a change of role splits too (a floor against a fiber layer)
    roles = ["fiber"] * 6 + ["floor"] * 6
    assert group_slices(_drafted(12), 1.0, list(range(12)), roles).source == [0] * 6 + [6] * 6


def test_the_common_region_lies_inside_every_layer_of_its_group():
    slices = _drafted(10, step=0.03)
    rng = np.random.default_rng(21)
    # a wobbling outline (not nested), as a filleted or tessellated part gives
    slices = [s.intersection(box(-15 + rng.uniform(0, 0.05), -16, 16, 16)) for s in slices]
    g = group_slices(slices, 0.1, list(range(10)))
    assert len(set(g.source)) < 10
    for i, s in enumerate(slices):
        common = g.common[g.source[i]]
        # inside to GEOS's rounding: an area 1e-9 of the slice's
        assert common.difference(s).area <= 1e-9 * s.area
        # and the slice within the tolerance of it (the test is conservative)
        assert s.difference(common.buffer(0.1 + 1e-6)).area <= 1e-9 * s.area
        assert g.distance[i] <= 0.1 + 1e-6


def test_tolerance_zero_reproduces_the_identical_slice_groups():
    from geometry.slicing import Layer, identical_slices

    slices = _drafted(3) + _drafted(3)[::-1] + [_drafted(1)[0]] * 3
    layers = [Layer(i, 0.25 * i + 0.125, 0.25, s) for i, s in enumerate(slices)]
    same = identical_slices(layers)
    assert same == [0, 1, 2, 2, 1, 0, 0, 0, 0]
    g = group_slices(slices, 0.0, same)
    assert g.source == same and g.distance == [0.0] * len(slices)
    assert all(g.common[s] is slices[s] for s in set(same))
    # an identical twin higher up prints its twin's group's plan
    g = group_slices(slices, 1.05 * D, same)
    assert g.source[3:6] == [g.source[2], g.source[1], g.source[0]]


# --------------------------------------------------------------------------- the pipeline


def _frustum(tmp_path, height=2.0, draft_deg=5.0):
    """A Ø24 disc with a Ø8 bore, its walls drafted ``draft_deg``°: every layer a distinct slice."""
    import trimesh

    ring = Point(0, 0).buffer(12, quad_segs=16).difference(Point(0, 0).buffer(4, quad_segs=16))
    mesh = trimesh.creation.extrude_polygon(ring, height)
    v = mesh.vertices.copy()
    top = v[:, 2] > height / 2
    v[top, :2] *= 1 - height * np.tan(np.radians(draft_deg)) / 12
    mesh.vertices = v
    path = tmp_path / "frustum.stl"
    mesh.export(path)
    return path


@pytest.fixture(scope="module")
def frustum_plans(tmp_path_factory):
    from cam.pipeline import PlanOptions, load_inputs, plan
    from cam.process import load_process, process_from_dict
    from geometry.slicing import SliceOptions

    path = _frustum(tmp_path_factory.mktemp("frustum"))
    out = {}
    for tol in (0.0, 0.2):
        process = process_from_dict({"process": {"slice_tolerance": tol}}, base=load_process(None))
        out[tol] = plan(load_inputs(str(path), "contour"), SliceOptions(layer_height=0.5, first_layer_height=0.5),
                        process, PlanOptions(alternate="loops"))
    return out


def test_no_fiber_road_leaves_its_own_layers_slice(frustum_plans):
    from shapely.geometry import LineString

    grouped = frustum_plans[0.2]
    assert len(set(grouped.same_as)) == 1 and len(set(grouped.slice_as)) == 4  # one plan for four slices
    own_slices = [lp.layer.polygon for lp in grouped.layers]  # each layer is back to its own slice
    common = group_slices(own_slices, 0.2).common[0]  # no walls: the fiber regions are the slices
    fiber = 0
    for lp, own in zip(grouped.layers, own_slices):
        for s in lp.strands:
            if s.kind == "fiber" and len(s.points) > 1:
                fiber += 1
                line = LineString(s.points)
                # inside the region planned, so inside every layer of the group (1e-6 mm: GEOS rounding)
                assert common.buffer(1e-6).contains(line), (lp.layer.index, s.source)
                assert own.buffer(1e-6).contains(line), (lp.layer.index, s.source)
        # measured against its own slice, not the region planned
        assert lp.metrics["fiber_region_mm2"] == pytest.approx(own.area, abs=1e-3)
    assert fiber > 0


def test_the_report_names_each_layers_plan_and_its_distance(frustum_plans):
    rep = frustum_plans[0.2].report()
    assert rep["totals"]["distinct_slices"] == 4 and rep["totals"]["planned_slices"] == 1
    dist = [L["plan_source"]["distance_mm"] for L in rep["layers"]]
    assert [L["plan_source"]["layer"] for L in rep["layers"]] == [0, 0, 0, 0]
    # the outer wall narrows upwards and the bore (drafted a third as much) widens downwards: the region
    # planned has the top layer's wall and the bottom layer's bore, so the bottom layer is 3 layers of
    # 0.5 mm × tan 5° = 0.131 mm from it and the top one a third of that (1e-2 mm: the 16-gon discs)
    step = 0.5 * np.tan(np.radians(5.0))
    assert dist[0] == pytest.approx(3 * step, abs=0.01) and dist[-1] == pytest.approx(step, abs=0.01)
    assert dist == sorted(dist, reverse=True) and max(dist) <= 0.2
    assert rep["totals"]["plan_distance_max_mm"] == max(dist)
    # gap fill follows each layer's own outline: the wider layers fill the wider band by the wall
    fill = [L["gap_fill_mm"] for L in rep["layers"]]
    assert fill[0] >= fill[-1]
    flat = frustum_plans[0.0].report()
    assert flat["totals"]["planned_slices"] == flat["totals"]["distinct_slices"] == 4
    assert all(L["plan_source"] == {"layer": L["index"], "distance_mm": 0.0} for L in flat["layers"])


def test_slice_tolerance_is_a_checked_process_option():
    from cam.process import load_process
    from geometry.errors import InputError

    assert load_process(None).with_overrides(slice_tolerance=0.05).process.slice_tolerance == 0.05
    with pytest.raises(InputError, match="slice_tolerance"):
        load_process(None).with_overrides(slice_tolerance=-1.0)
