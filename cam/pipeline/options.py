"""What a plan run takes: the loaded inputs (:class:`Inputs`), the options beyond the process parameters
(:class:`PlanOptions`), the planners, turn policies and field names they accept, and the messages for a
missing field.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from cam.alternation import DEFAULT_PATTERN
from cam.alternation_auto import AutoOptions
from geometry.errors import InputError
from geometry.parts import Part


#: Planners ``plan`` can run; baselines emit strands like the spline planner.
PLANNERS = ("splines", "streamlines", "poisson", "concentric")



#: cam.ordering.POLICIES, repeated here so the CLI need not import the ordering stage (tested equal).
TURN_POLICIES = ("auto", "loop", "skip", "cut")



#: cam.ordering.DEFAULT_ALIGNMENT_BUDGET, repeated for the same reason (tested equal).
DEFAULT_ALIGNMENT_BUDGET = 0.004

#: cam.joining.DEFAULT_CUT_COST, repeated for the same reason (tested equal).
DEFAULT_CUT_COST = 30.0



#: ``--field contour``: no file; a contour-parallel field is built from each slice (geometry.field.contour_field).
CONTOUR_FIELD = "contour"



#: mm: how far a contour field's convex corners are rounded when no fiber r_min is at hand (``slice``).
CONTOUR_CORNER_RADIUS = 3.0



#: What planning without a field says (the CLI options that give one).
NO_FIELD_MESSAGE = ("planning needs an orientation field: give --field FILE, or --field contour for "
                    "contour-parallel fiber (a TOO .npz part brings its own)")



@dataclass
class Inputs:
    """A part and its orientation field, loaded and checked.

    With ``field_source == CONTOUR_FIELD`` the field is built after slicing, per slice
    (:func:`run_slicing`); until then ``field`` is None. ``fiber_regions`` limit the fiber to inside them,
    ``no_fiber_regions`` keep it out of them (:mod:`cam.regions`).
    """

    part: Part
    field: object | None  # geometry.field.OrientationField
    field_source: str | None
    #: ``--fiber-region`` / ``--no-fiber-region`` volumes, placed as the part is (:func:`load_inputs`)
    fiber_regions: tuple[Part, ...] = ()
    no_fiber_regions: tuple[Part, ...] = ()



@dataclass
class PlanOptions:
    """What to plan beyond the process parameters.

    Attributes:
        planner: ``"splines"`` (the method of this tool), ``"streamlines"`` or
            ``"poisson"`` (the paper's baselines).
        jobs: local worker processes for the per-layer work (results do not
            depend on it).
        scheduler: a Dask scheduler address (``tcp://host:8786``): the per-slice work runs on its
            workers instead (:mod:`cam.executors`; results do not depend on it either).
        alternate: seeding configuration per layer (see
            :func:`cam.alternation.layer_configurations`), or ``"auto"``: chosen per part by
            ``auto_alternation`` (:mod:`cam.alternation_auto`); splines only.
        auto_alternation: the score and the rules ``auto`` chooses by.
        rotate_seams: stagger closed strands' starts between layers.
        phase_shift: on odd layers move every family's offsets by half a road width
            (:func:`cam.alternation.phase_shift_families`); splines only.
        ordering: ordering strategy, ``"improved"`` or ``"greedy"`` (the paper's).
        turn_policy: how neighbouring roads closer than 2·r_min are joined
            (:data:`cam.ordering.POLICIES`): ``"auto"`` (every connection audited for radius, overlap
            and outside area), ``"loop"``, ``"skip"`` or ``"cut"``; splines only.
        alignment_budget: how much alignment f (eq. 5) the ordering's connections may cost a layer
            in exchange for fewer fiber cuts (``OrderingOptions.budget_alignment``); None: unlimited.
        cut_cost: price of one fiber cut in mm of misaligned road, for the joining after ordering
            (:mod:`cam.joining`); 0: no joins (the cut ledger is still reported); splines only.
    """

    planner: str = "splines"
    jobs: int = 1
    scheduler: str | None = None
    alternate: str = DEFAULT_PATTERN
    auto_alternation: AutoOptions = dataclasses.field(default_factory=AutoOptions)
    rotate_seams: bool = True
    ordering: str = "improved"
    phase_shift: bool = False
    turn_policy: str = "auto"
    alignment_budget: float | None = DEFAULT_ALIGNMENT_BUDGET
    cut_cost: float = DEFAULT_CUT_COST

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise InputError(None, f"unknown planner {self.planner!r}; expected one of {', '.join(PLANNERS)}")
        if self.jobs < 1:
            raise InputError(None, f"--jobs must be at least 1, got {self.jobs}")
        self.workers  # noqa: B018 - checks --jobs with --scheduler
        if self.turn_policy not in TURN_POLICIES:
            raise InputError(None, f"unknown turn policy {self.turn_policy!r}; expected one of {', '.join(TURN_POLICIES)}")
        if self.alignment_budget is not None and not (0.0 <= self.alignment_budget <= 1.0):
            raise InputError(None, f"--alignment-budget must be in [0, 1] or none, got {self.alignment_budget}")
        if not (self.cut_cost >= 0 and self.cut_cost < float("inf")):
            raise InputError(None, f"--cut-cost must be a finite number of mm >= 0, got {self.cut_cost}")

    @property
    def workers(self):
        """Where the per-slice jobs run (:class:`cam.executors.Workers`)."""
        from cam.executors import Workers

        return Workers(self.jobs, self.scheduler)
