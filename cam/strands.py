"""Strands: the ordered, printable roads that ordering hands to G-code and metrics."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

FIBER = "fiber"
PLASTIC = "plastic"

#: What a road is for (``Strand.role``): fiber, the plastic walls (outer first), gap fill, plastic infill
#: printed in the planner's place (short fiber strands, layers without fiber), and solid floors/roofs.
ROLES = ("fiber", "external_perimeter", "perimeter", "gap_fill", "infill", "floor", "roof")


@dataclass
class Strand:
    """One continuous deposition, printed without a cut.

    Attributes:
        points: (M, 2) polyline in the part's XY, mm, in printing order.
        kind: ``"fiber"`` (continuous fiber, ends with a cut) or ``"plastic"``
            (matrix only, no cut).
        closed: the polyline returns to its first point (the last point is not
            repeated in ``points``).
        connections: indices into ``points`` where the strand passes from one
            offset to the next (turns), for reporting and previews.
        source: free-form provenance, e.g. ``"family 3 offsets -2..2"`` or the
            planner name; never parsed.
        continues_to_next_layer: the strand carries on into the next layer
            without a cut (a Z step while extruding).
        width: road width of this strand, mm (> 0); None means the process road
            width. Gap fill (:mod:`cam.gapfill`) sets it on its variable-width
            plastic roads; metrics and G-code honour it.
        role: what the road is for (:data:`ROLES`); None: derived from ``kind`` and ``source``
            (:attr:`printed_role`), so planners and old code paths need not set it.
    """

    points: np.ndarray
    kind: str = FIBER
    closed: bool = False
    connections: list[int] = field(default_factory=list)
    source: str = ""
    continues_to_next_layer: bool = False
    width: float | None = None
    role: str | None = None

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=float).reshape(-1, 2)
        if self.kind not in (FIBER, PLASTIC):
            raise ValueError(f"strand kind must be {FIBER!r} or {PLASTIC!r}, not {self.kind!r}")
        if self.width is not None:
            width = float(self.width)
            if not (width > 0 and math.isfinite(width)):
                raise ValueError(f"strand width must be > 0 mm, not {self.width!r}")
            self.width = width
        if self.role is not None and self.role not in ROLES:
            raise ValueError(f"strand role must be one of {', '.join(ROLES)}, not {self.role!r}")

    @property
    def printed_role(self) -> str:
        """:attr:`role`, or derived when None: fiber for a fiber strand, gap fill for plastic whose
        ``source`` starts with "gap fill" (:mod:`cam.gapfill`), infill for other plastic. A fiber role on
        a strand printed plastic (short strand, layer without fiber) reads infill."""
        if self.role is not None and not (self.role == FIBER and self.kind == PLASTIC):
            return self.role
        if self.kind == FIBER:
            return FIBER
        return "gap_fill" if self.source.startswith("gap fill") else "infill"

    def road_width(self, default: float) -> float:
        """This strand's road width in mm: :attr:`width`, or ``default`` (the process road width, mm)."""
        return default if self.width is None else self.width

    def path(self) -> np.ndarray:
        """The polyline as printed, (M or M+1, 2) mm: closed strands repeat their start."""
        if self.closed and len(self.points) > 1:
            return np.vstack([self.points, self.points[:1]])
        return self.points

    @property
    def length(self) -> float:
        """Printed length in mm."""
        p = self.path()
        return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) if len(p) > 1 else 0.0

    @property
    def start(self) -> np.ndarray:
        return self.points[0]

    @property
    def end(self) -> np.ndarray:
        return self.points[0] if self.closed else self.points[-1]
