"""Orientation fields: the prescribed road direction at every point of a layer.

A field is stored as a regular (possibly non-uniformly spaced) grid of the
doubled-angle components ``(c, s) = (cos 2θ, sin 2θ)``. Road directions are
axes, not vectors (θ and θ + π print the same road), and the doubled angle is
the representation in which that symmetry disappears: interpolating ``c`` and
``s`` makes 89.5° and −89.5° average to 90°, where averaging θ itself gives 0°,
the perpendicular.

Evaluation is bilinear on ``(c, s)``, clamped at the grid edges (a point
outside the grid takes the value of the nearest edge point), and
``θ = ½ atan2(s, c)`` in [-π/2, π/2). All coordinates are mm in the part's own
XY frame; all angles are radians, measured counter-clockwise from +x.

Inputs (see ``load_field``):

* ``.npz`` grid: ``x`` (nx,), ``y`` (ny,) cell-centre coordinates in mm,
  ``theta`` (ny, nx) radians (row index = y), optional ``density`` (ny, nx)
  in [0, 1]. Cells with density below the threshold (default 0.5) are filled
  with the value of the nearest cell above it (the paper's Fig. 12a), so the
  field near each member is the member's own.
* ``.csv`` scattered points: a header line naming the columns ``x,y,theta`` or
  ``x,y,sxx,syy,sxy`` (stresses; the major principal direction is used),
  optionally ``z`` (one field per distinct z, picked by ``for_z``) and
  ``density``. The points are resampled onto a regular grid.
"""

from __future__ import annotations

import bisect
import io
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import shapely
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import QhullError, cKDTree

from geometry.errors import InputError
from geometry.parts import boundary_segments

__all__ = [
    "OrientationField",
    "contour_field",
    "load_field",
    "principal_direction",
    "check_overlap",
    "plot_field",
    "wrap_axis_angle",
    "DEFAULT_DENSITY_THRESHOLD",
    "MAX_RESAMPLE_NODES",
]

DEFAULT_DENSITY_THRESHOLD = 0.5

# A scattered data set with one tight cluster would otherwise ask for a grid at
# the cluster's spacing over the whole bounding box.
MAX_RESAMPLE_NODES = 1_000_000

# Per-layer CSV rows are grouped by z rounded to this many decimals (mm), so
# that exported values like 0.30000000000000004 and 0.3 form one layer.
Z_DECIMALS = 6

_Path = str | os.PathLike | None

#: ``contour_field`` defaults: grid spacing (mm), the cap on nodes per axis, margin in spacings.
CONTOUR_SPACING = 0.5
CONTOUR_MAX_NODES = 400
CONTOUR_MARGIN_CELLS = 3


def wrap_axis_angle(theta: np.ndarray | float) -> np.ndarray:
    """Reduce axis angles (radians) modulo π into [-π/2, π/2)."""
    a = np.mod(np.asarray(theta, dtype=float) + np.pi / 2, np.pi) - np.pi / 2
    # np.mod can round a tiny negative argument up to exactly π.
    return np.where(a >= np.pi / 2, a - np.pi, a)


def principal_direction(sxx, syy, sxy) -> np.ndarray:
    """Major principal stress direction, radians in [-π/2, π/2), vectorised.

    The major direction is the eigenvector of the 2×2 stress tensor
    ``[[sxx, sxy], [sxy, syy]]`` whose eigenvalue has the largest magnitude
    (so a strongly compressed direction beats a weakly tensile one). Stresses
    in any consistent unit. When both eigenvalues have equal magnitude (pure
    shear), the tensile one wins; at an isotropic point (equal eigenvalues) the
    direction is undefined and 0 is returned.
    """
    sxx, syy, sxy = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (sxx, syy, sxy)))
    mean = 0.5 * (sxx + syy)
    radius = np.hypot(0.5 * (sxx - syy), sxy)
    # Eigenvector of mean + radius; the other eigenvector is perpendicular.
    theta_max = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    theta = np.where(mean >= 0.0, theta_max, theta_max + np.pi / 2)
    theta = np.where(radius > 0.0, theta, 0.0)
    return wrap_axis_angle(theta)


