"""Polylines as the metrics see them: printed vertices, arc length, near-uniform arc-length samples.

Points are (P, 2) mm, arc lengths mm, tangents unit vectors. :func:`_cached` is the per-plan memo every
metric shares (results keyed by the identity of the objects they were computed from).
"""

from __future__ import annotations

import math

import numpy as np


_EPS = 1e-12


def _clean_path(points: np.ndarray, closed: bool) -> np.ndarray:
    """The polyline as printed, (P, 2) mm, without zero-length segments; closed paths repeat the start."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) > 1:
        keep = np.r_[True, np.linalg.norm(np.diff(p, axis=0), axis=1) > _EPS]
        p = p[keep]
    if closed and len(p) > 2:
        if np.linalg.norm(p[-1] - p[0]) <= _EPS:
            p = p[:-1]
        p = np.vstack([p, p[:1]])
    return p


def _arc_length(path: np.ndarray) -> np.ndarray:
    """Cumulative arc length at each vertex, (P,) mm, starting at 0."""
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]


def sample_polyline(points, spacing: float, closed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Near-uniform arc-length samples of a polyline and the unit tangent there.

    The polyline (length L mm) is cut into K = ceil(L / spacing) equal pieces and sampled at their
    midpoints, so samples never sit on a vertex (where the tangent is undefined) and are at most
    ``spacing`` mm apart.

    Args:
        points: (M, 2) vertices, mm, in printing order.
        spacing: largest distance between samples along the curve, mm (> 0).
        closed: the polyline returns from its last vertex to its first.

    Returns:
        ``(xy, tangents)``: (K, 2) sample positions, mm, and (K, 2) unit tangents in printing
        direction. Both are empty (0, 2) for a polyline of zero length.
    """
    if spacing <= 0:
        raise ValueError(f"spacing must be > 0 mm, not {spacing}")
    path = _clean_path(points, closed)
    if len(path) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    s = _arc_length(path)
    length = s[-1]
    k = max(1, math.ceil(length / spacing))
    sk = (np.arange(k) + 0.5) * (length / k)
    seg = np.clip(np.searchsorted(s, sk, side="right") - 1, 0, len(path) - 2)
    d = path[seg + 1] - path[seg]
    seg_len = s[seg + 1] - s[seg]
    xy = path[seg] + d * ((sk - s[seg]) / seg_len)[:, None]
    return xy, d / seg_len[:, None]


def _cached(memo: dict | None, tag, objs: tuple, compute):
    """``compute()``, or what it returned before for the same objects (by identity) when ``memo`` (a
    dict the caller keeps across the layers of one plan, where layers print the same strands) has it.
    The objects are kept with the value, so their ids stay theirs while the memo lives."""
    if memo is None:
        return compute()
    key = (tag, *map(id, objs))
    hit = memo.get(key)
    if hit is None or any(a is not b for a, b in zip(hit[0], objs)):
        hit = memo[key] = (objs, compute())
    return hit[1]
