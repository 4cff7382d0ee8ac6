"""Sampling curves into polylines, and the radii and travel measured on them.

**Strands** are polylines sampled from the splines with chord error ≤ ``chord_tol`` (0.01 mm),
adaptively in curvature (interval subdivision until the largest sagitta is within the tolerance);
arcs are sampled analytically (:mod:`cam.ordering.connectors`). Turning radii are measured here both
vertex to vertex (:func:`discrete_turning_radii`) and with the metrics' window (what the audit drops
connections by and the report prints). Units: mm.
"""

from __future__ import annotations

import math

import numpy as np

from cam.ordering.options import _EPS
from geometry.bezier import eval_at


_QUARTERS = np.array([0.25, 0.5, 0.75])
_START_PARAMS: dict = {}  # (u0, u1, n0) -> read-only np.linspace(u0, u1, n0 + 1)


def sample_adaptive(f, u0: float, u1: float, tol: float, n0: int = 8, max_rounds: int = 24):
    """Sample a planar curve ``f(u) -> (n, 2)`` mm on [u0, u1] until every chord is within ``tol`` mm.

    Intervals whose curve points at 1/4, 1/2 and 3/4 stray more than ``tol`` from the chord are
    halved, all at once per round (vectorised), so samples gather where the curvature is high.
    Returns (points (M, 2) mm, parameters (M,)), both ends included.
    """
    # Called tens of thousands of times on a few dozen points (every road and lane blend the audit
    # realises), so the fixed costs are trimmed: the start parameters are built once per (u0, u1, n0)
    # and the halving inserts by mask; every float is the one np.linspace / np.diff / np.insert gives.
    key = (u0, u1, n0)
    u = _START_PARAMS.get(key)
    if u is None:
        u = np.linspace(u0, u1, n0 + 1)
        u.setflags(write=False)
        if len(_START_PARAMS) < 256:
            _START_PARAMS[key] = u
    p = np.asarray(f(u), dtype=float)
    fr = _QUARTERS
    for _ in range(max_rounds):
        du = u[1:] - u[:-1]
        uq = (u[:-1, None] + du[:, None] * fr[None, :]).ravel()
        pq = np.asarray(f(uq), dtype=float).reshape(-1, 3, 2)
        a, b = p[:-1], p[1:]
        d = b - a
        ln = np.hypot(d[:, 0], d[:, 1])
        rel = pq - a[:, None, :]
        cross = np.abs(d[:, None, 0] * rel[..., 1] - d[:, None, 1] * rel[..., 0])
        dist = np.where(ln[:, None] > _EPS, cross / np.maximum(ln[:, None], _EPS),
                        np.hypot(rel[..., 0], rel[..., 1]))
        bad = dist.max(axis=1) > tol
        if not bad.any():
            break
        idx = np.flatnonzero(bad)
        # np.insert(u, idx + 1, mid): the midpoints land after their interval's start, shifted by the
        # midpoints inserted before them
        at = idx + 1 + np.arange(len(idx))
        old = np.ones(len(u) + len(idx), dtype=bool)
        old[at] = False
        u2 = np.empty(len(old))
        u2[old], u2[at] = u, uq[3 * idx + 1]
        p2 = np.empty((len(old), 2))
        p2[old], p2[at] = p, pq[idx, 1]
        u, p = u2, p2
    return p, u


def _cubic(cp, t):
    """Points (n, 2) of the cubic Bézier with control points ``cp`` (4, 2) at parameters t."""
    t = np.asarray(t, float)[:, None]
    m = 1.0 - t
    return m ** 3 * cp[0] + 3 * m * m * t * cp[1] + 3 * m * t * t * cp[2] + t ** 3 * cp[3]


def _unit(v):
    v = np.asarray(v, float)
    n = np.hypot(v[..., 0], v[..., 1])
    return v / np.maximum(n, _EPS)[..., None]


class _CachedSpline:
    """A Spline's ``evaluate`` and ``tangents`` with its control points and knot tangents computed once
    (``Spline.evaluate`` rebuilds the control points on every call): the same computation, so the same
    numbers bit for bit."""

    def __init__(self, sp):
        self._sp, self._cp, self._tan = sp, sp.control_points(), sp.tangents()

    def evaluate(self, u, deriv: int = 0) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        seg, t = self._sp._split_param(u.ravel())
        return eval_at(self._cp, seg, t, deriv).reshape(u.shape + (2,))

    def tangents(self) -> np.ndarray:
        return self._tan


