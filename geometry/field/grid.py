"""The field's grid: strictly increasing axes (mm), cell lookup, single-node padding, half-cell extents.

Cell lookup on batches of at most :data:`SMALL_BATCH` points takes a plain-Python path (faster than
NumPy's set-up for a handful of points, bit for bit the same cells).
"""

from __future__ import annotations

import bisect
import os

import numpy as np

from geometry.errors import InputError


_Path = str | os.PathLike | None


def _as_points(xy) -> tuple[np.ndarray, tuple[int, ...]]:
    p = np.asarray(xy, dtype=float)
    if p.shape[-1:] != (2,):
        raise ValueError(f"points must have shape (..., 2), got {p.shape}")
    return p.reshape(-1, 2), p.shape[:-1]


def _uniform_step(nodes: np.ndarray) -> float | None:
    """The node spacing if the axis is evenly spaced (to rounding), else None."""
    d = np.diff(nodes)
    h = (nodes[-1] - nodes[0]) / (len(nodes) - 1)
    return float(h) if np.all(np.abs(d - h) <= 1e-9 * h) else None


def _locate(nodes: np.ndarray, step: float | None, p: np.ndarray):
    """Cell index, fraction in the cell and d(fraction)/dp for clamped lookup."""
    pc = np.clip(p, nodes[0], nodes[-1])
    last = len(nodes) - 2
    if step is not None:
        # Evenly spaced axes (the common case) skip the binary search.
        i = np.minimum((pc - nodes[0]) * (1.0 / step), last).astype(np.intp)
    else:
        i = np.clip(np.searchsorted(nodes, pc, side="right") - 1, 0, last)
    h = nodes[i + 1] - nodes[i]
    t = (pc - nodes[i]) / h
    # Beyond the grid the value is held constant, so its derivative is zero.
    inside = (p >= nodes[0]) & (p <= nodes[-1])
    return i, t, np.where(inside, 1.0 / h, 0.0)


#: :meth:`OrientationField.doubled` interpolates at most this many points in plain Python: the streamline
#: tracers of the seeder step one or two points at a time, where numpy's per-call overhead is most of the cost.
SMALL_BATCH = 8


def _locate_small(nodes: list[float], step: float | None, v: float) -> tuple[int, float]:
    """:func:`_locate` for one coordinate in plain floats: the same operations, so the same bits."""
    pc = min(max(v, nodes[0]), nodes[-1])
    last = len(nodes) - 2
    if step is not None:
        i = int(min((pc - nodes[0]) * (1.0 / step), last))
    else:
        i = min(max(bisect.bisect_right(nodes, pc) - 1, 0), last)
    return i, (pc - nodes[i]) / (nodes[i + 1] - nodes[i])


def _strict_axis(v: np.ndarray, name: str, path: _Path) -> tuple[np.ndarray, bool]:
    """Validate a 1-D coordinate axis; returns it ascending and whether it was flipped."""
    if v.ndim != 1 or v.size == 0:
        raise InputError(path, f"{name} must be a non-empty 1-D array, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InputError(path, f"{name} contains NaN or infinite values")
    if v.size == 1:
        return v, False
    d = np.diff(v)
    if np.all(d > 0):
        return v, False
    if np.all(d < 0):
        return v[::-1], True
    raise InputError(path, f"{name} is not strictly monotonic")


def _pad_single(nodes: np.ndarray) -> np.ndarray:
    # Bilinear lookup needs two nodes per axis; a second node one mm away with
    # the same values makes a single row/column a constant along that axis.
    return nodes if nodes.size > 1 else np.array([nodes[0], nodes[0] + 1.0])


def _half_cell_extent(nodes: np.ndarray) -> tuple[float, float]:
    if nodes.size == 1:
        return float(nodes[0]), float(nodes[0])
    return float(nodes[0] - 0.5 * (nodes[1] - nodes[0])), float(nodes[-1] + 0.5 * (nodes[-1] - nodes[-2]))
