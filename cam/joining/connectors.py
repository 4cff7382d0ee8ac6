"""Connectors between strand ends: Dubins paths at the fiber's turning radius that stay in the part, keep
clear of every other road, and are priced by their misalignment with the field.

An *end* is a strand's first or last point with the heading pointing out of the strand. A connector
from end a to end b leaves a along a's heading and arrives at b against b's, so the joined strand runs
a's strand, the connector, then b's strand backwards from b.

Units: mm, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy.spatial import cKDTree

from cam.joining.options import (
    CLEARANCE_WIDTHS,
    EDGE_WIDTHS,
    MAX_LENGTH_REACHES,
    OWN_END_WIDTHS,
    SAMPLE_STEP,
    JUNCTION_POINTS,
    TANGENT_LENGTH,
    WORDS_TRIED,
    JoinOptions,
)
from cam.ordering import RADIUS_SLACK, discrete_turning_radii
from cam.ordering.sampling import circle_radii
from geometry.dubins import dubins_words


@dataclass(frozen=True)
class End:
    """One end of an open strand: ``strand`` index, ``tail`` (True: its last point), position (mm) and the
    outward heading (radians)."""

    strand: int
    tail: bool
    xy: tuple[float, float]
    heading: float
    trim: float = 0.0  # mm of the strand cut away before this end (a turn-back that fits inside)
    inner: tuple = ()  # the strand's points just inside the end, nearest first (mm): the junction's check


def trimmed(points: np.ndarray, trim: float) -> np.ndarray:
    """The polyline (M, 2) mm without its first ``trim`` mm (a cut back end); the whole when trim is 0."""
    if trim <= 0:
        return points
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.searchsorted(s, trim, side="right"))
    if k >= len(points):
        return points[-1:]
    t = (trim - s[k - 1]) / max(seg[k - 1], 1e-12)
    first = points[k - 1] + t * (points[k] - points[k - 1])
    return np.vstack([first, points[k:]])


def strand_ends(strand_index: int, points: np.ndarray, trim: float = 0.0) -> tuple[End, End]:
    """The (head, tail) ends of an open polyline (M, 2) mm, headings read over :data:`TANGENT_LENGTH`;
    with ``trim`` (mm), the ends that far inside the polyline."""
    if trim > 0:
        head = strand_ends(strand_index, trimmed(points, trim))[0]
        tail = strand_ends(strand_index, trimmed(points[::-1], trim))[0]
        return (End(strand_index, False, head.xy, head.heading, trim, head.inner),
                End(strand_index, True, tail.xy, tail.heading, trim, tail.inner))

    def outward(pts: np.ndarray) -> float:
        # pts runs from the end inwards; the heading points from inside to the end
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        k = int(np.searchsorted(np.cumsum(seg), TANGENT_LENGTH)) + 1
        k = min(max(k, 1), len(pts) - 1)
        d = pts[0] - pts[k]
        return math.atan2(d[1], d[0])

    def inner(pts: np.ndarray) -> tuple:
        return tuple(map(tuple, pts[1:1 + JUNCTION_POINTS]))

    head = End(strand_index, False, (float(points[0, 0]), float(points[0, 1])), outward(points), 0.0, inner(points))
    tail = End(strand_index, True, (float(points[-1, 0]), float(points[-1, 1])), outward(points[::-1]), 0.0,
               inner(points[::-1]))
    return head, tail


def resample(points: np.ndarray, step: float = SAMPLE_STEP) -> tuple[np.ndarray, np.ndarray]:
    """Points every ≤ ``step`` mm along a polyline and their arc length from its start, mm."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return points[:1].copy(), np.zeros(1)
    n = max(2, math.ceil(s[-1] / step) + 1)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])]), t


