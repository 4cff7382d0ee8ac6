"""Orientation before slicing (--rotate X,Y,Z, --orient flat) and the bed check on the turned part."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cam.pipeline import check_bed, load_inputs
from cam.process import load_process
from geometry.errors import InputError
from geometry.parts import Part, load_part
from geometry.placement import orient_part, parse_rotate, rotation_matrix
from geometry.slicing import section_polygon
from tests.conftest import ROOT, run_cli

BRACKET = ROOT / "fixtures" / "parts" / "l_bracket.stl"   # 60 x 40 x 3 mm, an L in XY
TOO = ROOT / "fixtures" / "mbb" / "too.npz"


def test_rotation_order_is_x_then_y_then_z():
    r = rotation_matrix((90, 0, 90))
    # x first: +y goes to +z; then z about z leaves +z alone
    assert np.allclose(r @ [0, 1, 0], [0, 0, 1])
    # +x: untouched by x, then 90 about z: +y
    assert np.allclose(r @ [1, 0, 0], [0, 1, 0])


def test_bracket_turned_90_about_x_is_as_tall_as_it_was_deep_and_rests_on_the_bed():
    part = load_inputs(str(BRACKET), None, rotate=(90, 0, 0)).part
    size = part.bounds[1] - part.bounds[0]
    assert np.allclose(size, [60.0, 3.0, 40.0], atol=1e-9)
    assert part.bounds[0, 2] == pytest.approx(0.0, abs=1e-12)
    # the XY centre stays where it was
    assert np.allclose(0.5 * (part.bounds[0, :2] + part.bounds[1, :2]), [30.0, 20.0])


def test_step_turns_like_the_mesh():
    step = load_inputs(str(ROOT / "fixtures" / "parts" / "l_bracket.step"), None, rotate=(0, 90, 0)).part
    mesh = load_inputs(str(BRACKET), None, rotate=(0, 90, 0)).part
    assert np.allclose(step.bounds, mesh.bounds, atol=1e-6)


def test_orient_flat_puts_the_largest_face_of_a_part_on_its_side_down(tmp_path):
    flat = load_part(BRACKET)
    area = section_polygon(flat, 1.5).area
    side = orient_part(flat, rotate=(90, 0, 0))  # lying on its 3 mm edge, 40 mm tall
    path = tmp_path / "side.stl"
    side.mesh.export(path)
    assert load_part(path).height == pytest.approx(40.0)
    part = load_inputs(str(path), None, orient="flat").part
    assert part.height == pytest.approx(3.0)
    assert section_polygon(part, part.height / 2).area == pytest.approx(area, rel=1e-6)


def test_a_too_part_turns_about_z_by_quarter_turns_only():
    base = load_inputs(str(TOO), None).part
    turned = load_inputs(str(TOO), None, rotate=(0, 0, 90))
    size0, size1 = base.bounds[1] - base.bounds[0], turned.part.bounds[1] - turned.part.bounds[0]
    assert np.allclose(size1, [size0[1], size0[0], size0[2]], atol=1e-6)
    assert turned.part.outline.area == pytest.approx(base.outline.area)
    # its own grid and fiber angles turned with it: a fiber along x in the original runs along y now
    assert np.allclose(turned.part.too.density, np.rot90(base.too.density, -1))
    assert np.allclose(turned.part.too.theta, np.mod(np.rot90(base.too.theta, -1) + np.pi / 2, np.pi))
    assert turned.field is not None
    with pytest.raises(InputError, match="turns about Z only"):
        load_inputs(str(TOO), None, rotate=(90, 0, 0))
    with pytest.raises(InputError, match="multiples of 90"):
        load_inputs(str(TOO), None, rotate=(0, 0, 30))


@pytest.mark.parametrize("text", ["90,0", "a,b,c", "1,2,3,4", "nan,0,0", ""])
def test_a_malformed_rotate_is_one_line(text):
    with pytest.raises(InputError, match=r"--rotate: expected three angles"):
        parse_rotate(text)


def test_the_bed_check_sees_the_turned_part():
    mesh = trimesh.creation.box((210.0, 10.0, 5.0))
    part = Part("box.stl", "mesh", mesh)
    proc = load_process("cfc_marlin")  # 220 x 220 bed, 200 mm tall
    check_bed(part, proc)
    with pytest.raises(InputError, match=r"part is 210\.0 mm tall"):
        check_bed(orient_part(part, rotate=(0, 90, 0)), proc)
    with pytest.raises(InputError, match=r"part is 210\.0 × 10\.0 mm, bed is 220 × 220 mm \(machine.bed_size\), "
                                         r"182 × 220 mm of it reached by every tool"):
        check_bed(part, load_process("dual_head"))


def test_cli_bad_rotate_and_bad_tool_section_exit_2_and_write_nothing(tmp_path):
    out = tmp_path / "out"
    res = run_cli("plan", BRACKET, "--field", "contour", "--rotate", "90,0", "--out-dir", out)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == ["fiberslice: error: --rotate: expected three angles in degrees "
                                               "X,Y,Z (e.g. 90,0,0), not '90,0'"]
    bad = tmp_path / "bad.toml"
    bad.write_text('[[machine.tools]]\nrole = "fiber"\noffset = [10, "a"]\n', encoding="utf-8")
    res = run_cli("plan", BRACKET, "--field", "contour", "--config", bad, "--out-dir", out)
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [f"fiberslice: error: {bad}: machine.tools[0].offset must be a list "
                                               "of 2 numbers, not [10, 'a']"]
    assert not out.exists()
