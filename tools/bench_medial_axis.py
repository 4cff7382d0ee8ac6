"""Benchmark geometry.medial_axis on typical and adversarial slices; checks the time targets.

Usage: python tools/bench_medial_axis.py [--repeat N] [--resolution MM]

Cases: a synthetic 120x40 mm truss with 5 triangular holes (target < 0.3 s), the middle slice of
each checked-in fixture part (target < 0.3 s), a noisy circle with 5000 vertices (target < 1 s),
and a 400x300 mm plate with 48 holes (target < 2 s: time grows with the boundary length, not
with the vertex count). Times are the median CPU time of the process (time.process_time, so a
busy shared machine inflates them less than wall time), in seconds. Exit code 1 when a target
is missed.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Point, Polygon, box

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from geometry.medial_axis import medial_axis  # noqa: E402


def truss() -> Polygon:
    holes = [Polygon([(x + 6, 6), (x + 34, 6), (x + 20, 34)]) for x in (0, 40, 80)]
    holes += [Polygon([(x + 26, 34), (x + 54, 34), (x + 40, 6)]) for x in (0, 40)]
    return box(0, 0, 120, 40).difference(shapely.union_all(holes))


def noisy_circle(n: int = 5000, radius: float = 30.0, noise: float = 0.3) -> Polygon:
    rng = np.random.default_rng(0)
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rho = radius + rng.normal(0.0, noise, n)
    return Polygon(np.column_stack([rho * np.cos(a), rho * np.sin(a)]))


def big_plate() -> Polygon:
    holes = [Point(x, y).buffer(8) for x in np.arange(25, 400, 50) for y in np.arange(25, 300, 50)]
    return box(0, 0, 400, 300).difference(shapely.union_all(holes))


def fixture_slices() -> dict[str, object]:
    out = {}
    try:
        from geometry.parts import load_part
        from geometry.slicing import slice_part
    except ImportError:  # the slicer is another stage; bench what exists
        return out
    for path in ["fixtures/mbb/too.npz", "fixtures/cantilever/too.npz", "fixtures/parts/plate_hole.stl",
                 "fixtures/parts/l_bracket.stl", "fixtures/parts/mbb_beam.stl"]:
        if (ROOT / path).exists():
            layers = slice_part(load_part(ROOT / path))
            out[path] = layers[len(layers) // 2].polygon
    return out


def time_case(poly, repeat: int, resolution: float) -> tuple[float, float, object]:
    medial_axis(poly, resolution=resolution)  # warm caches (imports, GEOS)
    cpu, wall = [], []
    for _ in range(repeat):
        t0, w0 = time.process_time(), time.perf_counter()
        ma = medial_axis(poly, resolution=resolution)
        cpu.append(time.process_time() - t0)
        wall.append(time.perf_counter() - w0)
    return statistics.median(cpu), statistics.median(wall), ma


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--resolution", type=float, default=0.5, help="boundary sample spacing, mm")
    args = ap.parse_args(argv)

    cases = [("truss 120x40, 5 holes", truss(), 0.3)]
    cases += [(f"fixture {k}", v, 0.3) for k, v in fixture_slices().items()]
    cases += [("noisy circle, 5000 vertices", noisy_circle(), 1.0), ("plate 400x300, 48 holes", big_plate(), 2.0)]

    failed = 0
    print(f"{'case':44s} {'verts':>6s} {'cpu s':>7s} {'wall s':>7s} {'target':>6s} "
          f"{'branches':>8s} {'junct':>5s} {'ends':>4s} {'cycles':>6s}")
    for name, poly, target in cases:
        cpu, wall, ma = time_case(poly, args.repeat, args.resolution)
        ok = cpu < target
        failed += not ok
        verts = len(shapely.get_coordinates(poly))
        print(f"{name:44s} {verts:6d} {cpu:7.3f} {wall:7.3f} {target:6.2f} {len(ma.branches):8d} "
              f"{len(ma.junctions()):5d} {len(ma.ends()):4d} {len(ma.cycles):6d}  {'ok' if ok else 'SLOW'}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
