"""Floors, roofs and plastic infill (cam/solid.py, cam/regions.py): where they go and what they print."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, box

from cam.solid import infill_angle, infill_lines, solid_masks

W = 0.9


def _stl(tmp_path, name, boxes):
    """An STL of axis-aligned boxes ((x0, y0, z0), (x1, y1, z1)), mm, as one mesh of several shells."""
    import trimesh

    meshes = []
    for lo, hi in boxes:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        meshes.append(trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix(
            (lo + hi) / 2)))
    path = tmp_path / name
    trimesh.util.concatenate(meshes).export(path)
    return path


def _plan(path, toml: dict, planner="concentric", h=0.5, **inputs):
    from cam.pipeline import PlanOptions, load_inputs, plan
    from cam.process import load_process, process_from_dict
    from geometry.slicing import SliceOptions

    process = process_from_dict(toml, base=load_process("cfc_marlin"))
    return plan(load_inputs(str(path), "contour", **inputs), SliceOptions(layer_height=h, first_layer_height=h),
                process, PlanOptions(planner=planner)), process


def _roles(lp):
    return {s.printed_role for s in lp.strands}


def _lines(strands):
    return shapely.MultiLineString([s.path() for s in strands])


def test_infill_lines_are_serpentines_inside_the_region_at_the_angle_road_width_apart():
    region = box(0, 0, 40, 20).difference(Point(20, 10).buffer(5))
    for angle in (45.0, 135.0, 0.0):
        roads = infill_lines(region, W, angle, "floor")
        assert roads and all(s.kind == "plastic" and s.role == "floor" for s in roads)
        # every centre line within the region inset by w/2 (1e-3 w of slack: turns along the inset edge)
        assert region.buffer(-W / 2 + 2e-3).contains(_lines(roads))
        # joined into a few serpentines, not one strand a line
        assert len(roads) <= 4, len(roads)
        # the long moves run at the angle
        seg = np.concatenate([np.diff(s.points, axis=0) for s in roads])
        long = seg[np.linalg.norm(seg, axis=1) > 3 * W]
        ang = np.degrees(np.arctan2(long[:, 1], long[:, 0])) % 180
        assert np.allclose(np.minimum(abs(ang - angle), 180 - abs(ang - angle)), 0, atol=0.01)
        # roads w apart cover the region but for the corners and the hole's rim (> 93 %), without overlap
        foot = [shapely.LineString(s.path()).buffer(W / 2, cap_style="flat") for s in roads]
        assert shapely.union_all(foot).area / region.area > 0.93
    assert infill_angle(0, 45) == 45 and infill_angle(1, 45) == 135 and infill_angle(3, 90) == 0


def test_solid_masks_find_floors_over_air_and_roofs_under_air():
    lower, upper = box(0, 0, 40, 20), box(0, 0, 20, 20)
    slices = [lower] * 3 + [upper] * 3
    floors, roofs = solid_masks(slices, 2, 2)
    assert [round(f.area) for f in floors] == [800, 800, 0, 0, 0, 0]
    # the lower block's top: its right half has air within 2 layers above on layers 1 and 2
    assert [round(r.area) for r in roofs] == [0, 400, 400, 0, 400, 400]
    assert roofs[2].symmetric_difference(box(20, 0, 40, 20)).area < 1e-9


@pytest.fixture(scope="module")
def box_plan(tmp_path_factory):
    """A 60 x 30 x 3 mm box in six 0.5 mm layers, 2 walls, 2 floor and 2 roof layers (concentric planner)."""
    part = _stl(tmp_path_factory.mktemp("box"), "box.stl", [((0, 0, 0), (60, 30, 3.0))])
    return _plan(part, {"process": {"walls": 2, "floor_layers": 2, "roof_layers": 2}})


def test_a_box_prints_solid_plastic_on_its_first_and_last_two_layers_and_fiber_only_between(box_plan):
    result, process = box_plan
    n = len(result.layers)
    assert n == 6
    for i, lp in enumerate(result.layers):
        roles = _roles(lp)
        m, reg = lp.metrics, lp.info["regions"]
        solid = "floor" if i < 2 else "roof" if i >= n - 2 else None
        if solid:
            assert solid in roles and "fiber" not in roles and m["length_by_role_mm"][solid] > 0
            assert reg["fiber_region_mm2"] == 0 and m["fiber_share"] is None
            # the solid roads fill the inset slice (the walls' inside): length x w ~ its area
            inner = lp.layer.polygon.buffer(-2 * W)
            assert m["length_by_role_mm"][solid] * W == pytest.approx(inner.area, rel=0.06)
            assert reg[f"{solid}_mm2"] == pytest.approx(inner.area, rel=1e-3)
            # inside the walls' inside, inset by half a road; consecutive solid layers cross
            roads = [s for s in lp.strands if s.printed_role == solid]
            assert inner.buffer(-W / 2 + 2e-3).contains(_lines(roads))
            ang = infill_angle(i, process.process.solid_infill_angle)
            seg = np.concatenate([np.diff(s.points, axis=0) for s in roads])
            long = seg[np.linalg.norm(seg, axis=1) > 3 * W]
            assert np.allclose(np.degrees(np.arctan2(long[:, 1], long[:, 0])) % 180, ang, atol=0.01)
        else:
            assert {"floor", "roof"} & roles == set() and "fiber" in roles
            assert reg["fiber_region_mm2"] == pytest.approx(lp.layer.polygon.buffer(-2 * W).area, rel=1e-3)
        assert sum(m["length_by_role_mm"].values()) == pytest.approx(m["extruded_mm"], abs=0.01)
    angles = [{s.source for s in lp.strands if s.printed_role == "floor"} for lp in result.layers[:2]]
    assert angles == [{"floor 45°"}, {"floor 135°"}]
    t = result.totals["length_by_role_mm"]
    assert t["floor"] > 0 and t["roof"] > 0 and t["fiber"] > 0


def test_a_step_gets_a_roof_over_the_lower_block_and_fiber_beside_it(tmp_path):
    part = _stl(tmp_path, "step.stl", [((0, 0, 0), (60, 30, 1.5)), ((0, 0, 1.5), (30, 30, 3.0))])
    result, process = _plan(part, {"process": {"floor_layers": 1, "roof_layers": 2}})
    lp = result.layers[2]  # the lower block's top layer: roof on its right half, fiber on its left
    roof = [s for s in lp.strands if s.printed_role == "roof"]
    fiber = [s for s in lp.strands if s.kind == "fiber"]
    assert roof and fiber
    assert box(30, 0, 60, 30).buffer(-W / 2 + 2e-3).contains(_lines(roof))
    assert box(0, 0, 30, 30).buffer(1e-6).contains(_lines(fiber))
    assert lp.info["regions"]["roof_mm2"] == pytest.approx(30 * 30, rel=1e-3)
    # the layers above the step: fiber below the top roof layers, none in the floor
    assert "roof" not in _roles(result.layers[3]) and "fiber" in _roles(result.layers[3])
    assert "floor" in _roles(result.layers[0]) and "fiber" not in _roles(result.layers[0])
    assert {"roof"} <= _roles(result.layers[5]) and "fiber" not in _roles(result.layers[5])


# --------------------------------------------------------------------------- fiber regions (--fiber-region)


def _fiber_points(lp):
    return np.vstack([s.path() for s in lp.strands if s.kind == "fiber"])


def _outside(points, geom):
    """Distance, mm, of each point outside ``geom`` (0 inside)."""
    return np.array([geom.distance(shapely.Point(p)) for p in points])


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("regions")
    return (_stl(tmp, "plate.stl", [((0, 0, 0), (60, 30, 2.0))]),
            _stl(tmp, "half.stl", [((-5, -5, -1), (30, 35, 3.0))]))


@pytest.mark.parametrize("mode", ["fiber_regions", "no_fiber_regions"])
def test_a_fiber_region_keeps_the_fiber_inside_it_and_a_no_fiber_region_outside(plate, mode):
    part, half = plate
    result, _ = _plan(part, {}, h=1.0, **{mode: [str(half)]})
    left = box(-5, -5, 30, 35)
    for lp in result.layers:
        pts = _fiber_points(lp)
        reg = lp.info["regions"]
        plastic = [s for s in lp.strands if s.source.startswith("plastic region")]
        assert plastic and all(s.printed_role == "infill" for s in plastic)
        if mode == "fiber_regions":  # fiber within w/2 of the volume's section, plastic infill beyond it
            assert _outside(pts, left).max() <= W / 2
            assert box(30, 0, 60, 30).buffer(1e-6).contains(_lines(plastic))
        else:
            assert _outside(pts, box(30, -1, 61, 31)).max() <= W / 2
            assert box(0, 0, 30, 30).buffer(1e-6).contains(_lines(plastic))
        # the fiber share's denominator is the half the fiber may take
        assert reg["fiber_region_mm2"] == pytest.approx(900, rel=1e-3)
        assert reg["plastic_region_mm2"] == pytest.approx(900, rel=1e-3)
        assert lp.metrics["fiber_region_mm2"] == reg["fiber_region_mm2"]


def test_a_fiber_region_beside_the_part_leaves_it_plastic_and_says_so(plate, tmp_path):
    part, _ = plate
    away = _stl(tmp_path, "away.stl", [((100, 0, 0), (120, 30, 2.0))])
    result, _ = _plan(part, {}, h=1.0, fiber_regions=[str(away)])
    assert not any(s.kind == "fiber" for lp in result.layers for s in lp.strands)
    assert any("--fiber-region volumes leave no room for fiber" in w for w in result.warnings)


def test_a_fiber_region_turns_with_the_part(tmp_path):
    # the volume holds the lower half (z < 1) of the part's left end; upside down (--rotate 180,0,0) that is
    # the upper half, y mirrored about the part's centre
    part = _stl(tmp_path, "plate.stl", [((0, 0, 0), (60, 30, 2.0))])
    low_left = _stl(tmp_path, "low_left.stl", [((-1, -1, -1), (30, 20, 1.0))])
    kw = {"fiber_regions": [str(low_left)]}
    plain, _ = _plan(part, {}, h=1.0, **kw)
    turned, _ = _plan(part, {}, h=1.0, rotate=(180.0, 0.0, 0.0), **kw)
    has_fiber = [[any(s.kind == "fiber" for s in lp.strands) for lp in r.layers] for r in (plain, turned)]
    assert has_fiber == [[True, False], [False, True]]
    assert _outside(_fiber_points(plain.layers[0]), box(-1, -1, 30, 20)).max() <= W / 2
    assert _outside(_fiber_points(turned.layers[1]), box(-1, 10, 30, 31)).max() <= W / 2


def test_a_bad_fiber_region_file_is_a_one_line_error_and_nothing_is_written(tmp_path):
    from tests.conftest import FIXTURES, run_cli

    bad = tmp_path / "bad.stl"
    bad.write_text("solid nothing\nthis is no mesh\n")
    for opt, path, problem in [("--fiber-region", bad, "mesh"), ("--no-fiber-region", tmp_path / "missing.stl",
                                                                  "no such file"),
                               ("--fiber-region", FIXTURES / "mbb" / "too.npz", "mesh or STEP volume")]:
        res = run_cli("plan", FIXTURES / "parts" / "plate_hole.stl", "--field", "contour", opt, path,
                      "--out-dir", tmp_path / "out")
        assert res.returncode == 2, res.stderr
        lines = res.stderr.strip().splitlines()
        assert lines[-1].startswith(f"fiberslice: error: {path}: ") and problem in lines[-1], res.stderr
        assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- preview and page


def test_the_preview_and_the_page_show_walls_floors_roofs_infill_and_fiber_apart(box_plan, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cam.preview import ROLE_COLOURS, draw_toolpath, plot_toolpath
    from cam.viewer import view_from_plan

    result, process = box_plan
    colours = [c for c, _ in ROLE_COLOURS.values()]
    assert len(set(colours)) == len(colours)
    seen = {}
    for i in (0, 2, 5):
        lp = result.layers[i]
        fig, ax = plt.subplots()
        draw_toolpath(ax, lp.planned, result.inputs.field.for_z(lp.layer.z), W, gap_fill=lp.gap_fill,
                      structure=lp.walls)
        seen[i] = {t.get_text() for t in ax.get_legend().get_texts()}
        plt.close(fig)
    assert {"outer wall", "wall", "floor"} <= seen[0] and "roof" not in seen[0]
    assert "roof" in seen[5] and "fiber (colour: alignment)" in seen[2] and "floor" not in seen[2]
    lp = result.layers[0]
    out = plot_toolpath(tmp_path / "p.png", lp.layer, lp.planned, None, W, gap_fill=lp.gap_fill, structure=lp.walls)
    assert out.stat().st_size > 1000
    view = view_from_plan(result, process)
    assert {"Fiber", "Outer wall", "Wall", "Floor", "Roof"} <= set(view["roles"])


def test_place_like_moves_a_volume_exactly_as_the_part_is_turned():
    from geometry.parts import load_part
    from geometry.placement import orient_part, place_like
    from tests.conftest import FIXTURES

    bracket = load_part(FIXTURES / "parts" / "l_bracket.stl")
    for rotate, orient in [((90.0, 0.0, 30.0), None), (None, "flat"), ((0.0, 45.0, 0.0), "flat")]:
        # the part placed like itself is the turned part, vertex for vertex
        assert np.allclose(place_like(bracket, bracket, rotate, orient).mesh.vertices,
                           orient_part(bracket, rotate, orient).mesh.vertices, atol=1e-9)
    too = load_part(FIXTURES / "mbb" / "too.npz")
    turned = orient_part(too, (0.0, 0.0, 90.0))
    placed = place_like(too, too, (0.0, 0.0, 90.0))
    # a TOO part turns by quarter turns about its grid centre: its own mesh placed like it covers the turned
    # part's outline
    assert np.allclose(placed.mesh.bounds, turned.mesh.bounds, atol=1e-6)
    footprint = shapely.MultiPoint(placed.mesh.vertices[:, :2]).convex_hull
    assert footprint.symmetric_difference(turned.outline.convex_hull).area < 1e-6 * turned.outline.area
