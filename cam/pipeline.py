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
    among them (:func:`run_gap_fill`), ``walls`` the plastic walls (:mod:`cam.regions`), the rest being
    the planner's roads. ``fallbacks``: what of the
    layer fell back and why (spline planner, :class:`_Fallback` and :func:`record_plastic_regions`), one
    dict per event with ``reason`` (a :data:`FALLBACK_REASONS` key), ``message``, ``area_mm2`` and
    ``bbox_mm`` of the place concerned.
    """

    layer: Layer
    strands: list[Strand] = field(default_factory=list)
    gap_fill: list[Strand] = field(default_factory=list)
    walls: list[Strand] = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    reused_from: int | None = None
    fallbacks: list[dict] = field(default_factory=list)

    @property
    def planned(self) -> list[Strand]:
        """The planner's roads, in printing order: :attr:`strands` without the gap fill and the walls."""
        fill = {id(s) for s in self.gap_fill} | {id(s) for s in self.walls}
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
                | {"fallbacks": [dict(e) for e in lp.fallbacks]}
                | {"timings_s": {k: round(v, 3) for k, v in sorted(lp.timings.items())}}
                for lp, s in zip(self.layers, self.same_as)
            ],
            "totals": {
                "layers": len(self.layers),
                "distinct_slices": len(set(self.same_as)),
                "dropped_slivers": sum(lp.layer.dropped_slivers for lp in self.layers),
            } | self.totals,
            "continuation": dict(self.continuation),
            "fallbacks": fallback_summary(self),
            "stages_run": list(self.stages_run),
            "timings_s": {k: round(v, 3) for k, v in self.timings.items()},
            "warnings": list(self.warnings),
        }


def load_inputs(part_path: str, field_path: str | None = None, too_threshold: float = 0.5,
                rotate: tuple[float, float, float] | None = None, orient: str | None = None) -> Inputs:
    """Load the part, turn it (``orient`` then ``rotate`` degrees X, Y, Z: :func:`geometry.placement.orient_part`)
    and load its field; a TOO part brings its own field unless one is given.

    ``field_path`` is a field file (.npz/.csv), or the keyword ``"contour"`` (:data:`CONTOUR_FIELD`):
    contour-parallel fiber, the field built from each slice by :func:`run_slicing` (so ``field`` stays
    None here). The keyword wins over a file of that name in the working directory; give
    ``./contour`` to read such a file.

    Raises:
        InputError: any problem with either file, or a field that does not
            overlap the part.
    """
    part = load_part(part_path, too_threshold=too_threshold)
    if rotate is not None or orient is not None:
        from geometry.placement import orient_part

        part = orient_part(part, rotate, orient)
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
    tick = _ticker(progress, options.planner, len(distinct))
    on_done = None if tick is None else (lambda j, res: tick(distinct[j], len(plan.layers), f"{len(res[0])} strand(s)"))
    results = dict(zip(distinct, _map(_layer_job, [(options.planner, plan.layers[i].layer.polygon,
                                                    field.for_z(plan.layers[i].layer.z), road_width, r_min)
                                                   for i in distinct], options.workers, on_done)))
    plan.timings[options.planner] = time.perf_counter() - t0
    for lp, first in zip(plan.layers, plan.same_as):
        strands, info, timings = results[first]
        lp.strands, lp.info = list(strands), dict(info)
        lp.timings = dict(timings) if first == lp.layer.index else {}
        lp.reused_from = None if first == lp.layer.index else first
    plan.stages_run.append(options.planner)


def _share_key(lp: LayerPlan, first: int) -> tuple:
    """Layers with equal keys print the same roads, so they share gap fill and coverage: the same slice
    (``first``), the same planned set (``reused_from``) and the same roads kept and kinds given by the
    short-strand policy (under ``drop`` a continuation chain can make two such layers differ)."""
    return (first, lp.reused_from if lp.reused_from is not None else lp.layer.index,
            tuple((s.kind, round(s.length, 6)) for s in lp.planned), len(lp.gap_fill), len(lp.walls))


