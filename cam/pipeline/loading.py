"""Before planning: load the part and its field, check the part fits the bed, slice it, and build the contour
field per slice.
"""

from __future__ import annotations

import dataclasses
import time

from cam.pipeline.model import LayerPlan, Plan
from cam.pipeline.options import CONTOUR_CORNER_RADIUS, CONTOUR_FIELD, Inputs
from geometry.errors import InputError
from geometry.parts import Part, load_part
from geometry.slicing import Layer, SliceOptions, identical_slices, slice_part


def load_inputs(part_path: str, field_path: str | None = None, too_threshold: float = 0.5,
                rotate: tuple[float, float, float] | None = None, orient: str | None = None,
                fiber_regions=(), no_fiber_regions=()) -> Inputs:
    """Load the part, turn it (``orient`` then ``rotate`` degrees X, Y, Z: :func:`geometry.placement.orient_part`)
    and load its field; a TOO part brings its own field unless one is given.

    ``fiber_regions`` / ``no_fiber_regions``: paths of mesh or STEP volumes in the part's file coordinates
    (``--fiber-region``, ``--no-fiber-region``), loaded and checked as parts are and turned with the part
    (:func:`geometry.placement.place_like`).

    ``field_path`` is a field file (.npz/.csv), or the keyword ``"contour"`` (:data:`CONTOUR_FIELD`):
    contour-parallel fiber, the field built from each slice by :func:`run_slicing` (so ``field`` stays
    None here). The keyword wins over a file of that name in the working directory; give
    ``./contour`` to read such a file.

    Raises:
        InputError: any problem with either file, or a field that does not
            overlap the part.
    """
    part = load_part(part_path, too_threshold=too_threshold)
    unturned = part
    if rotate is not None or orient is not None:
        from geometry.placement import orient_part

        part = orient_part(part, rotate, orient)
    volumes = [tuple(_region_volume(p, unturned, rotate, orient) for p in paths)
               for paths in (fiber_regions or (), no_fiber_regions or ())]
    fld, source = None, None
    if field_path is not None and str(field_path) == CONTOUR_FIELD:
        source = CONTOUR_FIELD
    elif field_path is not None:
        from geometry.field import check_overlap, load_field

        fld, source = load_field(field_path), field_path
        outline = part.outline if part.outline is not None else _footprint(part)
        check_overlap(fld, outline, field_path)
    elif part.too is not None:
        from geometry.field import OrientationField

        too = part.too
        fld = OrientationField.from_grid(too.x, too.y, too.theta, density=too.density, threshold=too_threshold)
        source = part_path
    return Inputs(part=part, field=fld, field_source=source, fiber_regions=volumes[0], no_fiber_regions=volumes[1])


def _region_volume(path, part: Part, rotate, orient) -> Part:
    """A ``--fiber-region`` volume: loaded as a part (the same checks and repairs), placed as ``part`` is."""
    from pathlib import Path

    from geometry.parts import MESH_SUFFIXES, STEP_SUFFIXES
    from geometry.placement import place_like

    if Path(path).suffix.lower() not in MESH_SUFFIXES + STEP_SUFFIXES:
        raise InputError(path, f"a fiber region must be a mesh or STEP volume ({', '.join(MESH_SUFFIXES + STEP_SUFFIXES)})")
    return place_like(load_part(path), part, rotate, orient)



def contour_layers_field(layers: list[Layer], same_as: list[int], corner_radius: float = CONTOUR_CORNER_RADIUS):
    """Per-layer contour-parallel field (:func:`geometry.field.contour_field`, default grid, convex corners
    rounded over ``corner_radius`` mm) of sliced layers.

    One 2D field per distinct slice (``same_as[i]``: the first layer with layer i's slice), entered at
    every layer's z (mm) so that ``for_z(layer.z)`` returns the layer's own slice's field; empty layers
    take the nearest non-empty one's. Returns a geometry.field.OrientationField.
    """
    from geometry.field import OrientationField, contour_field

    built = {i: contour_field(layers[i].polygon, corner_radius=corner_radius) for i in sorted(set(same_as)) if not layers[i].polygon.is_empty}
    return OrientationField.from_layers([(layer.z, built[first]) for layer, first in zip(layers, same_as)
                                         if first in built])



def _footprint(part: Part):
    """The part's XY shadow (a box is enough to test field overlap)."""
    from shapely.geometry import box

    b = part.bounds
    return box(b[0, 0], b[0, 1], b[1, 0], b[1, 1])



