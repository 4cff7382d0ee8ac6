"""Floors, roofs and plastic infill (issue #20): where a layer is solid plastic, and the parallel-line
serpentines that fill it.

Floors and roofs are found from the neighbouring slices, as PrusaSlicer finds bottom and top surfaces:
the part of layer i's slice not covered by every one of the ``floor_layers`` slices below it is within
that many layers of air below (floor); likewise ``roof_layers`` above (roof). Layers below the first or
above the last are air, so the first ``floor_layers`` and the last ``roof_layers`` layers are solid.

Solid infill is lines ``road_width`` apart at one angle, clipped to the region inset by half a road
(each road lies inside it), joined into serpentines where the turn from one line to the next stays
inside that inset region (plastic has no minimum turning radius). Lengths mm, angles degrees.
"""

from __future__ import annotations

import math

import numpy as np

from cam.strands import PLASTIC, Strand

#: A joining turn may be at most this many road widths long: longer ones run along a slanted edge
#: over the roads they join, and a travel is cheaper than the overlap.
MAX_TURN = 3.0
#: Infill lines shorter than this many road widths are left to the gap fill.
MIN_LINE = 0.25


def solid_masks(slices: list, floor_layers: int, roof_layers: int) -> tuple[list, list]:
    """Per layer, (floor regions, roof regions) of ``slices`` (shapely polygons, bottom first, mm).

    Floor of layer i: its slice less the intersection of the ``floor_layers`` slices below (all of it
    when a layer below is missing or empty); roof likewise with the ``roof_layers`` slices above.
    Returns two lists of geometries (empty Polygons where there is none).
    """
    import shapely
    from shapely.geometry import Polygon

    n = len(slices)

    def uncovered(i: int, others: range):
        if slices[i].is_empty:
            return Polygon()
        cover = [slices[j] if 0 <= j < n else Polygon() for j in others]
        if any(c.is_empty for c in cover):
            return slices[i]
        return slices[i].difference(shapely.intersection_all(cover))

    floors = [uncovered(i, range(i - floor_layers, i)) if floor_layers > 0 else Polygon() for i in range(n)]
    roofs = [uncovered(i, range(i + 1, i + 1 + roof_layers)) if roof_layers > 0 else Polygon() for i in range(n)]
    return floors, roofs


def opened(geom, road_width: float):
    """``geom`` without the parts narrower than one road (a morphological opening by w/2, mitred corners):
    a sliver of floor along a slanted or tessellated side is not worth a solid road."""
    if geom.is_empty:
        return geom
    return geom.buffer(-road_width / 2, join_style="mitre").buffer(road_width / 2, join_style="mitre")


def infill_angle(layer_index: int, base_angle: float) -> float:
    """The solid-infill angle of a layer, degrees: ``base_angle`` on even layers, +90° on odd ones."""
    return (base_angle + 90.0 * (layer_index % 2)) % 180.0


