"""Layer-alternation studies: the same part planned under several alternation patterns and parameters.

A *variant* is one alternation pattern (``--alternate A,AB,…``) combined with one value of each
varied parameter (``--vary road-width=0.8,0.9 --vary min-radius=2,3``): the study runs the cross
product, each variant a full :func:`cam.pipeline.plan`, on local processes or a Dask cluster
(:mod:`cam.executors`), and tabulates what the
alternation stage is for — stacked seams and stacked gaps between consecutive layers — next to
alignment, strands per layer, voids and planning time, plus each variant's cut in stacked seams
and gaps against the ``A`` variant with the same parameters.

Units: lengths mm, times s; fractions in [0, 1].
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from cam.pipeline import PLANNERS, PlanOptions
from geometry.errors import InputError
from geometry.slicing import SliceOptions

#: Short names for process parameters on the command line (others: ``section.key`` or a unique key).
VARY_ALIASES = {
    "min_radius": "fiber.min_turning_radius",
    "r_min": "fiber.min_turning_radius",
}
#: Plan options that can be varied besides the process parameters: name -> type.
PLAN_KEYS = {"planner": str, "ordering": str, "rotate_seams": bool, "phase_shift": bool, "turn_policy": str,
             "alignment_budget": float, "cut_cost": float}
#: Plan keys whose value may also be ``none`` (no limit).
_OPTIONAL = {"alignment_budget"}
_NONE = {"none", "inf", "unlimited"}
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off"}

#: Table columns: (key, header, format).
COLUMNS = (
    ("alignment", "alignment f", "{:.4f}"),
    ("strands_per_layer", "strands / layer", "{:.1f}"),
    ("fiber_strands_per_layer", "fiber strands / layer", "{:.1f}"),
    ("fiber_mm_per_layer", "fiber mm / layer", "{:.0f}"),
    ("fiber_share", "fiber share", "{:.3f}"),
    ("alignment_fiber", "f of the fiber", "{:.4f}"),
    ("void", "void", "{:.3f}"),
    ("stacked_seams", "stacked seams", "{:.3f}"),
    ("stacked_gaps", "stacked gaps", "{:.3f}"),
    ("seams_cut_vs_A", "seams cut vs A", "{:.0%}"),
    ("gaps_cut_vs_A", "gaps cut vs A", "{:.0%}"),
    ("seconds", "planning time (s)", "{:.1f}"),
)


@dataclass(frozen=True)
class Variant:
    """One run of a study.

    Attributes:
        name: e.g. ``"AB road_width=0.8"`` (unique within a study).
        alternate: the alternation pattern (:func:`cam.alternation.layer_configurations`).
        settings: the varied ``(key, value)`` pairs, keys canonical (``process.road_width``,
            ``plan.phase_shift``), in ``--vary`` order.
        process: the process parameters of this run (:class:`cam.process.Process`).
        options: the plan options of this run.
        slice_options: slicing of this run (layer heights follow the process).
    """

    name: str
    alternate: str
    settings: tuple = ()
    process: object = None
    options: PlanOptions = field(default_factory=PlanOptions)
    slice_options: SliceOptions = field(default_factory=SliceOptions)


# ----------------------------------------------------------------------------- variants


def resolve_key(key: str) -> str:
    """The canonical name of a ``--vary`` key: ``section.key`` for process parameters, ``plan.key`` else.

    Accepts ``road-width``, ``road_width``, ``process.road_width``, aliases (``min-radius``) and the
    plan options ``planner``, ``ordering``, ``rotate-seams``, ``phase-shift``, ``turn-policy``,
    ``alignment-budget`` (a fraction of f, or ``none``).

    Raises:
        InputError: an unknown or ambiguous key.
    """
    from cam.process import SECTIONS

    name = key.strip().replace("-", "_")
    name = VARY_ALIASES.get(name, name)
    if name.startswith("plan."):
        name = name[5:]
    if name in PLAN_KEYS:
        return f"plan.{name}"
    if "." in name:
        sec, _, k = name.partition(".")
        if sec in SECTIONS and k in {f.name for f in dataclasses.fields(SECTIONS[sec])}:
            return name
    else:
        hits = [f"{s}.{name}" for s, cls in SECTIONS.items() if name in {f.name for f in dataclasses.fields(cls)}]
        if len(hits) == 1:
            return hits[0]
        if len(hits) > 1:
            raise InputError(None, f"--vary {key}: ambiguous, say which: {', '.join(hits)}")
    raise InputError(None, f"--vary: unknown key {key!r}; use a process parameter (e.g. road-width, "
                     f"layer-height, fiber.min_turning_radius) or one of {', '.join(k.replace('_', '-') for k in PLAN_KEYS)}")


def _parse_value(canonical: str, text: str, process):
    """A ``--vary`` value converted to the type of the parameter's current value."""
    text = text.strip()
    if canonical.startswith("plan."):
        kind = PLAN_KEYS[canonical[5:]]
        if canonical[5:] in _OPTIONAL and text.lower() in _NONE:
            return None
        current = kind()
    else:
        sec, _, k = canonical.partition(".")
        current = getattr(getattr(process, sec), k)
    if isinstance(current, bool):
        if text.lower() in _TRUE:
            return True
        if text.lower() in _FALSE:
            return False
        raise InputError(None, f"--vary {canonical}: {text!r} is not true or false")
    if isinstance(current, float):
        try:
            value = float(text)
        except ValueError:
            raise InputError(None, f"--vary {canonical}: {text!r} is not a number") from None
        if not math.isfinite(value):
            raise InputError(None, f"--vary {canonical}: {text!r} is not a finite number")
        return value
    if isinstance(current, tuple):
        try:
            return tuple(float(v) for v in text.split(":"))
        except ValueError:
            raise InputError(None, f"--vary {canonical}: {text!r} is not numbers separated by ':'") from None
    if not text:
        raise InputError(None, f"--vary {canonical}: empty value")
    return text


