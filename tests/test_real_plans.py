"""Every realistic part plans (issue 18): `fiberslice plan PART --field contour`, default profile, exits 0
with G-code whose fiber keeps r_min, stays on the bed, and carries fiber wherever the part has room.

Coarse roads and layers keep the corpus inside the CI budget (13 parts): the planner runs the same
stages at w 1.8 mm as at 0.9, on about a quarter of the roads and half the layers.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from tests.conftest import run_cli

REAL = Path(__file__).resolve().parents[1] / "fixtures" / "real"
PARTS = sorted(json.loads((REAL / "expected.json").read_text())["parts"])
COARSE = ("--road-width", "1.8", "--layer-height", "1.5", "--first-layer-height", "1.5", "--jobs", "2")
#: The report's radius tolerance (a shortfall up to 1 % of r_min counts as kept, as in the fitter).
R_KEPT = 0.99
#: Parts with room for fiber somewhere: a region wider than a fiber ring or U-turn (2 r_min + w).
#: The T-nut's arms are 6 mm and its shells' union is all there is; it may rightly print plastic.
NO_ROOM = {"tnut_two_shells.stl"}


@pytest.mark.parametrize("name", PARTS)
def test_corpus_part_plans(name, tmp_path):
    res = run_cli("-q", "plan", REAL / name, "--field", "contour", *COARSE, "--out-dir", tmp_path)
    assert res.returncode == 0, res.stderr
    assert "internal error" not in res.stderr and "Traceback" not in res.stderr
    stem = Path(name).stem
    report = json.loads((tmp_path / f"{stem}.report.json").read_text())
    totals = report["totals"]
    r_min = report["process"]["fiber"]["min_turning_radius"]
    fiber_layers = [lp for lp in report["layers"] if lp["fiber_strands"]]
    if name not in NO_ROOM:
        assert fiber_layers, "no layer carries fiber although the part has room for it"
        assert totals["fiber_mm"] > 0
    for lp in fiber_layers:  # the radius is reported over the fiber roads of a layer that has them
        assert lp["min_turning_radius_mm"] is None or lp["min_turning_radius_mm"] >= R_KEPT * r_min, lp["index"]
    # Every move on the bed (the writer refuses otherwise; check the written file too).
    bed = report["process"]["machine"]["bed_size"]
    gcode = (tmp_path / f"{stem}.gcode").read_text()
    xs = [float(v) for v in re.findall(r"^G[01] .*?X(-?[\d.]+)", gcode, re.M)]
    ys = [float(v) for v in re.findall(r"^G[01] .*?Y(-?[\d.]+)", gcode, re.M)]
    assert xs and ys
    assert 0.0 <= min(xs) and max(xs) <= bed[0] and 0.0 <= min(ys) and max(ys) <= bed[1]
