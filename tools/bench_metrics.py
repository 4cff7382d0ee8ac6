"""Benchmark the plan's metrics stage, cam.pipeline.measure (target: <= 1.5 s on the MBB default plan).

    python tools/bench_metrics.py [--repeat 3] [--only mbb|plate]

Plans the MBB default part (``fixtures/mbb/too.npz``, 7 layers) and the contour plate
(``fixtures/parts/plate_hole.step --field contour``) as ``fiberslice plan`` does (outputs go to a
temporary directory), then measures each plan again: CPU seconds of ``measure`` (best of
``--repeat``, one process), and for one more run the calls and seconds per call of each metric
function (inclusive: ``coverages`` contains ``_road_parts`` and ``_overlap_area``). Planning takes a
minute or so; the measuring is what is timed. Not run by the tests.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # runnable from a checkout without `pip install -e .`

import cam.metrics as metrics  # noqa: E402
from cam.metrics import align, counts, footprints, paths, radii, report, stacking  # noqa: E402
import cam.pipeline.run as pipeline  # noqa: E402  (plan() looks measure up there)
from cam import cli  # noqa: E402

TARGET_S = 1.5  # measure on the MBB default plan, one core
FIXTURES = {
    "mbb": ["fixtures/mbb/too.npz"],
    "plate": ["fixtures/parts/plate_hole.step", "--field", "contour"],
}
#: Where the metric functions are looked up: the package's face (cam.pipeline imports from it) and its modules.
MODULES = (metrics, paths, align, radii, footprints, counts, stacking, report)
#: The metric functions timed one by one (module attributes of cam.metrics and its modules, looked up at call time).
FUNCTIONS = ("coverages", "_road_parts", "_split", "_overlap_area", "layer_metrics", "_alignment_samples",
             "_min_turning_radius", "strand_stats", "stacked_seams", "stacked_gaps", "total_metrics")


def planned(argv: list[str]):
    """(plan, process) of ``fiberslice plan`` on ``argv``: the CLI's own run, caught at its measure."""
    caught = []
    real = pipeline.measure

    def catch(plan, process, progress=None):
        caught.append((plan, process))
        real(plan, process, progress)

    pipeline.measure = catch
    try:
        # the CLI's summary line and warnings are not the benchmark's output
        with tempfile.TemporaryDirectory() as out, contextlib.redirect_stdout(io.StringIO()), \
                contextlib.redirect_stderr(io.StringIO()):
            code = cli.main(["--quiet", "plan", *argv, "--out-dir", out])
    finally:
        pipeline.measure = real
    if code != 0 or not caught:
        raise SystemExit(f"fiberslice plan {' '.join(argv)} failed (exit {code})")
    return caught[0]


def per_function(plan, process) -> dict[str, list[float]]:
    """Seconds of every call of each of FUNCTIONS during one ``measure``."""
    spent: dict[str, list[float]] = {name: [] for name in FUNCTIONS}
    real = {name: next(getattr(m, name) for m in MODULES if hasattr(m, name)) for name in FUNCTIONS}
    bound = {name: [m for m in MODULES if getattr(m, name, None) is fn] for name, fn in real.items()}

    def timed(name, fn):
        @functools.wraps(fn)
        def run(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name].append(time.perf_counter() - t0)
        return run

    for name, fn in real.items():
        for m in bound[name]:
            setattr(m, name, timed(name, fn))
    try:
        pipeline.measure(plan, process)
    finally:
        for name, fn in real.items():
            for m in bound[name]:
                setattr(m, name, fn)
    return spent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", choices=sorted(FIXTURES), action="append", default=None)
    args = ap.parse_args(argv)
    ok = True
    for name in args.only or FIXTURES:
        plan, process = planned(FIXTURES[name])
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.process_time()
            pipeline.measure(plan, process)
            best = min(best, time.process_time() - t0)
        print(f"\n{name} ({' '.join(FIXTURES[name])}, {len(plan.layers)} layers): measure {best:.3f} CPU s "
              f"(best of {args.repeat})")
        print("| function | calls | s per call | s total |")
        print("|---|---|---|---|")
        for fn, times in per_function(plan, process).items():
            if times:
                print(f"| {fn} | {len(times)} | {sum(times) / len(times):.4f} | {sum(times):.3f} |")
        if name == "mbb":
            ok = best <= TARGET_S
            print(f"target {'met' if ok else 'MISSED'}: {best:.2f} s {'<=' if ok else '>'} {TARGET_S} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
