"""Automatic seeding of spline families per layer, from the slice's medial axis and the field.

The paper's user draws the initial families by hand; here they come from the slice:

1. **Medial axis** (:func:`geometry.medial_axis.medial_axis`): branches with their half-width r,
   junctions grouped into truss nodes, cycles around holes.
2. **Candidate families** per named configuration (each a plain :class:`FamilySet`):

   - ``"branches"``: branches are chained into *strokes* through junctions (the pair of members
     that continues straightest — and, with a field, best along the field — passes through); each
     stroke is an open family (closed when the chain closes on itself) whose root is a
     least-squares C¹ fit of the centre line, with offsets on both sides. Offsets sit at integer
     multiples of w from the root, so a root on the centre line lays an odd number of roads;
     each member of a stroke takes the lateral phase δ (0 .. w/2) whose roads at δ + k·w fill it
     best by a strip model of its half-width profile (covered width less 1.25 × overhang), and
     the root is fitted to the centre line moved by δ (ramped between members; see
     :func:`_phase_profile`): a member 4 w wide gets 4 roads, not 3. A stroke ending at a
     junction bends into the member that passes through and ends on one of its knots (of its
     final, moved root), shared through a :class:`~geometry.families.KnotLink` (paper Fig. 5).
   - ``"loops"``: every skeleton cycle (one per hole) is a closed family whose root follows the
     centre lines around the hole and whose offsets step towards the hole; the outer walk of the
     skeleton is a closed family stepping outwards. Neighbouring loops run along the same member
     centre line, so their roots share the branch's knots (reversed links): the member is filled
     from its centre line outwards by both loops with consistent spacing. A member on one cycle
     only (between a hole and the outer boundary) takes its phase like a stroke's member: its
     shared piece is moved by δ towards the hole, so the cycle's rings and the outer walk's sit
     at δ + k·w from its centre line (members between two holes keep their centre line).
     Branches on no cycle (free ends) become open families as in ``"branches"``. A hole round
     enough for it (nearly convex, its first ring keeping r_min within 1.5 w of it; with a field,
     only while the field runs round it, for two rings at least) gets concentric rings first, stepping outwards from a
     first ring as close to the hole as r_min lets it (:func:`_hole_ring_candidates`): the L
     bracket's 5 mm holes, the plate's hole on its contour field. Sharp TOO holes keep the
     skeleton loops.
   - ``"field"``: no skeleton family; every road is seeded along the field (step 4 over the whole
     slice: roots on field streamlines, offsets as far as they stay aligned and free), so its roads
     end where the field leaves the slice rather than at the skeleton's junctions. Alternated with
     ``"loops"`` it staggers seams and gaps best (MBB, see the README's alternation study); without a
     field it seeds the ``"branches"`` strokes.
   - A part whose skeleton is mostly wider than ``wide_radius`` (a plate, not a truss) is seeded
     along the field instead in ``"branches"`` (roots on field streamlines, see below); in
     ``"loops"`` its loops are kept near the holes but capped at ``max_offsets`` rings.

3. **Packing** (the same for every configuration): candidates are placed in priority order; every
   offset is sampled and kept only where its centre line lies inside the slice (at least
   ``edge_margin`` from the boundary), does not fold (offset distance beyond the radius of
   curvature), stays at least ``(1 - overlap_tolerance) * w`` from every road kept before, and —
   with a field — turns no more than ``max_misalignment`` away from it. The kept parameter
   ranges are stored per family in ``tags["spans"]`` (``{"k": [[u0, u1], ...]}``, global root
   parameter u) and ``offsets`` lists only the offsets with a span; a family whose kept road is
   shorter than ``min_family_length`` is dropped. Every kept piece is a printed strand (a fiber
   cut), so pieces are few and long: skeleton families are packed in two rounds (long pieces of
   every family first, then the short ones where room is left, the long ones growing into it),
   pieces under ``min_piece_length`` are dropped, and later passes grow the pieces already kept
   rather than adding new ones beside them. The fitter and the ordering can use the spans
   to print only those parts of each offset (see :func:`family_strands`).
4. **Field fill** (with a field): whatever is left uncovered is seeded along field streamlines —
   the seed with the most free room and the longest free streamline first, its root a fit of the
   streamline, offsets on both sides as far as they stay aligned and free.
5. **Void fill** (every configuration, field or not): what every earlier pass left — hole tips,
   truss nodes, sharp corners — is seeded like the field fill but along the nearest kept road
   (:class:`_RoadDirections`, so the new roads run parallel to their neighbours), on a finer grid
   (:data:`VOID_GRID`), wherever :data:`VOID_MIN_ROOM` w of room is left, with pieces as short as
   ``min_piece_length``; with a field they keep the plug pass's alignment limit
   (``plug_misalignment``). Capped at ``void_fill_families`` families.

**Minimum turning radius** (``min_radius`` = r_min, default 3 mm; 0 disables): the fitter
(:mod:`cam.fitting`) requires r ≥ r_min on every printed offset, and cannot recover from a
seed with near-cusps, so the seed already keeps it:

- every root keeps r ≥ r_min·(1 + :data:`ROOT_RADIUS_MARGIN`) everywhere: centre lines and
  streamlines are smoothed where they turn tighter before the least-squares fit
  (:func:`fit_root`), segments still too tight get arc-like handles or are split, and knots
  stay ≥ 1 mm apart (a sliver segment's tangents disagree with its chord: a cusp);
- a merge bend leaves the centre line early enough to join the through member as an arc of at
  least that radius — onto the junction knot or onto one of two extra knots one tangent length
  (1.2 R) either side of it — or, if no such bend exists, the stroke is not merged (no link);
- a loop's corner pieces are trimmed back from the truss node until the corner can turn at
  that radius;
- an offset is kept (spans) only where its own radius is ≥ r_min·(1 + :data:`SPAN_RADIUS_MARGIN`)
  (inner offsets of a bend of radius R turn at about R − k·w), checked on the packing grid and
  again densely on the final roots.

The quality of each configuration before fitting is measured with :func:`cam.metrics.coverage`
on the kept road pieces (roads of width w, flat caps): covered, overlap and outside fractions of
the slice, plus the number of families and knots.

Units: mm and radians throughout.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field as dc_field
from pathlib import Path

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import MultiPolygon, Polygon

from cam.strands import Strand
from geometry.bezier import Spline, bernstein, curvature_from_derivatives
from geometry.errors import InputError
from geometry.families import Family, FamilySet, KnotLink, _polygon_turns
from geometry.medial_axis import END, MedialAxis, medial_axis

__all__ = [
    "SeedOptions",
    "SeedResult",
    "seed_layer",
    "fit_root",
    "family_strands",
    "seed_quality",
    "plot_seed",
    "seed_to_file",
    "CONFIGURATIONS",
]

#: Names of the configurations :func:`seed_layer` produces, in order.
CONFIGURATIONS = ("branches", "loops", "field")
#: The words of the warning for a slice part narrower than one road (no family): the plan reports those
#: parts as fallbacks (cam.pipeline.record_plastic_regions) and leaves the per-layer warning out.
NARROW_PART = "is narrower than one road"

#: Roots keep a radius of curvature of at least r_min·(1 + this): the fitter asks for
#: r_min·(1 + its radius_margin) on every offset and needs some room to move the root.
ROOT_RADIUS_MARGIN = 0.05
#: Offsets are kept only where their radius of curvature is at least r_min·(1 + this).
SPAN_RADIUS_MARGIN = 0.01
#: Centre lines are smoothed to r_min·(1 + this) before the root fit, leaving the cubic fit some
#: room above the roots' limit.
SMOOTH_RADIUS_MARGIN = 0.12
#: Rings an outer walk lays beyond the member half-width (95th percentile of its skeleton radius)
#: / w + 1: where a hole sits in a block (the L bracket's ends) the boundary is farther than the
#: half-width and only more rings reach it (L bracket loops: covered 0.842 -> 0.867, 4 pieces).
OUTER_EXTRA_RINGS = 3
#: Void fill (the last pass): seeds on a grid this many w apart ...
VOID_GRID = 0.75
#: ... need this many w of room (distance to kept roads, or to the boundary plus w/2).
VOID_MIN_ROOM = 1.0
#: ... and trace their streamlines in steps of this many w; the pass adds at most this share of
#: the pieces seeded before it (each piece is a strand).
VOID_TRACE_STEP = 0.5
VOID_PIECE_SHARE = 0.12
#: Hole rings (``loops``): a hole is round enough for concentric rings when its area is at least
#: this share of its convex hull's, ...
HOLE_RING_CONVEXITY = 0.97
#: ... the smallest radius of its edge is at least this share of its inscribed circle's radius
#: (a circle or a slot: 1, an ellipse: its axis ratio, a triangle with tips rounded to a fifth of
#: its inscribed radius: 0.2 — rings round it covered 0.91-0.93 against the loops' 0.93-0.94), ...
HOLE_RING_ROUNDNESS = 0.25
#: ... the first ring that keeps r_min stands off it by at most this many w, ...
HOLE_RING_STANDOFF = 1.5
#: ... and, with a field, a ring is laid while at least this share of its length runs within
#: ``max_misalignment`` of the field.
HOLE_RING_ALIGNED = 0.95
#: ... for at least this many rings (a plate in tension: its field runs round the hole for one).
HOLE_RING_MIN_ALIGNED = 2



@dataclass(frozen=True)
class SeedOptions:
    """Parameters of :func:`seed_layer` (lengths mm, angles radians).

    road_width: w, road width and spacing of neighbouring offsets.
    resolution: medial-axis sample spacing; default w/2.
    fit_tolerance: largest distance of a root from the centre line (or streamline) it is fitted
        to; the fit uses as few knots as meet it.
    max_knots: cap on the knots of one root (before offset refinement).
    refine_tolerance: offsets must be within this fraction of w of their true distance; root
        segments are split until they are (paper: Tiller–Hansen is crude on coarse splines).
    min_family_length: a family whose kept road length is shorter is dropped, mm.
    min_piece_length: kept pieces of an offset shorter than this are dropped; default 4 w (every
        piece is a strand, i.e. a fiber cut; 3 w kept 11 / 7 more pieces on the MBB for about 1 % coverage).
    long_piece: skeleton families are packed in two rounds: first only pieces at least this long
        (mm) for every family in priority order, then the shorter ones where room is left, the
        long pieces growing into it; a short piece of an early family then no longer cuts a long
        road of a later one in two (MBB branches: 99 pieces in one round, 79 in two, covered
        0.884 -> 0.888).
        Values at or below ``min_piece_length`` pack in one round.
    edge_margin: road centre lines stay at least this far inside the slice; default 0.1 w (a
        road may then stick out by w/2 - margin where it runs along the boundary).
    overlap_tolerance: two roads' centre lines stay at least (1 - this) * w apart.
    max_offsets: most offsets on one side of a root.
    wide_radius: a part whose skeleton half-width (length-weighted median) exceeds this is a
        wide region: seeded along the field (when given) in "branches"; default 8 w.
    junction_turn: largest turn between two members that continue through a junction.
    merge_radius: a stroke ending at a junction leaves its centre line this many junction
        radii before the junction and bends onto the through member's knot.
    max_misalignment: with a field, skeleton-seeded roads are kept only where they are within
        this angle of the field (the field fill takes over elsewhere), judged on the mean |t·v|
        over ±2 w of road.
    misaligned_keep: misaligned stretches shorter than this many w are kept all the same (0: none;
        keeping 6 w of corner road cost the MBB 0.07 of alignment for 3 % coverage).
    plug_misalignment: the last pass lays skeleton roads where neither an aligned skeleton road
        nor a field-seeded one found room, where they are within this angle of the field
        (pi/2: anywhere, coverage before alignment); the pass grows the pieces already kept at
        their ends (one strand, not a second one beyond a gap), so it is stricter than it was
        when it only added separate pieces (60°): at 60° it cost the MBB loops 0.02 of f.
    field_fill: seed the region still uncovered along the field (needs a field); the "field"
        configuration always does (it is nothing else).
    max_field_families: cap on field-seeded families per configuration.
    void_fill_families: cap on the void fill's families per configuration (the last pass: roads
        parallel to their neighbours in the voids left, pieces down to ``min_piece_length``); 0
        disables it.
    max_boundary_vertices: slices with more boundary vertices are simplified first.
    simplify: boundary simplification tolerance for such slices; default resolution/4.
    min_radius: r_min, the smallest radius of curvature (mm) the fitter allows (default 3 mm, the
        process default ``fiber.min_turning_radius``); 0 disables. Every root keeps a radius of at
        least ``r_min·(1 + ROOT_RADIUS_MARGIN)`` everywhere (smoothed centre lines, arc-like merge
        bends and loop corners), and offsets are kept (spans) only where their radius is at least
        ``r_min·(1 + SPAN_RADIUS_MARGIN)``.
    """

    road_width: float = 0.9
    resolution: float | None = None
    fit_tolerance: float = 0.15
    max_knots: int = 40
    refine_tolerance: float = 0.02
    min_family_length: float = 5.0
    min_piece_length: float | None = None
    edge_margin: float | None = None
    overlap_tolerance: float = 0.12
    max_offsets: int = 12
    wide_radius: float | None = None
    junction_turn: float = math.radians(60.0)
    merge_radius: float = 0.8
    max_misalignment: float = math.radians(40.0)
    plug_misalignment: float = math.radians(45.0)
    misaligned_keep: float = 0.0
    long_piece: float = 15.0
    field_fill: bool = True
    max_field_families: int = 40
    void_fill_families: int = 40
    max_boundary_vertices: int = 5000
    simplify: float | None = None
    min_radius: float = 3.0

    def __post_init__(self) -> None:
        checks = [
            (self.road_width > 0 and math.isfinite(self.road_width), "road_width must be > 0 mm"),
            (self.resolution is None or self.resolution > 0, "resolution must be > 0 mm"),
            (self.fit_tolerance > 0, "fit_tolerance must be > 0 mm"),
            (self.max_knots >= 2, "max_knots must be >= 2"),
            (0 < self.refine_tolerance < 1, "refine_tolerance must be in (0, 1)"),
            (self.min_family_length >= 0, "min_family_length must be >= 0 mm"),
            (self.min_piece_length is None or self.min_piece_length >= 0, "min_piece_length must be >= 0 mm"),
            (self.edge_margin is None or self.edge_margin >= 0, "edge_margin must be >= 0 mm"),
            (0 <= self.overlap_tolerance < 1, "overlap_tolerance must be in [0, 1)"),
            (self.max_offsets >= 0, "max_offsets must be >= 0"),
            (self.wide_radius is None or self.wide_radius > 0, "wide_radius must be > 0 mm"),
            (0 < self.junction_turn <= math.pi, "junction_turn must be in (0, pi]"),
            (self.merge_radius >= 0, "merge_radius must be >= 0"),
            (0 < self.max_misalignment <= math.pi / 2, "max_misalignment must be in (0, pi/2]"),
            (self.long_piece >= 0, "long_piece must be >= 0 mm"),
            (self.max_field_families >= 0, "max_field_families must be >= 0"),
            (self.void_fill_families >= 0, "void_fill_families must be >= 0"),
            (self.max_boundary_vertices >= 16, "max_boundary_vertices must be >= 16"),
            (self.simplify is None or self.simplify >= 0, "simplify must be >= 0 mm"),
            (self.min_radius >= 0 and math.isfinite(self.min_radius), "min_radius must be >= 0 mm"),
        ]
        for ok, reason in checks:
            if not ok:
                raise InputError(None, f"seeding: {reason}")

    @property
    def w(self) -> float:
        return float(self.road_width)

    @property
    def axis_resolution(self) -> float:
        return self.w / 2 if self.resolution is None else float(self.resolution)

    @property
    def piece_min(self) -> float:
        return 4.0 * self.w if self.min_piece_length is None else float(self.min_piece_length)

    @property
    def margin(self) -> float:
        return 0.1 * self.w if self.edge_margin is None else float(self.edge_margin)

    @property
    def wide(self) -> float:
        return 8.0 * self.w if self.wide_radius is None else float(self.wide_radius)

    @property
    def simplify_tolerance(self) -> float:
        return self.axis_resolution / 4 if self.simplify is None else float(self.simplify)

    @property
    def root_radius(self) -> float:
        """Smallest radius of curvature of any root, mm (0: no limit)."""
        return float(self.min_radius) * (1.0 + ROOT_RADIUS_MARGIN)

    @property
    def span_radius(self) -> float:
        """Smallest radius of curvature of any offset inside its kept spans, mm (0: no limit)."""
        return float(self.min_radius) * (1.0 + SPAN_RADIUS_MARGIN)


@dataclass
class SeedResult:
    """What :func:`seed_layer` found for one slice.

    configurations: named family sets (``"branches"``, ``"loops"``, ``"field"``), each synchronised, with
        ``tags["configuration"]`` set and per-family ``tags["spans"]``/``tags["source"]``.
    medial_axis: the skeleton the seeds came from (None for an empty slice).
    warnings: human-readable notes (parts too narrow for a road, simplified boundary, ...).
    quality: per configuration, ``covered``, ``overlap``, ``outside`` (fractions of the slice /
        of the deposit, roads of width w), ``void``, ``families``, ``knots``, ``offsets``,
        ``road_length`` (mm), ``pieces``.
    polygon: the slice as seeded (simplified when it had too many vertices), mm.
    strands: per configuration, the kept road pieces (:func:`family_strands`).
    options: the options used.
    """

    configurations: dict[str, FamilySet]
    medial_axis: MedialAxis | None
    warnings: list[str]
    quality: dict[str, dict]
    polygon: Polygon | MultiPolygon
    strands: dict[str, list[Strand]] = dc_field(default_factory=dict)
    options: SeedOptions = dc_field(default_factory=SeedOptions)


# ==========================================================================================
# root fitting


def _rownorm(v: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(v, axis=1)`` of (M, 2) vectors, bit for bit (that is sqrt(x·x + y·y)),
    without its generic overhead."""
    return np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])


def _rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.sum(a * b, axis=-1)`` of (..., 2) vectors, bit for bit: the sum starts from 0.0, so
    two products of -0.0 add up to +0.0 as there."""
    return (0.0 + a[..., 0] * b[..., 0]) + a[..., 1] * b[..., 1]


def _resample(points: np.ndarray, spacing: float, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Even arc-length resampling of a polyline (closed: without repeating the start).
    Returns points (M, 2) and their arc length s (M,), mm."""
    p = np.asarray(points, dtype=float)
    if closed:
        p = np.vstack([p, p[:1]])
    seg = _rownorm(np.diff(p, axis=0))
    keep = np.concatenate(([True], seg > 1e-9))
    p = p[keep]
    s = _cum(p)
    total = s[-1]
    n = max(int(math.ceil(total / spacing)), 2)
    t = np.linspace(0.0, total, n + 1)
    if closed:
        t = t[:-1]
    q = np.column_stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])])
    return q, t


def _tangents(q: np.ndarray, s: np.ndarray, window: float, closed: bool, total: float) -> np.ndarray:
    """Unit tangents of a resampled polyline from a central difference over ±window mm."""
    h = float(np.median(np.diff(s))) if len(s) > 1 else 1.0
    k = max(1, int(round(window / max(h, 1e-9))))
    n = len(q)
    idx = np.arange(n)
    if closed:
        d = q[(idx + k) % n] - q[(idx - k) % n]
    else:
        d = q[np.minimum(idx + k, n - 1)] - q[np.maximum(idx - k, 0)]
    nrm = _rownorm(d)[:, None]
    return d / np.maximum(nrm, 1e-12)


