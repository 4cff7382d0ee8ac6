""":class:`OrientationField`: a grid of doubled-angle components (cos 2θ, sin 2θ), evaluated bilinearly.

Coordinates mm in the part's XY, angles radians. :data:`DEFAULT_DENSITY_THRESHOLD` is the default density
below which cells take their nearest dense neighbour's value; :data:`MAX_RESAMPLE_NODES` caps the grid
scattered points are resampled onto.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import shapely
from scipy.spatial import QhullError, cKDTree

from geometry.errors import InputError
from geometry.field.angles import wrap_axis_angle
from geometry.field.grid import (SMALL_BATCH, _Path, _as_points, _half_cell_extent, _locate, _locate_small,
                                 _pad_single, _strict_axis, _uniform_step)


DEFAULT_DENSITY_THRESHOLD = 0.5

# A scattered data set with one tight cluster would otherwise ask for a grid at
# the cluster's spacing over the whole bounding box.
MAX_RESAMPLE_NODES = 1_000_000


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
        # scipy.interpolate takes about 1 s to import and only scattered samples need it
        from scipy.interpolate import LinearNDInterpolator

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