def run_slicing(inputs: Inputs, options: SliceOptions, progress=None,
                contour_corner_radius: float = CONTOUR_CORNER_RADIUS) -> Plan:
    """Slice the part: the first stages of every plan.

    For ``--field contour`` (``inputs.field_source == CONTOUR_FIELD``) this also builds the field:
    ``plan.inputs`` is then a copy of ``inputs`` whose field holds, for every layer z, the
    contour-parallel field of that layer's slice (built once per distinct slice), so the stages'
    ``field.for_z(layer.z)`` need no special case; its convex corners are rounded over
    ``contour_corner_radius`` mm (:func:`plan` passes the fiber's r_min). ``inputs`` itself is not changed (and any field
    it holds is replaced), so one Inputs can be planned under different slice options.
    """
    t0 = time.perf_counter()
    layers = slice_part(inputs.part, options)
    same = identical_slices(layers)
    plan = Plan(inputs=inputs, layers=[LayerPlan(layer) for layer in layers], same_as=same,
                stages_run=["load", "slice"])
    plan.timings["slice"] = time.perf_counter() - t0
    empty = [l.index for l in layers if l.polygon.is_empty]
    if len(empty) == len(layers):
        raise InputError(inputs.part.source, "every layer section is empty")
    if inputs.field_source == CONTOUR_FIELD:
        t1 = time.perf_counter()
        plan.inputs = dataclasses.replace(inputs, field=contour_layers_field(layers, same, contour_corner_radius))
        plan.timings["field"] = time.perf_counter() - t1
        plan.stages_run.append("field")
    if empty:
        plan.warnings.append(f"{len(empty)} empty layer(s): {empty[:10]}")
    gapped = [l for l in layers if l.gap_closed > 0]
    if gapped:
        plan.warnings.append(f"closed open section loops in {len(gapped)} layer(s) (the mesh has holes), widest gap "
                             f"{max(l.gap_closed for l in gapped):.3g} mm")
    left_open = sum(l.open_dropped for l in layers)
    if left_open:
        plan.warnings.append(f"left out {left_open} open section chain(s) wider apart than max_gap {options.max_gap:g} mm")
    slivers = sum(l.dropped_slivers for l in layers)
    if slivers:
        plan.warnings.append(f"dropped {slivers} sliver region(s) below {options.sliver_area} mm²")
    if progress is not None:
        for layer in layers:
            progress(f"slice layer {layer.index + 1}/{len(layers)} z={layer.z:.3f} mm: area {layer.polygon.area:.2f} mm², "
                     f"{len(layer.regions)} region(s), {layer.holes} hole(s)")
    return plan



def check_bed(part: Part, process) -> None:
    """Refuse (InputError) a part the machine cannot print, before any slicing.

    The G-code placement (cam.gcode.placement) centres the toolpath's XY extent on the bed, or adds
    machine.placement_offset to part coordinates; roads lie inside the part, so the part's own extent
    is what must fit: its XY size within the bed (centre), or its offset XY bounds within
    [0, bed] (offset), and its height plus the offset's Z within machine.max_height.
    """
    import numpy as np

    mach = process.machine
    b = part.bounds
    size = b[1] - b[0]
    bx, by = (float(v) for v in mach.bed_size)
    off = np.asarray(mach.placement_offset, dtype=float)
    tol = 1e-6
    rlo, rhi = (np.asarray(v, dtype=float) for v in mach.reachable())
    rx, ry = rhi - rlo  # the bed less the spread of the tool offsets: where every tool reaches
    if size[0] > rx + tol or size[1] > ry + tol:
        reach = f", {rx:g} × {ry:g} mm of it reached by every tool (machine.tools offsets)" if mach.tools else ""
        raise InputError(part.source, f"part is {size[0]:.1f} × {size[1]:.1f} mm, bed is {bx:g} × {by:g} mm "
                         f"(machine.bed_size){reach}")
    if mach.placement == "offset":
        lo, hi = b[0, :2] + off[:2], b[1, :2] + off[:2]
        if (lo < rlo - tol).any() or (hi > rhi + tol).any():
            raise InputError(part.source, f"part spans x {lo[0]:.1f}..{hi[0]:.1f}, y {lo[1]:.1f}..{hi[1]:.1f} mm "
                             f"after machine.placement_offset, bed is {rlo[0]:g}..{rhi[0]:g} × {rlo[1]:g}..{rhi[1]:g} mm"
                             + (" (where every tool reaches)" if mach.tools else ""))
    if size[2] + off[2] > mach.max_height + tol:
        raise InputError(part.source, f"part is {size[2]:.1f} mm tall (plus placement z {off[2]:g} mm), "
                         f"machine.max_height is {mach.max_height:g} mm")
