"""Build the reference parts in ``fixtures/parts/`` with build123d.

Every solid is a 2D profile in XY extruded along +Z from z = 0, so each slice is
exactly the profile and its area has a closed form. The script writes, per part,
``<name>.step`` and ``<name>.stl`` (binary, finely tessellated) and one
``analytic.json`` with the exact section area (mm^2), thickness (mm), bounding
box (mm) and holes per section, cross-checked against build123d's face area.

It also writes three inputs for the loaders' error and union paths:
``two_solids.step`` (two overlapping boxes kept as separate solids),
``no_solid.step`` (a single planar face, no solid) and ``open_box.stl`` (a box
with one face removed whose hole trimesh's ``fill_holes`` cannot close), and one
modifier volume for ``--fiber-region``: ``plate_hole_ring.stl``, a ring round the
plate's hole.

Run ``python tools/make_parts.py`` from the repository root (``--out DIR`` to
write elsewhere). Output is byte-identical across runs: the STEP header
timestamp is pinned (see ``STEP_TIMESTAMP``).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import trimesh
from OCP.BRepMesh import BRepMesh_IncrementalMesh
from OCP.StlAPI import StlAPI_Writer
from build123d import (
    Align,
    Box,
    Circle,
    Compound,
    Polygon,
    Pos,
    Rectangle,
    Sketch,
    export_step,
    extrude,
    fillet,
)

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "fixtures" / "parts"

# A fixed header timestamp keeps the STEP files byte-identical between runs;
# OCCT otherwise writes the wall-clock time into FILE_NAME.
STEP_TIMESTAMP = "2000-01-01T00:00:00"

# Chord sagitta 0.001 mm keeps every slice of the STL within 0.01 mm of the CAD
# profile; 0.1 rad bounds the facet angle on small arcs where the sagitta alone
# would allow coarse facets.
STL_TOLERANCE_MM = 0.001
STL_ANGULAR_TOLERANCE_RAD = 0.1

MIN2 = (Align.MIN, Align.MIN)
MIN3 = (Align.MIN, Align.MIN, Align.MIN)


@dataclass(frozen=True)
class PlateHoleSpec:
    """Plate with a central through hole; all lengths in mm."""

    length: float = 100.0
    width: float = 40.0
    thickness: float = 2.0
    hole_diameter: float = 16.0

    @property
    def hole_centre(self) -> tuple[float, float]:
        return (self.length / 2, self.width / 2)


@dataclass(frozen=True)
class MbbBeamSpec:
    """MBB half-beam as a Warren truss; all lengths in mm.

    Chords and end posts are ``member`` wide. Diagonal centre lines zig-zag
    between the chords' inner edges at ``panels + 1`` equally spaced nodes,
    starting at the top-left (the load point of the half-beam); each diagonal is
    ``member`` wide measured perpendicular to its centre line.
    """

    length: float = 120.0
    height: float = 40.0
    thickness: float = 2.0
    member: float = 5.0
    panels: int = 4


@dataclass(frozen=True)
class LBracketSpec:
    """L-shaped bracket profile in XY; all lengths in mm.

    The outer corner is at the origin, the long leg runs along +X and the short
    leg along +Y. The concave inner corner at (leg_width, leg_width) is filleted
    with ``fillet_radius``; one hole sits in each leg ``hole_inset`` from its end.
    """

    leg_x: float = 60.0
    leg_y: float = 40.0
    leg_width: float = 12.0
    thickness: float = 3.0
    fillet_radius: float = 5.0
    hole_diameter: float = 5.0
    hole_inset: float = 10.0

    @property
    def hole_centres(self) -> tuple[tuple[float, float], tuple[float, float]]:
        half = self.leg_width / 2
        return ((self.leg_x - self.hole_inset, half), (half, self.leg_y - self.hole_inset))


@dataclass(frozen=True)
class TwoBoxesSpec:
    """Two overlapping boxes [x0, x1] x [y0, y1] x [0, height], in mm.

    The offsets are chosen so the union area (350 mm^2) differs from the sum
    of the boxes (400 mm^2): a loader that forgets to union is caught.
    """

    box_a: tuple[float, float, float, float] = (0.0, 20.0, 0.0, 10.0)
    box_b: tuple[float, float, float, float] = (10.0, 30.0, 5.0, 15.0)
    height: float = 4.0


def shoelace_area(vertices: np.ndarray) -> float:
    """Signed area (mm^2) of a polygon given as (N, 2) vertices; > 0 if CCW."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def offset_triangle(vertices: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Triangle whose edges are moved inward by per-edge distances (mm).

    ``vertices`` (3, 2) in any winding; ``offsets[i]`` applies to the edge from
    vertex i to vertex i+1. Returns the (3, 2) CCW vertices of the shrunk
    triangle (each vertex is the intersection of two offset edge lines).
    """
    vertices = np.asarray(vertices, dtype=float)
    offsets = np.asarray(offsets, dtype=float)
    if shoelace_area(vertices) < 0:
        # Reversing the order maps edge i->i+1 to edge (2-i)->(1-i); the offsets
        # of edges (1,0), (0,2), (2,1) follow as [1, 0, 2] of the old list.
        vertices = vertices[::-1]
        offsets = offsets[[1, 0, 2]]
    edge = np.roll(vertices, -1, axis=0) - vertices
    normal = np.column_stack([-edge[:, 1], edge[:, 0]]) / np.linalg.norm(edge, axis=1)[:, None]
    level = np.einsum("ij,ij->i", normal, vertices) + offsets
    # Vertex i of the shrunk triangle lies on offset edges i-1 and i.
    prev = np.roll(np.arange(3), 1)
    mats = np.stack([normal[prev], normal], axis=1)
    rhs = np.stack([level[prev], level], axis=1)
    out = np.linalg.solve(mats, rhs[..., None])[..., 0]
    if shoelace_area(out) <= 0:
        raise ValueError("offsets exceed the triangle's size: member too wide for the truss")
    return out


def mbb_cutouts(spec: MbbBeamSpec) -> list[np.ndarray]:
    """The truss's through cut-outs as CCW (3, 2) vertex arrays (mm), left to right.

    Each cut-out is a triangle of the inner rectangle (inside chords and posts)
    bounded by chord/post edges (offset 0: they already are member edges) and by
    diagonal centre lines (offset member/2 so the diagonal is member wide).
    """
    w = spec.member
    x0, x1, y0, y1 = w, spec.length - w, w, spec.height - w
    xs = np.linspace(x0, x1, spec.panels + 1)
    nodes = [np.array([x, y1 if k % 2 == 0 else y0]) for k, x in enumerate(xs)]
    half = w / 2
    tris: list[tuple[list[np.ndarray], list[float]]] = []
    # Left corner triangle: node0 (top), node1 (bottom), opposite chord corner.
    corner = np.array([x0, y0 if nodes[0][1] == y1 else y1])
    tris.append(([nodes[0], nodes[1], corner], [half, 0.0, 0.0]))
    # Between consecutive diagonals: two diagonal edges and a chord edge.
    for k in range(1, spec.panels):
        tris.append(([nodes[k - 1], nodes[k], nodes[k + 1]], [half, half, 0.0]))
    # Right corner triangle: last diagonal, end post, chord.
    last, before = nodes[-1], nodes[-2]
    corner = np.array([x1, before[1]])
    tris.append(([before, last, corner], [half, 0.0, 0.0]))
    return [offset_triangle(np.array(v), np.array(d)) for v, d in tris]


def plate_hole_profile(spec: PlateHoleSpec) -> Sketch:
    """XY profile of the plate with hole (mm)."""
    return Rectangle(spec.length, spec.width, align=MIN2) - Pos(*spec.hole_centre) * Circle(
        spec.hole_diameter / 2
    )


def plate_hole_area(spec: PlateHoleSpec) -> float:
    """Exact section area (mm^2): L*W - pi*(d/2)^2."""
    return spec.length * spec.width - math.pi * (spec.hole_diameter / 2) ** 2


def mbb_profile(spec: MbbBeamSpec) -> Sketch:
    """XY profile of the truss half-beam (mm)."""
    sketch = Rectangle(spec.length, spec.height, align=MIN2)
    for tri in mbb_cutouts(spec):
        sketch -= Polygon(*[tuple(map(float, p)) for p in tri], align=None)
    return sketch


def mbb_area(spec: MbbBeamSpec) -> float:
    """Exact section area (mm^2): L*H minus the shoelace areas of the cut-outs."""
    return spec.length * spec.height - sum(shoelace_area(t) for t in mbb_cutouts(spec))


def l_bracket_profile(spec: LBracketSpec) -> Sketch:
    """XY profile of the L-bracket with filleted inner corner and two holes (mm)."""
    b = spec.leg_width
    outline = Polygon(
        (0, 0), (spec.leg_x, 0), (spec.leg_x, b), (b, b), (b, spec.leg_y), (0, spec.leg_y), align=None
    )
    inner = outline.vertices().sort_by_distance((b, b, 0))[0]
    sketch = fillet(inner, radius=spec.fillet_radius)
    for c in spec.hole_centres:
        sketch -= Pos(*c) * Circle(spec.hole_diameter / 2)
    return sketch


def l_bracket_area(spec: LBracketSpec) -> float:
    """Exact section area (mm^2).

    (Lx + Ly - b)*b for the L, plus r^2*(1 - pi/4) that the concave fillet adds,
    minus 2*pi*(d/2)^2 for the holes.
    """
    b, r = spec.leg_width, spec.fillet_radius
    return (
        (spec.leg_x + spec.leg_y - b) * b
        + r**2 * (1 - math.pi / 4)
        - 2 * math.pi * (spec.hole_diameter / 2) ** 2
    )


def two_boxes(spec: TwoBoxesSpec) -> Compound:
    """Two overlapping boxes as separate solids in one compound (mm)."""
    solids = []
    for x0, x1, y0, y1 in (spec.box_a, spec.box_b):
        solids.append(Pos(x0, y0, 0) * Box(x1 - x0, y1 - y0, spec.height, align=MIN3))
    return Compound([s.solid() for s in solids])


def two_boxes_union_area(spec: TwoBoxesSpec) -> float:
    """Exact union section area (mm^2): |A| + |B| - |A n B| for axis-aligned rectangles."""
    (ax0, ax1, ay0, ay1), (bx0, bx1, by0, by1) = spec.box_a, spec.box_b
    overlap = max(0.0, min(ax1, bx1) - max(ax0, bx0)) * max(0.0, min(ay1, by1) - max(ay0, by0))
    return (ax1 - ax0) * (ay1 - ay0) + (bx1 - bx0) * (by1 - by0) - overlap


def open_box_mesh() -> trimesh.Trimesh:
    """A 20 x 10 x 5 mm box mesh missing its top face.

    The box is subdivided twice before the top is removed, so the hole's rim
    is a 16-edge loop: trimesh's ``fill_holes`` only closes triangle and quad
    holes by default, and the mesh stays open after ``trimesh.repair``.
    """
    box = trimesh.creation.box(extents=(20.0, 10.0, 5.0))
    box.apply_translation((10.0, 5.0, 2.5))
    box = box.subdivide().subdivide()
    keep = ~(box.face_normals[:, 2] > 0.5)
    return trimesh.Trimesh(box.vertices, box.faces[keep], process=True)


def hole_ring_mesh(spec: PlateHoleSpec, width: float = 8.0) -> trimesh.Trimesh:
    """A ``--fiber-region`` volume for the plate with a hole: a ring ``width`` mm wide round the hole (from its
    rim outwards), 1 mm taller than the plate each side, so fiber goes where Kirsch's stress concentrates."""
    r = spec.hole_diameter / 2
    ring = trimesh.creation.annulus(r_min=r, r_max=r + width, height=spec.thickness + 2.0, sections=128)
    ring.apply_translation((*spec.hole_centre, spec.thickness / 2))
    return ring


