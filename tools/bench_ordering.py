"""Benchmark ordering on layer 0 of the MBB fixture: strands and what ordering does to the layer.

    python tools/bench_ordering.py [--sets DIR] [--policies auto,loop,skip,cut] [--stages seed,fitted]

Loads the seeded and fitted family sets of both seeding configurations (``DIR/{branches,loops}_{seed,fitted}.json``
as written by ``geometry.family_file.write_families``; without ``--sets`` they are made here: slice, seed with
r_min 3 mm and road 0.9 mm, fit), orders each with every policy (improved TSP, r_min 3 mm, the slice as
boundary, the layer's field for the alignment budget) and prints a Markdown table: strands, overlap,
void, outside, alignment f (cam.metrics on the strands, roads 0.9 mm), min turning radius (cam.metrics,
1 mm window), connections used by kind, wall-clock seconds of ``order_layer`` (pruned and unpruned
graphs), and whether the row keeps the default damage budget against the pieces (overlap +0.03, outside
+0.02, f − the default alignment budget, r_min −1 %). The row ``pieces`` is the set's kept pieces printed one strand each, the
reference the ordered rows are held to. Speed target: < 5 s per row.

``--timing`` adds a column with the CPU seconds of the ordering's stages per row: graph (build_graph,
pruned and unpruned), audit (realising and pricing every connection), walks (every greedy walk: the
start nodes, the budget's attempts), realise (strands from walks), improve (2-opt / Or-opt).
"""

from __future__ import annotations

import argparse
import contextlib
import time
from pathlib import Path

from cam.metrics import layer_metrics, min_turning_radius
from cam.ordering import DEFAULT_ALIGNMENT_BUDGET, OrderingOptions, order_layer, strategies
from cam.ordering.realiser import _Realiser
from cam.pipeline import load_inputs, run_slicing
from cam.seeding import family_strands
from geometry.family_file import read_families
from geometry.slicing import SliceOptions

ROOT = Path(__file__).resolve().parents[1]
R_MIN, ROAD = 3.0, 0.9


def load_sets(directory, layer, field):
    if directory is not None:
        d = Path(directory)
        return {(c, st): read_families(d / f"{c}_{st}.json") for c in ("branches", "loops") for st in ("seed", "fitted")}
    from cam.fitting import FitOptions, fit_families
    from cam.seeding import SeedOptions, seed_layer

    res = seed_layer(layer.polygon, field, SeedOptions(road_width=ROAD, min_radius=R_MIN), quality=False)
    out = {}
    for c, fs in sorted(res.configurations.items()):
        out[(c, "seed")] = fs
        out[(c, "fitted")] = fit_families(fs, field, FitOptions(min_radius=R_MIN), boundary=layer.polygon)[0]
    return out


# (stage, where the name is looked up, name): the strategies call build_graph, _audit_graph and _walk by the
# names they import, so those are timed in cam.ordering.strategies
STAGES = (("graph", strategies, "build_graph"), ("audit", strategies, "_audit_graph"), ("walks", strategies, "_walk"),
          ("realise", _Realiser, "run"), ("improve", strategies.ImprovedTSP, "improve"))


@contextlib.contextmanager
def stage_timer():
    """CPU seconds per ordering stage (:data:`STAGES`) while the block runs: dict stage -> s."""
    acc = {name: 0.0 for name, _, _ in STAGES}
    saved = []
    for name, owner, attr in STAGES:
        f = getattr(owner, attr)
        saved.append((owner, attr, f))

        def timed(*a, _f=f, _name=name, **k):
            c0 = time.process_time()
            try:
                return _f(*a, **k)
            finally:
                acc[_name] += time.process_time() - c0

        setattr(owner, attr, timed)
    try:
        yield acc
    finally:
        for owner, attr, f in saved:
            setattr(owner, attr, f)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default=None, help="folder with {branches,loops}_{seed,fitted}.json")
    ap.add_argument("--policies", default="auto,loop,skip,cut")
    ap.add_argument("--stages", default="seed,fitted", help="which family sets: seed, fitted or both")
    ap.add_argument("--timing", action="store_true", help="CPU seconds per ordering stage, one more column")
    args = ap.parse_args(argv)
    inp = load_inputs(ROOT / "fixtures" / "mbb" / "too.npz")
    layer = run_slicing(inp, SliceOptions()).layers[0].layer
    field = inp.field.for_z(layer.z)
    sets = load_sets(args.sets, layer, field)
    print(f"MBB layer 0, r_min {R_MIN} mm, road {ROAD} mm\n")
    extra = " CPU s graph/audit/walks/realise/improve |" if args.timing else ""
    print("| set | policy | strands | unpruned | overlap | void | outside | f | min radius mm | connections used | s "
          "| in budget |" + extra)
    print("|---|---|---|---|---|---|---|---|---|---|---|---|" + ("---|" if args.timing else ""))
    stages = args.stages.split(",")
    for (conf, stage), fs in sets.items():
        if stage not in stages:
            continue
        ref = layer_metrics(family_strands(fs), layer.polygon, field, ROAD)
        print(f"| {conf} {stage} | pieces | {ref['strands']} | | {ref['overlap']:.4f} | {ref['void']:.4f} | "
              f"{ref['outside']:.4f} | {ref['alignment']:.4f} | {ref['min_turning_radius_mm']:.2f} | | | |"
              + (" |" if args.timing else ""))
        for pol in args.policies.split(","):
            with stage_timer() if args.timing else contextlib.nullcontext() as acc:
                t0 = time.perf_counter()
                strands, rep = order_layer(fs, "improved", OrderingOptions(r_min=R_MIN, boundary=layer.polygon,
                                                                           turn_policy=pol, compare_unpruned=True,
                                                                           field=field))
                dt = time.perf_counter() - t0
            m = layer_metrics(strands, layer.polygon, field, ROAD)
            rmin = min_turning_radius(strands)
            ok = (m["overlap"] <= ref["overlap"] + 0.03 and m["outside"] <= ref["outside"] + 0.02
                  and m["alignment"] >= ref["alignment"] - DEFAULT_ALIGNMENT_BUDGET and rmin >= R_MIN * 0.99)
            used = ", ".join(f"{k} {v['used']}" for k, v in rep.connections.items() if v["used"])
            print(f"| {conf} {stage} | {pol} | {len(strands)} | {rep.unpruned_strands} | {m['overlap']:.4f} | "
                  f"{m['void']:.4f} | {m['outside']:.4f} | {m['alignment']:.4f} | "
                  f"{rmin:.2f} | {used} | {dt:.1f} | {'yes' if ok else 'no'} |"
                  + (" " + "/".join(f"{acc[n]:.2f}" for n, _, _ in STAGES) + " |" if args.timing else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
