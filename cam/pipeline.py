"""The plan pipeline: part → layers → families → fitted families → strands → G-code.

Each stage is a plain function in its own module; this module only wires them
together, reuses work for repeated slices and configurations, runs layers on
local processes, and builds the report.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from cam.alternation import DEFAULT_PATTERN
from cam.strands import Strand
from geometry.errors import InputError
from geometry.parts import Part, load_part
from geometry.slicing import Layer, SliceOptions, identical_slices, slice_part

#: Planners ``plan`` can run; baselines emit strands like the spline planner.
PLANNERS = ("splines", "streamlines", "poisson", "concentric")
#: cam.ordering.POLICIES, repeated here so the CLI need not import the ordering stage (tested equal).
TURN_POLICIES = ("auto", "loop", "skip", "cut")
#: cam.ordering.DEFAULT_ALIGNMENT_BUDGET, repeated for the same reason (tested equal).
DEFAULT_ALIGNMENT_BUDGET = 0.004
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
    (:func:`run_slicing`); until then ``field`` is None.
    """

    part: Part
    field: object | None  # geometry.field.OrientationField
    field_source: str | None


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
            :func:`cam.alternation.layer_configurations`); splines only.
        rotate_seams: stagger closed strands' starts between layers.
        phase_shift: on odd layers move every family's offsets by half a road width
            (:func:`cam.alternation.phase_shift_families`); splines only.
        ordering: ordering strategy, ``"improved"`` or ``"greedy"`` (the paper's).
        turn_policy: how neighbouring roads closer than 2·r_min are joined
            (:data:`cam.ordering.POLICIES`): ``"auto"`` (every connection audited for radius, overlap
            and outside area), ``"loop"``, ``"skip"`` or ``"cut"``; splines only.
        alignment_budget: how much alignment f (eq. 5) the ordering's connections may cost a layer
            in exchange for fewer fiber cuts (``OrderingOptions.budget_alignment``); None: unlimited.
    """

    planner: str = "splines"
    jobs: int = 1
    scheduler: str | None = None
    alternate: str = DEFAULT_PATTERN
    rotate_seams: bool = True
    ordering: str = "improved"
    phase_shift: bool = False
    turn_policy: str = "auto"
    alignment_budget: float | None = DEFAULT_ALIGNMENT_BUDGET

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

    @property
    def workers(self):
        """Where the per-slice jobs run (:class:`cam.executors.Workers`)."""
        from cam.executors import Workers

        return Workers(self.jobs, self.scheduler)


@dataclass
class LayerPlan:
    """One layer's result: ordered strands (empty until a planner ran), metrics, timings (s).

    ``strands`` is everything the layer prints, in order; ``gap_fill`` the plastic gap-fill roads
    among them (:func:`run_gap_fill`), the rest being the planner's roads.
    """

    layer: Layer
    strands: list[Strand] = field(default_factory=list)
    gap_fill: list[Strand] = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    reused_from: int | None = None

    @property
    def planned(self) -> list[Strand]:
        """The planner's roads, in printing order: :attr:`strands` without the gap fill."""
        fill = {id(s) for s in self.gap_fill}
        return [s for s in self.strands if id(s) not in fill] if fill else list(self.strands)


@dataclass
class Plan:
    """What a pipeline run produced.

    Attributes:
        inputs: the loaded part and field.
        layers: per-layer results, bottom first.
        same_as: for each layer, the first layer with an identical slice.
        stages_run: names of the stages that ran.
        timings: seconds per stage, summed over layers.
        warnings: problems with the result the user must know about.
        totals: whole-part metrics (see :func:`cam.metrics.total_metrics`).
        continuation: layer changes printed without a cut, and cuts per layer
            and in all (spline planner).
    """

    inputs: Inputs
    layers: list[LayerPlan]
    same_as: list[int]
    options: PlanOptions = field(default_factory=PlanOptions)
    stages_run: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    totals: dict = field(default_factory=dict)
    continuation: dict = field(default_factory=dict)

    @property
    def has_toolpath(self) -> bool:
        return any(lp.strands for lp in self.layers)

    def report(self) -> dict:
        """JSON-serialisable report (mm, mm², seconds)."""
        part = self.inputs.part
        b = part.bounds
        return {
            "fiberslice_report": 1,
            "planner": self.options.planner,
            "part": {
                "source": Path(part.source).name,
                "kind": part.kind,
                "bounds_mm": [[round(float(v), 4) for v in row] for row in b],
                "height_mm": round(part.height, 4),
                "repaired": list(part.repaired),
            },
            "field": None if self.inputs.field_source is None else Path(self.inputs.field_source).name,
            "layers": [
                lp.layer.summary() | {"same_slice_as": s, "reused_from": lp.reused_from} | lp.metrics
                | ({"planner": lp.info} if lp.info else {})
                | {"timings_s": {k: round(v, 3) for k, v in sorted(lp.timings.items())}}
                for lp, s in zip(self.layers, self.same_as)
            ],
            "totals": {
                "layers": len(self.layers),
                "distinct_slices": len(set(self.same_as)),
                "dropped_slivers": sum(lp.layer.dropped_slivers for lp in self.layers),
            } | self.totals,
            "continuation": dict(self.continuation),
            "stages_run": list(self.stages_run),
            "timings_s": {k: round(v, 3) for k, v in self.timings.items()},
            "warnings": list(self.warnings),
        }


def load_inputs(part_path: str, field_path: str | None = None, too_threshold: float = 0.5) -> Inputs:
    """Load the part and its field; a TOO part brings its own field unless one is given.

    ``field_path`` is a field file (.npz/.csv), or the keyword ``"contour"`` (:data:`CONTOUR_FIELD`):
    contour-parallel fiber, the field built from each slice by :func:`run_slicing` (so ``field`` stays
    None here). The keyword wins over a file of that name in the working directory; give
    ``./contour`` to read such a file.

    Raises:
        InputError: any problem with either file, or a field that does not
            overlap the part.
    """
    part = load_part(part_path, too_threshold=too_threshold)
    fld, source = None, None
    if field_path is not None and str(field_path) == CONTOUR_FIELD:
        source = CONTOUR_FIELD
    elif field_path is not None:
        from geometry.field import check_overlap, load_field

        fld, source = load_field(field_path), field_path
        outline = part.outline if part.outline is not None else _footprint(part)
        check_overlap(fld, outline, field_path)
    elif part.too is not None:
        from geometry.field import OrientationField

        too = part.too
        fld = OrientationField.from_grid(too.x, too.y, too.theta, density=too.density, threshold=too_threshold)
        source = part_path
    return Inputs(part=part, field=fld, field_source=source)


def contour_layers_field(layers: list[Layer], same_as: list[int], corner_radius: float = CONTOUR_CORNER_RADIUS):
    """Per-layer contour-parallel field (:func:`geometry.field.contour_field`, default grid, convex corners
    rounded over ``corner_radius`` mm) of sliced layers.

    One 2D field per distinct slice (``same_as[i]``: the first layer with layer i's slice), entered at
    every layer's z (mm) so that ``for_z(layer.z)`` returns the layer's own slice's field; empty layers
    take the nearest non-empty one's. Returns a geometry.field.OrientationField.
    """
    from geometry.field import OrientationField, contour_field

    built = {i: contour_field(layers[i].polygon, corner_radius=corner_radius) for i in sorted(set(same_as)) if not layers[i].polygon.is_empty}
    return OrientationField.from_layers([(layer.z, built[first]) for layer, first in zip(layers, same_as)
                                         if first in built])


def _footprint(part: Part):
    """The part's XY shadow (a box is enough to test field overlap)."""
    from shapely.geometry import box

    b = part.bounds
    return box(b[0, 0], b[0, 1], b[1, 0], b[1, 1])


def run_slicing(inputs: Inputs, options: SliceOptions, progress=None,
                contour_corner_radius: float = CONTOUR_CORNER_RADIUS) -> Plan:
    """Slice the part: the first stages of every plan.

    For ``--field contour`` (``inputs.field_source == CONTOUR_FIELD``) this also builds the field:
    ``plan.inputs`` is then a copy of ``inputs`` whose field holds, for every layer z, the
    contour-parallel field of that layer's slice (built once per distinct slice), so the stages'
    ``field.for_z(layer.z)`` need no special case; its convex corners are rounded over
    ``contour_corner_radius`` mm (:func:`plan` passes the fiber's r_min). ``inputs`` itself is not changed (and any field
    it holds is replaced), so one Inputs can be planned under different slice options.
    """
    t0 = time.perf_counter()
    layers = slice_part(inputs.part, options)
    same = identical_slices(layers)
    plan = Plan(inputs=inputs, layers=[LayerPlan(layer) for layer in layers], same_as=same,
                stages_run=["load", "slice"])
    plan.timings["slice"] = time.perf_counter() - t0
    empty = [l.index for l in layers if l.polygon.is_empty]
    if len(empty) == len(layers):
        raise InputError(inputs.part.source, "every layer section is empty")
    if inputs.field_source == CONTOUR_FIELD:
        t1 = time.perf_counter()
        plan.inputs = dataclasses.replace(inputs, field=contour_layers_field(layers, same, contour_corner_radius))
        plan.timings["field"] = time.perf_counter() - t1
        plan.stages_run.append("field")
    if empty:
        plan.warnings.append(f"{len(empty)} empty layer(s): {empty[:10]}")
    gapped = [l for l in layers if l.gap_closed > 0]
    if gapped:
        plan.warnings.append(f"closed open section loops in {len(gapped)} layer(s) (the mesh has holes), widest gap "
                             f"{max(l.gap_closed for l in gapped):.3g} mm")
    left_open = sum(l.open_dropped for l in layers)
    if left_open:
        plan.warnings.append(f"left out {left_open} open section chain(s) wider apart than max_gap {options.max_gap:g} mm")
    slivers = sum(l.dropped_slivers for l in layers)
    if slivers:
        plan.warnings.append(f"dropped {slivers} sliver region(s) below {options.sliver_area} mm²")
    if progress is not None:
        for layer in layers:
            progress(f"slice layer {layer.index + 1}/{len(layers)} z={layer.z:.3f} mm: area {layer.polygon.area:.2f} mm², "
                     f"{len(layer.regions)} region(s), {layer.holes} hole(s)")
    return plan


# --------------------------------------------------------------------------- per-layer planners


def plan_layer_baseline(planner: str, polygon, field, road_width: float,
                        min_radius: float = 0.0) -> tuple[list[Strand], dict, dict]:
    """Strands of one slice by a baseline planner, sequenced nearest-first (``min_radius``: the fiber's
    r_min, mm, for the planners that keep it).

    Returns:
        (strands in printing order, planner info, timings in seconds).
    """
    from cam.baselines import plan_baseline, sequence_strands

    timings: dict = {}
    t0 = time.perf_counter()
    strands = plan_baseline(planner, polygon, field, road_width, min_radius=min_radius, timings=timings)
    t1 = time.perf_counter()
    strands = sequence_strands(strands)
    timings = {f"{planner}.{k}": v for k, v in timings.items()}
    timings[planner] = t1 - t0
    timings["order"] = time.perf_counter() - t1
    return strands, {"name": planner}, timings


def _layer_job(args):
    """Worker entry point (top level so process pools can pickle it)."""
    return plan_layer_baseline(*args)


def run_baseline(plan: Plan, process, options: PlanOptions, progress=None) -> None:
    """Plan every layer's strands with a baseline planner, in place; identical slices are planned once."""
    if plan.inputs.field is None:
        raise InputError(plan.inputs.part.source, NO_FIELD_MESSAGE)
    road_width = process.process.road_width
    field = plan.inputs.field
    distinct = sorted(set(plan.same_as))
    t0 = time.perf_counter()
    r_min = process.fiber.min_turning_radius if process.fiber.enabled else 0.0
    results = dict(zip(distinct, _map(_layer_job, [(options.planner, plan.layers[i].layer.polygon,
                                                    field.for_z(plan.layers[i].layer.z), road_width, r_min)
                                                   for i in distinct], options.workers)))
    plan.timings[options.planner] = time.perf_counter() - t0
    for lp, first in zip(plan.layers, plan.same_as):
        strands, info, timings = results[first]
        lp.strands, lp.info = list(strands), dict(info)
        lp.timings = dict(timings) if first == lp.layer.index else {}
        lp.reused_from = None if first == lp.layer.index else first
        if progress is not None and first == lp.layer.index:
            progress(f"{options.planner} layer {lp.layer.index + 1}/{len(plan.layers)}: {len(strands)} strand(s)")
    plan.stages_run.append(options.planner)


def _share_key(lp: LayerPlan, first: int) -> tuple:
    """Layers with equal keys print the same roads, so they share gap fill and coverage: the same slice
    (``first``), the same planned set (``reused_from``) and the same roads kept and kinds given by the
    short-strand policy (under ``drop`` a continuation chain can make two such layers differ)."""
    return (first, lp.reused_from if lp.reused_from is not None else lp.layer.index,
            tuple((s.kind, round(s.length, 6)) for s in lp.planned), len(lp.gap_fill))


def measure(plan: Plan, process, progress=None) -> None:
    """Per-layer and whole-part metrics of the planned strands (alignment, coverage, radii, stacking).

    Alignment, turning radius, strand counts, stacked seams and stacked gaps are those of the
    planner's roads: gap fill is plastic, and a gap it fills is still a gap in the reinforcement.
    ``covered``, ``void``, ``overlap``, ``outside``, ``extruded_mm`` and ``travel_mm`` count every
    road the layer prints; ``void_planned`` is the void of the planner's roads alone and
    ``gap_fill_roads`` / ``gap_fill_mm`` what gap fill added. ``stacked_gaps_printed`` is the
    stacking of what stays empty once the gap fill is printed (through-thickness porosity).
    """
    from cam.metrics import (ALIGNMENT_SPACING, _alignment_samples, _json_number, _stacked_gaps, coverages,
                             fiber_roads, layer_metrics, stacked_seams, strand_stats, total_metrics)

    road_width = process.process.road_width
    field = plan.inputs.field
    t0 = time.perf_counter()
    below = None
    covs: dict[tuple, tuple] = {}  # identical slice and strands: identical coverage
    memo: dict = {}  # per strand and per pair of voids, for the layers that reuse another's roads
    for lp, first in zip(plan.layers, plan.same_as):
        key = _share_key(lp, first)
        planned = lp.planned
        if key not in covs:
            # the gap fill is laid on top of the planned roads: their roads are built once for both
            sets = coverages([planned, lp.strands] if lp.gap_fill else [planned], lp.layer.polygon, road_width)
            covs[key] = (sets[0], sets[-1])
        cov_planned, cov = covs[key]
        fz = field.for_z(lp.layer.z)
        m = layer_metrics(planned, lp.layer.polygon, fz, road_width, below=None if below is None else below[:2],
                          cov=cov_planned, memo=memo)
        if below is not None:
            # A seam is where a fiber starts or ends (the paper's delayed starts); a road too short for
            # fiber prints plastic and leaves none. Over every road, as the issue first counted it:
            m["stacked_seams_roads"] = m["stacked_seams"]
            m["stacked_seams"] = _json_number(stacked_seams(fiber_roads(below[0]), fiber_roads(planned), road_width), 5)
            m["stacked_gaps_printed"] = _json_number(_stacked_gaps(below[2], cov["void_geometry"], memo), 5)
        # layer_metrics takes alignment over the fiber strands; the paper's f is over every road the
        # planner laid, short ones printed plastic included, so planners compare on the same roads
        fiber_f, fiber_n = m["alignment"], m["alignment_samples"]
        dots, _ = _alignment_samples(planned, fz, ALIGNMENT_SPACING, memo)
        m |= {"alignment": _json_number(dots.mean() if len(dots) else math.nan, 5), "alignment_samples": int(len(dots)),
              "alignment_fiber": fiber_f, "alignment_fiber_samples": fiber_n}
        stats = strand_stats(lp.strands, memo)
        m |= {k: _json_number(cov[k], 5) for k in ("covered", "void", "overlap", "outside")}
        m |= {"void_planned": _json_number(cov_planned["void"], 5), "gap_fill_roads": len(lp.gap_fill),
              "gap_fill_mm": _json_number(strand_stats(lp.gap_fill, memo)["extruded_length"], 3),
              "extruded_mm": _json_number(stats["extruded_length"], 3),
              "travel_mm": _json_number(stats["travel_length"], 3)}
        lp.metrics = m
        below = (planned, cov_planned["void_geometry"], cov["void_geometry"])
        if progress is not None:
            progress(f"metrics layer {lp.layer.index + 1}/{len(plan.layers)}: f={m['alignment']} "
                     f"strands={m['strands']} void={m['void']} (planned {m['void_planned']}) overlap={m['overlap']}")
    plan.timings["metrics"] = time.perf_counter() - t0
    plan.totals = total_metrics([lp.metrics for lp in plan.layers])
    if plan.continuation:
        # link_layers counted cuts before short fiber strands went plastic: count what is printed
        plan.continuation["cuts_per_layer"] = [lp.metrics["cuts"] for lp in plan.layers]
        plan.continuation["cuts"] = sum(plan.continuation["cuts_per_layer"])
        plan.totals["continuations"] = plan.continuation["continuations"]
        plan.totals["cuts"] = plan.continuation["cuts"]


def _map(fn, items: list, jobs) -> list:
    """``[fn(x) for x in items]`` on ``jobs``: an int (up to that many local processes) or a
    :class:`cam.executors.Workers` (local processes or a Dask cluster); order kept, so output does not
    depend on where it ran."""
    from cam.executors import map_ordered

    return map_ordered(fn, items, jobs)


def _seed_job(args):
    from cam.seeding import seed_layer

    polygon, field, seed_options, configurations = args
    t0 = time.perf_counter()
    result = seed_layer(polygon, field, seed_options, quality=False, configurations=configurations)
    return result.configurations, result.warnings, time.perf_counter() - t0


def _order_job(args):
    from cam.ordering import OrderingOptions, order_layer

    fitted, polygon, r_min, strategy, kind, policy, field, budget = args
    t0 = time.perf_counter()
    # The layer's field prices each connection's misalignment exactly (against the alignment budget).
    strands, rep = order_layer(fitted, strategy, OrderingOptions(r_min=r_min, boundary=polygon, kind=kind,
                                                                 compare_unpruned=True, turn_policy=policy,
                                                                 field=field, budget_alignment=budget))
    return strands, rep.to_dict(), time.perf_counter() - t0


def _unshift_infeasible(plan: Plan, keys: list, fits: list, seeds: dict, layers: list, field, fit_opts,
                        jobs) -> set:
    """Replace, in place, phase-shifted fits that break r_min by the unshifted fit of that slice and configuration.

    Moving rings by w/2 can tighten a road that the fitter then cannot bring back within r_min; such a
    layer is printed unshifted (with a warning) rather than failing the plan. Returns the keys replaced.
    """
    from cam.fitting import fit_layers

    bad = [j for j, ((_, _, ph), (_, rep)) in enumerate(zip(keys, fits)) if ph and not rep.constraint_satisfied]
    missing = sorted({(keys[j][0], keys[j][1], 0) for j in bad} - set(keys))
    refit = dict(zip(missing, fit_layers([(seeds[s][0][c], layers[s].polygon) for s, c, _ in missing],
                                         [field.for_z(layers[s].z) for s, _, _ in missing], fit_opts, jobs=jobs)))
    for j in bad:
        s, c, _ = keys[j]
        fits[j] = refit[(s, c, 0)] if (s, c, 0) in refit else fits[keys.index((s, c, 0))]
        plan.warnings.append(f"layer {s} ({c}): the half-spacing phase shift breaks the minimum turning radius "
                             f"after fitting; those layers are printed unshifted")
    return {keys[j] for j in bad}


def _shifted(family_set, phase: int, road_width: float, seed_opts, polygon):
    """The seeded set moved by the half-spacing phase (odd phase), its spans re-cut to the slice (the side
    moving out is cut back ``seed_opts.margin`` inside; the side that gained room gets one more road where
    it fits) and then to r_min (the shift tightens the inner offsets of every bend; the added roads are
    checked too)."""
    from cam.alternation import phase_shift_families, trim_spans_to_slice
    from cam.seeding import trim_spans_to_radius

    if not phase:
        return family_set
    moved = phase_shift_families(family_set, phase, road_width)
    moved = trim_spans_to_slice(moved, polygon, road_width, seed_opts.margin, seed_opts.piece_min,
                                add_offsets=True, clearance=(1.0 - seed_opts.overlap_tolerance) * road_width)
    return trim_spans_to_radius(moved, seed_opts)


def _replace_empty_configurations(plan: Plan, seeds: dict, configs: list[str]) -> list[str]:
    """Layers whose configuration seeded no family at all print another configuration seeded for their
    slice instead (with a warning); the fitter needs at least one family. E.g. the ``field`` configuration
    on a contour field can find no streamline worth a road. Raises InputError if a slice has none."""
    out = list(configs)
    for j, (first, name) in enumerate(zip(plan.same_as, configs)):
        sets = seeds[first][0]
        if sets[name].families:
            continue
        other = next((c for c, fs in sets.items() if fs.families), None)
        if other is None:
            raise InputError(plan.inputs.part.source, f"layer {j}: seeding found no family to fit in "
                             f"configuration {name!r} (is the slice narrower than a road?)")
        out[j] = other
        msg = f"layer {first} ({name}): seeding found no family; printed as {other}"
        if msg not in plan.warnings:
            plan.warnings.append(msg)
    return out


def _replace_infeasible_fits(plan: Plan, keys: list, fits: list, configs: list[str], phases: list[int]):
    """Layers whose fitted configuration cannot keep r_min print a configuration of their slice that does.

    A slice seeded in several configurations (an alternation) may have one whose families the fitter cannot
    bring within r_min (the L bracket's ``loops`` rings did, before the fitter's guard fix); printing another one keeps
    every road within r_min, with a warning naming the fitter's message. Only when no fitted configuration
    of the slice keeps r_min does the plan stop with that message (InputError). Returns the keys and fits
    left, and each layer's configuration and phase.
    """
    ok = {k for k, (_, rep) in zip(keys, fits) if rep.constraint_satisfied}
    configs, phases = list(configs), list(phases)
    for (s, c, ph), (_, rep) in zip(keys, fits):
        if (s, c, ph) in ok:
            continue
        # the same phase first (the alternation's stagger), then any, in key order (deterministic)
        alt = sorted((k for k in ok if k[0] == s), key=lambda k: (k[2] != ph, k))
        if not alt:
            raise InputError(plan.inputs.part.source, f"layer {s} ({c}): {rep.message}")
        s2, c2, ph2 = alt[0]
        plan.warnings.append(f"layer {s} ({c}{' shifted' if ph else ''}): {rep.message}; printed as {c2}"
                             f"{' shifted' if ph2 else ''}")
        for i in range(len(configs)):
            if (plan.same_as[i], configs[i], phases[i]) == (s, c, ph):
                configs[i], phases[i] = c2, ph2
    kept = [(k, fit) for k, fit in zip(keys, fits) if k in ok]
    return [k for k, _ in kept], [fit for _, fit in kept], configs, phases


def run_splines(plan: Plan, process, options: PlanOptions, progress=None) -> None:
    """Seed, fit and order every layer in place (the spline planner), then link layers.

    Distinct slices are seeded once; each (slice, configuration, phase) triple is
    fitted and ordered once and reused by every layer that has it.
    """
    from cam.alternation import GOLDEN_FRACTION, PHASE_FRACTION, layer_configurations, layer_phase
    from cam.fitting import FitOptions, fit_layers
    from cam.ordering import link_layers, rotate_starts
    from cam.seeding import CONFIGURATIONS, SeedOptions
    from cam.strands import FIBER, PLASTIC

    if plan.inputs.field is None:
        raise InputError(plan.inputs.part.source, NO_FIELD_MESSAGE)
    field = plan.inputs.field
    w = process.process.road_width
    r_min = process.fiber.min_turning_radius
    layers = [lp.layer for lp in plan.layers]
    n = len(layers)
    configs = layer_configurations(n, options.alternate, CONFIGURATIONS)
    phases = [layer_phase(i, options.phase_shift) for i in range(n)]

    # Seed each distinct slice once.
    t0 = time.perf_counter()
    distinct = sorted(set(plan.same_as))
    seed_opts = SeedOptions(road_width=w, min_radius=r_min if process.fiber.enabled else 0.0)
    # each slice only in the configurations its layers print
    needed = {i: tuple(c for c in CONFIGURATIONS if any(plan.same_as[j] == i and configs[j] == c for j in range(n)))
              for i in distinct}
    seeds = dict(zip(distinct, _map(_seed_job, [(layers[i].polygon, field.for_z(layers[i].z), seed_opts, needed[i])
                                                for i in distinct], options.workers)))
    plan.timings["seed"] = time.perf_counter() - t0
    configs = _replace_empty_configurations(plan, seeds, configs)
    for i in distinct:
        for msg in seeds[i][1]:
            plan.warnings.append(f"layer {i}: {msg}")
        if progress is not None:
            progress(f"seed layer {i + 1}/{n}: " + ", ".join(f"{k} {len(v.families)} families"
                                                            for k, v in seeds[i][0].items()))
    plan.stages_run.append("seed")

    # Fit each (slice, configuration, phase) once; fit_layers reuses identical keys, warm-starts similar ones.
    # A shifted layer (phase 1) fits the seeded set with its offsets moved by w/2.
    t0 = time.perf_counter()
    keys = sorted({(plan.same_as[i], configs[i], phases[i]) for i in range(n)})
    fit_opts = FitOptions(min_radius=r_min if process.fiber.enabled else 0.0)
    # A shifted fit that breaks r_min is replaced by the unshifted one, so it needs no reachable-radius
    # search (which costs seconds per family on these layers): fit the two kinds separately.
    fits = [None] * len(keys)
    for shifted in (False, True):
        idx = [j for j, k in enumerate(keys) if bool(k[2]) == shifted]
        if not idx:
            continue
        opts = dataclasses.replace(fit_opts, reachable_radius=False) if shifted else fit_opts
        got = fit_layers([(_shifted(seeds[keys[j][0]][0][keys[j][1]], keys[j][2], w, seed_opts,
                                    layers[keys[j][0]].polygon),
                           layers[keys[j][0]].polygon) for j in idx],
                         [field.for_z(layers[keys[j][0]].z) for j in idx], opts, jobs=options.workers)
        for j, res in zip(idx, got):
            fits[j] = res
    unshifted = _unshift_infeasible(plan, keys, fits, seeds, layers, field, fit_opts, options.workers)
    plan.timings["fit"] = time.perf_counter() - t0
    keys, fits, configs, phases = _replace_infeasible_fits(plan, keys, fits, configs, phases)
    if progress is not None:
        for (s, c, ph), (_, rep) in zip(keys, fits):
            progress(f"fit layer {s + 1}/{n} {c}{' shifted' if ph else ''}: f {rep.f_before:.4f} -> "
                     f"{rep.f_after:.4f}, {rep.iterations} evaluations, {rep.seconds:.2f} s")
    plan.stages_run.append("fit")

    # Order each fitted set once.
    t0 = time.perf_counter()
    kind = FIBER if process.fiber.enabled else PLASTIC
    ordered = _map(_order_job, [(fitted, layers[s].polygon, r_min, options.ordering, kind, options.turn_policy,
                                 field.for_z(layers[s].z), options.alignment_budget)
                                for (s, _, _), (fitted, _) in zip(keys, fits)], options.workers)
    plan.timings["order"] = time.perf_counter() - t0
    plan.stages_run.append("order")
    by_key = {k: (fit, order) for k, fit, order in zip(keys, fits, ordered)}

    strand_layers = []
    for i, lp in enumerate(plan.layers):
        key = (plan.same_as[i], configs[i], phases[i])
        (fitted, fit_rep), (strands, order_rep, order_s) = by_key[key]
        first_use = next(j for j in range(n) if (plan.same_as[j], configs[j], phases[j]) == key)
        if options.rotate_seams:
            strands = rotate_starts(strands, i, GOLDEN_FRACTION)
        strand_layers.append(strands)
        lp.reused_from = None if first_use == i else first_use
        lp.info = {"name": "splines", "configuration": configs[i],
                   "phase_shift": 0.0 if key in unshifted else phases[i] * PHASE_FRACTION,
                   "fit": {k: v for k, v in fit_rep.to_dict().items() if k != "families"},
                   "order": order_rep}
        lp.timings = {} if first_use != i else {"fit": fit_rep.seconds, "order": order_s}
        if progress is not None and first_use == i:
            progress(f"order layer {i + 1}/{n} {configs[i]}: {len(strands)} strand(s)")
    allow = process.machine.allow_layer_continuation and process.fiber.enabled
    linked, cont = link_layers(strand_layers, r_min, [l.height for l in layers], enabled=allow)
    for lp, strands in zip(plan.layers, linked):
        lp.strands = strands
    plan.continuation = {"enabled": allow, "continuations": cont.continuations, "cuts_per_layer": cont.cuts_per_layer,
                         "cuts": cont.cuts_total}


def apply_short_strand_policy(plan: Plan, process) -> None:
    """Give short fiber strands the kind they will be printed as, in place, before measuring.

    A fiber run shorter than max(``fiber.dead_length``, ``fiber.min_strand_length``) cannot carry fiber
    (the cut would fall before its start): the G-code writer prints it plastic or leaves it out
    (``fiber.short_strand_policy``). Applying the writer's rule (:func:`cam.gcode.printed_kinds`) here
    makes the report count the fiber strands and cuts the printer makes; a dropped strand's place is
    then open to the gap fill. With fiber off every road becomes plastic (the baselines plan fiber
    strands whatever the process).
    """
    from cam.gcode import printed_kinds
    from cam.strands import FIBER, PLASTIC

    if not plan.has_toolpath:
        return
    kinds = printed_kinds(toolpath_layers(plan), process)
    for lp, printed in zip(plan.layers, kinds):
        out, plastic, dropped = [], 0, len(lp.strands) - len(printed)
        for s, kind in printed:
            if s.kind == FIBER and kind == PLASTIC:
                s = dataclasses.replace(s, kind=PLASTIC, continues_to_next_layer=False)
                plastic += 1
            out.append(s)
        lp.strands = out
        lp.info["short_fiber"] = {"printed_plastic": plastic, "dropped": dropped}
    plan.stages_run.append("short_strands")


def _split_carried(strands: list[Strand]) -> tuple[list[Strand], list[Strand]]:
    """(the roads printed before the gap fill, the strand carried into the next layer or none): the
    fill goes after the layer's roads, or before the last one if that carries on upwards."""
    if strands and strands[-1].continues_to_next_layer:
        return strands[:-1], strands[-1:]
    return strands, []


def _gap_fill_job(args):
    from cam.gapfill import fill_gaps

    polygon, strands, opts = args
    t0 = time.perf_counter()
    before, _ = _split_carried(strands)
    start = before[-1].end if before else None
    return fill_gaps(polygon, strands, opts, start=start), time.perf_counter() - t0


def run_gap_fill(plan: Plan, process, jobs=1, progress=None) -> None:
    """Add plastic roads in the voids the planned roads leave (:func:`cam.gapfill.fill_gaps`), in place.

    Runs when ``process.gap_fill`` is on, for every planner, so the planners are compared on the
    same terms. Widths are ``process.gap_fill_min_width`` / ``_max_width`` times the road width (mm).
    The plastic roads go after the layer's planned roads, or just before the last one when that
    strand carries on into the next layer (it must stay last). Layers with the same slice and roads
    are filled once.
    """
    from cam.gapfill import GapFillOptions

    pp = process.process
    if not pp.gap_fill or not plan.has_toolpath:
        return
    w = pp.road_width
    opts = GapFillOptions(road_width=w, min_width=pp.gap_fill_min_width * w, max_width=pp.gap_fill_max_width * w)
    t0 = time.perf_counter()
    keys = [_share_key(lp, first) for lp, first in zip(plan.layers, plan.same_as)]
    distinct = sorted(set(keys))
    where = {k: keys.index(k) for k in distinct}
    results = dict(zip(distinct, _map(_gap_fill_job, [(plan.layers[where[k]].layer.polygon, plan.layers[where[k]].strands,
                                                       opts) for k in distinct], jobs)))
    plan.timings["gap_fill"] = time.perf_counter() - t0
    for i, (lp, key) in enumerate(zip(plan.layers, keys)):
        fill, seconds = results[key]
        before, carried = _split_carried(lp.strands)
        lp.strands = before + fill + carried
        lp.gap_fill = list(fill)
        lp.info["gap_fill"] = {"roads": len(fill), "length_mm": round(sum(s.length for s in fill), 3)}
        if where[key] == i:
            lp.timings["gap_fill"] = seconds
            if progress is not None:
                progress(f"gap fill layer {i + 1}/{len(plan.layers)}: {len(fill)} plastic road(s), "
                         f"{sum(s.length for s in fill):.0f} mm")
    plan.stages_run.append("gap_fill")


def check_bed(part: Part, process) -> None:
    """Refuse (InputError) a part the machine cannot print, before any slicing.

    The G-code placement (cam.gcode.placement) centres the toolpath's XY extent on the bed, or adds
    machine.placement_offset to part coordinates; roads lie inside the part, so the part's own extent
    is what must fit: its XY size within the bed (centre), or its offset XY bounds within
    [0, bed] (offset), and its height plus the offset's Z within machine.max_height.
    """
    import numpy as np

    mach = process.machine
    b = part.bounds
    size = b[1] - b[0]
    bx, by = (float(v) for v in mach.bed_size)
    off = np.asarray(mach.placement_offset, dtype=float)
    tol = 1e-6
    if size[0] > bx + tol or size[1] > by + tol:
        raise InputError(part.source, f"part is {size[0]:.1f} × {size[1]:.1f} mm, bed is {bx:g} × {by:g} mm "
                         "(machine.bed_size)")
    if mach.placement == "offset":
        lo, hi = b[0, :2] + off[:2], b[1, :2] + off[:2]
        if lo.min() < -tol or hi[0] > bx + tol or hi[1] > by + tol:
            raise InputError(part.source, f"part spans x {lo[0]:.1f}..{hi[0]:.1f}, y {lo[1]:.1f}..{hi[1]:.1f} mm "
                             f"after machine.placement_offset, bed is 0..{bx:g} × 0..{by:g} mm")
    if size[2] + off[2] > mach.max_height + tol:
        raise InputError(part.source, f"part is {size[2]:.1f} mm tall (plus placement z {off[2]:g} mm), "
                         f"machine.max_height is {mach.max_height:g} mm")


def plan(inputs: Inputs, slice_options: SliceOptions, process, options: PlanOptions | None = None,
         progress=None) -> Plan:
    """Check the part fits the bed, slice, plan every layer with ``options.planner``, and measure the result."""
    options = options or PlanOptions()
    check_bed(inputs.part, process)
    result = run_slicing(inputs, slice_options, progress, process.fiber.min_turning_radius)
    result.options = options
    if options.planner == "splines":
        run_splines(result, process, options, progress)
    else:
        run_baseline(result, process, options, progress)
    apply_short_strand_policy(result, process)
    run_gap_fill(result, process, options.workers, progress)
    measure(result, process, progress)
    return result


def toolpath_layers(plan: Plan):
    """The plan as :class:`cam.gcode.LayerToolpath` objects for the G-code writer."""
    from cam.gcode import LayerToolpath

    return [LayerToolpath.from_layer(lp.layer, lp.strands) for lp in plan.layers]
