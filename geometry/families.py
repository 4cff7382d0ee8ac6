"""Spline families (paper §2.2): offset curves sharing one set of root control points.

A :class:`Family` is a root :class:`~geometry.bezier.Spline` plus a list of signed
offset indices ``k``; offset ``k`` lies at signed distance ``k * spacing`` (mm) to
the **left** of the root's direction of travel (right for negative ``k``). Each
offset is built by offsetting the root's control polygon (Tiller & Hansen, 1984),
so it is a function of the root's knots, tangent angles and magnitudes only:
moving a root control point moves every offset.

For a C¹ root the Tiller–Hansen construction keeps the knot structure: offset
knot ``P_i + d·ν_i`` (ν the left normal), the same tangent angle, and handle
lengths shortened (or lengthened) by ``d·tan(α/2)`` where ``α`` is the turn of
the control polygon at the handle's inner end. The offset is therefore again a
C¹ :class:`Spline` with the same number of segments, whose knots the ordering
stage can use directly (:meth:`Family.offset`).

:class:`FamilySet` holds several families and the knots they share (paper
Fig. 5): linked knots have one position and one tangent line, and a segment
whose two end knots are both linked to consecutive knots of another family gets
identical control points in both. :meth:`FamilySet.variables` lays out the
optimisation variables for the fitter with shared values counted once and fixed
ones left out.

Units: mm and radians throughout.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import shapely

from geometry.bezier import Spline

__all__ = [
    "offset_spline",
    "offset_params_jacobian",
    "OffsetReport",
    "Family",
    "KnotLink",
    "FamilySet",
    "VariableMap",
    "DEFAULT_TOL_FRACTION",
]

DEFAULT_TOL_FRACTION = 0.02  # offset tolerance as a fraction of the spacing w


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.mod(np.asarray(a) + np.pi, 2 * np.pi) - np.pi


def _polygon_turns(root: Spline):
    """Turning angles of each segment's control polygon at T+ (alpha) and T- (beta), radians.

    Also returns the middle-leg vector v = T_{s+1}^- - T_s^+ and a mask of
    segments whose middle leg is degenerate. There the polygon is a triangle
    whose single corner turns by the whole angle between the knot tangents,
    so both handle corrections use that full turn.
    """
    a = np.arange(root.n_segments)
    b = (a + 1) % root.n_knots
    cp = root.control_points()
    v = cp[:, 2] - cp[:, 1]
    vlen = np.hypot(v[:, 0], v[:, 1])
    scale = np.maximum(np.hypot(*(cp[:, 3] - cp[:, 0]).T), 1e-300)
    degenerate = vlen <= 1e-12 * scale
    phi = np.arctan2(v[:, 1], v[:, 0])
    th_a, th_b = root.angles[a], root.angles[b]
    turn = _wrap(th_b - th_a)
    alpha = np.where(degenerate, turn, _wrap(phi - th_a))
    beta = np.where(degenerate, turn, _wrap(th_b - phi))
    return a, b, alpha, beta, v, degenerate


def offset_spline(root: Spline, distance: float) -> Spline:
    """Tiller–Hansen offset of ``root`` by signed ``distance`` (mm, positive to the left).

    Knots move along their left normals, angles are kept, and each handle
    changes by ``-distance·tan(turn/2)``: exactly where the offset lines of the
    control polygon's legs intersect. Handle magnitudes may come out negative
    when the distance exceeds what the local curvature allows; see
    :meth:`Family.report` for how that is detected. Boundary flags are copied.
    """
    d = float(distance)
    if d == 0.0:
        return root.copy()
    a, b, alpha, beta, _, _ = _polygon_turns(root)
    d_plus = root.d_plus.copy()
    d_minus = root.d_minus.copy()
    d_plus[a] = root.d_plus[a] - d * np.tan(0.5 * alpha)
    d_minus[b] = root.d_minus[b] - d * np.tan(0.5 * beta)
    return Spline(root.knots + d * root.normals(), root.angles.copy(), d_plus, d_minus, root.closed,
                  root.fixed_tangent.copy(), root.fixed_knot.copy())


def offset_params_jacobian(root: Spline, distance: float) -> sp.csr_matrix:
    """Sparse (5N, 5N) Jacobian of ``offset_spline(root, distance).params()`` w.r.t. ``root.params()``.

    Chain it with :meth:`Spline.control_point_jacobian` of the offset to get
    gradients of offset samples with respect to the root's variables.
    """
    n = root.n_knots
    d = float(distance)
    rows, cols, vals = [], [], []

    def add(r, c, v):
        r = np.atleast_1d(r)
        rows.append(r)
        cols.append(np.broadcast_to(c, r.shape))
        vals.append(np.broadcast_to(v, r.shape).astype(float))

    idx = np.arange(n)
    # Identity on knots/angles/magnitudes, plus the knot's normal shift.
    add(np.arange(5 * n), np.arange(5 * n), 1.0)
    # knot' = P + d * nu(theta);  d nu / d theta = -n
    t = root.tangents()
    add(2 * idx, 2 * n + idx, -d * t[:, 0])
    add(2 * idx + 1, 2 * n + idx, -d * t[:, 1])
    if d == 0.0:
        return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(5 * n, 5 * n))
    a, b, alpha, beta, v, degenerate = _polygon_turns(root)
    nt = root.normals()  # d n / d theta
    v2 = np.maximum(v[:, 0] ** 2 + v[:, 1] ** 2, 1e-300)
    dphi_dv = np.stack([-v[:, 1], v[:, 0]], axis=1) / v2[:, None]  # (S,2)
    # v = P_b - dm_b n_b - P_a - dp_a n_a: derivatives of phi w.r.t. root params.
    dphi = {
        "Pa": -dphi_dv,
        "Pb": dphi_dv,
        "tha": -root.d_plus[a] * np.sum(dphi_dv * nt[a], axis=1),
        "thb": -root.d_minus[b] * np.sum(dphi_dv * nt[b], axis=1),
        "dpa": -np.sum(dphi_dv * t[a], axis=1),
        "dmb": -np.sum(dphi_dv * t[b], axis=1),
    }
    ok = ~degenerate
    ga = -d * 0.5 / np.cos(0.5 * alpha) ** 2  # d(d_plus')/d alpha
    gb = -d * 0.5 / np.cos(0.5 * beta) ** 2
    rp = 3 * n + a  # rows: d_plus'[a]
    rm = 4 * n + b  # rows: d_minus'[b]
    # alpha = phi - th_a ; beta = th_b - phi (degenerate: both = th_b - th_a)
    for row, g, sgn in ((rp, ga, 1.0), (rm, gb, -1.0)):
        gk = g * ok
        add(row, 2 * a, sgn * gk * dphi["Pa"][:, 0])
        add(row, 2 * a + 1, sgn * gk * dphi["Pa"][:, 1])
        add(row, 2 * b, sgn * gk * dphi["Pb"][:, 0])
        add(row, 2 * b + 1, sgn * gk * dphi["Pb"][:, 1])
        add(row, 3 * n + a, sgn * gk * dphi["dpa"])
        add(row, 4 * n + b, sgn * gk * dphi["dmb"])
        add(row, 2 * n + a, sgn * gk * dphi["tha"] + np.where(ok, -g if sgn > 0 else 0.0, -g))
        add(row, 2 * n + b, sgn * gk * dphi["thb"] + np.where(ok, g if sgn < 0 else 0.0, g))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(5 * n, 5 * n))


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


# ---------------------------------------------------------------------- sharing
@dataclass(frozen=True)
class KnotLink:
    """Knot ``a = (family_id, knot)`` and knot ``b`` are one control point.

    They share position and tangent line; ``reversed`` means family b travels
    through the knot the opposite way (its angle is a's + π).
    """

    a: tuple[str, int]
    b: tuple[str, int]
    reversed: bool = False


class _UnionFind:
    """Union–find with a parity bit (orientation relative to the root of the set)."""

    def __init__(self):
        self.parent: dict = {}
        self.parity: dict = {}

    def find(self, x):
        if x not in self.parent:
            self.parent[x] = x
            self.parity[x] = 0
            return x, 0
        p = self.parent[x]
        if p == x:
            return x, 0
        r, pp = self.find(p)
        self.parent[x] = r
        self.parity[x] ^= pp
        return r, self.parity[x]

    def union(self, x, y, par: int) -> None:
        rx, px = self.find(x)
        ry, py = self.find(y)
        if rx == ry:
            if px ^ py != par:
                raise ValueError(f"contradictory link orientation between {x} and {y}")
            return
        # Attach the larger key under the smaller so representatives are stable.
        if ry < rx:
            rx, ry, px, py = ry, rx, py, px
        self.parent[ry] = rx
        self.parity[ry] = px ^ py ^ par


@dataclass
class VariableMap:
    """Optimisation variables of a :class:`FamilySet` (shared once, fixed excluded).

    ``params_f = jacobians[f] @ x + constants[f]`` gives family f's root
    :meth:`Spline.params` vector from the variable vector ``x``; the map is
    affine, so ``grad_x = sum_f grad_params_f @ jacobians[f]``.

    Attributes:
        x0: (V,) current values.
        kinds: (V,) "x" | "y" (mm) | "angle" (rad) | "d" (mm, a handle length).
        names: (V,) e.g. ``"f0.k3.x"``, ``"f0.k3.angle"``, ``"f0.k3.d+"``.
        jacobians: per family, sparse (5N_f, V).
        constants: per family, (5N_f,) values of the non-variable entries (and
            the π offsets of reversed links).
    """

    x0: np.ndarray
    kinds: list[str]
    names: list[str]
    jacobians: list[sp.csr_matrix]
    constants: list[np.ndarray]
    family_ids: list[str]

    @property
    def size(self) -> int:
        return self.x0.size

    def expand(self, x: np.ndarray) -> list[np.ndarray]:
        """Per-family root parameter vectors for variables ``x``."""
        x = np.asarray(x, dtype=float)
        return [J @ x + c for J, c in zip(self.jacobians, self.constants)]


@dataclass
class FamilySet:
    """Families of one layer/configuration plus the knots they share.

    Attributes:
        families: the families, in a stable order; ids must be unique.
        links: shared knots, see :class:`KnotLink`.
        tags: free-form labels for the whole set (layer, z, configuration...).
    """

    families: list[Family] = field(default_factory=list)
    links: list[KnotLink] = field(default_factory=list)
    tags: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.families = list(self.families)
        self.links = [lk if isinstance(lk, KnotLink) else KnotLink(*lk) for lk in self.links]
        self.links = [KnotLink((str(lk.a[0]), int(lk.a[1])), (str(lk.b[0]), int(lk.b[1])), bool(lk.reversed))
                      for lk in self.links]
        ids = [f.id for f in self.families]
        if len(set(ids)) != len(ids):
            raise ValueError(f"family ids must be unique, got {ids}")
        for lk in self.links:
            for fid, k in (lk.a, lk.b):
                if fid not in ids:
                    raise ValueError(f"link refers to unknown family {fid!r}")
                n = self.family(fid).root.n_knots
                if not 0 <= k < n:
                    raise ValueError(f"link refers to knot {k} of family {fid!r}, which has {n} knots")

    def family(self, fid: str) -> Family:
        for f in self.families:
            if f.id == fid:
                return f
        raise KeyError(fid)

    def _index(self) -> dict[str, int]:
        return {f.id: i for i, f in enumerate(self.families)}

    def copy(self) -> "FamilySet":
        return FamilySet([f.copy() for f in self.families], list(self.links), dict(self.tags))

    # ---------------------------------------------------------------- groups
    def _knot_uf(self) -> _UnionFind:
        uf = _UnionFind()
        idx = self._index()
        for lk in self.links:
            uf.union((idx[lk.a[0]], lk.a[1]), (idx[lk.b[0]], lk.b[1]), int(lk.reversed))
        return uf

    def knot_groups(self) -> list[list[tuple[str, int, bool]]]:
        """Groups of linked knots: [(family_id, knot, reversed relative to the first)], stably sorted."""
        uf = self._knot_uf()
        groups: dict = {}
        for x in sorted(uf.parent):
            r, p = uf.find(x)
            groups.setdefault(r, []).append((x, p))
        out = []
        for r in sorted(groups):
            g = groups[r]
            p0 = dict(g)[r]
            out.append([(self.families[f].id, k, bool(p ^ p0)) for (f, k), p in g])
        return out

    def _shared_segment_pairs(self, uf: _UnionFind):
        """Pairs ((f, s), (g, s2), reversed) of segments with identical control points."""
        fams = self.families
        members: dict = {}
        for x in uf.parent:
            r, p = uf.find(x)
            members.setdefault(r, []).append((x, p))
        pairs = set()
        for fi, f in enumerate(fams):
            n = f.root.n_knots
            for s in range(f.root.n_segments):
                a, b = (fi, s), (fi, (s + 1) % n)
                if a not in uf.parent or b not in uf.parent:
                    continue
                ra, pa = uf.find(a)
                rb, pb = uf.find(b)
                for (gj, j), pj in members[ra]:
                    if (gj, j) == a:
                        continue
                    g = fams[gj].root
                    rel = pa ^ pj
                    nb = j - 1 if rel else j + 1
                    if g.closed:
                        nb %= g.n_knots
                    elif not 0 <= nb < g.n_knots:
                        continue
                    if (gj, nb) not in uf.parent:
                        continue
                    rnb, pnb = uf.find((gj, nb))
                    if rnb == rb and (pb ^ pnb) == rel:
                        s2 = nb if rel else j
                        key = tuple(sorted([(fi, s), (gj, s2)]))
                        pairs.add((key[0], key[1], bool(rel)))
        return sorted(pairs)

    def shared_segments(self) -> list[tuple[tuple[str, int], tuple[str, int], bool]]:
        """Segments with identical geometry: ((family_id, segment), (family_id, segment), reversed)."""
        uf = self._knot_uf()
        ids = [f.id for f in self.families]
        return [((ids[a[0]], a[1]), (ids[b[0]], b[1]), r) for a, b, r in self._shared_segment_pairs(uf)]

    def _slot_uf(self, uf: _UnionFind) -> _UnionFind:
        """Union–find over handle slots (f, knot, '+'/'-') tied by shared segments."""
        suf = _UnionFind()
        fams = self.families
        for (fi, s), (gj, s2), rel in self._shared_segment_pairs(uf):
            fa, fb = s, (s + 1) % fams[fi].root.n_knots
            ga, gb = s2, (s2 + 1) % fams[gj].root.n_knots
            if not rel:
                suf.union((fi, fa, "+"), (gj, ga, "+"), 0)
                suf.union((fi, fb, "-"), (gj, gb, "-"), 0)
            else:
                suf.union((fi, fa, "+"), (gj, gb, "-"), 0)
                suf.union((fi, fb, "-"), (gj, ga, "+"), 0)
        return suf

    # --------------------------------------------------------- synchronising
    def synchronize(self, source=None) -> "FamilySet":
        """Make all linked values equal, in place; returns self.

        ``source`` is a knot ``(family_id, knot)`` or a list of them. Each group
        takes the values of the first source that belongs to it, else of its
        first member (lowest family order, then knot index). A fixed
        knot/tangent anywhere in a group wins over the sources, and the fixed
        flags spread to the whole group.
        """
        uf = self._knot_uf()
        idx = self._index()
        if source is None:
            sources = []
        elif len(source) == 2 and isinstance(source[0], str):
            sources = [source]
        else:
            sources = list(source)
        srcs = [(idx[fid], int(k)) for fid, k in sources]
        roots = [f.root for f in self.families]
        groups: dict = {}
        for x in sorted(uf.parent):
            r, p = uf.find(x)
            groups.setdefault(r, []).append((x, p))
        for r, g in groups.items():
            par = dict(g)
            fixed_k = [x for x, _ in g if roots[x[0]].fixed_knot[x[1]]]
            fixed_t = [x for x, _ in g if roots[x[0]].fixed_tangent[x[1]]]
            lead = next((x for x in srcs if x in par), g[0][0])
            lead_k = fixed_k[0] if fixed_k else lead
            lead_t = fixed_t[0] if fixed_t else lead
            pos = roots[lead_k[0]].knots[lead_k[1]].copy()
            ang = float(roots[lead_t[0]].angles[lead_t[1]])
            for (f, k), p in g:
                roots[f].knots[k] = pos
                # Copy the angle bit-exactly unless the orientation differs.
                roots[f].angles[k] = _wrap(ang + np.pi) if p ^ par[lead_t] else ang
                roots[f].fixed_knot[k] = bool(fixed_k)
                roots[f].fixed_tangent[k] = bool(fixed_t)
        suf = self._slot_uf(uf)
        sgroups: dict = {}
        for x in sorted(suf.parent):
            sgroups.setdefault(suf.find(x)[0], []).append(x)
        for r, g in sgroups.items():
            lead = next((x for sx in srcs for x in g if (x[0], x[1]) == sx), g[0])
            val = (roots[lead[0]].d_plus if lead[2] == "+" else roots[lead[0]].d_minus)[lead[1]]
            for f, k, side in g:
                (roots[f].d_plus if side == "+" else roots[f].d_minus)[k] = val
        return self

    def move_knot(self, fid: str, knot: int, xy) -> "FamilySet":
        """Move a knot (mm) and every knot linked to it, in place; returns self."""
        self.family(fid).root.knots[int(knot)] = np.asarray(xy, dtype=float)
        return self.synchronize((fid, int(knot)))

    def set_tangent(self, fid: str, knot: int, angle: float) -> "FamilySet":
        """Set a knot's tangent angle (rad) and every linked knot's (± π), in place."""
        self.family(fid).root.angles[int(knot)] = float(angle)
        return self.synchronize((fid, int(knot)))

    # --------------------------------------------------------------- fitting
    def variables(self) -> VariableMap:
        """Variable layout for the fitter; the set should be :meth:`synchronize`-d first."""
        uf = self._knot_uf()
        suf = self._slot_uf(uf)
        roots = [f.root for f in self.families]
        kinds: list[str] = []
        names: list[str] = []
        x0: list[float] = []
        entries: list[list[tuple[int, int]]] = [[] for _ in roots]  # (param row, var col)
        pos_var: dict = {}
        ang_var: dict = {}
        slot_var: dict = {}

        def new(kind, name, value):
            kinds.append(kind)
            names.append(name)
            x0.append(float(value))
            return len(x0) - 1

        # Fixed flags of a group apply to all of it.
        fixed_k: dict = {}
        fixed_t: dict = {}
        for fi, r in enumerate(roots):
            for k in range(r.n_knots):
                g = uf.find((fi, k))[0] if (fi, k) in uf.parent else (fi, k)
                fixed_k[g] = fixed_k.get(g, False) or bool(r.fixed_knot[k])
                fixed_t[g] = fixed_t.get(g, False) or bool(r.fixed_tangent[k])
        for fi, r in enumerate(roots):
            n = r.n_knots
            fid = self.families[fi].id
            free = r.free_mask()
            for k in range(n):
                g = uf.find((fi, k))[0] if (fi, k) in uf.parent else (fi, k)
                if not fixed_k[g]:
                    if g not in pos_var:
                        pos_var[g] = (new("x", f"{fid}.k{k}.x", r.knots[k, 0]),
                                      new("y", f"{fid}.k{k}.y", r.knots[k, 1]))
                    entries[fi] += [(2 * k, pos_var[g][0]), (2 * k + 1, pos_var[g][1])]
                if not fixed_t[g]:
                    if g not in ang_var:
                        ang_var[g] = new("angle", f"{fid}.k{k}.angle", r.angles[k])
                    entries[fi].append((2 * n + k, ang_var[g]))
                for side, off in (("+", 3 * n), ("-", 4 * n)):
                    if not free[off + k]:
                        continue
                    key = (fi, k, side)
                    sg = suf.find(key)[0] if key in suf.parent else key
                    if sg not in slot_var:
                        val = (r.d_plus if side == "+" else r.d_minus)[k]
                        slot_var[sg] = new("d", f"{fid}.k{k}.d{side}", val)
                    entries[fi].append((off + k, slot_var[sg]))
        V = len(x0)
        xv = np.asarray(x0, dtype=float)
        jacs, consts = [], []
        for fi, r in enumerate(roots):
            e = entries[fi]
            rows = np.array([a for a, _ in e], dtype=int)
            cols = np.array([b for _, b in e], dtype=int)
            J = sp.csr_matrix((np.ones(len(e)), (rows, cols)), shape=(5 * r.n_knots, V))
            jacs.append(J)
            consts.append(r.params() - J @ xv)
        return VariableMap(xv, kinds, names, jacs, consts, [f.id for f in self.families])

    def with_variables(self, vm: VariableMap, x: np.ndarray) -> "FamilySet":
        """A new set whose roots take their parameters from variables ``x``."""
        params = vm.expand(x)
        fams = [f.with_root(f.root.with_params(p)) for f, p in zip(self.families, params)]
        return FamilySet(fams, list(self.links), dict(self.tags))

    # -------------------------------------------------------------- refining
    def refine(self, tol: float | None = None, max_rounds: int = 6, n_per_segment: int = 16) -> "FamilySet":
        """Split root segments until every family's offsets are within ``tol`` mm.

        ``tol`` defaults to 2 % of each family's own spacing. A split of a
        shared segment is applied to every family sharing it, and the new
        knots are linked, so shared geometry stays identical. Returns a new set.
        """
        fs = self.copy()
        for _ in range(max_rounds):
            want = [set(f.segments_to_refine(tol, n_per_segment).tolist()) for f in fs.families]
            if not any(want):
                break
            uf = fs._knot_uf()
            pairs = fs._shared_segment_pairs(uf)
            changed = True
            while changed:  # spread split requests along chains of shared segments
                changed = False
                for (fi, s), (gj, s2), _ in pairs:
                    if (s in want[fi]) != (s2 in want[gj]):
                        want[fi].add(s)
                        want[gj].add(s2)
                        changed = True
            maps, new_fams = [], []
            for f, w in zip(fs.families, want):
                root, mapping = split_segments(f.root, sorted(w))
                maps.append(mapping)
                new_fams.append(f.with_root(root))
            idx = fs._index()
            links = [KnotLink((lk.a[0], int(maps[idx[lk.a[0]]][lk.a[1]])),
                              (lk.b[0], int(maps[idx[lk.b[0]]][lk.b[1]])), lk.reversed) for lk in fs.links]
            for (fi, s), (gj, s2), rel in pairs:
                # The new midpoint knot of a split segment sits right after its start knot.
                ma, mb = int(maps[fi][s]) + 1, int(maps[gj][s2]) + 1
                links.append(KnotLink((fs.families[fi].id, ma), (fs.families[gj].id, mb), rel))
            fs = FamilySet(new_fams, links, dict(fs.tags)).synchronize()
        return fs
