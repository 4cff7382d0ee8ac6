"""Machine-side checks of the G-code of every shipped profile, read back by an independent parser.

The program of each profile in ``cam/profiles`` (the L bracket, contour fiber, coarse layers) is parsed
with ``gcodeparser`` and checked against what the machine needs, from the profile's TOML as written
(not from the writer's internals):

- each tool's E only increases between its own retractions (a retraction is an E-only move back, the
  next E-only move of that tool restores it; absolute E is per tool, G92 resets the active tool's);
- no road is printed by the wrong tool: fiber roads (``;TYPE:Solid infill``) and fiber cuts only while
  the fiber tool is active, plastic roads only while the plastic tool is;
- tool offsets applied: commanded XY + the active tool's offset (the nozzle) is the same part for both
  tools, centred on the bed area both tools reach;
- every move (arcs sampled) lies inside the bed and below ``machine.max_height``;
- each tool's temperature is set and waited for before its first extrusion, and a tool left idle by a
  change goes to its standby temperature.
"""

from __future__ import annotations

import math
import re
import tomllib

import numpy as np
import pytest
from gcodeparser import parse_gcode_lines

from cam.process import PROFILE_DIR, load_process, profile_names
from tests.conftest import ROOT

PART = ROOT / "fixtures" / "parts" / "l_bracket.stl"
FIBER_TYPE = "Solid infill"


@pytest.fixture(scope="module")
def programs():
    from cam.gcode import build_gcode
    from cam.pipeline import PlanOptions, load_inputs, plan, toolpath_layers
    from geometry.slicing import SliceOptions

    inputs = load_inputs(str(PART), "contour")
    out = {}
    # the concentric planner (1-2 s a profile) for every profile, and the spline planner for dual_head: the
    # machine rules do not depend on the planner, the target command is the spline plan
    for name, planner in [(n, "concentric") for n in profile_names()] + [("dual_head", "splines")]:
        proc = load_process(name)
        h = min(1.0, proc.process.road_width)  # coarse: 3-7 layers of the 3 mm bracket
        # but with room for fiber between the floors and roofs (dual_head: 2 + 2, so 6 layers of 0.5 mm)
        h = min(h, inputs.part.height / (proc.process.floor_layers + proc.process.roof_layers + 2))
        res = plan(inputs, SliceOptions(layer_height=h, first_layer_height=h), proc, PlanOptions(planner=planner))
        out[name if planner == "concentric" else f"{name}/{planner}"] = build_gcode(toolpath_layers(res), proc).text
    return out


def _profile(name: str) -> dict:
    data = tomllib.loads((PROFILE_DIR / f"{name}.toml").read_text(encoding="utf-8"))
    mach, mat = data.get("machine", {}), data.get("material", {})
    tools = mach.get("tools") or [{"role": "both", "offset": [0, 0], "temperature": mat["nozzle_temperature"]}]
    return {"bed": mach["bed_size"], "max_height": mach["max_height"], "tools": tools,
            "flavor": mach.get("flavor", "marlin"), "relative": data.get("process", {}).get("relative_e", False)}


def _arc_points(x0, y0, x1, y1, i, j, ccw, n=64):
    cx, cy = x0 + i, y0 + j
    a0, a1 = math.atan2(y0 - cy, x0 - cx), math.atan2(y1 - cy, x1 - cx)
    sweep = (a1 - a0) % (2 * math.pi) if ccw else -((a0 - a1) % (2 * math.pi))
    r = math.hypot(x0 - cx, y0 - cy)
    ang = a0 + np.linspace(0, sweep, n)
    return np.c_[cx + r * np.cos(ang), cy + r * np.sin(ang)]


