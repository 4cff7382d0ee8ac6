"""The whole pipeline in one call (:func:`plan`): check the bed, slice, plan every layer, finish and measure.
"""

from __future__ import annotations

from cam.pipeline.baselines import run_baseline
from cam.pipeline.fallback import record_plastic_regions
from cam.pipeline.finishing import apply_short_strand_policy, measure, run_gap_fill
from cam.pipeline.loading import check_bed, run_slicing
from cam.pipeline.model import Plan, fallback_warnings
from cam.pipeline.options import Inputs, PlanOptions
from cam.pipeline.progress import _ticker
from cam.pipeline.splines import run_splines
from geometry.slicing import SliceOptions


def plan(inputs: Inputs, slice_options: SliceOptions, process, options: PlanOptions | None = None,
         progress=None) -> Plan:
    """Check the part fits the bed, slice, plan every layer with ``options.planner``, and measure the result."""
    options = options or PlanOptions()
    check_bed(inputs.part, process)
    result = run_slicing(inputs, slice_options, progress, process.fiber.min_turning_radius)
    result.options = options
    from cam.regions import finish_layers, split_layers

    n = len(result.layers)
    # near-identical slices share a plan (process.slice_tolerance): each layer's group, then its distance
    tick = _ticker(progress, "group", 2 * n, "steps")
    on_layer = None if tick is None else (lambda i, source, d: tick(i, n, (
        "its own plan" if source == i else f"plans with layer {source + 1}") + ("" if d is None else f", {d:.3f} mm")))
    slices = split_layers(result, process, on_layer)  # plan in each slice's fiber region, inside its walls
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
