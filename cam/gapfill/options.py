""":class:`GapFillOptions` (lengths mm, areas mm²) and the tuning constants of the gap fill's skeleton:
:data:`AXIS_ARC_RATIO` (which Voronoi ridges are the void's axis) and :data:`LEAF_PRUNE_RATIO` (which
leaves are pruned), both dimensionless.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


#: A skeleton ridge is kept when its two generating boundary samples are more than this many times
#: their straight distance apart along the boundary (module docstring, step 3).
AXIS_ARC_RATIO = 1.8
#: A skeleton leaf protruding less than this times its junction's inscribed radius is pruned.
LEAF_PRUNE_RATIO = 0.8
_EPS = 1e-9
_END, _JUNCTION, _LOOP = "end", "junction", "loop"


@dataclass(frozen=True)
class GapFillOptions:
    """Parameters of :func:`fill_gaps`. Lengths mm, areas mm²; None means the default named here.

    road_width: w, the process road width, mm: width of the loops in thick voids and of the given
        strands that carry no width of their own.
    min_width: narrowest plastic road, mm; default 0.4 w. Gaps between ``min_gap`` and this are
        printed this wide.
    max_width: widest plastic road, mm; default 1.5 w. Voids at least 2 w wide get loops of width
        w; between ``max_width`` and 2 w one road of ``max_width`` leaves a thin margin.
    min_gap: stretches of void narrower than this are not filled, mm; default ``min_width`` / 2.
    min_area: void components smaller than this are left, mm²; default w².
    min_length: roads (a loop, or a connected network of medial-axis pieces) shorter than this are
        dropped, mm; default 2 w.
    width_step: plastic widths are multiples of this, mm (0.05).
    piece_length: a medial-axis road is cut into pieces of about this length, each of its own
        width, mm; default w.
    resolution: boundary sample spacing of the medial axis, mm; default ``min_width`` / 2, so the
        narrowest road's gap is resolved.
    loops: lay contour-parallel loops in voids at least 2 w wide (False: medial-axis roads only).
    """

    road_width: float = 0.9
    min_width: float | None = None
    max_width: float | None = None
    min_gap: float | None = None
    min_area: float | None = None
    min_length: float | None = None
    width_step: float = 0.05
    piece_length: float | None = None
    resolution: float | None = None
    loops: bool = True

    def __post_init__(self) -> None:
        if not (self.road_width > 0 and math.isfinite(self.road_width)):
            raise ValueError(f"gap fill: road_width must be > 0 mm, not {self.road_width!r}")
        r = self.resolved()
        checks = [
            (r.min_width > 0, "min_width must be > 0 mm"),
            (r.max_width >= r.min_width, "max_width must be >= min_width"),
            (0 <= r.min_gap <= r.min_width, "min_gap must be in [0, min_width]"),
            (r.min_area >= 0, "min_area must be >= 0 mm²"),
            (r.min_length >= 0, "min_length must be >= 0 mm"),
            (self.width_step > 0, "width_step must be > 0 mm"),
            (r.piece_length > 0, "piece_length must be > 0 mm"),
            (r.resolution > 0, "resolution must be > 0 mm"),
        ]
        for ok, reason in checks:
            if not ok:
                raise ValueError(f"gap fill: {reason}")

    def resolved(self) -> GapFillOptions:
        """A copy with every None replaced by its default (see the class docstring)."""
        w = float(self.road_width)

        def pick(value, default):
            return float(default if value is None else value)

        min_width = pick(self.min_width, 0.4 * w)
        vals = {
            "min_width": min_width,
            "max_width": pick(self.max_width, 1.5 * w),
            "min_gap": pick(self.min_gap, 0.5 * min_width),
            "min_area": pick(self.min_area, w * w),
            "min_length": pick(self.min_length, 2.0 * w),
            "piece_length": pick(self.piece_length, w),
            "resolution": pick(self.resolution, 0.5 * min_width),
        }
        # Bypass __post_init__: the values are the validated defaults of a validated instance.
        out = object.__new__(GapFillOptions)
        for f in dataclasses.fields(self):
            object.__setattr__(out, f.name, vals.get(f.name, getattr(self, f.name)))
        return out
