"""Baseline planners (cam.baselines): evenly spaced streamlines and Poisson isocontours."""

from __future__ import annotations

import hashlib
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from cam import metrics
from cam.baselines import (
    PLANNERS,
    PoissonOptions,
    StreamlineOptions,
    clip_polylines,
    plan_poisson,
    plan_streamlines,
)
from cam.baselines.poisson import comb_normals, solve_poisson
from cam.baselines.streamlines import triangulate_polygon
from cam.strands import FIBER
from geometry.field import OrientationField

ROOT = Path(__file__).resolve().parents[1]
W = 1.0
RECT = shapely.box(0.0, 0.0, 40.0, 12.0)
# Plate with a hole and a notch: holes, concave corners and a boundary that cuts roads.
PLATE = shapely.box(0.0, 0.0, 30.0, 14.0).difference(shapely.Point(12.0, 7.0).buffer(3.0)).difference(
    shapely.box(22.0, 5.0, 31.0, 9.0))


def concentric(centre, bounds, spacing=0.25) -> OrientationField:
    """Roads along circles about ``centre`` (mm): θ = polar angle + π/2."""
    cx, cy = centre
    return OrientationField.from_function(
        lambda p: np.arctan2(p[:, 1] - cy, p[:, 0] - cx) + np.pi / 2, bounds, spacing)


def offsets(strands, angle):
    """Each strand's mean and spread of distance along the normal of direction ``angle`` (mm)."""
    n = np.array([-math.sin(angle), math.cos(angle)])
    d = [s.points @ n for s in strands]
    return np.array([x.mean() for x in d]), np.array([np.ptp(x) for x in d])


@pytest.fixture(scope="module")
def uniform_runs():
    angle = 0.3
    field = OrientationField.uniform(angle)
    return angle, field, {name: fn(RECT, field, W) for name, fn in PLANNERS.items()}


@pytest.mark.parametrize("name", ["streamlines", "poisson"])
def test_uniform_field_gives_parallel_roads_at_road_spacing(uniform_runs, name):
    angle, field, runs = uniform_runs
    strands = runs[name]
    assert len(strands) >= 10
    assert all(s.kind == FIBER and s.source == name for s in strands)
    mean, spread = offsets(strands, angle)
    # Straight and along the field: no strand drifts across its normal.
    assert spread.max() < 0.05 * W
    assert metrics.alignment(strands, field) > 0.999
    # Pieces of one road (split by the boundary) share an offset; spacing is between distinct roads.
    roads = np.unique(np.round(mean / (0.05 * W)) * 0.05 * W)
    gaps = np.diff(roads)
    assert abs(gaps.mean() - W) < 0.1 * W
    assert gaps.min() > 0.85 * W  # neighbours never (much) closer than a road width


def test_poisson_uniform_spacing_is_exact(uniform_runs):
    # φ = n·x exactly, so contours are exactly w apart and fill the slice up to thin edge slivers.
    angle, field, runs = uniform_runs
    mean, _ = offsets(runs["poisson"], angle)
    roads = np.unique(np.round(mean, 3))
    np.testing.assert_allclose(np.diff(roads), W, atol=1e-3)
    cov = metrics.coverage(runs["poisson"], RECT, W)
    assert cov["overlap"] < 1e-3
    assert cov["void"] < 0.05


@pytest.mark.parametrize("name", ["streamlines", "poisson"])
def test_strands_stay_inside_and_are_long_enough(name):
    field = concentric((12.0, 7.0), (-1, -1, 32, 15))
    strands = PLANNERS[name](PLATE, field, W)
    assert strands
    loose = PLATE.buffer(1e-6)
    for s in strands:
        assert shapely.contains_xy(loose, s.points[:, 0], s.points[:, 1]).all()
        assert s.length >= 2.0 * W - 1e-9
    assert metrics.alignment(strands, field) > 0.97
    assert metrics.coverage(strands, PLATE, W)["outside"] < 0.1


@pytest.mark.parametrize("name", ["streamlines", "poisson"])
def test_deterministic(name):
    field = concentric((12.0, 7.0), (-1, -1, 32, 15))
    a = PLANNERS[name](PLATE, field, W)
    b = PLANNERS[name](PLATE, field, W)
    assert len(a) == len(b)
    for s, t in zip(a, b):
        np.testing.assert_array_equal(s.points, t.points)
        assert s.closed == t.closed


def _digest(strands) -> str:
    return hashlib.sha1(b"".join(s.points.tobytes() for s in strands)).hexdigest()