def _rotate(pts: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return pts @ np.array([[c, s], [-s, c]])


def infill_lines(region, road_width: float, angle_deg: float, role: str = "floor", source: str = "") -> list[Strand]:
    """Plastic serpentines of parallel lines ``road_width`` apart at ``angle_deg`` (from +x,
    counter-clockwise) filling ``region`` (shapely, mm): every centre line lies in ``region`` inset by
    ``road_width``/2, so every road lies in ``region``.

    Lines are joined end to end, alternating direction, when the straight turn between them stays inside
    the inset region and is at most :data:`MAX_TURN` road widths long; otherwise a new strand starts.
    """
    import shapely
    import shapely.affinity
    from shapely.ops import substring

    w = road_width
    if region is None or region.is_empty:
        return []
    inner = region.buffer(-w / 2, join_style="mitre")
    if inner.is_empty:
        return []
    a = math.radians(angle_deg)
    # in a frame turned by -angle the lines are horizontal
    turned = shapely.affinity.rotate(inner, -angle_deg, origin=(0, 0))
    x0, y0, x1, y1 = turned.bounds
    n = int(math.floor((y1 - y0) / w + 1e-9)) + 1
    # centre the lines across the region (a line exactly on the inset edge would touch it at points only)
    ys = y0 + 0.5 * ((y1 - y0) - (n - 1) * w) + w * np.arange(n)
    ys = np.clip(ys, y0 + 1e-4, y1 - 1e-4)
    rows: list[list[np.ndarray]] = []
    for y in ys:
        cut = turned.intersection(shapely.LineString([(x0 - 1, y), (x1 + 1, y)]))
        segs = []
        for g in getattr(cut, "geoms", [cut]):
            if g.geom_type == "LineString" and g.length >= MIN_LINE * w:
                p = np.asarray(g.coords)[:, :2]
                segs.append(p[[0, -1]] if p[0, 0] <= p[-1, 0] else p[[-1, 0]])
        rows.append(sorted(segs, key=lambda s: s[0, 0]))
    slack = turned.buffer(1e-3 * w)  # a turn along the inset edge lies on it, not strictly inside
    shapely.prepare(slack)

    rings = [r for poly in getattr(turned, "geoms", [turned]) for r in [poly.exterior, *poly.interiors]]

    def turn(p, q):
        """The turn from line end ``p`` to line end ``q`` (the points between them, maybe none), or None:
        straight when that stays inside the inset region, else along the inset edge both lie on (round a
        hole, a concave corner) when that is at most MAX_TURN road widths long."""
        if slack.contains(shapely.LineString([p, q])):
            return []
        ring = min(rings, key=lambda r: r.distance(shapely.Point(p)) + r.distance(shapely.Point(q)))
        s0, s1, total = ring.project(shapely.Point(p)), ring.project(shapely.Point(q)), ring.length
        ahead = (s1 - s0) % total
        if min(ahead, total - ahead) > MAX_TURN * w:
            return None
        a, b, back = (s0, s1, False) if ahead <= total / 2 else (s1, s0, True)  # walk the ring forward a -> b
        pieces = [(a, b)] if a <= b else [(a, total), (0.0, b)]
        pts = np.vstack([np.asarray(substring(ring, u, v).coords)[:, :2] for u, v in pieces if v > u]
                        or [np.zeros((0, 2))])
        return list(pts[::-1] if back else pts)

    used = [[False] * len(r) for r in rows]

    def grow(k: int, j: int, forward: bool) -> list:
        """The lines a serpentine starting on line (k, j) in direction ``forward`` (+x) joins, with their
        points in printing order (nothing is marked used)."""
        seg = rows[k][j]
        pts, taken = ([seg[0], seg[1]] if forward else [seg[1], seg[0]]), [(k, j)]
        while k + 1 < len(rows):
            end, best = pts[-1], None
            for jj, nxt in enumerate(rows[k + 1]):
                if used[k + 1][jj]:
                    continue
                near = nxt[1] if forward else nxt[0]  # turning back: enter at the same side
                d = float(np.hypot(*(near - end)))
                if d <= MAX_TURN * w and (best is None or d < best[0]):
                    via = turn(end, near)
                    if via is not None:
                        best = (d, jj, via)
            if best is None:
                break
            k, nxt = k + 1, rows[k + 1][best[1]]
            pts += best[2] + ([nxt[1], nxt[0]] if forward else [nxt[0], nxt[1]])
            taken.append((k, best[1]))
            forward = not forward
        return taken, pts

    chains: list[np.ndarray] = []
    for k0, row in enumerate(rows):
        for j0 in range(len(row)):
            if used[k0][j0]:
                continue
            # start in the direction that joins more lines (beside a hole one direction ends at the hole)
            taken, pts = max((grow(k0, j0, True), grow(k0, j0, False)), key=lambda t: len(t[0]))
            for k, j in taken:
                used[k][j] = True
            pts = np.array(pts)
            keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]  # a turn's ends are line ends
            chains.append(pts[keep])
    out = []
    for c in chains:
        xy = _rotate(c, a)  # back to the part's frame
        out.append(Strand(xy, kind=PLASTIC, source=source or f"{role} {angle_deg:g}°", role=role))
    return out
