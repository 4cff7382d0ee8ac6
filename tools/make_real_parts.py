"""Write the realistic-part corpus ``fixtures/real/`` (issue #18) and its ``expected.json``.

Solids are modelled with build123d (imported lazily: ~3 s) and written as coarse STL (chord
0.05 mm, 0.4 rad: small files, and the slicer must cope with what CAD exports look like) or as
STEP (the assembly). The broken meshes are a clean twin's triangles with defects put in by numpy
(deleted, duplicated, zero-area or flipped triangles, a second overlapping shell), so a test can
ask that each slices like its twin. ``expected.json`` holds, for every part, section areas at
given heights computed from the CAD solid itself (exact, not from the tessellation) and the
regions and holes there.

Run ``python tools/make_real_parts.py`` from the repository root (``--out DIR`` elsewhere).
Output is the same on every run: fixed seeds, pinned STEP timestamp.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "fixtures" / "real"
CHORD, ANGLE = 0.05, 0.4
STEP_TIMESTAMP = "2000-01-01T00:00:00"


def _bd():
    import build123d as bd

    return bd


def section_area(solid, z: float) -> float:
    """CAD section area at height z, mm²: a 0.002 mm slab's volume over its thickness."""
    bd = _bd()
    bb = solid.bounding_box()
    t = 0.002
    slab = bd.Pos((bb.min.X + bb.max.X) / 2, (bb.min.Y + bb.max.Y) / 2, z) * bd.Box(
        bb.size.X + 10, bb.size.Y + 10, t)
    return float((solid & slab).volume / t)


def to_mesh(solid) -> trimesh.Trimesh:
    verts, tris = solid.tessellate(CHORD, ANGLE)
    v = np.array([(p.X, p.Y, p.Z) for p in verts], dtype=float)
    return trimesh.Trimesh(v, np.asarray(tris, dtype=np.int64), process=True)


# --------------------------------------------------------------------------- solids


def bracket():
    """Mounting bracket 60 x 30 x 6 mm: two M5 clearance holes and two 12 x 5.5 mm adjustment slots."""
    bd = _bd()
    plate = bd.Box(60, 30, 6, align=(bd.Align.MIN, bd.Align.MIN, bd.Align.MIN))
    holes = [bd.Pos(x, 22, 0) * bd.Cylinder(2.75, 6, align=(bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN))
             for x in (10, 50)]
    slots = [bd.Pos(x, 9, 0) * bd.extrude(bd.SlotCenterToCenter(6.5, 5.5), 6) for x in (15, 45)]
    part = plate
    for c in holes + slots:
        part = part - c
    area = 60 * 30 - 2 * math.pi * 2.75**2 - 2 * (6.5 * 5.5 + math.pi * 2.75**2)
    return part, {3.0: (area, 1, 4)}


def ribbed_cover():
    """Cover 50 x 30 mm: a 2 mm floor carrying five 10 mm ribs 0.9, 1.2, 1.8, 1.8 and 0.9 mm wide
    (one to two road widths of 0.9 mm), free-standing above the floor."""
    bd = _bd()
    part = bd.Box(50, 30, 2, align=(bd.Align.MIN, bd.Align.MIN, bd.Align.MIN))
    widths = (0.9, 1.2, 1.8, 1.8, 0.9)
    for i, w in enumerate(widths):
        x = 5 + i * 10
        part = part + bd.Pos(x, 3, 2) * bd.Box(w, 24, 10, align=(bd.Align.CENTER, bd.Align.MIN, bd.Align.MIN))
    return part, {1.0: (50 * 30, 1, 0), 7.0: (24 * sum(widths), len(widths), 0)}


def belt_idler():
    """Belt idler: 1 mm flange of 26 mm diameter, 22 mm hub 10 mm tall, 8 mm axle bore, and a
    16 x 5 mm seat for a 608-size bearing's outer race (scaled) from the top."""
    bd = _bd()
    mn = (bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN)
    part = bd.Cylinder(13, 1, align=mn) + bd.Cylinder(11, 10, align=mn)
    part = part - bd.Cylinder(4, 10, align=mn) - bd.Pos(0, 0, 5) * bd.Cylinder(8, 5, align=mn)
    part = bd.Pos(20, 20, 0) * part
    return part, {0.5: (math.pi * (13**2 - 4**2), 1, 1), 3.0: (math.pi * (11**2 - 4**2), 1, 1),
                  7.5: (math.pi * (11**2 - 8**2), 1, 1)}


def drafted_boss():
    """Cast-style boss 40 x 25 mm, 30 mm tall, walls drafted 5° and a 6 mm through bore drafted the
    other way: every layer differs."""
    bd = _bd()
    body = bd.extrude(bd.RectangleRounded(40, 25, 5), 30, taper=5)
    bore = bd.extrude(bd.Circle(3), 30, taper=-3)
    part = bd.Pos(30, 20, 0) * (body - bore)
    return part, {z: (None, 1, 1) for z in (2.0, 15.0, 28.0)}


