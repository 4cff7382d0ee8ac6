"""The per-layer and whole-part metrics of report.json: :func:`layer_metrics` and :func:`total_metrics`.

Values as the other modules give them (mm, mm², fractions), rounded for JSON; NaN and inf become None.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from cam.metrics.align import ALIGNMENT_SPACING, _alignment_samples
from cam.metrics.counts import strand_stats
from cam.metrics.footprints import coverage
from cam.metrics.radii import RADIUS_WINDOW, _min_turning_radius
from cam.metrics.stacking import _stacked_gaps, stacked_seams
from cam.strands import FIBER, Strand


def fiber_roads(strands: Sequence[Strand]) -> list[Strand]:
    """The strands alignment and turning radius are reported over: the fiber strands, or every strand
    when the layer has no fiber strand (a plastic-only print of the planned roads); see the module doc."""
    fiber = [s for s in strands if s.kind == FIBER]
    return fiber if fiber else list(strands)


def _json_number(x: float, digits: int):
    """Round for report.json; NaN and inf (no road, no curve) become None."""
    x = float(x)
    return round(x, digits) if math.isfinite(x) else None


def layer_metrics(
    strands: Sequence[Strand],
    polygon,
    field,
    road_width: float,
    *,
    below: tuple[Sequence[Strand], object] | None = None,
    cov: dict | None = None,
    spacing: float = ALIGNMENT_SPACING,
    window: float = RADIUS_WINDOW,
    cap: str = "flat",
    memo: dict | None = None,
) -> dict:
    """All per-layer metrics as a JSON-serialisable dict for report.json.

    Args:
        strands, polygon, field, road_width: as for :func:`alignment` and :func:`coverage` (mm).
        below: ``(strands_below, void_below)`` of the previous layer to add the stacking metrics
            (``void_below`` from ``coverage(...)["void_geometry"]``); None for the first layer.
        cov: this layer's :func:`coverage` result if already computed (keeps its void geometry for
            the next layer without computing it twice).
        spacing, window, cap: see :func:`alignment`, :func:`turning_radii`, :func:`coverage`.
        memo: a dict the caller keeps (empty at first) while it measures the layers of one plan:
            what is computed per strand (samples, radii, lengths) or per pair of void geometries
            (stacked gaps) is computed once for the layers that print the same strand objects. Only
            for strands and geometries not changed meanwhile.

    Alignment and the turning radius are over :func:`fiber_roads` (plastic gap fill left out, see the
    module docstring); coverage and counts over every strand.

    Returns:
        dict: ``alignment``, ``alignment_samples``, ``covered``, ``void``, ``overlap``, ``outside``
        (fractions, 5 decimals), ``slice_area_mm2``, ``min_turning_radius_mm``, ``strands``,
        ``fiber_strands``, ``cuts``, ``extruded_mm``, ``fiber_mm``, ``travel_mm`` (3 decimals), and with ``below``
        also ``stacked_seams`` and ``stacked_gaps``. Undefined values (no road, straight roads'
        radius) are None.
    """
    if cov is None:
        cov = coverage(strands, polygon, road_width, cap=cap)
    roads = fiber_roads(strands)
    dots, _ = _alignment_samples(roads, field, spacing, memo)
    stats = strand_stats(strands, memo)
    out = {
        "alignment": _json_number(dots.mean() if len(dots) else math.nan, 5),
        "alignment_samples": int(len(dots)),
        "covered": _json_number(cov["covered"], 5),
        "void": _json_number(cov["void"], 5),
        "overlap": _json_number(cov["overlap"], 5),
        "outside": _json_number(cov["outside"], 5),
        "slice_area_mm2": _json_number(cov["slice_area"], 3),
        "min_turning_radius_mm": _json_number(_min_turning_radius(roads, window, memo), 3),
        "strands": stats["strands"],
        "fiber_strands": stats["fiber_strands"],
        "cuts": stats["cuts"],
        "extruded_mm": _json_number(stats["extruded_length"], 3),
        "fiber_mm": _json_number(stats["fiber_length"], 3),
        "travel_mm": _json_number(stats["travel_length"], 3),
    }
    if below is not None:
        strands_below, void_below = below
        out["stacked_seams"] = _json_number(stacked_seams(strands_below, strands, road_width), 5)
        out["stacked_gaps"] = _json_number(_stacked_gaps(void_below, cov["void_geometry"], memo), 5)
    return out


def total_metrics(layers: Sequence[dict]) -> dict:
    """Whole-part totals from :func:`layer_metrics` dicts.

    Counts and lengths are summed; alignment (and ``alignment_fiber``) is the mean over all samples of
    all layers (eq. 5 over the part); covered / void / overlap / outside (and ``void_planned``) are
    weighted by slice area (outside approximately,
    by slice area rather than deposited area); the turning radius is the minimum; stacking metrics
    are averaged over the layer pairs that have them.
    """
    def vals(key):
        return [(d[key], d) for d in layers if d.get(key) is not None]

    out: dict = {"layers": len(layers)}
    for key in ("strands", "fiber_strands", "cuts"):
        out[key] = int(sum(d.get(key) or 0 for d in layers))
    for key in ("extruded_mm", "fiber_mm", "travel_mm"):
        out[key] = _json_number(sum(d.get(key) or 0.0 for d in layers), 3)
    out["alignment"] = _pooled(layers, "alignment")
    area = sum(d.get("slice_area_mm2") or 0.0 for d in layers)
    for key in ("covered", "void", "overlap", "outside"):
        out[key] = _area_weighted(vals(key))
    out["slice_area_mm2"] = _json_number(area, 3)
    radii = [v for v, _ in vals("min_turning_radius_mm")]
    out["min_turning_radius_mm"] = _json_number(min(radii) if radii else math.inf, 3)
    def pair_mean(key):  # stacking metrics: the mean over the layer pairs that have them
        pairs = vals(key)
        if pairs:
            out[key] = _json_number(sum(v for v, _ in pairs) / len(pairs), 5)

    for key in ("stacked_seams", "stacked_gaps"):
        pair_mean(key)
    # Keys a plan's report adds (cam.pipeline.measure), pooled by the same rules when present.
    if vals("void_planned"):
        out["void_planned"] = _area_weighted(vals("void_planned"))
    if any("alignment_fiber" in d for d in layers):
        out["alignment_fiber"] = _pooled(layers, "alignment_fiber")
    for key in ("stacked_seams_roads", "stacked_gaps_printed"):
        pair_mean(key)
    if any("gap_fill_roads" in d for d in layers):
        out["gap_fill_roads"] = int(sum(d.get("gap_fill_roads") or 0 for d in layers))
        out["gap_fill_mm"] = _json_number(sum(d.get("gap_fill_mm") or 0.0 for d in layers), 3)
    return out


def _pooled(layers: Sequence[dict], key: str):
    """Mean of ``key`` over all samples of all layers (``<key>_samples`` per layer), 5 decimals."""
    have = [d for d in layers if d.get(key) is not None]
    n = sum(d.get(f"{key}_samples", 0) for d in have)
    return _json_number(sum(d[key] * d[f"{key}_samples"] for d in have) / n if n else math.nan, 5)


def _area_weighted(pairs) -> float | None:
    """Slice-area-weighted mean of (value, layer dict) pairs, 5 decimals."""
    w = sum(d.get("slice_area_mm2") or 0.0 for _, d in pairs)
    return _json_number(sum(v * (d.get("slice_area_mm2") or 0.0) for v, d in pairs) / w if w else math.nan, 5)
