"""The paper's baseline planners (streamlines, Poisson, concentric) run per distinct slice.
"""

from __future__ import annotations

import time

from cam.pipeline.model import Plan
from cam.pipeline.options import NO_FIELD_MESSAGE, PlanOptions
from cam.pipeline.progress import _map, _ticker
from cam.strands import Strand
from geometry.errors import InputError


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
