"""Connections between offsets under the minimum turning radius: U-turns (semicircles, omegas), skips, lanes.

**Turns** respect the minimum turning radius r_min. A U-turn between ends ``s`` mm apart is a
semicircle of radius s/2 when s ≥ 2·r_min. Tighter neighbours follow ``turn_policy``:
``"loop"`` (an omega: three arcs of radius r_min, bulging beyond the ends and possibly out of the
part), ``"skip"`` (each family's offsets are visited in an interleaved order whose consecutive
offsets are ≥ 2·r_min apart, so every turn is a semicircle of radius ≥ r_min; the turns of one end
then cross each other beyond the ends), ``"cut"`` (no turn: the strand ends), or ``"auto"``: every
candidate of every kind (U-turns of both kinds, lanes, bridges, joins, links) is realised and priced
(:mod:`cam.ordering.audit`) and the connections are admitted cheapest first while the walk that uses
them keeps within the layer's damage budget; r_min is kept by every connection. Lane changes between
rings of closed families are cosine-profile blends of the two offsets (:mod:`cam.ordering.realiser`),
:func:`_lane_length` long so that the added lateral curvature stays within r_min.

Units: mm and radians.
"""

from __future__ import annotations

import math

import numpy as np

from cam.ordering.options import _EPS, RADIUS_SLACK


def _tight(gap: float, r_min: float | None) -> bool:
    return r_min is not None and gap < 2.0 * r_min * (1.0 - RADIUS_SLACK)


def _uturn_steps(w: float, r_min: float | None, policy: str | None, max_dk: int) -> set:
    """Offset-index steps a U-turn between piece ends may make under ``policy``."""
    if not _tight(w, r_min):
        return {1}
    if policy == "cut":
        return set()
    if policy in ("skip", "auto"):
        m = int(math.ceil(2.0 * r_min * (1.0 - RADIUS_SLACK) / w - 1e-9))
        return set(range(m, min(max_dk, 2 * m + 1) + 1)) | ({1} if policy == "auto" else set())
    return {1}


def skip_sequences(positions, min_gap: float, node_budget: int = 20000) -> list[list[int]]:
    """Order offsets so consecutive ones are at least ``min_gap`` mm apart, visiting all.

    ``positions`` are the offsets' signed distances (mm). Returns index sequences covering every
    offset once: one sequence when a Hamiltonian path exists (depth-first search, fewest onward
    choices first, then the smallest gap — compact turns), else a greedy cover whose every extra
    sequence costs a cut. Deterministic.
    """
    pos = np.asarray(positions, dtype=float)
    n = len(pos)
    if n == 0:
        return []
    ok = np.abs(pos[:, None] - pos[None, :]) >= min_gap * (1.0 - 1e-9)
    gap = np.abs(pos[:, None] - pos[None, :])
    order = np.argsort(pos, kind="stable")
    budget = [node_budget]

    def dfs(path, used):
        if len(path) == n:
            return path
        if budget[0] <= 0:
            return None
        budget[0] -= 1
        last = path[-1]
        cand = [j for j in np.flatnonzero(ok[last] & ~used)]
        cand.sort(key=lambda j: (int((ok[j] & ~used).sum()), gap[last, j], j))
        for j in cand:
            used[j] = True
            path.append(int(j))
            res = dfs(path, used)
            if res is not None:
                return res
            path.pop()
            used[j] = False
        return None

    for start in list(order[:1]) + list(order[-1:]) + list(order[1:-1]):
        used = np.zeros(n, bool)
        used[start] = True
        res = dfs([int(start)], used)
        if res is not None:
            return [res]
        if budget[0] <= 0:
            break
    used = np.zeros(n, bool)
    out = []
    for start in order:
        if used[start]:
            continue
        seq = [int(start)]
        used[start] = True
        while True:
            cand = np.flatnonzero(ok[seq[-1]] & ~used)
            if not cand.size:
                break
            j = int(cand[np.argmin(gap[seq[-1], cand] + 1e-9 * cand)])
            seq.append(j)
            used[j] = True
        out.append(seq)
    return out


def _arc_points(center, radius, a0, a1, tol):
    """Points on a circular arc from angle a0 to a1 (radians, signed sweep), excluding the start."""
    sweep = a1 - a0
    step = 2.0 * math.acos(max(-1.0, 1.0 - tol / radius)) if radius > tol else math.pi / 2
    n = max(2, int(math.ceil(abs(sweep) / max(step, 1e-6))))
    a = a0 + sweep * np.arange(1, n + 1) / n
    return np.asarray(center) + radius * np.stack([np.cos(a), np.sin(a)], axis=1)


