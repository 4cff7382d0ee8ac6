"""A layer's print-job structure: plastic walls around the slice, the region the planner lays fiber in,
and which layers get fiber (issue #20).

Per slice (lengths mm, areas mm², w = ``process.road_width``):

* **walls** — ``process.walls`` closed plastic rings at (k + ½)·w inside the slice's outline and
  around its holes (k = 0 is the outer wall, role ``external_perimeter``; the others ``perimeter``).
  Each ring is the boundary of the slice buffered by −(k + ½)·w with round joins, so neighbouring
  rings are w apart and every ring's road lies inside the slice.
* **fiber region** — the slice buffered by −walls·w: the planner seeds, fits and orders in it.
  With ``fiber.walls = true`` the fiber replaces the inner walls: only the outer wall is printed and
  the fiber region is the slice inset by one w, so contour-parallel fiber runs beside the outer wall.

* **floors and roofs** — ``process.floor_layers`` / ``roof_layers``: the part of the inset slice within
  that many layers of air below / above prints solid plastic infill (:mod:`cam.solid`, roles ``floor``
  / ``roof``; roof wins where both are), and is taken out of the fiber region.
* **fiber regions** — ``--fiber-region`` / ``--no-fiber-region`` volumes (``Inputs.fiber_regions``,
  ``no_fiber_regions``): at each layer the fiber region is cut to the first's sections and cleared of
  the second's; what they take out of it prints plastic infill lines (role ``infill``).

``fiber.layers`` selects the layers that print fiber (:func:`parse_fiber_layers`); the others print
the same planner's roads, along the field, in plastic (role ``infill``).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field

from cam.strands import PLASTIC, Strand
from geometry.errors import InputError

#: Fiber-region pieces smaller than this many w² are left to the gap fill (no road fits them).
MIN_REGION_AREA = 1.0
_RANGE = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")
_EVERY = re.compile(r"^\s*every\s+(\d+)\s*$", re.IGNORECASE)


def parse_fiber_layers(spec: str, path: str | os.PathLike | None = None):
    """``fiber.layers`` as a rule: None (``"all"``), ``("every", K)``, or a sorted tuple of 1-based
    inclusive ``(first, last)`` ranges.

    Raises:
        InputError: a malformed list (one line naming ``path``).
    """
    text = spec.strip()
    if text.lower() == "all":
        return None
    m = _EVERY.match(text)
    if m:
        k = int(m.group(1))
        if k < 1:
            raise InputError(path, f"fiber.layers: 'every K' needs K >= 1, not {k}")
        return ("every", k)
    ranges = []
    for part in text.split(","):
        m = _RANGE.match(part)
        if not m:
            raise InputError(path, f"fiber.layers must be all, 'every K' or 1-based ranges like \"3-20,30-40\", "
                                   f"not {spec!r}")
        a, b = int(m.group(1)), int(m.group(2) or m.group(1))
        if a < 1 or b < a:
            raise InputError(path, f"fiber.layers: range {part.strip()!r} must have 1 <= first <= last")
        ranges.append((a, b))
    return tuple(sorted(ranges))


def fiber_layer_mask(spec: str, n: int) -> list[bool]:
    """For each of ``n`` layers (0-based index i = layer i + 1), whether ``fiber.layers`` gives it fiber."""
    rule = parse_fiber_layers(spec)
    if rule is None:
        return [True] * n
    if rule[0] == "every":
        return [i % rule[1] == 0 for i in range(n)]
    return [any(a <= i + 1 <= b for a, b in rule) for i in range(n)]


@dataclass
class LayerRegions:
    """One slice split for printing.

    Attributes:
        walls: the plastic wall rings, printing order (inner first, the outer wall last, as
            PrusaSlicer prints perimeters by default).
        fiber_region: where the planner lays its roads (Polygon/MultiPolygon, maybe empty).
        fiber_area: its area, mm² (the denominator of the fiber share).
        solid: the floors', roofs' and plastic infill's serpentines (:func:`cam.solid.infill_lines`),
            printed after the walls.
        floor_area, roof_area, plastic_area: mm² of the floor, the roof, and the inset slice kept from fiber
            by the fiber-region volumes.
    """

    walls: list[Strand] = field(default_factory=list)
    fiber_region: object = None
    fiber_area: float = 0.0
    solid: list[Strand] = field(default_factory=list)
    floor_area: float = 0.0
    roof_area: float = 0.0
    plastic_area: float = 0.0


def _rings(geom) -> list:
    """Exterior and interior rings of every polygon of ``geom``, as (M, 2) arrays without the repeated end."""
    import numpy as np

    from geometry.slicing import iter_polygons

    out = []
    for poly in iter_polygons(geom):
        for ring in [poly.exterior, *poly.interiors]:
            pts = np.asarray(ring.coords)[:-1, :2]
            if len(pts) >= 3:
                out.append(pts)
    return out


def wall_strands(polygon, walls: int, road_width: float) -> list[Strand]:
    """``walls`` closed plastic rings at (k + ½)·``road_width`` inside ``polygon`` (mm), inner first.

    A ring that does not fit (the slice is narrower than 2(k + ½)·w there) is left out; the gap fill
    prints what stays.
    """
    out: list[list[Strand]] = []
    for k in range(walls):
        inset = polygon.buffer(-(k + 0.5) * road_width)
        if inset.is_empty:
            break
        role = "external_perimeter" if k == 0 else "perimeter"
        out.append([Strand(p, kind=PLASTIC, closed=True, source=f"wall {k + 1}", role=role) for p in _rings(inset)])
    return [s for ring in reversed(out) for s in ring]


def layer_regions(polygon, walls: int, road_width: float, fiber_walls: bool = False) -> LayerRegions:
    """Split one slice (mm) into its wall rings and the region the planner lays fiber in.

    ``fiber_walls``: the fiber replaces the inner walls (``fiber.walls``): at most the outer wall is
    printed and the fiber region is the slice inset by one road width.
    """
    if polygon.is_empty or walls <= 0:
        return LayerRegions([], polygon, float(polygon.area))
    printed = 1 if fiber_walls else walls
    region = _kept(polygon.buffer(-printed * road_width), road_width)
    return LayerRegions(wall_strands(polygon, printed, road_width), region, float(region.area))


def _kept(geom, road_width: float):
    """``geom`` without the pieces smaller than :data:`MIN_REGION_AREA` w² (left to the gap fill)."""
    from shapely.geometry import MultiPolygon, Polygon

    from geometry.slicing import iter_polygons

    keep = [p for p in iter_polygons(geom) if p.area >= MIN_REGION_AREA * road_width ** 2]
    if not keep:
        return Polygon()  # as an empty slice is: the planners skip it
    return keep[0] if len(keep) == 1 else MultiPolygon(keep)


def solid_regions(base: LayerRegions, floor, roof, keep, drop, road_width: float, angle: float) -> LayerRegions:
    """``base`` (a slice's walls and inset region) with this layer's floor and roof (the slice's parts near
    air, :func:`cam.solid.solid_masks`) and fiber-region volumes' sections (``keep``: fiber only inside,
    None: anywhere; ``drop``: never inside, None: nowhere) taken out of its fiber region and printed
    plastic: solid infill at ``angle`` degrees.

    Floors and roofs narrower than a road are left in the fiber region (:func:`cam.solid.opened`), and what
    they leave of it narrower than a road is left to the gap fill.
    """
    from shapely.geometry import Polygon

    from cam.solid import infill_lines, opened

    inner = base.fiber_region
    if inner is None or inner.is_empty or (floor.is_empty and roof.is_empty and keep is None and drop is None):
        return base
    w = road_width
    roof_r = opened(roof.intersection(inner), w) if not roof.is_empty else Polygon()
    floor_r = opened(floor.intersection(inner).difference(roof_r), w) if not floor.is_empty else Polygon()
    rest = inner
    if not (roof_r.is_empty and floor_r.is_empty):
        # what the solid leaves narrower than a road is no place for fiber either: the gap fill prints it
        rest = opened(inner.difference(roof_r).difference(floor_r), w)
    fiber = rest if keep is None else rest.intersection(keep)
    if drop is not None:
        fiber = fiber.difference(drop)
    fiber = _kept(fiber, w)
    plastic = rest.difference(fiber) if (keep is not None or drop is not None) else Polygon()
    solid = (infill_lines(roof_r, w, angle, "roof") + infill_lines(floor_r, w, angle, "floor")
             + infill_lines(plastic, w, angle, "infill", source=f"plastic region {angle:g}°"))
    return LayerRegions(list(base.walls), fiber, float(fiber.area), solid, float(floor_r.area), float(roof_r.area),
                        float(plastic.area))


def fiber_masks(plan) -> list[tuple]:
    """Per layer of ``plan``, (keep, drop): the union of the fiber-region volumes' sections at its z (None
    without such volumes) and of the no-fiber-region volumes' (likewise), mm."""
    import numpy as np
    import shapely

    from geometry.slicing import sections_at

    inputs = plan.inputs
    z0 = float(inputs.part.bounds[0, 2])  # layer z is above the part's lowest point; the volumes are in its frame
    zs = z0 + np.array([lp.layer.z for lp in plan.layers])

    def union(parts):
        if not parts:
            return [None] * len(zs)
        per = [sections_at(p, zs) for p in parts]
        return [shapely.union_all([s[i] for s in per]) for i in range(len(zs))]

    return list(zip(union(getattr(inputs, "fiber_regions", ())), union(getattr(inputs, "no_fiber_regions", ()))))


