"""Shared test helpers: fixture paths and a CLI runner."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "fixtures"
PARTS = FIXTURES / "parts"


@pytest.fixture(scope="session")
def analytic() -> dict:
    """Analytic section areas etc. written by tools/make_parts.py."""
    return json.loads((PARTS / "analytic.json").read_text())["parts"]


#: Packages whose versions decide the floating-point path of a run (named in the test header).
KEY_PACKAGES = ("numpy", "scipy", "nlopt", "shapely", "trimesh", "manifold3d", "networkx", "build123d",
                "cadquery-ocp-novtk", "scikit-image", "matplotlib", "hypothesis")


def pytest_sessionstart(session) -> None:
    """Print :func:`environment_lines` first, even under ``-q`` (which hides pytest's own header)."""
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        for line in environment_lines():
            reporter.write_line(line)


def environment_lines() -> list[str]:
    """The environment a failure happened in: package versions, the BLAS kernel and its threads, the
    CPU and numpy's SIMD level, and the variables that change them (OPENBLAS_CORETYPE etc.)."""
    from importlib import metadata

    versions = []
    for name in KEY_PACKAGES:
        try:
            versions.append(f"{name} {metadata.version(name)}")
        except metadata.PackageNotFoundError:
            versions.append(f"{name} missing")
    lines = ["packages: " + ", ".join(versions)]
    try:
        import numpy  # noqa: F401  threadpoolctl only sees the BLAS of libraries already loaded
        from threadpoolctl import threadpool_info

        lines += [f"blas: {i.get('internal_api')} {i.get('version')} kernel {i.get('architecture')}, "
                  f"{i.get('num_threads')} thread(s)" for i in threadpool_info() if i.get("user_api") == "blas"]
    except Exception as exc:  # the header must never stop the run
        lines.append(f"blas: unknown ({exc})")
    try:  # what np.show_runtime() reads; private, so guarded
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

        lines.append("numpy simd found: " + " ".join(f for f in __cpu_dispatch__ if __cpu_features__.get(f)))
    except Exception:
        pass
    cpu = next((ln.split(":", 1)[1].strip() for ln in _read_lines("/proc/cpuinfo") if ln.startswith("model name")),
               "unknown")
    lines.append(f"cpu: {cpu}")
    env = {k: v for k, v in sorted(os.environ.items())
           if k.startswith(("OPENBLAS_", "OMP_", "MKL_", "NPY_")) and k != "OPENBLAS_VERBOSE"}
    lines.append("env: " + (", ".join(f"{k}={v}" for k, v in env.items()) or "none of OPENBLAS_/OMP_/MKL_/NPY_"))
    return lines


def _read_lines(path: str) -> list[str]:
    try:
        return Path(path).read_text(errors="replace").splitlines()
    except OSError:
        return []


@pytest.fixture(scope="session")
def uniform_plate(tmp_path_factory):
    """A 24 × 12 × 0.9 mm plate with a 3 mm hole (STL) and a uniform field along x (CSV): (stl, csv)."""
    import numpy as np
    import trimesh
    from shapely.geometry import Point, Polygon

    d = tmp_path_factory.mktemp("plate")
    hole = list(Point(12, 6).buffer(3, 16).exterior.coords)[::-1]
    trimesh.creation.extrude_polygon(Polygon([(0, 0), (24, 0), (24, 12), (0, 12)], [hole]), 0.9).export(d / "plate.stl")
    x, y = np.meshgrid(np.arange(-2.0, 27.0, 2.0), np.arange(-2.0, 15.0, 2.0))
    (d / "field.csv").write_text("x,y,theta\n" + "".join(f"{a},{b},0\n" for a, b in zip(x.ravel(), y.ravel())))
    return d / "plate.stl", d / "field.csv"


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``fiberslice`` in a subprocess, as a user would."""
    return subprocess.run([sys.executable, "-m", "cam.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=300)
