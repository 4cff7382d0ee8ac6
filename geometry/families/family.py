""":class:`Family`: a root spline and its signed offsets ``k`` at ``k * spacing`` mm, with kept spans.

:data:`DEFAULT_TOL_FRACTION` is the default offset tolerance as a fraction of the spacing w
(:meth:`Family.offset`, reported by :class:`OffsetReport`); :func:`split_segments` splits root segments.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from geometry.bezier import Spline
from geometry.families.offsets import offset_spline


DEFAULT_TOL_FRACTION = 0.02  # offset tolerance as a fraction of the spacing w


@dataclass
class OffsetReport:
    """How well offset ``index`` of a family realises its distance (mm).

    Attributes:
        index: signed offset index k.
        distance: signed offset distance k·w, mm (positive to the left).
        segment_error: (S,) largest |distance to the root − |k·w|| over samples of
            each offset segment, mm (nan on flipped segments).
        flipped: (S,) bool, segments where the offset distance exceeds the local
            radius of curvature on the offset side (d·κ ≥ 1) or the offset
            reverses direction: drawing them would make a loop or cusp.
        self_intersecting: the offset polyline (flipped segments removed) crosses itself.
    """

    index: int
    distance: float
    segment_error: np.ndarray
    flipped: np.ndarray
    self_intersecting: bool

    @property
    def max_error(self) -> float:
        """Largest offset-distance error over the unflipped segments, mm (0 if none)."""
        e = self.segment_error[~self.flipped]
        return float(e.max()) if e.size else 0.0

    @property
    def valid(self) -> bool:
        return not self.flipped.any() and not self.self_intersecting


def _foot_parameters(root: Spline, q: np.ndarray, u0: np.ndarray, iters: int = 12) -> np.ndarray:
    """Newton on (r(u) - q)·r'(u) = 0 from u0: the local closest root parameter to each q."""
    u = np.asarray(u0, dtype=float).copy()
    S = root.n_segments
    for _ in range(iters):
        r = root.evaluate(u)
        d1 = root.evaluate(u, 1)
        d2 = root.evaluate(u, 2)
        diff = r - q
        f = np.sum(diff * d1, axis=1)
        fp = np.sum(d1 * d1, axis=1) + np.sum(diff * d2, axis=1)
        # Beyond the centre of curvature f' can vanish; fall back to a
        # Gauss–Newton step, and cap steps so we stay near the start segment.
        fp = np.where(fp > 0.1 * np.sum(d1 * d1, axis=1), fp, np.sum(d1 * d1, axis=1) + 1e-300)
        step = np.clip(f / fp, -0.25, 0.25)
        u = u - step
        u = np.mod(u, S) if root.closed else np.clip(u, 0.0, S)
    return u


