"""Pictures of layers, fields and toolpaths (matplotlib, imported lazily)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cam.outputs import atomic_path
from geometry.field import plot_field
from geometry.parts import iter_polygons

PICTURE_SUFFIXES = (".png", ".svg", ".pdf")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    matplotlib.rcParams["svg.hashsalt"] = "fiberslice"  # stable SVG ids: byte-identical reruns
    import matplotlib.pyplot as plt

    return plt


def draw_polygon(ax, geom, facecolor="#dddddd", edgecolor="#333333", linewidth=0.8, alpha=1.0) -> None:
    """Fill a shapely (Multi)Polygon with its holes on a matplotlib axes (mm)."""
    from matplotlib.collections import PathCollection
    from matplotlib.path import Path as MPath

    paths = []
    for poly in iter_polygons(geom):
        verts, codes = [], []
        for ring in [poly.exterior, *poly.interiors]:
            xy = np.asarray(ring.coords)
            verts.append(xy)
            codes += [MPath.MOVETO] + [MPath.LINETO] * (len(xy) - 2) + [MPath.CLOSEPOLY]
        paths.append(MPath(np.vstack(verts), codes))
    if paths:
        # One collection, not a patch per polygon: add_patch finds the data limits segment by segment
        # in Python (about 1 s for a layer's gap fill), a collection in one C call.
        ax.add_collection(PathCollection(paths, facecolors=facecolor, edgecolors=edgecolor, linewidths=linewidth,
                                         alpha=alpha, joinstyle="miter"))


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Save atomically with no timestamp metadata, so reruns give identical files."""
    path = Path(path)
    suffix = path.suffix.lower()
    meta = {"png": {"Software": None}, "svg": {"Date": None}, "pdf": {"CreationDate": None, "ModDate": None}}
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=suffix[1:], dpi=150, bbox_inches="tight", metadata=meta.get(suffix[1:]))
    _pyplot().close(fig)
    return path


def plot_layers(layers, path: str | os.PathLike, field=None, title: str = "", max_panels: int = 12) -> Path:
    """Draw the distinct slices of ``layers`` (small multiples) with the field as faint lines.

    Layers with identical slices share one panel, labelled with their index range.
    """
    from geometry.slicing import identical_slices

    plt = _pyplot()
    first = identical_slices(layers)
    groups: dict[int, list[int]] = {}
    for layer, f in zip(layers, first):
        groups.setdefault(f, []).append(layer.index)
    keys = sorted(groups)
    if len(keys) > max_panels:
        picks = np.unique(np.linspace(0, len(keys) - 1, max_panels).round().astype(int))
        keys = [keys[i] for i in picks]
    n = max(1, len(keys))
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    nonempty = [l.polygon for l in layers if not l.polygon.is_empty]
    if nonempty:
        b = np.array([g.bounds for g in nonempty])
        bounds = (b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max())
    else:
        bounds = (0.0, 0.0, 1.0, 1.0)
    w, h = bounds[2] - bounds[0], bounds[3] - bounds[1]
    aspect = h / w if w > 0 else 1.0
    panel = 7.0 if n == 1 else 4.2  # inches: a single layer gets a readable picture
    fig, axes = plt.subplots(rows, cols, figsize=(panel * cols, max(1.6, panel * aspect) * rows + 0.4), squeeze=False)
    for ax in axes.ravel():
        ax.set_visible(False)
    for ax, key in zip(axes.ravel(), keys):
        ax.set_visible(True)
        layer = layers[key]
        members = groups[key]
        label = f"layer {members[0]}" if len(members) == 1 else f"layers {members[0]}–{members[-1]} ({len(members)})"
        draw_polygon(ax, layer.polygon)
        if field is not None:
            plot_field(ax, field.for_z(layer.z), bounds, within=layer.polygon, colors="#3060c0", alpha=0.6, zorder=3)
        ax.set_title(f"{label}, z = {layer.z:.3g} mm, {layer.polygon.area:.1f} mm²", fontsize=8)
        ax.set_xlim(bounds[0] - 0.03 * w, bounds[2] + 0.03 * w)
        ax.set_ylim(bounds[1] - 0.03 * max(h, 1e-9), bounds[3] + 0.03 * max(h, 1e-9))
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
    if title:
        fig.suptitle(title, fontsize=9)
    return save_figure(fig, path)


#: Band colours of the plastic roads by ``Strand.printed_role`` (as the HTML page's, cam/viewer/page.html), and
#: their legend names; fiber is drawn as lines coloured by alignment.
ROLE_COLOURS = {"external_perimeter": ("#e0a020", "outer wall"), "perimeter": ("#f0d060", "wall"),
                "floor": ("#60a060", "floor"), "roof": ("#a070c0", "roof"), "infill": ("#8e8e8e", "plastic infill"),
                "gap_fill": ("#8fb3e0", "gap fill")}


