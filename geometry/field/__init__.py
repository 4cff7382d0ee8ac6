"""Orientation fields: the prescribed road direction at every point of a layer.

A field is stored as a regular (possibly non-uniformly spaced) grid of the
doubled-angle components ``(c, s) = (cos 2θ, sin 2θ)``. Road directions are
axes, not vectors (θ and θ + π print the same road), and the doubled angle is
the representation in which that symmetry disappears: interpolating ``c`` and
``s`` makes 89.5° and −89.5° average to 90°, where averaging θ itself gives 0°,
the perpendicular.

Evaluation is bilinear on ``(c, s)``, clamped at the grid edges (a point
outside the grid takes the value of the nearest edge point), and
``θ = ½ atan2(s, c)`` in [-π/2, π/2). All coordinates are mm in the part's own
XY frame; all angles are radians, measured counter-clockwise from +x.

Inputs (see ``load_field``):

* ``.npz`` grid: ``x`` (nx,), ``y`` (ny,) cell-centre coordinates in mm,
  ``theta`` (ny, nx) radians (row index = y), optional ``density`` (ny, nx)
  in [0, 1]. Cells with density below the threshold (default 0.5) are filled
  with the value of the nearest cell above it (the paper's Fig. 12a), so the
  field near each member is the member's own.
* ``.csv`` scattered points: a header line naming the columns ``x,y,theta`` or
  ``x,y,sxx,syy,sxy`` (stresses; the major principal direction is used),
  optionally ``z`` (one field per distinct z, picked by ``for_z``) and
  ``density``. The points are resampled onto a regular grid.

Public API: :class:`OrientationField`, :func:`contour_field`, :func:`load_field`, :func:`principal_direction`,
:func:`check_overlap`, :func:`plot_field`, :func:`wrap_axis_angle`, :data:`DEFAULT_DENSITY_THRESHOLD`,
:data:`MAX_RESAMPLE_NODES`.

The modules, each importing only those above it:

- :mod:`~geometry.field.angles`: axis angles (:func:`wrap_axis_angle`) and principal stress directions;
- :mod:`~geometry.field.grid`: grid axes, cell lookup (:data:`SMALL_BATCH`), padding and extents;
- :mod:`~geometry.field.orientation`: :class:`OrientationField`, :data:`DEFAULT_DENSITY_THRESHOLD`,
  :data:`MAX_RESAMPLE_NODES`;
- :mod:`~geometry.field.contour`: :func:`contour_field`, roads along the slice's contours;
- :mod:`~geometry.field.files`: :func:`load_field` (``.npz``, ``.csv``), :func:`check_overlap`, :func:`plot_field`.
"""

from __future__ import annotations

from geometry.field.angles import principal_direction, wrap_axis_angle
from geometry.field.contour import contour_field
from geometry.field.files import check_overlap, load_field, plot_field
from geometry.field.orientation import DEFAULT_DENSITY_THRESHOLD, MAX_RESAMPLE_NODES, OrientationField

__all__ = [
    "OrientationField",
    "contour_field",
    "load_field",
    "principal_direction",
    "check_overlap",
    "plot_field",
    "wrap_axis_angle",
    "DEFAULT_DENSITY_THRESHOLD",
    "MAX_RESAMPLE_NODES",
]
