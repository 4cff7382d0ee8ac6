"""Road directions as axes: angles wrapped to [-π/2, π/2) and the major principal direction of a stress.

Angles are radians, counter-clockwise from +x; stresses in any one unit (only their ratios matter).
"""

from __future__ import annotations

import numpy as np


def wrap_axis_angle(theta: np.ndarray | float) -> np.ndarray:
    """Reduce axis angles (radians) modulo π into [-π/2, π/2)."""
    a = np.mod(np.asarray(theta, dtype=float) + np.pi / 2, np.pi) - np.pi / 2
    # np.mod can round a tiny negative argument up to exactly π.
    return np.where(a >= np.pi / 2, a - np.pi, a)


def principal_direction(sxx, syy, sxy) -> np.ndarray:
    """Major principal stress direction, radians in [-π/2, π/2), vectorised.

    The major direction is the eigenvector of the 2×2 stress tensor
    ``[[sxx, sxy], [sxy, syy]]`` whose eigenvalue has the largest magnitude
    (so a strongly compressed direction beats a weakly tensile one). Stresses
    in any consistent unit. When both eigenvalues have equal magnitude (pure
    shear), the tensile one wins; at an isotropic point (equal eigenvalues) the
    direction is undefined and 0 is returned.
    """
    sxx, syy, sxy = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (sxx, syy, sxy)))
    mean = 0.5 * (sxx + syy)
    radius = np.hypot(0.5 * (sxx - syy), sxy)
    # Eigenvector of mean + radius; the other eigenvector is perpendicular.
    theta_max = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    theta = np.where(mean >= 0.0, theta_max, theta_max + np.pi / 2)
    theta = np.where(radius > 0.0, theta, 0.0)
    return wrap_axis_angle(theta)
