"""KinematicSmoother: fixed points, comfort on real noisy futures, hard constraints, back ends,
refusals and infeasible requests, warm starts."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from solvers import (ComfortBounds, InitialState, KinematicSmoother, QPStatus, SmootherConfig, comfort_metrics,
                     within_comfort)
from solvers.config import OsqpSettings
from solvers.trajectory import dense_reference

from .helpers import circle, straight

DT = 0.1


@pytest.fixture(scope="module")
def smoother():
    return KinematicSmoother()


@pytest.fixture(scope="module")
def noisy_results(smoother, noisy_futures):
    return [(clean, noisy, ego, smoother.smooth(noisy, ego)) for clean, noisy, ego in noisy_futures]


@pytest.mark.parametrize("n, dt_s", [(8, 0.5), (40, 0.1)])
def test_straight_constant_speed_is_a_fixed_point(smoother, n, dt_s):
    xyh = straight(12.0, n, dt_s)
    res = smoother.smooth(xyh, InitialState(12.0, 0.0))
    assert res.success and res.status is QPStatus.SOLVED and res.comfort_ok
    assert res.xyh.shape == (n, 3)
    np.testing.assert_allclose(res.xyh, xyh, atol=1e-6)
    np.testing.assert_allclose(res.dense_xyh[:, 0], 12.0 * np.arange(41) * DT, atol=1e-6)


def test_standing_still_keeps_the_reference_heading(smoother):
    xyh = np.zeros((8, 3))
    res = smoother.smooth(xyh, InitialState(0.0, 0.0))
    assert res.success
    np.testing.assert_allclose(res.dense_xyh, 0.0, atol=1e-6)


def test_heading_follows_the_velocity_when_moving(smoother):
    res = smoother.smooth(circle(10.0, 0.15), InitialState(10.0, 0.0))
    assert res.success and res.comfort_ok
    vel = res.velocity_mps
    np.testing.assert_allclose(res.dense_xyh[1:, 2], np.arctan2(vel[1:, 1], vel[1:, 0]), atol=2e-3)


def test_real_noisy_futures_come_out_comfortable(noisy_results):
    solved = [r for *_, r in noisy_results if r.success]
    assert len(solved) >= 0.6 * len(noisy_results), "most real trajectories must be solvable"
    bounds = ComfortBounds()
    for res in solved:
        m = comfort_metrics(res.dense_xyh[:, :2], res.dense_xyh[:, 2], DT)
        assert res.comfort_ok and m == pytest.approx(res.comfort)
        assert bounds.lon_accel_min_mps2 < m["lon_accel_min_mps2"] and m["lon_accel_max_mps2"] < bounds.lon_accel_max_mps2
        for name in ("lat_accel_mps2", "jerk_mps3", "lon_jerk_mps3", "yaw_rate_radps", "yaw_accel_radps2"):
            assert m[name] < getattr(bounds, name), name


def test_noisy_inputs_were_uncomfortable_before(noisy_futures):
    """The comfort test above is not vacuous: the noisy inputs themselves fail HC."""
    uncomfortable = 0
    for _, noisy, ego in noisy_futures:
        ref_xy, ref_heading = dense_reference(noisy, 5, ego, DT)
        uncomfortable += not within_comfort(comfort_metrics(ref_xy, ref_heading, DT))
    assert uncomfortable >= 0.8 * len(noisy_futures)


def test_corridor_and_initial_state_hold(noisy_results):
    cfg = SmootherConfig()
    for _, noisy, ego, res in noisy_results:
        if not res.success:
            continue
        ref_xy, ref_heading = dense_reference(noisy, 5, ego, DT)
        d = res.dense_xyh[:, :2] - ref_xy
        lon = np.cos(ref_heading) * d[:, 0] + np.sin(ref_heading) * d[:, 1]
        lat = -np.sin(ref_heading) * d[:, 0] + np.cos(ref_heading) * d[:, 1]
        assert np.all(np.abs(lon) <= cfg.corridor_lon_m + 1e-4)
        assert np.all(np.abs(lat) <= cfg.corridor_lat_m + 1e-4)
        np.testing.assert_allclose(res.dense_xyh[0], [0.0, 0.0, ego.heading_rad], atol=1e-4)
        np.testing.assert_allclose(res.velocity_mps[0], [ego.speed_mps, 0.0], atol=1e-4)
        assert res.accel_mps2[0, 0] == pytest.approx(ego.accel_mps2, abs=1e-4)
        progress = np.cos(ref_heading) * res.velocity_mps[:, 0] + np.sin(ref_heading) * res.velocity_mps[:, 1]
        assert np.all(progress >= -1e-4), "no reversing"
        np.testing.assert_allclose(res.xyh, res.dense_xyh[5::5])


def test_back_ends_agree_on_the_objective(noisy_futures):
    """Same QP through every back end: equal objectives (OSQP at tight tolerances, one pass)."""
    tight = SmootherConfig(max_passes=1, osqp=OsqpSettings(eps_abs=1e-7, eps_rel=1e-7, max_iter=20000))
    cases = [(noisy, ego) for _, noisy, ego in noisy_futures[:: max(1, len(noisy_futures) // 6)]]
    direct = KinematicSmoother(tight)
    reference = [direct.smooth(noisy, ego) for noisy, ego in cases]
    compared = 0
    for backend in ("clarabel", "proxqp", "piqp", "qpsolvers:osqp"):
        other = KinematicSmoother(SmootherConfig(max_passes=1, backend=backend,
                                                 osqp=OsqpSettings(eps_abs=1e-7, eps_rel=1e-7, max_iter=20000)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            results = [other.smooth(noisy, ego) for noisy, ego in cases]
        for a, b in zip(reference, results):
            assert a.success == b.success, backend
            if a.success:
                assert b.objective == pytest.approx(a.objective, rel=1e-4), backend
                compared += 1
    assert compared >= 8


def test_infeasible_corridor_returns_the_input_unchanged(smoother):
    xyh = straight(10.0)
    xyh[0, 1] = 3.0  # 3 m sideways after 0.5 s from straight-ahead motion: no comfortable path
    res = smoother.smooth(xyh, InitialState(10.0, 0.0))
    assert not res.success
    assert res.status in (QPStatus.PRIMAL_INFEASIBLE, QPStatus.PRIMAL_INFEASIBLE_INACCURATE)
    assert np.array_equal(res.xyh, xyh)
    for arr in (res.xyh, res.dense_xyh, res.velocity_mps, res.accel_mps2):
        assert np.all(np.isfinite(arr))
    assert all(np.isfinite(v) for v in res.comfort.values())


def test_reversing_request_is_infeasible(smoother):
    xyh = straight(-4.0)
    xyh[:, 2] = 0.0
    res = smoother.smooth(xyh, InitialState(0.0, 0.0))
    assert not res.success and np.array_equal(res.xyh, xyh)


def test_initial_acceleration_beyond_the_epdms_bound_is_refused(smoother):
    xyh = straight(10.0)
    res = smoother.smooth(xyh, InitialState(10.0, 3.0))
    assert res.status is QPStatus.INITIAL_STATE_INFEASIBLE and not res.success
    assert np.array_equal(res.xyh, xyh)


def test_warm_start_cuts_iterations(noisy_futures):
    """A second, similar problem (0.02 m more noise) solved warm needs fewer iterations."""
    rng = np.random.default_rng(7)
    warm_total = cold_total = 0
    for _, noisy, ego in noisy_futures[:10]:
        similar = noisy.copy()
        similar[:, :2] += rng.normal(0.0, 0.02, size=(len(noisy), 2))
        warm = KinematicSmoother()
        first = warm.smooth(noisy, ego)
        again = warm.smooth(similar, ego)
        cold = KinematicSmoother().smooth(similar, ego)
        if first.success and again.success and cold.success and again.passes == cold.passes == 1:
            warm_total += again.iterations
            cold_total += cold.iterations
    assert cold_total > 0
    assert warm_total < 0.8 * cold_total


def test_bad_inputs_raise(smoother):
    with pytest.raises(ValueError, match="NaN"):
        smoother.smooth(np.full((8, 3), np.nan), InitialState(1.0, 0.0))
    with pytest.raises(ValueError, match="horizon"):
        smoother.smooth(np.zeros((7, 3)), InitialState(1.0, 0.0), dt_s=0.5)
    with pytest.raises(ValueError, match="speed_mps"):
        InitialState(-1.0, 0.0)
