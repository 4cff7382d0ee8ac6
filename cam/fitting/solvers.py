"""Running the fit: the augmented Lagrangian (``AUGLAG_LBFGS``) and NLopt wrappers, the fallback and
back-off after a bad run, the search for the largest reachable radius of an infeasible family, and
:func:`fit_families`, which drives them over a family set. Units: mm and radians.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import math
import re
import time

import nlopt
import numpy as np
import shapely

from cam.fitting.measures import _DistanceGrid, alignment_eq5, _mid_params, _offset_mask, offset_min_radii
from cam.fitting.options import (AUGLAG_FEASIBILITY, AUGLAG_INNER_EVALS, AUGLAG_MAX_OUTER, AUGLAG_RHO0, AUGLAG_RHO_MAX,
                                 REACHABLE_EVALS, SLSQP_MAX_VARIABLES, FitOptions)
from cam.fitting.problem import _Problem
from cam.fitting.reports import FamilyFitReport, FitReport
from geometry.bezier import bernstein
from geometry.families import FamilySet


#: What a failed NLopt run raises: nlopt >= 2.8 has its own exception classes (not RuntimeError), and
#: its RoundoffLimited and ForcedStop derive from Exception only: an optimiser that stops early on
#: roundoff (seen on a NIST FTC part under ``--alternate branches``) is a stop, its best point kept.
_NLOPT_FAILURES = (RuntimeError, ValueError) + tuple(
    getattr(nlopt, name) for name in ("exception", "RoundoffLimited", "ForcedStop") if hasattr(nlopt, name))

_NLOPT_RESULTS = {
    1: "SUCCESS", 2: "STOPVAL_REACHED", 3: "FTOL_REACHED", 4: "XTOL_REACHED", 5: "MAXEVAL_REACHED",
    6: "MAXTIME_REACHED", -1: "FAILURE", -2: "INVALID_ARGS", -3: "OUT_OF_MEMORY", -4: "ROUNDOFF_LIMITED",
    -5: "FORCED_STOP",
}


def _run_auglag(prob: _Problem, options: FitOptions, x0: np.ndarray, max_eval: int):
    """Augmented Lagrangian (Powell–Hestenes–Rockafellar) for ``min obj s.t. c ≤ 0`` within the bounds.

    Each subproblem ``obj + Σ (max(0, λ + ρc)² − λ²) / 2ρ`` is solved by NLopt's bounded ``LD_LBFGS``;
    then λ ← max(0, λ + ρc), and ρ grows tenfold whenever the violation did not fall to a quarter.
    Stops when the point is feasible (max c ≤ :data:`AUGLAG_FEASIBILITY`) and the objective moved less
    than ``ftol`` (relative), or the budget is spent; returns the best feasible point seen (the least
    violating one when none was).
    """
    m = prob.n_constraints()
    lam = np.zeros(m)
    rho = AUGLAG_RHO0
    c = np.zeros(m)
    J = np.zeros((m, prob.V))
    best = [None, math.inf, math.inf]  # x, objective, violation

    def note(x, f, viol):
        feasible = viol <= AUGLAG_FEASIBILITY
        b_feasible = best[2] <= AUGLAG_FEASIBILITY
        if (feasible and (not b_feasible or f < best[1])) or (not feasible and not b_feasible and viol < best[2]):
            best[:] = [x.copy(), f, viol]

    def lagrangian(x, grad):
        gf = np.zeros(prob.V) if grad.size else np.zeros(0)
        f = prob.objective(x, gf)
        if m:
            prob.constraints(c, x, J if grad.size else np.zeros(0))
            sh = np.maximum(0.0, lam + rho * c)
            val = f + float(sh @ sh - lam @ lam) / (2.0 * rho)
            if grad.size:
                grad[:] = gf + J.T @ sh
            note(x, f, float(c.max()))
        else:
            val = f
            if grad.size:
                grad[:] = gf
            note(x, f, 0.0)
        return val

    x = np.clip(x0, prob.lb, prob.ub)
    f_prev, viol_prev, code = math.inf, math.inf, 5
    for _outer in range(AUGLAG_MAX_OUTER):
        if prob.n_eval >= max_eval:
            break
        n_before = prob.n_eval
        opt = nlopt.opt(nlopt.LD_LBFGS, prob.V)
        opt.set_lower_bounds(prob.lb)
        opt.set_upper_bounds(prob.ub)
        opt.set_min_objective(lagrangian)
        opt.set_xtol_rel(options.xtol * 1e-2)
        opt.set_ftol_rel(options.ftol * 1e-2)
        opt.set_maxeval(int(max(1, min(AUGLAG_INNER_EVALS, max_eval - prob.n_eval))))
        try:
            x = np.asarray(opt.optimize(x), dtype=float)
        except _NLOPT_FAILURES:
            # A failed line search (e.g. on a noisy field) still leaves the best point in `best`.
            x = best[0].copy() if best[0] is not None else x
        f = prob.objective(x, np.zeros(0))
        if m:
            prob.constraints(c, x, np.zeros(0))
            viol = float(c.max())
            lam = np.maximum(0.0, lam + rho * c)
        else:
            viol = 0.0
        note(x, f, viol)
        if prob.n_eval == n_before and viol > AUGLAG_FEASIBILITY and rho >= AUGLAG_RHO_MAX:
            code = -4  # the subproblem no longer moves and the penalty is at its cap
            break
        if viol <= AUGLAG_FEASIBILITY and abs(f - f_prev) <= options.ftol * max(abs(f), 1e-12) * 1e2:
            code = 3
            break
        if viol > AUGLAG_FEASIBILITY and viol > 0.25 * viol_prev:
            rho = min(rho * 10.0, AUGLAG_RHO_MAX)
        f_prev, viol_prev = f, viol
    return (best[0] if best[0] is not None else x), _NLOPT_RESULTS.get(code, str(code))


def _run_nlopt(prob: _Problem, options: FitOptions, x0: np.ndarray, max_eval: int):
    if options.algorithm == "AUGLAG_LBFGS":
        return _run_auglag(prob, options, x0, max_eval)
    algo = getattr(nlopt, options.algorithm)
    opt = nlopt.opt(algo, prob.V)
    opt.set_lower_bounds(prob.lb)
    opt.set_upper_bounds(prob.ub)
    opt.set_min_objective(prob.objective)
    m = prob.n_constraints()
    if m:
        opt.add_inequality_mconstraint(prob.constraints, np.full(m, 1e-8))
    opt.set_maxeval(int(max_eval))
    opt.set_xtol_rel(options.xtol)
    opt.set_ftol_rel(options.ftol)
    if options.algorithm in ("LD_MMA", "LD_CCSAQ") and hasattr(opt, "set_param"):
        # The CCSA dual subproblem is solved to 1e-14 by default; 1e-8 is ample and ~25 % faster here.
        opt.set_param("dual_ftol_rel", 1e-8)
    if options.algorithm == "LN_COBYLA":
        # COBYLA's initial trust region: a tenth of each variable's box.
        opt.set_initial_step(np.maximum(0.1 * (prob.ub - prob.lb), 1e-6))
    try:
        x = opt.optimize(x0)
        code = opt.last_optimize_result()
    except nlopt.RoundoffLimited:
        x, code = _fallback(prob, x0), -4
    except _NLOPT_FAILURES:
        # e.g. L-BFGS's line search failing on a noisy field: keep the last point only if it is no worse.
        x, code = _fallback(prob, x0), -1
    return np.asarray(x, dtype=float), _NLOPT_RESULTS.get(int(code), str(code))


def _fallback(prob: _Problem, x0: np.ndarray) -> np.ndarray:
    """After a failed run: the last evaluated point if it is no worse than ``x0`` (objective and
    constraint violation), else ``x0``."""
    if prob._x is None:
        return x0
    x = prob._x.copy()
    tol = 1e-9
    ok_v = max(prob.max_violation(x), 0.0) <= max(prob.max_violation(x0), 0.0) + tol
    ok_f = prob.objective(x, np.zeros(0)) <= prob.objective(x0, np.zeros(0)) + tol
    return x if ok_v and ok_f else x0


def _back_off(prob: _Problem, fs: FamilySet, x: np.ndarray, options: FitOptions,
              radii: dict | None = None) -> tuple[np.ndarray, int]:
    """Families that the fit left below r_min although the start kept it move back toward the start.

    The start is the seed (or warm start), which the seeder makes keep r_min on its spans, so a fit that
    ends worse there is a solver failure, not an infeasible request. Each such family's variables are
    pulled to ``x0 + τ(x − x0)`` for τ = 1/2, 1/4, ... 0, the largest τ that brings it within r_min
    without pushing another family out of it; if families remain out, the whole point is blended the
    same way, and a result whose objective is worse than the start's is the start. Radii as in the
    report (64 samples per segment inside the spans; ``radii``: :func:`offset_min_radii` of ``x`` when the
    caller has it, computed otherwise). Returns the point and how many families moved (0: ``x`` unchanged).
    """
    if options.min_radius <= 0 or prob.V == 0:
        return x, 0
    need = options.min_radius * (1.0 - options.radius_tolerance)
    x0 = prob.x0

    def ok(z) -> np.ndarray:
        r = offset_min_radii(fs.with_variables(prob.vm, z), 64, options.use_spans)
        return np.array([r[f.id][0] >= need for f in fs.families])

    if radii is None:
        radii = offset_min_radii(fs.with_variables(prob.vm, x), 64, options.use_spans)
    if not any(radii[f.id][0] < need for f in fs.families):
        return x, 0
    ok_x = np.array([radii[f.id][0] >= need for f in fs.families])
    if ok_x.all():
        return x, 0
    ok_0 = ok(x0)
    bad = np.flatnonzero(~ok_x & ok_0)
    if not bad.size:
        return x, 0
    taus = np.r_[0.5 ** np.arange(1, 7), 0.0]
    for fi in bad:
        if ok_x[fi]:
            continue  # an earlier family's move already restored it (shared knots)
        cols = prob.pidx[prob.k0[fi]:prob.k0[fi] + prob.roots[fi].n_knots].ravel()
        cols = np.unique(cols[cols >= 0])
        for tau in taus:
            z = x.copy()
            z[cols] = x0[cols] + tau * (x[cols] - x0[cols])
            ok_z = ok(z)
            if ok_z[fi] and not np.any(ok_x & ~ok_z):
                x, ok_x = z, ok_z
                break
    if np.any(~ok_x & ok_0):
        for tau in taus:
            z = x0 + tau * (x - x0)
            ok_z = ok(z)
            if not np.any(~ok_z & ok_0):
                x = z
                break
    if prob.objective(x, np.zeros(0)) > prob.objective(x0, np.zeros(0)):
        x = x0.copy()
    return x, int(bad.size)


def _apply_start(fs: FamilySet, start: FamilySet) -> FamilySet:
    """``fs`` with the free values of ``start`` (same structure); fixed knots/tangents keep fs's values."""
    if [f.id for f in fs.families] != [f.id for f in start.families]:
        raise ValueError("warm start: family ids differ from the set being fitted")
    out = fs.copy()
    for f, g in zip(out.families, start.families):
        r, s = f.root, g.root
        if r.n_knots != s.n_knots or r.closed != s.closed:
            raise ValueError(f"warm start: family {f.id!r} has a different number of knots or closedness")
        keep_k = r.fixed_knot[:, None]
        r.knots[:] = np.where(keep_k, r.knots, s.knots)
        r.angles[:] = np.where(r.fixed_tangent, r.angles, s.angles)
        r.d_plus[:] = s.d_plus
        r.d_minus[:] = s.d_minus
    return out.synchronize()


