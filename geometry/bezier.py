"""Cubic Bézier splines in the C¹ knot/tangent form of the paper (§2.1, eq. 1–3).

A :class:`Spline` is a chain of cubic Bézier segments. Knot ``i`` has a position
``P_i`` (mm), a tangent direction stored as an angle ``theta_i`` (radians,
``n_i = (cos theta_i, sin theta_i)``) and two handle lengths (mm):

* ``d_plus[i]``  — outgoing handle, ``T_i^+ = P_i + d_plus[i] n_i`` (2nd control
  point of the segment that *starts* at knot ``i``);
* ``d_minus[i]`` — incoming handle, ``T_i^- = P_i - d_minus[i] n_i`` (3rd control
  point of the segment that *ends* at knot ``i``).

Segment ``s`` runs from knot ``s`` to knot ``s+1`` (to knot 0 for the last segment
of a closed spline) with control points ``(P_s, T_s^+, T_{s+1}^-, P_{s+1})``.
Because both handles of a knot lie on the same line, every spline built this way
is C¹ by construction, which is the point of eq. 2. On an open spline
``d_minus[0]`` and ``d_plus[-1]`` are unused (kept so arrays stay (N,)).

The global curve parameter ``u`` runs over ``[0, S]`` for ``S`` segments: segment
``floor(u)`` at local ``t = u - floor(u)``. Every evaluation is vectorised over
all segments and parameters at once.

Everything here is linear in the control points, and the control points are
linear in the knots and magnitudes (and smooth in the angles), so
:meth:`Spline.control_point_jacobian` plus :func:`bernstein` give exact gradients
for a gradient-based fitter.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

__all__ = [
    "Spline",
    "bernstein",
    "eval_segments",
    "eval_at",
    "curvature_from_derivatives",
    "segment_curvature",
]

# Gauss–Legendre nodes/weights on [0, 1] for arc-length integrals.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W
# Sub-intervals per segment for the arc-length table; 16 × 5-point Gauss is
# accurate to ~1e-10 relative for any segment a fitter would accept.
_ARC_SUB = 16


def bernstein(t: np.ndarray, deriv: int = 0) -> np.ndarray:
    """Cubic Bernstein basis (or its ``deriv``-th derivative in t) at ``t``.

    ``t`` is any-shaped local parameter in [0, 1]; returns ``t.shape + (4,)`` so
    that ``x(t) = bernstein(t) @ control_points`` (mm, or mm per unit t^deriv).
    """
    t = np.asarray(t, dtype=float)
    s = 1.0 - t
    if deriv == 0:
        cols = (s * s * s, 3.0 * s * s * t, 3.0 * s * t * t, t * t * t)
    elif deriv == 1:
        cols = (-3.0 * s * s, 3.0 * s * (1.0 - 3.0 * t), 3.0 * t * (2.0 - 3.0 * t), 3.0 * t * t)
    elif deriv == 2:
        cols = (6.0 * s, 18.0 * t - 12.0, 6.0 - 18.0 * t, 6.0 * t)
    elif deriv == 3:
        one = np.ones_like(t)
        cols = (-6.0 * one, 18.0 * one, -18.0 * one, 6.0 * one)
    else:
        raise ValueError(f"deriv must be 0..3, got {deriv}")
    return np.stack(cols, axis=-1)


def eval_segments(cp: np.ndarray, t: np.ndarray, deriv: int = 0) -> np.ndarray:
    """Evaluate every segment of ``cp`` (S,4,2) at the same local parameters ``t`` (M,).

    Returns (S, M, 2): position (mm) for ``deriv=0``, else the ``deriv``-th
    derivative with respect to the local parameter t. One GEMM for all segments.
    """
    cp = np.asarray(cp, dtype=float)
    S = cp.shape[0]
    B = bernstein(np.asarray(t, dtype=float).ravel(), deriv)  # (M,4)
    flat = cp.transpose(1, 0, 2).reshape(4, S * 2)
    return (B @ flat).reshape(-1, S, 2).transpose(1, 0, 2)


def eval_at(cp: np.ndarray, seg: np.ndarray, t: np.ndarray, deriv: int = 0) -> np.ndarray:
    """Evaluate segment ``seg[k]`` of ``cp`` (S,4,2) at local ``t[k]``; returns (K,2)."""
    B = bernstein(t, deriv)  # (K,4)
    return np.einsum("kj,kjd->kd", B, np.asarray(cp, dtype=float)[seg])


def curvature_from_derivatives(d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Signed curvature (1/mm) from first/second derivatives (..., 2), eq. 3.

    Positive when the curve turns left (counter-clockwise). A zero-speed point
    (cusp) gives ±inf, or nan when the second derivative is parallel/zero too.
    """
    cross = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
    speed2 = d1[..., 0] ** 2 + d1[..., 1] ** 2
    with np.errstate(divide="ignore", invalid="ignore"):
        return cross / (speed2 * np.sqrt(speed2))


