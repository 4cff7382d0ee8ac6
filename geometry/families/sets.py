""":class:`FamilySet`: several families and the knots they share; linked knots have one position (mm) and
one tangent line (radians), and :meth:`FamilySet.variables` lays out the fitter's variables.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from geometry.families.family import Family, split_segments
from geometry.families.links import KnotLink, VariableMap, _UnionFind
from geometry.families.offsets import _wrap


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
