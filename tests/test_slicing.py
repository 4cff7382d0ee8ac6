"""Slicing parts into layers: counts, analytic areas, holes, coordinates."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from shapely.geometry import Polygon

from geometry.errors import InputError
from geometry.parts import Part, TooResult, load_part, too_outline
from geometry.slicing import SliceOptions, identical_slices, layer_heights, section_polygon, slice_part
from tests.conftest import PARTS


@pytest.fixture(scope="module")
def step_parts():
    """STEP loads import build123d (~3 s): load each once for the module."""
    return {name: load_part(PARTS / f"{name}.step") for name in ("plate_hole", "mbb_beam", "l_bracket", "two_solids")}


@pytest.mark.parametrize("name", ["plate_hole", "mbb_beam", "l_bracket"])
@pytest.mark.parametrize("fmt", ["stl", "step"])
def test_section_area_matches_cad(name, fmt, analytic, step_parts):
    part = step_parts[name] if fmt == "step" else load_part(PARTS / f"{name}.{fmt}")
    spec = analytic[name]
    layers = slice_part(part, SliceOptions(layer_height=0.5))
    assert len(layers) == round(spec["thickness_mm"] / 0.5)
    for layer in layers:
        assert layer.polygon.area == pytest.approx(spec["section_area_mm2"], rel=0.005)
        assert layer.holes == spec["holes_per_section"]
        assert len(layer.regions) == 1
        # Part XY kept: the slice lies where the CAD put it.
        assert np.allclose(layer.polygon.bounds, [*spec["bbox_mm"]["min"][:2], *spec["bbox_mm"]["max"][:2]], atol=0.01)


def test_step_sections_true_to_cad_within_0_01_mm(step_parts):
    """The hole of the plate is a true circle of radius 8 mm: every section vertex within 0.01 mm of it."""
    poly = section_polygon(step_parts["plate_hole"], 1.0)
    hole = np.asarray(poly.interiors[0].coords)
    r = np.hypot(hole[:, 0] - 50.0, hole[:, 1] - 20.0)
    assert np.abs(r - 8.0).max() < 0.01
    # Chord midpoints sag inwards from the circle by at most the tessellation tolerance.
    mid = (hole[1:] + hole[:-1]) / 2
    assert np.abs(np.hypot(mid[:, 0] - 50.0, mid[:, 1] - 20.0) - 8.0).max() < 0.01


def test_multi_solid_step_is_unioned(step_parts, analytic):
    part = step_parts["two_solids"]
    assert any("united 2 solids" in r for r in part.repaired)
    assert part.mesh.volume == pytest.approx(analytic["two_solids"]["volume_mm3"], rel=1e-3)
    layers = slice_part(part, SliceOptions(layer_height=1.0))
    assert all(len(l.regions) == 1 for l in layers)
    assert layers[0].polygon.area == pytest.approx(analytic["two_solids"]["section_area_mm2"], rel=1e-3)


def test_z_from_lowest_point_and_mid_layer_sections():
    mesh = trimesh.creation.box((10, 10, 3))
    mesh.apply_translation((0, 0, 101.5))  # the part sits at z = 100..103 in its file
    part = Part("box", "mesh", mesh)
    layers = slice_part(part, SliceOptions(layer_height=0.5, first_layer_height=0.3))
    assert layers[0].z == pytest.approx(0.15) and layers[0].height == pytest.approx(0.3)
    assert layers[1].z == pytest.approx(0.3 + 0.25)
    assert layers[-1].z_top == pytest.approx(3.0 - 0.2, abs=0.26)
    assert all(l.polygon.area == pytest.approx(100.0) for l in layers)


def test_layer_heights_cover_the_part_within_half_a_layer():
    for height, h in [(2.0, 0.25), (2.1, 0.3), (5.0, 0.7), (1.0, 1.0)]:
        plan = layer_heights(height, SliceOptions(layer_height=h))
        top = plan[-1][0] + plan[-1][1] / 2
        assert abs(top - height) <= h / 2 + 1e-9
        assert all(0 < z < height for z, _ in plan)


@pytest.mark.parametrize("h", [0.0, -0.2, float("nan")])
def test_bad_layer_height(h):
    with pytest.raises(InputError, match="layer height must be positive"):
        layer_heights(2.0, SliceOptions(layer_height=h), "p.stl")


def test_layer_height_larger_than_part():
    with pytest.raises(InputError, match="larger than the part"):
        layer_heights(2.0, SliceOptions(layer_height=2.5), "p.stl")


def test_slivers_dropped_and_counted():
    outline = Polygon([(0, 0), (10, 0), (10, 10), (0, 10)]).union(Polygon([(20, 0), (20.1, 0), (20.1, 0.1), (20, 0.1)]))
    mesh = trimesh.creation.extrude_polygon(outline.geoms[0], 1.0)
    part = Part("p", "too", mesh, outline=outline)
    layers = slice_part(part, SliceOptions(layer_height=0.5, sliver_area=0.05))
    assert all(l.dropped_slivers == 1 and len(l.regions) == 1 for l in layers)


def test_identical_slices_detects_repeats():
    mesh = trimesh.util.concatenate([trimesh.creation.box((10, 10, 1)).apply_translation((0, 0, 0.5)),
                                     trimesh.creation.box((4, 4, 1)).apply_translation((0, 0, 1.5))])
    layers = slice_part(Part("p", "mesh", mesh), SliceOptions(layer_height=0.5))
    assert identical_slices(layers) == [0, 0, 2, 2]


def test_too_outline_of_annulus_density_is_true_to_the_iso_contour():
    x = np.arange(100) + 0.5
    y = np.arange(60) + 0.5
    X, Y = np.meshgrid(x, y)
    r = np.hypot(X - 50, Y - 30)
    density = np.clip(0.5 + np.minimum(r - 10, 25 - r), 0, 1)
    outline = too_outline(TooResult(x, y, density, np.zeros_like(density), 2.0))
    assert outline.geom_type == "Polygon" and len(outline.interiors) == 1
    assert outline.area == pytest.approx(np.pi * (25**2 - 10**2), rel=0.002)
    hole = np.asarray(outline.interiors[0].coords)
    assert np.abs(np.hypot(hole[:, 0] - 50, hole[:, 1] - 30) - 10).max() < 0.1


def test_too_outline_reaches_the_domain_edge():
    x = np.arange(40) + 0.5
    y = np.arange(20) + 0.5
    outline = too_outline(TooResult(x, y, np.ones((20, 40)), np.zeros((20, 40)), 2.0))
    assert np.allclose(outline.bounds, (0, 0, 40, 20), atol=1e-6)


def test_too_with_nothing_above_threshold():
    x = np.arange(10) + 0.5
    with pytest.raises(InputError, match="no cell above the threshold"):
        too_outline(TooResult(x, x, np.full((10, 10), 0.3), np.zeros((10, 10)), 1.0), source="t.npz")


@pytest.mark.parametrize("fmt", ["stl", "step"])
def test_extruded_too_solid_slices_back_to_its_outline(fmt, step_parts):
    """tools/make_too_parts.py exports the TOO outline as a solid; its sections are that outline."""
    from tests.conftest import FIXTURES

    too = load_part(FIXTURES / "mbb" / "too.npz")
    solid = load_part(FIXTURES / "mbb" / f"mbb.{fmt}")
    poly = section_polygon(solid, 1.0)
    assert poly.area == pytest.approx(too.outline.area, rel=0.005)
    assert poly.symmetric_difference(too.outline).area < 0.005 * too.outline.area
    assert sum(len(p.interiors) for p in slice_part(solid, SliceOptions(layer_height=1.0))[0].regions) == 5
