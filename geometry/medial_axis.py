"""Pruned medial axis (skeleton) of a slice polygon, with the inscribed radius along it.

The skeleton is the Voronoi diagram of dense boundary samples, restricted to the polygon's
interior; it is turned into a graph whose degree-2 chains are contracted into *branches*
and whose spurious leaf branches (from corners and boundary noise) are pruned.

Pruning rule (documented, iterated to a fixed point)
----------------------------------------------------
A *leaf branch* runs from a junction J (degree >= 3) to a free end E (degree 1); r(x) is the
inscribed radius (mm) at skeleton point x. The *core* is every skeleton point not on a leaf
branch (junctions included). A leaf is spurious when the inscribed disc at its tip lies inside
a slightly grown disc of the core:

    there is a core point v with  |x_E - x_v| + r_E  <  r_v + max(prune_ratio * r_v, min_protrusion)

i.e. the tip protrudes by less than ``prune_ratio * r_v`` beyond the disc at v (the
protrusion is |x_E - x_v| + r_E - r_v). With v = J this is the classic "branch length vs.
inscribed radius" test; letting v range over the whole core also removes noise hanging off
noise (a tooth on a spike on a noisy circle is inside the big central disc). Examples with the
default ``prune_ratio`` 0.8: a rectangle's corner branch protrudes (sqrt 2 - 1) r_J = 0.41 r_J
and goes; a boundary bump of height b on a member of half-width R goes when b < 0.8 R; a
60-degree corner (protrusion 1.0 r_J) and a truss member that sticks out by more than 0.8
of the junction radius stay.

All spurious leaves of a round are removed together (so both corner branches at a rectangle's
end go, leaving one centre line), chains are contracted again, and rounds repeat until none
is spurious. Branches on cycles are never leaves, so cycles (around holes) always survive.
A blob-like part whose skeleton would shrink below half its largest inscribed radius (a
square, a triangle, a disc) keeps the two doomed leaves that make the straightest path through
its widest point (a square keeps a diagonal). Finally, free-end tips whose inscribed radius is
below ``resolution / 2`` (a sharp corner the sampling cannot resolve) are trimmed.

Units are mm throughout.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, depth_first_order
from scipy.spatial import Delaunay, cKDTree
from scipy.spatial.distance import cdist
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from geometry.errors import InputError

__all__ = [
    "MedialAxisConfig",
    "Branch",
    "Cycle",
    "MedialAxis",
    "medial_axis",
    "plot_medial_axis",
]

# Node kinds in MedialAxis.graph.
JUNCTION = "junction"  # degree >= 3
END = "end"  # degree 1: a free end of a branch
CHAIN = "chain"  # degree 2 inside a branch
ANCHOR = "anchor"  # degree 2 where a junction-free loop (e.g. an annulus) is cut open


@dataclass(frozen=True)
class MedialAxisConfig:
    """Parameters of :func:`medial_axis` (all lengths in mm).

    resolution: spacing of the boundary samples and of the output branch points (mm); the
        inscribed radius is exact at the output points, the skeleton position is good to
        about this. A fraction (~0.5) of the road width is a good choice.
    prune_ratio: a leaf branch is pruned when its protrusion L + r_E - r_J is below
        ``prune_ratio * r_J`` (dimensionless; see the module docstring).
    min_protrusion: absolute floor of that threshold (mm); default = ``resolution``.
    simplify: Douglas-Peucker tolerance applied to the boundary before sampling (mm);
        default = ``resolution / 4``. Removes noise below the sampling scale and bounds time
        for boundaries with thousands of vertices.
    smoothing_passes: Laplacian smoothing passes over branch interior points (ends fixed).
    max_samples: cap on boundary samples per polygon part; the spacing is coarsened above it,
        which bounds the time for huge parts.
    """

    resolution: float = 0.5
    prune_ratio: float = 0.8
    min_protrusion: float | None = None
    simplify: float | None = None
    smoothing_passes: int = 3
    max_samples: int = 20000

    def __post_init__(self) -> None:
        checks = [
            (self.resolution > 0 and math.isfinite(self.resolution), "resolution must be > 0 mm"),
            (self.prune_ratio >= 0, "prune_ratio must be >= 0"),
            (self.min_protrusion is None or self.min_protrusion >= 0, "min_protrusion must be >= 0 mm"),
            (self.simplify is None or self.simplify >= 0, "simplify must be >= 0 mm"),
            (self.smoothing_passes >= 0, "smoothing_passes must be >= 0"),
            (self.max_samples >= 16, "max_samples must be >= 16"),
        ]
        for ok, reason in checks:
            if not ok:
                raise InputError(None, f"medial axis: {reason}")

    @property
    def protrusion_floor(self) -> float:
        """Absolute pruning floor in mm."""
        return self.resolution if self.min_protrusion is None else self.min_protrusion

    @property
    def simplify_tolerance(self) -> float:
        """Boundary simplification tolerance in mm."""
        return self.resolution / 4.0 if self.simplify is None else self.simplify


@dataclass(frozen=True, eq=False)
class Branch:
    """One branch of the skeleton: a polyline between two non-chain nodes.

    nodes: graph node ids along the branch, from ``start_node`` to ``end_node`` (equal for a
        loop). points: (K, 2) mm, the node positions in the same order (lightly smoothed,
        evenly spaced at about the resolution). radius: (K,) mm, inscribed radius (distance to
        the polygon boundary, i.e. the local half-width) at each point. start_kind/end_kind:
        kind of the end nodes ("junction", "end" or "anchor"). length: polyline length, mm.
        part: index of the polygon part (of a MultiPolygon) it lies in.
    """

    index: int
    nodes: tuple[int, ...]
    points: np.ndarray
    radius: np.ndarray
    start_kind: str
    end_kind: str
    length: float
    part: int

    @property
    def start_node(self) -> int:
        return self.nodes[0]

    @property
    def end_node(self) -> int:
        return self.nodes[-1]

    @property
    def is_loop(self) -> bool:
        """True when the branch starts and ends at the same node."""
        return self.nodes[0] == self.nodes[-1]

    @property
    def is_leaf(self) -> bool:
        """True when at least one end is a free end."""
        return END in (self.start_kind, self.end_kind)


@dataclass(frozen=True, eq=False)
class Cycle:
    """A cycle of the skeleton (one per hole of the polygon), as a sequence of branches.

    branches: branch indices in order around the cycle, counter-clockwise; directions: +1 when
    the branch is walked start->end, -1 when walked backwards. points: (K, 2) mm, the closed
    polyline (first point not repeated at the end), counter-clockwise; radius: (K,) mm;
    length: mm; area: enclosed area, mm² (> 0).
    """

    branches: tuple[int, ...]
    directions: tuple[int, ...]
    points: np.ndarray
    radius: np.ndarray
    length: float
    area: float


@dataclass(eq=False)
class MedialAxis:
    """Pruned skeleton of a polygon.

    graph: networkx Graph; nodes are ints with attributes ``xy`` ((2,) mm), ``radius`` (mm),
        ``kind`` ("junction" | "end" | "chain" | "anchor"), ``part``; edges carry ``branch``
        (index into ``branches``) and ``length`` (mm).
    branches: list of :class:`Branch`, longest first within each polygon part.
    cycles: list of :class:`Cycle` (branch-level), one per hole the skeleton surrounds.
    polygon: the input polygon (unsimplified), in mm. config: the parameters used.
    """

    graph: nx.Graph
    branches: list[Branch]
    cycles: list[Cycle]
    polygon: Polygon | MultiPolygon
    config: MedialAxisConfig = field(default_factory=MedialAxisConfig)

    def _nodes_of_kind(self, kind: str) -> list[int]:
        return sorted(n for n, k in self.graph.nodes(data="kind") if k == kind)

    def junctions(self) -> list[int]:
        """Node ids of junctions (degree >= 3), sorted."""
        return self._nodes_of_kind(JUNCTION)

    def ends(self) -> list[int]:
        """Node ids of free ends (degree 1), sorted."""
        return self._nodes_of_kind(END)

    def branches_at(self, node: int) -> list[int]:
        """Indices of the branches that start or end at ``node``, sorted."""
        return sorted({b.index for b in self.branches if node in (b.start_node, b.end_node)})

    def xy(self, node: int) -> np.ndarray:
        """Position (2,) in mm of a node."""
        return self.graph.nodes[node]["xy"]

    def radius(self, node: int) -> float:
        """Inscribed radius in mm at a node."""
        return self.graph.nodes[node]["radius"]

    @property
    def total_length(self) -> float:
        """Sum of branch lengths, mm."""
        return float(sum(b.length for b in self.branches))

    def junction_groups(self, gap_ratio: float = 1.0) -> list[list[int]]:
        """Junctions joined by a branch shorter than ``gap_ratio`` times the larger of their
        radii, grouped (a truss node where two diagonals meet a chord comes out as two nearby
        degree-3 junctions; a group is that one physical node). Sorted lists of node ids,
        ordered by their first id; a lone junction is a group of one."""
        g = nx.Graph()
        g.add_nodes_from(self.junctions())
        for b in self.branches:
            a, z = b.start_node, b.end_node
            if a != z and a in g and z in g and b.length < gap_ratio * max(self.radius(a), self.radius(z)):
                g.add_edge(a, z)
        return sorted((sorted(c) for c in nx.connected_components(g)), key=lambda c: c[0])

    def extended_branch(self, index: int, clearance: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Branch ``index`` with each free end prolonged straight along its end tangent up to
        ``clearance`` (mm) short of the polygon boundary: the medial axis stops where the end
        disc touches the boundary (a rectangle's at half its width from the short side), a
        root that must fill the member should not. Returns points (K', 2) mm and the inscribed
        radius (K',) mm along them; junction ends are left as they are."""
        b = self.branches[index]
        pts, rad = b.points, b.radius
        boundary = self._boundary()
        step = self.config.resolution
        pieces = [pts]
        for at_start, kind in ((True, b.start_kind), (False, b.end_kind)):
            if kind != END or len(pts) < 2:
                continue
            tip = pts[0] if at_start else pts[-1]
            back = pts[min(3, len(pts) - 1)] if at_start else pts[max(len(pts) - 4, 0)]
            t = tip - back
            t /= max(np.linalg.norm(t), 1e-12)
            r_tip = float(rad[0] if at_start else rad[-1])
            reach = 2.0 * r_tip + 2.0 * step  # the boundary is at most ~r_tip ahead
            hit = shapely.intersection(shapely.LineString([tip, tip + reach * t]), boundary)
            if hit.is_empty:
                continue
            d = float(shapely.distance(shapely.Point(tip), hit)) - clearance
            if d <= 1e-9:
                continue
            s = np.linspace(0.0, d, max(int(math.ceil(d / step)), 1) + 1)[1:]
            ext = tip + s[:, None] * t
            pieces.insert(0 if at_start else len(pieces), ext[::-1] if at_start else ext)
        out = np.concatenate(pieces)
        return out, shapely.distance(shapely.points(out), boundary)

    def _boundary(self):
        return shapely.union_all([p.boundary for p in _polygon_parts(self.polygon)])

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """All node positions (N, 2) mm and radii (N,) mm, in node-id order."""
        n = self.graph.number_of_nodes()
        xy = np.array([self.graph.nodes[i]["xy"] for i in range(n)]).reshape(n, 2)
        r = np.array([self.graph.nodes[i]["radius"] for i in range(n)], dtype=float)
        return xy, r


