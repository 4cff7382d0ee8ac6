"""Benchmark: evaluation + curvature of 10,000 cubic segments × 32 samples (target < 50 ms, one core).

Run: ``python tools/bench_bezier.py``. Prints the best-of-N wall time for
position, first/second derivative and signed curvature (eq. 3) of every sample,
starting from the knot/tangent form (so the control-point build is included).
Pin to one core with e.g. ``OMP_NUM_THREADS=1 taskset -c 0``; the script sets
the BLAS thread variables itself before importing numpy.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

# Runnable from a checkout without `pip install -e .`.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from geometry.bezier import Spline, curvature_from_derivatives, eval_segments  # noqa: E402

N_SEGMENTS = 10_000
N_SAMPLES = 32
TARGET_MS = 50.0


def make_spline(n_segments: int = N_SEGMENTS) -> Spline:
    """A deterministic wiggly open spline with ``n_segments`` segments (mm, radians)."""
    rng = np.random.default_rng(0)
    n = n_segments + 1
    x = np.arange(n) * 2.0
    y = np.sin(x * 0.3) * 3.0
    ang = np.arctan2(np.cos(x * 0.3) * 0.9, 1.0) + rng.normal(0, 0.05, n)
    d = rng.uniform(0.5, 0.8, size=(2, n))
    return Spline(np.stack([x, y], axis=1), ang, d[0], d[1])


def run_once(spline: Spline, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    cp = spline.control_points()
    pos = eval_segments(cp, t, 0)
    kappa = curvature_from_derivatives(eval_segments(cp, t, 1), eval_segments(cp, t, 2))
    return pos, kappa


def main(repeats: int = 20) -> float:
    spline = make_spline()
    t = np.linspace(0.0, 1.0, N_SAMPLES)
    run_once(spline, t)  # warm caches
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        pos, kappa = run_once(spline, t)
        best = min(best, time.perf_counter() - t0)
    ms = best * 1e3
    assert pos.shape == (N_SEGMENTS, N_SAMPLES, 2) and kappa.shape == (N_SEGMENTS, N_SAMPLES)
    verdict = "OK" if ms < TARGET_MS else "SLOW"
    print(f"bezier eval+curvature: {N_SEGMENTS} segments x {N_SAMPLES} samples: "
          f"{ms:.1f} ms (best of {repeats}; target < {TARGET_MS:.0f} ms) {verdict}")
    return ms


if __name__ == "__main__":
    main()