def _as_points(xy) -> tuple[np.ndarray, tuple[int, ...]]:
    p = np.asarray(xy, dtype=float)
    if p.shape[-1:] != (2,):
        raise ValueError(f"points must have shape (..., 2), got {p.shape}")
    return p.reshape(-1, 2), p.shape[:-1]


def _uniform_step(nodes: np.ndarray) -> float | None:
    """The node spacing if the axis is evenly spaced (to rounding), else None."""
    d = np.diff(nodes)
    h = (nodes[-1] - nodes[0]) / (len(nodes) - 1)
    return float(h) if np.all(np.abs(d - h) <= 1e-9 * h) else None


def _locate(nodes: np.ndarray, step: float | None, p: np.ndarray):
    """Cell index, fraction in the cell and d(fraction)/dp for clamped lookup."""
    pc = np.clip(p, nodes[0], nodes[-1])
    last = len(nodes) - 2
    if step is not None:
        # Evenly spaced axes (the common case) skip the binary search.
        i = np.minimum((pc - nodes[0]) * (1.0 / step), last).astype(np.intp)
    else:
        i = np.clip(np.searchsorted(nodes, pc, side="right") - 1, 0, last)
    h = nodes[i + 1] - nodes[i]
    t = (pc - nodes[i]) / h
    # Beyond the grid the value is held constant, so its derivative is zero.
    inside = (p >= nodes[0]) & (p <= nodes[-1])
    return i, t, np.where(inside, 1.0 / h, 0.0)


#: :meth:`OrientationField.doubled` interpolates at most this many points in plain Python: the streamline
#: tracers of the seeder step one or two points at a time, where numpy's per-call overhead is most of the cost.
SMALL_BATCH = 8


def _locate_small(nodes: list[float], step: float | None, v: float) -> tuple[int, float]:
    """:func:`_locate` for one coordinate in plain floats: the same operations, so the same bits."""
    pc = min(max(v, nodes[0]), nodes[-1])
    last = len(nodes) - 2
    if step is not None:
        i = int(min((pc - nodes[0]) * (1.0 / step), last))
    else:
        i = min(max(bisect.bisect_right(nodes, pc) - 1, 0), last)
    return i, (pc - nodes[i]) / (nodes[i + 1] - nodes[i])


