"""How a slice is seeded: :class:`SeedOptions`, the configuration names and every tuning constant of the stage.

Units: mm and radians; margins are shares of r_min, the void-fill and hole-ring constants shares or multiples
of the road width w. Each constant says what moving it trades.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from geometry.errors import InputError


#: Names of the configurations :func:`seed_layer` produces, in order.
CONFIGURATIONS = ("branches", "loops", "field")
#: The words of the warning for a slice part narrower than one road (no family): the plan reports those
#: parts as fallbacks (cam.pipeline.record_plastic_regions) and leaves the per-layer warning out.
NARROW_PART = "is narrower than one road"

#: Roots keep a radius of curvature of at least r_min·(1 + this): the fitter asks for
#: r_min·(1 + its radius_margin) on every offset and needs some room to move the root.
#: More leaves the fitter more room above r_min, at roots smoothed further from the centre lines.
ROOT_RADIUS_MARGIN = 0.05
#: Offsets are kept only where their radius of curvature is at least r_min·(1 + this).
#: More keeps offsets further from their tight turns, at shorter kept spans (less road).
SPAN_RADIUS_MARGIN = 0.01
#: Centre lines are smoothed to r_min·(1 + this) before the root fit, leaving the cubic fit some
#: room above the roots' limit.
#: More smooths centre lines further from where they run, less leaves more segments to the repair.
SMOOTH_RADIUS_MARGIN = 0.12
#: Rings an outer walk lays beyond the member half-width (95th percentile of its skeleton radius)
#: / w + 1: where a hole sits in a block (the L bracket's ends) the boundary is farther than the
#: half-width and only more rings reach it (L bracket loops: covered 0.842 -> 0.867, 4 pieces).
#: More reaches a farther boundary from the outer walk, at more rings to pack (time).
OUTER_EXTRA_RINGS = 3
#: Void fill (the last pass): seeds on a grid this many w apart ...
#: Finer finds smaller voids, at more seeds to trace (time).
VOID_GRID = 0.75
#: ... need this many w of room (distance to kept roads, or to the boundary plus w/2).
#: Less seeds narrower voids too, at more short pieces (fiber cuts).
VOID_MIN_ROOM = 1.0
#: ... and trace their streamlines in steps of this many w; the pass adds at most this share of
#: the pieces seeded before it (each piece is a strand).
#: Smaller traces the void streamlines closer to the road directions, at more steps (time).
VOID_TRACE_STEP = 0.5
#: More fills more voids, at more pieces (each a fiber cut).
VOID_PIECE_SHARE = 0.12
#: Hole rings (``loops``): a hole is round enough for concentric rings when its area is at least
#: this share of its convex hull's, ...
#: Lower gives rings to less convex holes, whose tips the rings then leave open.
HOLE_RING_CONVEXITY = 0.97
#: ... the smallest radius of its edge is at least this share of its inscribed circle's radius
#: (a circle or a slot: 1, an ellipse: its axis ratio, a triangle with tips rounded to a fifth of
#: its inscribed radius: 0.2 — rings round it covered 0.91-0.93 against the loops' 0.93-0.94), ...
#: Lower gives rings to holes with sharper ends, whose tips the rings then leave open.
HOLE_RING_ROUNDNESS = 0.25
#: ... the first ring that keeps r_min stands off it by at most this many w, ...
#: More gives rings to holes whose first ring stands farther off, leaving a gap at the hole.
HOLE_RING_STANDOFF = 1.5
#: ... and, with a field, a ring is laid while at least this share of its length runs within
#: ``max_misalignment`` of the field.
#: Lower lays rings where they run further across the field (alignment f given up).
HOLE_RING_ALIGNED = 0.95
#: ... for at least this many rings (a plate in tension: its field runs round the hole for one).
#: More keeps the skeleton loops round holes the field runs round only near them.
HOLE_RING_MIN_ALIGNED = 2

#: Lateral phases a member's offsets may take, as fractions of w (the strip model is symmetric
#: under δ -> -δ and periodic in w, so [0, w/2] covers every phase).
#: More steps find finer phases, at more strip-model scores (time).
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

#: A moved root may fit its line this many w worse than the centred root fits the centre line.
#: More keeps moved roots that fit their line worse, less keeps more members on centred roots.
PHASE_FIT_SLACK = 0.25

#: Shortest segment a cut may leave, mm: a sliver segment under wide offsets turns its offsets into
#: near-cusps that the fit cannot move without breaking r_min (a 0.125 mm one did on the MBB).
#: Less cuts nearer where asked, at slivers whose offsets the fit cannot move.
MIN_CUT_SEGMENT = 1.0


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
    fork_turn: a member ending at a junction (or one of two strokes crossing there, an X) that
        continues one member of the through stroke within this angle forks off it: its stroke takes
        that member's lanes on its side instead of ending at the through stroke's roads
        (:mod:`~cam.seeding.forks`); 0 disables. At the default 40° (with no fiber outside the part)
        the MBB plan prints 24.0 fiber strands a layer instead of 25.1 at void 0.024 instead of 0.028; the
        cantilever 21.6 instead of 21.0 with 31 mm more fiber a layer, void 0.026 instead of 0.028; the MBB
        beam (contour), the L bracket and the Kirsch plate are unchanged (docs/design-decisions.md).
    fork_trim: a fork's lanes end on its member Q a little before the node at Q's far end (no merge bend
        there), so that Q's own stroke lays Q's lanes through that node and meets the fork's lanes end to end,
        in line (:func:`~cam.seeding.forks._fork_end`); off, the fork bends onto the stroke through that node
        and blocks Q's own lanes up to it. Off by default: by the plan's price (30 mm of fiber a cut) it wins
        11 mm a layer on the MBB and 10 mm on the cantilever but loses 16 mm on the MBB at r_min 0.25
        (docs/design-decisions.md).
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
    fork_turn: float = math.radians(40.0)  # wider: more lanes bend through nodes instead of ending there, but bend sharper
    fork_trim: bool = False  # on: a fork ends short of Q's far node, Q's own lanes thread it; off: it bends onto that node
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
            (0 <= self.fork_turn < math.pi / 2, "fork_turn must be in [0, pi/2)"),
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
