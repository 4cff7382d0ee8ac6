"""Analytic stress and orientation fields for the plate-with-hole fixture.

Kirsch's solution for an infinite plate with a circular hole of radius ``a``
under uniaxial tension ``sigma`` along X, centred on the hole of
``fixtures/parts/plate_hole`` (radius 8 mm at (50, 20) mm, sigma = 1 MPa).

Writes ``fixtures/plate_hole/``:

- ``kirsch.csv``: columns ``x,y,sxx,syy,sxy`` (mm, mm, MPa, MPa, MPa) on a 2 mm
  grid over the plate [0, 100] x [0, 40] mm, points with r >= a only (points on
  the rim, such as the stress-concentration point (50, 28), are kept).
- ``field.npz``: ``x`` (nx,), ``y`` (ny,) mm on a 1 mm grid, ``theta`` (ny, nx)
  radians in [-pi/2, pi/2) = direction of the major principal stress, the one of
  largest magnitude (``geometry.field.principal_direction``, the rule the CSV
  loader applies to ``kirsch.csv``, so both files give the same field), ``density`` (ny, nx) = 0 inside the hole, 1 in material.
  Inside the hole theta holds the rim's value along the same polar angle, so
  bilinear interpolation near the rim sees a continuous field and no NaN.

Run ``python tools/make_fields.py`` from the repository root (``--out DIR``).
Output is byte-identical across runs (the .npz zip entries carry a fixed date).
"""

from __future__ import annotations

import argparse
import io
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from geometry.field import principal_direction

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "fixtures" / "plate_hole"

# np.savez stamps each zip entry with the wall-clock time; a fixed date keeps
# field.npz byte-identical between runs.
_ZIP_DATE = (2000, 1, 1, 0, 0, 0)


@dataclass(frozen=True)
class KirschPlate:
    """Plate region, hole and load of the Kirsch fixture (mm, MPa)."""

    length: float = 100.0
    width: float = 40.0
    centre: tuple[float, float] = (50.0, 20.0)
    radius: float = 8.0
    sigma: float = 1.0


def kirsch_stress(x: np.ndarray, y: np.ndarray, plate: KirschPlate = KirschPlate()):
    """Kirsch stresses (sxx, syy, sxy) in MPa at points x, y (mm), any equal shapes.

    Infinite plate, hole of radius ``plate.radius`` at ``plate.centre``, remote
    uniaxial tension ``plate.sigma`` along X. Valid for r >= radius; inside the
    hole the formula is evaluated anyway (and is singular at the centre), so
    callers mask it.
    """
    dx = np.asarray(x, dtype=float) - plate.centre[0]
    dy = np.asarray(y, dtype=float) - plate.centre[1]
    r = np.hypot(dx, dy)
    t = np.arctan2(dy, dx)
    q2 = (plate.radius / r) ** 2
    q4 = q2 * q2
    c2, s2 = np.cos(2 * t), np.sin(2 * t)
    h = plate.sigma / 2
    srr = h * (1 - q2) + h * (1 - 4 * q2 + 3 * q4) * c2
    stt = h * (1 + q2) - h * (1 + 3 * q4) * c2
    srt = -h * (1 + 2 * q2 - 3 * q4) * s2
    # Polar -> Cartesian via the doubled polar angle: avoids cos^2/sin^2 round-off.
    mean, dev = (srr + stt) / 2, (srr - stt) / 2
    sxx = mean + dev * c2 - srt * s2
    syy = mean - dev * c2 + srt * s2
    sxy = dev * s2 + srt * c2
    return sxx, syy, sxy


def kirsch_samples(plate: KirschPlate = KirschPlate(), spacing: float = 2.0) -> np.ndarray:
    """(N, 5) rows x, y, sxx, syy, sxy on a grid of ``spacing`` mm, r >= radius only."""
    xs = np.linspace(0.0, plate.length, int(round(plate.length / spacing)) + 1)
    ys = np.linspace(0.0, plate.width, int(round(plate.width / spacing)) + 1)
    gx, gy = np.meshgrid(xs, ys)  # rows by y, then x: stable ordering
    gx, gy = gx.ravel(), gy.ravel()
    keep = np.hypot(gx - plate.centre[0], gy - plate.centre[1]) >= plate.radius
    gx, gy = gx[keep], gy[keep]
    return np.column_stack([gx, gy, *kirsch_stress(gx, gy, plate)])


def kirsch_grid(plate: KirschPlate = KirschPlate(), spacing: float = 1.0) -> dict[str, np.ndarray]:
    """Orientation-field grid: x (nx,), y (ny,) mm; theta, density (ny, nx).

    In the hole the stress is taken at the rim point on the same ray, so theta
    there continues the rim's direction; ``density`` marks the hole with 0.
    """
    x = np.linspace(0.0, plate.length, int(round(plate.length / spacing)) + 1)
    y = np.linspace(0.0, plate.width, int(round(plate.width / spacing)) + 1)
    gx, gy = np.meshgrid(x, y)
    dx, dy = gx - plate.centre[0], gy - plate.centre[1]
    r = np.hypot(dx, dy)
    inside = r < plate.radius
    # Project hole points onto the rim; the centre itself goes to angle 0.
    scale = np.where(inside, plate.radius / np.where(r > 0, r, 1.0), 1.0)
    px = plate.centre[0] + np.where(r > 0, dx * scale, plate.radius)
    py = plate.centre[1] + dy * scale
    theta = principal_direction(*kirsch_stress(px, py, plate))
    density = np.where(inside, 0.0, 1.0)
    return {"x": x, "y": y, "theta": theta, "density": density}


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Uncompressed .npz readable by ``np.load``, with fixed zip entry dates."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in arrays:  # insertion order: x, y, theta, density
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


def write_csv(path: Path, rows: np.ndarray) -> None:
    """Plain CSV with header ``x,y,sxx,syy,sxy``; 12 significant digits."""
    lines = ["x,y,sxx,syy,sxy"]
    lines += [",".join(f"{v:.12g}" for v in row) for row in rows.tolist()]
    path.write_text("\n".join(lines) + "\n")


def build_all(out: Path = DEFAULT_OUT, plate: KirschPlate = KirschPlate()) -> None:
    """Write kirsch.csv and field.npz into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "kirsch.csv", kirsch_samples(plate))
    write_npz(out / "field.npz", kirsch_grid(plate))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default fixtures/plate_hole)")
    build_all(parser.parse_args(argv).out)


if __name__ == "__main__":
    main()
