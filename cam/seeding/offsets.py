"""Offsets of a root, cheaply: Tiller–Hansen offset control points (:class:`_Offsets`), their evaluation and
curvature, a per-family-set cache (:class:`_OffsetCache`), and refining a root until its offsets lie
within a tolerance of the distance asked (:func:`_refine_root`, distances to the dense root polyline).

Every helper reproduces :mod:`geometry.families` / :mod:`geometry.bezier` bit for bit. Units: mm.
"""

from __future__ import annotations

import math

import numpy as np

from cam.seeding.roots import _bases, _rownorm
from geometry.bezier import Spline, bernstein, curvature_from_derivatives
from geometry.families import Family
from geometry.families.offsets import _polygon_turns


def _basis_columns(t: np.ndarray, derivs: int = 3) -> list[tuple[np.ndarray, ...]]:
    """The columns of :func:`_bases` (``bernstein(t, d)[:, j]``) as separate 1-D arrays, bit
    for bit: the same expressions, without writing an (M, 4) array."""
    s = 1.0 - t
    s3 = 3.0 * s
    s3s = s3 * s
    out = [(s * s * s, s3s * t, s3 * t * t, t * t * t)]
    if derivs > 1:
        t3 = 3.0 * t
        out.append((-s3s, s3 * (1.0 - t3), t3 * (2.0 - t3), t3 * t))
    if derivs > 2:
        out.append((6.0 * s, 18.0 * t - 12.0, 6.0 - 18.0 * t, 6.0 * t))
    return out


def _combine(b: tuple, c: tuple) -> np.ndarray:
    """``np.einsum("mj,mj->m", B, C)`` for columns ``b`` and ``c`` (4 arrays each), bit for
    bit: einsum adds the four products in order onto 0.0."""
    return (((0.0 + b[0] * c[0]) + b[1] * c[1]) + b[2] * c[2]) + b[3] * c[3]


def _local_foot(root: Spline, q: np.ndarray, u0: np.ndarray, iters: int = 5, copies: int = 1,
                cp: np.ndarray | None = None, first: tuple | None = None) -> np.ndarray:
    """(M, 2) root points nearest to ``q`` locally: Newton on (r(u) − q)·r'(u) = 0 from ``u0``,
    steps capped at 1/4 segment (as :func:`geometry.families._foot_parameters`, with the
    control points evaluated once). ``q`` may be ``copies`` blocks that all start from the
    same ``u0`` (one per offset distance): the first step's root points and derivatives are
    then evaluated once (the evaluation is per point). ``cp``: the root's control points;
    ``first``: (r, r', r'') at ``u0`` when the caller has them.

    The iteration runs on x and y columns (einsum's arithmetic, written out per coordinate),
    which is the same per point and about twice as fast on these short arrays."""
    cp = root.control_points() if cp is None else cp
    S = root.n_segments
    cx = [np.ascontiguousarray(cp[:, j, 0]) for j in range(4)]
    cy = [np.ascontiguousarray(cp[:, j, 1]) for j in range(4)]
    qx, qy = q[:, 0], q[:, 1]
    u = np.asarray(u0, dtype=float).copy()
    for _ in range(iters + 1):
        if _ == 0 and first is not None:
            rx, ry = first[0][:, 0], first[0][:, 1]
            d1x, d1y = first[1][:, 0], first[1][:, 1]
            d2x, d2y = first[2][:, 0], first[2][:, 1]
        else:
            seg = np.minimum(np.floor(u).astype(int), S - 1)
            t = u - seg
            gx = tuple(c[seg] for c in cx)
            gy = tuple(c[seg] for c in cy)
            if _ == iters:
                b0 = _basis_columns(t, 1)[0]
                return np.column_stack([_combine(b0, gx), _combine(b0, gy)])
            b0, b1, b2 = _basis_columns(t)
            rx, ry = _combine(b0, gx), _combine(b0, gy)
            d1x, d1y = _combine(b1, gx), _combine(b1, gy)
            d2x, d2y = _combine(b2, gx), _combine(b2, gy)
        if _ == 0 and copies > 1:
            rx, ry, d1x, d1y, d2x, d2y = (np.tile(a, copies) for a in (rx, ry, d1x, d1y, d2x, d2y))
            u = np.tile(u, copies)
        dx, dy = rx - qx, ry - qy
        f = (0.0 + dx * d1x) + dy * d1y  # np.sum(diff * d1, axis=1)
        sp2 = (0.0 + d1x * d1x) + d1y * d1y
        fp = sp2 + ((0.0 + dx * d2x) + dy * d2y)
        fp = np.where(fp > 0.1 * sp2, fp, sp2 + 1e-300)
        u = u - np.clip(f / fp, -0.25, 0.25)
        u = np.mod(u, S) if root.closed else np.clip(u, 0.0, S)
    return np.column_stack([rx, ry])


