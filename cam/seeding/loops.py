"""The ``"loops"`` configuration: closed families along every skeleton cycle (offsets towards its hole) and
the outer walk, sharing member centre lines, their corners trimmed to turn at r_min; and concentric rings
round holes round enough for them (:func:`_hole_ring_candidates`). Units: mm and radians.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from scipy.spatial import cKDTree
from shapely.geometry import Polygon

from cam.seeding.offsets import _refine_root
from cam.seeding.options import (HOLE_RING_ALIGNED, HOLE_RING_CONVEXITY, HOLE_RING_MIN_ALIGNED, HOLE_RING_ROUNDNESS,
                                 HOLE_RING_STANDOFF, OUTER_EXTRA_RINGS, PHASE_STEPS, SeedOptions)
from cam.seeding.packer import _Candidate
from cam.seeding.phase import _arc_weights, _best_phase, _displace, _fit_stroke, _fits_as_well, _phase_scores
from cam.seeding.roots import _arc_handles, fit_root, _resample, _rowdot, _rownorm, _segment_min_radius
from cam.seeding.skeleton import _Groups, _trim_polyline
from cam.seeding.strokes import _cut_end
from geometry.bezier import Spline
from geometry.families import Family
from geometry.medial_axis import MedialAxis


def _branch_piece(ma: MedialAxis, b: int, grp: _Groups, opts: SeedOptions, phased: bool = False, side: int = 1):
    """The fitted centre-line piece of a cycle branch, trimmed away from its junctions, and its
    half-width profile (mm); None for branches inside a junction zone. With ``phased`` the piece
    is moved by the member's phase (:func:`_member_phase`) to its left (``side`` +1) or right
    (-1)."""
    br = ma.branches[b]
    if br.is_loop and grp.node_group.get(br.start_node) is None:
        return None
    cut = []
    for node in (br.start_node, br.end_node):
        g = grp.node_group.get(node)
        cut.append(opts.merge_radius * grp.radius[g] if g is not None else 0.0)
    if br.length - cut[0] - cut[1] < max(2.0 * opts.w, 2.0):
        return None
    p, r = _trim_polyline(br.points, br.radius, cut[0], cut[1])
    if len(p) < 2:
        return None
    spline, _ = fit_root(p, False, opts.fit_tolerance, opts.max_knots,
                    min_radius=opts.root_radius)
    phase = _member_phase(p, r, opts) if phased else 0.0
    if phase:
        # Every loop along this member runs on this piece and steps its rings from it towards
        # its own hole, so the member's roads sit at phase + k·w from its centre line whichever
        # loop lays them: moving the shared piece moves them all, and the loops still share its
        # knots. Kept only if the moved piece fits its line about as well.
        moved = _displace(p, np.full(len(p), side * phase), False, max(2.0 * opts.w, opts.root_radius))
        shifted = _fit_stroke(moved, False, (), opts)
        if shifted is not None and _fits_as_well(shifted[0], moved, spline, p, opts.w):
            spline = shifted[0]
    return spline, r


def _member_phase(points: np.ndarray, radius: np.ndarray, opts: SeedOptions) -> float:
    """Lateral phase (mm, 0 .. w/2) of the roads of one member, from its half-width profile (the
    strip model of :func:`_phase_profile`, any number of roads)."""
    cover, area = _phase_scores(radius, _arc_weights(points), opts, (-10 ** 6, 10 ** 6))
    return _best_phase(cover, area, opts.w * np.asarray(PHASE_STEPS))


def _trim_piece(s: Spline, start_cut: float, end_cut: float) -> Spline | None:
    """``s`` without ``start_cut`` mm at its start and ``end_cut`` mm at its end; None when less
    than 2 mm would be left."""
    length = s.length()
    if length - start_cut - end_cut < 2.0:
        return None
    if end_cut > 0:
        s = _cut_end(s, length - end_cut)
    if start_cut > 0:
        s = _cut_end(s.reversed(), s.length() - start_cut).reversed()
    return s


def _piece_end(s: Spline, d: int, at_end: bool) -> tuple[np.ndarray, np.ndarray]:
    """Position and unit tangent (direction of travel ``d`` = ±1) of a piece's first/last knot."""
    i = -1 if (at_end == (d > 0)) else 0
    a = float(s.angles[i]) + (0.0 if d > 0 else math.pi)
    return s.knots[i], np.array([math.cos(a), math.sin(a)])


