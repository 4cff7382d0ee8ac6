"""The paper's §3.3 comparison: the spline planner against the streamline and Poisson baselines.

Every planner runs through the same pipeline, metrics and G-code accounting,
so the table compares toolpaths, not implementations of the metrics.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass

import numpy as np

from cam.pipeline import PLANNERS, Plan, PlanOptions, plan
from cam.strands import FIBER, Strand

#: Table columns: (key, header, format). Per-layer figures are means over layers.
COLUMNS = (
    ("planner", "planner", "{}"),
    ("alignment", "alignment f", "{:.4f}"),
    ("strands_per_layer", "strands / layer", "{:.1f}"),
    ("fiber_strands_per_layer", "fiber strands / layer", "{:.1f}"),
    ("fiber_mm_per_layer", "fiber mm / layer", "{:.0f}"),
    ("fiber_strands_at_r_min_per_layer", "fiber strands / layer cut at r_min", "{:.1f}"),
    ("fiber_mm_at_r_min_per_layer", "fiber mm / layer cut at r_min", "{:.0f}"),
    ("void_planned", "void of the roads", "{:.3f}"),
    ("void", "void after gap fill", "{:.3f}"),
    ("overlap", "overlap", "{:.3f}"),
    ("outside", "outside", "{:.3f}"),
    ("min_turning_radius_mm", "min radius (mm)", "{:.2f}"),
    ("seconds", "planning time (s)", "{:.2f}"),
)


def fiber_within_radius(strands: list[Strand], r_min: float, min_length: float) -> tuple[int, float]:
    """The fiber strands a layer needs when every turn tighter than ``r_min`` is cut.

    A continuous fiber cannot turn tighter than r_min: a planner that ignores it (the paper's
    baselines) needs a cut wherever its road does. Each fiber strand is split at the vertices whose
    turning radius (:func:`cam.metrics.turning_radii`) is below ``r_min`` (the ordering's
    ``RADIUS_SLACK``, 1 %); the pieces at least ``min_length`` long carry fiber, shorter ones would print
    plastic (the short-strand rule, ``fiber.shortest_strand``). Strands are judged one by one: a fiber run
    the writer carries on into the next layer (``continues_to_next_layer``) is longer than its strand
    here, so the count can read below the report's ``fiber_strands`` there.

    Args:
        strands: a layer's roads; only ``kind == "fiber"`` ones are counted.
        r_min: minimum turning radius, mm.
        min_length: shortest fiber strand, mm.

    Returns:
        (fiber strands, their length in mm).
    """
    from cam.metrics import turning_radii
    from cam.metrics.paths import _clean_path
    from cam.ordering import RADIUS_SLACK

    count, total = 0, 0.0
    for s in strands:
        if s.kind != FIBER or len(s.points) < 2:
            continue
        path = _clean_path(np.asarray(s.points, dtype=float), s.closed)  # the vertices turning_radii reads
        radii = turning_radii(path, s.closed)
        verts = path[:-1] if s.closed and len(path) > 3 else path
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        cuts = np.flatnonzero(radii < r_min * (1.0 - RADIUS_SLACK))
        if len(cuts) == 0:
            pieces = [cum[-1]]
        elif s.closed and len(path) > 3:  # between consecutive cut vertices, round the ring
            pieces = list(np.diff(cum[cuts])) + [cum[-1] - cum[cuts[-1]] + cum[cuts[0]]]
        else:  # the cut vertex ends one piece and starts the next
            pieces = list(np.diff(cum[np.concatenate([[0], cuts, [len(verts) - 1]])]))
        for length in pieces:
            if length >= min_length and length > 0:
                count, total = count + 1, total + float(length)
    return count, total


@dataclass
class CompareRow:
    """One planner's figures, or why it could not run."""

    planner: str
    values: dict
    plan: Plan | None
    note: str = ""


