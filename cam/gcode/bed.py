"""Where the toolpath goes on the bed (:func:`placement`, mm: centred, or ``machine.placement_offset``)
and the checks that every layer fits the bed and ``machine.max_height``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from cam.gcode.program import LayerToolpath
from cam.gcode.roles import _Item
from cam.process import Process
from geometry.errors import InputError


def placement(layers: Sequence[LayerToolpath], process: Process) -> np.ndarray:
    """The (x, y, z) offset, mm, added to part coordinates in the G-code.

    ``machine.placement = "center"`` centres the XY extent of every layer's strands on the bed
    (rounded to 1 µm so the G-code does not depend on float noise) and takes Z from
    ``machine.placement_offset``; ``"offset"`` is ``machine.placement_offset`` as given.
    """
    mach = process.machine
    off = np.asarray(mach.placement_offset, dtype=float).copy()
    if mach.placement == "center":
        pts = [s.points for layer in layers for s in layer.strands if len(s.points)]
        if pts:
            xy = np.vstack(pts)
            mid = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
            lo, hi = (np.asarray(v, dtype=float) for v in mach.reachable())
            off[:2] = np.round(0.5 * (lo + hi) - mid, 3)
        else:
            off[:2] = 0.0
    return off


def _check_layers(layers: Sequence[LayerToolpath], process: Process, off: np.ndarray,
                  plan: list[list[_Item]] | None = None) -> None:
    """Raise InputError for bad layer heights/tops or any point off the bed after ``off`` (x, y, z mm)
    and, on a two-tool machine, the offset of the tool printing it (``plan`` says which)."""
    mach = process.machine
    bx, by = mach.bed_size
    prev = -math.inf
    for li, layer in enumerate(layers):
        if not layer.height > 0:
            raise InputError(None, f"layer {layer.index}: height must be > 0 mm, not {layer.height:g}")
        if process.process.cross_section == "stadium" and layer.height > process.process.road_width:
            raise InputError(None, f"layer {layer.index}: height {layer.height:g} mm exceeds process.road_width "
                                   f"{process.process.road_width:g} mm (stadium cross-section)")
        top = layer.z_top + off[2]
        if top <= prev:
            raise InputError(None, f"layer {layer.index}: top z {top:.3f} mm is not above the previous layer's")
        if top - layer.height < -1e-6:
            raise InputError(None, f"layer {layer.index}: bottom z {top - layer.height:.3f} mm is below the bed")
        if top + process.process.travel_lift > mach.max_height + 1e-9:
            raise InputError(None, f"layer {layer.index}: z {top:.3f} mm plus travel lift exceeds "
                                   f"machine.max_height {mach.max_height:g} mm")
        prev = top
        if mach.tools and plan is not None:
            pts = [it.strand.points - np.asarray(mach.tool_offset(it.kind)) for it in plan[li] if len(it.strand.points)]
        else:
            pts = [s.points for s in layer.strands if len(s.points)]
        if not pts:
            continue
        xy = np.vstack(pts) + off[:2]
        out = (xy[:, 0] < -1e-9) | (xy[:, 0] > bx + 1e-9) | (xy[:, 1] < -1e-9) | (xy[:, 1] > by + 1e-9)
        if out.any():
            p = xy[int(np.argmax(out))]
            raise InputError(None, f"layer {layer.index}: point ({p[0]:.3f}, {p[1]:.3f}) mm lies outside the bed "
                                   f"[0, {bx:g}] x [0, {by:g}] after placement offset "
                                   f"({off[0]:g}, {off[1]:g}, {off[2]:g}); "
                                   + ("the toolpath is larger than the bed" if mach.placement == "center"
                                      else "adjust machine.placement_offset or use machine.placement = \"center\""))
