"""Strands across layers: seam rotation (:func:`rotate_starts`), strand reversal and rolling, and layer
continuation (:func:`link_layers`: a layer's last strand carrying on into the next without a cut).

Units: mm and radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from cam.ordering.options import _EPS
from cam.strands import FIBER, Strand


def rotate_starts(strands, layer_index: int, fraction: float) -> list[Strand]:
    """Rotate every closed strand's start by ``layer_index · fraction`` of its length (mod 1).

    The hook the alternation stage uses to stagger seams: ``fraction = 0.5`` puts the seams of
    consecutive layers on opposite sides of each ring. A point is inserted at the new start, so
    the geometry is unchanged; open strands (including spirals through several rings) are
    returned as they are. Returns new strands.
    """
    out = []
    phase = float(layer_index) * float(fraction) % 1.0
    for s in strands:
        if not s.closed or len(s.points) < 3 or phase == 0.0:
            out.append(s)
            continue
        path = s.path()
        cum = np.r_[0.0, np.cumsum(np.hypot(*np.diff(path, axis=0).T))]
        target = phase * cum[-1]
        j = int(np.clip(np.searchsorted(cum, target, side="right") - 1, 0, len(path) - 2))
        frac = (target - cum[j]) / max(cum[j + 1] - cum[j], _EPS)
        p = path[j] + frac * (path[j + 1] - path[j])
        pts = np.vstack([p, path[j + 1:-1], path[: j + 1]])
        if np.hypot(*(pts[-1] - pts[0])) <= 1e-9 or np.hypot(*(pts[1] - pts[0])) <= 1e-9:
            pts = np.vstack([path[j + 1:-1], path[: j + 1]]) if frac >= 1 - 1e-9 else pts[:-1]
        m = len(s.points)
        conns = sorted((c - (j + 1) + 1) % len(pts) for c in s.connections) if m else []
        out.append(replace(s, points=pts, connections=conns))
    return out


def _reverse(s: Strand) -> Strand:
    m = len(s.points)
    if s.closed:
        pts = np.vstack([s.points[:1], s.points[:0:-1]])
        conns = sorted((m - c) % m for c in s.connections)
    else:
        pts = s.points[::-1]
        conns = sorted(m - 1 - c for c in s.connections)
    return replace(s, points=pts.copy(), connections=conns)


def _roll(s: Strand, j: int) -> Strand:
    m = len(s.points)
    return replace(s, points=np.roll(s.points, -j, axis=0), connections=sorted((c - j) % m for c in s.connections))


def _dir(a, b) -> np.ndarray | None:
    v = np.asarray(b, float) - np.asarray(a, float)
    n = float(np.hypot(*v))
    return v / n if n > 1e-9 else None


def _end_tangent(s: Strand) -> np.ndarray | None:
    p = s.path()
    for i in range(len(p) - 1, 0, -1):
        t = _dir(p[i - 1], p[-1])
        if t is not None:
            return t
    return None


def _start_tangent(s: Strand) -> np.ndarray | None:
    p = s.path()
    for i in range(1, len(p)):
        t = _dir(p[0], p[i])
        if t is not None:
            return t
    return None


def _angle(a, b) -> float:
    return math.acos(float(np.clip(a @ b, -1.0, 1.0)))


def can_continue(prev: Strand, nxt: Strand, r_min: float, layer_height: float, tol: float | None = None) -> bool:
    """Whether ``nxt`` (next layer) can carry on from ``prev``'s end without a cut.

    Rule: the XY distance d from prev's end to nxt's start is ≤ ``tol`` (default 2·r_min, the
    writer's own limit), and the turning from prev's end direction through the join to nxt's start
    direction is at most ℓ / r_min, with ℓ = max(d, layer_height) the length over which the fiber
    bends at the layer change: a turn no tighter than r_min on average. Lengths mm.
    """
    if prev.kind != FIBER or nxt.kind != FIBER or len(prev.points) < 2 or len(nxt.points) < 2:
        return False
    tol = 2.0 * r_min if tol is None else tol
    d = float(np.hypot(*(nxt.start - prev.end)))
    if d > tol:
        return False
    t1, t2 = _end_tangent(prev), _start_tangent(nxt)
    if t1 is None or t2 is None:
        return False
    j = _dir(prev.end, nxt.start)
    turn = _angle(t1, t2) if j is None else _angle(t1, j) + _angle(j, t2)
    return turn * r_min <= max(d, float(layer_height)) + 1e-12


@dataclass
class ContinuationReport:
    """Layer continuations and the fiber cuts they leave.

    Attributes:
        continuations: number of layer changes printed without a cut.
        cuts_per_layer: fiber cuts issued in each layer (fiber strands not continuing).
        cuts_total: cuts for the whole part (sum of ``cuts_per_layer``).
        strands_per_layer: strands in each layer.
    """

    continuations: int
    cuts_per_layer: list[int]
    cuts_total: int
    strands_per_layer: list[int]


def link_layers(layers, r_min: float, layer_heights, tol: float | None = None, enabled: bool = True):
    """Let each layer's last strand carry on into the next layer where :func:`can_continue` allows.

    For each layer change the next layer's fiber strands are tried as printed, reversed (open ones)
    and started at their nearest vertex (closed ones); the feasible variant with the shortest join
    is moved to the front of the next layer and the previous strand gets
    ``continues_to_next_layer = True``. ``layers`` is a list of strand lists (not modified);
    ``layer_heights`` a float or one per layer (mm). ``enabled=False`` only counts cuts.
    Returns (new layers, :class:`ContinuationReport`).
    """
    out = [[replace(s, continues_to_next_layer=False) for s in layer] for layer in layers]
    hs = [float(layer_heights)] * len(out) if np.isscalar(layer_heights) else [float(h) for h in layer_heights]
    conts = 0
    for li in range(len(out) - 1):
        if not enabled or not out[li] or not out[li + 1]:
            continue
        prev = out[li][-1]
        if prev.kind != FIBER:
            continue
        best = None
        for j, s in enumerate(out[li + 1]):
            if s.kind != FIBER:
                continue
            variants = [s]
            if s.closed:
                k = int(np.argmin(np.hypot(*(s.points - prev.end).T)))
                variants.append(_roll(s, k))
            else:
                variants.append(_reverse(s))
            for v in variants:
                dd = float(np.hypot(*(v.start - prev.end)))
                if (best is None or dd < best[0] - 1e-12) and can_continue(prev, v, r_min, hs[li + 1], tol):
                    best = (dd, j, v)
        if best is None:
            continue
        _, j, v = best
        rest = out[li + 1][:j] + out[li + 1][j + 1:]
        out[li + 1] = [v] + rest
        out[li][-1] = replace(prev, continues_to_next_layer=True)
        conts += 1
    cuts = [sum(1 for s in layer if s.kind == FIBER and not s.continues_to_next_layer) for layer in out]
    return out, ContinuationReport(conts, cuts, int(sum(cuts)), [len(layer) for layer in out])
