"""How a fit runs: :class:`FitOptions`, the algorithms accepted (:data:`ALGORITHMS`) and every tuning
constant of the stage. Units: mm and radians. Each constant says what moving it trades.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


#: NLopt algorithms the fitter accepts (they all support inequality constraints and bounds).
#: ``AUGLAG_LBFGS`` is an augmented Lagrangian loop (:func:`_run_auglag`) whose bound-constrained
#: subproblems NLopt's ``LD_LBFGS`` solves: the constraints move into the objective, so a step costs
#: the same whatever the number of constraints, where the CCSA dual (MMA, CCSAQ) has one variable per
#: constraint and took ~10 s per step on automatically seeded layers (~900 variables, ~220 constraints).
#: NLopt's own ``AUGLAG`` stopped on its tolerances while still infeasible (a kink of radius 1e-4 mm
#: against r_min = 2 mm), so the loop is ours: it raises the penalty until the constraints hold.
ALGORITHMS = ("AUGLAG_LBFGS", "LD_MMA", "LD_CCSAQ", "LD_SLSQP", "LN_COBYLA")

#: SLSQP's quasi-Newton step is dense (cubic in the variables): a seed of several hundred knots would
#: take minutes to restore, so larger problems go straight to MMA.
#: More lets SLSQP take larger problems, at a step cubic in their size.
SLSQP_MAX_VARIABLES = 200

#: Cap on evaluations of the search for the largest reachable radius of an infeasible family.
#: More gives a closer reachable radius in the message, at a slower failure.
REACHABLE_EVALS = 200

#: Cap on evaluations of one augmented-Lagrangian subproblem (``AUGLAG_LBFGS``); the whole budget is
#: :attr:`FitOptions.max_eval`.
#: More solves each subproblem further before the multipliers move, at fewer outer steps within max_eval.
AUGLAG_INNER_EVALS = 200
#: Largest constraint value counted as feasible by the augmented Lagrangian (the radius constraint is
#: log((1 + r²κ²)/2) ≈ relative radius shortfall, already asked with ``radius_margin``; knots in mm).
#: Larger stops sooner with small violations left, smaller takes more outer iterations.
AUGLAG_FEASIBILITY = 1e-4
#: Initial and largest penalty weights (the objective is an alignment mean in [−1, 0]).
#: A larger start is feasible sooner, at less alignment gained on the way.
AUGLAG_RHO0 = 10.0
#: Lower may stop still infeasible, higher makes the subproblems stiffer.
AUGLAG_RHO_MAX = 1e8
#: Cap on augmented-Lagrangian outer iterations (each updates the multipliers).
#: More lets hard problems run longer (still within max_eval).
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
