"""G-code writer, checked by replaying its output through the independent ``gcodeparser`` package.

The replay below is our own small interpreter over gcodeparser's parsed lines (positions, E modes,
G92, arcs from I J); it shares no code with cam.gcode, so agreement is evidence, not tautology.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import shapely
from gcodeparser import parse_gcode_lines

from cam.gcode import (
    GCODE_TYPES,
    LayerToolpath,
    placement,
    build_gcode,
    fit_arcs,
    polyline_from_curve,
    simplify_polyline,
    simplify_polylines,
    split_polyline,
    write_gcode,
    write_gcode_file,
)
from cam.process import Process, load_process, process_from_dict
from cam.strands import Strand
from geometry.errors import InputError

BED = (200.0, 180.0)
OFFSET = (100.0, 90.0, 0.0)


def make_process(**sections):
    """Marlin CF test machine with small dead/min lengths; ``sections`` override {section: {key: value}}."""
    data = {
        "machine": {"flavor": "marlin", "bed_size": list(BED), "placement": "offset", "placement_offset": list(OFFSET), "max_height": 100.0},
        "fiber": {"dead_length": 10.0, "min_strand_length": 12.0, "short_strand_policy": "drop",
                  "cut_gcode": "M400\nM280 P0 S90\nG4 P200\nM280 P0 S0"},
        "process": {"layer_height": 0.3, "first_layer_height": 0.3, "road_width": 0.9, "chord_tolerance": 0.01},
    }
    for sec, vals in sections.items():
        data.setdefault(sec, {}).update(vals)
    return process_from_dict(data)


def wave(n=400, amp=5.0, x0=-40.0, x1=40.0, y=0.0):
    x = np.linspace(x0, x1, n)
    return np.c_[x, y + amp * np.sin(x / 8.0)]


def circle(r=15.0, n=300, c=(0.0, 0.0)):
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.c_[c[0] + r * np.cos(t), c[1] + r * np.sin(t)]


def sample_layers():
    """Three layers: open waves, a closed circle, a plastic strand and (layer 2) a short strand."""
    l0 = [Strand(wave()), Strand(circle(), closed=True), Strand(wave(y=20.0)[::-1], kind="plastic")]
    l1 = [Strand(wave(amp=3.0, y=-20.0)), Strand(circle(r=10.0, c=(5.0, 3.0)), closed=True)]
    l2 = [Strand(wave(y=30.0)), Strand(np.array([[0.0, -30.0], [5.0, -30.0]]))]  # 5 mm: shorter than 12 mm
    return [LayerToolpath(i, 0.15 + 0.3 * i, 0.3, s) for i, s in enumerate((l0, l1, l2))]


def area(w, h, kind):
    return w * h if kind == "rectangle" else (w - h) * h + math.pi * h * h / 4.0


def arc_points(start, end, center, ccw, step=0.05):
    a0 = math.atan2(start[1] - center[1], start[0] - center[0])
    a1 = math.atan2(end[1] - center[1], end[0] - center[0])
    sweep = (a1 - a0) % (2 * math.pi) if ccw else -((a0 - a1) % (2 * math.pi))
    r = math.dist(start, center)
    n = max(2, int(abs(sweep) * r / step) + 2)
    ang = a0 + np.linspace(0.0, sweep, n)
    return np.c_[center[0] + r * np.cos(ang), center[1] + r * np.sin(ang)], r * abs(sweep)


def replay(text):
    """Interpret the G-code through gcodeparser: what a printer would do (positions mm, E mm)."""
    pos = np.zeros(3)
    e = 0.0
    abs_xyz, abs_e = True, True
    layers: list[dict] = []
    out = {"layers": layers, "cuts": [], "e_modes": [], "g92": 0, "xy": [], "z": [], "segments": [],
           "e_only": [], "cut_extruded": [], "e_violations": 0, "extruded": 0.0, "e_extruded": 0.0, "e_net": 0.0}
    cur = {"length": 0.0, "e": 0.0, "types": []}
    pending_retract = 0.0  # E taken back by retractions not yet restored
    seg_e_max = -math.inf  # highest E register value reached on an extrusion since the last G92
    for line in parse_gcode_lines(text, include_comments=True):
        cmd, prm = line.command, line.params
        if cmd[0] == ";":
            if line.comment.startswith("LAYER:"):
                cur = {"index": int(line.comment[6:]), "length": 0.0, "e": 0.0, "types": []}
                layers.append(cur)
            elif line.comment.startswith("TYPE:"):
                cur["types"].append(line.comment[5:])
            continue
        if cmd == ("G", 90):
            abs_xyz = True
        elif cmd == ("G", 91):
            abs_xyz = False
        elif cmd in (("M", 82), ("M", 83)):
            abs_e = cmd == ("M", 82)
            out["e_modes"].append(cmd[1])
        elif cmd == ("G", 92):
            e = float(prm.get("E", e))
            out["g92"] += 1
            seg_e_max = -math.inf
        elif cmd == ("M", 280) and prm.get("S") == 90:
            out["cuts"].append(pos[:2].copy())
            out["cut_extruded"].append(out["extruded"])
        elif cmd[0] == "G" and cmd[1] in (0, 1, 2, 3):
            new = pos.copy()
            for k, ax in enumerate("XYZ"):
                if ax in prm:
                    new[k] = prm[ax] if abs_xyz else pos[k] + prm[ax]
            de = 0.0
            if "E" in prm:
                de = prm["E"] - e if abs_e else prm["E"]
                e = prm["E"] if abs_e else e + prm["E"]
            if cmd[1] in (2, 3):
                center = pos[:2] + np.array([prm.get("I", 0.0), prm.get("J", 0.0)])
                pts, length = arc_points(pos[:2], new[:2], center, cmd[1] == 3)
            else:
                pts = np.vstack([pos[:2], new[:2]])
                length = float(np.linalg.norm(new[:2] - pos[:2]))
            out["e_net"] += de
            if length > 0 and de > 0:
                out["extruded"] += length
                out["e_extruded"] += de
                cur["length"] += length
                cur["e"] += de
                out["segments"].append(pts)
                if abs_e:
                    # E on extrusions never goes below what it already reached, and no
                    # retraction is left outstanding when extrusion resumes
                    if e < seg_e_max - 1e-9 or abs(pending_retract) > 1e-9:
                        out["e_violations"] += 1
                    seg_e_max = max(seg_e_max, e)
            elif length == 0 and de != 0:
                out["e_only"].append(de)
                pending_retract += de
            elif length > 0 and de < 0:
                out["e_violations"] += 1  # backwards E while moving: never legitimate here
            if length > 0 and ("X" in prm or "Y" in prm):
                out["xy"].append(new[:2].copy())
            if "Z" in prm:
                out["z"].append(new[2])
            pos = new
    return out


def strand_road_e(layers, process, lengths=None):
    w = process.process.road_width
    fil = math.pi * process.material.filament_diameter ** 2 / 4.0
    total = 0.0
    for k, layer in enumerate(layers):
        ln = sum(s.length for s in layer.strands) if lengths is None else lengths[k]
        total += ln * area(w, layer.height, process.process.cross_section) / fil
    return total * process.material.extrusion_multiplier


@pytest.mark.parametrize("relative_e", [False, True])
@pytest.mark.parametrize("cross_section", ["rectangle", "stadium"])
def test_replayed_gcode_agrees_with_the_plan(relative_e, cross_section):
    proc = make_process(process={"relative_e": relative_e, "cross_section": cross_section},
                        material={"extrusion_multiplier": 0.95})
    layers = sample_layers()
    prog = build_gcode(layers, proc, {"alignment": 0.9})
    r = replay(prog.text)
    # the short 5 mm strand of layer 2 is dropped; everything else is printed
    kept = [[s for s in L.strands if s.length >= 12.0] for L in layers]
    kept_len = [sum(s.length for s in k) for k in kept]
    n_fiber = sum(s.kind == "fiber" for k in kept for s in k)

    assert len(r["layers"]) == len(layers) == prog.stats.layers
    assert [L["index"] for L in r["layers"]] == [0, 1, 2]
    assert len(r["cuts"]) == n_fiber == prog.stats.cuts
    assert prog.stats.dropped == 1
    assert sum(len(L["types"]) for L in r["layers"]) == sum(map(len, kept)) == prog.stats.strands
    for L, ln in zip(r["layers"], kept_len):
        assert L["length"] == pytest.approx(ln, rel=0.01)
    assert r["extruded"] == pytest.approx(sum(kept_len), rel=0.01)
    assert r["extruded"] == pytest.approx(prog.stats.extruded_length, rel=1e-4)
    expected_e = strand_road_e(layers, proc, kept_len)
    assert r["e_extruded"] == pytest.approx(expected_e, rel=0.01)
    assert r["e_extruded"] == pytest.approx(prog.stats.e_total, rel=1e-4)
    # retractions cancel: the net E is the extrusion minus the single final retraction
    assert r["e_net"] == pytest.approx(r["e_extruded"] - proc.process.retraction_length, abs=1e-4)
    # one E mode, never mixed
    assert r["e_modes"] == [83 if relative_e else 82]
    assert r["e_violations"] == 0
    if not relative_e:
        assert r["g92"] == len(layers) + 1  # one after M82, one per layer
    else:
        assert r["g92"] == 0


def test_absolute_e_never_runs_backwards_without_g92():
    text = write_gcode(sample_layers(), make_process())
    lines = [ln for ln in parse_gcode_lines(text) if ln.command in (("G", 1), ("G", 2), ("G", 3), ("G", 92))]
    retract = make_process().process.retraction_length
    last = 0.0
    for prev, ln in zip([None] + lines[:-1], lines):
        if ln.command == ("G", 92):
            last = ln.params["E"]
            continue
        if "E" not in ln.params:
            continue
        e = ln.params["E"]
        if e < last - 1e-9:
            # the only backwards step allowed: an E-only retraction of exactly retraction_length
            assert set(ln.params) <= {"E", "F"} and e == pytest.approx(last - retract, abs=1e-5)
        last = e


def test_identical_inputs_give_identical_bytes(tmp_path):
    proc = make_process(process={"arcs": True})
    a = write_gcode(sample_layers(), proc, {"b": 1, "a": [1, 2]})
    b = write_gcode(copy.deepcopy(sample_layers()), Process(proc.machine, proc.material, proc.process, proc.fiber),
                    {"b": 1, "a": [1, 2]})
    assert a == b
    path = tmp_path / "out.gcode"
    write_gcode_file(path, a)
    first = path.read_bytes()
    write_gcode_file(path, b)
    assert path.read_bytes() == first == a.encode()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.gcode"]  # no temp file left behind


def test_header_lists_every_parameter_and_the_summary():
    proc = make_process()
    text = write_gcode(sample_layers(), proc, {"alignment": 0.93, "per_layer": {"cuts": [1, 2]}})
    header = text.split(";END_HEADER")[0]
    for sec, vals in proc.to_dict().items():
        for key in vals:
            # the tool keys only with tools: they do nothing with one head (single-head output unchanged)
            if sec == "machine" and key in ("tools", "tool_change_gcode", "tool_order"):
                assert f"; {sec}.{key} = " not in header
                continue
            assert f"; {sec}.{key} = " in header
    assert "; summary.alignment = 0.93" in header
    assert "; summary.per_layer.cuts = [1, 2]" in header


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("dead", [0.0, 10.0, 37.5])
def test_cut_is_issued_dead_length_before_the_end(closed, dead):
    pts = circle(r=12.0, n=240) if closed else wave()
    s = Strand(pts, closed=closed)
    proc = make_process(fiber={"dead_length": dead})
    r = replay(write_gcode([LayerToolpath(0, 0.15, 0.3, [s])], proc))
    assert len(r["cuts"]) == 1
    path = s.path()
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    target = s.length - dead
    expect = np.array([np.interp(target, cum, path[:, 0]), np.interp(target, cum, path[:, 1])]) + OFFSET[:2]
    assert np.linalg.norm(r["cuts"][0] - expect) < 2e-3
    # what is printed after the cut is the dead length: the fiber's remaining tail
    assert r["extruded"] - r["cut_extruded"][0] == pytest.approx(dead, abs=0.01)


@pytest.mark.parametrize("policy", ["drop", "plastic"])
def test_short_strands_follow_the_policy(policy):
    proc = make_process(fiber={"short_strand_policy": policy, "dead_length": 10.0, "min_strand_length": 20.0})
    long_ = Strand(wave())
    short = Strand(np.array([[0.0, 10.0], [15.0, 10.0]]))      # 15 mm: above dead, below min length
    tiny = Strand(np.array([[0.0, 12.0], [4.0, 12.0]]))        # 4 mm: below the dead length
    prog = build_gcode([LayerToolpath(0, 0.15, 0.3, [long_, short, tiny])], proc)
    r = replay(prog.text)
    assert len(r["cuts"]) == 1
    if policy == "drop":
        assert prog.stats.dropped == 2 and prog.stats.dropped_length == pytest.approx(19.0)
        assert r["extruded"] == pytest.approx(long_.length, rel=0.01)
        assert r["layers"][0]["types"] == [GCODE_TYPES["fiber"]]
    else:
        assert prog.stats.plastic_fallback == 2 and prog.stats.dropped == 0
        assert r["extruded"] == pytest.approx(long_.length + 19.0, rel=0.01)
        assert r["layers"][0]["types"] == [GCODE_TYPES["fiber"], GCODE_TYPES["plastic"], GCODE_TYPES["plastic"]]


def test_fiber_disabled_prints_everything_without_cuts():
    proc = load_process("neat").with_overrides()
    layers = sample_layers()
    prog = build_gcode(layers, proc)
    r = replay(prog.text)
    assert r["cuts"] == [] and prog.stats.cuts == 0
    assert r["extruded"] == pytest.approx(sum(s.length for L in layers for s in L.strands), rel=0.01)
    assert {t for L in r["layers"] for t in L["types"]} == {GCODE_TYPES["plastic"]}


@pytest.mark.parametrize("allowed", [True, False])
def test_strand_continues_across_the_layer_change(allowed):
    proc = make_process(machine={"allow_layer_continuation": allowed})
    a = Strand(wave(), continues_to_next_layer=True)
    b = Strand(wave()[::-1] + [0.0, 0.5])  # starts 0.5 mm from where a ends
    layers = [LayerToolpath(0, 0.15, 0.3, [Strand(circle(), closed=True), a]), LayerToolpath(1, 0.45, 0.3, [b])]
    prog = build_gcode(layers, proc)
    r = replay(prog.text)
    if allowed:
        assert len(r["cuts"]) == 2 and prog.stats.continuations == 1
        # the cut of the chain a+b is dead_length before the end of b
        path = b.path()
        cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
        t = b.length - 10.0
        expect = np.array([np.interp(t, cum, path[:, 0]), np.interp(t, cum, path[:, 1])]) + OFFSET[:2]
        assert np.linalg.norm(r["cuts"][1] - expect) < 2e-3
        # the layer change is an extruding move with the Z step, not a travel
        lines = prog.text.split(";LAYER:1")[1].splitlines()
        first_move = next(ln for ln in lines if ln.startswith(("G0", "G1", "G2", "G3")))
        assert first_move.startswith("G1 X") and " Z0.600 " in first_move and " E" in first_move
        assert r["extruded"] == pytest.approx(a.length + b.length + 0.5 + layers[0].strands[0].length, rel=0.01)
    else:
        assert len(r["cuts"]) == 3 and prog.stats.continuations_refused == 1


def test_arcs_reproduce_the_path_within_chord_tolerance():
    tol = 0.01
    proc = make_process(process={"arcs": True, "chord_tolerance": tol})
    strands = [Strand(wave()), Strand(circle(r=8.0, n=500), closed=True),
               Strand(np.array([[-30.0, -25.0], [30.0, -25.0]]))]
    prog = build_gcode([LayerToolpath(0, 0.15, 0.3, strands)], proc)
    text = prog.text
    n_arcs = sum(ln.startswith(("G2 ", "G3 ")) for ln in text.splitlines())
    n_lines = sum(ln.startswith("G1 X") for ln in text.splitlines())
    assert n_arcs >= 3 and n_arcs < 60  # 900 input points become a few arcs
    r = replay(text)
    emitted = np.vstack(r["segments"])
    planned = shapely.MultiLineString([s.path() + OFFSET[:2] for s in strands])
    # every sampled point of the emitted arcs lies within tol of the plan ...
    assert shapely.distance(shapely.points(emitted), planned).max() <= tol + 1e-6
    # ... and every planned vertex within tol of the emitted path
    emitted_lines = shapely.MultiLineString(r["segments"])
    planned_pts = np.vstack([s.path() for s in strands]) + OFFSET[:2]
    assert shapely.distance(shapely.points(planned_pts), emitted_lines).max() <= tol + 1e-6
    assert r["extruded"] == pytest.approx(sum(s.length for s in strands), rel=0.01)
    assert n_lines >= 1  # the straight strand stays a G1


def test_polylines_are_decimated_within_chord_tolerance():
    tol = 0.01
    proc = make_process(process={"chord_tolerance": tol})
    strands = [Strand(wave(n=2000)), Strand(np.c_[np.linspace(-30, 30, 500), np.full(500, -25.0)])]
    text = write_gcode([LayerToolpath(0, 0.15, 0.3, strands)], proc)
    r = replay(text)
    n_moves = len(r["segments"])
    assert n_moves < 300  # 2500 input vertices; the straight strand becomes (at most a cut-split) 2 moves
    emitted = shapely.MultiLineString(r["segments"])
    planned_pts = np.vstack([s.points for s in strands]) + OFFSET[:2]
    assert shapely.distance(shapely.points(planned_pts), emitted).max() <= tol + 1e-6
    # the curvier part of the wave keeps more vertices: adaptive, not uniform
    simple = simplify_polyline(wave(n=2000), tol)
    curv_high = np.sum(np.abs(np.cos(simple[:, 0] / 8.0)) < 0.3)   # near the crests
    curv_low = np.sum(np.abs(np.cos(simple[:, 0] / 8.0)) > 0.95)   # near the inflections
    assert curv_high > curv_low


def test_every_coordinate_inside_the_bed_and_outside_raises():
    proc = make_process()
    r = replay(write_gcode(sample_layers(), proc))
    xy = np.array(r["xy"])
    assert (xy >= 0).all() and (xy[:, 0] <= BED[0]).all() and (xy[:, 1] <= BED[1]).all()
    assert max(r["z"]) <= 100.0 and min(r["z"]) > 0
    # without the placement offset the part (centred on 0) hangs off the bed
    shifted = make_process(machine={"placement_offset": [0.0, 0.0, 0.0]})
    with pytest.raises(InputError, match=r"^layer 0: point .* outside the bed"):
        write_gcode(sample_layers(), shifted)
    far = sample_layers()
    far[1].strands.append(Strand(np.array([[0.0, 0.0], [95.0, 0.0]])))  # x = 195 fits, 200 edge
    write_gcode(far, proc)
    far[2].strands.append(Strand(np.array([[0.0, 0.0], [101.0, 0.0]])))
    with pytest.raises(InputError, match="layer 2"):
        write_gcode(far, proc)


def test_center_placement_centres_the_toolpath_on_the_bed():
    """placement = center puts the middle of the strands' XY extent at the bed centre, whatever the
    part's own coordinates, and keeps the offset's Z."""
    layers = sample_layers()
    for layer in layers:
        for s in layer.strands:
            s.points = s.points + np.array([-300.0, 1000.0])  # far off any bed in part coordinates
    proc = make_process(machine={"placement": "center", "placement_offset": [7.0, 7.0, 0.2]})
    r = replay(write_gcode(layers, proc))
    pts = np.vstack([s.points for layer in layers for s in layer.strands])
    mid = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    off = np.array(BED) / 2 - mid
    xy = np.array(r["xy"])
    assert np.allclose(np.round(off, 3), placement(layers, proc)[:2])
    assert (xy >= 0).all() and (xy[:, 0] <= BED[0]).all() and (xy[:, 1] <= BED[1]).all()
    # every move lands inside the strands' extent shifted by the offset, which is centred on the bed
    assert (xy - off >= pts.min(axis=0) - 0.01).all() and (xy - off <= pts.max(axis=0) + 0.01).all()
    assert np.allclose(0.5 * (pts.min(axis=0) + pts.max(axis=0)) + off, np.array(BED) / 2)
    assert placement(layers, proc)[2] == 0.2


def test_layer_z_is_the_layer_top_plus_offset():
    proc = make_process(machine={"placement_offset": [100.0, 90.0, 0.2]})
    text = write_gcode(sample_layers(), proc)
    zs = [ln for ln in text.splitlines() if ln.startswith(";Z:")]
    assert zs == [";Z:0.500", ";Z:0.800", ";Z:1.100"]
    bad = sample_layers()
    bad[2].z = bad[1].z
    with pytest.raises(InputError, match="layer 2"):
        write_gcode(bad, proc)


def test_split_and_curve_helpers():
    pts = wave()
    before, after = split_polyline(pts, 30.0)
    seg = lambda p: np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
    assert seg(before) == pytest.approx(30.0, abs=1e-9)
    assert seg(before) + seg(after) == pytest.approx(seg(pts), abs=1e-9)
    assert np.array_equal(before[-1], after[0])
    # adaptive sampling: sagitta of every chord ≤ tol, and a tighter circle needs more points per radian
    tol = 0.005
    for r in (2.0, 20.0):
        p = polyline_from_curve(lambda t, r=r: np.c_[r * np.cos(t), r * np.sin(t)], 0.0, np.pi, tol)
        half = np.arcsin(np.linalg.norm(np.diff(p, axis=0), axis=1) / (2 * r))
        assert (r * (1 - np.cos(half))).max() <= tol
    n_small = len(polyline_from_curve(lambda t: np.c_[2 * np.cos(t), 2 * np.sin(t)], 0, np.pi, tol))
    n_big = len(polyline_from_curve(lambda t: np.c_[20 * np.cos(t), 20 * np.sin(t)], 0, np.pi, tol))
    assert n_big > n_small  # same angle, 10x the radius: more chords
    moves = fit_arcs(circle(r=5.0, n=400), 0.005)
    assert all(m.center is not None for m in moves) and len(moves) <= 4


def test_chain_cut_lands_in_the_earlier_layer_when_the_last_strand_is_short():
    proc = make_process(fiber={"dead_length": 10.0, "min_strand_length": 12.0, "short_strand_policy": "drop"})
    a = Strand(wave(), continues_to_next_layer=True)
    end = a.end
    b = Strand(np.array([end + [0.0, 0.5], end + [-6.0, 0.5]]))  # 0.5 mm join, then 6 mm: alone it would drop
    prog = build_gcode([LayerToolpath(0, 0.15, 0.3, [a]), LayerToolpath(1, 0.45, 0.3, [b])], proc)
    r = replay(prog.text)
    assert prog.stats.dropped == 0 and prog.stats.continuations == 1
    assert len(r["cuts"]) == 1
    # the fiber still to come after the cut is 10 mm: 3.5 mm of a, the 0.5 mm join, all 6 mm of b
    path = a.path()
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    t = a.length - 3.5
    expect = np.array([np.interp(t, cum, path[:, 0]), np.interp(t, cum, path[:, 1])]) + OFFSET[:2]
    assert np.linalg.norm(r["cuts"][0] - expect) < 2e-3
    assert r["extruded"] - r["cut_extruded"][0] == pytest.approx(10.0, abs=0.01)


# --- per-strand widths ------------------------------------------------------------------------------


def _one_layer(strands, height=0.3):
    return [LayerToolpath(0, height / 2, height, strands)]


def test_strand_width_sets_e_and_the_width_comment():
    proc = make_process(process={"cross_section": "rectangle"})
    line = np.array([[-10.0, 0.0], [10.0, 0.0]])
    half = build_gcode(_one_layer([Strand(line, kind="plastic", width=0.45)]), proc)
    full = build_gcode(_one_layer([Strand(line, kind="plastic")]), proc)
    e_half, e_full = replay(half.text)["e_extruded"], replay(full.text)["e_extruded"]
    assert e_half == pytest.approx(0.5 * e_full, rel=1e-4)
    fil = math.pi * proc.material.filament_diameter ** 2 / 4.0
    assert e_half == pytest.approx(20.0 * 0.45 * 0.3 / fil * proc.material.extrusion_multiplier, rel=1e-4)
    assert half.stats.road_volume == pytest.approx(20.0 * 0.45 * 0.3)
    assert ";WIDTH:0.450" in half.text and ";WIDTH:0.900" not in half.text
    assert ";WIDTH:0.900" in full.text


@pytest.mark.parametrize("width", [0.2, 0.6])
def test_stadium_narrower_than_the_layer_is_an_ellipse(width):
    proc = make_process(process={"cross_section": "stadium"}, material={"extrusion_multiplier": 1.0})
    h = 0.3
    prog = build_gcode(_one_layer([Strand([[0.0, 0.0], [15.0, 0.0]], kind="plastic", width=width)], h), proc)
    fil = math.pi * proc.material.filament_diameter ** 2 / 4.0
    expect = math.pi * width * h / 4.0 if width < h else area(width, h, "stadium")
    assert replay(prog.text)["e_extruded"] == pytest.approx(15.0 * expect / fil, rel=1e-4)


def test_road_area_never_grows_as_a_road_narrows():
    from cam.gcode import strand_road_area

    h = 0.3
    widths = np.linspace(0.05, 1.5, 300)
    a = np.array([strand_road_area(wd, h, "stadium") for wd in widths])
    assert np.all(np.diff(a) > 0)
    assert strand_road_area(h - 1e-9, h, "stadium") == pytest.approx(strand_road_area(h, h, "stadium"))


@pytest.mark.parametrize("widths", [(0.5, 0.55, 0.6), (None, None, None)])
def test_pieces_of_one_variable_width_road_print_without_retraction(widths):
    proc = make_process()
    r = proc.process.retraction_length
    pts = np.c_[np.linspace(0.0, 12.0, 13), np.zeros(13)]
    pieces = [Strand(pts[4 * k: 4 * k + 5], kind="plastic", width=wd) for k, wd in enumerate(widths)]
    far = Strand([[0.0, 20.0], [10.0, 20.0]], kind="plastic", width=widths[0])
    prog = build_gcode(_one_layer(pieces + [far]), proc)
    out = replay(prog.text)
    assert out["extruded"] == pytest.approx(22.0, rel=1e-6)
    if widths[0] is not None:
        # one road: no retraction inside it; the travel to the far strand retracts once
        assert out["e_only"] == pytest.approx([-r, r, -r])
    else:
        assert out["e_only"] == pytest.approx([-r, r] * 3 + [-r])
    assert out["e_violations"] == 0


#: PrusaSlicer's extrusion role names (ExtrusionEntity::role_to_string), the ;TYPE: values its G-code viewer
#: colours and filters; Cura's viewer shows roads of any ;TYPE: name.
PRUSASLICER_ROLES = {"Perimeter", "External perimeter", "Overhang perimeter", "Internal infill", "Solid infill",
                     "Top solid infill", "Ironing", "Bridge infill", "Gap fill", "Skirt/Brim", "Support material",
                     "Support material interface", "Wipe tower", "Custom"}


def test_type_comments_are_role_names_the_viewers_know():
    proc = make_process(fiber={"short_strand_policy": "plastic", "dead_length": 10.0, "min_strand_length": 20.0})
    fiber = Strand(wave())
    plastic = Strand(np.array([[0.0, 10.0], [15.0, 10.0]]))  # too short for fiber: printed plastic
    gap = Strand(np.array([[0.0, 14.0], [30.0, 14.0]]), kind="plastic", source="gap fill", width=0.5)
    prog = build_gcode([LayerToolpath(0, 0.15, 0.3, [fiber, plastic, gap])], proc)
    r = replay(prog.text)
    types = r["layers"][0]["types"]
    assert types == [GCODE_TYPES["fiber"], GCODE_TYPES["plastic"], GCODE_TYPES["gap_fill"]]
    assert set(types) <= PRUSASLICER_ROLES and len(set(types)) == 3 and GCODE_TYPES["gap_fill"] == "Gap fill"
    lines = prog.text.splitlines()
    for i, line in enumerate(lines):  # every ;TYPE: is followed by its ;WIDTH:, as both viewers read them
        if line.startswith(";TYPE:"):
            assert lines[i + 1].startswith(";WIDTH:")
    assert ";LAYER:0" in lines


def test_simplify_polylines_gives_each_polyline_what_simplify_polyline_gives_it():
    # the G-code writer and the viewer decimate a layer's roads in one call: byte-identical G-code needs
    # the very arrays of the one-at-a-time calls, short, degenerate and closed polylines included
    rng = np.random.default_rng(3)
    polylines = [wave(n=n, amp=a) + rng.normal(0, 1e-3, (n, 2)) for n, a in [(3, 1.0), (40, 5.0), (400, 0.5)]]
    polylines += [circle(n=60)[list(range(60)) + [0]], np.array([[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]]),
                  np.array([[0.0, 0.0], [5.0, 0.0]]), np.array([[3.0, 4.0]]), np.zeros((0, 2))]
    for tol in (0.002, 0.0092, 0.5):
        batched = simplify_polylines(polylines, tol)
        for p, got in zip(polylines, batched):
            want = simplify_polyline(p, tol)
            assert got.shape == want.shape and np.array_equal(got, want)


def test_number_formatting_rounds_as_round_then_format():
    # _f formats once; the G-code bytes it always wrote came from round() then format, and from "0.000",
    # never "-0.000": the two agree on exact halves and on their neighbours either side
    from cam.gcode.writer import _f

    rng = np.random.default_rng(5)
    values = [0.0, -0.0, -1e-9, 2.675, -2.675, 1e6 + 0.0005]
    for nd in (3, 5):
        halves = (rng.integers(-10**6, 10**6, 5000) + 0.5) / 10**nd
        values += [*halves, *np.nextafter(halves, np.inf), *np.nextafter(halves, -np.inf)]
    values += list(rng.normal(0, 100, 5000))
    for v in map(float, values):
        for nd in (3, 5):
            want = f"{round(v, nd) + 0.0:.{nd}f}"
            assert _f(v, nd) == ("0." + "0" * nd if want == "-0." + "0" * nd else want), (v, nd)