class _Offsets:
    """Control points of a root's Tiller–Hansen offsets (:func:`geometry.families.offset_spline`)
    without building each offset spline: the turns, tangents and normals do not depend on the
    distance and are computed once; the per-distance arithmetic is the same, operation for
    operation, so the control points are bit-identical to ``offset_spline(root, d).control_points()``."""

    def __init__(self, root: Spline) -> None:
        self.root = root
        self.a, self.b, alpha, beta, _, _ = _polygon_turns(root)
        self.tan_a, self.tan_b = np.tan(0.5 * alpha), np.tan(0.5 * beta)
        self.nrm = root.normals()
        self.tng = root.tangents()  # offsets keep the root's angles, so its tangents

    def control_points(self, d: float) -> np.ndarray:
        """(S, 4, 2) control points (mm) of the offset at signed distance ``d`` mm."""
        root, a, b, tng = self.root, self.a, self.b, self.tng
        d = float(d)
        if d == 0.0:
            knots, d_plus, d_minus = root.knots, root.d_plus, root.d_minus
        else:
            d_plus = root.d_plus.copy()
            d_minus = root.d_minus.copy()
            d_plus[a] = root.d_plus[a] - d * self.tan_a
            d_minus[b] = root.d_minus[b] - d * self.tan_b
            knots = root.knots + d * self.nrm
        cp = np.empty((len(a), 4, 2))
        cp[:, 0] = knots[a]
        cp[:, 1] = knots[a] + d_plus[a, None] * tng[a]
        cp[:, 2] = knots[b] - d_minus[b, None] * tng[b]
        cp[:, 3] = knots[b]
        return cp

    def control_points_at(self, ds: np.ndarray, segs: np.ndarray) -> np.ndarray:
        """(D, len(segs), 4, 2) control points (mm) of segments ``segs`` of the offsets at signed
        distances ``ds`` (mm, none 0): :meth:`control_points` for all of them at once (the
        same operations, broadcast)."""
        root, tng = self.root, self.tng
        a, b = self.a[segs], self.b[segs]
        dd = ds[:, None]
        ka = root.knots[a] + dd[:, :, None] * self.nrm[a]
        kb = root.knots[b] + dd[:, :, None] * self.nrm[b]
        d_plus = root.d_plus[a] - dd * self.tan_a[segs]
        d_minus = root.d_minus[b] - dd * self.tan_b[segs]
        cp = np.empty((len(ds), len(segs), 4, 2))
        cp[:, :, 0] = ka
        cp[:, :, 1] = ka + d_plus[:, :, None] * tng[a]
        cp[:, :, 2] = kb - d_minus[:, :, None] * tng[b]
        cp[:, :, 3] = kb
        return cp

    def spline(self, d: float) -> Spline:
        """``offset_spline(root, d)``, bit for bit (mm)."""
        root = self.root
        d = float(d)
        if d == 0.0:
            return root.copy()
        d_plus = root.d_plus.copy()
        d_minus = root.d_minus.copy()
        d_plus[self.a] = root.d_plus[self.a] - d * self.tan_a
        d_minus[self.b] = root.d_minus[self.b] - d * self.tan_b
        return Spline(root.knots + d * self.nrm, root.angles.copy(), d_plus, d_minus, root.closed,
                      root.fixed_tangent.copy(), root.fixed_knot.copy())


