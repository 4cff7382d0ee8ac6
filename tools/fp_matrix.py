"""Run the test suite under other floating-point paths of this machine, as a CI machine of another CPU would.

CI runs on whatever CPU the next machine has, so a test that compares a computed result to one machine's
bits fails there. This re-runs pytest with OpenBLAS forced onto other kernels (``OPENBLAS_CORETYPE``),
with one and two BLAS threads, and with numpy's own SIMD loops cut down (``NPY_DISABLE_CPU_FEATURES``),
then prints one line per variant::

    python tools/fp_matrix.py                 # the default variants, the whole suite
    python tools/fp_matrix.py -k fitting      # extra arguments go to pytest
    python tools/fp_matrix.py --list          # the variants and their environment

A kernel the CPU lacks (SkylakeX without AVX-512) makes OpenBLAS fall back or crash, so the default
list holds kernels any x86-64 with AVX2 runs. Not part of the test run: each variant is a whole suite.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: name -> environment overrides. Each changes which machine code computes the same expression.
VARIANTS: dict[str, dict[str, str]] = {
    "default": {},
    "blas-1-thread": {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"},
    "zen-2-threads": {"OPENBLAS_CORETYPE": "Zen", "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"},
    "sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge", "OPENBLAS_NUM_THREADS": "1"},
    "nehalem": {"OPENBLAS_CORETYPE": "Nehalem", "OPENBLAS_NUM_THREADS": "2"},
    "numpy-no-avx2": {"NPY_DISABLE_CPU_FEATURES": "X86_V3"},
}


def run(name: str, extra: list[str]) -> tuple[str, float, str]:
    env = dict(os.environ)
    for key in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"):
        env.pop(key, None)  # the variant decides, not what the shell had
    env.update(VARIANTS[name])
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *extra],
                          cwd=ROOT, env=env, capture_output=True, text=True)
    lines = proc.stdout.strip().splitlines()
    summary = lines[-1] if lines else proc.stderr.strip()[-200:]
    failed = [ln for ln in lines if ln.startswith(("FAILED", "ERROR"))]
    kernel = next((ln for ln in lines if ln.startswith("blas:")), "blas: ?")
    detail = "\n".join(["    " + kernel] + ["    " + f for f in failed])
    return summary, time.perf_counter() - t0, detail


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated names (default: all)")
    ap.add_argument("--list", action="store_true", help="print the variants and exit")
    args, extra = ap.parse_known_args(argv)
    if args.list:
        for name, env in VARIANTS.items():
            print(f"{name:16s} {' '.join(f'{k}={v}' for k, v in env.items()) or '(as the shell has it)'}")
        return 0
    bad = 0
    for name in args.variants.split(","):
        summary, seconds, detail = run(name, extra)
        ok = re.search(r"\bfailed\b|\berror", summary) is None and "passed" in summary
        bad += not ok
        print(f"{name:16s} {seconds:6.0f} s  {summary}\n{detail}", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
