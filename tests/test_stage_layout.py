"""The layout of the packages split by issue 22 (the seeding, fitting, metrics, G-code and gap-fill stages, the
pipeline, and the geometry packages): their modules import one way, never the CLI or the pipeline (the pipeline's
own modules but each other; geometry never imports cam), and each package's ``__init__`` is its public face (small,
re-exporting only)."""

from __future__ import annotations

import ast

import pytest

from tests.conftest import ROOT
from tests.test_ordering_layout import _imported

#: Each package's modules in import order: each may import only those before it. A bare name is a package of
#: cam/, a dotted one names its parent package.
ORDERS = {
    "seeding": ("options", "roots", "offsets", "packer", "skeleton", "forks", "phase", "strokes", "loops", "fieldfill",
                "voidfill", "quality", "spans", "configurations", "layer", "files"),
    "fitting": ("options", "reports", "measures", "problem", "solvers", "files", "layers"),
    "metrics": ("paths", "align", "radii", "footprints", "counts", "stacking", "report"),
    "gcode": ("program", "polylines", "arcs", "roles", "bed", "writer", "build"),
    "gapfill": ("options", "voids", "skeleton", "pieces", "fill"),
    "geometry.field": ("angles", "grid", "orientation", "contour", "files"),
    "geometry.families": ("offsets", "family", "links", "sets"),
    "geometry.medial_axis": ("model", "chains", "pruning", "voronoi", "assembly", "build", "plot"),
    "pipeline": ("options", "model", "progress", "loading", "baselines", "fallback", "auto", "dedup", "splines", "finishing",
                 "run"),
}
#: No module of the stages grows past this many lines (issue 22; the largest, cam/seeding/roots.py, has ~530).
MAX_LINES = 600


def _package(stage: str) -> str:
    return stage if "." in stage else f"cam.{stage}"


@pytest.mark.parametrize("stage", sorted(ORDERS))
def test_stage_modules_import_only_earlier_ones(stage):
    order = ORDERS[stage]
    package = _package(stage)
    pkg = ROOT.joinpath(*package.split("."))
    assert sorted(p.stem for p in pkg.glob("*.py") if p.stem != "__init__") == sorted(order)
    for i, name in enumerate(order):
        path = pkg / f"{name}.py"
        assert len(path.read_text().splitlines()) <= MAX_LINES, name
        assert ast.get_docstring(ast.parse(path.read_text())), (name, "has no module docstring")
        for mod in _imported(path):
            assert not mod.startswith("cam.cli"), (name, mod)
            assert not mod.startswith("cam.pipeline") or mod.startswith(f"{package}."), (name, mod)
            if package.startswith("geometry."):
                assert mod != "cam" and not mod.startswith("cam."), (name, mod)
            assert mod != package, (name, "imports the package's face")
            if mod.startswith(f"{package}."):
                assert order.index(mod.split(".")[2]) < i, (name, mod)


@pytest.mark.parametrize("stage", sorted(ORDERS))
def test_stage_face_only_re_exports(stage):
    """A package's ``__init__.py`` defines nothing: a docstring, imports from its modules, ``__all__``."""
    import importlib

    package = _package(stage)
    tree = ast.parse(ROOT.joinpath(*package.split("."), "__init__.py").read_text())
    for node in tree.body[1:]:
        if isinstance(node, ast.ImportFrom):
            assert node.module == "__future__" or node.module.startswith(f"{package}."), node.module
        else:
            assert isinstance(node, ast.Assign) and ast.unparse(node.targets[0]) == "__all__", ast.unparse(node)[:60]
    face = importlib.import_module(package)
    assert all(hasattr(face, name) for name in face.__all__)