def split_layers(plan, process, on_layer=None) -> list:
    """Before planning: give each layer of ``plan`` (a :class:`cam.pipeline.Plan`) its walls, floors, roofs and
    plastic regions, and plan in its fiber region, in place. Each ``LayerPlan.layer`` is replaced by a copy
    whose polygon is the region planned; identical slices share one split, and ``plan.slice_as`` becomes the
    first layer with the same slice *and* fiber region (a floor layer's planner roads are not a middle
    layer's). Consecutive layers whose fiber regions lie within ``process.slice_tolerance`` of their
    intersection (:func:`geometry.slice_groups.group_slices`), with the same topology and role (fiber layer
    or not; no floor, roof or fiber-region volume), plan once in that intersection: ``plan.same_as`` is the
    first layer of each layer's group and ``LayerPlan.plan_distance`` its slice's distance from the region
    planned (mm); ``on_layer(i, source, distance)`` as each layer's group is known (progress). Returns
    (original layer, its LayerRegions) per layer for :func:`finish_layers`."""
    import dataclasses

    import shapely

    from cam.solid import infill_angle, solid_masks
    from geometry.slice_groups import group_slices, topology

    pp = process.process
    w = pp.road_width
    originals = [lp.layer for lp in plan.layers]
    split: dict[int, LayerRegions] = {}
    for first in plan.same_as:
        if first not in split:
            split[first] = layer_regions(originals[first].polygon, pp.walls, w, process.fiber.walls)
    floors, roofs = solid_masks([l.polygon for l in originals], pp.floor_layers, pp.roof_layers)
    masks = fiber_masks(plan)
    mask = fiber_layer_mask(process.fiber.layers, len(plan.layers))
    structured: dict[tuple, LayerRegions] = {}
    firsts: dict[tuple, int] = {}
    regs, same, roles = [], [], []
    for i, (lp, first) in enumerate(zip(plan.layers, plan.same_as)):
        keep, drop = masks[i]
        angle = infill_angle(i, pp.solid_infill_angle)
        key = (first, angle, *(None if g is None else shapely.to_wkb(g) for g in (floors[i], roofs[i], keep, drop)))
        if key not in structured:
            structured[key] = solid_regions(split[first], floors[i], roofs[i], keep, drop, w, angle)
        reg = structured[key]
        # layers share planning and measures when they print the same: the slice, fiber region and solid roads
        printed = (first, angle if reg.solid else None, shapely.to_wkb(reg.fiber_region) if reg.solid or keep is not None
                   or drop is not None else None)
        same.append(firsts.setdefault(printed, i))
        regs.append(reg)
        # a layer with solid roads or a fiber-region volume plans its own region: it shares only with twins
        roles.append((mask[i], topology(originals[i].polygon), None if not (reg.solid or keep is not None
                                                                             or drop is not None) else i))
        lp.walls = list(reg.walls) + list(reg.solid)
    groups = group_slices([r.fiber_region for r in regs], pp.slice_tolerance, same, roles, on_layer=on_layer)
    for lp, source, distance in zip(plan.layers, groups.source, groups.distance):
        # the group's layers plan in their common region, which lies inside each one's fiber region
        lp.layer = dataclasses.replace(lp.layer, polygon=groups.common[source])
        lp.plan_distance = distance
    plan.slice_as, plan.same_as = same, groups.source
    if any(keep is not None for keep, _ in masks) and not any(r.fiber_area > 0 for r in regs):
        plan.warnings.append("the --fiber-region volumes leave no room for fiber in any layer (are they in the "
                             "part's coordinates?): every layer prints plastic")
    return list(zip(originals, regs))