def _sample_words(words, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``DubinsPath.sample(step)`` of every word at once: (points (N, 2) mm, unit tangents (N, 2), points
    per word (n,)), the words' samples concatenated in order, the very floats each word's own call gives
    (the same operations element by element; the scalars of each piece's start by ``math`` as there).
    ``best_many`` samples some 4000 words per set, where one call each was mostly Python and NumPy
    overhead on a few dozen points."""
    nw = len(words)
    x = [float(p.start[0]) for p in words]
    y = [float(p.start[1]) for p in words]
    th = [float(p.start[2]) for p in words]
    R = np.array([p.radius for p in words], dtype=float)
    # points per piece (0: the piece is skipped), as sample: max(1, ceil(ell / step)) where ell > 0
    ell = np.array([p.lengths for p in words], dtype=float).reshape(nw, 3)
    n = np.array([[max(1, math.ceil(e / step)) if e > 0.0 else 0 for e in row] for row in ell.tolist()],
                 dtype=np.intp).reshape(nw, 3)
    counts = 1 + n.sum(axis=1)
    starts = np.r_[0, np.cumsum(counts)[:-1]].astype(np.intp)
    pts = np.empty((int(counts.sum()), 2))
    tans = np.empty_like(pts)
    pts[starts, 0], pts[starts, 1] = x, y
    tans[starts, 0] = [math.cos(t) for t in th]
    tans[starts, 1] = [math.sin(t) for t in th]
    offset = starts + 1
    for piece in range(3):
        m = n[:, piece]
        on = np.flatnonzero(m > 0)
        if not len(on):
            continue
        mo = m[on]
        first = np.r_[0, np.cumsum(mo)[:-1]]
        j = np.arange(int(mo.sum())) - np.repeat(first, mo) + 1  # 1..n: np.linspace(0, ell, n + 1)[1:]
        e = ell[on, piece]
        s = j.astype(float) * np.repeat(e / mo, mo)
        last = first + mo - 1
        s[last] = e  # linspace puts the stop itself at the end
        letters = np.array([words[w].word[piece] for w in on.tolist()])
        straight = np.repeat(letters == "S", mo)
        sign = np.repeat(np.where(letters == "L", 1.0, -1.0), mo)
        xs, ys, ts = (np.array([v[w] for w in on.tolist()]) for v in (x, y, th))
        c = np.repeat([math.cos(t) for t in ts.tolist()], mo)
        sn = np.repeat([math.sin(t) for t in ts.tolist()], mo)
        xr, yr, tr, Rr = np.repeat(xs, mo), np.repeat(ys, mo), np.repeat(ts, mo), np.repeat(R[on], mo)
        ang = np.where(straight, tr, tr + sign * s / Rr)
        cx, cy = xr - sign * Rr * sn, yr + sign * Rr * c
        px = np.where(straight, xr + s * c, cx + sign * Rr * np.sin(ang))
        py = np.where(straight, yr + s * sn, cy - sign * Rr * np.cos(ang))
        at = np.repeat(offset[on], mo) + j - 1
        pts[at, 0], pts[at, 1] = px, py
        tans[at, 0], tans[at, 1] = np.cos(ang), np.sin(ang)
        offset[on] += mo
        for w, a, b, t in zip(on.tolist(), px[last].tolist(), py[last].tolist(), ang[last].tolist()):
            x[w], y[w], th[w] = a, b, t
    return pts, tans, counts

def _word_arc_lengths(pts: np.ndarray, starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Arc length (mm) from its word's start at each of the concatenated points ``pts`` (N, 2) mm, word k
    being ``pts[starts[k] : starts[k] + counts[k]]``: per word ``np.cumsum`` of its segment lengths, the
    very floats (the words' rows cumulated side by side in one zero-padded array, row by row in order)."""
    d = np.linalg.norm(np.diff(pts, axis=0), axis=1)  # the steps across two words are not used
    width = int(counts.max()) - 1
    s = np.zeros(len(pts))
    if width <= 0:
        return s
    row = np.repeat(np.arange(len(counts)), counts - 1)
    col = np.arange(len(row)) - np.repeat(np.r_[0, np.cumsum(counts - 1)[:-1]], counts - 1)
    src = np.repeat(starts, counts - 1) + col  # segment src .. src + 1 of the word
    pad = np.zeros((len(counts), width))
    pad[row, col] = d[src]
    cum = np.cumsum(pad, axis=1)
    s[src + 1] = cum[row, col]
    return s


#: Road samples looked at around each connector sample (see :meth:`Obstacles.blocked`).
NEAREST_HITS = 24


@dataclass
class Obstacles:
    """Every road's centre line, sampled, for the clearance test: points (N, 2) mm, their ``owner`` strand,
    their arc distance to the owner's head and tail end, mm."""

    tree: cKDTree
    owner: np.ndarray
    to_head: np.ndarray
    to_tail: np.ndarray

    @classmethod
    def of(cls, polylines: list[np.ndarray]) -> Obstacles:
        pts, owner, to_head, to_tail = [], [], [], []
        for i, p in enumerate(polylines):
            q, s = resample(p)
            pts.append(q)
            owner.append(np.full(len(q), i))
            to_head.append(s)
            to_tail.append(s[-1] - s)
        return cls(cKDTree(np.vstack(pts)), np.concatenate(owner), np.concatenate(to_head), np.concatenate(to_tail))

    def blocked(self, pts: np.ndarray, radius: float, a: End, b: End, own: float) -> bool:
        """Whether any of ``pts`` comes within ``radius`` of a road other than the stretches of a's and b's
        strands within ``own`` mm of the joined ends."""
        if not len(pts):
            return False
        # the nearest NEAREST_HITS road samples of each point: more than any two exempt stretches hold within
        # the radius at the sampling step, so a road that is not exempt is among them if it is near
        _, idx = self.tree.query(pts, k=min(NEAREST_HITS, len(self.owner)), distance_upper_bound=radius)
        idx = np.asarray(idx).reshape(len(pts), -1)
        hit = idx < len(self.owner)
        h = np.where(hit, idx, 0)
        owner = self.owner[h]
        ok = np.zeros(h.shape, dtype=bool)
        for e in (a, b):
            dist = self.to_tail[h] if e.tail else self.to_head[h]
            ok |= (owner == e.strand) & (dist <= own + e.trim)
        return bool((hit & ~ok).any())


@dataclass(frozen=True)
class Connector:
    """A feasible connector from end ``a`` to end ``b``: sampled points (N, 2) mm, from a to b, its
    misalignment ∫(1 − |t·v|) ds and length, mm."""

    a: End
    b: End
    points: np.ndarray
    misalignment: float
    length: float


class ConnectorFinder:
    """Finds the cheapest feasible connector between two ends of one layer's strands."""

    def __init__(self, polylines: list[np.ndarray], region, field, options: JoinOptions):
        self.options = options
        w = options.road_width
        self.obstacles = Obstacles.of(polylines)
        self.inner = region.buffer(-EDGE_WIDTHS * w) if region is not None else None
        if self.inner is not None:
            shapely.prepare(self.inner)
        self.field = field
        self.clearance = CLEARANCE_WIDTHS * w
        self.own = OWN_END_WIDTHS * w
        self.max_length = MAX_LENGTH_REACHES * options.reach_mm
        self.accepted: list[np.ndarray] = []
        self.accepted_tree: cKDTree | None = None

    def _interior(self, pts: np.ndarray, s: np.ndarray, length: float) -> np.ndarray:
        """The samples more than one w along the connector from either end (next to the ends the
        connector sits on the joined roads and their neighbours' ends by construction)."""
        w = self.options.road_width
        return pts[(s > w) & (s < length - w)]

    def best_many(self, pairs: list[tuple[End, End]]) -> list[tuple[Connector | None, str]]:
        """For each pair (a, b): the least misaligned feasible connector from a to b, or None with why the
        last word failed (``"outside"``/``"overlap"``: at the turning radius every word leaves the part or
        crosses a road; ``"long"``: every word is longer than the options allow). All words of all pairs
        are sampled and priced in one pass over the field."""
        R = self.options.radius
        words, owner = [], []
        for k, (a, b) in enumerate(pairs):
            found = dubins_words((a.xy[0], a.xy[1], a.heading), (b.xy[0], b.xy[1], b.heading + math.pi), R)
            for p in found[:WORDS_TRIED]:
                if p.length <= self.max_length:
                    words.append(p)
                    owner.append(k)
        out: list[tuple[Connector | None, str]] = [(None, "long")] * len(pairs)
        if not words:
            return out
        pts_all, tan_all, counts = _sample_words(words, SAMPLE_STEP)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        s_all = _word_arc_lengths(pts_all, starts, counts)
        length_all = np.repeat([p.length for p in words], counts)
        w = self.options.road_width
        interior = (s_all > w) & (s_all < length_all - w)
        if self.inner is not None:
            inside = shapely.contains_xy(self.inner, pts_all[:, 0], pts_all[:, 1]) | ~interior
            word_inside = np.logical_and.reduceat(inside, starts)
        else:
            word_inside = np.ones(len(words), dtype=bool)
        if self.field is not None:
            v = np.asarray(self.field.direction(pts_all), dtype=float)
            ds = np.concatenate([np.diff(s_all), [0.0]])
            ds[starts[1:] - 1] = 0.0  # no step across two words
            mis = np.add.reduceat((1.0 - np.abs(np.sum(tan_all * v, axis=1))) * ds, starts)
        else:
            mis = np.zeros(len(words))
        order = np.lexsort((mis, np.asarray(owner)))
        smooth = self._smooth_many(pairs, owner, pts_all, starts, counts, word_inside) if self.options.r_min \
            else None
        done = set()
        for w_idx in order:
            k = owner[w_idx]
            if k in done:
                continue
            if not word_inside[w_idx]:
                if out[k][1] == "long":
                    out[k] = (None, "outside")
                continue
            a, b = pairs[k]
            sl = slice(starts[w_idx], starts[w_idx] + counts[w_idx])
            pts, s, length = pts_all[sl], s_all[sl], words[w_idx].length
            if smooth is not None and not smooth[w_idx]:
                out[k] = (None, "overlap" if out[k][1] == "overlap" else "outside")
                continue
            keep = (s > 0.5 * self.clearance) & (s < length - 0.5 * self.clearance)
            if self.obstacles.blocked(pts[keep], self.clearance, a, b, self.own):
                out[k] = (None, "overlap")
                continue
            out[k] = (Connector(a, b, pts, float(mis[w_idx]), float(length)), "")
            done.add(k)
        return out

    def _smooth_many(self, pairs, owner, pts, starts, counts, which) -> np.ndarray:
        """:meth:`_smooth_junctions` of every word ``which`` marks (the others: False), word k being
        ``pts[starts[k] : starts[k] + counts[k]]`` between the ends of ``pairs[owner[k]]``: the radii of
        :func:`discrete_turning_radii` computed for all the paths at once, the very floats (every step is
        element-wise; duplicates are dropped and triples formed within each path only)."""
        words = np.flatnonzero(which)
        out = np.zeros(len(owner), dtype=bool)
        if not len(words):
            return out
        heads = [np.array(a.inner[::-1], dtype=float).reshape(-1, 2) for a, _ in pairs]
        tails = [np.array(b.inner, dtype=float).reshape(-1, 2) for _, b in pairs]
        chunks, sizes = [], []
        for w in words.tolist():
            k = owner[w]
            chunks += [heads[k], pts[starts[w]:starts[w] + counts[w]], tails[k]]
            sizes.append(len(heads[k]) + int(counts[w]) + len(tails[k]))
        p = np.concatenate(chunks)
        path = np.repeat(np.arange(len(words)), sizes)
        first = np.r_[True, path[1:] != path[:-1]]
        keep = first | np.r_[True, np.hypot(*np.diff(p, axis=0).T) > 1e-9]
        p, path = p[keep], path[keep]
        tri = np.flatnonzero(path[2:] == path[:-2])  # triples (i, i + 1, i + 2) inside one path
        r = circle_radii(p[tri], p[tri + 1], p[tri + 2])  # as discrete_turning_radii
        low = np.full(len(words), np.inf)
        np.minimum.at(low, path[tri], r)
        out[words] = low >= self.options.r_min * (1.0 - RADIUS_SLACK)
        return out

    def _smooth_junctions(self, a: End, pts: np.ndarray, b: End) -> bool:
        """Whether the strand, connector, strand sequence keeps r_min (less the ordering's slack) where they
        meet: the end headings are chords, so a strand that bends at its end could kink there."""
        path = np.vstack([np.array(a.inner[::-1]).reshape(-1, 2), pts, np.array(b.inner).reshape(-1, 2)])
        r = discrete_turning_radii(path)
        return not len(r) or float(np.min(r)) >= self.options.r_min * (1.0 - RADIUS_SLACK)

    def still_feasible(self, c: Connector) -> bool:
        """Whether ``c`` keeps clear of the connectors accepted so far."""
        if self.accepted_tree is None:
            return True
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c.points, axis=0), axis=1))])
        mid = self._interior(c.points, s, c.length)
        if len(mid) == 0:
            return True
        d, _ = self.accepted_tree.query(mid, k=1)
        return not (d < self.clearance).any()

    def accept(self, c: Connector) -> None:
        self.accepted.append(c.points)
        self.accepted_tree = cKDTree(np.vstack(self.accepted))
