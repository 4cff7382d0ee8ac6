"""Benchmark ``fiberslice plan`` end to end: seconds per stage, where the time goes, and the cost per distinct slice.

    python tools/bench_plan.py [--repeat 3] [--only plate,mbb]   # the targets table (issue 21)
    python tools/bench_plan.py --profile [--only plate,mbb]      # top functions per case (cProfile)
    python tools/bench_plan.py --tall                            # the tall part (minutes) and the slope table
    python tools/bench_plan.py --tall --sizes 10,50 --slice-tolerance 0,0.05   # chosen sizes and tolerances

Each case runs the CLI (``python -m cam.cli -q plan ... --out-dir TMP``) in a fresh process, as a new user
would: *wall* is the whole command (imports, loading, planning, G-code, report, preview and HTML), the stage
columns are the report's ``timings_s`` (``view`` is the HTML report's view, ``other`` = wall − the stages:
Python imports, loading, the preview PNG, writing). With ``--repeat`` the minimum of each column over the runs
is printed (the machine is shared; the minimum is the least disturbed). Every job runs under one BLAS thread
(``cam.executors.one_blas_thread``). Targets (issue 21): plate with a hole ≤ 5 s on one core (``--jobs 1``),
MBB default ≤ 4 s, a tall part ≤ 0.5 s per distinct slice on 2 cores, and a flat cost per slice as the part grows.

``--profile`` runs each case once in this process under cProfile and prints, per case, the stage seconds and the
functions with the most own time (``tottime``) and the pipeline functions with the most cumulative time.
``--tall`` plans ``fixtures/real/drafted_boss.stl`` (drafted 5°, every layer distinct) stretched to 50 mm and cut
to 10, 50 and 200 layers of 0.25 mm, on 2 cores (``--jobs 2``), and reports seconds per distinct slice and the
peak RSS (``ru_maxrss`` of the children). Not run by the tests.
"""

from __future__ import annotations

import argparse
import cProfile
import contextlib
import io
import json
import pstats
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # runnable from a checkout without `pip install -e .`

#: name -> (CLI arguments after ``plan``, target wall seconds or None, what it is)
CASES = {
    "plate": (["fixtures/parts/plate_hole.stl", "--field", "contour", "--jobs", "1"], 5.0,
              "plate with a hole, contour field, 7 layers (1 distinct slice), one process"),
    "mbb": (["fixtures/mbb/too.npz"], 4.0, "MBB half-beam TOO part, default process, 7 layers (1 distinct slice)"),
}
STAGES = ("slice", "field", "seed", "fit", "order", "gap_fill", "metrics", "gcode", "view")
TALL = "fixtures/real/drafted_boss.stl"  # 30 mm tall, walls drafted 5°: every layer is a distinct slice
TALL_HEIGHT = 50.0  # mm, the boss stretched in z to it (the "50 mm tall at 0.25 mm")
TALL_LAYER = 0.25  # mm
TALL_SLICES = (10, 50, 200)  # layers, the part cut at n × TALL_LAYER
PER_SLICE_TARGET = 0.5  # s per distinct slice on 2 cores, end to end


def run_cli(args: list[str]) -> dict:
    """One ``fiberslice plan`` in a fresh process: wall s, the report's timings, totals, layers and peak RSS."""
    with tempfile.TemporaryDirectory() as out:
        argv = [sys.executable, "-m", "cam.cli", "-q", "plan", *args, "--out-dir", out]
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        before = usage.ru_maxrss
        t0 = time.perf_counter()
        proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime + after.ru_stime) - (usage.ru_utime + usage.ru_stime)  # the CLI and its workers
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(argv)} failed ({proc.returncode}):\n{proc.stderr}")
        rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # KiB, the largest child so far
        report = json.loads(next(Path(out).glob("*.report.json")).read_text(encoding="utf-8"))
    t = dict(report["timings_s"])
    t["wall"] = wall
    t["cpu"] = cpu
    t["other"] = wall - sum(t.get(s, 0.0) for s in STAGES)
    layers = report["layers"]
    distinct = len({L["same_slice_as"] for L in layers})
    planned = len({(L.get("plan_source") or {}).get("layer", L["same_slice_as"]) for L in layers})
    warm = sum(1 for L in layers if ((L.get("planner") or {}).get("fit") or {}).get("warm_started"))
    return {"t": t, "totals": report["totals"], "layers": len(layers), "distinct": distinct, "planned": planned,
            "warm": warm, "pattern": (report.get("alternation") or {}).get("chosen"),
            "rss_mb": rss / 1024.0 if rss > before else None}


