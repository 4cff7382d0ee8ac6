"""Concentric rings joined into spirals: the continuous-fiber baseline users already have.

This is what a commercial concentric fiber fill (e.g. Markforged Eiger's) lays: rings parallel to the
region's boundary, one road width apart, printed without a cut by moving over to the next ring once
per turn. It ignores the orientation field, so it is the reference for how few cuts a layer can have,
not for alignment.

Rings. Ring 0 runs ``first_inset × w`` inside the boundary; ring k+1 is ring k's region offset inward
by w. Each ring's region is then *opened* with radius ρ = r_min (eroded and dilated by ρ), which rounds
its convex corners to r_min: nested rings of equal corner radius leave a small void at each corner
(the plastic gap fill prints it). A part of a region too thin to hold a ring with r_min corners (a rib
narrower than about 2 r_min + w) gets none and prints plastic. Concave corners keep the offset's own
radius (its depth below the boundary), as in a plain offset: a ring that turns tighter than r_min
there is cut at that corner (:func:`_split_tight`), since a fiber cannot take it.

Spirals. Every ring's loops are linked to the loop of the ring before them that they run beside
(mean distance ≈ w); each loop continues the chain of its parent, the longest child first, the
others start chains of their own. A chain is printed as one strand: each loop is run round once and,
over the last ``L`` mm before its entry point, the path blends sideways into the next loop
(``(1 − h) p + h q`` with h the quintic smoothstep, p on the loop, q its nearest point on the next
loop). The blend's lateral curvature is at most 10/√3 · w / L², so ``L = lane_change_factor ·
√(10/√3 · w · r_min)`` keeps r_min on a straight stretch; the entry point is put where the outer loop
is straightest. Neighbouring passes stay exactly w apart through the lane change (the incoming and
outgoing blends are offset by w(1 − h) and w h), as in a spiral.

All lengths mm.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import shapely

from cam.strands import FIBER, Strand

__all__ = ["ConcentricOptions", "plan_concentric"]

#: max |h''| of the quintic smoothstep h(t) = 6t⁵ − 15t⁴ + 10t³ (at t = 1/2 ± √3/6).
_SMOOTHSTEP_H2 = 10.0 / math.sqrt(3.0)


@dataclass(frozen=True)
class ConcentricOptions:
    """Settings of :func:`plan_concentric` (factors are multiples of the road width w).

    Attributes:
        min_radius: r_min, mm: convex corners are rounded to it and lane changes keep it; 0 gives plain
            offsets with sharp convex corners (thin regions then keep their rings).
        corner_margin: corners are rounded to r_min × (1 + this): a ring sampled on an arc of exactly
            r_min reads a little tighter (three-point circles on chords) and would be cut there.
        first_inset: ring 0's distance from the boundary × w (0.5: the road's edge on the boundary).
        lane_change_factor: lane change length over the shortest that keeps r_min on a straight stretch;
            longer is gentler on curved stretches but spreads the seam.
        step_factor: sample spacing of the rings × w; finer follows round corners more closely and costs
            linearly more.
        min_length_factor: strands shorter than this × w are dropped (the short-strand rule of the
            writer then decides what carries fiber).
        max_rings: safety cap on rings per slice.
        quad_segs: segments per quarter circle of the offsets' round joins (shapely ``quad_segs``): at 16 a
            3 mm corner's chords read 6 % tighter over the radius metric's 1 mm window, at 64 under 2 %.
        radius_slack: relative shortfall of a turn still counted as keeping r_min (the ordering's 1 %).
    """

    min_radius: float = 3.0
    corner_margin: float = 0.05
    first_inset: float = 0.5
    lane_change_factor: float = 1.3
    step_factor: float = 0.3
    min_length_factor: float = 2.0
    max_rings: int = 2000
    quad_segs: int = 64
    radius_slack: float = 0.01

    def __post_init__(self) -> None:
        if not self.min_radius >= 0:
            raise ValueError(f"min_radius must be >= 0 mm, not {self.min_radius}")
        for name in ("first_inset", "lane_change_factor", "step_factor"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, not {getattr(self, name)}")


def _rings(polygon, w: float, opt: ConcentricOptions) -> list[list[np.ndarray]]:
    """Loops of every ring, outermost first: ``rings[k]`` is a list of closed (M, 2) polylines, each
    with its region on the left (exteriors counter-clockwise, holes clockwise), first point not repeated."""
    rho = opt.min_radius * (1.0 + opt.corner_margin)
    out = []
    region = shapely.buffer(polygon, -opt.first_inset * w, quad_segs=opt.quad_segs)
    for _ in range(opt.max_rings):
        if rho > 0:
            region = shapely.buffer(shapely.buffer(region, -rho, quad_segs=opt.quad_segs), rho,
                                    quad_segs=opt.quad_segs)
        if region.is_empty:
            break
        loops = []
        for poly in shapely.get_parts(region):
            if poly.geom_type != "Polygon" or poly.is_empty:
                continue
            poly = shapely.geometry.polygon.orient(poly, 1.0)
            for ring in [poly.exterior, *poly.interiors]:
                pts = np.asarray(ring.coords)[:-1]
                if len(pts) >= 3:
                    loops.append(pts)
        if not loops:
            break
        out.append(loops)
        region = shapely.buffer(region, -w, quad_segs=opt.quad_segs)
    return out


def _resample(loop: np.ndarray, step: float) -> np.ndarray:
    """A closed loop at (about) uniform arc-length spacing ``step``, first point not repeated."""
    ring = shapely.LinearRing(loop)
    n = max(int(math.ceil(ring.length / step)), 8)
    return shapely.get_coordinates(shapely.line_interpolate_point(ring, np.arange(n) * (ring.length / n)))


def _curvature(loop: np.ndarray) -> np.ndarray:
    """Unsigned curvature (1/mm) at every vertex of a closed, evenly sampled loop: the radius metric's
    three-point circle through each vertex and its neighbours."""
    from cam.metrics.radii import _circum_radius

    with np.errstate(divide="ignore"):
        return 1.0 / _circum_radius(np.roll(loop, 1, axis=0), loop, np.roll(loop, -1, axis=0))


def _straightest(loop: np.ndarray, r_min: float) -> int:
    """Index at the middle of the loop's longest run of vertices flatter than 4 r_min (or, with none,
    of its flattest vertex): a lane change centred there turns least. Inner rings run beside the outer
    one, so their runs share that middle and the lane changes that follow stay on the straight too."""
    kap = _curvature(loop)
    flat = kap < 1.0 / (4.0 * max(r_min, 1e-9))
    if flat.all() or not flat.any():
        return int(np.argmin(kap))
    # Longest circular run of flat vertices: unroll from a non-flat vertex so no run wraps.
    shift = int(np.flatnonzero(~flat)[0])
    f = np.roll(flat, -shift).astype(np.int8)
    edges = np.diff(np.r_[0, f, 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    i = int(np.argmax(ends - starts))
    return (shift + (starts[i] + ends[i]) // 2) % len(loop)


def _chains(rings: list[list[np.ndarray]], w: float) -> list[list[np.ndarray]]:
    """Loops linked ring to ring into chains (module doc); each chain is printed as one spiral."""
    lines = [[shapely.LinearRing(lp) for lp in loops] for loops in rings]
    tail: dict[tuple[int, int], int] = {}  # (ring, loop) that ends a chain -> chain index
    chains: list[list[tuple[int, int]]] = []
    for k, loops in enumerate(rings):
        children: dict[int, list[int]] = {}
        for j, lp in enumerate(loops):
            parent = None
            if k > 0:
                probe = shapely.points(lp[:: max(1, len(lp) // 32)])
                best = math.inf
                for i, line in enumerate(lines[k - 1]):
                    d = float(np.mean(shapely.distance(probe, line)))
                    if d < best:
                        parent, best = i, d
                if best > 1.5 * w:
                    parent = None
            if parent is not None:
                children.setdefault(parent, []).append(j)
            else:
                tail[(k, j)] = len(chains)
                chains.append([(k, j)])
        for parent, kids in sorted(children.items()):
            kids.sort(key=lambda j: -lines[k][j].length)
            owner = tail.pop((k - 1, parent), None)
            for n, j in enumerate(kids):
                if n == 0 and owner is not None:
                    chains[owner].append((k, j))
                    tail[(k, j)] = owner
                else:
                    tail[(k, j)] = len(chains)
                    chains.append([(k, j)])
    return [[rings[k][j] for k, j in chain] for chain in chains]


def _spiral(chain: list[np.ndarray], w: float, opt: ConcentricOptions, step: float) -> list[np.ndarray]:
    """The polylines that print one chain: one spiral, or several where a lane change cannot keep r_min."""
    loops = [_resample(lp, step) for lp in chain]
    r_min = opt.min_radius
    lane = opt.lane_change_factor * math.sqrt(_SMOOTHSTEP_H2 * w * max(r_min, w))
    n_lane = max(int(round(lane / step)), 2)
    first = loops[0]
    start = (_straightest(first, r_min) + n_lane // 2) % len(first)
    pieces, current = [], []
    loop, entry = first, start
    for nxt in loops[1:] + [None]:
        m = len(loop)
        order = (entry + np.arange(m)) % m
        if nxt is None or m <= 2 * n_lane:
            current.append(loop[order])
            if nxt is not None:  # too short to blend out of: the chain is cut here
                pieces.append(np.vstack(current))
                current, loop, entry = [], nxt, 0
                continue
            break
        body, tail = loop[order[:m - n_lane]], loop[order[m - n_lane:]]
        t = (np.arange(1, n_lane + 1) / n_lane)[:, None]
        h = t ** 3 * (10.0 - 15.0 * t + 6.0 * t * t)
        ring = shapely.LinearRing(nxt)
        foot = shapely.get_coordinates(shapely.line_interpolate_point(
            ring, shapely.line_locate_point(ring, shapely.points(tail))))
        blend = (1.0 - h) * tail + h * foot
        current.append(body)
        current.append(blend)
        # Enter the next loop at the blend's end; run it from there in its own direction.
        entry = int(np.argmin(np.linalg.norm(nxt - blend[-1], axis=1)))
        loop = nxt
        if np.allclose(loop[entry], blend[-1], atol=1e-9):
            entry = (entry + 1) % len(loop)
    if current:
        pieces.append(np.vstack(current))
    return pieces


def _split_tight(path: np.ndarray, r_min: float, slack: float, min_length: float) -> list[np.ndarray]:
    """Pieces of ``path`` that keep r_min: the fiber is cut round every vertex that turns tighter.

    The vertices within the radius metric's half window of a tight one go too (an end's neighbours
    are read against the end point, so a piece cut at the tight vertex alone can read tight again),
    and every piece is measured again until none turns tighter (a few rounds at most)."""
    from cam.metrics import RADIUS_WINDOW, turning_radii

    if r_min <= 0:
        return [path]
    todo, out = [path], []
    for _ in range(8):
        nxt = []
        for piece in todo:
            keep = np.r_[True, np.any(np.diff(piece, axis=0) != 0, axis=1)]
            piece = piece[keep]
            if len(piece) < 2 or np.linalg.norm(np.diff(piece, axis=0), axis=1).sum() < min_length:
                continue
            radii = turning_radii(piece, closed=False)
            bad = radii < r_min * (1.0 - slack)
            if not bad.any():
                out.append(piece)
                continue
            s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(piece, axis=0), axis=1))]
            near = np.zeros(len(piece), dtype=bool)
            for b in s[bad]:
                near |= np.abs(s - b) <= 0.5 * RADIUS_WINDOW
            edges = np.diff(np.r_[0, (~near).astype(np.int8), 0])
            nxt += [piece[a:b] for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))]
        todo = nxt
        if not todo:
            break
    return out


def plan_concentric(polygon, field, road_width: float, options: ConcentricOptions | None = None, *,
                    timings: dict | None = None) -> list[Strand]:
    """Concentric rings joined into spirals (module doc), as fiber strands.

    Args:
        polygon: the slice, shapely Polygon/MultiPolygon (holes allowed), mm.
        field: unused (concentric fiber follows the boundary); accepted for the planners' interface.
        road_width: w, mm: ring spacing.
        options: see :class:`ConcentricOptions`.
        timings: if given, receives ``rings`` and ``spirals`` durations in seconds.

    Returns:
        Open strands (kind fiber, ``source="concentric"``), one per chain of rings unless a turn
        tighter than r_min cut it, each at least ``min_length_factor × w`` long. Deterministic.
    """
    del field
    if not road_width > 0:
        raise ValueError(f"road width must be > 0 mm, not {road_width}")
    opt = options or ConcentricOptions()
    t0 = time.perf_counter()
    rings = _rings(polygon, road_width, opt)
    t1 = time.perf_counter()
    step = opt.step_factor * road_width
    min_length = opt.min_length_factor * road_width
    strands = [Strand(part, kind=FIBER, source="concentric")
               for chain in _chains(rings, road_width)
               for piece in _spiral(chain, road_width, opt, step)
               for part in _split_tight(piece, opt.min_radius, opt.radius_slack, min_length)]
    if timings is not None:
        timings["rings"] = t1 - t0
        timings["spirals"] = time.perf_counter() - t1
    return strands