def _corner_handles(p: Spline, nxt: Spline, radius: float) -> tuple[float, float, float]:
    """Handles (mm) of the corner segment from the end of ``p`` to the start of ``nxt`` and its
    smallest radius: 0.38 chord without a radius limit, else arc-like (:func:`_arc_handles`)."""
    p0, p1 = p.knots[-1], nxt.knots[0]
    if radius <= 0:
        hd = max(0.38 * float(np.linalg.norm(p1 - p0)), 1e-3)
        return hd, hd, 0.0
    t0 = np.array([math.cos(p.angles[-1]), math.sin(p.angles[-1])])
    t1 = np.array([math.cos(nxt.angles[0]), math.sin(nxt.angles[0])])
    return _arc_handles(p0, t0, p1, t1)


def _join_pieces(pieces: list[Spline], radius: float = 0.0) -> Spline:
    """A closed spline through consecutive open pieces, joined by one corner segment each
    (arc-like handles keeping ``radius`` mm where they can, see :func:`_corner_handles`)."""
    knots, angles, dp, dm = [], [], [], []
    for p in pieces:
        knots.append(p.knots)
        angles.append(p.angles)
        dp.append(p.d_plus.copy())
        dm.append(p.d_minus.copy())
    for i, p in enumerate(pieces):
        j = (i + 1) % len(pieces)
        al, be, _ = _corner_handles(p, pieces[j], radius)
        dp[i][-1] = al
        dm[j][0] = be
    return Spline(np.vstack(knots), np.concatenate(angles), np.concatenate(dp), np.concatenate(dm), True)


def _trim_for_corners(loops, pieces: dict, radius: float, step: float, rounds: int = 10) -> dict:
    """Shorten cycle pieces at their junction ends until every loop corner can turn at
    ``radius`` mm or more (a sharp truss node needs its corner tangent length R·tan(θ/2) free on
    both members). Pieces are shared by the loops on both sides of a member, so an end is
    trimmed as much as its tightest corner needs. Returns the trimmed pieces (None: too short)."""
    base = {b: pc for b, pc in pieces.items() if pc is not None}
    trim: dict[tuple[int, bool], float] = {}
    cur = dict(pieces)
    memo: dict[tuple, float] = {}  # corners whose two piece ends did not change keep their radius
    cut_at: dict[int, tuple[float, float]] = {}  # trims (start, end) each piece in ``cur`` was cut at
    for _ in range(rounds):
        bad = set()
        for branches, dirs, _kind, _cyc in loops:
            seq = [(b, d) for b, d in zip(branches, dirs) if cur.get(b) is not None]
            if len(seq) == 1 and len(branches) == 1:
                continue  # a lone loop branch: fitted as a closed loop, no corner
            for i, (b, d) in enumerate(seq):
                nb, nd = seq[(i + 1) % len(seq)]
                key = (b, d, trim.get((b, d > 0), 0.0), nb, nd, trim.get((nb, nd < 0), 0.0))
                if key not in memo:
                    p0, t0 = _piece_end(cur[b][0], d, True)
                    p1, t1 = _piece_end(cur[nb][0], nd, False)
                    memo[key] = _arc_handles(p0, t0, p1, t1)[2]
                if memo[key] < radius:
                    bad.add((b, d > 0))
                    bad.add((nb, nd < 0))
        if not bad:
            break
        for key in bad:
            trim[key] = trim.get(key, 0.0) + step
        for b, (spline, r) in base.items():
            t0, t1 = trim.get((b, False), 0.0), trim.get((b, True), 0.0)
            if (t0 or t1) and cut_at.get(b) != (t0, t1):  # pieces whose trims did not grow stay
                cut = _trim_piece(spline, t0, t1)
                cur[b] = None if cut is None else (cut, r)
                cut_at[b] = (t0, t1)
    return cur


