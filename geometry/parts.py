"""Load the parts a CAM engineer brings: meshes, STEP files and TOO results.

Everything is returned as a :class:`Part` in the part's own XY coordinates
(mm). Z is measured from the part's lowest point by the slicer, never here:
the loader keeps the file's coordinates so that toolpaths line up with the CAD
and with the orientation field.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon

from geometry.errors import InputError

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".3mf", ".off", ".glb", ".gltf")
STEP_SUFFIXES = (".step", ".stp")
TOO_SUFFIXES = (".npz",)
PART_SUFFIXES = MESH_SUFFIXES + STEP_SUFFIXES + TOO_SUFFIXES

#: Chord tolerance (mm) and angular tolerance (rad) for tessellating STEP
#: solids; 0.002 mm keeps sections within 0.01 mm of the CAD with margin.
STEP_LINEAR_TOLERANCE = 0.002
STEP_ANGULAR_TOLERANCE = 0.05
#: Header timestamp of exported STEP files (the real time would make every export differ).
STEP_TIMESTAMP = "2000-01-01T00:00:00"


@dataclass
class TooResult:
    """A topology-and-orientation-optimisation result on a regular grid.

    Attributes:
        x: (nx,) cell-centre x coordinates, mm, increasing.
        y: (ny,) cell-centre y coordinates, mm, increasing.
        density: (ny, nx) material density in [0, 1]; row index is y.
        theta: (ny, nx) fiber angle, radians (modulo pi).
        thickness: extrusion thickness of the part, mm.
    """

    x: np.ndarray
    y: np.ndarray
    density: np.ndarray
    theta: np.ndarray
    thickness: float


@dataclass
class Part:
    """A solid to slice.

    Attributes:
        source: the file it came from.
        kind: ``"mesh"`` (STL/OBJ/PLY/3MF), ``"step"`` or ``"too"``.
        mesh: triangle mesh in the part's coordinates, mm; cleaned (no
            duplicate vertices, zero-area or repeated triangles) but not
            necessarily watertight: the slicer closes open sections.
        outline: for prismatic parts (TOO results), the exact XY profile
            (holes kept); the slicer uses it instead of sectioning the mesh.
        too: the TOO grid for ``kind == "too"``; it brings its own field.
        repaired: what mesh repair had to do, for the report.
        shells: (F,) shell of every mesh face (a STEP assembly's solid, or a
            mesh's connected component); the slicer unites the shells' sections.
            ``None``: the slicer finds the connected components itself.
    """

    source: str
    kind: str
    mesh: "trimesh.Trimesh"  # noqa: F821 - trimesh is imported lazily by callers' needs
    outline: Polygon | MultiPolygon | None = None
    too: TooResult | None = None
    repaired: list[str] = field(default_factory=list)
    shells: np.ndarray | None = None

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds, mm."""
        return np.asarray(self.mesh.bounds, dtype=float)

    @property
    def height(self) -> float:
        """Extent in Z, mm."""
        b = self.bounds
        return float(b[1, 2] - b[0, 2])


def load_part(path: str | os.PathLike, too_threshold: float = 0.5) -> Part:
    """Load a part from ``path``, dispatching on its extension.

    Args:
        path: STL/OBJ/PLY/3MF mesh, STEP/STP solid, or TOO ``.npz``.
        too_threshold: density iso-level for TOO outlines, in (0, 1).

    Raises:
        InputError: missing or unreadable file, unknown extension, empty or
            flat mesh, STEP without solids, TOO density with nothing above the
            threshold. Meshes need not be watertight (see :func:`_check_mesh`).
    """
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file")
    if not path.is_file():
        raise InputError(path, "not a file")
    suffix = path.suffix.lower()
    if suffix in MESH_SUFFIXES:
        return _load_mesh(path)
    if suffix in STEP_SUFFIXES:
        return _load_step(path)
    if suffix in TOO_SUFFIXES:
        return load_too_part(path, threshold=too_threshold)
    raise InputError(path, f"unknown part extension {suffix or '(none)'!r}; expected one of {', '.join(PART_SUFFIXES)}")


def _check_mesh(path: Path, mesh, shells: np.ndarray | None = None) -> tuple[list[str], np.ndarray]:
    """Clean a mesh in place as slicers do; returns (what was done, shell label of every face).

    Duplicate vertices are merged, zero-area and repeated triangles dropped, winding made consistent
    within each shell and an inside-out mesh turned the right way. Holes are not filled here: the
    slicer closes the open section chains they leave (``SliceOptions.max_gap``), which works for a
    hole of any outline, where trimesh's ``fill_holes`` closes only triangles and quads.
    """
    if mesh is None or len(mesh.faces) == 0:
        raise InputError(path, "mesh is empty (no triangles)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise InputError(path, "mesh has NaN or infinite vertex coordinates")
    done: list[str] = []
    # not reported: every STL stores each triangle's corners anew
    mesh.merge_vertices()
    keep = np.ones(len(mesh.faces), dtype=bool)
    good = mesh.nondegenerate_faces()
    if not good.all():
        done.append(f"dropped {int((~good).sum())} zero-area triangle(s)")
    keep &= good
    unique = np.zeros(len(mesh.faces), dtype=bool)
    unique[mesh.unique_faces()] = True
    if (keep & ~unique).any():
        done.append(f"dropped {int((keep & ~unique).sum())} duplicate triangle(s)")
    keep &= unique
    if not keep.all():
        if shells is not None:
            shells = shells[keep]
        mesh.update_faces(keep)
        mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise InputError(path, "mesh has no triangle with an area")
    extent = np.ptp(mesh.vertices, axis=0)
    if extent.min() <= 1e-9 * max(1.0, float(extent.max())):
        raise InputError(path, "mesh has zero volume (it is flat)")
    from geometry.slicing import shell_labels

    if shells is None:
        shells = shell_labels(mesh)
    n_shells = int(shells.max()) + 1
    if n_shells > 1:
        done.append(f"{n_shells} shells (sections united per layer)")
    if not mesh.is_winding_consistent:
        import trimesh

        before = mesh.faces.copy()
        trimesh.repair.fix_winding(mesh)
        done.append(f"fixed the winding of {int(np.any(before != mesh.faces, axis=1).sum())} triangle(s)")
    if mesh.volume < 0:
        mesh.invert()
        done.append("inverted normals")
    open_edges = int((np.bincount(mesh.edges_unique_inverse, minlength=len(mesh.edges_unique)) == 1).sum())
    if open_edges:
        done.append(f"not watertight: {open_edges} open edge(s), open sections closed when slicing")
    return done, shells


def _load_mesh(path: Path) -> Part:
    import trimesh

    try:
        # process=False: _check_mesh merges vertices itself, to report how many
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for corrupt files
        raise InputError(path, f"cannot read mesh ({type(exc).__name__}: {exc})") from None
    if isinstance(loaded, list) or not hasattr(loaded, "faces"):
        raise InputError(path, "file holds no triangle mesh")
    repaired, shells = _check_mesh(path, loaded)
    return Part(source=str(path), kind="mesh", mesh=loaded, repaired=repaired, shells=shells)


def _tessellate(solid) -> tuple[np.ndarray, np.ndarray]:
    vertices, triangles = solid.tessellate(STEP_LINEAR_TOLERANCE, STEP_ANGULAR_TOLERANCE)
    return np.array([(v.X, v.Y, v.Z) for v in vertices], dtype=float).reshape(-1, 3), \
        np.asarray(triangles, dtype=np.int64).reshape(-1, 3)


def _load_step(path: Path) -> Part:
    import trimesh

    try:
        import build123d as bd  # ~3 s: only imported for STEP
    except ImportError as exc:  # pragma: no cover - build123d is a dependency
        raise InputError(path, f"reading STEP needs build123d ({exc})") from None
    try:
        shape = bd.import_step(str(path))
    except Exception as exc:
        raise InputError(path, f"cannot read STEP ({type(exc).__name__}: {exc})") from None
    solids = list(shape.solids())
    if not solids:
        raise InputError(path, "STEP file holds no solids")
    note, fused = None, solids[0]
    if len(solids) > 1:
        # An exact boolean union gives one clean mesh; when OpenCascade cannot fuse the assembly,
        # each solid is tessellated on its own and the slicer unites their sections per layer.
        try:
            fused = solids[0].fuse(*solids[1:]).clean()
            if not fused.solids() or not fused.is_valid:
                raise ValueError("invalid union")
            note = f"united {len(solids)} solids"
        except Exception:
            fused = None
    shells = None
    if fused is not None:
        verts, tris = _tessellate(fused)
    else:
        parts = [_tessellate(s) for s in solids]
        offsets = np.cumsum([0] + [len(v) for v, _ in parts])
        verts = np.vstack([v for v, _ in parts])
        tris = np.vstack([t + o for (_, t), o in zip(parts, offsets)])
        shells = np.repeat(np.arange(len(parts)), [len(t) for _, t in parts])
        note = f"{len(solids)} solids sliced together (sections united per layer)"
    mesh = trimesh.Trimesh(verts, tris, process=False)
    repaired, shells = _check_mesh(path, mesh, shells)
    if note:
        repaired.insert(0, note)
    return Part(source=str(path), kind="step", mesh=mesh, repaired=repaired, shells=shells)


# --------------------------------------------------------------------------- TOO


def read_too(path: str | os.PathLike, default_thickness: float = 2.0) -> TooResult:
    """Read a TOO ``.npz`` (``x``, ``y``, ``density``, ``theta`` [, ``thickness``]).

    Args:
        path: the ``.npz`` file.
        default_thickness: mm, used when the file has no ``thickness``.
    """
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:
        raise InputError(path, f"cannot read npz ({type(exc).__name__}: {exc})") from None
    with data:
        missing = [k for k in ("x", "y", "density", "theta") if k not in data.files]
        if missing:
            raise InputError(path, f"TOO result lacks array(s) {', '.join(missing)} (needs x, y, density, theta)")
        x = np.asarray(data["x"], dtype=float).ravel()
        y = np.asarray(data["y"], dtype=float).ravel()
        density = np.asarray(data["density"], dtype=float)
        theta = np.asarray(data["theta"], dtype=float)
        thickness = float(np.asarray(data["thickness"]).ravel()[0]) if "thickness" in data.files else default_thickness
    shape = (y.size, x.size)
    for name, arr in (("density", density), ("theta", theta)):
        if arr.shape != shape:
            raise InputError(path, f"{name} has shape {arr.shape}, expected (len(y), len(x)) = {shape}")
    for name, arr in (("x", x), ("y", y), ("density", density), ("theta", theta)):
        if not np.all(np.isfinite(arr)):
            raise InputError(path, f"{name} contains NaN or infinite values")
    if x.size < 2 or y.size < 2 or np.any(np.diff(x) <= 0) or np.any(np.diff(y) <= 0):
        raise InputError(path, "x and y must each hold at least two strictly increasing cell centres")
    if not np.isfinite(thickness) or thickness <= 0:
        raise InputError(path, f"thickness must be positive, got {thickness}")
    return TooResult(x=x, y=y, density=density, theta=theta, thickness=thickness)


def too_outline(too: TooResult, threshold: float = 0.5, smooth_cells: float = 1.0,
                min_area_cells: float = 4.0, source: str | os.PathLike | None = None) -> Polygon | MultiPolygon:
    """The part outline of a TOO result: the density iso-contour at ``threshold``.

    The density is lightly Gaussian-smoothed (``smooth_cells`` cells) before
    marching squares so the outline has no staircase; material reaching the
    domain edge ends on the element boundary, half a cell beyond the outer
    cell centres, with square corners. Holes are kept;
    islands and holes under ``min_area_cells`` cells are dropped as noise.

    Returns:
        Polygon or MultiPolygon in mm.
    Raises:
        InputError: nothing above the threshold.
    """
    from scipy.ndimage import gaussian_filter
    from skimage import measure

    if not 0 < threshold < 1:
        raise InputError(source, f"density threshold must be in (0, 1), got {threshold}")
    density = np.clip(too.density, 0.0, 1.0)
    if not np.any(density > threshold):
        raise InputError(source, f"TOO density has no cell above the threshold {threshold}")
    dx = float(np.mean(np.diff(too.x)))
    dy = float(np.mean(np.diff(too.y)))
    if smooth_cells > 0:
        density = gaussian_filter(density, smooth_cells, mode="nearest")
    # Material touching the domain edge must end exactly on the element
    # boundary with square corners: extend the grid by one copy of its edge
    # cells, close it with void, and clip to the domain box afterwards.
    pad = 2
    padded = np.pad(np.pad(density, 1, mode="edge"), 1, mode="constant", constant_values=0.0)
    contours = measure.find_contours(padded, threshold)
    polys = []
    for c in contours:
        if len(c) < 4:
            continue
        # Marching squares on the padded grid: row -> y, column -> x.
        xs = too.x[0] + (c[:, 1] - pad) * dx
        ys = too.y[0] + (c[:, 0] - pad) * dy
        p = Polygon(np.column_stack([xs, ys]))
        if not p.is_valid:
            p = shapely.make_valid(p)
        polys.append(p)
    region = Polygon()
    for p in polys:
        # Even-odd rule: nested contours alternate between material and hole.
        region = region.symmetric_difference(p)
    domain = shapely.geometry.box(too.x[0] - dx / 2, too.y[0] - dy / 2, too.x[-1] + dx / 2, too.y[-1] + dy / 2)
    region = shapely.make_valid(region).intersection(domain)
    min_area = min_area_cells * dx * dy
    region = remove_small_parts(region, min_area)
    region = region.simplify(0.02 * min(dx, dy))
    if region.is_empty:
        raise InputError(source, f"TOO density outline at threshold {threshold} is empty after removing noise")
    return orient_polygons(region)


def remove_small_parts(geom, min_area: float) -> Polygon | MultiPolygon:
    """Drop polygons and holes whose area is below ``min_area`` (mm²)."""
    out = []
    for poly in iter_polygons(geom):
        if poly.area < min_area:
            continue
        holes = [h for h in poly.interiors if Polygon(h).area >= min_area]
        out.append(Polygon(poly.exterior, holes))
    if not out:
        return Polygon()
    return out[0] if len(out) == 1 else MultiPolygon(out)


def iter_polygons(geom) -> list[Polygon]:
    """The polygons of any shapely geometry (others ignored), largest first for determinism."""
    if geom is None or geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    parts = [g for g in getattr(geom, "geoms", []) for g in iter_polygons(g)]
    return sorted(parts, key=lambda p: (-round(p.area, 9), p.bounds))


def orient_polygons(geom) -> Polygon | MultiPolygon:
    """Counter-clockwise exteriors, clockwise holes, stable order."""
    polys = [shapely.geometry.polygon.orient(p, 1.0) for p in iter_polygons(geom)]
    if not polys:
        return Polygon()
    return polys[0] if len(polys) == 1 else MultiPolygon(polys)


def boundary_segments(geom) -> tuple[np.ndarray, np.ndarray]:
    """Every boundary segment (exterior and hole rings) of a polygon, (K, 2, 2) mm, zero-length ones
    dropped, and the ring each belongs to, (K,) (a ring's segments are consecutive, in ring order)."""
    segs, ring_of = [], []
    # oriented (exterior counter-clockwise, holes clockwise): the part is on every segment's left
    for r, ring in enumerate(shapely.get_rings(shapely.get_parts(shapely.orient_polygons(geom)))):
        p = shapely.get_coordinates(ring)
        seg = np.stack([p[:-1], p[1:]], axis=1)
        seg = seg[np.any(seg[:, 0] != seg[:, 1], axis=1)]
        segs.append(seg)
        ring_of.append(np.full(len(seg), r, dtype=np.intp))
    if not segs:
        return np.empty((0, 2, 2)), np.empty(0, dtype=np.intp)
    return np.concatenate(segs), np.concatenate(ring_of)


def load_too_part(path: str | os.PathLike, threshold: float = 0.5) -> Part:
    """A TOO result as a prismatic part: its outline extruded to its thickness.

    The mesh is made with trimesh (fast, exact for a prism); STEP export goes
    through :func:`part_to_build123d`, which extrudes the same outline with
    build123d.
    """
    import trimesh

    too = read_too(path)
    outline = too_outline(too, threshold=threshold, source=path)
    meshes = [trimesh.creation.extrude_polygon(p, too.thickness) for p in iter_polygons(outline)]
    mesh = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
    return Part(source=str(path), kind="too", mesh=mesh, outline=outline, too=too)


def part_to_build123d(part: Part):
    """The part as a build123d solid (for STEP export).

    TOO and other prismatic parts are extruded from their exact outline; mesh
    parts are converted face by face (exact for the triangles they are).
    """
    import build123d as bd

    if part.outline is not None:
        thickness = part.height
        z0 = float(part.bounds[0, 2])
        solids = []
        for poly in iter_polygons(part.outline):
            def wire(ring):
                pts = [(float(x), float(y), z0) for x, y in list(ring.coords)[:-1]]
                return bd.Wire(bd.Polyline(*pts, close=True).edges())

            face = bd.Face(wire(poly.exterior), [wire(r) for r in poly.interiors])
            solids.append(bd.extrude(face, amount=thickness))
        result = solids[0]
        for s in solids[1:]:
            result = result + s
        return result
    return _mesh_to_build123d(part.mesh)


def _mesh_to_build123d(mesh):
    import build123d as bd

    faces = []
    for tri in mesh.faces:
        pts = [tuple(map(float, mesh.vertices[i])) for i in tri]
        faces.append(bd.Face(bd.Wire(bd.Polyline(*pts, close=True).edges())))
    shell = bd.Shell(faces)
    return bd.Solid(shell)


def export_part(part: Part, out: str | os.PathLike) -> Path:
    """Write ``part`` as STEP or STL (by the extension of ``out``), atomically.

    Raises:
        InputError: unknown output extension, or ``out`` is the input file.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".step", ".stp", ".stl"):
        raise InputError(out, "export writes .step, .stp or .stl")
    if out.resolve() == Path(part.source).resolve():
        raise InputError(out, "refusing to overwrite the input file")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}{suffix}")
    try:
        if suffix == ".stl":
            part.mesh.export(str(tmp), file_type="stl")
        else:
            import build123d as bd

            solid = part_to_build123d(part)
            # A pinned header timestamp keeps the file byte-identical between runs.
            if not bd.export_step(solid, str(tmp), timestamp=STEP_TIMESTAMP):
                raise InputError(out, "build123d could not write the STEP file")
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return out