def run_compare(inputs, slice_options, process, planners=PLANNERS, jobs: int = 1, progress=None) -> list[CompareRow]:
    """Plan the same part with each planner; planners whose stages are pending get a note, not numbers."""
    rows = []
    min_fiber = process.fiber.shortest_strand
    for name in planners:
        if progress is not None:
            progress(f"compare: planning with {name}")
        t0 = time.perf_counter()
        result = plan(inputs, slice_options, process, PlanOptions(planner=name, jobs=jobs), None)
        seconds = time.perf_counter() - t0
        t = result.totals
        n_layers = max(1, len(result.layers))
        cut = [fiber_within_radius(lp.planned, process.fiber.min_turning_radius, min_fiber)
               for lp in result.layers]
        values = {
            "planner": name,
            "alignment": t.get("alignment"),
            "strands_per_layer": t["strands"] / n_layers,
            # strands long enough to carry fiber (the others print plastic): the cuts per layer
            "fiber_strands_per_layer": t.get("fiber_strands", 0) / n_layers,
            "fiber_mm_per_layer": (t.get("fiber_mm") or 0.0) / n_layers,
            # what a fiber head that cannot turn tighter than r_min needs: a cut at every tighter turn
            "fiber_strands_at_r_min_per_layer": sum(c for c, _ in cut) / n_layers,
            "fiber_mm_at_r_min_per_layer": sum(m for _, m in cut) / n_layers,
            "void_planned": t.get("void_planned", t.get("void")),
            "void": t.get("void"),
            "overlap": t.get("overlap"),
            "outside": t.get("outside"),
            "min_turning_radius_mm": t.get("min_turning_radius_mm"),
            "seconds": seconds - result.timings.get("metrics", 0.0),  # planning, not measuring
        }
        rows.append(CompareRow(name, values, result))
    return rows


def _cell(fmt: str, value) -> str:
    return "–" if value is None else fmt.format(value)


def table_markdown(rows: list[CompareRow]) -> str:
    """The comparison as a Markdown table (pending planners listed below it)."""
    lines = ["| " + " | ".join(h for _, h, _ in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in rows:
        if row.plan is not None:
            lines.append("| " + " | ".join(_cell(f, row.values.get(k)) for k, _, f in COLUMNS) + " |")
    notes = [f"- {row.planner}: {row.note}" for row in rows if row.plan is None]
    return "\n".join(lines + ([""] + notes if notes else [])) + "\n"


def table_csv(rows: list[CompareRow]) -> str:
    """The comparison as CSV with machine-readable keys as the header."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([k for k, _, _ in COLUMNS] + ["note"])
    for row in rows:
        writer.writerow([_cell(f, row.values.get(k)) if row.plan is not None else (row.planner if k == "planner" else "")
                         for k, _, f in COLUMNS] + [row.note])
    return buf.getvalue()


def plot_compare(path, rows: list[CompareRow], layer_index: int, field, road_width: float, title: str = ""):
    """The planners' toolpaths of one layer side by side (the paper's Fig. 13), to ``path``."""
    from cam.preview import _pyplot, draw_polygon, draw_toolpath, save_figure

    plt = _pyplot()
    done = [r for r in rows if r.plan is not None]
    n = max(1, len(done))
    layer = done[0].plan.layers[layer_index].layer if done else None
    b = layer.polygon.bounds if layer is not None else (0, 0, 1, 1)
    aspect = (b[3] - b[1]) / max(b[2] - b[0], 1e-9)
    fig, axes = plt.subplots(n, 1, figsize=(9, n * (9 * aspect + 0.7)), squeeze=False)
    for ax, row in zip(axes[:, 0], done):
        lp = row.plan.layers[layer_index]
        draw_polygon(ax, lp.layer.polygon, facecolor="#eeeeee")
        draw_toolpath(ax, lp.planned, None if field is None else field.for_z(lp.layer.z), road_width,
                      gap_fill=lp.gap_fill)
        v = row.values
        ax.set_title(f"{row.planner}: f = {_cell('{:.4f}', v['alignment'])}, {lp.metrics.get('strands')} strands, "
                     f"void {_cell('{:.3f}', v['void'])}", fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlim(b[0] - 1, b[2] + 1)
        ax.set_ylim(b[1] - 1, b[3] + 1)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)
