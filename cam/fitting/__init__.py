"""Fit spline families to an orientation field under a minimum turning radius (paper §2.3, eq. 4–6).

The design variables are those of :meth:`geometry.families.FamilySet.variables`: knot positions (mm),
tangent angles (rad) and handle lengths d± (mm) of every family's root, shared knots counted once and
fixed knots/tangents left out. Every offset of a family is a Tiller–Hansen offset of the root, and its
control points are *affine in the offset distance*: ``cp(d) = cp_root + d·E`` with ``E`` the control
points of the unit offset minus the root's. Their Jacobian with respect to the root parameters is
likewise ``A(d) = A(0) + d·(A(1) − A(0))`` (the handle corrections ``d·tan(α/2)`` are linear in ``d``), so
two sparse Jacobians per family give the exact gradient of anything sampled on any offset.

**Objective.** The paper's alignment (eq. 5)

    f = mean over samples k of every listed offset of every family of |t̂_k · v(x_k)|

with t̂ the unit road direction and v the unit field direction, at ``samples_per_segment`` mid-cell
parameters ``t = (j + ½)/n`` of every segment. By default the fitter maximises the smooth surrogate
``mean cos²(φ − θ) = mean (1 + t₂·(c, s))/2`` (t₂ the doubled road direction, (c, s) the doubled field,
see :meth:`geometry.field.OrientationField.doubled`), which has the same optimum for aligned roads and no
kink where a road is perpendicular to the field; eq. 5 itself is always what is reported. With
``paper_exact`` the fitter maximises eq. 5 directly.

**Constraint.** Radius of curvature ≥ r_min on every offset (eq. 6). As printed, the paper's
``g_i = min r − r_min ≤ 0`` has the sign reversed (it would demand *tight* turns); the intent is
``r_min − min r ≤ 0``. It is imposed in the smooth form ``r_min²·κ² − 1 ≤ 0`` at the samples
``t = linspace(0, 1, n)`` of every segment (both ends included: curvature jumps at a C¹ knot), either per
sample, per offset segment (Kreisselmeier–Steinhauser aggregate, the default) or per family (one KS
aggregate, the literal eq. 6). Inner offsets of a bend are tighter than the root, so all listed offsets
are constrained. On a family with spans (kept pieces) the samples are those inside the spans plus guard
nodes up to one node gap beyond each span end; a guard the start already violates is dropped (it lies on
road the seeder cut away, often the cusp of an inner offset past its turn's centre, which no move can
open). A solver point that leaves a family below r_min although the start kept it is pulled back toward
the start (:attr:`FitReport.backed_off`).

**Staying in the part** (not in the paper; on unless ``stay_inside=False`` or ``paper_exact``): every free
root knot is kept inside the slice (signed distance ≤ 0, or no further out than it started) and a penalty
``outside_weight · mean((max(0, sd(x) + w/2)) / w)²`` over the samples of every offset discourages road
width outside the slice (``sd`` the signed distance to the slice boundary, negative inside, from a
precomputed grid with bilinear interpolation).

Handle lengths are bounded to ``[handle_min, handle_max]`` × the chord of their segment (initial
geometry), knots to a box of ``knot_move`` × the shorter adjacent chord around their start, angles to ±90°
around their start.

Public API: :class:`FitOptions`, :func:`fit_families` → (fitted FamilySet, :class:`FitReport`),
:func:`alignment_eq5`, :func:`offset_min_radii`, :func:`fit_family_file`, :func:`fit_cache_key`,
:func:`fit_layers`. Units: mm and radians throughout.

The modules, each importing only those above it:

- :mod:`~cam.fitting.options`: :class:`FitOptions`, :data:`ALGORITHMS` and every tuning constant;
- :mod:`~cam.fitting.reports`: :class:`FamilyFitReport`, :class:`FitReport`, :class:`InfeasibleFit`;
- :mod:`~cam.fitting.measures`: :func:`alignment_eq5`, :func:`offset_min_radii`, :func:`family_spans`, the
  distance grid;
- :mod:`~cam.fitting.problem`: the problem (variables, bounds, objective, constraints);
- :mod:`~cam.fitting.solvers`: augmented Lagrangian, NLopt wrappers, back-off, reachable radius, and
  :func:`fit_families`;
- :mod:`~cam.fitting.files`: :func:`fit_family_file`;
- :mod:`~cam.fitting.layers`: :func:`fit_cache_key` and :func:`fit_layers`.
"""

from __future__ import annotations

from cam.fitting.files import fit_family_file
from cam.fitting.layers import fit_cache_key, fit_layers
from cam.fitting.measures import alignment_eq5, family_spans, offset_min_radii
from cam.fitting.options import ALGORITHMS, FitOptions
from cam.fitting.reports import FamilyFitReport, FitReport, InfeasibleFit
from cam.fitting.solvers import fit_families

__all__ = [
    "FitOptions",
    "FamilyFitReport",
    "FitReport",
    "InfeasibleFit",
    "fit_families",
    "alignment_eq5",
    "offset_min_radii",
    "family_spans",
    "fit_family_file",
    "fit_cache_key",
    "fit_layers",
    "ALGORITHMS",
]
