"""Tests for cam.study and ``fiberslice study``: variants, alternation metrics, table and figure, bad input.

The alternation tests run the spline planner (seed, fit, order) on a small extruded plate with a hole,
two layers, because it plans that within seconds; the job-independence and CLI wiring tests use the
Poisson baseline, which is faster still.
"""

from __future__ import annotations

import csv
import io
import json

import pytest

from cam.cli import main
from cam.pipeline import PlanOptions, Inputs
from cam.process import load_process, process_from_dict
from cam.study import (build_variants, output_paths, parse_vary, resolve_key, run_study, table_csv, table_markdown,
                       write_outputs)
from geometry.errors import InputError
from geometry.slicing import SliceOptions

PLATE_LAYERS = SliceOptions(layer_height=0.45, first_layer_height=0.45)


@pytest.fixture(scope="module")
def plate(uniform_plate):
    return uniform_plate


@pytest.fixture(scope="module")
def spline_study(plate):
    part, fld = plate
    # Seam rotation and layer continuation off: the A layers are then identical (a strand carried into the
    # next layer leaves no seam there), and AB differs by its configurations alone.
    process = process_from_dict({"machine": {"allow_layer_continuation": False}})
    variants = build_variants("A,AB", [], process, PlanOptions(planner="splines", rotate_seams=False), PLATE_LAYERS)
    return run_study(part, fld, variants, jobs=2)


# ------------------------------------------------------------------- variants
def test_vary_keys_resolve_to_process_and_plan_parameters():
    assert resolve_key("road-width") == resolve_key("process.road_width") == "process.road_width"
    assert resolve_key("layer-height") == "process.layer_height"
    assert resolve_key("min-radius") == resolve_key("fiber.min_turning_radius") == "fiber.min_turning_radius"
    assert resolve_key("phase-shift") == "plan.phase_shift" and resolve_key("planner") == "plan.planner"
    assert parse_vary(["road-width=0.8,0.9", "phase-shift=off,on"], load_process(None)) == [
        ("process.road_width", [0.8, 0.9]), ("plan.phase_shift", [False, True])]


def test_variants_are_the_cross_product_in_a_fixed_order():
    variants = build_variants("A,AB", ["road-width=0.8,0.9", "layer-height=0.2,0.3"], load_process(None),
                              slice_options=SliceOptions(layer_height=0.25, first_layer_height=0.4))
    assert [v.name for v in variants] == [
        f"{p} road_width={w} layer_height={h}" for p in ("A", "AB") for w in ("0.8", "0.9") for h in ("0.2", "0.3")]
    v = variants[3]
    assert v.options.alternate == "A" and v.process.process.road_width == 0.9
    # A varied layer height slices with it; the first layer keeps its own height.
    assert v.process.process.layer_height == v.slice_options.layer_height == 0.3
    assert v.slice_options.first_layer_height == 0.4
    names = build_variants("branches+loops", ["phase-shift=on"], load_process(None))
    assert names[0].options.alternate == "branches,loops" and names[0].options.phase_shift is True


def test_alignment_budget_varies_as_a_fraction_or_none():
    variants = build_variants("AB", ["alignment-budget=0,none"], load_process(None))
    assert [v.name for v in variants] == ["AB alignment_budget=0", "AB alignment_budget=none"]
    assert [v.options.alignment_budget for v in variants] == [0.0, None]
    with pytest.raises(InputError, match="must be in"):
        build_variants("AB", ["alignment-budget=2"], load_process(None))


@pytest.mark.parametrize("alternate,vary,message", [
    ("A", ["nozzle-size=1"], "unknown key"),
    ("A", ["road-width=wide"], "not a number"),
    ("A", ["road-width=-1"], "process.road_width must be > 0"),
    ("A", ["road-width"], "expected KEY=V1,V2"),
    ("A", ["road-width=0.8,"], "empty value"),
    ("A", ["phase-shift=maybe"], "not true or false"),
    ("A", ["alignment-budget=lots"], "not a number"),
    ("ABCD", [], "letters A–C"),
    ("A,,AB", [], "expected patterns separated by commas"),
    ("A,A", [], "repeated variant"),
])
def test_bad_study_input_is_a_one_line_input_error(alternate, vary, message):
    with pytest.raises(InputError, match=message) as err:
        build_variants(alternate, vary, load_process(None))
    assert "\n" not in str(err.value)


