"""Solver configs: the YAML equals the defaults; unknown keys and bad values are named."""

from __future__ import annotations

from pathlib import Path

import pytest

from solvers.config import DaqpSettings, OsqpSettings, RefinerConfig, SmootherConfig, SolverConfig, SolverConfigError

YAML = Path(__file__).resolve().parents[2] / "configs" / "solver.yaml"


def test_yaml_matches_the_dataclass_defaults():
    assert SolverConfig.from_yaml(YAML) == SolverConfig()


def test_unknown_keys_are_named():
    with pytest.raises(SolverConfigError, match="smoother: unknown key 'w_acceleration'"):
        SmootherConfig.from_dict({"w_acceleration": 1.0})
    with pytest.raises(SolverConfigError, match="solver.smoother.osqp: unknown key 'polish'"):
        SolverConfig.from_dict({"smoother": {"osqp": {"polish": True}}})


@pytest.mark.parametrize("data, field", [
    ({"w_acc": 0.0}, "smoother.w_acc"),
    ({"w_ref": -1.0}, "smoother.w_ref"),
    ({"corridor_lat_m": -0.5}, "smoother.corridor_lat_m"),
    ({"comfort_margin": 1.2}, "smoother.comfort_margin"),
    ({"backend": "gurobi"}, "smoother.backend"),
    ({"horizon_s": 4.05}, "smoother.horizon_s"),
    ({"osqp": {"eps_abs": 0}}, "smoother.osqp.eps_abs"),
    ({"osqp": {"polishing": "yes"}}, "smoother.osqp.polishing"),
    ({"max_passes": 1.5}, "smoother.max_passes"),
    ({"tighten": 1.0}, "smoother.tighten"),
    ({"comfort_weight": 0.0}, "smoother.comfort_weight"),
    ({"max_slip": -0.1}, "smoother.max_slip"),
    ({"daqp": {"iter_limit": 0}}, "smoother.daqp.iter_limit"),
])
def test_bad_smoother_values_name_the_field(data, field):
    with pytest.raises(SolverConfigError, match=field.replace(".", r"\.")):
        SmootherConfig.from_dict(data)


def test_bad_refiner_values_name_the_field():
    with pytest.raises(SolverConfigError, match=r"refiner\.accel_min_mps2"):
        RefinerConfig.from_dict({"accel_min_mps2": 1.0})
    with pytest.raises(SolverConfigError, match=r"refiner\.w_steer_rate"):
        RefinerConfig.from_dict({"w_steer_rate": 0})
    with pytest.raises(SolverConfigError, match=r"RefinerConfig\.steps"):
        RefinerConfig(steps=0)


def test_from_dict_builds_nested_settings():
    cfg = SolverConfig.from_dict({"smoother": {"w_acc": 2, "osqp": {"max_iter": 100}}, "refiner": {"steps": 20}})
    assert cfg.smoother.w_acc == 2.0 and isinstance(cfg.smoother.w_acc, float)
    assert cfg.smoother.osqp == OsqpSettings(max_iter=100)
    assert cfg.refiner.steps == 20
    assert cfg.smoother.osqp.as_kwargs()["verbose"] is False
    assert SmootherConfig.from_dict({"backend": "daqp", "daqp": {"primal_tol": 1e-8}}).daqp == DaqpSettings(primal_tol=1e-8)