def discrete_turning_radii(points, closed: bool = False) -> np.ndarray:
    """Radius (mm) of the circle through each vertex and its two neighbours, (M,) or (M-2,) values.

    The polyline's consecutive duplicate points are dropped first. Collinear triples give ``inf``.
    For a closed polyline every vertex is measured (wrapping); for an open one the interior ones.
    This is the turning radius a nozzle following the samples makes, so it catches kinks too.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) > 1:
        keep = np.r_[True, np.hypot(*np.diff(p, axis=0).T) > 1e-9]
        p = p[keep]
    if closed and len(p) > 2:
        if np.hypot(*(p[-1] - p[0])) <= 1e-9:
            p = p[:-1]
        a, b, c = np.roll(p, 1, axis=0), p, np.roll(p, -1, axis=0)
    else:
        if len(p) < 3:
            return np.full(0, np.inf)
        a, b, c = p[:-2], p[1:-1], p[2:]
    return circle_radii(a, b, c)


def circle_radii(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Radius (mm) of the circle through each triple of points (N, 2) a, b, c; ``inf`` where they are collinear."""
    ab = np.hypot(*(b - a).T)
    bc = np.hypot(*(c - b).T)
    ca = np.hypot(*(a - c).T)
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ab * bc * ca / (2.0 * cross)
    r[~np.isfinite(r) | (cross <= 1e-14 * np.maximum(ab * bc, _EPS))] = np.inf
    return r


def _windowed_min_radius(points, closed: bool = False) -> float:
    """Smallest turning radius of a polyline (mm) by :func:`cam.metrics.turning_radii` with the
    metrics' window: the estimate the audit drops connections by and the report's metrics print, so
    the ordering report agrees with both (vertex-to-vertex radii read sampling noise as kinks:
    2.67 mm on the MBB where the windowed radius is 2.98 mm)."""
    from cam.metrics import RADIUS_WINDOW, turning_radii

    r = turning_radii(points, closed, RADIUS_WINDOW) if len(points) > 2 else np.zeros(0)
    return float(r.min()) if r.size else math.inf


def _radius_near(points: np.ndarray, ranges) -> list[float]:
    """For each (first, last) point index range of an open polyline (mm), the smallest windowed
    turning radius (:func:`cam.metrics.turning_radii`, the metrics' window) over the range and half a
    window either side, mm; inf where none is measured. The audit drops connections by it and the
    report gives it for every sampled connection, so both agree with the metrics."""
    from cam.metrics import RADIUS_WINDOW, turning_radii

    rad = turning_radii(points, window=RADIUS_WINDOW)
    if len(rad) != len(points):
        return [math.inf] * len(ranges)
    s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))))
    out = []
    for a, b in ranges:
        near = (s >= s[a] - RADIUS_WINDOW / 2) & (s <= s[max(a, b)] + RADIUS_WINDOW / 2)
        out.append(float(rad[near].min()) if near.any() else math.inf)
    return out


def _radius_near_many(probes) -> list[float]:
    """``[_radius_near(points, [(a, b)])[0] for points, a, b in probes]``, mm, the very floats, with the
    turning radii of every polyline computed in one batch (:func:`cam.metrics.radii._open_turning_radii`
    gives each polyline the floats it gets alone). The audit checks some 1500 probe strands of ~40 points
    a set, where one call each was mostly NumPy's fixed cost."""
    from cam.metrics import RADIUS_WINDOW
    from cam.metrics.paths import _clean_path
    from cam.metrics.radii import _open_turning_radii

    out = [math.inf] * len(probes)
    paths, which = [], []
    for k, (points, _a, _b) in enumerate(probes):
        path = _clean_path(points, False)
        # as turning_radii: a polyline with a repeated point or under 3 points gets no radius in range
        if len(path) == len(points) and len(path) >= 3:
            paths.append(path)
            which.append(k)
    if not paths:
        return out
    counts = np.array([len(p) for p in paths], dtype=np.intp)
    starts = np.r_[0, np.cumsum(counts)[:-1]].astype(np.intp)
    rad = _open_turning_radii(np.vstack(paths), starts, counts, np.full(len(paths), RADIUS_WINDOW / 2))
    for k, a0, m in zip(which, starts.tolist(), counts.tolist()):
        points, a, b = probes[k]
        r = rad[a0:a0 + m]
        s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))))
        near = (s >= s[a] - RADIUS_WINDOW / 2) & (s <= s[max(a, b)] + RADIUS_WINDOW / 2)
        out[k] = float(r[near].min()) if near.any() else math.inf
    return out


