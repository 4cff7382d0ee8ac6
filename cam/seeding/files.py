"""Pictures and files of a seed: :func:`plot_seed` (the part, its skeleton and one configuration's
families) and :func:`seed_to_file` (one layer of a part file seeded and written as a family file).
Units: mm (line widths in points).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cam.seeding.configurations import _parts
from cam.seeding.layer import SeedResult, seed_layer
from cam.seeding.options import CONFIGURATIONS, SeedOptions
from cam.seeding.quality import family_strands
from geometry.errors import InputError


def plot_seed(path, polygon, result: SeedResult, configuration: str | None = None, field=None) -> Path:
    """Draw the part, its skeleton and one configuration's families (roots thin, kept roads as
    translucent bands of width w) to ``path`` (PNG/SVG/PDF), atomically. Matplotlib is imported
    here only."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from cam.outputs import atomic_path
    from geometry.medial_axis import plot_medial_axis

    name = configuration or next(iter(result.configurations), None)
    fs = result.configurations.get(name) if name else None
    minx, miny, maxx, maxy = polygon.bounds if not polygon.is_empty else (0, 0, 1, 1)
    width = 12.0
    height = max(3.0, width * (maxy - miny) / max(maxx - minx, 1e-9) + 1.2)
    fig, ax = plt.subplots(figsize=(width, min(height, 14.0)))
    for part in _parts(polygon):
        for ring in [part.exterior, *part.interiors]:
            x, y = ring.xy
            ax.fill(x, y, color="#eeeeee", zorder=0) if ring is part.exterior else ax.fill(x, y, color="white", zorder=0)
            ax.plot(x, y, color="0.2", lw=0.8, zorder=1)
    if field is not None:
        from geometry.field import plot_field

        plot_field(ax, field, bounds=(minx, miny, maxx, maxy), within=polygon, spacing=max(maxx - minx, maxy - miny) / 60)
    if result.medial_axis is not None:
        plot_medial_axis(ax, result.medial_axis, show_polygon=False, color="0.55")
    if fs is not None:
        cmap = plt.get_cmap("tab20")
        strands = result.strands.get(name) or family_strands(fs)
        fam_index = {f.id: i for i, f in enumerate(fs.families)}
        lw_pts = _mm_to_points(ax, fig, result.options.w)
        segs, cols = [], []
        for s in strands:
            fid = s.source.split(" ")[0]
            col = cmap(fam_index.get(fid, 0) % 20)
            p = s.path()
            segs.append(p)
            cols.append(col)
        ax.add_collection(LineCollection(segs, colors=cols, linewidths=lw_pts, alpha=0.45, zorder=2,
                                         capstyle="butt"))
        ax.add_collection(LineCollection(segs, colors=cols, linewidths=0.5, alpha=0.9, zorder=3))
        for f in fs.families:
            col = cmap(fam_index[f.id] % 20)
            pts, _ = f.root.sample(12)
            if f.closed:
                pts = np.vstack([pts, pts[:1]])
            ax.plot(pts[:, 0], pts[:, 1], color="k", lw=0.6, ls="--", zorder=4)
            ax.plot(f.root.knots[:, 0], f.root.knots[:, 1], "o", ms=2.5, color=col, mec="k", mew=0.4, zorder=5)
        for lk in fs.links:
            xy = fs.family(lk.a[0]).root.knots[lk.a[1]]
            ax.plot(xy[0], xy[1], "s", ms=5, mfc="none", mec="m", mew=1.0, zorder=6)
        q = result.quality.get(name, {})
        ax.set_title(f"seed '{name}': {q.get('families', 0)} families, {q.get('knots', 0)} knots, "
                     f"covered {100 * q.get('covered', 0):.1f} %, overlap {100 * q.get('overlap', 0):.1f} %, "
                     f"outside {100 * q.get('outside', 0):.1f} %", fontsize=10)
    ax.set_aspect("equal")
    ax.set_xlim(minx - 2, maxx + 2)
    ax.set_ylim(miny - 2, maxy + 2)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    fig.tight_layout()
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=130, format=out.suffix.lstrip(".") or "png")
    plt.close(fig)
    return out


def _mm_to_points(ax, fig, mm: float) -> float:
    """Line width in points that spans ``mm`` data units on an equal-aspect axes (approx.)."""
    fig.canvas.draw()
    x0, x1 = ax.get_xlim()
    bbox = ax.get_window_extent()
    return max(0.3, mm * bbox.width / max(x1 - x0, 1e-9) * 72.0 / fig.dpi)


def seed_to_file(part_path, field_path=None, layer_index: int | None = None, config_name: str = "branches",
                 out_json=None, preview_png=None, options: SeedOptions | None = None) -> SeedResult:
    """Seed one layer of a part file and write its family file (and a preview), atomically.

    Args:
        part_path: STL/STEP/TOO part (a TOO ``.npz`` brings its own field).
        field_path: optional field file (``.npz``/``.csv``); overrides the TOO field.
        layer_index: layer to seed (default: the middle layer).
        config_name: configuration written to ``out_json`` (one of :data:`CONFIGURATIONS`).
        out_json: family file path (``*.families.json``), or None.
        preview_png: picture path, or None.
        options: :class:`SeedOptions`.

    Raises:
        InputError: bad part/field file, layer out of range, unknown configuration.
    """
    from geometry.family_file import familyset_to_dict
    from geometry.field import OrientationField, load_field
    from geometry.parts import load_part
    from geometry.slicing import slice_part

    from cam.outputs import atomic_path

    if config_name not in CONFIGURATIONS:
        raise InputError(None, f"unknown configuration {config_name!r}; choose one of {', '.join(CONFIGURATIONS)}")
    part = load_part(part_path)
    layers = slice_part(part)
    if not layers:
        raise InputError(part_path, "the part has no layers")
    k = len(layers) // 2 if layer_index is None else int(layer_index)
    if not 0 <= k < len(layers):
        raise InputError(part_path, f"layer {k} out of range 0..{len(layers) - 1}")
    layer = layers[k]
    fld = None
    if field_path is not None:
        fld = load_field(field_path).for_z(layer.z)
    elif part.too is not None:
        fld = OrientationField.from_grid(part.too.x, part.too.y, part.too.theta, density=part.too.density)
    result = seed_layer(layer.polygon, fld, options)
    fs = result.configurations[config_name]
    fs.tags.update({"layer": layer.index, "z": float(layer.z)})
    if out_json is not None:
        text = json.dumps(familyset_to_dict(fs), indent=1, allow_nan=False) + "\n"
        with atomic_path(out_json) as tmp:
            Path(tmp).write_text(text, encoding="utf-8")
    if preview_png is not None:
        plot_seed(preview_png, result.polygon, result, config_name, field=fld)
    return result