# ----------------------------------------------------------------------------------------
# public entry point


def medial_axis(polygon: BaseGeometry, config: MedialAxisConfig | None = None, **overrides) -> MedialAxis:
    """Pruned medial axis of a shapely Polygon or MultiPolygon (holes included), in mm.

    ``config`` holds the parameters (see :class:`MedialAxisConfig`); keyword ``overrides``
    replace single fields, e.g. ``medial_axis(poly, resolution=0.4, prune_ratio=1.0)``.
    The result is deterministic for a given input. Raises :class:`InputError` for a
    non-polygonal input or bad parameters; an empty polygon gives an empty skeleton.
    """
    cfg = config or MedialAxisConfig()
    if overrides:
        try:
            cfg = dataclasses.replace(cfg, **overrides)
        except TypeError as exc:
            raise InputError(None, f"medial axis: {exc}") from None
    parts = _polygon_parts(polygon)

    raw: list[_RawBranch] = []
    for part_index, part in enumerate(parts):
        raw.extend(_part_branches(part, part_index, cfg))
    return _assemble(raw, polygon, parts, cfg)


# ----------------------------------------------------------------------------------------
# input


def _polygon_parts(geom: BaseGeometry) -> list[Polygon]:
    """The polygon parts of the input (repaired with make_valid when invalid), in input order."""
    if not isinstance(geom, (Polygon, MultiPolygon)):
        kind = geom.geom_type if isinstance(geom, BaseGeometry) else type(geom).__name__
        raise InputError(None, f"medial axis needs a Polygon or MultiPolygon, got {kind}")
    if geom.is_empty:
        return []
    if not geom.is_valid:
        geom = shapely.make_valid(geom)
    polys: list[Polygon] = []
    stack = [geom]
    while stack:  # make_valid may nest MultiPolygons inside a GeometryCollection
        g = stack.pop(0)
        if isinstance(g, Polygon):
            polys.append(g)
        elif isinstance(g, (MultiPolygon, shapely.GeometryCollection)):
            stack[:0] = list(shapely.get_parts(g))
    return [p for p in polys if not p.is_empty and p.area > 0]