def _loop_candidates(ma: MedialAxis, grp: _Groups, field, opts: SeedOptions, cap: int,
                     prefix: str) -> list[_Candidate]:
    """Closed families along each skeleton cycle (offsets towards its hole) and along the
    outer walk (offsets outwards), sharing the knots of common branches."""
    w = opts.w
    pieces: dict[int, tuple[Spline, np.ndarray] | None] = {}
    use_count: dict[int, int] = {}
    hole_side: dict[int, int] = {}  # +1: the (one) hole of a branch's cycle is on its left
    for c in ma.cycles:
        for b, d in zip(c.branches, c.directions):
            use_count[b] = use_count.get(b, 0) + 1
            hole_side[b] = int(d)
    loops = []  # (branches, directions, kind, cycle or None)
    for c in ma.cycles:
        loops.append((list(c.branches), list(c.directions), "cycle", c))
    outer = _outer_walks(ma, use_count)
    for walk in outer:
        loops.append(([b for b, _ in walk], [d for _, d in walk], "outer", None))

    # Max offset distance each piece will see (both sides), for refinement.
    reach: dict[int, float] = {}
    for loop in loops:
        for b in loop[0]:
            reach[b] = max(reach.get(b, 0.0), float(ma.branches[b].radius.max()))
    for b in sorted(use_count):
        # Members on one cycle only (between a hole and the outer boundary) are moved towards
        # their hole; members between two holes keep their centre line (moved, they covered the
        # MBB less: 0.859 -> 0.856, the corners at the truss nodes change with them).
        got = _branch_piece(ma, b, grp, opts, phased=use_count[b] == 1, side=hole_side.get(b, 1))
        if got is not None:
            spline, r = got
            dmax = min(cap + 1, math.ceil(reach[b] / w) + 1) * w
            spline, _ = _refine_root(spline, [-dmax, dmax], opts.refine_tolerance * w, r_min=opts.min_radius, step=w)
            got = (spline, r)
        pieces[b] = got
    if opts.root_radius > 0:
        pieces = _trim_for_corners(loops, pieces, opts.root_radius, 0.5 * opts.root_radius)

    cands = []
    used_keys: dict[int, list] = {}  # branch -> [(family id, its knot indices, direction)]
    for branches, dirs, kind, cyc in loops:
        seq = []
        for b, d in zip(branches, dirs):
            pc = pieces.get(b)
            if pc is None:
                continue
            seq.append((b, d, pc[0] if d > 0 else pc[0].reversed(), pc[1]))
        fid = f"{prefix}{len(cands)}"
        if not seq:
            if cyc is not None and len(branches) == 1 and ma.branches[branches[0]].is_loop:
                # A junction-free loop (annulus): fit the whole loop.
                root, _ = fit_root(cyc.points, True, opts.fit_tolerance, opts.max_knots,
                    min_radius=opts.root_radius)
                rad = cyc.radius
                n_in = min(cap, math.ceil(float(rad.max()) / w) + 1)
                dmax = (n_in + 1) * w
                root, _ = _refine_root(root, [-dmax, dmax], opts.refine_tolerance * w, r_min=opts.min_radius, step=w)
                sgn = 1 if root.signed_area() > 0 else -1
                if kind == "cycle":
                    # A loop on no other cycle is also its own outer walk: rings on both sides.
                    order = [0] + [k for i in range(1, n_in + 1) for k in (sgn * i, -sgn * i)]
                    fam = Family(root, w, tuple(order), id=fid, tags={"source": "cycle"})
                    cands.append(_Candidate(fam, order, "cycle", True, []))
            continue
        root = _join_pieces([s for _, _, s, _ in seq], opts.root_radius)
        if root.n_knots < 3:
            continue
        rad = np.concatenate([r for *_, r in seq])
        n_side = min(cap, math.ceil(float(np.quantile(rad, 0.95)) / w) + 1 + (OUTER_EXTRA_RINGS if kind == "outer" else 0))
        dmax = (n_side + 1) * w
        # Refine only the corner segments: pieces were refined already and are shared.
        frozen = set()
        start = 0
        for b, d, s, _ in seq:
            frozen.update(range(start, start + s.n_knots - 1))
            start += s.n_knots
        root, where = _refine_root(root, [-dmax, dmax], opts.refine_tolerance * w, frozen=frozen, r_min=opts.min_radius, step=w)
        sgn = 1 if root.signed_area() > 0 else -1
        # Cycles step towards their hole (left of a CCW loop); the outer walk steps outwards.
        inward = sgn if kind == "cycle" else -sgn
        order = [0] + [inward * k for k in range(1, n_side + 1)]
        if kind == "outer":
            order.append(-inward)
        fam = Family(root, w, tuple(order), id=fid, tags={"source": kind})
        start = 0
        links = []
        for b, d, s, _ in seq:
            count = s.n_knots
            for other_id, o_first, o_dir in used_keys.get(b, []):
                for j in range(count):
                    my = int(where[start + j])
                    # Same branch walked the other way: knot j here is knot count-1-j there.
                    oj = j if o_dir == d else count - 1 - j
                    links.append((my, other_id, o_first[oj], o_dir != d))
            used_keys.setdefault(b, []).append((fid, [int(where[start + j]) for j in range(count)], d))
            start += count
        cands.append(_Candidate(fam, order, kind, True, links))
    return cands