def finish_layers(plan, process, saved: list) -> None:
    """After planning: restore each layer's slice, print the planner's roads plastic on the layers
    ``fiber.layers`` leaves without fiber (role infill, no layer continuation into or out of them), and
    put the walls, floors, roofs and plastic infill in each layer's printing order: first, or right after
    the strand carried on from the layer below (it must stay first)."""
    import dataclasses

    from cam.strands import FIBER

    mask = fiber_layer_mask(process.fiber.layers, len(plan.layers))
    for lp, (layer, reg), fiber in zip(plan.layers, saved, mask):
        lp.layer = layer
        # None where the planner had the whole slice: the fallbacks then judge the slice's regions as before
        lp.fiber_region = reg.fiber_region if (reg.walls or reg.solid or reg.plastic_area) else None
        lp.info["regions"] = {"walls": len(reg.walls), "fiber_region_mm2": round(reg.fiber_area, 3),
                              "floor_mm2": round(reg.floor_area, 3), "roof_mm2": round(reg.roof_area, 3),
                              "plastic_region_mm2": round(reg.plastic_area, 3), "solid_roads": len(reg.solid)}
        if not fiber:
            lp.strands = [dataclasses.replace(s, kind=PLASTIC, role="infill", continues_to_next_layer=False)
                          if s.kind == FIBER else s for s in lp.strands]
        lp.info["fiber_layer"] = fiber
    for i, lp in enumerate(plan.layers):
        if i + 1 < len(plan.layers) and not mask[i + 1] and lp.strands and lp.strands[-1].continues_to_next_layer:
            lp.strands[-1] = dataclasses.replace(lp.strands[-1], continues_to_next_layer=False)
    carried = False
    for lp in plan.layers:
        head = lp.strands[:1] if carried and lp.strands else []
        lp.strands = head + list(lp.walls) + lp.strands[len(head):]
        carried = bool(lp.strands) and lp.strands[-1].continues_to_next_layer
    if plan.continuation:
        plan.continuation["continuations"] = sum(1 for lp in plan.layers[:-1]
                                                 if lp.strands and lp.strands[-1].continues_to_next_layer)


