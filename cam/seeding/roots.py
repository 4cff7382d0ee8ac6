"""Root fitting: a least-squares C¹ cubic spline through a centre line or streamline that keeps r_min.

:func:`fit_root` smooths the polyline where it turns tighter than r_min·(1 + :data:`SMOOTH_RADIUS_MARGIN`),
fits as few knots as fit it, and repairs segments still too tight (arc-like handles, or a split). The row
norms, Bernstein bases and polyline helpers here are the seeder's fast numerics, each equal bit for bit to
the library computation it replaces. Units: mm (radii of curvature mm, curvature 1/mm).
"""

from __future__ import annotations

import math

import numpy as np

from cam.seeding.options import SMOOTH_RADIUS_MARGIN
from geometry.bezier import Spline, bernstein, curvature_from_derivatives


def _rownorm(v: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(v, axis=1)`` of (M, 2) vectors, bit for bit (that is sqrt(x·x + y·y)),
    without its generic overhead."""
    return np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])


def _rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.sum(a * b, axis=-1)`` of (..., 2) vectors, bit for bit: the sum starts from 0.0, so
    two products of -0.0 add up to +0.0 as there."""
    return (0.0 + a[..., 0] * b[..., 0]) + a[..., 1] * b[..., 1]


def _resample(points: np.ndarray, spacing: float, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Even arc-length resampling of a polyline (closed: without repeating the start).
    Returns points (M, 2) and their arc length s (M,), mm."""
    p = np.asarray(points, dtype=float)
    if closed:
        p = np.vstack([p, p[:1]])
    seg = _rownorm(np.diff(p, axis=0))
    keep = np.concatenate(([True], seg > 1e-9))
    p = p[keep]
    s = _cum(p)
    total = s[-1]
    n = max(int(math.ceil(total / spacing)), 2)
    t = np.linspace(0.0, total, n + 1)
    if closed:
        t = t[:-1]
    q = np.column_stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])])
    return q, t


def _tangents(q: np.ndarray, s: np.ndarray, window: float, closed: bool, total: float) -> np.ndarray:
    """Unit tangents of a resampled polyline from a central difference over ±window mm."""
    h = float(np.median(np.diff(s))) if len(s) > 1 else 1.0
    k = max(1, int(round(window / max(h, 1e-9))))
    n = len(q)
    idx = np.arange(n)
    if closed:
        d = q[(idx + k) % n] - q[(idx - k) % n]
    else:
        d = q[np.minimum(idx + k, n - 1)] - q[np.maximum(idx - k, 0)]
    nrm = _rownorm(d)[:, None]
    return d / np.maximum(nrm, 1e-12)


def _window_index(n: int, half: int, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour indices ``half`` samples before/after each sample (clamped on an open line)."""
    idx = np.arange(n)
    if closed:
        return (idx - half) % n, (idx + half) % n
    return np.maximum(idx - half, 0), np.minimum(idx + half, n - 1)


def _dilate(mask: np.ndarray, half: int, closed: bool) -> np.ndarray:
    n = len(mask)
    if half <= 0 or not mask.any():
        return mask.copy()
    m = mask.astype(np.int64)
    if closed:
        m = np.concatenate((m[n - half:], m, m[:half])) if half < n else np.ones(n + 2 * half, dtype=np.int64)
        c = np.concatenate(([0], np.cumsum(m)))
        return (c[2 * half + 1:] - c[:-2 * half - 1]) > 0
    c = np.concatenate(([0], np.cumsum(m)))
    idx = np.arange(n)
    return (c[np.minimum(idx + half + 1, n)] - c[np.maximum(idx - half, 0)]) > 0


def _limit_curvature(q: np.ndarray, closed: bool, radius: float, max_iter: int = 300) -> np.ndarray:
    """Smooth an evenly sampled polyline (mm) only where its curvature exceeds 1/``radius``.

    Where the circle through samples ``stride`` apart is tighter than ``radius``, those samples
    (and ``stride`` neighbours) are replaced by a moving average over ±stride samples, coarse
    strides first (a corner needs its turn spread over about radius·turn mm, which one-sample
    smoothing reaches only after hundreds of passes), then finer ones for the small kinks left.
    This is discrete curve-shortening: corners between diverging legs round off to at least
    ``radius``; a hairpin narrower than 2·radius cannot, and is left as tight as it stays after
    ``max_iter`` passes (callers check the fitted spline). An open line keeps its end points.
    (The circle's curvature is 2 |ab × bc| / (|ab| |bc| |ac|); the moving average is centred over
    2·stride + 1 samples, an open line's windows shrinking symmetrically towards its ends. Both
    run on x/y columns, the average only where it is applied: the same arithmetic per sample.)
    """
    q = np.array(q, dtype=float)
    n = len(q)
    if n < 3 or radius <= 0:
        return q
    step = _rownorm(np.diff(q, axis=0))
    h = float(np.median(step)) if len(step) else 1.0
    kmax = 1.0 / radius
    coarse = max(1, int(round(0.5 * radius / max(h, 1e-9))))
    strides = sorted({coarse, max(1, coarse // 2), max(1, coarse // 4), 1}, reverse=True)
    x, y = q[:, 0].copy(), q[:, 1].copy()
    idx = np.arange(n)
    for stride in strides:
        stride = min(stride, max(1, (n - 1) // 2))
        lo, hi = _window_index(n, stride, closed)
        if closed:
            # prefix sums over the line padded by stride samples each side
            pad = (np.r_[np.arange(n - stride, n), idx, np.arange(stride)] if stride < n
                   else np.tile(idx, 3)[n - stride:2 * n + stride])
            top, bottom, div = idx + 2 * stride + 1, idx, 2 * stride + 1
        else:
            hw = np.minimum(stride, np.minimum(idx, n - 1 - idx))
            top, bottom, div = idx + hw + 1, idx - hw, 2 * hw + 1
        for _ in range(max_iter):
            abx, aby = x - x[lo], y - y[lo]
            bcx, bcy = x[hi] - x, y[hi] - y
            acx, acy = x[hi] - x[lo], y[hi] - y[lo]
            cross = np.abs(abx * bcy - aby * bcx)
            den = (np.sqrt(abx * abx + aby * aby) * np.sqrt(bcx * bcx + bcy * bcy)
                   * np.sqrt(acx * acx + acy * acy))
            bad = np.where(den > 1e-18, 2.0 * cross / np.maximum(den, 1e-18), 0.0) > kmax
            if not closed:
                bad[0] = bad[-1] = False
            if not bad.any():
                break
            mask = _dilate(bad, stride, closed)
            if not closed:
                mask[0] = mask[-1] = False
            at = np.flatnonzero(mask)
            d = div if closed else div[at]
            for col in (x, y):
                c = np.concatenate(([0.0], np.cumsum(col[pad] if closed else col)))
                col[at] = (c[top[at]] - c[bottom[at]]) / d
    return np.column_stack([x, y])


def _segment_min_radius(spline: Spline, n: int = 24) -> np.ndarray:
    """(S,) smallest radius of curvature of each segment over ``n`` samples, mm; 0 at a cusp."""
    k = np.abs(spline.segment_curvatures(n))
    k = np.where(np.isfinite(k), k, np.inf)
    with np.errstate(divide="ignore"):
        return 1.0 / k.max(axis=1)


def _bases(t: np.ndarray, derivs: int = 3) -> tuple[np.ndarray, ...]:
    """``(bernstein(t, 0), bernstein(t, 1), bernstein(t, 2))[:derivs]`` for 1-D ``t``, bit for
    bit (the same expressions, written into columns), without stacking each one: the seeder
    evaluates these bases thousands of times per layer."""
    t = np.asarray(t, dtype=float)
    s = 1.0 - t
    s3 = 3.0 * s
    s3s = s3 * s
    out = []
    b = np.empty(t.shape + (4,))
    b[..., 0] = s * s * s
    b[..., 1] = s3s * t
    b[..., 2] = s3 * t * t
    b[..., 3] = t * t * t
    out.append(b)
    if derivs > 1:
        t3 = 3.0 * t
        b = np.empty(t.shape + (4,))
        b[..., 0] = -s3s  # -3.0 * s * s: negation is exact
        b[..., 1] = s3 * (1.0 - t3)
        b[..., 2] = t3 * (2.0 - t3)
        b[..., 3] = t3 * t
        out.append(b)
    if derivs > 2:
        b = np.empty(t.shape + (4,))
        b[..., 0] = 6.0 * s
        b[..., 1] = 18.0 * t - 12.0
        b[..., 2] = 6.0 - 18.0 * t
        b[..., 3] = 6.0 * t
        out.append(b)
    return tuple(out)


_HANDLE_GRID = np.geomspace(0.12, 1.2, 14)
_ARC_B1 = {24: bernstein(np.linspace(0.0, 1.0, 24), 1)}
_ARC_B2 = {24: bernstein(np.linspace(0.0, 1.0, 24), 2)}


def _arc_handles(p0, t0, p1, t1, n: int = 24) -> tuple[float, float, float]:
    """Handle lengths (mm) of the cubic from (p0, tangent t0) to (p1, tangent t1) with the
    largest smallest radius of curvature (the most arc-like bend between those ends), from a
    grid of 0.12–1.2 chord. Returns (alpha, beta, its smallest radius in mm); callers compare
    that with the ``radius`` (mm) they need."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    t0, t1 = np.asarray(t0, float), np.asarray(t1, float)
    chord = float(np.linalg.norm(p1 - p0))
    if chord <= 1e-9:
        return 0.0, 0.0, 0.0
    a, b = np.meshgrid(chord * _HANDLE_GRID, chord * _HANDLE_GRID, indexing="ij")
    a, b = a.ravel(), b.ravel()
    cp = np.empty((len(a), 4, 2))
    cp[:, 0] = p0
    cp[:, 1] = p0 + a[:, None] * t0
    cp[:, 2] = p1 - b[:, None] * t1
    cp[:, 3] = p1
    B1, B2 = _ARC_B1[n], _ARC_B2[n]
    k = np.abs(curvature_from_derivatives(B1 @ cp, B2 @ cp))
    k = np.where(np.isfinite(k), k, np.inf).max(axis=1)
    with np.errstate(divide="ignore"):
        r = 1.0 / k
    i = int(np.argmax(r))
    return float(a[i]), float(b[i]), float(r[i])


def _fit_segments(q, s, knot_idx, tang, closed, memo: dict | None = None):
    """Least-squares handle lengths for each segment between consecutive knot indices, with
    knot positions and tangents given. Returns d_plus, d_minus per knot and max error per segment.

    memo: {(first, last sample index): (alpha, beta, error)} of segments fitted before on the
    same ``q``, ``s`` and tangents (a segment's fit depends on its two knots only), so a caller
    adding knots refits only the new segments."""
    n_k = len(knot_idx)
    n_seg = n_k if closed else n_k - 1
    total = s[-1] + (np.linalg.norm(q[0] - q[-1]) if closed else 0.0)
    d_plus = np.zeros(n_k)
    d_minus = np.zeros(n_k)
    err = np.zeros(n_seg)
    m = len(q)
    memo = {} if memo is None else memo
    ends = [(int(knot_idx[a]), int(knot_idx[(a + 1) % n_k])) for a in range(n_seg)]
    todo = [a for a in range(n_seg) if ends[a] not in memo]
    if todo:
        fits = _fit_segment_batch(q, s, [ends[a] for a in todo], tang[todo], tang[[(a + 1) % n_k for a in todo]],
                                  closed, total, m)
        for a, hit in zip(todo, fits):
            memo[ends[a]] = hit
    for a in range(n_seg):
        d_plus[a], d_minus[(a + 1) % n_k], err[a] = memo[ends[a]]
    if not closed:
        d_minus[0] = d_plus[0]
        d_plus[-1] = d_minus[-1]
    return d_plus, d_minus, err


def _fit_segment_batch(q, s, ends, t0s, t1s, closed: bool, total: float, m: int) -> list[tuple]:
    """:func:`_fit_segment` of several segments (``ends``: (first, last) sample indices, tangents
    ``t0s``/``t1s`` (K, 2)) at once, bit for bit: the elementwise work runs on all their samples
    together; the least-squares solves and the (BLAS) products with each segment's control
    points stay per segment, on the same arrays as one at a time."""
    ids, ss, starts = [], [], []
    n = 0
    for ia, ib in ends:
        if closed and ib <= ia:
            ids.append(np.concatenate((np.arange(ia, m), np.arange(0, ib + 1))))
            ss.append(np.concatenate((s[ia:], s[:ib + 1] + total)))
        else:
            ids.append(np.arange(ia, ib + 1))
            ss.append(s[ia:ib + 1])
        starts.append(n)
        n += len(ids[-1])
    K = len(ends)
    counts = np.array([len(i) for i in ids])
    starts = np.array(starts)
    stops = starts + counts
    pts = q[np.concatenate(ids)]
    ia_all = np.array([e[0] for e in ends])
    ib_all = np.array([e[1] for e in ends])
    p0, p1 = q[ia_all], q[ib_all]
    chord = np.array([float(np.linalg.norm(q[ib] - q[ia])) for ia, ib in ends])
    first = np.array([x[0] for x in ss])
    span = np.maximum(np.array([x[-1] for x in ss]) - first, 1e-12)
    u = (np.concatenate(ss) - np.repeat(first, counts)) / np.repeat(span, counts)
    lo, hi = 0.05 * chord, 0.6 * np.maximum(chord, span / 1.5)
    alpha, beta = chord / 3, chord / 3
    P0, P1 = np.repeat(p0, counts, axis=0), np.repeat(p1, counts, axis=0)
    T0, T1 = np.repeat(t0s, counts, axis=0), np.repeat(t1s, counts, axis=0)
    A = np.empty((2 * n, 2))
    c = np.empty((n, 2))
    c1 = np.empty((n, 2))
    c2 = np.empty((n, 2))
    cp = np.empty((K, 4, 2))
    for _ in range(3):
        om = 1 - u
        b0, b1, b2, b3 = om ** 3, 3 * u * om ** 2, 3 * u ** 2 * om, u ** 3
        rhs = (pts - (b0 + b1)[:, None] * P0 - (b2 + b3)[:, None] * P1).ravel()
        A[:, 0] = (b1[:, None] * T0).ravel()
        A[:, 1] = (-b2[:, None] * T1).ravel()
        for k in range(K):
            sol, *_ = np.linalg.lstsq(A[2 * starts[k]:2 * stops[k]], rhs[2 * starts[k]:2 * stops[k]], rcond=None)
            alpha[k], beta[k] = (min(max(float(v), lo[k]), hi[k]) for v in sol)  # np.clip, on two floats
        cp[:, 0] = p0
        cp[:, 1] = p0 + alpha[:, None] * t0s
        cp[:, 2] = p1 - beta[:, None] * t1s
        cp[:, 3] = p1
        # One Newton step of parameter correction (closest point) per pass.
        B0, B1, B2 = _bases(u)
        for k in range(K):
            sl = slice(starts[k], stops[k])
            c[sl], c1[sl], c2[sl] = B0[sl] @ cp[k], B1[sl] @ cp[k], B2[sl] @ cp[k]
        diff = c - pts
        f = _rowdot(diff, c1)
        fp = _rowdot(c1, c1) + _rowdot(diff, c2)
        u = np.clip(u - f / np.where(fp > 1e-12, fp, 1e-12), 0.0, 1.0)
        u[starts], u[stops - 1] = 0.0, 1.0
    B0 = _bases(u, 1)[0]
    for k in range(K):
        sl = slice(starts[k], stops[k])
        c[sl] = B0[sl] @ cp[k]
    err = np.maximum.reduceat(_rownorm(c - pts), starts)
    return [(float(alpha[k]), float(beta[k]), float(err[k])) for k in range(K)]


def _fit_segment(q, s, ia: int, ib: int, t0, t1, closed: bool, total: float, m: int):
    """(alpha, beta, largest error) of the segment from sample ``ia`` to ``ib`` (see
    :func:`_fit_segments`), mm: the one-segment form that :func:`_fit_segment_batch` reproduces
    (the tests compare them)."""
    if closed and ib <= ia:
        ids = np.concatenate((np.arange(ia, m), np.arange(0, ib + 1)))
        ss = np.concatenate((s[ia:], s[:ib + 1] + total))
    else:
        ids = np.arange(ia, ib + 1)
        ss = s[ia:ib + 1]
    pts = q[ids]
    p0, p1 = q[ia], q[ib]
    chord = float(np.linalg.norm(p1 - p0))
    span = max(ss[-1] - ss[0], 1e-12)
    u = (ss - ss[0]) / span
    lo, hi = 0.05 * chord, 0.6 * max(chord, span / 1.5)
    alpha = beta = chord / 3
    A = np.empty((2 * len(u), 2))
    for _ in range(3):
        om = 1 - u
        b0, b1, b2, b3 = om ** 3, 3 * u * om ** 2, 3 * u ** 2 * om, u ** 3
        rhs = pts - (b0 + b1)[:, None] * p0 - (b2 + b3)[:, None] * p1
        A[:, 0] = (b1[:, None] * t0).ravel()
        A[:, 1] = (-b2[:, None] * t1).ravel()
        sol, *_ = np.linalg.lstsq(A, rhs.ravel(), rcond=None)
        alpha, beta = (min(max(float(v), lo), hi) for v in sol)  # np.clip, on two floats
        cp = np.array([p0, p0 + alpha * t0, p1 - beta * t1, p1])
        # One Newton step of parameter correction (closest point) per pass.
        B0, B1, B2 = _bases(u)
        c, c1, c2 = B0 @ cp, B1 @ cp, B2 @ cp
        diff = c - pts
        f = _rowdot(diff, c1)
        fp = _rowdot(c1, c1) + _rowdot(diff, c2)
        u = np.clip(u - f / np.where(fp > 1e-12, fp, 1e-12), 0.0, 1.0)
        u[0], u[-1] = 0.0, 1.0
    c = _bases(u, 1)[0] @ cp
    return alpha, beta, (float(np.max(_rownorm(c - pts))) if len(pts) else 0.0)


def fit_root(points, closed: bool = False, tolerance: float = 0.15, max_knots: int = 40,
             required=(), spacing: float | None = None, min_radius: float = 0.0) -> tuple[Spline, np.ndarray]:
    """Least-squares C¹ cubic spline through a polyline with as few knots as fit it.

    Knots lie on the (resampled) polyline, with the polyline's smoothed tangent; the handle
    lengths of each segment are the least-squares fit of that stretch (with parameter
    correction). Segments whose largest deviation exceeds ``tolerance`` (mm) are split at their
    middle until all fit or ``max_knots`` is reached.

    Args:
        points: (M, 2) polyline, mm, in the direction of travel.
        closed: the polyline is a loop (first point not repeated).
        tolerance: largest allowed distance of the spline from the polyline, mm.
        max_knots: knot budget.
        required: arc lengths (mm from the start) where a knot must sit (e.g. at a junction).
        spacing: resampling step, mm (default tolerance-based).
        min_radius: smallest radius of curvature of the spline, mm (0: no limit). The polyline is
            first smoothed where it turns tighter (:func:`_limit_curvature`; the tolerance is then
            measured from the smoothed line), and segments still tighter after the least-squares
            fit get arc-like handles (:func:`_arc_handles`) or are split, beyond ``max_knots`` if
            need be: the radius wins over the knot budget. A hairpin narrower than 2·min_radius
            cannot be smoothed with its legs in place and stays tighter (check the result).

    Returns:
        (spline, required_knots): the Spline and the knot index of each ``required`` entry.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) < 2:
        raise ValueError("fit_root needs at least two points")
    raw = np.vstack([pts, pts[:1]]) if closed else pts
    length = float(_rownorm(np.diff(raw, axis=0)).sum())
    if length <= 1e-9:
        raise ValueError("fit_root needs a polyline of positive length")
    h = spacing or max(min(0.25, length / 16), 1e-3)
    q, s = _resample(pts, h, closed)
    if min_radius > 0:
        # Sample i keeps its index, so the required arc lengths still find their knots.
        q = _limit_curvature(q, closed, min_radius * (1.0 + SMOOTH_RADIUS_MARGIN))
        s = _cum(q)
        length = float(s[-1] + (np.linalg.norm(q[0] - q[-1]) if closed else 0.0))
    total = length
    tang = _tangents(q, s, window=max(1.0, 4 * h), closed=closed, total=total)
    req_in = [int(np.argmin(np.abs(s - float(r)))) for r in required]  # input order
    if closed:
        n0 = max(4, int(math.ceil(total / 20.0)))
        shift = min(req_in) if req_in else 0
        if shift:
            # Start the loop at a required knot so that it is knot 0.
            q = np.roll(q, -shift, axis=0)
            tang = np.roll(tang, -shift, axis=0)
            s = _cum(q)
        req_map = [(r - shift) % len(q) for r in req_in]
        base = np.r_[np.round(np.linspace(0, len(q), n0, endpoint=False)).astype(int),
                     np.asarray(req_map, dtype=int)]
    else:
        n0 = max(2, int(math.ceil(total / 20.0)) + 1)
        req_map = req_in
        base = np.r_[np.round(np.linspace(0, len(q) - 1, n0)).astype(int), np.asarray(req_map, dtype=int)]
    knots = np.unique(base % len(q))
    fixed = set()
    if min_radius > 0:
        # A segment much shorter than its tangents' smoothing window has tangents that disagree
        # with its chord: no handle lengths keep it wide. Keep knots at least 1 mm apart.
        gap = max(1, int(math.ceil(1.0 / h)))
        req_map = _snap_indices(req_map, gap, len(q), closed)
        fixed = set(int(r) for r in req_map) | (set() if closed else {0, len(q) - 1})
        knots = _spaced_knots(np.round(np.linspace(0, len(q) - (0 if closed else 1), n0,
                                                   endpoint=not closed)).astype(int) % len(q),
                              fixed, gap, len(q), closed)
    memo: dict = {}  # segment fits by their sample range: a split refits only its halves
    while True:
        d_plus, d_minus, err = _fit_segments(q, s, knots, tang[knots], closed, memo)
        bad = np.flatnonzero(err > tolerance)
        if bad.size == 0 or len(knots) >= max_knots:
            break
        new = []
        for a in bad:
            ia = knots[a]
            ib = knots[(a + 1) % len(knots)] if (closed or a + 1 < len(knots)) else len(q) - 1
            if closed and ib <= ia:
                ib += len(q)
            if ib - ia >= 2:
                new.append(((ia + ib) // 2) % len(q))
        if not new:
            break
        new = new[: max_knots - len(knots)]
        knots = np.unique(np.r_[knots, new])
    if min_radius > 0:
        knots, d_plus, d_minus = _repair_radius(q, s, knots, tang, d_plus, d_minus, closed, min_radius,
                                                max_knots=max(2 * max_knots, len(knots) + 8),
                                                fixed=fixed, gap=gap, memo=memo)
    ang = np.arctan2(tang[knots, 1], tang[knots, 0])
    spline = Spline(q[knots], ang, d_plus, d_minus, closed=closed)
    where = np.array([int(np.searchsorted(knots, r)) for r in req_map], dtype=int)
    return spline, where


def _snap_indices(idx, gap: int, n: int, closed: bool) -> list[int]:
    """Sample indices (input order kept) with any index closer than ``gap`` samples to an earlier
    kept one (or, open, to an end) moved onto it: two knots that close would make a sliver."""
    idx = [int(i) for i in idx]
    out = list(idx)
    kept: list[int] = [] if closed else [0, n - 1]
    for i in np.argsort(idx, kind="stable"):
        v = idx[i]
        near = [k for k in kept if min(abs(v - k), n - abs(v - k)) < gap] if closed else \
            [k for k in kept if abs(v - k) < gap]
        if near:
            out[i] = min(near, key=lambda k: abs(v - k))
        else:
            kept.append(v)
    return out


def _spaced_knots(base: np.ndarray, fixed: set[int], gap: int, n: int, closed: bool) -> np.ndarray:
    """Sorted knot sample indices: all ``fixed`` ones plus those of ``base`` at least ``gap``
    samples from every fixed one."""
    fx = np.array(sorted(fixed), dtype=int)
    keep = []
    for b in np.unique(base):
        if fx.size:
            d = np.abs(fx - b)
            if closed:
                d = np.minimum(d, n - d)
            if d.min() < gap:
                continue
        keep.append(int(b))
    return np.unique(np.r_[fx, np.asarray(keep, dtype=int)]).astype(int)


def _repair_radius(q, s, knots, tang, d_plus, d_minus, closed: bool, radius: float, max_knots: int,
                   fixed: set[int] = frozenset(), gap: int = 1, rounds: int = 8, memo: dict | None = None):
    """Give every segment tighter than ``radius`` (mm) arc-like handles, and split (at the middle
    sample) those where no handle lengths suffice; a segment too short to split loses one of its
    end knots (not a ``fixed`` one) instead. Returns knots, d_plus, d_minus."""
    d_plus, d_minus = d_plus.copy(), d_minus.copy()
    for _ in range(rounds):
        ang = np.arctan2(tang[knots, 1], tang[knots, 0])
        sp = Spline(q[knots], ang, d_plus, d_minus, closed=closed)
        bad = np.flatnonzero(_segment_min_radius(sp) < radius)
        if bad.size == 0:
            break
        split, drop = [], set()
        for a in bad:
            b = (a + 1) % len(knots)
            ia, ib = knots[a], knots[b]
            al, be, r = _arc_handles(q[ia], tang[ia], q[ib], tang[ib])
            if r >= radius:
                d_plus[a], d_minus[b] = al, be
                continue
            if closed and ib <= ia:
                ib += len(q)
            if ib - ia >= 2 * gap:
                split.append(((ia + ib) // 2) % len(q))
            else:
                free = [k for k in (knots[b], knots[a]) if int(k) not in fixed]
                if free:
                    drop.add(int(free[0]))
        if not split and not drop:
            continue
        if split and len(knots) >= max_knots and not drop:
            break
        knots = np.array([k for k in knots if int(k) not in drop], dtype=int)
        knots = np.unique(np.r_[knots, split[: max(0, max_knots - len(knots))]]).astype(int)
        d_plus, d_minus, _ = _fit_segments(q, s, knots, tang[knots], closed, memo)
    if not closed:
        d_minus[0] = d_plus[0]
        d_plus[-1] = d_minus[-1]
    return knots, d_plus, d_minus


def _polyline_length(p: np.ndarray) -> float:
    return float(_rownorm(np.diff(p, axis=0)).sum()) if len(p) > 1 else 0.0


def _cum(p: np.ndarray) -> np.ndarray:
    return np.concatenate(([0.0], np.cumsum(_rownorm(np.diff(p, axis=0)))))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)
