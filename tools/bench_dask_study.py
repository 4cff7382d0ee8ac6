"""Wall time of a 24-variant MBB study: one process, ``--jobs 2``, and a 2-worker Dask LocalCluster.

    python tools/bench_dask_study.py [--modes dask,jobs2,serial] [--json FILE]

The variants are 3 alternations × 4 road widths × 2 alignment budgets on ``fixtures/mbb/too.npz``
(the defaults otherwise). Every mode must give the same table (planning times aside): the script
checks it and says so. The cluster binds 127.0.0.1 only and is stopped at the end. The machine's load
average is printed before and after each mode, since a shared machine's wall times depend on it.
Needs ``pip install -e ".[dask]"``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ALTERNATES = "A,AB,ABC"
VARY = ["road-width=0.8,0.9,1.0,1.1", "alignment-budget=0.004,none"]


def _strip(rows):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--modes", default="dask,jobs2,serial", help="comma-separated: dask, jobs2, serial")
    ap.add_argument("--json", metavar="FILE", help="write the timings and the table here")
    args = ap.parse_args(argv)

    from cam.pipeline import PlanOptions, load_inputs
    from cam.process import load_process
    from cam.progress import Progress
    from cam.study import build_variants, run_study, table_markdown

    part = ROOT / "fixtures" / "mbb" / "too.npz"
    process = load_process(None)
    variants = build_variants(ALTERNATES, VARY, process, PlanOptions())
    inputs = load_inputs(str(part))
    progress = Progress()
    results, tables = {}, {}
    for mode in args.modes.split(","):
        load_before = os.getloadavg()
        t0 = time.perf_counter()
        if mode == "dask":
            from distributed import LocalCluster

            from cam.executors import close_clients

            with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                              dashboard_address="127.0.0.1:0", silence_logs=40) as cluster:
                t_up = time.perf_counter() - t0
                rows = run_study(part, None, variants, progress=progress, inputs=inputs,
                                 scheduler=cluster.scheduler_address)
                close_clients()
        elif mode == "jobs2":
            t_up = 0.0
            rows = run_study(part, None, variants, jobs=2, progress=progress, inputs=inputs)
        elif mode == "serial":
            t_up = 0.0
            rows = run_study(part, None, variants, jobs=1, progress=None, inputs=inputs)
        else:
            raise SystemExit(f"unknown mode {mode!r}")
        wall = time.perf_counter() - t0
        results[mode] = {"wall_s": round(wall, 1), "cluster_start_s": round(t_up, 1),
                         "planning_s_sum": round(sum(r["seconds"] for r in rows if not r["note"]), 1),
                         "load_before": [round(v, 2) for v in load_before],
                         "load_after": [round(v, 2) for v in os.getloadavg()]}
        tables[mode] = rows
        print(f"{mode}: {results[mode]}", flush=True)
    modes = list(tables)
    same = all(_strip(tables[m]) == _strip(tables[modes[0]]) for m in modes)
    print(f"{len(variants)} variants; tables equal across {', '.join(modes)}: {same}")
    for m in modes[1:]:
        for a, b in zip(_strip(tables[modes[0]]), _strip(tables[m])):
            for k in a:
                if a[k] != b.get(k):
                    print(f"  differs: {m} vs {modes[0]}, {a['variant']}, {k}: {str(b.get(k))[:300]} vs {str(a[k])[:300]}")
    print(table_markdown(tables[modes[0]]), end="")
    if args.json:
        Path(args.json).write_text(json.dumps({"variants": len(variants), "cpus": os.cpu_count(), "modes": results,
                                               "tables_equal": same, "rows": tables}, indent=2) + "\n")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
