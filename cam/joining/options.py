"""How strands are joined after ordering: :class:`JoinOptions` and every tuning constant of the stage.

Units: mm. Each constant says in one line what moving it trades.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Default price of one fiber cut, in mm of fully misaligned road (∫(1 − |t·v|) ds over the connector) or of
#: fiber: a cut is worth the default fiber.min_strand_length, the shortest strand that pays for its cut. A
#: join that saves a cut is made when its connector costs less (a U-turn semicircle of radius r costs about
#: 1.14·r, 3.4 mm at r_min 3); short pieces start a new strand when its fiber exceeds this. Higher: fewer
#: new strands (fewer cuts, less fiber); lower: more fiber in more strands; 0 joins nothing.
DEFAULT_CUT_COST = 30.0
#: Ends farther apart than this many r_min (or road widths, without r_min) are not joined: more finds
#: joins across wider nodes, at more candidate connectors to try (time grows with its square).
REACH_RADII = 4.0
#: Each end is tried against this many nearest other ends (within reach): more finds joins past closer
#: ends that fail, at proportionally more connectors to try.
NEAREST_ENDS = 6
#: The least reach, in road widths w (and the reach without r_min): as :data:`REACH_RADII`.
REACH_WIDTHS = 8.0
#: A connector longer than this many reaches is not tried: longer ones wander through the part.
MAX_LENGTH_REACHES = 3.0
#: Connectors turn at r_min times this: a margin over the fiber's limit for the sampled path and the
#: radius check (the ordering's 1 % slack, doubled).
RADIUS_MARGIN = 1.02
#: A connector's centre line keeps at least this many w from every other road's: less admits joins
#: over roads already laid (fiber on fiber), more refuses joins through tight nodes. 0.88 is the
#: seeding's overlap tolerance (12 %).
CLEARANCE_WIDTHS = 0.88
#: The connector's centre line stays this many w inside the region: less lets it bulge to the edge.
EDGE_WIDTHS = 0.4
#: Along its own strand, the first this-many w next to the joined end do not count as overlap (the
#: connector starts there).
OWN_END_WIDTHS = 2.0
#: The shortest this-many Dubins words of each pair are priced and tried (of six): the longer ones loop
#: round and seldom fit between roads; more finds a few more joins, each word costing a sampling pass.
WORDS_TRIED = 3
#: Sampling step of connectors and roads for the clearance test, mm: smaller is exact, slower.
SAMPLE_STEP = 0.25
#: End headings are read over the last this-many mm of a strand: longer smooths sampling noise,
#: shorter follows a road that bends at its end (the junction check below catches what it misses).
TANGENT_LENGTH = 0.2
#: Strand points on each side of a junction its turning-radius check covers: more catches kinks farther in.
JUNCTION_POINTS = 4
#: An end closer than this many w to the region's edge, heading out of it, is at a free edge.
FREE_EDGE_WIDTHS = 1.5
#: A free-edge end may be cut back by these many max(connector radius, w) so a turn-back fits inside the
#: part (a road ends w/2 from the edge; the turn needs its radius and 0.4 w more): more depths find more
#: turn-backs, each costing its cut-back fiber (left to the gap fill) and a search.
TRIM_DEPTHS = (1.0,)
#: Price of one mm of fiber cut back, in mm of misaligned connector: higher keeps fiber to the edge
#: rather than turning back.
TRIM_PRICE = 1.0


@dataclass(frozen=True)
class JoinOptions:
    """How a layer's strands are joined (:func:`cam.joining.join_strands`). Lengths mm.

    Attributes:
        cut_cost: price of one fiber cut in mm of misaligned connector (see :data:`DEFAULT_CUT_COST`);
            0 turns joining off.
        r_min: minimum turning radius of the fiber, mm; None: connectors turn at ``road_width``.
        road_width: road width w, mm.
        min_fiber_length: a chain shorter than this prints plastic (the short-strand rule,
            max(fiber.dead_length, fiber.min_strand_length)); joins inside such a chain are undone.
        reach: farthest end-to-end distance a join spans, mm; default :data:`REACH_RADII`·r_min.
    """

    cut_cost: float = DEFAULT_CUT_COST
    r_min: float | None = None
    road_width: float = 0.9
    min_fiber_length: float = 0.0
    reach: float | None = None

    def __post_init__(self) -> None:
        if not self.cut_cost >= 0:
            raise ValueError(f"cut_cost must be >= 0 mm, not {self.cut_cost}")
        if not self.road_width > 0:
            raise ValueError(f"road_width must be > 0 mm, not {self.road_width}")

    @property
    def radius(self) -> float:
        """Turning radius of every connector, mm."""
        return (self.r_min if self.r_min else self.road_width) * RADIUS_MARGIN

    @property
    def reach_mm(self) -> float:
        if self.reach is not None:
            return float(self.reach)
        # a small r_min still needs a few road widths of reach: lane ends across a node are that far apart
        return max(REACH_RADII * (self.r_min or 0.0), REACH_WIDTHS * self.road_width)