def targets(names: list[str], repeat: int) -> bool:
    """The targets table: per case the minimum of each column over ``repeat`` runs."""
    met = True
    print("| case | wall s | target s | " + " | ".join(STAGES) + " | other | f | strands (fiber) | void |")
    print("|---|---|---|" + "---|" * len(STAGES) + "---|---|---|---|")
    notes = []
    for name in names:
        args, target, what = CASES[name]
        runs = [run_cli(args) for _ in range(repeat)]
        best = {k: min(r["t"].get(k, 0.0) for r in runs) for k in (*STAGES, "wall", "other")}
        tot = runs[0]["totals"]
        ok = target is None or best["wall"] <= target
        met &= ok
        print(f"| {name} | {best['wall']:.2f} | {target} {'met' if ok else 'missed'} | "
              + " | ".join(f"{best[s]:.2f}" for s in STAGES) + f" | {best['other']:.2f} | {tot.get('alignment')} | "
              f"{tot.get('strands')} ({tot.get('fiber_strands')}) | {tot.get('void')} |")
        notes.append(f"`{name}`: {what}; `fiberslice plan {' '.join(args)}`; min of {repeat} run(s), "
                     f"wall of each: {', '.join(format(r['t']['wall'], '.2f') for r in runs)} s.")
    print()
    for n in notes:
        print(n)
    return met


def profile(names: list[str], top: int) -> None:
    """cProfile of one in-process CLI run per case: own-time and cumulative top functions."""
    from cam import cli

    for name in names:
        args = CASES[name][0]
        prof = cProfile.Profile()
        with tempfile.TemporaryDirectory() as out, contextlib.redirect_stdout(io.StringIO()), \
                contextlib.redirect_stderr(io.StringIO()):
            prof.enable()
            cli.main(["--quiet", "plan", *args, "--out-dir", out])
            prof.disable()
        st = pstats.Stats(prof)
        total = st.total_tt
        rows = [(k, v) for k, v in st.stats.items()]

        def label(k):
            file, line, fn = k
            p = Path(file)
            try:
                file = str(p.relative_to(ROOT))
            except ValueError:
                parts = p.parts
                file = "/".join(parts[parts.index("site-packages") + 1:]) if "site-packages" in parts else p.name
            return f"`{file}:{line}({fn})`"

        print(f"### {name}: `fiberslice plan {' '.join(args)}`\n")
        print(f"{total:.1f} s under cProfile, which slows pure-Python code more than GEOS and NumPy: read the "
              "seconds as shares. The cases run in one process, so only the first pays the imports.\n")
        print("Most own time (tottime):\n")
        print("| function | calls | own s | cumulative s |")
        print("|---|---|---|---|")
        for k, (cc, nc, tt, ct, _callers) in sorted(rows, key=lambda kv: -kv[1][2])[:top]:
            print(f"| {label(k)} | {nc} | {tt:.2f} | {ct:.2f} |")
        print("\nMost cumulative time among fiberslice's own functions (cam/, geometry/):\n")
        print("| function | calls | cumulative s |")
        print("|---|---|---|")
        own = [(k, v) for k, v in rows if str(ROOT / "cam") in k[0] or str(ROOT / "geometry") in k[0]]
        skip = ("main", "cmd_plan", "plan", "<module>", "_map", "as_completed", "_run_code")
        for k, (cc, nc, tt, ct, _callers) in sorted(own, key=lambda kv: -kv[1][3])[:top + 8]:
            if k[2] in skip:
                continue
            print(f"| {label(k)} | {nc} | {ct:.2f} |")
        print()


def tall_parts(directory: Path, sizes=TALL_SLICES) -> list[tuple[int, Path]]:
    """The drafted boss stretched to :data:`TALL_HEIGHT` (z × 50/30: its 5° draft becomes about 3°) and cut at
    the heights giving :data:`TALL_SLICES` layers of :data:`TALL_LAYER` mm, as STL files in ``directory``."""
    import trimesh

    mesh = trimesh.load(ROOT / TALL, force="mesh")
    mesh.apply_scale([1.0, 1.0, TALL_HEIGHT / float(mesh.bounds[1][2] - mesh.bounds[0][2])])
    lo, hi = mesh.bounds
    out = []
    for n in sizes:
        top = n * TALL_LAYER
        box = trimesh.creation.box(bounds=[[lo[0] - 1, lo[1] - 1, lo[2] - 1], [hi[0] + 1, hi[1] + 1, top]])
        path = directory / f"drafted_boss_{n}.stl"
        mesh.intersection(box, engine="manifold").export(path)
        out.append((n, path))
    return out


