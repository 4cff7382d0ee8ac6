"""Ordering roads into strands: the paper's pruned graph and TSP (§2.4), with turning-radius-aware turns.

Units: mm and radians throughout.

A layer's families become a graph whose roads are the Bézier segments of their offsets, joined by
connections (U-turns, lane changes, bridges, joins, links) and by travel between pruned travel nodes;
a greedy walk covers every road once, each connection keeping the minimum turning radius r_min and,
with ``turn_policy="auto"``, priced against the layer's damage budget (overlap +3 % of the slice,
outside 0: none, alignment f −0.004; unguarded, ``"auto"`` is the policy with the fewest strands whose
turns all respect r_min, then the smallest excursion beyond the part or the ends). The walk is
realised as polylines within ``chord_tol`` (0.01 mm) of the splines and arcs.

The modules, each importing only those above it:

- :mod:`~cam.ordering.options`: :class:`OrderingOptions`, :data:`POLICIES` and every tuning constant;
- :mod:`~cam.ordering.reports`: :class:`TurnInfo` and :class:`OrderingReport`;
- :mod:`~cam.ordering.sampling`: adaptive sampling, turning radii, travel length;
- :mod:`~cam.ordering.connectors`: U-turns (semicircle, omega), skip sequences, lane lengths under r_min;
- :mod:`~cam.ordering.graph`: the pruned graph (:func:`build_graph`) and the families' kept pieces;
- :mod:`~cam.ordering.walk`: the greedy walk over the graph;
- :mod:`~cam.ordering.realiser`: a walk's steps as sampled strands and their turns;
- :mod:`~cam.ordering.audit`: every connection judged by r_min and priced; the damage budget;
- :mod:`~cam.ordering.layers`: seam rotation and layer continuation;
- :mod:`~cam.ordering.strategies`: greedy / improved (2-opt, Or-opt) behind :class:`OrderingStrategy`,
  and :func:`order_layer`.
"""

from __future__ import annotations

from cam.ordering.connectors import skip_sequences
from cam.ordering.graph import build_graph, graph_edge_counts, offset_pieces
from cam.ordering.layers import ContinuationReport, can_continue, link_layers, rotate_starts
from cam.ordering.options import DEFAULT_ALIGNMENT_BUDGET, POLICIES, RADIUS_SLACK, OrderingOptions
from cam.ordering.reports import OrderingReport, TurnInfo
from cam.ordering.sampling import discrete_turning_radii, sample_adaptive, strand_travel
from cam.ordering.strategies import STRATEGIES, GreedyTSP, ImprovedTSP, OrderingStrategy, order_layer

__all__ = [
    "POLICIES",
    "DEFAULT_ALIGNMENT_BUDGET",
    "RADIUS_SLACK",
    "OrderingOptions",
    "TurnInfo",
    "OrderingReport",
    "build_graph",
    "offset_pieces",
    "graph_edge_counts",
    "skip_sequences",
    "OrderingStrategy",
    "GreedyTSP",
    "ImprovedTSP",
    "STRATEGIES",
    "order_layer",
    "sample_adaptive",
    "discrete_turning_radii",
    "strand_travel",
    "rotate_starts",
    "can_continue",
    "ContinuationReport",
    "link_layers",
]
