"""Shared test helpers: fixture paths and a CLI runner."""

from __future__ import annotations

import json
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


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``fiberslice`` in a subprocess, as a user would."""
    return subprocess.run([sys.executable, "-m", "cam.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd or ROOT, timeout=300)
