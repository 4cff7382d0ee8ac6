"""Circular arcs (G2/G3 with I J) fitted to runs of polyline points within the chord tolerance.

Lengths mm, angles radians. Arcs flatter than :data:`MAX_ARC_RADIUS` stay G1 and arcs sweeping more
than :data:`MAX_ARC_SWEEP` are split (``process.arcs``, ``chord_tolerance`` are the options they tune).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cam.gcode.polylines import simplify_polyline


# Arcs flatter than this are emitted as G1: firmware arc code loses precision on huge radii.
MAX_ARC_RADIUS = 500.0  # mm
# Arcs sweeping more than this are split, keeping G2/G3 far from the full-circle ambiguity.
MAX_ARC_SWEEP = 1.5 * math.pi  # rad


@dataclass(frozen=True)
class PathMove:
    """One emitted extrusion move: a line (center None) or an arc (center, ccw), lengths mm."""

    end: tuple[float, float]
    length: float
    center: tuple[float, float] | None = None
    ccw: bool = False


def _circle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[tuple[float, float], float] | None:
    """Center and radius of the circle through three points (scalar math: three points only)."""
    ax, ay, bx, by, cx, cy = float(a[0]), float(a[1]), float(b[0]), float(b[1]), float(c[0]), float(c[1])
    # translate to c so the determinant is well conditioned far from the origin
    ax, ay, bx, by = ax - cx, ay - cy, bx - cx, by - cy
    d = 2.0 * (ax * by - ay * bx)
    scale = max(abs(ax), abs(ay), abs(bx), abs(by), 1e-12)
    if abs(d) < 1e-9 * scale * scale:
        return None
    aa, bb = ax * ax + ay * ay, bx * bx + by * by
    ux = (aa * by - bb * ay) / d
    uy = (bb * ax - aa * bx) / d
    return (ux + cx, uy + cy), math.hypot(ux, uy)


def _arc_through(pts: np.ndarray, tol: float) -> tuple[np.ndarray, float, float] | None:
    """(center, radius, sweep) of a circle carrying all of ``pts`` within ``tol`` mm, or None.

    The bound is |radial deviation| + largest sagitta between neighbouring points ≤ tol, so the arc
    stays within tol of the polyline between vertices too; the sweep must be monotone.
    """
    fit = _circle(pts[0], pts[len(pts) // 2], pts[-1])
    if fit is None:
        return None
    center, r = fit
    if r > MAX_ARC_RADIUS:
        return None
    rel = pts - center
    dev = np.abs(np.hypot(rel[:, 0], rel[:, 1]) - r).max()
    if dev > tol:
        return None
    u, v = rel[:-1], rel[1:]
    dphi = np.arctan2(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0], (u * v).sum(axis=1))
    sweep = float(dphi.sum())
    if not (np.all(dphi * math.copysign(1.0, sweep) > 0) and abs(sweep) <= MAX_ARC_SWEEP):
        return None
    sag = r * (1.0 - math.cos(float(np.abs(dphi).max()) / 2.0))
    if dev + sag > tol:
        return None
    return np.asarray(center), r, sweep


def fit_arcs(points: np.ndarray, tol: float) -> list[PathMove]:
    """Moves (G2/G3 arcs and G1 lines) reproducing an (M, 2) polyline within ``tol`` mm.

    The polyline is first decimated to within tol/4 (so dense input costs little), then fitted
    greedily from the start within the remaining 3/4 tol: each arc is grown by doubling its point
    count, then bisected back to the longest run that still fits (:func:`_arc_through`); points no
    arc of ≥ 3 points carries become lines, decimated with :func:`simplify_polyline`.
    """
    pts = simplify_polyline(np.asarray(points, dtype=float), 0.25 * tol)
    tol = 0.75 * tol
    n = len(pts)
    moves: list[PathMove] = []
    line_run = [0]  # vertex indices awaiting emission as G1

    def flush_lines(upto: int) -> None:
        idx = line_run + ([upto] if line_run[-1] != upto else [])
        if len(idx) > 1:
            seg = simplify_polyline(pts[idx], tol)
            for p, q in zip(seg[:-1], seg[1:]):
                moves.append(PathMove((float(q[0]), float(q[1])), float(np.linalg.norm(q - p))))
        line_run[:] = [upto]

    i = 0
    while i < n - 1:
        best, k = None, i + 2
        while k <= n - 1:
            fit = _arc_through(pts[i:k + 1], tol)
            if fit is None:
                break
            best = (k, fit)
            k = i + 2 * (k - i)
        if best is not None:
            lo, hi = best[0], min(k, n - 1) if k <= n - 1 else None
            if hi is None and lo < n - 1:  # doubling overshot the end: try the end itself
                fit = _arc_through(pts[i:n], tol)
                if fit is not None:
                    best, lo = (n - 1, fit), n - 1
                else:
                    hi = n - 1
            if hi is not None:
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    fit = _arc_through(pts[i:mid + 1], tol)
                    if fit is not None:
                        best, lo = (mid, fit), mid
                    else:
                        hi = mid
        if best is None:
            line_run.append(i + 1)
            i += 1
            continue
        j, (center, r, sweep) = best
        flush_lines(i)
        moves.append(PathMove((float(pts[j, 0]), float(pts[j, 1])), r * abs(sweep),
                              (float(center[0]), float(center[1])), sweep > 0))
        line_run[:] = [j]
        i = j
    flush_lines(n - 1)
    return moves


def sample_arc(start: np.ndarray, end: np.ndarray, center: np.ndarray, ccw: bool, step: float = 0.05) -> np.ndarray:
    """Points every ≤ ``step`` mm along the arc from ``start`` to ``end`` about ``center`` (G2 cw, G3 ccw)."""
    a0 = math.atan2(start[1] - center[1], start[0] - center[0])
    a1 = math.atan2(end[1] - center[1], end[0] - center[0])
    sweep = (a1 - a0) % (2 * math.pi) if ccw else -((a0 - a1) % (2 * math.pi))
    r = float(np.linalg.norm(np.asarray(start) - center))
    n = max(2, int(math.ceil(abs(sweep) * r / step)) + 1)
    ang = a0 + np.linspace(0.0, sweep, n)
    return np.c_[center[0] + r * np.cos(ang), center[1] + r * np.sin(ang)]
