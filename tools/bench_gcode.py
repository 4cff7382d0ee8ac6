"""Benchmark the G-code writer: 50 layers x 20 strands x 500 points, G1 and arc modes.

Run: python tools/bench_gcode.py   (prints input points, output lines and MB, seconds)
"""

import time

import numpy as np

from cam.gcode import LayerToolpath, build_gcode
from cam.process import process_from_dict
from cam.strands import Strand


def layers(n_layers: int = 50, n_strands: int = 20, n_points: int = 500) -> list[LayerToolpath]:
    out = []
    t = np.linspace(0.0, 1.0, n_points)
    for i in range(n_layers):
        strands = [Strand(np.c_[-40 + 80 * t, -40 + 4 * k + 2 * np.sin(6 * t + i)]) for k in range(n_strands)]
        out.append(LayerToolpath(i, 0.15 + 0.3 * i, 0.3, strands))
    return out


def main() -> None:
    toolpath = layers()
    n_in = sum(len(s.points) for layer in toolpath for s in layer.strands)
    for arcs in (False, True):
        process = process_from_dict({"machine": {"placement_offset": [110, 110, 0]}, "process": {"arcs": arcs}})
        t0 = time.perf_counter()
        prog = build_gcode(toolpath, process)
        dt = time.perf_counter() - t0
        print(f"arcs={arcs}: {n_in} input points -> {len(prog.text.splitlines())} lines, "
              f"{len(prog.text) / 1e6:.2f} MB in {dt:.2f} s")


if __name__ == "__main__":
    main()
