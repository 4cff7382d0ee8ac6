"""G-code from ordered strands: a small, deterministic builder.

Conventions (all lengths mm, speeds mm/s in parameters, F in mm/min in the output):

- Coordinates: strands are in the part's XY; the placement (:func:`placement`: the toolpath centred
  on the bed, or ``machine.placement_offset``) is added here and only here. G-code Z is the *top* of each layer, ``z_top = layer.z + layer.height / 2`` (``layer.z`` is
  mid-layer from the part's lowest point, so for contiguous layers ``z_top`` is the cumulative sum
  of layer heights), plus the offset's Z.
- E: a road of width w and the layer's height h has cross-section A (rectangle w·h or stadium
  (w − h)·h + π h²/4, ``process.cross_section``); w is the strand's own ``width`` when set
  (variable-width plastic gap fill) and ``process.road_width`` otherwise. A stadium needs w ≥ h: a
  strand narrower than the layer height is extruded as an ellipse π·w·h/4, which meets the stadium
  at w = h, so E never grows as a road narrows (:func:`strand_road_area`). A move of XY length L extrudes
  ``A · L / (π d²/4) · extrusion_multiplier`` mm of filament. Absolute E (M82, ``G92 E0`` at each
  layer) or relative E (M83); the writer emits exactly one of M82/M83 and templates may not.
  Retraction is ``G1 E-r`` / ``G1 E+r`` around travels, so in absolute mode the E register only
  goes back by a retraction that the next unretract restores.
- Fiber cut: for each fiber run (a strand, or strands chained across layers by
  ``continues_to_next_layer``) of length L the cut sequence is emitted at arc length
  L − ``fiber.dead_length`` (the path is split exactly there), so the fiber, cut ``dead_length``
  upstream of the nozzle, ends where the run ends. Runs shorter than
  max(dead_length, min_strand_length) follow ``fiber.short_strand_policy``.
- Paths: G1 polylines decimated so no dropped point is farther than ``chord_tolerance`` from the
  emitted path, or with ``process.arcs`` circular arcs (G2/G3 with I J) fitted to runs of points
  within the tolerance.
- Travels: retract, lift, G0 XY, lower, unretract. Between consecutive pieces of one variable-width
  plastic road (the next plastic strand, one of the two with its own ``width``, starts where this
  one ends) there is no retraction and no travel. Comments ``;LAYER_CHANGE``, ``;LAYER:n``,
  ``;Z:z``, ``;HEIGHT:h``, ``;TYPE:<role>``, ``;WIDTH:w`` (the strand's road width) for
  PrusaSlicer/Cura viewers; the role names are PrusaSlicer's (:data:`GCODE_TYPES`), so its viewer
  colours and filters them; Cura shows every road whatever the name.
- Formatting is fixed (X Y Z I J 3 decimals, E 5 decimals, F integer), so identical inputs give
  identical bytes.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import shapely

from cam.process import Process, road_area
from cam.strands import FIBER, PLASTIC, Strand
from geometry.errors import InputError

# Arcs flatter than this are emitted as G1: firmware arc code loses precision on huge radii.
MAX_ARC_RADIUS = 500.0  # mm
# Arcs sweeping more than this are split, keeping G2/G3 far from the full-circle ambiguity.
MAX_ARC_SWEEP = 1.5 * math.pi  # rad
_EPS = 1e-9
# Output rounding (3 decimals) moves a vertex by up to 0.0007 mm and an arc, through its rounded start
# and I J, by up to 0.0015 mm: the fits keep that much of chord_tolerance in reserve, so the path as
# printed stays within chord_tolerance of the plan.
LINE_ROUNDING = 0.0008  # mm
ARC_ROUNDING = 0.0015   # mm
_FLAVOR_NAMES = {"marlin": "Marlin", "klipper": "Klipper", "reprap": "RepRapFirmware"}
#: ``;TYPE:`` name per printed role, from PrusaSlicer's role vocabulary (its G-code viewer drops names it
#: does not know, Cura's shows any): fiber roads fill the slice solid, plastic roads printed in the
#: planner's place (short fiber strands, fiber off, layers without fiber) are infill, gap fill is gap fill;
#: walls are perimeters and plastic floors/roofs bottom/top solid infill, so fiber keeps "Solid infill"
#: to itself (a custom name such as "Fiber" would vanish from PrusaSlicer's viewer). Keyed by
#: ``Strand.printed_role``; "plastic" is the old key of infill, kept for callers that used it.
GCODE_TYPES = {"fiber": "Solid infill", "plastic": "Internal infill", "infill": "Internal infill",
               "gap_fill": "Gap fill", "external_perimeter": "External perimeter", "perimeter": "Perimeter",
               "floor": "Bottom solid infill", "roof": "Top solid infill"}


@dataclass
class LayerToolpath:
    """One layer's ordered strands.

    Attributes:
        index: layer number (0 = first layer, printed at ``first_layer_speed``).
        z: mid-layer height in mm from the part's lowest point (as in ``geometry.slicing.Layer``).
        height: layer thickness in mm.
        strands: strands in printing order (part XY, mm).
    """

    index: int
    z: float
    height: float
    strands: list[Strand] = field(default_factory=list)

    @property
    def z_top(self) -> float:
        """Top of the layer in mm from the part's lowest point: the nozzle height while printing it."""
        return self.z + self.height / 2.0

    @classmethod
    def from_layer(cls, layer: Any, strands: Sequence[Strand]) -> LayerToolpath:
        """From a ``geometry.slicing.Layer`` (index, z mid-layer mm, height mm) and its strands."""
        return cls(int(layer.index), float(layer.z), float(layer.height), list(strands))