def _boundary_samples(poly: Polygon, spacing: float) -> np.ndarray:
    """Points along every ring at most ``spacing`` apart (original vertices kept), (n, 2) mm."""
    dense = shapely.segmentize(poly, spacing)
    rings = [dense.exterior, *dense.interiors]
    # Drop each ring's closing vertex: duplicated generators confuse Qhull.
    return np.concatenate([np.asarray(r.coords)[:-1, :2] for r in rings])


# ----------------------------------------------------------------------------------------
# Voronoi graph and its branches


@dataclass
class _RawBranch:
    xy: np.ndarray  # (K, 2) raw Voronoi vertex positions
    key: tuple[int, int]  # raw ids of its end vertices, namespaced per part
    kinds: tuple[str, str]
    part: int
    cyclic: bool  # junction-free loop (its anchor is arbitrary)


def _part_branches(part: Polygon, part_index: int, cfg: MedialAxisConfig) -> list[_RawBranch]:
    tol = cfg.simplify_tolerance
    simple = part.simplify(tol, preserve_topology=True) if tol > 0 else part
    if simple.is_empty or simple.area <= 0:
        return []
    spacing = cfg.resolution
    perimeter = simple.length
    if perimeter / spacing > cfg.max_samples:
        spacing = perimeter / cfg.max_samples
    samples = _boundary_samples(simple, spacing)
    if len(samples) < 4:
        return []

    verts, ridges = _voronoi(samples)
    shapely.prepare(simple)
    inside = shapely.contains_xy(simple, verts[:, 0], verts[:, 1])
    ridges = ridges[inside[ridges[:, 0]] & inside[ridges[:, 1]]]
    # Both ends inside is not enough: next to a narrow notch a ridge can jump across it.
    segments = shapely.linestrings(verts[ridges].reshape(-1, 2), indices=np.repeat(np.arange(len(ridges)), 2))
    ridges = ridges[shapely.contains_properly(simple, segments)]
    if len(ridges) == 0:
        return []

    # Cocircular samples (parallel edges sampled alike) give several Delaunay triangles with
    # one circumcentre, joined by zero-length ridges; merging them keeps junctions honest.
    used = np.unique(ridges)
    grid = np.round(verts[used] / (spacing * 1e-6)).astype(np.int64)
    _, first, inverse = np.unique(grid, axis=0, return_index=True, return_inverse=True)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = inverse.ravel()
    xy = verts[used][first]
    edges = np.sort(remap[ridges], axis=1)
    edges = np.unique(edges[edges[:, 0] != edges[:, 1]], axis=0)

    radius = cKDTree(samples).query(xy)[0]
    edges = _keep_main_components(xy, radius, edges, cfg.resolution)
    edges = _prune(xy, radius, edges, cfg)

    out = []
    deg = np.bincount(edges.ravel(), minlength=len(xy))
    for path, cyclic in graph_chains(len(xy), edges):
        kinds = tuple(ANCHOR if cyclic else (END if deg[v] == 1 else JUNCTION) for v in (path[0], path[-1]))
        path = _trim_tips(path, kinds, radius, 0.5 * cfg.resolution)
        out.append(_RawBranch(xy=xy[path], key=(int(path[0]), int(path[-1])), kinds=kinds,
                              part=part_index, cyclic=cyclic))
    return out


