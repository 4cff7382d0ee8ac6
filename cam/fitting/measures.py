"""Measures on families and slices, without optimising: the alignment of eq. 5 (:func:`alignment_eq5`),
offsets' smallest radii (:func:`offset_min_radii`), kept spans (:func:`family_spans`) and their sample
masks, and the signed distance grid of a slice (:class:`_DistanceGrid`). Units: mm and radians.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from geometry.bezier import Spline, bernstein
from geometry.families import FamilySet, offset_spline


#: Grids built lately, by (slice WKB, bounds, step): the configurations of one slice, and a warm start's
#: second problem, fit over the same slice and mostly the same box, and a grid costs ~0.2 s of GEOS.
_GRIDS: dict = {}
_GRIDS_KEPT = 8


def _distance_grid(geom, bounds, step: float) -> "_DistanceGrid":
    """:class:`_DistanceGrid` of ``geom`` over ``bounds`` (mm), shared with earlier calls of the same
    arguments (the grid is read only)."""
    key = (shapely.to_wkb(geom), tuple(float(b) for b in bounds), float(step))
    grid = _GRIDS.pop(key, None)
    if grid is None:
        grid = _DistanceGrid(geom, bounds, step)
    _GRIDS[key] = grid  # most recent last
    while len(_GRIDS) > _GRIDS_KEPT:
        del _GRIDS[next(iter(_GRIDS))]
    return grid


class _DistanceGrid:
    """Signed distance (mm, negative inside) to a polygon's boundary, bilinear on a regular grid."""

    def __init__(self, geom, bounds, step: float):
        x0, y0, x1, y1 = bounds
        nx = max(2, int(math.ceil((x1 - x0) / step)) + 1)
        ny = max(2, int(math.ceil((y1 - y0) / step)) + 1)
        self.x0, self.y0 = float(x0), float(y0)
        self.hx = (x1 - x0) / (nx - 1)
        self.hy = (y1 - y0) / (ny - 1)
        gx = x0 + self.hx * np.arange(nx)
        gy = y0 + self.hy * np.arange(ny)
        X, Y = np.meshgrid(gx, gy)
        d = shapely.distance(shapely.points(X.ravel(), Y.ravel()), geom.boundary).reshape(X.shape)
        inside = shapely.contains_xy(geom, X, Y)
        self.values = np.where(inside, -d, d)
        self.values.setflags(write=False)  # shared by _distance_grid
        self.nx, self.ny = nx, ny
        self._flat = self.values.ravel()

    def __call__(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values (N,) and gradients (N, 2) at points p (N, 2).

        Off the grid the value grows with the distance to the grid box (the grid spans the slice with a
        margin, so that is a fair lower bound of the true distance) and keeps pointing back inside.
        """
        fx = (p[:, 0] - self.x0) / self.hx
        fy = (p[:, 1] - self.y0) / self.hy
        cx = np.clip(fx, 0, self.nx - 1)
        cy = np.clip(fy, 0, self.ny - 1)
        i = np.minimum(cx.astype(np.intp), self.nx - 2)
        j = np.minimum(cy.astype(np.intp), self.ny - 2)
        t = cx - i
        u = cy - j
        k = j * self.nx + i
        f00, f10 = self._flat[k], self._flat[k + 1]
        f01, f11 = self._flat[k + self.nx], self._flat[k + self.nx + 1]
        lo = f00 + t * (f10 - f00)
        hi = f01 + t * (f11 - f01)
        val = lo + u * (hi - lo)
        gx = ((f10 - f00) + u * (f11 - f01 - f10 + f00)) / self.hx * (cx == fx)
        gy = (hi - lo) / self.hy * (cy == fy)
        ex = (fx - cx) * self.hx
        ey = (fy - cy) * self.hy
        out = np.hypot(ex, ey)
        safe = np.where(out > 0, out, 1.0)
        return val + out, np.stack([gx + ex / safe, gy + ey / safe], axis=1)


def _min_radius_of(spline: Spline, n: int = 64) -> float:
    k = np.abs(spline.segment_curvatures(n))
    # NaN is a zero-speed point (a cusp): radius 0, like an infinite curvature.
    kmax = float(np.where(np.isnan(k), np.inf, k).max())
    return 1.0 / kmax if kmax > 0 else math.inf


def family_spans(fam) -> dict[int, np.ndarray] | None:
    """The kept parameter ranges of a family's offsets, or None for a family without spans.

    ``tags["spans"] = {"k": [[u0, u1], ...]}`` (u the global root parameter in [0, S], S the number of
    root segments; a closed family's range may run past S and wraps), as written by
    :mod:`cam.seeding`. Returns ``{k: (R, 2) array}`` for every listed offset (empty when it has none).
    Spans are in root parameter u, which keeps its meaning when knots move, so a fitted set keeps them.
    """
    spans = fam.tags.get("spans") if isinstance(fam.tags, dict) else None
    if spans is None:
        return None
    return {k: np.asarray(spans.get(str(k), []), dtype=float).reshape(-1, 2) for k in fam.offsets}


def _span_mask(ranges: np.ndarray | None, u: np.ndarray, S: int, closed: bool, pad: float = 0.0) -> np.ndarray:
    """Which global parameters ``u`` (in [0, S]) lie in the ranges (widened by ``pad``); all without ranges."""
    u = np.asarray(u, dtype=float)
    if ranges is None:
        return np.ones(u.shape, dtype=bool)
    if ranges.size == 0:
        return np.zeros(u.shape, dtype=bool)
    lo, hi = ranges[:, 0] - pad, ranges[:, 1] + pad
    shifts = (-S, 0, S) if closed else (0,)
    m = np.zeros(u.shape, dtype=bool)
    for sh in shifts:
        v = (u + sh)[..., None]
        m |= np.any((v >= lo) & (v <= hi), axis=-1)
    return m


def _offset_mask(fam, k: int, u: np.ndarray, use_spans: bool, pad: float = 0.0) -> np.ndarray:
    spans = family_spans(fam) if use_spans else None
    return _span_mask(None if spans is None else spans[k], u, fam.root.n_segments, fam.closed, pad)


def offset_min_radii(family_set: FamilySet, n_per_segment: int = 64,
                     use_spans: bool = True) -> dict[str, tuple[float, int]]:
    """Per family id: (smallest radius of curvature over its listed offsets in mm, the offset index).

    With ``use_spans`` a family with spans is measured only inside them (the road that gets printed).
    """
    out = {}
    t = np.linspace(0.0, 1.0, n_per_segment)
    for fam in family_set.families:
        best = (math.inf, fam.offsets[0])
        S = fam.root.n_segments
        u = (np.arange(S)[:, None] + t[None, :])
        for k in fam.offsets:
            off = fam.offset(k)
            kap = np.abs(off.segment_curvatures(n_per_segment))
            kap = np.where(np.isnan(kap), np.inf, kap)
            m = _offset_mask(fam, k, u, use_spans)
            if not m.any():
                continue
            kmax = float(kap[m].max())
            r = 1.0 / kmax if kmax > 0 else math.inf
            if r < best[0]:
                best = (r, k)
        out[fam.id] = best
    return out


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.mod(a + np.pi, 2 * np.pi) - np.pi


def _mid_params(n: int) -> np.ndarray:
    return (np.arange(n) + 0.5) / n


def alignment_eq5(family_set: FamilySet, field, samples_per_segment: int = 16,
                  per_family: bool = False, use_spans: bool = True):
    """The paper's eq. 5: mean |t̂·v| over ``samples_per_segment`` mid-cell samples of every segment of
    every listed offset of every family (t̂ unit road direction, v = ``field.direction``). In [0, 1].

    With ``use_spans`` (default) a family with ``tags["spans"]`` counts only the samples inside its
    spans (the kept pieces). With ``per_family`` returns ``(f, {family_id: f_family})``.
    """
    t = _mid_params(samples_per_segment)
    B0, B1 = bernstein(t, 0), bernstein(t, 1)
    dots, owners = [], []
    for fi, fam in enumerate(family_set.families):
        cp0 = fam.root.control_points()
        E = offset_spline(fam.root, 1.0).control_points() - cp0
        d = np.array([fam.distance(k) for k in fam.offsets])
        cp = cp0[None] + d[:, None, None, None] * E[None]  # (O,S,4,2)
        S = fam.root.n_segments
        u = np.arange(S)[:, None] + t[None, :]
        mask = np.stack([_offset_mask(fam, k, u, use_spans) for k in fam.offsets]).ravel()
        p = np.einsum("tj,osjc->ostc", B0, cp).reshape(-1, 2)[mask]
        d1 = np.einsum("tj,osjc->ostc", B1, cp).reshape(-1, 2)[mask]
        sp_ = np.hypot(d1[:, 0], d1[:, 1])
        v = field.direction(p) if len(p) else np.zeros((0, 2))
        with np.errstate(invalid="ignore", divide="ignore"):
            dot = np.abs(np.sum(d1 * v, axis=1)) / sp_
        dots.append(np.nan_to_num(dot, nan=0.0))
        owners.append(np.full(dot.size, fi))
    allv = np.concatenate(dots) if dots else np.zeros(0)
    f = float(allv.mean()) if allv.size else math.nan
    if not per_family:
        return f
    return f, {fam.id: (float(dd.mean()) if dd.size else math.nan) for fam, dd in zip(family_set.families, dots)}
