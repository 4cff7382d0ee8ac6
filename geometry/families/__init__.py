"""Spline families (paper §2.2): offset curves sharing one set of root control points.

A :class:`Family` is a root :class:`~geometry.bezier.Spline` plus a list of signed
offset indices ``k``; offset ``k`` lies at signed distance ``k * spacing`` (mm) to
the **left** of the root's direction of travel (right for negative ``k``). Each
offset is built by offsetting the root's control polygon (Tiller & Hansen, 1984),
so it is a function of the root's knots, tangent angles and magnitudes only:
moving a root control point moves every offset.

For a C¹ root the Tiller–Hansen construction keeps the knot structure: offset
knot ``P_i + d·ν_i`` (ν the left normal), the same tangent angle, and handle
lengths shortened (or lengthened) by ``d·tan(α/2)`` where ``α`` is the turn of
the control polygon at the handle's inner end. The offset is therefore again a
C¹ :class:`Spline` with the same number of segments, whose knots the ordering
stage can use directly (:meth:`Family.offset`).

:class:`FamilySet` holds several families and the knots they share (paper
Fig. 5): linked knots have one position and one tangent line, and a segment
whose two end knots are both linked to consecutive knots of another family gets
identical control points in both. :meth:`FamilySet.variables` lays out the
optimisation variables for the fitter with shared values counted once and fixed
ones left out.

Units: mm and radians throughout.

Public API: :func:`offset_spline`, :func:`offset_params_jacobian`, :class:`OffsetReport`, :class:`Family`,
:class:`KnotLink`, :class:`FamilySet`, :class:`VariableMap`, :data:`DEFAULT_TOL_FRACTION`, and
:func:`split_segments`.

The modules, each importing only those above it:

- :mod:`~geometry.families.offsets`: the Tiller–Hansen offset of a spline and its Jacobian;
- :mod:`~geometry.families.family`: :class:`Family` (root, offsets, spans), :class:`OffsetReport`,
  :func:`split_segments`, :data:`DEFAULT_TOL_FRACTION`;
- :mod:`~geometry.families.links`: :class:`KnotLink`, :class:`VariableMap` and the union-find of shared knots;
- :mod:`~geometry.families.sets`: :class:`FamilySet` (shared knots, the fitter's variables).
"""

from __future__ import annotations

from geometry.families.family import DEFAULT_TOL_FRACTION, Family, OffsetReport, split_segments
from geometry.families.links import KnotLink, VariableMap
from geometry.families.offsets import offset_params_jacobian, offset_spline
from geometry.families.sets import FamilySet

__all__ = [
    "offset_spline",
    "offset_params_jacobian",
    "OffsetReport",
    "Family",
    "KnotLink",
    "FamilySet",
    "VariableMap",
    "DEFAULT_TOL_FRACTION",
]