def measure(plan: Plan, process, progress=None) -> None:
    """Per-layer and whole-part metrics of the planned strands (alignment, coverage, radii, stacking).

    Alignment, turning radius, strand counts, stacked seams and stacked gaps are those of the
    planner's roads: gap fill is plastic, and a gap it fills is still a gap in the reinforcement.
    ``covered``, ``void``, ``overlap``, ``outside``, ``extruded_mm`` and ``travel_mm`` count every
    road the layer prints; ``void_planned`` is the void of the planner's roads and the walls (all but
    the gap fill), ``length_by_role_mm`` and ``fiber_share`` are :func:`cam.regions.role_metrics`, and
    ``gap_fill_roads`` / ``gap_fill_mm`` what gap fill added. ``stacked_gaps_printed`` is the
    stacking of what stays empty once the gap fill is printed (through-thickness porosity).
    """
    from cam.regions import role_metrics, role_totals
    from cam.metrics import (ALIGNMENT_SPACING, _alignment_samples, _json_number, _stacked_gaps, coverages,
                             fiber_roads, layer_metrics, stacked_seams, strand_stats, total_metrics)

    road_width = process.process.road_width
    field = plan.inputs.field
    t0 = time.perf_counter()
    tick = _ticker(progress, "metrics", len(plan.layers), "layers")
    below = None
    covs: dict[tuple, tuple] = {}  # identical slice and strands: identical coverage
    memo: dict = {}  # per strand and per pair of voids, for the layers that reuse another's roads
    for lp, first in zip(plan.layers, plan.same_as):
        key = _share_key(lp, first)
        planned = lp.planned
        if key not in covs:
            # the gap fill is laid on top of the planned roads: their roads are built once for both
            laid = planned + lp.walls  # everything but the gap fill
            sets = coverages([laid, lp.strands] if lp.gap_fill else [laid], lp.layer.polygon, road_width)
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
        m |= role_metrics(lp, road_width)
        lp.metrics = m
        below = (planned, cov_planned["void_geometry"], cov["void_geometry"])
        if tick is not None:
            tick(lp.layer.index, len(plan.layers), f"f={m['alignment']} strands={m['strands']} void={m['void']} "
                 f"(planned {m['void_planned']}) overlap={m['overlap']}")
    plan.timings["metrics"] = time.perf_counter() - t0
    plan.totals = total_metrics([lp.metrics for lp in plan.layers]) | role_totals([lp.metrics for lp in plan.layers],
                                                                                  road_width)
    if plan.continuation:
        # link_layers counted cuts before short fiber strands went plastic: count what is printed
        plan.continuation["cuts_per_layer"] = [lp.metrics["cuts"] for lp in plan.layers]
        plan.continuation["cuts"] = sum(plan.continuation["cuts_per_layer"])
        plan.totals["continuations"] = plan.continuation["continuations"]
        plan.totals["cuts"] = plan.continuation["cuts"]


def _map(fn, items: list, jobs, on_done=None) -> list:
    """``[fn(x) for x in items]`` on ``jobs``: an int (up to that many local processes) or a
    :class:`cam.executors.Workers` (local processes or a Dask cluster); order kept, so output does not
    depend on where it ran. ``on_done(i, result)`` is called in this process as each item finishes
    (progress)."""
    from cam.executors import as_workers

    out: list = [None] * len(items)
    for i, res in as_workers(jobs).as_completed(fn, items):
        out[i] = res
        if on_done is not None:
            on_done(i, res)
    return out


def _ticker(progress, stage: str, total: int, what: str = "slices"):
    """A progress callback counting finished items of one stage: ``tick(layer_index, n_layers, text)``
    prints the stage, layer, how many of ``total`` are done and the stage's elapsed seconds (None when
    ``progress`` is None: silent). ``tick.more(k)`` adds k items to the total (the fallback's refits)."""
    if progress is None:
        return None
    t0 = time.perf_counter()
    done, tot = [0], [total]

    def tick(layer: int, n_layers: int, text: str) -> None:
        done[0] += 1
        progress(f"{stage} layer {layer + 1}/{n_layers} ({done[0]}/{tot[0]} {what}, "
                 f"{time.perf_counter() - t0:.1f} s): {text}")

    tick.more = lambda k: tot.__setitem__(0, tot[0] + k)
    return tick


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


#: Why a piece of a layer fell back (report ``layers[].fallbacks[].reason``), and what the one warning
#: line per reason says (:func:`fallback_warnings`).
FALLBACK_REASONS = {
    "configuration_empty": "seeding found no family in the layer's configuration; printed another configuration "
                           "of the slice",
    "phase_unshifted": "the half-spacing phase shift broke the minimum turning radius; printed unshifted",
    "configuration_infeasible": "the configuration's fit could not keep the minimum turning radius; printed another "
                                "configuration of the slice",
    "family_infeasible": "families that cannot keep the minimum turning radius printed plastic",
    "narrow_region": "regions narrower than a road printed plastic",
    "region_without_fiber": "regions where no fiber road was kept printed plastic",
}


