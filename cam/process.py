"""Process parameters: machine, material, process and fiber settings, with TOML profiles.

Every default lives here, in the dataclass fields below; each field carries its unit and meaning in
``metadata`` so the README table and the G-code header are generated from the same source.

A TOML file overrides defaults key by key::

    [machine]
    flavor = "klipper"
    bed_size = [235, 235]

    [fiber]
    dead_length = 18.0

Units: lengths mm, speeds mm/s, temperatures °C. ``load_process`` reports every problem (unknown
section or key, wrong type, out-of-range value, bad template placeholder) as a one-line
:class:`geometry.errors.InputError`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from geometry.errors import InputError

PROFILE_DIR = Path(__file__).with_name("profiles")

PLACEMENTS = ("center", "offset")
FLAVORS = ("marlin", "klipper", "reprap")
CROSS_SECTIONS = ("rectangle", "stadium")
SHORT_STRAND_POLICIES = ("drop", "plastic")
TOOL_ROLES = ("plastic", "fiber")
TOOL_ORDERS = ("alternate", "plastic_first", "fiber_first")
# Emitted at every change of tool in a two-tool profile (machine.tools): the idle tool to its standby
# temperature, select the next, wait for it to reach its print temperature. Placeholders as documented in
# Machine.tool_change_gcode; the writer adds G92 E0 after it in absolute E mode.
DEFAULT_TOOL_CHANGE_GCODE = (
    "M104 T{previous_tool} S{standby_temperature}\n"
    "T{tool}\n"
    "M109 T{tool} S{temperature}"
)
#: Placeholders only a tool-change template has (besides every key of Process.template_values).
TOOL_CHANGE_PLACEHOLDERS = ("tool", "previous_tool", "temperature", "standby_temperature", "x", "y", "z")

# Start/end templates used when a profile leaves machine.start_gcode / end_gcode empty. They only
# heat, home and park: the E mode (M82/M83) is emitted by the G-code writer, never by a template.
DEFAULT_START_GCODE = {
    "marlin": (
        "M140 S{bed_temperature}\n"
        "M104 S{nozzle_temperature}\n"
        "G28\n"
        "M190 S{bed_temperature}\n"
        "M109 S{nozzle_temperature}\n"
        "G90"
    ),
    "klipper": "PRINT_START BED={bed_temperature} EXTRUDER={nozzle_temperature}\nG90",
    "reprap": (
        "M140 S{bed_temperature}\n"
        "G10 P0 S{nozzle_temperature} R{nozzle_temperature}\n"
        "T0\n"
        "G28\n"
        "M116\n"
        "G90"
    ),
}
DEFAULT_END_GCODE = {
    "marlin": "M104 S0\nM140 S0\nG91\nG0 Z10 F600\nG90\nM84",
    "klipper": "PRINT_END",
    "reprap": "M104 S0\nM140 S0\nG91\nG0 Z10 F600\nG90\nM84",
}


def _p(default: Any, unit: str, doc: str, *, gt: float | None = None, ge: float | None = None,
       le: float | None = None, choices: tuple[str, ...] | None = None) -> Any:
    """A dataclass field with its unit, meaning and valid range recorded in metadata."""
    meta = {"unit": unit, "doc": doc, "gt": gt, "ge": ge, "le": le, "choices": choices}
    if isinstance(default, (list, tuple)):
        return field(default_factory=lambda d=tuple(default): d, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Tool:
    """One tool (print head) of a multi-tool machine: ``[[machine.tools]]`` in TOML, T0 first."""

    role: str = _p("plastic", "", "what the tool prints: plastic (every matrix-only road) or fiber (the fiber "
                   "strands)", choices=TOOL_ROLES)
    offset: tuple[float, float] = _p((0.0, 0.0), "mm", "where this tool's nozzle sits relative to T0's (Marlin "
                                     "M218 sign); the writer commands X - offset_x, Y - offset_y so the nozzle lands "
                                     "on the part, so the firmware's own tool offsets must be zero")
    temperature: float = _p(240.0, "°C", "print temperature, set and waited for before the tool's first road",
                            ge=0, le=500)
    standby_temperature: float = _p(175.0, "°C", "temperature while another tool prints", ge=0, le=500)


@dataclass(frozen=True)
class Machine:
    """The printer: firmware flavor, bed, placement and start/end G-code (lengths in mm)."""

    flavor: str = _p("marlin", "", "firmware flavor: marlin, klipper or reprap (picks default start/end G-code)",
                     choices=FLAVORS)
    bed_size: tuple[float, float] = _p((220.0, 220.0), "mm", "printable X, Y extent; every G-code XY must lie in "
                                       "[0, X] x [0, Y]", gt=0)
    max_height: float = _p(250.0, "mm", "printable Z extent; the highest Z (layer top + travel lift) must not exceed it",
                           gt=0)
    placement: str = _p("center", "", "center: the toolpath's XY extent is centred on the bed (placement_offset adds "
                        "only its Z); offset: placement_offset is added to the part's X, Y, Z", choices=PLACEMENTS)
    placement_offset: tuple[float, float, float] = _p((0.0, 0.0, 0.0), "mm", "added to the part's X, Y, Z (part "
                                                      "coordinates, z from its lowest point) when writing G-code "
                                                      "only; X and Y only with placement = offset")
    start_gcode: str = _p("", "", "template emitted before the first layer, {placeholders} from the parameters; "
                          "empty = the flavor's default")
    end_gcode: str = _p("", "", "template emitted after the last layer; empty = the flavor's default")
    allow_layer_continuation: bool = _p(True, "", "a fiber strand may carry on into the next layer (Z step while "
                                        "extruding, no cut) when the plan asks for it")
    tools: tuple[Tool, ...] = _p((), "", "[[machine.tools]] tables, T0 first: none = one head prints every road; two = "
                                 "one plastic and one fiber tool (keys machine.tools[].*)")
    tool_change_gcode: str = _p(DEFAULT_TOOL_CHANGE_GCODE, "", "template emitted at each change of tool (two "
                                "tools only); {tool} {previous_tool} {temperature} (the next tool's) "
                                "{standby_temperature} (the previous tool's) {x} {y} {z} (the position, G-code "
                                "coordinates) besides the usual placeholders; must select T{tool}")
    tool_order: str = _p("alternate", "", "order of each layer's roads by tool (two tools only): alternate = start "
                         "with the tool the previous layer ended with; plastic_first; fiber_first", choices=TOOL_ORDERS)

    def start_template(self) -> str:
        """The start G-code template, the flavor's default when none is set."""
        return self.start_gcode or DEFAULT_START_GCODE[self.flavor]

    def end_template(self) -> str:
        """The end G-code template, the flavor's default when none is set."""
        return self.end_gcode or DEFAULT_END_GCODE[self.flavor]

    def tool_for(self, kind: str) -> int | None:
        """Index of the tool printing roads of ``kind`` (``"fiber"``/``"plastic"``); None with one head."""
        for i, t in enumerate(self.tools):
            if t.role == kind:
                return i
        return None

    def tool_offset(self, kind: str) -> tuple[float, float]:
        """XY offset, mm, of the tool printing ``kind`` relative to T0 ((0, 0) with one head)."""
        i = self.tool_for(kind)
        return (0.0, 0.0) if i is None else self.tools[i].offset

    def reachable(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(lo, hi) nozzle XY, mm, every tool can reach: the bed is commanded in [0, bed_size], and a
        tool whose nozzle sits at offset o reaches [o, bed_size + o]; with one head, [0, bed_size]."""
        offs = [t.offset for t in self.tools] or [(0.0, 0.0)]
        lo = tuple(max(o[k] for o in offs) for k in range(2))
        hi = tuple(self.bed_size[k] + min(o[k] for o in offs) for k in range(2))
        return lo, hi


@dataclass(frozen=True)
class Material:
    """Filament and fiber (diameters mm, temperatures °C)."""

    filament_diameter: float = _p(1.75, "mm", "diameter of the matrix filament fed to the extruder (E axis)", gt=0)
    fiber_diameter: float = _p(0.35, "mm", "diameter of the continuous fiber tow (recorded; not subtracted from E)",
                               gt=0)
    extrusion_multiplier: float = _p(1.0, "", "factor on every E value (flow calibration)", gt=0, le=3)
    nozzle_temperature: float = _p(240.0, "°C", "hot-end temperature, {nozzle_temperature} in templates", ge=0, le=500)
    bed_temperature: float = _p(60.0, "°C", "bed temperature, {bed_temperature} in templates", ge=0, le=200)


@dataclass(frozen=True)
class ProcessSettings:
    """Layers, roads, speeds and travel moves (lengths mm, speeds mm/s)."""

    layer_height: float = _p(0.3, "mm", "layer height above the first layer", gt=0)
    first_layer_height: float = _p(0.3, "mm", "height of the first layer", gt=0)
    road_width: float = _p(0.9, "mm", "road (bead) width = spacing of neighbouring offsets", gt=0)
    print_speed: float = _p(8.0, "mm/s", "speed of extruding moves above the first layer", gt=0)
    first_layer_speed: float = _p(5.0, "mm/s", "speed of extruding moves on the first layer", gt=0)
    travel_speed: float = _p(100.0, "mm/s", "speed of XY travel moves", gt=0)
    z_speed: float = _p(10.0, "mm/s", "speed of Z-only moves (travel lift and lower)", gt=0)
    retraction_length: float = _p(0.8, "mm", "filament retracted before a travel and restored after it; 0 = off",
                                  ge=0)
    retraction_speed: float = _p(30.0, "mm/s", "filament speed of retract/unretract moves", gt=0)
    travel_lift: float = _p(0.6, "mm", "Z lift above the layer top during travels; 0 = off", ge=0)
    cross_section: str = _p("stadium", "", "road cross-section for E: rectangle (w*h) or stadium "
                            "((w-h)*h + pi*h^2/4)", choices=CROSS_SECTIONS)
    relative_e: bool = _p(False, "", "relative E (M83) instead of absolute E (M82 with G92 E0 at each layer)")
    gap_fill: bool = _p(True, "", "fill the voids the planned roads leave with plastic (matrix-only) roads of the "
                        "void's width (cam.gapfill); false = planned roads only")
    gap_fill_min_width: float = _p(0.4, "× road_width", "narrowest gap-fill road; narrower gaps are printed this wide "
                                   "down to half of it, thinner ones are left", gt=0, le=1)
    gap_fill_max_width: float = _p(1.5, "× road_width", "widest gap-fill road; voids twice the road width across get "
                                   "contour loops of road width", ge=1, le=2)
    walls: int = _p(0, "", "plastic perimeters around every region of a slice, at (k + 1/2) road widths inside its "
                    "outline and holes; the planner lays its roads in the slice inset by walls road widths; 0 = none",
                    ge=0, le=50)
    floor_layers: int = _p(0, "", "solid plastic layers over air: the part of a slice within this many layers of "
                           "air below prints solid infill (role floor), fiber only in the rest; 0 = fiber everywhere "
                           "(the research setting; the dual_head profile prints 2)", ge=0, le=50)
    roof_layers: int = _p(0, "", "solid plastic layers under air: the part of a slice within this many layers of air "
                          "above prints solid infill (role roof), fiber only in the rest; 0 = fiber everywhere (the "
                          "dual_head profile prints 2)", ge=0, le=50)
    slice_tolerance: float = _p(0.1, "mm", "consecutive slices within this distance of their common region (same "
                                "regions and holes, same role) share one plan laid in that region: fewer slices "
                                "planned, against a band up to this wide along the walls left to the gap fill; "
                                "0 = only identical slices share", ge=0, le=5)
    solid_infill_angle: float = _p(45.0, "°", "direction of the floors', roofs' and plastic infill's lines from +X "
                                   "on even layers; odd layers turn 90° so neighbouring solid layers cross", ge=0,
                                   le=180)
    outer_wall_speed: float = _p(6.0, "mm/s", "speed of the outer wall (external perimeter) above the first layer",
                                 gt=0)
    arcs: bool = _p(False, "", "emit G2/G3 arcs fitted within chord_tolerance instead of only G1 polylines")
    chord_tolerance: float = _p(0.01, "mm", "maximum distance between the emitted path (as rounded to 0.001 mm) "
                                "and the planned polyline", ge=0.002, le=1)


@dataclass(frozen=True)
class Fiber:
    """Continuous fiber: turning radius, cutter and short strands (lengths mm)."""

    enabled: bool = _p(True, "", "the head lays continuous fiber; false = neat/short-fiber printing, no cuts")
    min_turning_radius: float = _p(3.0, "mm", "smallest radius of curvature the fiber tolerates (r_min)", gt=0)
    dead_length: float = _p(25.0, "mm", "cutter-to-nozzle fiber length: the cut is issued this far before a "
                            "strand's end", ge=0)
    cut_gcode: str = _p("M400\nM280 P0 S90\nG4 P200\nM280 P0 S0", "", "template emitted at each cut "
                        "({placeholders} allowed)")
    min_strand_length: float = _p(30.0, "mm", "fiber strands shorter than max(this, dead_length) get "
                                  "short_strand_policy", ge=0)
    short_strand_policy: str = _p("plastic", "", "short fiber strands: drop (not printed) or plastic (printed "
                                  "without fiber cut, reported)", choices=SHORT_STRAND_POLICIES)
    walls: bool = _p(False, "", "fiber replaces the inner plastic walls: the planner's region reaches the outer wall "
                     "(inset one road width), so contour-parallel fiber runs beside it")
    layers: str = _p("all", "", "layers that get fiber: all, a list of 1-based layer ranges (\"3-20,30-40\"), or "
                     "\"every K\" (layers 1, 1+K, 1+2K, ...); the others print the planner's roads in plastic")

    @property
    def shortest_strand(self) -> float:
        """Shortest fiber run that carries fiber, mm: max(``min_strand_length``, ``dead_length``) (on a
        shorter one the cut would fall before its start)."""
        return max(self.dead_length, self.min_strand_length)


SECTIONS: dict[str, type] = {"machine": Machine, "material": Material, "process": ProcessSettings, "fiber": Fiber}


@dataclass(frozen=True)
class Process:
    """All parameters of one print: ``machine``, ``material``, ``process`` and ``fiber`` sections."""

    machine: Machine = field(default_factory=Machine)
    material: Material = field(default_factory=Material)
    process: ProcessSettings = field(default_factory=ProcessSettings)
    fiber: Fiber = field(default_factory=Fiber)

    def __post_init__(self) -> None:
        validate(self)

    def with_overrides(self, layer_height: float | None = None, road_width: float | None = None,
                       min_radius: float | None = None, source: str | os.PathLike | None = None,
                       slice_tolerance: float | None = None) -> Process:
        """A copy with the CLI's ``--layer-height`` (mm), ``--road-width`` (mm), ``--min-radius`` (mm) and
        ``--slice-tolerance`` (mm).

        ``None`` keeps the current value. A new layer height applies to the layers above the first;
        the first layer keeps ``first_layer_height``. Invalid values raise :class:`InputError`
        naming ``source`` (None: the option itself).
        """
        proc = self.process
        if layer_height is not None:
            proc = dataclasses.replace(proc, layer_height=_coerce(layer_height, 0.0, "process.layer_height", source))
        if road_width is not None:
            proc = dataclasses.replace(proc, road_width=_coerce(road_width, 0.0, "process.road_width", source))
        if slice_tolerance is not None:
            proc = dataclasses.replace(proc, slice_tolerance=_coerce(slice_tolerance, 0.0, "process.slice_tolerance",
                                                                     source))
        fib = self.fiber
        if min_radius is not None:
            fib = dataclasses.replace(fib, min_turning_radius=_coerce(min_radius, 0.0, "fiber.min_turning_radius",
                                                                      source))
        return _build({"machine": self.machine, "material": self.material, "process": proc, "fiber": fib}, source)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """Every parameter as ``{section: {key: value}}`` (tuples as lists, resolved start/end G-code)."""
        out: dict[str, dict[str, Any]] = {}
        for name in SECTIONS:
            sec = getattr(self, name)
            d = {}
            for f in dataclasses.fields(sec):
                v = getattr(sec, f.name)
                d[f.name] = list(v) if isinstance(v, tuple) else v
            out[name] = d
        out["machine"]["tools"] = [{f.name: (list(v) if isinstance(v := getattr(t, f.name), tuple) else v)
                                    for f in dataclasses.fields(t)} for t in self.machine.tools]
        out["machine"]["start_gcode"] = self.machine.start_template()
        out["machine"]["end_gcode"] = self.machine.end_template()
        return out

    def template_values(self) -> dict[str, Any]:
        """The values ``{placeholders}`` in start/end/cut G-code templates can name.

        Every scalar key of every section by its bare name (``fiber.enabled`` as ``fiber_enabled``),
        plus ``bed_x``, ``bed_y``, ``offset_x``, ``offset_y``, ``offset_z`` (mm). Integral floats are
        given as ints so ``S{nozzle_temperature}`` reads ``S240``.
        """
        vals: dict[str, Any] = {}
        for name in SECTIONS:
            sec = getattr(self, name)
            for f in dataclasses.fields(sec):
                v = getattr(sec, f.name)
                if isinstance(v, (tuple, str)) and f.name not in ("flavor", "cross_section", "short_strand_policy",
                                                                  "placement"):
                    continue
                key = "fiber_enabled" if (name, f.name) == ("fiber", "enabled") else f.name
                vals[key] = v
        vals["bed_x"], vals["bed_y"] = self.machine.bed_size
        vals["offset_x"], vals["offset_y"], vals["offset_z"] = self.machine.placement_offset
        return {k: (int(v) if isinstance(v, float) and v.is_integer() else v) for k, v in vals.items()}

    def render(self, template: str, **extra: Any) -> str:
        """Fill a G-code template's ``{placeholders}`` from :meth:`template_values` and ``extra``."""
        return template.format(**(self.template_values() | extra))

    def road_area(self, height: float) -> float:
        """Cross-section area (mm²) of a road of ``process.road_width`` and the given height (mm)."""
        return road_area(self.process.road_width, height, self.process.cross_section)

    def filament_area(self) -> float:
        """Cross-section area (mm²) of the matrix filament."""
        return math.pi * self.material.filament_diameter ** 2 / 4.0


def road_area(width: float, height: float, cross_section: str = "stadium") -> float:
    """Road cross-section area in mm² for width and height in mm.

    ``rectangle``: w·h. ``stadium`` (a rectangle with semicircular sides, Slic3r's model):
    (w − h)·h + π·h²/4, which needs w ≥ h.
    """
    if cross_section == "rectangle":
        return width * height
    if cross_section == "stadium":
        return (width - height) * height + math.pi * height ** 2 / 4.0
    raise ValueError(f"unknown cross_section {cross_section!r}")


def _coerce(value: Any, default: Any, key: str, path: str | os.PathLike | None) -> Any:
    """Check a TOML/CLI value against the type of the field's default and convert it."""
    def bad(expected: str) -> InputError:
        return InputError(path, f"{key} must be {expected}, not {value!r}")

    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("a whole number")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("a number")
        if not math.isfinite(value):
            raise bad("a finite number")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise bad("a string")
        return value
    if isinstance(default, tuple):
        n = len(default)
        if (not isinstance(value, (list, tuple)) or len(value) != n
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in value)):
            raise bad(f"a list of {n} numbers")
        return tuple(float(v) for v in value)
    raise TypeError(f"unsupported parameter type for {key}")