@dataclass
class LayerStats:
    """What one layer's G-code contains (lengths mm, E mm of filament)."""

    index: int
    z_top: float
    strands: int = 0
    cuts: int = 0
    extruded_length: float = 0.0
    travel_length: float = 0.0
    e: float = 0.0


@dataclass
class GcodeStats:
    """Accounting of a written program (lengths mm, volume mm³, E mm of filament).

    ``strands`` counts printed strands (a run chained across layers counts once per layer),
    ``cuts`` the cut sequences emitted, ``plastic_fallback`` short fiber strands printed without
    fiber, ``dropped`` strands not printed (short under the ``drop`` policy, or empty),
    ``continuations`` layer changes made while extruding, ``continuations_refused`` requests that
    were printed with a cut instead (machine disallows, no fiber strand to join, or the join longer
    than 2·r_min). ``extruded_length`` includes continuation joins; ``e_total`` excludes
    retract/unretract pairs (they cancel).
    """

    layers: int = 0
    strands: int = 0
    fiber_strands: int = 0
    plastic_strands: int = 0
    cuts: int = 0
    plastic_fallback: int = 0
    dropped: int = 0
    dropped_length: float = 0.0
    continuations: int = 0
    continuations_refused: int = 0
    tool_changes: int = 0
    extruded_length: float = 0.0
    travel_length: float = 0.0
    road_volume: float = 0.0
    e_total: float = 0.0
    per_layer: list[LayerStats] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class GcodeProgram:
    """The G-code text and its accounting."""

    text: str
    stats: GcodeStats


# ---------------------------------------------------------------------------------------------
# polyline helpers


def cumulative_length(points: np.ndarray) -> np.ndarray:
    """(M,) arc length in mm at each vertex of an (M, 2) polyline, starting at 0."""
    pts = np.asarray(points, dtype=float)
    if len(pts) < 2:
        return np.zeros(len(pts))
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])


def split_polyline(points: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Split an (M, 2) polyline at arc length ``s`` mm; both halves contain the split point."""
    pts = np.asarray(points, dtype=float)
    cum = cumulative_length(pts)
    s = min(max(float(s), 0.0), float(cum[-1]))
    k = int(np.searchsorted(cum, s, side="right")) - 1
    k = min(max(k, 0), len(pts) - 2)
    seg = cum[k + 1] - cum[k]
    t = 0.0 if seg <= 0 else (s - cum[k]) / seg
    q = pts[k] + t * (pts[k + 1] - pts[k])
    before = np.vstack([pts[: k + 1], q[None]])
    after = np.vstack([q[None], pts[k + 1:]])
    # drop the duplicate when the split lands on a vertex
    if np.allclose(before[-2], q, atol=1e-12, rtol=0):
        before = before[:-1] if len(before) > 2 else before
        before[-1] = q
    if len(after) > 2 and np.allclose(after[1], q, atol=1e-12, rtol=0):
        after = after[1:]
    return before, after


def simplify_polyline(points: np.ndarray, tol: float) -> np.ndarray:
    """Drop vertices whose removal keeps every dropped vertex within ``tol`` mm of the result.

    Douglas–Peucker (GEOS), so straight runs collapse to their ends while curved runs keep
    vertices in proportion to curvature. End points are kept exactly.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) <= 2:
        return pts
    out = np.asarray(shapely.simplify(shapely.LineString(pts), tol, preserve_topology=False).coords)
    if len(out) < 2:  # a closed path collapsed onto its start: keep its farthest point
        far = int(np.argmax(np.linalg.norm(pts - pts[0], axis=1)))
        out = np.vstack([pts[0], pts[far], pts[-1]])
    out[0], out[-1] = pts[0], pts[-1]
    return out


