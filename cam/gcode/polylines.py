"""Polyline tools for the writer: arc length, exact splits, decimation within a chord tolerance.

Points are (N, 2) mm; tolerances mm. :func:`polyline_from_curve` samples a parametric curve until no
chord is farther than the tolerance from it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import shapely


def cumulative_length(points: np.ndarray) -> np.ndarray:
    """(M,) arc length in mm at each vertex of an (M, 2) polyline, starting at 0."""
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return np.zeros(len(pts))
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])


def split_polyline(points: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Split an (M, 2) polyline at arc length ``s`` mm; both halves contain the split point."""
    pts = np.asarray(points, dtype=float)
    cum = cumulative_length(pts)
    s = min(max(float(s), 0.0), float(cum[-1]))
    k = int(np.searchsorted(cum, s, side="right")) - 1
    k = min(max(k, 0), len(pts) - 2)
    seg = cum[k + 1] - cum[k]
    t = 0.0 if seg <= 0 else (s - cum[k]) / seg
    q = pts[k] + t * (pts[k + 1] - pts[k])
    before = np.vstack([pts[: k + 1], q[None]])
    after = np.vstack([q[None], pts[k + 1:]])
    # drop the duplicate when the split lands on a vertex
    if np.allclose(before[-2], q, atol=1e-12, rtol=0):
        before = before[:-1] if len(before) > 2 else before
        before[-1] = q
    if len(after) > 2 and np.allclose(after[1], q, atol=1e-12, rtol=0):
        after = after[1:]
    return before, after


def simplify_polyline(points: np.ndarray, tol: float) -> np.ndarray:
    """Drop vertices whose removal keeps every dropped vertex within ``tol`` mm of the result.

    Douglas–Peucker (GEOS), so straight runs collapse to their ends while curved runs keep
    vertices in proportion to curvature. End points are kept exactly.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) <= 2:
        return pts
    out = np.asarray(shapely.simplify(shapely.LineString(pts), tol, preserve_topology=False).coords)
    if len(out) < 2:  # a closed path collapsed onto its start: keep its farthest point
        far = int(np.argmax(np.linalg.norm(pts - pts[0], axis=1)))
        out = np.vstack([pts[0], pts[far], pts[-1]])
    out[0], out[-1] = pts[0], pts[-1]
    return out


def simplify_polylines(polylines: list[np.ndarray], tol: float) -> list[np.ndarray]:
    """:func:`simplify_polyline` of each (M, 2) polyline, mm, in one GEOS call: the same arrays it gives
    one at a time (GEOS simplifies each geometry on its own), without the per-call overhead that
    dominates on the few-dozen-point roads of a plan."""
    pts = [np.asarray(p, dtype=float) for p in polylines]
    out = list(pts)
    long = [k for k, p in enumerate(pts) if len(p) > 2]
    if not long:
        return out
    counts = np.array([len(pts[k]) for k in long])
    lines = shapely.linestrings(np.concatenate([pts[k] for k in long]), indices=np.repeat(np.arange(len(long)), counts))
    coords, owner = shapely.get_coordinates(shapely.simplify(lines, tol, preserve_topology=False), return_index=True)
    bounds = np.searchsorted(owner, np.arange(len(long) + 1))
    for j, k in enumerate(long):
        p, simple = pts[k], coords[bounds[j]:bounds[j + 1]]
        if len(simple) < 2:  # a closed path collapsed onto its start: keep its farthest point
            far = int(np.argmax(np.linalg.norm(p - p[0], axis=1)))
            simple = np.vstack([p[0], p[far], p[-1]])
        simple[0], simple[-1] = p[0], p[-1]
        out[k] = simple
    return out


def polyline_from_curve(curve: Callable[[np.ndarray], np.ndarray], t0: float = 0.0, t1: float = 1.0,
                        tol: float = 0.01, n0: int = 16, max_points: int = 200_000) -> np.ndarray:
    """Sample a parametric curve into a polyline with chord error ≤ ``tol`` mm, adaptive to curvature.

    ``curve(t)`` maps an (N,) parameter array to (N, 2) points in mm. Segments whose points at
    1/4, 1/2 and 3/4 of their parameter span lie farther than ``tol`` from the chord are halved
    until none do (probing three points, not one, catches S-shaped segments).
    """
    t = np.linspace(t0, t1, n0 + 1)
    probes = np.array([0.25, 0.5, 0.75])
    while True:
        p = np.asarray(curve(t), dtype=float)
        a, b = p[:-1], p[1:]
        tm = t[:-1, None] + probes[None, :] * np.diff(t)[:, None]
        pm = np.asarray(curve(tm.ravel()), dtype=float).reshape(len(a), len(probes), 2)
        dev = _point_segment_distance(pm, a[:, None, :], b[:, None, :]).max(axis=1)
        bad = dev > tol
        if not bad.any() or len(t) >= max_points:
            return p
        t = np.sort(np.concatenate([t, 0.5 * (t[:-1] + t[1:])[bad]]))


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    den = np.maximum((ab * ab).sum(-1), 1e-300)
    u = np.clip(((p - a) * ab).sum(-1) / den, 0.0, 1.0)
    return np.linalg.norm(p - (a + u[..., None] * ab), axis=-1)