def _check_range(sec_name: str, sec: Any, path: str | os.PathLike | None) -> None:
    for f in dataclasses.fields(sec):
        m = f.metadata
        v = getattr(sec, f.name)
        key = f"{sec_name}.{f.name}"
        if m.get("choices") is not None and v not in m["choices"]:
            raise InputError(path, f"{key} must be one of {', '.join(m['choices'])}, not {v!r}")
        vals = v if isinstance(v, tuple) else (v,) if isinstance(v, (float, int)) and not isinstance(v, bool) else ()
        for x in vals:
            if m.get("gt") is not None and not x > m["gt"]:
                raise InputError(path, f"{key} must be > {m['gt']:g}, not {x:g}")
            if m.get("ge") is not None and not x >= m["ge"]:
                raise InputError(path, f"{key} must be >= {m['ge']:g}, not {x:g}")
            if m.get("le") is not None and not x <= m["le"]:
                raise InputError(path, f"{key} must be <= {m['le']:g}, not {x:g}")


_E_MODE = re.compile(r"^\s*(M8[23])\b", re.IGNORECASE | re.MULTILINE)


def validate(proc: Process, path: str | os.PathLike | None = None) -> None:
    """Raise a one-line :class:`InputError` if any parameter is out of range or inconsistent."""
    for name in SECTIONS:
        _check_range(name, getattr(proc, name), path)
    p = proc.process
    if p.cross_section == "stadium":
        for key in ("layer_height", "first_layer_height"):
            if getattr(p, key) > p.road_width:
                raise InputError(path, f"process.{key} ({getattr(p, key):g} mm) exceeds process.road_width "
                                       f"({p.road_width:g} mm), which a stadium cross-section cannot have")
    mach = proc.machine
    for i, tool in enumerate(mach.tools):
        _check_range(f"machine.tools[{i}]", tool, path)
    if mach.tools:
        roles = [t.role for t in mach.tools]
        if sorted(roles) != sorted(TOOL_ROLES):
            raise InputError(path, f"machine.tools must be two tools, one plastic and one fiber, not "
                                   f"{len(roles)} ({', '.join(roles) or 'none'})")
        lo, hi = mach.reachable()
        if hi[0] <= lo[0] or hi[1] <= lo[1]:
            raise InputError(path, "machine.tools offsets leave no bed area both tools reach "
                                   f"(machine.bed_size {mach.bed_size[0]:g} x {mach.bed_size[1]:g} mm)")
        if not re.search(r"^\s*T\{tool\}", mach.tool_change_gcode, re.MULTILINE):
            raise InputError(path, "machine.tool_change_gcode must select the tool with a line T{tool}")
    from cam.regions import parse_fiber_layers

    parse_fiber_layers(proc.fiber.layers, path)  # raises the one-line error of a malformed list
    dummy_tool = {k: 0 for k in TOOL_CHANGE_PLACEHOLDERS}
    templates = {"machine.start_gcode": (proc.machine.start_template(), {}),
                 "machine.end_gcode": (proc.machine.end_template(), {}),
                 "machine.tool_change_gcode": (mach.tool_change_gcode, dummy_tool),
                 "fiber.cut_gcode": (proc.fiber.cut_gcode, {})}
    for key, (tpl, extra) in templates.items():
        try:
            proc.render(tpl, **extra)
        except KeyError as err:
            raise InputError(path, f"unknown placeholder {{{err.args[0]}}} in {key}") from None
        except (ValueError, IndexError) as err:
            raise InputError(path, f"bad template in {key}: {err} (write literal braces as {{{{ }}}})") from None
        # The writer owns the E mode; a template switching it would mix absolute and relative E.
        for m in _E_MODE.finditer(tpl):
            raise InputError(path, f"{key} contains {m.group(1).upper()}; the E mode is set by process.relative_e")