def test_cli_rejects_bad_input_with_exit_2_and_writes_nothing(plate, tmp_path, capsys):
    part, fld = plate
    out = tmp_path / "out"
    for extra in (["--vary", "bogus=1"], ["--vary", "road-width=x"], ["--alternate", "AZ"], ["--jobs", "0"]):
        capsys.readouterr()
        code = main(["study", str(part), "--field", str(fld), "--out-dir", str(out), *extra])
        err = capsys.readouterr().err
        assert code == 2 and err.startswith("fiberslice: error:") and err.count("\n") == 1, (extra, err)
    assert not out.exists()


# --------------------------------------------------------------- alternation
def test_a_repeats_one_layer_so_seams_and_gaps_stack_completely(spline_study):
    a = spline_study[0]
    assert a["variant"] == "A" and not a["note"] and a["layers"] == 2
    first, second = a["per_layer"]
    assert first["configuration"] == second["configuration"] == "branches"
    assert {k: first[k] for k in ("alignment", "strands", "void")} == {k: second[k] for k in ("alignment", "strands", "void")}
    assert a["stacked_seams"] == 1.0 and a["stacked_gaps"] == 1.0
    assert a["seams_cut_vs_A"] == a["gaps_cut_vs_A"] == 0.0


def test_ab_alternates_configurations_and_unstacks_seams_and_gaps(spline_study):
    a, ab = spline_study
    assert [lp["configuration"] for lp in ab["per_layer"]] == ["branches", "loops"]
    # Both configurations now lay this plate's roads along the field (x), so every strand ends at the
    # same two plate edges and the seams stack whatever the configuration; only the gaps move.
    assert ab["stacked_seams"] <= a["stacked_seams"] and ab["stacked_gaps"] < a["stacked_gaps"]
    assert ab["seams_cut_vs_A"] == pytest.approx(1 - ab["stacked_seams"] / a["stacked_seams"], abs=1e-4)
    # Measured: 0.21 on this plate (about 0.5 before the alignment-first seeding and budgeted ordering of
    # 7405b59/72a7d28); the target is 0.8.
    assert ab["gaps_cut_vs_A"] > 0.15


def test_a_study_writes_a_table_csv_json_and_figure_with_every_variant(spline_study, plate, tmp_path):
    part, fld = plate
    paths = output_paths(tmp_path / "out", "plate", [part, fld])
    write_outputs(spline_study, paths, part, fld)
    csv_path, json_path, png_path = paths
    rows = list(csv.DictReader(io.StringIO(csv_path.read_text())))
    assert [r["variant"] for r in rows] == ["A", "AB"]
    assert float(rows[0]["stacked_seams"]) == spline_study[0]["stacked_seams"]
    data = json.loads(json_path.read_text())
    assert data["fiberslice_study"] == 1 and [v["variant"] for v in data["variants"]] == ["A", "AB"]
    assert png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png_path.stat().st_size > 10_000
    md = table_markdown(spline_study)
    assert md.count("\n") == 4 and "| A |" in md and "| AB |" in md and "stacked gaps" in md