def parse_vary(items, process) -> list[tuple[str, list]]:
    """``["road-width=0.8,0.9", ...]`` as ``[("process.road_width", [0.8, 0.9]), ...]``.

    Raises:
        InputError: a malformed item, an unknown key, a key given twice or a value of the wrong type.
    """
    out: list[tuple[str, list]] = []
    for item in items or []:
        key, sep, values = item.partition("=")
        if not sep or not key.strip() or not values.strip():
            raise InputError(None, f"--vary {item!r}: expected KEY=V1,V2,... (e.g. road-width=0.8,0.9)")
        canonical = resolve_key(key)
        if canonical in (k for k, _ in out):
            raise InputError(None, f"--vary: {canonical} given twice")
        parts = [v for v in values.split(",")]
        if any(not v.strip() for v in parts):
            raise InputError(None, f"--vary {item!r}: empty value in the list")
        out.append((canonical, [_parse_value(canonical, v, process) for v in parts]))
    return out


def parse_alternates(text: str) -> list[str]:
    """``"A,AB,ABC"`` as a list of patterns; in a study a list of names is joined with ``+``
    (``branches+loops``), since commas separate the patterns."""
    pats = [p.strip().replace("+", ",") for p in str(text).split(",")]
    if not pats or any(not p for p in pats):
        raise InputError(None, f"--alternate {text!r}: expected patterns separated by commas, e.g. A,AB")
    return pats


def _short(canonical: str) -> str:
    return canonical.partition(".")[2]


def _fmt_value(v) -> str:
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "on" if v else "off"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, tuple):
        return ":".join(f"{x:g}" for x in v)
    return str(v)


