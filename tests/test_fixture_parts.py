"""Reference parts (tools/make_parts.py) and Kirsch fields (tools/make_fields.py) agree with their analytic values."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from build123d import import_step  # imported once: it costs ~3 s

ROOT = Path(__file__).resolve().parents[1]
PARTS = ROOT / "fixtures" / "parts"
PLATE = ROOT / "fixtures" / "plate_hole"
ANALYTIC = json.loads((PARTS / "analytic.json").read_text())
SOLID_PARTS = ["plate_hole", "mbb_beam", "l_bracket"]


def _load_tool(name: str):
    spec = importlib.util.spec_from_file_location(f"_fixture_tool_{name}", ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


make_fields = _load_tool("make_fields")


def _mid_section(mesh: trimesh.Trimesh, z: float):
    """Shapely (Multi)Polygon of the mesh's section at height z, in the part's own XY (mm)."""
    path = mesh.section(plane_origin=[0, 0, z], plane_normal=[0, 0, 1])
    planar, _ = path.to_2D(to_2D=np.eye(4))  # identity keeps the part's XY
    polys = planar.polygons_full
    assert len(polys) == 1
    return polys[0]


def test_analytic_areas_follow_the_formulas():
    parts = ANALYTIC["parts"]
    assert parts["plate_hole"]["section_area_mm2"] == pytest.approx(100 * 40 - math.pi * 8**2, rel=1e-12)
    assert parts["l_bracket"]["section_area_mm2"] == pytest.approx(
        (60 + 40 - 12) * 12 + 5**2 * (1 - math.pi / 4) - 2 * math.pi * 2.5**2, rel=1e-12
    )
    assert parts["two_solids"]["section_area_mm2"] == pytest.approx(20 * 10 + 20 * 10 - 10 * 5)
    for name, entry in parts.items():
        assert entry["build123d_face_area_mm2"] == pytest.approx(entry["section_area_mm2"], rel=1e-6), name
        assert entry["volume_mm3"] == pytest.approx(entry["section_area_mm2"] * entry["thickness_mm"], rel=1e-12)


@pytest.mark.parametrize("name", SOLID_PARTS)
def test_stl_is_watertight_with_analytic_volume_and_section(name):
    entry = ANALYTIC["parts"][name]
    path = PARTS / entry["files"]["stl"]
    assert path.stat().st_size < 300_000
    mesh = trimesh.load(path)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(entry["volume_mm3"], rel=5e-3)
    np.testing.assert_allclose(mesh.bounds, [entry["bbox_mm"]["min"], entry["bbox_mm"]["max"]], atol=1e-4)
    section = _mid_section(mesh, entry["thickness_mm"] / 2)
    # Chords within 0.001 mm of the arcs: the section area is true to ~1e-5 relative.
    assert section.area == pytest.approx(entry["section_area_mm2"], rel=2e-5)
    assert len(section.interiors) == entry["holes_per_section"]


@pytest.mark.parametrize("name", SOLID_PARTS)
def test_step_imports_as_one_solid_with_analytic_volume(name):
    entry = ANALYTIC["parts"][name]
    path = PARTS / entry["files"]["step"]
    assert path.stat().st_size < 300_000
    shape = import_step(path)
    assert len(shape.solids()) == 1
    assert shape.volume == pytest.approx(entry["volume_mm3"], rel=1e-3)
    bb = shape.bounding_box()
    np.testing.assert_allclose([tuple(bb.min), tuple(bb.max)], [entry["bbox_mm"]["min"], entry["bbox_mm"]["max"]], atol=1e-4)


def test_mbb_members_are_four_to_six_mm_wide():
    mesh = trimesh.load(PARTS / "mbb_beam.stl")
    section = _mid_section(mesh, 1.0)
    # Eroding by 2 mm keeps every member (all >= 4 mm wide), so the truss stays one piece with all cut-outs.
    eroded = section.buffer(-2.0)
    assert eroded.geom_type == "Polygon" and len(eroded.interiors) == ANALYTIC["parts"]["mbb_beam"]["holes_per_section"]
    # Eroding by 3 mm removes members (<= 6 mm wide): only the junctions remain, disconnected.
    assert section.buffer(-3.0).geom_type == "MultiPolygon"


def test_two_solids_step_holds_two_overlapping_solids():
    entry = ANALYTIC["parts"]["two_solids"]
    shape = import_step(PARTS / "two_solids.step")
    solids = shape.solids()
    assert len(solids) == entry["n_solids"] == 2
    union = solids[0].fuse(solids[1])
    assert union.volume == pytest.approx(entry["volume_mm3"], rel=1e-3)
    # The fixture only tests unioning if summing the solids gives a different answer.
    assert sum(s.volume for s in solids) > union.volume * 1.1


def test_no_solid_step_has_a_face_but_no_solid():
    shape = import_step(PARTS / "no_solid.step")
    assert len(shape.solids()) == 0
    assert len(shape.faces()) >= 1


def test_open_box_stl_stays_open_after_trimesh_repair():
    mesh = trimesh.load(PARTS / "open_box.stl")
    assert not mesh.is_watertight
    trimesh.repair.fix_normals(mesh)
    assert not trimesh.repair.fill_holes(mesh)
    assert not mesh.is_watertight


def _kirsch_csv() -> np.ndarray:
    header = (PLATE / "kirsch.csv").read_text().splitlines()[0]
    assert header == "x,y,sxx,syy,sxy"
    return np.loadtxt(PLATE / "kirsch.csv", delimiter=",", skiprows=1)


def _row(data: np.ndarray, x: float, y: float) -> np.ndarray:
    hit = np.flatnonzero((data[:, 0] == x) & (data[:, 1] == y))
    assert len(hit) == 1
    return data[hit[0], 2:]


def test_kirsch_csv_far_field_and_concentration():
    data = _kirsch_csv()
    r = np.hypot(data[:, 0] - 50, data[:, 1] - 20)
    assert r.min() >= 8.0 and data[:, 0].min() == 0 and data[:, 0].max() == 100 and data[:, 1].max() == 40
    # Farthest sample from the hole: the perturbation decays like (a/r)^2 (coefficient <= 3 in Kirsch's terms).
    far = np.argmax(r)
    sxx, syy, sxy = data[far, 2:]
    bound = 3 * (8.0 / r[far]) ** 2
    assert abs(sxx - 1) < bound and abs(syy) < bound and abs(sxy) < bound
    assert abs(sxx - 1) < 0.05
    # Top of the hole: stress concentration factor 3, traction-free rim.
    np.testing.assert_allclose(_row(data, 50, 28), [3.0, 0.0, 0.0], atol=1e-9)
    # Side of the hole on the load axis: hoop stress -sigma.
    np.testing.assert_allclose(_row(data, 58, 20), [0.0, -1.0, 0.0], atol=1e-9)


def test_kirsch_stress_is_in_equilibrium():
    rng = np.random.default_rng(0)
    ang = rng.uniform(0, 2 * np.pi, 50)
    rad = rng.uniform(8.5, 40, 50)
    x, y, h = 50 + rad * np.cos(ang), 20 + rad * np.sin(ang), 1e-4

    def s(px, py):
        return make_fields.kirsch_stress(px, py)

    sxx_x = (s(x + h, y)[0] - s(x - h, y)[0]) / (2 * h)
    sxy_y = (s(x, y + h)[2] - s(x, y - h)[2]) / (2 * h)
    sxy_x = (s(x + h, y)[2] - s(x - h, y)[2]) / (2 * h)
    syy_y = (s(x, y + h)[1] - s(x, y - h)[1]) / (2 * h)
    np.testing.assert_allclose(sxx_x + sxy_y, 0, atol=1e-6)
    np.testing.assert_allclose(sxy_x + syy_y, 0, atol=1e-6)


def test_field_npz_is_the_major_principal_direction():
    """Major = largest magnitude: near the hole's poles the hoop compression (-S) beats the radial stress."""
    field = np.load(PLATE / "field.npz")
    x, y, theta, density = field["x"], field["y"], field["theta"], field["density"]
    assert theta.shape == density.shape == (len(y), len(x))
    assert np.all(np.isfinite(theta)) and np.all((theta >= -np.pi / 2) & (theta < np.pi / 2))
    gx, gy = np.meshgrid(x, y)
    np.testing.assert_array_equal(density, np.where(np.hypot(gx - 50, gy - 20) < 8, 0.0, 1.0))
    # Against the CSV stresses: theta must be the eigenvector of the eigenvalue of largest magnitude,
    # the rule the CSV loader applies (geometry.field.principal_direction), so both files agree.
    data = _kirsch_csv()
    ix = np.searchsorted(x, data[:, 0])
    iy = np.searchsorted(y, data[:, 1])
    assert np.array_equal(x[ix], data[:, 0]) and np.array_equal(y[iy], data[:, 1])
    t = theta[iy, ix]
    sxx, syy, sxy = data[:, 2], data[:, 3], data[:, 4]
    tensors = np.stack([np.stack([sxx, sxy], -1), np.stack([sxy, syy], -1)], -2)
    vals, vecs = np.linalg.eigh(tensors)
    pick = np.where(np.abs(vals[:, 0]) > np.abs(vals[:, 1]), 0, 1)
    major = vecs[np.arange(len(vecs)), :, pick]
    # direction undefined where both eigenvalues have (nearly) the same magnitude
    distinct = np.abs(np.abs(vals[:, 1]) - np.abs(vals[:, 0])) > 1e-6
    cos = np.abs(major[:, 0] * np.cos(t) + major[:, 1] * np.sin(t))
    np.testing.assert_allclose(cos[distinct], 1.0, atol=1e-9)
    # Far from the hole the major stress is the applied tension along X.
    assert abs(theta[0, 0]) < 0.05 and abs(theta[-1, -1]) < 0.05


