"""Solver configs: unknown keys, bad types and bad values are one-line errors naming the key path
(that `configs/solver.yaml` equals the defaults is checked with every YAML in `tests/test_configs.py`)."""

from __future__ import annotations

import math
import re

import pytest

from solvers.config import (BACKENDS, DaqpSettings, OsqpSettings, RefinerConfig, SmootherConfig, SolverConfig,
                            SolverConfigError)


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
    ({"base_smoothing": 0.5}, "smoother.base_smoothing"),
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


@pytest.mark.parametrize("data, path", [
    ({"smoother": {"w_acc": math.inf}}, "solver.smoother.w_acc"),
    ({"smoother": {"osqp": {"rho": math.nan}}}, "solver.smoother.osqp.rho"),
    ({"refiner": {"accel_min_mps2": -math.inf}}, "solver.refiner.accel_min_mps2"),
    ({"smoother": {"osqp": {"max_iter": 4000.0}}}, "solver.smoother.osqp.max_iter"),
    ({"smoother": {"osqp": {"eps_abs": "1e-2"}}}, "solver.smoother.osqp.eps_abs"),   # YAML reads 1e-2 as a string
    ({"smoother": {"w_ref": True}}, "solver.smoother.w_ref"),
    ({"refiner": {"warm_start": 1}}, "solver.refiner.warm_start"),
    ({"refiner": 3}, "solver.refiner"),
])
def test_non_finite_and_wrongly_typed_values_are_named(data, path):
    with pytest.raises(SolverConfigError, match=rf"^{path.replace('.', '[.]')}: ") as err:
        SolverConfig.from_dict(data)
    assert "\n" not in str(err.value)


def test_errors_are_value_errors_on_one_line_and_all_named():
    with pytest.raises(ValueError) as err:
        SolverConfig.from_dict({"smoother": {"w_acc": -1.0, "osqp": {"polish": True}}, "refiner": {"tol": 0}})
    message = str(err.value)
    assert isinstance(err.value, SolverConfigError) and "\n" not in message
    assert message.startswith("solver.smoother.w_acc: Input should be greater than 0 (got -1.0); ")
    assert "solver.smoother.osqp: unknown key 'polish' (allowed: eps_abs, " in message
    assert "solver.refiner.tol: Input should be greater than 0 (got 0)" in message
    with pytest.raises(SolverConfigError, match=r"^SmootherConfig\.osqp\.rho: Input should be greater than 0"):
        SmootherConfig(osqp={"rho": -1.0})
    with pytest.raises(SolverConfigError, match="^smoother: expected a mapping, got list$"):
        SmootherConfig.from_dict([1.0])


def test_from_yaml_names_the_file_and_the_key_path(tmp_path):
    bad = tmp_path / "solver.yaml"
    bad.write_text("smoother:\n  osqp:\n    max_iter: -5\n")
    where = re.escape(str(bad))
    with pytest.raises(SolverConfigError, match=rf"^{where}: solver\.smoother\.osqp\.max_iter: Input should be greater"):
        SolverConfig.from_yaml(bad)
    bad.write_text("smoother: [unclosed\n")
    with pytest.raises(SolverConfigError, match=rf"^{where}: cannot read \(") as err:
        SolverConfig.from_yaml(bad)
    assert "\n" not in str(err.value)
    with pytest.raises(SolverConfigError, match="missing.yaml: cannot read"):
        SolverConfig.from_yaml(tmp_path / "missing.yaml")
    empty = tmp_path / "empty.yaml"
    empty.write_text("# nothing set\n")
    assert SolverConfig.from_yaml(empty) == SolverConfig()


def test_configs_are_frozen_and_compare_by_value():
    cfg = SmootherConfig(backend="daqp")
    with pytest.raises(ValueError, match="frozen"):
        cfg.backend = "osqp"
    assert cfg == SmootherConfig.from_dict({"backend": "daqp"}) != SmootherConfig()
    assert hash(cfg) == hash(SmootherConfig(backend="daqp"))
    assert SmootherConfig().steps == 40 and RefinerConfig().steps == 40
    assert set(BACKENDS) >= {"osqp", "daqp", "clarabel", "qpsolvers:osqp"}
