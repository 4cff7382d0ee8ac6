"""Joining strands after ordering: fewer fiber cuts, priced in alignment.

The ordering (:mod:`cam.ordering`) joins the roads of each family and of families sharing knots; what it
leaves are strands that end where a lane meets a node, an edge or a road it cannot turn onto. This stage
looks at the layer as a whole: every pair of strand ends within reach gets its least misaligned Dubins
connector at r_min (:mod:`geometry.dubins`) that stays in the part and keeps clear of every other road;
joins are made cheapest first while a connector costs less than ``cut_cost`` (mm of misaligned road one
cut is worth: the one knob, ``--cut-cost``), each end once, never closing a chain on itself, and chains
still too short to carry fiber are undone. Pieces too short for fiber on their own join fiber strands
this way and carry fiber too. Every fiber strand end left gets a reason (the *cut ledger*,
:data:`CUT_REASONS`).

The modules, each importing only those above it:

- :mod:`~cam.joining.options`: :class:`JoinOptions` and every tuning constant;
- :mod:`~cam.joining.connectors`: strand ends, feasible connectors and their price;
- :mod:`~cam.joining.chains`: matching, chains, the cut ledger and travel order (:func:`join`).

Units: mm, radians.
"""

from __future__ import annotations

from cam.joining.chains import CUT_REASONS, join
from cam.joining.connectors import ConnectorFinder, End, strand_ends
from cam.joining.options import DEFAULT_CUT_COST, JoinOptions

join_strands = join

__all__ = ["CUT_REASONS", "DEFAULT_CUT_COST", "JoinOptions", "ConnectorFinder", "End", "strand_ends", "join_strands"]