def tall(sizes=TALL_SLICES, tolerances=(None,)) -> bool:
    """The slope table: the stretched drafted boss cut to ``sizes`` layers, on 2 cores, end to end, at each
    ``--slice-tolerance`` of ``tolerances`` (None: the profile's)."""
    print("| layers | tolerance mm | distinct slices | planned slices | wall s | CPU s | s per distinct slice | "
          "warm-started fits | " + " | ".join(STAGES) + " | other | peak RSS MB | pattern | f | fiber share | "
          "fiber strands per layer | strands (fiber) | void | void before gap fill | plan distance max mm |")
    print("|---|---|---|---|---|---|---|---|" + "---|" * len(STAGES) + "---|---|---|---|---|---|---|---|---|---|")
    per = []
    with tempfile.TemporaryDirectory() as tmp:
        for n, path in tall_parts(Path(tmp), sizes):
            for tol in tolerances:
                extra = [] if tol is None else ["--slice-tolerance", str(tol)]
                r = run_cli([str(path), "--field", "contour", "--jobs", "2", "--layer-height", str(TALL_LAYER), *extra])
                t, tot = r["t"], r["totals"]
                per.append(t["wall"] / r["distinct"])
                rss = "" if r["rss_mb"] is None else f"{r['rss_mb']:.0f}"
                fs = tot.get("fiber_strands")
                print(f"| {r['layers']} | {'profile' if tol is None else tol} | {r['distinct']} | {r['planned']} | "
                      f"{t['wall']:.1f} | {t['cpu']:.1f} | {per[-1]:.2f} | {r['warm']} | "
                      + " | ".join(f"{t.get(s, 0.0):.1f}" for s in STAGES) + f" | {t['other']:.1f}"
                      + f" | {rss} | {','.join(r['pattern'] or [])} | {tot.get('alignment')} | {tot.get('fiber_share')} | "
                      f"{'' if fs is None else round(fs / r['layers'], 2)} | {tot.get('strands')} ({fs}) | "
                      f"{tot.get('void')} | {tot.get('void_planned')} | {tot.get('plan_distance_max_mm')} |", flush=True)
    print()
    print(f"`{TALL}` (walls drafted 5°, every layer a distinct slice) stretched to {TALL_HEIGHT:g} mm and cut at "
          f"{', '.join(f'{n * TALL_LAYER:g}' for n in sizes)} mm, layers of {TALL_LAYER} mm, `--field contour --jobs 2`. "
          f"Per distinct slice: {', '.join(f'{p:.2f}' for p in per)} s (target ≤ {PER_SLICE_TARGET} s on 2 cores). "
          "*Planned slices*: the plans laid (``--slice-tolerance``: near-identical slices share one, laid in their "
          "common region); *CPU s*: user + sys of the CLI and its workers. "
          "Peak RSS: ru_maxrss of the largest child process so far (the CLI or one of its workers), empty when "
          "no run so far exceeded an earlier one. *Warm-started fits*: layers whose report says "
          "`planner.fit.warm_started` (started from the fit of the layer in `warm_started_from`).")
    return per[-1] <= PER_SLICE_TARGET


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; the minimum is printed")
    ap.add_argument("--only", default=",".join(CASES), help="cases, comma-separated: " + ", ".join(CASES))
    ap.add_argument("--profile", action="store_true", help="cProfile top functions per case instead")
    ap.add_argument("--top", type=int, default=15, help="rows per profile table")
    ap.add_argument("--tall", action="store_true", help="the tall part and the slope table (minutes)")
    ap.add_argument("--sizes", default=",".join(map(str, TALL_SLICES)),
                    help="--tall: layer counts, comma-separated (default %(default)s)")
    ap.add_argument("--slice-tolerance", default=None,
                    help="--tall: --slice-tolerance values, mm, comma-separated (default: the profile's)")
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.only.split(",") if n.strip()]
    unknown = [n for n in names if n not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {', '.join(unknown)}; known: {', '.join(CASES)}")
    if args.tall:
        sizes = tuple(int(v) for v in args.sizes.split(","))
        tols = (None,) if args.slice_tolerance is None else tuple(float(v) for v in args.slice_tolerance.split(","))
        return 0 if tall(sizes, tols) else 1
    if args.profile:
        profile(names, args.top)
        return 0
    return 0 if targets(names, args.repeat) else 1


if __name__ == "__main__":
    raise SystemExit(main())
