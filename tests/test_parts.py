"""Loading parts: every mesh format, STEP, TOO results, and each kind of bad input."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from geometry.errors import InputError
from geometry.parts import export_part, load_part
from tests.conftest import PARTS


def _too(path, **over):
    x = np.arange(30) + 0.5
    y = np.arange(10) + 0.5
    data = dict(x=x, y=y, density=np.ones((10, 30)), theta=np.zeros((10, 30)), thickness=np.array(1.5))
    data.update(over)
    np.savez(path, **{k: v for k, v in data.items() if v is not None})
    return path


@pytest.mark.parametrize("fmt", ["obj", "ply", "3mf"])
def test_other_mesh_formats(tmp_path, fmt, analytic):
    mesh = trimesh.load(PARTS / "plate_hole.stl")
    path = tmp_path / f"plate.{fmt}"
    mesh.export(path)
    part = load_part(path)
    assert part.mesh.is_watertight
    assert part.mesh.volume == pytest.approx(analytic["plate_hole"]["volume_mm3"], rel=0.005)


def test_too_part_is_outline_extruded_to_thickness(tmp_path):
    part = load_part(_too(tmp_path / "t.npz"))
    assert part.kind == "too" and part.too is not None
    assert part.height == pytest.approx(1.5)
    assert part.outline.area == pytest.approx(300.0, rel=1e-3)
    assert part.mesh.volume == pytest.approx(450.0, rel=1e-3)


def test_export_too_as_step_and_stl_round_trip(tmp_path):
    part = load_part(_too(tmp_path / "t.npz"))
    stl = export_part(part, tmp_path / "t.stl")
    step = export_part(part, tmp_path / "t.step")
    assert load_part(stl).mesh.volume == pytest.approx(450.0, rel=1e-3)
    assert load_part(step).mesh.volume == pytest.approx(450.0, rel=1e-3)
    assert not list(tmp_path.glob(".*tmp*"))


def test_export_refuses_to_overwrite_its_input(tmp_path):
    src = tmp_path / "p.stl"
    src.write_bytes((PARTS / "plate_hole.stl").read_bytes())
    before = src.read_bytes()
    with pytest.raises(InputError, match="overwrite"):
        export_part(load_part(src), src)
    assert src.read_bytes() == before


def _write(tmp_path, name, data: bytes | str):
    p = tmp_path / name
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    return p


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda t: t / "missing.stl", "no such file"),
        (lambda t: _write(t, "part.xyz", "1 2 3"), "unknown part extension"),
        (lambda t: _write(t, "empty.stl", b""), "empty|cannot read|no triangle"),
        (lambda t: _write(t, "garbage.stl", b"solid x\nthis is not an stl\n"), "empty|cannot read|no triangle"),
        (lambda t: _write(t, "flat.stl", "solid f\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n"
                          "vertex 0 1 0\nendloop\nendfacet\nendsolid f\n"), "watertight|zero volume"),
        (lambda t: PARTS / "no_solid.step", "no solids"),
        (lambda t: _write(t, "bad.step", "ISO-10303-21;\nnonsense\n"), "STEP|no solids"),
        (lambda t: _too(t / "nokeys.npz", theta=None), "lacks array"),
        (lambda t: _too(t / "nan.npz", density=np.full((10, 30), np.nan)), "NaN"),
        (lambda t: _too(t / "shape.npz", theta=np.zeros((3, 3))), "shape"),
        (lambda t: _too(t / "low.npz", density=np.full((10, 30), 0.2)), "above the threshold"),
        (lambda t: _too(t / "thick.npz", thickness=np.array(-1.0)), "thickness"),
        (lambda t: _write(t, "notnpz.npz", "hello"), "cannot read npz"),
    ],
)
def test_bad_part_inputs_name_the_file(tmp_path, make, message):
    path = make(tmp_path)
    with pytest.raises(InputError, match=message) as err:
        load_part(path)
    text = str(err.value)
    assert path.name in text and "\n" not in text


def test_open_box_slices_as_a_slicer_would():
    """open_box.stl lacks its top face (a 16-edge rim trimesh cannot fill). Below the rim its walls are
    whole, so every section is a closed 20 x 10 mm rectangle: PrusaSlicer prints it as the full box,
    and so do we, saying the mesh was open instead of refusing it."""
    from geometry.slicing import SliceOptions, slice_part

    part = load_part(PARTS / "open_box.stl")
    assert any("16 open edge" in r for r in part.repaired)
    layers = slice_part(part, SliceOptions(layer_height=0.5))
    assert len(layers) == 10
    for layer in layers:
        assert layer.polygon.area == pytest.approx(200.0, rel=1e-9)
        assert len(layer.regions) == 1 and layer.holes == 0 and layer.gap_closed == 0.0