def write_step(shape, path: Path) -> None:
    """STEP in mm with a pinned header timestamp, so reruns are byte-identical."""
    if not export_step(shape, path, timestamp=STEP_TIMESTAMP):
        raise RuntimeError(f"STEP export failed: {path}")


def write_stl(shape, path: Path) -> None:
    """Binary STL tessellated to STL_TOLERANCE_MM / STL_ANGULAR_TOLERANCE_RAD.

    Meshes through OCCT directly because build123d's ``export_stl`` treats the
    tolerance as relative to each edge's size, which leaves chords about
    0.0025 mm off a 16 mm hole; here the deflection is absolute (mm).
    """
    mesh = BRepMesh_IncrementalMesh(shape.wrapped, STL_TOLERANCE_MM, False, STL_ANGULAR_TOLERANCE_RAD, True)
    mesh.Perform()
    writer = StlAPI_Writer()
    writer.ASCIIMode = False
    if not writer.Write(shape.wrapped, str(path)):
        raise RuntimeError(f"STL export failed: {path}")


def _bbox(shape) -> dict[str, list[float]]:
    bb = shape.bounding_box()
    return {"min": [round(v, 9) + 0.0 for v in bb.min], "max": [round(v, 9) + 0.0 for v in bb.max]}


def _record(name, profile, area, formula, thickness, holes, files) -> dict:
    face_area = float(profile.area)
    rel = abs(face_area - area) / area
    if rel > 1e-6:
        raise AssertionError(f"{name}: build123d face area {face_area} vs analytic {area} (rel {rel:.2e})")
    return {
        "section_area_mm2": area,
        "section_area_formula": formula,
        # Rounded: the last digits depend on the OCCT build, the analytic value is the reference.
        "build123d_face_area_mm2": round(face_area, 6),
        "thickness_mm": thickness,
        "volume_mm3": area * thickness,
        "holes_per_section": holes,
        "files": files,
    }


