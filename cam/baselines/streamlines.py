"""Evenly spaced streamlines (Jobard–Lefer) as a baseline toolpath planner.

The streamlines come from the ``evenlyspacedstreamlines`` package (PyPI), which traces an axis
field (defined modulo π, as road directions are) on a triangulated surface and keeps neighbouring
streamlines between ``radius`` and ``2 radius`` apart. The slice is triangulated here with a jittered
triangular lattice (spacing ``mesh_factor × w``) plus its boundary densified to half that spacing,
Delaunay-triangulated and restricted to the slice; each triangle gets the field direction at its
centroid.

Spacing: the package's guarantee is a band, not a value. In a uniform field on a rectangle
(w = 1 mm, lattice 0.5 w, four angles × three seeds) ``radius = 0.9 w`` gave a mean distance between
neighbouring streamlines of 1.03 w (0.97–1.07 w; the smallest 0.9 w) and slice area / road length
1.01 w, so that is the default: the same material per area as roads at spacing w, with neighbours
never closer than 0.9 w (at most 10 % overlap between two roads).

All lengths mm, angles radians.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import shapely
from evenlyspacedstreamlines import evenly_spaced_streamlines
from scipy.spatial import Delaunay

from cam.strands import Strand

__all__ = ["StreamlineOptions", "plan_streamlines", "triangulate_polygon"]

#: Triangles smaller than this × size² are left out of the mesh: Delaunay makes zero-area slivers of
#: collinear boundary nodes (a slice's straight edges densified), which the streamline package rejects
#: ("At least one triangle of the mesh has an area of zero", issue #18; it refuses exactly zero only).
#: 1e-12 of a lattice cell is rounding noise: larger slivers are kept, as the package takes them, so
#: meshes that had none are unchanged.
MIN_TRIANGLE_AREA = 1e-12


@dataclass(frozen=True)
class StreamlineOptions:
    """Settings of :func:`plan_streamlines` (factors are multiples of the road width w).

    Attributes:
        radius_factor: the package's separation ``radius`` = this × w; neighbours end up between
            radius and 2 radius apart (mean ≈ 1.15 radius, see the module doc).
        mesh_factor: lattice spacing of the triangulation = this × w. Finer meshes trace more
            accurately but the package's run time grows about linearly with the triangle count.
        min_length_factor: streamlines (after clipping) shorter than this × w are dropped.
        seed_points: candidate seeds tried per streamline; the package keeps the longest.
        max_angle: degrees; a streamline stops where consecutive segments turn more than this.
        singularity_mask_radius: streamlines keep this × radius away from field singularities.
        seed: seeds the lattice jitter and the package's random number generator.
    """

    radius_factor: float = 0.9
    mesh_factor: float = 0.5
    min_length_factor: float = 2.0
    seed_points: int = 32
    max_angle: float = 90.0
    singularity_mask_radius: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("radius_factor", "mesh_factor", "max_angle"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, not {getattr(self, name)}")
        if self.min_length_factor < 0 or self.singularity_mask_radius < 0:
            raise ValueError("min_length_factor and singularity_mask_radius must be >= 0")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, not {self.seed}")
        if self.seed_points < 1:
            raise ValueError(f"seed_points must be >= 1, not {self.seed_points}")


def _polygons(polygon) -> list[shapely.Polygon]:
    return [g for g in shapely.get_parts(polygon) if g.geom_type == "Polygon" and g.area > 0]


def triangulate_polygon(polygon, size: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A triangle mesh of a slice with edges of about ``size`` mm.

    Interior nodes are a triangular lattice (spacing ``size``, rotated by 0.3 rad and jittered by up
    to 0.1 size with a seeded generator, so that no mesh edge is exactly parallel to an axis-aligned
    field — the package would have to perturb the field there) at least size/2 inside the boundary;
    boundary nodes are the boundary densified to size/2. Each polygon part is Delaunay-triangulated
    on its own and a triangle is kept when its centroid and its edge midpoints lie in the part.

    Args:
        polygon: shapely Polygon/MultiPolygon (holes allowed), mm.
        size: lattice spacing, mm.
        seed: seed of the jitter.

    Returns:
        ``(vertices (V, 2) mm, triangles (T, 3) int)``, counter-clockwise triangles.
    """
    if not size > 0:
        raise ValueError(f"mesh size must be > 0 mm, not {size}")
    rng = np.random.default_rng(seed)
    verts, tris, base = [], [], 0
    c, s = math.cos(0.3), math.sin(0.3)
    rot = np.array([[c, s], [-s, c]])
    for part in _polygons(polygon):
        boundary = shapely.get_coordinates(shapely.segmentize(part.boundary, 0.5 * size))
        x0, y0, x1, y1 = part.bounds
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        half = 0.5 * math.hypot(x1 - x0, y1 - y0) + size
        gx = np.arange(-half, half + size, size)
        gy = np.arange(-half, half + size, size * math.sqrt(3) / 2)
        X, Y = np.meshgrid(gx, gy)
        X = X + (np.arange(len(gy))[:, None] % 2) * (size / 2)
        lattice = np.column_stack([X.ravel(), Y.ravel()]) @ rot + centre
        lattice += rng.uniform(-0.1 * size, 0.1 * size, lattice.shape)
        core = part.buffer(-0.5 * size)
        lattice = lattice[shapely.contains_xy(core, lattice[:, 0], lattice[:, 1])] if not core.is_empty \
            else np.zeros((0, 2))
        # Rounding merges the repeated ring closures and any lattice node on the boundary.
        pts = np.unique(np.round(np.vstack([boundary, lattice]), 9), axis=0)
        if len(pts) < 3:
            continue
        simplices = Delaunay(pts).simplices
        corners = pts[simplices]  # (T, 3, 2)
        probes = np.concatenate([corners.mean(axis=1, keepdims=True),
                                 0.5 * (corners + np.roll(corners, -1, axis=1))], axis=1)
        # Edge midpoints on the boundary sit on it to rounding: test against a hair-thin buffer.
        loose = part.buffer(1e-6 * size)
        shapely.prepare(loose)
        inside = shapely.contains_xy(loose, probes[..., 0].ravel(), probes[..., 1].ravel())
        simplices = simplices[inside.reshape(len(simplices), 4).all(axis=1)]
        a, b, cc = (pts[simplices[:, k]] for k in range(3))
        cross = (b - a)[:, 0] * (cc - a)[:, 1] - (b - a)[:, 1] * (cc - a)[:, 0]
        cw = cross < 0
        simplices[cw] = simplices[cw][:, ::-1]
        simplices = simplices[np.abs(cross) > 2.0 * MIN_TRIANGLE_AREA * size * size]
        verts.append(pts)
        tris.append(simplices + base)
        base += len(pts)
    if not verts:
        return np.zeros((0, 2)), np.zeros((0, 3), dtype=int)
    return np.vstack(verts), np.vstack(tris)