@dataclass
class Family:
    """A root spline and its offsets at spacing ``w`` (paper §2.2). Units: mm, radians.

    Attributes:
        root: the 0-offset spline; its knots, angles and magnitudes are the
            family's only degrees of freedom.
        spacing: road spacing w between adjacent offsets, mm (> 0).
        offsets: sorted signed offset indices; k sits k·w to the left of the
            root's travel direction (negative: to the right). 0 is the root
            itself and is only printed when listed.
        id: stable name, unique within a :class:`FamilySet`.
        tags: free-form labels (e.g. ``{"layer": 3, "configuration": "A"}``);
            JSON-serialisable values only.
    """

    root: Spline
    spacing: float
    offsets: tuple[int, ...] = (0,)
    id: str = "f0"
    tags: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.spacing = float(self.spacing)
        if not self.spacing > 0:
            raise ValueError(f"spacing must be > 0 mm, got {self.spacing}")
        self.offsets = tuple(sorted({int(k) for k in self.offsets}))
        if not self.offsets:
            raise ValueError("a family needs at least one offset")
        self.id = str(self.id)
        self.tags = dict(self.tags)

    # ------------------------------------------------------------ construction
    @classmethod
    def open_family(cls, root: Spline, spacing: float, n_left: int = 0, n_right: int = 0, *,
                    include_root: bool = True, id: str = "f0", tags: dict | None = None) -> "Family":
        """Offsets 1..n_left to the left and 1..n_right to the right of an open root (mm)."""
        ks = list(range(-int(n_right), int(n_left) + 1))
        if not include_root:
            ks.remove(0)
        return cls(root, spacing, tuple(ks), id, tags or {})

    @classmethod
    def closed_family(cls, root: Spline, spacing: float, n_inward: int = 0, n_outward: int = 0, *,
                      include_root: bool = True, id: str = "f0", tags: dict | None = None) -> "Family":
        """Offsets of a closed root ``n_inward`` rings inside and ``n_outward`` outside (mm).

        Works for either orientation of the root: inward is to the left of a
        counter-clockwise root and to the right of a clockwise one.
        """
        if not root.closed:
            raise ValueError("closed_family needs a closed root spline")
        sgn = 1 if root.signed_area() > 0 else -1
        ks = [sgn * k for k in range(1, int(n_inward) + 1)] + [-sgn * k for k in range(1, int(n_outward) + 1)]
        if include_root:
            ks.append(0)
        return cls(root, spacing, tuple(ks), id, tags or {})

    @property
    def closed(self) -> bool:
        return self.root.closed

    @property
    def inward_sign(self) -> int:
        """+1 if positive offset indices point inside a closed family, else -1."""
        if not self.closed:
            raise ValueError("inward/outward only applies to closed families")
        return 1 if self.root.signed_area() > 0 else -1

    def copy(self) -> "Family":
        return Family(self.root.copy(), self.spacing, self.offsets, self.id, dict(self.tags))

    def with_root(self, root: Spline) -> "Family":
        return Family(root, self.spacing, self.offsets, self.id, dict(self.tags))

    def distance(self, k: int) -> float:
        """Signed distance of offset ``k`` from the root, mm (positive to the left)."""
        return int(k) * self.spacing

    def offset(self, k: int) -> Spline:
        """Offset ``k`` as a Spline (untrimmed; its ``knots`` are the offset's knot points)."""
        return offset_spline(self.root, self.distance(k))

    def offset_splines(self) -> dict[int, Spline]:
        """All listed offsets, keyed by signed index, in ascending order."""
        return {k: self.offset(k) for k in self.offsets}

    # ------------------------------------------------------------- reporting
    def offset_report(self, k: int, n_per_segment: int = 16) -> OffsetReport:
        """Sample offset ``k`` against the true offset distance; see :class:`OffsetReport`."""
        d = self.distance(k)
        S = self.root.n_segments
        if d == 0.0:
            return OffsetReport(int(k), 0.0, np.zeros(S), np.zeros(S, bool), False)
        off = self.offset(k)
        t = np.linspace(0.0, 1.0, n_per_segment)
        u = (np.arange(S)[:, None] + t[None, :]).ravel()
        # Keep t=1 in its own segment rather than wrapping to the next.
        u = np.minimum(u, np.repeat(np.arange(S) + 1.0 - 1e-12, n_per_segment))
        q = off.evaluate(u)
        v = _foot_parameters(self.root, q, u)
        r = self.root.evaluate(v)
        r1 = self.root.evaluate(v, 1)
        diff = q - r
        dist = np.hypot(diff[:, 0], diff[:, 1])
        side = np.sign(r1[:, 0] * diff[:, 1] - r1[:, 1] * diff[:, 0])
        err = np.where(side == np.sign(d), np.abs(dist - abs(d)), dist + abs(d)).reshape(S, -1)
        # A flip: the root's curvature centre lies within d on the offset side,
        # or the offset runs against the root.
        kappa = self.root.curvature(u).reshape(S, -1)
        o1 = off.evaluate(u, 1)
        ru1 = self.root.evaluate(u, 1)
        reverse = (np.sum(o1 * ru1, axis=1) <= 0).reshape(S, -1)
        flipped = np.any(d * kappa >= 1.0, axis=1) | np.any(reverse, axis=1)
        seg_err = np.where(flipped, np.nan, err.max(axis=1))
        self_int = False
        keep = ~flipped
        if keep.any():
            pts = q.reshape(S, -1, 2)
            pieces = _runs(keep, self.closed)
            lines = [np.concatenate([pts[s] for s in run]) for run in pieces]
            if len(lines) == 1 and keep.all() and self.closed:
                geom = shapely.LinearRing(lines[0])
            else:
                geom = shapely.MultiLineString([ln for ln in lines if len(ln) >= 2])
            self_int = not geom.is_simple
        return OffsetReport(int(k), d, seg_err, flipped, bool(self_int))

    def report(self, n_per_segment: int = 16) -> dict[int, OffsetReport]:
        """:meth:`offset_report` for every listed offset."""
        return {k: self.offset_report(k, n_per_segment) for k in self.offsets}

    def default_tol(self) -> float:
        """Default offset tolerance: 2 % of the spacing, mm."""
        return DEFAULT_TOL_FRACTION * self.spacing

    def segments_to_refine(self, tol: float | None = None, n_per_segment: int = 16) -> np.ndarray:
        """Sorted root segment indices where some offset strays more than ``tol`` mm."""
        tol = self.default_tol() if tol is None else float(tol)
        bad = np.zeros(self.root.n_segments, bool)
        for rep in self.report(n_per_segment).values():
            bad |= np.nan_to_num(rep.segment_error, nan=0.0) > tol
        return np.flatnonzero(bad)

    def refine(self, tol: float | None = None, max_rounds: int = 6,
               n_per_segment: int = 16) -> tuple["Family", np.ndarray]:
        """Split root segments (at t = ½) until every offset is within ``tol`` mm (default 2 % of w).

        Flipped segments are not refined (no split cures them). Returns the
        refined family and, for each original knot, its index in the new root
        (so links and boundary conditions can follow). Stops after
        ``max_rounds`` rounds even if some error remains; check :meth:`report`.
        """
        fam = self
        where = np.arange(self.root.n_knots)
        for _ in range(max_rounds):
            segs = fam.segments_to_refine(tol, n_per_segment)
            if segs.size == 0:
                break
            root, mapping = split_segments(fam.root, segs)
            where = mapping[where]
            fam = fam.with_root(root)
        return fam, where

    def offset_pieces(self, k: int, n_per_segment: int = 16) -> list[Spline]:
        """Offset ``k`` with flipped segments trimmed away, as a list of splines.

        An offset with no flipped segment is returned whole (closed stays
        closed); otherwise the surviving runs of segments become open splines.
        An offset flipped everywhere (e.g. an inward ring wider than the hole)
        gives an empty list. Trimming is per segment; :meth:`refine` first for
        a tighter trim.
        """
        rep = self.offset_report(k, n_per_segment)
        off = self.offset(k)
        keep = ~rep.flipped
        if keep.all():
            return [off]
        return [_sub_spline(off, run) for run in _runs(keep, self.closed)]