def _uturn(e0, e1, v, r_min, loop: bool, tol: float):
    """U-turn from end e0 (arriving along unit v) to end e1 (leaving along -v).

    A semicircle on the chord e0–e1 when it is at least 2·r_min (or no r_min / no loop); otherwise,
    with ``loop``, an omega of three arcs of radius r_min. Returns (points excluding e0, kind, radius).
    """
    e0, e1, v = np.asarray(e0, float), np.asarray(e1, float), np.asarray(v, float)
    chord = e1 - e0
    s = float(np.hypot(*chord))
    uy = chord / s if s > _EPS else np.array([-v[1], v[0]])
    # the semicircle's side is along v; make (v, uy) orthonormal in case v is not exactly normal
    vx = v - uy * float(v @ uy)
    vx /= max(float(np.hypot(*vx)), _EPS)
    if r_min is None or not loop or s >= 2.0 * r_min * (1.0 - RADIUS_SLACK):
        rho = s / 2.0
        c = e0 + chord / 2.0
        phi = np.arange(1, 1 + max(2, int(math.ceil(math.pi / (2.0 * math.acos(max(-1.0, 1.0 - tol / max(rho, tol))))))))
        phi = math.pi * phi / phi[-1]
        pts = c + rho * (-uy[None, :] * np.cos(phi)[:, None] + vx[None, :] * np.sin(phi)[:, None])
        pts[-1] = e1
        return pts, "semicircle", rho
    r = float(r_min)

    def world(q):
        q = np.atleast_2d(q)
        return e0 + q[:, :1] * vx + q[:, 1:2] * uy

    # local frame: x along v, y toward e1; arcs: right turn around C1, left around C2, right around C3
    c1 = np.array([0.0, -r])
    c3 = np.array([0.0, s + r])
    c2 = np.array([math.sqrt(max(4 * r * r - (r + s / 2.0) ** 2, 0.0)), s / 2.0])
    t1 = 0.5 * (c1 + c2)
    t2 = 0.5 * (c2 + c3)
    ang = lambda c, p: math.atan2(p[1] - c[1], p[0] - c[0])  # noqa: E731
    a10, a11 = math.pi / 2, ang(c1, t1)
    if a11 > a10:
        a11 -= 2 * math.pi  # clockwise
    a20, a21 = ang(c2, t1), ang(c2, t2)
    while a21 <= a20:
        a21 += 2 * math.pi  # counter-clockwise
    a30, a31 = ang(c3, t2), -math.pi / 2
    while a31 >= a30:
        a31 -= 2 * math.pi  # clockwise
    loc = np.vstack([_arc_points(c1, r, a10, a11, tol), _arc_points(c2, r, a20, a21, tol),
                     _arc_points(c3, r, a30, a31, tol)])
    pts = world(loc)
    pts[-1] = e1
    return pts, "omega", r


def _staggered_uturn(e0, e1, v, r_min, loop: bool, tol: float):
    """U-turn from e0 (arriving along unit v) to e1 (leaving along -v) when e1 is not level with e0:
    the end that lies behind is prolonged straight (along v) to the other's level, then :func:`_uturn`.
    Returns (points excluding e0, kind, radius)."""
    e0, e1, v = np.asarray(e0, float), np.asarray(e1, float), np.asarray(v, float)
    delta = float((e1 - e0) @ v)
    if abs(delta) <= 1e-6:
        return _uturn(e0, e1, v, r_min, loop, tol)
    front = max(delta, 0.0)
    a = e0 + front * v
    b = e1 + (front - delta) * v
    pts, kind, rad = _uturn(a, b, v, r_min, loop, tol)
    parts = [a[None, :]] if front > 1e-9 else []
    parts.append(pts)
    if front - delta > 1e-9:
        parts.append(e1[None, :])
    return np.vstack(parts), kind, rad


def _lane_length(span: float, r_min: float | None, kappa: float) -> float | None:
    """Arc length (mm) of a cosine lane change by ``span`` mm keeping radius ≥ r_min on a road of
    curvature up to ``kappa`` (1/mm): lateral curvature span·π²/(2L²) ≤ 0.75·(1/r_min − κ) (the margin
    keeps the windowed radius of :func:`cam.metrics.turning_radii` within r_min too)."""
    r = r_min if r_min is not None else max(span, 1e-3)
    room = 1.0 / r - kappa
    if room <= 0.0:
        return None
    return math.sqrt(span * math.pi ** 2 / 2.0 / (0.75 * room))
