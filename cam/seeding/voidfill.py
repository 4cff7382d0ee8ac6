"""Void fill, the last pass: roads in what every earlier pass left, along the nearest kept road
(:class:`_RoadDirections`), on the :data:`VOID_GRID` grid where :data:`VOID_MIN_ROOM` w of room is left.
Units: mm.
"""

from __future__ import annotations

import math

import numpy as np

from cam.seeding.fieldfill import _field_fill
from cam.seeding.options import VOID_GRID, VOID_MIN_ROOM, VOID_PIECE_SHARE, VOID_TRACE_STEP, SeedOptions
from cam.seeding.packer import _Packer, _tree
from cam.seeding.roots import _rownorm


class _RoadDirections:
    """Road directions (unit vectors, sign arbitrary) at any point: the tangent of the nearest
    committed road sample of a packer (a snapshot). The void fill traces along it where no field
    is given, so its roads run parallel to their neighbours."""

    def __init__(self, packer: _Packer) -> None:
        pts, own = packer.pts, packer.owner_id
        # Samples of one piece were committed in order along it, about h apart: a neighbour
        # in the array is the next sample of the same road when it has the same owner and is
        # close; a tangent from both such neighbours (one at a piece's end).
        d = np.diff(pts, axis=0)
        ok = (own[1:] == own[:-1]) & (_rownorm(d) < 3.0 * packer.h)
        t = np.zeros_like(pts)
        t[:-1] += np.where(ok[:, None], d, 0.0)
        t[1:] += np.where(ok[:, None], d, 0.0)
        n = _rownorm(t)
        good = n > 0
        self.t = t[good] / n[good, None]
        self.tree = _tree(pts[good]) if good.any() else None

    def direction(self, xy: np.ndarray) -> np.ndarray:
        if self.tree is None:
            return np.tile([1.0, 0.0], (len(xy), 1))
        _d, i = self.tree.query(xy)
        return self.t[i]


def _void_fill(packer: _Packer, polygon, opts: SeedOptions, prefix: str, accept, pieces_before: int) -> int:
    """Last pass: roads in the voids every earlier pass left (hole tips, sharp corners, truss
    nodes), traced along the nearest kept road (:class:`_RoadDirections`, field or not: the voids
    run across the field, whose streamlines there are too short), where at least
    :data:`VOID_MIN_ROOM` w of room is left; pieces as short as ``opts.piece_min``. Roads keep r_min
    and (with a field, which the packer holds) the plug pass's alignment filter like every other family; the pass adds at most :data:`VOID_PIECE_SHARE` of the ``pieces_before``
    (every piece is a strand). Returns the number of families added."""
    budget = int(VOID_PIECE_SHARE * pieces_before)
    if opts.void_fill_families <= 0 or packer.tree is None or budget <= 0:
        return 0
    direction = _RoadDirections(packer)
    return _field_fill(packer, polygon, direction, opts, prefix, accept, grid_step=VOID_GRID,
                       min_free=VOID_MIN_ROOM, min_length=opts.piece_min,
                       max_families=opts.void_fill_families, trace_step=VOID_TRACE_STEP,
                       cos_limit=math.cos(opts.plug_misalignment), tag="void", max_pieces=budget)
