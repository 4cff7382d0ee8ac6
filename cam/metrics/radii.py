"""Turning radius of a road at each vertex, mm, from circles through neighbours ±window/2 of arc length apart.

:data:`RADIUS_WINDOW` (mm) is the default ``window`` of :func:`turning_radii` and
:func:`min_turning_radius`; the overlap count of :mod:`cam.metrics.footprints` uses a window of w/2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from cam.metrics.paths import _EPS, _cached, _clean_path
from cam.strands import Strand


#: Default arc-length window of the turning-radius estimate, mm (neighbours at ±window/2).
RADIUS_WINDOW = 1.0


def _open_turning_radii(path: np.ndarray, starts: np.ndarray, counts: np.ndarray,
                        h: np.ndarray, at: slice = slice(None)) -> np.ndarray:
    """:func:`turning_radii` ``(p, window=2 h[k])`` of many open polylines at once, concatenated, mm.

    Polyline k is ``path[starts[k] : starts[k] + counts[k]]`` (mm, no zero-length segment, as
    :func:`_clean_path` and :func:`_coverage_path` give them, at least 3 vertices). :func:`turning_radii`
    is this on one polyline; batched, each polyline gets the floats it gets alone: every step is
    element-wise, and the two that are not, arc length and the neighbour search, run per polyline.
    ``at``: the vertices (of ``path``) whose radii are returned, e.g. a closed path's middle period.
    """
    n = len(path)
    sel = np.arange(n)[at]
    owner = np.repeat(np.arange(len(counts)), counts)[sel]
    hv = h[owner]
    first, last = starts[owner], (starts + counts - 1)[owner]
    d = np.linalg.norm(np.diff(path, axis=0), axis=1)  # entries across two polylines are not used
    s = np.empty(n)
    right_lo, left_hi, right_hi = (np.empty(len(sel), dtype=np.intp) for _ in range(3))
    s[starts] = 0.0
    for a, m in zip(starts.tolist(), counts.tolist()):
        np.cumsum(d[a : a + m - 1], out=s[a + 1 : a + m])
    sc = s[sel]
    # neighbours' arc lengths, clipped to the polyline
    lo = np.clip(sc - hv, s[first], s[last])
    hi = np.clip(sc + hv, s[first], s[last])
    group = np.searchsorted(sel, np.r_[starts, n]).tolist()  # each polyline's entries of sel
    for k, (a, m) in enumerate(zip(starts.tolist(), counts.tolist())):
        g = slice(group[k], group[k + 1])
        sk = s[a : a + m]
        right_lo[g] = sk.searchsorted(lo[g], side="right")
        left_hi[g] = sk.searchsorted(hi[g], side="left")
        right_hi[g] = sk.searchsorted(hi[g], side="right")
    seg_len = np.diff(s)

    def neighbour(target, v, snap, right):
        seg = np.clip(right - 1, first, last - 1)
        frac = (target - s[seg]) / seg_len[seg]
        interp = path[seg] + (path[seg + 1] - path[seg]) * frac[:, None]
        return np.where(snap[:, None], path[v], interp)

    v = first + right_lo - 1  # last vertex at or before s - h
    a = neighbour(lo, v, (sc - s[v]) <= 2 * hv, first + right_lo)
    v = np.minimum(first + left_hi, last)  # first vertex at or after s + h
    c = neighbour(hi, v, (s[v] - sc) <= 2 * hv, first + right_hi)
    return _circum_radius(a, path[sel], c)


def turning_radii(points, closed: bool = False, window: float = RADIUS_WINDOW) -> np.ndarray:
    """Turning radius at each vertex of a polyline, (K,) mm, from circumscribed circles.

    At vertex i (arc length s) the radius is that of the circle through three points: the vertex
    and one neighbour on each side about h = window/2 away along the curve. Each neighbour is the
    nearest vertex at least h away when that vertex is within 2h (exact for vertices sampled on a
    curve, however dense), otherwise the point exactly h along the segment (so a corner between long
    segments reads as tight, h/√2 for a right angle, as the nozzle really turns there).
    Because the neighbours are chosen by arc length, dense sampling does not turn vertex noise into
    curvature noise. For an open polyline the end vertices, and neighbours that would fall beyond an
    end, use the end point; radii at the two ends are ``inf``.

    Args:
        points: (M, 2) vertices, mm.
        closed: the polyline returns to its first vertex.
        window: arc length spanned by the three points, mm; should be small against the radii of
            interest (the estimate averages curvature over it) and larger than the sampling noise.

    Returns:
        (K,) radii, mm, one per distinct vertex (K = M without repeated points); ``inf`` where the
        three points are collinear.
    """
    if window <= 0:
        raise ValueError(f"window must be > 0 mm, not {window}")
    path = _clean_path(points, closed)
    if closed and len(path) > 3:
        core = path[:-1]
        n = len(core)
        ext = np.vstack([core, core, core, core[:1]])  # three periods, the middle one is measured
        return _open_turning_radii(ext, np.array([0]), np.array([len(ext)]), np.array([window / 2]),
                                   at=slice(n, 2 * n))
    if len(path) < 3:
        return np.full(len(path), np.inf)
    return _open_turning_radii(path, np.array([0]), np.array([len(path)]), np.array([window / 2]))


def _min_turning_radii(strands: Sequence[Strand], window: float = RADIUS_WINDOW) -> np.ndarray:
    """Each strand's smallest :func:`turning_radii` ``(s.points, s.closed, window)``, (n,) mm (inf for a
    straight or degenerate one), all in one :func:`_open_turning_radii` call: the floats each strand's
    own call gives (a closed one measured on its tripled ring, as there), without NumPy's fixed cost
    per call, which is most of the work on a plan's thousand-odd short roads."""
    out = np.full(len(strands), np.inf)
    paths, where, parts = [], [], []  # the polylines measured, and per strand its slice of their radii
    at = 0
    for k, st in enumerate(strands):
        path = _clean_path(st.points, st.closed)
        if st.closed and len(path) > 3:
            core = path[:-1]
            n = len(core)
            paths.append(np.vstack([core, core, core, core[:1]]))
            parts.append((k, at + n, at + 2 * n))
        elif len(path) >= 3:
            paths.append(path)
            parts.append((k, at, at + len(path)))
        else:
            continue
        where.append(len(paths[-1]))
        at += len(paths[-1])
    if not paths:
        return out
    counts = np.array(where)
    radii = _open_turning_radii(np.concatenate(paths), np.r_[0, np.cumsum(counts)[:-1]], counts,
                                np.full(len(counts), window / 2))
    for k, a, b in parts:
        out[k] = radii[a:b].min()
    return out


