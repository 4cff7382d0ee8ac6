"""The plan pipeline: part → layers → families → fitted families → strands → G-code.

Each stage is a plain function in its own module; this module only wires them
together, reuses work for repeated slices, runs layers on local processes, and
builds the report. A stage that does not exist yet is reported as pending —
the pipeline never invents its output.
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from cam.strands import Strand
from geometry.errors import InputError
from geometry.parts import Part, load_part
from geometry.slicing import Layer, SliceOptions, identical_slices, slice_part

#: Planners ``plan`` can run; baselines emit strands like the spline planner.
PLANNERS = ("splines", "streamlines", "poisson")

#: Stages of the spline planner that are not available yet, with the issue that brings them.
PENDING_SPLINE_STAGES = {
    "seed": "automatic seeding from the medial axis (issue 4)",
    "fit": "NLopt fitting to the field (issue 5)",
    "order": "pruned-graph TSP ordering of fitted families (issue 6)",
}


@dataclass
class Inputs:
    """A part and its orientation field, loaded and checked."""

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
    """

    planner: str = "splines"
    jobs: int = 1

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise InputError(None, f"unknown planner {self.planner!r}; expected one of {', '.join(PLANNERS)}")
        if self.jobs < 1:
            raise InputError(None, f"--jobs must be at least 1, got {self.jobs}")


@dataclass
class LayerPlan:
    """One layer's result: ordered strands (empty until a planner ran), metrics, timings (s)."""

    layer: Layer
    strands: list[Strand] = field(default_factory=list)
    metrics: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    reused_from: int | None = None


@dataclass
class Plan:
    """What a pipeline run produced.

    Attributes:
        inputs: the loaded part and field.
        layers: per-layer results, bottom first.
        same_as: for each layer, the first layer with an identical slice.
        stages_run: names of the stages that ran.
        stages_pending: stages that do not exist yet, with what they will do.
        timings: seconds per stage, summed over layers.
        warnings: problems with the result the user must know about.
        totals: whole-part metrics (see :func:`cam.metrics.total_metrics`).
    """

    inputs: Inputs
    layers: list[LayerPlan]
    same_as: list[int]
    options: PlanOptions = field(default_factory=PlanOptions)
    stages_run: list[str] = field(default_factory=list)
    stages_pending: dict[str, str] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    totals: dict = field(default_factory=dict)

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
            "stages_run": list(self.stages_run),
            "stages_pending": dict(self.stages_pending),
            "timings_s": {k: round(v, 3) for k, v in self.timings.items()},
            "warnings": list(self.warnings),
        }


def load_inputs(part_path: str, field_path: str | None = None, too_threshold: float = 0.5) -> Inputs:
    """Load the part and its field; a TOO part brings its own field unless one is given.

    Raises:
        InputError: any problem with either file, or a field that does not
            overlap the part.
    """
    part = load_part(part_path, too_threshold=too_threshold)
    fld, source = None, None
    if field_path is not None:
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


def _footprint(part: Part):
    """The part's XY shadow (a box is enough to test field overlap)."""
    from shapely.geometry import box

    b = part.bounds
    return box(b[0, 0], b[0, 1], b[1, 0], b[1, 1])


def run_slicing(inputs: Inputs, options: SliceOptions, progress=None) -> Plan:
    """Slice the part: the first stages of every plan."""
    t0 = time.perf_counter()
    layers = slice_part(inputs.part, options)
    same = identical_slices(layers)
    plan = Plan(inputs=inputs, layers=[LayerPlan(layer) for layer in layers], same_as=same,
                stages_run=["load", "slice"])
    plan.timings["slice"] = time.perf_counter() - t0
    empty = [l.index for l in layers if l.polygon.is_empty]
    if len(empty) == len(layers):
        raise InputError(inputs.part.source, "every layer section is empty")
    if empty:
        plan.warnings.append(f"{len(empty)} empty layer(s): {empty[:10]}")
    slivers = sum(l.dropped_slivers for l in layers)
    if slivers:
        plan.warnings.append(f"dropped {slivers} sliver region(s) below {options.sliver_area} mm²")
    if progress is not None:
        for layer in layers:
            progress(f"slice layer {layer.index + 1}/{len(layers)} z={layer.z:.3f} mm: area {layer.polygon.area:.2f} mm², "
                     f"{len(layer.regions)} region(s), {layer.holes} hole(s)")
    return plan