def build_variants(alternates, vary=(), process=None, base_options: PlanOptions | None = None,
                   slice_options: SliceOptions | None = None) -> list[Variant]:
    """Every combination of an alternation pattern and one value per varied key, in a fixed order.

    Patterns vary slowest, then the ``--vary`` keys in the order given (the last fastest).

    Args:
        alternates: patterns (a list) or the ``--alternate`` text (``"A,AB"``).
        vary: ``--vary`` items (``"road-width=0.8,0.9"``).
        process: the base :class:`cam.process.Process` (default: the defaults).
        base_options: plan options the variants start from (``jobs`` is set per run).
        slice_options: the base slicing; a varied ``layer-height`` / ``first-layer-height`` replaces its
            height there.

    Raises:
        InputError: bad patterns, keys or values; a variant whose parameters are invalid together
            (e.g. a layer height above the road width). Nothing has run yet when it is raised.
    """
    from cam.alternation import layer_configurations
    from cam.process import load_process, process_from_dict
    from cam.seeding import CONFIGURATIONS

    process = process if process is not None else load_process(None)
    base_options = base_options or PlanOptions()
    slice_options = slice_options or SliceOptions()
    patterns = parse_alternates(alternates) if isinstance(alternates, str) else list(alternates)
    if not patterns:
        raise InputError(None, "--alternate: no pattern given")
    for pat in patterns:
        layer_configurations(1, pat, CONFIGURATIONS)
    varied = parse_vary(vary, process)
    keys = [k for k, _ in varied]
    variants = []
    for pat, values in itertools.product(patterns, itertools.product(*[v for _, v in varied])):
        settings = tuple(zip(keys, values))
        changes: dict = {}
        plan_changes: dict = {"alternate": pat}
        for k, v in settings:
            sec, _, name = k.partition(".")
            if sec == "plan":
                plan_changes[name] = v
            else:
                changes.setdefault(sec, {})[name] = v
        label = " ".join([pat.replace(",", "+")] + [f"{_short(k)}={_fmt_value(v)}" for k, v in settings])
        try:
            proc = process_from_dict(changes, None, base=process) if changes else process
            opts = dataclasses.replace(base_options, **plan_changes)
        except InputError as err:
            raise InputError(None, f"--vary ({label}): {err.reason}") from None
        if opts.planner not in PLANNERS:
            raise InputError(None, f"--vary planner: unknown planner {opts.planner!r}")
        heights = {name: getattr(proc.process, name) for name in ("layer_height", "first_layer_height")
                   if f"process.{name}" in keys}
        sl = dataclasses.replace(slice_options, **heights)
        variants.append(Variant(label, pat, settings, proc, opts, sl))
    names = [v.name for v in variants]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(None, f"--alternate/--vary: repeated variant(s) {', '.join(dup)}")
    return variants


# ----------------------------------------------------------------------------- running


def _run_variant_on(inputs, args):
    """Worker entry point on a pool or a Dask cluster: ``inputs`` is sent once, ``args`` per variant."""
    return _run_variant((inputs, *args))


def _run_variant(args):
    """Worker entry point (top level so process pools can pickle it): one plan, its summary row."""
    from cam.pipeline import plan

    inputs, variant, jobs, progress = args
    opts = dataclasses.replace(variant.options, jobs=jobs)
    t0 = time.perf_counter()
    try:
        result = plan(inputs, variant.slice_options, variant.process, opts, progress)
    except InputError as err:
        return {"note": err.reason}
    seconds = time.perf_counter() - t0 - result.timings.get("metrics", 0.0)  # planning, not measuring
    t = result.totals
    n = max(1, len(result.layers))
    return {
        "layers": len(result.layers),
        "alignment": t.get("alignment"),
        "strands_per_layer": t.get("strands", 0) / n,
        "fiber_strands_per_layer": t.get("fiber_strands", 0) / n,
        "fiber_mm_per_layer": (t.get("fiber_mm") or 0.0) / n,
        "fiber_share": t.get("fiber_share"),
        "alignment_fiber": t.get("alignment_fiber"),
        # the alternation concerns the planner's roads: their void, before any plastic gap fill
        "void": t.get("void_planned", t.get("void")),
        "void_after_gap_fill": t.get("void"),
        "overlap": t.get("overlap"),
        "stacked_seams": t.get("stacked_seams"),
        "stacked_gaps": t.get("stacked_gaps"),
        "stacked_seams_roads": t.get("stacked_seams_roads"),
        # what stays empty once the gap fill is printed: porosity that lines up through the part
        "stacked_gaps_after_gap_fill": t.get("stacked_gaps_printed"),
        "cuts": t.get("cuts"),
        "seconds": round(seconds, 3),
        "per_layer": [{"layer": lp.layer.index, "configuration": lp.info.get("configuration"),
                       "phase_shift": lp.info.get("phase_shift")}
                      | {k: lp.metrics.get(k) for k in ("alignment", "strands", "void_planned", "void",
                                                         "stacked_seams", "stacked_gaps")}
                      for lp in result.layers],
        "warnings": list(result.warnings),
        "note": "",
    }


