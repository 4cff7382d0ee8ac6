"""The paper's §3.3 comparison: the spline planner against the streamline and Poisson baselines.

Every planner runs through the same pipeline, metrics and G-code accounting,
so the table compares toolpaths, not implementations of the metrics.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass

from cam.pipeline import PLANNERS, Plan, PlanOptions, plan

#: Table columns: (key, header, format). Per-layer figures are means over layers.
COLUMNS = (
    ("planner", "planner", "{}"),
    ("alignment", "alignment f", "{:.4f}"),
    ("strands_per_layer", "strands / layer", "{:.1f}"),
    ("fiber_strands_per_layer", "fiber strands / layer", "{:.1f}"),
    ("fiber_mm_per_layer", "fiber mm / layer", "{:.0f}"),
    ("void_planned", "void of the roads", "{:.3f}"),
    ("void", "void after gap fill", "{:.3f}"),
    ("overlap", "overlap", "{:.3f}"),
    ("outside", "outside", "{:.3f}"),
    ("min_turning_radius_mm", "min radius (mm)", "{:.2f}"),
    ("seconds", "planning time (s)", "{:.2f}"),
)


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
    for name in planners:
        if progress is not None:
            progress(f"compare: planning with {name}")
        t0 = time.perf_counter()
        result = plan(inputs, slice_options, process, PlanOptions(planner=name, jobs=jobs), None)
        seconds = time.perf_counter() - t0
        t = result.totals
        values = {
            "planner": name,
            "alignment": t.get("alignment"),
            "strands_per_layer": t["strands"] / max(1, len(result.layers)),
            # strands long enough to carry fiber (the others print plastic): the cuts per layer
            "fiber_strands_per_layer": t.get("fiber_strands", 0) / max(1, len(result.layers)),
            "fiber_mm_per_layer": (t.get("fiber_mm") or 0.0) / max(1, len(result.layers)),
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