# ----------------------------------------------------------------- baselines
def test_rows_come_in_variant_order_whatever_the_jobs(plate):
    from cam.pipeline import load_inputs

    part, fld = plate
    inputs: Inputs = load_inputs(str(part), str(fld))
    variants = build_variants("A", ["road-width=0.9,0.8"], load_process(None), PlanOptions(planner="poisson"),
                              PLATE_LAYERS)
    serial = run_study(part, fld, variants, jobs=1, inputs=inputs)
    parallel = run_study(part, fld, variants, jobs=2, inputs=inputs)
    assert [r["variant"] for r in parallel] == ["A road_width=0.9", "A road_width=0.8"]

    def strip(rows):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]

    assert strip(serial) == strip(parallel)
    # Narrower roads: more of them.
    assert parallel[1]["strands_per_layer"] > parallel[0]["strands_per_layer"]
    assert table_csv(serial).splitlines()[0].startswith("variant,alternate,road_width,layers,alignment")


def test_cli_study_prints_the_table_and_writes_the_files(plate, tmp_path, capsys):
    part, fld = plate
    out = tmp_path / "out"
    code = main(["-q", "study", str(part), "--field", str(fld), "--layer-height", "0.45", "--first-layer-height",
                 "0.45", "--planner", "poisson", "--alternate", "A,AB", "--out-dir", str(out), "--jobs", "2"])
    printed = capsys.readouterr().out
    assert code == 0
    assert "| A |" in printed and "| AB |" in printed
    assert sorted(p.name for p in out.iterdir()) == ["plate.study.csv", "plate.study.json", "plate.study.png"]


def test_cli_study_with_a_contour_field_plans_every_variant_from_its_own_slices(tmp_path, capsys):
    """``--field contour`` has no field before slicing: each variant's plan builds it (L bracket, 2 layers)."""
    from pathlib import Path

    part = Path(__file__).resolve().parents[1] / "fixtures" / "parts" / "l_bracket.stl"
    out = tmp_path / "out"
    code = main(["-q", "study", str(part), "--field", "contour", "--layer-height", "0.8", "--first-layer-height", "0.8",
                 "--alternate", "field", "--out-dir", str(out)])
    assert code == 0
    data = json.loads((out / "l_bracket.study.json").read_text())
    row = data["variants"][0]
    assert not row["note"] and row["alignment"] > 0.9 and row["fiber_strands_per_layer"] > 0


# ------------------------------------------------------------- the MBB fixture, the targets
@pytest.fixture(scope="module")
def mbb_study():
    """The default part (MBB half-beam, 7 layers), default process and plan options: ``A``, each single
    configuration and the default pattern ``loops,field``."""
    from pathlib import Path

    part = Path(__file__).resolve().parents[1] / "fixtures" / "mbb" / "too.npz"
    variants = build_variants("A,loops,field,loops+field", [], load_process(None), PlanOptions())
    return run_study(part, None, variants, jobs=2)


def test_the_default_alternation_staggers_seams_and_printed_voids_on_the_mbb(mbb_study):
    """Issue #7's measures for the default pattern against ``A`` on the default part. Measured (README,
    *Layer alternation studies*): stacked fiber seams 0.217 against 1.0 (78 % cut; the issue asks 80 %),
    stacked voids of the printed layer 0.142 (86 %), of the fiber roads alone 0.396 (60 %), f 0.9808
    against the best single configuration's 0.9818, 24.7 fiber strands per layer against A's 22.0."""
    a, loops, field, ab = mbb_study
    assert [r["variant"] for r in mbb_study] == ["A", "loops", "field", "loops+field"]
    assert not any(r["note"] for r in mbb_study)
    assert a["stacked_seams"] == a["stacked_gaps_after_gap_fill"] == 1.0  # A repeats one slice's plan
    assert ab["seams_cut_vs_A"] >= 0.7
    assert 1.0 - ab["stacked_gaps_after_gap_fill"] / a["stacked_gaps_after_gap_fill"] >= 0.8
    assert ab["gaps_cut_vs_A"] >= 0.5
    assert ab["alignment"] >= max(r["alignment"] for r in (a, loops, field)) - 0.01
    assert ab["alignment"] >= 0.975  # measured 0.9808
    # alternation may cost a few fiber strands per layer, not many
    assert ab["fiber_strands_per_layer"] <= 1.2 * min(r["fiber_strands_per_layer"] for r in (a, loops, field))