def _voronoi(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Finite Voronoi diagram as (vertices (m, 2), ridges (k, 2) vertex-index pairs), built
    from the Delaunay triangulation (circumcentres joined across shared triangle edges),
    which is all-numpy and quicker than scipy's Voronoi bookkeeping."""
    tri = Delaunay(samples)
    a, b, c = (samples[tri.simplices[:, i]] for i in range(3))
    # Circumcentre relative to a, for numerical stability with large coordinates.
    ab, ac = b - a, c - a
    d = 2.0 * (ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    ab2, ac2 = (ab ** 2).sum(axis=1), (ac ** 2).sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (ac[:, 1] * ab2 - ab[:, 1] * ac2) / d
        uy = (ab[:, 0] * ac2 - ac[:, 0] * ab2) / d
    verts = a + np.column_stack([ux, uy])
    finite = np.isfinite(verts).all(axis=1)
    nb = tri.neighbors
    i = np.repeat(np.arange(len(nb)), 3)
    j = nb.ravel()
    keep = (j > i)
    ridges = np.column_stack([i[keep], j[keep]])
    ridges = ridges[finite[ridges[:, 0]] & finite[ridges[:, 1]]]
    verts = np.where(finite[:, None], verts, 0.0)
    return verts, ridges


def _keep_main_components(xy, radius, edges, resolution) -> np.ndarray:
    """Drop skeleton fragments shorter than the resolution (sampling debris), but always keep
    the fragment reaching the largest inscribed radius (a disc's skeleton is tiny)."""
    n = len(xy)
    if len(edges) == 0:
        return edges
    adj = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    ncomp, label = connected_components(adj, directed=False)
    if ncomp == 1:
        return edges
    seg = np.linalg.norm(xy[edges[:, 0]] - xy[edges[:, 1]], axis=1)
    comp_len = np.bincount(label[edges[:, 0]], weights=seg, minlength=ncomp)
    keep = comp_len >= resolution
    used = np.flatnonzero(np.bincount(edges.ravel(), minlength=n) > 0)
    keep[label[used[np.argmax(radius[used])]]] = True
    return edges[keep[label[edges[:, 0]]]]


def graph_chains(n: int, edges: np.ndarray) -> list[tuple[np.ndarray, bool]]:
    """Contract degree-2 chains of a graph (n vertices, unique (E, 2) edges): vertex paths between
    non-degree-2 vertices, plus junction-free loops (flagged True, closed: first == last).
    Vectorised (one depth-first walk for all chains); the gap fill's skeleton uses it too."""
    if len(edges) == 0:
        return []
    deg = np.bincount(edges.ravel(), minlength=n)
    key = deg != 2
    e0, e1 = edges[:, 0], edges[:, 1]
    k0, k1 = key[e0], key[e1]
    paths: list[tuple[np.ndarray, bool]] = [(np.array(e), False) for e in edges[k0 & k1]]

    inner = ~k0 & ~k1
    adj = coo_matrix((np.ones(int(inner.sum())), (e0[inner], e1[inner])), shape=(n, n)).tocsr()
    adj = adj + adj.T
    _, label = connected_components(adj, directed=False)

    att = k0 ^ k1  # edges from a chain vertex to a key vertex
    chain_v = np.where(k0[att], e1[att], e0[att])
    key_v = np.where(k0[att], e0[att], e1[att])
    order = np.lexsort((key_v, chain_v, label[chain_v]))
    chain_v, key_v = chain_v[order], key_v[order]
    att_label = label[chain_v]

    chain_labels = np.unique(label[deg == 2])
    starts = np.searchsorted(att_label, chain_labels, side="left")
    stops = np.searchsorted(att_label, chain_labels, side="right")
    if len(chain_labels) == 0:
        return paths
    if np.any((stops - starts != 0) & (stops - starts != 2)):  # pragma: no cover
        raise AssertionError("malformed skeleton chain")
    # One depth-first walk for all chains: a virtual root tied to the first vertex of every
    # chain (its first attachment, or the lowest vertex of a junction-free loop) makes each
    # chain come out contiguous and in path order.
    deg2 = np.flatnonzero(deg == 2)
    lowest = np.full(label.max() + 1, n)
    np.minimum.at(lowest, label[deg2], deg2)
    loop = stops == starts
    first = lowest[chain_labels]
    first[~loop] = chain_v[starts[~loop]]
    root = n
    rows = np.concatenate([e0[inner], np.full(len(first), root)])
    cols = np.concatenate([e1[inner], first])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n + 1, n + 1)).tocsr()
    walk = depth_first_order(graph, root, directed=False, return_predecessors=False)[1:]
    cut = np.flatnonzero(np.diff(label[walk])) + 1
    pieces = {int(label[p[0]]): p for p in np.split(walk, cut)}
    for lab, a, is_loop, start in zip(chain_labels, starts, loop, first):
        piece = pieces[int(lab)]
        if is_loop:
            paths.append((np.append(piece, start), True))
        else:
            paths.append((np.concatenate([[key_v[a]], piece, [key_v[a + 1]]]), False))
    return paths


