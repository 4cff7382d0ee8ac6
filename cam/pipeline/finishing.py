"""After planning: the short-strand policy, the plastic gap fill, the metrics and report totals
(:func:`measure`), and the plan as toolpath layers for the G-code writer.
"""

from __future__ import annotations

import dataclasses
import math
import time

from cam.pipeline.model import LayerPlan, Plan
from cam.pipeline.progress import _map, _ticker
from cam.strands import Strand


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
    for lp, first in zip(plan.layers, plan.slice_as):
        key = _share_key(lp, first)
        planned = lp.planned
        if key not in covs:
            # the gap fill is laid on top of the planned roads: their roads are built once for both
            laid = planned + lp.walls  # everything but the gap fill
            # the gap fill measured the same roads' footprint when they were all it was given, in this order
            known = lp.laid_footprint
            deposit = known[1] if known is not None and known[2] == road_width \
                and list(map(id, known[0])) == list(map(id, laid)) else None
            sets = coverages([laid, lp.strands] if lp.gap_fill else [laid], lp.layer.polygon, road_width,
                             deposits=[deposit, None])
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
        joining = (lp.info.get("order") or {}).get("joining") if isinstance(lp.info, dict) else None
        if joining is not None:  # the cut ledger's ends, where the layer prints fiber at all
            fiber_layer = bool(m.get("fiber_strands"))
            m["cut_ends_by_reason"] = {r: n if fiber_layer else 0 for r, n in joining["cuts_by_reason"].items()}
        lp.metrics = m
        below = (planned, cov_planned["void_geometry"], cov["void_geometry"])
        if tick is not None:
            tick(lp.layer.index, len(plan.layers), f"f={m['alignment']} strands={m['strands']} void={m['void']} "
                 f"(planned {m['void_planned']}) overlap={m['overlap']}")
    plan.timings["metrics"] = time.perf_counter() - t0
    plan.totals = total_metrics([lp.metrics for lp in plan.layers]) | role_totals([lp.metrics for lp in plan.layers],
                                                                                  road_width)
    ledgers = [lp.metrics["cut_ends_by_reason"] for lp in plan.layers if "cut_ends_by_reason" in lp.metrics]
    if ledgers:
        plan.totals["cut_ends_by_reason"] = {r: sum(d.get(r, 0) for d in ledgers) for r in ledgers[0]}
    if plan.continuation:
        # link_layers counted cuts before short fiber strands went plastic: count what is printed
        plan.continuation["cuts_per_layer"] = [lp.metrics["cuts"] for lp in plan.layers]
        plan.continuation["cuts"] = sum(plan.continuation["cuts_per_layer"])
        plan.totals["continuations"] = plan.continuation["continuations"]
        plan.totals["cuts"] = plan.continuation["cuts"]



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
    from cam.metrics import road_footprint

    polygon, strands, opts = args
    t0 = time.perf_counter()
    before, _ = _split_carried(strands)
    start = before[-1].end if before else None
    footprint = road_footprint(strands, opts.road_width)  # returned: the metrics measure the same roads
    return fill_gaps(polygon, strands, opts, footprint=footprint, start=start), time.perf_counter() - t0, footprint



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
    keys = [_share_key(lp, first) for lp, first in zip(plan.layers, plan.slice_as)]
    distinct = sorted(set(keys))
    where = {k: keys.index(k) for k in distinct}
    tick = _ticker(progress, "gap fill", len(distinct), "layers")
    on_done = None if tick is None else (lambda j, res: tick(where[distinct[j]], len(plan.layers), (
        f"{len(res[0])} plastic road(s), {sum(s.length for s in res[0]):.0f} mm")))
    results = dict(zip(distinct, _map(_gap_fill_job, [(plan.layers[where[k]].layer.polygon, plan.layers[where[k]].strands,
                                                       opts) for k in distinct], jobs, on_done)))
    plan.timings["gap_fill"] = time.perf_counter() - t0
    for i, (lp, key) in enumerate(zip(plan.layers, keys)):
        fill, seconds, footprint = results[key]
        if where[key] == i:
            lp.laid_footprint = (list(lp.strands), footprint, w)
        before, carried = _split_carried(lp.strands)
        lp.strands = before + fill + carried
        lp.gap_fill = list(fill)
        lp.info["gap_fill"] = {"roads": len(fill), "length_mm": round(sum(s.length for s in fill), 3)}
        if where[key] == i:
            lp.timings["gap_fill"] = seconds
    plan.stages_run.append("gap_fill")



def toolpath_layers(plan: Plan):
    """The plan as :class:`cam.gcode.LayerToolpath` objects for the G-code writer."""
    from cam.gcode import LayerToolpath

    return [LayerToolpath.from_layer(lp.layer, lp.strands) for lp in plan.layers]