def _runs(keep: np.ndarray, closed: bool) -> list[list[int]]:
    """Maximal runs of consecutive True segments (wrapping for closed curves)."""
    S = keep.size
    if keep.all():
        return [list(range(S))]
    if not keep.any():
        return []
    start = int(np.flatnonzero(~keep)[0]) + 1 if closed else 0
    order = [(start + i) % S for i in range(S)] if closed else list(range(S))
    runs, cur = [], []
    for s in order:
        if keep[s]:
            cur.append(s)
        elif cur:
            runs.append(cur)
            cur = []
    if cur:
        runs.append(cur)
    return runs


def _sub_spline(s: Spline, segs: list[int]) -> Spline:
    """Open spline made of consecutive segments ``segs`` of ``s``."""
    kn = [segs[0]] + [(g + 1) % s.n_knots for g in segs]
    kn = np.asarray(kn)
    return Spline(s.knots[kn], s.angles[kn], s.d_plus[kn], s.d_minus[kn], False,
                  s.fixed_tangent[kn], s.fixed_knot[kn])


def split_segments(root: Spline, segments, t: float = 0.5) -> tuple[Spline, np.ndarray]:
    """Split each listed segment of ``root`` at local ``t``; the curve is unchanged.

    Returns the new spline and the new index of every original knot.
    """
    segs = sorted({int(s) for s in segments}, reverse=True)
    out = root
    for s in segs:  # from the back so earlier indices stay valid
        out = out.split(s, t)
    n = root.n_knots
    mapping = np.arange(n) + np.searchsorted(np.array(sorted(segs)), np.arange(n), side="left")
    return out, mapping