def _path_length(xy: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())


def _prune(xy: np.ndarray, radius: np.ndarray, edges: np.ndarray, cfg: MedialAxisConfig) -> np.ndarray:
    """Iteratively remove spurious leaf branches (rule in the module docstring)."""
    n = len(xy)
    while len(edges):
        deg = np.bincount(edges.ravel(), minlength=n)
        leaves = []  # paths oriented junction -> free end
        for path, cyclic in graph_chains(n, edges):
            if cyclic:
                continue
            d0, d1 = deg[path[0]], deg[path[-1]]
            if d0 == 1 and d1 >= 3:
                leaves.append(path[::-1])
            elif d1 == 1 and d0 >= 3:
                leaves.append(path)
        if not leaves:
            break
        core = deg > 0
        for path in leaves:
            core[path[1:]] = False
        tips = np.array([p[-1] for p in leaves])
        failing = _covered_tips(xy[tips], radius[tips], xy[core], radius[core], cfg)
        if not failing.any():
            break
        doomed = [p for p, f in zip(leaves, failing) if f]
        doomed = _spare_spanning_pair(xy, radius, edges, doomed)
        if not doomed:
            break
        dead = np.zeros(n, dtype=bool)
        for path in doomed:
            dead[path[1:]] = True
        edges = edges[~(dead[edges[:, 0]] | dead[edges[:, 1]])]
    return edges