def _where(geom) -> dict:
    """Area (mm²) and bounding box ([[xmin, ymin], [xmax, ymax]] mm) of a fallback's place, for the report."""
    if geom is None or geom.is_empty:
        return {"area_mm2": 0.0, "bbox_mm": None}
    x0, y0, x1, y1 = geom.bounds
    return {"area_mm2": round(float(geom.area), 3),
            "bbox_mm": [[round(float(x0), 3), round(float(y0), 3)], [round(float(x1), 3), round(float(y1), 3)]]}


def _family_footprint(fam, polygon, road_width: float, n_per_segment: int = 16):
    """The slice area a family's kept roads cover (their centre lines, within their spans, widened to a road)."""
    import numpy as np
    import shapely

    from cam.ordering import offset_pieces

    S = fam.root.n_segments
    lines = []
    for k, pieces in offset_pieces(fam).items():
        off = fam.offset(k)
        for u0, u1 in pieces:
            m = max(2, int(math.ceil((u1 - u0) * n_per_segment)) + 1)
            u = np.linspace(u0, u1, m)
            pts = off.evaluate(np.mod(u, S) if fam.closed else np.clip(u, 0.0, S))
            lines.append(shapely.LineString(pts))
    if not lines:
        return None
    return shapely.union_all([ln.buffer(0.5 * road_width) for ln in lines]).intersection(polygon)


def _without_families(fs, drop: set):
    """The set without the families ``drop`` (ids) and the knot links that reach them."""
    from geometry.families import FamilySet

    return FamilySet([f for f in fs.families if f.id not in drop],
                     [lk for lk in fs.links if lk.a[0] not in drop and lk.b[0] not in drop], dict(fs.tags))


