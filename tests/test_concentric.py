"""The concentric baseline (cam.baselines.concentric): rings joined into spirals that keep r_min."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from cam import metrics
from cam.baselines import plan_baseline
from cam.baselines.concentric import ConcentricOptions, plan_concentric
from cam.strands import FIBER
from tests.conftest import FIXTURES, run_cli

W = 0.9
R_MIN = 3.0
#: The radius a road keeps when it keeps r_min: the ordering's and the compare table's 1 % slack.
KEPT = R_MIN * 0.99


def _min_radius(strands) -> float:
    return min(float(metrics.turning_radii(s.points, s.closed).min()) for s in strands)


def _share(strands, polygon) -> float:
    return sum(s.length for s in strands) * W / polygon.area


def test_rectangle_is_one_spiral_w_apart():
    """A 60 × 30 mm plate: every ring is one chain, printed as one strand; passes stay w apart (the
    footprint's overlap is only the lane-change tips), corners and lane changes keep r_min."""
    rect = shapely.box(0.0, 0.0, 60.0, 30.0)
    strands = plan_concentric(rect, None, W, ConcentricOptions(min_radius=R_MIN))
    assert len(strands) == 1 and strands[0].kind == FIBER and strands[0].source == "concentric"
    assert _min_radius(strands) >= KEPT
    cov = metrics.coverage(strands, rect, W)
    assert cov["overlap"] < 0.01
    assert cov["outside"] < 0.005
    # Rings stop where the core is narrower than a ring with r_min corners (2 r_min + w): 0.83 measured.
    assert _share(strands, rect) > 0.8


def test_plate_with_hole_has_few_strands_and_keeps_r_min():
    """Rings round the hole and rings from the edge meet; each chain is one strand unless a turn is too
    tight. 11 strands on a 100 × 40 plate with a 16 mm hole (measured), against 48 fiber strands a layer
    of the spline planner on the Kirsch field."""
    plate = shapely.box(0.0, 0.0, 100.0, 40.0).difference(shapely.Point(50.0, 20.0).buffer(8.0, quad_segs=64))
    strands = plan_concentric(plate, None, W, ConcentricOptions(min_radius=R_MIN))
    assert 1 <= len(strands) <= 15
    assert _min_radius(strands) >= KEPT
    loose = plate.buffer(1e-6)
    assert all(shapely.contains_xy(loose, s.points[:, 0], s.points[:, 1]).all() for s in strands)
    assert _share(strands, plate) > 0.8
    assert metrics.coverage(strands, plate, W)["overlap"] < 0.02


def test_thin_rib_gets_no_fiber_unless_r_min_allows_it():
    """A 4 mm rib cannot hold a closed ring with 3 mm corners: no fiber there (gap fill prints it);
    with r_min 0 (sharp corners allowed) it gets rings."""
    rib = shapely.box(0.0, 0.0, 50.0, 4.0)
    assert plan_concentric(rib, None, W, ConcentricOptions(min_radius=R_MIN)) == []
    plain = plan_concentric(rib, None, W, ConcentricOptions(min_radius=0.0))
    assert plain and _share(plain, rib) > 0.7


@pytest.mark.parametrize("shape", [
    shapely.Point(0.0, 0.0).buffer(20.0, quad_segs=64),  # rings that end round a small core
    shapely.box(0, 0, 60, 12).union(shapely.box(0, 0, 12, 40)),  # an L: concave corner
    shapely.Polygon([(0, 0), (40, 0), (20, 35)]),  # sharp corners rounded to r_min
    shapely.box(0, 0, 30, 30).difference(shapely.box(10, 10, 20, 20)).union(shapely.box(40, 0, 60, 20)),
])
def test_every_strand_keeps_r_min_and_stays_inside(shape):
    strands = plan_concentric(shape, None, W, ConcentricOptions(min_radius=R_MIN))
    assert strands
    assert _min_radius(strands) >= KEPT
    loose = shape.buffer(1e-6)
    for s in strands:
        assert shapely.contains_xy(loose, s.points[:, 0], s.points[:, 1]).all()
        assert s.length >= 2.0 * W
    assert metrics.coverage(strands, shape, W)["overlap"] < 0.03


def test_deterministic_and_plan_baseline_passes_r_min():
    plate = shapely.box(0.0, 0.0, 40.0, 20.0)
    a = plan_baseline("concentric", plate, None, W, min_radius=R_MIN)
    b = plan_concentric(plate, None, W, ConcentricOptions(min_radius=R_MIN))
    assert len(a) == len(b) and all(np.array_equal(s.points, t.points) for s, t in zip(a, b))
    # A larger r_min is honoured: rounder corners, never tighter than asked.
    big = plan_baseline("concentric", plate, None, W, min_radius=5.0)
    assert _min_radius(big) >= 5.0 * 0.99


def test_plan_cli_runs_the_concentric_planner(tmp_path):
    res = run_cli("-q", "plan", FIXTURES / "parts" / "plate_hole.stl", "--field", "contour", "--planner", "concentric",
                  "--layer-height", "0.5", "--out-dir", tmp_path)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "plate_hole.gcode").exists()
    assert "fiber" in res.stdout
