"""How a layer is ordered: :class:`OrderingOptions`, the turn policies and every tuning constant of the stage.

Units: mm and radians. Each constant says in one line what moving it trades.
"""

from __future__ import annotations

from dataclasses import dataclass

from cam.strands import FIBER

#: Turn policies for neighbouring offsets closer than 2·r_min.
POLICIES = ("auto", "loop", "skip", "cut")
#: Alignment f (paper eq. 5) a layer's connections may give up for fewer fiber cuts, by default. Measured on
#: the MBB half-beam, default ``loops,field`` plan (README, "Alignment budget"): 0.01 gave f 0.978, 0.004
#: gives f 0.981 with about as many fiber strands and 3 % less fiber. 0 would give f 0.984 on the MBB but
#: no lane changes: concentric rings would no longer spiral into one strand (tests/test_ordering.py).
DEFAULT_ALIGNMENT_BUDGET = 0.004
#: Overlap the guarded connections may add, share of the slice area: more buys fewer cuts with fiber laid twice.
DEFAULT_OVERLAP_BUDGET = 0.03
#: Area the guarded connections may add outside the slice, share of the deposited area: more buys fewer cuts
#: with fiber beyond the part. 0: fiber never leaves the part (issue 19). At 0.02 the MBB's `branches` layers
#: turned lanes back in semicircles up to 3 mm beyond its edges; at 0 the default plan prints 25.1 fiber
#: strands per layer instead of 25.3, fiber share 0.715 instead of 0.727, outside 0.020 instead of 0.031.
DEFAULT_OUTSIDE_BUDGET = 0.0
#: Relative slack on r_min when deciding whether a turn is tight (numerical, 1 %): more admits turns a little
#: tighter than r_min, less reads sampling noise as a violation.
RADIUS_SLACK = 0.01
#: A road may continue another through a node only if their directions differ by less than 60° (cos 0.5):
#: lower carries strands round sharper corners, higher cuts them there.
_COS_CONTINUE = 0.5
#: Travel graphs with more travel nodes than this keep travel edges as counts only: memory (n²/2 edges)
#: against a graph that lists them for inspection (the walk reads node positions, never travel edges).
MAX_MATERIALIZED_TRAVEL_NODES = 400
#: mm: linked knots' offsets closer than this are one node: larger merges knots that are merely near, smaller
#: splits a shared knot over rounding noise.
_MERGE_TOL = 1e-6
#: Guard against dividing by a zero length (numerical, not a tuning constant).
_EPS = 1e-12
#: Default ``stagger``, road widths w: how far apart along the road two piece ends a U-turn joins may lie;
#: more joins raggeder ends (the shorter piece prolonged straight) for fewer cuts.
STAGGER_WIDTHS = 1.5
#: Default ``bridge_length``, w: how far a piece may be prolonged to a knot shared with another family; more
#: bridges families for fewer cuts, printing over road the seeding cut away.
BRIDGE_WIDTHS = 6.0
#: Default ``join_gap``, w: widest gap between two pieces of one offset a join prints over; more joins for
#: fewer cuts, filling gaps the seeding left.
JOIN_WIDTHS = 2.0
#: Default ``link_length`` with r_min, in r_min: longest head-on cubic between piece ends; more links for fewer
#: cuts, with longer connector road off the field.
LINK_RADII = 2.0
#: Default ``link_length`` without r_min, in w (the widest family's): as :data:`LINK_RADII`.
LINK_WIDTHS = 4.0