def test_fields_regenerate_the_checked_in_fields(tmp_path):
    """The script remakes the fixtures' numbers on any machine: the stresses and coordinates within
    1e-9 (MPa, mm), the angle within 1e-9 rad modulo π (another BLAS/CPU moves the last bits of
    arctan2 and the eigen-directions, 1.4e-14 rad measured, so bytes may differ)."""
    make_fields.build_all(tmp_path)
    new_csv, old_csv = (np.loadtxt(d / "kirsch.csv", delimiter=",", skiprows=1) for d in (tmp_path, PLATE))
    assert new_csv.shape == old_csv.shape
    np.testing.assert_allclose(new_csv, old_csv, rtol=0, atol=1e-9)
    new, old = np.load(tmp_path / "field.npz"), np.load(PLATE / "field.npz")
    assert sorted(new.files) == sorted(old.files)
    for key in ("x", "y", "density"):
        np.testing.assert_allclose(new[key], old[key], rtol=0, atol=1e-9, err_msg=key)
    assert new["theta"].shape == old["theta"].shape
    assert np.abs(np.sin(new["theta"] - old["theta"])).max() <= 1e-9


def test_field_files_are_byte_identical_between_runs(tmp_path):
    """The writers add nothing of their own (np.savez's zip entry clock, float formatting): the same
    numbers, made twice in one process, give the same bytes."""
    make_fields.build_all(tmp_path / "a")
    make_fields.build_all(tmp_path / "b")
    for name in ("kirsch.csv", "field.npz"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
