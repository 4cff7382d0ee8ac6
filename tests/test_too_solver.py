"""Tests of the TOO solver (tools/too_solver.py): material rotation, FE sensitivities, optimiser, fixtures."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tools import too_solver as ts  # noqa: E402

SMALL = dict(nelx=24, nely=8)
ANGLES = np.linspace(-np.pi / 2, np.pi / 2, 13, endpoint=False)


def _pattern_fields(model: ts.FEModel):
    """A deterministic non-uniform density and angle field on the model's grid."""
    e = np.arange(model.nel)
    rho = 0.35 + 0.6 * (0.5 + 0.5 * np.sin(0.7 * e) * np.cos(0.31 * e))
    theta = ts.wrap_angle(1.3 * np.sin(0.17 * e) + 0.4 * np.cos(0.53 * e))
    return rho, theta


# ------------------------------------------------------------------------------------------- material and element

def test_rotated_stiffness_is_the_ply_at_zero_and_swaps_at_ninety():
    m = ts.Material()
    Q = m.q_local()
    assert np.allclose(ts.rotated_stiffness(m, 0.0), Q)
    D90 = ts.rotated_stiffness(m, np.pi / 2)
    assert np.isclose(D90[0, 0], Q[1, 1]) and np.isclose(D90[1, 1], Q[0, 0])
    assert np.isclose(D90[2, 2], Q[2, 2]) and abs(D90[0, 2]) < 1e-9 * Q[0, 0]


def test_uniaxial_stress_along_fiber_strains_like_e1():
    m = ts.Material()
    for t in ANGLES:
        d = np.array([math.cos(t), math.sin(t)])
        sigma = np.array([d[0] ** 2, d[1] ** 2, d[0] * d[1]])  # unit uniaxial stress along the fiber
        eps = np.linalg.solve(ts.rotated_stiffness(m, t), sigma)
        eps_along = eps[0] * d[0] ** 2 + eps[1] * d[1] ** 2 + eps[2] * d[0] * d[1]
        assert eps_along == pytest.approx(1.0 / m.E1, rel=1e-10)


def test_angle_basis_reproduces_stiffness_compliance_and_element_matrix():
    m = ts.Material()
    em = ts.element_model(m, h=1.0, thickness=2.0)
    phi = ts.angle_basis(ANGLES)
    D = np.einsum("nk,kij->nij", phi, em.dbasis)
    assert np.allclose(D, ts.rotated_stiffness(m, ANGLES), rtol=1e-12, atol=1e-9)
    S = np.einsum("nk,kij->nij", phi, em.sbasis)
    assert np.allclose(S @ D, np.eye(3), atol=1e-10)
    K = (phi @ em.kbasis).reshape(-1, 8, 8)
    assert np.allclose(K, np.swapaxes(K, 1, 2), atol=1e-9)
    # Exactly three rigid-body modes (two translations, one rotation) per element.
    eig = np.linalg.eigvalsh(K)
    assert np.all(np.abs(eig[:, :3]) < 1e-9 * eig[:, -1:]) and np.all(eig[:, 3:] > 1e-3 * eig[:, -1:])
    rigid = np.array([1, 0] * 4, float), np.array([0, 1] * 4, float)
    for r in rigid:
        assert np.abs(K @ r).max() < 1e-9 * eig.max()


def test_best_stress_angle_aligns_fiber_with_uniaxial_stress():
    em = ts.element_model(ts.Material())
    for t in ANGLES:
        c, s = math.cos(t), math.sin(t)
        for mag in (1.0, -3.0):  # tension and compression both want the fiber along the load
            sig = mag * np.array([c * c, s * s, c * s])
            got = ts.best_stress_angle(np.outer(sig, sig)[None], em.sbasis)[0]
            assert abs(ts.wrap_angle(got - t)) < 1e-6


# ------------------------------------------------------------------------------------------------ sensitivities

