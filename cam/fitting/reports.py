"""What a fit reports: :class:`FamilyFitReport` per family, :class:`FitReport` per fit, and
:class:`InfeasibleFit` when r_min cannot be met. Radii mm; f values the paper's eq. 5.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

from geometry.errors import InputError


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
        warm_started_from: the layer whose solution it started from (:func:`cam.fitting.fit_layers`: its
            index in the input; a plan's report: that layer's index), None when not warm-started.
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
    warm_started_from: int | None = None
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
