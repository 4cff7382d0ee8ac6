"""The command line as a user meets it: help, summaries, outputs, one-line errors with exit 2."""

from __future__ import annotations

import json

import pytest

from tests.conftest import FIXTURES, PARTS, ROOT, run_cli


def test_help_is_fast_and_lists_commands():
    res = run_cli("--help")
    assert res.returncode == 0
    for cmd in ("slice", "export", "plan"):
        assert cmd in res.stdout
    # build123d costs seconds: --help must not import it (nor trimesh).
    import subprocess
    import sys

    probe = subprocess.run([sys.executable, "-c", "import sys, cam.cli; cam.cli.build_parser();"
                            "print('build123d' in sys.modules, 'trimesh' in sys.modules)"],
                           capture_output=True, text=True, cwd=ROOT)
    assert probe.stdout.split() == ["False", "False"]


def test_slice_prints_layers_and_draws(tmp_path):
    out = tmp_path / "layers.svg"
    js = tmp_path / "layers.json"
    res = run_cli("slice", PARTS / "plate_hole.stl", "--field", FIXTURES / "plate_hole" / "kirsch.csv",
                  "--layer-height", "0.5", "-o", out, "--json", js)
    assert res.returncode == 0, res.stderr
    rows = [line.split() for line in res.stdout.splitlines()[1:]]
    assert len(rows) == 4
    assert all(float(r[2]) == pytest.approx(3798.94, rel=1e-3) and r[4] == "1" for r in rows)
    assert "layer 4/4" in res.stderr
    assert out.read_text().startswith("<?xml")
    assert json.loads(js.read_text())["totals"]["layers"] == 4
    # Identical inputs give identical drawings.
    out2 = tmp_path / "again.svg"
    run_cli("-q", "slice", PARTS / "plate_hole.stl", "--field", FIXTURES / "plate_hole" / "kirsch.csv",
            "--layer-height", "0.5", "-o", out2)
    assert out2.read_bytes() == out.read_bytes()


def test_quiet_silences_progress(tmp_path):
    res = run_cli("-q", "slice", PARTS / "l_bracket.stl")
    assert res.returncode == 0 and res.stderr == ""


def test_export_stl(tmp_path):
    out = tmp_path / "p.stl"
    res = run_cli("-q", "export", PARTS / "l_bracket.stl", "-o", out)
    assert res.returncode == 0, res.stderr
    import trimesh

    assert trimesh.load(out).volume == pytest.approx(3066.29, rel=1e-3)


def test_plan_writes_gcode_report_and_preview(tmp_path):
    res = run_cli("plan", PARTS / "plate_hole.stl", "--field", FIXTURES / "plate_hole" / "field.npz",
                  "--out-dir", tmp_path / "out", "--layer-height", "1.0", "--first-layer-height", "1.0", "--config", "cfc_marlin",
                  "--planner", "poisson")
    assert res.returncode == 0, res.stderr
    report = json.loads((tmp_path / "out" / "plate_hole.report.json").read_text())
    assert report["stages_run"] == ["load", "slice", "poisson", "short_strands", "gap_fill", "gcode"]
    # the plastic gap fill is measured apart from the planner's roads
    layer = report["layers"][0]
    assert layer["gap_fill_roads"] > 0 and layer["void"] < layer["void_planned"]
    assert (tmp_path / "out" / "plate_hole.preview.png").stat().st_size > 1000
    assert report["process"]["process"]["layer_height"] == 1.0
    gcode = (tmp_path / "out" / "plate_hole.gcode").read_text()
    assert gcode.count(";LAYER:") == len(report["layers"]) == 2
    assert "layer 2/2" in res.stderr and "f = " in res.stdout


def _bad(tmp_path):
    nan_csv = tmp_path / "nan.csv"
    nan_csv.write_text("x,y,theta\n0,0,nan\n1,0,0\n0,1,0\n")
    far_csv = tmp_path / "far.csv"
    far_csv.write_text("x,y,theta\n1000,1000,0\n1001,1000,0\n1000,1001,0\n")
    a_file = tmp_path / "a_file"
    a_file.write_text("not a directory\n")
    mbb = FIXTURES / "mbb" / "too.npz"
    return [
        (["plan", mbb, "--out-dir", a_file], "output directory is a file"),
        (["compare", mbb, "--out-dir", a_file / "deeper"], "output directory is a file"),
        (["study", mbb, "--out-dir", a_file], "output directory is a file"),
        (["slice", tmp_path / "nope.stl"], "nope.stl: no such file"),
        (["slice", tmp_path], "not a file"),
        (["slice", PARTS / "analytic.json"], "unknown part extension"),
        (["slice", _open_corner(tmp_path)], "no closed area"),
        (["slice", PARTS / "plate_hole.stl", "--max-gap", "-1"], "max gap must be >= 0"),
        (["slice", PARTS / "no_solid.step"], "no solids"),
        (["slice", PARTS / "plate_hole.stl", "--layer-height", "0"], "layer height must be positive"),
        (["slice", PARTS / "plate_hole.stl", "--layer-height", "-1"], "layer height must be positive"),
        (["slice", PARTS / "plate_hole.stl", "--layer-height", "5"], "larger than the part"),
        (["slice", PARTS / "plate_hole.stl", "--field", nan_csv], "nan.csv"),
        (["slice", PARTS / "plate_hole.stl", "--field", far_csv], "does not overlap"),
        (["slice", PARTS / "plate_hole.stl", "-o", tmp_path / "x.gif"], "x.gif"),
        (["plan", PARTS / "plate_hole.stl", "--config", "no_such_profile", "--out-dir", tmp_path / "o"], "no_such_profile"),
        (["export", PARTS / "plate_hole.stl", "-o", PARTS / "plate_hole.stl"], "overwrite"),
    ]


