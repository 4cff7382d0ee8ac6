"""What prints how: fiber or plastic (short fiber runs follow ``fiber.short_strand_policy``), per tool,
with which ``;TYPE:`` name (:data:`GCODE_TYPES`) and which E cross-section (mm², :func:`strand_road_area`).

Lengths mm; fiber runs chain strands across layers by ``continues_to_next_layer``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cam.gcode.program import GcodeStats, LayerToolpath
from cam.process import Process, road_area
from cam.strands import FIBER, PLASTIC, Strand


_EPS = 1e-9

#: ``;TYPE:`` name per printed role, from PrusaSlicer's role vocabulary (its G-code viewer drops names it
#: does not know, Cura's shows any): fiber roads fill the slice solid, plastic roads printed in the
#: planner's place (short fiber strands, fiber off, layers without fiber) are infill, gap fill is gap fill;
#: walls are perimeters and plastic floors/roofs bottom/top solid infill, so fiber keeps "Solid infill"
#: to itself (a custom name such as "Fiber" would vanish from PrusaSlicer's viewer). Keyed by
#: ``Strand.printed_role``; "plastic" is the old key of infill, kept for callers that used it.
GCODE_TYPES = {"fiber": "Solid infill", "plastic": "Internal infill", "infill": "Internal infill",
               "gap_fill": "Gap fill", "external_perimeter": "External perimeter", "perimeter": "Perimeter",
               "floor": "Bottom solid infill", "roof": "Top solid infill"}


def strand_road_area(width: float, height: float, cross_section: str) -> float:
    """Cross-section area, mm², of a road ``width`` mm wide and ``height`` mm tall.

    As :func:`cam.process.road_area`, except that a stadium narrower than it is tall (w < h, which
    only variable-width gap fill produces: ``process.road_width`` is validated ≥ h) is an ellipse,
    π·w·h/4: the stadium formula would need semicircular sides wider than the road, and the ellipse
    meets the stadium at w = h (π h²/4), so E never grows as a road narrows (the rectangle w·h did,
    by 27 % at w = h).
    """
    if cross_section == "stadium" and width < height:
        return math.pi * width * height / 4.0
    return road_area(width, height, cross_section)


@dataclass(eq=False)
class _Item:
    layer: int       # position in the layers list
    strand: Strand
    kind: str        # as printed: fiber or plastic
    cut_at: float | None = None   # arc length (mm) along this strand where the cut goes
    joins_previous: bool = False  # continues the previous layer's last strand (Z step, no travel)
    prev: _Item | None = None     # the item it continues, when joins_previous


def _plan(layers: Sequence[LayerToolpath], process: Process, stats: GcodeStats) -> list[list[_Item]]:
    """Per layer, the strands to print: kind as printed, cut position, and layer-change joins."""
    fib = process.fiber
    per_layer: list[list[_Item]] = [[] for _ in layers]
    threshold = fib.shortest_strand
    runs: list[list[_Item]] = []
    joins: list[list[float]] = []  # XY join lengths between consecutive items of a run
    open_run = False
    for li, layer in enumerate(layers):
        was_open, open_run = open_run, False
        for si, s in enumerate(layer.strands):
            if len(s.points) < 2 or s.length <= _EPS:
                stats.dropped += 1
                continue
            kind = FIBER if (s.kind == FIBER and fib.enabled) else PLASTIC
            item = _Item(li, s, kind)
            per_layer[li].append(item)
            if kind == PLASTIC:
                continue
            # the feasibility check below made strands[0] of this layer the continuation target
            if was_open and si == 0:
                item.joins_previous = True
                item.prev = runs[-1][-1]
                joins[-1].append(float(np.linalg.norm(s.start - runs[-1][-1].strand.end)))
                runs[-1].append(item)
            else:
                runs.append([item])
                joins.append([])
            if s.continues_to_next_layer:
                ok = (fib.enabled and process.machine.allow_layer_continuation and si == len(layer.strands) - 1
                      and li + 1 < len(layers))
                if ok:
                    nxt = next((t for t in layers[li + 1].strands if len(t.points) >= 2 and t.length > _EPS), None)
                    ok = (nxt is layers[li + 1].strands[0] and nxt.kind == FIBER
                          and float(np.linalg.norm(nxt.start - s.end)) <= 2.0 * fib.min_turning_radius)
                if ok:
                    open_run = True
                else:
                    stats.continuations_refused += 1

    for run, jl in zip(runs, joins):
        lengths = [it.strand.length for it in run]
        total = sum(lengths) + sum(jl)
        if total < threshold and fib.short_strand_policy == "drop":
            for it in run:
                per_layer[it.layer] = [o for o in per_layer[it.layer] if o is not it]
                stats.dropped += 1
                stats.dropped_length += it.strand.length
            continue
        stats.continuations += len(run) - 1
        if total < threshold:
            for it in run:
                it.kind = PLASTIC
                stats.plastic_fallback += 1
            continue
        s_cut = total - fib.dead_length
        start = 0.0
        for k, (it, ln) in enumerate(zip(run, lengths)):
            end = start + ln
            gap = jl[k] if k < len(jl) else 0.0
            # a cut point inside a layer-change join goes to the end of the strand before it
            if s_cut <= end + gap + _EPS or k == len(run) - 1:
                it.cut_at = min(max(s_cut - start, 0.0), ln)
                break
            start = end + gap
    if process.machine.tools:
        _group_by_tool(per_layer, process.machine.tool_order)
    return per_layer


def _group_by_tool(per_layer: list[list[_Item]], order: str) -> None:
    """Reorder each layer's items in place into one run per tool (two-tool machines): plastic then
    fiber, fiber then plastic, or (``alternate``) starting with the kind the previous layer ended with,
    so a layer costs at most one tool change and the layer change none. Within a tool the planner's
    order is kept (so pieces of one gap-fill road stay together). A strand carried in from the layer
    below must stay first and one carried on to the layer above last: they decide the order, and when
    both are fiber and the layer has plastic too, the plastic goes between them (two changes)."""
    last_kind = PLASTIC
    for li, items in enumerate(per_layer):
        groups = {FIBER: [it for it in items if it.kind == FIBER], PLASTIC: [it for it in items if it.kind == PLASTIC]}
        if groups[FIBER] and groups[PLASTIC]:
            nxt = per_layer[li + 1][0] if li + 1 < len(per_layer) and per_layer[li + 1] else None
            need_first = items[0].kind if items[0].joins_previous else None
            need_last = items[-1].kind if (nxt is not None and nxt.joins_previous and nxt.prev is items[-1]) else None
            other = {FIBER: PLASTIC, PLASTIC: FIBER}
            if need_first is not None and need_first == need_last:
                carry = items[-1]
                items[:] = [it for it in groups[need_first] if it is not carry] + groups[other[need_first]] + [carry]
            else:
                if need_first is not None:
                    first = need_first
                elif need_last is not None:
                    first = other[need_last]
                else:
                    first = {"plastic_first": PLASTIC, "fiber_first": FIBER}.get(order, last_kind)
                items[:] = groups[first] + groups[other[first]]
        if items:
            last_kind = items[-1].kind


def printed_kinds(layers: Sequence[LayerToolpath], process: Process) -> list[list[tuple[Strand, str]]]:
    """Per layer, each strand that will be printed with the kind it is printed as (``"fiber"`` or
    ``"plastic"``), by the writer's own rules: fiber runs (strands chained across layers included)
    shorter than max(``fiber.dead_length``, ``fiber.min_strand_length``) mm follow
    ``fiber.short_strand_policy`` (printed plastic, or left out), fiber disabled prints everything as
    plastic. The planner applies it before measuring, so the report counts what the printer lays."""
    return [[(it.strand, it.kind) for it in items] for items in _plan(layers, process, GcodeStats())]


def gcode_type(strand: Strand, kind: str) -> str:
    """The ``;TYPE:`` name of a strand printed as ``kind`` (:data:`GCODE_TYPES`, by the strand's
    ``printed_role``; a fiber strand printed plastic is infill)."""
    if kind == FIBER:
        return GCODE_TYPES["fiber"]
    role = strand.printed_role
    return GCODE_TYPES["infill" if role == FIBER else role]


def _continues_road(it: _Item, nxt: _Item | None) -> bool:
    """The next strand carries on this variable-width plastic road: both print as plastic, at least
    one has its own ``width`` (gap fill cuts a road into pieces of constant width) and the next
    starts where this one ends, so no retraction or travel goes between them."""
    if nxt is None or it.kind != PLASTIC or nxt.kind != PLASTIC:
        return False
    if it.strand.width is None and nxt.strand.width is None:
        return False
    return float(np.linalg.norm(nxt.strand.path()[0] - it.strand.path()[-1])) <= 5e-4