def machine_check(text: str, prof: dict) -> dict:
    """Walk the parsed program; assert every machine-side rule; return what was seen."""
    lines = list(parse_gcode_lines(text, include_comments=True))
    raw = text.splitlines()
    tools = prof["tools"]
    two = len(tools) > 1
    bx, by = prof["bed"]
    tool = 0
    pos = {"X": 0.0, "Y": 0.0, "Z": 0.0}
    homed = False
    e = {}                     # per tool: E register (absolute) or running sum (relative)
    retracted = {}             # per tool: length of its open retraction
    temp, waited = {}, set()   # per tool: last set temperature; tools waited for
    first_extrusion = {}
    nozzle_xy = {t: [] for t in range(len(tools))}
    road_type = None
    absolute = True
    if prof["flavor"] == "klipper":  # the homing and heating macro, which the parser drops as an unknown word
        for k, ln in enumerate(raw):
            m = re.match(r"PRINT_START\b.*EXTRUDER=(\d+(?:\.\d+)?)", ln)
            if m:
                temp[0] = float(m.group(1))
                waited.add(0)
                homed = True
                break
    changes = 0
    for ln in lines:
        cmd = ln.command_str
        p = ln.params
        where = f"line {ln.line_index + 1}: {raw[ln.line_index] if ln.line_index < len(raw) else ''}"
        if cmd == ";":
            if ln.comment.startswith("TYPE:"):
                road_type = ln.comment[5:]
            elif ln.comment.startswith("fiber cut") and two:
                assert tools[tool]["role"] == "fiber", f"fiber cut while T{tool} ({tools[tool]['role']}) is active"
            continue
        if cmd == "G28":
            homed = True
        elif cmd in ("M82", "M83"):
            absolute = cmd == "M82"
            assert absolute == (not prof["relative"]), where
        elif cmd == "G92":
            if "E" in p:
                e[tool] = float(p["E"])
        elif cmd in ("M104", "M109"):
            t = int(p.get("T", tool))
            temp[t] = float(p["S"])
            if cmd == "M109":
                waited.add(t)
        elif ln.type.name == "TOOLCHANGE":
            assert two, f"tool change on a one-head profile: {where}"
            old, tool = tool, int(ln.command[1])
            if old != tool:
                changes += 1
                assert temp.get(old) == tools[old]["standby_temperature"], f"T{old} not on standby: {where}"
        elif cmd in ("G0", "G1", "G2", "G3"):
            new = {k: float(p[k]) if k in p else pos[k] for k in "XYZ"}
            if cmd in ("G2", "G3"):
                pts = _arc_points(pos["X"], pos["Y"], new["X"], new["Y"], float(p.get("I", 0)), float(p.get("J", 0)),
                                  cmd == "G3")
            else:
                pts = np.array([[new["X"], new["Y"]]])
            if "X" in p or "Y" in p:
                assert homed, f"move before homing: {where}"
                assert (pts >= -1e-6).all() and (pts[:, 0] <= bx + 1e-6).all() and (pts[:, 1] <= by + 1e-6).all(), \
                    f"outside the bed [0, {bx}] x [0, {by}]: {where}"
            assert -1e-9 <= new["Z"] <= prof["max_height"] + 1e-9, f"Z outside 0..max_height: {where}"
            if "E" in p:
                de = float(p["E"]) - e.get(tool, 0.0) if absolute else float(p["E"])
                e[tool] = float(p["E"]) if absolute else e.get(tool, 0.0) + de
                xy_move = "X" in p or "Y" in p
                if not xy_move:  # retract or unretract of the active tool
                    if de < 0:
                        assert tool not in retracted, f"T{tool} retracted twice: {where}"
                        retracted[tool] = -de
                    elif de > 0:
                        assert tool in retracted and abs(de - retracted.pop(tool)) < 2e-5, \
                            f"T{tool} unretracts what it did not retract: {where}"
                elif de > 0:
                    assert tool not in retracted, f"T{tool} extrudes while retracted: {where}"
                    first_extrusion.setdefault(tool, ln.line_index)
                    assert temp.get(tool) == tools[tool]["temperature"] and tool in waited, \
                        f"T{tool} extrudes at {temp.get(tool)} C, not its {tools[tool]['temperature']} C: {where}"
                    role = tools[tool]["role"]
                    if role != "both":
                        want = "fiber" if road_type == FIBER_TYPE else "plastic"
                        assert role == want, f"{want} road ({road_type}) printed by the {role} tool T{tool}: {where}"
                    off = tools[tool]["offset"]
                    nozzle_xy[tool].append(np.vstack([[pos["X"], pos["Y"]], pts]) + np.asarray(off, dtype=float))
                else:
                    assert de >= 0, f"T{tool} E goes back while moving: {where}"
            pos = new
    return {"nozzle": {t: np.vstack(v) for t, v in nozzle_xy.items() if v}, "changes": changes,
            "first_extrusion": first_extrusion}


def _footprint(nozzle: np.ndarray, prof: dict) -> None:
    """The nozzle positions (commanded + tool offset) of every tool make one part the bracket's size
    (60 x 40 mm), centred on the bed area every tool reaches ([max offset, bed + min offset])."""
    lo, hi = nozzle.min(axis=0), nozzle.max(axis=0)
    # The planner's roads may end a little past the slice (its outside penalty is soft: a plastic road of
    # the spline plan reaches 0.26 mm past the bracket's edge), so the size and centre hold to half a road
    # width; an offset applied wrongly moves a tool's roads by its 38 mm.
    slack = 0.45
    assert (hi - lo <= np.array([60.0, 40.0]) + 2 * slack).all() and (hi - lo > np.array([55.0, 35.0])).all(), (lo, hi)
    offs = np.array([t["offset"] for t in prof["tools"]], dtype=float)
    reach_mid = 0.5 * (offs.max(axis=0) + np.asarray(prof["bed"], dtype=float) + offs.min(axis=0))
    assert np.allclose(0.5 * (lo + hi), reach_mid, atol=slack), (0.5 * (lo + hi), reach_mid)


@pytest.mark.parametrize("name", profile_names() + ["dual_head/splines"])
def test_shipped_profile_passes_the_machine_checks(programs, name):
    prof = _profile(name.split("/")[0])
    seen = machine_check(programs[name], prof)
    _footprint(np.vstack(list(seen["nozzle"].values())), prof)
    if len(prof["tools"]) > 1:
        assert set(seen["nozzle"]) == {0, 1}  # both tools printed
        assert seen["changes"] >= 1


def test_dual_head_changes_tools_at_most_once_per_layer(programs):
    lines = programs["dual_head/splines"].splitlines()
    layers = sum(1 for ln in lines if ln.startswith(";LAYER:"))
    selects = sum(1 for ln in lines if re.fullmatch(r"T\d", ln))
    assert 2 <= selects <= layers + 1  # the initial select, then one change per layer at most (alternate order)


def test_the_checks_catch_a_cold_tool_a_wrong_tool_and_a_missing_offset(programs):
    prof = _profile("dual_head")
    text = programs["dual_head"]
    with pytest.raises(AssertionError, match="extrudes at"):
        machine_check(text.replace("M109 T1 S230", "M109 T1 S200"), prof)
    swapped = dict(prof, tools=[prof["tools"][0], dict(prof["tools"][1], role="plastic")])
    with pytest.raises(AssertionError, match="printed by the"):
        machine_check(text, swapped)
    no_offset = dict(prof, tools=[prof["tools"][0], dict(prof["tools"][1], offset=[0.0, 0.0])])
    seen = machine_check(text, no_offset)
    with pytest.raises(AssertionError):
        _footprint(np.vstack(list(seen["nozzle"].values())), no_offset)
