"""The packer: candidate families placed one after another, keeping only free, inside, aligned road.

:class:`_Candidate` is one family to place, :class:`_Samples` the kept road samples, :class:`_TreeStack` the
KD-trees over them, :class:`_Packer` the placing (spans per offset, two rounds, growing earlier pieces), and
:func:`_span_mask` / :func:`_runs` the parameter-range helpers it keeps spans with. Units: mm and radians;
parameters are global root parameters u.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field as dc_field

import numpy as np
import shapely
from scipy.spatial import cKDTree

from cam.seeding.offsets import _Offsets, _combine
from cam.seeding.options import SeedOptions
from cam.seeding.roots import _bases, _rowdot, _rownorm
from geometry.bezier import Spline, curvature_from_derivatives
from geometry.families import Family


@dataclass
class _Candidate:
    family: Family
    order: list[int]
    source: str
    filter_field: bool = True
    links: list[tuple[int, str, int, bool]] = dc_field(default_factory=list)  # (my knot, other id, knot, rev)
    cos_limit: float | None = None  # alignment filter threshold (cos of angle); None: max_misalignment


@dataclass
class _Samples:
    """Kept road samples: xy (M, 2) mm and the offset each belongs to ("<family id> k=<k>")."""

    xy: np.ndarray
    owner: np.ndarray


def _tree(pts: np.ndarray) -> cKDTree:
    """KD-tree for nearest-distance queries (k = 1): sliding-midpoint splits and uncompacted
    nodes build in about 2/5 of the time of the default (median splits, compact nodes) and
    query a little faster; nearest distances do not depend on the tree's shape. (The packer's
    own tree, which also answers 16-nearest queries, keeps the shape it always had: which of
    two equally distant samples comes 16th depends on it.)"""
    return cKDTree(pts, balanced_tree=False, compact_nodes=False)


class _TreeStack:
    """KD-trees over a growing point set (mm), merged like a binary counter (a new tree
    absorbs every tree not larger than it), so adding points costs O(log n) rebuilds of their
    share instead of one rebuild of the whole set. A point is free of the set iff it is free
    of every tree: the same pair distances decide as with one tree of all points."""

    def __init__(self) -> None:
        self.trees: list[cKDTree] = []

    def add(self, pts: np.ndarray) -> None:
        while self.trees and self.trees[-1].n <= len(pts):
            pts = np.vstack([self.trees.pop().data, pts])
        self.trees.append(_tree(pts))

    def free(self, xy: np.ndarray, thr: float) -> np.ndarray:
        """(M,) True where a point has no set point closer than ``thr`` mm."""
        ok = np.ones(len(xy), dtype=bool)
        for tree in self.trees:
            if not ok.any():
                break
            dist, _ = tree.query(xy[ok], distance_upper_bound=thr)
            sub = ok.copy()
            sub[ok] = dist >= thr
            ok = sub
        return ok


class _Packer:
    """Places candidate families one after another, keeping only free, inside, aligned road."""

    def __init__(self, polygon, opts: SeedOptions, field):
        self.opts = opts
        self.field = field
        self.polygon = polygon
        self.inner = polygon.buffer(-opts.margin, join_style="mitre") if opts.margin > 0 else polygon
        shapely.prepare(self.inner)
        self.h = opts.w / 3
        self.pts = np.zeros((0, 2))
        self._owner_ids: dict[str, int] = {}  # offset ("<family id> k=<k>") -> small int
        self.owner_id = np.zeros(0, dtype=np.int64)  # offset of every sample, as those ints
        self.tree: cKDTree | None = None
        self.cos_mis = math.cos(opts.max_misalignment)
        self._grids: dict[str, tuple] = {}
        self._samples: dict[tuple[str, int], tuple] = {}
        self._means: dict[tuple[str, int], tuple] = {}  # (family id, k) -> _alignment_means
        self._blocked: dict[tuple[str, int], np.ndarray] = {}  # (family id, k) -> samples found blocked

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Distance (mm) from points to the nearest kept road centre line sample."""
        if self.tree is None:
            return np.full(len(xy), np.inf)
        d, _ = self.tree.query(xy)
        return d

    def _grid(self, root: Spline, dmax: float):
        """One parameter grid for all offsets of a family, about h apart on the farthest
        offset: segment s gets ceil((L_s + dmax·turn_s) / h) samples. Returns (u, seg, t)."""
        lengths = np.maximum(root.segment_lengths(), 1e-9)
        cp = root.control_points()
        legs = np.diff(cp, axis=1)
        ang = np.arctan2(legs[..., 1], legs[..., 0])
        turn = np.abs(np.mod(np.diff(ang, axis=1) + np.pi, 2 * np.pi) - np.pi).sum(axis=1)
        counts = np.maximum(2, np.ceil((lengths + dmax * turn) / self.h).astype(int))
        seg = np.repeat(np.arange(root.n_segments), counts)
        first = np.repeat(np.cumsum(counts) - counts, counts)
        t = (np.arange(counts.sum()) - first) / np.repeat(counts, counts)
        dt = 1.0 / np.repeat(counts, counts)
        if not root.closed:
            seg = np.append(seg, root.n_segments - 1)
            t = np.append(t, 1.0)
            dt = np.append(dt, 0.0)
        return seg + t, seg, t, dt

    def _wide_enough(self, ocp: np.ndarray, o1: np.ndarray, o2: np.ndarray, Bm: tuple,
                     closed: bool) -> np.ndarray:
        """Samples where the offset's radius of curvature is at least ``opts.span_radius`` at
        the sample and half way to both neighbours (so the whole stretch between two kept
        samples is checked, not only its ends); ``Bm``: the first and second derivative
        Bernstein bases at the half-way parameters (the family's, see :meth:`_family_grid`)."""
        r_req = self.opts.span_radius
        k_at = np.abs(curvature_from_derivatives(o1, o2))
        k_mid = np.abs(curvature_from_derivatives(np.einsum("mj,mjd->md", Bm[0], ocp),
                                                  np.einsum("mj,mjd->md", Bm[1], ocp)))
        with np.errstate(invalid="ignore"):
            ok_at = np.isfinite(k_at) & (k_at * r_req <= 1.0)
            ok_mid = np.isfinite(k_mid) & (k_mid * r_req <= 1.0)
        prev = np.roll(ok_mid, 1)
        if not closed:
            prev[0] = True
        return ok_at & ok_mid & prev

    def _family_grid(self, fam: Family, kmax: int) -> np.ndarray:
        """The sample parameters u of ``fam`` (see :meth:`_grid`), for offsets up to ``kmax``;
        cached per family, as a family is placed up to three times (two rounds, plug)."""
        hit = self._grids.get(fam.id)
        # Ids are not unique over a packer's life: the field fill names a candidate by the count of
        # families added so far, so a rejected candidate's id comes back on the next, different
        # family. Every cache below is keyed by id, so a family whose root differs from the cached
        # one's (shape or closedness) starts afresh; identical geometry keeps the caches.
        cps = fam.root.control_points()
        if hit is not None and (hit[-1][0] != fam.root.closed or not np.array_equal(hit[-1][1], cps)):
            hit = None
        if hit is None or hit[0] < kmax:
            u, seg, t, dt = self._grid(fam.root, kmax * self.opts.w)
            B = _bases(t)
            rcp = fam.root.control_points()[seg]
            r1 = np.einsum("mj,mjd->md", B[1], rcp)
            kappa = curvature_from_derivatives(r1, np.einsum("mj,mjd->md", B[2], rcp))
            tm = t + 0.5 * dt
            hit = (kmax, u, seg, t, dt, B, r1, kappa, _bases(tm)[1:], _Offsets(fam.root), (fam.root.closed, cps))
            self._grids[fam.id] = hit
            self._samples = {key: v for key, v in self._samples.items() if key[0] != fam.id}
            self._means = {key: v for key, v in self._means.items() if key[0] != fam.id}
            self._blocked = {key: v for key, v in self._blocked.items() if key[0] != fam.id}
        return hit[1]

    def _prepare(self, fam: Family, ks, means: bool) -> None:
        """Compute :meth:`_offset_samples` (and, with ``means``, the alignment means of
        :meth:`_aligned`) of every offset in ``ks`` not cached yet, all in one go: skeleton
        families are placed up to three times and the last pass tries every offset, so none is
        wasted. Every value is per sample, so each offset's arrays are what one call gives."""
        _kmax, _u, seg, _t, _dt, (B0, B1, B2), r1, kappa, Bm, offs, _root = self._grids[fam.id]
        todo = [int(k) for k in ks if (fam.id, int(k)) not in self._samples]
        if len(todo) > 1:
            ds = np.array([fam.distance(k) for k in todo])
            S = fam.root.n_segments
            # The offset at 0 is the root itself (control_points(0.0) adds no -0.0 to a knot).
            cps = offs.control_points_at(np.where(ds == 0, 1.0, ds), np.arange(S))
            for i in np.flatnonzero(ds == 0):
                cps[i] = offs.control_points(0.0)
            K, M = len(todo), len(seg)
            # Control point columns (K, M) per sample; the bases' columns broadcast over the
            # offsets: einsum's arithmetic per point, on contiguous arrays.
            gx = [np.ascontiguousarray(cps[:, :, j, 0])[:, seg] for j in range(4)]
            gy = [np.ascontiguousarray(cps[:, :, j, 1])[:, seg] for j in range(4)]

            def evaluate(B):
                b = tuple(B[:, j] for j in range(4))
                return np.stack([_combine(b, gx), _combine(b, gy)], axis=-1)

            xy, o1 = evaluate(B0), evaluate(B1)
            keep = shapely.contains_xy(self.inner, xy[..., 0], xy[..., 1])
            dk = ds[:, None]
            unfolded = ~(dk * kappa >= 0.95) & (_rowdot(r1, o1) > 0)
            keep = np.where(dk != 0, keep & unfolded, keep)
            if self.opts.span_radius > 0:
                o2 = evaluate(B2).reshape(K * M, 2)
                mids = (evaluate(Bm[0]).reshape(K * M, 2), evaluate(Bm[1]).reshape(K * M, 2))
                keep &= self._wide_enough_rows(o1.reshape(K * M, 2), o2, mids, K, fam.closed)
            for i, k in enumerate(todo):
                self._samples[(fam.id, k)] = (xy[i], o1[i], keep[i])
        if means and self.field is not None:
            todo = [int(k) for k in ks if (fam.id, int(k)) not in self._means and (fam.id, int(k)) in self._samples]
            if len(todo) > 1:
                got = self._alignment_means_rows([self._samples[(fam.id, k)][1] for k in todo],
                                                 [self._samples[(fam.id, k)][0] for k in todo], fam.closed)
                for k, hit in zip(todo, got):
                    self._means[(fam.id, k)] = hit

    def _wide_enough_rows(self, o1: np.ndarray, o2: np.ndarray, mids: tuple, K: int, closed: bool) -> np.ndarray:
        """:meth:`_wide_enough` of K offsets at once: derivatives (K·M, 2) at the samples and
        half way (``mids``); returns (K, M)."""
        r_req = self.opts.span_radius
        k_at = np.abs(curvature_from_derivatives(o1, o2)).reshape(K, -1)
        k_mid = np.abs(curvature_from_derivatives(*mids)).reshape(K, -1)
        with np.errstate(invalid="ignore"):
            ok_at = np.isfinite(k_at) & (k_at * r_req <= 1.0)
            ok_mid = np.isfinite(k_mid) & (k_mid * r_req <= 1.0)
        prev = np.roll(ok_mid, 1, axis=1)
        if not closed:
            prev[:, 0] = True
        return ok_at & ok_mid & prev

    def _offset_samples(self, fam: Family, k: int):
        """(xy, tangent, ok) of offset k on the family's grid: positions and derivatives (mm)
        and where the road may go whatever else is kept (inside the slice, not folded, radius
        at least ``opts.span_radius``); cached per (family, k)."""
        hit = self._samples.get((fam.id, k))
        if hit is not None:
            return hit
        _kmax, _u, seg, _t, _dt, (B0, B1, B2), r1, kappa, Bm, offs, _root = self._grids[fam.id]
        d = fam.distance(k)
        ocp = offs.control_points(d)[seg]
        xy = np.einsum("mj,mjd->md", B0, ocp)
        o1 = np.einsum("mj,mjd->md", B1, ocp)
        keep = shapely.contains_xy(self.inner, xy[:, 0], xy[:, 1])
        if d != 0:
            keep &= ~(d * kappa >= 0.95) & (_rowdot(r1, o1) > 0)
        if self.opts.span_radius > 0 and keep.any():
            keep &= self._wide_enough(ocp, o1, np.einsum("mj,mjd->md", B2, ocp), Bm, fam.closed)
        self._samples[(fam.id, k)] = (xy, o1, keep)
        return xy, o1, keep

    def place(self, cand: _Candidate, give_up: int = 2, min_length: float | None = None,
              prior: dict | None = None):
        """Try every offset of the candidate; returns (spans {k: [(u0, u1, full)]}, kept length mm,
        new kept samples).

        min_length: shortest piece kept, mm (default ``opts.piece_min``).
        prior: spans of this family committed by an earlier call ({k: [(u0, u1, full)]}); they
            are kept as they are, may grow into free room at their ends, and are included in the
            returned spans (the length and samples returned count only the new road)."""
        fam = cand.family
        root = fam.root
        w = self.opts.w
        thr = (1.0 - self.opts.overlap_tolerance) * w
        piece_min = self.opts.piece_min if min_length is None else float(min_length)
        spans: dict[int, list[tuple[float, float, bool]]] = {}
        kept_pts: list[np.ndarray] = []
        kept_own: list[np.ndarray] = []
        # Samples of the offsets kept so far in this call are obstacles too. Those committed
        # before (prior pieces) are in the packer's tree already and block there, so only the
        # fresh ones go into fam_trees; the committed ones are checked again only where the
        # packer's verdict came from 16 nearest samples all of the growing offset's own.
        fam_trees = _TreeStack()
        fam_old: list[np.ndarray] = []
        old_tree: cKDTree | None = None
        total = 0.0
        misses = {1: 0, -1: 0}
        u = self._family_grid(fam, max(abs(k) for k in cand.order))
        if cand.source != "field":  # a field family is placed once and may give up early
            self._prepare(fam, cand.order, means=cand.filter_field)
        for k in cand.order:
            side = 1 if k >= 0 else -1
            if k != 0 and misses[side] >= give_up:
                continue
            key = f"{fam.id} k={k}"
            grow = bool(prior and prior.get(k))  # own committed pieces are no obstacle to their growing
            xy, o1, keep = self._offset_samples(fam, k)
            old = _span_mask(u, prior.get(k, []), root.n_segments, fam.closed) if prior else None
            # Every test is per sample, so the cheap alignment one goes first and the KD-tree
            # queries see only the samples still in; samples of the pieces committed before
            # are kept whatever the tests say, so they are not tested.
            keep = keep.copy() if old is None else keep & ~old
            if self.field is not None and cand.filter_field and keep.any():
                keep &= self._aligned(o1, xy, fam.closed, cand.cos_limit, cache=(fam.id, k))
            if self.tree is not None and keep.any():
                if grow:
                    sub = keep.copy()
                    free, unsure = self._free_growing(xy[keep], thr, key)
                    if unsure.any() and fam_old:
                        if old_tree is None or old_tree.n != sum(len(p) for p in fam_old):
                            old_tree = _tree(np.vstack(fam_old))
                        rows = np.flatnonzero(unsure)
                        free[rows] = old_tree.query(xy[keep][rows], distance_upper_bound=thr)[0] >= thr
                    sub[keep] = free
                    keep = sub
                else:
                    keep = self._free_cached(fam.id, k, xy, keep, thr)
            if fam_trees.trees and keep.any():
                sub = keep.copy()
                sub[keep] = fam_trees.free(xy[keep], thr)
                keep = sub
            if old is not None:
                keep |= old
            pieces = _runs(keep, fam.closed)
            step = _rownorm(np.diff(np.vstack([xy, xy[:1]]) if fam.closed else xy, axis=0))
            good = []
            for a, b, full in pieces:
                idx = np.arange(a, b + 1 + (len(u) if b < a else 0)) % len(u)
                length = float(step[idx[:-1]].sum()) if not full else float(step.sum())
                if length >= piece_min or (old is not None and old[idx].any()):
                    good.append((a, b, full, length, idx))
            if not good:
                if k != 0:
                    misses[side] += 1
                continue
            misses[side] = 0
            S = root.n_segments
            spans[k] = []
            new_pts, old_pts = [], []
            for a, b, full, length, idx in good:
                if full:
                    spans[k].append((0.0, float(S), True))
                else:
                    u0, u1 = float(u[a]), float(u[b])
                    if fam.closed and u1 <= u0:
                        u1 += S
                    spans[k].append((u0, u1, False))
                fresh = idx if old is None else idx[~old[idx]]
                total += length if old is None else length * len(fresh) / max(len(idx), 1)
                if len(fresh):
                    new_pts.append(xy[fresh])
                if old is not None and len(fresh) < len(idx):
                    old_pts.append(xy[idx[old[idx]]])
                kept_pts.append(xy[fresh])
                kept_own.append(np.full(len(fresh), key, dtype=object))
            if new_pts:
                fam_trees.add(np.vstack(new_pts))
            fam_old += old_pts
        if not kept_pts:
            return spans, total, _Samples(np.zeros((0, 2)), np.zeros(0, dtype=object))
        return spans, total, _Samples(np.vstack(kept_pts), np.concatenate(kept_own))

    def _free_cached(self, fid: str, k: int, xy: np.ndarray, keep: np.ndarray, thr: float) -> np.ndarray:
        """``keep`` less the samples of offset k of family ``fid`` within ``thr`` mm of a committed
        sample. Committed samples are never removed, so a sample found blocked stays blocked:
        those are remembered per offset and not queried again (plain distance queries only; a
        growing offset's own samples are skipped by :meth:`_free`, which is not monotone)."""
        blocked = self._blocked.get((fid, k))
        if blocked is not None:
            keep = keep & ~blocked
            if not keep.any():
                return keep
        sub = keep.copy()
        sub[keep] = self._free(xy[keep], thr)
        now = keep & ~sub
        self._blocked[(fid, k)] = now if blocked is None else (now | blocked)
        return sub

    def _aligned(self, tv: np.ndarray, xy: np.ndarray, closed: bool, cos_limit: float | None = None,
                 cache: tuple[str, int] | None = None) -> np.ndarray:
        """Samples where the road runs within max_misalignment of the field, judged on the mean
        |t·v| over ±2 w of road (TOO fields are noisy cell by cell; a road is not broken for
        one stray cell; a misaligned patch shorter than about w never opens a gap). Misaligned
        stretches shorter than ``misaligned_keep`` w are kept too.

        cache: (family id, k) when ``tv``, ``xy`` are that offset's :meth:`_offset_samples`: the
        windowed means (which do not depend on ``cos_limit``) are then kept with them, as a family
        is placed up to three times."""
        hit = self._means.get(cache) if cache is not None else None
        if hit is None:
            hit = self._alignment_means(tv, xy, closed)
            if cache is not None:
                self._means[cache] = hit
        mean, s = hit
        n = len(xy)
        w = self.opts.w
        ok3 = mean >= (self.cos_mis if cos_limit is None else cos_limit)
        if self.opts.misaligned_keep <= 0:
            # No stretch is shorter than 0 w (arc lengths never decrease): nothing to keep.
            return ok3[n:2 * n].copy() if closed else ok3
        if closed:
            ok = ok3[n:2 * n].copy()
            s_loc = s[n:2 * n + 1] - s[n]
        else:
            ok = ok3
            s_loc = s
        for a0, b0, full in _runs(~ok, closed):
            if full:
                continue
            idx = np.arange(a0, b0 + 1 + (n if b0 < a0 else 0))
            seg_len = s_loc[np.minimum(idx[-1] + 1, len(s_loc) - 1)] - s_loc[idx[0]] if b0 >= a0 else \
                (s_loc[-1] - s_loc[a0]) + s_loc[min(b0 + 1, len(s_loc) - 1)]
            if seg_len < self.opts.misaligned_keep * w:
                ok[idx % n] = True
        return ok

    def _alignment_means_rows(self, tvs: list, xys: list, closed: bool) -> list:
        """:meth:`_alignment_means` of several offsets of one family (same sample count): the
        field is looked up once for all of them."""
        K, M = len(xys), len(xys[0])
        tv = np.concatenate(tvs)
        xy = np.concatenate(xys)
        tv = tv / np.maximum(_rownorm(tv)[:, None], 1e-12)
        a_all = np.abs(_rowdot(tv, self.field.direction(xy))).reshape(K, M)
        return [self._windowed_means(a_all[i], xys[i], closed) for i in range(K)]

    def _windowed_means(self, a: np.ndarray, xy: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
        """The ±2 w windowed means of the alignments ``a`` (|t·v| per sample) along the road
        ``xy`` (mm), and its arc length; see :meth:`_alignment_means`."""
        w = self.opts.w
        if closed:  # unroll one period on each side
            xy3 = np.vstack([xy, xy, xy])
            a3 = np.concatenate((a, a, a))
        else:
            xy3, a3 = xy, a
        step = _rownorm(np.diff(xy3, axis=0))
        s = np.concatenate(([0.0], np.cumsum(step)))
        ds = _gradient(s)
        c = np.concatenate(([0.0], np.cumsum(a3 * ds)))
        cw = np.concatenate(([0.0], np.cumsum(ds)))
        lo = np.searchsorted(s, s - 2 * w, side="left")
        hi = np.searchsorted(s, s + 2 * w, side="right")
        mean = (c[hi] - c[lo]) / np.maximum(cw[hi] - cw[lo], 1e-12)
        return mean, s

    def _alignment_means(self, tv: np.ndarray, xy: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
        """(mean |t·v| over ±2 w of road at every sample, arc length s) for :meth:`_aligned`;
        a closed road is unrolled over three periods."""
        tv = tv / np.maximum(_rownorm(tv)[:, None], 1e-12)
        a = np.abs(_rowdot(tv, self.field.direction(xy)))
        return self._windowed_means(a, xy, closed)

    def _free(self, xy: np.ndarray, thr: float, skip: str | None = None) -> np.ndarray:
        """Samples at least ``thr`` mm from every committed road sample, ignoring those of offset
        ``skip`` ("<family id> k=<k>"): a road sampled h = w/3 apart has a few own samples within
        thr of each point, so the nearest 16 within thr decide."""
        if skip is None:
            d, _ = self.tree.query(xy, distance_upper_bound=thr)
            return d >= thr
        # Points with no sample within thr are free whatever the owners, and points whose
        # nearest sample is another road's are not (the nearest is among the 16 nearest); only
        # the others need their 16 nearest (a point's neighbours do not depend on the other
        # query points).
        return self._free_growing(xy, thr, skip)[0]

    def _free_growing(self, xy: np.ndarray, thr: float, skip: str) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_free` ignoring offset ``skip``'s own samples, and where that verdict is free
        only because the 16 nearest samples were all within thr and all ``skip``'s own (a
        sample farther in may be another road's): (free, such rows)."""
        # Points with no sample within thr are free whatever the owners, and points whose
        # nearest sample is another road's are not (the nearest is among the 16 nearest); only
        # the others need their 16 nearest (a point's neighbours do not depend on the other
        # query points).
        d1, i1 = self.tree.query(xy, distance_upper_bound=thr)
        out = d1 >= thr
        unsure = np.zeros(len(xy), dtype=bool)
        own = self._owner_ids.get(skip, -1)
        busy = np.flatnonzero(~out)
        busy = busy[self.owner_id[i1[busy]] == own]
        if len(busy):
            d, i = self.tree.query(xy[busy], k=16, distance_upper_bound=thr)
            near = np.isfinite(d)
            other = self.owner_id[np.minimum(i, len(self.owner_id) - 1)] != own
            out[busy] = ~np.any(near & other, axis=1)
            unsure[busy] = out[busy] & near[:, -1]
        return out, unsure

    def commit(self, pts: "_Samples") -> None:
        """Add kept road samples (from :meth:`place`) to the obstacles of later placements."""
        if len(pts.xy):
            self.pts = np.vstack([self.pts, pts.xy])
            keys, inv = np.unique(pts.owner, return_inverse=True)
            ids = np.array([self._owner_ids.setdefault(o, len(self._owner_ids)) for o in keys], dtype=np.int64)
            self.owner_id = np.concatenate((self.owner_id, ids[inv.ravel()]))
            # Sliding-midpoint splits build in about 2/3 of the time of median splits and
            # answer the same nearest-neighbour distances.
            self.tree = cKDTree(self.pts, balanced_tree=False)


def _gradient(s: np.ndarray) -> np.ndarray:
    """``np.gradient(s)`` of a 1-D array (unit spacing, first-order ends), bit for bit; ones(1)
    for a single sample."""
    if len(s) < 2:
        return np.ones(1)
    out = np.empty(len(s))
    out[1:-1] = (s[2:] - s[:-2]) / 2.0
    out[0] = s[1] - s[0]
    out[-1] = s[-1] - s[-2]
    return out


def _span_mask(u: np.ndarray, spans, S: int, closed: bool) -> np.ndarray | None:
    """Samples (global root parameters ``u``) inside the parameter ranges ``spans`` (u0, u1,
    full) of one offset; a closed range may run past S and wraps. None when there are none."""
    if not spans:
        return None
    m = np.zeros(len(u), dtype=bool)
    eps = 1e-9
    for u0, u1, full in spans:
        if full:
            m[:] = True
            continue
        m |= (u >= u0 - eps) & (u <= u1 + eps)
        if closed and u1 > S:
            m |= u <= u1 - S + eps
    return m


def _runs(keep: np.ndarray, closed: bool) -> list[tuple[int, int, bool]]:
    """Maximal runs of True samples as (first, last, whole_loop); closed runs may wrap."""
    n = len(keep)
    if n == 0 or not keep.any():
        return []
    if keep.all():
        return [(0, n - 1, closed)]
    k = np.zeros(n + 2, dtype=np.int8)
    k[1:-1] = keep
    edges = np.diff(k)
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    runs = [(int(a), int(b), False) for a, b in zip(starts, ends)]
    if closed and len(runs) > 1 and keep[0] and keep[-1]:
        first = runs.pop(0)
        last = runs.pop(-1)
        runs.append((last[0], first[1], False))
    return runs