def polyline_from_curve(curve: Callable[[np.ndarray], np.ndarray], t0: float = 0.0, t1: float = 1.0,
                        tol: float = 0.01, n0: int = 16, max_points: int = 200_000) -> np.ndarray:
    """Sample a parametric curve into a polyline with chord error ≤ ``tol`` mm, adaptive to curvature.

    ``curve(t)`` maps an (N,) parameter array to (N, 2) points in mm. Segments whose points at
    1/4, 1/2 and 3/4 of their parameter span lie farther than ``tol`` from the chord are halved
    until none do (probing three points, not one, catches S-shaped segments).
    """
    t = np.linspace(t0, t1, n0 + 1)
    probes = np.array([0.25, 0.5, 0.75])
    while True:
        p = np.asarray(curve(t), dtype=float)
        a, b = p[:-1], p[1:]
        tm = t[:-1, None] + probes[None, :] * np.diff(t)[:, None]
        pm = np.asarray(curve(tm.ravel()), dtype=float).reshape(len(a), len(probes), 2)
        dev = _point_segment_distance(pm, a[:, None, :], b[:, None, :]).max(axis=1)
        bad = dev > tol
        if not bad.any() or len(t) >= max_points:
            return p
        t = np.sort(np.concatenate([t, 0.5 * (t[:-1] + t[1:])[bad]]))


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    den = np.maximum((ab * ab).sum(-1), 1e-300)
    u = np.clip(((p - a) * ab).sum(-1) / den, 0.0, 1.0)
    return np.linalg.norm(p - (a + u[..., None] * ab), axis=-1)


@dataclass(frozen=True)
class PathMove:
    """One emitted extrusion move: a line (center None) or an arc (center, ccw), lengths mm."""

    end: tuple[float, float]
    length: float
    center: tuple[float, float] | None = None
    ccw: bool = False


def _circle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[tuple[float, float], float] | None:
    """Center and radius of the circle through three points (scalar math: three points only)."""
    ax, ay, bx, by, cx, cy = float(a[0]), float(a[1]), float(b[0]), float(b[1]), float(c[0]), float(c[1])
    # translate to c so the determinant is well conditioned far from the origin
    ax, ay, bx, by = ax - cx, ay - cy, bx - cx, by - cy
    d = 2.0 * (ax * by - ay * bx)
    scale = max(abs(ax), abs(ay), abs(bx), abs(by), 1e-12)
    if abs(d) < 1e-9 * scale * scale:
        return None
    aa, bb = ax * ax + ay * ay, bx * bx + by * by
    ux = (aa * by - bb * ay) / d
    uy = (bb * ax - aa * bx) / d
    return (ux + cx, uy + cy), math.hypot(ux, uy)


