"""2D topology and orientation optimisation (TOO): SIMP density plus one fiber angle per element.

Makes the TOO fixtures the planner starts from (``fixtures/mbb/too.npz``, ``fixtures/cantilever/too.npz``)::

    python tools/too_solver.py mbb          # or: cantilever | all

Model (paper §3.1, a top88-style code extended to orthotropic material):

- Regular grid of ``nelx × nely`` square bilinear (Q4) plane-stress elements of side ``elem_size`` mm and
  ``thickness`` mm; node ``(i, j)`` sits at ``(i·h, j·h)`` with y pointing up; element ``(j, i)`` (row = y) covers
  ``[i·h, (i+1)·h] × [j·h, (j+1)·h]``.
- Orthotropic ply (``Material``: E1 along the fiber, E2 across it, MPa). The rotated plane-stress stiffness
  ``D(θ) = T(θ)ᵀ Q T(θ)`` is a trigonometric polynomial in ``cos 2θ, sin 2θ, cos 4θ, sin 4θ``, so the element
  stiffness is ``K_e(θ) = K0 + cos2θ·Kc2 + sin2θ·Ks2 + cos4θ·Kc4 + sin4θ·Ks4`` with the five 8×8 basis matrices
  integrated once; assembling and differentiating ``K_e(θ)`` is then a (nel, 5) @ (5, 64) product.
- Modified SIMP: element stiffness scale ``s(ρ) = ε + ρᵖ (1 − ε)``; density filter of radius ``rmin`` (elements)
  followed by a tanh Heaviside projection whose sharpness β is raised by continuation, so the final densities
  are nearly 0/1; optimality-criteria (OC) density update with a move limit and a bisection on the volume.
- Angles: each iteration every element turns (by at most ``angle_move`` rad) toward the angle minimising its
  complementary energy ``Σ_gp σᵀ S(θ) σ`` at its current stresses (``angle_update="stress"``; for a shear-weak
  ply this is the principal stress direction, and in the continuum, at a fixed equilibrium stress field, it
  cannot raise the compliance), or takes a normalised gradient step along ``−dc/dθ`` (``angle_update="gradient"``).
  Angles start at the principal stress directions of an isotropic solve. The exact angle sensitivity is
  ``dc/dθ_e = −s(ρ_e) u_eᵀ (dK_e/dθ) u_e`` (``compliance_and_sensitivities``).

Units: mm, N, MPa; compliance ``c = Fᵀu`` in N·mm for the unit (1 N) load. Everything is deterministic: no
random numbers, a direct sparse solver, fixed iteration schedule.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.linalg as sla

try:  # one BLAS thread: the banded factorisation is too small to gain from threads, and on a shared machine
    # spinning OpenBLAS threads made it 5-20× slower
    from threadpoolctl import ThreadpoolController
except ImportError:  # pragma: no cover - threadpoolctl ships with scikit-learn/scipy installs
    ThreadpoolController = None

_CONTROLLER = None


def _one_blas_thread():
    """Context manager limiting BLAS to one thread (a no-op without threadpoolctl)."""
    global _CONTROLLER
    if ThreadpoolController is None:
        return contextlib.nullcontext()
    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()  # inspecting the loaded libraries once is the slow part
    return _CONTROLLER.limit(limits=1, user_api="blas")

REPO = Path(__file__).resolve().parents[1]

# ----------------------------------------------------------------------------------------------- material / element


@dataclass(frozen=True)
class Material:
    """Orthotropic ply in plane stress; moduli in MPa (a continuous-carbon-fiber/nylon filament by default)."""

    E1: float = 60000.0   # along the fiber, MPa
    E2: float = 4000.0    # across the fiber, MPa
    G12: float = 2000.0   # in-plane shear, MPa
    nu12: float = 0.3     # major Poisson ratio (strain across / strain along for a load along the fiber)

    def q_local(self) -> np.ndarray:
        """Reduced stiffness Q (3×3, MPa) in the ply frame, Voigt order (11, 22, 12) with engineering shear."""
        nu21 = self.nu12 * self.E2 / self.E1
        den = 1.0 - self.nu12 * nu21
        return np.array([[self.E1 / den, self.nu12 * self.E2 / den, 0.0],
                         [self.nu12 * self.E2 / den, self.E2 / den, 0.0],
                         [0.0, 0.0, self.G12]])


def strain_rotation(theta: float | np.ndarray) -> np.ndarray:
    """T(θ): global engineering strain (xx, yy, γxy) -> strain in a ply frame whose 1-axis is at θ rad from x.

    Returns (3, 3) for a scalar θ or (N, 3, 3) for an array.
    """
    t = np.asarray(theta, dtype=float)
    c, s = np.cos(t), np.sin(t)
    T = np.array([[c * c, s * s, c * s],
                  [s * s, c * c, -c * s],
                  [-2 * c * s, 2 * c * s, c * c - s * s]])
    return np.moveaxis(T, (0, 1), (-2, -1))


def rotated_stiffness(material: Material, theta: float | np.ndarray) -> np.ndarray:
    """Plane-stress stiffness D(θ) = Tᵀ Q T (MPa) of the ply with its fiber at θ rad from the x axis."""
    T = strain_rotation(theta)
    return np.swapaxes(T, -1, -2) @ material.q_local() @ T


def angle_basis(theta: np.ndarray) -> np.ndarray:
    """(N, 5) trig basis [1, cos2θ, sin2θ, cos4θ, sin4θ] in which D(θ), S(θ) and K_e(θ) are exactly linear."""
    t = np.asarray(theta, dtype=float)
    return np.stack([np.ones_like(t), np.cos(2 * t), np.sin(2 * t), np.cos(4 * t), np.sin(4 * t)], axis=-1)


def angle_basis_derivative(theta: np.ndarray) -> np.ndarray:
    """(N, 5) derivative of ``angle_basis`` with respect to θ (per radian)."""
    t = np.asarray(theta, dtype=float)
    z = np.zeros_like(t)
    return np.stack([z, -2 * np.sin(2 * t), 2 * np.cos(2 * t), -4 * np.sin(4 * t), 4 * np.cos(4 * t)], axis=-1)


def _fit_angle_coefficients(fun) -> np.ndarray:
    """Coefficients (5, ...) of a function of θ lying in span(angle_basis); exact from 9 sample angles."""
    thetas = np.linspace(-np.pi / 2, np.pi / 2, 9, endpoint=False)
    vals = np.stack([fun(t) for t in thetas])
    A = angle_basis(thetas)
    coef, *_ = np.linalg.lstsq(A, vals.reshape(len(thetas), -1), rcond=None)
    resid = A @ coef - vals.reshape(len(thetas), -1)
    # The trig-polynomial structure is an identity of the rotation, so the fit must be exact.
    assert np.abs(resid).max() <= 1e-9 * max(1.0, np.abs(vals).max())
    return coef.reshape((5,) + vals.shape[1:])


def _q4_b_matrices(h: float) -> np.ndarray:
    """Strain-displacement matrices (4 Gauss points, 3, 8) of a square Q4 element of side h mm.

    Local node order: (0,0), (h,0), (h,h), (0,h); dof order [u1, v1, u2, v2, ...].
    """
    g = 1.0 / math.sqrt(3.0)
    xi_n = np.array([-1.0, 1.0, 1.0, -1.0])
    eta_n = np.array([-1.0, -1.0, 1.0, 1.0])
    Bs = []
    for xi, eta in ((-g, -g), (g, -g), (g, g), (-g, g)):
        dNdx = xi_n * (1 + eta * eta_n) / 4 * (2.0 / h)
        dNdy = eta_n * (1 + xi * xi_n) / 4 * (2.0 / h)
        B = np.zeros((3, 8))
        B[0, 0::2] = dNdx
        B[1, 1::2] = dNdy
        B[2, 0::2] = dNdy
        B[2, 1::2] = dNdx
        Bs.append(B)
    return np.array(Bs)


def _q4_b_centroid(h: float) -> np.ndarray:
    """Strain-displacement matrix (3, 8) at the element centre."""
    xi_n = np.array([-1.0, 1.0, 1.0, -1.0])
    eta_n = np.array([-1.0, -1.0, 1.0, 1.0])
    B = np.zeros((3, 8))
    B[0, 0::2] = xi_n / 4 * (2.0 / h)
    B[1, 1::2] = eta_n / 4 * (2.0 / h)
    B[2, 0::2] = eta_n / 4 * (2.0 / h)
    B[2, 1::2] = xi_n / 4 * (2.0 / h)
    return B


@dataclass(frozen=True)
class ElementModel:
    """Angle-basis element matrices of one square Q4 element.

    kbasis: (5, 64) flattened 8×8 stiffness matrices (N/mm) so that K_e(θ) = angle_basis(θ) @ kbasis.
    dbasis: (5, 3, 3) stiffness D(θ) (MPa) coefficients; sbasis: (5, 3, 3) compliance S(θ) = D(θ)⁻¹ (1/MPa).
    b_gauss: (4, 3, 8) B at the 2×2 Gauss points (1/mm); b_centre: (3, 8).
    """

    kbasis: np.ndarray
    dbasis: np.ndarray
    sbasis: np.ndarray
    b_gauss: np.ndarray
    b_centre: np.ndarray
    k_iso: np.ndarray  # (64,) isotropic element of equal in-plane stiffness, for the start-up solve


def element_model(material: Material, h: float = 1.0, thickness: float = 2.0) -> ElementModel:
    """Integrate the five angle-basis element stiffness matrices (2×2 Gauss, exact for a square Q4)."""
    Bg = _q4_b_matrices(h)
    area_w = h * h / 4.0  # Gauss weight 1 × det J

    def ke(D):
        return thickness * area_w * np.einsum("gia,ij,gjb->ab", Bg, D, Bg)

    dbasis = _fit_angle_coefficients(lambda t: rotated_stiffness(material, t))
    sbasis = _fit_angle_coefficients(lambda t: np.linalg.inv(rotated_stiffness(material, t)))
    kbasis = np.einsum("kij,gia,gjb->kab", dbasis, Bg, Bg) * thickness * area_w
    # Isotropic start: the angle-average (quasi-isotropic) stiffness, so the first stress field is not biased by
    # any fiber direction.
    k_iso = ke(dbasis[0])
    return ElementModel(kbasis=kbasis.reshape(5, 64), dbasis=dbasis, sbasis=sbasis, b_gauss=Bg,
                        b_centre=_q4_b_centroid(h), k_iso=k_iso.reshape(64))


# ------------------------------------------------------------------------------------------------------ problems


@dataclass(frozen=True)
class Problem:
    """Boundary conditions and load on an ``nelx × nely`` grid.

    fixed: sorted global dof indices with u = 0 (dof 2n is u_x, 2n+1 is u_y of node n = j·(nelx+1) + i);
    force: (ndof,) nodal forces in N.
    """

    name: str
    nelx: int
    nely: int
    fixed: np.ndarray
    force: np.ndarray


def node_id(i, j, nelx: int):
    """Global node number of node column i (x), row j (y, upward)."""
    return np.asarray(j) * (nelx + 1) + np.asarray(i)


def mbb_problem(nelx: int = 120, nely: int = 40, load: float = 1.0) -> Problem:
    """MBB half-beam: symmetry u_x = 0 on the left edge, roller u_y = 0 at bottom-right, ``load`` N down at top-left."""
    ndof = 2 * (nelx + 1) * (nely + 1)
    left = node_id(0, np.arange(nely + 1), nelx)
    fixed = np.union1d(2 * left, [2 * node_id(nelx, 0, nelx) + 1])
    force = np.zeros(ndof)
    force[2 * node_id(0, nely, nelx) + 1] = -load
    return Problem("mbb", nelx, nely, fixed.astype(np.int64), force)


def cantilever_problem(nelx: int = 120, nely: int = 40, load: float = 1.0) -> Problem:
    """Cantilever: left edge clamped, ``load`` N downward at the middle node of the right edge."""
    ndof = 2 * (nelx + 1) * (nely + 1)
    left = node_id(0, np.arange(nely + 1), nelx)
    fixed = np.union1d(2 * left, 2 * left + 1)
    force = np.zeros(ndof)
    force[2 * node_id(nelx, nely // 2, nelx) + 1] = -load
    return Problem("cantilever", nelx, nely, fixed.astype(np.int64), force)


PROBLEMS = {"mbb": mbb_problem, "cantilever": cantilever_problem}


# ------------------------------------------------------------------------------------------------------ FE model


class FEModel:
    """Sparse finite-element model of a problem: assembly pattern, filter, solve and sensitivities.

    Element e = j·nelx + i (row-major in (y, x)), so ``density.reshape(nely, nelx)`` has row index = y.
    """

    def __init__(self, problem: Problem, material: Material = Material(), h: float = 1.0,
                 thickness: float = 2.0, rmin: float = 3.0, emin_ratio: float = 1e-9):
        self.problem = problem
        self.material = material
        self.h = h
        self.thickness = thickness
        self.rmin = rmin
        self.emin_ratio = emin_ratio
        nelx, nely = problem.nelx, problem.nely
        self.nel = nelx * nely
        self.ndof = 2 * (nelx + 1) * (nely + 1)
        self.em = element_model(material, h, thickness)

        jj, ii = np.meshgrid(np.arange(nely), np.arange(nelx), indexing="ij")
        ii, jj = ii.ravel(), jj.ravel()
        nodes = np.stack([node_id(ii, jj, nelx), node_id(ii + 1, jj, nelx),
                          node_id(ii + 1, jj + 1, nelx), node_id(ii, jj + 1, nelx)], axis=1)
        self.edof = np.empty((self.nel, 8), dtype=np.int64)
        self.edof[:, 0::2] = 2 * nodes
        self.edof[:, 1::2] = 2 * nodes + 1

        free = np.setdiff1d(np.arange(self.ndof), problem.fixed)
        self.free = free
        # Number the free dofs along the longer side of the grid so the stiffness is a narrow band, then
        # factor it with LAPACK's banded Cholesky: exact, and 2-3× faster than SuperLU at 120×40.
        node = free // 2
        ni, nj = node % (nelx + 1), node // (nelx + 1)
        key = (ni * (nely + 1) + nj if nelx >= nely else nj * (nelx + 1) + ni) * 2 + free % 2
        self._order = free[np.argsort(key, kind="stable")]
        red = -np.ones(self.ndof, dtype=np.int64)
        red[self._order] = np.arange(free.size)
        rows = red[np.repeat(self.edof, 8, axis=1)].ravel()
        cols = red[np.tile(self.edof, (1, 8))].ravel()
        keep = (rows >= 0) & (cols >= 0) & (rows <= cols)
        self._keep = keep
        n = free.size
        self._bw = int((cols[keep] - rows[keep]).max())
        # Slot of every kept element entry in LAPACK upper banded storage ab[bw + r - c, c].
        self._slot = (self._bw + rows[keep] - cols[keep]) * n + cols[keep]
        self._f_red = problem.force[self._order]

        self.H, self.Hs = self._filter(rmin)

    def _filter(self, rmin: float):
        """Linear density-filter matrix H (weights max(0, rmin − distance), distances in elements) and row sums."""
        nelx, nely = self.problem.nelx, self.problem.nely
        r = int(math.ceil(rmin)) - 1
        di, dj = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
        di, dj = di.ravel(), dj.ravel()
        w = rmin - np.hypot(di, dj)
        di, dj, w = di[w > 0], dj[w > 0], w[w > 0]
        jj, ii = np.meshgrid(np.arange(nely), np.arange(nelx), indexing="ij")
        ii, jj = ii.ravel(), jj.ravel()
        i2 = ii[:, None] + di[None, :]
        j2 = jj[:, None] + dj[None, :]
        ok = (i2 >= 0) & (i2 < nelx) & (j2 >= 0) & (j2 < nely)
        rows = np.broadcast_to(np.arange(self.nel)[:, None], ok.shape)[ok]
        cols = (j2 * nelx + i2)[ok]
        vals = np.broadcast_to(w[None, :], ok.shape)[ok]
        H = sp.csr_matrix((vals, (rows, cols)), shape=(self.nel, self.nel))
        return H, np.asarray(H.sum(axis=1)).ravel()

    # -- density chain: design x -> filtered x~ -> projected (physical) rho
    def filter(self, x: np.ndarray) -> np.ndarray:
        return (self.H @ x) / self.Hs

    def filter_adjoint(self, g: np.ndarray) -> np.ndarray:
        return self.H.T @ (g / self.Hs)

    def scale(self, rho: np.ndarray, penal: float) -> np.ndarray:
        """SIMP stiffness scale s(ρ) = ε + ρᵖ (1 − ε)."""
        return self.emin_ratio + rho ** penal * (1.0 - self.emin_ratio)

    def element_matrices(self, theta: np.ndarray) -> np.ndarray:
        """(nel, 64) flattened full-density element stiffness K_e(θ_e), N/mm."""
        return angle_basis(theta) @ self.em.kbasis

    def solve(self, ke_scaled: np.ndarray) -> np.ndarray:
        """Global displacement (ndof,) mm for per-element flattened stiffness (nel, 64) already density-scaled."""
        n = self._order.size
        ab = np.bincount(self._slot, weights=ke_scaled.ravel()[self._keep],
                         minlength=(self._bw + 1) * n).reshape(self._bw + 1, n)
        u = np.zeros(self.ndof)
        with _one_blas_thread():
            u[self._order] = sla.solveh_banded(ab, self._f_red, check_finite=False)
        return u

    def compliance_and_sensitivities(self, rho: np.ndarray, theta: np.ndarray, penal: float):
        """Compliance c = Fᵀu (N·mm) and its exact derivatives for physical densities ``rho`` and angles ``theta``.

        Returns (c, dc/dρ (nel,), dc/dθ (nel,) per rad, u (ndof,) mm), with
        dc/dρ_e = −s'(ρ_e) u_eᵀ K_e u_e and dc/dθ_e = −s(ρ_e) u_eᵀ (dK_e/dθ) u_e.
        """
        s = self.scale(rho, penal)
        ke = self.element_matrices(theta)
        u = self.solve(s[:, None] * ke)
        ue = u[self.edof]
        uu = (ue[:, :, None] * ue[:, None, :]).reshape(self.nel, 64)
        energy = np.einsum("ek,ek->e", uu, ke)
        dke = angle_basis_derivative(theta) @ self.em.kbasis
        dtheta = -s * np.einsum("ek,ek->e", uu, dke)
        drho = -penal * rho ** (penal - 1.0) * (1.0 - self.emin_ratio) * energy
        c = float(self.problem.force @ u)
        return c, drho, dtheta, u

    def element_stress_moments(self, u: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Σ_e = Σ_gp σ σᵀ (nel, 3, 3) of the full-density stresses (MPa) at the four Gauss points."""
        D = np.einsum("ek,kij->eij", angle_basis(theta), self.em.dbasis)
        ue = u[self.edof]
        eps = np.einsum("gia,ea->egi", self.em.b_gauss, ue)
        sig = np.einsum("eij,egj->egi", D, eps)
        return np.einsum("egi,egj->eij", sig, sig)

    def principal_stress_angle(self, u: np.ndarray, d_element: np.ndarray) -> np.ndarray:
        """Direction (rad, [-π/2, π/2)) of the larger-magnitude principal stress at element centres.

        d_element: (3, 3) or (nel, 3, 3) constitutive matrix used to turn strains into stresses.
        """
        eps = u[self.edof] @ self.em.b_centre.T
        sig = np.einsum("...ij,ej->ei", d_element, eps)
        sxx, syy, txy = sig[:, 0], sig[:, 1], sig[:, 2]
        base = 0.5 * np.arctan2(2 * txy, sxx - syy)  # direction of the algebraically larger principal stress
        mean, rad = 0.5 * (sxx + syy), np.hypot(0.5 * (sxx - syy), txy)
        # The fiber should carry the principal stress of larger magnitude, which is the smaller one when the
        # element is mainly in compression.
        ang = np.where(mean >= 0, base, base + np.pi / 2)
        ang = np.where(rad + abs(mean) > 0, ang, 0.0)
        return wrap_angle(ang)


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Map angles (rad) to [-π/2, π/2); fiber directions are modulo π."""
    return np.mod(np.asarray(theta) + np.pi / 2, np.pi) - np.pi / 2


_CANDIDATES = np.linspace(-np.pi / 2, np.pi / 2, 180, endpoint=False)


def best_stress_angle(sigma_moments: np.ndarray, sbasis: np.ndarray) -> np.ndarray:
    """Per element, the θ (rad) minimising the complementary energy trace(S(θ) Σ_e).

    The objective is a trig polynomial Σ_k a_ek φ_k(θ); its minimum is located on a 1° grid and polished by
    Newton steps (all vectorised).
    """
    a = np.einsum("eij,kij->ek", sigma_moments, sbasis)
    vals = a @ angle_basis(_CANDIDATES).T
    t = _CANDIDATES[np.argmin(vals, axis=1)]
    for _ in range(3):
        c2, s2, c4, s4 = np.cos(2 * t), np.sin(2 * t), np.cos(4 * t), np.sin(4 * t)
        g1 = a[:, 1] * -2 * s2 + a[:, 2] * 2 * c2 + a[:, 3] * -4 * s4 + a[:, 4] * 4 * c4
        g2 = a[:, 1] * -4 * c2 + a[:, 2] * -4 * s2 + a[:, 3] * -16 * c4 + a[:, 4] * -16 * s4
        step = np.where(g2 > 0, -g1 / np.where(g2 > 0, g2, 1.0), 0.0)
        t = t + np.clip(step, -np.pi / 180, np.pi / 180)
    return wrap_angle(t)


# ------------------------------------------------------------------------------------------------------ optimiser


@dataclass
class TooConfig:
    """Optimisation parameters. Lengths in mm except ``rmin`` (in elements); angles in rad."""

    volfrac: float = 0.5
    penal: float = 3.0
    rmin: float = 3.0                 # density filter radius, elements
    move: float = 0.2                 # OC move limit on design densities at beta <= move_beta
    move_beta: float = 4.0            # above this beta the move limit shrinks as move·move_beta/beta (sharp
                                      # projections make OC oscillate otherwise)
    betas: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0)   # Heaviside continuation; () = no projection
    eta: float = 0.5                  # projection threshold
    iters_per_beta: int = 40          # at most this many iterations at each β
    min_iters_per_beta: int = 10
    tol: float = 0.005                # advance β when max design change < tol ...
    ctol: float = 1e-3                # ... or the compliance moved less than ctol (relative) over 5 iterations
    angle_update: str = "stress"      # "stress" | "gradient" | "none"
    angle_move: float = math.pi / 8   # max angle change per iteration, rad
    emin_ratio: float = 1e-9
    h: float = 1.0                    # element size, mm
    thickness: float = 2.0            # mm
    material: Material = field(default_factory=Material)


@dataclass
class TooResult:
    """Result on the element grid: arrays are (nely, nelx), row index = y.

    density: physical (projected) density in [0, 1]; theta: fiber angle in [-π/2, π/2) rad;
    compliance: final Fᵀu in N·mm; history: compliance per iteration (N·mm); x, y: cell centres in mm.
    """

    density: np.ndarray
    theta: np.ndarray
    compliance: float
    volume: float
    iterations: int
    history: np.ndarray
    x: np.ndarray
    y: np.ndarray


def project(xt: np.ndarray, beta: float | None, eta: float) -> tuple[np.ndarray, np.ndarray]:
    """tanh Heaviside projection (Wang et al. 2011) and its derivative; ``beta=None`` is the identity."""
    if beta is None:
        return xt, np.ones_like(xt)
    den = math.tanh(beta * eta) + math.tanh(beta * (1 - eta))
    th = np.tanh(beta * (xt - eta))
    return (math.tanh(beta * eta) + th) / den, beta * (1 - th * th) / den


def physical_density(model: FEModel, x: np.ndarray, beta: float | None, eta: float = 0.5) -> np.ndarray:
    """Design variables -> physical densities (filter, then projection)."""
    return project(model.filter(x), beta, eta)[0]


def design_sensitivity(model: FEModel, x: np.ndarray, drho: np.ndarray, beta: float | None,
                       eta: float = 0.5) -> np.ndarray:
    """Chain rule of a physical-density gradient back to the design variables."""
    _, dproj = project(model.filter(x), beta, eta)
    return model.filter_adjoint(drho * dproj)


def _oc_update(model: FEModel, x, dc, beta, cfg: TooConfig, move: float):
    """Optimality-criteria step with bisection on the Lagrange multiplier so the physical volume is met."""
    dv = design_sensitivity(model, x, np.ones_like(x), beta, cfg.eta)
    ratio = np.maximum(-dc, 0.0) / np.maximum(dv, 1e-30)
    ratio = ratio / max(float(ratio.mean()), 1e-300)  # scale-free, so the bracket below always holds
    lo, hi = 1e-12, 1e12
    lower, upper = np.maximum(0.0, x - move), np.minimum(1.0, x + move)
    for _ in range(200):
        lmid = math.sqrt(lo * hi)  # geometric bisection: the multiplier spans many decades
        xnew = np.clip(x * np.sqrt(ratio / lmid), lower, upper)
        if physical_density(model, xnew, beta, cfg.eta).mean() > cfg.volfrac:
            lo = lmid
        else:
            hi = lmid
        if hi / lo < 1 + 1e-9:
            break
    return xnew


def optimise(problem: Problem, cfg: TooConfig = TooConfig(), verbose: bool = False) -> TooResult:
    """Run the TOO: OC density updates with β continuation, and per-iteration angle updates."""
    with _one_blas_thread():
        return _optimise(problem, cfg, verbose)


def _optimise(problem: Problem, cfg: TooConfig, verbose: bool) -> TooResult:
    model = FEModel(problem, cfg.material, cfg.h, cfg.thickness, cfg.rmin, cfg.emin_ratio)
    nel = model.nel
    x = np.full(nel, cfg.volfrac)

    # Start angles: principal stress directions of a uniform-density solve with the angle-averaged material.
    u0 = model.solve(np.broadcast_to(model.em.k_iso, (nel, 64)).copy())
    theta = model.principal_stress_angle(u0, model.em.dbasis[0])

    betas: list[float | None] = list(cfg.betas) if cfg.betas else [None]
    history = []
    it = 0
    for beta in betas:
        for k in range(cfg.iters_per_beta):
            rho = physical_density(model, x, beta, cfg.eta)
            c, drho, dth, u = model.compliance_and_sensitivities(rho, theta, cfg.penal)
            history.append(c)
            it += 1
            dx = design_sensitivity(model, x, drho, beta, cfg.eta)
            move = cfg.move * min(1.0, cfg.move_beta / beta) if beta else cfg.move
            xnew = _oc_update(model, x, dx, beta, cfg, move)
            theta = _angle_step(model, u, theta, dth, cfg)
            change = float(np.abs(xnew - x).max())
            x = xnew
            if verbose:
                print(f"it {it:4d} beta {beta} c {c:.6g} vol {rho.mean():.4f} change {change:.4f}")
            stalled = k >= 5 and abs(history[-1] - history[-6]) < cfg.ctol * history[-1]
            if k + 1 >= cfg.min_iters_per_beta and (change < cfg.tol or stalled):
                break

    rho = physical_density(model, x, betas[-1], cfg.eta)
    c, *_ = model.compliance_and_sensitivities(rho, theta, cfg.penal)
    history.append(c)
    nelx, nely = problem.nelx, problem.nely
    return TooResult(density=rho.reshape(nely, nelx), theta=wrap_angle(theta).reshape(nely, nelx),
                     compliance=c, volume=float(rho.mean()), iterations=it, history=np.array(history),
                     x=(np.arange(nelx) + 0.5) * cfg.h, y=(np.arange(nely) + 0.5) * cfg.h)


def _angle_step(model: FEModel, u, theta, dth, cfg: TooConfig) -> np.ndarray:
    if cfg.angle_update == "none":
        return theta
    if cfg.angle_update == "gradient":
        # Normalised steepest descent: the largest-sensitivity element turns by angle_move.
        scale = float(np.abs(dth).max())
        return wrap_angle(theta - cfg.angle_move * dth / scale) if scale > 0 else theta
    if cfg.angle_update == "stress":
        target = best_stress_angle(model.element_stress_moments(u, theta), model.em.sbasis)
        delta = wrap_angle(target - theta)
        return wrap_angle(theta + np.clip(delta, -cfg.angle_move, cfg.angle_move))
    raise ValueError(f"unknown angle_update {cfg.angle_update!r} (stress | gradient | none)")


# ------------------------------------------------------------------------------------------------------ output


DEFAULT_CONFIGS = {
    "mbb": TooConfig(volfrac=0.5),
    "cantilever": TooConfig(volfrac=0.4),   # 0.4 gives the clean two-bay truss; 0.5 adds thin struts
}


def theta_float32(theta: np.ndarray) -> np.ndarray:
    """Angles (rad) as float32 still inside [-π/2, π/2) when read back as float64.

    float32(±π/2) lies outside ±π/2, so rounding can push an angle out of the range; such values are the
    same fiber direction as the float32 just above -π/2.
    """
    t32 = wrap_angle(theta).astype(np.float32)
    lo = np.nextafter(np.float32(-np.pi / 2), np.float32(0))
    t64 = t32.astype(np.float64)
    return np.where((t64 >= np.pi / 2) | (t64 < -np.pi / 2), lo, t32).astype(np.float32)


def save_result(result: TooResult, cfg: TooConfig, problem_name: str, path: Path) -> None:
    """Write the TOO ``.npz`` (x, y mm; density, theta (ny, nx) float32; thickness mm; metadata)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path,
        x=result.x.astype(np.float64), y=result.y.astype(np.float64),
        density=np.clip(result.density, 0.0, 1.0).astype(np.float32), theta=theta_float32(result.theta),
        thickness=np.float64(cfg.thickness),
        compliance=np.float64(result.compliance), volfrac=np.float64(result.volume),
        iterations=np.int64(result.iterations),
        compliance_history=result.history.astype(np.float32),
        problem=np.array(problem_name), penal=np.float64(cfg.penal), rmin=np.float64(cfg.rmin),
        material=np.array([cfg.material.E1, cfg.material.E2, cfg.material.G12, cfg.material.nu12]),
    )