def process_from_dict(data: dict[str, Any], path: str | os.PathLike | None = None,
                      base: Process | None = None) -> Process:
    """Apply ``{section: {key: value}}`` (as read from TOML) over ``base`` (default: the defaults)."""
    base = base or Process()
    if not isinstance(data, dict):
        raise InputError(path, "process parameters must be a table of sections")
    sections = {}
    for sec_name, values in data.items():
        if sec_name not in SECTIONS:
            raise InputError(path, f"unknown section [{sec_name}] (expected one of: {', '.join(SECTIONS)})")
        if not isinstance(values, dict):
            raise InputError(path, f"{sec_name} must be a table [{sec_name}], not {values!r}")
        sec = getattr(base, sec_name)
        fields = {f.name: f for f in dataclasses.fields(sec)}
        changes = {}
        for key, value in values.items():
            if key not in fields:
                raise InputError(path, f"unknown key {sec_name}.{key}")
            if (sec_name, key) == ("machine", "tools"):
                changes[key] = _coerce_tools(value, path)
                continue
            changes[key] = _coerce(value, getattr(sec, key), f"{sec_name}.{key}", path)
        sections[sec_name] = dataclasses.replace(sec, **changes)
    return _build({name: sections.get(name, getattr(base, name)) for name in SECTIONS}, path)