class _Fallback:
    """The one fallback rule of the spline planner (issue #18): a layer whose (slice, configuration,
    phase) key cannot print fiber prints the next key of its slice that can, and what none can print
    is left to plastic; the plan never fails for it.

    A key is unusable when its configuration seeded no family or its fit breaks r_min. Its candidates,
    in order: the same configuration unshifted (a phase-shifted key; the shift tightens bends); another
    configuration of the slice, the same phase first (the alternation's stagger), then in
    ``CONFIGURATIONS`` order; last its own fit without the families that break r_min, their area left to
    the plastic gap fill (a configuration with no family at all leaves the whole slice to it). Every step
    is recorded for the layers it changes (``entries``, the report's ``fallbacks``) with where and why.
    """

    def __init__(self, plan: Plan, configurations: tuple):
        self.plan = plan
        self.order = {c: i for i, c in enumerate(configurations)}
        self.entries: list[list[dict]] = [[] for _ in plan.layers]

    def alternative(self, key: tuple, usable) -> tuple | None:
        """The usable key of ``key``'s slice that its layers print instead (None: there is none)."""
        s, c, ph = key
        return min((k for k in usable if k[0] == s and k != key),
                   key=lambda k: (k[2] != ph, self.order.get(k[1], len(self.order)), k[2]), default=None)

    def record(self, layers_of_key: list[int], reason: str, geom, message: str, **extra) -> None:
        for i in layers_of_key:
            self.entries[i].append({"reason": reason, "message": message} | _where(geom) | extra)

    def layers_of(self, key: tuple, configs: list[str], phases: list[int]) -> list[int]:
        return [i for i in range(len(configs)) if (self.plan.same_as[i], configs[i], phases[i]) == key]

    def seeded(self, seeds: dict, configs: list[str], phases: list[int]) -> list[str]:
        """Layers whose configuration seeded no family print another configuration seeded for their slice.
        E.g. the ``field`` configuration on a contour field can find no streamline worth a road; a slice
        with no family in any configuration keeps its key (no fiber; its regions are reported plastic)."""
        out = list(configs)
        keys = sorted({(self.plan.same_as[i], configs[i], phases[i]) for i in range(len(configs))})
        for key in keys:
            s, c, ph = key
            if seeds[s][0][c].families:
                continue
            usable = [(s, c2, ph) for c2, fs in seeds[s][0].items() if fs.families]
            alt = self.alternative(key, usable)
            if alt is None:
                continue
            polygon = self.plan.layers[s].layer.polygon
            members = self.layers_of(key, configs, phases)
            self.record(members, "configuration_empty", polygon,
                        f"seeding found no family in configuration {c!r}; printed as {alt[1]}",
                        configuration=c, printed_as=alt[1])
            for i in members:
                out[i] = alt[1]
        return out

    def fitted(self, fits: dict, refit, configs: list[str], phases: list[int], road_width: float):
        """Resolve every fitted key whose fit breaks r_min, in place of the plan's layers' keys.

        ``fits``: key -> (fitted set, FitReport) of every key printed; ``refit(keys)``: fits (same form)
        of unshifted keys not fitted yet. Returns ``(resolved, configs, phases)``: resolved maps every
        key a layer prints to (fitted set, report, unshifted, dropped family ids).
        """
        resolved = {k: (fs, rep, False, []) for k, (fs, rep) in fits.items() if rep.constraint_satisfied}
        usable = set(resolved)  # what a layer may print instead: feasible fits, and those unshifting rescues
        bad = sorted(k for k, (_, rep) in fits.items() if not rep.constraint_satisfied)
        need = sorted({(s, c, 0) for s, c, ph in bad if ph} - set(fits))
        more = dict(zip(need, refit(need))) if need else {}
        unshifted = {k: (fits | more)[(k[0], k[1], 0)] for k in bad if k[2]}
        configs, phases = list(configs), list(phases)
        # shifted keys first: one their unshifted fit rescues is usable for the keys that follow
        for key in sorted(bad, key=lambda k: (k[2] == 0, k)):
            s, c, ph = key
            members = self.layers_of(key, configs, phases)
            polygon = self.plan.layers[s].layer.polygon
            if ph and unshifted[key][1].constraint_satisfied:
                resolved[key] = (*unshifted[key], True, [])
                usable.add(key)
                self.record(members, "phase_unshifted", polygon, f"configuration {c!r}: the half-spacing phase "
                            "shift breaks the minimum turning radius after fitting; printed unshifted",
                            configuration=c)
                continue
            alt = self.alternative(key, usable)
            if alt is not None:
                fs0, rep0 = fits[key]
                self.record(members, "configuration_infeasible", polygon,
                            f"configuration {c!r}{' shifted' if ph else ''}: {rep0.message}; printed as {alt[1]}"
                            f"{' shifted' if alt[2] else ''}", configuration=c, printed_as=alt[1])
                for i in members:
                    configs[i], phases[i] = alt[1], alt[2]
                continue
            fs0, rep0 = unshifted[key] if ph else fits[key]
            drop = [fr for fr in rep0.families if not fr.feasible]
            for fr in drop:
                reach = "" if fr.reachable_radius is None else \
                    f", {fr.reachable_radius:.3g} mm reachable alone (shared knots free)"
                self.record(members, "family_infeasible", _family_footprint(fs0.family(fr.id), polygon, road_width),
                            f"configuration {c!r}: family {fr.id!r} cannot keep a turning radius of {rep0.r_min:g} mm "
                            f"(tightest {fr.min_radius_after:.3g} mm after fitting{reach}); printed plastic",
                            configuration=c, family=fr.id)
            resolved[key] = (_without_families(fs0, {fr.id for fr in drop}), rep0, bool(ph), [fr.id for fr in drop])
        return resolved, configs, phases


def record_plastic_regions(plan: Plan, process) -> None:
    """Add a fallback entry to each layer for every slice region that prints no fiber road (spline planner,
    fiber on): narrower than a road (nothing a road's width fits in), or no fiber road kept there (a dropped
    family, a configuration without family, fiber too short to print). Run after the short-strand policy,
    so it counts the roads that are printed fiber; the gap fill prints those regions plastic."""
    import shapely

    from cam.strands import FIBER

    if not process.fiber.enabled:
        return
    w = process.process.road_width
    memo: dict = {}
    for lp, first in zip(plan.layers, plan.same_as):
        fiber = [s.path() for s in lp.strands if s.kind == FIBER and len(s.points) > 1]
        planned = [s.path() for s in lp.planned if len(s.points) > 1]
        key = (first, tuple((s.kind, round(s.length, 6)) for s in lp.planned))
        if key not in memo:
            lines = shapely.MultiLineString(fiber) if fiber else None
            roads = shapely.MultiLineString(planned) if planned else None
            out = []
            for region in lp.layer.regions:
                if lines is not None and lines.intersects(region):
                    continue
                # a road's centre line needs w/2 each side: nothing of the region is that far inside
                narrow = region.buffer(-0.5 * w).is_empty
                if narrow:
                    why = "region narrower than a road"
                elif roads is not None and roads.intersects(region):
                    why = (f"the region's fiber roads are shorter than the shortest fiber run "
                           f"({process.fiber.shortest_strand:g} mm)")
                else:
                    why = "no fiber road kept in the region"
                out.append({"reason": "narrow_region" if narrow else "region_without_fiber",
                            "message": why + "; printed plastic"} | _where(region))
            memo[key] = out
        lp.fallbacks.extend(dict(e) for e in memo[key])