def _window_index(n: int, half: int, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Neighbour indices ``half`` samples before/after each sample (clamped on an open line)."""
    idx = np.arange(n)
    if closed:
        return (idx - half) % n, (idx + half) % n
    return np.maximum(idx - half, 0), np.minimum(idx + half, n - 1)


def _dilate(mask: np.ndarray, half: int, closed: bool) -> np.ndarray:
    n = len(mask)
    if half <= 0 or not mask.any():
        return mask.copy()
    m = mask.astype(np.int64)
    if closed:
        m = np.concatenate((m[n - half:], m, m[:half])) if half < n else np.ones(n + 2 * half, dtype=np.int64)
        c = np.concatenate(([0], np.cumsum(m)))
        return (c[2 * half + 1:] - c[:-2 * half - 1]) > 0
    c = np.concatenate(([0], np.cumsum(m)))
    idx = np.arange(n)
    return (c[np.minimum(idx + half + 1, n)] - c[np.maximum(idx - half, 0)]) > 0


def _limit_curvature(q: np.ndarray, closed: bool, radius: float, max_iter: int = 300) -> np.ndarray:
    """Smooth an evenly sampled polyline (mm) only where its curvature exceeds 1/``radius``.

    Where the circle through samples ``stride`` apart is tighter than ``radius``, those samples
    (and ``stride`` neighbours) are replaced by a moving average over ±stride samples, coarse
    strides first (a corner needs its turn spread over about radius·turn mm, which one-sample
    smoothing reaches only after hundreds of passes), then finer ones for the small kinks left.
    This is discrete curve-shortening: corners between diverging legs round off to at least
    ``radius``; a hairpin narrower than 2·radius cannot, and is left as tight as it stays after
    ``max_iter`` passes (callers check the fitted spline). An open line keeps its end points.
    (The circle's curvature is 2 |ab × bc| / (|ab| |bc| |ac|); the moving average is centred over
    2·stride + 1 samples, an open line's windows shrinking symmetrically towards its ends. Both
    run on x/y columns, the average only where it is applied: the same arithmetic per sample.)
    """
    q = np.array(q, dtype=float)
    n = len(q)
    if n < 3 or radius <= 0:
        return q
    step = _rownorm(np.diff(q, axis=0))
    h = float(np.median(step)) if len(step) else 1.0
    kmax = 1.0 / radius
    coarse = max(1, int(round(0.5 * radius / max(h, 1e-9))))
    strides = sorted({coarse, max(1, coarse // 2), max(1, coarse // 4), 1}, reverse=True)
    x, y = q[:, 0].copy(), q[:, 1].copy()
    idx = np.arange(n)
    for stride in strides:
        stride = min(stride, max(1, (n - 1) // 2))
        lo, hi = _window_index(n, stride, closed)
        if closed:
            # prefix sums over the line padded by stride samples each side
            pad = (np.r_[np.arange(n - stride, n), idx, np.arange(stride)] if stride < n
                   else np.tile(idx, 3)[n - stride:2 * n + stride])
            top, bottom, div = idx + 2 * stride + 1, idx, 2 * stride + 1
        else:
            hw = np.minimum(stride, np.minimum(idx, n - 1 - idx))
            top, bottom, div = idx + hw + 1, idx - hw, 2 * hw + 1
        for _ in range(max_iter):
            abx, aby = x - x[lo], y - y[lo]
            bcx, bcy = x[hi] - x, y[hi] - y
            acx, acy = x[hi] - x[lo], y[hi] - y[lo]
            cross = np.abs(abx * bcy - aby * bcx)
            den = (np.sqrt(abx * abx + aby * aby) * np.sqrt(bcx * bcx + bcy * bcy)
                   * np.sqrt(acx * acx + acy * acy))
            bad = np.where(den > 1e-18, 2.0 * cross / np.maximum(den, 1e-18), 0.0) > kmax
            if not closed:
                bad[0] = bad[-1] = False
            if not bad.any():
                break
            mask = _dilate(bad, stride, closed)
            if not closed:
                mask[0] = mask[-1] = False
            at = np.flatnonzero(mask)
            d = div if closed else div[at]
            for col in (x, y):
                c = np.concatenate(([0.0], np.cumsum(col[pad] if closed else col)))
                col[at] = (c[top[at]] - c[bottom[at]]) / d
    return np.column_stack([x, y])


def _segment_min_radius(spline: Spline, n: int = 24) -> np.ndarray:
    """(S,) smallest radius of curvature of each segment over ``n`` samples, mm; 0 at a cusp."""
    k = np.abs(spline.segment_curvatures(n))
    k = np.where(np.isfinite(k), k, np.inf)
    with np.errstate(divide="ignore"):
        return 1.0 / k.max(axis=1)


def _bases(t: np.ndarray, derivs: int = 3) -> tuple[np.ndarray, ...]:
    """``(bernstein(t, 0), bernstein(t, 1), bernstein(t, 2))[:derivs]`` for 1-D ``t``, bit for
    bit (the same expressions, written into columns), without stacking each one: the seeder
    evaluates these bases thousands of times per layer."""
    t = np.asarray(t, dtype=float)
    s = 1.0 - t
    s3 = 3.0 * s
    s3s = s3 * s
    out = []
    b = np.empty(t.shape + (4,))
    b[..., 0] = s * s * s
    b[..., 1] = s3s * t
    b[..., 2] = s3 * t * t
    b[..., 3] = t * t * t
    out.append(b)
    if derivs > 1:
        t3 = 3.0 * t
        b = np.empty(t.shape + (4,))
        b[..., 0] = -s3s  # -3.0 * s * s: negation is exact
        b[..., 1] = s3 * (1.0 - t3)
        b[..., 2] = t3 * (2.0 - t3)
        b[..., 3] = t3 * t
        out.append(b)
    if derivs > 2:
        b = np.empty(t.shape + (4,))
        b[..., 0] = 6.0 * s
        b[..., 1] = 18.0 * t - 12.0
        b[..., 2] = 6.0 - 18.0 * t
        b[..., 3] = 6.0 * t
        out.append(b)
    return tuple(out)


_HANDLE_GRID = np.geomspace(0.12, 1.2, 14)
_ARC_B1 = {24: bernstein(np.linspace(0.0, 1.0, 24), 1)}
_ARC_B2 = {24: bernstein(np.linspace(0.0, 1.0, 24), 2)}


def _arc_handles(p0, t0, p1, t1, n: int = 24) -> tuple[float, float, float]:
    """Handle lengths (mm) of the cubic from (p0, tangent t0) to (p1, tangent t1) with the
    largest smallest radius of curvature (the most arc-like bend between those ends), from a
    grid of 0.12–1.2 chord. Returns (alpha, beta, its smallest radius in mm); callers compare
    that with the ``radius`` (mm) they need."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    t0, t1 = np.asarray(t0, float), np.asarray(t1, float)
    chord = float(np.linalg.norm(p1 - p0))
    if chord <= 1e-9:
        return 0.0, 0.0, 0.0
    a, b = np.meshgrid(chord * _HANDLE_GRID, chord * _HANDLE_GRID, indexing="ij")
    a, b = a.ravel(), b.ravel()
    cp = np.empty((len(a), 4, 2))
    cp[:, 0] = p0
    cp[:, 1] = p0 + a[:, None] * t0
    cp[:, 2] = p1 - b[:, None] * t1
    cp[:, 3] = p1
    B1, B2 = _ARC_B1[n], _ARC_B2[n]
    k = np.abs(curvature_from_derivatives(B1 @ cp, B2 @ cp))
    k = np.where(np.isfinite(k), k, np.inf).max(axis=1)
    with np.errstate(divide="ignore"):
        r = 1.0 / k
    i = int(np.argmax(r))
    return float(a[i]), float(b[i]), float(r[i])


def _fit_segments(q, s, knot_idx, tang, closed, memo: dict | None = None):
    """Least-squares handle lengths for each segment between consecutive knot indices, with
    knot positions and tangents given. Returns d_plus, d_minus per knot and max error per segment.

    memo: {(first, last sample index): (alpha, beta, error)} of segments fitted before on the
    same ``q``, ``s`` and tangents (a segment's fit depends on its two knots only), so a caller
    adding knots refits only the new segments."""
    n_k = len(knot_idx)
    n_seg = n_k if closed else n_k - 1
    total = s[-1] + (np.linalg.norm(q[0] - q[-1]) if closed else 0.0)
    d_plus = np.zeros(n_k)
    d_minus = np.zeros(n_k)
    err = np.zeros(n_seg)
    m = len(q)
    memo = {} if memo is None else memo
    ends = [(int(knot_idx[a]), int(knot_idx[(a + 1) % n_k])) for a in range(n_seg)]
    todo = [a for a in range(n_seg) if ends[a] not in memo]
    if todo:
        fits = _fit_segment_batch(q, s, [ends[a] for a in todo], tang[todo], tang[[(a + 1) % n_k for a in todo]],
                                  closed, total, m)
        for a, hit in zip(todo, fits):
            memo[ends[a]] = hit
    for a in range(n_seg):
        d_plus[a], d_minus[(a + 1) % n_k], err[a] = memo[ends[a]]
    if not closed:
        d_minus[0] = d_plus[0]
        d_plus[-1] = d_minus[-1]
    return d_plus, d_minus, err


def _fit_segment_batch(q, s, ends, t0s, t1s, closed: bool, total: float, m: int) -> list[tuple]:
    """:func:`_fit_segment` of several segments (``ends``: (first, last) sample indices, tangents
    ``t0s``/``t1s`` (K, 2)) at once, bit for bit: the elementwise work runs on all their samples
    together; the least-squares solves and the (BLAS) products with each segment's control
    points stay per segment, on the same arrays as one at a time."""
    ids, ss, starts = [], [], []
    n = 0
    for ia, ib in ends:
        if closed and ib <= ia:
            ids.append(np.concatenate((np.arange(ia, m), np.arange(0, ib + 1))))
            ss.append(np.concatenate((s[ia:], s[:ib + 1] + total)))
        else:
            ids.append(np.arange(ia, ib + 1))
            ss.append(s[ia:ib + 1])
        starts.append(n)
        n += len(ids[-1])
    K = len(ends)
    counts = np.array([len(i) for i in ids])
    starts = np.array(starts)
    stops = starts + counts
    pts = q[np.concatenate(ids)]
    ia_all = np.array([e[0] for e in ends])
    ib_all = np.array([e[1] for e in ends])
    p0, p1 = q[ia_all], q[ib_all]
    chord = np.array([float(np.linalg.norm(q[ib] - q[ia])) for ia, ib in ends])
    first = np.array([x[0] for x in ss])
    span = np.maximum(np.array([x[-1] for x in ss]) - first, 1e-12)
    u = (np.concatenate(ss) - np.repeat(first, counts)) / np.repeat(span, counts)
    lo, hi = 0.05 * chord, 0.6 * np.maximum(chord, span / 1.5)
    alpha, beta = chord / 3, chord / 3
    P0, P1 = np.repeat(p0, counts, axis=0), np.repeat(p1, counts, axis=0)
    T0, T1 = np.repeat(t0s, counts, axis=0), np.repeat(t1s, counts, axis=0)
    A = np.empty((2 * n, 2))
    c = np.empty((n, 2))
    c1 = np.empty((n, 2))
    c2 = np.empty((n, 2))
    cp = np.empty((K, 4, 2))
    for _ in range(3):
        om = 1 - u
        b0, b1, b2, b3 = om ** 3, 3 * u * om ** 2, 3 * u ** 2 * om, u ** 3
        rhs = (pts - (b0 + b1)[:, None] * P0 - (b2 + b3)[:, None] * P1).ravel()
        A[:, 0] = (b1[:, None] * T0).ravel()
        A[:, 1] = (-b2[:, None] * T1).ravel()
        for k in range(K):
            sol, *_ = np.linalg.lstsq(A[2 * starts[k]:2 * stops[k]], rhs[2 * starts[k]:2 * stops[k]], rcond=None)
            alpha[k], beta[k] = (min(max(float(v), lo[k]), hi[k]) for v in sol)  # np.clip, on two floats
        cp[:, 0] = p0
        cp[:, 1] = p0 + alpha[:, None] * t0s
        cp[:, 2] = p1 - beta[:, None] * t1s
        cp[:, 3] = p1
        # One Newton step of parameter correction (closest point) per pass.
        B0, B1, B2 = _bases(u)
        for k in range(K):
            sl = slice(starts[k], stops[k])
            c[sl], c1[sl], c2[sl] = B0[sl] @ cp[k], B1[sl] @ cp[k], B2[sl] @ cp[k]
        diff = c - pts
        f = _rowdot(diff, c1)
        fp = _rowdot(c1, c1) + _rowdot(diff, c2)
        u = np.clip(u - f / np.where(fp > 1e-12, fp, 1e-12), 0.0, 1.0)
        u[starts], u[stops - 1] = 0.0, 1.0
    B0 = _bases(u, 1)[0]
    for k in range(K):
        sl = slice(starts[k], stops[k])
        c[sl] = B0[sl] @ cp[k]
    err = np.maximum.reduceat(_rownorm(c - pts), starts)
    return [(float(alpha[k]), float(beta[k]), float(err[k])) for k in range(K)]


def _fit_segment(q, s, ia: int, ib: int, t0, t1, closed: bool, total: float, m: int):
    """(alpha, beta, largest error) of the segment from sample ``ia`` to ``ib`` (see
    :func:`_fit_segments`), mm: the one-segment form that :func:`_fit_segment_batch` reproduces
    (the tests compare them)."""
    if closed and ib <= ia:
        ids = np.concatenate((np.arange(ia, m), np.arange(0, ib + 1)))
        ss = np.concatenate((s[ia:], s[:ib + 1] + total))
    else:
        ids = np.arange(ia, ib + 1)
        ss = s[ia:ib + 1]
    pts = q[ids]
    p0, p1 = q[ia], q[ib]
    chord = float(np.linalg.norm(p1 - p0))
    span = max(ss[-1] - ss[0], 1e-12)
    u = (ss - ss[0]) / span
    lo, hi = 0.05 * chord, 0.6 * max(chord, span / 1.5)
    alpha = beta = chord / 3
    A = np.empty((2 * len(u), 2))
    for _ in range(3):
        om = 1 - u
        b0, b1, b2, b3 = om ** 3, 3 * u * om ** 2, 3 * u ** 2 * om, u ** 3
        rhs = pts - (b0 + b1)[:, None] * p0 - (b2 + b3)[:, None] * p1
        A[:, 0] = (b1[:, None] * t0).ravel()
        A[:, 1] = (-b2[:, None] * t1).ravel()
        sol, *_ = np.linalg.lstsq(A, rhs.ravel(), rcond=None)
        alpha, beta = (min(max(float(v), lo), hi) for v in sol)  # np.clip, on two floats
        cp = np.array([p0, p0 + alpha * t0, p1 - beta * t1, p1])
        # One Newton step of parameter correction (closest point) per pass.
        B0, B1, B2 = _bases(u)
        c, c1, c2 = B0 @ cp, B1 @ cp, B2 @ cp
        diff = c - pts
        f = _rowdot(diff, c1)
        fp = _rowdot(c1, c1) + _rowdot(diff, c2)
        u = np.clip(u - f / np.where(fp > 1e-12, fp, 1e-12), 0.0, 1.0)
        u[0], u[-1] = 0.0, 1.0
    c = _bases(u, 1)[0] @ cp
    return alpha, beta, (float(np.max(_rownorm(c - pts))) if len(pts) else 0.0)


def fit_root(points, closed: bool = False, tolerance: float = 0.15, max_knots: int = 40,
             required=(), spacing: float | None = None, min_radius: float = 0.0) -> tuple[Spline, np.ndarray]:
    """Least-squares C¹ cubic spline through a polyline with as few knots as fit it.

    Knots lie on the (resampled) polyline, with the polyline's smoothed tangent; the handle
    lengths of each segment are the least-squares fit of that stretch (with parameter
    correction). Segments whose largest deviation exceeds ``tolerance`` (mm) are split at their
    middle until all fit or ``max_knots`` is reached.

    Args:
        points: (M, 2) polyline, mm, in the direction of travel.
        closed: the polyline is a loop (first point not repeated).
        tolerance: largest allowed distance of the spline from the polyline, mm.
        max_knots: knot budget.
        required: arc lengths (mm from the start) where a knot must sit (e.g. at a junction).
        spacing: resampling step, mm (default tolerance-based).
        min_radius: smallest radius of curvature of the spline, mm (0: no limit). The polyline is
            first smoothed where it turns tighter (:func:`_limit_curvature`; the tolerance is then
            measured from the smoothed line), and segments still tighter after the least-squares
            fit get arc-like handles (:func:`_arc_handles`) or are split, beyond ``max_knots`` if
            need be: the radius wins over the knot budget. A hairpin narrower than 2·min_radius
            cannot be smoothed with its legs in place and stays tighter (check the result).

    Returns:
        (spline, required_knots): the Spline and the knot index of each ``required`` entry.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) < 2:
        raise ValueError("fit_root needs at least two points")
    raw = np.vstack([pts, pts[:1]]) if closed else pts
    length = float(_rownorm(np.diff(raw, axis=0)).sum())
    if length <= 1e-9:
        raise ValueError("fit_root needs a polyline of positive length")
    h = spacing or max(min(0.25, length / 16), 1e-3)
    q, s = _resample(pts, h, closed)
    if min_radius > 0:
        # Sample i keeps its index, so the required arc lengths still find their knots.
        q = _limit_curvature(q, closed, min_radius * (1.0 + SMOOTH_RADIUS_MARGIN))
        s = _cum(q)
        length = float(s[-1] + (np.linalg.norm(q[0] - q[-1]) if closed else 0.0))
    total = length
    tang = _tangents(q, s, window=max(1.0, 4 * h), closed=closed, total=total)
    req_in = [int(np.argmin(np.abs(s - float(r)))) for r in required]  # input order
    if closed:
        n0 = max(4, int(math.ceil(total / 20.0)))
        shift = min(req_in) if req_in else 0
        if shift:
            # Start the loop at a required knot so that it is knot 0.
            q = np.roll(q, -shift, axis=0)
            tang = np.roll(tang, -shift, axis=0)
            s = _cum(q)
        req_map = [(r - shift) % len(q) for r in req_in]
        base = np.r_[np.round(np.linspace(0, len(q), n0, endpoint=False)).astype(int),
                     np.asarray(req_map, dtype=int)]
    else:
        n0 = max(2, int(math.ceil(total / 20.0)) + 1)
        req_map = req_in
        base = np.r_[np.round(np.linspace(0, len(q) - 1, n0)).astype(int), np.asarray(req_map, dtype=int)]
    knots = np.unique(base % len(q))
    fixed = set()
    if min_radius > 0:
        # A segment much shorter than its tangents' smoothing window has tangents that disagree
        # with its chord: no handle lengths keep it wide. Keep knots at least 1 mm apart.
        gap = max(1, int(math.ceil(1.0 / h)))
        req_map = _snap_indices(req_map, gap, len(q), closed)
        fixed = set(int(r) for r in req_map) | (set() if closed else {0, len(q) - 1})
        knots = _spaced_knots(np.round(np.linspace(0, len(q) - (0 if closed else 1), n0,
                                                   endpoint=not closed)).astype(int) % len(q),
                              fixed, gap, len(q), closed)
    memo: dict = {}  # segment fits by their sample range: a split refits only its halves
    while True:
        d_plus, d_minus, err = _fit_segments(q, s, knots, tang[knots], closed, memo)
        bad = np.flatnonzero(err > tolerance)
        if bad.size == 0 or len(knots) >= max_knots:
            break
        new = []
        for a in bad:
            ia = knots[a]
            ib = knots[(a + 1) % len(knots)] if (closed or a + 1 < len(knots)) else len(q) - 1
            if closed and ib <= ia:
                ib += len(q)
            if ib - ia >= 2:
                new.append(((ia + ib) // 2) % len(q))
        if not new:
            break
        new = new[: max_knots - len(knots)]
        knots = np.unique(np.r_[knots, new])
    if min_radius > 0:
        knots, d_plus, d_minus = _repair_radius(q, s, knots, tang, d_plus, d_minus, closed, min_radius,
                                                max_knots=max(2 * max_knots, len(knots) + 8),
                                                fixed=fixed, gap=gap, memo=memo)
    ang = np.arctan2(tang[knots, 1], tang[knots, 0])
    spline = Spline(q[knots], ang, d_plus, d_minus, closed=closed)
    where = np.array([int(np.searchsorted(knots, r)) for r in req_map], dtype=int)
    return spline, where


def _snap_indices(idx, gap: int, n: int, closed: bool) -> list[int]:
    """Sample indices (input order kept) with any index closer than ``gap`` samples to an earlier
    kept one (or, open, to an end) moved onto it: two knots that close would make a sliver."""
    idx = [int(i) for i in idx]
    out = list(idx)
    kept: list[int] = [] if closed else [0, n - 1]
    for i in np.argsort(idx, kind="stable"):
        v = idx[i]
        near = [k for k in kept if min(abs(v - k), n - abs(v - k)) < gap] if closed else \
            [k for k in kept if abs(v - k) < gap]
        if near:
            out[i] = min(near, key=lambda k: abs(v - k))
        else:
            kept.append(v)
    return out


def _spaced_knots(base: np.ndarray, fixed: set[int], gap: int, n: int, closed: bool) -> np.ndarray:
    """Sorted knot sample indices: all ``fixed`` ones plus those of ``base`` at least ``gap``
    samples from every fixed one."""
    fx = np.array(sorted(fixed), dtype=int)
    keep = []
    for b in np.unique(base):
        if fx.size:
            d = np.abs(fx - b)
            if closed:
                d = np.minimum(d, n - d)
            if d.min() < gap:
                continue
        keep.append(int(b))
    return np.unique(np.r_[fx, np.asarray(keep, dtype=int)]).astype(int)


def _repair_radius(q, s, knots, tang, d_plus, d_minus, closed: bool, radius: float, max_knots: int,
                   fixed: set[int] = frozenset(), gap: int = 1, rounds: int = 8, memo: dict | None = None):
    """Give every segment tighter than ``radius`` (mm) arc-like handles, and split (at the middle
    sample) those where no handle lengths suffice; a segment too short to split loses one of its
    end knots (not a ``fixed`` one) instead. Returns knots, d_plus, d_minus."""
    d_plus, d_minus = d_plus.copy(), d_minus.copy()
    for _ in range(rounds):
        ang = np.arctan2(tang[knots, 1], tang[knots, 0])
        sp = Spline(q[knots], ang, d_plus, d_minus, closed=closed)
        bad = np.flatnonzero(_segment_min_radius(sp) < radius)
        if bad.size == 0:
            break
        split, drop = [], set()
        for a in bad:
            b = (a + 1) % len(knots)
            ia, ib = knots[a], knots[b]
            al, be, r = _arc_handles(q[ia], tang[ia], q[ib], tang[ib])
            if r >= radius:
                d_plus[a], d_minus[b] = al, be
                continue
            if closed and ib <= ia:
                ib += len(q)
            if ib - ia >= 2 * gap:
                split.append(((ia + ib) // 2) % len(q))
            else:
                free = [k for k in (knots[b], knots[a]) if int(k) not in fixed]
                if free:
                    drop.add(int(free[0]))
        if not split and not drop:
            continue
        if split and len(knots) >= max_knots and not drop:
            break
        knots = np.array([k for k in knots if int(k) not in drop], dtype=int)
        knots = np.unique(np.r_[knots, split[: max(0, max_knots - len(knots))]]).astype(int)
        d_plus, d_minus, _ = _fit_segments(q, s, knots, tang[knots], closed, memo)
    if not closed:
        d_minus[0] = d_plus[0]
        d_plus[-1] = d_minus[-1]
    return knots, d_plus, d_minus


# ==========================================================================================
# offset refinement (cheap: distances to the dense root polyline)


def _basis_columns(t: np.ndarray, derivs: int = 3) -> list[tuple[np.ndarray, ...]]:
    """The columns of :func:`_bases` (``bernstein(t, d)[:, j]``) as separate 1-D arrays, bit
    for bit: the same expressions, without writing an (M, 4) array."""
    s = 1.0 - t
    s3 = 3.0 * s
    s3s = s3 * s
    out = [(s * s * s, s3s * t, s3 * t * t, t * t * t)]
    if derivs > 1:
        t3 = 3.0 * t
        out.append((-s3s, s3 * (1.0 - t3), t3 * (2.0 - t3), t3 * t))
    if derivs > 2:
        out.append((6.0 * s, 18.0 * t - 12.0, 6.0 - 18.0 * t, 6.0 * t))
    return out


def _combine(b: tuple, c: tuple) -> np.ndarray:
    """``np.einsum("mj,mj->m", B, C)`` for columns ``b`` and ``c`` (4 arrays each), bit for
    bit: einsum adds the four products in order onto 0.0."""
    return (((0.0 + b[0] * c[0]) + b[1] * c[1]) + b[2] * c[2]) + b[3] * c[3]


def _local_foot(root: Spline, q: np.ndarray, u0: np.ndarray, iters: int = 5, copies: int = 1,
                cp: np.ndarray | None = None, first: tuple | None = None) -> np.ndarray:
    """(M, 2) root points nearest to ``q`` locally: Newton on (r(u) − q)·r'(u) = 0 from ``u0``,
    steps capped at 1/4 segment (as :func:`geometry.families._foot_parameters`, with the
    control points evaluated once). ``q`` may be ``copies`` blocks that all start from the
    same ``u0`` (one per offset distance): the first step's root points and derivatives are
    then evaluated once (the evaluation is per point). ``cp``: the root's control points;
    ``first``: (r, r', r'') at ``u0`` when the caller has them.

    The iteration runs on x and y columns (einsum's arithmetic, written out per coordinate),
    which is the same per point and about twice as fast on these short arrays."""
    cp = root.control_points() if cp is None else cp
    S = root.n_segments
    cx = [np.ascontiguousarray(cp[:, j, 0]) for j in range(4)]
    cy = [np.ascontiguousarray(cp[:, j, 1]) for j in range(4)]
    qx, qy = q[:, 0], q[:, 1]
    u = np.asarray(u0, dtype=float).copy()
    for _ in range(iters + 1):
        if _ == 0 and first is not None:
            rx, ry = first[0][:, 0], first[0][:, 1]
            d1x, d1y = first[1][:, 0], first[1][:, 1]
            d2x, d2y = first[2][:, 0], first[2][:, 1]
        else:
            seg = np.minimum(np.floor(u).astype(int), S - 1)
            t = u - seg
            gx = tuple(c[seg] for c in cx)
            gy = tuple(c[seg] for c in cy)
            if _ == iters:
                b0 = _basis_columns(t, 1)[0]
                return np.column_stack([_combine(b0, gx), _combine(b0, gy)])
            b0, b1, b2 = _basis_columns(t)
            rx, ry = _combine(b0, gx), _combine(b0, gy)
            d1x, d1y = _combine(b1, gx), _combine(b1, gy)
            d2x, d2y = _combine(b2, gx), _combine(b2, gy)
        if _ == 0 and copies > 1:
            rx, ry, d1x, d1y, d2x, d2y = (np.tile(a, copies) for a in (rx, ry, d1x, d1y, d2x, d2y))
            u = np.tile(u, copies)
        dx, dy = rx - qx, ry - qy
        f = (0.0 + dx * d1x) + dy * d1y  # np.sum(diff * d1, axis=1)
        sp2 = (0.0 + d1x * d1x) + d1y * d1y
        fp = sp2 + ((0.0 + dx * d2x) + dy * d2y)
        fp = np.where(fp > 0.1 * sp2, fp, sp2 + 1e-300)
        u = u - np.clip(f / fp, -0.25, 0.25)
        u = np.mod(u, S) if root.closed else np.clip(u, 0.0, S)
    return np.column_stack([rx, ry])


class _Offsets:
    """Control points of a root's Tiller–Hansen offsets (:func:`geometry.families.offset_spline`)
    without building each offset spline: the turns, tangents and normals do not depend on the
    distance and are computed once; the per-distance arithmetic is the same, operation for
    operation, so the control points are bit-identical to ``offset_spline(root, d).control_points()``."""

    def __init__(self, root: Spline) -> None:
        self.root = root
        self.a, self.b, alpha, beta, _, _ = _polygon_turns(root)
        self.tan_a, self.tan_b = np.tan(0.5 * alpha), np.tan(0.5 * beta)
        self.nrm = root.normals()
        self.tng = root.tangents()  # offsets keep the root's angles, so its tangents

    def control_points(self, d: float) -> np.ndarray:
        """(S, 4, 2) control points (mm) of the offset at signed distance ``d`` mm."""
        root, a, b, tng = self.root, self.a, self.b, self.tng
        d = float(d)
        if d == 0.0:
            knots, d_plus, d_minus = root.knots, root.d_plus, root.d_minus
        else:
            d_plus = root.d_plus.copy()
            d_minus = root.d_minus.copy()
            d_plus[a] = root.d_plus[a] - d * self.tan_a
            d_minus[b] = root.d_minus[b] - d * self.tan_b
            knots = root.knots + d * self.nrm
        cp = np.empty((len(a), 4, 2))
        cp[:, 0] = knots[a]
        cp[:, 1] = knots[a] + d_plus[a, None] * tng[a]
        cp[:, 2] = knots[b] - d_minus[b, None] * tng[b]
        cp[:, 3] = knots[b]
        return cp

    def control_points_at(self, ds: np.ndarray, segs: np.ndarray) -> np.ndarray:
        """(D, len(segs), 4, 2) control points (mm) of segments ``segs`` of the offsets at signed
        distances ``ds`` (mm, none 0): :meth:`control_points` for all of them at once (the
        same operations, broadcast)."""
        root, tng = self.root, self.tng
        a, b = self.a[segs], self.b[segs]
        dd = ds[:, None]
        ka = root.knots[a] + dd[:, :, None] * self.nrm[a]
        kb = root.knots[b] + dd[:, :, None] * self.nrm[b]
        d_plus = root.d_plus[a] - dd * self.tan_a[segs]
        d_minus = root.d_minus[b] - dd * self.tan_b[segs]
        cp = np.empty((len(ds), len(segs), 4, 2))
        cp[:, :, 0] = ka
        cp[:, :, 1] = ka + d_plus[:, :, None] * tng[a]
        cp[:, :, 2] = kb - d_minus[:, :, None] * tng[b]
        cp[:, :, 3] = kb
        return cp

    def spline(self, d: float) -> Spline:
        """``offset_spline(root, d)``, bit for bit (mm)."""
        root = self.root
        d = float(d)
        if d == 0.0:
            return root.copy()
        d_plus = root.d_plus.copy()
        d_minus = root.d_minus.copy()
        d_plus[self.a] = root.d_plus[self.a] - d * self.tan_a
        d_minus[self.b] = root.d_minus[self.b] - d * self.tan_b
        return Spline(root.knots + d * self.nrm, root.angles.copy(), d_plus, d_minus, root.closed,
                      root.fixed_tangent.copy(), root.fixed_knot.copy())


def _split_param(u: np.ndarray, S: int, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Segment and local parameter of global parameters ``u`` (``Spline._split_param``)."""
    u = np.mod(u, S) if closed else np.clip(u, 0.0, S)
    seg = np.minimum(np.floor(u).astype(int), S - 1)
    return seg, u - seg


def _columns(cp: np.ndarray, seg: np.ndarray) -> tuple[list, list]:
    """The x and y control point columns (4 arrays each, mm) of segments ``seg`` of ``cp``."""
    return ([np.ascontiguousarray(cp[:, j, 0])[seg] for j in range(4)],
            [np.ascontiguousarray(cp[:, j, 1])[seg] for j in range(4)])


def _evaluate_cp(cp: np.ndarray, closed: bool, u: np.ndarray) -> np.ndarray:
    """``Spline.evaluate(u)`` (mm) of the spline with control points ``cp`` (S, 4, 2), bit for
    bit, for 1-D ``u`` (einsum's arithmetic on x/y columns): callers keep the control points of
    splines they evaluate often."""
    seg, t = _split_param(np.asarray(u, dtype=float), len(cp), closed)
    gx, gy = _columns(cp, seg)
    b0 = _basis_columns(t, 1)[0]
    return np.column_stack([_combine(b0, gx), _combine(b0, gy)])


def _curvature_cp(cp: np.ndarray, closed: bool, u: np.ndarray) -> np.ndarray:
    """``Spline.curvature(u)`` (1/mm) of the spline with control points ``cp``, bit for bit, for
    1-D ``u``."""
    seg, t = _split_param(np.asarray(u, dtype=float), len(cp), closed)
    gx, gy = _columns(cp, seg)
    _, b1, b2 = _basis_columns(t)
    d1 = np.column_stack([_combine(b1, gx), _combine(b1, gy)])
    d2 = np.column_stack([_combine(b2, gx), _combine(b2, gy)])
    return curvature_from_derivatives(d1, d2)


class _OffsetCache:
    """Offset splines and control points of a family set's offsets, built once for the passes
    that read them all (span radius check, strands); keyed by root object and offset."""

    def __init__(self) -> None:
        self._roots: dict[int, tuple[Spline, _Offsets]] = {}
        self._offsets: dict[tuple[int, int], tuple[Spline, np.ndarray]] = {}

    def get(self, fam: Family, k: int) -> tuple[Spline, np.ndarray]:
        """(offset spline, its control points (S, 4, 2) mm) of offset ``k`` of ``fam``."""
        key = (id(fam.root), int(k))
        hit = self._offsets.get(key)
        if hit is None:
            got = self._roots.get(id(fam.root))
            if got is None or got[0] is not fam.root:
                got = (fam.root, _Offsets(fam.root))
                self._roots[id(fam.root)] = got
            d = fam.distance(k)
            hit = (got[1].spline(d), got[1].control_points(d))
            self._offsets[key] = hit
        return hit


def _offset_values(root: Spline, ds: np.ndarray, seg: np.ndarray, B0: np.ndarray, rows: np.ndarray,
                   which: np.ndarray) -> np.ndarray:
    """(P, 2) points (mm) of offsets at distances ``ds[which]`` (mm) at the parameters ``rows``
    (indices into the segments ``seg`` and position basis ``B0`` of some parameters u): what
    ``offset_spline(root, d).evaluate(u)`` gives there, bit for bit, without building the
    offset splines (:class:`_Offsets`; einsum's arithmetic per point, on x/y columns)."""
    used, local = np.unique(seg, return_inverse=True)
    ocp = _Offsets(root).control_points_at(np.asarray(ds, dtype=float), used)  # (D, U, 4, 2)
    b = tuple(B0[rows, j] for j in range(4))
    at = local.ravel()[rows]
    return np.column_stack([_combine(b, [ocp[:, :, j, 0][which, at] for j in range(4)]),
                            _combine(b, [ocp[:, :, j, 1][which, at] for j in range(4)])])


def _offset_points(root: Spline, distances: list[float], u: np.ndarray) -> list[np.ndarray]:
    """``[offset_spline(root, d).evaluate(u) for d in distances]`` (mm), bit for bit, with the
    segment split and Bernstein basis computed once (see :func:`_offset_values`)."""
    if len(distances) == 0:
        return []
    seg, t = root._split_param(np.asarray(u, dtype=float).ravel())
    D, M = len(distances), len(seg)
    pts = _offset_values(root, np.asarray(distances, dtype=float), seg, _bases(t, 1)[0],
                         np.tile(np.arange(M), D), np.repeat(np.arange(D), M))
    return list(pts.reshape(D, M, 2))


def _segment_offset_errors(root: Spline, distances, n: int = 9, r_min: float = 0.0,
                           segments: np.ndarray | None = None) -> np.ndarray:
    """(S,) largest |distance to root - |d|| over the given signed offset distances, mm;
    segments where an offset folds (d κ ≥ 0.9) are skipped, and with ``r_min`` > 0 (mm) also
    those where it turns tighter than r_min (1/|κ| − d < r_min on the inside of a turn): the
    packer keeps no span there, so their accuracy does not matter. The distance is to the
    root's *local* foot point (Newton from the same parameter, as Tiller–Hansen keeps the knot
    correspondence), not to the nearest root point: an offset wider than the member comes
    closer to another stretch of the same root, which is no offset error and must not split.
    A Tiller–Hansen offset segment depends on its own root segment only, so ``segments``
    restricts the check to those (the others report 0)."""
    S = root.n_segments
    segs = np.arange(S) if segments is None else np.asarray(segments, dtype=int)
    t = np.linspace(0.0, 1.0, n)
    u = (segs[:, None] + t[None, :]).ravel()
    u = np.minimum(u, np.repeat(segs + 1.0 - 1e-9, n))
    m = len(segs)
    cp = root.control_points()
    # The root's points and derivatives at u serve its curvature, the offsets' points (same
    # basis) and the foot points' first Newton step.
    seg, tt = _split_param(u, S, root.closed)
    B0, B1, B2 = _bases(tt)
    c = cp[seg]
    first = tuple(np.einsum("mj,mjd->md", B, c) for B in (B0, B1, B2))
    kappa = curvature_from_derivatives(first[1], first[2]).reshape(m, n)
    ds = np.array([float(d) for d in distances if d != 0])
    err = np.zeros(S)
    if not ds.size or m == 0:
        return err
    D = len(ds)
    folded = np.any(ds[:, None, None] * kappa >= np.minimum(0.9, 1.0 - r_min * np.abs(kappa)), axis=2)
    # Only the (offset, segment) pairs that count are measured: each point's foot is its own.
    pairs = np.flatnonzero(~folded.ravel())
    e = np.zeros(D * m)
    if pairs.size:
        rows = ((pairs % m)[:, None] * n + np.arange(n)).ravel()
        which = np.repeat(pairs // m, n)
        q = _offset_values(root, ds, seg, B0, rows, which)
        foot = _local_foot(root, q, u[rows], cp=cp, first=tuple(v[rows] for v in first))
        dist = _rownorm(q - foot).reshape(len(pairs), n)
        e[pairs] = np.abs(dist - np.abs(ds)[pairs // m, None]).max(axis=1)
    err[segs] = np.maximum(0.0, e.reshape(D, m)).max(axis=0)
    return err


_HALF_B0 = bernstein(np.array([0.5]), 0)[0]
_HALF_B1 = bernstein(np.array([0.5]), 1)[0]


def _split_halves(root: Spline, segments) -> tuple[Spline, np.ndarray]:
    """``geometry.families.split_segments(root, segments)`` (every listed segment split at
    t = 1/2), bit for bit, in one pass: splitting one segment changes only its own handles, so
    all splits read the original control points, and ``(4,) @ (S, 4, 2)`` gives the same dot
    products as one ``Spline.split`` per segment. Returns the spline and the new index of
    every original knot."""
    segs = np.array(sorted({int(x) for x in segments}), dtype=int)
    n = root.n_knots
    if segs.size == 0:
        return root, np.arange(n)
    cp = root.control_points()[segs]
    x = np.matmul(_HALF_B0, cp)
    d1 = np.matmul(_HALF_B1, cp)
    speed = np.hypot(d1[:, 0], d1[:, 1])
    if np.any(speed == 0.0):
        raise ValueError("cannot split at a zero-speed point")
    d_plus = root.d_plus.copy()
    d_minus = root.d_minus.copy()
    d_plus[segs] *= 0.5
    d_minus[(segs + 1) % n] *= 1.0 - 0.5
    at = segs + 1  # np.insert places every new knot before the old knot segs + 1
    knots = np.insert(root.knots, at, x, axis=0)
    angles = np.insert(root.angles, at, np.arctan2(d1[:, 1], d1[:, 0]))
    new_plus = np.insert(d_plus, at, speed * (1.0 - 0.5) / 3.0)
    new_minus = np.insert(d_minus, at, speed * 0.5 / 3.0)
    out = Spline(knots, angles, new_plus, new_minus, root.closed,
                 np.insert(root.fixed_tangent, at, False), np.insert(root.fixed_knot, at, False))
    mapping = np.arange(n) + np.searchsorted(segs, np.arange(n), side="left")
    return out, mapping


def _refine_root(root: Spline, distances, tol: float, max_rounds: int = 4,
                 frozen: set[int] | None = None, r_min: float = 0.0,
                 step: float | None = None) -> tuple[Spline, np.ndarray]:
    """Split root segments at t=1/2 until offsets at ``distances`` are within ``tol`` mm.
    ``frozen`` segments (shared with another family) are never split. With ``r_min`` > 0 (mm)
    every offset ``step`` mm apart out to the largest |distance| is checked, each only where
    it keeps a radius ≥ r_min (elsewhere the packer drops it anyway): the inner offsets of a
    bend no longer force splits. Returns the root and the new index of every original knot."""
    if r_min > 0 and step:
        lo, hi = min(min(distances), 0.0), max(max(distances), 0.0)
        distances = [k * step for k in range(int(math.floor(lo / step + 1e-9)), int(math.ceil(hi / step - 1e-9)) + 1)
                     if k != 0]
    where = np.arange(root.n_knots)
    frozen_knots = set() if not frozen else {int(k) for k in frozen}  # knot index of frozen seg start
    # Segments to (re)check: all but the frozen ones (never split, so their errors do not
    # matter), then only the halves of those just split.
    check = None if not frozen_knots else np.array(
        [i for i in range(root.n_segments) if i not in frozen_knots], dtype=int)
    for _ in range(max_rounds):
        err = _segment_offset_errors(root, distances, r_min=r_min, segments=check)
        bad = [int(s) for s in np.flatnonzero(err > tol) if int(s) not in frozen_knots]
        if not bad:
            break
        root, mapping = _split_halves(root, bad)
        where = mapping[where]
        frozen_knots = {int(mapping[k]) for k in frozen_knots}
        check = np.array(sorted({int(mapping[b]) + i for b in bad for i in (0, 1)}), dtype=int)
    return root, where


# ==========================================================================================
# packing


@dataclass
class _Candidate:
    family: Family
    order: list[int]
    source: str
    filter_field: bool = True
    links: list[tuple[int, str, int, bool]] = dc_field(default_factory=list)  # (my knot, other id, knot, rev)
    cos_limit: float | None = None  # alignment filter threshold (cos of angle); None: max_misalignment


@dataclass
class _Samples:
    """Kept road samples: xy (M, 2) mm and the offset each belongs to ("<family id> k=<k>")."""

    xy: np.ndarray
    owner: np.ndarray


def _tree(pts: np.ndarray) -> cKDTree:
    """KD-tree for nearest-distance queries (k = 1): sliding-midpoint splits and uncompacted
    nodes build in about 2/5 of the time of the default (median splits, compact nodes) and
    query a little faster; nearest distances do not depend on the tree's shape. (The packer's
    own tree, which also answers 16-nearest queries, keeps the shape it always had: which of
    two equally distant samples comes 16th depends on it.)"""
    return cKDTree(pts, balanced_tree=False, compact_nodes=False)


class _TreeStack:
    """KD-trees over a growing point set (mm), merged like a binary counter (a new tree
    absorbs every tree not larger than it), so adding points costs O(log n) rebuilds of their
    share instead of one rebuild of the whole set. A point is free of the set iff it is free
    of every tree: the same pair distances decide as with one tree of all points."""

    def __init__(self) -> None:
        self.trees: list[cKDTree] = []

    def add(self, pts: np.ndarray) -> None:
        while self.trees and self.trees[-1].n <= len(pts):
            pts = np.vstack([self.trees.pop().data, pts])
        self.trees.append(_tree(pts))

    def free(self, xy: np.ndarray, thr: float) -> np.ndarray:
        """(M,) True where a point has no set point closer than ``thr`` mm."""
        ok = np.ones(len(xy), dtype=bool)
        for tree in self.trees:
            if not ok.any():
                break
            dist, _ = tree.query(xy[ok], distance_upper_bound=thr)
            sub = ok.copy()
            sub[ok] = dist >= thr
            ok = sub
        return ok


class _Packer:
    """Places candidate families one after another, keeping only free, inside, aligned road."""

    def __init__(self, polygon, opts: SeedOptions, field):
        self.opts = opts
        self.field = field
        self.polygon = polygon
        self.inner = polygon.buffer(-opts.margin, join_style="mitre") if opts.margin > 0 else polygon
        shapely.prepare(self.inner)
        self.h = opts.w / 3
        self.pts = np.zeros((0, 2))
        self._owner_ids: dict[str, int] = {}  # offset ("<family id> k=<k>") -> small int
        self.owner_id = np.zeros(0, dtype=np.int64)  # offset of every sample, as those ints
        self.tree: cKDTree | None = None
        self.cos_mis = math.cos(opts.max_misalignment)
        self._grids: dict[str, tuple] = {}
        self._samples: dict[tuple[str, int], tuple] = {}
        self._means: dict[tuple[str, int], tuple] = {}  # (family id, k) -> _alignment_means
        self._blocked: dict[tuple[str, int], np.ndarray] = {}  # (family id, k) -> samples found blocked

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Distance (mm) from points to the nearest kept road centre line sample."""
        if self.tree is None:
            return np.full(len(xy), np.inf)
        d, _ = self.tree.query(xy)
        return d

    def _grid(self, root: Spline, dmax: float):
        """One parameter grid for all offsets of a family, about h apart on the farthest
        offset: segment s gets ceil((L_s + dmax·turn_s) / h) samples. Returns (u, seg, t)."""
        lengths = np.maximum(root.segment_lengths(), 1e-9)
        cp = root.control_points()
        legs = np.diff(cp, axis=1)
        ang = np.arctan2(legs[..., 1], legs[..., 0])
        turn = np.abs(np.mod(np.diff(ang, axis=1) + np.pi, 2 * np.pi) - np.pi).sum(axis=1)
        counts = np.maximum(2, np.ceil((lengths + dmax * turn) / self.h).astype(int))
        seg = np.repeat(np.arange(root.n_segments), counts)
        first = np.repeat(np.cumsum(counts) - counts, counts)
        t = (np.arange(counts.sum()) - first) / np.repeat(counts, counts)
        dt = 1.0 / np.repeat(counts, counts)
        if not root.closed:
            seg = np.append(seg, root.n_segments - 1)
            t = np.append(t, 1.0)
            dt = np.append(dt, 0.0)
        return seg + t, seg, t, dt

    def _wide_enough(self, ocp: np.ndarray, o1: np.ndarray, o2: np.ndarray, Bm: tuple,
                     closed: bool) -> np.ndarray:
        """Samples where the offset's radius of curvature is at least ``opts.span_radius`` at
        the sample and half way to both neighbours (so the whole stretch between two kept
        samples is checked, not only its ends); ``Bm``: the first and second derivative
        Bernstein bases at the half-way parameters (the family's, see :meth:`_family_grid`)."""
        r_req = self.opts.span_radius
        k_at = np.abs(curvature_from_derivatives(o1, o2))
        k_mid = np.abs(curvature_from_derivatives(np.einsum("mj,mjd->md", Bm[0], ocp),
                                                  np.einsum("mj,mjd->md", Bm[1], ocp)))
        with np.errstate(invalid="ignore"):
            ok_at = np.isfinite(k_at) & (k_at * r_req <= 1.0)
            ok_mid = np.isfinite(k_mid) & (k_mid * r_req <= 1.0)
        prev = np.roll(ok_mid, 1)
        if not closed:
            prev[0] = True
        return ok_at & ok_mid & prev

    def _family_grid(self, fam: Family, kmax: int) -> np.ndarray:
        """The sample parameters u of ``fam`` (see :meth:`_grid`), for offsets up to ``kmax``;
        cached per family, as a family is placed up to three times (two rounds, plug)."""
        hit = self._grids.get(fam.id)
        # Ids are not unique over a packer's life: the field fill names a candidate by the count of
        # families added so far, so a rejected candidate's id comes back on the next, different
        # family. Every cache below is keyed by id, so a family whose root differs from the cached
        # one's (shape or closedness) starts afresh; identical geometry keeps the caches.
        cps = fam.root.control_points()
        if hit is not None and (hit[-1][0] != fam.root.closed or not np.array_equal(hit[-1][1], cps)):
            hit = None
        if hit is None or hit[0] < kmax:
            u, seg, t, dt = self._grid(fam.root, kmax * self.opts.w)
            B = _bases(t)
            rcp = fam.root.control_points()[seg]
            r1 = np.einsum("mj,mjd->md", B[1], rcp)
            kappa = curvature_from_derivatives(r1, np.einsum("mj,mjd->md", B[2], rcp))
            tm = t + 0.5 * dt
            hit = (kmax, u, seg, t, dt, B, r1, kappa, _bases(tm)[1:], _Offsets(fam.root), (fam.root.closed, cps))
            self._grids[fam.id] = hit
            self._samples = {key: v for key, v in self._samples.items() if key[0] != fam.id}
            self._means = {key: v for key, v in self._means.items() if key[0] != fam.id}
            self._blocked = {key: v for key, v in self._blocked.items() if key[0] != fam.id}
        return hit[1]

    def _prepare(self, fam: Family, ks, means: bool) -> None:
        """Compute :meth:`_offset_samples` (and, with ``means``, the alignment means of
        :meth:`_aligned`) of every offset in ``ks`` not cached yet, all in one go: skeleton
        families are placed up to three times and the last pass tries every offset, so none is
        wasted. Every value is per sample, so each offset's arrays are what one call gives."""
        _kmax, _u, seg, _t, _dt, (B0, B1, B2), r1, kappa, Bm, offs, _root = self._grids[fam.id]
        todo = [int(k) for k in ks if (fam.id, int(k)) not in self._samples]
        if len(todo) > 1:
            ds = np.array([fam.distance(k) for k in todo])
            S = fam.root.n_segments
            # The offset at 0 is the root itself (control_points(0.0) adds no -0.0 to a knot).
            cps = offs.control_points_at(np.where(ds == 0, 1.0, ds), np.arange(S))
            for i in np.flatnonzero(ds == 0):
                cps[i] = offs.control_points(0.0)
            K, M = len(todo), len(seg)
            # Control point columns (K, M) per sample; the bases' columns broadcast over the
            # offsets: einsum's arithmetic per point, on contiguous arrays.
            gx = [np.ascontiguousarray(cps[:, :, j, 0])[:, seg] for j in range(4)]
            gy = [np.ascontiguousarray(cps[:, :, j, 1])[:, seg] for j in range(4)]

            def evaluate(B):
                b = tuple(B[:, j] for j in range(4))
                return np.stack([_combine(b, gx), _combine(b, gy)], axis=-1)

            xy, o1 = evaluate(B0), evaluate(B1)
            keep = shapely.contains_xy(self.inner, xy[..., 0], xy[..., 1])
            dk = ds[:, None]
            unfolded = ~(dk * kappa >= 0.95) & (_rowdot(r1, o1) > 0)
            keep = np.where(dk != 0, keep & unfolded, keep)
            if self.opts.span_radius > 0:
                o2 = evaluate(B2).reshape(K * M, 2)
                mids = (evaluate(Bm[0]).reshape(K * M, 2), evaluate(Bm[1]).reshape(K * M, 2))
                keep &= self._wide_enough_rows(o1.reshape(K * M, 2), o2, mids, K, fam.closed)
            for i, k in enumerate(todo):
                self._samples[(fam.id, k)] = (xy[i], o1[i], keep[i])
        if means and self.field is not None:
            todo = [int(k) for k in ks if (fam.id, int(k)) not in self._means and (fam.id, int(k)) in self._samples]
            if len(todo) > 1:
                got = self._alignment_means_rows([self._samples[(fam.id, k)][1] for k in todo],
                                                 [self._samples[(fam.id, k)][0] for k in todo], fam.closed)
                for k, hit in zip(todo, got):
                    self._means[(fam.id, k)] = hit

    def _wide_enough_rows(self, o1: np.ndarray, o2: np.ndarray, mids: tuple, K: int, closed: bool) -> np.ndarray:
        """:meth:`_wide_enough` of K offsets at once: derivatives (K·M, 2) at the samples and
        half way (``mids``); returns (K, M)."""
        r_req = self.opts.span_radius
        k_at = np.abs(curvature_from_derivatives(o1, o2)).reshape(K, -1)
        k_mid = np.abs(curvature_from_derivatives(*mids)).reshape(K, -1)
        with np.errstate(invalid="ignore"):
            ok_at = np.isfinite(k_at) & (k_at * r_req <= 1.0)
            ok_mid = np.isfinite(k_mid) & (k_mid * r_req <= 1.0)
        prev = np.roll(ok_mid, 1, axis=1)
        if not closed:
            prev[:, 0] = True
        return ok_at & ok_mid & prev

    def _offset_samples(self, fam: Family, k: int):
        """(xy, tangent, ok) of offset k on the family's grid: positions and derivatives (mm)
        and where the road may go whatever else is kept (inside the slice, not folded, radius
        at least ``opts.span_radius``); cached per (family, k)."""
        hit = self._samples.get((fam.id, k))
        if hit is not None:
            return hit
        _kmax, _u, seg, _t, _dt, (B0, B1, B2), r1, kappa, Bm, offs, _root = self._grids[fam.id]
        d = fam.distance(k)
        ocp = offs.control_points(d)[seg]
        xy = np.einsum("mj,mjd->md", B0, ocp)
        o1 = np.einsum("mj,mjd->md", B1, ocp)
        keep = shapely.contains_xy(self.inner, xy[:, 0], xy[:, 1])
        if d != 0:
            keep &= ~(d * kappa >= 0.95) & (_rowdot(r1, o1) > 0)
        if self.opts.span_radius > 0 and keep.any():
            keep &= self._wide_enough(ocp, o1, np.einsum("mj,mjd->md", B2, ocp), Bm, fam.closed)
        self._samples[(fam.id, k)] = (xy, o1, keep)
        return xy, o1, keep

    def place(self, cand: _Candidate, give_up: int = 2, min_length: float | None = None,
              prior: dict | None = None):
        """Try every offset of the candidate; returns (spans {k: [(u0, u1, full)]}, kept length mm,
        new kept samples).

        min_length: shortest piece kept, mm (default ``opts.piece_min``).
        prior: spans of this family committed by an earlier call ({k: [(u0, u1, full)]}); they
            are kept as they are, may grow into free room at their ends, and are included in the
            returned spans (the length and samples returned count only the new road)."""
        fam = cand.family
        root = fam.root
        w = self.opts.w
        thr = (1.0 - self.opts.overlap_tolerance) * w
        piece_min = self.opts.piece_min if min_length is None else float(min_length)
        spans: dict[int, list[tuple[float, float, bool]]] = {}
        kept_pts: list[np.ndarray] = []
        kept_own: list[np.ndarray] = []
        # Samples of the offsets kept so far in this call are obstacles too. Those committed
        # before (prior pieces) are in the packer's tree already and block there, so only the
        # fresh ones go into fam_trees; the committed ones are checked again only where the
        # packer's verdict came from 16 nearest samples all of the growing offset's own.
        fam_trees = _TreeStack()
        fam_old: list[np.ndarray] = []
        old_tree: cKDTree | None = None
        total = 0.0
        misses = {1: 0, -1: 0}
        u = self._family_grid(fam, max(abs(k) for k in cand.order))
        if cand.source != "field":  # a field family is placed once and may give up early
            self._prepare(fam, cand.order, means=cand.filter_field)
        for k in cand.order:
            side = 1 if k >= 0 else -1
            if k != 0 and misses[side] >= give_up:
                continue
            key = f"{fam.id} k={k}"
            grow = bool(prior and prior.get(k))  # own committed pieces are no obstacle to their growing
            xy, o1, keep = self._offset_samples(fam, k)
            old = _span_mask(u, prior.get(k, []), root.n_segments, fam.closed) if prior else None
            # Every test is per sample, so the cheap alignment one goes first and the KD-tree
            # queries see only the samples still in; samples of the pieces committed before
            # are kept whatever the tests say, so they are not tested.
            keep = keep.copy() if old is None else keep & ~old
            if self.field is not None and cand.filter_field and keep.any():
                keep &= self._aligned(o1, xy, fam.closed, cand.cos_limit, cache=(fam.id, k))
            if self.tree is not None and keep.any():
                if grow:
                    sub = keep.copy()
                    free, unsure = self._free_growing(xy[keep], thr, key)
                    if unsure.any() and fam_old:
                        if old_tree is None or old_tree.n != sum(len(p) for p in fam_old):
                            old_tree = _tree(np.vstack(fam_old))
                        rows = np.flatnonzero(unsure)
                        free[rows] = old_tree.query(xy[keep][rows], distance_upper_bound=thr)[0] >= thr
                    sub[keep] = free
                    keep = sub
                else:
                    keep = self._free_cached(fam.id, k, xy, keep, thr)
            if fam_trees.trees and keep.any():
                sub = keep.copy()
                sub[keep] = fam_trees.free(xy[keep], thr)
                keep = sub
            if old is not None:
                keep |= old
            pieces = _runs(keep, fam.closed)
            step = _rownorm(np.diff(np.vstack([xy, xy[:1]]) if fam.closed else xy, axis=0))
            good = []
            for a, b, full in pieces:
                idx = np.arange(a, b + 1 + (len(u) if b < a else 0)) % len(u)
                length = float(step[idx[:-1]].sum()) if not full else float(step.sum())
                if length >= piece_min or (old is not None and old[idx].any()):
                    good.append((a, b, full, length, idx))
            if not good:
                if k != 0:
                    misses[side] += 1
                continue
            misses[side] = 0
            S = root.n_segments
            spans[k] = []
            new_pts, old_pts = [], []
            for a, b, full, length, idx in good:
                if full:
                    spans[k].append((0.0, float(S), True))
                else:
                    u0, u1 = float(u[a]), float(u[b])
                    if fam.closed and u1 <= u0:
                        u1 += S
                    spans[k].append((u0, u1, False))
                fresh = idx if old is None else idx[~old[idx]]
                total += length if old is None else length * len(fresh) / max(len(idx), 1)
                if len(fresh):
                    new_pts.append(xy[fresh])
                if old is not None and len(fresh) < len(idx):
                    old_pts.append(xy[idx[old[idx]]])
                kept_pts.append(xy[fresh])
                kept_own.append(np.full(len(fresh), key, dtype=object))
            if new_pts:
                fam_trees.add(np.vstack(new_pts))
            fam_old += old_pts
        if not kept_pts:
            return spans, total, _Samples(np.zeros((0, 2)), np.zeros(0, dtype=object))
        return spans, total, _Samples(np.vstack(kept_pts), np.concatenate(kept_own))

    def _free_cached(self, fid: str, k: int, xy: np.ndarray, keep: np.ndarray, thr: float) -> np.ndarray:
        """``keep`` less the samples of offset k of family ``fid`` within ``thr`` mm of a committed
        sample. Committed samples are never removed, so a sample found blocked stays blocked:
        those are remembered per offset and not queried again (plain distance queries only; a
        growing offset's own samples are skipped by :meth:`_free`, which is not monotone)."""
        blocked = self._blocked.get((fid, k))
        if blocked is not None:
            keep = keep & ~blocked
            if not keep.any():
                return keep
        sub = keep.copy()
        sub[keep] = self._free(xy[keep], thr)
        now = keep & ~sub
        self._blocked[(fid, k)] = now if blocked is None else (now | blocked)
        return sub

    def _aligned(self, tv: np.ndarray, xy: np.ndarray, closed: bool, cos_limit: float | None = None,
                 cache: tuple[str, int] | None = None) -> np.ndarray:
        """Samples where the road runs within max_misalignment of the field, judged on the mean
        |t·v| over ±2 w of road (TOO fields are noisy cell by cell; a road is not broken for
        one stray cell; a misaligned patch shorter than about w never opens a gap). Misaligned
        stretches shorter than ``misaligned_keep`` w are kept too.

        cache: (family id, k) when ``tv``, ``xy`` are that offset's :meth:`_offset_samples`: the
        windowed means (which do not depend on ``cos_limit``) are then kept with them, as a family
        is placed up to three times."""
        hit = self._means.get(cache) if cache is not None else None
        if hit is None:
            hit = self._alignment_means(tv, xy, closed)
            if cache is not None:
                self._means[cache] = hit
        mean, s = hit
        n = len(xy)
        w = self.opts.w
        ok3 = mean >= (self.cos_mis if cos_limit is None else cos_limit)
        if self.opts.misaligned_keep <= 0:
            # No stretch is shorter than 0 w (arc lengths never decrease): nothing to keep.
            return ok3[n:2 * n].copy() if closed else ok3
        if closed:
            ok = ok3[n:2 * n].copy()
            s_loc = s[n:2 * n + 1] - s[n]
        else:
            ok = ok3
            s_loc = s
        for a0, b0, full in _runs(~ok, closed):
            if full:
                continue
            idx = np.arange(a0, b0 + 1 + (n if b0 < a0 else 0))
            seg_len = s_loc[np.minimum(idx[-1] + 1, len(s_loc) - 1)] - s_loc[idx[0]] if b0 >= a0 else \
                (s_loc[-1] - s_loc[a0]) + s_loc[min(b0 + 1, len(s_loc) - 1)]
            if seg_len < self.opts.misaligned_keep * w:
                ok[idx % n] = True
        return ok

    def _alignment_means_rows(self, tvs: list, xys: list, closed: bool) -> list:
        """:meth:`_alignment_means` of several offsets of one family (same sample count): the
        field is looked up once for all of them."""
        K, M = len(xys), len(xys[0])
        tv = np.concatenate(tvs)
        xy = np.concatenate(xys)
        tv = tv / np.maximum(_rownorm(tv)[:, None], 1e-12)
        a_all = np.abs(_rowdot(tv, self.field.direction(xy))).reshape(K, M)
        return [self._windowed_means(a_all[i], xys[i], closed) for i in range(K)]

    def _windowed_means(self, a: np.ndarray, xy: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
        """The ±2 w windowed means of the alignments ``a`` (|t·v| per sample) along the road
        ``xy`` (mm), and its arc length; see :meth:`_alignment_means`."""
        w = self.opts.w
        if closed:  # unroll one period on each side
            xy3 = np.vstack([xy, xy, xy])
            a3 = np.concatenate((a, a, a))
        else:
            xy3, a3 = xy, a
        step = _rownorm(np.diff(xy3, axis=0))
        s = np.concatenate(([0.0], np.cumsum(step)))
        ds = _gradient(s)
        c = np.concatenate(([0.0], np.cumsum(a3 * ds)))
        cw = np.concatenate(([0.0], np.cumsum(ds)))
        lo = np.searchsorted(s, s - 2 * w, side="left")
        hi = np.searchsorted(s, s + 2 * w, side="right")
        mean = (c[hi] - c[lo]) / np.maximum(cw[hi] - cw[lo], 1e-12)
        return mean, s

    def _alignment_means(self, tv: np.ndarray, xy: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
        """(mean |t·v| over ±2 w of road at every sample, arc length s) for :meth:`_aligned`;
        a closed road is unrolled over three periods."""
        tv = tv / np.maximum(_rownorm(tv)[:, None], 1e-12)
        a = np.abs(_rowdot(tv, self.field.direction(xy)))
        return self._windowed_means(a, xy, closed)

    def _free(self, xy: np.ndarray, thr: float, skip: str | None = None) -> np.ndarray:
        """Samples at least ``thr`` mm from every committed road sample, ignoring those of offset
        ``skip`` ("<family id> k=<k>"): a road sampled h = w/3 apart has a few own samples within
        thr of each point, so the nearest 16 within thr decide."""
        if skip is None:
            d, _ = self.tree.query(xy, distance_upper_bound=thr)
            return d >= thr
        # Points with no sample within thr are free whatever the owners, and points whose
        # nearest sample is another road's are not (the nearest is among the 16 nearest); only
        # the others need their 16 nearest (a point's neighbours do not depend on the other
        # query points).
        return self._free_growing(xy, thr, skip)[0]

    def _free_growing(self, xy: np.ndarray, thr: float, skip: str) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_free` ignoring offset ``skip``'s own samples, and where that verdict is free
        only because the 16 nearest samples were all within thr and all ``skip``'s own (a
        sample farther in may be another road's): (free, such rows)."""
        # Points with no sample within thr are free whatever the owners, and points whose
        # nearest sample is another road's are not (the nearest is among the 16 nearest); only
        # the others need their 16 nearest (a point's neighbours do not depend on the other
        # query points).
        d1, i1 = self.tree.query(xy, distance_upper_bound=thr)
        out = d1 >= thr
        unsure = np.zeros(len(xy), dtype=bool)
        own = self._owner_ids.get(skip, -1)
        busy = np.flatnonzero(~out)
        busy = busy[self.owner_id[i1[busy]] == own]
        if len(busy):
            d, i = self.tree.query(xy[busy], k=16, distance_upper_bound=thr)
            near = np.isfinite(d)
            other = self.owner_id[np.minimum(i, len(self.owner_id) - 1)] != own
            out[busy] = ~np.any(near & other, axis=1)
            unsure[busy] = out[busy] & near[:, -1]
        return out, unsure

    def commit(self, pts: "_Samples") -> None:
        """Add kept road samples (from :meth:`place`) to the obstacles of later placements."""
        if len(pts.xy):
            self.pts = np.vstack([self.pts, pts.xy])
            keys, inv = np.unique(pts.owner, return_inverse=True)
            ids = np.array([self._owner_ids.setdefault(o, len(self._owner_ids)) for o in keys], dtype=np.int64)
            self.owner_id = np.concatenate((self.owner_id, ids[inv.ravel()]))
            # Sliding-midpoint splits build in about 2/3 of the time of median splits and
            # answer the same nearest-neighbour distances.
            self.tree = cKDTree(self.pts, balanced_tree=False)


def _gradient(s: np.ndarray) -> np.ndarray:
    """``np.gradient(s)`` of a 1-D array (unit spacing, first-order ends), bit for bit; ones(1)
    for a single sample."""
    if len(s) < 2:
        return np.ones(1)
    out = np.empty(len(s))
    out[1:-1] = (s[2:] - s[:-2]) / 2.0
    out[0] = s[1] - s[0]
    out[-1] = s[-1] - s[-2]
    return out


def _span_mask(u: np.ndarray, spans, S: int, closed: bool) -> np.ndarray | None:
    """Samples (global root parameters ``u``) inside the parameter ranges ``spans`` (u0, u1,
    full) of one offset; a closed range may run past S and wraps. None when there are none."""
    if not spans:
        return None
    m = np.zeros(len(u), dtype=bool)
    eps = 1e-9
    for u0, u1, full in spans:
        if full:
            m[:] = True
            continue
        m |= (u >= u0 - eps) & (u <= u1 + eps)
        if closed and u1 > S:
            m |= u <= u1 - S + eps
    return m


def _runs(keep: np.ndarray, closed: bool) -> list[tuple[int, int, bool]]:
    """Maximal runs of True samples as (first, last, whole_loop); closed runs may wrap."""
    n = len(keep)
    if n == 0 or not keep.any():
        return []
    if keep.all():
        return [(0, n - 1, closed)]
    k = np.zeros(n + 2, dtype=np.int8)
    k[1:-1] = keep
    edges = np.diff(k)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    runs = [(int(a), int(b), False) for a, b in zip(starts, ends)]
    if closed and len(runs) > 1 and keep[0] and keep[-1]:
        first = runs.pop(0)
        last = runs.pop(-1)
        runs.append((last[0], first[1], False))
    return runs


# ==========================================================================================
# helpers on the skeleton


def _polyline_length(p: np.ndarray) -> float:
    return float(_rownorm(np.diff(p, axis=0)).sum()) if len(p) > 1 else 0.0


def _cum(p: np.ndarray) -> np.ndarray:
    return np.concatenate(([0.0], np.cumsum(_rownorm(np.diff(p, axis=0)))))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


@dataclass
class _Groups:
    """Junction groups of a skeleton: centre, radius, and which branch ends touch each."""

    node_group: dict[int, int]
    centre: list[np.ndarray]
    radius: list[float]
    internal: set[int]


def _junction_groups(ma: MedialAxis) -> _Groups:
    groups = ma.junction_groups()
    node_group: dict[int, int] = {}
    centre, radius = [], []
    for gi, nodes in enumerate(groups):
        for n in nodes:
            node_group[n] = gi
        rs = [ma.radius(n) for n in nodes]
        best = nodes[int(np.argmax(rs))]
        centre.append(np.mean([ma.xy(n) for n in nodes], axis=0) if len(nodes) > 1 else ma.xy(best).copy())
        radius.append(float(max(rs)))
    internal = set()
    for b in ma.branches:
        ga, gb = node_group.get(b.start_node), node_group.get(b.end_node)
        if ga is not None and ga == gb and not b.is_loop and b.length < 2.0 * radius[ga]:
            internal.add(b.index)
    return _Groups(node_group, centre, radius, internal)


def _end_direction(points: np.ndarray, at_start: bool, centre: np.ndarray, reach: float) -> np.ndarray:
    """Direction leaving a junction along a branch, from the junction centre to the branch
    point ``reach`` mm from that end."""
    p = points if at_start else points[::-1]
    s = _cum(p)
    i = int(np.searchsorted(s, min(reach, 0.5 * s[-1])))
    i = min(max(i, 1), len(p) - 1)
    return _unit(p[i] - centre)


def _trim_polyline(p: np.ndarray, r: np.ndarray, start_cut: float, end_cut: float):
    """Drop ``start_cut`` mm at the start and ``end_cut`` mm at the end of a polyline."""
    s = _cum(p)
    keep = (s >= start_cut) & (s <= s[-1] - end_cut)
    return p[keep], r[keep]


# ==========================================================================================
# configuration: branches (strokes through junctions)


def _pair_ends(ma: MedialAxis, grp: _Groups, field, opts: SeedOptions, allowed: set[int]):
    """Pair branch ends through each junction group: {(branch, at_start): (branch, at_start)}."""
    ends_at: dict[int, list[tuple[int, bool]]] = {}
    for b in ma.branches:
        if b.index in grp.internal or b.index not in allowed:
            continue
        for at_start, node in ((True, b.start_node), (False, b.end_node)):
            g = grp.node_group.get(node)
            if g is not None:
                ends_at.setdefault(g, []).append((b.index, at_start))
    partner: dict[tuple[int, bool], tuple[int, bool]] = {}
    cos_max = math.cos(opts.junction_turn)
    for g in sorted(ends_at):
        ends = ends_at[g]
        c = grp.centre[g]
        reach = max(1.5 * grp.radius[g], 2.0)
        dirs = [_end_direction(ma.branches[b].points, s, c, reach) for b, s in ends]
        if field is not None:
            probe = np.array([c + reach * d for d in dirs])
            v = field.direction(probe)
            agree = np.abs(np.sum(np.array(dirs) * v, axis=1))
        else:
            agree = np.ones(len(ends))
        scored = []
        for i in range(len(ends)):
            for j in range(i + 1, len(ends)):
                straight = -float(np.dot(dirs[i], dirs[j]))
                if straight < cos_max:
                    continue
                score = straight + (0.5 * (agree[i] + agree[j]) if field is not None else 0.0)
                scored.append((-score, i, j))
        used = set()
        for _, i, j in sorted(scored):
            if i in used or j in used:
                continue
            used.update((i, j))
            partner[ends[i]] = ends[j]
            partner[ends[j]] = ends[i]
    return partner, ends_at


def _strokes(ma: MedialAxis, partner, allowed: set[int], grp: _Groups):
    """Chains of (branch, forward) through paired ends; returns [(chain, closed)]."""
    seen = set()
    out = []
    order = [b.index for b in ma.branches if b.index in allowed and b.index not in grp.internal]

    def walk(b, forward):
        chain = []
        while True:
            chain.append((b, forward))
            seen.add(b)
            exit_end = (b, not forward)  # leaving through the end (at_start=False when forward)
            nxt = partner.get(exit_end)
            if nxt is None:
                return chain, False
            nb, at_start = nxt
            if nb in seen:
                return chain, nb == chain[0][0]
            b, forward = nb, at_start

    for b in order:
        if b in seen:
            continue
        # Find a chain end: walk backwards from b until an unpaired end.
        cur, fwd = b, True
        visited = {b}
        while True:
            prev = partner.get((cur, fwd))  # entering end of cur
            if prev is None:
                break
            pb, p_at_start = prev
            if pb in visited:
                break
            visited.add(pb)
            cur, fwd = pb, not p_at_start
        out.append(walk(cur, fwd))
    return out


def _branch_points(ma: MedialAxis, b: int, clearance: float):
    br = ma.branches[b]
    if END in (br.start_kind, br.end_kind):
        return ma.extended_branch(b, clearance)
    return br.points, br.radius


def _offset_count(radius: np.ndarray, w: float, cap: int) -> int:
    if radius.size == 0:
        return 0
    r = float(np.quantile(radius, 0.9))
    return int(min(cap, max(0, math.ceil(r / w))))


#: Lateral phases a member's offsets may take, as fractions of w (the strip model is symmetric
#: under δ -> -δ and periodic in w, so [0, w/2] covers every phase).
PHASE_STEPS = (0.0, 0.125, 0.25, 0.375, 0.5)
#: A phase other than 0 is taken only when the strip model gains more than this share of the
#: member's strip area over the centred roads (near ties keep the root on the centre line:
#: gains under 1 % changed the MBB loops' plan by more than they covered).
PHASE_MIN_GAIN = 0.01
#: The strip model scores covered width less this times the road width beyond the edges: a road
#: hanging over an edge is worse than a strip left open beside it (a 12 mm member's 14 roads at
#: ±w/2 .. cover its last 0.3 mm only by hanging 0.3 mm over each edge). MBB branches, covered /
#: outside: 1.0: 0.907 / 0.021, 1.25: 0.904 / 0.020, 1.5: 0.897 / 0.018, 2.0: 0.888 / 0.009
#: (centred only: 0.893 / 0.019); at 1.0 a 5 mm member at a junction took 6 roads hanging out.
PHASE_OUTSIDE_WEIGHT = 1.25


def _strip_cover(radius: np.ndarray, phase: np.ndarray, w: float, margin: float,
                 k_range: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Strip model of a member: (covered, outside), each (P, N) mm, the width of a strip of
    half-width ``radius`` (N,) that roads of width w centred at phase + k·w (k in ``k_range``)
    cover, and the width of those roads beyond its edges, for each phase (P,). A road is laid
    only where its centre line keeps ``margin`` from both edges, as the packer keeps it."""
    r = np.asarray(radius, float)[None, :]
    d = np.asarray(phase, float)[:, None]
    reach = r - margin
    k_hi = np.minimum(np.floor((reach - d) / w), k_range[1])
    k_lo = np.maximum(np.ceil((-reach - d) / w), k_range[0])
    top = d + k_hi * w + 0.5 * w
    bottom = d + k_lo * w - 0.5 * w
    some = k_hi >= k_lo
    covered = np.where(some, np.maximum(np.minimum(r, top) - np.maximum(-r, bottom), 0.0), 0.0)
    outside = np.where(some, np.maximum(top - r, 0.0) + np.maximum(-r - bottom, 0.0), 0.0)
    return covered, outside


def _arc_weights(points: np.ndarray) -> np.ndarray:
    """(N,) arc length (mm) each polyline sample stands for: half of each adjacent segment."""
    if len(points) < 2:
        return np.zeros(len(points))
    seg = _rownorm(np.diff(points, axis=0))
    return np.r_[0.5 * seg, 0.0] + np.r_[0.0, 0.5 * seg]


def _best_phase(covers: np.ndarray, area: float, phases: np.ndarray) -> float:
    """The phase (mm) of best strip score (``covers`` (P,), mm²), the smallest of equals, or 0
    when it gains no more than :data:`PHASE_MIN_GAIN` of the strip ``area`` (mm²)."""
    best = int(np.argmax(covers))
    if best == 0 or covers[best] - covers[0] <= PHASE_MIN_GAIN * max(area, 1e-12):
        return 0.0
    return float(phases[best])


def _phase_scores(radius: np.ndarray, weight: np.ndarray, opts: SeedOptions,
                  k_range: tuple[int, int]) -> tuple[np.ndarray, float]:
    """Strip-model score (mm²) of each of :data:`PHASE_STEPS` for one member of half-width ``radius``
    (N,) mm with sample arc-length ``weight`` (N,) mm — covered area less :data:`PHASE_OUTSIDE_WEIGHT`
    × the area hanging over its edges — and the member's strip area (mm²)."""
    covered, outside = _strip_cover(radius, opts.w * np.asarray(PHASE_STEPS), opts.w, opts.margin, k_range)
    return (covered - PHASE_OUTSIDE_WEIGHT * outside) @ weight, float(np.dot(2.0 * np.asarray(radius, float), weight))


def _phase_profile(pieces: list[np.ndarray], radii: list[np.ndarray], closed: bool, opts: SeedOptions,
                   m: int) -> np.ndarray:
    """Lateral phase δ (mm) at every sample of a stroke's centre line (its ``pieces``, one per
    member, concatenated): the stroke's offsets sit at δ + k·w from the centre line.

    Each member takes the phase of :data:`PHASE_STEPS` whose roads cover the most of it, judged
    from its half-width profile (strip model, :func:`_strip_cover`, weighted by arc length): a
    member about 2 w wide holds 4 roads at ±w/2, ±3w/2 but only 3 centred ones; one about 3 w
    wide keeps 3 centred roads. Of the equivalent phases ±δ + j·w each member takes the one
    nearest its predecessor's, and the phase changes between members along a cosine ramp
    centred on the junction gap, long enough (``max(6 w, 2 r_min)``) that the root's S-bend
    turns far wider than r_min. A closed stroke takes one phase (its root must close)."""
    w = opts.w
    phases = w * np.asarray(PHASE_STEPS)
    k_range = (-(m + 2), m + 1)
    scores = [_phase_scores(r, _arc_weights(p), opts, k_range) for p, r in zip(pieces, radii)]
    covers, areas = [c for c, _ in scores], [a for _, a in scores]
    n = sum(len(p) for p in pieces)
    if closed or len(pieces) == 1:
        return np.full(n, _best_phase(np.sum(covers, axis=0), float(sum(areas)), phases))
    chosen = []
    for cov, area in zip(covers, areas):
        d = _best_phase(cov, area, phases)
        if chosen:
            prev = chosen[-1]
            cands = [sign * d + j * w for sign in (1.0, -1.0)
                     for j in range(int(math.floor(prev / w)) - 1, int(math.floor(prev / w)) + 3)]
            d = min(cands, key=lambda c: (round(abs(c - prev), 9), abs(c)))
        chosen.append(d)
    if not any(chosen):
        return np.zeros(n)
    pts = np.vstack(pieces)
    s = _cum(pts)
    ramp = max(6.0 * w, 2.0 * float(opts.root_radius))
    delta = np.full(n, chosen[0])
    first = 0
    for i in range(1, len(pieces)):
        first += len(pieces[i - 1])
        step = chosen[i] - chosen[i - 1]
        if step == 0:
            continue
        mid = 0.5 * (s[first - 1] + s[first])
        x = np.clip((s - mid) / ramp + 0.5, 0.0, 1.0)
        delta += step * 0.5 * (1.0 - np.cos(math.pi * x))
    return delta


def _displace(points: np.ndarray, distance: np.ndarray, closed: bool, window: float) -> np.ndarray:
    """A polyline (mm) with sample i moved ``distance[i]`` mm to the left of its direction of
    travel, along the normal of its tangent smoothed over ±``window`` mm (a wide window, so the
    normal turns slowly and the moved line does not fold at a kink; a closed polyline may
    repeat its first point at the end, which moves with it)."""
    p = np.asarray(points, float)
    d = np.broadcast_to(np.asarray(distance, float), (len(p),))
    if len(p) < 2 or not d.any():
        return p
    again = closed and len(p) > 2 and np.allclose(p[0], p[-1])
    q = p[:-1] if again else p
    t = _tangents(q, _cum(q), window, closed, 0.0)
    out = q + d[:len(q), None] * np.column_stack([-t[:, 1], t[:, 0]])
    return np.vstack([out, out[:1]]) if again else out


#: A moved root may fit its line this many w worse than the centred root fits the centre line.
PHASE_FIT_SLACK = 0.25


def _fit_stroke(pts: np.ndarray, closed: bool, required, opts: SeedOptions, memo: dict | None = None):
    """:func:`fit_root` of a stroke's centre line (mm; a closed one may repeat its first point at
    the end), or None when it has no length. ``memo``: fits made before for the same line and
    required knots (the configurations of one slice fit the same strokes); a copy is returned."""
    if closed and len(pts) > 2 and np.allclose(pts[0], pts[-1]):
        pts = pts[:-1]
    key = (np.ascontiguousarray(pts).tobytes(), len(pts), bool(closed), tuple(float(r) for r in required))
    if memo is not None and key in memo:
        hit = memo[key]
        return None if hit is None else (hit[0].copy(), hit[1].copy())
    try:
        got = fit_root(pts, closed, opts.fit_tolerance, opts.max_knots, required=required,
                       min_radius=opts.root_radius)
    except ValueError:
        got = None
    if memo is not None:
        memo[key] = None if got is None else (got[0].copy(), np.array(got[1]))
    return got


def _fits_as_well(moved_root: Spline, moved: np.ndarray, root: Spline, pts: np.ndarray, w: float) -> bool:
    """Whether a root fitted to a line moved by the phase (mm) fits it about as well (within
    :data:`PHASE_FIT_SLACK` w, Hausdorff) as the centred root fits the centre line ``pts``."""
    return _fit_deviation(moved_root, moved) <= _fit_deviation(root, pts) + PHASE_FIT_SLACK * w


def _fit_deviation(spline: Spline, pts: np.ndarray) -> float:
    """Hausdorff distance (mm) between a polyline and a spline (sampled 16 per segment): a
    root that leaves its line, or makes a loop the line does not, is that far off."""
    dense, _ = spline.sample(16)
    if spline.closed:
        dense = np.vstack([dense, dense[:1]])
    return float(shapely.hausdorff_distance(shapely.LineString(pts), shapely.LineString(dense)))


def _phase_offsets(delta: np.ndarray, weight: np.ndarray, m: int, w: float) -> tuple[tuple[int, ...], list[int]]:
    """Offset indices of a stroke whose root runs ``delta`` (N,) mm left of its centre line, and
    their packing order: the indices reach (m + 1)·w beyond the centre line on both sides
    everywhere; inner roads (nearest the centre line, arc-length weighted mean over the stroke
    with sample ``weight`` (N,)) first, the left one of two equally near first. With δ = 0 this
    is -(m + 1)..m + 1 in the order 0, 1, -1, 2, -2, ..."""
    delta = np.asarray(delta, float)
    lo = -(m + 1) - int(math.ceil(float(delta.max()) / w - 1e-9))
    hi = (m + 1) + int(math.ceil(-float(delta.min()) / w - 1e-9))
    ks = tuple(range(lo, hi + 1))
    wt = np.asarray(weight, float)
    wt = wt / wt.sum() if wt.sum() > 0 else np.full(len(delta), 1.0 / max(len(delta), 1))
    near = {k: round(float(np.dot(np.abs(delta + k * w), wt)), 9) for k in ks}
    return ks, sorted(ks, key=lambda k: (near[k], -k))


def _stroke_candidates(ma: MedialAxis, grp: _Groups, field, opts: SeedOptions, allowed: set[int],
                       prefix: str, cap: int, fit_memo: dict | None = None) -> list[_Candidate]:
    """Open (or closed) families along strokes, with merge links at terminating junction ends."""
    partner, _ = _pair_ends(ma, grp, field, opts, allowed)
    chains = _strokes(ma, partner, allowed, grp)
    w = opts.w
    clear = opts.margin + 0.25 * w
    bodies = []
    for chain, closed in chains:
        pts_list, rad_list, pass_groups = [], [], []
        for pos, (b, fwd) in enumerate(chain):
            p, r = _branch_points(ma, b, clear)
            br = ma.branches[b]
            if not fwd:
                p, r = p[::-1], r[::-1]
            start_node = br.start_node if fwd else br.end_node
            end_node = br.end_node if fwd else br.start_node
            # Skip the junction core where the stroke passes through: the fit bridges it.
            g0 = grp.node_group.get(start_node)
            g1 = grp.node_group.get(end_node)
            cut0 = 0.5 * grp.radius[g0] if (g0 is not None and (pos > 0 or closed)) else 0.0
            cut1 = 0.5 * grp.radius[g1] if (g1 is not None and (pos < len(chain) - 1 or closed)) else 0.0
            if _polyline_length(p) > cut0 + cut1 + 2 * opts.axis_resolution:
                p, r = _trim_polyline(p, r, cut0, cut1)
            pts_list.append(p)
            rad_list.append(r)
            if pos < len(chain) - 1 or closed:
                if g1 is not None:
                    pass_groups.append((g1, pos))
        # Ends of the stroke that stop at a junction (not paired).
        first_b, first_f = chain[0]
        last_b, last_f = chain[-1]
        bs, be = ma.branches[first_b], ma.branches[last_b]
        g_start = None if closed else grp.node_group.get(bs.start_node if first_f else bs.end_node)
        g_end = None if closed else grp.node_group.get(be.end_node if last_f else be.start_node)
        bodies.append(dict(chain=chain, closed=closed, pts=pts_list, rad=rad_list, passes=pass_groups,
                           g_start=g_start, g_end=g_end))

    cands: list[_Candidate] = []
    knot_at: dict[tuple[int, int], int] = {}  # (group, stroke) -> knot index in body fit
    side_at: dict[tuple[int, int], list[int]] = {}  # (group, stroke) -> knots one tangent length away
    ends_groups = {body[e] for body in bodies for e in ("g_start", "g_end") if body[e] is not None}
    reach = _merge_reach(opts)
    fits = []
    for si, body in enumerate(bodies):
        pts = np.vstack(body["pts"])
        rad = np.concatenate(body["rad"])
        if _polyline_length(pts) < max(opts.min_family_length * 0.5, 2 * w):
            fits.append(None)
            continue
        # Required knots where the stroke passes through a junction (merge targets). With a
        # radius limit, a stroke ending there joins the through member one arc tangent length
        # past the junction (a 90° join of radius R needs about R), so knots go there too.
        closed = body["closed"]
        s = _cum(pts)
        req, req_groups = [], []
        for g, _pos in body["passes"]:
            i = int(np.argmin(_rownorm(pts - grp.centre[g])))
            req.append(float(s[i]))
            req_groups.append((g, 0))
            if reach > 0 and g in ends_groups:
                for side in (-1, 1):
                    r_side = float(s[i]) + side * reach
                    if (0.0 < r_side < s[-1]) or closed:
                        req.append(r_side % s[-1] if closed else r_side)
                        req_groups.append((g, side))
        m = _offset_count(rad, w, cap)
        delta = _phase_profile(body["pts"], body["rad"], closed, opts, m)
        fitted = _fit_stroke(pts, closed, req, opts, fit_memo)
        if fitted is None:
            fits.append(None)
            continue
        if delta.any():
            # The root runs on the centre line moved by the phase, so that its offsets at k·w
            # sit at δ + k·w from the centre line; knots, merge targets and spans all follow
            # from this root. Kept only if it fits its moved line about as well as the centred
            # root fits the centre line (a stroke that doubles back on itself near a junction
            # can smooth into a hairpin once moved).
            moved = _displace(pts, delta, closed, max(2.0 * w, opts.root_radius))
            sm = _cum(moved)
            req_m = []
            for g, side in req_groups:
                i = int(np.argmin(_rownorm(moved - grp.centre[g])))
                r_side = float(sm[i]) + side * reach
                req_m.append(r_side % sm[-1] if closed else min(max(r_side, 0.0), float(sm[-1])))
            shifted = _fit_stroke(moved, closed, req_m, opts, fit_memo)
            if shifted is not None and _fits_as_well(shifted[0], moved, fitted[0], pts, w):
                fitted = shifted
            else:
                delta = np.zeros(len(pts))
        spline, where = fitted
        ks, order = _phase_offsets(delta, _arc_weights(pts), m, w)
        spline, mapping = _refine_root(spline, [ks[0] * w, ks[-1] * w], opts.refine_tolerance * w, r_min=opts.min_radius, step=w)
        for (g, side), k in zip(req_groups, where):
            if side == 0:
                knot_at.setdefault((g, si), int(mapping[k]))
            else:
                side_at.setdefault((g, si), []).append(int(mapping[k]))
        fits.append((spline, ks, order))

    # Which stroke passes through each group (for merges): prefer the longest.
    through: dict[int, int] = {}
    for (g, si) in sorted(knot_at):
        if fits[si] is None:
            continue
        cur = through.get(g)
        if cur is None or fits[si][0].length() > fits[cur][0].length():
            through[g] = si

    ids = {}
    for si, body in enumerate(bodies):
        if fits[si] is None:
            continue
        ids[si] = f"{prefix}{len(ids)}"
    pending = []
    for si, body in enumerate(bodies):
        if fits[si] is None:
            continue
        spline, ks, order = fits[si]
        merges = []
        for end, g in (("start", body["g_start"]), ("end", body["g_end"])):
            if g is None or g not in through or through[g] == si:
                continue
            tgt = through[g]
            tspline = fits[tgt][0]
            targets = [(tk, tspline.knots[tk].copy(), float(tspline.angles[tk]))
                       for tk in [knot_at[(g, tgt)]] + side_at.get((g, tgt), [])]
            merges.append((end, tgt, targets, grp.radius[g]))
        spline, link_specs = _attach_merges(spline, merges, opts)
        fam = Family(spline, w, ks, id=ids[si], tags={"source": "branch"})
        pending.append((si, fam, order, link_specs))
    # Knot indices of merge targets shift by the merge knots prepended to the target.
    # Merges cut and extend stroke ends, which renumbers knots: find each target knot again by
    # its (copied, hence identical) position in the final root; a knot cut away loses its link.
    final = {si: fam.root for si, fam, _, _ in pending}
    for si, fam, order, specs in pending:
        links = []
        for my_knot, tgt, tk, rev, _end in specs:
            if tgt not in ids or tgt not in final:
                continue
            pos = fits[tgt][0].knots[tk]
            hit = np.flatnonzero(np.all(np.abs(final[tgt].knots - pos) <= 1e-12, axis=1))
            if hit.size:
                links.append((my_knot, ids[tgt], int(hit[0]), rev))
        cands.append(_Candidate(fam, order, "branch", True, links))
    return cands


def _merge_reach(opts: SeedOptions) -> float:
    """Distance (mm) from a junction to the extra merge knots of a through member: a little more
    than the tangent length R·tan(θ/2) of a join turning by θ ≤ 90° at radius R (0: no limit)."""
    return 1.2 * opts.root_radius


#: Shortest segment a cut may leave, mm: a sliver segment under wide offsets turns its offsets into
#: near-cusps that the fit cannot move without breaking r_min (a 0.125 mm one did on the MBB).
MIN_CUT_SEGMENT = 1.0


def _cut_end(s: Spline, cut_len: float) -> Spline:
    """The spline up to arc length ``cut_len`` (mm) from its start, cut at a knot when the cut
    falls within 2 % or :data:`MIN_CUT_SEGMENT` of a segment's end (no sliver segments)."""
    u_cut = float(s.parameters_at_lengths(np.array([cut_len]))[0])
    seg = min(int(u_cut), s.n_segments - 1)
    t = u_cut - seg
    seg_len = float(s.segment_lengths()[seg])
    edge = max(0.02, min(0.49, MIN_CUT_SEGMENT / max(seg_len, 1e-9)))
    if edge < t < 1.0 - edge:
        s = s.split(seg, t)
        keep = seg + 2
    else:
        keep = seg + (1 if t <= 0.5 else 2)
    keep = max(2, min(keep, s.n_knots))
    return Spline(s.knots[:keep], s.angles[:keep], s.d_plus[:keep].copy(), s.d_minus[:keep].copy(), False)


def _bend_to(s: Spline, pos, ang: float, alpha: float, beta: float) -> Spline:
    """``s`` extended by one segment to knot ``pos`` with tangent angle ``ang`` and handles."""
    d_plus = s.d_plus.copy()
    d_plus[-1] = alpha
    return Spline(np.vstack([s.knots, pos]), np.r_[s.angles, math.atan2(math.sin(ang), math.cos(ang))],
                  np.r_[d_plus, beta], np.r_[s.d_minus, beta], False)


def _attach_merges(spline: Spline, merges, opts: SeedOptions):
    """Bend a stroke's end(s) onto a through member's knot (paper Fig. 5). Each merge is
    (end "start"|"end", target stroke, [(target knot, position, angle), ...], junction radius).
    The stroke leaves its centre line ``merge_radius`` junction radii before its end and joins
    a target knot along the target's tangent line.

    Without a radius limit the join goes to the first target (the junction knot) in whichever
    sense turns less, handles 0.38 chord. With one (``opts.root_radius``), every target and sense
    is tried with arc-like handles (:func:`_arc_handles`), leaving the centre line earlier and
    earlier until the bend keeps the radius; the shortest such bend wins. If none does, the end
    is not merged (the stroke ends on its centre line, no link): no kink is ever made.
    Returns the spline and link specs (my knot, target stroke, target knot, reversed)."""
    done = {}
    radius = opts.root_radius
    for end, tgt, targets, r_j in sorted(merges, key=lambda m: m[0] != "end"):
        s = spline if end == "end" else spline.reversed()
        length = s.length()
        base = max(opts.merge_radius * r_j, opts.w)
        if radius <= 0:
            tk, pos, ang = targets[0]
            body = _cut_end(s, max(length - base, 0.5 * length))
            t_end = np.array([math.cos(body.angles[-1]), math.sin(body.angles[-1])])
            rev = float(np.dot(t_end, np.array([math.cos(ang), math.sin(ang)]))) < 0
            hd = max(0.38 * float(np.linalg.norm(pos - body.knots[-1])), 1e-3)
            s = _bend_to(body, pos, ang + math.pi if rev else ang, hd, hd)
        else:
            best = None
            for factor in (1.0, 1.5, 2.0, 3.0, 4.0, 6.0):
                cut = base * factor
                if cut > 0.5 * length:
                    break
                body = _cut_end(s, length - cut)
                p0 = body.knots[-1]
                t0 = np.array([math.cos(body.angles[-1]), math.sin(body.angles[-1])])
                for tk, pos, ang in targets:
                    for rev in (False, True):
                        a_new = ang + math.pi if rev else ang
                        t1 = np.array([math.cos(a_new), math.sin(a_new)])
                        if float(np.dot(pos - p0, t1)) < 0 and float(np.dot(pos - p0, t0)) < 0:
                            continue  # the knot lies behind both tangents: a loop, not a bend
                        al, be, r = _arc_handles(p0, t0, pos, t1)
                        if r < radius:
                            continue
                        bend = _bend_to(body, pos, a_new, al, be)
                        blen = float(bend.segment_lengths()[-1])
                        if best is None or blen < best[0]:
                            best = (blen, bend, tk, rev)
                if best is not None:
                    break
            if best is None:
                continue
            _, s, tk, rev = best
        spline = s if end == "end" else s.reversed()
        # Reversing back turns the start knot's angle by pi, so its orientation flips too.
        done[end] = (tgt, tk, rev if end == "end" else not rev)
    specs = []
    for end, (tgt, tk, rev) in sorted(done.items()):
        specs.append((0 if end == "start" else spline.n_knots - 1, tgt, tk, rev, end))
    return spline, specs


# ==========================================================================================
# configuration: loops (closed families around holes, sharing member centre lines)


def _branch_piece(ma: MedialAxis, b: int, grp: _Groups, opts: SeedOptions, phased: bool = False, side: int = 1):
    """The fitted centre-line piece of a cycle branch, trimmed away from its junctions, and its
    half-width profile (mm); None for branches inside a junction zone. With ``phased`` the piece
    is moved by the member's phase (:func:`_member_phase`) to its left (``side`` +1) or right
    (-1)."""
    br = ma.branches[b]
    if br.is_loop and grp.node_group.get(br.start_node) is None:
        return None
    cut = []
    for node in (br.start_node, br.end_node):
        g = grp.node_group.get(node)
        cut.append(opts.merge_radius * grp.radius[g] if g is not None else 0.0)
    if br.length - cut[0] - cut[1] < max(2.0 * opts.w, 2.0):
        return None
    p, r = _trim_polyline(br.points, br.radius, cut[0], cut[1])
    if len(p) < 2:
        return None
    spline, _ = fit_root(p, False, opts.fit_tolerance, opts.max_knots,
                    min_radius=opts.root_radius)
    phase = _member_phase(p, r, opts) if phased else 0.0
    if phase:
        # Every loop along this member runs on this piece and steps its rings from it towards
        # its own hole, so the member's roads sit at phase + k·w from its centre line whichever
        # loop lays them: moving the shared piece moves them all, and the loops still share its
        # knots. Kept only if the moved piece fits its line about as well.
        moved = _displace(p, np.full(len(p), side * phase), False, max(2.0 * opts.w, opts.root_radius))
        shifted = _fit_stroke(moved, False, (), opts)
        if shifted is not None and _fits_as_well(shifted[0], moved, spline, p, opts.w):
            spline = shifted[0]
    return spline, r


def _member_phase(points: np.ndarray, radius: np.ndarray, opts: SeedOptions) -> float:
    """Lateral phase (mm, 0 .. w/2) of the roads of one member, from its half-width profile (the
    strip model of :func:`_phase_profile`, any number of roads)."""
    cover, area = _phase_scores(radius, _arc_weights(points), opts, (-10 ** 6, 10 ** 6))
    return _best_phase(cover, area, opts.w * np.asarray(PHASE_STEPS))


def _trim_piece(s: Spline, start_cut: float, end_cut: float) -> Spline | None:
    """``s`` without ``start_cut`` mm at its start and ``end_cut`` mm at its end; None when less
    than 2 mm would be left."""
    length = s.length()
    if length - start_cut - end_cut < 2.0:
        return None
    if end_cut > 0:
        s = _cut_end(s, length - end_cut)
    if start_cut > 0:
        s = _cut_end(s.reversed(), s.length() - start_cut).reversed()
    return s


def _piece_end(s: Spline, d: int, at_end: bool) -> tuple[np.ndarray, np.ndarray]:
    """Position and unit tangent (direction of travel ``d`` = ±1) of a piece's first/last knot."""
    i = -1 if (at_end == (d > 0)) else 0
    a = float(s.angles[i]) + (0.0 if d > 0 else math.pi)
    return s.knots[i], np.array([math.cos(a), math.sin(a)])


def _corner_handles(p: Spline, nxt: Spline, radius: float) -> tuple[float, float, float]:
    """Handles (mm) of the corner segment from the end of ``p`` to the start of ``nxt`` and its
    smallest radius: 0.38 chord without a radius limit, else arc-like (:func:`_arc_handles`)."""
    p0, p1 = p.knots[-1], nxt.knots[0]
    if radius <= 0:
        hd = max(0.38 * float(np.linalg.norm(p1 - p0)), 1e-3)
        return hd, hd, 0.0
    t0 = np.array([math.cos(p.angles[-1]), math.sin(p.angles[-1])])
    t1 = np.array([math.cos(nxt.angles[0]), math.sin(nxt.angles[0])])
    return _arc_handles(p0, t0, p1, t1)


def _join_pieces(pieces: list[Spline], radius: float = 0.0) -> Spline:
    """A closed spline through consecutive open pieces, joined by one corner segment each
    (arc-like handles keeping ``radius`` mm where they can, see :func:`_corner_handles`)."""
    knots, angles, dp, dm = [], [], [], []
    for p in pieces:
        knots.append(p.knots)
        angles.append(p.angles)
        dp.append(p.d_plus.copy())
        dm.append(p.d_minus.copy())
    for i, p in enumerate(pieces):
        j = (i + 1) % len(pieces)
        al, be, _ = _corner_handles(p, pieces[j], radius)
        dp[i][-1] = al
        dm[j][0] = be
    return Spline(np.vstack(knots), np.concatenate(angles), np.concatenate(dp), np.concatenate(dm), True)


def _trim_for_corners(loops, pieces: dict, radius: float, step: float, rounds: int = 10) -> dict:
    """Shorten cycle pieces at their junction ends until every loop corner can turn at
    ``radius`` mm or more (a sharp truss node needs its corner tangent length R·tan(θ/2) free on
    both members). Pieces are shared by the loops on both sides of a member, so an end is
    trimmed as much as its tightest corner needs. Returns the trimmed pieces (None: too short)."""
    base = {b: pc for b, pc in pieces.items() if pc is not None}
    trim: dict[tuple[int, bool], float] = {}
    cur = dict(pieces)
    memo: dict[tuple, float] = {}  # corners whose two piece ends did not change keep their radius
    cut_at: dict[int, tuple[float, float]] = {}  # trims (start, end) each piece in ``cur`` was cut at
    for _ in range(rounds):
        bad = set()
        for branches, dirs, _kind, _cyc in loops:
            seq = [(b, d) for b, d in zip(branches, dirs) if cur.get(b) is not None]
            if len(seq) == 1 and len(branches) == 1:
                continue  # a lone loop branch: fitted as a closed loop, no corner
            for i, (b, d) in enumerate(seq):
                nb, nd = seq[(i + 1) % len(seq)]
                key = (b, d, trim.get((b, d > 0), 0.0), nb, nd, trim.get((nb, nd < 0), 0.0))
                if key not in memo:
                    p0, t0 = _piece_end(cur[b][0], d, True)
                    p1, t1 = _piece_end(cur[nb][0], nd, False)
                    memo[key] = _arc_handles(p0, t0, p1, t1)[2]
                if memo[key] < radius:
                    bad.add((b, d > 0))
                    bad.add((nb, nd < 0))
        if not bad:
            break
        for key in bad:
            trim[key] = trim.get(key, 0.0) + step
        for b, (spline, r) in base.items():
            t0, t1 = trim.get((b, False), 0.0), trim.get((b, True), 0.0)
            if (t0 or t1) and cut_at.get(b) != (t0, t1):  # pieces whose trims did not grow stay
                cut = _trim_piece(spline, t0, t1)
                cur[b] = None if cut is None else (cut, r)
                cut_at[b] = (t0, t1)
    return cur


def _loop_candidates(ma: MedialAxis, grp: _Groups, field, opts: SeedOptions, cap: int,
                     prefix: str) -> list[_Candidate]:
    """Closed families along each skeleton cycle (offsets towards its hole) and along the
    outer walk (offsets outwards), sharing the knots of common branches."""
    w = opts.w
    pieces: dict[int, tuple[Spline, np.ndarray] | None] = {}
    use_count: dict[int, int] = {}
    hole_side: dict[int, int] = {}  # +1: the (one) hole of a branch's cycle is on its left
    for c in ma.cycles:
        for b, d in zip(c.branches, c.directions):
            use_count[b] = use_count.get(b, 0) + 1
            hole_side[b] = int(d)
    loops = []  # (branches, directions, kind, cycle or None)
    for c in ma.cycles:
        loops.append((list(c.branches), list(c.directions), "cycle", c))
    outer = _outer_walks(ma, use_count)
    for walk in outer:
        loops.append(([b for b, _ in walk], [d for _, d in walk], "outer", None))

    # Max offset distance each piece will see (both sides), for refinement.
    reach: dict[int, float] = {}
    for loop in loops:
        for b in loop[0]:
            reach[b] = max(reach.get(b, 0.0), float(ma.branches[b].radius.max()))
    for b in sorted(use_count):
        # Members on one cycle only (between a hole and the outer boundary) are moved towards
        # their hole; members between two holes keep their centre line (moved, they covered the
        # MBB less: 0.859 -> 0.856, the corners at the truss nodes change with them).
        got = _branch_piece(ma, b, grp, opts, phased=use_count[b] == 1, side=hole_side.get(b, 1))
        if got is not None:
            spline, r = got
            dmax = min(cap + 1, math.ceil(reach[b] / w) + 1) * w
            spline, _ = _refine_root(spline, [-dmax, dmax], opts.refine_tolerance * w, r_min=opts.min_radius, step=w)
            got = (spline, r)
        pieces[b] = got
    if opts.root_radius > 0:
        pieces = _trim_for_corners(loops, pieces, opts.root_radius, 0.5 * opts.root_radius)

    cands = []
    used_keys: dict[int, list] = {}  # branch -> [(family id, its knot indices, direction)]
    for branches, dirs, kind, cyc in loops:
        seq = []
        for b, d in zip(branches, dirs):
            pc = pieces.get(b)
            if pc is None:
                continue
            seq.append((b, d, pc[0] if d > 0 else pc[0].reversed(), pc[1]))
        fid = f"{prefix}{len(cands)}"
        if not seq:
            if cyc is not None and len(branches) == 1 and ma.branches[branches[0]].is_loop:
                # A junction-free loop (annulus): fit the whole loop.
                root, _ = fit_root(cyc.points, True, opts.fit_tolerance, opts.max_knots,
                    min_radius=opts.root_radius)
                rad = cyc.radius
                n_in = min(cap, math.ceil(float(rad.max()) / w) + 1)
                dmax = (n_in + 1) * w
                root, _ = _refine_root(root, [-dmax, dmax], opts.refine_tolerance * w, r_min=opts.min_radius, step=w)
                sgn = 1 if root.signed_area() > 0 else -1
                if kind == "cycle":
                    # A loop on no other cycle is also its own outer walk: rings on both sides.
                    order = [0] + [k for i in range(1, n_in + 1) for k in (sgn * i, -sgn * i)]
                    fam = Family(root, w, tuple(order), id=fid, tags={"source": "cycle"})
                    cands.append(_Candidate(fam, order, "cycle", True, []))
            continue
        root = _join_pieces([s for _, _, s, _ in seq], opts.root_radius)
        if root.n_knots < 3:
            continue
        rad = np.concatenate([r for *_, r in seq])
        n_side = min(cap, math.ceil(float(np.quantile(rad, 0.95)) / w) + 1 + (OUTER_EXTRA_RINGS if kind == "outer" else 0))
        dmax = (n_side + 1) * w
        # Refine only the corner segments: pieces were refined already and are shared.
        frozen = set()
        start = 0
        for b, d, s, _ in seq:
            frozen.update(range(start, start + s.n_knots - 1))
            start += s.n_knots
        root, where = _refine_root(root, [-dmax, dmax], opts.refine_tolerance * w, frozen=frozen, r_min=opts.min_radius, step=w)
        sgn = 1 if root.signed_area() > 0 else -1
        # Cycles step towards their hole (left of a CCW loop); the outer walk steps outwards.
        inward = sgn if kind == "cycle" else -sgn
        order = [0] + [inward * k for k in range(1, n_side + 1)]
        if kind == "outer":
            order.append(-inward)
        fam = Family(root, w, tuple(order), id=fid, tags={"source": kind})
        start = 0
        links = []
        for b, d, s, _ in seq:
            count = s.n_knots
            for other_id, o_first, o_dir in used_keys.get(b, []):
                for j in range(count):
                    my = int(where[start + j])
                    # Same branch walked the other way: knot j here is knot count-1-j there.
                    oj = j if o_dir == d else count - 1 - j
                    links.append((my, other_id, o_first[oj], o_dir != d))
            used_keys.setdefault(b, []).append((fid, [int(where[start + j]) for j in range(count)], d))
            start += count
        cands.append(_Candidate(fam, order, kind, True, links))
    return cands


def _ring_root(hole: Polygon, d: float, opts: SeedOptions, quad_segs: int = 32) -> tuple[Spline, float]:
    """A closed root fitted to the ring ``d`` mm round a hole, and its smallest radius of curvature,
    mm. No smoothing: it aims above root_radius and cannot shrink a ring just round enough."""
    ring = np.asarray(hole.buffer(d, quad_segs=quad_segs).exterior.coords)[:-1]
    root, _ = fit_root(ring, True, opts.fit_tolerance, opts.max_knots, min_radius=0.0)
    return root, float(_segment_min_radius(root).min())


def _edge_radius(hole: Polygon, opts: SeedOptions) -> float:
    """Smallest radius of curvature of a convex hole's edge, mm: that of the ring fitted w/2 round
    it, less w/2. (Read off the polyline instead, a tessellated hole's facet corners count as
    tight turns: a 5 mm hole of 24 facets read 0.85 mm.)"""
    return _ring_root(hole, opts.w / 2, opts, quad_segs=16)[1] - opts.w / 2


def _hole_cells(part: Polygon, holes: list[Polygon], step: float) -> np.ndarray:
    """(H,) the farthest distance, mm, from each hole of the part's points nearer to it than to
    any other hole (sampled on a grid ``step`` apart): how far its rings can reach before they
    meet the rings of another hole, or leave the part."""
    x0, y0, x1, y1 = part.bounds
    gx, gy = np.meshgrid(np.arange(x0, x1, step) + step / 2, np.arange(y0, y1, step) + step / 2)
    g = np.column_stack([gx.ravel(), gy.ravel()])
    g = g[shapely.contains_xy(part, g[:, 0], g[:, 1])]
    if not len(g):
        return np.zeros(len(holes))
    pts, owner = [], []
    for i, h in enumerate(holes):
        q, _s = _resample(np.asarray(h.exterior.coords)[:-1], step / 2, True)
        pts.append(q)
        owner.append(np.full(len(q), i))
    dist, at = cKDTree(np.vstack(pts)).query(g)
    near = np.concatenate(owner)[at]
    far = np.zeros(len(holes))
    np.maximum.at(far, near, dist)
    return far


def _rings_along_field(hole: Polygon, part: Polygon, field, d_first: float, n: int,
                       opts: SeedOptions) -> int:
    """How many of the rings at d_first + k·w (k = 0 .. n) round ``hole`` the field runs round:
    rings from the first outwards, while at least :data:`HOLE_RING_ALIGNED` of each ring's
    length inside the part is within ``max_misalignment`` of the field."""
    cos_limit = math.cos(opts.max_misalignment)
    for k in range(n + 1):
        ring = hole.buffer(d_first + k * opts.w, quad_segs=32).exterior
        q, _s = _resample(np.asarray(ring.coords)[:-1], opts.w, True)
        inside = shapely.contains_xy(part, q[:, 0], q[:, 1])
        t = np.roll(q, -1, 0) - np.roll(q, 1, 0)
        cos = np.abs(_rowdot(t / _rownorm(t)[:, None], field.direction(q)))
        if not inside.any() or np.mean(cos[inside] >= cos_limit) < HOLE_RING_ALIGNED:
            return k
    return n + 1


def _hole_ring_candidates(part: Polygon, field, opts: SeedOptions, cap: int, prefix: str) -> list[_Candidate]:
    """Closed families of concentric rings round each hole round enough to have them.

    A hole qualifies when it is nearly convex (area at least :data:`HOLE_RING_CONVEXITY` of its
    hull's: its outward offsets then only grow rounder), round (its edge's smallest radius at least
    :data:`HOLE_RING_ROUNDNESS` of its inscribed radius) and its first ring keeps r_min within
    :data:`HOLE_RING_STANDOFF` road widths of the hole: a ring at distance d round an edge of
    radius rho turns at rho + d, so the first ring sits at max(w/2 + margin, r_min·(1 +
    ROOT_RADIUS_MARGIN) - rho), as close as the fiber can turn (a 5 mm hole at r_min 3 mm: its
    first ring at 0.65 mm rather than the skeleton loop's, whose offsets towards the hole are cut
    where they turn tighter), and a little farther where the fitted ring turns tighter than that
    (a slot, where its sides meet its ends). The root is that first ring; its offsets step
    outwards at w, out to the farthest point of the part nearer to this hole than to any other
    (:func:`_hole_cells`; the packer cuts them where they leave the part or meet other roads),
    and, with a field, only as far as the field runs round the hole (:func:`_rings_along_field`,
    capped at ``cap``; a hole the field runs round for fewer than :data:`HOLE_RING_MIN_ALIGNED`
    rings gets none). Sharp TOO holes do not qualify and keep the skeleton loops."""
    w = opts.w
    holes = [Polygon(r) for r in part.interiors]
    reach = None  # computed for the first hole that qualifies
    cands = []
    for hi, hole in enumerate(holes):
        if hole.area <= 0 or hole.area < HOLE_RING_CONVEXITY * hole.convex_hull.area:
            continue
        rho = _edge_radius(hole, opts)
        inscribed = float(shapely.maximum_inscribed_circle(hole, 0.01 * w).length)
        if rho < HOLE_RING_ROUNDNESS * inscribed:
            continue  # a corner or a tip: rings would stand off it (the skeleton loops fill it better)
        d_first = max(w / 2 + opts.margin, opts.root_radius - rho)
        root = None
        while d_first <= HOLE_RING_STANDOFF * w:
            root, r = _ring_root(hole, d_first, opts)
            short = opts.root_radius - r
            if short <= 1e-9:
                break
            d_first += max(short, 0.01 * w)  # a ring d farther out turns about d wider
            root = None
        if root is None:
            continue
        if reach is None:
            reach = _hole_cells(part, holes, w)
        n_out = int(math.ceil((float(reach[hi]) - d_first) / w))
        if field is not None:
            n_out = _rings_along_field(hole, part, field, d_first, min(cap, n_out), opts) - 1
            if n_out + 1 < HOLE_RING_MIN_ALIGNED:
                continue  # the field runs round the hole for a ring at most: the loops do as well
        if n_out < 0:
            continue
        dmax = (n_out + 1) * w
        root, _ = _refine_root(root, [-dmax, dmax], opts.refine_tolerance * w, r_min=opts.min_radius, step=w)
        outward = -1 if root.signed_area() > 0 else 1  # the left of a CCW ring is the hole
        order = [0] + [outward * k for k in range(1, n_out + 1)]
        fam = Family(root, w, tuple(order), id=f"{prefix}{hi}", tags={"source": "hole"})
        cands.append(_Candidate(fam, order, "hole", True, []))
    return cands


def _outer_walks(ma: MedialAxis, use_count: dict[int, int]) -> list[list[tuple[int, int]]]:
    """Closed walks along branches on exactly one cycle, opposite to that cycle's direction
    (the outer boundary of the union of the cycles' faces)."""
    half = []
    for c in ma.cycles:
        for b, d in zip(c.branches, c.directions):
            if use_count.get(b, 0) == 1:
                half.append((b, -d))
    if not half:
        return []
    start_of = {}
    for b, d in half:
        br = ma.branches[b]
        s_node = br.start_node if d > 0 else br.end_node
        start_of.setdefault(s_node, []).append((b, d))
    seen = set()
    walks = []
    for b0, d0 in sorted(half):
        if (b0, d0) in seen:
            continue
        walk = []
        b, d = b0, d0
        while (b, d) not in seen:
            seen.add((b, d))
            walk.append((b, d))
            br = ma.branches[b]
            e_node = br.end_node if d > 0 else br.start_node
            nxt = [x for x in start_of.get(e_node, []) if x not in seen]
            if not nxt:
                break
            b, d = nxt[0]
        if len(walk) >= 1:
            walks.append(walk)
    return walks


# ==========================================================================================
# field fill


def _streamline_halves(seeds: np.ndarray, field, packer: _Packer, step: float, max_steps: int):
    """Integrate field streamlines both ways from each seed (midpoint rule), stopping outside
    the slice or near kept roads. Returns per seed (forward, backward) polylines (mm), each
    starting at the seed.

    Both directions are traced together (seeds stacked twice, the second copy reversed): every
    step is elementwise, so each point follows the path it would alone, in half the calls.

    A path that comes back to its seed (the return :func:`_orbit_return` finds: the first approach
    within a step after going 2 steps away, heading the same way) stops once that approach is
    over: beyond it a closed orbit only goes round again, and only its first turn is used."""
    thr = (1.0 - packer.opts.overlap_tolerance) * packer.opts.w
    n = len(seeds)
    x = np.concatenate([seeds, seeds]).astype(float)  # stepped in place below
    start = x.copy()
    sign = np.concatenate([np.full(n, 1.0), np.full(n, -1.0)])[:, None]
    v_prev = field.direction(x) * sign
    live = np.arange(len(x))  # the paths still growing: a stopped path is not stepped again
    path = [x.copy()]
    first = np.zeros_like(x)  # each path's first step
    away = np.zeros(len(x), dtype=bool)  # has been 2 steps from its seed
    decided = np.zeros(len(x), dtype=bool)  # its first approach back to the seed is over
    in_run = np.zeros(len(x), dtype=bool)
    best = np.full(len(x), np.inf)  # nearest approach in the current run, and the heading there
    heading = np.zeros(len(x))
    for it in range(max_steps):
        if not live.size:
            break
        xa, va = x[live], v_prev[live]
        v = field.direction(xa)
        v *= np.where(_rowdot(v, va) < 0, -1.0, 1.0)[:, None]
        xm = xa + 0.5 * step * v
        v2 = field.direction(xm)
        v2 *= np.where(_rowdot(v2, v) < 0, -1.0, 1.0)[:, None]
        xn = xa + step * v2
        ok = shapely.contains_xy(packer.inner, xn[:, 0], xn[:, 1])
        ok &= packer.clearance(xn) >= thr
        ok &= _rowdot(v2, va) > 0.5  # no sudden reversal (a field singularity)
        live = live[ok]
        x[live] = xn[ok]
        v_prev[live] = v2[ok]
        grown = np.full(x.shape, np.nan)
        grown[live] = xn[ok]
        path.append(grown)
        moved = xn[ok] - xa[ok]
        if it == 0:
            first[live] = moved
        d = _rownorm(x[live] - start[live])
        watch = away[live] & ~decided[live]
        near = watch & (d < step)
        closer = near & (~in_run[live] | (d < best[live]))
        best[live[closer]] = d[closer]
        heading[live[closer]] = _rowdot(moved[closer], first[live[closer]])
        ended = watch & ~near & in_run[live]
        in_run[live[near]] = True
        decided[live[ended]] = True
        away[live] |= d > 2.0 * step
        stop = ended & (heading[live] > 0)
        if stop.any():
            live = live[~stop]
    paths = np.stack(path, axis=1)  # (2n, steps, 2)
    out = []
    for i in range(n):
        fwd = paths[i]
        bwd = paths[n + i]
        out.append((fwd[~np.isnan(fwd[:, 0])], bwd[~np.isnan(bwd[:, 0])]))
    return out


def _streamlines(seeds: np.ndarray, field, packer: _Packer, step: float, max_steps: int):
    """Integrate field streamlines both ways from each seed (midpoint rule), stopping outside
    the slice or near kept roads. Returns a list of (M, 2) polylines."""
    return [np.vstack([bwd[::-1], fwd[1:]]) for fwd, bwd in _streamline_halves(seeds, field, packer, step, max_steps)]


def _traced_lines(top: np.ndarray, grid: np.ndarray, traced: dict, field, packer: _Packer, step: float,
                  max_steps: int) -> list[tuple[np.ndarray, bool]]:
    """The streamlines of seeds ``grid[top]`` as (polyline mm, closed) pairs: a closed orbit's one turn
    (:func:`_orbit_return`), else :func:`_streamlines`' line kept off itself (:func:`_self_clear`).

    The halves traced for a seed before are reused (``traced``: grid index -> (forward, backward,
    samples committed then, the line made of them or None)). Roads committed since can only end a
    streamline earlier: a traced half is cut before its first point within the clearance of the new
    samples, which is where tracing it again would stop (every other test of a step depends on the
    field and the slice only); the line is made again only when a half was cut."""
    need = [int(g) for g in top if int(g) not in traced]
    if need:
        for g, (fwd, bwd) in zip(need, _streamline_halves(grid[need], field, packer, step, max_steps)):
            traced[g] = (fwd, bwd, len(packer.pts), None)
    thr = (1.0 - packer.opts.overlap_tolerance) * packer.opts.w
    trees: dict[int, cKDTree] = {}
    lines = []
    for g in top:
        fwd, bwd, n0, line = traced[int(g)]
        if len(packer.pts) > n0:
            if n0 not in trees:
                trees[n0] = _tree(packer.pts[n0:])
            halves = []
            for half in (fwd, bwd):
                near = np.flatnonzero(trees[n0].query(half[1:], distance_upper_bound=thr)[0] < thr)
                halves.append(half[:1 + near[0]] if near.size else half)
            if len(halves[0]) < len(fwd) or len(halves[1]) < len(bwd):
                line = None
            fwd, bwd = halves
        if line is None:
            j = _orbit_return(fwd, step)
            line = (fwd[:j], True) if j else (_self_clear(np.vstack([bwd[::-1], fwd[1:]]), len(bwd) - 1, thr), False)
        traced[int(g)] = (fwd, bwd, len(packer.pts), line)
        lines.append(line)
    return lines


def _orbit_return(fwd: np.ndarray, step: float) -> int | None:
    """Index at which a forward streamline half comes back to its seed, or None: a closed orbit
    (a contour field round a hole or a boss). Untraced, both halves would wind round it until
    ``max_steps``, a road lying on itself that the packer cuts everywhere. The return is the
    nearest approach to the seed, within one step of it and heading the same way (a path that
    only passes by, a U-turn, heads back), once the path has gone 2 steps from it; a spiral whose
    turns are less than a step apart therefore closes too, with a seam that short."""
    if len(fwd) < 5:
        return None
    d = _rownorm(fwd - fwd[0])
    away = np.flatnonzero(d > 2.0 * step)
    if not away.size:
        return None
    near = np.flatnonzero(d[away[0]:] < step) + away[0]
    if not near.size:
        return None
    # the closest point of the first pass near the seed
    run_end = near[0]
    while run_end + 1 < len(d) and d[run_end + 1] < step:
        run_end += 1
    j = int(near[0] + np.argmin(d[near[0]:run_end + 1]))
    if _rowdot((fwd[1] - fwd[0])[None], (fwd[j] - fwd[j - 1])[None])[0] <= 0:
        return None
    return j


def _self_clear(line: np.ndarray, seed: int, thr: float) -> np.ndarray:
    """A stretch of an open streamline round its seed point that never comes within ``thr`` mm of
    itself further along (a spiral round a field's centre, or a near-closed orbit whose two halves
    meet): grown from ``seed`` one point at a time on either side, shorter side first, a side stops
    at its first point too close to the part already kept. Closeness is point to segment, so two
    passes whose samples are staggered are caught too. The packer checks a road against the others
    but not against itself, so a winding root would lay its offsets on one another."""
    n = len(line)
    if n < 4:
        return line
    seg = np.diff(line, axis=0)
    s = np.concatenate([[0.0], np.cumsum(_rownorm(seg))])
    pairs = _tree(line).query_pairs(thr + 0.5 * float(_rownorm(seg).max()), output_type="ndarray")
    if len(pairs):
        pairs = pairs[np.abs(s[pairs[:, 1]] - s[pairs[:, 0]]) > 3.0 * thr]
    if len(pairs):
        # both ways round: point i against the segments either side of point j, and j against i's
        i, j = np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1], pairs[:, 0]])
        dist = np.full(len(i), np.inf)
        for k in (j - 1, j):  # segment k runs from point k to point k + 1
            ok = (k >= 0) & (k < n - 1)
            kk = np.clip(k, 0, n - 2)
            rel, d = line[i] - line[kk], seg[kk]
            t = np.clip(_rowdot(rel, d) / np.maximum(_rowdot(d, d), 1e-18), 0.0, 1.0)
            dist = np.where(ok, np.minimum(dist, _rownorm(rel - t[:, None] * d)), dist)
        close = dist < thr
        pairs = np.column_stack([i[close], j[close]])
    if not len(pairs):
        return line
    near: dict[int, list[int]] = {}
    for a, b in pairs.tolist():
        near.setdefault(a, []).append(b)
        near.setdefault(b, []).append(a)
    lo = hi = int(seed)
    open_lo, open_hi = lo > 0, hi < n - 1
    while open_lo or open_hi:
        grow_lo = open_lo and (not open_hi or s[seed] - s[lo] <= s[hi] - s[seed])
        nxt = lo - 1 if grow_lo else hi + 1
        if any(lo <= o <= hi for o in near.get(nxt, ())):
            if grow_lo:
                open_lo = False
            else:
                open_hi = False
            continue
        if grow_lo:
            lo = nxt
            open_lo = lo > 0
        else:
            hi = nxt
            open_hi = hi < n - 1
    return line[lo:hi + 1]


def _field_fill(packer: _Packer, polygon, field, opts: SeedOptions, prefix: str,
                accept, grid_step: float = 1.5, min_free: float = 1.5, min_length: float | None = None,
                max_families: int | None = None, trace_step: float = 1.0,
                cos_limit: float | None = None, tag: str = "field", max_pieces: int | None = None) -> int:
    """Seed the uncovered region along the field; ``accept(candidate, spans, length, pts)``
    records each family placed. Returns the number of families added.

    grid_step, min_free: seeds lie on a grid this many w apart and need this many w of free room
    (distance to kept roads, or to the boundary plus w/2); min_length: shortest streamline and
    kept road of a family, mm (default ``opts.min_family_length``); max_families: default
    ``opts.max_field_families``; trace_step: streamline step, w; cos_limit: the alignment filter's
    threshold (None: ``max_misalignment``); tag: the families' ``tags["source"]``; max_pieces:
    most kept pieces (spans) of all families added (a family that would pass it is not laid). The void fill (:func:`_void_fill`) uses a finer grid, less
    room and shorter roads."""
    w = opts.w
    minx, miny, maxx, maxy = polygon.bounds
    g = grid_step * w
    min_len = opts.min_family_length if min_length is None else float(min_length)
    cap = opts.max_field_families if max_families is None else int(max_families)
    gx, gy = np.meshgrid(np.arange(minx + g / 2, maxx, g), np.arange(miny + g / 2, maxy, g))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    grid = grid[shapely.contains_xy(packer.inner, grid[:, 0], grid[:, 1])]
    if len(grid) == 0:
        return 0
    boundary = shapely.union_all([polygon.boundary])
    d_edge = shapely.distance(shapely.points(grid), boundary)
    blocked = np.zeros(len(grid), dtype=bool)
    step = trace_step * w
    diag = math.hypot(maxx - minx, maxy - miny)
    max_steps = int(2 * diag / step) + 2
    added = pieces = 0
    # The grid's clearance is kept up to date from the newly committed samples only: the
    # nearest distance to all samples is the smaller of those to the old and to the new ones.
    clear = packer.clearance(grid)
    seen = len(packer.pts)
    traced: dict[int, tuple] = {}  # streamline halves per seed, see _traced_lines
    for _ in range(cap * 3):
        if added >= cap or (max_pieces is not None and pieces >= max_pieces):
            break  # every family lays at least one piece: none fits once the pieces are spent
        if len(packer.pts) > seen:
            clear = np.minimum(clear, _tree(packer.pts[seen:]).query(grid)[0])
            seen = len(packer.pts)
        free = np.minimum(clear, d_edge + w / 2)
        free[blocked] = 0.0
        ok = free >= min_free * w
        if not ok.any():
            break
        idx = np.flatnonzero(ok)
        top = idx[np.argsort(-free[idx], kind="stable")[:12]]
        traced_lines = _traced_lines(top, grid, traced, field, packer, step, max_steps)
        lengths = np.array([_polyline_length(np.vstack([p, p[:1]]) if c else p) for p, c in traced_lines])
        score = lengths * np.minimum(free[top], opts.max_offsets * w)
        best = int(np.argmax(score))
        seed_i = top[best]
        line, closed = traced_lines[best]
        # a closed orbit shorter than a circle of radius r_min cannot be printed round
        if lengths[best] < max(min_len, 2 * w, 2 * math.pi * opts.root_radius if closed else 0.0):
            blocked[_rownorm(grid - grid[seed_i]) < max(free[seed_i], 2 * w)] = True
            continue
        try:
            root, _ = fit_root(line, closed, opts.fit_tolerance, opts.max_knots,
                    min_radius=opts.root_radius)
        except ValueError:
            blocked[seed_i] = True
            continue
        m = min(opts.max_offsets, int(math.ceil(2 * free[seed_i] / w)) + 2)
        dmax = (m + 1) * w
        root, _ = _refine_root(root, [-dmax, dmax], opts.refine_tolerance * w, r_min=opts.min_radius, step=w)
        order = [0] + [k for i in range(1, m + 1) for k in (i, -i)]
        fam = Family(root, w, tuple(range(-m, m + 1)), id=f"{prefix}{added}", tags={"source": tag})
        cand = _Candidate(fam, order, "field", True, [], cos_limit)
        spans, length, pts = packer.place(cand)
        n_pieces = sum(len(v) for v in spans.values())
        if length < min_len or (max_pieces is not None and pieces + n_pieces > max_pieces):
            blocked[_rownorm(grid - grid[seed_i]) < max(0.5 * free[seed_i], 2 * w)] = True
            continue
        packer.commit(pts)
        accept(cand, spans, length, pts)
        added += 1
        pieces += n_pieces
    return added


class _RoadDirections:
    """Road directions (unit vectors, sign arbitrary) at any point: the tangent of the nearest
    committed road sample of a packer (a snapshot). The void fill traces along it where no field
    is given, so its roads run parallel to their neighbours."""

    def __init__(self, packer: _Packer) -> None:
        pts, own = packer.pts, packer.owner_id
        # Samples of one piece were committed in order along it, about h apart: a neighbour
        # in the array is the next sample of the same road when it has the same owner and is
        # close; a tangent from both such neighbours (one at a piece's end).
        d = np.diff(pts, axis=0)
        ok = (own[1:] == own[:-1]) & (_rownorm(d) < 3.0 * packer.h)
        t = np.zeros_like(pts)
        t[:-1] += np.where(ok[:, None], d, 0.0)
        t[1:] += np.where(ok[:, None], d, 0.0)
        n = _rownorm(t)
        good = n > 0
        self.t = t[good] / n[good, None]
        self.tree = _tree(pts[good]) if good.any() else None

    def direction(self, xy: np.ndarray) -> np.ndarray:
        if self.tree is None:
            return np.tile([1.0, 0.0], (len(xy), 1))
        _d, i = self.tree.query(xy)
        return self.t[i]


def _void_fill(packer: _Packer, polygon, opts: SeedOptions, prefix: str, accept, pieces_before: int) -> int:
    """Last pass: roads in the voids every earlier pass left (hole tips, sharp corners, truss
    nodes), traced along the nearest kept road (:class:`_RoadDirections`, field or not: the voids
    run across the field, whose streamlines there are too short), where at least
    :data:`VOID_MIN_ROOM` w of room is left; pieces as short as ``opts.piece_min``. Roads keep r_min
    and (with a field, which the packer holds) the plug pass's alignment filter like every other family; the pass adds at most :data:`VOID_PIECE_SHARE` of the ``pieces_before``
    (every piece is a strand). Returns the number of families added."""
    budget = int(VOID_PIECE_SHARE * pieces_before)
    if opts.void_fill_families <= 0 or packer.tree is None or budget <= 0:
        return 0
    direction = _RoadDirections(packer)
    return _field_fill(packer, polygon, direction, opts, prefix, accept, grid_step=VOID_GRID,
                       min_free=VOID_MIN_ROOM, min_length=opts.piece_min,
                       max_families=opts.void_fill_families, trace_step=VOID_TRACE_STEP,
                       cos_limit=math.cos(opts.plug_misalignment), tag="void", max_pieces=budget)


# ==========================================================================================
# strands and quality


def _span_tags(spans: dict[int, list[tuple[float, float, bool]]]) -> dict:
    return {str(k): [[float(a), float(b)] for a, b, _ in v] for k, v in sorted(spans.items())}


def family_strands(fs: FamilySet, spacing: float | None = None, use_spans: bool = True) -> list[Strand]:
    """Road centre lines of a family set as :class:`~cam.strands.Strand` polylines (mm).

    Every listed offset of every family is sampled about every ``spacing`` mm (default w/4)
    along its root parameter; with ``use_spans`` (default) only the parameter ranges in the
    family's ``tags["spans"]`` (``{"k": [[u0, u1], ...]}``, u the global root parameter, a
    closed range may run past S and wraps) are sampled, one strand per range — a range
    covering a whole closed offset gives a closed strand. Families without spans give whole
    offsets. Strands carry ``source = "<family id> k=<offset>"``.
    """
    return _family_strands(fs, spacing, use_spans, _OffsetCache())


def _family_strands(fs: FamilySet, spacing: float | None, use_spans: bool, cache: _OffsetCache) -> list[Strand]:
    """:func:`family_strands` with the offsets from ``cache``; all ranges of one offset are
    evaluated in one call (the evaluation is per point)."""
    out: list[Strand] = []
    for f in fs.families:
        spans = f.tags.get("spans") if use_spans else None
        S = f.root.n_segments
        h = spacing or f.spacing / 4
        for k in f.offsets:
            off, cp = cache.get(f, k)
            seg_len = np.maximum(off.segment_lengths(), 1e-9)
            ranges = spans.get(str(k), []) if spans is not None else [[0.0, float(S)]]
            params, closed = [], []
            for u0, u1 in ranges:
                full = f.closed and abs((u1 - u0) - S) < 1e-9
                a, b = math.floor(u0), math.ceil(u1)
                segs = np.arange(a, b) % S
                n = np.maximum(2, np.ceil(seg_len[segs] / h).astype(int))
                # s + j / c for j < c on every segment s, in one go (the same operations)
                first = np.repeat(np.cumsum(n) - n, n)
                u = np.repeat(np.arange(a, b), n) + (np.arange(int(n.sum())) - first) / np.repeat(n, n)
                u = u[(u >= u0 - 1e-12) & (u <= u1 + 1e-12)]
                if full:
                    params.append(np.mod(u, S) if f.closed else u)
                    closed.append(True)
                    continue
                # A closed family's range ending at u1 = S maps to 0, which evaluates the same.
                u = np.unique(np.concatenate(([u0], u, [u1])))
                params.append(np.mod(u, S) if f.closed else np.clip(u, 0, S))
                closed.append(False)
            if not params:
                continue
            pts = _evaluate_cp(cp, f.closed, np.concatenate(params))
            start = 0
            for uu, is_closed in zip(params, closed):
                piece = pts[start:start + len(uu)]
                start += len(uu)
                if is_closed or len(piece) >= 2:
                    out.append(Strand(piece, closed=is_closed, source=f"{f.id} k={k}"))
    return out


def _counts(fs: FamilySet, strands: list[Strand]) -> dict:
    return {"families": len(fs.families), "knots": int(sum(f.root.n_knots for f in fs.families)),
            "offsets": int(sum(len(f.offsets) for f in fs.families)), "pieces": len(strands),
            "road_length": float(sum(s.length for s in strands)), "links": len(fs.links)}


def seed_quality(fs: FamilySet, polygon, road_width: float, strands: list[Strand] | None = None) -> dict:
    """Coverage of a seeded family set before fitting (roads of width ``road_width`` mm)."""
    from cam.metrics import coverage

    strands = family_strands(fs) if strands is None else strands
    q = _counts(fs, strands)
    if strands and polygon.area > 0:
        c = coverage(strands, polygon, road_width)
        q.update(covered=float(c["covered"]), void=float(c["void"]), overlap=float(c["overlap"]),
                 outside=float(c["outside"]))
    else:
        q.update(covered=0.0, void=1.0, overlap=0.0, outside=0.0)
    return q


# ==========================================================================================
# entry point


def _parts(polygon) -> list[Polygon]:
    if polygon is None or polygon.is_empty:
        return []
    if isinstance(polygon, Polygon):
        return [polygon]
    parts = [g for g in getattr(polygon, "geoms", []) if isinstance(g, Polygon) and not g.is_empty]
    return sorted(parts, key=lambda p: (-round(p.area, 9), p.bounds))


def _vertex_count(poly: Polygon) -> int:
    return len(poly.exterior.coords) + sum(len(r.coords) for r in poly.interiors)


def _prepare_polygon(polygon, opts: SeedOptions, warnings: list[str]):
    if not isinstance(polygon, (Polygon, MultiPolygon)):
        kind = getattr(polygon, "geom_type", type(polygon).__name__)
        raise InputError(None, f"seeding needs a Polygon or MultiPolygon slice, got {kind}")
    if not polygon.is_valid:
        polygon = shapely.make_valid(polygon)
        polys = [g for g in shapely.get_parts(polygon) if isinstance(g, Polygon)]
        polygon = MultiPolygon(polys) if len(polys) > 1 else (polys[0] if polys else Polygon())
    parts = _parts(polygon)
    n = sum(_vertex_count(p) for p in parts)
    if n > opts.max_boundary_vertices:
        tol = opts.simplify_tolerance
        simple = polygon
        while True:
            simple = shapely.simplify(polygon, tol, preserve_topology=True)
            if sum(_vertex_count(p) for p in _parts(simple)) <= opts.max_boundary_vertices or tol > opts.w:
                break
            tol *= 2
        warnings.append(f"boundary with {n} vertices simplified (tolerance {tol:.3g} mm) to "
                        f"{sum(_vertex_count(p) for p in _parts(simple))}")
        polygon = simple
        parts = _parts(polygon)
    return polygon, parts


def _finish(cands_placed, links_all, tags, opts: SeedOptions | None = None,
            cache: _OffsetCache | None = None) -> FamilySet:
    fams = []
    placed_ids = set()
    for cand, spans, _length in cands_placed:
        f = cand.family
        offsets = tuple(sorted(spans))
        tags_f = dict(f.tags)
        tags_f["spans"] = _span_tags(spans)
        fams.append(Family(f.root, f.spacing, offsets, f.id, tags_f))
        placed_ids.add(f.id)
    links = []
    seen = set()
    for (fid, knot), (oid, oknot), rev in links_all:
        if fid in placed_ids and oid in placed_ids:
            key = tuple(sorted([(fid, knot), (oid, oknot)]))
            if key in seen:
                continue
            seen.add(key)
            links.append(KnotLink((fid, int(knot)), (oid, int(oknot)), bool(rev)))
    fs = FamilySet(fams, links, dict(tags)).synchronize()
    if opts is not None and opts.min_radius > 0:
        fs = _enforce_span_radius(fs, opts, cache)
    return fs


def trim_spans_to_radius(fs: FamilySet, options: SeedOptions | None = None) -> FamilySet:
    """``fs`` with every kept span of every offset cut to where its radius of curvature is at least
    ``options.min_radius`` (mm; pieces shorter than ``options.piece_min`` dropped, offsets and families
    left without road removed). For sets whose geometry changed after seeding, e.g. phase-shifted ones
    (:func:`cam.alternation.phase_shift_families`), whose inner offsets can turn tighter than the seeder
    checked. A set without a radius rule (``min_radius`` 0) is returned as a copy."""
    options = options or SeedOptions()
    if options.min_radius <= 0:
        return fs.copy()
    return _enforce_span_radius(fs, options)


def _enforce_span_radius(fs: FamilySet, opts: SeedOptions, cache: _OffsetCache | None = None) -> FamilySet:
    """Cut every kept span of every offset to where its radius of curvature is ≥ r_min (dense
    check on the final, synchronised roots: the packer checked a coarser grid); offsets left
    without a span are unlisted and families left without any are dropped. ``cache``: the
    offsets, kept for the strands of the result (same roots)."""
    cache = _OffsetCache() if cache is None else cache
    fams = []
    for f in fs.families:
        spans = f.tags.get("spans", {})
        S = f.root.n_segments
        new_spans = {}
        for k in f.offsets:
            ranges = spans.get(str(k), [])
            if not ranges:
                continue
            kept = _span_runs(cache.get(f, k)[1], f.closed, S, ranges, opts.min_radius, opts.piece_min)
            if kept:
                new_spans[str(k)] = kept
        if not new_spans:
            continue
        tags = dict(f.tags)
        tags["spans"] = new_spans
        fams.append(Family(f.root, f.spacing, tuple(sorted(int(k) for k in new_spans)), f.id, tags))
    ids = {f.id for f in fams}
    links = [lk for lk in fs.links if lk.a[0] in ids and lk.b[0] in ids]
    return FamilySet(fams, links, dict(fs.tags))


def _span_runs(cp: np.ndarray, closed: bool, S: int, ranges, r_min: float,
               piece_min: float, n: int = 64) -> list[list[float]]:
    """Sub-ranges of the parameter ranges ``ranges`` ([u0, u1], global root parameter, may wrap
    on a closed family) where the offset with control points ``cp`` keeps a radius of
    curvature ≥ ``r_min`` mm at ``n`` samples per segment, each at least ``piece_min`` mm long.
    The curvature of all ranges is evaluated in one call (it is per point)."""
    params = []
    for u0, u1 in ranges:
        m = max(int(math.ceil((u1 - u0) * n)), 2)
        u = np.linspace(u0, u1, m + 1)
        params.append((u0, u1, u, np.mod(u, S) if closed else np.clip(u, 0.0, S)))
    k_all = np.abs(_curvature_cp(cp, closed, np.concatenate([p[3] for p in params])))
    with np.errstate(invalid="ignore"):
        ok_all = np.isfinite(k_all) & (k_all * r_min <= 1.0)
    out = []
    start = 0
    for u0, u1, u, uu in params:
        ok = ok_all[start:start + len(u)]
        start += len(u)
        if ok.all():
            out.append([float(u0), float(u1)])
            continue
        step = _cum(_evaluate_cp(cp, closed, uu))
        for a, b, _full in _runs(ok, False):
            if step[b] - step[a] >= piece_min:
                out.append([float(u[a]), float(u[b])])
    return out


def _run_configuration(name: str, parts_info, polygon, field, opts: SeedOptions,
                       fit_memo: dict | None = None) -> tuple[FamilySet, list[Strand]]:
    packer = _Packer(polygon, opts, field)
    placed: dict[str, tuple] = {}
    skeleton: list[_Candidate] = []
    links_all = []
    for pi, (_part, ma, grp, wide) in enumerate(parts_info):
        cap = opts.max_offsets if (field is not None or not wide) else 10 ** 6
        cands: list[_Candidate] = []
        all_branches = {b.index for b in ma.branches}
        if name == "field" and field is not None:
            pass  # every road comes from the field fill below
        elif name in ("branches", "field"):
            if not (wide and field is not None):
                cands = _stroke_candidates(ma, grp, field, opts, all_branches, f"p{pi}b", cap, fit_memo)
        else:
            on_cycle = {b for c in ma.cycles for b in c.branches}
            cands = _hole_ring_candidates(_part, field, opts, cap, f"p{pi}h")
            cands += _loop_candidates(ma, grp, field, opts, cap, f"p{pi}l")
            rest = all_branches - on_cycle
            if rest or not ma.cycles:
                cands += _stroke_candidates(ma, grp, field, opts, rest if ma.cycles else all_branches,
                                            f"p{pi}t", cap, fit_memo)
        # Long, wide members first (they carry the load and should run unbroken).
        def priority(c: _Candidate):
            rank = {"hole": -1, "cycle": 0, "outer": 1, "branch": 2}.get(c.source, 3)
            return (rank if name == "loops" else 0, -c.family.root.length())
        cands.sort(key=priority)
        long_piece = max(opts.long_piece, opts.piece_min)
        for cand in cands:
            for my, oid, ok, rev in cand.links:
                links_all.append(((cand.family.id, my), (oid, ok), rev))
            spans, length, pts = packer.place(cand, min_length=long_piece)
            skeleton.append(cand)
            if length < opts.min_family_length:
                continue
            packer.commit(pts)
            placed[cand.family.id] = (cand, spans, length)
        if long_piece > opts.piece_min:
            # Second round: the short pieces, where the long ones of every family left room, and
            # the long ones grown into it (a sliver placed first would have cut a later family's
            # long road in two).
            for cand in cands:
                _place_more(packer, cand, placed, opts, cand)
    def accept(cand, spans, length, pts):  # a family the field fill or the void fill placed
        placed[cand.family.id] = (cand, spans, length)

    if field is not None:
        if opts.field_fill or name == "field":  # the field configuration is nothing but field fill
            _field_fill(packer, polygon, field, opts, f"{name[0]}f", accept)
        # Plug: where neither a skeleton road aligned with the field nor a field-seeded one
        # found room, the skeleton roads are laid after all (coverage before alignment).
        for cand in skeleton:
            plug = (dataclasses.replace(cand, cos_limit=math.cos(opts.plug_misalignment))
                    if opts.plug_misalignment < math.pi / 2 else dataclasses.replace(cand, filter_field=False))
            _place_more(packer, cand, placed, opts, plug, give_up=len(plug.order))
    _void_fill(packer, polygon, opts, f"{name[0]}v", accept,
               sum(len(v) for _c, spans, _l in placed.values() for v in spans.values()))
    cache = _OffsetCache()  # the span check and the strands read the same offsets
    fs = _finish(list(placed.values()), links_all, {"configuration": name}, opts, cache)
    for f in fs.families:
        f.tags["configuration"] = name
    return fs, _family_strands(fs, None, True, cache)


def _place_more(packer: _Packer, cand: _Candidate, placed: dict, opts: SeedOptions,
                filtered: _Candidate, give_up: int = 2) -> None:
    """Place ``filtered`` (``cand`` or a copy with other filters) again, growing the spans
    ``cand``'s family already has in ``placed`` and adding new pieces; records and commits."""
    fid = cand.family.id
    old = placed.get(fid)
    spans, length, pts = packer.place(filtered, give_up=give_up, prior=old[1] if old else None)
    if not spans or (old is None and length < opts.min_family_length):
        return
    placed[fid] = (cand, {k: sorted(v) for k, v in spans.items()}, (old[2] if old else 0.0) + length)
    packer.commit(pts)


def _configuration_names(configurations) -> tuple[str, ...]:
    """The configurations to seed, in :data:`CONFIGURATIONS` order; a bare string names one."""
    if configurations is None:
        return CONFIGURATIONS
    asked = [configurations] if isinstance(configurations, str) else list(configurations)
    for name in asked:
        if name not in CONFIGURATIONS:
            raise InputError(None, f"seeding: unknown configuration {name!r}; choose from "
                                   f"{', '.join(CONFIGURATIONS)}")
    if not asked:
        raise InputError(None, f"seeding: no configuration named; choose from {', '.join(CONFIGURATIONS)}")
    return tuple(c for c in CONFIGURATIONS if c in asked)


def seed_layer(polygon, field=None, options: SeedOptions | None = None, quality: bool = True,
               configurations: Sequence[str] | None = None, **overrides) -> SeedResult:
    """Seed spline families for one slice; see the module docstring for the method.

    Args:
        polygon: the slice, shapely Polygon or MultiPolygon (holes kept), mm.
        field: optional orientation field (``direction(xy)``), e.g. an
            :class:`~geometry.field.OrientationField` for this layer.
        options: :class:`SeedOptions`; keyword ``overrides`` replace single fields.
        quality: compute :attr:`SeedResult.quality` (coverage costs about as much as seeding;
            the pipeline can skip it). Without it, quality holds only the counts.
        configurations: names (from :data:`CONFIGURATIONS`) of the configurations to seed; None
            seeds all. Each configuration is seeded on its own (the medial axis and junction
            groups are shared), so one seeded alone is exactly the family set it is among the
            others; seeding one costs about half of seeding both.

    Returns:
        :class:`SeedResult` with the requested configurations in :data:`CONFIGURATIONS` order. A
        part narrower than one road gets a warning and no family; an empty slice gives empty sets.

    Raises:
        InputError: bad polygon or option, or a configuration name not in :data:`CONFIGURATIONS`
            (or none named).
    """
    names = _configuration_names(configurations)
    opts = options or SeedOptions()
    if overrides:
        try:
            opts = dataclasses.replace(opts, **overrides)
        except TypeError as exc:
            raise InputError(None, f"seeding: {exc}") from None
    warnings: list[str] = []
    polygon, parts = _prepare_polygon(polygon, opts, warnings)
    w = opts.w
    ma_all = medial_axis(polygon, resolution=opts.axis_resolution) if parts else None
    parts_info = []
    kept_parts = []
    for pi, part in enumerate(parts):
        ma = medial_axis(part, resolution=opts.axis_resolution) if len(parts) > 1 else ma_all
        r_max = max((float(b.radius.max()) for b in ma.branches), default=0.0)
        if r_max < w / 2:
            c = part.representative_point()
            warnings.append(f"part {pi} at ({c.x:.1f}, {c.y:.1f}) mm {NARROW_PART} "
                            f"({2 * r_max:.2f} mm < w = {w:g} mm): no family")
            continue
        lengths = np.concatenate([np.diff(_cum(b.points)) for b in ma.branches if len(b.points) > 1])
        radii = np.concatenate([0.5 * (b.radius[1:] + b.radius[:-1]) for b in ma.branches if len(b.points) > 1])
        order = np.argsort(radii)
        cum = np.cumsum(lengths[order])
        med = float(radii[order][np.searchsorted(cum, 0.5 * cum[-1])]) if len(cum) else 0.0
        wide = med > opts.wide
        parts_info.append((part, ma, _junction_groups(ma), wide))
        kept_parts.append(part)
    seeded = polygon
    configs, strands, report = {}, {}, {}
    fit_memo: dict = {}  # stroke root fits, shared by the configurations (each fit is pure)
    for name in names:
        fs, st = _run_configuration(name, parts_info, polygon, field, opts, fit_memo)
        configs[name] = fs
        strands[name] = st
        report[name] = seed_quality(fs, seeded, w, st) if quality else _counts(fs, st)
    return SeedResult(configs, ma_all, warnings, report, seeded, strands, opts)


# ==========================================================================================
# pictures and files


def plot_seed(path, polygon, result: SeedResult, configuration: str | None = None, field=None) -> Path:
    """Draw the part, its skeleton and one configuration's families (roots thin, kept roads as
    translucent bands of width w) to ``path`` (PNG/SVG/PDF), atomically. Matplotlib is imported
    here only."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from cam.outputs import atomic_path
    from geometry.medial_axis import plot_medial_axis

    name = configuration or next(iter(result.configurations), None)
    fs = result.configurations.get(name) if name else None
    minx, miny, maxx, maxy = polygon.bounds if not polygon.is_empty else (0, 0, 1, 1)
    width = 12.0
    height = max(3.0, width * (maxy - miny) / max(maxx - minx, 1e-9) + 1.2)
    fig, ax = plt.subplots(figsize=(width, min(height, 14.0)))
    for part in _parts(polygon):
        for ring in [part.exterior, *part.interiors]:
            x, y = ring.xy
            ax.fill(x, y, color="#eeeeee", zorder=0) if ring is part.exterior else ax.fill(x, y, color="white", zorder=0)
            ax.plot(x, y, color="0.2", lw=0.8, zorder=1)
    if field is not None:
        from geometry.field import plot_field

        plot_field(ax, field, bounds=(minx, miny, maxx, maxy), within=polygon, spacing=max(maxx - minx, maxy - miny) / 60)
    if result.medial_axis is not None:
        plot_medial_axis(ax, result.medial_axis, show_polygon=False, color="0.55")
    if fs is not None:
        cmap = plt.get_cmap("tab20")
        strands = result.strands.get(name) or family_strands(fs)
        fam_index = {f.id: i for i, f in enumerate(fs.families)}
        lw_pts = _mm_to_points(ax, fig, result.options.w)
        segs, cols = [], []
        for s in strands:
            fid = s.source.split(" ")[0]
            col = cmap(fam_index.get(fid, 0) % 20)
            p = s.path()
            segs.append(p)
            cols.append(col)
        ax.add_collection(LineCollection(segs, colors=cols, linewidths=lw_pts, alpha=0.45, zorder=2,
                                         capstyle="butt"))
        ax.add_collection(LineCollection(segs, colors=cols, linewidths=0.5, alpha=0.9, zorder=3))
        for f in fs.families:
            col = cmap(fam_index[f.id] % 20)
            pts, _ = f.root.sample(12)
            if f.closed:
                pts = np.vstack([pts, pts[:1]])
            ax.plot(pts[:, 0], pts[:, 1], color="k", lw=0.6, ls="--", zorder=4)
            ax.plot(f.root.knots[:, 0], f.root.knots[:, 1], "o", ms=2.5, color=col, mec="k", mew=0.4, zorder=5)
        for lk in fs.links:
            xy = fs.family(lk.a[0]).root.knots[lk.a[1]]
            ax.plot(xy[0], xy[1], "s", ms=5, mfc="none", mec="m", mew=1.0, zorder=6)
        q = result.quality.get(name, {})
        ax.set_title(f"seed '{name}': {q.get('families', 0)} families, {q.get('knots', 0)} knots, "
                     f"covered {100 * q.get('covered', 0):.1f} %, overlap {100 * q.get('overlap', 0):.1f} %, "
                     f"outside {100 * q.get('outside', 0):.1f} %", fontsize=10)
    ax.set_aspect("equal")
    ax.set_xlim(minx - 2, maxx + 2)
    ax.set_ylim(miny - 2, maxy + 2)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    fig.tight_layout()
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=130, format=out.suffix.lstrip(".") or "png")
    plt.close(fig)
    return out


def _mm_to_points(ax, fig, mm: float) -> float:
    """Line width in points that spans ``mm`` data units on an equal-aspect axes (approx.)."""
    fig.canvas.draw()
    x0, x1 = ax.get_xlim()
    bbox = ax.get_window_extent()
    return max(0.3, mm * bbox.width / max(x1 - x0, 1e-9) * 72.0 / fig.dpi)


def seed_to_file(part_path, field_path=None, layer_index: int | None = None, config_name: str = "branches",
                 out_json=None, preview_png=None, options: SeedOptions | None = None) -> SeedResult:
    """Seed one layer of a part file and write its family file (and a preview), atomically.

    Args:
        part_path: STL/STEP/TOO part (a TOO ``.npz`` brings its own field).
        field_path: optional field file (``.npz``/``.csv``); overrides the TOO field.
        layer_index: layer to seed (default: the middle layer).
        config_name: configuration written to ``out_json`` (one of :data:`CONFIGURATIONS`).
        out_json: family file path (``*.families.json``), or None.
        preview_png: picture path, or None.
        options: :class:`SeedOptions`.

    Raises:
        InputError: bad part/field file, layer out of range, unknown configuration.
    """
    from geometry.family_file import familyset_to_dict
    from geometry.field import OrientationField, load_field
    from geometry.parts import load_part
    from geometry.slicing import slice_part

    from cam.outputs import atomic_path

    if config_name not in CONFIGURATIONS:
        raise InputError(None, f"unknown configuration {config_name!r}; choose one of {', '.join(CONFIGURATIONS)}")
    part = load_part(part_path)
    layers = slice_part(part)
    if not layers:
        raise InputError(part_path, "the part has no layers")
    k = len(layers) // 2 if layer_index is None else int(layer_index)
    if not 0 <= k < len(layers):
        raise InputError(part_path, f"layer {k} out of range 0..{len(layers) - 1}")
    layer = layers[k]
    fld = None
    if field_path is not None:
        fld = load_field(field_path).for_z(layer.z)
    elif part.too is not None:
        fld = OrientationField.from_grid(part.too.x, part.too.y, part.too.theta, density=part.too.density)
    result = seed_layer(layer.polygon, fld, options)
    fs = result.configurations[config_name]
    fs.tags.update({"layer": layer.index, "z": float(layer.z)})
    if out_json is not None:
        text = json.dumps(familyset_to_dict(fs), indent=1, allow_nan=False) + "\n"
        with atomic_path(out_json) as tmp:
            Path(tmp).write_text(text, encoding="utf-8")
    if preview_png is not None:
        plot_seed(preview_png, result.polygon, result, config_name, field=fld)
    return result