def segment_curvature(cp: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Signed curvature (1/mm) of every segment of ``cp`` (S,4,2) at local ``t`` (M,) -> (S,M)."""
    return curvature_from_derivatives(eval_segments(cp, t, 1), eval_segments(cp, t, 2))


def _as_bool(mask, n: int, name: str) -> np.ndarray:
    if mask is None:
        return np.zeros(n, dtype=bool)
    arr = np.asarray(mask)
    if arr.dtype != bool:
        # Accept a list of knot indices as well as a boolean mask.
        idx = arr.astype(int).ravel()
        arr = np.zeros(n, dtype=bool)
        if idx.size:
            if idx.min() < -n or idx.max() >= n:
                raise ValueError(f"{name} index out of range for {n} knots")
            arr[idx] = True
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr.copy()


@dataclass
class Spline:
    """C¹ cubic Bézier spline in knot/tangent form (eq. 2). Units: mm and radians.

    Attributes:
        knots: (N,2) knot positions P_i, mm.
        angles: (N,) tangent direction of each knot, radians (direction of travel).
        d_plus: (N,) outgoing handle length at each knot, mm.
        d_minus: (N,) incoming handle length at each knot, mm.
        closed: periodic spline (N segments) rather than open (N-1 segments).
        fixed_tangent: (N,) bool, knots whose tangent angle must not change
            (e.g. aligned to X for symmetry); a fitter treats it as a constant.
        fixed_knot: (N,) bool, knots whose position must not change.
    """

    knots: np.ndarray
    angles: np.ndarray
    d_plus: np.ndarray
    d_minus: np.ndarray
    closed: bool = False
    fixed_tangent: np.ndarray = field(default=None)  # type: ignore[assignment]
    fixed_knot: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.knots = np.array(self.knots, dtype=float).reshape(-1, 2)
        n = self.knots.shape[0]
        self.angles = np.array(self.angles, dtype=float).reshape(-1)
        self.d_plus = np.array(self.d_plus, dtype=float).reshape(-1)
        self.d_minus = np.array(self.d_minus, dtype=float).reshape(-1)
        for name in ("angles", "d_plus", "d_minus"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {getattr(self, name).shape}")
        self.closed = bool(self.closed)
        if n < 2:
            raise ValueError(f"a spline needs at least 2 knots, got {n}")
        self.fixed_tangent = _as_bool(self.fixed_tangent, n, "fixed_tangent")
        self.fixed_knot = _as_bool(self.fixed_knot, n, "fixed_knot")

    # ------------------------------------------------------------------ basics
    @property
    def n_knots(self) -> int:
        return self.knots.shape[0]

    @property
    def n_segments(self) -> int:
        return self.n_knots if self.closed else self.n_knots - 1

    def copy(self) -> "Spline":
        return Spline(self.knots.copy(), self.angles.copy(), self.d_plus.copy(), self.d_minus.copy(),
                      self.closed, self.fixed_tangent.copy(), self.fixed_knot.copy())

    def tangents(self) -> np.ndarray:
        """(N,2) unit tangent n_i of every knot."""
        return np.stack([np.cos(self.angles), np.sin(self.angles)], axis=1)

    def normals(self) -> np.ndarray:
        """(N,2) unit left normal of every knot (tangent rotated +90°)."""
        return np.stack([-np.sin(self.angles), np.cos(self.angles)], axis=1)

    def _ends(self) -> tuple[np.ndarray, np.ndarray]:
        a = np.arange(self.n_segments)
        return a, (a + 1) % self.n_knots

    def control_points(self) -> np.ndarray:
        """(S,4,2) control points (P_s, T_s^+, T_{s+1}^-, P_{s+1}) of every segment, mm."""
        a, b = self._ends()
        n = self.tangents()
        cp = np.empty((self.n_segments, 4, 2))
        cp[:, 0] = self.knots[a]
        cp[:, 1] = self.knots[a] + self.d_plus[a, None] * n[a]
        cp[:, 2] = self.knots[b] - self.d_minus[b, None] * n[b]
        cp[:, 3] = self.knots[b]
        return cp

    @classmethod
    def from_control_points(cls, cp: np.ndarray, closed: bool = False, *, tol: float = 1e-6,
                            project: bool = False, fixed_tangent=None, fixed_knot=None) -> "Spline":
        """Build a spline from an (S,4,2) control-point array (mm).

        Consecutive segments must join (``cp[s,3] == cp[s+1,0]`` within ``tol`` mm;
        for ``closed`` also last to first). The two handles at a knot must be
        collinear (C¹) within ``tol`` mm of perpendicular deviation, unless
        ``project`` is set, in which case the tangent becomes the bisector of the
        two handle directions and the magnitudes their projections onto it.
        Raises ValueError otherwise.
        """
        cp = np.asarray(cp, dtype=float)
        if cp.ndim != 3 or cp.shape[1:] != (4, 2) or cp.shape[0] < 1:
            raise ValueError(f"control points must have shape (S,4,2), got {cp.shape}")
        S = cp.shape[0]
        if closed:
            gap = np.linalg.norm(cp[:, 3] - np.roll(cp[:, 0], -1, axis=0), axis=1)
        else:
            gap = np.linalg.norm(cp[:-1, 3] - cp[1:, 0], axis=1)
        if gap.size and gap.max() > tol:
            raise ValueError(f"segments do not join: gap {gap.max():.3g} mm at segment {int(gap.argmax())}")
        n_knots = S if closed else S + 1
        if not closed and n_knots < 2:
            raise ValueError("an open spline needs at least one segment")
        if closed and S < 2:
            raise ValueError("a closed spline needs at least two segments")
        knots = np.empty((n_knots, 2))
        knots[:S] = cp[:, 0]
        if not closed:
            knots[S] = cp[S - 1, 3]
        out_h = np.zeros((n_knots, 2))  # T+ - P, forward
        in_h = np.zeros((n_knots, 2))  # P - T-, forward
        out_h[:S] = cp[:, 1] - cp[:, 0]
        ends = (np.arange(S) + 1) % n_knots
        in_h[ends] = cp[:, 3] - cp[:, 2]
        lo = np.linalg.norm(out_h, axis=1)
        li = np.linalg.norm(in_h, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            uo = np.where(lo[:, None] > 0, out_h / lo[:, None], 0.0)
            ui = np.where(li[:, None] > 0, in_h / li[:, None], 0.0)
        # A handle may point backwards (negative magnitude); align it with the
        # other before bisecting so the bisector is not cancelled out.
        flip = np.sum(uo * ui, axis=1) < 0
        ui_al = np.where(flip[:, None], -ui, ui)
        direction = uo + ui_al
        dn = np.linalg.norm(direction, axis=1)
        # Both handles zero: fall back on the chord through the neighbours.
        prev = np.roll(knots, 1, axis=0)
        nxt = np.roll(knots, -1, axis=0)
        if not closed:
            prev[0] = knots[0]
            nxt[-1] = knots[-1]
        chord = nxt - prev
        direction = np.where(dn[:, None] > 1e-300, direction, chord)
        dn = np.linalg.norm(direction, axis=1)
        direction = np.where(dn[:, None] > 0, direction / np.where(dn > 0, dn, 1.0)[:, None], [1.0, 0.0])
        d_plus = np.sum(out_h * direction, axis=1)
        d_minus = np.sum(in_h * direction, axis=1)
        if not project:
            dev = np.maximum(np.abs(out_h[:, 0] * direction[:, 1] - out_h[:, 1] * direction[:, 0]),
                             np.abs(in_h[:, 0] * direction[:, 1] - in_h[:, 1] * direction[:, 0]))
            if dev.max() > tol:
                raise ValueError(f"handles at knot {int(dev.argmax())} are not collinear "
                                 f"({dev.max():.3g} mm off): the spline would not be C1")
        angles = np.arctan2(direction[:, 1], direction[:, 0])
        return cls(knots, angles, d_plus, d_minus, closed, fixed_tangent, fixed_knot)

    # --------------------------------------------------- parameters & gradients
    def params(self) -> np.ndarray:
        """Flat parameter vector (5N,): [x0,y0,x1,y1,...] (mm), angles (rad), d_plus, d_minus (mm)."""
        return np.concatenate([self.knots.ravel(), self.angles, self.d_plus, self.d_minus])

    def with_params(self, x: np.ndarray) -> "Spline":
        """A copy with parameters from a vector laid out as :meth:`params`."""
        n = self.n_knots
        x = np.asarray(x, dtype=float)
        if x.shape != (5 * n,):
            raise ValueError(f"expected {5 * n} parameters, got {x.shape}")
        return Spline(x[: 2 * n].reshape(n, 2), x[2 * n: 3 * n], x[3 * n: 4 * n], x[4 * n:],
                      self.closed, self.fixed_tangent.copy(), self.fixed_knot.copy())

    def free_mask(self) -> np.ndarray:
        """(5N,) bool: which entries of :meth:`params` are optimisation variables.

        Excludes fixed knot coordinates, fixed tangent angles and the two unused
        end magnitudes of an open spline.
        """
        n = self.n_knots
        m = np.ones(5 * n, dtype=bool)
        m[: 2 * n] = ~np.repeat(self.fixed_knot, 2)
        m[2 * n: 3 * n] = ~self.fixed_tangent
        if not self.closed:
            m[3 * n + n - 1] = False  # d_plus of the last knot
            m[4 * n] = False  # d_minus of the first knot
        return m

    def control_point_jacobian(self) -> sp.csr_matrix:
        """Sparse Jacobian (S*8, 5N) of ``control_points().ravel()`` w.r.t. :meth:`params`.

        Row ``(s*4 + j)*2 + c`` is coordinate c of control point j of segment s.
        Exact: the control points are affine in knots and magnitudes and use
        ``cos/sin`` of the angles.
        """
        n = self.n_knots
        S = self.n_segments
        a, b = self._ends()
        t = self.tangents()
        dt = self.normals()  # d n / d theta
        rows, cols, vals = [], [], []

        def add(r, c, v):
            rows.append(np.asarray(r).ravel())
            cols.append(np.asarray(c).ravel())
            vals.append(np.broadcast_to(v, np.asarray(r).shape).ravel())

        s_idx = np.arange(S)
        for c in (0, 1):
            r0 = (s_idx * 4 + 0) * 2 + c
            r1 = (s_idx * 4 + 1) * 2 + c
            r2 = (s_idx * 4 + 2) * 2 + c
            r3 = (s_idx * 4 + 3) * 2 + c
            add(r0, 2 * a + c, 1.0)
            add(r1, 2 * a + c, 1.0)
            add(r1, 2 * n + a, self.d_plus[a] * dt[a, c])
            add(r1, 3 * n + a, t[a, c])
            add(r2, 2 * b + c, 1.0)
            add(r2, 2 * n + b, -self.d_minus[b] * dt[b, c])
            add(r2, 4 * n + b, -t[b, c])
            add(r3, 2 * b + c, 1.0)
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(S * 8, 5 * n))

    # --------------------------------------------------------------- evaluation
    def _split_param(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = np.asarray(u, dtype=float)
        S = self.n_segments
        if self.closed:
            u = np.mod(u, S)
        else:
            u = np.clip(u, 0.0, S)
        seg = np.minimum(np.floor(u).astype(int), S - 1)
        return seg, u - seg

    def evaluate(self, u: np.ndarray, deriv: int = 0) -> np.ndarray:
        """Position (mm) or ``deriv``-th derivative w.r.t. u at global parameters ``u`` -> u.shape+(2,).

        ``u`` in [0, S]; a closed spline wraps u modulo S, an open one clamps.
        """
        u = np.asarray(u, dtype=float)
        seg, t = self._split_param(u.ravel())
        return eval_at(self.control_points(), seg, t, deriv).reshape(u.shape + (2,))

    def curvature(self, u: np.ndarray) -> np.ndarray:
        """Signed curvature κ (1/mm, eq. 3, positive turning left) at global parameters ``u``."""
        u = np.asarray(u, dtype=float)
        seg, t = self._split_param(u.ravel())
        cp = self.control_points()
        return curvature_from_derivatives(eval_at(cp, seg, t, 1), eval_at(cp, seg, t, 2)).reshape(u.shape)

    def radius(self, u: np.ndarray) -> np.ndarray:
        """Unsigned radius of curvature r = 1/|κ| (mm) at global parameters ``u``; inf on straights."""
        with np.errstate(divide="ignore"):
            return 1.0 / np.abs(self.curvature(u))

    def segment_samples(self, n: int, deriv: int = 0) -> np.ndarray:
        """(S, n, 2) values at ``n`` uniform local parameters t = linspace(0, 1, n) of every segment."""
        return eval_segments(self.control_points(), np.linspace(0.0, 1.0, n), deriv)

    def segment_curvatures(self, n: int) -> np.ndarray:
        """(S, n) signed curvature (1/mm) at t = linspace(0, 1, n) of every segment."""
        return segment_curvature(self.control_points(), np.linspace(0.0, 1.0, n))

    def min_radius(self, n_per_segment: int = 32) -> float:
        """Smallest radius of curvature (mm) over ``n_per_segment`` samples of each segment."""
        k = np.abs(self.segment_curvatures(n_per_segment))
        return float(1.0 / np.nanmax(k)) if np.nanmax(k) > 0 else float("inf")

    def uniform_parameters(self, n_per_segment: int) -> np.ndarray:
        """Global parameters of ``n_per_segment`` uniform steps per segment, knots included.

        An open spline gets S*n + 1 values ending at S; a closed one S*n (the
        start is not repeated).
        """
        S = self.n_segments
        m = S * n_per_segment + (0 if self.closed else 1)
        return np.arange(m) / n_per_segment

    def sample(self, n_per_segment: int = 16) -> tuple[np.ndarray, np.ndarray]:
        """Uniform-parameter sampling: (points (M,2) mm, global parameters (M,))."""
        u = self.uniform_parameters(n_per_segment)
        return self.evaluate(u), u

    # --------------------------------------------------------------- arc length
    def _arc_table(self) -> tuple[np.ndarray, np.ndarray]:
        """Breakpoints u (S*K+1,) and cumulative arc length at them (mm)."""
        S = self.n_segments
        K = _ARC_SUB
        cp = self.control_points()
        # Gauss nodes inside each of K sub-intervals of every segment.
        tt = ((np.arange(K)[:, None] + _GL_X[None, :]) / K).ravel()  # (K*G,)
        d1 = eval_segments(cp, tt, 1)  # (S, K*G, 2)
        speed = np.linalg.norm(d1, axis=2).reshape(S, K, -1)
        sub = (speed * _GL_W).sum(axis=2) / K  # (S,K)
        cum = np.concatenate([[0.0], np.cumsum(sub.ravel())])
        ub = np.arange(S * K + 1) / K
        return ub, cum

    def segment_lengths(self) -> np.ndarray:
        """(S,) arc length of every segment, mm.

        Gauss–Legendre on 16 sub-intervals: ~1e-10 relative on smooth
        segments, ~1e-4 on a segment with a near-cusp (speed close to 0).
        """
        _, cum = self._arc_table()
        return np.diff(cum[:: _ARC_SUB])

    def length(self) -> float:
        """Total arc length, mm."""
        return float(self._arc_table()[1][-1])

    def parameters_at_lengths(self, s: np.ndarray) -> np.ndarray:
        """Global parameters u where the arc length from u=0 equals ``s`` (mm), clamped to [0, L]."""
        ub, cum = self._arc_table()
        s = np.clip(np.asarray(s, dtype=float), 0.0, cum[-1])
        u = np.interp(s, cum, ub)
        # Newton on s(u) - s* = 0 inside each table interval: the table brackets
        # the root, and two steps take linear interpolation to ~1e-12 mm.
        i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, ub.size - 2)
        u0 = ub[i]
        cp = self.control_points()
        S = self.n_segments
        seg = np.minimum(np.floor(u0 + 1e-12).astype(int), S - 1)
        t0 = u0 - seg
        for _ in range(2):
            t = np.clip(u - seg, t0, t0 + 1.0 / _ARC_SUB)
            h = t - t0
            nodes = t0[:, None] + h[:, None] * _GL_X[None, :]
            d1 = eval_at(cp, np.repeat(seg, _GL_X.size), nodes.ravel(), 1).reshape(-1, _GL_X.size, 2)
            part = (np.linalg.norm(d1, axis=2) * _GL_W).sum(axis=1) * h
            speed = np.linalg.norm(eval_at(cp, seg, t, 1), axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                step = np.where(speed > 0, (cum[i] + part - s) / speed, 0.0)
            u = seg + np.clip(t - step, t0, t0 + 1.0 / _ARC_SUB)
        return u

    def sample_arclength(self, spacing: float) -> tuple[np.ndarray, np.ndarray]:
        """Near-uniform arc-length sampling at about ``spacing`` mm.

        The spacing is adjusted to ``L / round(L / spacing)`` so samples land on
        both ends of an open spline (a closed one does not repeat its start).
        Returns (points (M,2) mm, global parameters (M,)).
        """
        if not spacing > 0:
            raise ValueError(f"spacing must be > 0 mm, got {spacing}")
        L = self.length()
        m = max(1, int(round(L / spacing)))
        if self.closed:
            s = np.arange(m) * (L / m)
        else:
            s = np.linspace(0.0, L, m + 1)
        u = self.parameters_at_lengths(s)
        return self.evaluate(u), u

    # ------------------------------------------------------------ modification
    def split(self, segment: int, t: float = 0.5) -> "Spline":
        """Insert a knot into ``segment`` at local parameter ``t`` (de Casteljau; the curve is unchanged).

        The new knot gets the curve's tangent there and ``fixed_*`` False.
        """
        S = self.n_segments
        if not 0 <= segment < S:
            raise ValueError(f"segment {segment} out of range 0..{S - 1}")
        if not 0.0 < t < 1.0:
            raise ValueError(f"split parameter must be in (0, 1), got {t}")
        cp = self.control_points()[segment]
        x = bernstein(np.array([t]), 0)[0] @ cp
        d1 = bernstein(np.array([t]), 1)[0] @ cp
        speed = float(np.hypot(*d1))
        if speed == 0.0:
            raise ValueError("cannot split at a zero-speed point")
        a = segment
        b = (segment + 1) % self.n_knots
        d_plus = self.d_plus.copy()
        d_minus = self.d_minus.copy()
        d_plus[a] *= t
        d_minus[b] *= 1.0 - t
        k = segment + 1
        ins = lambda arr, v: np.insert(arr, k, v, axis=0)  # noqa: E731
        return Spline(ins(self.knots, x), ins(self.angles, np.arctan2(d1[1], d1[0])),
                      ins(d_plus, speed * (1.0 - t) / 3.0), ins(d_minus, speed * t / 3.0), self.closed,
                      ins(self.fixed_tangent, False), ins(self.fixed_knot, False))

    def reversed(self) -> "Spline":
        """The same curve traversed the other way (angles + π, d_plus/d_minus swapped)."""
        if self.closed:
            # Keep knot 0 first so a closed spline's indices map i -> -i mod N.
            order = np.r_[0, np.arange(self.n_knots - 1, 0, -1)]
        else:
            order = np.arange(self.n_knots - 1, -1, -1)
        ang = np.mod(self.angles[order] + np.pi + np.pi, 2 * np.pi) - np.pi
        return Spline(self.knots[order], ang, self.d_minus[order], self.d_plus[order], self.closed,
                      self.fixed_tangent[order], self.fixed_knot[order])

    def signed_area(self) -> float:
        """Signed enclosed area (mm², positive counter-clockwise) of a closed spline; exact for cubics."""
        if not self.closed:
            raise ValueError("signed_area needs a closed spline")
        # Green's theorem: the integrand x y' - y x' is a quintic in t, so
        # 3-point Gauss–Legendre is exact.
        g, w = np.polynomial.legendre.leggauss(3)
        t = 0.5 * (g + 1.0)
        cp = self.control_points()
        p = eval_segments(cp, t, 0)
        d = eval_segments(cp, t, 1)
        integrand = p[..., 0] * d[..., 1] - p[..., 1] * d[..., 0]
        return float(0.25 * np.sum(integrand * w))

    @classmethod
    def circle(cls, center=(0.0, 0.0), radius: float = 1.0, n_segments: int = 4,
               phase: float = 0.0) -> "Spline":
        """Counter-clockwise closed approximation of a circle (mm) with the standard
        handle length (4/3)·tan(π/(2n))·R per segment side."""
        ang = phase + 2 * np.pi * np.arange(n_segments) / n_segments
        knots = np.asarray(center, dtype=float) + radius * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        h = 4.0 / 3.0 * np.tan(np.pi / (2 * n_segments)) * radius
        tang = ang + np.pi / 2
        return cls(knots, np.mod(tang + np.pi, 2 * np.pi) - np.pi, np.full(n_segments, h),
                   np.full(n_segments, h), closed=True)