def _ranges(indices: list[int]) -> str:
    """``[3, 4, 5, 9]`` -> ``"3–5, 9"``."""
    out, start, prev = [], None, None
    for i in sorted(set(indices)):
        if start is None:
            start = prev = i
        elif i == prev + 1:
            prev = i
        else:
            out.append(f"{start}–{prev}" if prev > start else f"{start}")
            start = prev = i
    if start is not None:
        out.append(f"{start}–{prev}" if prev > start else f"{start}")
    return ", ".join(out)


def _grouped_warnings(items: list[tuple[int, str]]) -> list[str]:
    """Per-layer warnings ``(layer, message)`` as one line per kind: messages that differ only in their
    numbers are one kind (a tall part's slices each warn that their boundary was simplified); a kind seen
    on one layer keeps its ``layer i: message`` line."""
    import re

    kinds: dict[str, list[tuple[int, str]]] = {}
    for i, msg in items:
        kinds.setdefault(re.sub(r"\d+(\.\d+)?", "#", msg), []).append((i, msg))
    out = []
    for group in kinds.values():
        layers = sorted({i for i, _ in group})
        if len(layers) == 1:
            out.extend(f"layer {i}: {msg}" for i, msg in group)
        else:
            out.append(f"{len(layers)} layers: {group[0][1]} (layer {group[0][0]}; likewise on layers {_ranges(layers)})")
    return out


def fallback_warnings(plan: Plan) -> list[str]:
    """One warning line per fallback reason over the whole plan: how many layers, what, which layers."""
    by_reason: dict[str, list[int]] = {}
    for lp in plan.layers:
        for e in lp.fallbacks:
            by_reason.setdefault(e["reason"], []).append(lp.layer.index)
    lines = []
    for reason in FALLBACK_REASONS:
        if reason in by_reason:
            layers = sorted(set(by_reason[reason]))
            lines.append(f"{len(layers)} layer{'s' if len(layers) != 1 else ''}: {FALLBACK_REASONS[reason]} "
                         f"(layer{'s' if len(layers) != 1 else ''} {_ranges(layers)})")
    return lines


def fallback_summary(plan: Plan) -> dict:
    """Per reason: the layers it fired on and the area (mm², summed over layers) it concerns (report)."""
    out: dict[str, dict] = {}
    for lp in plan.layers:
        for e in lp.fallbacks:
            d = out.setdefault(e["reason"], {"layers": [], "area_mm2": 0.0})
            if lp.layer.index not in d["layers"]:
                d["layers"].append(lp.layer.index)
            d["area_mm2"] += e["area_mm2"]
    for d in out.values():
        d["area_mm2"] = round(d["area_mm2"], 3)
    return out