#: Fits done lately (:func:`_fit_key` -> field, final point, report): the plates' ``branches`` set is their
#: ``field`` set under other ids (:mod:`cam.seeding`), and fitting it again gives the same floats.
_FITS: dict = {}
_FITS_KEPT = 4


def _fit_key(fs: FamilySet, field, options: FitOptions, boundary, start: FamilySet | None) -> str | None:
    """Everything a fit reads, family ids left out (families and links by position), as a hex digest; the
    field by identity (the memo keeps it alive). None when ``start``'s ids differ from ``fs``'s (an error)."""
    if start is not None and [f.id for f in start.families] != [f.id for f in fs.families]:
        return None
    pos = {f.id: i for i, f in enumerate(fs.families)}
    h = hashlib.sha256()
    for group in (fs,) if start is None else (fs, start):
        for f in group.families:
            r = f.root
            for a in (r.knots, r.angles, r.d_plus, r.d_minus, r.fixed_tangent, r.fixed_knot):
                h.update(np.ascontiguousarray(a).tobytes())
            spans = f.tags.get("spans") if isinstance(f.tags, dict) else None
            h.update(repr((r.closed, f.spacing, tuple(f.offsets), spans)).encode())
        h.update(repr([(pos.get(lk.a[0], lk.a[0]), lk.a[1], pos.get(lk.b[0], lk.b[0]), lk.b[1], lk.reversed)
                       for lk in group.links]).encode())
    h.update(repr((id(field), options, None if boundary is None else shapely.to_wkb(boundary))).encode())
    return h.hexdigest()


