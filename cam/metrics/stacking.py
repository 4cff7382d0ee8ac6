"""Stacking between consecutive layers: seams on seams, void over void (fractions of the upper layer).

Seam points are mm; two seams stack when within :data:`SEAM_RADIUS_FACTOR` road widths.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from scipy.spatial import cKDTree

from cam.metrics.paths import _cached
from cam.strands import Strand


#: Endpoints within this many road widths of one in the layer below count as a stacked seam.
SEAM_RADIUS_FACTOR = 2.0


def _seams(strands: Sequence[Strand], drop_end_if_continues: bool, drop_first_start: bool) -> np.ndarray:
    """Seam points of a layer, (S, 2) mm: start and end of open strands, the start of closed ones."""
    pts = []
    for i, s in enumerate(strands):
        if len(s.points) == 0:
            continue
        if not (drop_first_start and i == 0):
            pts.append(s.start)
        if not s.closed and not (drop_end_if_continues and s.continues_to_next_layer):
            pts.append(s.end)
    return np.array(pts, dtype=float).reshape(-1, 2)


def stacked_seams(
    strands_below: Sequence[Strand],
    strands_above: Sequence[Strand],
    road_width: float,
    radius_factor: float = SEAM_RADIUS_FACTOR,
) -> float:
    """Fraction of the upper layer's seams that sit on a seam of the layer below.

    A seam is a strand's start or end (an open strand has two, a closed strand one: its start, where
    it also ends). An upper seam is stacked when a seam of the layer below lies within
    ``radius_factor × road_width`` mm (default 2 w). A strand carried across the layer change without
    a cut (``continues_to_next_layer``) leaves no seam there: its end below and the first upper
    strand's start are left out.

    Returns:
        stacked upper seams / upper seams, in [0, 1]; 0 when the upper layer has no seam.
    """
    carried = any(s.continues_to_next_layer for s in strands_below)
    below = _seams(strands_below, drop_end_if_continues=True, drop_first_start=False)
    above = _seams(strands_above, drop_end_if_continues=False, drop_first_start=carried)
    if len(above) == 0 or len(below) == 0:
        return 0.0
    dist, _ = cKDTree(below).query(above, k=1)
    return float(np.mean(dist <= radius_factor * road_width * (1 + 1e-9)))


def stacked_gaps(void_below, void_above) -> float:
    """Fraction of the upper layer's void area that lies over void of the layer below.

    Args:
        void_below, void_above: shapely void geometry (``coverage(...)["void_geometry"]``), mm², or None.

    Returns:
        area(void_below ∩ void_above) / area(void_above) in [0, 1]; 0 when the upper layer has no void.
    """
    if void_above is None or void_above.is_empty or void_above.area <= 0:
        return 0.0
    if void_below is None or void_below.is_empty:
        return 0.0
    return float(min(1.0, shapely.intersection(void_below, void_above).area / void_above.area))


def _stacked_gaps(void_below, void_above, memo: dict | None = None) -> float:
    return _cached(memo, "stacked_gaps", (void_below, void_above),
                   lambda: stacked_gaps(void_below, void_above))
