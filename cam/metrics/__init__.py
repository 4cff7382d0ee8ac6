"""Toolpath quality metrics: alignment (paper eq. 5), coverage, turning radius, strand counts, stacking.

All lengths are mm, areas mm², angles radians. A *strand* is :class:`cam.strands.Strand` (a polyline
``points`` (M, 2) mm, printed in order); a *slice* is a shapely Polygon/MultiPolygon (mm); a *field* is
anything with ``direction(xy (N, 2)) -> (N, 2)`` unit vectors (:class:`geometry.field.OrientationField`).

Definitions (the README's metrics section repeats them for users):

- **alignment f** — the paper's eq. 5: the mean over samples of ``|t̂ · v|``, t̂ the unit road direction,
  v the unit field direction at the sample. Samples are taken every ``spacing`` mm of arc length
  (segment midpoints of a uniform subdivision) rather than uniformly in each Bézier segment's parameter,
  so that every millimetre of road weighs the same whatever planner made it.
- **roads** — each strand buffered by half its width (``Strand.width`` when set, as on variable-width
  plastic gap fill, else the process road width w) with round joins and flat caps (``cap="flat"``, default:
  a strand ending on the slice edge deposits up to the edge, as the fiber is cut there) or round caps.
- **covered** — area(slice ∩ union of roads) / area(slice); **void** = 1 − covered.
- **overlap** — area inside the slice covered by two or more roads / area(slice). A strand's own
  passes count separately: every strand is split into *pieces*, each buffered by w/2 with flat caps,
  and the overlap is the union of the pairwise intersections of all pieces of all strands. Cuts go
  (a) at sharp vertices (turning > :data:`SHARP_TURN`): the inside of such a corner is laid by both
  legs and counts, ``(w/2)² tan(δ/2)`` for a corner turning δ; (b) in the middle of a segment
  wherever the accumulated smooth turning passes another :data:`PIECE_TURN` — a piece turning less
  than a right angle cannot fold back onto itself, so hairpins, loops and spirals are counted, while
  the two flat caps are square to the same segment and abut exactly, so a smooth curve gains
  nothing; (c) at every vertex where the road turns tighter than ``TIGHT_FACTOR · w/2`` (see
  :func:`turning_radii`, window w/2), making single-segment pieces whose rectangles overlap on the
  inside of the turn, as the material does. Closed strands start in the middle of a segment.
  The union of the pieces and of discs at the cut points (round joins) is the road footprint.
  Paths are first simplified (Douglas–Peucker) to ``w · SIMPLIFY`` (w/200), which bounds the work
  on densely sampled strands and moves areas by far less than the reported rounding.
- **outside** — area(union of roads − slice) / area(union of roads): the share of the deposited
  footprint that lies outside the slice.
- **kinds** — coverage, overlap and outside count every strand, fiber and plastic: all deposit
  material. Alignment f and the minimum turning radius of :func:`layer_metrics` are properties of the
  fiber roads (eq. 5 and the r_min constraint are about fiber): they are taken over the layer's fiber
  strands, so plastic gap fill (matrix only, turning as tight as its void) does not enter them; a layer
  with no fiber strand at all (fiber disabled, every planned road printed as plastic) is measured
  over all its strands. The functions themselves take an optional ``kind``. In :func:`strand_stats`
  ``strands`` counts every strand, ``fiber_strands`` and ``cuts`` fiber only.

Public API: :func:`sample_polyline`, :func:`alignment`, :func:`alignment_per_strand`, :func:`turning_radii`,
:func:`min_turning_radius`, :func:`road_footprint`, :func:`coverage`, :func:`coverages`, :func:`strand_stats`,
:func:`stacked_seams`, :func:`stacked_gaps`, :func:`fiber_roads`, :func:`layer_metrics`, :func:`total_metrics`.

The modules, each importing only those above it:

- :mod:`~cam.metrics.paths`: polylines as printed, arc-length samples, the per-plan memo;
- :mod:`~cam.metrics.align`: alignment f (eq. 5), :data:`ALIGNMENT_SPACING`;
- :mod:`~cam.metrics.radii`: turning radii from circumscribed circles, :data:`RADIUS_WINDOW`;
- :mod:`~cam.metrics.footprints`: road footprints, pieces for the overlap count, covered/overlap/outside,
  :data:`SHARP_TURN`, :data:`PIECE_TURN`, :data:`TIGHT_FACTOR`, :data:`SIMPLIFY`;
- :mod:`~cam.metrics.counts`: strand counts and lengths;
- :mod:`~cam.metrics.stacking`: seams and voids stacked between consecutive layers, :data:`SEAM_RADIUS_FACTOR`;
- :mod:`~cam.metrics.report`: the per-layer and whole-part report (report.json).

``_alignment_samples``, ``_json_number`` and ``_stacked_gaps`` are also re-exported (not in ``__all__``):
:func:`cam.pipeline.measure` imports them from here.
"""

from __future__ import annotations

from cam.metrics.align import ALIGNMENT_SPACING, _alignment_samples, alignment, alignment_per_strand
from cam.metrics.counts import strand_stats
from cam.metrics.footprints import PIECE_TURN, SHARP_TURN, SIMPLIFY, TIGHT_FACTOR, coverage, coverages, road_footprint
from cam.metrics.paths import sample_polyline
from cam.metrics.radii import RADIUS_WINDOW, min_turning_radius, turning_radii
from cam.metrics.report import _json_number, fiber_roads, layer_metrics, total_metrics
from cam.metrics.stacking import SEAM_RADIUS_FACTOR, _stacked_gaps, stacked_gaps, stacked_seams

__all__ = [
    "sample_polyline",
    "ALIGNMENT_SPACING",
    "alignment",
    "alignment_per_strand",
    "RADIUS_WINDOW",
    "turning_radii",
    "min_turning_radius",
    "SHARP_TURN",
    "PIECE_TURN",
    "TIGHT_FACTOR",
    "SIMPLIFY",
    "road_footprint",
    "coverage",
    "coverages",
    "strand_stats",
    "SEAM_RADIUS_FACTOR",
    "stacked_seams",
    "stacked_gaps",
    "fiber_roads",
    "layer_metrics",
    "total_metrics",
]
