"""Benchmark and quality table for automatic seeding (cam/seeding.py).

For the middle slice of each fixture, seeds every configuration and prints, per configuration,
the CPU time (one core, median of ``--repeat`` runs, no quality report) of ``seed_layer`` seeding
that configuration alone (``configurations=[name]``, as the pipeline's alternation does) and
seeding both together, then of both with the quality report, and the quality before fitting:
covered / overlap / outside fractions, families, knots, strands (kept road pieces: each is a
printed strand, i.e. a fiber cut) and, with a field, the alignment f (eq. 5,
:func:`cam.fitting.alignment_eq5`, inside the kept spans) of the seed. Targets (issue 4):
covered >= 90 %, overlap <= 5 %, outside <= 3 % on the MBB TOO outline, the plate with a hole
and the L bracket; < 1 s per layer for each configuration alone (checked on every fixture).
``--pictures DIR`` writes one preview per fixture and configuration. ``--families DIR`` writes
every configuration's family file (:func:`geometry.family_file.write_families`) as
``DIR/<fixture>_<configuration>.json``: speed work must leave them byte-identical (``cmp`` them
against files written before the change). ``--only NAME`` (repeatable) runs only the fixtures
whose name starts with NAME.

Run from the repository root:
``python tools/bench_seeding.py [--repeat 3] [--pictures /tmp] [--families DIR] [--only mbb]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from cam.fitting import alignment_eq5  # noqa: E402
from cam.seeding import CONFIGURATIONS, plot_seed, seed_layer  # noqa: E402
from geometry.family_file import write_families  # noqa: E402
from geometry.field import OrientationField, load_field  # noqa: E402
from geometry.parts import load_part  # noqa: E402
from geometry.slicing import slice_part  # noqa: E402

TARGETS = {"mbb", "plate_hole", "l_bracket"}
#: Most CPU seconds for seeding one configuration of one layer (issue 4).
SECONDS_MAX = 1.0
#: Most pieces per configuration on MBB layer 0 (117 / 122 before two-round packing, 79 / 111 before
#: the void fill, which may add at most 15 %).
PIECES_MAX = {("mbb", "branches"): 90, ("mbb", "loops"): 125}


def fixtures(only=None):
    """(name, slice polygon, field or None): MBB layer 0 as the pipeline slices it (its TOO
    outline), the plate with a hole (STEP + Kirsch field) at mid height, the plate and the L bracket
    (STEP) on their contour fields at mid height, then the middle slice of each other fixture. ``only``: name prefixes to load (default all)."""
    from cam.pipeline import load_inputs, run_slicing
    from geometry.slicing import SliceOptions

    def wanted(name):
        return not only or any(name.startswith(o) for o in only)

    out = []
    if wanted("mbb"):
        inp = load_inputs(str(REPO / "fixtures" / "mbb" / "too.npz"))
        layer = run_slicing(inp, SliceOptions()).layers[0].layer
        out.append(("mbb", layer.polygon, inp.field.for_z(layer.z)))
    if wanted("plate_hole kirsch"):
        inp = load_inputs(str(REPO / "fixtures" / "parts" / "plate_hole.step"),
                          str(REPO / "fixtures" / "plate_hole" / "kirsch.csv"))
        layers = run_slicing(inp, SliceOptions()).layers
        layer = layers[len(layers) // 2].layer
        out.append(("plate_hole kirsch", layer.polygon, inp.field.for_z(layer.z)))
    for name in ("plate_hole contour", "l_bracket contour"):  # contour-parallel fields (closed streamlines)
        if not wanted(name):
            continue
        sliced = run_slicing(load_inputs(str(REPO / "fixtures" / "parts" / f"{name.split()[0]}.step"), "contour"),
                             SliceOptions())
        layer = sliced.layers[len(sliced.layers) // 2].layer
        out.append((name, layer.polygon, sliced.inputs.field.for_z(layer.z)))
    for name in ("cantilever",):
        if not wanted(name):
            continue
        part = load_part(REPO / "fixtures" / name / "too.npz")
        t = part.too
        out.append((name, part.outline, OrientationField.from_grid(t.x, t.y, t.theta, density=t.density)))
    for name in ("plate_hole", "l_bracket", "mbb_beam"):
        if not wanted(name):
            continue
        layers = slice_part(load_part(REPO / "fixtures" / "parts" / f"{name}.stl"))
        fld = load_field(REPO / "fixtures" / "plate_hole" / "field.npz") if name == "plate_hole" else None
        out.append((name, layers[len(layers) // 2].polygon, fld))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pictures", type=Path, default=None)
    ap.add_argument("--families", type=Path, default=None, help="write family files here")
    ap.add_argument("--only", action="append", default=None, help="fixture name prefix (repeatable)")
    args = ap.parse_args(argv)
    print("| fixture | configuration | alone s | both s | both with quality s | covered | overlap | outside "
          "| families | knots | pieces | f |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    ok = fast_enough = True
    slowest = 0.0
    for name, poly, fld in fixtures(args.only):
        if args.only and not any(name.startswith(o) for o in args.only):
            continue
        alone = {config: [] for config in CONFIGURATIONS}
        both, slow = [], []
        for _ in range(args.repeat):
            for config in CONFIGURATIONS:
                alone[config].append(_cpu(seed_layer, poly, fld, quality=False, configurations=[config])[0])
            both.append(_cpu(seed_layer, poly, fld, quality=False)[0])
            seconds, res = _cpu(seed_layer, poly, fld)
            slow.append(seconds)
        for config in CONFIGURATIONS:
            q = res.quality[config]
            f = f"{alignment_eq5(res.configurations[config], fld):.4f}" if fld is not None else "-"
            t_alone = statistics.median(alone[config])
            slowest = max(slowest, t_alone)
            print(f"| {name} | {config} | {t_alone:.2f} | {statistics.median(both):.2f} | "
                  f"{statistics.median(slow):.2f} | "
                  f"{100 * q['covered']:.1f} % | {100 * q['overlap']:.2f} % | {100 * q['outside']:.2f} % | "
                  f"{q['families']} | {q['knots']} | {q['pieces']} | {f} |")
            if name in TARGETS:
                ok &= q["covered"] >= 0.90 and q["overlap"] <= 0.05 and q["outside"] <= 0.03
            ok &= q["pieces"] <= PIECES_MAX.get((name, config), q["pieces"])
            fast_enough &= t_alone < SECONDS_MAX
            if args.families is not None:
                args.families.mkdir(parents=True, exist_ok=True)
                write_families(args.families / f"{name.replace(' ', '_')}_{config}.json",
                               res.configurations[config])
            if args.pictures is not None:
                args.pictures.mkdir(parents=True, exist_ok=True)
                tag = name.replace(" ", "_")
                plot_seed(args.pictures / f"seed_{tag}_{config}.png", res.polygon, res, config, field=fld)
    print("targets met" if ok else "TARGETS MISSED (coverage 90 % / overlap 5 % / outside 3 % on the fixtures, "
          "pieces on MBB layer 0)")
    print(f"speed target met: slowest configuration alone {slowest:.2f} s < {SECONDS_MAX:g} s" if fast_enough else
          f"SPEED TARGET MISSED: slowest configuration alone {slowest:.2f} s >= {SECONDS_MAX:g} s")
    return 0 if ok and fast_enough else 1


def _cpu(fn, *args, **kwargs):
    """(CPU seconds of this process, result) of ``fn(*args, **kwargs)``."""
    t0 = time.process_time()
    out = fn(*args, **kwargs)
    return time.process_time() - t0, out


if __name__ == "__main__":
    raise SystemExit(main())