def plan_streamlines(
    polygon,
    field,
    road_width: float,
    options: StreamlineOptions | None = None,
    *,
    timings: dict | None = None,
) -> list[Strand]:
    """Evenly spaced streamlines of a field in one slice, as fiber strands.

    Args:
        polygon: the slice, shapely Polygon/MultiPolygon (holes allowed), mm.
        field: the layer's 2D field, with ``direction(xy (N, 2)) -> (N, 2)`` unit vectors
            (:class:`geometry.field.OrientationField`; call ``for_z`` first for a per-layer field).
        road_width: w, mm; the target mean spacing of neighbouring streamlines.
        options: see :class:`StreamlineOptions`.
        timings: if given, receives ``mesh``, ``trace`` and ``clip`` durations in seconds.

    Returns:
        Strands (kind fiber, open, ``source="streamlines"``) in the package's order of generation
        (longest candidates first), each clipped to the slice and at least
        ``min_length_factor × w`` long. Same inputs and options give the same strands.
    """
    from cam.baselines import clip_polylines

    if not road_width > 0:
        raise ValueError(f"road width must be > 0 mm, not {road_width}")
    opt = options or StreamlineOptions()
    t0 = time.perf_counter()
    verts, tris = triangulate_polygon(polygon, opt.mesh_factor * road_width, opt.seed)
    t1 = time.perf_counter()
    lines: list[np.ndarray] = []
    if len(tris):
        direction = np.asarray(field.direction(verts[tris].mean(axis=1)), dtype=float)
        v3 = np.column_stack([verts, np.zeros(len(verts))])
        o3 = np.column_stack([direction, np.zeros(len(direction))])
        # Threads would make the result depend on scheduling; one thread keeps it reproducible. The
        # package takes random_seed=0 to mean "seed from the clock", hence the + 1.
        traced, _, _ = evenly_spaced_streamlines(
            v3, tris, o3, opt.radius_factor * road_width,
            seed_points=opt.seed_points, max_angle=opt.max_angle,
            singularity_mask_radius=opt.singularity_mask_radius,
            random_seed=opt.seed + 1, parallel=False, num_threads=1,
        )
        lines = [np.asarray(p)[:, :2] for p in traced if len(p) > 1]
    t2 = time.perf_counter()
    strands = clip_polylines(lines, polygon, opt.min_length_factor * road_width, "streamlines")
    t3 = time.perf_counter()
    if timings is not None:
        timings.update(mesh=t1 - t0, trace=t2 - t1, clip=t3 - t2)
    return strands