def _cuts_against_a(rows: list[dict]) -> None:
    """Add, in place, each row's fractional cut in stacked seams and gaps against the A row with its settings."""
    base = {tuple(map(tuple, r["settings"])): r for r in rows if r["alternate"] == "A" and not r["note"]}
    for r in rows:
        a = base.get(tuple(map(tuple, r["settings"])))
        for key, out in (("stacked_seams", "seams_cut_vs_A"), ("stacked_gaps", "gaps_cut_vs_A")):
            ref = None if a is None else a.get(key)
            val = r.get(key)
            r[out] = None if ref in (None, 0) or val is None else round(1.0 - val / ref, 5)


def run_study(part_path, field_path, variants: list[Variant], jobs: int = 1, progress=None,
              too_threshold: float = 0.5, inputs=None, scheduler: str | None = None) -> list[dict]:
    """Plan the part once per variant and summarise each run as a row.

    Variants run on up to ``jobs`` local processes (each plan then uses ``jobs // variants`` workers
    of its own, at least one), or, given ``scheduler``, one task per variant on that Dask cluster
    (each plan in one process there); rows come back in variant order and their figures do not
    depend on ``jobs`` or ``scheduler`` (planning times aside). A variant whose plan fails on its inputs (e.g. a fit that
    cannot keep r_min) gets a ``note`` instead of numbers; the others still run.

    Args:
        part_path, field_path: as for ``fiberslice plan`` (a TOO .npz brings its field).
        variants: from :func:`build_variants`.
        jobs: local worker processes (≥ 1).
        scheduler: a Dask scheduler address (``tcp://host:8786``), or None: run locally.
        progress: callable taking one line per event, or None.
        too_threshold: density iso-level of a TOO outline.
        inputs: already loaded :class:`cam.pipeline.Inputs` (skips loading).

    Returns:
        One dict per variant: ``variant``, ``alternate``, ``settings`` ([[key, value], ...]), the
        varied values by short key, ``layers``, ``alignment``, ``strands_per_layer``, ``void``,
        ``overlap``, ``stacked_seams``, ``stacked_gaps``, ``cuts``, ``seconds`` (planning, s),
        ``seams_cut_vs_A`` / ``gaps_cut_vs_A`` (1 − value / the A variant's; None without one),
        ``per_layer``, ``warnings`` and ``note``.

    Raises:
        InputError: bad inputs, bad ``jobs``, an unreachable scheduler, or every variant failed.
    """
    from cam.executors import Workers, _run
    from cam.pipeline import CONTOUR_FIELD, NO_FIELD_MESSAGE, load_inputs

    if jobs < 1:
        raise InputError(None, f"--jobs must be at least 1, got {jobs}")
    Workers(jobs, scheduler)  # not both
    if not variants:
        raise InputError(None, "a study needs at least one variant")
    inputs = inputs if inputs is not None else load_inputs(str(part_path), field_path, too_threshold)
    # a contour field exists only once a plan has sliced the part: each variant's plan builds its own
    if inputs.field is None and inputs.field_source != CONTOUR_FIELD:
        raise InputError(part_path, NO_FIELD_MESSAGE)
    n = len(variants)
    workers = Workers(min(jobs, n), scheduler)
    inner = max(1, jobs // n)
    if progress is not None:
        progress(f"study: {n} variant(s) on {workers.describe()}")
    results: list = [None] * n
    t_start = time.perf_counter()

    def report(i, res):
        if progress is None:
            return
        head = f"study {sum(r is not None for r in results)}/{n} {variants[i].name}"
        if res["note"]:
            progress(f"{head}: failed: {res['note']}")
        else:
            progress(f"{head}: f={res['alignment']} strands/layer={res['strands_per_layer']:.1f} "
                     f"seams={res['stacked_seams']} gaps={res['stacked_gaps']} ({res['seconds']:.1f} s, "
                     f"{time.perf_counter() - t_start:.0f} s in all)")

    if workers.kind != "serial":
        # as each variant finishes, in any order: a progress line with the count done
        for i, res in workers.as_completed(_run_variant_on, [(v, inner, None) for v in variants], inputs):
            results[i] = res
            report(i, res)
    else:
        for i, v in enumerate(variants):
            inner_progress = None if progress is None else (lambda msg, name=v.name: progress(f"{name}: {msg}"))
            results[i] = _run(_run_variant, (inputs, v, inner, inner_progress))  # BLAS on one thread, as on workers
            report(i, results[i])
    rows = []
    for v, res in zip(variants, results):
        row = {"variant": v.name, "alternate": v.alternate, "planner": v.options.planner,
               "settings": [[k, list(x) if isinstance(x, tuple) else x] for k, x in v.settings]}
        row |= {_short(k): (list(x) if isinstance(x, tuple) else x) for k, x in v.settings}
        rows.append(row | res)
    if all(r["note"] for r in rows):
        raise InputError(part_path, f"no variant could be planned: {rows[0]['note']}")
    _cuts_against_a(rows)
    return rows


# ----------------------------------------------------------------------------- outputs


def _cell(fmt: str, value) -> str:
    return "–" if value is None else fmt.format(value)


def _varied(rows: list[dict]) -> list[str]:
    keys: list[str] = []
    for r in rows:
        for k, _ in r["settings"]:
            if _short(k) not in keys:
                keys.append(_short(k))
    return keys


def table_markdown(rows: list[dict]) -> str:
    """The study as a Markdown table, one line per variant (failed variants listed below it)."""
    varied = _varied(rows)
    heads = ["variant", "alternate"] + varied + [h for _, h, _ in COLUMNS]
    lines = ["| " + " | ".join(heads) + " |", "|" + "---|" * len(heads)]
    for r in rows:
        if r["note"]:
            continue
        cells = [r["variant"], r["alternate"].replace(",", "+")] + [_fmt_value(r.get(k)) for k in varied]
        cells += [_cell(f, r.get(k)) for k, _, f in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    notes = [f"- {r['variant']}: {r['note']}" for r in rows if r["note"]]
    return "\n".join(lines + ([""] + notes if notes else [])) + "\n"


def table_csv(rows: list[dict]) -> str:
    """The study as CSV with machine-readable keys as the header (empty cells: undefined)."""
    varied = _varied(rows)
    keys = (["variant", "alternate"] + varied + ["layers"] + [k for k, _, _ in COLUMNS]
            + ["stacked_seams_roads", "overlap", "void_after_gap_fill", "stacked_gaps_after_gap_fill", "cuts", "note"])
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(keys)
    for r in rows:
        writer.writerow(["" if r.get(k) is None else _fmt_value(r[k]) if k in varied else r[k] for k in keys])
    return buf.getvalue()


def study_json(rows: list[dict], part_path, field_path=None) -> dict:
    """The study as a JSON-serialisable dict (``fiberslice_study`` format 1)."""
    return {
        "fiberslice_study": 1,
        "part": Path(part_path).name,
        "field": None if field_path is None else Path(field_path).name,
        "varied": _varied(rows),
        "variants": rows,
    }


#: Metrics drawn in the figure: (key, axis label).
FIGURE_METRICS = (
    ("alignment", "alignment f"),
    ("strands_per_layer", "strands / layer"),
    ("void", "void fraction"),
    ("stacked_seams", "stacked seams"),
    ("stacked_gaps", "stacked gaps"),
    ("seconds", "planning time (s)"),
)


#: The front's panels: fiber strands per layer (cuts) against each of these, (key, axis label).
FRONT_METRICS = (("alignment_fiber", "f of the fiber"), ("fiber_share", "fiber share"))


def _front(ax, done: list[dict], key: str, label: str, colors) -> None:
    """Fiber strands per layer against ``key``, a point per variant; the spline variants' front (no other
    spline variant has fewer strands and a higher value) joined by a line; baselines drawn as squares."""
    pts = [(r.get(key), r.get("fiber_strands_per_layer"), r) for r in done]
    pts = [(float(x), float(y), r) for x, y, r in pts if x is not None and y is not None]
    for i, (x, y, r) in enumerate(pts):
        baseline = (r.get("planner") or "splines") != "splines"
        ax.scatter([x], [y], marker="s" if baseline else "o", color=colors[i % len(colors)], zorder=3)
        ax.annotate(r["variant"], (x, y), fontsize=6, xytext=(3, 3), textcoords="offset points")
    spl = [(x, y) for x, y, r in pts if (r.get("planner") or "splines") == "splines"]
    front = sorted((x, y) for x, y in spl if not any(x2 >= x and y2 <= y and (x2, y2) != (x, y) for x2, y2 in spl))
    if len(front) > 1:
        ax.plot([p[0] for p in front], [p[1] for p in front], "-", color="0.5", lw=1, zorder=2)
    ax.set_xlabel(label, fontsize=8)
    ax.set_ylabel("fiber strands / layer", fontsize=8)
    ax.set_title(f"front: cuts against {label}", fontsize=9)


def plot_study(path, rows: list[dict], title: str = "") -> Path:
    """One bar chart per metric (alignment, strands, voids, stacked seams, stacked gaps, time), a bar per variant,
    and the front: fiber strands per layer against f of the fiber and against fiber share, a point per variant
    (baselines, from ``--vary planner=…``, as squares)."""
    from cam.preview import _pyplot, save_figure

    plt = _pyplot()
    done = [r for r in rows if not r["note"]]
    names = [r["variant"] for r in done]
    fig, axes = plt.subplots(2, 4, figsize=(16, 6.5), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, (key, label) in zip(axes[:, 3], FRONT_METRICS):
        _front(ax, done, key, label, colors)
    for ax, (key, label) in zip(axes[:, :3].ravel(), FIGURE_METRICS):
        vals = [float("nan") if r.get(key) is None else float(r[key]) for r in done]
        ax.bar(range(len(done)), vals, color=[colors[i % len(colors)] for i in range(len(done))])
        for x, v in enumerate(vals):
            if math.isfinite(v):
                ax.annotate(f"{v:.3g}", (x, v), ha="center", va="bottom", fontsize=7)
        ax.set_title(label, fontsize=9)
        ax.set_xticks(range(len(done)))
        ax.set_xticklabels(names, rotation=30, ha="right", fontsize=7)
        if key in ("stacked_seams", "stacked_gaps", "void"):
            ax.set_ylim(0, max([1.0] + [v for v in vals if math.isfinite(v)]) * 1.1)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


def output_paths(out_dir, stem: str, sources=()) -> list[Path]:
    """``DIR/<stem>.study.csv``, ``.json`` and ``.png``, checked not to overwrite an input."""
    from cam.outputs import check_output

    return [check_output(Path(out_dir) / f"{stem}.study.{ext}", list(sources)) for ext in ("csv", "json", "png")]


def write_outputs(rows: list[dict], paths: list[Path], part_path, field_path=None) -> list[Path]:
    """Write the CSV, JSON and PNG of :func:`output_paths`; returns them."""
    from cam.outputs import write_json, write_text

    plot_study(paths[2], rows, title=f"{Path(part_path).name}: layer alternation study")
    write_text(paths[0], table_csv(rows))
    write_json(paths[1], study_json(rows, part_path, field_path))
    return paths
