"""An installed hybridplan plans with the configs and checkpoints inside its wheel; numba's kernel cache."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from setuptools import find_packages

ROOT = Path(__file__).resolve().parent.parent
BUILD_INPUTS = ("pyproject.toml", "README.md", "hybridplan", "solvers", "configs", "checkpoints")
PLAN_SCRIPT = """
import json, sys
import hybridplan
from hybridplan import HybridPlanner
from hybridplan.config import CHECKPOINT_DIR, CONFIG_DIR, IN_CHECKOUT
from hybridplan.data import load_commonroad
from hybridplan.scoring import proposals

result = HybridPlanner.from_config().plan(load_commonroad(sys.argv[1])[3])
stats = proposals._idm_unroll.stats
print(json.dumps({"package": hybridplan.__file__, "configs": str(CONFIG_DIR), "checkpoints": str(CHECKPOINT_DIR),
                  "in_checkout": IN_CHECKOUT, "fallbacks": result.fallbacks, "source": result.proposal_source,
                  "shape": list(result.trajectory_xyh.shape), "cache_hits": sum(stats.cache_hits.values()),
                  "cache_misses": sum(stats.cache_misses.values())}))
"""


def test_wheel_lists_every_package_of_the_tree():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    source = set(find_packages(ROOT, include=["hybridplan*", "solvers*"]))
    assert source <= set(config["packages"])
    assert config["package-dir"] == {"hybridplan._configs": "configs", "hybridplan._checkpoints": "checkpoints"}


def _pip(*args: str, cwd: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "pip", *args, "--no-deps", "--no-index", "--no-build-isolation",
                           "--quiet"], cwd=cwd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]


@pytest.mark.slow
def test_installed_wheel_plans_with_its_shipped_files(tmp_path, data_dir):
    src = tmp_path / "src"
    src.mkdir()
    for name in BUILD_INPUTS:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.csv", "*.log"))
        else:
            shutil.copy(path, src / name)
    _pip("wheel", str(src), "-w", str(tmp_path / "dist"), cwd=tmp_path)
    wheel = next((tmp_path / "dist").glob("hybridplan-*.whl"))
    _pip("install", "--target", str(tmp_path / "site"), str(wheel), cwd=tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    scenario = shutil.copy(data_dir / "USA_US101-10_1_T-1.xml", elsewhere / "scene.xml")
    env = {**os.environ, "PYTHONPATH": str(tmp_path / "site")}
    env.pop("NUMBA_CACHE_DIR", None)
    runs = []
    for _ in range(2):  # the second process loads the kernels the first compiled
        proc = subprocess.run([sys.executable, "-c", PLAN_SCRIPT, str(scenario)], cwd=elsewhere, env=env,
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
        runs.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    first, second = runs
    site = str(tmp_path / "site")
    assert first["package"].startswith(site) and first["configs"].startswith(site)
    assert first["checkpoints"].startswith(site) and not first["in_checkout"]
    assert first["source"] == "model" and first["shape"] == [8, 3]
    assert not any(f.startswith(("model_unavailable", "model_failed")) for f in first["fallbacks"])
    assert first["cache_misses"] > 0 and second["cache_misses"] == 0 and second["cache_hits"] > 0


def test_kernels_import_where_no_cache_folder_is_writable(tmp_path):
    """numba refuses to import a `cache=True` kernel when neither the source folder nor the user cache
    folder can be written; each package (`hybridplan`, and `solvers` imported alone) then points
    NUMBA_CACHE_DIR at a writable folder."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    for name in ("pyproject.toml", "hybridplan", "solvers", "configs"):
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, pkg / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(path, pkg / name)
    for folder in ("hybridplan", "hybridplan/scoring", "hybridplan/sim", "solvers"):
        (pkg / folder / "__pycache__").write_text("")   # a file: the folder cannot be made
    blocked = tmp_path / "blocked"
    blocked.write_text("")
    (tmp_path / "tmp").mkdir()
    env = {**os.environ, "HOME": str(blocked / "home"), "XDG_CACHE_HOME": str(blocked / "cache"),
           "TMPDIR": str(tmp_path / "tmp")}
    env.pop("NUMBA_CACHE_DIR", None)
    for script in ("import os, hybridplan.scoring.geometry, hybridplan.sim.tracker",
                   "import os, numpy as np, solvers; solvers.KinematicSmoother().smooth(np.zeros((8, 3)), "
                   "solvers.InitialState(0.0, 0.0))"):   # the smoother's kernels alone, without hybridplan
        proc = subprocess.run([sys.executable, "-c", script + "; print(os.environ['NUMBA_CACHE_DIR'])"], cwd=pkg,
                              env=env, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert proc.stdout.strip().startswith(str(tmp_path / "tmp" / "hybridplan-numba-"))
