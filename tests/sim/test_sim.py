import numpy as np

from hybridplan.data.synthetic import curve, straight_road
from hybridplan.sim import SimStart, SimConfig, simulate_plans
from hybridplan.sim.simulate import sim_start_at, interpolate_plans
from hybridplan.sim.tracker import BatchLQR, LQRParams


def _plan(speed, y=0.0):
    t = np.arange(1, 9) * 0.5
    return np.column_stack([speed * t, np.full(8, y), np.zeros(8)])


def test_straight_constant_speed_is_tracked_exactly():
    start = SimStart(np.zeros(2), 0.0, 10.0, 0.0)
    sim = simulate_plans(_plan(10.0)[None], start, 4.8)
    t = np.arange(41) * 0.1
    np.testing.assert_allclose(sim.xy_m[0, :, 0], 10.0 * t, atol=1e-9)
    np.testing.assert_allclose(sim.xy_m[0, :, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(sim.heading_rad[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(sim.speed_mps[0], 10.0, atol=1e-9)
    assert sim.xy_m.shape == (1, 41, 2)


def test_candidates_are_independent_in_a_batch():
    start = SimStart(np.zeros(2), 0.0, 8.0, 0.0)
    plans = np.stack([_plan(8.0), _plan(4.0, 1.0), _plan(12.0, -1.0)])
    batch = simulate_plans(plans, start, 4.8)
    for k in range(3):
        single = simulate_plans(plans[k:k + 1], start, 4.8)
        np.testing.assert_allclose(batch.xy_m[k], single.xy_m[0], atol=1e-12)


def test_stop_plan_stays_stopped_and_lane_change_converges():
    start = SimStart(np.zeros(2), 0.0, 0.0, 0.0)
    sim = simulate_plans(np.zeros((1, 8, 3)), start, 4.8)
    assert np.abs(sim.xy_m).max() < 1e-9
    start = SimStart(np.zeros(2), 0.0, 10.0, 0.0)
    sim = simulate_plans(_plan(10.0, 1.0)[None], start, 4.8)
    assert abs(sim.xy_m[0, -1, 1] - 1.0) < 0.2
    assert abs(sim.xy_m[0, -1, 0] - 40.0) < 0.5


def test_curve_is_followed_within_half_a_metre():
    scene = curve()
    sim = simulate_plans(scene.truth.ego_future_xyh[None], sim_start_at(scene.ego), scene.ego.length_m)
    err = np.linalg.norm(sim.xy_m[0, 5::5] - scene.truth.ego_future_xyh[:, :2], axis=1)
    assert err.max() < 0.5


def test_interpolation_prepends_start_and_hits_poses():
    start = SimStart(np.array([1.0, 2.0]), 0.1, 5.0, 0.0)
    plans = _plan(5.0)[None]
    xy, h = interpolate_plans(plans, start)
    np.testing.assert_allclose(xy[0, 0], [1.0, 2.0])
    np.testing.assert_allclose(xy[0, 5::5], plans[0, :, :2])
    np.testing.assert_allclose(h[0, 0], 0.1)


def test_lateral_lqr_closed_form_matches_brute_force_linear_model():
    rng = np.random.default_rng(1)
    k, dt, wb = 3, 0.1, 2.9
    h = np.cumsum(rng.normal(0, 0.02, (k, 41)), axis=1)
    xy = np.cumsum(np.stack([np.cos(h), np.sin(h)], -1) * 0.5, axis=1)
    lqr = BatchLQR(xy, h, dt, wb, LQRParams())
    step = 7
    x, y = xy[:, step, 0] + 0.3, xy[:, step, 1] - 0.2
    hh, sp, d = h[:, step] + 0.05, np.full(k, 4.5), np.array([0.02, -0.01, 0.0])
    accel, rate = lqr.controls(step, x, y, hh, sp, d)
    for i in range(k):
        hr = h[i, step]
        lat0 = -np.sin(hr) * (x[i] - xy[i, step, 0]) + np.cos(hr) * (y[i] - xy[i, step, 1])

        def cost(u):
            lat, he, de = lat0, hh[i] - hr, d[i]
            for j in range(10):
                v = sp[i] + accel[i] * dt * j
                kap = lqr.curvature[i, min(step + j, 39)]
                lat, he, de = lat + v * dt * he, he + v * dt * de / wb - v * dt * kap, de + dt * u
            return lat ** 2 + 10 * he ** 2 + u ** 2

        grid = np.linspace(rate[i] - 0.05, rate[i] + 0.05, 201)
        assert abs(grid[np.argmin([cost(u) for u in grid])] - rate[i]) < 1e-3


def test_initial_state_from_scene():
    scene = straight_road(speed_mps=9.0)
    st = sim_start_at(scene.ego)
    assert st.speed_mps == 9.0 and st.yaw_rate_radps == 0.0
    prev = sim_start_at(scene.ego, -2)
    np.testing.assert_allclose(prev.xy_m, [-4.5, 0.0])


def test_sim_config_rejects_unknown_keys():
    import pytest
    from hybridplan.config import ConfigError, load_config
    with pytest.raises(ConfigError, match="lqr.q_longitudinl"):
        load_config(SimConfig, {"lqr": {"q_longitudinl": 3}})


def test_rollout_is_controls_then_propagate_number_for_number():
    """`BatchLQR.rollout` fuses the per-step `controls` and `bicycle.propagate`: same floats."""
    from hybridplan.sim.bicycle import propagate
    rng = np.random.default_rng(3)
    cfg = SimConfig()
    params = cfg.vehicle_params(4.8)
    k = 9
    t = np.arange(1, 9) * 0.5
    plans = np.zeros((k, 8, 3))
    plans[:, :, 0] = rng.uniform(0.0, 1.5, (k, 1)) * 10.0 * t
    plans[:, :, 1] = rng.uniform(-3.0, 3.0, (k, 1)) * (t / 4) ** 2
    plans[:, :, 2] = rng.normal(0.0, 0.1, (k, 1)) * t
    plans[0] = 0.0
    start = SimStart(np.zeros(2), 0.0, 0.1, 0.0, 0.0)
    xy, h = interpolate_plans(plans, start)
    lqr = BatchLQR(xy, h, 0.1, params.wheelbase_m, cfg.lqr_params())
    state0 = np.stack([rng.normal(0, 0.2, k), rng.normal(0, 0.2, k), rng.normal(0, 0.05, k), np.full(k, 0.1),
                       np.zeros(k), rng.normal(0, 0.05, k)])
    fused = lqr.rollout(state0, params, 41)
    state = tuple(state0)
    for step in range(41):
        np.testing.assert_array_equal(fused[step], np.stack(state), err_msg=f"step {step}")
        if step < 40:
            accel, rate = lqr.controls(step, state[0], state[1], state[2], state[3], state[5])
            state = propagate(*state, accel, rate, params, 0.1)


def test_replay_tracker_returns_the_interpolated_plan_with_its_derivatives():
    start = SimStart(np.zeros(2), 0.0, 6.0, 0.0)
    t = np.arange(1, 9) * 0.5
    radius, speed = 30.0, 6.0
    ang = speed * t / radius
    arc = np.column_stack([radius * np.sin(ang), radius * (1 - np.cos(ang)), ang])
    sim = simulate_plans(np.stack([_plan(6.0), arc]), start, 4.8, SimConfig(tracker="replay"))
    np.testing.assert_array_equal(sim.xy_m, sim.reference_xy_m)
    np.testing.assert_allclose(sim.speed_mps[0], 6.0, atol=1e-9)
    np.testing.assert_allclose(sim.accel_mps2[0], 0.0, atol=1e-8)
    np.testing.assert_allclose(sim.yaw_rate_radps[1, 1:], speed / radius, rtol=1e-9)   # heading is linear in time
    # the spec's tracker follows the same arc closely (under 0.5 m) but is not the replay
    lqr = simulate_plans(arc[None], start, 4.8)
    assert 0.0 < np.abs(lqr.xy_m[0] - sim.xy_m[1]).max() < 0.5


def test_curvature_fit_solves_its_normal_equations():
    """The tridiagonal solve equals the dense regularised least squares it stands for."""
    from hybridplan.sim.tracker import fit_curvature_profile
    rng = np.random.default_rng(5)
    heading = np.cumsum(rng.normal(0.0, 0.05, (3, 41)), axis=1)
    speed = rng.uniform(0.0, 12.0, (3, 40))
    dt, penalty = 0.1, 1e-2
    kappa = fit_curvature_profile(heading, speed, dt, penalty)
    d = np.diff(np.eye(40), axis=0)
    for k in range(3):
        w = np.diag(speed[k] * dt)
        a = w @ w + penalty / dt ** 2 * d.T @ d + 1e-9 * np.eye(40)
        np.testing.assert_allclose(kappa[k], np.linalg.solve(a, w @ np.diff(heading[k])), rtol=1e-9, atol=1e-12)