def run_splines(plan: Plan, process, options: PlanOptions, progress=None) -> None:
    """Seed, fit and order every layer in place (the spline planner), then link layers.

    Distinct slices are seeded once; each (slice, configuration, phase) triple is
    fitted and ordered once and reused by every layer that has it. Where fiber cannot be laid the
    layer falls back (:class:`_Fallback`), recorded in ``LayerPlan.fallbacks``.
    """
    from cam.alternation import GOLDEN_FRACTION, PHASE_FRACTION, layer_configurations, layer_phase
    from cam.fitting import FitOptions, fit_layers
    from cam.ordering import link_layers, rotate_starts
    from cam.seeding import CONFIGURATIONS, NARROW_PART, SeedOptions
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
    fallback = _Fallback(plan, CONFIGURATIONS)

    # Seed each distinct slice once.
    t0 = time.perf_counter()
    distinct = sorted(set(plan.same_as))
    seed_opts = SeedOptions(road_width=w, min_radius=r_min if process.fiber.enabled else 0.0)
    # each slice only in the configurations its layers print
    needed = {i: tuple(c for c in CONFIGURATIONS if any(plan.same_as[j] == i and configs[j] == c for j in range(n)))
              for i in distinct}
    tick = _ticker(progress, "seed", len(distinct))
    on_seed = None if tick is None else (lambda j, res: tick(distinct[j], n, ", ".join(
        f"{k} {len(v.families)} families" for k, v in res[0].items())))
    seeds = dict(zip(distinct, _map(_seed_job, [(layers[i].polygon, field.for_z(layers[i].z), seed_opts, needed[i])
                                                for i in distinct], options.workers, on_seed)))
    plan.timings["seed"] = time.perf_counter() - t0
    configs = fallback.seeded(seeds, configs, phases)
    plan.warnings.extend(_grouped_warnings([(i, msg) for i in distinct for msg in seeds[i][1]
                                            # those parts are fallbacks, warned once (record_plastic_regions)
                                            if NARROW_PART not in msg]))
    plan.stages_run.append("seed")

    # Fit each (slice, configuration, phase) once; fit_layers reuses identical keys, warm-starts similar ones.
    # A shifted layer (phase 1) fits the seeded set with its offsets moved by w/2. A key whose configuration
    # seeded no family (no configuration of its slice did) has nothing to fit: no fiber.
    t0 = time.perf_counter()
    all_keys = sorted({(plan.same_as[i], configs[i], phases[i]) for i in range(n)})
    keys = [k for k in all_keys if seeds[k[0]][0][k[1]].families]
    # No reachable-radius search: a family that breaks r_min prints plastic whatever radius it could reach
    # alone, and the search (a second optimisation per such family) took from seconds to over a minute each
    # (most of the 8.5 minutes a 750-layer block spent before failing, issue #18); `fiberslice fit` keeps it.
    fit_opts = FitOptions(min_radius=r_min if process.fiber.enabled else 0.0, reachable_radius=False)
    tick = _ticker(progress, "fit", len(keys), "fits")

    def fit(idx: list[tuple], opts):
        """fit_layers of the keys ``idx``, announcing each fit as it finishes."""
        announce = None if tick is None else (lambda j, rep: tick(idx[j][0], n, (
            f"{idx[j][1]}{' shifted' if idx[j][2] else ''}: f {rep.f_before:.4f} -> {rep.f_after:.4f}, "
            f"{rep.iterations} evaluations, {rep.seconds:.2f} s" + ("" if rep.constraint_satisfied else
                                                                    ", breaks r_min"))))
        return fit_layers([(_shifted(seeds[s][0][c], ph, w, seed_opts, layers[s].polygon), layers[s].polygon)
                           for s, c, ph in idx], [field.for_z(layers[s].z) for s, _, _ in idx], opts,
                          jobs=options.workers, on_layer=announce)

    fits = {}
    for shifted in (False, True):  # unshifted first: the order fit_layers' warm-start chains were built in
        idx = [k for k in keys if bool(k[2]) == shifted]
        if idx:
            fits.update(zip(idx, fit(idx, fit_opts)))
    def refit(more: list[tuple]):
        if tick is not None:
            tick.more(len(more))
        return fit(more, fit_opts)

    resolved, configs, phases = fallback.fitted(fits, refit, configs, phases, w)
    plan.timings["fit"] = time.perf_counter() - t0
    plan.stages_run.append("fit")

    # Order each fitted set once (a key with no family: no strands).
    t0 = time.perf_counter()
    kind = FIBER if process.fiber.enabled else PLASTIC
    used = sorted({(plan.same_as[i], configs[i], phases[i]) for i in range(n)})
    to_order = [k for k in used if k in resolved and resolved[k][0].families]
    tick = _ticker(progress, "order", len(to_order), "sets")
    on_order = None if tick is None else (lambda j, res: tick(to_order[j][0], n, f"{to_order[j][1]}: "
                                                                                   f"{len(res[0])} strand(s)"))
    ordered = _map(_order_job, [(resolved[k][0], layers[k[0]].polygon, r_min, options.ordering, kind,
                                 options.turn_policy, field.for_z(layers[k[0]].z), options.alignment_budget)
                                for k in to_order], options.workers, on_order)
    plan.timings["order"] = time.perf_counter() - t0
    plan.stages_run.append("order")
    by_key = dict(zip(to_order, ordered))

    strand_layers = []
    for i, lp in enumerate(plan.layers):
        key = (plan.same_as[i], configs[i], phases[i])
        fitted, fit_rep, unshifted, dropped = resolved.get(key, (None, None, False, []))
        strands, order_rep, order_s = by_key.get(key, ([], {}, 0.0))
        first_use = next(j for j in range(n) if (plan.same_as[j], configs[j], phases[j]) == key)
        if options.rotate_seams:
            strands = rotate_starts(strands, i, GOLDEN_FRACTION)
        strand_layers.append(strands)
        lp.reused_from = None if first_use == i else first_use
        fit_info = None if fit_rep is None else {k: v for k, v in fit_rep.to_dict().items() if k != "families"}
        if fit_info is not None and dropped:
            fit_info["dropped_families"] = list(dropped)
        lp.info = {"name": "splines", "configuration": configs[i],
                   "phase_shift": 0.0 if unshifted else phases[i] * PHASE_FRACTION,
                   "fit": fit_info, "order": order_rep}
        lp.timings = {} if first_use != i else {"fit": 0.0 if fit_rep is None else fit_rep.seconds, "order": order_s}
        lp.fallbacks = [dict(e) for e in fallback.entries[i]]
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
    tick = _ticker(progress, "gap fill", len(distinct), "layers")
    on_done = None if tick is None else (lambda j, res: tick(where[distinct[j]], len(plan.layers), (
        f"{len(res[0])} plastic road(s), {sum(s.length for s in res[0]):.0f} mm")))
    results = dict(zip(distinct, _map(_gap_fill_job, [(plan.layers[where[k]].layer.polygon, plan.layers[where[k]].strands,
                                                       opts) for k in distinct], jobs, on_done)))
    plan.timings["gap_fill"] = time.perf_counter() - t0
    for i, (lp, key) in enumerate(zip(plan.layers, keys)):
        fill, seconds = results[key]
        before, carried = _split_carried(lp.strands)
        lp.strands = before + fill + carried
        lp.gap_fill = list(fill)
        lp.info["gap_fill"] = {"roads": len(fill), "length_mm": round(sum(s.length for s in fill), 3)}
        if where[key] == i:
            lp.timings["gap_fill"] = seconds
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
    rlo, rhi = (np.asarray(v, dtype=float) for v in mach.reachable())
    rx, ry = rhi - rlo  # the bed less the spread of the tool offsets: where every tool reaches
    if size[0] > rx + tol or size[1] > ry + tol:
        reach = f", {rx:g} × {ry:g} mm of it reached by every tool (machine.tools offsets)" if mach.tools else ""
        raise InputError(part.source, f"part is {size[0]:.1f} × {size[1]:.1f} mm, bed is {bx:g} × {by:g} mm "
                         f"(machine.bed_size){reach}")
    if mach.placement == "offset":
        lo, hi = b[0, :2] + off[:2], b[1, :2] + off[:2]
        if (lo < rlo - tol).any() or (hi > rhi + tol).any():
            raise InputError(part.source, f"part spans x {lo[0]:.1f}..{hi[0]:.1f}, y {lo[1]:.1f}..{hi[1]:.1f} mm "
                             f"after machine.placement_offset, bed is {rlo[0]:g}..{rhi[0]:g} × {rlo[1]:g}..{rhi[1]:g} mm"
                             + (" (where every tool reaches)" if mach.tools else ""))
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
    from cam.regions import finish_layers, split_layers

    slices = split_layers(result, process)  # plan in each slice's fiber region, inside its walls
    if options.planner == "splines":
        run_splines(result, process, options, progress)
    else:
        run_baseline(result, process, options, progress)
    finish_layers(result, process, slices)
    apply_short_strand_policy(result, process)
    if options.planner == "splines":
        record_plastic_regions(result, process)
        result.warnings.extend(fallback_warnings(result))
    run_gap_fill(result, process, options.workers, progress)
    measure(result, process, progress)
    return result


def toolpath_layers(plan: Plan):
    """The plan as :class:`cam.gcode.LayerToolpath` objects for the G-code writer."""
    from cam.gcode import LayerToolpath

    return [LayerToolpath.from_layer(lp.layer, lp.strands) for lp in plan.layers]