def draw_toolpath(ax, strands, field=None, road_width: float | None = None, travels: bool = True,
                  gap_fill=(), structure=()) -> None:
    """Fiber roads coloured by alignment |t̂·v| (eq. 5's summand), plastic roads as bands of their true
    width coloured by role (:data:`ROLE_COLOURS`, with a legend), travels dashed, mm.

    ``strands``: the planner's roads, in printing order (travels and starts are drawn between them); those
    printed plastic (short fiber runs, layers without fiber) are infill bands. ``gap_fill`` (see
    :func:`cam.pipeline.run_gap_fill`) and ``structure`` (walls, floors, roofs and plastic infill of
    :mod:`cam.regions`) are drawn under them without travels and starts, which would hide the planned
    roads. Without a field the fiber roads are drawn in one colour.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    from cam.strands import FIBER

    w = road_width or 0.9
    plastic = [s for s in strands if s.kind != FIBER]
    fiber = [s for s in strands if s.kind == FIBER]
    bands: dict[str, list] = {}
    for s in [*structure, *gap_fill, *plastic]:
        role = s.printed_role if s.printed_role in ROLE_COLOURS else "infill"
        bands.setdefault(role, []).append(s)
    handles = []
    if bands:
        from cam.metrics import road_footprint

        for role, (colour, label) in ROLE_COLOURS.items():
            if role in bands:
                draw_polygon(ax, road_footprint(bands[role], w), facecolor=colour, edgecolor="none", linewidth=0.0,
                             alpha=0.8)
                handles.append(Patch(facecolor=colour, alpha=0.8, label=label))

    segs, colours = [], []
    for s in fiber:
        p = s.path()
        if len(p) < 2:
            continue
        seg = np.stack([p[:-1], p[1:]], axis=1)
        segs.append(seg)
        if field is not None:
            t = seg[:, 1] - seg[:, 0]
            n = np.linalg.norm(t, axis=1)
            t = t / np.where(n > 0, n, 1.0)[:, None]
            v = field.direction(seg.mean(axis=1))
            colours.append(np.abs(np.sum(t * v, axis=1)))
    if segs:
        lw = 0.9 if road_width is None else max(0.4, min(2.5, 72 * road_width / 25.4 * 0.25))
        all_segs = np.concatenate(segs)
        if colours:
            lc = LineCollection(all_segs, cmap="RdYlGn", linewidths=lw, zorder=4)
            lc.set_array(np.concatenate(colours))
            lc.set_clim(0.8, 1.0)
            ax.add_collection(lc)
            ax.figure.colorbar(lc, ax=ax, fraction=0.025, pad=0.01, label="alignment |t·v|")
            handles.insert(0, Line2D([], [], color="#1a9850", lw=lw, label="fiber (colour: alignment)"))
        else:
            ax.add_collection(LineCollection(all_segs, colors="#b03020", linewidths=lw, zorder=4))
            handles.insert(0, Line2D([], [], color="#b03020", lw=lw, label="fiber"))
    if travels and len(strands) > 1:
        hops = np.array([[a.end, b.start] for a, b in zip(strands[:-1], strands[1:])])
        ax.add_collection(LineCollection(hops, colors="#d04040", linewidths=0.6, linestyles="dashed", zorder=5))
    starts = np.array([s.start for s in strands]) if strands else np.zeros((0, 2))
    if len(starts):
        ax.plot(starts[:, 0], starts[:, 1], "o", ms=2.5, color="#d04040", zorder=6)
    if handles and (structure or gap_fill or plastic):  # fiber alone needs no legend: the colour bar says it
        # under the axes, in one row: beside them it would cover the colour bar
        # (a pad in font sizes, below the tick labels and the x label whatever the axes' height)
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0), borderaxespad=4.5,
                  ncol=len(handles), fontsize=7, frameon=False)


def plot_toolpath(path, layer, strands, field=None, road_width: float | None = None, title: str = "",
                  gap_fill=(), structure=()) -> Path:
    """One layer's toolpath over its slice and field, to ``path`` (.png/.svg/.pdf); ``gap_fill`` and
    ``structure`` as in :func:`draw_toolpath`."""
    plt = _pyplot()
    b = layer.polygon.bounds if not layer.polygon.is_empty else (0.0, 0.0, 1.0, 1.0)
    w, h = b[2] - b[0], b[3] - b[1]
    fig, ax = plt.subplots(figsize=(10, max(2.0, 10 * h / max(w, 1e-9)) + 0.6))
    draw_polygon(ax, layer.polygon, facecolor="#eeeeee")
    if field is not None:
        plot_field(ax, field, b, within=layer.polygon, colors="#3060c0", alpha=0.35, zorder=3)
    draw_toolpath(ax, strands, field, road_width, gap_fill=gap_fill, structure=structure)
    ax.set_xlim(b[0] - 0.03 * w, b[2] + 0.03 * w)
    ax.set_ylim(b[1] - 0.03 * max(h, 1e-9), b[3] + 0.03 * max(h, 1e-9))
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title or f"layer {layer.index}, z = {layer.z:.3g} mm", fontsize=9)
    return save_figure(fig, path)
