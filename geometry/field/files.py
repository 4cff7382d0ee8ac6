"""Fields from files (:func:`load_field`: ``.npz`` grids, ``.csv`` scattered points), the overlap check
against a part (mm) and the field plot. CSV rows are grouped into layers by z rounded to
:data:`Z_DECIMALS` decimals (mm).
"""

from __future__ import annotations

import io
import math
import os
from pathlib import Path

import numpy as np
import shapely

from geometry.errors import InputError
from geometry.field.angles import principal_direction
from geometry.field.grid import _Path
from geometry.field.orientation import DEFAULT_DENSITY_THRESHOLD, OrientationField


# Per-layer CSV rows are grouped by z rounded to this many decimals (mm), so
# that exported values like 0.30000000000000004 and 0.3 form one layer.
Z_DECIMALS = 6


def load_field(path: str | os.PathLike, threshold: float = DEFAULT_DENSITY_THRESHOLD) -> OrientationField:
    """Read an orientation field from ``.npz`` (grid) or ``.csv`` (scattered points).

    ``threshold`` is the density below which grid cells / CSV rows are replaced
    by nearest-neighbour fill (used only when density is given). Raises
    InputError(path, reason) for any problem with the file.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(path, "field file not found" if not p.exists() else "field path is not a file")
    ext = p.suffix.lower()
    if ext == ".npz":
        return _load_npz(p, threshold)
    if ext == ".csv":
        return _load_csv(p, threshold)
    raise InputError(path, f"unknown field file extension {p.suffix!r} (expected .npz or .csv)")


def _load_npz(path: Path, threshold: float) -> OrientationField:
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("x", "y", "theta") if k not in data.files]
            if missing:
                raise InputError(path, f"missing key(s) {', '.join(missing)} (has {', '.join(sorted(data.files)) or 'none'})")
            arrays = {k: np.asarray(data[k], dtype=float) for k in ("x", "y", "theta", "density") if k in data.files}
    except InputError:
        raise
    except Exception as exc:  # zip, pickle, dtype and I/O errors all mean "cannot read this"
        raise InputError(path, f"cannot read .npz: {type(exc).__name__}: {exc}") from exc
    return OrientationField.from_grid(
        arrays["x"], arrays["y"], arrays["theta"], arrays.get("density"), threshold, path=path
    )


def _load_csv(path: Path, threshold: float) -> OrientationField:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read CSV: {type(exc).__name__}: {exc}") from exc
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(path, "empty CSV (no header, no data)")
    header = [h.strip().lower() for h in lines[0].split(",")]
    if all(_is_number(h) for h in header):
        raise InputError(path, "no header line (expected column names such as x,y,theta)")
    if len(set(header)) != len(header):
        raise InputError(path, f"duplicate column names in header {','.join(header)}")
    if "x" not in header or "y" not in header:
        raise InputError(path, f"missing column(s) x, y (header: {','.join(header)})")
    if "theta" in header:
        needed = ["x", "y", "theta"]
    elif all(k in header for k in ("sxx", "syy", "sxy")):
        needed = ["x", "y", "sxx", "syy", "sxy"]
    else:
        raise InputError(path, f"missing columns: need theta or sxx,syy,sxy (header: {','.join(header)})")
    if len(lines) == 1:
        raise InputError(path, "empty CSV (header but no data rows)")
    try:
        table = np.loadtxt(io.StringIO("\n".join(lines[1:])), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise InputError(path, f"malformed data row: {exc}") from exc
    if table.shape[1] != len(header):
        raise InputError(path, f"rows have {table.shape[1]} values, header has {len(header)} columns")
    col = {name: table[:, k] for k, name in enumerate(header)}
    used = needed + [k for k in ("z", "density") if k in col]
    for name in used:
        bad = ~np.isfinite(col[name])
        if bad.any():
            raise InputError(path, f"column {name} has NaN or infinite values (first at data row {int(np.argmax(bad)) + 1})")

    theta = col["theta"] if "theta" in col else principal_direction(col["sxx"], col["syy"], col["sxy"])
    keep = np.ones(len(theta), dtype=bool)
    if "density" in col:
        keep = col["density"] >= threshold
        if not keep.any():
            raise InputError(path, f"no row has density >= {threshold:g}")
    x, y, theta = col["x"][keep], col["y"][keep], theta[keep]
    if "z" not in col:
        return OrientationField.from_points(x, y, theta, path=path)
    z = np.round(col["z"][keep], Z_DECIMALS)
    layers = [(float(zv), OrientationField.from_points(x[z == zv], y[z == zv], theta[z == zv], path=path))
              for zv in np.unique(z)]
    return OrientationField.from_layers(layers)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def check_overlap(field: OrientationField, polygon: shapely.Geometry, path: _Path) -> None:
    """Raise InputError(path, "field does not overlap the part ...") when the field's
    data region misses the part polygon (mm) entirely."""
    if not field.overlaps(polygon):
        fb = ", ".join(f"{b:g}" for b in field.bounds)
        pb = ", ".join(f"{b:g}" for b in polygon.bounds)
        raise InputError(path, f"field does not overlap the part (field bounds {fb}; part bounds {pb}, mm)")


def plot_field(ax, field: OrientationField, bounds=None, spacing: float | None = None, within=None, **style):
    """Draw the field as a faint line field on a matplotlib Axes and return the LineCollection.

    One short segment (0.8 × spacing long) along θ per sample of a regular grid
    at ``spacing`` mm over ``bounds`` (xmin, ymin, xmax, ymax; default: the
    field's bounds, or the axes' limits for an unbounded field; default spacing:
    1/30 of the larger side). ``within`` (a shapely geometry) keeps only the
    segments centred inside it, e.g. the slice. ``style`` overrides the
    LineCollection keywords.
    """
    from matplotlib.collections import LineCollection

    if bounds is None:
        bounds = field.bounds
        if not all(math.isfinite(b) for b in bounds):
            (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
            bounds = (x0, y0, x1, y1)
    xmin, ymin, xmax, ymax = (float(b) for b in bounds)
    if spacing is None:
        spacing = max(xmax - xmin, ymax - ymin) / 30 or 1.0
    gx = np.arange(xmin + spacing / 2, xmax, spacing) if xmax > xmin else np.array([xmin])
    gy = np.arange(ymin + spacing / 2, ymax, spacing) if ymax > ymin else np.array([ymin])
    centres = np.column_stack([a.ravel() for a in np.meshgrid(gx, gy)])
    if within is not None:
        import shapely

        centres = centres[shapely.contains_xy(within, centres[:, 0], centres[:, 1])]
    half = 0.4 * spacing * field.direction(centres)
    segments = np.stack([centres - half, centres + half], axis=1)
    kw = dict(colors="0.45", linewidths=0.6, alpha=0.5, zorder=0)
    kw.update(style)
    lc = LineCollection(segments, **kw)
    ax.add_collection(lc)
    return lc