def _strict_axis(v: np.ndarray, name: str, path: _Path) -> tuple[np.ndarray, bool]:
    """Validate a 1-D coordinate axis; returns it ascending and whether it was flipped."""
    if v.ndim != 1 or v.size == 0:
        raise InputError(path, f"{name} must be a non-empty 1-D array, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InputError(path, f"{name} contains NaN or infinite values")
    if v.size == 1:
        return v, False
    d = np.diff(v)
    if np.all(d > 0):
        return v, False
    if np.all(d < 0):
        return v[::-1], True
    raise InputError(path, f"{name} is not strictly monotonic")


def _pad_single(nodes: np.ndarray) -> np.ndarray:
    # Bilinear lookup needs two nodes per axis; a second node one mm away with
    # the same values makes a single row/column a constant along that axis.
    return nodes if nodes.size > 1 else np.array([nodes[0], nodes[0] + 1.0])


def _half_cell_extent(nodes: np.ndarray) -> tuple[float, float]:
    if nodes.size == 1:
        return float(nodes[0]), float(nodes[0])
    return float(nodes[0] - 0.5 * (nodes[1] - nodes[0])), float(nodes[-1] + 0.5 * (nodes[-1] - nodes[-2]))


class OrientationField:
    """A 2D orientation field (or a stack of them, one per z) on a regular grid.

    Build one with the constructors (``uniform``, ``from_grid``,
    ``from_doubled``, ``from_points``, ``from_function``, ``from_layers``) or
    ``load_field``. Coordinates are mm, angles radians.

    A per-layer field (from a CSV with a ``z`` column, or ``from_layers``)
    holds one 2D field per z; ``for_z(z)`` returns the one with the nearest z
    (ties go to the lower z). Evaluating a per-layer field directly uses its
    lowest layer; ``bounds`` and ``overlaps`` cover all layers.
    """

    def __init__(
        self,
        x: np.ndarray,
        y: np.ndarray,
        c: np.ndarray,
        s: np.ndarray,
        *,
        region: shapely.Geometry | None = None,
        layers: Sequence[tuple[float, OrientationField]] = (),
    ):
        """Low-level constructor: ascending node coordinates x (nx,), y (ny,) in mm and
        doubled components c, s (ny, nx). ``region`` is where the field has data
        (None = everywhere). Prefer the ``from_*`` constructors."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        c = np.asarray(c, dtype=float).reshape(y.size, x.size)
        s = np.asarray(s, dtype=float).reshape(y.size, x.size)
        values = np.stack([c, s], axis=-1)
        if x.size == 1:
            values = np.concatenate([values, values], axis=1)
        if y.size == 1:
            values = np.concatenate([values, values], axis=0)
        self._x = _pad_single(x)
        self._y = _pad_single(y)
        self._values = values  # (ny, nx, 2)
        # Flat copies: four 1-D gathers are much faster than 2-D fancy indexing.
        self._cflat = np.ascontiguousarray(values[..., 0]).ravel()
        self._sflat = np.ascontiguousarray(values[..., 1]).ravel()
        self._xstep = _uniform_step(self._x)
        self._ystep = _uniform_step(self._y)
        self._small = None  # plain-float copies for doubled()'s small batches, made on first use
        self._region = region
        self._layers = tuple(sorted(((float(z), f) for z, f in layers), key=lambda zf: zf[0]))
        if self._layers:
            self._zs = np.array([z for z, _ in self._layers])

    # ----------------------------------------------------------------- constructors
    @classmethod
    def uniform(cls, angle: float, bounds: tuple[float, float, float, float] | None = None) -> OrientationField:
        """The same direction ``angle`` (radians) everywhere. ``bounds`` (xmin, ymin,
        xmax, ymax) in mm, when given, is the field's data region for overlap checks;
        without it the field covers the whole plane."""
        c, s = math.cos(2 * angle), math.sin(2 * angle)
        if bounds is None:
            return cls(np.array([0.0]), np.array([0.0]), np.array([[c]]), np.array([[s]]))
        xmin, ymin, xmax, ymax = (float(b) for b in bounds)
        if not (xmin <= xmax and ymin <= ymax):
            raise ValueError(f"bounds must be (xmin, ymin, xmax, ymax), got {bounds}")
        gx = np.unique([xmin, xmax])
        gy = np.unique([ymin, ymax])
        shape = (gy.size, gx.size)
        return cls(gx, gy, np.full(shape, c), np.full(shape, s), region=shapely.box(xmin, ymin, xmax, ymax))

    @classmethod
    def from_grid(
        cls,
        x,
        y,
        theta,
        density=None,
        threshold: float = DEFAULT_DENSITY_THRESHOLD,
        *,
        path: _Path = None,
    ) -> OrientationField:
        """A field from cell-centre angles on a grid.

        x (nx,), y (ny,): cell-centre coordinates in mm, strictly monotonic
        (descending axes are flipped). theta (ny, nx): radians, row index = y.
        density (ny, nx) in [0, 1], optional: cells with density < threshold are
        replaced by the nearest cell (Euclidean, in mm) with density ≥ threshold;
        their theta may be NaN. The data region is the grid's cell extent
        (half a cell beyond the outer centres). Raises InputError (naming
        ``path``) on bad arrays.
        """
        x, flip_x = _strict_axis(np.asarray(x, dtype=float), "x", path)
        y, flip_y = _strict_axis(np.asarray(y, dtype=float), "y", path)
        theta = np.asarray(theta, dtype=float)
        expected = (y.size, x.size)
        if theta.shape != expected:
            raise InputError(path, f"theta has shape {theta.shape}, expected (ny, nx) = {expected}")
        keep = np.ones(expected, dtype=bool)
        if density is not None:
            density = np.asarray(density, dtype=float)
            if density.shape != expected:
                raise InputError(path, f"density has shape {density.shape}, expected (ny, nx) = {expected}")
            if not np.all(np.isfinite(density)):
                raise InputError(path, "density contains NaN or infinite values")
            if density.min() < 0.0 or density.max() > 1.0:
                raise InputError(path, f"density must lie in [0, 1], got [{density.min():g}, {density.max():g}]")
            keep = density >= threshold
            if not keep.any():
                raise InputError(path, f"no cell has density >= {threshold:g} (max {density.max():g})")
        if not np.all(np.isfinite(theta[keep])):
            where = "where density is above the threshold" if density is not None else ""
            raise InputError(path, f"theta contains NaN or infinite values {where}")
        if flip_x:
            theta, keep = theta[:, ::-1], keep[:, ::-1]
        if flip_y:
            theta, keep = theta[::-1, :], keep[::-1, :]
        c = np.cos(2 * np.where(keep, theta, 0.0))
        s = np.sin(2 * np.where(keep, theta, 0.0))
        if not keep.all():
            gx, gy = np.meshgrid(x, y)
            nodes = np.column_stack([gx.ravel(), gy.ravel()])
            k = keep.ravel()
            _, nearest = cKDTree(nodes[k]).query(nodes[~k])
            # Boolean indexing is row-major, the same order as ``nodes``.
            c[~keep] = c[keep][nearest]
            s[~keep] = s[keep][nearest]
        x0, x1 = _half_cell_extent(x)
        y0, y1 = _half_cell_extent(y)
        return cls(x, y, c, s, region=shapely.box(x0, y0, x1, y1))

    @classmethod
    def from_doubled(cls, x, y, c, s) -> OrientationField:
        """A field straight from doubled-angle components on grid nodes.

        x (nx,), y (ny,) ascending node coordinates in mm; c, s (ny, nx) are
        taken as given (not normalised), so a smoothed or averaged field keeps
        its reduced magnitude where directions disagree.
        """
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        for name, v in (("x", x), ("y", y)):
            if v.ndim != 1 or v.size == 0 or not np.all(np.isfinite(v)) or np.any(np.diff(v) <= 0):
                raise ValueError(f"from_doubled needs a finite, strictly ascending 1-D {name}")
        c = np.asarray(c, dtype=float)
        s = np.asarray(s, dtype=float)
        if c.shape != (y.size, x.size) or s.shape != c.shape:
            raise ValueError(f"c and s must have shape (ny, nx) = {(y.size, x.size)}, got {c.shape}, {s.shape}")
        return cls(x, y, c, s, region=shapely.box(x[0], y[0], x[-1], y[-1]))

    @classmethod
    def from_points(cls, x, y, theta, *, path: _Path = None) -> OrientationField:
        """A field from scattered samples: x, y (N,) mm, theta (N,) radians.

        The doubled components are interpolated linearly (Delaunay) onto a
        regular grid over the points' bounding box whose spacing is the median
        nearest-neighbour distance of the points (coarsened if the grid would
        exceed ``MAX_RESAMPLE_NODES``); grid nodes outside the convex hull take
        the nearest sample. Coincident samples are averaged on the doubled
        angle. The data region is the convex hull.
        """
        x = np.asarray(x, dtype=float).ravel()
        y = np.asarray(y, dtype=float).ravel()
        theta = np.asarray(theta, dtype=float).ravel()
        if not (x.size == y.size == theta.size):
            raise InputError(path, f"x, y, theta lengths differ ({x.size}, {y.size}, {theta.size})")
        if x.size == 0:
            raise InputError(path, "no data points")
        for name, v in (("x", x), ("y", y), ("theta", theta)):
            if not np.all(np.isfinite(v)):
                raise InputError(path, f"{name} contains NaN or infinite values")

        pts, inverse = np.unique(np.column_stack([x, y]), axis=0, return_inverse=True)
        inverse = inverse.ravel()
        count = np.bincount(inverse, minlength=len(pts))
        cs = np.column_stack([
            np.bincount(inverse, np.cos(2 * theta), len(pts)) / count,
            np.bincount(inverse, np.sin(2 * theta), len(pts)) / count,
        ])
        region = shapely.MultiPoint(pts).convex_hull
        if len(pts) == 1:
            return cls(pts[:1, 0], pts[:1, 1], cs[:1, 0:1], cs[:1, 1:2], region=region)

        tree = cKDTree(pts)
        spacing = float(np.median(tree.query(pts, k=2)[0][:, 1]))
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        span = hi - lo
        n = np.where(span > 0, np.ceil(span / spacing).astype(int) + 1, 1)
        if n.prod() > MAX_RESAMPLE_NODES:
            n = np.maximum(1, np.floor(n * math.sqrt(MAX_RESAMPLE_NODES / n.prod())).astype(int))
        gx = np.linspace(lo[0], hi[0], n[0])
        gy = np.linspace(lo[1], hi[1], n[1])
        nodes = np.column_stack([a.ravel() for a in np.meshgrid(gx, gy)])
        try:
            grid = LinearNDInterpolator(pts, cs)(nodes)
        except QhullError:  # collinear samples: no triangulation, nearest only
            grid = np.full((len(nodes), 2), np.nan)
        missing = np.isnan(grid).any(axis=1)
        if missing.any():
            grid[missing] = cs[tree.query(nodes[missing])[1]]
        grid = grid.reshape(n[1], n[0], 2)
        return cls(gx, gy, grid[..., 0], grid[..., 1], region=region)

    @classmethod
    def from_function(
        cls,
        f: Callable[[np.ndarray], np.ndarray],
        bounds: tuple[float, float, float, float],
        spacing: float,
    ) -> OrientationField:
        """Sample a vectorised ``f(xy (N, 2) mm) -> theta (N,) radians`` on grid nodes
        covering ``bounds`` (xmin, ymin, xmax, ymax, mm) at about ``spacing`` mm
        (the nodes include both ends of each axis)."""
        xmin, ymin, xmax, ymax = (float(b) for b in bounds)
        if not (xmin <= xmax and ymin <= ymax) or not spacing > 0:
            raise ValueError(f"need xmin <= xmax, ymin <= ymax and spacing > 0, got {bounds}, {spacing}")
        gx = np.linspace(xmin, xmax, max(1, math.ceil((xmax - xmin) / spacing) + 1) if xmax > xmin else 1)
        gy = np.linspace(ymin, ymax, max(1, math.ceil((ymax - ymin) / spacing) + 1) if ymax > ymin else 1)
        X, Y = np.meshgrid(gx, gy)
        theta = np.asarray(f(np.column_stack([X.ravel(), Y.ravel()])), dtype=float).reshape(X.shape)
        if not np.all(np.isfinite(theta)):
            raise ValueError("field function returned NaN or infinite angles")
        return cls(gx, gy, np.cos(2 * theta), np.sin(2 * theta), region=shapely.box(xmin, ymin, xmax, ymax))

    @classmethod
    def from_layers(cls, layers: Sequence[tuple[float, OrientationField]]) -> OrientationField:
        """A per-layer field from (z mm, 2D field) pairs; ``for_z`` picks the nearest z."""
        layers = sorted(((float(z), f.for_z(z)) for z, f in layers), key=lambda zf: zf[0])
        if not layers:
            raise ValueError("from_layers needs at least one layer")
        zs = [z for z, _ in layers]
        if len(set(zs)) != len(zs):
            raise ValueError(f"duplicate layer z values: {zs}")
        base = layers[0][1]
        regions = [f._region for _, f in layers]
        region = None if any(r is None for r in regions) else shapely.union_all(regions)
        return cls(base._x, base._y, base._values[..., 0], base._values[..., 1], region=region, layers=layers)

    # ------------------------------------------------------------------ evaluation
    def doubled(self, xy, grad: bool = False):
        """Bilinearly interpolated doubled-angle components at points xy (..., 2) mm.

        Returns ``(c, s)``, each of shape (...), where (c, s) ≈ (cos 2θ, sin 2θ).
        They are not re-normalised: |(c, s)| < 1 where the direction turns
        within a grid cell (and 0 where it is fully ambiguous), which a fitter
        can read as confidence. With ``grad=True`` returns
        ``(c, s, dc_dx, dc_dy, ds_dx, ds_dy)``: the exact gradient (1/mm) of the
        piecewise-bilinear interpolant; it is zero across a clamped edge
        (outside the grid) and one-sided (from the cell above) on a grid line.
        """
        p, shape = _as_points(xy)
        if not grad and len(p) <= SMALL_BATCH and np.isfinite(p).all():
            return self._doubled_small(p, shape)
        i, t, dt = _locate(self._x, self._xstep, p[:, 0])
        j, u, du = _locate(self._y, self._ystep, p[:, 1])
        nx = self._x.size
        k00 = j * nx + i
        k01 = k00 + nx
        out = []
        slopes = []
        for flat in (self._cflat, self._sflat):
            f00, f10, f01, f11 = flat[k00], flat[k00 + 1], flat[k01], flat[k01 + 1]
            bottom = f10 - f00
            top = f11 - f01
            lower = f00 + t * bottom
            upper = f01 + t * top
            out.append((lower + u * (upper - lower)).reshape(shape))
            if grad:
                slopes.append(((bottom + u * (top - bottom)) * dt).reshape(shape))
                slopes.append(((upper - lower) * du).reshape(shape))
        return (*out, *slopes)

    def __getstate__(self) -> dict:
        # The flat and small-batch copies are rebuilt on unpickling / on demand: a pickled field (worker
        # processes, a Dask cluster) stays as small as the grid (half the size with the flat copies).
        return {**self.__dict__, "_small": None, "_cflat": None, "_sflat": None}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self._cflat is None:
            self._cflat = np.ascontiguousarray(self._values[..., 0]).ravel()
            self._sflat = np.ascontiguousarray(self._values[..., 1]).ravel()

    def _doubled_small(self, p: np.ndarray, shape: tuple) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`doubled` (without gradient) of a few points (M, 2) in plain floats, bit for bit."""
        if self._small is None:
            self._small = (self._x.tolist(), self._y.tolist(), self._cflat.tolist(), self._sflat.tolist())
        xs, ys, cs, ss = self._small
        nx = len(xs)
        c, s = [], []
        for x, y in p.tolist():
            i, t = _locate_small(xs, self._xstep, x)
            j, u = _locate_small(ys, self._ystep, y)
            k00 = j * nx + i
            k01 = k00 + nx
            for flat, out in ((cs, c), (ss, s)):
                f00, f10, f01, f11 = flat[k00], flat[k00 + 1], flat[k01], flat[k01 + 1]
                lower = f00 + t * (f10 - f00)
                upper = f01 + t * (f11 - f01)
                out.append(lower + u * (upper - lower))
        return np.array(c, dtype=float).reshape(shape), np.array(s, dtype=float).reshape(shape)

    def theta(self, xy) -> np.ndarray:
        """Field angle at points xy (..., 2) mm: radians in [-π/2, π/2), shape (...).

        ``½ atan2(s, c)`` of the interpolated doubled components; 0 where they
        vanish (a direction ambiguous to the grid)."""
        c, s = self.doubled(xy)
        return wrap_axis_angle(0.5 * np.arctan2(s, c))

    def direction(self, xy) -> np.ndarray:
        """Unit road directions (cos θ, sin θ) at points xy (..., 2) mm, shape (..., 2)."""
        th = self.theta(xy)
        return np.stack([np.cos(th), np.sin(th)], axis=-1)

    # --------------------------------------------------------------------- layers
    @property
    def zs(self) -> tuple[float, ...]:
        """The z (mm) of each layer of a per-layer field, ascending; () for a 2D field."""
        return tuple(z for z, _ in self._layers)

    @property
    def is_layered(self) -> bool:
        return bool(self._layers)

    def for_z(self, z: float) -> OrientationField:
        """The 2D field for a layer at height z (mm, same frame as the field's z data).

        A 2D field returns itself. A per-layer field returns the layer with the
        nearest z; at half-way (within 1e-9 mm) the lower layer wins; beyond the first or
        last layer the end layer is used."""
        if not self._layers:
            return self
        if not math.isfinite(z):
            raise ValueError(f"z must be finite, got {z}")
        d = np.abs(self._zs - z)
        # Layer z values are decimal mm, so "half-way" must survive float rounding.
        return self._layers[int(np.argmax(d <= d.min() + 1e-9))][1]

    # --------------------------------------------------------------------- extent
    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) in mm of the region with data (all layers);
        infinite for a uniform field built without bounds."""
        if self._region is None:
            return (-math.inf, -math.inf, math.inf, math.inf)
        return tuple(float(b) for b in self._region.bounds)

    @property
    def region(self) -> shapely.Geometry | None:
        """Where the field has data (grid extent or convex hull of samples); None = everywhere."""
        return self._region

    def overlaps(self, geom: shapely.Geometry) -> bool:
        """Whether the field's data region intersects ``geom`` (any shapely geometry, mm)."""
        return True if self._region is None else bool(self._region.intersects(geom))

    def overlap_fraction(self, polygon: shapely.Geometry) -> float:
        """Fraction (0–1) of ``polygon``'s area inside the field's data region."""
        area = polygon.area
        if area <= 0:
            return float(self.overlaps(polygon))
        if self._region is None:
            return 1.0
        return float(self._region.intersection(polygon).area / area)

    def __repr__(self) -> str:
        nx, ny = self._values.shape[1], self._values.shape[0]
        layers = f", {len(self._layers)} layers" if self._layers else ""
        return f"OrientationField({nx}x{ny} grid, bounds={self.bounds}{layers})"


