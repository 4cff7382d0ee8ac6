"""The bed check: a part the machine cannot print is refused before slicing, naming both sizes."""

from __future__ import annotations

import dataclasses

import pytest
import trimesh

from cam.pipeline import check_bed
from cam.process import Process
from geometry.errors import InputError
from geometry.parts import Part
from tests.conftest import run_cli


def _box(tmp_path, x, y, z, at=(0.0, 0.0, 0.0)):
    mesh = trimesh.creation.box((x, y, z))
    mesh.apply_translation((at[0] + x / 2, at[1] + y / 2, at[2] + z / 2))
    path = tmp_path / f"box_{x:g}x{y:g}x{z:g}.stl"
    mesh.export(path)
    return path, Part(str(path), "mesh", mesh)


def test_a_part_wider_than_the_bed_is_refused_with_both_sizes(tmp_path):
    _, part = _box(tmp_path, 231.5, 40.0, 5.0)
    with pytest.raises(InputError, match=r"part is 231\.5 × 40\.0 mm, bed is 220 × 220 mm"):
        check_bed(part, Process())


def test_a_part_that_fits_exactly_passes(tmp_path):
    # the default bed is 220 x 220 mm: an exactly bed-sized part is printable (roads lie inside it)
    _, part = _box(tmp_path, 220.0, 220.0, 5.0, at=(-300.0, 40.0, 7.0))
    check_bed(part, Process())


def test_offset_placement_checks_where_the_part_lands(tmp_path):
    _, part = _box(tmp_path, 50.0, 50.0, 5.0)
    proc = Process()
    proc = dataclasses.replace(proc, machine=dataclasses.replace(proc.machine, placement="offset",
                                                                 placement_offset=(200.0, 10.0, 0.0)))
    with pytest.raises(InputError, match=r"x 200\.0\.\.250\.0"):
        check_bed(part, proc)


def test_a_part_taller_than_the_machine_is_refused(tmp_path):
    _, part = _box(tmp_path, 20.0, 20.0, 260.0)
    with pytest.raises(InputError, match=r"260\.0 mm tall.*max_height is 250 mm"):
        check_bed(part, Process())


def test_plan_refuses_before_slicing_and_writes_nothing(tmp_path):
    path, _ = _box(tmp_path, 311.6, 222.7, 3.0)
    out = tmp_path / "out"
    res = run_cli("plan", path, "--field", "contour", "--config", "cfc_marlin", "--out-dir", out)
    assert res.returncode == 2, res.stderr
    line = res.stderr.strip().splitlines()
    assert line == [f"fiberslice: error: {path}: part is 311.6 × 222.7 mm, bed is 220 × 220 mm (machine.bed_size)"]
    assert "slice layer" not in res.stderr and not out.exists()
