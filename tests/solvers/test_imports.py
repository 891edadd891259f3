"""Importing `solvers` or `hybridplan` does not pay for CasADi (nor qpsolvers' solver scan)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys\nprint(' '.join(sys.modules))"], cwd=REPO,
                         capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def test_importing_solvers_and_hybridplan_leaves_casadi_out():
    loaded = _modules_after("import solvers, hybridplan\nfrom solvers import KinematicSmoother\nKinematicSmoother()")
    assert "solvers.smoother" in loaded and "hybridplan.planner" in loaded
    assert "casadi" not in loaded
    assert "qpsolvers" not in loaded


def test_the_refiner_brings_casadi_in():
    assert "casadi" in _modules_after("from solvers import BicycleRefiner\nBicycleRefiner()")
