"""G-code from ordered strands: a small, deterministic builder.

Conventions (all lengths mm, speeds mm/s in parameters, F in mm/min in the output):

- Coordinates: strands are in the part's XY; the placement (:func:`placement`: the toolpath centred
  on the bed, or ``machine.placement_offset``) is added here and only here. G-code Z is the *top* of each layer, ``z_top = layer.z + layer.height / 2`` (``layer.z`` is
  mid-layer from the part's lowest point, so for contiguous layers ``z_top`` is the cumulative sum
  of layer heights), plus the offset's Z.
- E: a road of width w and the layer's height h has cross-section A (rectangle w·h or stadium
  (w − h)·h + π h²/4, ``process.cross_section``); w is the strand's own ``width`` when set
  (variable-width plastic gap fill) and ``process.road_width`` otherwise. A stadium needs w ≥ h: a
  strand narrower than the layer height is extruded as an ellipse π·w·h/4, which meets the stadium
  at w = h, so E never grows as a road narrows (:func:`strand_road_area`). A move of XY length L extrudes
  ``A · L / (π d²/4) · extrusion_multiplier`` mm of filament. Absolute E (M82, ``G92 E0`` at each
  layer) or relative E (M83); the writer emits exactly one of M82/M83 and templates may not.
  Retraction is ``G1 E-r`` / ``G1 E+r`` around travels, so in absolute mode the E register only
  goes back by a retraction that the next unretract restores.
- Fiber cut: for each fiber run (a strand, or strands chained across layers by
  ``continues_to_next_layer``) of length L the cut sequence is emitted at arc length
  L − ``fiber.dead_length`` (the path is split exactly there), so the fiber, cut ``dead_length``
  upstream of the nozzle, ends where the run ends. Runs shorter than
  max(dead_length, min_strand_length) follow ``fiber.short_strand_policy``.
- Paths: G1 polylines decimated so no dropped point is farther than ``chord_tolerance`` from the
  emitted path, or with ``process.arcs`` circular arcs (G2/G3 with I J) fitted to runs of points
  within the tolerance.
- Travels: retract, lift, G0 XY, lower, unretract. Between consecutive pieces of one variable-width
  plastic road (the next plastic strand, one of the two with its own ``width``, starts where this
  one ends) there is no retraction and no travel. Comments ``;LAYER_CHANGE``, ``;LAYER:n``,
  ``;Z:z``, ``;HEIGHT:h``, ``;TYPE:<role>``, ``;WIDTH:w`` (the strand's road width) for
  PrusaSlicer/Cura viewers; the role names are PrusaSlicer's (:data:`GCODE_TYPES`), so its viewer
  colours and filters them; Cura shows every road whatever the name.
- Formatting is fixed (X Y Z I J 3 decimals, E 5 decimals, F integer), so identical inputs give
  identical bytes.

Public API: :func:`build_gcode` → :class:`GcodeProgram`, :func:`write_gcode`, :func:`write_gcode_file`,
:class:`LayerToolpath`, :class:`LayerStats`, :class:`GcodeStats`, :func:`placement`, :func:`printed_kinds`,
:func:`strand_road_area`, :func:`gcode_type`, :data:`GCODE_TYPES`, and the polyline tools
:func:`cumulative_length`, :func:`split_polyline`, :func:`simplify_polyline`, :func:`simplify_polylines`,
:func:`polyline_from_curve`, :func:`fit_arcs`, :func:`sample_arc`.

The modules, each importing only those above it:

- :mod:`~cam.gcode.program`: the input and output types (:class:`LayerToolpath`, :class:`LayerStats`,
  :class:`GcodeStats`, :class:`GcodeProgram`);
- :mod:`~cam.gcode.polylines`: arc length, splitting, decimation within a chord tolerance, curve sampling;
- :mod:`~cam.gcode.arcs`: circular arcs (G2/G3) fitted to polylines, :data:`MAX_ARC_RADIUS`, :data:`MAX_ARC_SWEEP`;
- :mod:`~cam.gcode.roles`: what prints as fiber or plastic, per tool, with which ``;TYPE:`` name
  (:data:`GCODE_TYPES`) and E cross-section;
- :mod:`~cam.gcode.bed`: the placement on the bed and the bed and height checks;
- :mod:`~cam.gcode.writer`: the fixed-format line writer, travels, tool changes, paths as G1/G2/G3
  (:data:`LINE_ROUNDING`, :data:`ARC_ROUNDING`);
- :mod:`~cam.gcode.build`: :func:`build_gcode`, :func:`write_gcode`, :func:`write_gcode_file`.
"""

from __future__ import annotations

from cam.gcode.arcs import MAX_ARC_RADIUS, MAX_ARC_SWEEP, PathMove, fit_arcs, sample_arc
from cam.gcode.bed import placement
from cam.gcode.build import build_gcode, write_gcode, write_gcode_file
from cam.gcode.polylines import cumulative_length, polyline_from_curve, simplify_polyline, simplify_polylines, split_polyline
from cam.gcode.program import GcodeProgram, GcodeStats, LayerStats, LayerToolpath
from cam.gcode.roles import GCODE_TYPES, gcode_type, printed_kinds, strand_road_area
from cam.gcode.writer import ARC_ROUNDING, LINE_ROUNDING

__all__ = [
    "LayerToolpath",
    "LayerStats",
    "GcodeStats",
    "GcodeProgram",
    "cumulative_length",
    "split_polyline",
    "simplify_polyline",
    "simplify_polylines",
    "polyline_from_curve",
    "MAX_ARC_RADIUS",
    "MAX_ARC_SWEEP",
    "PathMove",
    "fit_arcs",
    "sample_arc",
    "GCODE_TYPES",
    "strand_road_area",
    "printed_kinds",
    "gcode_type",
    "placement",
    "LINE_ROUNDING",
    "ARC_ROUNDING",
    "build_gcode",
    "write_gcode",
    "write_gcode_file",
]
