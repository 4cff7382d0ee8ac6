"""The lateral phase of a member's roads: a strip model of its half-width profile scores the phases
:data:`PHASE_STEPS` (covered width less :data:`PHASE_OUTSIDE_WEIGHT` × overhang), and a stroke's root is
fitted to its centre line moved by the phase chosen (ramped between members). Units: mm (scores mm²).
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from cam.seeding.options import PHASE_FIT_SLACK, PHASE_MIN_GAIN, PHASE_OUTSIDE_WEIGHT, PHASE_STEPS, SeedOptions
from cam.seeding.roots import _cum, fit_root, _rownorm, _tangents
from geometry.bezier import Spline


def _strip_cover(radius: np.ndarray, phase: np.ndarray, w: float, margin: float,
                 k_range: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Strip model of a member: (covered, outside), each (P, N) mm, the width of a strip of
    half-width ``radius`` (N,) that roads of width w centred at phase + k·w (k in ``k_range``)
    cover, and the width of those roads beyond its edges, for each phase (P,). A road is laid
    only where its centre line keeps ``margin`` from both edges, as the packer keeps it."""
    r = np.asarray(radius, float)[None, :]
    d = np.asarray(phase, float)[:, None]
    reach = r - margin
    k_hi = np.minimum(np.floor((reach - d) / w), k_range[1])
    k_lo = np.maximum(np.ceil((-reach - d) / w), k_range[0])
    top = d + k_hi * w + 0.5 * w
    bottom = d + k_lo * w - 0.5 * w
    some = k_hi >= k_lo
    covered = np.where(some, np.maximum(np.minimum(r, top) - np.maximum(-r, bottom), 0.0), 0.0)
    outside = np.where(some, np.maximum(top - r, 0.0) + np.maximum(-r - bottom, 0.0), 0.0)
    return covered, outside


def _arc_weights(points: np.ndarray) -> np.ndarray:
    """(N,) arc length (mm) each polyline sample stands for: half of each adjacent segment."""
    if len(points) < 2:
        return np.zeros(len(points))
    seg = _rownorm(np.diff(points, axis=0))
    return np.r_[0.5 * seg, 0.0] + np.r_[0.0, 0.5 * seg]


def _best_phase(covers: np.ndarray, area: float, phases: np.ndarray) -> float:
    """The phase (mm) of best strip score (``covers`` (P,), mm²), the smallest of equals, or 0
    when it gains no more than :data:`PHASE_MIN_GAIN` of the strip ``area`` (mm²)."""
    best = int(np.argmax(covers))
    if best == 0 or covers[best] - covers[0] <= PHASE_MIN_GAIN * max(area, 1e-12):
        return 0.0
    return float(phases[best])


def _phase_scores(radius: np.ndarray, weight: np.ndarray, opts: SeedOptions,
                  k_range: tuple[int, int]) -> tuple[np.ndarray, float]:
    """Strip-model score (mm²) of each of :data:`PHASE_STEPS` for one member of half-width ``radius``
    (N,) mm with sample arc-length ``weight`` (N,) mm — covered area less :data:`PHASE_OUTSIDE_WEIGHT`
    × the area hanging over its edges — and the member's strip area (mm²)."""
    covered, outside = _strip_cover(radius, opts.w * np.asarray(PHASE_STEPS), opts.w, opts.margin, k_range)
    return (covered - PHASE_OUTSIDE_WEIGHT * outside) @ weight, float(np.dot(2.0 * np.asarray(radius, float), weight))


def _phase_profile(pieces: list[np.ndarray], radii: list[np.ndarray], closed: bool, opts: SeedOptions,
                   m: int) -> np.ndarray:
    """Lateral phase δ (mm) at every sample of a stroke's centre line (its ``pieces``, one per
    member, concatenated): the stroke's offsets sit at δ + k·w from the centre line.

    Each member takes the phase of :data:`PHASE_STEPS` whose roads cover the most of it, judged
    from its half-width profile (strip model, :func:`_strip_cover`, weighted by arc length): a
    member about 2 w wide holds 4 roads at ±w/2, ±3w/2 but only 3 centred ones; one about 3 w
    wide keeps 3 centred roads. Of the equivalent phases ±δ + j·w each member takes the one
    nearest its predecessor's, and the phase changes between members along a cosine ramp
    centred on the junction gap, long enough (``max(6 w, 2 r_min)``) that the root's S-bend
    turns far wider than r_min. A closed stroke takes one phase (its root must close)."""
    w = opts.w
    phases = w * np.asarray(PHASE_STEPS)
    k_range = (-(m + 2), m + 1)
    scores = [_phase_scores(r, _arc_weights(p), opts, k_range) for p, r in zip(pieces, radii)]
    covers, areas = [c for c, _ in scores], [a for _, a in scores]
    n = sum(len(p) for p in pieces)
    if closed or len(pieces) == 1:
        return np.full(n, _best_phase(np.sum(covers, axis=0), float(sum(areas)), phases))
    chosen = []
    for cov, area in zip(covers, areas):
        d = _best_phase(cov, area, phases)
        if chosen:
            prev = chosen[-1]
            cands = [sign * d + j * w for sign in (1.0, -1.0)
                     for j in range(int(math.floor(prev / w)) - 1, int(math.floor(prev / w)) + 3)]
            d = min(cands, key=lambda c: (round(abs(c - prev), 9), abs(c)))
        chosen.append(d)
    if not any(chosen):
        return np.zeros(n)
    pts = np.vstack(pieces)
    s = _cum(pts)
    ramp = max(6.0 * w, 2.0 * float(opts.root_radius))
    delta = np.full(n, chosen[0])
    first = 0
    for i in range(1, len(pieces)):
        first += len(pieces[i - 1])
        step = chosen[i] - chosen[i - 1]
        if step == 0:
            continue
        mid = 0.5 * (s[first - 1] + s[first])
        x = np.clip((s - mid) / ramp + 0.5, 0.0, 1.0)
        delta += step * 0.5 * (1.0 - np.cos(math.pi * x))
    return delta


