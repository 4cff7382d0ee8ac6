"""The Tiller–Hansen offset of a C¹ spline's control polygon, and its Jacobian in the root's parameters.

Offset distances mm (positive to the left of travel), angles radians: knot ``P_i + d·ν_i``, the same
tangent angle, handles shortened by ``d·tan(α/2)``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from geometry.bezier import Spline


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.mod(np.asarray(a) + np.pi, 2 * np.pi) - np.pi


def _polygon_turns(root: Spline):
    """Turning angles of each segment's control polygon at T+ (alpha) and T- (beta), radians.

    Also returns the middle-leg vector v = T_{s+1}^- - T_s^+ and a mask of
    segments whose middle leg is degenerate. There the polygon is a triangle
    whose single corner turns by the whole angle between the knot tangents,
    so both handle corrections use that full turn.
    """
    a = np.arange(root.n_segments)
    b = (a + 1) % root.n_knots
    cp = root.control_points()
    v = cp[:, 2] - cp[:, 1]
    vlen = np.hypot(v[:, 0], v[:, 1])
    scale = np.maximum(np.hypot(*(cp[:, 3] - cp[:, 0]).T), 1e-300)
    degenerate = vlen <= 1e-12 * scale
    phi = np.arctan2(v[:, 1], v[:, 0])
    th_a, th_b = root.angles[a], root.angles[b]
    turn = _wrap(th_b - th_a)
    alpha = np.where(degenerate, turn, _wrap(phi - th_a))
    beta = np.where(degenerate, turn, _wrap(th_b - phi))
    return a, b, alpha, beta, v, degenerate


def offset_spline(root: Spline, distance: float) -> Spline:
    """Tiller–Hansen offset of ``root`` by signed ``distance`` (mm, positive to the left).

    Knots move along their left normals, angles are kept, and each handle
    changes by ``-distance·tan(turn/2)``: exactly where the offset lines of the
    control polygon's legs intersect. Handle magnitudes may come out negative
    when the distance exceeds what the local curvature allows; see
    :meth:`Family.report` for how that is detected. Boundary flags are copied.
    """
    d = float(distance)
    if d == 0.0:
        return root.copy()
    a, b, alpha, beta, _, _ = _polygon_turns(root)
    d_plus = root.d_plus.copy()
    d_minus = root.d_minus.copy()
    d_plus[a] = root.d_plus[a] - d * np.tan(0.5 * alpha)
    d_minus[b] = root.d_minus[b] - d * np.tan(0.5 * beta)
    return Spline(root.knots + d * root.normals(), root.angles.copy(), d_plus, d_minus, root.closed,
                  root.fixed_tangent.copy(), root.fixed_knot.copy())


def offset_params_jacobian(root: Spline, distance: float) -> sp.csr_matrix:
    """Sparse (5N, 5N) Jacobian of ``offset_spline(root, distance).params()`` w.r.t. ``root.params()``.

    Chain it with :meth:`Spline.control_point_jacobian` of the offset to get
    gradients of offset samples with respect to the root's variables.
    """
    n = root.n_knots
    d = float(distance)
    rows, cols, vals = [], [], []

    def add(r, c, v):
        r = np.atleast_1d(r)
        rows.append(r)
        cols.append(np.broadcast_to(c, r.shape))
        vals.append(np.broadcast_to(v, r.shape).astype(float))

    idx = np.arange(n)
    # Identity on knots/angles/magnitudes, plus the knot's normal shift.
    add(np.arange(5 * n), np.arange(5 * n), 1.0)
    # knot' = P + d * nu(theta);  d nu / d theta = -n
    t = root.tangents()
    add(2 * idx, 2 * n + idx, -d * t[:, 0])
    add(2 * idx + 1, 2 * n + idx, -d * t[:, 1])
    if d == 0.0:
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(5 * n, 5 * n))
    a, b, alpha, beta, v, degenerate = _polygon_turns(root)
    nt = root.normals()  # d n / d theta
    v2 = np.maximum(v[:, 0] ** 2 + v[:, 1] ** 2, 1e-300)
    dphi_dv = np.stack([-v[:, 1], v[:, 0]], axis=1) / v2[:, None]  # (S,2)
    # v = P_b - dm_b n_b - P_a - dp_a n_a: derivatives of phi w.r.t. root params.
    dphi = {
        "Pa": -dphi_dv,
        "Pb": dphi_dv,
        "tha": -root.d_plus[a] * np.sum(dphi_dv * nt[a], axis=1),
        "thb": -root.d_minus[b] * np.sum(dphi_dv * nt[b], axis=1),
        "dpa": -np.sum(dphi_dv * t[a], axis=1),
        "dmb": -np.sum(dphi_dv * t[b], axis=1),
    }
    ok = ~degenerate
    ga = -d * 0.5 / np.cos(0.5 * alpha) ** 2  # d(d_plus')/d alpha
    gb = -d * 0.5 / np.cos(0.5 * beta) ** 2
    rp = 3 * n + a  # rows: d_plus'[a]
    rm = 4 * n + b  # rows: d_minus'[b]
    # alpha = phi - th_a ; beta = th_b - phi (degenerate: both = th_b - th_a)
    for row, g, sgn in ((rp, ga, 1.0), (rm, gb, -1.0)):
        gk = g * ok
        add(row, 2 * a, sgn * gk * dphi["Pa"][:, 0])
        add(row, 2 * a + 1, sgn * gk * dphi["Pa"][:, 1])
        add(row, 2 * b, sgn * gk * dphi["Pb"][:, 0])
        add(row, 2 * b + 1, sgn * gk * dphi["Pb"][:, 1])
        add(row, 3 * n + a, sgn * gk * dphi["dpa"])
        add(row, 4 * n + b, sgn * gk * dphi["dmb"])
        add(row, 2 * n + a, sgn * gk * dphi["tha"] + np.where(ok, -g if sgn > 0 else 0.0, -g))
        add(row, 2 * n + b, sgn * gk * dphi["thb"] + np.where(ok, g if sgn < 0 else 0.0, g))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(5 * n, 5 * n))