# ------------------------------------------------------------------------ contour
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


# ------------------------------------------------------------------------ loading
def load_field(path: str | os.PathLike, threshold: float = DEFAULT_DENSITY_THRESHOLD) -> OrientationField:
    """Read an orientation field from ``.npz`` (grid) or ``.csv`` (scattered points).

    ``threshold`` is the density below which grid cells / CSV rows are replaced
    by nearest-neighbour fill (used only when density is given). Raises
    InputError(path, reason) for any problem with the file.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(path, "field file not found" if not p.exists() else "field path is not a file")
    ext = p.suffix.lower()
    if ext == ".npz":
        return _load_npz(p, threshold)
    if ext == ".csv":
        return _load_csv(p, threshold)
    raise InputError(path, f"unknown field file extension {p.suffix!r} (expected .npz or .csv)")


def _load_npz(path: Path, threshold: float) -> OrientationField:
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("x", "y", "theta") if k not in data.files]
            if missing:
                raise InputError(path, f"missing key(s) {', '.join(missing)} (has {', '.join(sorted(data.files)) or 'none'})")
            arrays = {k: np.asarray(data[k], dtype=float) for k in ("x", "y", "theta", "density") if k in data.files}
    except InputError:
        raise
    except Exception as exc:  # zip, pickle, dtype and I/O errors all mean "cannot read this"
        raise InputError(path, f"cannot read .npz: {type(exc).__name__}: {exc}") from exc
    return OrientationField.from_grid(
        arrays["x"], arrays["y"], arrays["theta"], arrays.get("density"), threshold, path=path
    )


def _load_csv(path: Path, threshold: float) -> OrientationField:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read CSV: {type(exc).__name__}: {exc}") from exc
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(path, "empty CSV (no header, no data)")
    header = [h.strip().lower() for h in lines[0].split(",")]
    if all(_is_number(h) for h in header):
        raise InputError(path, "no header line (expected column names such as x,y,theta)")
    if len(set(header)) != len(header):
        raise InputError(path, f"duplicate column names in header {','.join(header)}")
    if "x" not in header or "y" not in header:
        raise InputError(path, f"missing column(s) x, y (header: {','.join(header)})")
    if "theta" in header:
        needed = ["x", "y", "theta"]
    elif all(k in header for k in ("sxx", "syy", "sxy")):
        needed = ["x", "y", "sxx", "syy", "sxy"]
    else:
        raise InputError(path, f"missing columns: need theta or sxx,syy,sxy (header: {','.join(header)})")
    if len(lines) == 1:
        raise InputError(path, "empty CSV (header but no data rows)")
    try:
        table = np.loadtxt(io.StringIO("\n".join(lines[1:])), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise InputError(path, f"malformed data row: {exc}") from exc
    if table.shape[1] != len(header):
        raise InputError(path, f"rows have {table.shape[1]} values, header has {len(header)} columns")
    col = {name: table[:, k] for k, name in enumerate(header)}
    used = needed + [k for k in ("z", "density") if k in col]
    for name in used:
        bad = ~np.isfinite(col[name])
        if bad.any():
            raise InputError(path, f"column {name} has NaN or infinite values (first at data row {int(np.argmax(bad)) + 1})")

    theta = col["theta"] if "theta" in col else principal_direction(col["sxx"], col["syy"], col["sxy"])
    keep = np.ones(len(theta), dtype=bool)
    if "density" in col:
        keep = col["density"] >= threshold
        if not keep.any():
            raise InputError(path, f"no row has density >= {threshold:g}")
    x, y, theta = col["x"][keep], col["y"][keep], theta[keep]
    if "z" not in col:
        return OrientationField.from_points(x, y, theta, path=path)
    z = np.round(col["z"][keep], Z_DECIMALS)
    layers = [(float(zv), OrientationField.from_points(x[z == zv], y[z == zv], theta[z == zv], path=path))
              for zv in np.unique(z)]
    return OrientationField.from_layers(layers)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def check_overlap(field: OrientationField, polygon: shapely.Geometry, path: _Path) -> None:
    """Raise InputError(path, "field does not overlap the part ...") when the field's
    data region misses the part polygon (mm) entirely."""
    if not field.overlaps(polygon):
        fb = ", ".join(f"{b:g}" for b in field.bounds)
        pb = ", ".join(f"{b:g}" for b in polygon.bounds)
        raise InputError(path, f"field does not overlap the part (field bounds {fb}; part bounds {pb}, mm)")


def plot_field(ax, field: OrientationField, bounds=None, spacing: float | None = None, within=None, **style):
    """Draw the field as a faint line field on a matplotlib Axes and return the LineCollection.

    One short segment (0.8 × spacing long) along θ per sample of a regular grid
    at ``spacing`` mm over ``bounds`` (xmin, ymin, xmax, ymax; default: the
    field's bounds, or the axes' limits for an unbounded field; default spacing:
    1/30 of the larger side). ``within`` (a shapely geometry) keeps only the
    segments centred inside it, e.g. the slice. ``style`` overrides the
    LineCollection keywords.
    """
    from matplotlib.collections import LineCollection

    if bounds is None:
        bounds = field.bounds
        if not all(math.isfinite(b) for b in bounds):
            (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
            bounds = (x0, y0, x1, y1)
    xmin, ymin, xmax, ymax = (float(b) for b in bounds)
    if spacing is None:
        spacing = max(xmax - xmin, ymax - ymin) / 30 or 1.0
    gx = np.arange(xmin + spacing / 2, xmax, spacing) if xmax > xmin else np.array([xmin])
    gy = np.arange(ymin + spacing / 2, ymax, spacing) if ymax > ymin else np.array([ymin])
    centres = np.column_stack([a.ravel() for a in np.meshgrid(gx, gy)])
    if within is not None:
        import shapely

        centres = centres[shapely.contains_xy(within, centres[:, 0], centres[:, 1])]
    half = 0.4 * spacing * field.direction(centres)
    segments = np.stack([centres - half, centres + half], axis=1)
    kw = dict(colors="0.45", linewidths=0.6, alpha=0.5, zorder=0)
    kw.update(style)
    lc = LineCollection(segments, **kw)
    ax.add_collection(lc)
    return lc