def _coerce_tools(value: Any, path: str | os.PathLike | None) -> tuple[Tool, ...]:
    """``[[machine.tools]]`` (a list of tables) as Tools, each key checked as any other parameter."""
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise InputError(path, f"machine.tools must be [[machine.tools]] tables, not {value!r}")
    fields = [f.name for f in dataclasses.fields(Tool)]
    tools = []
    for i, table in enumerate(value):
        base, changes = Tool(), {}
        for key, v in table.items():
            if key not in fields:
                raise InputError(path, f"unknown key machine.tools[{i}].{key} (expected one of: {', '.join(fields)})")
            changes[key] = _coerce(v, getattr(base, key), f"machine.tools[{i}].{key}", path)
        tools.append(dataclasses.replace(base, **changes))
    return tuple(tools)


def _build(sections: dict[str, Any], path: str | os.PathLike | None) -> Process:
    """A validated Process whose errors name ``path`` (``Process(...)`` itself validates without one)."""
    proc = object.__new__(Process)
    for name in SECTIONS:
        object.__setattr__(proc, name, sections[name])
    validate(proc, path)
    return proc


def profile_names() -> list[str]:
    """Names of the profiles shipped in ``cam/profiles`` (sorted)."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))


def load_process(path_or_name: str | os.PathLike | None = None) -> Process:
    """Load process parameters.

    ``None``: the defaults. A bare name without a path separator or ``.toml`` suffix: the shipped
    profile ``cam/profiles/<name>.toml``. Anything else: a TOML file path. TOML sections
    ``[machine] [material] [process] [fiber]`` override the defaults key by key.
    """
    if path_or_name is None:
        return Process()
    s = os.fspath(path_or_name)
    p = Path(s)
    is_name = p.suffix != ".toml" and os.sep not in s and "/" not in s
    if is_name:
        if s not in profile_names():
            raise InputError(s, f"no such process file or profile (profiles: {', '.join(profile_names())})")
        p = PROFILE_DIR / f"{s}.toml"
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(s, "no such process file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(s, f"cannot read process file: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(s, f"invalid TOML: {err}") from None
    return process_from_dict(data, s)


def parameter_table() -> list[tuple[str, str, str, str]]:
    """(key, default, unit, meaning) for every parameter, for the README."""
    rows = []
    for sec_name, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            if isinstance(default, tuple):
                text = "[" + ", ".join(f"{v:g}" for v in default) + "]"
            elif isinstance(default, bool):
                text = "true" if default else "false"
            elif isinstance(default, float):
                text = f"{default:g}"
            else:
                text = repr(default).replace("\\n", "\\n")
            rows.append((f"{sec_name}.{f.name}", text, f.metadata["unit"], f.metadata["doc"]))
            if (sec_name, f.name) == ("machine", "tools"):
                rows.extend((f"machine.tools[].{k}", d, u, m) for k, d, u, m in _rows(Tool))
    return rows


def _rows(cls: type) -> list[tuple[str, str, str, str]]:
    out = []
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        out.append((f.name, _default_text(default), f.metadata["unit"], f.metadata["doc"]))
    return out


def _default_text(default: Any) -> str:
    if isinstance(default, tuple):
        return "[" + ", ".join(f"{v:g}" for v in default) + "]"
    if isinstance(default, bool):
        return "true" if default else "false"
    if isinstance(default, float):
        return f"{default:g}"
    return repr(default).replace("\\n", "\\n")