def filleted_knob():
    """Knob: a 30 mm cylinder 20 mm tall with a 6 mm top fillet and a 5 mm D-bore: the fillet makes
    every top layer differ."""
    bd = _bd()
    mn = (bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN)
    body = bd.Cylinder(15, 20, align=mn)
    body = bd.fillet(body.edges().sort_by(bd.Axis.Z)[-1], 6)
    bore = bd.Cylinder(2.5, 20, align=mn) - bd.Pos(2.0, 0, 0) * bd.Box(2, 6, 20, align=(bd.Align.MIN, bd.Align.CENTER, bd.Align.MIN))
    part = bd.Pos(20, 20, 0) * (body - bore)
    return part, {z: (None, 1, 1) for z in (5.0, 16.0, 19.0)}


def counterbored_plate():
    """Plate 60 x 40 x 8 mm with four M6 counterbores (6.6 mm through, 11 mm x 4 mm deep from the top)."""
    bd = _bd()
    mn = (bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN)
    part = bd.Box(60, 40, 8, align=(bd.Align.MIN, bd.Align.MIN, bd.Align.MIN))
    for x, y in ((8, 8), (52, 8), (8, 32), (52, 32)):
        part = part - bd.Pos(x, y, 0) * bd.Cylinder(3.3, 8, align=mn) - bd.Pos(x, y, 4) * bd.Cylinder(5.5, 4, align=mn)
    return part, {2.0: (2400 - 4 * math.pi * 3.3**2, 1, 4), 6.0: (2400 - 4 * math.pi * 5.5**2, 1, 4)}


def motor_mount():
    """NEMA 17 motor plate 42 x 42 x 5 mm: 22 mm pilot bore, four M3 holes on a 31 mm square."""
    bd = _bd()
    mn = (bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN)
    part = bd.Box(42, 42, 5, align=mn) - bd.Cylinder(11, 5, align=mn)
    for x in (-15.5, 15.5):
        for y in (-15.5, 15.5):
            part = part - bd.Pos(x, y, 0) * bd.Cylinder(1.7, 5, align=mn)
    part = bd.Pos(21, 21, 0) * part
    return part, {2.5: (42 * 42 - math.pi * 11**2 - 4 * math.pi * 1.7**2, 1, 5)}


def rod_holder():
    """Axis holder 30 x 20 x 16 mm: an 8 mm rod bore along X at z = 8 and two vertical M3 holes;
    layers through the bore split in two and change with z."""
    bd = _bd()
    mn = (bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN)
    part = bd.Box(30, 20, 16, align=(bd.Align.MIN, bd.Align.MIN, bd.Align.MIN))
    part = part - bd.Pos(0, 10, 8) * bd.Rot(0, 90, 0) * bd.Cylinder(4, 30, align=mn)
    for x in (5, 25):
        part = part - bd.Pos(x, 10, 0) * bd.Cylinder(1.7, 16, align=mn)
    chord = 2 * math.sqrt(4**2 - 1**2)
    return part, {2.0: (600 - 2 * math.pi * 1.7**2, 1, 2), 9.0: (600 - 30 * chord, 2, 0)}


def assembly():
    """Three solids kept separate in one STEP: a 40 x 40 x 4 mm base, a 20 mm boss 12 mm tall sunk
    2 mm into it, and a 10 x 30 x 8 mm block crossing the boss."""
    bd = _bd()
    base = bd.Box(40, 40, 4, align=(bd.Align.MIN, bd.Align.MIN, bd.Align.MIN))
    boss = bd.Pos(20, 20, 2) * bd.Cylinder(10, 12, align=(bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN))
    block = bd.Pos(15, 5, 2) * bd.Box(10, 30, 8, align=(bd.Align.MIN, bd.Align.MIN, bd.Align.MIN))
    union = base + boss + block
    # z = 6: the boss disc and the block strip overlap in a 10 mm wide band across the disc
    band = section_area(bd.Pos(20, 20, 2) * bd.Cylinder(10, 12, align=(bd.Align.CENTER, bd.Align.CENTER, bd.Align.MIN))
                        & block, 6.0)
    sections = {3.0: (1600, 1, 0), 6.0: (math.pi * 100 + 300 - band, 1, 0), 12.0: (math.pi * 100, 1, 0)}
    return [base, boss, block], union, sections


# --------------------------------------------------------------------------- broken meshes


def open_edges(mesh: trimesh.Trimesh, rng) -> trimesh.Trimesh:
    """Delete four narrow triangles of curved walls (the gaps they leave are under 1 mm)."""
    n = mesh.face_normals
    edge_len = mesh.edges_unique_length[mesh.faces_unique_edges].max(axis=1)
    short = np.flatnonzero((np.abs(n[:, 2]) < 0.1) & (np.ptp(mesh.vertices[mesh.faces][:, :, :2], axis=1).max(axis=1) < 1.0)
                           & (edge_len < 12))
    drop = rng.choice(short, 4, replace=False)
    return trimesh.Trimesh(mesh.vertices, np.delete(mesh.faces, drop, axis=0), process=False)


