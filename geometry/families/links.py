"""Shared knots (paper Fig. 5): :class:`KnotLink` between two families' knots, the union-find that groups
them, and :class:`VariableMap`, where each optimisation variable (mm or radians) lives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class KnotLink:
    """Knot ``a = (family_id, knot)`` and knot ``b`` are one control point.

    They share position and tangent line; ``reversed`` means family b travels
    through the knot the opposite way (its angle is a's + π).
    """

    a: tuple[str, int]
    b: tuple[str, int]
    reversed: bool = False


class _UnionFind:
    """Union–find with a parity bit (orientation relative to the root of the set)."""

    def __init__(self):
        self.parent: dict = {}
        self.parity: dict = {}

    def find(self, x):
        if x not in self.parent:
            self.parent[x] = x
            self.parity[x] = 0
            return x, 0
        p = self.parent[x]
        if p == x:
            return x, 0
        r, pp = self.find(p)
        self.parent[x] = r
        self.parity[x] ^= pp
        return r, self.parity[x]

    def union(self, x, y, par: int) -> None:
        rx, px = self.find(x)
        ry, py = self.find(y)
        if rx == ry:
            if px ^ py != par:
                raise ValueError(f"contradictory link orientation between {x} and {y}")
            return
        # Attach the larger key under the smaller so representatives are stable.
        if ry < rx:
            rx, ry, px, py = ry, rx, py, px
        self.parent[ry] = rx
        self.parity[ry] = px ^ py ^ par


@dataclass
class VariableMap:
    """Optimisation variables of a :class:`FamilySet` (shared once, fixed excluded).

    ``params_f = jacobians[f] @ x + constants[f]`` gives family f's root
    :meth:`Spline.params` vector from the variable vector ``x``; the map is
    affine, so ``grad_x = sum_f grad_params_f @ jacobians[f]``.

    Attributes:
        x0: (V,) current values.
        kinds: (V,) "x" | "y" (mm) | "angle" (rad) | "d" (mm, a handle length).
        names: (V,) e.g. ``"f0.k3.x"``, ``"f0.k3.angle"``, ``"f0.k3.d+"``.
        jacobians: per family, sparse (5N_f, V).
        constants: per family, (5N_f,) values of the non-variable entries (and
            the π offsets of reversed links).
    """

    x0: np.ndarray
    kinds: list[str]
    names: list[str]
    jacobians: list[sp.csr_matrix]
    constants: list[np.ndarray]
    family_ids: list[str]

    @property
    def size(self) -> int:
        return self.x0.size

    def expand(self, x: np.ndarray) -> list[np.ndarray]:
        """Per-family root parameter vectors for variables ``x``."""
        x = np.asarray(x, dtype=float)
        return [J @ x + c for J, c in zip(self.jacobians, self.constants)]