def _renamed_report(rep: FitReport, old: list[str], new: list[str], seconds: float) -> FitReport:
    """``rep`` of a fit whose families were ``old``, for the same fit of the families ``new`` (by position)."""
    names = {a: b for a, b in zip(old, new)}
    # one pass: ids may swap or chain (a -> b, b -> c), so replacing them one after another would rename twice
    message = re.sub(r"family ('[^']*') ", lambda m: f"family {names.get(m.group(1)[1:-1], m.group(1)[1:-1])!r} ",
                     rep.message)
    return dataclasses.replace(
        rep, min_radius={b: rep.min_radius[a] for a, b in zip(old, new)}, message=message, seconds=seconds,
        families=[dataclasses.replace(fr, id=b) for fr, b in zip(rep.families, new)])


def fit_families(family_set: FamilySet, field, options: FitOptions | None = None, boundary=None, *,
                 start: FamilySet | None = None) -> tuple[FamilySet, FitReport]:
    """Fit every family of ``family_set`` to ``field`` (eq. 4): maximise alignment under r ≥ r_min.

    Args:
        family_set: the seed (not modified). Its links are synchronised first.
        field: an OrientationField of this layer (``doubled``/``direction``; use ``field.for_z(z)``).
        options: :class:`FitOptions`; defaults if None.
        boundary: the slice (shapely Polygon/MultiPolygon, mm) for the side constraints and the outside
            penalty; None (or ``stay_inside=False`` / ``paper_exact``) fits without them.
        start: a previous fitted set of the same structure (ids, knot counts) to start from, e.g. the
            layer below; its fixed knots/tangents are ignored in favour of ``family_set``'s.

    Returns:
        (fitted FamilySet, FitReport). The fitted set has the same families, offsets, links and tags.
        An infeasible radius request still returns the best fit found, with ``constraint_satisfied``
        False and a message naming the family and the largest radius it can reach.
    """
    options = options or FitOptions()
    t0 = time.perf_counter()
    seed = family_set.copy().synchronize()
    fs = _apply_start(seed, start) if start is not None else seed
    key = _fit_key(family_set, field, options, boundary, start)
    hit = _FITS.get(key) if key is not None else None
    if hit is not None:
        _field, x, rep, old = hit
        fitted = fs.with_variables(fs.variables(), x)
        return fitted, _renamed_report(rep, old, [f.id for f in fs.families], time.perf_counter() - t0)
    n_rep = 64
    spans = options.use_spans
    f_before, fam_before = alignment_eq5(seed, field, options.samples_per_segment, per_family=True, use_spans=spans)
    r_before = offset_min_radii(seed, n_rep, spans)
    prob = _Problem(fs, field, options, boundary)
    outside = (lambda s: _outside_fraction(s, prob.grid, use_spans=spans)) if prob.grid is not None else (lambda s: None)
    out_before = outside(seed)
    seed_prob = prob if start is None else _Problem(seed, field, options, boundary)
    obj_before = seed_prob.objective(seed_prob.x0, np.zeros(0))
    backed = 0
    if prob.V == 0:
        x, result = prob.x0, "NO_VARIABLES"
    else:
        x0 = prob.x0
        budget = options.max_eval
        if options.algorithm in ("LD_MMA", "LD_CCSAQ") and prob.V <= SLSQP_MAX_VARIABLES and prob.max_violation(x0) > 0:
            # CCSA methods creep when they start infeasible (their separable approximations miss how knots
            # and handles must move together to open a turn); SLSQP's quasi-Newton step restores feasibility.
            restore = dataclasses.replace(options, algorithm="LD_SLSQP", xtol=1e-6, ftol=1e-9)
            x1, _ = _run_nlopt(prob, restore, x0, max(1, budget // 2))
            budget = max(1, budget - prob.n_eval)
            if prob.max_violation(x1) < prob.max_violation(x0):
                x0 = x1
        x, result = _run_nlopt(prob, options, x0, budget)
    iterations = prob.n_eval
    r_min = options.min_radius
    fitted = fs.with_variables(prob.vm, x)
    r_after = offset_min_radii(fitted, n_rep, spans)
    if prob.V:
        x, backed = _back_off(prob, fs, x, options, r_after)
        if backed:
            fitted = fs.with_variables(prob.vm, x)
            r_after = offset_min_radii(fitted, n_rep, spans)
    obj_after = prob.objective(x, np.zeros(0))
    f_after, fam_after = alignment_eq5(fitted, field, options.samples_per_segment, per_family=True, use_spans=spans)
    fams = []
    for fi, fam in enumerate(fitted.families):
        ra, k = r_after[fam.id]
        ok = r_min <= 0 or ra >= r_min * (1.0 - options.radius_tolerance)
        fams.append(FamilyFitReport(fam.id, fam_before[fam.id], fam_after[fam.id], r_before[fam.id][0], ra, k, ok))
    messages = []
    for fi, fr in enumerate(fams):
        if fr.feasible:
            continue
        msg = (f"family {fr.id!r} cannot keep a turning radius of {r_min:g} mm: the tightest turn "
               f"(offset {fr.tightest_offset}) is {fr.min_radius_after:.3g} mm after fitting")
        if options.reachable_radius:
            reach = _reachable_radius(fs, field, options, boundary, fi)
            fr.reachable_radius = max(reach, fr.min_radius_after, fr.min_radius_before)
            msg += f" and the largest minimum radius it reaches alone (shared knots free) is {fr.reachable_radius:.3g} mm"
        messages.append(msg)
    report = FitReport(
        f_before=f_before, f_after=f_after, objective_before=float(obj_before), objective_after=float(obj_after),
        min_radius={fr.id: fr.min_radius_after for fr in fams}, r_min=r_min,
        constraint_satisfied=all(fr.feasible for fr in fams), iterations=iterations,
        seconds=time.perf_counter() - t0, algorithm=options.algorithm, nlopt_result=result,
        outside_before=out_before, outside_after=outside(fitted), message="; ".join(messages), families=fams,
        warm_started=start is not None, n_variables=prob.V, n_constraints=prob.n_constraints(), backed_off=backed,
    )
    if key is not None:
        _FITS[key] = (field, np.array(x, dtype=float), copy.deepcopy(report), [f.id for f in fs.families])
        while len(_FITS) > _FITS_KEPT:
            del _FITS[next(iter(_FITS))]
    return fitted, report


def _outside_fraction(fs: FamilySet, grid: _DistanceGrid, n: int = 16, use_spans: bool = True) -> float:
    """Fraction of road-centre samples (mid-cell, every listed offset, inside its spans) outside the slice."""
    t = _mid_params(n)
    B0 = bernstein(t, 0)
    pts = []
    for fam in fs.families:
        u = np.arange(fam.root.n_segments)[:, None] + t[None, :]
        for k in fam.offsets:
            m = _offset_mask(fam, k, u, use_spans).ravel()
            pts.append(np.einsum("tj,sjc->stc", B0, fam.offset(k).control_points()).reshape(-1, 2)[m])
    pts = np.concatenate(pts) if pts else np.zeros((0, 2))
    if not len(pts):
        return 0.0
    sd, _ = grid(pts)
    return float(np.mean(sd > 0))


def _reachable_radius(fs: FamilySet, field, options: FitOptions, boundary, fi: int) -> float:
    """Largest min radius (mm) family ``fi`` reaches when a fit maximises it under the same bounds and
    side constraints: minimise t subject to r_min²κ² − 1 ≤ t on every offset segment of the family.

    Only the family's own root is optimised (alone, its shared knots free): nothing else enters its
    radius, and the whole layer's variables made this search ~50 s on the L bracket (544 variables under
    MMA, where the family's 50 take SLSQP well under a second).
    """
    fam = fs.families[fi]
    own = FamilySet([fam.copy()], [], dict(fs.tags))
    opts = dataclasses.replace(options, constraint="segment", paper_exact=False, stay_inside=options.inside_terms,
                               radius_margin=0.0, min_radius=max(options.min_radius, 1e-3))
    prob = _Problem(own, field, opts, boundary)
    V = prob.V
    if V == 0:
        return offset_min_radii(own, use_spans=options.use_spans)[fam.id][0]
    n_curv = prob.I if prob.aggregation == "segment" else prob.n_grp
    m = prob.n_constraints()
    curv = (np.arange(m) < n_curv).astype(float)
    x0 = prob.x0
    # The best point seen (least radius shortfall with the knots inside): SLSQP returns its start unless
    # it ends feasible in t, which 200 evaluations often do not reach while the radius already grew.
    best = [x0.copy(), math.inf]

    def cons(result, z, grad):
        prob.constraints(result, z[:V], grad[:, :V] if grad.size else np.zeros(0))
        worst = float(result[:n_curv].max(initial=-math.inf))
        if worst < best[1] and float(result[n_curv:].max(initial=0.0)) <= 1e-6:
            best[:] = [z[:V].copy(), worst]
        result[:] -= z[V] * curv
        if grad.size:
            grad[:, V] = -curv

    def obj(z, grad):
        if grad.size:
            grad[:] = 0.0
            grad[V] = 1.0
        return float(z[V])

    c0 = np.zeros(m)
    prob.constraints(c0, x0, np.zeros(0))
    t0 = float(c0[curv > 0].max(initial=0.0)) + 1e-3
    # SLSQP's dense quasi-Newton step is cubic in the variables; beyond SLSQP_MAX_VARIABLES (a family
    # of ~40 knots) MMA, whose dual has one variable per constraint.
    small = V + 1 <= SLSQP_MAX_VARIABLES
    opt = nlopt.opt(nlopt.LD_SLSQP if small else nlopt.LD_MMA, V + 1)
    opt.set_lower_bounds(np.r_[prob.lb, -1.0])
    opt.set_upper_bounds(np.r_[prob.ub, max(t0, 1.0) * 10.0])
    opt.set_min_objective(obj)
    opt.add_inequality_mconstraint(cons, np.full(m, 1e-8))
    opt.set_maxeval(int(min(options.max_eval, REACHABLE_EVALS)))
    opt.set_xtol_rel(1e-6)
    opt.set_ftol_rel(1e-9)
    try:
        opt.optimize(np.r_[x0, t0])
    except _NLOPT_FAILURES:
        pass  # e.g. SLSQP's "more than iter line search steps": the best point is kept anyway
    return offset_min_radii(own.with_variables(prob.vm, best[0]), use_spans=options.use_spans)[fam.id][0]
