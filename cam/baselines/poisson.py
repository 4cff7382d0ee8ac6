"""Analytic integration (the paper's ref. [20]) as a baseline toolpath planner.

Roads are isocontours of a scalar φ whose gradient is as close as possible to the unit normal n of
the orientation field: φ minimises ∫ |∇φ − n|² over the slice, whose optimality condition is the
Poisson equation Δφ = div n with the natural (Neumann) condition ∂φ/∂ν = n·ν on the boundary.
Where n is a gradient (a curl-free field such as a uniform or a concentric one) |∇φ| = 1 and the
contours at φ = w/2, 3w/2, … are parallel roads exactly w apart. Where it is not (TOO fields in
general), φ is the closest gradient field and its contours lose alignment and spacing — the
behaviour the paper reports (f = 0.7569 on its MBB beam).

Discretisation: a regular grid of spacing h = ``grid_factor × w`` over the slice's bounds; nodes
within h of the slice are unknowns; each grid edge between two unknowns contributes the residual
(φ_j − φ_i)/h − ½(n_i + n_j)·e, e the edge's unit vector. The normal equations (the 5-point
Laplacian with Neumann boundaries) are solved with a sparse direct solver; a 1e-9/h² diagonal term
fixes each connected part's free constant.

Sign ambiguity: a road direction θ is an axis (θ and θ + π are the same road), so n = (−sin θ,
cos θ) is defined only up to sign, while the Poisson equation needs a vector field. Taking θ in
[−π/2, π/2) as given would flip n wherever the field passes through vertical. Instead the normals
are *combed*: on the grid graph a minimum spanning tree with edge weight 1 − |n_i·n_j| is grown
(most parallel neighbours first) and each node's sign is chosen to agree with its parent in the
tree, so the orientation follows the field smoothly and any unavoidable flip (a field that cannot
be oriented, e.g. around a half-index singularity) is pushed onto the edges where neighbouring
directions are closest to perpendicular. Grid edges whose combed normals still point in opposite
directions (n_i·n_j < 0: the branch cut) are left out of the least squares, so φ is not asked to
follow a normal that flips under it. Each part then has its φ shifted so that its minimum inside
the slice is 0; contours are drawn at w/2 + k w.

All lengths mm, angles radians.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import shapely
from scipy.ndimage import label
from scipy.sparse.csgraph import breadth_first_tree, connected_components, minimum_spanning_tree
from scipy.sparse.linalg import spsolve
from skimage.measure import find_contours

from cam.strands import Strand

__all__ = ["PoissonOptions", "PoissonSolution", "solve_poisson", "comb_normals", "plan_poisson"]


@dataclass(frozen=True)
class PoissonOptions:
    """Settings of :func:`plan_poisson` (factors are multiples of the road width w).

    Attributes:
        grid_factor: grid spacing h = this × w. Contour points are linear interpolations between
            grid nodes, so h also bounds how finely a road can follow the field.
        min_length_factor: contour pieces (after clipping) shorter than this × w are dropped.
        comb: orient the normals by the spanning-tree combing of the module doc; False takes
            n = (−sin θ, cos θ) with θ in [−π/2, π/2) as it comes (for comparison).
        max_nodes: the grid spacing grows beyond grid_factor × w until the slice's bounding box
            holds at most this many nodes: the direct sparse solve and one contour pass per level
            grow with the node count (a 311 × 222 mm slice at 0.225 mm is 1.4 M nodes, a plan that
            ran past 5 minutes, issue #18); trades how finely large slices' roads follow the field
            for a bounded time (the MBB half-beam's slices stay under it, so their roads do not move).
        max_level_factor: at most this × (bounding-box diagonal / w) contour levels: with |∇φ| ≈ 1 φ
            spans at most about the diagonal, so more levels only come of a bad solve (cut edges) and
            would each cost a contour pass.
    """

    grid_factor: float = 0.25
    min_length_factor: float = 2.0
    comb: bool = True
    max_nodes: int = 250_000
    max_level_factor: float = 2.0

    def __post_init__(self) -> None:
        if not self.grid_factor > 0:
            raise ValueError(f"grid_factor must be > 0, not {self.grid_factor}")
        if self.min_length_factor < 0:
            raise ValueError(f"min_length_factor must be >= 0, not {self.min_length_factor}")
        if self.max_nodes < 4 or not self.max_level_factor > 0:
            raise ValueError("max_nodes must be >= 4 and max_level_factor > 0")


@dataclass
class PoissonSolution:
    """φ on the grid of :func:`solve_poisson`.

    Attributes:
        x: (nx,) node x, mm. y: (ny,) node y, mm.
        phi: (ny, nx) φ in mm (row = y), NaN at nodes that are not unknowns.
        active: (ny, nx) bool, the unknowns (nodes within h of the slice).
        normals: (ny, nx, 2) the combed unit normals used (zero where not active).
        residual: RMS of |∇φ − n| over the edges used, dimensionless (0 for a gradient field).
        cut_edges: grid edges left out because the combed normals disagree across them.
    """

    x: np.ndarray
    y: np.ndarray
    phi: np.ndarray
    active: np.ndarray
    normals: np.ndarray
    residual: float
    cut_edges: int


def _grid_edges(active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges between active 4-neighbours as flat node indices (i, j) and axis (0 = x, 1 = y)."""
    ny, nx = active.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    hx = active[:, :-1] & active[:, 1:]
    vy = active[:-1, :] & active[1:, :]
    i = np.concatenate([idx[:, :-1][hx], idx[:-1, :][vy]])
    j = np.concatenate([idx[:, 1:][hx], idx[1:, :][vy]])
    axis = np.concatenate([np.zeros(hx.sum(), dtype=int), np.ones(vy.sum(), dtype=int)])
    return i, j, axis


def comb_normals(normals: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Signs (±1 per node) that make axis normals agree along a smoothest-first spanning forest.

    Args:
        normals: (N, 2) unit vectors, each defined only up to sign.
        i, j: (E,) node indices of the graph's edges.

    Returns:
        (N,) array of ±1: ``normals * signs[:, None]`` is the combed field. In each connected
        component the node of lowest index keeps its sign (deterministic).
    """
    n = len(normals)
    signs = np.ones(n)
    if len(i) == 0:
        return signs
    dot = np.einsum("ij,ij->i", normals[i], normals[j])
    # Neighbours on opposite sides of a point singularity (the centre of concentric circles) are
    # parallel as axes while their true orientations are opposite, so |n_i·n_j| alone would happily
    # comb straight across it. Each node's roughness — the largest change of the doubled angle,
    # |Δ(cos 2θ, sin 2θ)| = 2|sin Δθ|, to any neighbour — is large there, and adding it to the
    # weights makes the tree reach such nodes last, from one side.
    turn = 2.0 * np.sqrt(np.clip(1.0 - dot**2, 0.0, None))
    rough = np.zeros(n)
    np.maximum.at(rough, i, turn)
    np.maximum.at(rough, j, turn)
    # csgraph treats a zero weight as "no edge": keep weights strictly positive.
    weight = 1.0 - np.abs(dot) + 0.5 * (rough[i] + rough[j]) + 1e-9
    graph = sp.coo_matrix((weight, (i, j)), shape=(n, n)).tocsr()
    forest = minimum_spanning_tree(graph)
    forest = forest + forest.T
    ncomp, comp = connected_components(forest, directed=False)
    parent = np.arange(n)
    # The lowest node of each component is its root (np.unique returns first occurrences).
    _, roots = np.unique(comp, return_index=True)
    for r in roots:
        tree = breadth_first_tree(forest, int(r), directed=False).tocoo()
        parent[tree.col] = tree.row
    # Sign of each tree edge (parent -> child), then products to the root by pointer jumping.
    edge_sign = np.sign(np.einsum("ij,ij->i", normals, normals[parent]))
    edge_sign[edge_sign == 0] = 1.0
    edge_sign[parent == np.arange(n)] = 1.0
    s, p = edge_sign.copy(), parent.copy()
    for _ in range(max(1, math.ceil(math.log2(n + 1)))):
        s = s * s[p]
        p = p[p]
    return s


def solve_poisson(polygon, field, spacing: float, comb: bool = True) -> PoissonSolution:
    """φ minimising Σ over grid edges of ((φ_j − φ_i)/h − ½(n_i + n_j)·e)² (see module doc).

    Args:
        polygon: the slice, shapely Polygon/MultiPolygon, mm.
        field: has ``theta(xy (N, 2)) -> (N,)`` radians (:class:`geometry.field.OrientationField`).
        spacing: grid spacing h, mm.
        comb: orient the normals by :func:`comb_normals` (module doc) before solving.

    Returns:
        :class:`PoissonSolution`; φ is in mm (|∇φ| ≈ 1).
    """
    if not spacing > 0:
        raise ValueError(f"grid spacing must be > 0 mm, not {spacing}")
    h = float(spacing)
    x0, y0, x1, y1 = polygon.bounds
    gx = np.arange(x0 - h, x1 + 1.5 * h, h)
    gy = np.arange(y0 - h, y1 + 1.5 * h, h)
    X, Y = np.meshgrid(gx, gy)
    near = polygon.buffer(h)
    shapely.prepare(near)
    active = shapely.contains_xy(near, X, Y)
    nodes = np.column_stack([X[active], Y[active]])
    theta = np.asarray(field.theta(nodes), dtype=float)
    normals = np.column_stack([-np.sin(theta), np.cos(theta)])

    ny, nx = active.shape
    full_to_active = np.full(ny * nx, -1)
    full_to_active[np.flatnonzero(active.ravel())] = np.arange(len(nodes))
    fi, fj, axis = _grid_edges(active)
    i, j = full_to_active[fi], full_to_active[fj]
    if comb:
        normals = normals * comb_normals(normals, i, j)[:, None]
    agree = np.einsum("ij,ij->i", normals[i], normals[j]) >= 0
    cut = int((~agree).sum())
    i, j, axis = i[agree], j[agree], axis[agree]
    target = 0.5 * (normals[i, axis] + normals[j, axis])

    m, n = len(i), len(nodes)
    rows = np.repeat(np.arange(m), 2)
    cols = np.column_stack([i, j]).ravel()
    vals = np.tile([-1.0 / h, 1.0 / h], m)
    D = sp.csr_matrix((vals, (rows, cols)), shape=(m, n))
    A = (D.T @ D + sp.identity(n) * (1e-9 / h**2)).tocsc()
    phi_nodes = spsolve(A, D.T @ target) if n else np.zeros(0)
    residual = float(np.sqrt(np.mean((D @ phi_nodes - target) ** 2))) if m else 0.0

    phi = np.full(active.shape, np.nan)
    phi[active] = phi_nodes
    field_n = np.zeros(active.shape + (2,))
    field_n[active] = normals
    return PoissonSolution(gx, gy, phi, active, field_n, residual, cut)


def grid_spacing(polygon, road_width: float, options: PoissonOptions) -> float:
    """The grid spacing h (mm) :func:`plan_poisson` solves on: ``grid_factor`` × w, grown until the
    slice's grid (its bounds and a node each side, :func:`solve_poisson`) has at most ``max_nodes`` nodes."""
    h = options.grid_factor * road_width
    x0, y0, x1, y1 = polygon.bounds
    for _ in range(8):  # the margin grows with h: a few fixed-point steps settle it
        nodes = (math.floor((x1 - x0 + 2.5 * h) / h) + 1) * (math.floor((y1 - y0 + 2.5 * h) / h) + 1)
        if nodes <= options.max_nodes:
            return h
        h *= math.sqrt(nodes / options.max_nodes) * 1.01
    return h


def plan_poisson(
    polygon,
    field,
    road_width: float,
    options: PoissonOptions | None = None,
    *,
    timings: dict | None = None,
) -> list[Strand]:
    """Roads as isocontours of the Poisson potential φ (module doc), as fiber strands.

    Args:
        polygon: the slice, shapely Polygon/MultiPolygon (holes allowed), mm.
        field: the layer's 2D field with ``theta(xy (N, 2)) -> (N,)`` radians
            (:class:`geometry.field.OrientationField`; call ``for_z`` first for a per-layer field).
        road_width: w, mm: the contour interval of φ (so the road spacing where |∇φ| = 1).
        options: see :class:`PoissonOptions`.
        timings: if given, receives ``solve``, ``contour`` and ``clip`` durations in seconds.

    Returns:
        Strands (kind fiber, ``source="poisson"``), by ascending level, each clipped to the slice and at
        least ``min_length_factor × w`` long; a contour that closes inside the slice is a closed
        strand. Deterministic.
    """
    from cam.baselines import clip_polylines

    if not road_width > 0:
        raise ValueError(f"road width must be > 0 mm, not {road_width}")
    opt = options or PoissonOptions()
    h = grid_spacing(polygon, road_width, opt)
    x0, y0, x1, y1 = polygon.bounds
    t0 = time.perf_counter()
    sol = solve_poisson(polygon, field, h, comb=opt.comb)
    t1 = time.perf_counter()

    # Shift each connected part so its minimum inside the slice is 0: the first road then sits
    # w/2 from where φ is lowest, as a raster's first road sits w/2 from the edge.
    X, Y = np.meshgrid(sol.x, sol.y)
    # Nodes on the boundary count as inside (a hair-thin buffer absorbs rounding).
    inside = shapely.contains_xy(polygon.buffer(1e-6 * h), X, Y) & sol.active
    labels, nparts = label(sol.active)
    phi = sol.phi.copy()
    top = 0.0
    for k in range(1, nparts + 1):
        part = labels == k
        ref = inside & part
        lo = np.nanmin(phi[ref]) if ref.any() else np.nanmin(phi[part])
        phi[part] -= lo
        top = max(top, float(np.nanmax(np.where(ref, phi, np.nan))) if ref.any() else 0.0)
    n_levels = max(0, math.floor(top / road_width + 0.5))
    n_levels = min(n_levels, math.ceil(opt.max_level_factor * math.hypot(x1 - x0, y1 - y0) / road_width))
    levels = road_width * (0.5 + np.arange(n_levels))
    filled = np.where(sol.active, phi, 0.0)
    lines = []
    for level in levels:
        for c in find_contours(filled, level, mask=sol.active):
            lines.append(np.column_stack([sol.x[0] + c[:, 1] * h, sol.y[0] + c[:, 0] * h]))
    t2 = time.perf_counter()
    strands = clip_polylines(lines, polygon, opt.min_length_factor * road_width, "poisson")
    t3 = time.perf_counter()
    if timings is not None:
        timings.update(solve=t1 - t0, contour=t2 - t1, clip=t3 - t2)
    return strands
