"""Plastic gap fill: variable-width matrix-only roads in the voids the fiber roads leave.

The spline planner's fiber roads leave voids (the paper, §3.2: "gaps between different spline
families"; thin slivers where truss members converge, triangles at junctions and corners) that
fiber cannot fill under its minimum turning radius. As PrusaSlicer's gap fill does, they are filled
with plastic roads as wide as the void, along its medial axis.

Method (lengths mm, areas mm²; w = ``GapFillOptions.road_width``):

1. **Void.** The slice minus the footprint of the given roads, built exactly as
   :func:`cam.metrics.coverage` builds it (:func:`cam.metrics.road_footprint`: each strand
   buffered by half its own width, flat caps), so the void filled is the void the metric reports.
   Components smaller than ``min_area`` are left.
2. **Thick voids: contour-parallel loops.** Where a void is at least 2w across, closed loops of
   width w go at insets w/2, 3w/2, ...: loop k is the boundary of (V ⊖ (k+1)w) ⊕ w/2 (⊖/⊕: erosion
   and dilation by a disc), a morphological opening, so a loop lies only where the void is at least
   2w wide and its two sides are at least w apart: loops neither leave the void nor lay material
   twice. (Below 2w a loop's two sides would overlap; such voids go to step 3, one road up to
   ``max_width`` wide.)
3. **Thin voids, and what the loops leave: medial-axis roads.** A road centred on the void's medial
   axis with the local width 2r (r the inscribed radius) touches both sides of the void: it fills
   the void there and overlaps nothing. The axis is the Voronoi diagram of boundary samples (every
   ``resolution`` mm) restricted to the void, computed for all void components in one Delaunay
   triangulation; r is the distance to the boundary. Pruning is that of
   :mod:`geometry.medial_axis` in two vectorised steps: a Voronoi ridge is kept only when its two
   generating samples are more than :data:`AXIS_ARC_RATIO` times their distance apart along the
   boundary (the void's two sides, not facet noise or the two legs of a blunt corner: a right-angle
   corner has ratio √2 and goes, a 60° wedge ratio 2 and stays), then leaves protruding less than
   max(:data:`LEAF_PRUNE_RATIO` r_J, resolution) beyond their junction's disc go. (One call of
   :func:`geometry.medial_axis.medial_axis` per void component cost ~10 ms each, 0.3–0.6 s per MBB
   layer; this skeleton costs about a tenth of that.) Free ends, where the axis stops short of the
   void's end wall, are prolonged along the end tangent up to the wall, by at most the end radius,
   so the flat cap reaches the wall.

   Along each branch the width 2r is averaged over ±w/2 of arc length (inside a junction's disc
   it takes the value just outside: the junction's radius is not the branch's width); stretches
   narrower than ``min_gap`` are left (a road much wider than its gap mostly lays material twice);
   the rest, clipped to [``min_width``, ``max_width``], is cut into pieces about ``piece_length``
   long, each printed at its length-weighted mean width rounded to ``width_step``, and
   neighbours of equal width are merged: pieces are few. Consecutive pieces meet in the middle of
   a segment, where both flat caps are square to it, so they abut exactly. Gaps narrower than
   ``min_width`` overlap their neighbours a little, voids wider than ``max_width`` (below 2w) keep
   a thin unfilled margin.
4. **Short roads** (a loop, or a connected network of medial-axis pieces, by its total length)
   under ``min_length`` are dropped.
5. **Order.** A nearest-neighbour chain from ``start`` (by default the end of the last given
   strand): an open road is entered at its nearer end, a loop at its nearest vertex.
   Deterministic: roads are generated in a fixed order and ties go to the lower index.

Numbers along the axis are computed with numpy over all branches at once; Python loops run over
roads and branches, never over samples.

Public API: :class:`GapFillOptions`, :func:`fill_gaps`, :func:`void_parts`, :data:`AXIS_ARC_RATIO`,
:data:`LEAF_PRUNE_RATIO`.

The modules, each importing only those above it:

- :mod:`~cam.gapfill.options`: :class:`GapFillOptions` and every tuning constant;
- :mod:`~cam.gapfill.voids`: the void (step 1, :func:`void_parts`) and the loops of thick voids (step 2);
- :mod:`~cam.gapfill.skeleton`: the voids' medial axis, pruned (step 3);
- :mod:`~cam.gapfill.pieces`: roads along the axis: widths, pieces, prolonged ends (step 3);
- :mod:`~cam.gapfill.fill`: :func:`fill_gaps`, short roads dropped and the order (steps 4–5).
"""

from __future__ import annotations

from cam.gapfill.fill import fill_gaps
from cam.gapfill.options import AXIS_ARC_RATIO, LEAF_PRUNE_RATIO, GapFillOptions
from cam.gapfill.voids import void_parts

__all__ = [
    "GapFillOptions",
    "fill_gaps",
    "void_parts",
    "AXIS_ARC_RATIO",
    "LEAF_PRUNE_RATIO",
]