def role_metrics(lp, road_width: float) -> dict:
    """A layer's printed length by role (``length_by_role_mm``, mm, every role of :data:`cam.strands.ROLES`,
    summing to the layer's extruded length), its fiber length (``fiber_mm``) and ``fiber_share`` = fiber
    road length × ``road_width`` / area of the region fiber may occupy (the slice less its walls, floors,
    roofs and what the fiber-region volumes keep from fiber; None when that is empty)."""
    from cam.strands import ROLES

    by_role = dict.fromkeys(ROLES, 0.0)
    for s in lp.strands:
        by_role[s.printed_role] += s.length
    area = (lp.info.get("regions") or {}).get("fiber_region_mm2", lp.layer.polygon.area)
    fiber = by_role["fiber"]
    return {"length_by_role_mm": {k: round(v, 3) for k, v in by_role.items()},
            "fiber_region_mm2": round(float(area), 3),
            "fiber_share": round(fiber * road_width / area, 5) if area > 0 else None}


def role_totals(layers: list[dict], road_width: float) -> dict:
    """Whole-part :func:`role_metrics`: lengths summed, the fiber share over the summed fiber regions."""
    by_role: dict[str, float] = {}
    for d in layers:
        for k, v in (d.get("length_by_role_mm") or {}).items():
            by_role[k] = by_role.get(k, 0.0) + v
    area = sum(d.get("fiber_region_mm2") or 0.0 for d in layers)
    fiber = by_role.get("fiber", 0.0)
    return {"length_by_role_mm": {k: round(v, 3) for k, v in by_role.items()},
            "fiber_share": round(fiber * road_width / area, 5) if area > 0 else None}
