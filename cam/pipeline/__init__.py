"""The plan pipeline: part → layers → families → fitted families → strands → G-code.

Each stage is a plain function in its own package; this package only wires them together, reuses work for
repeated slices and configurations, runs layers on local processes, and builds the report. Its modules, in
import order: :mod:`~cam.pipeline.options` (inputs, options, names), :mod:`~cam.pipeline.model` (the plan and
its report), :mod:`~cam.pipeline.progress` (job map, progress lines), :mod:`~cam.pipeline.loading` (load,
bed check, slicing), :mod:`~cam.pipeline.baselines`, :mod:`~cam.pipeline.fallback`,
:mod:`~cam.pipeline.splines`, :mod:`~cam.pipeline.finishing` (short strands, gap fill, metrics, toolpath)
and :mod:`~cam.pipeline.run` (:func:`plan`).
"""

from __future__ import annotations

from cam.pipeline.options import (CONTOUR_CORNER_RADIUS, CONTOUR_FIELD, DEFAULT_ALIGNMENT_BUDGET, NO_FIELD_MESSAGE,
                                  PLANNERS, TURN_POLICIES, Inputs, PlanOptions)
from cam.pipeline.model import (FALLBACK_REASONS, LayerPlan, Plan, _grouped_warnings, _ranges, fallback_summary,
                                fallback_warnings)
from cam.pipeline.loading import check_bed, contour_layers_field, load_inputs, run_slicing
from cam.pipeline.baselines import plan_layer_baseline, run_baseline
from cam.pipeline.fallback import _Fallback, record_plastic_regions
from cam.pipeline.splines import run_splines
from cam.pipeline.finishing import apply_short_strand_policy, measure, run_gap_fill, toolpath_layers
from cam.pipeline.run import plan

__all__ = [
    "CONTOUR_CORNER_RADIUS", "CONTOUR_FIELD", "DEFAULT_ALIGNMENT_BUDGET", "FALLBACK_REASONS", "NO_FIELD_MESSAGE",
    "PLANNERS", "TURN_POLICIES", "Inputs", "LayerPlan", "Plan", "PlanOptions", "_Fallback", "_grouped_warnings",
    "_ranges", "apply_short_strand_policy", "check_bed", "contour_layers_field", "fallback_summary",
    "fallback_warnings", "load_inputs", "measure", "plan", "plan_layer_baseline", "record_plastic_regions",
    "run_baseline", "run_gap_fill", "run_slicing", "run_splines", "toolpath_layers",
]