def _measure_sampled_turns(points: np.ndarray, turns) -> None:
    """Set each sampled connection's radius (``turns``: (TurnInfo, first, last point index) into the
    assembled strand ``points``) to the audit's measure (:func:`_radius_near`)."""
    for (t, _, _), r in zip(turns, _radius_near(points, [(a, b) for _, a, b in turns])):
        t.radius = r


def _min_radius(strands) -> float:
    rs = [_windowed_min_radius(s.points, s.closed) for s in strands]
    return min(rs, default=math.inf)


def strand_travel(strands) -> float:
    """Sum of straight travel moves between consecutive strands, mm (end of one to start of the next)."""
    if len(strands) < 2:
        return 0.0
    e = np.array([s.end for s in strands[:-1]])
    s = np.array([t.start for t in strands[1:]])
    return float(np.hypot(*(s - e).T).sum())


def _sample_polylines(polylines, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`cam.metrics.sample_polyline` (open) of many polylines at once: (positions (N, 2) mm, unit
    tangents (N, 2), samples per polyline (n,)), concatenated in order, the very floats each polyline's
    own call gives (every step element-wise; the arc lengths cumulated row by row in one zero-padded
    array, the segment search per polyline). The audit samples every road and connection, a few
    thousand polylines of ~40 points a set, where one call each was mostly NumPy's fixed cost."""
    from cam.metrics.paths import _EPS as _PATH_EPS

    if spacing <= 0:
        raise ValueError(f"spacing must be > 0 mm, not {spacing}")
    n = len(polylines)
    if not n:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.intp)
    raw = [np.asarray(q, dtype=float).reshape(-1, 2) for q in polylines]
    p = np.concatenate(raw)
    owner = np.repeat(np.arange(n), [len(q) for q in raw])
    # the metrics' _clean_path: no zero-length segment (a polyline's first point always kept)
    keep = np.r_[True, (np.linalg.norm(np.diff(p, axis=0), axis=1) > _PATH_EPS) | (owner[1:] != owner[:-1])]
    p, owner = p[keep], owner[keep]
    m = np.bincount(owner, minlength=n)
    start = np.r_[0, np.cumsum(m)[:-1]]
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)  # the steps across two polylines are not used
    s = np.zeros(len(p))
    inner = np.flatnonzero(owner[1:] == owner[:-1])  # segment i: point i to i + 1 of one polyline
    if len(inner):
        col = inner - start[owner[inner]]
        pad = np.zeros((n, int(m.max()) - 1))
        pad[owner[inner], col] = seg[inner]
        s[inner + 1] = np.cumsum(pad, axis=1)[owner[inner], col]
    ok = m >= 2
    length = np.where(ok, s[np.maximum(start + m - 1, 0)], 0.0)
    k = np.array([max(1, math.ceil(L / spacing)) if o else 0 for L, o in zip(length.tolist(), ok.tolist())],
                 dtype=np.intp)
    j = np.arange(int(k.sum())) - np.repeat(np.r_[0, np.cumsum(k)[:-1]], k)
    sk = (j + 0.5) * np.repeat(length / np.maximum(k, 1), k)
    at = np.empty(len(sk), dtype=np.intp)
    lo = np.r_[0, np.cumsum(k)[:-1]]
    for i in np.flatnonzero(ok).tolist():
        a, b = start[i], start[i] + m[i]
        g = slice(lo[i], lo[i] + k[i])
        at[g] = a + np.clip(np.searchsorted(s[a:b], sk[g], side="right") - 1, 0, m[i] - 2)
    d = p[at + 1] - p[at]
    seg_len = s[at + 1] - s[at]
    xy = p[at] + d * ((sk - s[at]) / seg_len)[:, None]
    return xy, d / seg_len[:, None], k
