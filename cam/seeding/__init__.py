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
     Optionally (``fork_turn`` > 0; off by default, it loses on the cantilever and the MBB beam)
     a member that ends at a junction but continues one member of the through stroke within
     ``fork_turn`` *forks* off it (:mod:`~cam.seeding.forks`): its stroke is extended back along
     that member and lays only the lanes on its side, packed first, so those lanes bend from the
     shared member into it instead of ending at the through stroke's roads; two strokes crossing
     at a node (an X) are uncrossed first where one of the weaker pair's members can then fork.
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

The modules, each importing only those above it:

- :mod:`~cam.seeding.options`: :class:`SeedOptions`, :data:`CONFIGURATIONS` and every tuning constant;
- :mod:`~cam.seeding.roots`: :func:`fit_root` (least-squares C¹ roots under r_min) and fast numerics;
- :mod:`~cam.seeding.offsets`: offsets of a root, their cache, and root refinement;
- :mod:`~cam.seeding.packer`: the packer (kept spans per offset) and its KD-trees;
- :mod:`~cam.seeding.skeleton`: junction groups, paired branch ends, strokes;
- :mod:`~cam.seeding.forks`: forks (lanes of a shared member bent into two) and uncrossed X nodes;
- :mod:`~cam.seeding.phase`: the strip model and a member's lateral phase;
- :mod:`~cam.seeding.strokes`: the ``"branches"`` candidates and their merges (KnotLinks);
- :mod:`~cam.seeding.loops`: the ``"loops"`` candidates, outer walks and hole rings;
- :mod:`~cam.seeding.fieldfill`: streamlines and the field fill;
- :mod:`~cam.seeding.voidfill`: the void fill along the nearest kept road;
- :mod:`~cam.seeding.quality`: :func:`family_strands` and :func:`seed_quality`;
- :mod:`~cam.seeding.spans`: :func:`trim_spans_to_radius`, kept spans cut to r_min;
- :mod:`~cam.seeding.configurations`: one configuration of one slice, pass by pass;
- :mod:`~cam.seeding.layer`: :class:`SeedResult` and :func:`seed_layer`;
- :mod:`~cam.seeding.files`: :func:`plot_seed` and :func:`seed_to_file`.
"""

from __future__ import annotations

from cam.seeding.files import plot_seed, seed_to_file
from cam.seeding.layer import SeedResult, seed_layer
from cam.seeding.options import CONFIGURATIONS, NARROW_PART, ROOT_RADIUS_MARGIN, SeedOptions
from cam.seeding.quality import family_strands, seed_quality
from cam.seeding.roots import fit_root
from cam.seeding.spans import trim_spans_to_radius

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
    "NARROW_PART",
    "ROOT_RADIUS_MARGIN",
    "trim_spans_to_radius",
]
