"""A small seeded slice of `scripts/fuzz.py` (the full run fuzzes 2,500 scenes; docs/planner.md)."""

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "fuzz.py"


@pytest.fixture(scope="module")
def fuzz():
    spec = importlib.util.spec_from_file_location("fuzz_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_fuzz_slice_finds_no_crash_nan_or_unflagged_implausible_plan(fuzz, data_dir):
    out = fuzz.run(n_scenes=60, seed=fuzz.SEED, seconds=1e9, data=data_dir, n_real=4)
    assert out["scenes"] == 60 and out["planned"] >= 30 and out["rejected_by_scene_types"] > 0
    assert out["crashes"] == 0 and out["nan_or_bad_shape"] == 0 and out["implausible_unflagged"] == 0, out["examples"]
    assert set(out["perturbations"]) >= {"shift_map", "reverse_lanes", "empty_map", "huge_speed"}


def test_the_fuzz_check_knows_an_implausible_plan(fuzz):
    import numpy as np

    from hybridplan.data import synthetic

    scene = synthetic.straight_road()
    t = np.arange(1, 9) * 0.5
    forward = np.column_stack([10 * t, np.zeros(8), np.zeros(8)])
    turned = np.column_stack([-3 * t, np.zeros(8), np.full(8, np.pi)])
    assert not fuzz.implausible(forward, scene) and fuzz.implausible(turned, scene)
