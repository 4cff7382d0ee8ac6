"""One configuration of one slice: the slice prepared (parts, simplified boundary), the candidates of the
configuration packed, then field fill, void fill and the finishing (span radii, tags, strands).
Units: mm and radians.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import shapely
from shapely.geometry import MultiPolygon, Polygon

from cam.seeding.fieldfill import _field_fill
from cam.seeding.loops import _hole_ring_candidates, _loop_candidates
from cam.seeding.offsets import _OffsetCache
from cam.seeding.options import CONFIGURATIONS, SeedOptions
from cam.seeding.packer import _Candidate, _Packer
from cam.seeding.quality import _family_strands, _span_tags
from cam.seeding.spans import _enforce_span_radius
from cam.seeding.strokes import _stroke_candidates
from cam.seeding.voidfill import _void_fill
from cam.strands import Strand
from geometry.errors import InputError
from geometry.families import Family, FamilySet, KnotLink


def _parts(polygon) -> list[Polygon]:
    if polygon is None or polygon.is_empty:
        return []
    if isinstance(polygon, Polygon):
        return [polygon]
    parts = [g for g in getattr(polygon, "geoms", []) if isinstance(g, Polygon) and not g.is_empty]
    return sorted(parts, key=lambda p: (-round(p.area, 9), p.bounds))


def _vertex_count(poly: Polygon) -> int:
    return len(poly.exterior.coords) + sum(len(r.coords) for r in poly.interiors)


def _prepare_polygon(polygon, opts: SeedOptions, warnings: list[str]):
    if not isinstance(polygon, (Polygon, MultiPolygon)):
        kind = getattr(polygon, "geom_type", type(polygon).__name__)
        raise InputError(None, f"seeding needs a Polygon or MultiPolygon slice, got {kind}")
    if not polygon.is_valid:
        polygon = shapely.make_valid(polygon)
        polys = [g for g in shapely.get_parts(polygon) if isinstance(g, Polygon)]
        polygon = MultiPolygon(polys) if len(polys) > 1 else (polys[0] if polys else Polygon())
    parts = _parts(polygon)
    n = sum(_vertex_count(p) for p in parts)
    if n > opts.max_boundary_vertices:
        tol = opts.simplify_tolerance
        simple = polygon
        while True:
            simple = shapely.simplify(polygon, tol, preserve_topology=True)
            if sum(_vertex_count(p) for p in _parts(simple)) <= opts.max_boundary_vertices or tol > opts.w:
                break
            tol *= 2
        warnings.append(f"boundary with {n} vertices simplified (tolerance {tol:.3g} mm) to "
                        f"{sum(_vertex_count(p) for p in _parts(simple))}")
        polygon = simple
        parts = _parts(polygon)
    return polygon, parts


def _finish(cands_placed, links_all, tags, opts: SeedOptions | None = None,
            cache: _OffsetCache | None = None) -> FamilySet:
    fams = []
    placed_ids = set()
    for cand, spans, _length in cands_placed:
        f = cand.family
        offsets = tuple(sorted(spans))
        tags_f = dict(f.tags)
        tags_f["spans"] = _span_tags(spans)
        fams.append(Family(f.root, f.spacing, offsets, f.id, tags_f))
        placed_ids.add(f.id)
    links = []
    seen = set()
    for (fid, knot), (oid, oknot), rev in links_all:
        if fid in placed_ids and oid in placed_ids:
            key = tuple(sorted([(fid, knot), (oid, oknot)]))
            if key in seen:
                continue
            seen.add(key)
            links.append(KnotLink((fid, int(knot)), (oid, int(oknot)), bool(rev)))
    fs = FamilySet(fams, links, dict(tags)).synchronize()
    if opts is not None and opts.min_radius > 0:
        fs = _enforce_span_radius(fs, opts, cache)
    return fs


def _run_configuration(name: str, parts_info, polygon, field, opts: SeedOptions,
                       fit_memo: dict | None = None) -> tuple[FamilySet, list[Strand]]:
    packer = _Packer(polygon, opts, field)
    placed: dict[str, tuple] = {}
    skeleton: list[_Candidate] = []
    links_all = []
    for pi, (_part, ma, grp, wide) in enumerate(parts_info):
        cap = opts.max_offsets if (field is not None or not wide) else 10 ** 6
        cands: list[_Candidate] = []
        all_branches = {b.index for b in ma.branches}
        if name == "field" and field is not None:
            pass  # every road comes from the field fill below
        elif name in ("branches", "field"):
            if not (wide and field is not None):
                cands = _stroke_candidates(ma, grp, field, opts, all_branches, f"p{pi}b", cap, fit_memo)
        else:
            on_cycle = {b for c in ma.cycles for b in c.branches}
            cands = _hole_ring_candidates(_part, field, opts, cap, f"p{pi}h")
            cands += _loop_candidates(ma, grp, field, opts, cap, f"p{pi}l")
            rest = all_branches - on_cycle
            if rest or not ma.cycles:
                cands += _stroke_candidates(ma, grp, field, opts, rest if ma.cycles else all_branches,
                                            f"p{pi}t", cap, fit_memo)
        # Long, wide members first (they carry the load and should run unbroken).
        def priority(c: _Candidate):
            rank = {"hole": -1, "cycle": 0, "outer": 1, "branch": 2}.get(c.source, 3)
            # A fork goes before the through stroke it shares a member with (its lanes there are its own).
            return (rank if name == "loops" else 0, 0 if c.family.tags.get("fork") else 1, -c.family.root.length())
        cands.sort(key=priority)
        long_piece = max(opts.long_piece, opts.piece_min)
        for cand in cands:
            for my, oid, ok, rev in cand.links:
                links_all.append(((cand.family.id, my), (oid, ok), rev))
            spans, length, pts = packer.place(cand, min_length=long_piece)
            skeleton.append(cand)
            if length < opts.min_family_length:
                continue
            packer.commit(pts)
            placed[cand.family.id] = (cand, spans, length)
        if long_piece > opts.piece_min:
            # Second round: the short pieces, where the long ones of every family left room, and
            # the long ones grown into it (a sliver placed first would have cut a later family's
            # long road in two).
            for cand in cands:
                _place_more(packer, cand, placed, opts, cand)
    def accept(cand, spans, length, pts):  # a family the field fill or the void fill placed
        placed[cand.family.id] = (cand, spans, length)

    if field is not None:
        if opts.field_fill or name == "field":  # the field configuration is nothing but field fill
            _field_fill(packer, polygon, field, opts, f"{name[0]}f", accept)
        # Plug: where neither a skeleton road aligned with the field nor a field-seeded one
        # found room, the skeleton roads are laid after all (coverage before alignment).
        for cand in skeleton:
            plug = (dataclasses.replace(cand, cos_limit=math.cos(opts.plug_misalignment))
                    if opts.plug_misalignment < math.pi / 2 else dataclasses.replace(cand, filter_field=False))
            _place_more(packer, cand, placed, opts, plug, give_up=len(plug.order))
    _void_fill(packer, polygon, opts, f"{name[0]}v", accept,
               sum(len(v) for _c, spans, _l in placed.values() for v in spans.values()))
    cache = _OffsetCache()  # the span check and the strands read the same offsets
    fs = _finish(list(placed.values()), links_all, {"configuration": name}, opts, cache)
    for f in fs.families:
        f.tags["configuration"] = name
    return fs, _family_strands(fs, None, True, cache)


def _seeds_like_field(parts_info, field, opts: SeedOptions) -> bool:
    """Whether ``branches`` would seed exactly what ``field`` seeds: every part is wide and there is a field
    (so neither lays a stroke) and the field fill runs in both; only the family ids' first letter and the
    ``configuration`` tags differ, as nothing else in a run depends on the configuration's name."""
    return field is not None and opts.field_fill and all(wide for _p, _ma, _grp, wide in parts_info)