def degenerate(mesh: trimesh.Trimesh, rng) -> trimesh.Trimesh:
    """Add 40 duplicated triangles (some with reversed winding), 15 with a repeated corner and 15
    with three collinear corners, and split every vertex per triangle as raw STL does."""
    faces = mesh.faces
    dup = faces[rng.choice(len(faces), 40, replace=False)].copy()
    dup[::2] = dup[::2, ::-1]
    rep = faces[rng.choice(len(faces), 15, replace=False)].copy()
    rep[:, 2] = rep[:, 0]
    e = mesh.edges_unique[rng.choice(len(mesh.edges_unique), 15, replace=False)]
    verts = np.vstack([mesh.vertices, 0.5 * (mesh.vertices[e[:, 0]] + mesh.vertices[e[:, 1]])])
    mids = len(mesh.vertices) + np.arange(15)
    col = np.column_stack([e[:, 0], mids, e[:, 1]])
    all_faces = np.vstack([faces, dup, rep, col])
    return trimesh.Trimesh(verts[all_faces].reshape(-1, 3), np.arange(3 * len(all_faces)).reshape(-1, 3), process=False)


def flipped(mesh: trimesh.Trimesh, rng) -> trimesh.Trimesh:
    """Reverse the winding (normal) of a random 30 % of the triangles."""
    faces = mesh.faces.copy()
    pick = rng.random(len(faces)) < 0.3
    faces[pick] = faces[pick][:, ::-1]
    return trimesh.Trimesh(mesh.vertices, faces, process=False)


def two_shells():
    """A T-slot nut body as it often arrives from a modeller: two overlapping boxes (a 30 x 10 x 6
    bar and a 10 x 24 x 6 cross bar through it), never unioned; the clean twin is their union."""
    a = trimesh.creation.box((30, 10, 6))
    a.apply_translation((15, 12, 3))
    b = trimesh.creation.box((10, 24, 6))
    b.apply_translation((15, 12, 3))
    return trimesh.util.concatenate([a, b]), 30 * 10 + 10 * 24 - 10 * 10


def _export_stl(mesh: trimesh.Trimesh, path: Path) -> None:
    path.write_bytes(trimesh.exchange.stl.export_stl(mesh))


def build_all(out: Path = DEFAULT_OUT) -> dict:
    bd = _bd()
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(18)
    expected: dict = {"parts": {}}

    def record(name, solid, sections, **extra):
        entry = {"sections": []}
        for z, (area, regions, holes) in sorted(sections.items()):
            cad = section_area(solid, z)
            if area is not None:
                assert abs(cad - area) < 1e-3 * area, (name, z, cad, area)
            entry["sections"].append({"z_mm": z, "area_mm2": round(cad, 4), "regions": regions, "holes": holes})
        bb = solid.bounding_box()
        entry["size_mm"] = [round(bb.size.X, 3), round(bb.size.Y, 3), round(bb.size.Z, 3)]
        entry.update(extra)
        expected["parts"][name] = entry

    twins = {}
    for name, make in (("bracket", bracket), ("ribbed_cover", ribbed_cover), ("belt_idler", belt_idler),
                       ("drafted_boss", drafted_boss), ("filleted_knob", filleted_knob),
                       ("counterbored_plate", counterbored_plate), ("motor_mount", motor_mount),
                       ("rod_holder", rod_holder)):
        solid, sections = make()
        mesh = to_mesh(solid)
        _export_stl(mesh, out / f"{name}.stl")
        twins[name] = mesh
        record(f"{name}.stl", solid, sections, what=make.__doc__.split("\n")[0].strip())

    solids, union, sections = assembly()
    bd.export_step(bd.Compound(children=solids), str(out / "assembly3.step"), timestamp=STEP_TIMESTAMP)
    record("assembly3.step", union, sections, what=assembly.__doc__.split("\n")[0].strip(), n_solids=3)

    for name, twin, fn in (("belt_idler_open", "belt_idler", open_edges),
                           ("counterbored_plate_degenerate", "counterbored_plate", degenerate),
                           ("motor_mount_flipped", "motor_mount", flipped)):
        _export_stl(fn(twins[twin], rng), out / f"{name}.stl")
        entry = dict(expected["parts"][f"{twin}.stl"])
        entry.update(twin=f"{twin}.stl", what=fn.__doc__.split("\n")[0].strip())
        expected["parts"][f"{name}.stl"] = entry
    mesh, area = two_shells()
    _export_stl(mesh, out / "tnut_two_shells.stl")
    expected["parts"]["tnut_two_shells.stl"] = {
        "sections": [{"z_mm": 3.0, "area_mm2": float(area), "regions": 1, "holes": 0}], "size_mm": [30.0, 24.0, 6.0],
        "what": two_shells.__doc__.split("\n")[0].strip(), "shells": 2}
    (out / "expected.json").write_text(json.dumps(expected, indent=2, sort_keys=True) + "\n")
    return expected


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default fixtures/real)")
    args = parser.parse_args(argv)
    build_all(args.out)


if __name__ == "__main__":
    main()