def _circum_radius(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Radius (mm) of the circle through each row's three points; ``inf`` where they are collinear
    (cross ~ 0 relative to the triangle's size) or b coincides with a neighbour (a degenerate end),
    0 where the path doubles back on itself (a and c coincide: a hairpin, not a straight line)."""
    ab = np.linalg.norm(b - a, axis=1)
    bc = np.linalg.norm(c - b, axis=1)
    ca = np.linalg.norm(a - c, axis=1)
    cross = np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ab * bc * ca / (2 * cross)
    r[~np.isfinite(r) | (cross <= 1e-12 * np.maximum(ab * bc, _EPS))] = np.inf
    r[ca <= 1e-9 * np.maximum(ab, bc)] = 0.0
    r[(ab <= _EPS) | (bc <= _EPS)] = np.inf
    return r


def min_turning_radius(
    strands: Sequence[Strand], window: float = RADIUS_WINDOW, kind: str | None = None
) -> float:
    """Smallest :func:`turning_radii` over the strands (optionally only one ``kind``), mm; inf if none."""
    return _min_turning_radius([s for s in strands if kind is None or s.kind == kind], window)


def _min_turning_radius(strands: Sequence[Strand], window: float, memo: dict | None = None) -> float:
    tag = ("radius", window)
    if memo is None:
        todo = strands
    else:  # the strands _cached will compute, measured together
        todo = [s for s in strands if (hit := memo.get((tag, id(s)))) is None or hit[0][0] is not s]
    fresh = dict(zip(map(id, todo), _min_turning_radii(todo, window).tolist()))
    return min((_cached(memo, tag, (s,), lambda: fresh[id(s)]) for s in strands), default=math.inf)
