"""The plan pipeline: part → layers → families → fitted families → strands → G-code.

Each stage is a plain function in its own module; this module only wires them
together, times them and collects the report. Stages that do not exist yet
are reported as such — the pipeline never invents their output.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from geometry.errors import InputError
from geometry.parts import Part, load_part
from geometry.slicing import Layer, SliceOptions, identical_slices, slice_part

#: Stages of a full plan, in order. ``plan`` runs them as far as they exist.
STAGES = ("load", "slice", "seed", "fit", "order", "gcode")

#: Stages not yet available, with the issue that brings them.
PENDING_STAGES = {
    "seed": "automatic seeding from the medial axis (issue 4)",
    "fit": "NLopt fitting to the field (issue 5)",
    "order": "pruned-graph TSP ordering (issue 6)",
    "gcode": "G-code writing of ordered strands (issue 6)",
}


@dataclass
class Inputs:
    """A part and its orientation field, loaded and checked."""

    part: Part
    field: object | None  # geometry.field.OrientationField
    field_source: str | None


@dataclass
class Plan:
    """What a pipeline run produced.

    Attributes:
        inputs: the loaded part and field.
        layers: the slices, bottom first.
        same_as: for each layer, the first layer with an identical slice.
        stages_run: names of the stages that ran.
        stages_pending: stages that do not exist yet, with what they will do.
        timings: seconds per stage.
        warnings: problems with the result the user must know about.
    """

    inputs: Inputs
    layers: list[Layer]
    same_as: list[int]
    stages_run: list[str] = field(default_factory=list)
    stages_pending: dict[str, str] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def report(self) -> dict:
        """JSON-serialisable report (mm, mm², seconds)."""
        part = self.inputs.part
        b = part.bounds
        return {
            "fiberslice_report": 1,
            "part": {
                "source": Path(part.source).name,
                "kind": part.kind,
                "bounds_mm": [[round(float(v), 4) for v in row] for row in b],
                "height_mm": round(part.height, 4),
                "repaired": list(part.repaired),
            },
            "field": None if self.inputs.field_source is None else Path(self.inputs.field_source).name,
            "layers": [layer.summary() | {"same_slice_as": s} for layer, s in zip(self.layers, self.same_as)],
            "totals": {
                "layers": len(self.layers),
                "distinct_slices": len(set(self.same_as)),
                "dropped_slivers": sum(l.dropped_slivers for l in self.layers),
            },
            "stages_run": list(self.stages_run),
            "stages_pending": dict(self.stages_pending),
            "timings_s": {k: round(v, 3) for k, v in self.timings.items()},
            "warnings": list(self.warnings),
        }


def load_inputs(part_path: str, field_path: str | None = None, too_threshold: float = 0.5) -> Inputs:
    """Load the part and its field; a TOO part brings its own field unless one is given.

    Raises:
        InputError: any problem with either file, or a field that does not
            overlap the part.
    """
    part = load_part(part_path, too_threshold=too_threshold)
    fld, source = None, None
    if field_path is not None:
        from geometry.field import check_overlap, load_field

        fld, source = load_field(field_path), field_path
        outline = part.outline if part.outline is not None else _footprint(part)
        check_overlap(fld, outline, field_path)
    elif part.too is not None:
        from geometry.field import OrientationField

        too = part.too
        fld, source = OrientationField.from_grid(too.x, too.y, too.theta, density=too.density, threshold=too_threshold), part_path
    return Inputs(part=part, field=fld, field_source=source)


def _footprint(part: Part):
    """The part's XY shadow (a box is enough to test field overlap)."""
    from shapely.geometry import box

    b = part.bounds
    return box(b[0, 0], b[0, 1], b[1, 0], b[1, 1])


def run_slicing(inputs: Inputs, options: SliceOptions, progress=None) -> Plan:
    """Slice the part; the first stages of every plan."""
    t0 = time.perf_counter()
    layers = slice_part(inputs.part, options)
    same = identical_slices(layers)
    plan = Plan(inputs=inputs, layers=layers, same_as=same, stages_run=["load", "slice"])
    plan.timings["slice"] = time.perf_counter() - t0
    empty = [l.index for l in layers if l.polygon.is_empty]
    if len(empty) == len(layers):
        raise InputError(inputs.part.source, "every layer section is empty")
    if empty:
        plan.warnings.append(f"{len(empty)} empty layer(s): {empty[:10]}")
    slivers = sum(l.dropped_slivers for l in layers)
    if slivers:
        plan.warnings.append(f"dropped {slivers} sliver region(s) below {options.sliver_area} mm²")
    if progress is not None:
        for layer in layers:
            progress(f"layer {layer.index + 1}/{len(layers)} z={layer.z:.3f} mm: area {layer.polygon.area:.2f} mm², "
                     f"{len(layer.regions)} region(s), {layer.holes} hole(s)")
    return plan


def plan(inputs: Inputs, options: SliceOptions, progress=None) -> Plan:
    """Run every stage that exists, in order, and list the rest as pending."""
    result = run_slicing(inputs, options, progress)
    result.stages_pending = dict(PENDING_STAGES)
    return result
