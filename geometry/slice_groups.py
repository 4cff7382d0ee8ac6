"""Near-identical slices: runs of consecutive layers planned once, on their common region (issue 21).

On a drafted or filleted part neighbouring layers differ by far less than a road (0.25 mm layers on a
5° draft move the wall by 0.022 mm), so planning each from scratch buys nothing. :func:`group_slices`
cuts the layers into groups of consecutive slices that lie within a tolerance of the group's *common
region* (the intersection of their slices) and share its topology; the planner then lays one set of
roads in the common region, which lies inside every layer of the group.

The tolerance test is conservative: a slice joins when it and every earlier member lie inside the
common region buffered by the tolerance (the buffer's arcs are inscribed polygons, so it is slightly
smaller than the exact one). As the common region lies inside each member, this bounds the Hausdorff
distance between each member and the common region by the tolerance. Lengths mm, areas mm².
"""

from __future__ import annotations

from dataclasses import dataclass

import shapely
from shapely.geometry import MultiPolygon, Polygon

from geometry.parts import boundary_segments, iter_polygons

#: A member may stick out of the buffered common region by slivers this thin (mm, area / perimeter):
#: the rounding of an intersection whose edges coincide with the buffer's, not geometry.
SLIVER_WIDTH = 1e-6
#: Sampling step of a member's outline for its distance to the common region, mm: smaller reports the
#: distance closer (never more than step/2 short), at more samples.
DISTANCE_STEP = 0.25


@dataclass
class SliceGroups:
    """Which layer's plan each layer prints, and how far its slice is from that plan's region.

    Attributes:
        source: per layer, the first layer of its group (the layer whose plan it prints).
        common: per group (keyed by its first layer), the common region: the intersection of its
            members' slices, mm.
        distance: per layer, the Hausdorff distance between its slice and its group's common region, mm
            (0 for a group of identical slices).
    """

    source: list[int]
    common: dict[int, object]
    distance: list[float]


def topology(geom) -> tuple[int, int]:
    """(regions, holes) of a slice."""
    polys = iter_polygons(geom) if not geom.is_empty else []
    return len(polys), sum(len(p.interiors) for p in polys)


def _polygons_only(geom, sliver_area: float):
    """The polygons of an intersection (its touching edges and points dropped), tiny pieces left out."""
    polys = [p for p in iter_polygons(shapely.make_valid(geom)) if p.area >= sliver_area] if not geom.is_empty else []
    if not polys:
        return Polygon()
    return polys[0] if len(polys) == 1 else MultiPolygon(polys)


def within(member, region, tolerance: float) -> bool:
    """Whether ``member`` lies inside ``region`` buffered by ``tolerance`` mm (up to :data:`SLIVER_WIDTH`)."""
    return _inside(member, region, region.buffer(tolerance))


def _inside(member, region, grown) -> bool:
    """:func:`within`, with ``grown`` the region already buffered (a group tests every member against it)."""
    if member.is_empty:
        return region.is_empty
    out = member.difference(grown)
    return out.is_empty or out.area <= SLIVER_WIDTH * max(1.0, member.length)


def _joined(common, poly, members: list, tolerance: float, sliver_area: float):
    """The group's common region with ``poly`` joined, or None when ``poly`` may not join: another topology,
    or it or an earlier member (``members``) not within ``tolerance`` of the new common region."""
    if topology(poly) != topology(members[0]):
        return None
    region = _polygons_only(common.intersection(poly), sliver_area)
    if topology(region) != topology(poly):
        return None
    grown = region.buffer(tolerance)
    return region if all(_inside(m, region, grown) for m in members + [poly]) else None


def group_slices(slices: list, tolerance: float, same: list[int] | None = None, roles: list | None = None,
                 sliver_area: float = 0.05, on_layer=None) -> SliceGroups:
    """Group consecutive near-identical slices.

    Args:
        slices: per layer, the region planned (shapely Polygon/MultiPolygon, mm), bottom first.
        tolerance: mm; a slice joins the group below when it and every member lie within
            ``tolerance`` of the group's common region grown by it. 0 (or less): only ``same``.
        same: per layer, the first layer with an identical slice (:func:`geometry.slicing.identical_slices`);
            an identical layer prints its twin's plan wherever the twin's group lies. None: every
            layer distinct.
        roles: per layer, a hashable role (a floor, a fiber layer); layers of different roles never
            share a group. None: all alike.
        sliver_area: mm²; pieces of an intersection smaller than this are not regions.
        on_layer: progress, called twice per layer: ``on_layer(i, source, None)`` once layer i's group is
            known, ``on_layer(i, source, distance)`` once its distance is (a machined part's slices can
            take a tenth of a second each, twice).

    Returns:
        :class:`SliceGroups`; with ``tolerance <= 0`` its source is ``same``.
    """
    n = len(slices)
    same = list(range(n)) if same is None else list(same)
    roles = [None] * n if roles is None else list(roles)
    if tolerance <= 0:
        return SliceGroups(same, {i: slices[i] for i in sorted(set(same))}, [0.0] * n)
    source = list(range(n))
    common: dict[int, object] = {}
    members: dict[int, list[int]] = {}
    head = None  # first layer of the group a new slice may join
    for i in range(n):
        poly = slices[i]
        if same[i] != i:  # an identical twin prints what its twin prints
            source[i] = source[same[i]]
        elif head is not None and not poly.is_empty and roles[i] == roles[head] \
                and (region := _joined(common[head], poly, [slices[m] for m in members[head]], tolerance,
                                       sliver_area)) is not None:
            common[head] = region
            members[head].append(i)
            source[i] = head
        else:
            head = None if poly.is_empty else i
            common[i] = poly
            members[i] = [i]
        if on_layer is not None:
            on_layer(i, source[i], None)
    distance = []
    for i in range(n):
        alone = len(members.get(source[i], [source[i]])) == 1  # its own slice, or a twin of a lone slice
        distance.append(0.0 if alone or slices[i].is_empty else outline_distance(slices[i], common[source[i]]))
        if on_layer is not None:
            on_layer(i, source[i], distance[-1])
    return SliceGroups(source, common, distance)


def outline_distance(member, region, step: float = DISTANCE_STEP) -> float:
    """How far ``member`` reaches beyond a ``region`` inside it, mm: the farthest point of the member's
    outline from the region, the outline sampled every ``step`` mm (so at most step/2 short).

    As the region lies inside the member, this one direction is the Hausdorff distance wherever the
    farthest point is on the outline, as it is when the region follows the member's walls and holes; the
    grouping's own test (:func:`within`) bounds it by the tolerance everywhere. Each sample's nearest region
    edge comes from an STR tree: shapely's ``hausdorff_distance`` compares every vertex of one outline with
    every vertex of the other, minutes on a 250-layer machined part.
    """
    if member.is_empty or region.is_empty:
        return 0.0
    pts = shapely.points(shapely.get_coordinates(shapely.segmentize(member.boundary, step)))
    edges = shapely.STRtree(shapely.linestrings(boundary_segments(region)[0]))
    _, d = edges.query_nearest(pts, return_distance=True, all_matches=False)
    return float(d.max()) if len(d) else 0.0


__all__ = ["SliceGroups", "group_slices", "outline_distance", "topology", "within", "SLIVER_WIDTH", "DISTANCE_STEP"]