# --------------------------------------------------------------------------- per-layer planners


def plan_layer_baseline(planner: str, polygon, field, road_width: float) -> tuple[list[Strand], dict, dict]:
    """Strands of one slice by a baseline planner, sequenced nearest-first.

    Returns:
        (strands in printing order, planner info, timings in seconds).
    """
    from cam.baselines import PLANNERS as BASELINES
    from cam.baselines import sequence_strands

    timings: dict = {}
    t0 = time.perf_counter()
    strands = BASELINES[planner](polygon, field, road_width, timings=timings)
    t1 = time.perf_counter()
    strands = sequence_strands(strands)
    timings = {f"{planner}.{k}": v for k, v in timings.items()}
    timings[planner] = t1 - t0
    timings["order"] = time.perf_counter() - t1
    return strands, {"name": planner}, timings


def _layer_job(args):
    """Worker entry point (top level so process pools can pickle it)."""
    planner, polygon, field, road_width = args
    return plan_layer_baseline(planner, polygon, field, road_width)


def run_planner(plan: Plan, process, options: PlanOptions, progress=None) -> None:
    """Plan every layer's strands in place; identical slices are planned once."""
    from cam.metrics import coverage, layer_metrics, total_metrics

    if plan.inputs.field is None:
        raise InputError(plan.inputs.part.source, "planning needs an orientation field: give --field "
                         "(a TOO .npz part brings its own)")
    road_width = process.process.road_width
    field = plan.inputs.field
    distinct = sorted(set(plan.same_as))
    jobs = [(options.planner, plan.layers[i].layer.polygon, field.for_z(plan.layers[i].layer.z), road_width)
            for i in distinct]
    t0 = time.perf_counter()
    if options.jobs > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(max_workers=min(options.jobs, len(jobs))) as pool:
            results = list(pool.map(_layer_job, jobs))
    else:
        results = []
        for i, job in zip(distinct, jobs):
            results.append(_layer_job(job))
            if progress is not None:
                progress(f"{options.planner} layer {i + 1}/{len(plan.layers)}: {len(results[-1][0])} strand(s)")
    by_slice = dict(zip(distinct, results))
    plan.timings[options.planner] = time.perf_counter() - t0
    below = None
    t1 = time.perf_counter()
    covs: dict[int, dict] = {}  # identical slice and strands: identical coverage
    for lp, first in zip(plan.layers, plan.same_as):
        strands, info, timings = by_slice[first]
        lp.strands, lp.info = list(strands), dict(info)
        lp.timings = dict(timings) if first == lp.layer.index else {}
        lp.reused_from = None if first == lp.layer.index else first
        if first not in covs:
            covs[first] = coverage(lp.strands, lp.layer.polygon, road_width)
        cov = covs[first]
        lp.metrics = layer_metrics(lp.strands, lp.layer.polygon, field.for_z(lp.layer.z), road_width,
                                   below=below, cov=cov)
        below = (lp.strands, cov["void_geometry"])
        if progress is not None:
            m = lp.metrics
            progress(f"metrics layer {lp.layer.index + 1}/{len(plan.layers)}: f={m['alignment']} "
                     f"strands={m['strands']} void={m['void']} overlap={m['overlap']}")
    plan.timings["metrics"] = time.perf_counter() - t1
    plan.totals = total_metrics([lp.metrics for lp in plan.layers])
    plan.stages_run.append(options.planner)


def plan(inputs: Inputs, slice_options: SliceOptions, process, options: PlanOptions | None = None,
         progress=None) -> Plan:
    """Run every stage that exists, in order, and list the rest as pending."""
    options = options or PlanOptions()
    result = run_slicing(inputs, slice_options, progress)
    result.options = options
    if options.planner == "splines":
        result.stages_pending = dict(PENDING_SPLINE_STAGES)
        return result
    run_planner(result, process, options, progress)
    return result


def toolpath_layers(plan: Plan):
    """The plan as :class:`cam.gcode.LayerToolpath` objects for the G-code writer."""
    from cam.gcode import LayerToolpath

    return [LayerToolpath.from_layer(lp.layer, lp.strands) for lp in plan.layers]
