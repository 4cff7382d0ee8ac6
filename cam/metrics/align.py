"""Alignment f, the paper's eq. 5: mean of |t̂ · v| over samples every ``spacing`` mm of road.

t̂ is the unit road direction, v the unit field direction at the sample (a field is anything with
``direction(xy (N, 2)) -> (N, 2)``); f is dimensionless, in [0, 1]. :data:`ALIGNMENT_SPACING` (mm of arc
length) is the default ``spacing`` of :func:`alignment` and :func:`alignment_per_strand`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from cam.metrics.paths import _cached, sample_polyline
from cam.strands import Strand


#: Default sample spacing for alignment, mm of arc length.
ALIGNMENT_SPACING = 0.5


def _strand_samples(strands: Sequence[Strand], spacing: float, memo: dict | None = None):
    """Concatenated samples of all strands and the strand index of each sample."""
    xs, ts, owner = [], [], []
    for i, st in enumerate(strands):
        xy, t = _cached(memo, ("samples", spacing), (st,),
                        lambda: sample_polyline(st.points, spacing, st.closed))
        xs.append(xy)
        ts.append(t)
        owner.append(np.full(len(xy), i))
    if not xs:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=int)
    return np.vstack(xs), np.vstack(ts), np.concatenate(owner)


def _alignment_samples(strands, field, spacing, memo: dict | None = None):
    xy, t, owner = _strand_samples(strands, spacing, memo)
    if len(xy) == 0:
        return np.zeros(0), owner
    v = np.asarray(field.direction(xy), dtype=float).reshape(-1, 2)
    return np.abs(np.einsum("ij,ij->i", t, v)), owner


def alignment(
    strands: Sequence[Strand], field, spacing: float = ALIGNMENT_SPACING, kind: str | None = None
) -> float:
    """The paper's alignment f (eq. 5): mean of |t̂ · v| over samples every ``spacing`` mm of road.

    Args:
        strands: the roads of a layer.
        field: has ``direction(xy (N, 2)) -> (N, 2)`` unit vectors.
        spacing: sample spacing along each strand, mm.
        kind: only strands of this kind (``"fiber"`` or ``"plastic"``); None: all kinds.

    Returns:
        f in [0, 1] (1 = every road along the field), or NaN when there is no road.
    """
    if kind is not None:
        strands = [s for s in strands if s.kind == kind]
    dots, _ = _alignment_samples(strands, field, spacing)
    return float(dots.mean()) if len(dots) else math.nan


def alignment_per_strand(strands: Sequence[Strand], field, spacing: float = ALIGNMENT_SPACING) -> np.ndarray:
    """Alignment f (eq. 5) of each strand on its own, (n,) in [0, 1]; NaN for a zero-length strand.

    Sampling is that of :func:`alignment`, so the layer's f is the sample-count-weighted mean of these.
    """
    dots, owner = _alignment_samples(strands, field, spacing)
    n = len(strands)
    sums = np.bincount(owner, weights=dots, minlength=n)
    counts = np.bincount(owner, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
