""":func:`seed_layer`, the stage's entry point: every configuration of one slice, with its warnings and
quality, as a :class:`SeedResult`. Units: mm and radians.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field as dc_field

import numpy as np
from shapely.geometry import MultiPolygon, Polygon

from cam.seeding.configurations import (_configuration_names, _prepare_polygon, _renamed_configuration,
                                        _run_configuration, _seeds_like_field)
from cam.seeding.options import NARROW_PART, SeedOptions
from cam.seeding.quality import _counts, seed_quality
from cam.seeding.roots import _cum
from cam.seeding.skeleton import _junction_groups
from cam.strands import Strand
from geometry.errors import InputError
from geometry.families import FamilySet
from geometry.medial_axis import MedialAxis, medial_axis


@dataclass
class SeedResult:
    """What :func:`seed_layer` found for one slice.

    configurations: named family sets (``"branches"``, ``"loops"``, ``"field"``), each synchronised, with
        ``tags["configuration"]`` set and per-family ``tags["spans"]``/``tags["source"]``.
    medial_axis: the skeleton the seeds came from (None for an empty slice).
    warnings: human-readable notes (parts too narrow for a road, simplified boundary, ...).
    quality: per configuration, ``covered``, ``overlap``, ``outside`` (fractions of the slice /
        of the deposit, roads of width w), ``void``, ``families``, ``knots``, ``offsets``,
        ``road_length`` (mm), ``pieces``.
    polygon: the slice as seeded (simplified when it had too many vertices), mm.
    strands: per configuration, the kept road pieces (:func:`family_strands`).
    options: the options used.
    """

    configurations: dict[str, FamilySet]
    medial_axis: MedialAxis | None
    warnings: list[str]
    quality: dict[str, dict]
    polygon: Polygon | MultiPolygon
    strands: dict[str, list[Strand]] = dc_field(default_factory=dict)
    options: SeedOptions = dc_field(default_factory=SeedOptions)


def seed_layer(polygon, field=None, options: SeedOptions | None = None, quality: bool = True,
               configurations: Sequence[str] | None = None, **overrides) -> SeedResult:
    """Seed spline families for one slice; see the module docstring for the method.

    Args:
        polygon: the slice, shapely Polygon or MultiPolygon (holes kept), mm.
        field: optional orientation field (``direction(xy)``), e.g. an
            :class:`~geometry.field.OrientationField` for this layer.
        options: :class:`SeedOptions`; keyword ``overrides`` replace single fields.
        quality: compute :attr:`SeedResult.quality` (coverage costs about as much as seeding;
            the pipeline can skip it). Without it, quality holds only the counts.
        configurations: names (from :data:`CONFIGURATIONS`) of the configurations to seed; None
            seeds all. Each configuration is seeded on its own (the medial axis and junction
            groups are shared), so one seeded alone is exactly the family set it is among the
            others; seeding one costs about half of seeding both.

    Returns:
        :class:`SeedResult` with the requested configurations in :data:`CONFIGURATIONS` order. A
        part narrower than one road gets a warning and no family; an empty slice gives empty sets.

    Raises:
        InputError: bad polygon or option, or a configuration name not in :data:`CONFIGURATIONS`
            (or none named).
    """
    names = _configuration_names(configurations)
    opts = options or SeedOptions()
    if overrides:
        try:
            opts = dataclasses.replace(opts, **overrides)
        except TypeError as exc:
            raise InputError(None, f"seeding: {exc}") from None
    warnings: list[str] = []
    polygon, parts = _prepare_polygon(polygon, opts, warnings)
    w = opts.w
    ma_all = medial_axis(polygon, resolution=opts.axis_resolution) if parts else None
    parts_info = []
    kept_parts = []
    for pi, part in enumerate(parts):
        ma = medial_axis(part, resolution=opts.axis_resolution) if len(parts) > 1 else ma_all
        r_max = max((float(b.radius.max()) for b in ma.branches), default=0.0)
        if r_max < w / 2:
            c = part.representative_point()
            warnings.append(f"part {pi} at ({c.x:.1f}, {c.y:.1f}) mm {NARROW_PART} "
                            f"({2 * r_max:.2f} mm < w = {w:g} mm): no family")
            continue
        lengths = np.concatenate([np.diff(_cum(b.points)) for b in ma.branches if len(b.points) > 1])
        radii = np.concatenate([0.5 * (b.radius[1:] + b.radius[:-1]) for b in ma.branches if len(b.points) > 1])
        order = np.argsort(radii)
        cum = np.cumsum(lengths[order])
        med = float(radii[order][np.searchsorted(cum, 0.5 * cum[-1])]) if len(cum) else 0.0
        wide = med > opts.wide
        parts_info.append((part, ma, _junction_groups(ma), wide))
        kept_parts.append(part)
    seeded = polygon
    configs, strands, report = {}, {}, {}
    fit_memo: dict = {}  # stroke root fits, shared by the configurations (each fit is pure)
    # branches is field renamed where it would seed just the field fill (a wide part with a field): seeded
    # once, it is a third of the plate's seeding
    like_field = "field" in names and "branches" in names and _seeds_like_field(parts_info, field, opts)
    for name in sorted(names, key=lambda c: c == "branches") if like_field else names:
        if name == "branches" and like_field:
            fs, st = _renamed_configuration(configs["field"], strands["field"], name)
        else:
            fs, st = _run_configuration(name, parts_info, polygon, field, opts, fit_memo)
        configs[name] = fs
        strands[name] = st
        report[name] = seed_quality(fs, seeded, w, st) if quality else _counts(fs, st)
    configs, strands, report = ({c: d[c] for c in names} for d in (configs, strands, report))  # as documented
    return SeedResult(configs, ma_all, warnings, report, seeded, strands, opts)
