"""Pruned medial axis (skeleton) of a slice polygon, with the inscribed radius along it.

The skeleton is the Voronoi diagram of dense boundary samples, restricted to the polygon's
interior; it is turned into a graph whose degree-2 chains are contracted into *branches*
and whose spurious leaf branches (from corners and boundary noise) are pruned.

Pruning rule (documented, iterated to a fixed point)
----------------------------------------------------
A *leaf branch* runs from a junction J (degree >= 3) to a free end E (degree 1); r(x) is the
inscribed radius (mm) at skeleton point x. The *core* is every skeleton point not on a leaf
branch (junctions included). A leaf is spurious when the inscribed disc at its tip lies inside
a slightly grown disc of the core:

    there is a core point v with  |x_E - x_v| + r_E  <  r_v + max(prune_ratio * r_v, min_protrusion)

i.e. the tip protrudes by less than ``prune_ratio * r_v`` beyond the disc at v (the
protrusion is |x_E - x_v| + r_E - r_v). With v = J this is the classic "branch length vs.
inscribed radius" test; letting v range over the whole core also removes noise hanging off
noise (a tooth on a spike on a noisy circle is inside the big central disc). Examples with the
default ``prune_ratio`` 0.8: a rectangle's corner branch protrudes (sqrt 2 - 1) r_J = 0.41 r_J
and goes; a boundary bump of height b on a member of half-width R goes when b < 0.8 R; a
60-degree corner (protrusion 1.0 r_J) and a truss member that sticks out by more than 0.8
of the junction radius stay.

All spurious leaves of a round are removed together (so both corner branches at a rectangle's
end go, leaving one centre line), chains are contracted again, and rounds repeat until none
is spurious. Branches on cycles are never leaves, so cycles (around holes) always survive.
A blob-like part whose skeleton would shrink below half its largest inscribed radius (a
square, a triangle, a disc) keeps the two doomed leaves that make the straightest path through
its widest point (a square keeps a diagonal). Finally, free-end tips whose inscribed radius is
below ``resolution / 2`` (a sharp corner the sampling cannot resolve) are trimmed.

Units are mm throughout.

Public API: :func:`medial_axis` → :class:`MedialAxis` (:class:`Branch`, :class:`Cycle`), :class:`MedialAxisConfig`,
:func:`plot_medial_axis`, :func:`graph_chains`, and the node kinds :data:`JUNCTION`, :data:`END`, :data:`CHAIN`,
:data:`ANCHOR`.

The modules, each importing only those above it:

- :mod:`~geometry.medial_axis.model`: the node kinds, :class:`MedialAxisConfig` (every tuning option),
  :class:`Branch`, :class:`Cycle`, :class:`MedialAxis`;
- :mod:`~geometry.medial_axis.chains`: :func:`graph_chains`, degree-2 chains of a graph;
- :mod:`~geometry.medial_axis.pruning`: the pruning rule above, blob spanning pairs, tip trimming;
- :mod:`~geometry.medial_axis.voronoi`: boundary samples, the interior Voronoi graph, raw branches per part;
- :mod:`~geometry.medial_axis.assembly`: smoothed, resampled branches and the cycles around holes;
- :mod:`~geometry.medial_axis.build`: :func:`medial_axis`;
- :mod:`~geometry.medial_axis.plot`: :func:`plot_medial_axis` (matplotlib imported when called).
"""

from __future__ import annotations

from geometry.medial_axis.build import medial_axis
from geometry.medial_axis.chains import graph_chains
from geometry.medial_axis.model import ANCHOR, CHAIN, END, JUNCTION, Branch, Cycle, MedialAxis, MedialAxisConfig
from geometry.medial_axis.plot import plot_medial_axis

__all__ = [
    "MedialAxisConfig",
    "Branch",
    "Cycle",
    "MedialAxis",
    "medial_axis",
    "plot_medial_axis",
]