def _ring_root(hole: Polygon, d: float, opts: SeedOptions, quad_segs: int = 32) -> tuple[Spline, float]:
    """A closed root fitted to the ring ``d`` mm round a hole, and its smallest radius of curvature,
    mm. No smoothing: it aims above root_radius and cannot shrink a ring just round enough."""
    ring = np.asarray(hole.buffer(d, quad_segs=quad_segs).exterior.coords)[:-1]
    root, _ = fit_root(ring, True, opts.fit_tolerance, opts.max_knots, min_radius=0.0)
    return root, float(_segment_min_radius(root).min())


def _edge_radius(hole: Polygon, opts: SeedOptions) -> float:
    """Smallest radius of curvature of a convex hole's edge, mm: that of the ring fitted w/2 round
    it, less w/2. (Read off the polyline instead, a tessellated hole's facet corners count as
    tight turns: a 5 mm hole of 24 facets read 0.85 mm.)"""
    return _ring_root(hole, opts.w / 2, opts, quad_segs=16)[1] - opts.w / 2


def _hole_cells(part: Polygon, holes: list[Polygon], step: float) -> np.ndarray:
    """(H,) the farthest distance, mm, from each hole of the part's points nearer to it than to
    any other hole (sampled on a grid ``step`` apart): how far its rings can reach before they
    meet the rings of another hole, or leave the part."""
    x0, y0, x1, y1 = part.bounds
    gx, gy = np.meshgrid(np.arange(x0, x1, step) + step / 2, np.arange(y0, y1, step) + step / 2)
    g = np.column_stack([gx.ravel(), gy.ravel()])
    g = g[shapely.contains_xy(part, g[:, 0], g[:, 1])]
    if not len(g):
        return np.zeros(len(holes))
    pts, owner = [], []
    for i, h in enumerate(holes):
        q, _s = _resample(np.asarray(h.exterior.coords)[:-1], step / 2, True)
        pts.append(q)
        owner.append(np.full(len(q), i))
    dist, at = cKDTree(np.vstack(pts)).query(g)
    near = np.concatenate(owner)[at]
    far = np.zeros(len(holes))
    np.maximum.at(far, near, dist)
    return far


def _rings_along_field(hole: Polygon, part: Polygon, field, d_first: float, n: int,
                       opts: SeedOptions) -> int:
    """How many of the rings at d_first + k·w (k = 0 .. n) round ``hole`` the field runs round:
    rings from the first outwards, while at least :data:`HOLE_RING_ALIGNED` of each ring's
    length inside the part is within ``max_misalignment`` of the field."""
    cos_limit = math.cos(opts.max_misalignment)
    for k in range(n + 1):
        ring = hole.buffer(d_first + k * opts.w, quad_segs=32).exterior
        q, _s = _resample(np.asarray(ring.coords)[:-1], opts.w, True)
        inside = shapely.contains_xy(part, q[:, 0], q[:, 1])
        t = np.roll(q, -1, 0) - np.roll(q, 1, 0)
        cos = np.abs(_rowdot(t / _rownorm(t)[:, None], field.direction(q)))
        if not inside.any() or np.mean(cos[inside] >= cos_limit) < HOLE_RING_ALIGNED:
            return k
    return n + 1