def _split_param(u: np.ndarray, S: int, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Segment and local parameter of global parameters ``u`` (``Spline._split_param``)."""
    u = np.mod(u, S) if closed else np.clip(u, 0.0, S)
    seg = np.minimum(np.floor(u).astype(int), S - 1)
    return seg, u - seg


def _columns(cp: np.ndarray, seg: np.ndarray) -> tuple[list, list]:
    """The x and y control point columns (4 arrays each, mm) of segments ``seg`` of ``cp``."""
    return ([np.ascontiguousarray(cp[:, j, 0])[seg] for j in range(4)],
            [np.ascontiguousarray(cp[:, j, 1])[seg] for j in range(4)])


def _evaluate_cp(cp: np.ndarray, closed: bool, u: np.ndarray) -> np.ndarray:
    """``Spline.evaluate(u)`` (mm) of the spline with control points ``cp`` (S, 4, 2), bit for
    bit, for 1-D ``u`` (einsum's arithmetic on x/y columns): callers keep the control points of
    splines they evaluate often."""
    seg, t = _split_param(np.asarray(u, dtype=float), len(cp), closed)
    gx, gy = _columns(cp, seg)
    b0 = _basis_columns(t, 1)[0]
    return np.column_stack([_combine(b0, gx), _combine(b0, gy)])


def _curvature_cp(cp: np.ndarray, closed: bool, u: np.ndarray) -> np.ndarray:
    """``Spline.curvature(u)`` (1/mm) of the spline with control points ``cp``, bit for bit, for
    1-D ``u``."""
    seg, t = _split_param(np.asarray(u, dtype=float), len(cp), closed)
    gx, gy = _columns(cp, seg)
    _, b1, b2 = _basis_columns(t)
    d1 = np.column_stack([_combine(b1, gx), _combine(b1, gy)])
    d2 = np.column_stack([_combine(b2, gx), _combine(b2, gy)])
    return curvature_from_derivatives(d1, d2)


class _OffsetCache:
    """Offset splines and control points of a family set's offsets, built once for the passes
    that read them all (span radius check, strands); keyed by root object and offset."""

    def __init__(self) -> None:
        self._roots: dict[int, tuple[Spline, _Offsets]] = {}
        self._offsets: dict[tuple[int, int], tuple[Spline, np.ndarray]] = {}

    def get(self, fam: Family, k: int) -> tuple[Spline, np.ndarray]:
        """(offset spline, its control points (S, 4, 2) mm) of offset ``k`` of ``fam``."""
        key = (id(fam.root), int(k))
        hit = self._offsets.get(key)
        if hit is None:
            got = self._roots.get(id(fam.root))
            if got is None or got[0] is not fam.root:
                got = (fam.root, _Offsets(fam.root))
                self._roots[id(fam.root)] = got
            d = fam.distance(k)
            hit = (got[1].spline(d), got[1].control_points(d))
            self._offsets[key] = hit
        return hit


def _offset_values(root: Spline, ds: np.ndarray, seg: np.ndarray, B0: np.ndarray, rows: np.ndarray,
                   which: np.ndarray) -> np.ndarray:
    """(P, 2) points (mm) of offsets at distances ``ds[which]`` (mm) at the parameters ``rows``
    (indices into the segments ``seg`` and position basis ``B0`` of some parameters u): what
    ``offset_spline(root, d).evaluate(u)`` gives there, bit for bit, without building the
    offset splines (:class:`_Offsets`; einsum's arithmetic per point, on x/y columns)."""
    used, local = np.unique(seg, return_inverse=True)
    ocp = _Offsets(root).control_points_at(np.asarray(ds, dtype=float), used)  # (D, U, 4, 2)
    b = tuple(B0[rows, j] for j in range(4))
    at = local.ravel()[rows]
    return np.column_stack([_combine(b, [ocp[:, :, j, 0][which, at] for j in range(4)]),
                            _combine(b, [ocp[:, :, j, 1][which, at] for j in range(4)])])


def _offset_points(root: Spline, distances: list[float], u: np.ndarray) -> list[np.ndarray]:
    """``[offset_spline(root, d).evaluate(u) for d in distances]`` (mm), bit for bit, with the
    segment split and Bernstein basis computed once (see :func:`_offset_values`)."""
    if len(distances) == 0:
        return []
    seg, t = root._split_param(np.asarray(u, dtype=float).ravel())
    D, M = len(distances), len(seg)
    pts = _offset_values(root, np.asarray(distances, dtype=float), seg, _bases(t, 1)[0],
                         np.tile(np.arange(M), D), np.repeat(np.arange(D), M))
    return list(pts.reshape(D, M, 2))


def _segment_offset_errors(root: Spline, distances, n: int = 9, r_min: float = 0.0,
                           segments: np.ndarray | None = None) -> np.ndarray:
    """(S,) largest |distance to root - |d|| over the given signed offset distances, mm;
    segments where an offset folds (d κ ≥ 0.9) are skipped, and with ``r_min`` > 0 (mm) also
    those where it turns tighter than r_min (1/|κ| − d < r_min on the inside of a turn): the
    packer keeps no span there, so their accuracy does not matter. The distance is to the
    root's *local* foot point (Newton from the same parameter, as Tiller–Hansen keeps the knot
    correspondence), not to the nearest root point: an offset wider than the member comes
    closer to another stretch of the same root, which is no offset error and must not split.
    A Tiller–Hansen offset segment depends on its own root segment only, so ``segments``
    restricts the check to those (the others report 0)."""
    S = root.n_segments
    segs = np.arange(S) if segments is None else np.asarray(segments, dtype=int)
    t = np.linspace(0.0, 1.0, n)
    u = (segs[:, None] + t[None, :]).ravel()
    u = np.minimum(u, np.repeat(segs + 1.0 - 1e-9, n))
    m = len(segs)
    cp = root.control_points()
    # The root's points and derivatives at u serve its curvature, the offsets' points (same
    # basis) and the foot points' first Newton step.
    seg, tt = _split_param(u, S, root.closed)
    B0, B1, B2 = _bases(tt)
    c = cp[seg]
    first = tuple(np.einsum("mj,mjd->md", B, c) for B in (B0, B1, B2))
    kappa = curvature_from_derivatives(first[1], first[2]).reshape(m, n)
    ds = np.array([float(d) for d in distances if d != 0])
    err = np.zeros(S)
    if not ds.size or m == 0:
        return err
    D = len(ds)
    folded = np.any(ds[:, None, None] * kappa >= np.minimum(0.9, 1.0 - r_min * np.abs(kappa)), axis=2)
    # Only the (offset, segment) pairs that count are measured: each point's foot is its own.
    pairs = np.flatnonzero(~folded.ravel())
    e = np.zeros(D * m)
    if pairs.size:
        rows = ((pairs % m)[:, None] * n + np.arange(n)).ravel()
        which = np.repeat(pairs // m, n)
        q = _offset_values(root, ds, seg, B0, rows, which)
        foot = _local_foot(root, q, u[rows], cp=cp, first=tuple(v[rows] for v in first))
        dist = _rownorm(q - foot).reshape(len(pairs), n)
        e[pairs] = np.abs(dist - np.abs(ds)[pairs // m, None]).max(axis=1)
    err[segs] = np.maximum(0.0, e.reshape(D, m)).max(axis=0)
    return err


_HALF_B0 = bernstein(np.array([0.5]), 0)[0]
_HALF_B1 = bernstein(np.array([0.5]), 1)[0]


def _split_halves(root: Spline, segments) -> tuple[Spline, np.ndarray]:
    """``geometry.families.split_segments(root, segments)`` (every listed segment split at
    t = 1/2), bit for bit, in one pass: splitting one segment changes only its own handles, so
    all splits read the original control points, and ``(4,) @ (S, 4, 2)`` gives the same dot
    products as one ``Spline.split`` per segment. Returns the spline and the new index of
    every original knot."""
    segs = np.array(sorted({int(x) for x in segments}), dtype=int)
    n = root.n_knots
    if segs.size == 0:
        return root, np.arange(n)
    cp = root.control_points()[segs]
    x = np.matmul(_HALF_B0, cp)
    d1 = np.matmul(_HALF_B1, cp)
    speed = np.hypot(d1[:, 0], d1[:, 1])
    if np.any(speed == 0.0):
        raise ValueError("cannot split at a zero-speed point")
    d_plus = root.d_plus.copy()
    d_minus = root.d_minus.copy()
    d_plus[segs] *= 0.5
    d_minus[(segs + 1) % n] *= 1.0 - 0.5
    at = segs + 1  # np.insert places every new knot before the old knot segs + 1
    knots = np.insert(root.knots, at, x, axis=0)
    angles = np.insert(root.angles, at, np.arctan2(d1[:, 1], d1[:, 0]))
    new_plus = np.insert(d_plus, at, speed * (1.0 - 0.5) / 3.0)
    new_minus = np.insert(d_minus, at, speed * 0.5 / 3.0)
    out = Spline(knots, angles, new_plus, new_minus, root.closed,
                 np.insert(root.fixed_tangent, at, False), np.insert(root.fixed_knot, at, False))
    mapping = np.arange(n) + np.searchsorted(segs, np.arange(n), side="left")
    return out, mapping


def _refine_root(root: Spline, distances, tol: float, max_rounds: int = 4,
                 frozen: set[int] | None = None, r_min: float = 0.0,
                 step: float | None = None) -> tuple[Spline, np.ndarray]:
    """Split root segments at t=1/2 until offsets at ``distances`` are within ``tol`` mm.
    ``frozen`` segments (shared with another family) are never split. With ``r_min`` > 0 (mm)
    every offset ``step`` mm apart out to the largest |distance| is checked, each only where
    it keeps a radius ≥ r_min (elsewhere the packer drops it anyway): the inner offsets of a
    bend no longer force splits. Returns the root and the new index of every original knot."""
    if r_min > 0 and step:
        lo, hi = min(min(distances), 0.0), max(max(distances), 0.0)
        distances = [k * step for k in range(int(math.floor(lo / step + 1e-9)), int(math.ceil(hi / step - 1e-9)) + 1)
                     if k != 0]
    where = np.arange(root.n_knots)
    frozen_knots = set() if not frozen else {int(k) for k in frozen}  # knot index of frozen seg start
    # Segments to (re)check: all but the frozen ones (never split, so their errors do not
    # matter), then only the halves of those just split.
    check = None if not frozen_knots else np.array(
        [i for i in range(root.n_segments) if i not in frozen_knots], dtype=int)
    for _ in range(max_rounds):
        err = _segment_offset_errors(root, distances, r_min=r_min, segments=check)
        bad = [int(s) for s in np.flatnonzero(err > tol) if int(s) not in frozen_knots]
        if not bad:
            break
        root, mapping = _split_halves(root, bad)
        where = mapping[where]
        frozen_knots = {int(mapping[k]) for k in frozen_knots}
        check = np.array(sorted({int(mapping[b]) + i for b in bad for i in (0, 1)}), dtype=int)
    return root, where
