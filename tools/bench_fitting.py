"""Benchmark the family fitter on one layer of the MBB fixture (speed target: < 2 s on one core).

    python tools/bench_fitting.py [--repeat 2] [--cobyla-evals 2000]

Fits ``fixtures/mbb/families.json`` to the TOO field ``fixtures/mbb/too.npz`` inside its outline with
r_min = 3 mm, once per NLopt algorithm (the gradient-based LD_MMA default, LD_CCSAQ, LD_SLSQP, and the
derivative-free LN_COBYLA) and once per constraint aggregation, and prints a Markdown table: CPU
seconds (best of ``--repeat``, one process, one core), objective evaluations, eq. 5 before/after, the
smallest radius over all offsets, whether r_min holds, and the fraction of road samples outside the slice.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from cam.fitting import FitOptions, fit_families
from geometry.family_file import read_families
from geometry.field import load_field
from geometry.parts import read_too, too_outline

ROOT = Path(__file__).resolve().parents[1]
MBB = ROOT / "fixtures" / "mbb"


def run(fs, field, outline, options: FitOptions, repeat: int):
    best, rep = float("inf"), None
    for _ in range(repeat):
        t0 = time.process_time()
        _, rep = fit_families(fs, field, options, outline)
        best = min(best, time.process_time() - t0)
    return best, rep


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--cobyla-evals", type=int, default=2000)
    args = ap.parse_args(argv)
    fs = read_families(MBB / "families.json")
    field = load_field(MBB / "too.npz")
    outline = too_outline(read_too(MBB / "too.npz"))
    base = FitOptions()
    cases = [
        ("LD_MMA (default)", base),
        ("LD_CCSAQ", dataclasses.replace(base, algorithm="LD_CCSAQ")),
        ("LD_SLSQP", dataclasses.replace(base, algorithm="LD_SLSQP")),
        (f"LN_COBYLA, {args.cobyla_evals} evals", dataclasses.replace(base, algorithm="LN_COBYLA",
                                                                    max_eval=args.cobyla_evals)),
        ("LD_MMA, constraint per sample", dataclasses.replace(base, constraint="sample")),
        ("LD_MMA, constraint per family (eq. 6)", dataclasses.replace(base, constraint="family")),
        ("LD_MMA, stay_inside off", dataclasses.replace(base, stay_inside=False)),
        ("LD_MMA, paper_exact", dataclasses.replace(base, paper_exact=True)),
    ]
    n_off = sum(len(f.offsets) for f in fs.families)
    print(f"MBB layer: {len(fs.families)} families, {n_off} offsets, r_min {base.min_radius} mm\n")
    print("| case | CPU s | evals | f before | f after | min radius mm | r_min met | outside |")
    print("|---|---|---|---|---|---|---|---|")
    for name, opts in cases:
        sec, rep = run(fs, field, outline, opts, 1 if opts.algorithm == "LN_COBYLA" else args.repeat)
        print(f"| {name} | {sec:.2f} | {rep.iterations} | {rep.f_before:.4f} | {rep.f_after:.4f} | "
              f"{min(rep.min_radius.values()):.3f} | {'yes' if rep.constraint_satisfied else 'no'} | "
              f"{rep.outside_after:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
