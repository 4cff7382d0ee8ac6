"""Fit spline families to an orientation field under a minimum turning radius (paper §2.3, eq. 4–6).

The design variables are those of :meth:`geometry.families.FamilySet.variables`: knot positions (mm),
tangent angles (rad) and handle lengths d± (mm) of every family's root, shared knots counted once and
fixed knots/tangents left out. Every offset of a family is a Tiller–Hansen offset of the root, and its
control points are *affine in the offset distance*: ``cp(d) = cp_root + d·E`` with ``E`` the control
points of the unit offset minus the root's. Their Jacobian with respect to the root parameters is
likewise ``A(d) = A(0) + d·(A(1) − A(0))`` (the handle corrections ``d·tan(α/2)`` are linear in ``d``), so
two sparse Jacobians per family give the exact gradient of anything sampled on any offset.

**Objective.** The paper's alignment (eq. 5)

    f = mean over samples k of every listed offset of every family of |t̂_k · v(x_k)|

with t̂ the unit road direction and v the unit field direction, at ``samples_per_segment`` mid-cell
parameters ``t = (j + ½)/n`` of every segment. By default the fitter maximises the smooth surrogate
``mean cos²(φ − θ) = mean (1 + t₂·(c, s))/2`` (t₂ the doubled road direction, (c, s) the doubled field,
see :meth:`geometry.field.OrientationField.doubled`), which has the same optimum for aligned roads and no
kink where a road is perpendicular to the field; eq. 5 itself is always what is reported. With
``paper_exact`` the fitter maximises eq. 5 directly.

**Constraint.** Radius of curvature ≥ r_min on every offset (eq. 6). As printed, the paper's
``g_i = min r − r_min ≤ 0`` has the sign reversed (it would demand *tight* turns); the intent is
``r_min − min r ≤ 0``. It is imposed in the smooth form ``r_min²·κ² − 1 ≤ 0`` at the samples
``t = linspace(0, 1, n)`` of every segment (both ends included: curvature jumps at a C¹ knot), either per
sample, per offset segment (Kreisselmeier–Steinhauser aggregate, the default) or per family (one KS
aggregate, the literal eq. 6). Inner offsets of a bend are tighter than the root, so all listed offsets
are constrained. On a family with spans (kept pieces) the samples are those inside the spans plus guard
nodes up to one node gap beyond each span end; a guard the start already violates is dropped (it lies on
road the seeder cut away, often the cusp of an inner offset past its turn's centre, which no move can
open). A solver point that leaves a family below r_min although the start kept it is pulled back toward
the start (:attr:`FitReport.backed_off`).

**Staying in the part** (not in the paper; on unless ``stay_inside=False`` or ``paper_exact``): every free
root knot is kept inside the slice (signed distance ≤ 0, or no further out than it started) and a penalty
``outside_weight · mean((max(0, sd(x) + w/2)) / w)²`` over the samples of every offset discourages road
width outside the slice (``sd`` the signed distance to the slice boundary, negative inside, from a
precomputed grid with bilinear interpolation).

Handle lengths are bounded to ``[handle_min, handle_max]`` × the chord of their segment (initial
geometry), knots to a box of ``knot_move`` × the shorter adjacent chord around their start, angles to ±90°
around their start.

Public API: :class:`FitOptions`, :func:`fit_families` → (fitted FamilySet, :class:`FitReport`),
:func:`alignment_eq5`, :func:`offset_min_radii`, :func:`fit_family_file`, :func:`fit_cache_key`,
:func:`fit_layers`. Units: mm and radians throughout.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass

import nlopt
import numpy as np
import shapely

from cam.outputs import write_text
from geometry.bezier import Spline, bernstein
from geometry.errors import InputError
from geometry.families import FamilySet, offset_spline

__all__ = [
    "FitOptions",
    "FamilyFitReport",
    "FitReport",
    "InfeasibleFit",
    "fit_families",
    "alignment_eq5",
    "offset_min_radii",
    "family_spans",
    "fit_family_file",
    "fit_cache_key",
    "fit_layers",
    "ALGORITHMS",
]

#: NLopt algorithms the fitter accepts (they all support inequality constraints and bounds).
#: ``AUGLAG_LBFGS`` is an augmented Lagrangian loop (:func:`_run_auglag`) whose bound-constrained
#: subproblems NLopt's ``LD_LBFGS`` solves: the constraints move into the objective, so a step costs
#: the same whatever the number of constraints, where the CCSA dual (MMA, CCSAQ) has one variable per
#: constraint and took ~10 s per step on automatically seeded layers (~900 variables, ~220 constraints).
#: NLopt's own ``AUGLAG`` stopped on its tolerances while still infeasible (a kink of radius 1e-4 mm
#: against r_min = 2 mm), so the loop is ours: it raises the penalty until the constraints hold.
ALGORITHMS = ("AUGLAG_LBFGS", "LD_MMA", "LD_CCSAQ", "LD_SLSQP", "LN_COBYLA")

#: What a failed NLopt run raises: nlopt >= 2.8 has its own exception classes (not RuntimeError).
_NLOPT_FAILURES = (RuntimeError, ValueError) + ((nlopt.exception,) if hasattr(nlopt, "exception") else ())

_NLOPT_RESULTS = {
    1: "SUCCESS", 2: "STOPVAL_REACHED", 3: "FTOL_REACHED", 4: "XTOL_REACHED", 5: "MAXEVAL_REACHED",
    6: "MAXTIME_REACHED", -1: "FAILURE", -2: "INVALID_ARGS", -3: "OUT_OF_MEMORY", -4: "ROUNDOFF_LIMITED",
    -5: "FORCED_STOP",
}


#: SLSQP's quasi-Newton step is dense (cubic in the variables): a seed of several hundred knots would
#: take minutes to restore, so larger problems go straight to MMA.
SLSQP_MAX_VARIABLES = 200

#: Cap on evaluations of the search for the largest reachable radius of an infeasible family.
REACHABLE_EVALS = 200

#: Cap on evaluations of one augmented-Lagrangian subproblem (``AUGLAG_LBFGS``); the whole budget is
#: :attr:`FitOptions.max_eval`.
AUGLAG_INNER_EVALS = 200
#: Largest constraint value counted as feasible by the augmented Lagrangian (the radius constraint is
#: log((1 + r²κ²)/2) ≈ relative radius shortfall, already asked with ``radius_margin``; knots in mm).
AUGLAG_FEASIBILITY = 1e-4
#: Initial and largest penalty weights (the objective is an alignment mean in [−1, 0]).
AUGLAG_RHO0 = 10.0
AUGLAG_RHO_MAX = 1e8
#: Cap on augmented-Lagrangian outer iterations (each updates the multipliers).
AUGLAG_MAX_OUTER = 60


@dataclass(frozen=True)
class FitOptions:
    """Settings of the fit (paper eq. 4–6). Lengths mm, angles rad.

    Attributes:
        min_radius: r_min, the smallest radius of curvature (mm) allowed on any offset; 0 disables the
            constraint. Default 3 mm, the process default ``fiber.min_turning_radius``.
        algorithm: NLopt algorithm name, one of :data:`ALGORITHMS`; gradient-based ``AUGLAG_LBFGS``
            (augmented Lagrangian over NLopt's L-BFGS) by default
            (see the README for the benchmark against ``LN_COBYLA``).
        max_eval: cap on objective evaluations (all subproblems together for ``AUGLAG_LBFGS``).
        xtol: relative tolerance on the variables (NLopt ``xtol_rel``).
        ftol: relative tolerance on the objective (NLopt ``ftol_rel``).
        samples_per_segment: samples per segment of every offset for the objective (and eq. 5).
        curvature_samples: samples per segment of every offset for the radius constraint, at
            Chebyshev–Lobatto nodes (both ends included, denser there, where short handles peak).
        constraint: ``"segment"`` (one KS aggregate per offset segment, default), ``"sample"`` (one
            constraint per sample), ``"offset"`` (one per listed offset) or ``"family"`` (one KS
            aggregate per family, the literal eq. 6).
        ks_rho: sharpness of the KS aggregate (on r_min²κ² − 1, dimensionless; the constraint is imposed
            as log((1 + r_min²κ²)/2) ≤ 0, aggregated with 2·ks_rho, which gives the same margin).
        radius_margin: the fitter asks for ``r_min·(1 + radius_margin)`` so the radius between samples
            stays above r_min; the report checks r_min·(1 − radius_tolerance) at 64 samples/segment.
        radius_tolerance: relative shortfall of the sampled min radius still counted as satisfied.
        stay_inside: knot side constraints and the outside penalty (ignored when ``paper_exact``).
        outside_weight: weight of the outside-road penalty relative to the alignment (which is in [0, 1]).
        knot_margin: free root knots must stay this far inside the slice, mm (≤ 0 distance + margin).
        paper_exact: the paper's problem: no boundary terms, eq. 5 itself as the objective, and the
            constraint aggregated per family as in eq. 6 (sign corrected).
        handle_min, handle_max: bounds of every handle length as fractions of its segment's chord.
        knot_move: knots move at most this fraction of their shorter adjacent chord (per coordinate).
        grid_step: signed-distance grid spacing, mm (default: half the smallest road spacing, at most
            0.5 mm; bilinear interpolation of exact distances is then within ~0.05 mm near the boundary).
        use_spans: for families with ``tags["spans"]`` (kept pieces, see :func:`family_spans`), sample the
            objective, eq. 5, the radius constraint and the report only inside the spans; ``False``
            treats every listed offset as whole.
        length_weight: weight λ of the road-length term ``λ · Σ_o (n_o/N) · max(0, 1 − L_o/L0_o)²``
            (L_o the sampled length of offset o, L0_o its length at the start, n_o/N its share of the
            samples): eq. 5 is a mean, so without it the fitter gains by sliding free end knots inward
            to drop badly aligned road. 0 disables it; ignored when ``paper_exact``.
        reachable_radius: when a family cannot keep r_min, search for the largest minimum radius it can
            reach (a second optimisation, seconds per family on large layers) for the message; ``False``
            reports only the radius reached, for callers that only need to know whether r_min holds.
        max_segment_constraints: with ``constraint="segment"``, a problem with more offset segments than
            this is aggregated per offset instead (``"offset"``): NLopt's CCSA dual has one variable per
            constraint and took minutes per iteration on automatically seeded layers (~1500 segments).
        max_polygon_turn: largest turn (rad) of a root segment's control polygon at either handle end.
            The Tiller–Hansen offsets lengthen handles by d·tan(turn/2), so a polygon that folds back
            (turn → π: handles that overlap once knots have moved closer) gives every offset a cusp
            that falls between the curvature samples; a one-segment half circle turns π/2 at each end.
            Larger admits sharper polygons; ≥ π drops the constraint (``paper_exact`` has none).
    """

    min_radius: float = 3.0
    algorithm: str = "AUGLAG_LBFGS"
    max_eval: int = 1000
    xtol: float = 1e-4
    ftol: float = 1e-7
    samples_per_segment: int = 16
    curvature_samples: int = 24
    constraint: str = "segment"
    ks_rho: float = 100.0
    radius_margin: float = 0.005
    radius_tolerance: float = 0.01
    stay_inside: bool = True
    outside_weight: float = 0.5
    knot_margin: float = 0.0
    paper_exact: bool = False
    handle_min: float = 0.1
    handle_max: float = 0.6
    knot_move: float = 1.0
    grid_step: float | None = None
    use_spans: bool = True
    length_weight: float = 20.0
    max_segment_constraints: int = 400
    reachable_radius: bool = True
    max_polygon_turn: float = 0.6 * math.pi

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {self.algorithm!r}")
        if self.constraint not in ("segment", "sample", "family", "offset"):
            raise ValueError(f"constraint must be 'segment', 'sample', 'offset' or 'family', got {self.constraint!r}")
        if not self.min_radius >= 0:
            raise ValueError(f"min_radius must be >= 0 mm, got {self.min_radius}")
        if self.samples_per_segment < 1 or self.curvature_samples < 2:
            raise ValueError("need samples_per_segment >= 1 and curvature_samples >= 2")
        if not 0 < self.handle_min < self.handle_max:
            raise ValueError("need 0 < handle_min < handle_max")
        if self.max_eval < 1:
            raise ValueError("max_eval must be >= 1")
        if not self.length_weight >= 0:
            raise ValueError(f"length_weight must be >= 0, got {self.length_weight}")

    @property
    def inside_terms(self) -> bool:
        """Whether the boundary side constraints and penalty are active."""
        return self.stay_inside and not self.paper_exact

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class FamilyFitReport:
    """Per-family outcome. Radii in mm (inf for a straight family).

    Attributes:
        id: family id.
        f_before, f_after: eq. 5 over this family's offsets.
        min_radius_before, min_radius_after: smallest radius of curvature over all listed offsets
            (64 samples per segment).
        tightest_offset: the offset index where ``min_radius_after`` occurs.
        feasible: ``min_radius_after ≥ r_min·(1 − radius_tolerance)``.
        reachable_radius: for an infeasible family, the largest min radius a fit maximising it reached
            (same bounds and side constraints); None otherwise.
    """

    id: str
    f_before: float
    f_after: float
    min_radius_before: float
    min_radius_after: float
    tightest_offset: int
    feasible: bool
    reachable_radius: float | None = None

    def to_dict(self) -> dict:
        return {k: _json_num(v) for k, v in dataclasses.asdict(self).items()}


@dataclass
class FitReport:
    """What a fit did. f values are the paper's eq. 5 (always, whatever was optimised).

    Attributes:
        f_before, f_after: eq. 5 over every listed offset of every family.
        objective_before, objective_after: the minimised objective (−surrogate or −eq. 5, plus penalty).
        min_radius: per family id, smallest radius of curvature after the fit, mm.
        r_min: the requested minimum radius, mm.
        constraint_satisfied: every family's min radius ≥ r_min (within ``radius_tolerance``).
        iterations: objective evaluations NLopt made.
        seconds: wall time of the fit (including the report).
        algorithm, nlopt_result: what ran and how it stopped.
        outside_before, outside_after: fraction of road samples whose centre lies outside the slice
            (None without a boundary).
        message: "" when feasible, else which family cannot reach r_min and the largest radius it can.
        families: per-family details.
        warm_started, cached: whether the fit started from a previous solution / was reused.
        n_variables, n_constraints: problem size.
        backed_off: families the solver left below r_min although the start kept it, moved back toward
            the start until they keep it (0 when the solver's point was kept).
    """

    f_before: float
    f_after: float
    objective_before: float
    objective_after: float
    min_radius: dict[str, float]
    r_min: float
    constraint_satisfied: bool
    iterations: int
    seconds: float
    algorithm: str
    nlopt_result: str
    outside_before: float | None
    outside_after: float | None
    message: str
    families: list[FamilyFitReport]
    warm_started: bool = False
    cached: bool = False
    n_variables: int = 0
    n_constraints: int = 0
    backed_off: int = 0

    def to_dict(self) -> dict:
        d = {k: _json_num(v) for k, v in dataclasses.asdict(self).items() if k not in ("families", "min_radius")}
        d["min_radius"] = {k: _json_num(v) for k, v in self.min_radius.items()}
        d["families"] = [f.to_dict() for f in self.families]
        return d

    def raise_if_infeasible(self, path: str | os.PathLike | None = None) -> None:
        """Raise :class:`InfeasibleFit` (an InputError: the request cannot be met) if not satisfied."""
        if not self.constraint_satisfied:
            raise InfeasibleFit(path, self.message)


class InfeasibleFit(InputError):
    """The minimum turning radius cannot be met; the message names the family and the reachable radius."""


def _json_num(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    return v


# =============================================================================== geometry helpers
class _DistanceGrid:
    """Signed distance (mm, negative inside) to a polygon's boundary, bilinear on a regular grid."""

    def __init__(self, geom, bounds, step: float):
        x0, y0, x1, y1 = bounds
        nx = max(2, int(math.ceil((x1 - x0) / step)) + 1)
        ny = max(2, int(math.ceil((y1 - y0) / step)) + 1)
        self.x0, self.y0 = float(x0), float(y0)
        self.hx = (x1 - x0) / (nx - 1)
        self.hy = (y1 - y0) / (ny - 1)
        gx = x0 + self.hx * np.arange(nx)
        gy = y0 + self.hy * np.arange(ny)
        X, Y = np.meshgrid(gx, gy)
        d = shapely.distance(shapely.points(X.ravel(), Y.ravel()), geom.boundary).reshape(X.shape)
        inside = shapely.contains_xy(geom, X, Y)
        self.values = np.where(inside, -d, d)
        self.nx, self.ny = nx, ny
        self._flat = self.values.ravel()

    def __call__(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values (N,) and gradients (N, 2) at points p (N, 2).

        Off the grid the value grows with the distance to the grid box (the grid spans the slice with a
        margin, so that is a fair lower bound of the true distance) and keeps pointing back inside.
        """
        fx = (p[:, 0] - self.x0) / self.hx
        fy = (p[:, 1] - self.y0) / self.hy
        cx = np.clip(fx, 0, self.nx - 1)
        cy = np.clip(fy, 0, self.ny - 1)
        i = np.minimum(cx.astype(np.intp), self.nx - 2)
        j = np.minimum(cy.astype(np.intp), self.ny - 2)
        t = cx - i
        u = cy - j
        k = j * self.nx + i
        f00, f10 = self._flat[k], self._flat[k + 1]
        f01, f11 = self._flat[k + self.nx], self._flat[k + self.nx + 1]
        lo = f00 + t * (f10 - f00)
        hi = f01 + t * (f11 - f01)
        val = lo + u * (hi - lo)
        gx = ((f10 - f00) + u * (f11 - f01 - f10 + f00)) / self.hx * (cx == fx)
        gy = (hi - lo) / self.hy * (cy == fy)
        ex = (fx - cx) * self.hx
        ey = (fy - cy) * self.hy
        out = np.hypot(ex, ey)
        safe = np.where(out > 0, out, 1.0)
        return val + out, np.stack([gx + ex / safe, gy + ey / safe], axis=1)


def _min_radius_of(spline: Spline, n: int = 64) -> float:
    k = np.abs(spline.segment_curvatures(n))
    # NaN is a zero-speed point (a cusp): radius 0, like an infinite curvature.
    kmax = float(np.where(np.isnan(k), np.inf, k).max())
    return 1.0 / kmax if kmax > 0 else math.inf


def family_spans(fam) -> dict[int, np.ndarray] | None:
    """The kept parameter ranges of a family's offsets, or None for a family without spans.

    ``tags["spans"] = {"k": [[u0, u1], ...]}`` (u the global root parameter in [0, S], S the number of
    root segments; a closed family's range may run past S and wraps), as written by
    :mod:`cam.seeding`. Returns ``{k: (R, 2) array}`` for every listed offset (empty when it has none).
    Spans are in root parameter u, which keeps its meaning when knots move, so a fitted set keeps them.
    """
    spans = fam.tags.get("spans") if isinstance(fam.tags, dict) else None
    if spans is None:
        return None
    return {k: np.asarray(spans.get(str(k), []), dtype=float).reshape(-1, 2) for k in fam.offsets}


def _span_mask(ranges: np.ndarray | None, u: np.ndarray, S: int, closed: bool, pad: float = 0.0) -> np.ndarray:
    """Which global parameters ``u`` (in [0, S]) lie in the ranges (widened by ``pad``); all without ranges."""
    u = np.asarray(u, dtype=float)
    if ranges is None:
        return np.ones(u.shape, dtype=bool)
    if ranges.size == 0:
        return np.zeros(u.shape, dtype=bool)
    lo, hi = ranges[:, 0] - pad, ranges[:, 1] + pad
    shifts = (-S, 0, S) if closed else (0,)
    m = np.zeros(u.shape, dtype=bool)
    for sh in shifts:
        v = (u + sh)[..., None]
        m |= np.any((v >= lo) & (v <= hi), axis=-1)
    return m


def _offset_mask(fam, k: int, u: np.ndarray, use_spans: bool, pad: float = 0.0) -> np.ndarray:
    spans = family_spans(fam) if use_spans else None
    return _span_mask(None if spans is None else spans[k], u, fam.root.n_segments, fam.closed, pad)


def offset_min_radii(family_set: FamilySet, n_per_segment: int = 64,
                     use_spans: bool = True) -> dict[str, tuple[float, int]]:
    """Per family id: (smallest radius of curvature over its listed offsets in mm, the offset index).

    With ``use_spans`` a family with spans is measured only inside them (the road that gets printed).
    """
    out = {}
    t = np.linspace(0.0, 1.0, n_per_segment)
    for fam in family_set.families:
        best = (math.inf, fam.offsets[0])
        S = fam.root.n_segments
        u = (np.arange(S)[:, None] + t[None, :])
        for k in fam.offsets:
            off = fam.offset(k)
            kap = np.abs(off.segment_curvatures(n_per_segment))
            kap = np.where(np.isnan(kap), np.inf, kap)
            m = _offset_mask(fam, k, u, use_spans)
            if not m.any():
                continue
            kmax = float(kap[m].max())
            r = 1.0 / kmax if kmax > 0 else math.inf
            if r < best[0]:
                best = (r, k)
        out[fam.id] = best
    return out


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.mod(a + np.pi, 2 * np.pi) - np.pi


def _mid_params(n: int) -> np.ndarray:
    return (np.arange(n) + 0.5) / n


def alignment_eq5(family_set: FamilySet, field, samples_per_segment: int = 16,
                  per_family: bool = False, use_spans: bool = True):
    """The paper's eq. 5: mean |t̂·v| over ``samples_per_segment`` mid-cell samples of every segment of
    every listed offset of every family (t̂ unit road direction, v = ``field.direction``). In [0, 1].

    With ``use_spans`` (default) a family with ``tags["spans"]`` counts only the samples inside its
    spans (the kept pieces). With ``per_family`` returns ``(f, {family_id: f_family})``.
    """
    t = _mid_params(samples_per_segment)
    B0, B1 = bernstein(t, 0), bernstein(t, 1)
    dots, owners = [], []
    for fi, fam in enumerate(family_set.families):
        cp0 = fam.root.control_points()
        E = offset_spline(fam.root, 1.0).control_points() - cp0
        d = np.array([fam.distance(k) for k in fam.offsets])
        cp = cp0[None] + d[:, None, None, None] * E[None]  # (O,S,4,2)
        S = fam.root.n_segments
        u = np.arange(S)[:, None] + t[None, :]
        mask = np.stack([_offset_mask(fam, k, u, use_spans) for k in fam.offsets]).ravel()
        p = np.einsum("tj,osjc->ostc", B0, cp).reshape(-1, 2)[mask]
        d1 = np.einsum("tj,osjc->ostc", B1, cp).reshape(-1, 2)[mask]
        sp_ = np.hypot(d1[:, 0], d1[:, 1])
        v = field.direction(p) if len(p) else np.zeros((0, 2))
        with np.errstate(invalid="ignore", divide="ignore"):
            dot = np.abs(np.sum(d1 * v, axis=1)) / sp_
        dots.append(np.nan_to_num(dot, nan=0.0))
        owners.append(np.full(dot.size, fi))
    allv = np.concatenate(dots) if dots else np.zeros(0)
    f = float(allv.mean()) if allv.size else math.nan
    if not per_family:
        return f
    return f, {fam.id: (float(dd.mean()) if dd.size else math.nan) for fam, dd in zip(family_set.families, dots)}


# ================================================================================ the problem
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
        self.grid = _DistanceGrid(geom, (lo[0], lo[1], hi[0], hi[1]), step)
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

    def _jac_x(self, seg, d, G, rows: np.ndarray, n_rows: int) -> np.ndarray:
        """Dense Jacobian (n_rows, V); scalar r of ``rows`` gets the VJP of its G."""
        vals = self._vjp(seg, d, G)
        idx = self.seg_vars[seg]
        m = idx >= 0
        flat = np.bincount((rows[:, None] * self.V + idx)[m], vals[m], n_rows * self.V)
        return flat.reshape(n_rows, self.V)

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
        parts, jacs = [], []
        need = grad.size > 0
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
                    jacs.append(self._jac_x(np.repeat(self.inst_seg, Tc)[cm], np.repeat(self.inst_d, Tc)[cm],
                                            Gs.reshape(I * Tc, 4, 2)[cm], np.arange(M), M))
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
                    jacs.append(self._jac_x(self.inst_seg, self.inst_d, Gi, rows, n_g))
        if self.knot_vars.size:
            P = x[self.knot_vars]
            sd, gsd = self.grid(P)
            parts.append(sd - self.knot_limit)
            if need:
                J = np.zeros((P.shape[0], self.V))
                rr = np.arange(P.shape[0])
                J[rr, self.knot_vars[:, 0]] = gsd[:, 0]
                J[rr, self.knot_vars[:, 1]] = gsd[:, 1]
                jacs.append(J)
        if self.fold_segs.size:
            val, J = self._fold_rows(need)
            parts.append(val)
            if need:
                jacs.append(J)
        result[:] = np.concatenate(parts) if parts else np.zeros(0)
        if need:
            grad[:] = np.concatenate(jacs, axis=0)

    def _fold_rows(self, need: bool):
        """cos(max_polygon_turn) − cos(turn) ≤ 0 at both handle ends of every foldable segment.

        cos α = v̂·n_a and cos β = v̂·n_b, v the control polygon's middle leg; rows ordered
        (α of each segment, then β of each). Uses the geometry of the last :meth:`evaluate`.
        """
        g = self._geo
        seg = self.fold_segs
        v = g["v"][seg]
        vlen = np.sqrt(g["v2"][seg])[:, None]
        u = v / vlen
        rows, jac = [], []
        for n, nu, end in ((g["na"][seg], g["nua"][seg], "a"), (g["nb"][seg], g["nub"][seg], "b")):
            c = np.sum(u * n, axis=1)
            rows.append(self.fold_cos - c)
            if not need:
                continue
            # dc = w·dv + (v̂·n⊥)·dθ_end, with w = (n − c v̂)/|v| and v = Pb − d⁻_b n_b − Pa − d⁺_a n_a.
            w = (n - c[:, None] * u) / vlen
            dot = lambda p, q: p[:, 0] * q[:, 0] + p[:, 1] * q[:, 1]  # noqa: E731
            own = dot(u, nu)
            dtha = -g["dpa"][seg] * dot(w, g["nua"][seg]) + (own if end == "a" else 0.0)
            dthb = -g["dmb"][seg] * dot(w, g["nub"][seg]) + (own if end == "b" else 0.0)
            dc = np.stack([-w[:, 0], -w[:, 1], w[:, 0], w[:, 1], dtha, dthb,
                           -dot(w, g["na"][seg]), -dot(w, g["nb"][seg])], axis=1)
            idx = self.seg_vars[seg]
            m = idx >= 0
            r = np.arange(seg.size)[:, None] * self.V + idx
            jac.append(-np.bincount(r[m], dc[m], seg.size * self.V).reshape(seg.size, self.V))
        return np.concatenate(rows), (np.concatenate(jac, axis=0) if need else None)

    def max_violation(self, x) -> float:
        m = self.n_constraints()
        if m == 0:
            return 0.0
        out = np.zeros(m)
        self.constraints(out, x, np.zeros(0))
        return float(out.max())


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


# ==================================================================================== files, CLI
def fit_family_file(in_path: str | os.PathLike, field_path: str | os.PathLike, out_path: str | os.PathLike,
                    min_radius: float | None = None, *, options: FitOptions | None = None,
                    boundary=None, z: float | None = None, allow_infeasible: bool = False) -> FitReport:
    """Read a family file, fit it to the field file, write the fitted families; return the report.

    Args:
        in_path: family JSON (``geometry.family_file`` format).
        field_path: orientation field (.npz/.csv, see ``geometry.field.load_field``).
        out_path: where the fitted family JSON goes (written atomically: temp file + ``os.replace``).
        min_radius: r_min in mm, overriding ``options.min_radius``.
        options: FitOptions (defaults if None).
        boundary: slice polygon for the stay-inside terms (None: fit without them).
        z: layer height (mm) picking the field layer; default the set's ``tags["z"]`` if present.
        allow_infeasible: write the best fit even if r_min cannot be met (else raise).

    Raises:
        InputError: unreadable inputs. InfeasibleFit (an InputError naming ``in_path``): r_min cannot be
            met by some family; nothing is written unless ``allow_infeasible``.
    """
    from geometry.family_file import familyset_to_dict, read_families
    from geometry.field import load_field

    options = options or FitOptions()
    if min_radius is not None:
        options = dataclasses.replace(options, min_radius=float(min_radius))
    fs = read_families(in_path)
    fld = load_field(field_path)
    if z is None and isinstance(fs.tags.get("z"), (int, float)):
        z = float(fs.tags["z"])
    if z is not None:
        fld = fld.for_z(z)
    if not fs.families:
        raise InputError(in_path, "the family file holds no families to fit")
    fitted, report = fit_families(fs, fld, options, boundary)
    if not allow_infeasible:
        report.raise_if_infeasible(in_path)
    fitted.tags = dict(fitted.tags)
    fitted.tags["fit"] = {"f_before": round(report.f_before, 6), "f_after": round(report.f_after, 6),
                          "r_min_mm": report.r_min, "constraint_satisfied": report.constraint_satisfied,
                          "algorithm": report.algorithm}
    text = json.dumps(familyset_to_dict(fitted), indent=1, allow_nan=False)
    write_text(out_path, text + "\n")
    return report


# ===================================================================================== caching
def _field_fingerprint(field) -> bytes:
    h = hashlib.sha256()
    arrays = [getattr(field, name, None) for name in ("_x", "_y", "_values")]
    if all(a is not None for a in arrays):
        for a in arrays:
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    else:
        # Unknown field type: sample it on a fixed lattice of its bounds.
        b = getattr(field, "bounds", (0.0, 0.0, 1.0, 1.0))
        b = [v if math.isfinite(v) else 0.0 for v in b]
        X, Y = np.meshgrid(np.linspace(b[0], b[2] + 1, 33), np.linspace(b[1], b[3] + 1, 33))
        c, s = field.doubled(np.column_stack([X.ravel(), Y.ravel()]))
        h.update(np.round(np.concatenate([c, s]), 12).tobytes())
    return h.digest()


def fit_cache_key(family_set: FamilySet, boundary, field, options: FitOptions, start: FamilySet | None = None) -> str:
    """A hex key identifying a fit: slice geometry + configuration (families) + field + parameters.

    Geometry is normalised and rounded to 1e-6 mm so equal slices from different layers get equal keys.
    """
    from geometry.family_file import familyset_to_dict

    h = hashlib.sha256()
    d = familyset_to_dict(family_set)
    d.pop("tags", None)
    for f in d.get("families", []):
        f.pop("tags", None)
    h.update(json.dumps(d, sort_keys=True).encode())
    if boundary is not None:
        g = shapely.normalize(shapely.set_precision(boundary, 1e-6))
        h.update(shapely.to_wkb(g))
    h.update(_field_fingerprint(field))
    h.update(json.dumps(options.to_dict(), sort_keys=True).encode())
    if start is not None:
        sd = familyset_to_dict(start)
        sd.pop("tags", None)
        h.update(json.dumps(sd, sort_keys=True).encode())
    return h.hexdigest()


def _structure(fs: FamilySet) -> tuple:
    return (tuple((f.id, f.root.n_knots, f.root.closed, f.offsets) for f in fs.families),
            tuple(sorted((lk.a, lk.b, lk.reversed) for lk in fs.links)))


def _similar(a, b, tol: float) -> bool:
    if a is None or b is None:
        return a is None and b is None
    area = max(a.area, b.area, 1e-12)
    return shapely.symmetric_difference(a, b).area / area <= tol


def _fit_chain(task):
    """Worker: fit a chain of layers in order, each warm-started from the previous one's result."""
    items, options, warm = task
    out = []
    prev = None
    for fs, boundary, fld in items:
        fitted, rep = fit_families(fs, fld, options, boundary, start=prev if warm else None)
        out.append((fitted, rep))
        prev = fitted
    return out


def fit_layers(layers: Sequence[tuple[FamilySet, object]], field_for_layer, options: FitOptions | None = None,
               jobs: int = 1, warm_start: bool = True, similar_tolerance: float = 0.05
               ) -> list[tuple[FamilySet, FitReport]]:
    """Fit many layers: identical ones once, similar ones warm-started, chains in parallel processes.

    Args:
        layers: ``(family_set, boundary)`` per layer, bottom first (boundary a shapely polygon or None).
        field_for_layer: one OrientationField for all layers, a sequence with one per layer, or a
            callable ``index -> field`` (called here, in the parent process).
        options: FitOptions.
        jobs: worker processes (1: in this process), or a :class:`cam.executors.Workers` (e.g. a Dask cluster).
        warm_start: a layer whose configuration matches the previous distinct layer of that
            configuration and whose slice differs from it by at most ``similar_tolerance`` (symmetric
            difference / area) starts from that layer's solution.

    Returns:
        ``(fitted, report)`` per layer, in input order. Reused layers get a copy with ``report.cached``.
        Results do not depend on ``jobs``: the chains and their order are fixed by the data alone.
    """
    options = options or FitOptions()
    n = len(layers)
    if callable(field_for_layer):
        fields = [field_for_layer(i) for i in range(n)]
    elif isinstance(field_for_layer, (list, tuple)):
        if len(field_for_layer) != n:
            raise ValueError(f"need one field per layer ({n}), got {len(field_for_layer)}")
        fields = list(field_for_layer)
    else:
        fields = [field_for_layer] * n
    keys = [fit_cache_key(fs, b, f, options) for (fs, b), f in zip(layers, fields)]
    first: dict[str, int] = {}
    reps = []
    for i, k in enumerate(keys):
        if k not in first:
            first[k] = i
            reps.append(i)
    # Chains over distinct layers: same configuration and a similar slice continue the chain.
    chains: list[list[int]] = []
    last_of: dict[tuple, int] = {}
    chain_of: dict[int, int] = {}
    for i in reps:
        st = _structure(layers[i][0])
        j = last_of.get(st)
        if warm_start and j is not None and _similar(layers[j][1], layers[i][1], similar_tolerance):
            chains[chain_of[j]].append(i)
            chain_of[i] = chain_of[j]
        else:
            chains.append([i])
            chain_of[i] = len(chains) - 1
        last_of[st] = i
    tasks = [([(layers[i][0], layers[i][1], fields[i]) for i in ch], options, warm_start) for ch in chains]
    from cam.executors import map_ordered

    results = map_ordered(_fit_chain, tasks, jobs)
    done: dict[int, tuple[FamilySet, FitReport]] = {}
    for ch, res in zip(chains, results):
        for i, r in zip(ch, res):
            done[i] = r
    out = []
    for i, k in enumerate(keys):
        j = first[k]
        fitted, rep = done[j]
        if j != i:
            rep = dataclasses.replace(rep, cached=True)
            fitted = fitted.copy()
        out.append((fitted, rep))
    return out
