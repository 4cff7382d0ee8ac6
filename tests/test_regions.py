"""Print-job structure (cam/regions.py): plastic walls, the fiber region, which layers get fiber, role lengths."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, box

from cam.regions import fiber_layer_mask, layer_regions, parse_fiber_layers, wall_strands
from cam.strands import Strand
from geometry.errors import InputError
from tests.conftest import FIXTURES, run_cli

W = 0.9
# a plate with a hole: 40 x 20 mm, hole radius 5 mm (buffer resolution: the arcs are chords within 0.01 mm)
PLATE = box(0, 0, 40, 20).difference(Point(20, 10).buffer(5, quad_segs=64))


def _distance_to_boundary(pts, poly):
    return np.array([poly.boundary.distance(shapely.Point(p)) for p in pts])


def test_walls_are_rings_a_road_width_apart_inside_the_slice_outer_first_in_role():
    walls = wall_strands(PLATE, 2, W)
    # outline and hole of each of two walls, inner wall printed first, the outer wall last
    assert len(walls) == 4 and all(s.closed and s.kind == "plastic" for s in walls)
    assert [s.role for s in walls] == ["perimeter"] * 2 + ["external_perimeter"] * 2
    for s in walls:
        k = 0 if s.role == "external_perimeter" else 1
        d = _distance_to_boundary(s.points, PLATE)
        # every vertex at (k + 1/2) w from the slice's boundary (0.01 mm: chords of the round joins)
        assert np.allclose(d, (k + 0.5) * W, atol=0.01), (k, d.min(), d.max())
        # the whole road (w wide) lies inside the slice
        assert PLATE.buffer(0.01).contains(shapely.LineString(s.path()).buffer(W / 2, cap_style="flat"))
    outer = shapely.MultiLineString([s.path() for s in walls if s.role == "external_perimeter"])
    inner = [s for s in walls if s.role == "perimeter"]
    for s in inner:  # neighbouring walls w apart: roads touch, do not overlap
        assert np.allclose([outer.distance(shapely.Point(p)) for p in s.points], W, atol=0.01)


def test_the_fiber_region_is_the_slice_inset_by_the_walls_and_fiber_walls_keeps_only_the_outer_one():
    reg = layer_regions(PLATE, 2, W)
    assert reg.fiber_region.symmetric_difference(PLATE.buffer(-2 * W)).area < 1e-6
    assert reg.fiber_area == pytest.approx(reg.fiber_region.area)
    # the walls' roads never enter the fiber region (1e-3 mm² of numerical slack)
    band = shapely.union_all([shapely.LineString(s.path()).buffer(W / 2) for s in reg.walls])
    assert band.intersection(reg.fiber_region).area < 1e-3
    fw = layer_regions(PLATE, 2, W, fiber_walls=True)
    assert [s.role for s in fw.walls] == ["external_perimeter"] * 2
    assert fw.fiber_region.symmetric_difference(PLATE.buffer(-W)).area < 1e-6
    none = layer_regions(PLATE, 0, W)
    assert none.walls == [] and none.fiber_region.equals(PLATE)
    # a strip narrower than a wall: no ring fits beyond what fits, no fiber region
    thin = layer_regions(box(0, 0, 30, 2.0), 2, W)
    assert [s.role for s in thin.walls] == ["external_perimeter"] and thin.fiber_region.is_empty


def test_fiber_layers_rules():
    assert parse_fiber_layers("all") is None and fiber_layer_mask("all", 3) == [True] * 3
    assert parse_fiber_layers("30-40, 3-20") == ((3, 20), (30, 40))
    assert fiber_layer_mask("2-3,5", 6) == [False, True, True, False, True, False]
    assert fiber_layer_mask("every 3", 7) == [True, False, False, True, False, False, True]
    for bad in ("3-", "0-2", "5-3", "every 0", "x", "1,,2"):
        with pytest.raises(InputError, match="fiber.layers"):
            parse_fiber_layers(bad, "p.toml")


def test_strand_role_is_derived_from_kind_and_source_unless_given():
    pts = [[0, 0], [1, 0]]
    assert Strand(pts).printed_role == "fiber"
    assert Strand(pts, kind="plastic").printed_role == "infill"
    assert Strand(pts, kind="plastic", source="gap fill loop").printed_role == "gap_fill"
    assert Strand(pts, kind="plastic", role="floor").printed_role == "floor"
    # a fiber strand printed plastic (short, or on a layer without fiber) is infill
    assert dataclasses.replace(Strand(pts, role="fiber"), kind="plastic").printed_role == "infill"
    with pytest.raises(ValueError):
        Strand(pts, role="brim")


@pytest.mark.parametrize("toml, problem", [
    ("[process]\nwalls = -1\n", "process.walls must be >= 0"),
    ("[process]\nwalls = 1.5\n", "process.walls must be a whole number"),
    ('[fiber]\nlayers = "3-x"\n', "fiber.layers must be"),
])
def test_bad_structure_parameters_are_one_line_errors_and_nothing_is_written(tmp_path, toml, problem):
    cfg = tmp_path / "p.toml"
    cfg.write_text(toml)
    res = run_cli("plan", FIXTURES / "mbb" / "too.npz", "--config", cfg, "--out-dir", tmp_path / "out")
    assert res.returncode == 2
    assert res.stderr.strip().splitlines()[-1].startswith(f"fiberslice: error: {cfg}: {problem}"), res.stderr
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def structured_plan(tmp_path_factory):
    """The MBB in two 1 mm layers by the Poisson baseline (fast), 2 walls, fiber on layer 1 only: G-code,
    report and the plan."""
    from cam.pipeline import PlanOptions, load_inputs, plan
    from cam.process import load_process, process_from_dict
    from geometry.slicing import SliceOptions

    process = process_from_dict({"process": {"walls": 2}, "fiber": {"layers": "1"}}, base=load_process("cfc_marlin"))
    result = plan(load_inputs(str(FIXTURES / "mbb" / "too.npz")), SliceOptions(layer_height=1.0,
                                                                                first_layer_height=1.0),
                  process, PlanOptions(planner="poisson"))
    return result, process


def test_a_plan_prints_walls_first_fiber_only_inside_them_and_only_on_its_fiber_layers(structured_plan):
    result, process = structured_plan
    w = process.process.road_width
    assert len(result.layers) >= 2
    for i, lp in enumerate(result.layers):
        poly = lp.layer.polygon
        roles = [s.printed_role for s in lp.strands]
        assert lp.walls and roles[:len(lp.walls)] == [s.role for s in lp.walls]  # walls first
        fiber = [s for s in lp.strands if s.kind == "fiber"]
        if i == 0:
            assert fiber
            # fiber roads' centre lines stay in the fiber region (0.05 mm: the baseline's sampling); the
            # Poisson baseline runs roads along the region's edge, so a road's half width may lie on the
            # inner wall, never deeper (the spline planner keeps its roads inside the region it is given)
            region = poly.buffer(-process.process.walls * w)
            lines = shapely.MultiLineString([s.path() for s in fiber])
            assert region.buffer(0.05).contains(lines)
            deep = poly.difference(region.buffer(w / 2 + 0.05))
            foot = shapely.union_all([shapely.LineString(s.path()).buffer(w / 2, cap_style="flat") for s in fiber])
            assert foot.intersection(deep).area < 1e-3
        else:
            assert not fiber and "infill" in roles and lp.metrics["fiber_strands"] == 0
        m = lp.metrics
        # role lengths sum to the extruded length (each rounded to 0.001 mm)
        assert sum(m["length_by_role_mm"].values()) == pytest.approx(m["extruded_mm"], abs=0.01)
        assert m["length_by_role_mm"]["external_perimeter"] > 0 and m["length_by_role_mm"]["gap_fill"] > 0
        fiber_mm = sum(s.length for s in fiber)
        assert m["fiber_share"] == pytest.approx(fiber_mm * w / region.area if i == 0 else 0.0, rel=1e-3, abs=1e-5)
    t = result.totals
    assert sum(t["length_by_role_mm"].values()) == pytest.approx(t["extruded_mm"], abs=0.05)


def test_the_gcode_types_walls_and_prints_the_outer_wall_at_its_own_speed(structured_plan):
    from cam.gcode import build_gcode
    from cam.pipeline import toolpath_layers

    result, process = structured_plan
    text = build_gcode(toolpath_layers(result), process).text
    body = text.split(";LAYER:1", 1)[1]
    chunks = body.split(";TYPE:")[1:]
    types = {c.split("\n", 1)[0] for c in chunks}
    assert {"External perimeter", "Perimeter", "Internal infill", "Gap fill"} <= types and "Solid infill" not in types
    outer = [c for c in chunks if c.startswith("External perimeter")]
    feed = f"F{round(process.process.outer_wall_speed * 60)}"
    assert all(feed in c for c in outer)
