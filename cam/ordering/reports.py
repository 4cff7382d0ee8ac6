"""What ordering a layer reports: :class:`TurnInfo` per turn and the layer's :class:`OrderingReport`.

Units: mm (lengths, radii), mm² (areas).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class TurnInfo:
    """One passage from an offset to another inside a strand.

    Attributes:
        kind: ``"semicircle"``, ``"omega"`` (loop) or ``"lane"`` (lane change, same direction).
        family: family id; offsets: (from k, to k).
        radius: smallest turning radius of the turn, mm (analytic for arcs; for lanes and sampled
            connections the metrics' windowed estimate, :func:`cam.metrics.turning_radii`).
        reach: how far the turn extends beyond the offsets' end along the road direction, mm
            (0 for lane changes).
        outside: largest distance of the turn's samples outside ``OrderingOptions.boundary``, mm
            (``None`` without a boundary).
        strand: index of the strand in the layer; point: index of the turn's first point.
    """

    kind: str
    family: str
    offsets: tuple[int, int]
    radius: float
    reach: float
    outside: float | None
    strand: int = -1
    point: int = -1


@dataclass
class OrderingReport:
    """Figures of one ordered layer (lengths mm).

    ``strands`` counts continuous depositions, so a layer needs ``strands`` fiber cuts when no strand
    continues into the next layer (the last cut of the layer included): strands = cuts between
    strands + 1. ``edges`` / ``edges_unpruned`` count graph edges by kind. ``connections`` tells per
    connection kind (``semicircle``, ``omega``, ``skip``, ``lane``, ``bridge``, ``join``, ``link``)
    how many the graph offered (``candidates``), why the audit dropped the others (``dropped``:
    ``radius``, ``unreachable``, ``budget`` — priced out of the layer's damage budget —, and
    ``overlap``/``outside`` under the optional per-connection caps) and how many strands use
    (``used``: each saves at most one cut); ``guarded`` whether the budget was spent. ``budget`` (guarded
    only) gives per budget (``overlap`` and ``outside`` mm², ``alignment`` mm of misalignment, see
    :class:`OrderingOptions`) the ``limit`` and what the used connections ``spent``, and the roads' own
    ``reference_f``, ``road_length`` mm, ``slice_area`` and ``deposited_area`` mm², and which ``field``.
    """

    strategy: str
    policy: str
    strands: int
    travel_length: float
    extruded_length: float
    min_radius: float
    edges: dict
    turns: list[TurnInfo] = field(default_factory=list)
    fallback_travels: int = 0
    policies_tried: dict = field(default_factory=dict)
    edges_unpruned: dict | None = None
    unpruned_strands: int | None = None
    unpruned_travel_length: float | None = None
    guarded: bool = False
    connections: dict = field(default_factory=dict)
    budget: dict | None = None

    @property
    def cuts(self) -> int:
        """Cuts between strands within the layer (strands − 1, 0 for an empty layer)."""
        return max(self.strands - 1, 0)

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("strategy", "policy", "strands", "travel_length",
                                           "extruded_length", "min_radius", "edges", "fallback_travels",
                                           "policies_tried", "edges_unpruned", "unpruned_strands",
                                           "unpruned_travel_length", "guarded", "connections", "budget")}
        d["cuts"] = self.cuts
        d["turns"] = {
            "count": len(self.turns),
            "by_kind": {k: sum(t.kind == k for t in self.turns) for k in sorted({t.kind for t in self.turns})},
            "min_radius": min((t.radius for t in self.turns), default=math.inf),
            "max_reach": max((t.reach for t in self.turns), default=0.0),
            "max_outside": max((t.outside for t in self.turns if t.outside is not None), default=None),
        }
        # A layer of straight roads, or one without turns, has radii of inf and budgets without a limit:
        # null in the report (JSON has no inf; writing the report failed on such a layer, issue #18).
        from cam.outputs import finite_or_none

        return finite_or_none(d)
