"""Kept spans cut to r_min: every span of every offset shortened to where its radius of curvature is at
least r_min·(1 + :data:`SPAN_RADIUS_MARGIN`), checked densely (:func:`trim_spans_to_radius`). Units: mm;
spans in global root parameters u.
"""

from __future__ import annotations

import math

import numpy as np

from cam.seeding.offsets import _OffsetCache, _curvature_cp, _evaluate_cp
from cam.seeding.options import SeedOptions
from cam.seeding.packer import _runs
from cam.seeding.roots import _cum
from geometry.families import Family, FamilySet


def trim_spans_to_radius(fs: FamilySet, options: SeedOptions | None = None) -> FamilySet:
    """``fs`` with every kept span of every offset cut to where its radius of curvature is at least
    ``options.min_radius`` (mm; pieces shorter than ``options.piece_min`` dropped, offsets and families
    left without road removed). For sets whose geometry changed after seeding, e.g. phase-shifted ones
    (:func:`cam.alternation.phase_shift_families`), whose inner offsets can turn tighter than the seeder
    checked. A set without a radius rule (``min_radius`` 0) is returned as a copy."""
    options = options or SeedOptions()
    if options.min_radius <= 0:
        return fs.copy()
    return _enforce_span_radius(fs, options)


def _enforce_span_radius(fs: FamilySet, opts: SeedOptions, cache: _OffsetCache | None = None) -> FamilySet:
    """Cut every kept span of every offset to where its radius of curvature is ≥ r_min (dense
    check on the final, synchronised roots: the packer checked a coarser grid); offsets left
    without a span are unlisted and families left without any are dropped. ``cache``: the
    offsets, kept for the strands of the result (same roots)."""
    cache = _OffsetCache() if cache is None else cache
    fams = []
    for f in fs.families:
        spans = f.tags.get("spans", {})
        S = f.root.n_segments
        new_spans = {}
        for k in f.offsets:
            ranges = spans.get(str(k), [])
            if not ranges:
                continue
            kept = _span_runs(cache.get(f, k)[1], f.closed, S, ranges, opts.min_radius, opts.piece_min)
            if kept:
                new_spans[str(k)] = kept
        if not new_spans:
            continue
        tags = dict(f.tags)
        tags["spans"] = new_spans
        fams.append(Family(f.root, f.spacing, tuple(sorted(int(k) for k in new_spans)), f.id, tags))
    ids = {f.id for f in fams}
    links = [lk for lk in fs.links if lk.a[0] in ids and lk.b[0] in ids]
    return FamilySet(fams, links, dict(fs.tags))


def _span_runs(cp: np.ndarray, closed: bool, S: int, ranges, r_min: float,
               piece_min: float, n: int = 64) -> list[list[float]]:
    """Sub-ranges of the parameter ranges ``ranges`` ([u0, u1], global root parameter, may wrap
    on a closed family) where the offset with control points ``cp`` keeps a radius of
    curvature ≥ ``r_min`` mm at ``n`` samples per segment, each at least ``piece_min`` mm long.
    The curvature of all ranges is evaluated in one call (it is per point)."""
    params = []
    for u0, u1 in ranges:
        m = max(int(math.ceil((u1 - u0) * n)), 2)
        u = np.linspace(u0, u1, m + 1)
        params.append((u0, u1, u, np.mod(u, S) if closed else np.clip(u, 0.0, S)))
    k_all = np.abs(_curvature_cp(cp, closed, np.concatenate([p[3] for p in params])))
    with np.errstate(invalid="ignore"):
        ok_all = np.isfinite(k_all) & (k_all * r_min <= 1.0)
    out = []
    start = 0
    for u0, u1, u, uu in params:
        ok = ok_all[start:start + len(u)]
        start += len(u)
        if ok.all():
            out.append([float(u0), float(u1)])
            continue
        step = _cum(_evaluate_cp(cp, closed, uu))
        for a, b, _full in _runs(ok, False):
            if step[b] - step[a] >= piece_min:
                out.append([float(u[a]), float(u[b])])
    return out