def _displace(points: np.ndarray, distance: np.ndarray, closed: bool, window: float) -> np.ndarray:
    """A polyline (mm) with sample i moved ``distance[i]`` mm to the left of its direction of
    travel, along the normal of its tangent smoothed over ±``window`` mm (a wide window, so the
    normal turns slowly and the moved line does not fold at a kink; a closed polyline may
    repeat its first point at the end, which moves with it)."""
    p = np.asarray(points, float)
    d = np.broadcast_to(np.asarray(distance, float), (len(p),))
    if len(p) < 2 or not d.any():
        return p
    again = closed and len(p) > 2 and np.allclose(p[0], p[-1])
    q = p[:-1] if again else p
    t = _tangents(q, _cum(q), window, closed, 0.0)
    out = q + d[:len(q), None] * np.column_stack([-t[:, 1], t[:, 0]])
    return np.vstack([out, out[:1]]) if again else out


def _fit_stroke(pts: np.ndarray, closed: bool, required, opts: SeedOptions, memo: dict | None = None):
    """:func:`fit_root` of a stroke's centre line (mm; a closed one may repeat its first point at
    the end), or None when it has no length. ``memo``: fits made before for the same line and
    required knots (the configurations of one slice fit the same strokes); a copy is returned."""
    if closed and len(pts) > 2 and np.allclose(pts[0], pts[-1]):
        pts = pts[:-1]
    key = (np.ascontiguousarray(pts).tobytes(), len(pts), bool(closed), tuple(float(r) for r in required))
    if memo is not None and key in memo:
        hit = memo[key]
        return None if hit is None else (hit[0].copy(), hit[1].copy())
    try:
        got = fit_root(pts, closed, opts.fit_tolerance, opts.max_knots, required=required,
                       min_radius=opts.root_radius)
    except ValueError:
        got = None
    if memo is not None:
        memo[key] = None if got is None else (got[0].copy(), np.array(got[1]))
    return got


def _fits_as_well(moved_root: Spline, moved: np.ndarray, root: Spline, pts: np.ndarray, w: float) -> bool:
    """Whether a root fitted to a line moved by the phase (mm) fits it about as well (within
    :data:`PHASE_FIT_SLACK` w, Hausdorff) as the centred root fits the centre line ``pts``."""
    return _fit_deviation(moved_root, moved) <= _fit_deviation(root, pts) + PHASE_FIT_SLACK * w


def _fit_deviation(spline: Spline, pts: np.ndarray) -> float:
    """Hausdorff distance (mm) between a polyline and a spline (sampled 16 per segment): a
    root that leaves its line, or makes a loop the line does not, is that far off."""
    dense, _ = spline.sample(16)
    if spline.closed:
        dense = np.vstack([dense, dense[:1]])
    return float(shapely.hausdorff_distance(shapely.LineString(pts), shapely.LineString(dense)))


def _phase_offsets(delta: np.ndarray, weight: np.ndarray, m: int, w: float) -> tuple[tuple[int, ...], list[int]]:
    """Offset indices of a stroke whose root runs ``delta`` (N,) mm left of its centre line, and
    their packing order: the indices reach (m + 1)·w beyond the centre line on both sides
    everywhere; inner roads (nearest the centre line, arc-length weighted mean over the stroke
    with sample ``weight`` (N,)) first, the left one of two equally near first. With δ = 0 this
    is -(m + 1)..m + 1 in the order 0, 1, -1, 2, -2, ..."""
    delta = np.asarray(delta, float)
    lo = -(m + 1) - int(math.ceil(float(delta.max()) / w - 1e-9))
    hi = (m + 1) + int(math.ceil(-float(delta.min()) / w - 1e-9))
    ks = tuple(range(lo, hi + 1))
    wt = np.asarray(weight, float)
    wt = wt / wt.sum() if wt.sum() > 0 else np.full(len(delta), 1.0 / max(len(delta), 1))
    near = {k: round(float(np.dot(np.abs(delta + k * w), wt)), 9) for k in ks}
    return ks, sorted(ks, key=lambda k: (near[k], -k))
