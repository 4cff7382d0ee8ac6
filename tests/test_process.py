"""Process parameters: defaults, TOML overrides, shipped profiles and one-line errors."""

from __future__ import annotations

import dataclasses
import math

import pytest

from cam.process import (
    SECTIONS,
    Fiber,
    Machine,
    Material,
    Process,
    ProcessSettings,
    Tool,
    load_process,
    parameter_table,
    profile_names,
    road_area,
)
from geometry.errors import InputError


def write(tmp_path, text: str, name: str = "p.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_none_gives_the_dataclass_defaults():
    p = load_process(None)
    assert p == Process(Machine(), Material(), ProcessSettings(), Fiber())
    assert p.process.chord_tolerance == 0.01
    assert p.machine.placement_offset == (0.0, 0.0, 0.0)
    assert p.machine.flavor in ("marlin", "klipper", "reprap")


def test_toml_overrides_key_by_key(tmp_path):
    path = write(tmp_path, """
[machine]
flavor = "reprap"
bed_size = [300, 200]
[process]
layer_height = 0.25
relative_e = true
[fiber]
dead_length = 12
""")
    p = load_process(str(path))
    d = Process()
    assert p.machine.flavor == "reprap" and p.machine.bed_size == (300.0, 200.0)
    assert p.process.layer_height == 0.25 and p.process.relative_e is True
    assert p.fiber.dead_length == 12.0 and isinstance(p.fiber.dead_length, float)
    # everything not named keeps its default
    assert p.process.road_width == d.process.road_width
    assert p.material == d.material
    assert p.fiber.min_turning_radius == d.fiber.min_turning_radius
    # the flavor picks the default start template when none is given
    assert "M116" in p.to_dict()["machine"]["start_gcode"]


def test_every_shipped_profile_loads_by_name_and_by_path():
    names = profile_names()
    assert {"cfc_marlin", "klipper_cut", "neat"} <= set(names)
    for name in names:
        by_name = load_process(name)
        from cam.process import PROFILE_DIR
        assert load_process(str(PROFILE_DIR / f"{name}.toml")) == by_name
        assert by_name != Process(), f"profile {name} changes nothing"
    assert load_process("cfc_marlin").machine.flavor == "marlin"
    assert "M280" in load_process("cfc_marlin").fiber.cut_gcode
    k = load_process("klipper_cut")
    assert k.machine.flavor == "klipper" and "CUT" in k.fiber.cut_gcode.split()
    assert load_process("neat").fiber.enabled is False


def test_no_shipped_profile_lays_gap_fill_narrower_than_its_layers_are_tall():
    """A bead squeezed narrower than its layer is tall does not bond; the default 0.4 w is 0.18 mm on
    neat's 0.45 mm road, under its 0.25 mm first layer, so that profile raises the minimum."""
    for name in [None] + profile_names():
        pp = load_process(name).process
        assert pp.gap_fill_min_width * pp.road_width >= max(pp.layer_height, pp.first_layer_height), name


@pytest.mark.parametrize("text, expected", [
    ("[process]\nfoo = 1\n", "unknown key process.foo"),
    ("[printer]\nx = 1\n", "unknown section [printer]"),
    ("[process]\nlayer_height = \"thin\"\n", "process.layer_height must be a number"),
    ("[process]\nlayer_height = true\n", "process.layer_height must be a number"),
    ("[process]\nlayer_height = -0.2\n", "process.layer_height must be > 0"),
    ("[process]\nrelative_e = 1\n", "process.relative_e must be true or false"),
    ("[process]\ncross_section = \"oval\"\n", "process.cross_section must be one of rectangle, stadium"),
    ("[machine]\nbed_size = [200]\n", "machine.bed_size must be a list of 2 numbers"),
    ("[machine]\nflavor = \"grbl\"\n", "machine.flavor must be one of marlin, klipper, reprap"),
    ("[machine]\nstart_gcode = \"M104 S{hot}\"\n", "unknown placeholder {hot} in machine.start_gcode"),
    ("[machine]\nstart_gcode = \"M83\"\n", "machine.start_gcode contains M83"),
    ("[fiber]\nshort_strand_policy = \"keep\"\n", "fiber.short_strand_policy must be one of drop, plastic"),
    ("[fiber]\ndead_length = -1\n", "fiber.dead_length must be >= 0"),
    ("[process]\nlayer_height = 1.0\nroad_width = 0.5\n", "exceeds process.road_width"),
    ("process = 3\n", "process must be a table"),
    ("[process\n", "invalid TOML"),
])
def test_bad_files_give_one_line_input_errors(tmp_path, text, expected):
    path = write(tmp_path, text)
    with pytest.raises(InputError) as info:
        load_process(str(path))
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(str(path) + ": ")
    assert expected in msg


def test_missing_file_and_unknown_profile(tmp_path):
    with pytest.raises(InputError, match="no such process file"):
        load_process(str(tmp_path / "absent.toml"))
    with pytest.raises(InputError, match="cfc_marlin"):  # the message lists the real profiles
        load_process("no_such_profile")


def test_with_overrides_replaces_only_the_named_values():
    p = load_process("cfc_marlin")
    q = p.with_overrides(layer_height=0.2, road_width=1.1, min_radius=4.0)
    assert (q.process.layer_height, q.process.road_width, q.fiber.min_turning_radius) == (0.2, 1.1, 4.0)
    assert q.process.first_layer_height == p.process.first_layer_height
    assert dataclasses.replace(q.process, layer_height=p.process.layer_height,
                               road_width=p.process.road_width) == p.process
    assert p.with_overrides() == p
    with pytest.raises(InputError, match="process.road_width must be > 0"):
        p.with_overrides(road_width=0.0)
    with pytest.raises(InputError, match="fiber.min_turning_radius must be > 0"):
        p.with_overrides(min_radius=-3)


def test_to_dict_has_every_parameter_and_template_values():
    p = load_process("cfc_marlin")
    d = p.to_dict()
    assert list(d) == list(SECTIONS)
    for name, cls in SECTIONS.items():
        assert set(d[name]) == {f.name for f in dataclasses.fields(cls)}
    assert d["machine"]["bed_size"] == [220.0, 220.0]
    # integral temperatures render without a decimal point
    assert "M104 S230" in p.render(p.machine.start_template()).splitlines()
    assert len(parameter_table()) == (sum(len(dataclasses.fields(c)) for c in SECTIONS.values())
                                      + len(dataclasses.fields(Tool)))  # machine.tools[].*


def test_road_area_formulas():
    w, h = 0.9, 0.3
    assert road_area(w, h, "rectangle") == pytest.approx(w * h)
    # stadium = rectangle minus the four corners a semicircle of diameter h leaves out
    assert road_area(w, h, "stadium") == pytest.approx(w * h - (h * h - math.pi * h * h / 4))
    assert road_area(h, h, "stadium") == pytest.approx(math.pi * h * h / 4)  # a round bead
