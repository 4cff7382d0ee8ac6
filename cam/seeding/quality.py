"""Kept road pieces as strands (:func:`family_strands`) and a seed's quality before fitting
(:func:`seed_quality`: covered, overlap, outside, families, knots). Units: mm, fractions of the slice.
"""

from __future__ import annotations

import math

import numpy as np

from cam.seeding.offsets import _OffsetCache, _evaluate_cp
from cam.strands import Strand
from geometry.families import FamilySet


def _span_tags(spans: dict[int, list[tuple[float, float, bool]]]) -> dict:
    return {str(k): [[float(a), float(b)] for a, b, _ in v] for k, v in sorted(spans.items())}


def family_strands(fs: FamilySet, spacing: float | None = None, use_spans: bool = True) -> list[Strand]:
    """Road centre lines of a family set as :class:`~cam.strands.Strand` polylines (mm).

    Every listed offset of every family is sampled about every ``spacing`` mm (default w/4)
    along its root parameter; with ``use_spans`` (default) only the parameter ranges in the
    family's ``tags["spans"]`` (``{"k": [[u0, u1], ...]}``, u the global root parameter, a
    closed range may run past S and wraps) are sampled, one strand per range — a range
    covering a whole closed offset gives a closed strand. Families without spans give whole
    offsets. Strands carry ``source = "<family id> k=<offset>"``.
    """
    return _family_strands(fs, spacing, use_spans, _OffsetCache())


def _family_strands(fs: FamilySet, spacing: float | None, use_spans: bool, cache: _OffsetCache) -> list[Strand]:
    """:func:`family_strands` with the offsets from ``cache``; all ranges of one offset are
    evaluated in one call (the evaluation is per point)."""
    out: list[Strand] = []
    for f in fs.families:
        spans = f.tags.get("spans") if use_spans else None
        S = f.root.n_segments
        h = spacing or f.spacing / 4
        for k in f.offsets:
            off, cp = cache.get(f, k)
            seg_len = np.maximum(off.segment_lengths(), 1e-9)
            ranges = spans.get(str(k), []) if spans is not None else [[0.0, float(S)]]
            params, closed = [], []
            for u0, u1 in ranges:
                full = f.closed and abs((u1 - u0) - S) < 1e-9
                a, b = math.floor(u0), math.ceil(u1)
                segs = np.arange(a, b) % S
                n = np.maximum(2, np.ceil(seg_len[segs] / h).astype(int))
                # s + j / c for j < c on every segment s, in one go (the same operations)
                first = np.repeat(np.cumsum(n) - n, n)
                u = np.repeat(np.arange(a, b), n) + (np.arange(int(n.sum())) - first) / np.repeat(n, n)
                u = u[(u >= u0 - 1e-12) & (u <= u1 + 1e-12)]
                if full:
                    params.append(np.mod(u, S) if f.closed else u)
                    closed.append(True)
                    continue
                # A closed family's range ending at u1 = S maps to 0, which evaluates the same.
                u = np.unique(np.concatenate(([u0], u, [u1])))
                params.append(np.mod(u, S) if f.closed else np.clip(u, 0, S))
                closed.append(False)
            if not params:
                continue
            pts = _evaluate_cp(cp, f.closed, np.concatenate(params))
            start = 0
            for uu, is_closed in zip(params, closed):
                piece = pts[start:start + len(uu)]
                start += len(uu)
                if is_closed or len(piece) >= 2:
                    out.append(Strand(piece, closed=is_closed, source=f"{f.id} k={k}"))
    return out


def _counts(fs: FamilySet, strands: list[Strand]) -> dict:
    return {"families": len(fs.families), "knots": int(sum(f.root.n_knots for f in fs.families)),
            "offsets": int(sum(len(f.offsets) for f in fs.families)), "pieces": len(strands),
            "road_length": float(sum(s.length for s in strands)), "links": len(fs.links)}


def seed_quality(fs: FamilySet, polygon, road_width: float, strands: list[Strand] | None = None) -> dict:
    """Coverage of a seeded family set before fitting (roads of width ``road_width`` mm)."""
    from cam.metrics import coverage

    strands = family_strands(fs) if strands is None else strands
    q = _counts(fs, strands)
    if strands and polygon.area > 0:
        c = coverage(strands, polygon, road_width)
        q.update(covered=float(c["covered"]), void=float(c["void"]), overlap=float(c["overlap"]),
                 outside=float(c["outside"]))
    else:
        q.update(covered=0.0, void=1.0, overlap=0.0, outside=0.0)
    return q
