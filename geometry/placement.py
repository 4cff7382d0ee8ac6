"""Orientation of a part on the bed before slicing: ``--rotate X,Y,Z`` and ``--orient flat``.

- ``--orient flat`` turns the part so its largest planar face (trimesh facets: coplanar adjacent
  triangles, summed area) faces −Z, i.e. lies on the bed.
- ``--rotate X,Y,Z`` then turns it by X degrees about the x axis, then Y about y, then Z about z
  (extrinsic, right-handed: positive is counter-clockwise looking down the axis), about the centre of
  its bounding box.
- Either way the part then rests on z = 0 with its XY bounding-box centre where it was, so
  ``machine.placement = "offset"`` keeps meaning part coordinates.

Meshes and STEP solids (tessellated on loading, :mod:`geometry.parts`) turn alike. A TOO ``.npz``
part is a 2D grid extruded: it turns about Z only, by multiples of 90° (the grid, its density and its
fiber angles turn exactly with it); anything else is refused. A ``--field`` file is read in the turned
part's frame, the frame that is sliced.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from geometry.errors import InputError

ORIENTS = ("flat",)


def parse_rotate(text: str | None) -> tuple[float, float, float] | None:
    """``"X,Y,Z"`` degrees as three floats; None for None. Raises InputError (option ``--rotate``)."""
    if text is None:
        return None
    parts = [p.strip() for p in str(text).split(",")]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise InputError("--rotate", f"expected three angles in degrees X,Y,Z (e.g. 90,0,0), not {text!r}")
    return vals  # type: ignore[return-value]


def rotation_matrix(angles_deg: tuple[float, float, float]) -> np.ndarray:
    """(3, 3) matrix turning by X° about x, then Y° about y, then Z° about z: Rz @ Ry @ Rx."""
    ax, ay, az = (math.radians(a) for a in angles_deg)
    cx, sx, cy, sy, cz, sz = math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay), math.cos(az), math.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def flat_rotation(mesh) -> np.ndarray:
    """(3, 3) rotation putting the mesh's largest planar face (trimesh facet, or triangle when it has no
    facets) normal to −Z."""
    import trimesh

    if len(mesh.facets):
        k = int(np.argmax(mesh.facets_area))
        normal, area = np.asarray(mesh.facets_normal[k]), float(mesh.facets_area[k])
        tri = int(np.argmax(mesh.area_faces))
        if float(mesh.area_faces[tri]) > area:  # a lone big triangle beats every facet
            normal = np.asarray(mesh.face_normals[tri])
    else:
        normal = np.asarray(mesh.face_normals[int(np.argmax(mesh.area_faces))])
    return np.asarray(trimesh.geometry.align_vectors(normal, [0.0, 0.0, -1.0]))[:3, :3]


def orient_part(part, rotate: tuple[float, float, float] | None = None, orient: str | None = None):
    """A copy of ``part`` turned by ``orient`` then ``rotate`` and rested on z = 0 (module docstring).

    Returns ``part`` itself when neither is given. Raises InputError naming the part for a TOO part
    turned other than about Z by a multiple of 90°, or an unknown ``orient``.
    """
    if rotate is None and orient is None:
        return part
    if orient is not None and orient not in ORIENTS:
        raise InputError("--orient", f"expected one of {', '.join(ORIENTS)}, not {orient!r}")
    if part.kind == "too":
        return _turn_too(part, rotate, orient)
    mesh = part.mesh.copy()
    centre, rot, shift = _mesh_turn(mesh, rotate, orient)
    mesh.vertices = (np.asarray(mesh.vertices) - centre) @ rot.T + shift
    return dataclasses.replace(part, mesh=mesh)


def _mesh_turn(mesh, rotate, orient) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, rotation, shift) that :func:`orient_part` applies to a mesh's vertices v, mm:
    (v - centre) @ rotation.T + shift."""
    b = mesh.bounds
    centre = 0.5 * (b[0] + b[1])
    rot = np.eye(3)
    if orient == "flat":
        rot = flat_rotation(mesh)
    if rotate is not None:
        rot = rotation_matrix(rotate) @ rot
    v = (np.asarray(mesh.vertices) - centre) @ rot.T
    lo, hi = v.min(axis=0), v.max(axis=0)
    shift = np.array([centre[0] - 0.5 * (lo[0] + hi[0]), centre[1] - 0.5 * (lo[1] + hi[1]), -lo[2]])
    return centre, rot, shift


def place_like(other, part, rotate: tuple[float, float, float] | None = None, orient: str | None = None):
    """A copy of the volume ``other`` (a mesh or STEP :class:`~geometry.parts.Part`, in ``part``'s file
    coordinates, e.g. a ``--fiber-region`` modifier) moved exactly as :func:`orient_part` moves ``part``
    (the unturned part), so it stays where it was on the part. ``other`` itself when neither is given."""
    if rotate is None and orient is None:
        return other
    verts = np.asarray(other.mesh.vertices, dtype=float)
    if part.kind == "too":  # turned about its grid centre by quarter turns (orient_part checked the angle)
        k = int(round(rotate[2] / 90.0)) % 4
        c = np.array([0.5 * (part.too.x[0] + part.too.x[-1]), 0.5 * (part.too.y[0] + part.too.y[-1]), 0.0])
        quarter = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])
        rot, centre, shift = np.linalg.matrix_power(quarter, k), c, c
    else:
        centre, rot, shift = _mesh_turn(part.mesh, rotate, orient)
    mesh = other.mesh.copy()
    mesh.vertices = (verts - centre) @ rot.T + shift
    return dataclasses.replace(other, mesh=mesh)


def _turn_too(part, rotate, orient):
    import shapely.affinity
    import trimesh

    from geometry.parts import TooResult, iter_polygons

    if orient is not None:
        raise InputError(part.source, "a TOO part is 2D: it lies flat already (--orient does not apply)")
    ax, ay, az = rotate
    if ax % 360 or ay % 360:
        raise InputError(part.source, f"a TOO part is 2D: it turns about Z only, not X {ax:g}°, Y {ay:g}°")
    if az % 90:
        raise InputError(part.source, f"a TOO part turns about Z by multiples of 90° only (its grid), not {az:g}°")
    k = int(round(az / 90.0)) % 4
    if k == 0:
        return part
    too = part.too
    x, y, dens, theta = too.x, too.y, too.density, too.theta
    for _ in range(k):  # 90° counter-clockwise: (x, y) -> (-y, x); rot90(m, -1)[a, b] = m[ny-1-b, a]
        x, y = -y[::-1], x
        dens, theta = np.rot90(dens, -1), np.rot90(theta, -1) + math.pi / 2
    theta = np.mod(theta, math.pi)
    # rest the grid where the part was: same XY bounding-box centre
    old_c = np.array([0.5 * (too.x[0] + too.x[-1]), 0.5 * (too.y[0] + too.y[-1])])
    new_c = np.array([0.5 * (x[0] + x[-1]), 0.5 * (y[0] + y[-1])])
    dx, dy = old_c - new_c
    x, y = x + dx, y + dy
    turned = TooResult(x=np.ascontiguousarray(x), y=np.ascontiguousarray(y), density=np.ascontiguousarray(dens),
                       theta=np.ascontiguousarray(theta), thickness=too.thickness)
    # the outline turns about the grid centre exactly as the grid did
    outline = shapely.affinity.rotate(part.outline, 90.0 * k, origin=(old_c[0], old_c[1]))
    meshes = [trimesh.creation.extrude_polygon(p, too.thickness) for p in iter_polygons(outline)]
    mesh = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
    return dataclasses.replace(part, mesh=mesh, outline=outline, too=turned)
