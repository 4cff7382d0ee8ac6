"""Extrude the TOO outlines of fixtures/<problem>/too.npz into solids: fixtures/<problem>/<problem>.step and .stl.

Run: python tools/make_too_parts.py   (after tools/too_solver.py; ~5 s, most of it importing build123d)

The solids are what `fiberslice export` writes for the TOO results: the density iso-contour at 0.5,
smoothed, holes kept, extruded to the result's thickness. They let the TOO geometry be sliced as
STEP/STL like any CAD part.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from geometry.parts import export_part, load_part

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ("mbb", "cantilever")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fixtures", type=Path, default=ROOT / "fixtures")
    args = ap.parse_args(argv)
    for name in PROBLEMS:
        part = load_part(args.fixtures / name / "too.npz")
        for suffix in (".step", ".stl"):
            out = export_part(part, args.fixtures / name / f"{name}{suffix}")
            print(f"wrote {out} ({out.stat().st_size} bytes), outline area {part.outline.area:.3f} mm²")


if __name__ == "__main__":
    main()
