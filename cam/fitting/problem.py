"""The fitting problem (:class:`_Problem`, one class of ~490 lines): design variables and their bounds,
the objective (alignment surrogate or eq. 5, the outside penalty) with its exact gradient, and the
radius and stay-inside constraints, evaluated once per point. Units: mm and radians.
"""

from __future__ import annotations

import math

import numpy as np

from cam.fitting.measures import _distance_grid, family_spans, _mid_params, _span_mask, _wrap
from cam.fitting.options import FitOptions
from geometry.bezier import bernstein
from geometry.families import FamilySet


class _Problem:
    """Everything the NLopt callbacks need, precomputed once per fit; evaluation cached per x.

    All families' knots are stacked into one global knot list and all root segments into one segment
    list, so an evaluation is a handful of vectorised numpy expressions whatever the number of families.
    An *instance* is one segment of one listed offset: its control points are ``cp0 + d·E``.
    """

    def __init__(self, fs: FamilySet, field, options: FitOptions, boundary):
        self.fs = fs
        self.field = field
        self.opt = options
        self.vm = fs.variables()
        self.V = V = self.vm.size
        self.roots = [f.root for f in fs.families]
        # Global parameter layout: per knot (x, y, angle, d+, d-); each entry is a constant plus at most
        # one variable (the VariableMap is a 0/1 selection plus constants).
        k0, K = [], 0
        for r in self.roots:
            k0.append(K)
            K += r.n_knots
        self.K = K
        const = np.zeros((K, 5))
        pidx = np.full((K, 5), -1, dtype=np.intp)
        seg_a, seg_b, seg_fam = [], [], []
        for fi, (r, J, c) in enumerate(zip(self.roots, self.vm.jacobians, self.vm.constants)):
            n = r.n_knots
            coo = J.tocoo()
            col = np.full(5 * n, -1, dtype=np.intp)
            col[coo.row] = coo.col
            # params layout: [x0,y0,x1,y1,...], angles, d+, d-
            lay = np.stack([2 * np.arange(n), 2 * np.arange(n) + 1, 2 * n + np.arange(n),
                            3 * n + np.arange(n), 4 * n + np.arange(n)], axis=1)
            const[k0[fi]:k0[fi] + n] = c[lay]
            pidx[k0[fi]:k0[fi] + n] = col[lay]
            a = np.arange(r.n_segments)
            seg_a.append(k0[fi] + a)
            seg_b.append(k0[fi] + (a + 1) % n)
            seg_fam.append(np.full(a.size, fi))
        self.k0 = k0
        self.const, self.pidx = const, pidx
        self.seg_a = np.concatenate(seg_a)
        self.seg_b = np.concatenate(seg_b)
        self.S_tot = self.seg_a.size
        # Variable index of the 8 parameters a segment depends on: Pa.x, Pa.y, Pb.x, Pb.y, th_a, th_b, d+_a, d-_b.
        self.seg_vars = np.stack([pidx[self.seg_a, 0], pidx[self.seg_a, 1], pidx[self.seg_b, 0],
                                  pidx[self.seg_b, 1], pidx[self.seg_a, 2], pidx[self.seg_b, 2],
                                  pidx[self.seg_a, 3], pidx[self.seg_b, 4]], axis=1)
        n = options.samples_per_segment
        self.tm = _mid_params(n)
        # Chebyshev–Lobatto nodes: denser near the segment ends, where short handles put curvature peaks.
        nc = options.curvature_samples
        self.tc = 0.5 - 0.5 * np.cos(np.pi * np.arange(nc) / (nc - 1))
        self.B0m, self.B1m = bernstein(self.tm, 0), bernstein(self.tm, 1)
        self.B1c, self.B2c = bernstein(self.tc, 1), bernstein(self.tc, 2)
        seg0 = np.cumsum([0] + [r.n_segments for r in self.roots])
        # An instance is kept where its offset has road: inside the spans of a family with spans (the
        # constraint samples widened by one node gap, so the radius between samples is guarded too).
        pad = float(np.max(np.diff(self.tc))) if nc > 1 else 0.0
        inst_seg, inst_d, inst_fam, inst_w, inst_grp, wm, cm, cc = [], [], [], [], [], [], [], []
        n_grp = 0
        for fi, fam in enumerate(fs.families):
            S = fam.root.n_segments
            spans = family_spans(fam) if options.use_spans else None
            a = np.arange(S)
            for k in fam.offsets:
                rng = None if spans is None else spans[k]
                mo = _span_mask(rng, a[:, None] + self.tm[None, :], S, fam.closed)
                mc = _span_mask(rng, a[:, None] + self.tc[None, :], S, fam.closed, pad)
                keep = mc.any(axis=1) | mo.any(axis=1)
                if not keep.any():
                    continue
                inst_seg.append(seg0[fi] + a[keep])
                inst_d.append(np.full(keep.sum(), fam.distance(k)))
                inst_fam.append(np.full(keep.sum(), fi))
                inst_w.append(np.full(keep.sum(), fam.spacing))
                inst_grp.append(np.full(keep.sum(), n_grp))
                wm.append(mo[keep])
                cm.append(mc[keep])
                cc.append(_span_mask(rng, a[keep, None] + self.tc[None, :], S, fam.closed))
                n_grp += 1
        cat = lambda lst, dt, shape: np.concatenate(lst) if lst else np.zeros(shape, dtype=dt)  # noqa: E731
        self.inst_seg = cat(inst_seg, np.intp, 0)
        self.inst_d = cat(inst_d, float, 0)
        self.inst_fam = cat(inst_fam, np.intp, 0)
        self.inst_w = cat(inst_w, float, 0)
        self.inst_grp = cat(inst_grp, np.intp, 0)
        self.n_grp = n_grp
        self.I = self.inst_seg.size
        # Objective sample weights (1 inside the spans) and constraint sample masks, (I, T) / (I, Tc).
        self.wm = cat(wm, float, (0, n)).astype(float)
        self.cmask = cat(cm, bool, (0, nc))
        # The nodes inside the spans themselves (the others in cmask are guards of the span ends).
        self.ccore = cat(cc, bool, (0, nc))
        self.N = max(float(self.wm.sum()), 1.0)
        self.grp_n = np.bincount(self.inst_grp, self.wm.sum(axis=1), n_grp) if n_grp else np.zeros(0)
        # Families with constraint samples (one KS aggregate each in "family" mode), compactly numbered
        # below, once the guard nodes the start violates are dropped.
        self.L0 = None
        self.r_req = options.min_radius * (1.0 + options.radius_margin)
        self.exact = options.paper_exact
        self.aggregation = "family" if options.paper_exact else options.constraint
        if self.aggregation == "segment" and self.I > options.max_segment_constraints:
            self.aggregation = "offset"
        self.inside = options.inside_terms and boundary is not None
        self.grid = None
        self.knot_vars = np.zeros((0, 2), dtype=np.intp)
        self.knot_limit = np.zeros(0)
        self._setup_bounds()
        # Segments whose control polygon may fold: those with a free parameter (a fixed one cannot
        # move, and a fold it starts with is the seed's, not the fit's).
        self.fold_cos = math.cos(options.max_polygon_turn)
        if options.paper_exact or options.max_polygon_turn >= math.pi:
            self.fold_segs = np.zeros(0, dtype=np.intp)
        else:
            self.fold_segs = np.flatnonzero((self.seg_vars >= 0).any(axis=1))
        if boundary is not None:
            # The grid also serves the report's outside fraction when the fit ignores the boundary.
            self._setup_boundary(boundary)
        self._x = None
        self._cache = None
        self._jac_cells: dict = {}  # see _cells
        self.n_eval = 0
        self.length_term = options.length_weight > 0 and not options.paper_exact and self.I > 0
        self.guards_dropped = 0
        guarded = options.min_radius > 0 and bool((self.cmask & ~self.ccore).any())
        if self.length_term or guarded:
            ev = self.evaluate(self.x0)
            if self.length_term:
                # Reference lengths: the start's sampled length of every offset (inside its spans).
                self.L0 = np.maximum(ev["L"], 1e-9)
            if guarded:
                # A guard node just outside a span that the start already violates lies on road the seeder
                # cut away, typically the swallowtail of an inner offset past its turn's centre: no move
                # can open it, and its penalty tore the kept turn apart (L bracket loops: 0.10 mm).
                drop = self.cmask & ~self.ccore & (ev["g"] > 0.0)
                self.guards_dropped = int(drop.sum())
                self.cmask &= ~drop
            self._x = None
            self._cache = None
            self.n_eval = 0
        fam_present = np.unique(self.inst_fam[self.cmask.any(axis=1)]) if self.I else np.zeros(0, np.intp)
        self.fam_row = np.full(len(fs.families), -1, dtype=np.intp)
        self.fam_row[fam_present] = np.arange(fam_present.size)
        self.n_fam_rows = int(fam_present.size)

    # ------------------------------------------------------------------ setup
    def _setup_boundary(self, geom) -> None:
        spacing = min(f.spacing for f in self.fs.families)
        step = self.opt.grid_step or min(0.5, spacing / 2.0)
        reach = max((abs(f.distance(k)) for f in self.fs.families for k in f.offsets), default=0.0)
        pad = min(reach, 10.0) + 2.0 * spacing + 1.0
        lo = np.asarray(geom.bounds[:2]) - pad
        hi = np.asarray(geom.bounds[2:]) + pad
        self.grid = _distance_grid(geom, (lo[0], lo[1], hi[0], hi[1]), step)
        if not self.inside:
            return
        # Free knot positions: (x, y) variable pairs (a knot's x and y are always free together).
        kv = self.pidx[:, :2]
        kv = kv[(kv[:, 0] >= 0) & (kv[:, 1] >= 0)]
        self.knot_vars = np.unique(kv, axis=0) if kv.size else np.zeros((0, 2), dtype=np.intp)
        if self.knot_vars.size:
            sd0, _ = self.grid(self.x0[self.knot_vars])
            # A knot that starts outside may not go further out; the others stay inside.
            self.knot_limit = np.maximum(-self.opt.knot_margin, sd0)

    def _setup_bounds(self) -> None:
        V = self.V
        x0 = self.vm.x0.copy()
        lb = np.full(V, -np.inf)
        ub = np.full(V, np.inf)
        knots = self.const[:, :2].copy()
        free = self.pidx[:, :2] >= 0
        knots[free] += x0[self.pidx[:, :2][free]]
        chord = np.linalg.norm(knots[self.seg_b] - knots[self.seg_a], axis=1)
        chord = np.maximum(chord, 1e-3)
        # Shorter adjacent chord of every knot.
        adj = np.full(self.K, np.inf)
        np.minimum.at(adj, self.seg_a, chord)
        np.minimum.at(adj, self.seg_b, chord)
        opt = self.opt
        for j in range(2):
            v = self.pidx[:, j]
            m = v >= 0
            step = opt.knot_move * adj[m]
            lb[v[m]] = x0[v[m]] - step
            ub[v[m]] = x0[v[m]] + step
        v = self.pidx[:, 2]
        m = v >= 0
        lb[v[m]] = x0[v[m]] - 0.5 * np.pi
        ub[v[m]] = x0[v[m]] + 0.5 * np.pi
        for v, segchord in ((self.pidx[self.seg_a, 3], chord), (self.pidx[self.seg_b, 4], chord)):
            m = v >= 0
            lb[v[m]] = opt.handle_min * segchord[m]
            ub[v[m]] = opt.handle_max * segchord[m]
        self.lb, self.ub = lb, ub
        self.x0 = np.clip(x0, lb, ub)

    # -------------------------------------------------------------- evaluation
    def _params(self, x: np.ndarray) -> np.ndarray:
        p = self.const.copy()
        m = self.pidx >= 0
        p[m] += x[self.pidx[m]]
        return p

    def _segments(self, x: np.ndarray) -> dict:
        """Root control points cp0 (S,4,2), unit-offset increments E (S,4,2) and what their VJP needs."""
        p = self._params(x)
        a, b = self.seg_a, self.seg_b
        Pa, Pb = p[a, :2], p[b, :2]
        tha, thb = p[a, 2], p[b, 2]
        dpa, dmb = p[a, 3], p[b, 4]
        na = np.stack([np.cos(tha), np.sin(tha)], axis=1)
        nb = np.stack([np.cos(thb), np.sin(thb)], axis=1)
        nua = np.stack([-na[:, 1], na[:, 0]], axis=1)
        nub = np.stack([-nb[:, 1], nb[:, 0]], axis=1)
        Ta = Pa + dpa[:, None] * na
        Tb = Pb - dmb[:, None] * nb
        v = Tb - Ta
        v2 = v[:, 0] ** 2 + v[:, 1] ** 2
        scale = np.maximum(np.hypot(*(Pb - Pa).T), 1e-300)
        # Same degeneracy rule and angle conventions as geometry.families.offset_spline.
        degen = np.sqrt(v2) <= 1e-12 * scale
        phi = np.arctan2(v[:, 1], v[:, 0])
        turn = _wrap(thb - tha)
        alpha = np.where(degen, turn, _wrap(phi - tha))
        beta = np.where(degen, turn, _wrap(thb - phi))
        ta, tb = np.tan(0.5 * alpha), np.tan(0.5 * beta)
        cp0 = np.stack([Pa, Ta, Tb, Pb], axis=1)
        E = np.stack([nua, nua - ta[:, None] * na, nub + tb[:, None] * nb, nub], axis=1)
        return dict(p=p, na=na, nb=nb, nua=nua, nub=nub, dpa=dpa, dmb=dmb, v=v, v2=np.maximum(v2, 1e-300),
                    degen=degen, ta=ta, tb=tb, sa=0.5 / np.cos(0.5 * alpha) ** 2, sb=0.5 / np.cos(0.5 * beta) ** 2,
                    cp0=cp0, E=E)

    def _vjp(self, seg: np.ndarray, d: np.ndarray, G: np.ndarray) -> np.ndarray:
        """Parameter gradients (R, 8) of R scalars with gradients G (R,4,2) on the control points of
        offset ``d`` (R,) of segments ``seg`` (R,); columns as ``seg_vars``."""
        g = self._geo
        na, nb, nua, nub = g["na"][seg], g["nb"][seg], g["nua"][seg], g["nub"][seg]
        dpa, dmb, ta, tb = g["dpa"][seg], g["dmb"][seg], g["ta"][seg], g["tb"][seg]
        G0, G1, G2, G3 = G[:, 0], G[:, 1], G[:, 2], G[:, 3]
        dot = lambda u, w: u[:, 0] * w[:, 0] + u[:, 1] * w[:, 1]  # noqa: E731
        g1n, g1nu = dot(G1, na), dot(G1, nua)
        g2n, g2nu = dot(G2, nb), dot(G2, nub)
        dPa = G0 + G1
        dPb = G2 + G3
        dtha = -d * dot(G0, na) + dpa * g1nu + d * (-g1n - ta * g1nu)
        dthb = -dmb * g2nu + d * (-g2n + tb * g2nu) - d * dot(G3, nb)
        ddpa = g1n.copy()
        ddmb = -g2n
        # Through the polygon turns alpha (at T+) and beta (at T-).
        dal = -d * g["sa"][seg] * g1n
        dbe = d * g["sb"][seg] * g2n
        degen = g["degen"][seg]
        dphi = np.where(degen, 0.0, dal - dbe)
        dtha = dtha - np.where(degen, dal + dbe, dal)
        dthb = dthb + np.where(degen, dal + dbe, dbe)
        vv = g["v"][seg]
        dv = (dphi / g["v2"][seg])[:, None] * np.stack([-vv[:, 1], vv[:, 0]], axis=1)
        dPb = dPb + dv
        dPa = dPa - dv
        ddmb = ddmb - dot(dv, nb)
        ddpa = ddpa - dot(dv, na)
        dthb = dthb - dmb * dot(dv, nub)
        dtha = dtha - dpa * dot(dv, nua)
        return np.stack([dPa[:, 0], dPa[:, 1], dPb[:, 0], dPb[:, 1], dtha, dthb, ddpa, ddmb], axis=1)

    def _grad_x(self, seg, d, G) -> np.ndarray:
        """Gradient w.r.t. x of a sum of scalars (see _vjp)."""
        vals = self._vjp(seg, d, G)
        idx = self.seg_vars[seg]
        m = idx >= 0
        return np.bincount(idx[m], vals[m], self.V)

    def _cells(self, key: str, seg: np.ndarray, rows: np.ndarray):
        """The dense Jacobian cells that the VJP values of instances ``seg`` (scalar r of ``rows``) land in:
        (mask of the values kept, each kept value's cell number, the cells' rows and columns). Fixed for a
        problem (``seg_vars`` never changes), so found once per ``key``."""
        cells = self._jac_cells.get(key)
        if cells is None:
            idx = self.seg_vars[seg]
            m = idx >= 0
            flat, inv = np.unique((rows[:, None] * self.V + idx)[m], return_inverse=True)
            cells = self._jac_cells[key] = (m, inv.ravel(), flat // self.V, flat % self.V)
        return cells

    def _jac_into(self, out: np.ndarray, key: str, vals: np.ndarray, seg: np.ndarray, rows: np.ndarray,
                  negate: bool = False) -> None:
        """Write the dense Jacobian (n_rows, V) of VJP values ``vals`` (R, 8) into ``out``, in place.

        The floats are those of one ``np.bincount`` over the whole dense matrix (each cell sums its values
        from 0.0 in the same order; ``negate``: that matrix negated, empty cells −0.0), without allocating
        it: a fresh (n_rows·V) array per evaluation, its pages faulted in, cost more than the fit's maths
        on the larger sets."""
        m, inv, r, c = self._cells(key, seg, rows)
        s = np.bincount(inv, vals[m], r.size)
        out.fill(-0.0 if negate else 0.0)
        out[r, c] = -s if negate else s

    def evaluate(self, x: np.ndarray) -> dict:
        if self._x is not None and np.array_equal(x, self._x):
            return self._cache
        self.n_eval += 1
        opt = self.opt
        self._geo = geo = self._segments(x)
        seg, d = self.inst_seg, self.inst_d
        cp = geo["cp0"][seg] + d[:, None, None] * geo["E"][seg]  # (I,4,2)
        I = self.I
        out = {}
        T = self.tm.size
        p = np.matmul(self.B0m, cp).reshape(-1, 2)
        d1 = np.matmul(self.B1m, cp).reshape(-1, 2)
        c, s, cx, cy, sx, sy = self.field.doubled(p, grad=True)
        a, b = d1[:, 0], d1[:, 1]
        q = np.maximum(a * a + b * b, 1e-300)
        phi = np.arctan2(b, a)
        c2, s2 = np.cos(2 * phi), np.sin(2 * phi)
        N = p.shape[0]
        if self.exact:
            th = 0.5 * np.arctan2(s, c)
            cosd = np.cos(phi - th)
            sg = np.sign(cosd)
            h = np.abs(cosd)
            dh_dphi = -sg * np.sin(phi - th)
            rr = np.maximum(c * c + s * s, 1e-300)
            # dh/dth = -dh/dphi; th = atan2(s, c)/2.
            dh_dp = -dh_dphi[:, None] * 0.5 * np.stack([c * sx - s * cx, c * sy - s * cy], axis=1) / rr[:, None]
        else:
            h = 0.5 * (1.0 + c2 * c + s2 * s)
            dh_dphi = c2 * s - s2 * c
            dh_dp = 0.5 * np.stack([c2 * cx + s2 * sx, c2 * cy + s2 * sy], axis=1)
        # Samples outside the spans weigh nothing; N counts the samples inside.
        wt = self.wm.ravel()
        N = self.N
        obj = -np.dot(wt, h) / N
        gp = -(wt / N)[:, None] * dh_dp
        gd1 = -(wt * dh_dphi / q / N)[:, None] * np.stack([-b, a], axis=1)
        if self.inside:
            sd, gsd = self.grid(p)
            w = np.repeat(self.inst_w, T)
            e = np.maximum(0.0, sd + 0.5 * w) / w
            obj += opt.outside_weight * np.dot(wt, e * e) / N
            gp = gp + ((2.0 * opt.outside_weight / N) * wt * e / w)[:, None] * gsd
        # Sampled length of every offset (midpoint rule in t: each sample stands for 1/T of a segment).
        speed = np.sqrt(q)
        grp = np.repeat(self.inst_grp, T)
        L = np.bincount(grp, wt * speed / T, self.n_grp)
        out["L"] = L
        if self.length_term and self.L0 is not None:
            shrink = np.maximum(0.0, 1.0 - L / self.L0)
            lam = opt.length_weight
            obj += lam * np.dot(self.grp_n, shrink * shrink) / N
            dL = -2.0 * lam * self.grp_n * shrink / self.L0 / N  # d penalty / d L per offset
            gd1 = gd1 + (dL[grp] * wt / T / speed)[:, None] * d1
        Gcp = (np.matmul(self.B0m.T, gp.reshape(I, T, 2))
               + np.matmul(self.B1m.T, gd1.reshape(I, T, 2)))
        out["obj"], out["Gcp"] = obj, Gcp
        # Curvature: g = r²κ² − 1 at the constraint samples (both segment ends included).
        d1c = np.matmul(self.B1c, cp)
        d2c = np.matmul(self.B2c, cp)
        a, b = d1c[..., 0], d1c[..., 1]
        e2, g2 = d2c[..., 0], d2c[..., 1]
        cross = a * g2 - b * e2
        q = np.maximum(a * a + b * b, 1e-300)
        q3 = q * q * q
        r2 = self.r_req ** 2 if self.r_req > 0 else 1.0
        # The constraint is log((1 + r²κ²)/2) ≤ 0: the same bound, ≈ (r²κ² − 1)/2 near it, but only
        # logarithmic in a near-cusp of a seed (r²κ² ~ 1e9 there), which left NLopt's CCSA dual so badly
        # scaled that one iteration took minutes. Samples outside the spans are pushed far below any
        # aggregate (their KS weight is 0).
        rk = r2 * cross * cross / q3
        inv = 1.0 / (1.0 + rk)
        out["g"] = np.where(self.cmask, np.log1p(rk) - math.log(2.0), -1e3)  # (I, Tc)
        dg_da = inv * r2 * (2 * cross * g2 * q - 6 * a * cross * cross) / (q3 * q)
        dg_db = inv * r2 * (-2 * cross * e2 * q - 6 * b * cross * cross) / (q3 * q)
        dg_de = -2 * inv * r2 * cross * b / q3
        dg_dg = 2 * inv * r2 * cross * a / q3
        # Masked samples are the constant −1e3: no gradient (an instance whose samples are all masked has
        # uniform KS weights, which would otherwise hand its aggregate the curvature's gradient).
        live = self.cmask[..., None]
        out["gd1"] = np.where(live, np.stack([dg_da, dg_db], axis=-1), 0.0)  # (I, Tc, 2): dg/dx', dg/dx''
        out["gd2"] = np.where(live, np.stack([dg_de, dg_dg], axis=-1), 0.0)
        self._cache = out
        self._x = x.copy()
        return out

    def _weighted_cp_grad(self, ev: dict, w: np.ndarray, sel) -> np.ndarray:
        """Control-point gradients (R,4,2) of sum_t w[r,t]·g[r,t] for the instances ``sel``."""
        return (np.matmul(self.B1c.T, w[..., None] * ev["gd1"][sel])
                + np.matmul(self.B2c.T, w[..., None] * ev["gd2"][sel]))

    # ------------------------------------------------------------ constraints
    def _ks(self, g: np.ndarray, groups: np.ndarray, n_groups: int):
        """KS aggregate of g (K,) per group; returns values (G,) and per-element weights (K,)."""
        rho = 2.0 * self.opt.ks_rho  # on log((1 + r²κ²)/2) ≈ (r²κ² − 1)/2: the same margin as ks_rho on r²κ² − 1
        gmax = np.full(n_groups, -np.inf)
        np.maximum.at(gmax, groups, g)
        ex = np.exp(rho * (g - gmax[groups]))
        ssum = np.bincount(groups, ex, n_groups)
        return gmax + np.log(ssum) / rho, ex / ssum[groups]

    def n_constraints(self) -> int:
        m = self.knot_vars.shape[0] + 2 * self.fold_segs.size
        if self.opt.min_radius > 0:
            m += {"sample": int(self.cmask.sum()), "segment": self.I,
                  "offset": self.n_grp}.get(self.aggregation, self.n_fam_rows)
        return m

    def objective(self, x, grad):
        ev = self.evaluate(x)
        if grad.size:
            grad[:] = self._grad_x(self.inst_seg, self.inst_d, ev["Gcp"])
        return float(ev["obj"])

    def constraints(self, result, x, grad):
        ev = self.evaluate(x)
        parts = []
        need = grad.size > 0
        row = 0  # the next Jacobian row: each block is written into ``grad`` in place
        if self.opt.min_radius > 0:
            g = ev["g"]
            I, Tc = g.shape
            if self.aggregation == "sample":
                cm = self.cmask.ravel()
                parts.append(g.ravel()[cm])
                if need:
                    M = int(cm.sum())
                    Gs = (self.B1c[None, :, :, None] * ev["gd1"][:, :, None, :]
                          + self.B2c[None, :, :, None] * ev["gd2"][:, :, None, :])  # (I, Tc, 4, 2)
                    seg = np.repeat(self.inst_seg, Tc)[cm]
                    vals = self._vjp(seg, np.repeat(self.inst_d, Tc)[cm], Gs.reshape(I * Tc, 4, 2)[cm])
                    self._jac_into(grad[row:row + M], "sample", vals, seg, np.arange(M))
                    row += M
            else:
                per_seg = self.aggregation in ("segment", "offset")
                if self.aggregation == "segment":
                    rows, n_g = np.arange(I), I
                elif self.aggregation == "offset":
                    rows, n_g = self.inst_grp, self.n_grp
                else:
                    rows, n_g = self.fam_row[self.inst_fam], self.n_fam_rows
                if per_seg:
                    val, w = self._ks(g.ravel(), np.repeat(rows, Tc), n_g)
                    w = w.reshape(I, Tc)
                else:
                    live = rows >= 0
                    val, wl = self._ks(g[live].ravel(), np.repeat(rows[live], Tc), n_g)
                    w = np.zeros((I, Tc))
                    w[live] = wl.reshape(-1, Tc)
                    rows = np.maximum(rows, 0)
                parts.append(val)
                if need:
                    Gi = self._weighted_cp_grad(ev, w, slice(None))
                    vals = self._vjp(self.inst_seg, self.inst_d, Gi)
                    self._jac_into(grad[row:row + n_g], self.aggregation, vals, self.inst_seg, rows)
                    row += n_g
        if self.knot_vars.size:
            P = x[self.knot_vars]
            sd, gsd = self.grid(P)
            parts.append(sd - self.knot_limit)
            if need:
                J = grad[row:row + P.shape[0]]
                J.fill(0.0)
                rr = np.arange(P.shape[0])
                J[rr, self.knot_vars[:, 0]] = gsd[:, 0]
                J[rr, self.knot_vars[:, 1]] = gsd[:, 1]
                row += P.shape[0]
        if self.fold_segs.size:
            val = self._fold_rows(grad[row:row + 2 * self.fold_segs.size] if need else None)
            parts.append(val)
        result[:] = np.concatenate(parts) if parts else np.zeros(0)

    def _fold_rows(self, jac: np.ndarray | None) -> np.ndarray:
        """cos(max_polygon_turn) − cos(turn) ≤ 0 at both handle ends of every foldable segment.

        cos α = v̂·n_a and cos β = v̂·n_b, v the control polygon's middle leg; rows ordered
        (α of each segment, then β of each), their Jacobian written into ``jac`` (2·segments, V) unless
        None. Uses the geometry of the last :meth:`evaluate`.
        """
        g = self._geo
        seg = self.fold_segs
        v = g["v"][seg]
        vlen = np.sqrt(g["v2"][seg])[:, None]
        u = v / vlen
        rows = []
        for half, (n, nu, end) in enumerate(((g["na"][seg], g["nua"][seg], "a"), (g["nb"][seg], g["nub"][seg], "b"))):
            c = np.sum(u * n, axis=1)
            rows.append(self.fold_cos - c)
            if jac is None:
                continue
            # dc = w·dv + (v̂·n⊥)·dθ_end, with w = (n − c v̂)/|v| and v = Pb − d⁻_b n_b − Pa − d⁺_a n_a.
            w = (n - c[:, None] * u) / vlen
            dot = lambda p, q: p[:, 0] * q[:, 0] + p[:, 1] * q[:, 1]  # noqa: E731
            own = dot(u, nu)
            dtha = -g["dpa"][seg] * dot(w, g["nua"][seg]) + (own if end == "a" else 0.0)
            dthb = -g["dmb"][seg] * dot(w, g["nub"][seg]) + (own if end == "b" else 0.0)
            dc = np.stack([-w[:, 0], -w[:, 1], w[:, 0], w[:, 1], dtha, dthb,
                           -dot(w, g["na"][seg]), -dot(w, g["nb"][seg])], axis=1)
            self._jac_into(jac[half * seg.size:(half + 1) * seg.size], "fold", dc, seg, np.arange(seg.size),
                           negate=True)
        return np.concatenate(rows)

    def max_violation(self, x) -> float:
        m = self.n_constraints()
        if m == 0:
            return 0.0
        out = np.zeros(m)
        self.constraints(out, x, np.zeros(0))
        return float(out.max())
