"""What a plan run produces: the per-layer results (:class:`LayerPlan`), the whole plan (:class:`Plan`) and its
JSON report, with the fallbacks' reasons, summary and grouped warning lines.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from cam.pipeline.options import Inputs, PlanOptions
from cam.strands import Strand
from geometry.slicing import Layer


@dataclass
class LayerPlan:
    """One layer's result: ordered strands (empty until a planner ran), metrics, timings (s).

    ``strands`` is everything the layer prints, in order; ``gap_fill`` the plastic gap-fill roads
    among them (:func:`run_gap_fill`), ``walls`` the plastic structure :mod:`cam.regions` adds (walls,
    floors, roofs, infill outside the fiber regions), the rest being the planner's roads; ``fiber_region``
    where the planner laid them (None: the whole slice). ``fallbacks``: what of the
    layer fell back and why (spline planner, :class:`_Fallback` and :func:`record_plastic_regions`), one
    dict per event with ``reason`` (a :data:`FALLBACK_REASONS` key), ``message``, ``area_mm2`` and
    ``bbox_mm`` of the place concerned.
    """

    layer: Layer
    strands: list[Strand] = field(default_factory=list)
    gap_fill: list[Strand] = field(default_factory=list)
    walls: list[Strand] = field(default_factory=list)
    fiber_region: object = None
    metrics: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    reused_from: int | None = None
    fallbacks: list[dict] = field(default_factory=list)
    #: (the roads the gap fill was given, their footprint, mm², the road width it was built at, mm): measure
    #: reuses it when it measures those roads, in that order, at that width
    laid_footprint: tuple | None = None
    #: mm, Hausdorff distance between this layer's fiber region and the region its plan was laid in
    #: (``Plan.same_as``'s group's common region; 0 when it plans its own slice)
    plan_distance: float = 0.0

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
        same_as: for each layer, the layer whose plan it prints: the first layer with an identical slice,
            or with ``process.slice_tolerance`` > 0 the first of its group of near-identical slices
            (:func:`cam.regions.split_layers`). Seeding, fitting and ordering run once per value.
        slice_as: for each layer, the first layer with an identical slice (and fiber region): what
            follows the layer's own outline (gap fill, metrics, the viewer's outlines) is shared by
            these. None: ``same_as``.
        stages_run: names of the stages that ran.
        timings: seconds per stage, summed over layers.
        warnings: problems with the result the user must know about.
        totals: whole-part metrics (see :func:`cam.metrics.total_metrics`).
        continuation: layer changes printed without a cut, and cuts per layer
            and in all (spline planner).
        alternation: with ``--alternate auto``, the pattern chosen, every configuration's score and
            why (:func:`cam.alternation_auto.choose`); empty for an explicit pattern.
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
    alternation: dict = field(default_factory=dict)
    slice_as: list[int] | None = None

    def __post_init__(self) -> None:
        if self.slice_as is None:
            self.slice_as = list(self.same_as)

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
                lp.layer.summary() | {"same_slice_as": s, "plan_source": {"layer": p, "distance_mm": round(
                    lp.plan_distance, 4)}, "reused_from": lp.reused_from} | lp.metrics
                | ({"planner": lp.info} if lp.info else {})
                | {"fallbacks": [dict(e) for e in lp.fallbacks]}
                | {"timings_s": {k: round(v, 3) for k, v in sorted(lp.timings.items())}}
                for lp, s, p in zip(self.layers, self.slice_as, self.same_as)
            ],
            "totals": {
                "layers": len(self.layers),
                "distinct_slices": len(set(self.slice_as)),
                "planned_slices": len(set(self.same_as)),
                "plan_distance_max_mm": round(max((lp.plan_distance for lp in self.layers), default=0.0), 4),
                "dropped_slivers": sum(lp.layer.dropped_slivers for lp in self.layers),
            } | self.totals,
            "continuation": dict(self.continuation),
        } | ({"alternation": dict(self.alternation)} if self.alternation else {}) | {
            "fallbacks": fallback_summary(self),
            "stages_run": list(self.stages_run),
            "timings_s": {k: round(v, 3) for k, v in self.timings.items()},
            "warnings": list(self.warnings),
        }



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