@dataclass
class OrderingOptions:
    """How a layer is ordered. Lengths mm.

    Attributes:
        r_min: minimum turning radius of the fiber, mm; ``None`` leaves turns unconstrained (the
            paper's plain ordering: every U-turn is a semicircle between neighbouring offsets).
        turn_policy: ``"auto"``, ``"loop"``, ``"skip"`` or ``"cut"`` for neighbours closer than
            2·r_min (see :mod:`cam.ordering.connectors`).
        pruned: use the paper's pruned travel nodes (``False``: every node is a travel node).
        chord_tol: largest distance between the sampled polyline and the spline/arc, mm.
        boundary: optional shapely (Multi)Polygon of the slice; turns are reported with their
            distance outside it and ``"auto"`` prefers the policy that leaves it least.
        start_point: where the nozzle is before the layer (the walk starts at the viable node
            nearest to it); default the lower-left corner of the nodes' bounding box.
        compare_unpruned: also order the unpruned graph and put its result in the report (opt-in: it orders
            the layer a second time for figures only the pruning's tests and ``tools/bench_ordering.py`` read).
        max_starts: :class:`ImprovedTSP` tries at most this many start nodes.
        kind: strand kind to emit, ``"fiber"`` or ``"plastic"``.
        use_spans: families with ``tags["spans"]`` (kept pieces from :mod:`cam.seeding`) are printed
            only along their pieces (``False``: whole offsets, as for families without spans).
        stagger: largest along-road offset, mm, between two piece ends joined by a U-turn (the shorter
            piece is prolonged straight by up to this much); default 1.5·w of the family.
        bridge_length: longest stretch of offset, mm, a piece may be prolonged to reach a knot it shares
            with another family (a *bridge* into that family); default 6·w of the family.
        join_gap: longest gap, mm, between consecutive pieces of one offset that a *join* prints over
            (the offset itself is printed across the gap); default 2·w.
        link_length: longest *link*, mm: a smooth cubic from a piece end to the start of another
            piece (any family) that it meets nearly head-on; default 2·r_min (4·w without r_min).
        guard: audit every candidate connection before the walk and spend the layer's damage budget
            (``budget_*``) on them: each connection is priced by what its own road adds (overlap with
            other roads and with itself, area outside ``boundary``, misalignment), connections are
            admitted cheapest first and the walk keeps the most that fit the budget together (their
            roads' overlap with each other included); every connection also keeps r_min (−1 %).
            Default (``None``): on for ``"auto"``, off for an explicit policy, whose radius rule is
            still audited.
        max_connection_overlap: optional cap, mm², on the area one connection may share with roads
            other than the two it joins (and with itself); a connection above it is dropped whatever
            the budget. Default ``None``: no cap, the budget alone decides.
        max_connection_outside: optional cap, mm², on one connection's road outside ``boundary``.
        budget_overlap: with ``guard``, the overlap the connections may add to the layer, as a fraction
            of the slice area (``boundary``; without it, of the roads' own area) — the figure
            :func:`cam.metrics.coverage` reports, roads of width w; default 0.03; ``None``: unlimited.
        budget_outside: with ``guard``, the share of the deposited area the connections may add
            outside ``boundary`` (:func:`cam.metrics.coverage`'s ``outside``); default 0: none.
        budget_alignment: with ``guard``, how much the connections may lower the alignment f (paper
            eq. 5, :func:`cam.metrics.alignment`) of the roads; default :data:`DEFAULT_ALIGNMENT_BUDGET`
            (0.004). A U-turn is about (1 − 2/π)·π·r ≈ 1.1·r mm of misalignment, so 0.004 allows roughly
            one per 275·r mm of road:
            on short serpentines ``None`` (or ``guard=False``) keeps the paper's turns.
        field: orientation field (``direction(xy) -> (N, 2)``) the alignment budget is measured in;
            default ``None``: the direction of the nearest road (the roads follow the field).
        drop_outside: with ``guard``, a connection other than a lane whose own road lays more outside
            ``boundary`` than the whole outside budget is dropped (reason ``budget``) before its overlap
            is priced: no walk within the budget can use it. False: priced and left to the budget's
            search, which gives it up anyway (slower; the search may then stop at another prefix).
    """

    r_min: float | None = None
    turn_policy: str = "auto"
    pruned: bool = True
    chord_tol: float = 0.01
    boundary: object | None = None
    start_point: tuple[float, float] | None = None
    compare_unpruned: bool = False  # True: the report's unpruned figures, for about a quarter more ordering time
    max_starts: int = 64
    kind: str = FIBER
    use_spans: bool = True
    stagger: float | None = None
    bridge_length: float | None = None
    join_gap: float | None = None
    link_length: float | None = None
    guard: bool | None = None
    max_connection_overlap: float | None = None
    max_connection_outside: float | None = None
    budget_overlap: float | None = DEFAULT_OVERLAP_BUDGET
    budget_outside: float | None = DEFAULT_OUTSIDE_BUDGET
    budget_alignment: float | None = DEFAULT_ALIGNMENT_BUDGET
    field: object | None = None
    drop_outside: bool = True  # True: hopeless connections skip the pricing and the budget's search (faster)

    def __post_init__(self) -> None:
        if self.turn_policy not in POLICIES:
            raise ValueError(f"turn_policy must be one of {POLICIES}, not {self.turn_policy!r}")
        if self.r_min is not None and not self.r_min > 0:
            raise ValueError(f"r_min must be > 0 mm, not {self.r_min}")
        if not self.chord_tol > 0:
            raise ValueError(f"chord_tol must be > 0 mm, not {self.chord_tol}")
        for name in ("budget_overlap", "budget_outside", "budget_alignment"):
            if getattr(self, name) is not None and not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, not {getattr(self, name)}")