def save_picture(result: TooResult, path: Path, title: str = "", stride: int = 2) -> None:
    """Density in grey with a short fiber segment per ``stride``×``stride`` cells where density > 0.5."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    ny, nx = result.density.shape
    h = result.x[1] - result.x[0] if nx > 1 else 1.0
    fig, ax = plt.subplots(figsize=(12, 12 * ny / nx + 0.8), dpi=110)
    ax.imshow(result.density, origin="lower", cmap="Greys", vmin=0, vmax=1,
              extent=(0, nx * h, 0, ny * h), interpolation="nearest")
    jj, ii = np.meshgrid(np.arange(0, ny, stride), np.arange(0, nx, stride), indexing="ij")
    jj, ii = jj.ravel(), ii.ravel()
    solid = result.density[jj, ii] > 0.5
    jj, ii = jj[solid], ii[solid]
    t = result.theta[jj, ii]
    cx, cy = result.x[ii], result.y[jj]
    half = 0.45 * stride * h
    segs = np.stack([np.stack([cx - half * np.cos(t), cy - half * np.sin(t)], 1),
                     np.stack([cx + half * np.cos(t), cy + half * np.sin(t)], 1)], axis=1)
    ax.add_collection(LineCollection(segs, colors="tab:orange", linewidths=1.0))
    ax.set_xlim(0, nx * h)
    ax.set_ylim(0, ny * h)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def run_problem(name: str, nelx: int = 120, nely: int = 40, out_dir: Path | None = None,
                verbose: bool = False) -> TooResult:
    """Solve problem ``name`` ("mbb" | "cantilever") and write ``<out_dir>/<name>/too.npz`` and ``too.png``."""
    out_dir = REPO / "fixtures" if out_dir is None else Path(out_dir)
    cfg = DEFAULT_CONFIGS[name]
    problem = PROBLEMS[name](nelx, nely)
    t0 = time.perf_counter()
    result = optimise(problem, cfg, verbose=verbose)
    dt = time.perf_counter() - t0
    save_result(result, cfg, name, out_dir / name / "too.npz")
    save_picture(result, out_dir / name / "too.png",
                 title=f"{name} {nelx}×{nely}: c = {result.compliance:.4g} N·mm, "
                       f"V = {result.volume:.3f}, {result.iterations} it")
    grey = float(np.mean((result.density > 0.1) & (result.density < 0.9)))
    print(f"{name}: compliance {result.compliance:.6g} N·mm, volume {result.volume:.4f}, "
          f"iterations {result.iterations}, grey fraction {grey:.3f}, time {dt:.1f} s")
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem", choices=[*PROBLEMS, "all"])
    ap.add_argument("--nelx", type=int, default=120)
    ap.add_argument("--nely", type=int, default=40)
    ap.add_argument("--out-dir", type=Path, default=None, help="default: the repo's fixtures/")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    names = list(PROBLEMS) if args.problem == "all" else [args.problem]
    for name in names:
        run_problem(name, args.nelx, args.nely, args.out_dir, args.verbose)
    return 0


if __name__ == "__main__":
    sys.exit(main())
