"""Make the hand-drawn spline families of the MBB fixture (like the paper's Fig. 11), for fitting tests.

    python tools/make_mbb_families.py [--preview out.png]

Writes ``fixtures/mbb/families.json`` (a ``geometry.family_file`` family file) for the TOO result
``fixtures/mbb/too.npz`` (120 × 40 mm half beam, symmetry plane at x = 0, support at the bottom right).
Six open families follow the truss members, with knots chosen by hand from the density picture
(``fixtures/mbb/too.png``) and tangents along the chords of neighbouring knots:

- ``top``: the top chord and the arc down to the support; root on the inner edge, 7 roads outward.
- ``bottom``: the bottom chord, 4 roads below a root at y = 4 mm.
- ``band``: the second layer of the bottom chord that rises into the right lower diagonal; it shares its
  first two knots (and so the whole first segment) with ``bottom`` and lays its 4 roads above it, the
  paper's shared control points where members converge (Fig. 5).
- ``left``: the steep left diagonal; ``lower``: the lower-left diagonal turning up the central post;
  ``upper``: the upper-left diagonal turning down the lower post.

Boundary conditions as in the paper: tangents on the symmetry plane (x = 0) are fixed along X; the
bottom chord's end at the support is fixed along X for a clean edge. Those knots are also fixed in
place. Units: mm and radians.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from geometry.bezier import Spline
from geometry.families import Family, FamilySet, KnotLink
from geometry.family_file import write_families

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "fixtures" / "mbb" / "families.json"
SPACING = 0.9  # road width and spacing, mm (the process default)

#: id -> (knots (mm), offsets, knot indices with a tangent fixed along +x). Those knots lie on the
#: symmetry plane or the support edge and are fixed in place too: a mean-alignment objective would
#: otherwise slide them inward to drop the hard-to-align ends of the roads.
MEMBERS: dict[str, tuple[list[tuple[float, float]], tuple[int, ...], tuple[int, ...]]] = {
    "top": ([(0.0, 34.3), (38.0, 32.6), (70.0, 27.6), (97.0, 19.0), (112.0, 5.0)], tuple(range(0, 7)), (0,)),
    "bottom": ([(0.0, 4.0), (45.0, 4.0), (119.0, 4.0)], (-4, -3, -2, -1), (0, 2)),
    "band": ([(0.0, 4.0), (45.0, 4.0), (70.0, 6.6), (88.0, 14.6)], (1, 2, 3, 4), (0,)),
    "left": ([(5.0, 31.0), (11.0, 21.5), (16.5, 10.0)], (-1, 0, 1), ()),
    "lower": ([(21.0, 9.5), (38.0, 14.5), (51.0, 19.5), (54.5, 29.5)], (-2, -1, 0, 1, 2), ()),
    "upper": ([(14.0, 30.5), (32.0, 27.0), (50.0, 22.5), (59.0, 14.0), (61.0, 8.5)], (-1, 0, 1), ()),
}

#: Shared knots: (family, knot) pairs that are one control point.
LINKS = [(("bottom", 0), ("band", 0)), (("bottom", 1), ("band", 1))]


def chord_tangents(knots: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tangent angles along the chord of the neighbouring knots, handles a third of each chord (mm)."""
    prev = np.vstack([knots[:1], knots[:-1]])
    nxt = np.vstack([knots[1:], knots[-1:]])
    d = nxt - prev
    angles = np.arctan2(d[:, 1], d[:, 0])
    chord = np.linalg.norm(np.diff(knots, axis=0), axis=1)
    d_plus = np.r_[chord / 3.0, chord[-1] / 3.0]
    d_minus = np.r_[chord[0] / 3.0, chord / 3.0]
    return angles, d_plus, d_minus


def mbb_families() -> FamilySet:
    fams = []
    for fid, (knots, offsets, fixed) in MEMBERS.items():
        k = np.asarray(knots, dtype=float)
        ang, dp, dm = chord_tangents(k)
        ang[list(fixed)] = 0.0
        root = Spline(k, ang, dp, dm, fixed_tangent=list(fixed), fixed_knot=list(fixed))
        fams.append(Family(root, SPACING, offsets, id=fid, tags={"member": fid}))
    links = [KnotLink(a, b) for a, b in LINKS]
    fs = FamilySet(fams, links, tags={"part": "mbb", "source": "tools/make_mbb_families.py", "z": 1.0})
    # The band's shared handle takes the bottom chord's value.
    return fs.synchronize()


def preview(fs: FamilySet, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = np.load(ROOT / "fixtures" / "mbb" / "too.npz")
    fig, ax = plt.subplots(figsize=(15, 5.5))
    ax.imshow(data["density"], origin="lower", extent=(0, 120, 0, 40), cmap="Greys", vmin=0, vmax=2)
    colors = plt.cm.tab10(np.arange(len(fs.families)))
    for c, fam in zip(colors, fs.families):
        for k in fam.offsets:
            p, _ = fam.offset(k).sample(24)
            ax.plot(p[:, 0], p[:, 1], color=c, lw=0.8)
        ax.plot(*fam.root.knots.T, "o", color=c, ms=3)
    ax.set_aspect("equal")
    fig.savefig(path, dpi=110, bbox_inches="tight")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", default=str(OUT), help="family JSON (default fixtures/mbb/families.json)")
    ap.add_argument("--preview", help="also draw the families over the TOO density (.png)")
    args = ap.parse_args(argv)
    fs = mbb_families()
    write_families(args.output, fs)
    print(f"wrote {args.output}: {len(fs.families)} families, {sum(f.root.n_knots for f in fs.families)} knots")
    if args.preview:
        preview(fs, Path(args.preview))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