def _hole_ring_candidates(part: Polygon, field, opts: SeedOptions, cap: int, prefix: str) -> list[_Candidate]:
    """Closed families of concentric rings round each hole round enough to have them.

    A hole qualifies when it is nearly convex (area at least :data:`HOLE_RING_CONVEXITY` of its
    hull's: its outward offsets then only grow rounder), round (its edge's smallest radius at least
    :data:`HOLE_RING_ROUNDNESS` of its inscribed radius) and its first ring keeps r_min within
    :data:`HOLE_RING_STANDOFF` road widths of the hole: a ring at distance d round an edge of
    radius rho turns at rho + d, so the first ring sits at max(w/2 + margin, r_min·(1 +
    ROOT_RADIUS_MARGIN) - rho), as close as the fiber can turn (a 5 mm hole at r_min 3 mm: its
    first ring at 0.65 mm rather than the skeleton loop's, whose offsets towards the hole are cut
    where they turn tighter), and a little farther where the fitted ring turns tighter than that
    (a slot, where its sides meet its ends). The root is that first ring; its offsets step
    outwards at w, out to the farthest point of the part nearer to this hole than to any other
    (:func:`_hole_cells`; the packer cuts them where they leave the part or meet other roads),
    and, with a field, only as far as the field runs round the hole (:func:`_rings_along_field`,
    capped at ``cap``; a hole the field runs round for fewer than :data:`HOLE_RING_MIN_ALIGNED`
    rings gets none). Sharp TOO holes do not qualify and keep the skeleton loops."""
    w = opts.w
    holes = [Polygon(r) for r in part.interiors]
    reach = None  # computed for the first hole that qualifies
    cands = []
    for hi, hole in enumerate(holes):
        if hole.area <= 0 or hole.area < HOLE_RING_CONVEXITY * hole.convex_hull.area:
            continue
        rho = _edge_radius(hole, opts)
        inscribed = float(shapely.maximum_inscribed_circle(hole, 0.01 * w).length)
        if rho < HOLE_RING_ROUNDNESS * inscribed:
            continue  # a corner or a tip: rings would stand off it (the skeleton loops fill it better)
        d_first = max(w / 2 + opts.margin, opts.root_radius - rho)
        root = None
        while d_first <= HOLE_RING_STANDOFF * w:
            root, r = _ring_root(hole, d_first, opts)
            short = opts.root_radius - r
            if short <= 1e-9:
                break
            d_first += max(short, 0.01 * w)  # a ring d farther out turns about d wider
            root = None
        if root is None:
            continue
        if reach is None:
            reach = _hole_cells(part, holes, w)
        n_out = int(math.ceil((float(reach[hi]) - d_first) / w))
        if field is not None:
            n_out = _rings_along_field(hole, part, field, d_first, min(cap, n_out), opts) - 1
            if n_out + 1 < HOLE_RING_MIN_ALIGNED:
                continue  # the field runs round the hole for a ring at most: the loops do as well
        if n_out < 0:
            continue
        dmax = (n_out + 1) * w
        root, _ = _refine_root(root, [-dmax, dmax], opts.refine_tolerance * w, r_min=opts.min_radius, step=w)
        outward = -1 if root.signed_area() > 0 else 1  # the left of a CCW ring is the hole
        order = [0] + [outward * k for k in range(1, n_out + 1)]
        fam = Family(root, w, tuple(order), id=f"{prefix}{hi}", tags={"source": "hole"})
        cands.append(_Candidate(fam, order, "hole", True, []))
    return cands


def _outer_walks(ma: MedialAxis, use_count: dict[int, int]) -> list[list[tuple[int, int]]]:
    """Closed walks along branches on exactly one cycle, opposite to that cycle's direction
    (the outer boundary of the union of the cycles' faces)."""
    half = []
    for c in ma.cycles:
        for b, d in zip(c.branches, c.directions):
            if use_count.get(b, 0) == 1:
                half.append((b, -d))
    if not half:
        return []
    start_of = {}
    for b, d in half:
        br = ma.branches[b]
        s_node = br.start_node if d > 0 else br.end_node
        start_of.setdefault(s_node, []).append((b, d))
    seen = set()
    walks = []
    for b0, d0 in sorted(half):
        if (b0, d0) in seen:
            continue
        walk = []
        b, d = b0, d0
        while (b, d) not in seen:
            seen.add((b, d))
            walk.append((b, d))
            br = ma.branches[b]
            e_node = br.end_node if d > 0 else br.start_node
            nxt = [x for x in start_of.get(e_node, []) if x not in seen]
            if not nxt:
                break
            b, d = nxt[0]
        if len(walk) >= 1:
            walks.append(walk)
    return walks