def _arc_through(pts: np.ndarray, tol: float) -> tuple[np.ndarray, float, float] | None:
    """(center, radius, sweep) of a circle carrying all of ``pts`` within ``tol`` mm, or None.

    The bound is |radial deviation| + largest sagitta between neighbouring points ≤ tol, so the arc
    stays within tol of the polyline between vertices too; the sweep must be monotone.
    """
    fit = _circle(pts[0], pts[len(pts) // 2], pts[-1])
    if fit is None:
        return None
    center, r = fit
    if r > MAX_ARC_RADIUS:
        return None
    rel = pts - center
    dev = np.abs(np.hypot(rel[:, 0], rel[:, 1]) - r).max()
    if dev > tol:
        return None
    u, v = rel[:-1], rel[1:]
    dphi = np.arctan2(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0], (u * v).sum(axis=1))
    sweep = float(dphi.sum())
    if not (np.all(dphi * math.copysign(1.0, sweep) > 0) and abs(sweep) <= MAX_ARC_SWEEP):
        return None
    sag = r * (1.0 - math.cos(float(np.abs(dphi).max()) / 2.0))
    if dev + sag > tol:
        return None
    return np.asarray(center), r, sweep


def fit_arcs(points: np.ndarray, tol: float) -> list[PathMove]:
    """Moves (G2/G3 arcs and G1 lines) reproducing an (M, 2) polyline within ``tol`` mm.

    The polyline is first decimated to within tol/4 (so dense input costs little), then fitted
    greedily from the start within the remaining 3/4 tol: each arc is grown by doubling its point
    count, then bisected back to the longest run that still fits (:func:`_arc_through`); points no
    arc of ≥ 3 points carries become lines, decimated with :func:`simplify_polyline`.
    """
    pts = simplify_polyline(np.asarray(points, dtype=float), 0.25 * tol)
    tol = 0.75 * tol
    n = len(pts)
    moves: list[PathMove] = []
    line_run = [0]  # vertex indices awaiting emission as G1

    def flush_lines(upto: int) -> None:
        idx = line_run + ([upto] if line_run[-1] != upto else [])
        if len(idx) > 1:
            seg = simplify_polyline(pts[idx], tol)
            for p, q in zip(seg[:-1], seg[1:]):
                moves.append(PathMove((float(q[0]), float(q[1])), float(np.linalg.norm(q - p))))
        line_run[:] = [upto]

    i = 0
    while i < n - 1:
        best, k = None, i + 2
        while k <= n - 1:
            fit = _arc_through(pts[i:k + 1], tol)
            if fit is None:
                break
            best = (k, fit)
            k = i + 2 * (k - i)
        if best is not None:
            lo, hi = best[0], min(k, n - 1) if k <= n - 1 else None
            if hi is None and lo < n - 1:  # doubling overshot the end: try the end itself
                fit = _arc_through(pts[i:n], tol)
                if fit is not None:
                    best, lo = (n - 1, fit), n - 1
                else:
                    hi = n - 1
            if hi is not None:
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    fit = _arc_through(pts[i:mid + 1], tol)
                    if fit is not None:
                        best, lo = (mid, fit), mid
                    else:
                        hi = mid
        if best is None:
            line_run.append(i + 1)
            i += 1
            continue
        j, (center, r, sweep) = best
        flush_lines(i)
        moves.append(PathMove((float(pts[j, 0]), float(pts[j, 1])), r * abs(sweep),
                              (float(center[0]), float(center[1])), sweep > 0))
        line_run[:] = [j]
        i = j
    flush_lines(n - 1)
    return moves


def sample_arc(start: np.ndarray, end: np.ndarray, center: np.ndarray, ccw: bool, step: float = 0.05) -> np.ndarray:
    """Points every ≤ ``step`` mm along the arc from ``start`` to ``end`` about ``center`` (G2 cw, G3 ccw)."""
    a0 = math.atan2(start[1] - center[1], start[0] - center[0])
    a1 = math.atan2(end[1] - center[1], end[0] - center[0])
    sweep = (a1 - a0) % (2 * math.pi) if ccw else -((a0 - a1) % (2 * math.pi))
    r = float(np.linalg.norm(np.asarray(start) - center))
    n = max(2, int(math.ceil(abs(sweep) * r / step)) + 1)
    ang = a0 + np.linspace(0.0, sweep, n)
    return np.c_[center[0] + r * np.cos(ang), center[1] + r * np.sin(ang)]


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


# ---------------------------------------------------------------------------------------------
# planning what to print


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


# ---------------------------------------------------------------------------------------------
# formatting


def _f(v: float, nd: int) -> str:
    s = f"{round(v, nd) + 0.0:.{nd}f}"
    return "0." + "0" * nd if s == "-0." + "0" * nd else s


def _xy(p: Sequence[float]) -> str:
    return f"X{_f(p[0], 3)} Y{_f(p[1], 3)}"


class _Writer:
    def __init__(self, process: Process):
        self.p = process
        self.lines: list[str] = []
        self.relative = process.process.relative_e
        self.e = 0.0          # E register value (absolute mode) / running total (relative mode)
        self.pos: np.ndarray | None = None   # last XY (placed), mm
        self.z: float | None = None
        self.feed: float | None = None
        self.e_per_mm = 0.0
        self.tool: int | None = None  # active tool (two-tool machines)

    def emit(self, line: str) -> None:
        self.lines.append(line)

    def e_word(self, delta: float) -> str:
        old, new = self.e, self.e + delta
        self.e = new
        if self.relative:
            return f"E{_f(round(new, 5) - round(old, 5), 5)}"
        return f"E{_f(new, 5)}"

    def f_word(self, speed: float) -> str:
        feed = round(speed * 60.0)
        if feed == self.feed:
            return ""
        self.feed = feed
        return f" F{feed:d}"

    def g0_z(self, z: float) -> None:
        self.emit(f"G0 Z{_f(z, 3)}{self.f_word(self.p.process.z_speed)}")
        self.z = z


def build_gcode(layers: Sequence[LayerToolpath], process: Process, summary: dict | None = None) -> GcodeProgram:
    """G-code text and accounting for ordered layers (see the module docstring for conventions).

    Raises :class:`InputError` (path None) naming the layer when a point falls outside the bed after
    the placement offset, or when layer tops do not increase.
    """
    pp, mach, fib = process.process, process.machine, process.fiber
    stats = GcodeStats(layers=len(layers))
    off = placement(layers, process)
    plan = _plan(layers, process, stats)
    _check_layers(layers, process, off, plan)
    tools = mach.tools
    tool_off = {kind: np.asarray(mach.tool_offset(kind), dtype=float) for kind in (FIBER, PLASTIC)}
    w = _Writer(process)
    fil_area = process.filament_area()

    # header: every parameter and the plan summary, one `; key = json` line each
    w.emit("; generated by fiberslice (cam.gcode)")
    w.emit(f";FLAVOR:{_FLAVOR_NAMES[mach.flavor]}")
    w.emit(f";LAYER_COUNT:{len(layers)}")
    w.emit("; E mode: " + ("relative (M83)" if pp.relative_e else "absolute (M82, G92 E0 at each layer"
                                                             + (" and after each tool change)" if tools else ")")))
    w.emit("; Z = layer top (layer.z + layer.height/2) + placement_offset z; XY = part XY + placement "
           f"({mach.placement}: {_f(off[0], 3)}, {_f(off[1], 3)})" + (" - the active tool's offset" if tools else ""))
    for i, t in enumerate(tools):
        w.emit(f"; tool T{i}: {t.role}, nozzle at ({_f(t.offset[0], 3)}, {_f(t.offset[1], 3)}) mm from T0's, "
               f"{t.temperature:g} C printing, {t.standby_temperature:g} C standby")
    for sec, vals in process.to_dict().items():
        for key, val in vals.items():
            if sec == "machine" and key in _TOOL_KEYS and not tools:
                continue  # they do nothing with one head: single-head headers stay as they were
            w.emit(f"; {sec}.{key} = {json.dumps(val, sort_keys=True)}")
    for key, val in _flatten(summary or {}):
        w.emit(f"; summary.{key} = {json.dumps(val, sort_keys=True, default=_json_default)}")
    w.emit(";END_HEADER")
    w.emit(process.render(mach.start_template()).strip("\n"))
    w.emit("G21")
    w.emit("G90")
    w.emit("M83" if pp.relative_e else "M82")
    if not pp.relative_e:
        w.emit("G92 E0")
    used = [mach.tool_for(it.kind) for items in plan for it in items] if tools else []
    if used:
        # every tool used to its standby temperature, the first one heated, waited for and selected
        for i, t in enumerate(tools):
            if i != used[0]:
                w.emit(f"M104 T{i} S{(t.standby_temperature if i in used else 0):g}")
        w.emit(f"M109 T{used[0]} S{tools[used[0]].temperature:g}")
        w.emit(f"T{used[0]}")
        if not pp.relative_e:
            w.emit("G92 E0")
        w.tool = used[0]

    retracted = False
    parked_retracted: dict[int, bool] = {}  # per tool: left retracted at its last change
    for li, (layer, items) in enumerate(zip(layers, plan)):
        h = layer.height
        z_top = layer.z_top + off[2]
        ls = LayerStats(index=layer.index, z_top=float(z_top))
        speed = pp.first_layer_speed if layer.index == 0 else pp.print_speed
        w.emit(";LAYER_CHANGE")
        w.emit(f";LAYER:{layer.index}")
        w.emit(f";Z:{_f(z_top, 3)}")
        w.emit(f";HEIGHT:{_f(h, 3)}")
        if not pp.relative_e:
            w.emit("G92 E0")
            w.e = 0.0
        for k_item, it in enumerate(items):
            path = it.strand.path() + off[:2] - tool_off[it.kind]
            tool = mach.tool_for(it.kind) if tools else None
            if tool is not None and tool != w.tool:
                travelled = 0.0 if w.pos is None else float(np.linalg.norm(path[0] - w.pos))
                parked_retracted[w.tool] = retracted
                retracted = parked_retracted.get(tool, False)
                _tool_change(w, tool, z_top)
                stats.tool_changes += 1
                ls.travel_length += travelled
            width = it.strand.road_width(pp.road_width)
            area = strand_road_area(width, h, pp.cross_section)
            w.e_per_mm = area / fil_area * process.material.extrusion_multiplier
            e_before = w.e
            if it.joins_previous and w.pos is not None:
                # carry on from the previous layer's end: one extruding move with the Z step
                w.emit(f";TYPE:{gcode_type(it.strand, it.kind)}")
                w.emit(f";WIDTH:{_f(width, 3)}")
                d = float(np.linalg.norm(path[0] - w.pos))
                if d > 5e-4:
                    w.emit(f"G1 {_xy(path[0])} Z{_f(z_top, 3)} {w.e_word(d * w.e_per_mm)}{w.f_word(speed)}")
                    ls.extruded_length += d
                    stats.road_volume += d * area
                else:
                    w.emit(f"G1 Z{_f(z_top, 3)}{w.f_word(speed)}")
                w.pos, w.z = path[0], z_top
            else:
                ls.travel_length += _travel(w, path[0], z_top, retracted)
                retracted = False
                e_before = w.e  # after the unretract: only the road's own E counts
                w.emit(f";TYPE:{gcode_type(it.strand, it.kind)}")
                w.emit(f";WIDTH:{_f(width, 3)}")
            pieces = [path]
            if it.kind == FIBER and it.cut_at is not None:
                pieces = list(split_polyline(path, it.cut_at))
            for k, piece in enumerate(pieces):
                if k == 1:
                    w.emit(f"; fiber cut {_f(fib.dead_length, 3)} mm before the strand end")
                    w.emit(process.render(fib.cut_gcode).strip("\n"))
                    w.feed = None  # the cut sequence may have changed the feed rate
                    ls.cuts += 1
                length = _emit_path(w, piece, pp.arcs, pp.chord_tolerance,
                                    pp.outer_wall_speed if it.strand.role == "external_perimeter" and layer.index > 0
                                    else speed)
                ls.extruded_length += length
                stats.road_volume += length * area
            ls.strands += 1
            if it.kind == FIBER:
                stats.fiber_strands += 1
            else:
                stats.plastic_strands += 1
            ls.e += w.e - e_before
            # retract at the end unless the next layer carries this strand on, or the next strand
            # continues this variable-width road
            nxt = plan[li + 1][0] if li + 1 < len(plan) and plan[li + 1] else None
            carried = it is items[-1] and nxt is not None and nxt.joins_previous
            if not carried and not _continues_road(it, items[k_item + 1] if k_item + 1 < len(items) else None):
                if pp.retraction_length > 0:
                    w.emit(f"G1 {w.e_word(-pp.retraction_length)}{w.f_word(pp.retraction_speed)}")
                    retracted = True
        stats.per_layer.append(ls)
        stats.strands += ls.strands
        stats.cuts += ls.cuts
        stats.extruded_length += ls.extruded_length
        stats.travel_length += ls.travel_length
        stats.e_total += ls.e
    if w.z is not None and pp.travel_lift > 0:
        w.g0_z(w.z + pp.travel_lift)
    for i in range(len(tools)):
        w.emit(f"M104 T{i} S0")
    stats.e_total = float(stats.e_total)
    w.emit(f"; filament used [mm] = {_f(stats.e_total, 3)}")
    w.emit(f"; filament used [mm3] = {_f(stats.e_total * fil_area, 3)}")
    for key in ("layers", "strands", "cuts", "plastic_fallback", "dropped", "continuations",
                "continuations_refused", "extruded_length", "travel_length") + (("tool_changes",) if tools else ()):
        val = getattr(stats, key)
        w.emit(f"; stats.{key} = {val if isinstance(val, int) else _f(val, 3)}")
    w.emit(process.render(mach.end_template()).strip("\n"))
    return GcodeProgram("\n".join(w.lines) + "\n", stats)


def write_gcode(layers: Sequence[LayerToolpath], process: Process, summary: dict | None = None) -> str:
    """The G-code text for ordered layers; see :func:`build_gcode` for the accounting too."""
    return build_gcode(layers, process, summary).text


def write_gcode_file(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically: a temp file in the same directory, then ``os.replace``."""
    from cam.outputs import write_text

    write_text(path, text)


# ---------------------------------------------------------------------------------------------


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


_TOOL_KEYS = ("tools", "tool_change_gcode", "tool_order")


def _tool_change(w: _Writer, tool: int, z_top: float) -> None:
    """``machine.tool_change_gcode`` from ``w.tool`` to ``tool`` at the current position, then G92 E0 in
    absolute E. The previous tool stays retracted as it was (its next unretract restores it) and the
    new one starts unretracted; position and feed count as unknown, so the next travel lifts, moves and
    lowers explicitly."""
    mach = w.p.machine
    new, old = mach.tools[tool], mach.tools[w.tool]
    x, y = (w.pos if w.pos is not None else (0.0, 0.0))
    z = w.z if w.z is not None else z_top
    w.emit(f"; tool change T{w.tool} -> T{tool} ({new.role})")
    w.emit(w.p.render(mach.tool_change_gcode, tool=tool, previous_tool=w.tool, temperature=_num(new.temperature),
                      standby_temperature=_num(old.standby_temperature), x=_f(x, 3), y=_f(y, 3),
                      z=_f(z, 3)).strip("\n"))
    if not w.p.process.relative_e:
        w.emit("G92 E0")
        w.e = 0.0
    w.tool, w.pos, w.z, w.feed = tool, None, None, None


def _num(v: float) -> int | float:
    return int(v) if float(v).is_integer() else v


def _travel(w: _Writer, target: np.ndarray, z_top: float, retracted: bool) -> float:
    """Retract (already done by the strand end when ``retracted``), lift, move, lower, unretract."""
    pp = w.p.process
    first = w.pos is None
    d = 0.0 if first else float(np.linalg.norm(target - w.pos))
    if first or d > 5e-4 or w.z != z_top:
        up = max(z_top, w.z if w.z is not None else z_top) + pp.travel_lift
        if first or pp.travel_lift > 0 or up != w.z:
            w.g0_z(up)
        w.emit(f"G0 {_xy(target)}{w.f_word(pp.travel_speed)}")
        if w.z != z_top:
            w.g0_z(z_top)
    if retracted:
        w.emit(f"G1 {w.e_word(pp.retraction_length)}{w.f_word(pp.retraction_speed)}")
    w.pos = np.asarray(target, dtype=float)
    return d


def _emit_path(w: _Writer, pts: np.ndarray, arcs: bool, tol: float, speed: float) -> float:
    """G1 (or G2/G3) moves along ``pts`` from the current position; returns the emitted XY length."""
    if len(pts) < 2:
        return 0.0
    total = 0.0
    if arcs:
        moves = fit_arcs(pts, tol - ARC_ROUNDING)
    else:
        simple = simplify_polyline(pts, tol - LINE_ROUNDING)
        seg = np.linalg.norm(np.diff(simple, axis=0), axis=1)
        moves = [PathMove((float(q[0]), float(q[1])), float(ln)) for q, ln in zip(simple[1:], seg)]
    start = np.asarray(w.pos if w.pos is not None else pts[0], dtype=float)
    for mv in moves:
        if mv.length <= 0.0:
            continue
        e = w.e_word(mv.length * w.e_per_mm)
        if mv.center is None:
            w.emit(f"G1 {_xy(mv.end)} {e}{w.f_word(speed)}")
        else:
            # I J relative to the start as printed (rounded), so firmware sees a consistent radius
            sx, sy = round(float(start[0]), 3), round(float(start[1]), 3)
            i, j = mv.center[0] - sx, mv.center[1] - sy
            w.emit(f"{'G3' if mv.ccw else 'G2'} {_xy(mv.end)} I{_f(i, 3)} J{_f(j, 3)} {e}{w.f_word(speed)}")
        start = np.asarray(mv.end)
        total += mv.length
    w.pos = np.asarray(pts[-1], dtype=float)
    return total


def placement(layers: Sequence[LayerToolpath], process: Process) -> np.ndarray:
    """The (x, y, z) offset, mm, added to part coordinates in the G-code.

    ``machine.placement = "center"`` centres the XY extent of every layer's strands on the bed
    (rounded to 1 µm so the G-code does not depend on float noise) and takes Z from
    ``machine.placement_offset``; ``"offset"`` is ``machine.placement_offset`` as given.
    """
    mach = process.machine
    off = np.asarray(mach.placement_offset, dtype=float).copy()
    if mach.placement == "center":
        pts = [s.points for layer in layers for s in layer.strands if len(s.points)]
        if pts:
            xy = np.vstack(pts)
            mid = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
            lo, hi = (np.asarray(v, dtype=float) for v in mach.reachable())
            off[:2] = np.round(0.5 * (lo + hi) - mid, 3)
        else:
            off[:2] = 0.0
    return off


def _check_layers(layers: Sequence[LayerToolpath], process: Process, off: np.ndarray,
                  plan: list[list[_Item]] | None = None) -> None:
    """Raise InputError for bad layer heights/tops or any point off the bed after ``off`` (x, y, z mm)
    and, on a two-tool machine, the offset of the tool printing it (``plan`` says which)."""
    mach = process.machine
    bx, by = mach.bed_size
    prev = -math.inf
    for li, layer in enumerate(layers):
        if not layer.height > 0:
            raise InputError(None, f"layer {layer.index}: height must be > 0 mm, not {layer.height:g}")
        if process.process.cross_section == "stadium" and layer.height > process.process.road_width:
            raise InputError(None, f"layer {layer.index}: height {layer.height:g} mm exceeds process.road_width "
                                   f"{process.process.road_width:g} mm (stadium cross-section)")
        top = layer.z_top + off[2]
        if top <= prev:
            raise InputError(None, f"layer {layer.index}: top z {top:.3f} mm is not above the previous layer's")
        if top - layer.height < -1e-6:
            raise InputError(None, f"layer {layer.index}: bottom z {top - layer.height:.3f} mm is below the bed")
        if top + process.process.travel_lift > mach.max_height + 1e-9:
            raise InputError(None, f"layer {layer.index}: z {top:.3f} mm plus travel lift exceeds "
                                   f"machine.max_height {mach.max_height:g} mm")
        prev = top
        if mach.tools and plan is not None:
            pts = [it.strand.points - np.asarray(mach.tool_offset(it.kind)) for it in plan[li] if len(it.strand.points)]
        else:
            pts = [s.points for s in layer.strands if len(s.points)]
        if not pts:
            continue
        xy = np.vstack(pts) + off[:2]
        out = (xy[:, 0] < -1e-9) | (xy[:, 0] > bx + 1e-9) | (xy[:, 1] < -1e-9) | (xy[:, 1] > by + 1e-9)
        if out.any():
            p = xy[int(np.argmax(out))]
            raise InputError(None, f"layer {layer.index}: point ({p[0]:.3f}, {p[1]:.3f}) mm lies outside the bed "
                                   f"[0, {bx:g}] x [0, {by:g}] after placement offset "
                                   f"({off[0]:g}, {off[1]:g}, {off[2]:g}); "
                                   + ("the toolpath is larger than the bed" if mach.placement == "center"
                                      else "adjust machine.placement_offset or use machine.placement = \"center\""))


def _flatten(d: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out = []
    for key in d:
        val = d[key]
        name = f"{prefix}{key}"
        if isinstance(val, dict):
            out.extend(_flatten(val, name + "."))
        else:
            out.append((name, val))
    return out


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)
