""":func:`contour_field`: a field along the slice's contours (each point takes the direction of the
nearest boundary segment, corners rounded). Grid spacing :data:`CONTOUR_SPACING` (mm), at most
:data:`CONTOUR_MAX_NODES` nodes per axis, :data:`CONTOUR_MARGIN_CELLS` spacings of margin: the
``contour_field`` defaults they are.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from geometry.field.orientation import OrientationField
from geometry.parts import boundary_segments


#: ``contour_field`` defaults: grid spacing (mm), the cap on nodes per axis, margin in spacings.
CONTOUR_SPACING = 0.5
CONTOUR_MAX_NODES = 400
CONTOUR_MARGIN_CELLS = 3


def _refine_along_ring(segs: np.ndarray, ring_of: np.ndarray, p: np.ndarray, found: np.ndarray,
                       window: int = 8) -> np.ndarray:
    """The segment nearest each point p (N, 2) mm (exact distance) among the ``window`` segments either side of
    ``found`` (N,) on its own ring: the raster's pixel error moves the found segment a little along the wall,
    which on a small hole turns the tangent by pixel/radius. Ties go to the lower index."""
    starts = np.searchsorted(ring_of, ring_of, side="left")
    lengths = np.searchsorted(ring_of, ring_of, side="right") - starts
    steps = np.arange(-window, window + 1)
    local = found - starts[found]
    cand = starts[found][:, None] + np.mod(local[:, None] + steps, lengths[found][:, None])
    a, d = segs[cand, 0], segs[cand, 1] - segs[cand, 0]
    rel = p[:, None, :] - a
    u = np.clip(np.einsum("nkj,nkj->nk", rel, d) / np.einsum("nkj,nkj->nk", d, d), 0.0, 1.0)
    off = rel - u[..., None] * d
    dist2 = np.einsum("nkj,nkj->nk", off, off)
    best = np.lexsort((cand, dist2), axis=-1)[:, 0]
    return cand[np.arange(len(p)), best]


def _nearest_segment_grid(segs: np.ndarray, gx: np.ndarray, gy: np.ndarray, sub: int = 2) -> np.ndarray:
    """Index of the boundary segment (K, 2, 2) nearest each node of the even grid gx (nx,), gy (ny,) mm.

    The boundary, sampled every quarter pixel, is rasterised on a grid ``sub`` times finer than the
    nodes (a pixel keeps the lowest segment index that falls in it) and a Euclidean distance transform
    gives every node its nearest boundary pixel, hence its segment. The pixel found is within about
    0.85 pixel (0.43 node spacing for sub = 2) of the true nearest boundary point, so only near-ties
    (the medial axis, corners) can go to a runner-up. Linear in the number of pixels: a KD-tree or
    shapely's STRtree nearest search costs seconds on a 400×400 grid, being slow far from the walls.
    Returns (ny, nx) segment indices.
    """
    from scipy.ndimage import distance_transform_edt

    h = (gx[-1] - gx[0]) / (gx.size - 1) / sub
    hy = (gy[-1] - gy[0]) / (gy.size - 1) / sub
    a, b = segs[:, 0], segs[:, 1]
    n = np.maximum(1, np.ceil(np.linalg.norm(b - a, axis=1) / (0.25 * min(h, hy))).astype(np.intp))
    seg_id = np.repeat(np.arange(len(segs)), n + 1)
    starts = np.cumsum(n + 1) - (n + 1)
    t = (np.arange(seg_id.size) - np.repeat(starts, n + 1)) / np.repeat(n, n + 1)
    samples = a[seg_id] + t[:, None] * (b - a)[seg_id]
    shape = ((gy.size - 1) * sub + 1, (gx.size - 1) * sub + 1)
    ix = np.clip(np.rint((samples[:, 0] - gx[0]) / h).astype(np.intp), 0, shape[1] - 1)
    iy = np.clip(np.rint((samples[:, 1] - gy[0]) / hy).astype(np.intp), 0, shape[0] - 1)
    label = np.full(shape, len(segs), dtype=np.intp)
    np.minimum.at(label, (iy, ix), seg_id)
    iy_near, ix_near = distance_transform_edt(label == len(segs), sampling=(hy, h), return_distances=False,
                                              return_indices=True)
    return label[iy_near[::sub, ::sub], ix_near[::sub, ::sub]]


def _round_corners(theta: np.ndarray, c: np.ndarray, s: np.ndarray, sigma: float):
    """Blend a corner turn into the doubled components (c, s) of the oriented tangent angles ``theta`` (grid).

    The oriented tangents (the part on their left) of the two sides of a convex corner are perpendicular
    vectors, which a Gaussian blur of width ``sigma`` (nodes) averages into a turn of about that radius;
    as axes (doubled angle) they are opposite and would cancel instead. Across a strip the two walls'
    tangents are antiparallel and cancel in the blur, so the blurred direction is weighted by twice its
    length, at most 1 (1 along a wall and at a corner, where two perpendicular unit vectors average to
    length 0.71; 0 on a strip's midline) against the unblurred field, which is right there.
    """
    from scipy.ndimage import gaussian_filter

    vx = gaussian_filter(np.cos(theta), sigma, mode="nearest")
    vy = gaussian_filter(np.sin(theta), sigma, mode="nearest")
    m = np.hypot(vx, vy)
    with np.errstate(invalid="ignore", divide="ignore"):
        bc = np.where(m > 0, (vx * vx - vy * vy) / m**2, 0.0)
        bs = np.where(m > 0, 2 * vx * vy / m**2, 0.0)
    w = np.clip(2.0 * m, 0.0, 1.0)
    c2, s2 = w * bc + (1 - w) * c, w * bs + (1 - w) * s
    n = np.hypot(c2, s2)
    ok = n > 1e-12
    return np.where(ok, c2 / np.where(ok, n, 1.0), c), np.where(ok, s2 / np.where(ok, n, 1.0), s)


def contour_field(polygon: shapely.Geometry, spacing: float | None = None,
                  margin: float | None = None, corner_radius: float = 0.0) -> OrientationField:
    """Contour-parallel field of a slice: at every grid node, the direction of the nearest boundary.

    ``polygon`` is a shapely Polygon or MultiPolygon (mm, holes allowed). Each node of a regular
    grid takes the tangent angle (radians, in [-π/2, π/2)) of the boundary segment (of the
    exterior or of any hole ring) nearest to it, so roads fitted to the field follow the walls,
    as commercial continuous-fiber slicers lay fiber by default. The nearest ring and place on
    it come from a Euclidean distance transform of the boundary rasterised at half the node
    spacing (right to about 0.43 spacing in distance, which matters only at near-ties between
    rings or distant sides); the segment is then the exactly nearest of the 8 either side
    along that ring. Ties go to the lowest index (ring order, then vertex order), so the field
    is deterministic.

    Grid: over the polygon's bounds grown by ``margin`` mm on every side (default
    ``CONTOUR_MARGIN_CELLS`` = 3 spacings), node spacing ``spacing`` mm; the default is
    ``max(0.5, L / (400 - 1 - 2·3))`` mm with L the larger side of the bounds, which keeps the
    grid at most ``CONTOUR_MAX_NODES`` = 400 nodes per axis (a given spacing is used as is).
    The data region (``region``, ``overlaps``) is the polygon buffered by one spacing.

    ``corner_radius`` (mm, default 0 = off) rounds convex corners: the oriented wall tangents are
    blurred with a Gaussian of that width, so the field turns round a corner over about that
    radius instead of switching across its bisector; give the fiber's minimum turning radius so
    streamlines of the field stay printable. It also bends the field near the ends of a strip
    a little (within about two radii of a short end).

    Where two sides are equally near (the medial axis) the nearest-segment direction jumps.
    Without ``corner_radius``:
    Between parallel sides (a strip, the two sides of a web) that is no jump at all, since θ
    agrees modulo π and the doubled-angle interpolation sees one value. At a corner the
    direction switches from one side's to the other's across the corner's bisector within one
    grid cell; there the interpolated (c, s) = (cos 2θ, sin 2θ) shrinks (to 0 for a 90° corner),
    which the fitter reads as low confidence, and θ changes sharply rather than turning
    round the corner. Outside a convex corner (in the margin) every node is nearest the shared
    vertex, whose two segments tie: the lower-index one is used.

    Raises:
        ValueError: an empty polygon, or a spacing or margin that is not positive / negative.
    """
    if polygon is None or polygon.is_empty:
        raise ValueError("contour_field needs a non-empty polygon")
    segs, ring_of = boundary_segments(polygon)
    if not len(segs):
        raise ValueError("contour_field: the polygon has no boundary segment")
    xmin, ymin, xmax, ymax = (float(b) for b in polygon.bounds)
    if spacing is None:
        span = max(xmax - xmin, ymax - ymin)
        spacing = max(CONTOUR_SPACING, span / (CONTOUR_MAX_NODES - 1 - 2 * CONTOUR_MARGIN_CELLS))
    if not spacing > 0:
        raise ValueError(f"contour_field spacing must be positive, got {spacing}")
    margin = CONTOUR_MARGIN_CELLS * spacing if margin is None else float(margin)
    if not margin >= 0:
        raise ValueError(f"contour_field margin must be >= 0, got {margin}")
    x0, x1, y0, y1 = xmin - margin, xmax + margin, ymin - margin, ymax + margin
    gx = np.linspace(x0, x1, max(2, math.ceil((x1 - x0) / spacing - 1e-9) + 1))
    gy = np.linspace(y0, y1, max(2, math.ceil((y1 - y0) / spacing - 1e-9) + 1))
    X, Y = np.meshgrid(gx, gy)
    nodes = np.column_stack([X.ravel(), Y.ravel()])
    nearest = _refine_along_ring(segs, ring_of, nodes, _nearest_segment_grid(segs, gx, gy).ravel())
    d = segs[nearest, 1] - segs[nearest, 0]
    theta = np.arctan2(d[:, 1], d[:, 0]).reshape(X.shape)
    c, s = np.cos(2 * theta), np.sin(2 * theta)
    if corner_radius > 0:
        c, s = _round_corners(theta, c, s, corner_radius / spacing)
    region = polygon.buffer(spacing)
    return OrientationField(gx, gy, c, s, region=region)