def _renamed_configuration(fs: FamilySet, strands: list[Strand], name: str) -> tuple[FamilySet, list[Strand]]:
    """A copy of a seeded configuration as configuration ``name`` seeds it: its families' ids (``"ff3"``,
    ``"fv0"``: the configuration's initial, then the pass) and the strands' sources start with ``name``'s
    initial, ``tags["configuration"]`` is ``name``; nothing is shared with ``fs``."""
    def rid(fid: str) -> str:
        return name[0] + fid[1:]

    fams = []
    for f in fs.families:
        tags = copy.deepcopy(f.tags)
        tags["configuration"] = name
        fams.append(Family(f.root.copy(), f.spacing, f.offsets, rid(f.id), tags))
    links = [KnotLink((rid(lk.a[0]), lk.a[1]), (rid(lk.b[0]), lk.b[1]), lk.reversed) for lk in fs.links]
    tags = copy.deepcopy(fs.tags)
    tags["configuration"] = name
    out = [dataclasses.replace(st, points=st.points.copy(), connections=list(st.connections),
                               source=rid(st.source)) for st in strands]
    return FamilySet(fams, links, tags), out


def _place_more(packer: _Packer, cand: _Candidate, placed: dict, opts: SeedOptions,
                filtered: _Candidate, give_up: int = 2) -> None:
    """Place ``filtered`` (``cand`` or a copy with other filters) again, growing the spans
    ``cand``'s family already has in ``placed`` and adding new pieces; records and commits."""
    fid = cand.family.id
    old = placed.get(fid)
    spans, length, pts = packer.place(filtered, give_up=give_up, prior=old[1] if old else None)
    if not spans or (old is None and length < opts.min_family_length):
        return
    placed[fid] = (cand, {k: sorted(v) for k, v in spans.items()}, (old[2] if old else 0.0) + length)
    packer.commit(pts)


def _configuration_names(configurations) -> tuple[str, ...]:
    """The configurations to seed, in :data:`CONFIGURATIONS` order; a bare string names one."""
    if configurations is None:
        return CONFIGURATIONS
    asked = [configurations] if isinstance(configurations, str) else list(configurations)
    for name in asked:
        if name not in CONFIGURATIONS:
            raise InputError(None, f"seeding: unknown configuration {name!r}; choose from "
                                   f"{', '.join(CONFIGURATIONS)}")
    if not asked:
        raise InputError(None, f"seeding: no configuration named; choose from {', '.join(CONFIGURATIONS)}")
    return tuple(c for c in CONFIGURATIONS if c in asked)
