"""Benchmark the family fitter on one layer of the MBB fixture (speed target: < 2 s on one core).

    python tools/bench_fitting.py [--repeat 2] [--cobyla-evals 2000]

Fits ``fixtures/mbb/families.json`` (hand-drawn) to the TOO field ``fixtures/mbb/too.npz`` inside its
outline with r_min = 3 mm, once per algorithm (the default AUGLAG_LBFGS, an augmented Lagrangian over
NLopt's LD_LBFGS; LD_MMA, LD_CCSAQ, LD_SLSQP, and the derivative-free LN_COBYLA) and once per constraint
aggregation; then the automatically seeded layer 0 (both configurations, ``cam.seeding.seed_layer``)
with AUGLAG_LBFGS and LD_MMA (``--mma-evals`` caps MMA there: its dual is slow on hundreds of
constraints). Prints Markdown tables: CPU seconds (best of ``--repeat``, one process, one core),
objective evaluations, eq. 5 before/after, the smallest radius over all offsets, whether r_min holds,
and the fraction of road samples outside the slice.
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


def _table(rows, field, outline, repeat: int) -> None:
    print("| case | variables | constraints | CPU s | evals | f before | f after | min radius mm | r_min met | outside |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, fs, opts in rows:
        sec, rep = run(fs, field, outline, opts, 1 if opts.algorithm == "LN_COBYLA" else repeat)
        print(f"| {name} | {rep.n_variables} | {rep.n_constraints} | {sec:.2f} | {rep.iterations} | "
              f"{rep.f_before:.4f} | {rep.f_after:.4f} | {min(rep.min_radius.values()):.3f} | "
              f"{'yes' if rep.constraint_satisfied else 'no'} | {rep.outside_after:.3f} |", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--cobyla-evals", type=int, default=2000)
    ap.add_argument("--mma-evals", type=int, default=60)
    args = ap.parse_args(argv)
    fs = read_families(MBB / "families.json")
    field = load_field(MBB / "too.npz")
    outline = too_outline(read_too(MBB / "too.npz"))
    base = FitOptions()
    mma = dataclasses.replace(base, algorithm="LD_MMA", max_eval=300)
    cases = [
        ("AUGLAG_LBFGS (default)", base),
        ("LD_MMA", mma),
        ("LD_CCSAQ", dataclasses.replace(mma, algorithm="LD_CCSAQ")),
        ("LD_SLSQP", dataclasses.replace(mma, algorithm="LD_SLSQP")),
        (f"LN_COBYLA, {args.cobyla_evals} evals", dataclasses.replace(base, algorithm="LN_COBYLA",
                                                                    max_eval=args.cobyla_evals)),
        ("AUGLAG_LBFGS, constraint per sample", dataclasses.replace(base, constraint="sample")),
        ("AUGLAG_LBFGS, constraint per family (eq. 6)", dataclasses.replace(base, constraint="family")),
        ("AUGLAG_LBFGS, stay_inside off", dataclasses.replace(base, stay_inside=False)),
        ("AUGLAG_LBFGS, paper_exact", dataclasses.replace(base, paper_exact=True)),
    ]
    n_off = sum(len(f.offsets) for f in fs.families)
    print(f"MBB hand-drawn families: {len(fs.families)} families, {n_off} offsets, r_min {base.min_radius} mm\n")
    _table([(name, fs, opts) for name, opts in cases], field, outline, args.repeat)

    from cam.seeding import SeedOptions, seed_layer

    seeds = seed_layer(outline, field, SeedOptions(min_radius=base.min_radius), quality=False).configurations
    print("\nMBB layer 0, seeded automatically\n")
    rows = []
    for config, seeded in seeds.items():
        rows.append((f"{config}: AUGLAG_LBFGS (default)", seeded, base))
        rows.append((f"{config}: LD_MMA, {args.mma_evals} evals", seeded,
                     dataclasses.replace(mma, max_eval=args.mma_evals)))
    _table(rows, field, outline, 1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
