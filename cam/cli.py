"""The ``fiberslice`` command line.

Heavy libraries (trimesh, shapely, build123d, matplotlib) are imported inside
the commands, so ``fiberslice --help`` answers at once.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from cam.alternation import DEFAULT_PATTERN  # light: no numpy at import

#: cam.ordering.POLICIES (and cam.pipeline.TURN_POLICIES), here so --help imports neither (tested equal).
TURN_POLICIES = ("auto", "loop", "skip", "cut")
#: cam.ordering.DEFAULT_ALIGNMENT_BUDGET (and cam.pipeline's), repeated for the same reason (tested equal).
DEFAULT_ALIGNMENT_BUDGET = 0.004
#: cam.joining.DEFAULT_CUT_COST (and cam.pipeline's), repeated for the same reason (tested equal).
DEFAULT_CUT_COST = 30.0
#: cam.pipeline.PLANNERS, repeated for the same reason (tested equal).
PLANNERS = ("splines", "streamlines", "poisson", "concentric")

EXIT_INPUT = 2


def _add_part_options(p: argparse.ArgumentParser, layers: bool = True) -> None:
    p.add_argument("part", help="part file: STL/OBJ/PLY/3MF mesh, STEP/STP solid, or TOO result .npz")
    p.add_argument("--too-threshold", type=float, default=0.5, metavar="D",
                   help="density iso-level of a TOO outline, in (0, 1) (default 0.5)")
    if layers:
        p.add_argument("--field", metavar="F", help="orientation field: .npz grid or .csv points (x,y,theta or x,y,sxx,syy,sxy "
                       "[,z]), or the word contour: contour-parallel fiber, built from each slice (a file named "
                       "contour: give ./contour)")
        p.add_argument("--rotate", metavar="X,Y,Z", help="turn the part before slicing: X degrees about x, then Y about "
                       "y, then Z about z (about its bounding-box centre), then rest it on z = 0; a TOO part: Z only, "
                       "multiples of 90")
        p.add_argument("--orient", choices=("flat",), help="flat: turn the part so its largest planar face lies on "
                       "the bed (before --rotate)")
        p.add_argument("--layer-height", type=float, metavar="H", help="layer height, mm (default from the process profile)")
        p.add_argument("--first-layer-height", type=float, metavar="H", help="first layer height, mm (default: the layer height)")
        p.add_argument("--sliver-area", type=float, default=0.05, metavar="A",
                       help="drop slice regions and holes smaller than A mm² (default 0.05)")
        p.add_argument("--max-gap", type=float, default=2.0, metavar="G",
                       help="close open section loops of a mesh with holes across gaps up to G mm (default 2; 0: off)")


def _add_process_options(p: argparse.ArgumentParser, jobs: bool = True) -> None:
    p.add_argument("--config", metavar="TOML", help="process-parameter TOML file or profile name")
    p.add_argument("--road-width", type=float, metavar="W", help="road width and spacing, mm")
    p.add_argument("--min-radius", type=float, metavar="R", help="minimum fiber turning radius, mm")
    p.add_argument("--slice-tolerance", type=float, metavar="MM",
                   help="consecutive slices within MM of their common region share one plan (process."
                        "slice_tolerance; 0 = only identical slices)")
    if jobs:
        p.add_argument("--jobs", type=int, default=1, metavar="N", help="local worker processes (default 1)")


def _add_scheduler_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help=f"Dask scheduler, e.g. tcp://host:8786: run the {what} on its workers instead of --jobs "
                        "local processes (needs pip install \"fiberslice[dask]\")")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fiberslice",
        description="CAM for continuous-fiber material extrusion: Bézier spline families fitted to an orientation field.",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("slice", help="slice a part into layers; print a per-layer summary and draw the layers")
    _add_part_options(p)
    p.add_argument("-o", "--output", metavar="FILE", help="drawing of the layers (.svg, .png or .pdf)")
    p.add_argument("--json", metavar="FILE", help="per-layer summary as JSON")
    p.set_defaults(func=cmd_slice)

    p = sub.add_parser("export", help="write the part (e.g. an extruded TOO outline) as STEP or STL")
    _add_part_options(p, layers=False)
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="output .step/.stp or .stl")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("seed", help="seed spline families for one layer from its medial axis; write a family file")
    _add_part_options(p)
    _add_process_options(p, jobs=False)
    p.add_argument("--layer", type=int, metavar="K", help="layer to seed (default: the middle layer)")
    p.add_argument("--config-name", default=None, metavar="NAME",
                   help="configuration written (default: the first; see the README for the names)")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="family file (.json) or SVG (.svg)")
    p.add_argument("--preview", metavar="FILE", help="picture of part, skeleton and families (.png/.svg/.pdf)")
    p.set_defaults(func=cmd_seed)

    p = sub.add_parser("fit", help="fit a family file to the orientation field under a minimum turning radius")
    p.add_argument("families", help="family file (.json) from `fiberslice seed` or edited by hand")
    p.add_argument("--field", metavar="F", help="orientation field (.npz/.csv), or contour (with --part: contour-parallel "
                   "to the slice); default: the --part's TOO field")
    p.add_argument("--part", metavar="PART", help="the part, for the slice boundary the roads must stay inside")
    p.add_argument("--too-threshold", type=float, default=0.5, metavar="D", help="density iso-level of a TOO part")
    p.add_argument("--min-radius", type=float, default=3.0, metavar="R", help="minimum turning radius, mm (default 3)")
    p.add_argument("--paper-exact", action="store_true",
                   help="the paper's problem exactly: no stay-inside terms, eq. 5 as the objective")
    p.add_argument("-o", "--output", required=True, metavar="FILE", help="fitted family file (.json)")
    p.add_argument("--report", metavar="FILE", help="fit report as JSON")
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("plan", help="plan toolpaths from part and field; writes G-code, report and preview")
    _add_part_options(p)
    _add_process_options(p)
    _add_scheduler_option(p, "per-slice work")
    p.add_argument("--planner", choices=PLANNERS, default="splines",
                   help="toolpath planner: splines (default) or a baseline (streamlines, poisson, concentric)")
    p.add_argument("--alternate", default=DEFAULT_PATTERN, metavar="PATTERN",
                   help="seeding configuration per layer: auto (default: every configuration planned and scored, "
                        "the best pattern that staggers seams printed), letters A, AB, ABC… (branches, loops, field) "
                        "or names")
    p.add_argument("--no-rotate-seams", action="store_true", help="keep closed strands' starts in place between layers")
    p.add_argument("--phase-shift", action="store_true", help="shift every family by half a road width on odd layers")
    p.add_argument("--ordering", choices=("improved", "greedy"), default="improved",
                   help="road ordering: improved (greedy + 2-opt/Or-opt, default) or greedy (the paper's)")
    p.add_argument("--turn-policy", choices=TURN_POLICIES, default="auto",
                   help="joining neighbouring roads closer than 2 r_min: auto (default: every connection audited "
                        "for radius, overlap and outside area), loop (omega turns), skip (j -> j+k), cut")
    p.add_argument("--alignment-budget", type=_budget, default=DEFAULT_ALIGNMENT_BUDGET, metavar="F",
                   help="alignment f the ordering may give up per layer for fewer fiber cuts (default "
                        f"{DEFAULT_ALIGNMENT_BUDGET}; "
                        "none = unlimited)")
    p.add_argument("--cut-cost", type=_cut_cost, default=DEFAULT_CUT_COST, metavar="MM",
                   help="price of one fiber cut in mm of misaligned road: strands are joined after ordering "
                        f"where the connector costs less (default {DEFAULT_CUT_COST:g}; 0 = no joins)")
    p.add_argument("--fiber-region", action="append", default=[], metavar="MESH",
                   help="fiber only inside this STL/STEP volume (part coordinates, turned with the part; "
                        "repeatable): the rest of each layer prints plastic infill")
    p.add_argument("--no-fiber-region", action="append", default=[], metavar="MESH",
                   help="no fiber inside this STL/STEP volume (repeatable): it prints plastic infill")
    p.add_argument("--out-dir", default="out", metavar="DIR", help="where outputs go by default (default out/)")
    p.add_argument("-o", "--output", metavar="FILE", help="G-code file (default DIR/<part>.gcode)")
    p.add_argument("--report", metavar="FILE", help="report JSON (default DIR/<part>.report.json)")
    p.add_argument("--preview", metavar="FILE", help="preview picture (default DIR/<part>.preview.png)")
    p.add_argument("--preview-layer", type=int, default=0, metavar="K", help="layer drawn in the preview (default 0)")
    p.add_argument("--html", metavar="FILE", help="interactive toolpath report, one self-contained page "
                   "(default DIR/<part>.report.html)")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("view", help="interactive toolpath report (one HTML page) from a plan's report or a G-code file")
    p.add_argument("input", help="report JSON written by `fiberslice plan`, or G-code with ;LAYER: and ;TYPE: comments")
    p.add_argument("-o", "--output", metavar="FILE",
                   help="the page (default beside the input: <name>.html, e.g. out/too.report.html)")
    p.set_defaults(func=cmd_view)

    p = sub.add_parser("compare", help="the paper's comparison: splines vs the baselines (table and figure)")
    _add_part_options(p)
    _add_process_options(p)
    p.add_argument("--planners", default=",".join(PLANNERS), metavar="LIST",
                   help=f"comma-separated planners to compare (default all: {','.join(PLANNERS)})")
    p.add_argument("--out-dir", default="out", metavar="DIR", help="where the table and figure go (default out/)")
    p.add_argument("--preview-layer", type=int, default=0, metavar="K", help="layer drawn in the figure (default 0)")
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("study", help="layer-alternation study: plan variants (patterns x parameters), table and figure")
    _add_part_options(p)
    _add_process_options(p)
    _add_scheduler_option(p, "variants")
    p.add_argument("--alternate", default="A,AB", metavar="LIST",
                   help="comma-separated alternation patterns to compare, e.g. A,AB,ABC (names joined by +, "
                        "e.g. loops+branches); default A,AB")
    p.add_argument("--vary", action="extend", nargs="+", default=[], metavar="KEY=V1,V2",
                   help="also vary a parameter over values (cross product), e.g. road-width=0.8,0.9 "
                        "fiber.min_turning_radius=2,3 phase-shift=off,on")
    p.add_argument("--planner", choices=PLANNERS, default="splines",
                   help="toolpath planner of every variant (default splines)")
    p.add_argument("--no-rotate-seams", action="store_true", help="keep closed strands' starts in place between layers")
    p.add_argument("--phase-shift", action="store_true", help="shift odd layers' offsets by half a road width")
    p.add_argument("--ordering", choices=("improved", "greedy"), default="improved", help="road ordering")
    p.add_argument("--turn-policy", choices=TURN_POLICIES, default="auto",
                   help="joining neighbouring roads closer than 2 r_min: auto (default), loop, skip, cut")
    p.add_argument("--alignment-budget", type=_budget, default=DEFAULT_ALIGNMENT_BUDGET, metavar="F",
                   help="alignment f the ordering may give up per layer for fewer fiber cuts (default "
                        f"{DEFAULT_ALIGNMENT_BUDGET}; "
                        "none = unlimited)")
    p.add_argument("--cut-cost", type=_cut_cost, default=DEFAULT_CUT_COST, metavar="MM",
                   help="price of one fiber cut in mm of misaligned road: strands are joined after ordering "
                        f"where the connector costs less (default {DEFAULT_CUT_COST:g}; 0 = no joins)")
    p.add_argument("--out-dir", default="out", metavar="DIR",
                   help="where DIR/<part>.study.csv, .json and .png go (default out/)")
    p.set_defaults(func=cmd_study)
    return parser


def _slice_options(args, process=None):
    from geometry.slicing import SliceOptions

    height = args.layer_height
    first = args.first_layer_height
    if process is not None:
        height = process.process.layer_height if height is None else height
        first = process.process.first_layer_height if first is None else first
    opts = SliceOptions(layer_height=0.25 if height is None else height, first_layer_height=first,
                        sliver_area=args.sliver_area, max_gap=args.max_gap)
    return opts


def _turn(args) -> dict:
    """``--rotate`` and ``--orient`` as load_inputs keywords (a malformed --rotate: InputError)."""
    from geometry.placement import parse_rotate

    return {"rotate": parse_rotate(getattr(args, "rotate", None)), "orient": getattr(args, "orient", None)}


def _progress(args):
    from cam.progress import Progress

    return Progress(quiet=args.quiet)


def cmd_slice(args) -> int:
    from cam.outputs import check_output, write_json
    from cam.pipeline import load_inputs, run_slicing
    from cam.preview import PICTURE_SUFFIXES, plot_layers
    from geometry.errors import InputError

    progress = _progress(args)
    if args.output and Path(args.output).suffix.lower() not in PICTURE_SUFFIXES:
        raise InputError(args.output, f"drawing must be one of {', '.join(PICTURE_SUFFIXES)}")
    inputs = load_inputs(args.part, args.field, args.too_threshold, **_turn(args))
    plan = run_slicing(inputs, _slice_options(args), progress)
    layers = [lp.layer for lp in plan.layers]
    print(f"{'layer':>5} {'z mm':>9} {'area mm2':>11} {'regions':>7} {'holes':>5}")
    for layer in layers:
        print(f"{layer.index:5d} {layer.z:9.3f} {layer.polygon.area:11.3f} {len(layer.regions):7d} {layer.holes:5d}")
    for w in plan.warnings:
        progress.warn(w)
    sources = [args.part, args.field]
    if args.json:
        write_json(check_output(args.json, sources), plan.report())
    if args.output:
        out = plot_layers(layers, check_output(args.output, sources), field=plan.inputs.field,
                          title=Path(args.part).name)
        progress(f"wrote {out}")
    return 0


def cmd_export(args) -> int:
    from cam.outputs import check_output
    from geometry.parts import export_part, load_part

    progress = _progress(args)
    part = load_part(args.part, too_threshold=args.too_threshold)
    out = export_part(part, check_output(args.output, [args.part]))
    progress(f"wrote {out}")
    return 0


def _load_process(args):
    from cam.process import load_process

    return load_process(args.config).with_overrides(
        layer_height=args.layer_height, road_width=args.road_width, min_radius=args.min_radius,
        slice_tolerance=getattr(args, "slice_tolerance", None))


def cmd_seed(args) -> int:
    from cam.outputs import check_output
    from cam.pipeline import load_inputs, run_slicing
    from cam.seeding import CONFIGURATIONS, SeedOptions, plot_seed, seed_layer
    from geometry.errors import InputError
    from geometry.family_file import write_families, write_svg

    progress = _progress(args)
    name = args.config_name or CONFIGURATIONS[0]
    if name not in CONFIGURATIONS:
        raise InputError(None, f"--config-name {name!r}: the seeder offers {', '.join(CONFIGURATIONS)}")
    out = Path(args.output)
    if out.suffix.lower() not in (".json", ".svg"):
        raise InputError(out, "the family file must be .json (or .svg for a drawing with the data embedded)")
    sources = [args.part, args.field, args.config]
    check_output(out, sources)
    if args.preview:
        check_output(args.preview, sources)
    process = _load_process(args)
    inputs = load_inputs(args.part, args.field, args.too_threshold, **_turn(args))
    plan = run_slicing(inputs, _slice_options(args, process), None, process.fiber.min_turning_radius)
    k = len(plan.layers) // 2 if args.layer is None else args.layer
    if not 0 <= k < len(plan.layers):
        raise InputError(args.part, f"--layer {k} is outside 0..{len(plan.layers) - 1}")
    layer = plan.layers[k].layer
    field = None if plan.inputs.field is None else plan.inputs.field.for_z(layer.z)
    result = seed_layer(layer.polygon, field, SeedOptions(road_width=process.process.road_width,
                                                          min_radius=process.fiber.min_turning_radius))
    for w in result.warnings:
        progress.warn(w)
    fs = result.configurations[name]
    fs.tags.update({"layer": layer.index, "z": float(layer.z), "configuration": name,
                    "part": Path(args.part).name, "road_width": process.process.road_width})
    (write_svg if out.suffix.lower() == ".svg" else write_families)(out, fs)
    if args.preview:
        plot_seed(args.preview, result.polygon, result, name, field=field)
    q = result.quality[name]
    print(f"layer {layer.index} z={layer.z:.3f} mm, {name}: {q.get('families')} families, {q.get('knots')} knots, "
          f"covered {q.get('covered', float('nan')):.3f}, overlap {q.get('overlap', float('nan')):.3f}, "
          f"outside {q.get('outside', float('nan')):.3f}")
    progress(f"wrote {out}" + (f" and {args.preview}" if args.preview else ""))
    return 0


def cmd_fit(args) -> int:
    from cam.fitting import FitOptions, fit_families
    from cam.outputs import check_output, write_json
    from cam.pipeline import CONTOUR_FIELD
    from geometry.errors import InputError
    from geometry.family_file import read_families, write_families

    progress = _progress(args)
    sources = [args.families, args.field, args.part]
    out = check_output(args.output, sources)
    report_path = check_output(args.report, sources) if args.report else None
    fs = read_families(args.families)
    if not fs.families:
        raise InputError(args.families, "the family file holds no families to fit")
    z = fs.tags.get("z") if isinstance(fs.tags.get("z"), (int, float)) else None
    boundary, field = None, None
    if args.part:
        from cam.pipeline import load_inputs
        from geometry.slicing import section_polygon

        inputs = load_inputs(args.part, args.field, args.too_threshold, **_turn(args))
        field = inputs.field
        boundary = section_polygon(inputs.part, z if z is not None else inputs.part.height / 2)
        if inputs.field_source == CONTOUR_FIELD:
            from geometry.field import contour_field

            if boundary.is_empty:
                raise InputError(args.part, "--field contour: the part has no section at the families' z")
            field = contour_field(boundary, corner_radius=args.min_radius)
    elif args.field == CONTOUR_FIELD:
        raise InputError(None, "--field contour needs --part (the field is built from the part's slice)")
    elif args.field:
        from geometry.field import load_field

        field = load_field(args.field)
    if field is None:
        raise InputError(args.families, "fitting needs an orientation field: give --field FILE, --field contour with "
                         "--part, or --part with a TOO result")
    if z is not None:
        field = field.for_z(z)
    options = FitOptions(min_radius=args.min_radius, paper_exact=args.paper_exact)
    fitted, report = fit_families(fs, field, options, boundary)
    if not report.constraint_satisfied:
        raise InputError(args.families, report.message)
    fitted.tags = dict(fitted.tags) | {"fit": {"f_before": round(report.f_before, 6), "f_after": round(report.f_after, 6),
                                              "r_min_mm": report.r_min, "algorithm": report.algorithm}}
    write_families(out, fitted)
    if report_path is not None:
        write_json(report_path, report.to_dict())
    print(f"f {report.f_before:.4f} -> {report.f_after:.4f} (eq. 5), min radius "
          f"{min(report.min_radius.values(), default=float('inf')):.3g} mm >= {report.r_min:g} mm, "
          f"{report.iterations} evaluations, {report.seconds:.2f} s ({report.algorithm})")
    progress(f"wrote {out}")
    return 0


def _budget(text: str) -> float | None:
    if text.strip().lower() in ("none", "inf", "unlimited"):
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or none, got {text!r}") from None


def _cut_cost(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of mm, got {text!r}") from None
    if not (value >= 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number of mm >= 0, got {text!r}")
    return value


def cmd_plan(args) -> int:
    from cam.gcode import build_gcode, write_gcode_file
    from cam.outputs import check_output, write_json, write_text
    from cam.pipeline import PlanOptions, load_inputs, plan, toolpath_layers
    from cam.preview import plot_layers, plot_toolpath
    from geometry.errors import InputError

    progress = _progress(args)
    options = PlanOptions(planner=args.planner, jobs=args.jobs, scheduler=args.scheduler, alternate=args.alternate,
                          rotate_seams=not args.no_rotate_seams, phase_shift=args.phase_shift,
                          ordering=args.ordering, turn_policy=args.turn_policy,
                          alignment_budget=args.alignment_budget, cut_cost=args.cut_cost)
    process = _load_process(args)
    inputs = load_inputs(args.part, args.field, args.too_threshold, **_turn(args), fiber_regions=args.fiber_region,
                         no_fiber_regions=args.no_fiber_region)
    stem = Path(args.part).stem
    out_dir = Path(args.out_dir)
    sources = [args.part, args.field, args.config, *args.fiber_region, *args.no_fiber_region]
    gcode_path = check_output(args.output or out_dir / f"{stem}.gcode", sources)
    report_path = check_output(args.report or out_dir / f"{stem}.report.json", sources)
    preview_path = check_output(args.preview or out_dir / f"{stem}.preview.png", sources)
    html_path = check_output(args.html or out_dir / f"{stem}.report.html", sources)
    _connect(args)
    result = plan(inputs, _slice_options(args, process), process, options, progress)
    if not 0 <= args.preview_layer < len(result.layers):
        raise InputError(None, f"--preview-layer {args.preview_layer} is outside 0..{len(result.layers) - 1}")
    report = result.report()
    report["process"] = process.to_dict()
    if not result.has_toolpath:
        raise InputError(args.part, "no road could be planned in any layer (is the part narrower than one road?)")
    t0 = time.perf_counter()
    program = build_gcode(toolpath_layers(result), process, summary=report["totals"] | {"planner": args.planner})
    report["gcode"] = {"file": gcode_path.name} | program.stats.to_dict()
    report["timings_s"]["gcode"] = round(time.perf_counter() - t0, 3)
    result.stages_run.append("gcode")
    report["stages_run"] = list(result.stages_run)
    for w in result.warnings:
        progress.warn(w)
    lp = result.layers[args.preview_layer]
    fld = None if result.inputs.field is None else result.inputs.field.for_z(lp.layer.z)
    if lp.strands:
        extra = f", {len(lp.gap_fill)} gap-fill road(s)" if lp.gap_fill else ""
        align = lp.metrics.get("alignment")
        # a floor, roof or plastic-only layer has no planner roads to measure: say what it prints instead
        what = (f"f = {align}, {lp.metrics.get('strands')} strand(s) ({lp.metrics.get('fiber_strands', 0)} fiber)"
                if align is not None else "no fiber: " + ", ".join(
                    f"{r.replace('_', ' ')} {v:.0f} mm" for r, v in (lp.metrics.get("length_by_role_mm") or {}).items()
                    if v and r != "fiber"))
        plot_toolpath(preview_path, lp.layer, lp.planned, fld, process.process.road_width,
                      title=f"{Path(args.part).name}: {args.planner}, layer {lp.layer.index}, {what}{extra}",
                      gap_fill=lp.gap_fill, structure=lp.walls)
    else:
        plot_layers([lp.layer], preview_path, field=result.inputs.field, title=f"{Path(args.part).name}: preview")
    from cam.viewer import render_html, view_from_plan

    t0 = time.perf_counter()
    report["view"] = view_from_plan(result, process, progress)
    page = render_html(report, report["view"], f"{Path(args.part).name}: {args.planner}")
    report["timings_s"]["view"] = round(time.perf_counter() - t0, 3)
    write_gcode_file(gcode_path, program.text)
    write_json(report_path, report)
    write_text(html_path, page)
    progress(f"wrote {gcode_path}, {report_path}, {preview_path}, {html_path} ({len(page.encode()) / 1e6:.2f} MB)")
    t = result.totals
    print(f"{Path(args.part).name}: {len(result.layers)} layers, f = {t.get('alignment')}, "
          f"{t.get('strands')} strands ({t.get('fiber_strands')} fiber, {t.get('cuts')} cuts), void {t.get('void')}"
          + (f" ({t.get('void_planned')} before {t.get('gap_fill_roads')} gap-fill roads)" if t.get("gap_fill_roads") else "")
          + f", overlap {t.get('overlap')}, outside {t.get('outside')}, min radius {t.get('min_turning_radius_mm')} mm")
    return 0


def cmd_view(args) -> int:
    from cam.outputs import check_output, write_text
    from cam.viewer import load_view_input, render_html

    progress = _progress(args)
    src = Path(args.input)
    out = check_output(args.output or src.with_name(f"{src.stem}.html"), [args.input])
    report, view = load_view_input(src, progress)
    name = (report.get("part") or {}).get("source") or src.name
    title = f"{name}: {report['planner']}" if report.get("planner") else name
    page = render_html(report, view, title)
    write_text(out, page)
    n = sum(len(view["roadsets"][L["roads"]]) for L in view["layers"]) // len(view["road_fields"])
    progress(f"wrote {out} ({len(page.encode()) / 1e6:.2f} MB): {len(view['layers'])} layers, {n} roads")
    return 0


def _connect(args) -> None:
    """Reach ``--scheduler`` now, before any work or output: a wrong address fails in a few seconds."""
    if args.scheduler:
        from cam.executors import check_scheduler

        check_scheduler(args.scheduler)


def cmd_compare(args) -> int:
    from cam.compare import plot_compare, run_compare, table_csv, table_markdown
    from cam.outputs import check_output, write_text
    from cam.pipeline import PLANNERS, load_inputs
    from geometry.errors import InputError

    progress = _progress(args)
    planners = [p.strip() for p in args.planners.split(",") if p.strip()]
    unknown = [p for p in planners if p not in PLANNERS]
    if unknown or not planners:
        raise InputError(None, f"--planners: unknown planner(s) {', '.join(unknown) or '(none)'}; "
                         f"choose from {', '.join(PLANNERS)}")
    process = _load_process(args)
    inputs = load_inputs(args.part, args.field, args.too_threshold, **_turn(args))
    stem = Path(args.part).stem
    out_dir = Path(args.out_dir)
    sources = [args.part, args.field, args.config]
    md_path = check_output(out_dir / f"{stem}.compare.md", sources)
    csv_path = check_output(out_dir / f"{stem}.compare.csv", sources)
    fig_path = check_output(out_dir / f"{stem}.compare.png", sources)
    rows = run_compare(inputs, _slice_options(args, process), process, planners, args.jobs, progress)
    done = [r for r in rows if r.plan is not None]
    if done and not 0 <= args.preview_layer < len(done[0].plan.layers):
        raise InputError(None, f"--preview-layer {args.preview_layer} is outside 0..{len(done[0].plan.layers) - 1}")
    md = table_markdown(rows)
    if done:
        # --field contour: the field exists only in the plans, built from their slices
        plot_compare(fig_path, rows, args.preview_layer, done[0].plan.inputs.field, process.process.road_width,
                     title=f"{Path(args.part).name}, layer {args.preview_layer}")
    write_text(md_path, md)
    write_text(csv_path, table_csv(rows))
    print(md, end="")
    progress(f"wrote {md_path}, {csv_path}" + (f", {fig_path}" if done else ""))
    return 0


def cmd_study(args) -> int:
    from cam.pipeline import PlanOptions, load_inputs
    from cam.study import build_variants, output_paths, run_study, table_markdown, write_outputs

    progress = _progress(args)
    process = _load_process(args)
    base = PlanOptions(planner=args.planner, jobs=1, rotate_seams=not args.no_rotate_seams,
                       phase_shift=args.phase_shift, ordering=args.ordering, turn_policy=args.turn_policy,
                       alignment_budget=args.alignment_budget, cut_cost=args.cut_cost)
    variants = build_variants(args.alternate, args.vary, process, base, _slice_options(args, process))
    from cam.executors import Workers

    Workers(args.jobs, args.scheduler)  # checks --jobs (at least 1; not with --scheduler)
    inputs = load_inputs(args.part, args.field, args.too_threshold, **_turn(args))
    paths = output_paths(args.out_dir, Path(args.part).stem, [args.part, args.field, args.config])
    _connect(args)
    rows = run_study(args.part, args.field, variants, args.jobs, progress, inputs=inputs, scheduler=args.scheduler)
    write_outputs(rows, paths, args.part, args.field)
    print(table_markdown(rows), end="")
    for r in rows:
        for w in r.get("warnings", []):
            progress.warn(f"{r['variant']}: {w}")
    progress(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_INPUT
    from geometry.errors import InputError

    try:
        return args.func(args)
    except InputError as err:
        print(f"fiberslice: error: {err}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("fiberslice: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and closed: not an error of ours
        sys.stderr.close()
        return 0
    except Exception as exc:  # a bug, not bad input: say so in one line unless --debug
        if args.debug:
            raise
        print(f"fiberslice: internal error: {type(exc).__name__}: {exc} (rerun with --debug for a traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
