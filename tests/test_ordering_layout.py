"""The ordering stage's layout (issue 22): its modules import one way, and never the CLI or the pipeline."""

from __future__ import annotations

import ast

from tests.conftest import ROOT

#: cam/ordering's modules in import order: each may import only those before it.
ORDER = ("options", "reports", "sampling", "connectors", "graph", "walk", "realiser", "audit", "layers", "strategies")


def _imported(path) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.append(node.module)
        elif isinstance(node, ast.Import):
            out.extend(a.name for a in node.names)
    return out


def test_ordering_modules_import_only_earlier_ones():
    pkg = ROOT / "cam" / "ordering"
    assert sorted(p.stem for p in pkg.glob("*.py") if p.stem != "__init__") == sorted(ORDER)
    for i, name in enumerate(ORDER):
        for mod in _imported(pkg / f"{name}.py"):
            assert not mod.startswith(("cam.cli", "cam.pipeline")), (name, mod)
            assert mod != "cam.ordering", (name, "imports the package's face")
            if mod.startswith("cam.ordering."):
                assert ORDER.index(mod.split(".")[2]) < i, (name, mod)