def _covered_tips(tip_xy, tip_r, core_xy, core_r, cfg: MedialAxisConfig) -> np.ndarray:
    """True where a tip disc lies inside some core disc grown by max(prune_ratio * r, floor)."""
    reach = core_r + np.maximum(cfg.prune_ratio * core_r, cfg.protrusion_floor)
    out = np.zeros(len(tip_xy), dtype=bool)
    if len(core_xy) == 0:
        return out
    step = max(1, 4_000_000 // len(core_xy))  # bounded memory for huge skeletons
    for lo in range(0, len(tip_xy), step):
        d = cdist(tip_xy[lo:lo + step], core_xy)
        d -= reach[None, :]
        out[lo:lo + step] = (d.min(axis=1) + tip_r[lo:lo + step]) < 0
    return out


def _spare_spanning_pair(xy, radius, edges, doomed: list[np.ndarray]) -> list[np.ndarray]:
    """Keep blob-like parts from losing their skeleton: where pruning would leave a component
    shorter than half its largest inscribed radius (a disc, a square, a triangle), spare the
    two doomed leaves that make the straightest path through its widest point (a square keeps
    a diagonal, a disc a diameter). Returns the leaves still to remove."""
    n = len(xy)
    adj = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    _, label = connected_components(adj, directed=False)
    seg = np.linalg.norm(xy[edges[:, 0]] - xy[edges[:, 1]], axis=1)
    total = np.bincount(label[edges[:, 0]], weights=seg, minlength=label.max() + 1)
    dead = np.zeros(n, dtype=bool)
    for path in doomed:
        dead[path[1:]] = True
    gone = dead[edges[:, 0]] | dead[edges[:, 1]]
    lost = np.bincount(label[edges[gone, 0]], weights=seg[gone], minlength=len(total))
    used = np.bincount(edges.ravel(), minlength=n) > 0
    r_max = np.zeros_like(total)
    np.maximum.at(r_max, label[used], radius[used])
    keep: set[int] = set()
    for comp in np.flatnonzero((lost > 0) & (total - lost < 0.5 * r_max)):
        members = [k for k, p in enumerate(doomed) if label[p[0]] == comp]
        rest = np.flatnonzero(used & (label == comp) & ~dead)
        centre = xy[rest[np.argmax(radius[rest])]]
        d = np.array([xy[doomed[k][-1]] - centre for k in members])
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        cos = d @ d.T
        np.fill_diagonal(cos, np.inf)
        if len(members) == 1:
            keep.add(members[0])
            continue
        i, k = np.unravel_index(int(np.argmin(cos)), cos.shape)
        keep.update((members[i], members[k]))
    return [p for k, p in enumerate(doomed) if k not in keep]


def _trim_tips(path: np.ndarray, kinds, radius: np.ndarray, min_radius: float) -> np.ndarray:
    """Cut free-end tips whose inscribed radius is below ``min_radius`` (corners the sampling
    cannot resolve); a branch that would keep fewer than two points is left whole."""
    ok = radius[path] >= min_radius
    if not ok.any():
        return path
    lo = int(np.argmax(ok)) if kinds[0] == END else 0
    hi = len(path) - int(np.argmax(ok[::-1])) if kinds[1] == END else len(path)
    return path[lo:hi] if hi - lo >= 2 else path


# ----------------------------------------------------------------------------------------
# output


def _resample_smooth(xy: np.ndarray, spacing: float, passes: int, cyclic: bool) -> np.ndarray:
    """Even spacing (ends kept), then Laplacian smoothing of interior points (all points of a
    junction-free loop, which has no fixed point)."""
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n_seg = max(int(math.ceil(s[-1] / spacing)), 3 if cyclic or np.allclose(xy[0], xy[-1]) else 2)
    t = np.linspace(0.0, s[-1], n_seg + 1)
    pts = np.column_stack([np.interp(t, s, xy[:, 0]), np.interp(t, s, xy[:, 1])])
    lam = 0.5
    for _ in range(passes):
        if cyclic:
            ring = pts[:-1]
            ring = ring + lam * (0.5 * (np.roll(ring, 1, axis=0) + np.roll(ring, -1, axis=0)) - ring)
            pts = np.vstack([ring, ring[:1]])
        else:
            pts[1:-1] += lam * (0.5 * (pts[:-2] + pts[2:]) - pts[1:-1])
    return pts


def _assemble(raw: list[_RawBranch], polygon, parts: list[Polygon], cfg: MedialAxisConfig) -> MedialAxis:
    # Longest first within each part; stable for ties, so the output is deterministic.
    raw = sorted(raw, key=lambda b: (b.part, -round(_path_length(b.xy), 9)))
    smooth = [_resample_smooth(b.xy, cfg.resolution, cfg.smoothing_passes, b.cyclic) for b in raw]

    # Key (end/junction/anchor) nodes get the first ids, in order of first appearance; every
    # resampled branch has an interior point, so no two branches share an edge.
    key_ids: dict[tuple[int, int], int] = {}
    for b in raw:
        for k in b.key:
            key_ids.setdefault((b.part, k), len(key_ids))
    n_nodes = len(key_ids) + sum(len(p) - 2 for p in smooth)
    node_xy = np.zeros((n_nodes, 2))
    node_kind = np.full(n_nodes, CHAIN, dtype=object)
    node_part = np.zeros(n_nodes, dtype=int)
    paths = []
    next_id = len(key_ids)
    for b, pts in zip(raw, smooth):
        a, z = key_ids[(b.part, b.key[0])], key_ids[(b.part, b.key[1])]
        ids = np.concatenate([[a], np.arange(next_id, next_id + len(pts) - 2), [z]]).astype(int)
        next_id += len(pts) - 2
        node_xy[ids] = pts
        node_kind[[a, z]] = b.kinds
        node_part[ids] = b.part
        paths.append(ids)

    # The exact inscribed radius: distance to the unsimplified boundary of the point's part.
    node_r = np.zeros(n_nodes)
    for part_index, part in enumerate(parts):
        sel = np.flatnonzero(node_part == part_index)
        if len(sel):
            node_r[sel] = shapely.distance(shapely.points(node_xy[sel]), part.boundary)

    graph = nx.Graph()
    graph.add_nodes_from((i, {"xy": node_xy[i].copy(), "radius": float(node_r[i]), "kind": str(node_kind[i]),
                              "part": int(node_part[i])}) for i in range(n_nodes))
    branches: list[Branch] = []
    for idx, (b, ids) in enumerate(zip(raw, paths)):
        pts = node_xy[ids]
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        graph.add_edges_from((int(u), int(v), {"branch": idx, "length": float(d)})
                             for u, v, d in zip(ids[:-1], ids[1:], seg))
        branches.append(Branch(index=idx, nodes=tuple(int(i) for i in ids), points=pts, radius=node_r[ids],
                               start_kind=b.kinds[0], end_kind=b.kinds[1], length=float(seg.sum()),
                               part=b.part))
    return MedialAxis(graph=graph, branches=branches, cycles=_cycles(branches), polygon=polygon, config=cfg)


def _signed_area(pts: np.ndarray) -> float:
    x, y = pts[:, 0], pts[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _cycles(branches: list[Branch]) -> list[Cycle]:
    """Bounded faces of the (planar) branch graph, found by a half-edge face walk; a face with
    positive area is a cycle, and branches walked both ways in it (dangling trees) are dropped."""
    if not branches:
        return []
    # Half-edge h = 2*b (+1, start->end) or 2*b+1 (-1, end->start).
    origin, target, angle = [], [], []
    for b in branches:
        p = b.points
        for o, t, d in ((b.start_node, b.end_node, p[1] - p[0]), (b.end_node, b.start_node, p[-2] - p[-1])):
            origin.append(o)
            target.append(t)
            angle.append(math.atan2(d[1], d[0]))
    origin, target, angle = np.array(origin), np.array(target), np.array(angle)
    # Outgoing half-edges at each node in counter-clockwise order.
    order = np.lexsort((angle, origin))
    pos = np.empty(len(order), dtype=int)
    pos[order] = np.arange(len(order))
    first = {}
    count = {}
    for rank, h in enumerate(order):
        first.setdefault(origin[h], rank)
        count[origin[h]] = count.get(origin[h], 0) + 1

    def next_half(h: int) -> int:
        twin = h ^ 1
        v = origin[twin]
        # The edge just clockwise of the twin keeps the face on the left: faces run CCW.
        rank = first[v] + (pos[twin] - first[v] - 1) % count[v]
        return int(order[rank])

    seen = np.zeros(len(origin), dtype=bool)
    cycles = []
    for h0 in range(len(origin)):
        if seen[h0]:
            continue
        face = []
        h = h0
        while not seen[h]:
            seen[h] = True
            face.append(h)
            h = next_half(h)
        pts = np.concatenate([_half_points(branches, h)[:-1] for h in face])
        area = _signed_area(pts)
        if area <= 0:
            continue
        walked = np.bincount([h >> 1 for h in face], minlength=len(branches))
        face = [h for h in face if walked[h >> 1] == 1]
        if not face:
            continue
        start = int(np.argmin([h >> 1 for h in face]))
        face = face[start:] + face[:start]
        pts = np.concatenate([_half_points(branches, h)[:-1] for h in face])
        rad = np.concatenate([_half_radius(branches, h)[:-1] for h in face])
        closed = np.vstack([pts, pts[:1]])
        cycles.append(Cycle(branches=tuple(h >> 1 for h in face),
                            directions=tuple(-1 if h & 1 else 1 for h in face),
                            points=pts, radius=rad, length=_path_length(closed), area=_signed_area(pts)))
    cycles.sort(key=lambda c: c.branches)
    return cycles


def _half_points(branches, h):
    p = branches[h >> 1].points
    return p[::-1] if h & 1 else p


def _half_radius(branches, h):
    r = branches[h >> 1].radius
    return r[::-1] if h & 1 else r


# ----------------------------------------------------------------------------------------
# plotting


def plot_medial_axis(ax, ma: MedialAxis, *, show_polygon: bool = True, show_radius: bool = False,
                     color: str | None = None):
    """Draw the polygon, the branches, junctions (squares) and ends (dots) on a matplotlib
    Axes, in mm; with ``show_radius`` the branch points are coloured by inscribed radius.
    Returns ``ax``. Matplotlib is imported only here."""
    import matplotlib.pyplot as plt  # noqa: F401  (deferred: geometry must not need it)

    if show_polygon:
        for part in _polygon_parts(ma.polygon):
            for ring in [part.exterior, *part.interiors]:
                x, y = ring.xy
                ax.plot(x, y, color="0.3", lw=0.8)
    cmap = plt.get_cmap("tab10")
    for b in ma.branches:
        ax.plot(b.points[:, 0], b.points[:, 1], color=color or cmap(b.index % 10), lw=1.5)
        if show_radius:
            ax.scatter(b.points[:, 0], b.points[:, 1], c=b.radius, s=4, cmap="viridis", zorder=3)
    for nodes, marker in ((ma.junctions(), "s"), (ma.ends(), "o")):
        if nodes:
            xy = np.array([ma.xy(n) for n in nodes])
            ax.plot(xy[:, 0], xy[:, 1], marker, color="k", ms=4, ls="none", zorder=4)
    ax.set_aspect("equal")
    return ax
