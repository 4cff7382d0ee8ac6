"""The G-code writer's input and output: layers of strands in, text and its accounting out.

:class:`LayerToolpath` is one layer's strands (mm, part XY) with its z and height (mm);
:class:`GcodeStats` and :class:`LayerStats` count lines, lengths (mm), filament E (mm) and time (s).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from cam.strands import Strand


@dataclass
class LayerToolpath:
    """One layer's ordered strands.

    Attributes:
        index: layer number (0 = first layer, printed at ``first_layer_speed``).
        z: mid-layer height in mm from the part's lowest point (as in ``geometry.slicing.Layer``).
        height: layer thickness in mm.
        strands: strands in printing order (part XY, mm).
    """

    index: int
    z: float
    height: float
    strands: list[Strand] = field(default_factory=list)

    @property
    def z_top(self) -> float:
        """Top of the layer in mm from the part's lowest point: the nozzle height while printing it."""
        return self.z + self.height / 2.0

    @classmethod
    def from_layer(cls, layer: Any, strands: Sequence[Strand]) -> LayerToolpath:
        """From a ``geometry.slicing.Layer`` (index, z mid-layer mm, height mm) and its strands."""
        return cls(int(layer.index), float(layer.z), float(layer.height), list(strands))


@dataclass
class LayerStats:
    """What one layer's G-code contains (lengths mm, E mm of filament)."""

    index: int
    z_top: float
    strands: int = 0
    cuts: int = 0
    extruded_length: float = 0.0
    travel_length: float = 0.0
    e: float = 0.0


@dataclass
class GcodeStats:
    """Accounting of a written program (lengths mm, volume mm³, E mm of filament).

    ``strands`` counts printed strands (a run chained across layers counts once per layer),
    ``cuts`` the cut sequences emitted, ``plastic_fallback`` short fiber strands printed without
    fiber, ``dropped`` strands not printed (short under the ``drop`` policy, or empty),
    ``continuations`` layer changes made while extruding, ``continuations_refused`` requests that
    were printed with a cut instead (machine disallows, no fiber strand to join, or the join longer
    than 2·r_min). ``extruded_length`` includes continuation joins; ``e_total`` excludes
    retract/unretract pairs (they cancel).
    """

    layers: int = 0
    strands: int = 0
    fiber_strands: int = 0
    plastic_strands: int = 0
    cuts: int = 0
    plastic_fallback: int = 0
    dropped: int = 0
    dropped_length: float = 0.0
    continuations: int = 0
    continuations_refused: int = 0
    tool_changes: int = 0
    extruded_length: float = 0.0
    travel_length: float = 0.0
    road_volume: float = 0.0
    e_total: float = 0.0
    per_layer: list[LayerStats] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class GcodeProgram:
    """The G-code text and its accounting."""

    text: str
    stats: GcodeStats
