"""The medial axis as data: node kinds of its graph, :class:`MedialAxisConfig` (every tuning option: sampling
resolution, pruning ratio and protrusion, smoothing, all mm but the ratios), :class:`Branch` (centre line and
inscribed radius r, mm), :class:`Cycle` (branches around a hole) and :class:`MedialAxis`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.base import BaseGeometry

from geometry.errors import InputError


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
