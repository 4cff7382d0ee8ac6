"""The file front end: :func:`fit_family_file` reads a family file and a field file, fits, and writes
the fitted families and the report. Units: mm.
"""

from __future__ import annotations

import dataclasses
import json
import os

from cam.fitting.options import FitOptions
from cam.fitting.reports import FitReport
from cam.fitting.solvers import fit_families
from cam.outputs import write_text
from geometry.errors import InputError


def fit_family_file(in_path: str | os.PathLike, field_path: str | os.PathLike, out_path: str | os.PathLike,
                    min_radius: float | None = None, *, options: FitOptions | None = None,
                    boundary=None, z: float | None = None, allow_infeasible: bool = False) -> FitReport:
    """Read a family file, fit it to the field file, write the fitted families; return the report.

    Args:
        in_path: family JSON (``geometry.family_file`` format).
        field_path: orientation field (.npz/.csv, see ``geometry.field.load_field``).
        out_path: where the fitted family JSON goes (written atomically: temp file + ``os.replace``).
        min_radius: r_min in mm, overriding ``options.min_radius``.
        options: FitOptions (defaults if None).
        boundary: slice polygon for the stay-inside terms (None: fit without them).
        z: layer height (mm) picking the field layer; default the set's ``tags["z"]`` if present.
        allow_infeasible: write the best fit even if r_min cannot be met (else raise).

    Raises:
        InputError: unreadable inputs. InfeasibleFit (an InputError naming ``in_path``): r_min cannot be
            met by some family; nothing is written unless ``allow_infeasible``.
    """
    from geometry.family_file import familyset_to_dict, read_families
    from geometry.field import load_field

    options = options or FitOptions()
    if min_radius is not None:
        options = dataclasses.replace(options, min_radius=float(min_radius))
    fs = read_families(in_path)
    fld = load_field(field_path)
    if z is None and isinstance(fs.tags.get("z"), (int, float)):
        z = float(fs.tags["z"])
    if z is not None:
        fld = fld.for_z(z)
    if not fs.families:
        raise InputError(in_path, "the family file holds no families to fit")
    fitted, report = fit_families(fs, fld, options, boundary)
    if not allow_infeasible:
        report.raise_if_infeasible(in_path)
    fitted.tags = dict(fitted.tags)
    fitted.tags["fit"] = {"f_before": round(report.f_before, 6), "f_after": round(report.f_after, 6),
                          "r_min_mm": report.r_min, "constraint_satisfied": report.constraint_satisfied,
                          "algorithm": report.algorithm}
    text = json.dumps(familyset_to_dict(fitted), indent=1, allow_nan=False)
    write_text(out_path, text + "\n")
    return report