def test_streamlines_reproducible_across_processes():
    # A seed taken from the clock or the process would only show up in a fresh interpreter.
    code = ("import hashlib, shapely; from cam.baselines import plan_streamlines; "
            "from geometry.field import OrientationField; "
            "s = plan_streamlines(shapely.box(0, 0, 40, 12), OrientationField.uniform(0.3), 1.0); "
            "print(hashlib.sha1(b''.join(x.points.tobytes() for x in s)).hexdigest())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == _digest(plan_streamlines(RECT, OrientationField.uniform(0.3), W))


def test_streamline_seed_changes_the_layout_not_the_quality():
    field = OrientationField.uniform(0.3)
    a = plan_streamlines(RECT, field, W, StreamlineOptions(seed=0))
    b = plan_streamlines(RECT, field, W, StreamlineOptions(seed=5))
    assert [s.points.shape for s in a] != [s.points.shape for s in b] or any(
        not np.array_equal(s.points, t.points) for s, t in zip(a, b))
    assert metrics.alignment(b, field) > 0.999


def test_poisson_concentric_field_gives_circles_w_apart():
    # A concentric field is a gradient (n = r̂), so φ = |x − c| and the roads are circles at
    # radii w/2, 3w/2, ... about the centre, each one closed strand.
    centre = np.array([0.0, 0.0])
    disc = shapely.Point(0, 0).buffer(10.0, quad_segs=64)
    field = concentric(centre, (-11, -11, 11, 11))
    strands = plan_poisson(disc, field, W)
    radii = [np.linalg.norm(s.points - centre, axis=1) for s in strands]
    big = [r for r in radii if r.mean() > 2 * W]  # the tip of the cone is smoothed by the grid
    assert len(big) >= 7
    assert all(s.closed for s, r in zip(strands, radii) if r.mean() > 2 * W)
    assert max(np.ptp(r) for r in big) < 0.05 * W
    means = np.sort([r.mean() for r in big])
    np.testing.assert_allclose(np.diff(means), W, atol=0.05 * W)
    assert metrics.alignment(strands, field) > 0.99


def test_combing_orients_normals_across_the_vertical():
    # Circles about a point to the left: the road direction passes through vertical at y = 6, where
    # θ in [-π/2, π/2) jumps by π and the raw normal flips. Combing removes the flip.
    centre = (-30.0, 6.0)
    field = concentric(centre, (-1, -1, 41, 13))
    combed = solve_poisson(RECT, field, 0.25)
    raw = solve_poisson(RECT, field, 0.25, comb=False)
    assert combed.cut_edges == 0 and raw.cut_edges > 0
    good = plan_poisson(RECT, field, W)
    bad = plan_poisson(RECT, field, W, PoissonOptions(comb=False))
    assert metrics.alignment(good, field) > 0.999
    assert len(good) < len(bad)
    r = [np.linalg.norm(s.points - np.array(centre), axis=1) for s in good]
    assert max(np.ptp(x) for x in r) < 0.05 * W  # every road one arc of one circle


def test_comb_normals_flips_to_agree_along_a_chain():
    rng = np.random.default_rng(1)
    angles = np.linspace(0.0, 3.0, 30)  # a smoothly turning normal ...
    normals = np.column_stack([np.cos(angles), np.sin(angles)]) * rng.choice([-1.0, 1.0], (30, 1))  # ... sign-scrambled
    i, j = np.arange(29), np.arange(1, 30)
    signs = comb_normals(normals, i, j)
    combed = normals * signs[:, None]
    assert np.all(np.einsum("ij,ij->i", combed[i], combed[j]) > 0)
    assert signs[0] == 1.0


def test_triangulation_covers_the_slice():
    verts, tris = triangulate_polygon(PLATE, 0.5)
    a, b, c = (verts[tris[:, k]] for k in range(3))
    area = 0.5 * ((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    assert np.all(area > 0)  # counter-clockwise, none degenerate
    # The mesh is the slice up to the chords of the hole's arc.
    assert abs(area.sum() - PLATE.area) < 0.01 * PLATE.area
    assert shapely.contains_xy(PLATE.buffer(1e-6), verts[:, 0], verts[:, 1]).all()


def test_clip_polylines_keeps_rings_and_joins_a_cut_seam():
    ring = np.column_stack([5 * np.cos(t := np.linspace(0, 2 * np.pi, 65)), 5 * np.sin(t)])
    whole = clip_polylines([ring], shapely.box(-10, -10, 10, 10), 1.0, "t")
    assert len(whole) == 1 and whole[0].closed and len(whole[0].points) == 64
    # A notch across the ring away from its seam (at angle 0): one open piece around the rest.
    notched = shapely.box(-10, -10, 10, 10).difference(shapely.box(-11, -1, -4, 1))
    pieces = clip_polylines([ring], notched, 1.0, "t")
    assert len(pieces) == 1 and not pieces[0].closed
    assert pieces[0].length == pytest.approx(2 * np.pi * 5 - 10 * np.arcsin(1 / 5), rel=0.01)
    # Short pieces go.
    assert clip_polylines([np.array([[0, 0], [0.5, 0]])], shapely.box(-1, -1, 1, 1), 1.0, "t") == []


def test_bad_inputs_raise():
    field = OrientationField.uniform(0.0)
    with pytest.raises(ValueError):
        plan_streamlines(RECT, field, 0.0)
    with pytest.raises(ValueError):
        plan_poisson(RECT, field, -1.0)
    with pytest.raises(ValueError):
        StreamlineOptions(radius_factor=0.0)
    with pytest.raises(ValueError):
        PoissonOptions(grid_factor=0.0)


def test_timings_are_reported():
    field = OrientationField.uniform(0.0)
    t1, t2 = {}, {}
    plan_streamlines(RECT, field, 2.0, timings=t1)
    plan_poisson(RECT, field, 2.0, timings=t2)
    assert set(t1) == {"mesh", "trace", "clip"} and set(t2) == {"solve", "contour", "clip"}
    assert all(v >= 0 for v in (*t1.values(), *t2.values()))


MBB = ROOT / "fixtures" / "mbb" / "too.npz"


@pytest.mark.skipif(not MBB.exists(), reason="MBB TOO fixture not generated")
def test_mbb_fixture_baselines_align_and_fill():
    from geometry.field import load_field
    from geometry.parts import read_too, too_outline

    polygon = too_outline(read_too(MBB))
    field = load_field(MBB)
    w = 2.0  # coarse roads keep this test quick; the README's figures use the profile's 0.9 mm
    for name in ("streamlines", "poisson"):  # the field-following baselines (concentric ignores the field)
        strands = PLANNERS[name](polygon, field, w)
        cov = metrics.coverage(strands, polygon, w)
        assert metrics.alignment(strands, field) > 0.95, name
        assert cov["void"] < 0.35 and cov["overlap"] < 0.1 and cov["outside"] < 0.15, name
        # Many more discrete roads than the spline planner's few per layer: the paper's point.
        assert len(strands) >= 10, name


def test_streamlines_survive_zero_area_triangles():
    """A 3 × 31 mm strip at 45°: Delaunay of its densified straight edges makes exactly flat triangles
    on the boundary, which the streamline package refuses ("an area of zero", issue #18). They are
    left out of the mesh, and the strip still gets its streamlines."""
    from shapely import affinity
    from shapely.geometry import box

    from cam.baselines.streamlines import triangulate_polygon
    from geometry.field import OrientationField

    strip = affinity.rotate(box(0, 0, 3, 31), 45)
    verts, tris = triangulate_polygon(strip, 0.5 * 0.9)
    a, b, c = (verts[tris[:, k]] for k in range(3))
    cross = (b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]
    assert (cross > 0).all()  # counter-clockwise, none flat
    strands = plan_streamlines(strip, OrientationField.uniform(0.3), 0.9)
    assert len(strands) >= 3  # ~3 mm wide at 0.9 mm roads: a few lines along the strip


def test_poisson_grid_is_bounded_on_large_slices():
    """The Poisson baseline's grid spacing grows on slices whose grid would pass ``max_nodes`` (a
    311 × 222 mm slice ran past 5 minutes, issue #18), and stays grid_factor × w on small ones (the
    MBB half-beam's roads do not move)."""
    from shapely.geometry import box

    from cam.baselines.poisson import PoissonOptions, grid_spacing, solve_poisson
    from geometry.field import OrientationField

    opt = PoissonOptions()
    assert grid_spacing(box(0, 0, 60, 20), 0.9, opt) == pytest.approx(opt.grid_factor * 0.9)
    small = PoissonOptions(max_nodes=20_000)  # the same rule on a cap that solves in well under a second
    h = grid_spacing(box(0, 0, 1000, 1000), 0.9, small)
    assert h > small.grid_factor * 0.9
    sol = solve_poisson(box(0, 0, 1000, 1000), OrientationField.uniform(0.0), h)
    assert sol.phi.size <= small.max_nodes * 1.02  # the grid as solve_poisson lays it (arange rounding)