def build_all(out: Path = DEFAULT_OUT) -> dict:
    """Build and write every reference part into ``out``; returns the analytic record."""
    out.mkdir(parents=True, exist_ok=True)
    record: dict = {"units": "mm", "parts": {}, "bad_inputs": {}}

    plate = PlateHoleSpec()
    mbb = MbbBeamSpec()
    bracket = LBracketSpec()
    parts = [
        (
            "plate_hole",
            plate,
            plate_hole_profile(plate),
            plate_hole_area(plate),
            f"{plate.length:g}*{plate.width:g} - pi*{plate.hole_diameter / 2:g}**2",
            1,
        ),
        (
            "mbb_beam",
            mbb,
            mbb_profile(mbb),
            mbb_area(mbb),
            f"{mbb.length:g}*{mbb.height:g} - sum(shoelace(cutout)) over {mbb.panels + 1} triangular cut-outs "
            f"(chords/posts/diagonals {mbb.member:g} wide)",
            len(mbb_cutouts(mbb)),  # each cut-out is one hole of the section
        ),
        (
            "l_bracket",
            bracket,
            l_bracket_profile(bracket),
            l_bracket_area(bracket),
            f"({bracket.leg_x:g}+{bracket.leg_y:g}-{bracket.leg_width:g})*{bracket.leg_width:g}"
            f" + {bracket.fillet_radius:g}**2*(1-pi/4) - 2*pi*{bracket.hole_diameter / 2:g}**2",
            2,
        ),
    ]
    for name, spec, profile, area, formula, holes in parts:
        solid = extrude(profile, amount=spec.thickness)
        files = {"step": f"{name}.step", "stl": f"{name}.stl"}
        write_step(solid, out / files["step"])
        write_stl(solid, out / files["stl"])
        entry = _record(name, profile, area, formula, spec.thickness, holes, files)
        entry["bbox_mm"] = _bbox(solid)
        entry["spec"] = asdict(spec)
        if name == "mbb_beam":
            entry["cutouts_mm"] = [np.round(t, 9).tolist() for t in mbb_cutouts(spec)]
        record["parts"][name] = entry

    boxes = TwoBoxesSpec()
    compound = two_boxes(boxes)
    write_step(compound, out / "two_solids.step")
    union_area = two_boxes_union_area(boxes)
    footprint = Sketch() + [
        Pos(x0, y0) * Rectangle(x1 - x0, y1 - y0, align=MIN2) for x0, x1, y0, y1 in (boxes.box_a, boxes.box_b)
    ]
    entry = _record(
        "two_solids",
        footprint,
        union_area,
        "20*10 + 20*10 - 10*5 (union of the two boxes' footprints)",
        boxes.height,
        0,
        {"step": "two_solids.step"},
    )
    entry["sum_of_solid_areas_mm2"] = sum((b[1] - b[0]) * (b[3] - b[2]) for b in (boxes.box_a, boxes.box_b))
    entry["n_solids"] = len(compound.solids())
    entry["bbox_mm"] = _bbox(compound)
    entry["spec"] = asdict(boxes)
    record["parts"]["two_solids"] = entry

    face = Rectangle(20.0, 10.0, align=MIN2).face()
    write_step(face, out / "no_solid.step")
    record["bad_inputs"]["no_solid.step"] = "STEP with one planar 20 x 10 mm face and no solid"

    open_box = open_box_mesh()
    open_box.export(out / "open_box.stl", file_type="stl")
    record["bad_inputs"]["open_box.stl"] = (
        "20 x 10 x 5 mm box mesh with its top face removed (16-edge rim): not watertight, "
        "trimesh.repair.fill_holes cannot close it"
    )

    hole_ring_mesh(plate).export(out / "plate_hole_ring.stl", file_type="stl")
    record["modifiers"] = {"plate_hole_ring.stl": (
        "--fiber-region volume: ring round plate_hole's hole, radii 8-16 mm about (50, 20), z -1..3 mm")}

    (out / "analytic.json").write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    return record


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default fixtures/parts)")
    args = parser.parse_args(argv)
    record = build_all(args.out)
    for name, entry in record["parts"].items():
        print(f"{name}: area {entry['section_area_mm2']:.6f} mm^2, holes {entry['holes_per_section']}")


if __name__ == "__main__":
    main()
