""":func:`medial_axis`: the pruned medial axis of a Polygon or MultiPolygon (mm), part by part.
"""

from __future__ import annotations

import dataclasses

from shapely.geometry.base import BaseGeometry

from geometry.errors import InputError
from geometry.medial_axis.assembly import _assemble
from geometry.medial_axis.model import MedialAxis, MedialAxisConfig, _polygon_parts
from geometry.medial_axis.voronoi import _RawBranch, _part_branches


def medial_axis(polygon: BaseGeometry, config: MedialAxisConfig | None = None, **overrides) -> MedialAxis:
    """Pruned medial axis of a shapely Polygon or MultiPolygon (holes included), in mm.

    ``config`` holds the parameters (see :class:`MedialAxisConfig`); keyword ``overrides``
    replace single fields, e.g. ``medial_axis(poly, resolution=0.4, prune_ratio=1.0)``.
    The result is deterministic for a given input. Raises :class:`InputError` for a
    non-polygonal input or bad parameters; an empty polygon gives an empty skeleton.
    """
    cfg = config or MedialAxisConfig()
    if overrides:
        try:
            cfg = dataclasses.replace(cfg, **overrides)
        except TypeError as exc:
            raise InputError(None, f"medial axis: {exc}") from None
    parts = _polygon_parts(polygon)

    raw: list[_RawBranch] = []
    for part_index, part in enumerate(parts):
        raw.extend(_part_branches(part, part_index, cfg))
    return _assemble(raw, polygon, parts, cfg)