@pytest.mark.parametrize("make", [ts.mbb_problem, ts.cantilever_problem])
def test_angle_sensitivity_matches_central_differences(make):
    model = ts.FEModel(make(**SMALL), rmin=1.5)
    rho, theta = _pattern_fields(model)
    c, _, dth, _ = model.compliance_and_sensitivities(rho, theta, 3.0)
    order = np.argsort(-np.abs(dth))
    picks = np.concatenate([order[:4], order[model.nel // 4: model.nel // 4 + 2]])
    h = 1e-5
    for e in picks:
        tp, tm = theta.copy(), theta.copy()
        tp[e] += h
        tm[e] -= h
        fd = (model.compliance_and_sensitivities(rho, tp, 3.0)[0]
              - model.compliance_and_sensitivities(rho, tm, 3.0)[0]) / (2 * h)
        assert abs(fd - dth[e]) <= 1e-4 * abs(fd), (e, fd, dth[e])
    assert np.abs(dth[picks]).min() > 1e-6 * c  # the checked elements carry real sensitivity


@pytest.mark.parametrize("beta", [None, 4.0])
def test_density_sensitivity_through_filter_and_projection(beta):
    model = ts.FEModel(ts.mbb_problem(**SMALL), rmin=2.0)
    xdes, theta = _pattern_fields(model)

    def comp(x):
        rho = ts.physical_density(model, x, beta)
        return model.compliance_and_sensitivities(rho, theta, 3.0)

    c, drho, _, _ = comp(xdes)
    dx = ts.design_sensitivity(model, xdes, drho, beta)
    order = np.argsort(-np.abs(dx))
    picks = np.concatenate([order[:4], order[model.nel // 3: model.nel // 3 + 2]])
    h = 1e-6
    for e in picks:
        xp, xm = xdes.copy(), xdes.copy()
        xp[e] += h
        xm[e] -= h
        fd = (comp(xp)[0] - comp(xm)[0]) / (2 * h)
        assert abs(fd - dx[e]) <= 1e-4 * abs(fd), (e, fd, dx[e])


def test_solver_satisfies_equilibrium_and_boundary_conditions():
    prob = ts.mbb_problem(**SMALL)
    model = ts.FEModel(prob)
    rho, theta = _pattern_fields(model)
    s = model.scale(rho, 3.0)
    ke = s[:, None] * model.element_matrices(theta)
    u = model.solve(ke)
    assert np.all(u[prob.fixed] == 0.0)
    # Internal nodal forces K u equal the applied loads at every free dof.
    fint = np.zeros(model.ndof)
    np.add.at(fint, model.edof, np.einsum("eab,eb->ea", ke.reshape(-1, 8, 8), u[model.edof]))
    assert np.allclose(fint[model.free], prob.force[model.free], atol=1e-9)
    # The loaded top-left node moves down.
    assert u[2 * ts.node_id(0, SMALL["nely"], SMALL["nelx"]) + 1] < 0


# ------------------------------------------------------------------------------------------------------ optimiser

SMALL_CFG = ts.TooConfig(rmin=1.5, betas=(1.0, 2.0, 4.0), iters_per_beta=20)


@pytest.fixture(scope="module")
def small_run():
    return ts.optimise(ts.mbb_problem(**SMALL), SMALL_CFG)


def test_optimiser_lowers_compliance_and_meets_volume(small_run):
    h = small_run.history
    assert small_run.compliance < 0.5 * h[0]  # well below the uniform-density start
    assert small_run.volume == pytest.approx(SMALL_CFG.volfrac, abs=1e-4)
    assert small_run.density.shape == (SMALL["nely"], SMALL["nelx"])
    assert 0.0 <= small_run.density.min() and small_run.density.max() <= 1.0
    assert np.all(small_run.theta >= -np.pi / 2) and np.all(small_run.theta < np.pi / 2)


def test_compliance_decreases_monotonically_ish_without_projection():
    cfg = ts.TooConfig(rmin=1.5, betas=(), iters_per_beta=25, min_iters_per_beta=25)
    res = ts.optimise(ts.mbb_problem(**SMALL), cfg)
    h = res.history
    rises = h[1:] / h[:-1] - 1.0
    assert rises.max() < 0.01          # no step raises the compliance by more than 1 %
    assert np.sum(rises > 0) <= 3      # and almost every step lowers it
    assert h[-1] < 0.5 * h[0]


def test_stress_angle_update_beats_fixed_angles():
    prob = ts.mbb_problem(**SMALL)
    fixed = ts.optimise(prob, ts.TooConfig(rmin=1.5, betas=(), iters_per_beta=25, angle_update="none"))
    moved = ts.optimise(prob, ts.TooConfig(rmin=1.5, betas=(), iters_per_beta=25, angle_update="stress"))
    assert moved.compliance < fixed.compliance


def test_optimiser_is_deterministic(small_run):
    again = ts.optimise(ts.mbb_problem(**SMALL), SMALL_CFG)
    assert np.array_equal(again.density, small_run.density)
    assert np.array_equal(again.theta, small_run.theta)
    assert np.array_equal(again.history, small_run.history)


def test_float32_angles_stay_in_half_open_range_and_keep_direction():
    t = np.concatenate([[-np.pi / 2, np.pi / 2 - 1e-9, np.pi / 2, -np.pi / 2 + 1e-9], ANGLES])
    t32 = ts.theta_float32(t).astype(np.float64)
    assert np.all(t32 >= -np.pi / 2) and np.all(t32 < np.pi / 2)
    assert np.allclose(np.cos(2 * t32), np.cos(2 * t), atol=1e-6)
    assert np.allclose(np.sin(2 * t32), np.sin(2 * t), atol=1e-6)


def test_cli_writes_npz_and_picture(tmp_path):
    assert ts.main(["cantilever", "--nelx", "24", "--nely", "8", "--out-dir", str(tmp_path)]) == 0
    with np.load(tmp_path / "cantilever" / "too.npz") as d:
        assert d["density"].shape == (8, 24) and d["theta"].shape == (8, 24)
    assert (tmp_path / "cantilever" / "too.png").stat().st_size > 1000


# ------------------------------------------------------------------------------------------------------ fixtures

@pytest.mark.parametrize("name, volfrac", [("mbb", 0.5), ("cantilever", 0.4)])
def test_checked_in_fixture_has_documented_format(name, volfrac):
    path = REPO / "fixtures" / name / "too.npz"
    assert path.stat().st_size < 300_000
    with np.load(path) as d:
        for key in ("x", "y", "density", "theta", "thickness", "compliance", "volfrac", "iterations"):
            assert key in d.files, key
        x, y, rho, theta = d["x"], d["y"], d["density"], d["theta"]
        assert x.shape == (120,) and y.shape == (40,)
        assert np.allclose(x, np.arange(120) + 0.5) and np.allclose(y, np.arange(40) + 0.5)
        assert rho.shape == (40, 120) and theta.shape == (40, 120)
        assert rho.min() >= 0.0 and rho.max() <= 1.0
        assert theta.min() >= -np.pi / 2 and theta.max() < np.pi / 2
        assert float(d["thickness"]) == 2.0
        assert float(d["volfrac"]) == pytest.approx(volfrac, abs=1e-3)
        assert rho.mean() == pytest.approx(volfrac, abs=1e-3)
        assert np.mean((rho > 0.1) & (rho < 0.9)) < 0.05  # nearly black and white
        stored_c = float(d["compliance"])
        assert int(d["iterations"]) > 0
    # The stored compliance is what the stored design gives.
    model = ts.FEModel(ts.PROBLEMS[name](120, 40))
    c, *_ = model.compliance_and_sensitivities(rho.astype(float).ravel(), theta.astype(float).ravel(), 3.0)
    assert c == pytest.approx(stored_c, rel=1e-3)
    assert (REPO / "fixtures" / name / "too.png").is_file()


def test_mbb_fixture_fibers_follow_the_chords():
    """Top and bottom chords of the MBB beam carry bending: fibers run along x there."""
    with np.load(REPO / "fixtures" / "mbb" / "too.npz") as d:
        rho, theta = d["density"].astype(float), d["theta"].astype(float)
    for rows in (slice(0, 3), slice(37, 40)):
        band_rho = rho[rows, 5:60]
        band_t = theta[rows, 5:60]
        solid = band_rho > 0.5
        assert solid.mean() > 0.9
        # Mean doubled-angle direction along x with high coherence.
        c2 = np.mean(np.cos(2 * band_t[solid]))
        assert c2 > 0.95