def _open_corner(tmp_path):
    """Two walls meeting at a corner, 10 mm each, and nothing else: a surface, whose sections are
    open chains with ends 14 mm apart, too far to close (open_box.stl now slices: its walls close)."""
    import trimesh

    v = [(10, 0, 0), (0, 0, 0), (0, 10, 0), (10, 0, 5), (0, 0, 5), (0, 10, 5)]
    mesh = trimesh.Trimesh(v, [(0, 1, 4), (0, 4, 3), (1, 2, 5), (1, 5, 4)], process=False)
    path = tmp_path / "corner.stl"
    mesh.export(path)
    return path


def test_bad_input_one_line_exit_2_nothing_written(tmp_path):
    for args, message in _bad(tmp_path):
        before = sorted(p.name for p in tmp_path.rglob("*"))
        res = run_cli(*args)
        assert res.returncode == 2, (args, res.stderr)
        lines = [line for line in res.stderr.splitlines() if line.startswith("fiberslice: error:")]
        assert len(lines) == 1 and message in lines[0], (args, res.stderr)
        assert "Traceback" not in res.stderr
        assert sorted(p.name for p in tmp_path.rglob("*")) == before, args


def test_compare_writes_table_csv_and_figure(tmp_path):
    res = run_cli("-q", "compare", FIXTURES / "mbb" / "too.npz", "--layer-height", "1.0", "--config", "cfc_marlin",
                  "--planners", "streamlines,poisson", "--out-dir", tmp_path)
    assert res.returncode == 0, res.stderr
    md = (tmp_path / "too.compare.md").read_text()
    assert md == res.stdout
    assert "| streamlines |" in md and "| poisson |" in md
    rows = (tmp_path / "too.compare.csv").read_text().splitlines()
    assert rows[0].startswith("planner,alignment,strands_per_layer") and len(rows) == 3
    assert (tmp_path / "too.compare.png").stat().st_size > 10000


def test_compare_rejects_unknown_planner(tmp_path):
    res = run_cli("compare", FIXTURES / "mbb" / "too.npz", "--planners", "magic", "--out-dir", tmp_path)
    assert res.returncode == 2 and "unknown planner" in res.stderr and not list(tmp_path.iterdir())


def test_seed_then_fit_commands(tmp_path):
    fam = tmp_path / "mbb.families.json"
    res = run_cli("-q", "seed", FIXTURES / "mbb" / "too.npz", "-o", fam, "--preview", tmp_path / "seed.png",
                  "--layer", "0")
    assert res.returncode == 0, res.stderr
    assert "families" in res.stdout and (tmp_path / "seed.png").stat().st_size > 10000
    data = json.loads(fam.read_text())
    assert data["families"] and data["tags"]["layer"] == 0
    # The hand-drawn MBB families (the paper's workflow) fit to f >= 0.98 under r_min = 3 mm.
    out = tmp_path / "fitted.json"
    res = run_cli("-q", "fit", FIXTURES / "mbb" / "families.json", "--part", FIXTURES / "mbb" / "too.npz",
                  "--min-radius", "3", "-o", out, "--report", tmp_path / "fit.json")
    assert res.returncode == 0, res.stderr
    rep = json.loads((tmp_path / "fit.json").read_text())
    assert rep["f_after"] >= 0.98 and rep["constraint_satisfied"]
    assert json.loads(out.read_text())["tags"]["fit"]["f_after"] == pytest.approx(rep["f_after"], abs=1e-6)


def test_fit_infeasible_radius_is_a_one_line_error(tmp_path):
    out = tmp_path / "fitted.json"
    res = run_cli("fit", FIXTURES / "mbb" / "families.json", "--part", FIXTURES / "mbb" / "too.npz",
                  "--min-radius", "400", "-o", out)
    assert res.returncode == 2 and "cannot keep a turning radius" in res.stderr and not out.exists()
    assert "Traceback" not in res.stderr


def test_contour_field_from_the_command_line(tmp_path):
    # a part without a field: the error says how to get one
    res = run_cli("plan", PARTS / "l_bracket.stl", "--out-dir", tmp_path)
    assert res.returncode == 2 and "--field contour" in res.stderr
    # slice draws the contour field of each slice
    out = tmp_path / "layers.png"
    res = run_cli("-q", "slice", PARTS / "l_bracket.stl", "--field", "contour", "--layer-height", "1", "-o", out,
                  "--json", tmp_path / "s.json")
    assert res.returncode == 0, res.stderr
    assert out.stat().st_size > 0
    assert json.loads((tmp_path / "s.json").read_text())["field"] == "contour"
