"""BicycleRefiner: converges on real futures, keeps its limits, stays near the reference."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import BicycleRefiner, InitialState, RefinerConfig
from solvers.trajectory import dense_reference

from .helpers import circle, straight


@pytest.fixture(scope="module")
def refiner():
    return BicycleRefiner()


def check_limits(res, cfg: RefinerConfig, tol: float = 1e-6) -> None:
    assert np.all(res.accel_mps2 >= cfg.accel_min_mps2 - tol)
    assert np.all(res.accel_mps2 <= cfg.accel_max_mps2 + tol)
    assert np.all(np.abs(res.steer_rad) <= cfg.max_steer_rad + tol)
    assert np.all(np.abs(np.diff(res.accel_mps2)) <= cfg.max_jerk_mps3 * cfg.dt_s + tol)
    assert np.all(np.abs(np.diff(res.steer_rad)) <= cfg.max_steer_rate_radps * cfg.dt_s + tol)
    assert np.all(res.speed_mps >= -tol)


def test_straight_constant_speed_is_tracked_exactly(refiner):
    xyh = straight(10.0)
    res = refiner.refine(xyh, InitialState(10.0, 0.0))
    assert res.success and res.status == "Solve_Succeeded"
    np.testing.assert_allclose(res.xyh, xyh, atol=1e-5)
    np.testing.assert_allclose(res.speed_mps, 10.0, atol=1e-5)


def test_circle_needs_the_steering_angle_of_its_curvature(refiner):
    speed, yaw_rate = 8.0, 0.2
    res = refiner.refine(circle(speed, yaw_rate), InitialState(speed, 0.0))
    assert res.success
    steer = np.arctan(refiner.config.wheelbase_m * yaw_rate / speed)
    np.testing.assert_allclose(res.steer_rad[10:-5], steer, atol=5e-3)


def test_real_futures_converge_within_limits_and_near_the_reference(refiner, human_futures):
    cfg = refiner.config
    near = []
    for clean, ego in human_futures[::3]:
        res = refiner.refine(clean, ego)
        assert res.success, res.status
        assert res.iterations > 0 and np.isfinite(res.objective)
        check_limits(res, cfg)
        ref_xy, _ = dense_reference(clean, 5, ego, cfg.dt_s)
        near.append(np.max(np.hypot(*(res.dense_xyh[:, :2] - ref_xy).T)))
        np.testing.assert_allclose(res.dense_xyh[0], [0.0, 0.0, ego.heading_rad], atol=1e-8)
        assert res.speed_mps[0] == pytest.approx(ego.speed_mps, abs=1e-8)
    assert np.median(near) < 0.3
    assert np.max(near) < 1.5


def test_noisy_futures_keep_the_limits(refiner, noisy_futures):
    for _, noisy, ego in noisy_futures[::4]:
        res = refiner.refine(noisy, ego)
        assert res.success, res.status
        check_limits(res, refiner.config)


def test_limits_bind_when_the_reference_asks_too_much(refiner):
    # a sharp turn at walking speed needs more steering than max_steer_rad allows
    res = refiner.refine(circle(3.0, 0.9), InitialState(3.0, 0.0))
    assert res.success
    check_limits(res, refiner.config)
    assert np.max(np.abs(res.steer_rad)) == pytest.approx(refiner.config.max_steer_rad, abs=1e-4)


def test_bad_inputs_raise(refiner):
    with pytest.raises(ValueError, match="NaN"):
        refiner.refine(np.full((8, 3), np.nan), InitialState(1.0, 0.0))
