"""Counts and lengths (mm) of a layer's strands in printing order: strands, fiber strands, cuts.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cam.metrics.paths import _cached
from cam.strands import FIBER, Strand


def strand_stats(strands: Sequence[Strand], memo: dict | None = None) -> dict:
    """Counts and lengths of a layer's strands, in printing order.

    Returns:
        dict with ``strands`` (count), ``fiber_strands``, ``cuts`` (fiber strands that end with a cut:
        fiber strands minus those continuing into the next layer), ``extruded_length`` (mm of road),
        ``fiber_length`` (mm of it laid with fiber) and ``travel_length`` (mm, straight moves from each
        strand's end to the next one's start; travel before the first and after the last strand of the
        layer is not included).
        ``memo``: see :func:`layer_metrics`.
    """
    fiber = [s for s in strands if s.kind == FIBER]
    length = {id(s): _cached(memo, "length", (s,), lambda: s.length) for s in strands}
    extruded = float(sum(length[id(s)] for s in strands))
    if len(strands) > 1:
        ends = np.array([s.end for s in strands[:-1]])
        starts = np.array([s.start for s in strands[1:]])
        travel = float(np.linalg.norm(starts - ends, axis=1).sum())
    else:
        travel = 0.0
    return {
        "strands": len(strands),
        "fiber_strands": len(fiber),
        "cuts": len(fiber) - sum(1 for s in fiber if s.continues_to_next_layer),
        "extruded_length": extruded,
        "fiber_length": float(sum(length[id(s)] for s in fiber)),
        "travel_length": travel,
    }
