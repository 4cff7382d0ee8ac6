"""Realising a walk: its steps (roads, U-turns, lane blends, bridges, joins, links) as sampled strands.

:class:`_Realiser` turns each strand of steps into a :class:`~cam.strands.Strand` polyline (chord error
≤ ``chord_tol``) and a :class:`~cam.ordering.reports.TurnInfo` per connection. A lane change is a
cosine blend from one offset to the next over the road that follows it in the walk
(:meth:`_Realiser.lane_cover`), so its road depends on the walk. Units: mm.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from cam.ordering.connectors import _lane_length, _staggered_uturn
from cam.ordering.options import _EPS, OrderingOptions
from cam.ordering.reports import TurnInfo
from cam.ordering.sampling import _measure_sampled_turns, sample_adaptive
from cam.ordering.walk import _Ctx, _Walk
from cam.strands import Strand
from geometry.bezier import eval_at


def _outside(points: np.ndarray, boundary) -> float | None:
    if boundary is None or not len(points):
        return None
    pts = shapely.points(points)
    d = shapely.distance(pts, boundary)
    inside = shapely.covers(boundary, pts)
    return float(np.max(np.where(inside, 0.0, d)))


class _Realiser:
    def __init__(self, ctx: _Ctx, opts: OrderingOptions):
        self.ctx, self.opts = ctx, opts
        self.r_min = ctx.G.graph["r_min"] if ctx.G.graph["r_min"] is not None else opts.r_min
        self.loop = ctx.G.graph["turn_policy"] in ("loop", "auto", None) and opts.r_min is not None
        self._kappa: dict = {}
        self._seglen: dict = {}
        self._curves: dict = {}
        self._segs: dict = {}
        self._at: dict = {}   # (road, forwards, offset, parameter bytes) -> points (see _road_at)
        self._arc: dict = {}  # (road, forwards[, parameter bytes]) -> arc lengths (see _blend_arc)

    def kappa(self, key) -> float:
        if key not in self._kappa:
            k = np.abs(self.ctx.offsets[key].segment_curvatures(16))
            self._kappa[key] = float(np.nanmax(k)) if k.size else 0.0
        return self._kappa[key]

    def seglen(self, key) -> np.ndarray:
        if key not in self._seglen:
            self._seglen[key] = self.ctx.offsets[key].segment_lengths()
        return self._seglen[key]

    def curve(self, key):
        """Position function u -> (n, 2) mm of offset ``key`` with its control points cached."""
        if key not in self._curves:
            sp = self.ctx.offsets[key]
            cp = sp.control_points()

            def f(u, sp=sp, cp=cp):
                seg, t = sp._split_param(np.asarray(u, float).ravel())
                return eval_at(cp, seg, t)

            self._curves[key] = f
        return self._curves[key]

    def _road_at(self, e, fwd: bool, t: np.ndarray, k=None) -> np.ndarray:
        """Points (n, 2) mm of offset ``k`` (default: road ``e``'s own) at road ``e``'s local parameters
        ``t`` (n,) in [0, 1], walked forwards or backwards; memoised by ``t``'s bytes, read-only.

        The audit realises every lane as a blend over the roads it covers, and :func:`sample_adaptive`
        starts every one of them at the same parameters, so the same evaluations come back again and
        again; memoised, they are the very floats the evaluation gives (same array in, same array out)."""
        fi, k_own, _s, _ja, _jb, ua, ub = self.ctx.road[e][:7]
        k = k_own if k is None else k
        memo = (e, fwd, k, t.tobytes())
        pts = self._at.get(memo)
        if pts is None:
            du = ub - ua
            pts = self.curve((fi, k))(ua + du * t if fwd else ub - du * t)
            pts.setflags(write=False)
            self._at[memo] = pts
        return pts

    def _road_arc(self, e, fwd: bool) -> tuple[np.ndarray, np.ndarray]:
        """(65 evenly spaced local parameters, arc length (mm) along road ``e`` walked ``fwd`` or not at
        each): the lane blend's measure of how far along the road it is; cached."""
        base = self._arc.get((e, fwd))
        if base is None:
            tt = np.linspace(0.0, 1.0, 65)
            q = self._road_at(e, fwd, tt)
            base = self._arc[(e, fwd)] = (tt, np.r_[0.0, np.cumsum(np.hypot(*np.diff(q, axis=0).T))])
        return base

    def _blend_arc(self, e, fwd: bool, t: np.ndarray) -> np.ndarray:
        """:meth:`_road_arc` interpolated at local parameters ``t`` (n,), mm; memoised like
        :meth:`_road_at`."""
        memo = (e, fwd, t.tobytes())
        s = self._arc.get(memo)
        if s is None:
            s = np.interp(t, *self._road_arc(e, fwd))
            s.setflags(write=False)
            self._arc[memo] = s
        return s

    def segment(self, e, frm, blend=None):
        """Points of road ``e`` walked from node ``frm`` (first point included)."""
        fwd = frm == self.ctx.road[e][3]
        tol = self.opts.chord_tol
        if blend is None:
            key = (e, fwd)
            if key not in self._segs:
                pts, _ = sample_adaptive(lambda t: self._road_at(e, fwd, t), 0.0, 1.0, tol)
                self._segs[key] = pts
            return self._segs[key]
        k_src = blend["from"]
        s0, L = blend["done"], blend["length"]

        def f(t):
            t = np.asarray(t, float)
            sig = np.clip((s0 + self._blend_arc(e, fwd, t)) / L, 0.0, 1.0)
            sig = 0.5 * (1.0 - np.cos(math.pi * sig))
            a, b = self._road_at(e, fwd, t, k_src), self._road_at(e, fwd, t)
            return a + sig[:, None] * (b - a)

        pts, _ = sample_adaptive(f, 0.0, 1.0, tol)
        blend["done"] += float(self._road_arc(e, fwd)[1][-1])
        return pts

    def strand(self, start, steps, index, measure: bool = True):
        """Strand ``index`` of a walk: (Strand, its TurnInfo list); ``measure=False`` leaves the turns
        unmeasured (sampled connections' radii inf, every ``outside`` None), for callers that judge the
        points themselves and drop the turns (the audit's trial strands)."""
        ctx = self.ctx
        chunks = [ctx.pos[start][None, :]]
        n_pts = 1
        conns: list[int] = []
        turns: list[TurnInfo] = []
        blend = None
        fams = self.ctx.fs.families
        used: list = []
        # (turn, first, last raw point index) of sampled connections, measured once the strand is whole
        sampled: list[tuple[TurnInfo, int, int]] = []
        boundary = self.opts.boundary if measure else None  # None: _outside gives None at no cost
        for si, st in enumerate(steps):
            if st[0] == "road":
                _, e, frm, to = st
                fi, k = ctx.road[e][:2]
                if (fi, k) not in used:
                    used.append((fi, k))
                b = blend if (blend is not None and blend["family"] == fi and blend["to"] == k) else None
                pts = self.segment(e, frm, b)
                if b is not None:
                    b["points"].append(pts)
                    if b["done"] >= b["length"] - 1e-9:
                        self._finish_lane(b, turns, sampled, boundary)
                        blend = None
                elif blend is not None:
                    self._finish_lane(blend, turns, sampled, boundary)
                    blend = None
                chunks.append(pts[1:])
                n_pts += len(pts) - 1
                continue
            _, frm, to, d = st
            conns.append(n_pts - 1)
            fi = d["family"]
            k_from, k_to = d["offsets"] if self._on(frm, fi, d["offsets"][0]) else d["offsets"][::-1]
            if "ends" in d:
                k_from, k_to = d["ends"][ctx.nodes[frm]], d["ends"][ctx.nodes[to]]
            if "bridge" in d:
                br = d["bridge"]
                fwd = ctx.nodes[frm] == br["from"]
                if "points" in br:
                    pts = br["points"] if fwd else br["points"][::-1]
                    pts = pts[1:].copy()
                else:
                    ua, ub = (br["ua"], br["ub"]) if fwd else (br["ub"], br["ua"])
                    S = fams[br["family"]].root.n_segments
                    f = self.curve((br["family"], br["offset"]))
                    if fams[br["family"]].closed:
                        f = (lambda u, g=f, S=S: g(np.mod(u, S)))
                    pts, _ = sample_adaptive(f, ua, ub, self.opts.chord_tol)
                    pts = pts[1:]
                pts[-1] = ctx.pos[to]
                turns.append(TurnInfo(d["turn"], fams[fi].id, (k_from, k_to), math.inf,
                                      0.0, _outside(pts, boundary), index, n_pts - 1))
                sampled.append((turns[-1], n_pts - 1, n_pts - 1 + len(pts)))
                chunks.append(pts)
                n_pts += len(pts)
            elif d["turn"] == "uturn":
                prev = np.vstack(chunks[-2:]) if len(chunks) > 1 else chunks[-1]
                e0 = prev[-1]
                v = self._arrival(steps, si)
                pts, kind, rad = _staggered_uturn(e0, ctx.pos[to], v, self.r_min, self.loop, self.opts.chord_tol)
                reach = float(np.max((pts - e0) @ v))
                turns.append(TurnInfo(kind, fams[fi].id, (k_from, k_to), rad, max(reach, 0.0),
                                      _outside(pts, boundary), index, n_pts - 1))
                chunks.append(pts)
                n_pts += len(pts)
            else:
                L = self.lane_cover(steps, si, fi, k_from, k_to)[1]
                blend = {"family": fi, "from": k_from, "to": k_to, "length": max(L, 1e-6), "done": 0.0,
                         "points": [], "start": n_pts - 1, "strand": index, "fid": fams[fi].id}
        if blend is not None:
            self._finish_lane(blend, turns, sampled, boundary)
        pts = np.vstack(chunks)
        keep = np.concatenate(([True], np.hypot(*np.diff(pts, axis=0).T) > 1e-9))
        # connection indices refer to kept points
        remap = np.cumsum(keep) - 1
        pts = pts[keep]
        conns = [int(remap[c]) for c in conns]
        for t in turns:
            t.point = int(remap[min(t.point, len(remap) - 1)])
        if sampled and measure:
            _measure_sampled_turns(pts, [(t, int(remap[min(a, len(remap) - 1)]), int(remap[min(b, len(remap) - 1)]))
                                         for t, a, b in sampled])
        closed = (not conns and len(used) == 1 and len(pts) > 2 and steps[-1][3] == start
                  and ctx.offsets[used[0]].closed
                  and len(steps) == ctx.offsets[used[0]].n_segments)
        if closed:
            pts = pts[:-1]
        src = "; ".join(f"{fams[fi].id} k={k}" for fi, k in used)
        return Strand(pts, kind=self.opts.kind, closed=bool(closed), connections=conns, source=src), turns

    def _on(self, j, fi, k) -> bool:
        return any(m[0] == fi and m[1] == k for m in self.ctx.G.nodes[self.ctx.nodes[j]]["members"])

    def _arrival(self, steps, si) -> np.ndarray:
        """Unit arrival direction of the road step before step ``si``."""
        _, e, frm, to = steps[si - 1]
        for e2, other, leave, arrive in self.ctx.node_roads[frm]:
            if e2 == e:
                return arrive / max(float(np.hypot(*arrive)), _EPS)
        raise AssertionError("road step not found")

    def lane_cover(self, steps, si, fi, k_from, k_to) -> tuple[tuple, float]:
        """The lane change at step ``si`` of ``steps`` (family ``fi``, offset k_from -> k_to) as
        :meth:`strand` builds it: (the road edges its blend covers, the blend's length, mm). The blend is
        :func:`_lane_length` long, cut to the run of road on k_to that follows; where that length does not
        exist (the offsets bend tighter than r_min somewhere) it spans the whole run. The blend, hence
        its damage, depends on these two alone, so the audit's price of a lane holds for a walk whose
        cover is the one audited (:func:`_spent`)."""
        key_to = (fi, k_to)
        kap = max(self.kappa(key_to), self.kappa((fi, k_from)))
        need = _lane_length(steps[si][3]["span"], self.r_min, kap)
        avail, cover = 0.0, []  # the run's length, and the roads the blend reaches into
        for st in steps[si + 1:]:
            if st[0] != "road" or self.ctx.road[st[1]][:2] != key_to:
                break
            if need is None or avail < need:  # road past the blend's end is printed plainly
                cover.append(st[1])
            avail += float(self.ctx.road[st[1]][7])
        return tuple(cover), (avail if need is None else min(need, avail))

    def _finish_lane(self, b, turns, sampled, boundary):
        pts = np.vstack(b["points"]) if b["points"] and boundary is not None else np.zeros((0, 2))
        turns.append(TurnInfo("lane", b["fid"], (b["from"], b["to"]), math.inf,
                              0.0, _outside(pts, boundary), b["strand"], b["start"]))
        sampled.append((turns[-1], b["start"], b["start"] + sum(max(len(p) - 1, 0) for p in b["points"])))

    def run(self, walk: _Walk):
        strands, turns = [], []
        for i, (start, steps) in enumerate(walk.strands):
            s, t = self.strand(start, steps, i)
            strands.append(s)
            turns.extend(t)
        return strands, turns
