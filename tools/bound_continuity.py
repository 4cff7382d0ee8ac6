"""A lower bound on fiber strand ends per layer from the slice's geometry, w, r_min and the fiber share a plan
must reach (issue 19), under the member model of ``docs/continuity-bound.md``.

    python tools/bound_continuity.py PART [--field F] [--min-radius R] [--shares 0.6,0.7,0.85]

The slice is cut by its medial axis into *members* (runs of branch stations outside every junction's inscribed
disc) and the rest, which is *free*: node zones, free-end caps, whatever the skeleton does not reach. Along a
member, at station k, at most n_k = ⌊(2 r_k − 2·inset·w) / (spacing·w)⌋ + 1 lanes cross the section (r_k the
inscribed radius, mm). The lane count m_k ≤ n_k; every change of m between stations is a lane end, unless lanes
turn back in pairs as a nest, which needs 2 r_min + 2 (j − 1)·spacing·w of centre-line room beside the lanes that
go on. The least number of ends over all m(·) whose fiber area reaches the required share is an exact DP per member
(state: lanes, ends so far; value: the most fiber area), combined over members and layers by a max-plus
convolution. Lanes pass through free zones at no cost, which keeps it a bound; strands ≥ ends / 2.

This is a model bound: it holds for plans whose lanes in a member interior follow the member (cross each
section at most once but by turning back), keep the spacing and inset, and whose turn-backs take their room within
``nest_window`` of their apex. ``alignment_check`` measures the first of these on a plan.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

NEG = -np.inf


@dataclass(frozen=True)
class BoundOptions:
    """The process and the allowances the bound grants a plan (mm unless said).

    road_width: w. min_radius: r_min.
    spacing: least centre-line distance of two lanes, share of w; below 1 more lanes fit a section (0.88 is the
        seeding's overlap allowance): a weaker, safer bound.
    inset: least distance of a lane's centre line from the flank, share of w (0.1 is the seeding's edge margin;
        0.5 keeps the road inside): lower fits more lanes, a weaker bound.
    nest_window: how far along a member (mm) on either side of a turn-back's station its turn may take its room
        (the widest section in the window counts); default 4 r_min, the joining's connector reach. Longer is
        weaker and safer.
    resolution: medial-axis resolution and station spacing, mm; finer resolves shorter taper steps, costs time.
    max_ends: most ends per member the DP tracks (a cap on work); past it the member is granted its whole
        capacity, which can only lower the bound.
    """

    road_width: float = 0.9
    min_radius: float = 3.0
    spacing: float = 1.0
    inset: float = 0.5
    nest_window: float | None = None
    resolution: float = 0.5
    max_ends: int = 64

    @property
    def window(self) -> float:
        return 4.0 * self.min_radius if self.nest_window is None else float(self.nest_window)


@dataclass
class Member:
    """A run of medial-axis stations outside the node zones.

    points: (K, 2) mm; radius: (K,) mm inscribed radius; ds: (K − 1,) mm station gaps; free_start/free_end: the
    run ends at a free end of the skeleton (lanes must end or turn back there) rather than at a node zone.
    """

    points: np.ndarray
    radius: np.ndarray
    ds: np.ndarray
    free_start: bool
    free_end: bool

    @property
    def length(self) -> float:
        return float(self.ds.sum())


@dataclass
class LayerModel:
    """One slice's members and areas (mm²): ``area`` of the region, ``member_area`` the members' pieces."""

    members: list[Member]
    area: float
    member_area: float
    junctions: list[tuple[np.ndarray, float]] = field(default_factory=list)


def lane_capacity(radius: np.ndarray, opt: BoundOptions) -> np.ndarray:
    """Most lanes that cross a section of half-width ``radius`` (mm), as ints ≥ 0."""
    w = opt.road_width
    room = 2.0 * np.asarray(radius, float) - 2.0 * opt.inset * w
    n = np.floor(room / (opt.spacing * w) + 1e-9) + 1
    return np.where(room >= 0, n, 0).astype(int)


def nest_ends(lost: int, stay: int, room: float, opt: BoundOptions) -> int:
    """Least ends when ``lost`` lanes stop at one station while ``stay`` go on, with ``room`` mm of centre-line
    width (the widest section of the nest window less the insets): j pairs may turn back as one nest when
    2 r_min + 2 (j − 1)·s + (stay + max(0, e − g))·s ≤ room, s the lane spacing, e = lost − 2j the lanes that end
    and g of them fit inside the innermost turn for free. Charging the lanes that go on for room assumes they
    were there at the nest's widest section (a model assumption: a lane starting beside a nest inside its window
    would make the rule too strict by at most that lane's room)."""
    if lost <= 0:
        return 0
    s = opt.spacing * opt.road_width
    inner = 2.0 * opt.min_radius
    g = max(0, math.ceil(inner / s - 1e-9) - 1)
    best = lost
    for j in range(1, lost // 2 + 1):
        e = lost - 2 * j
        if inner + 2 * (j - 1) * s + (stay + max(0, e - g)) * s <= room + 1e-9:
            best = min(best, e)
    return best


def _cost_table(nmax: int, room: float, opt: BoundOptions) -> np.ndarray:
    """C[a, b]: ends when the lane count goes a → b at a station whose nest window has ``room`` mm."""
    c = np.zeros((nmax + 1, nmax + 1), dtype=int)
    for a in range(nmax + 1):
        for b in range(nmax + 1):
            c[a, b] = nest_ends(abs(a - b), min(a, b), room, opt)
    return c


def _stretch(m: Member) -> np.ndarray:
    """Per station 1 + |κ| r: lanes on the outer side of a bend are longer than the axis by that at most,
    which is generous to the plan."""
    K = len(m.radius)
    turn = np.zeros(K)
    if K > 2:
        d = np.diff(m.points, axis=0)
        h = np.arctan2(d[:, 1], d[:, 0])
        dh = np.abs((np.diff(h) + np.pi) % (2 * np.pi) - np.pi)
        turn[1:-1] = dh / np.maximum(0.5 * (m.ds[1:] + m.ds[:-1]), 1e-9)
    return 1.0 + turn * m.radius


def member_capacity(m: Member, opt: BoundOptions) -> float:
    """The most fiber area (mm²) the DP lets a member hold: every section at its lane capacity."""
    n = lane_capacity(m.radius, opt)
    st = _stretch(m)
    return float((np.maximum(n[1:], n[:-1]) * opt.road_width * m.ds * np.maximum(st[1:], st[:-1])).sum())


def member_front(m: Member, opt: BoundOptions) -> np.ndarray:
    """best[e]: the most fiber area (mm², lanes × w × station gap) one member holds with at most e lane ends in
    it (−inf where none), by the exact DP over (lanes, ends)."""
    n = lane_capacity(m.radius, opt)
    K = len(n)
    w = opt.road_width
    s_at = np.concatenate([[0.0], np.cumsum(m.ds)])
    room_all = 2.0 * m.radius - 2.0 * opt.inset * w
    # the room of a nest at station k: the widest section within the window
    lo = np.searchsorted(s_at, s_at - opt.window, side="left")
    hi = np.searchsorted(s_at, s_at + opt.window, side="right")
    room = np.array([room_all[lo[k]:hi[k]].max() for k in range(K)])
    nmax = int(n.max()) if K else 0
    stretch = _stretch(m)
    tabs = {}

    def table(r):
        # the rule compares room with 2 r_min + whole lane spacings only, so rooms in one slot share a table
        sp = opt.spacing * opt.road_width
        key = int(math.floor((float(r) - 2.0 * opt.min_radius) / sp + 1e-9))
        if key not in tabs:
            tabs[key] = _cost_table(nmax, 2.0 * opt.min_radius + max(key, -1) * sp, opt)
        return tabs[key]

    # the all-lanes plan's ends cap the ends worth tracking
    cap_ends = int(np.abs(np.diff(n)).sum()) + (n[0] if m.free_start else 0) + (n[-1] if m.free_end else 0)
    E = min(cap_ends, opt.max_ends) + 1
    M = nmax + 1
    F = np.full((M, E), NEG)
    if m.free_start:
        c0 = table(room[0])[:, 0]
        for a in range(n[0] + 1):
            if c0[a] < E:
                F[a, c0[a]] = 0.0
    else:
        F[: n[0] + 1, 0] = 0.0
    eidx = np.arange(E)
    lanes = np.arange(M)
    for k in range(K - 1):
        C = table(room[k] if n[k] >= n[k + 1] else room[k + 1])
        # area of the piece k..k+1 with a lanes at k and b at k+1: the larger count, generous
        area = np.maximum.outer(lanes, lanes) * w * m.ds[k] * max(stretch[k], stretch[k + 1])
        src = eidx[None, None, :] - C[:, :, None]  # (a, b, e)
        ok = src >= 0
        vals = np.where(ok, F[lanes[:, None, None], np.clip(src, 0, E - 1)], NEG) + area[:, :, None]
        G = vals.max(axis=0)  # (b, e)
        G[n[k + 1] + 1:, :] = NEG
        F = G
    if m.free_end:
        c1 = table(room[K - 1])[:, 0]
        G = np.full(E, NEG)
        for a in range(n[K - 1] + 1):
            if c1[a] < E:
                G[c1[a]:] = np.maximum(G[c1[a]:], np.where(np.isfinite(F[a, : E - c1[a]]), F[a, : E - c1[a]], NEG))
        best = G
    else:
        best = F.max(axis=0)
    if cap_ends > opt.max_ends:
        # ends past the cap are not tracked: one more entry with the member's whole capacity over-states what
        # they could hold, so a bound read from the front stays a bound
        best = np.append(best, member_capacity(m, opt))
    return np.maximum.accumulate(best)


def combine(fronts: list[np.ndarray], cap: int | None = None) -> np.ndarray:
    """Max-plus convolution of best-area-per-ends fronts (each non-decreasing), cut at ``cap`` ends."""
    out = np.zeros(1)
    for f in fronts:
        if cap is not None:
            f = f[: cap + 1]
        n = len(out) + len(f) - 1
        if cap is not None:
            n = min(n, cap + 1)
        new = np.full(n, NEG)
        for i, v in enumerate(out):
            if not np.isfinite(v):
                continue
            j = min(len(f), n - i)
            new[i:i + j] = np.maximum(new[i:i + j], v + f[:j])
        out = np.maximum.accumulate(new)
    return out


def least_ends(front: np.ndarray, required: float) -> int | None:
    """Fewest ends whose best area reaches ``required`` mm² (0 when nothing is required); None: not reachable."""
    if required <= 0:
        return 0
    hit = np.nonzero(front >= required - 1e-9)[0]
    return int(hit[0]) if len(hit) else None


def layer_model(polygon, opt: BoundOptions) -> LayerModel:
    """Members of a slice (shapely Polygon/MultiPolygon, mm) from its medial axis."""
    from geometry.medial_axis import MedialAxisConfig, medial_axis
    from geometry.medial_axis.model import END

    ma = medial_axis(polygon, config=MedialAxisConfig(resolution=opt.resolution))
    junctions = [(np.asarray(ma.xy(j), float), float(ma.radius(j))) for j in ma.junctions()]
    members: list[Member] = []
    for b in ma.branches:
        pts, rad = np.asarray(b.points, float), np.asarray(b.radius, float)
        inside = np.zeros(len(pts), bool)
        for c, r in junctions:
            inside |= np.hypot(*(pts - c).T) < r
        k = 0
        while k < len(pts):
            if inside[k]:
                k += 1
                continue
            j = k
            while j + 1 < len(pts) and not inside[j + 1]:
                j += 1
            if j > k:
                p, r = pts[k:j + 1], rad[k:j + 1]
                ds = np.hypot(*np.diff(p, axis=0).T)
                members.append(Member(p, r, ds, free_start=(k == 0 and b.start_kind == END),
                                      free_end=(j == len(pts) - 1 and b.end_kind == END)))
            k = j + 1
    # the free zones' fiber is counted from the area the members leave, so under-counting the members is safe:
    # the smaller of the pieces' union and Σ 2 min(r) ds
    low = float(sum((m.ds * 2.0 * np.minimum(m.radius[1:], m.radius[:-1])).sum() for m in members))
    member_area = min(_member_area(polygon, members), low)
    return LayerModel(members, float(polygon.area), member_area, junctions)


def _member_area(polygon, members: list[Member]) -> float:
    """Area (mm²) of the region the members' pieces cover: quads between consecutive sections (the station
    ± r along the normal), unioned and clipped to the slice, so that it never counts more than is there."""
    import shapely
    from shapely.geometry import Polygon

    quads = []
    for m in members:
        d = np.gradient(m.points, axis=0)
        t = d / np.maximum(np.hypot(*d.T), 1e-12)[:, None]
        nrm = np.stack([-t[:, 1], t[:, 0]], axis=1) * m.radius[:, None]
        left, right = m.points + nrm, m.points - nrm
        for k in range(len(m.points) - 1):
            q = Polygon([left[k], left[k + 1], right[k + 1], right[k]])
            if not q.is_valid:
                q = q.convex_hull
            quads.append(q)
    if not quads:
        return 0.0
    return float(shapely.union_all(quads).intersection(polygon).area)


def layer_front(model: LayerModel, opt: BoundOptions) -> np.ndarray:
    """best[e] over the layer's members (mm² of fiber area with at most e ends in member interiors)."""
    return combine([member_front(m, opt) for m in model.members], cap=opt.max_ends * 4)


def free_fiber(model: LayerModel, opt: BoundOptions) -> float:
    """Fiber area (mm², length × w) the free zones may hold: their area over the spacing (overlap counts)."""
    return max(0.0, model.area - model.member_area) / opt.spacing


def bound(models: list[LayerModel], share: float, opt: BoundOptions, fronts=None) -> dict:
    """Least ends over all the layers together for fiber share ``share`` of their summed area, and strands
    (≥ ends / 2) per layer. ``fronts``: per-layer fronts already computed."""
    fronts = fronts if fronts is not None else [layer_front(m, opt) for m in models]
    total = combine(fronts, cap=opt.max_ends * 4 * max(1, len(models)))
    area = sum(m.area for m in models)
    free = sum(free_fiber(m, opt) for m in models)
    most = sum(member_capacity(mb, opt) for m in models for mb in m.members) + free
    required = share * area - free
    ends = least_ends(total, required)
    if ends is None and share * area <= most + 1e-9:
        ends = len(total)  # the front is exact up to its length, so no fewer ends reach it: still a bound
    n = max(1, len(models))
    return {"share": share, "ends": ends, "strands_per_layer": None if ends is None else math.ceil(ends / 2) / n,
            "required_member_mm2": required, "reachable_share": most / area if area > 0 else None}


def local_bound(models: list[LayerModel], share: float, opt: BoundOptions) -> float | None:
    """A model figure, not a bound on our plans: strands per layer if *every member* held ``share`` of its own
    capacity (the chords' dead ends fully covered, as #8 assumed), node zones free. None: a member cannot."""
    ends = 0
    seen: dict[int, int] = {}
    for model in models:
        if id(model) not in seen:
            e = 0
            for mb in model.members:
                got = least_ends(member_front(mb, opt), share * member_capacity(mb, opt))
                if got is None:
                    got = opt.max_ends + 1
                e += got
            seen[id(model)] = e
        ends += seen[id(model)]
    return math.ceil(ends / 2) / max(1, len(models))


def _stations(model: LayerModel, opt: BoundOptions):
    """Every member station: points (N, 2) mm, radius (N,), unit axis tangents (N, 2), and per station whether the
    model may force an end near it: the lane capacity changes within ``r_min`` along the member (a taper step) or a
    free end is within the nest window (a dead end)."""
    pts, rad, tan, forced = [], [], [], []
    for m in model.members:
        n = lane_capacity(m.radius, opt)
        s_at = np.concatenate([[0.0], np.cumsum(m.ds)])
        steps = s_at[1:][np.diff(n) != 0] if len(n) > 1 else np.zeros(0)
        near = np.zeros(len(n), bool)
        for st in steps:
            near |= np.abs(s_at - st) <= opt.min_radius
        if m.free_start:
            near |= s_at <= opt.window
        if m.free_end:
            near |= s_at >= s_at[-1] - opt.window
        d = np.gradient(m.points, axis=0)
        pts.append(m.points)
        rad.append(m.radius)
        tan.append(d / np.maximum(np.hypot(*d.T), 1e-12)[:, None])
        forced.append(near)
    if not pts:
        z = np.zeros((0, 2))
        return z, np.zeros(0), z, np.zeros(0, bool)
    return np.vstack(pts), np.concatenate(rad), np.vstack(tan), np.concatenate(forced)


def classify_ends(model: LayerModel, ends_xy: np.ndarray, opt: BoundOptions) -> dict:
    """Where a plan's fiber ends (mm) lie against the model: ``node`` (in a junction's inscribed disc, free in
    the model), ``taper_or_dead_end`` (in a member near a station where the model may force an end), ``member``
    (in a member where the lane capacity is constant: no end forced there at any share), ``other`` (caps,
    margins: the free zones the skeleton does not reach)."""
    from scipy.spatial import cKDTree

    out = {"node": 0, "taper_or_dead_end": 0, "member": 0, "other": 0}
    ends_xy = np.asarray(ends_xy, float).reshape(-1, 2)
    pts, rad, _, forced = _stations(model, opt)
    tree = cKDTree(pts) if len(pts) else None
    for p in ends_xy:
        if any(np.hypot(*(p - c)) < r for c, r in model.junctions):
            out["node"] += 1
            continue
        if tree is not None:
            d, i = tree.query(p)
            if d <= rad[i] + 0.5 * opt.resolution:
                out["taper_or_dead_end" if forced[i] else "member"] += 1
                continue
        out["other"] += 1
    return out


def alignment_check(model: LayerModel, polylines, opt: BoundOptions, degrees: float = 20.0) -> tuple[float, float]:
    """The model's first assumption on a plan: of the fiber road length (polylines, mm) that lies in members,
    the share running within ``degrees`` of the member's axis. Returns (that share, mm of fiber in members)."""
    from scipy.spatial import cKDTree

    pts, rad, tan, _ = _stations(model, opt)
    if not len(pts):
        return 1.0, 0.0
    tree = cKDTree(pts)
    cos_min = math.cos(math.radians(degrees))
    inside = along = 0.0
    for line in polylines:
        line = np.asarray(line, float)
        if len(line) < 2:
            continue
        seg = np.diff(line, axis=0)
        ln = np.hypot(*seg.T)
        mid = 0.5 * (line[1:] + line[:-1])
        d, i = tree.query(mid)
        in_member = d <= rad[i]
        for c, r in model.junctions:
            in_member &= np.hypot(*(mid - c).T) >= r
        cosang = np.abs((seg * tan[i]).sum(axis=1)) / np.maximum(ln, 1e-12)
        inside += float(ln[in_member].sum())
        along += float(ln[in_member & (cosang >= cos_min)].sum())
    return (along / inside if inside > 0 else 1.0), inside


def plan_against_bound(result, opt: BoundOptions, shares) -> dict:
    """A plan (:func:`cam.pipeline.plan`'s result) against the bound: the bound at each share of ``shares``
    (strands per layer, None: the model cannot reach that share), the plan's fiber ends by place
    (:func:`classify_ends`, from each layer's cut ledger) and the alignment check over its fiber roads."""
    layers = [lp.layer for lp in result.layers]
    polys = [lp.fiber_region if lp.fiber_region is not None else lp.layer.polygon for lp in result.layers]
    same = result.same_as or [None] * len(layers)
    cache: dict[int, LayerModel] = {}
    models = []
    for i, poly in enumerate(polys):
        src = same[i] if same[i] is not None and result.layers[i].fiber_region is None else i
        if src not in cache:
            cache[src] = layer_model(poly, opt)
        models.append(cache[src])
    fronts = [layer_front(m, opt) for m in models]
    places = {"node": 0, "taper_or_dead_end": 0, "member": 0, "other": 0}
    along = inside = 0.0
    for lp, model in zip(result.layers, models):
        ledger = ((lp.info.get("order") or {}).get("joining") or {}).get("cut_ledger") or []
        got = classify_ends(model, np.array([[e["x"], e["y"]] for e in ledger]).reshape(-1, 2), opt)
        for k, v in got.items():
            places[k] += v
        fiber = [s.points for s in lp.planned if s.printed_role == "fiber"]
        a, mm = alignment_check(model, fiber, opt)
        along += a * mm
        inside += mm
    return {"bounds": {s: bound(models, s, opt, fronts)["strands_per_layer"] for s in shares},
            "local": {s: local_bound(models, s, opt) for s in shares},
            "ends_by_place": places, "aligned_share": along / inside if inside > 0 else None}


def _layers(part, field_path):
    from cam.pipeline import load_inputs
    from cam.pipeline.loading import run_slicing
    from cam.process import load_process
    from geometry.slicing import SliceOptions

    process = load_process(None)
    inputs = load_inputs(str(part), None if field_path is None else str(field_path))
    sl = SliceOptions(layer_height=process.process.layer_height, first_layer_height=process.process.first_layer_height)
    plan = run_slicing(inputs, sl)
    return [lp.layer for lp in plan.layers], plan.same_as, process


def part_models(layers, same_as, opt: BoundOptions) -> list[LayerModel]:
    """One model per layer, distinct slices modelled once."""
    cache: dict[int, LayerModel] = {}
    out = []
    for i, layer in enumerate(layers):
        src = same_as[i] if same_as and same_as[i] is not None else i
        if src not in cache:
            cache[src] = layer_model(layer.polygon, opt)
        out.append(cache[src])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part")
    ap.add_argument("--field", default=None)
    ap.add_argument("--min-radius", type=float, default=3.0)
    ap.add_argument("--road-width", type=float, default=0.9)
    ap.add_argument("--spacing", type=float, default=1.0)
    ap.add_argument("--inset", type=float, default=0.5)
    ap.add_argument("--shares", default="0.6,0.65,0.7,0.75,0.8,0.85,0.9,0.95")
    args = ap.parse_args(argv)
    opt = BoundOptions(road_width=args.road_width, min_radius=args.min_radius, spacing=args.spacing, inset=args.inset)
    layers, same, _ = _layers(args.part, args.field)
    models = part_models(layers, same, opt)
    fronts = [layer_front(m, opt) for m in models]
    print("| share | ends (all layers) | strands / layer ≥ |")
    print("|---|---|---|")
    for s in (float(x) for x in args.shares.split(",")):
        b = bound(models, s, opt, fronts)
        e = "unreachable" if b["ends"] is None else b["ends"]
        sp = "–" if b["strands_per_layer"] is None else f"{b['strands_per_layer']:.2f}"
        print(f"| {s:.2f} | {e} | {sp} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
