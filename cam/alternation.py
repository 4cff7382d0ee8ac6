"""Which seeding configuration each layer gets, and where its seams go.

The paper's print showed delayed fiber starts lining up into a seam and gaps
where truss families converge; it proposes alternating qualitatively
different configurations and start points between layers. A pattern names
the configuration per layer; closed strands' starts rotate by the golden
ratio of their length per layer, so no two nearby layers share a seam.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from geometry.errors import InputError

#: Start-point rotation per layer, as a fraction of a closed strand's length:
#: the golden ratio's fractional part spreads any number of layers evenly.
GOLDEN_FRACTION = 0.6180339887498949


#: ``--alternate auto``: plan every configuration of the part's most printed slices, score each and
#: alternate the best pattern that staggers seams (:mod:`cam.alternation_auto`).
AUTO = "auto"

#: The fixed pair (the default before ``auto``, and what ``auto`` prints when no configuration fits): the
#: ``loops`` and ``field`` configurations, whose roads end in different places (around the holes' junctions,
#: where the field leaves the slice). On the MBB (7 layers) it stacks 0.21 of the fiber seams and 0.35 of
#: the gaps of plain ``A`` (``AB``, branches and loops: 0.38 and 0.53) at the same alignment f (0.975).
STAGGERED_PAIR = "loops,field"

#: The default pattern: chosen per part.
DEFAULT_PATTERN = AUTO


@dataclass(frozen=True)
class AlternationOptions:
    """How layers alternate.

    Attributes:
        pattern: ``"A"`` (every layer the first configuration), ``"AB"``,
            ``"ABC"``… (letters index the seeder's configurations in order), or
            an explicit comma-separated list of configuration names, cycled, or
            :data:`AUTO` (chosen per part); default :data:`DEFAULT_PATTERN`.
        rotate_seams: rotate closed strands' starts by
            :data:`GOLDEN_FRACTION` of their length per layer.
    """

    pattern: str = DEFAULT_PATTERN
    rotate_seams: bool = True


def layer_configurations(n_layers: int, pattern: str, available: tuple[str, ...] | list[str]) -> list[str]:
    """The configuration name of each of ``n_layers`` layers under ``pattern``.

    Raises:
        InputError: an empty pattern, a letter beyond the available
            configurations, or an unknown name.
    """
    available = list(available)
    text = pattern.strip()
    if not text:
        raise InputError(None, "--alternate: empty pattern")
    if "," in text or text in available:
        names = [p.strip() for p in text.split(",") if p.strip()]
        unknown = [n for n in names if n not in available]
        if unknown:
            raise InputError(None, f"--alternate: unknown configuration(s) {', '.join(unknown)}; "
                             f"the seeder offers {', '.join(available)}")
    else:
        if not text.isalpha() or not text.isupper():
            raise InputError(None, f"--alternate: {pattern!r} is neither letters (A, AB, ABC…) nor a list of "
                             f"configuration names ({', '.join(available)})")
        idx = [ord(c) - ord("A") for c in text]
        if max(idx) >= len(available):
            raise InputError(None, f"--alternate {pattern}: the seeder offers {len(available)} configuration(s) "
                             f"({', '.join(available)}), so letters A–{chr(ord('A') + len(available) - 1)}")
        names = [available[i] for i in idx]
    return [names[i % len(names)] for i in range(n_layers)]


# --------------------------------------------------------------------------- half-spacing phase shift

#: Shift of a phase-shifted layer's offsets, as a fraction of the road width: half a spacing puts
#: every road of the shifted layer over a seam between two roads of the layer below.
PHASE_FRACTION = 0.5


#: Radii of curvature beyond this (mm) count as straight when comparing shift directions.
_STRAIGHT_RADIUS = 1e6


def layer_phase(layer_index: int, enabled: bool) -> int:
    """0 for an unshifted layer, 1 for a phase-shifted one (odd layers when ``enabled``)."""
    return int(layer_index) % 2 if enabled else 0


def _tightest_radius(family, distance: float) -> float:
    """Smallest radius of curvature (mm) over a family's listed roads after moving its root by ``distance``."""
    from geometry.families import offset_spline

    root = offset_spline(family.root, distance)
    r = min(offset_spline(root, family.distance(k)).min_radius(16) for k in family.offsets)
    # Rounding leaves straight roads a huge finite radius; they must compare equal, as straight.
    return min(r, _STRAIGHT_RADIUS)


def shift_signs(family_set, road_width: float = 1.0, fraction: float = PHASE_FRACTION) -> tuple[dict[str, int], int]:
    """The side each family's root moves to under a phase shift, consistent across shared knots.

    Two linked knots share one position and tangent line, so their left normals agree when the
    families travel the same way through the knot and are opposite when the link is reversed. Every
    linked pair of families must therefore move with equal signs (plain link) or opposite signs
    (reversed link) for the shared knot to move as one: a two-colouring of the link graph, found
    breadth first over families and links in set order. That leaves one free choice per connected
    group of families, the direction of the whole group: it goes the way whose tightest road (the
    smallest radius of curvature over every listed offset of the group's families, after the
    shift) is the larger, because moving rings towards their centre of curvature can push a road
    below the fiber's minimum turning radius; on a tie (straight roads) the group's first family
    moves to its left.

    Args:
        family_set: a :class:`~geometry.families.FamilySet`.
        road_width, fraction: the shift is ``fraction · road_width`` mm (used to compare the two
            directions).

    Returns:
        ({family id: +1 (left of its root's travel) or -1 (right)}, number of links whose
        orientation contradicts an earlier one — an odd cycle of reversed links; those knots are
        made consistent by :meth:`geometry.families.FamilySet.synchronize` afterwards).
    """
    ids = [f.id for f in family_set.families]
    adj: dict[str, list[tuple[str, int]]] = {fid: [] for fid in ids}
    for lk in family_set.links:
        rel = -1 if lk.reversed else 1
        adj[lk.a[0]].append((lk.b[0], rel))
        adj[lk.b[0]].append((lk.a[0], rel))
    signs: dict[str, int] = {}
    conflicts = 0
    d = float(fraction) * float(road_width)
    for f in family_set.families:
        if f.id in signs:
            continue
        signs[f.id] = 1
        group, queue = [f.id], [f.id]
        while queue:
            cur = queue.pop(0)
            for other, rel in adj[cur]:
                want = signs[cur] * rel
                if other not in signs:
                    signs[other] = want
                    group.append(other)
                    queue.append(other)
                elif signs[other] != want:
                    conflicts += 1
        members = [family_set.family(fid) for fid in group]
        left = min(_tightest_radius(m, signs[m.id] * d) for m in members)
        right = min(_tightest_radius(m, -signs[m.id] * d) for m in members)
        if right > left * (1 + 1e-9):
            for fid in group:
                signs[fid] = -signs[fid]
    # Each contradicting link was seen from both of its ends.
    return signs, conflicts // 2


def phase_shift_families(family_set, layer_index: int, road_width: float, fraction: float = PHASE_FRACTION):
    """A layer's seeded families with every offset moved by ``fraction · road_width`` on odd layers.

    Offsets are integer multiples of the spacing from their root (:class:`geometry.families.Family`
    has no half-integer indices), so the shift moves the root instead: each root is replaced by its
    Tiller–Hansen offset at ``± fraction · road_width`` mm (:func:`geometry.families.offset_spline`),
    and the offset indices are kept. Because a Tiller–Hansen offset keeps the knot tangents and the
    control-polygon leg directions, offsetting the shifted root by ``k·w`` is the same construction
    as offsetting the original root by ``(k ± fraction)·w``: every road of the family moves by the
    same half spacing. The sign per family comes from :func:`shift_signs` (linked knots move to the
    same point; each linked group moves the way that keeps its tightest road loosest); the set is then :meth:`~geometry.families.FamilySet.synchronize`-d so shared
    knots, tangents and shared segments' handles stay bit-identical.

    The kept spans (``tags["spans"]``, root parameters) are kept as they are: the shifted root has
    the same parameterisation. Roads on one side of each family move ``fraction · w`` nearer to
    whatever bounds them, and the other side gains the same gap: :func:`trim_spans_to_slice` cuts
    the first back inside the slice and can fill the second (MBB: outside 4.0 % of the deposit
    untrimmed, 2.0 % trimmed and filled, 2.7 % unshifted).

    Args:
        family_set: the seeded :class:`~geometry.families.FamilySet` of one slice and configuration.
        layer_index: the layer's index; even layers are returned unshifted.
        road_width: w, mm.
        fraction: of w; 0.5 (half a spacing) by default.

    Returns:
        A new FamilySet (the input is not modified); a shifted one carries ``tags["phase"] =
        fraction`` and per family ``tags["phase_shift_mm"]`` (signed, + to the left of its root).
    """
    from geometry.families import FamilySet, offset_spline

    out = family_set.copy()
    if layer_phase(layer_index, True) == 0 or fraction == 0.0:
        return out
    signs, conflicts = shift_signs(family_set, road_width, fraction)
    fams = []
    for f in out.families:
        d = signs[f.id] * float(fraction) * float(road_width)
        g = f.with_root(offset_spline(f.root, d))
        g.tags["phase_shift_mm"] = d
        fams.append(g)
    shifted = FamilySet(fams, list(out.links), dict(out.tags) | {"phase": float(fraction)})
    if conflicts:
        shifted.tags["phase_conflicts"] = conflicts
    return shifted.synchronize()


# --------------------------------------------------------------- keeping shifted roads inside the slice

#: Largest chord between two checked samples of a road, as a fraction of the road width: the check is exact
#: on the chords, and a chord of h = w/10 strays at most h²/(8 r) from a road of radius r (4e-4 mm at 3 mm).
CHECK_STEP = 0.1


def _boundary_tree(polygon):
    """STRtree of the slice boundary's segments (exact distances to the boundary, indexed)."""
    import shapely

    from geometry.parts import boundary_segments

    return shapely.STRtree(shapely.linestrings(boundary_segments(polygon)[0]))


def _chords_clear(tree, pts: np.ndarray, starts: np.ndarray, distance: float) -> np.ndarray:
    """For the chords pts[i] -> pts[i + 1] (i in ``starts``): True where no geometry of ``tree`` is within
    ``distance`` mm (shapely's exact segment distance)."""
    import shapely

    ok = np.ones(len(starts), dtype=bool)
    if len(starts) == 0 or len(tree) == 0:
        return ok
    lines = shapely.linestrings(np.stack([pts[starts], pts[starts + 1]], axis=1))
    hit = tree.query(lines, predicate="dwithin", distance=float(distance))[0]
    ok[hit] = False
    return ok


def _range_samples(spline, ranges, step: float):
    """Global parameters (mm-spaced by at most ``step`` along the offset) of each root-parameter range.

    Per segment the count comes from its arc length, so the chord bound of :data:`CHECK_STEP` holds on
    short and long segments alike; ranges may run past S on a closed offset (they wrap)."""
    S = spline.n_segments
    n_seg = np.maximum(np.ceil(spline.segment_lengths() / step).astype(int), 2)
    out = []
    for u0, u1 in ranges:
        s0, s1 = int(np.floor(u0)), int(np.ceil(u1))
        grid = [s + np.arange(n_seg[s % S]) / n_seg[s % S] for s in range(s0, max(s1, s0 + 1))]
        g = np.concatenate(grid)
        g = g[(g > u0) & (g < u1)]
        out.append(np.concatenate(([u0], g, [u1])))
    return out


def _piece_runs(ok: np.ndarray, whole_ring: bool) -> list[tuple[int, int]]:
    """Maximal runs of True chords as (first chord, last chord); a whole ring's run may wrap (last < first)."""
    if not ok.any():
        return []
    if ok.all():
        return [(0, len(ok) - 1)]
    k = np.concatenate(([0], ok.astype(np.int8), [0]))
    starts = np.flatnonzero(np.diff(k) == 1)
    ends = np.flatnonzero(np.diff(k) == -1) - 1
    runs = list(zip(starts.tolist(), ends.tolist()))
    if whole_ring and len(runs) > 1 and ok[0] and ok[-1]:
        first, last = runs.pop(0), runs.pop(-1)
        runs.append((last[0], first[1]))
    return runs


def trim_spans_to_slice(family_set, polygon, road_width: float, margin: float | None = None,
                        piece_min: float | None = None, *, add_offsets: bool = False,
                        clearance: float | None = None):
    """``family_set`` with every kept span cut to where its road's centre line is inside ``polygon`` by at
    least ``margin`` mm (the seeder's edge rule), for sets moved after seeding (the phase shift).

    Spans are ``tags["spans"]`` (global root parameters, see :func:`cam.ordering.offset_pieces`; a family
    without them has every offset whole). Each span is sampled at most :data:`CHECK_STEP` · w apart along
    its offset and the chords between samples are checked exactly against the boundary's segments
    (inside, and no boundary within ``margin``); a span keeps its runs of clear chords, each at least
    ``piece_min`` mm long. Offsets left without a span are unlisted, families left without one dropped
    with their links. Spans only shrink; a family nothing was cut from is kept as it was.

    With ``add_offsets``, a phase-shifted family (``tags["phase_shift_mm"]`` ≠ 0) also gets one more
    offset on the side the shift left room on (beyond its outermost offset there, spacing w from it),
    over the old outermost offset's spans, kept where it is ``margin`` inside the slice and at least
    ``clearance`` mm (default 0.88 w, the seeder's overlap rule) from every other kept road; its radius of
    curvature is not checked here (:func:`cam.seeding.trim_spans_to_radius` after).

    Args:
        family_set: a :class:`~geometry.families.FamilySet`.
        polygon: the slice, shapely Polygon or MultiPolygon, mm.
        road_width: w, mm.
        margin: mm; default ``SeedOptions(road_width).margin`` (0.1 w).
        piece_min: shortest kept piece, mm; default ``SeedOptions(road_width).piece_min`` (4 w).
        add_offsets: fill the room the shift left (see above).
        clearance: mm, centre line to centre line, for added offsets.

    Returns:
        A new FamilySet (the input is not modified); its tags gain ``"slice_trimmed"`` (offset pieces
        cut or dropped) and, with ``add_offsets``, ``"offsets_added"``.
    """
    import shapely

    from cam.seeding import SeedOptions
    from geometry.families import Family, FamilySet

    w = float(road_width)
    defaults = SeedOptions(road_width=w)
    margin = defaults.margin if margin is None else float(margin)
    piece_min = defaults.piece_min if piece_min is None else float(piece_min)
    clearance = (1.0 - defaults.overlap_tolerance) * w if clearance is None else float(clearance)
    step = CHECK_STEP * w
    btree = _boundary_tree(polygon)

    def spans_of(f):
        spans = f.tags.get("spans")
        S = float(f.root.n_segments)
        return {int(k): ([[0.0, S]] if spans is None else [list(map(float, r)) for r in spans.get(str(k), [])])
                for k in f.offsets}

    def cut(spline, ranges, closed, others=None):
        """The clear runs of ``ranges`` on ``spline`` (list of [u0, u1]) and whether anything was cut."""
        S = spline.n_segments
        us = _range_samples(spline, ranges, step)
        if not us:
            return [], False
        u = np.concatenate(us)
        pts = spline.evaluate(u)
        ends = np.cumsum([len(x) for x in us])
        chord = np.setdiff1d(np.arange(len(u) - 1), ends[:-1] - 1)  # no chord across two ranges
        inside = shapely.contains_xy(polygon, pts[:, 0], pts[:, 1])
        ok = inside[chord] & inside[chord + 1] & _chords_clear(btree, pts, chord, margin)
        if others is not None:
            for tree in others:
                ok &= _chords_clear(tree, pts, chord, clearance)
        good = np.zeros(len(u) - 1, dtype=bool)
        good[chord] = ok
        seglen = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        out, changed, start = [], False, 0
        for (u0, u1), uu in zip(ranges, us):
            g = good[start:start + len(uu) - 1]
            L = seglen[start:start + len(uu) - 1]
            cum = np.concatenate(([0.0], np.cumsum(L)))
            start += len(uu)
            if g.all():
                out.append([float(u0), float(u1)])
                continue
            changed = True
            whole = closed and (u1 - u0) >= S - 1e-9
            for a, b in _piece_runs(g, whole):
                if b >= a:
                    length, ua, ub = cum[b + 1] - cum[a], uu[a], uu[b + 1]
                else:  # wraps over the ring's seam
                    length, ua, ub = cum[-1] - cum[a] + cum[b + 1], uu[a], uu[b + 1] + S
                if length >= piece_min:
                    out.append([float(ua), float(ub)])
        return out, changed

    fams, n_cut = [], 0
    for f in family_set.families:
        old = spans_of(f)
        new, changed = {}, False
        for k, ranges in old.items():
            kept, ch = cut(f.offset(k), ranges, f.closed)
            changed |= ch
            if kept:
                new[k] = kept
        if not changed:
            fams.append(f.copy())
            continue
        n_cut += 1
        if new:
            tags = dict(f.tags) | {"spans": {str(k): v for k, v in sorted(new.items())}}
            fams.append(Family(f.root, f.spacing, tuple(sorted(new)), f.id, tags))

    added = 0
    if add_offsets:
        fams, added = _add_room_offsets(fams, family_set, spans_of, cut, step, w)
    ids = {f.id for f in fams}
    links = [lk for lk in family_set.links if lk.a[0] in ids and lk.b[0] in ids]
    tags = dict(family_set.tags)
    if n_cut:
        tags["slice_trimmed"] = n_cut
    if add_offsets:
        tags["offsets_added"] = added
    return FamilySet(fams, links, tags)


def _chord_tree(pieces, step: float):
    """STRtree of the chords (sampled ``step`` mm apart) of (offset spline, kept ranges) pairs, for
    clearance checks."""
    import shapely

    lines = []
    for sp, ranges in pieces:
        for uu in _range_samples(sp, ranges, step):
            p = sp.evaluate(uu)
            lines.append(np.stack([p[:-1], p[1:]], axis=1))
    segs = np.concatenate(lines) if lines else np.zeros((0, 2, 2))
    return shapely.STRtree(shapely.linestrings(segs))


def _add_room_offsets(fams, original, spans_of, cut, step: float, w: float):
    """One more offset per shifted family on the side its shift left room on (see
    :func:`trim_spans_to_slice`); candidates are checked against every kept road and the ones added
    before them, in family order."""
    from geometry.families import Family

    tree = _chord_tree([(f.offset(k), r) for f in fams for k, r in spans_of(f).items()], step)
    out, added, extra = [], 0, []
    for f in fams:
        d = float(f.tags.get("phase_shift_mm", 0.0))
        src = original.family(f.id) if f.id in {g.id for g in original.families} else f
        if d == 0.0:
            out.append(f)
            continue
        # The shift moved every road towards sign(d); the far side of the outermost road on the other side gained w/2.
        k_out = min(src.offsets) if d > 0 else max(src.offsets)
        k_new = k_out - 1 if d > 0 else k_out + 1
        if k_new in f.offsets or k_out not in spans_of(src):
            out.append(f)
            continue
        others = [tree] + ([_chord_tree(extra, step)] if extra else [])
        kept, _ = cut(f.offset(k_new), spans_of(src)[k_out], f.closed, others)
        if not kept:
            out.append(f)
            continue
        spans = {str(k): v for k, v in spans_of(f).items()} | {str(k_new): kept}
        g = Family(f.root, f.spacing, tuple(sorted(set(f.offsets) | {k_new})), f.id, dict(f.tags) | {"spans": spans})
        extra.append((f.offset(k_new), kept))
        out.append(g)
        added += 1
    return out, added
