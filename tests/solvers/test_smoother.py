"""KinematicSmoother: fixed points, known optima, constant matrices, never infeasible, exact comfort
check (history included), warm starts, back ends that agree, real noisy futures."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import ComfortBounds, InitialState, KinematicSmoother, SmootherConfig, comfort_metrics, within_comfort
from solvers.comfort import comfort_series, comfort_violations
from solvers.config import OsqpSettings
from solvers.qp import OsqpWorkspace
from solvers.trajectory import dense_reference

from .helpers import circle, straight

DT = 0.1
BACKENDS = ("osqp", "daqp")


@pytest.fixture(scope="module", params=BACKENDS)
def smoother(request):
    return KinematicSmoother(SmootherConfig(backend=request.param))


@pytest.fixture(scope="module")
def noisy_results(noisy_futures):
    smoother = KinematicSmoother(SmootherConfig(backend="daqp"))
    return [(clean, noisy, ego, smoother.smooth(noisy, ego)) for clean, noisy, ego in noisy_futures]


def check_initial_state(res, ego: InitialState, tol: float = 1e-9) -> None:
    np.testing.assert_allclose(res.dense_xyh[0], [0.0, 0.0, ego.heading_rad], atol=tol)
    c, s = np.cos(ego.heading_rad), np.sin(ego.heading_rad)
    np.testing.assert_allclose(res.velocity_mps[0], ego.speed_mps * np.array([c, s]), atol=tol)
    assert c * res.accel_mps2[0, 0] + s * res.accel_mps2[0, 1] == pytest.approx(ego.accel_mps2, abs=tol)


@pytest.mark.parametrize("n, dt_s", [(8, 0.5), (40, 0.1)])
def test_straight_constant_speed_comes_back_unchanged(smoother, n, dt_s):
    xyh = straight(12.0, n, dt_s)
    ego = InitialState(12.0, 0.0)
    res = smoother.smooth(xyh, ego)
    assert res.success and res.comfort_ok and res.passes == 1 and res.soft_violation == 0.0
    np.testing.assert_allclose(res.xyh, xyh, atol=1e-6)
    np.testing.assert_allclose(res.dense_xyh[:, 0], 12.0 * np.arange(41) * DT, atol=1e-6)
    check_initial_state(res, ego)


def test_standing_still_stays_still(smoother):
    res = smoother.smooth(np.zeros((8, 3)), InitialState(0.0, 0.0))
    assert res.success and res.comfort_ok
    np.testing.assert_allclose(res.dense_xyh, 0.0, atol=1e-6)


def test_heading_follows_the_velocity_when_moving(smoother):
    res = smoother.smooth(circle(10.0, 0.15), InitialState(10.0, 0.0))
    assert res.success and res.comfort_ok
    vel = res.velocity_mps
    np.testing.assert_allclose(res.dense_xyh[1:, 2], np.arctan2(vel[1:, 1], vel[1:, 0]), atol=1e-2)


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_inactive_qp_is_solved_at_its_closed_form_optimum(backend):
    """With every bound open, the back end's point is the unconstrained optimum −H⁻¹f."""
    tight = OsqpSettings(eps_abs=1e-9, eps_rel=1e-9, max_iter=100000)
    mode = KinematicSmoother(SmootherConfig(backend=backend, osqp=tight))._mode(0)
    qp = mode.qp
    rng = np.random.default_rng(3)
    f = qp.linear_cost(rng.normal(size=(qp.k, 2)), rng.normal(size=(qp.k, 2)))
    mode.backend.reset()
    sol = mode.backend.solve(f, np.full(qp.m, -np.inf), np.full(qp.m, np.inf))
    expected = -np.linalg.solve(qp.condensed_H, f)
    np.testing.assert_allclose(qp.free_of(sol.accel), expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())


def test_the_base_is_smoother_than_the_qp_optimum_and_the_qp_still_decides(noisy_futures):
    """`base_smoothing` moves only the first linearisation point: with every bound open the answer is
    the QP's unconstrained optimum either way (to millimetres), while the base under it turns less."""
    clean, noisy, ego = noisy_futures[3]
    loose = ComfortBounds(-100.0, 100.0, 100.0, 1e3, 1e3, 100.0, 1e3)
    frames, outputs = [], []
    for factor in (1.0, 10.0):
        cfg = SmootherConfig(backend="daqp", base_smoothing=factor, corridor_lon_m=100.0, corridor_lat_m=100.0,
                             max_slip=100.0)
        smoother = KinematicSmoother(cfg, loose)
        ref_xy, ref_heading = dense_reference(noisy, 5, ego, DT)
        frames.append(smoother._base.frame(ref_xy, ref_heading, ego.speed_mps, ego.accel_mps2))
        outputs.append(smoother.smooth(noisy, ego))
    turn = [float(np.sum(f.rate2**2)) for f in frames]
    assert turn[1] < 0.5 * turn[0]
    assert all(r.success and r.passes == 1 and r.soft_violation < 1e-2 for r in outputs)
    # the cost's acceleration terms are linearised in the frame, so the optimum moves by millimetres
    np.testing.assert_allclose(outputs[1].dense_xyh, outputs[0].dense_xyh, atol=1e-2)


def test_rotating_the_input_rotates_the_output(smoother):
    xyh, turn = circle(9.0, 0.2), 0.7
    base = smoother.smooth(xyh, InitialState(9.0, 0.3))
    c, s = np.cos(turn), np.sin(turn)
    turned = np.column_stack([c * xyh[:, 0] - s * xyh[:, 1], s * xyh[:, 0] + c * xyh[:, 1], xyh[:, 2] + turn])
    ego = InitialState(9.0, 0.3, turn)
    res = smoother.smooth(turned, ego)
    expect = np.column_stack([c * base.xyh[:, 0] - s * base.xyh[:, 1], s * base.xyh[:, 0] + c * base.xyh[:, 1]])
    np.testing.assert_allclose(res.xyh[:, :2], expect, atol=2e-3)  # OSQP: to its tolerance
    np.testing.assert_allclose(np.unwrap(res.xyh[:, 2]), np.unwrap(base.xyh[:, 2]) + turn, atol=1e-3)
    check_initial_state(res, ego)


@pytest.mark.parametrize("backend", BACKENDS)
def test_matrices_stay_constant_and_calls_change_only_q_l_u(backend, noisy_futures, monkeypatch):
    smoother = KinematicSmoother(SmootherConfig(backend=backend, closed_form=False))  # every pass to the back end
    qp = smoother.qp
    before = [m.copy() for m in (qp.condensed_H, qp.condensed_A, qp.slack_P.toarray(), qp.slack_A.toarray())]
    updates = []
    if backend == "osqp":
        real = OsqpWorkspace.update

        def spy(self, **kwargs):
            updates.append(sorted(k for k, v in kwargs.items() if v is not None))
            return real(self, **kwargs)

        monkeypatch.setattr(OsqpWorkspace, "update", spy)
        allowed = ["l", "q", "u"]
    else:
        smoother.smooth(*noisy_futures[0][1:])
        model = smoother._mode(0).backend._model
        real_update = model.update

        class Spy:
            def __getattr__(self, name):
                return getattr(model, name)

            def update(self, **kwargs):
                updates.append(sorted(k for k, v in kwargs.items() if v is not None))
                return real_update(**kwargs)

        smoother._mode(0).backend._model = Spy()
        allowed = ["blower", "bupper", "f"]
    for _, noisy, ego in noisy_futures[:8]:
        smoother.smooth(noisy, ego)
    assert len(updates) >= 7 and all(u == allowed for u in updates)
    after = [qp.condensed_H, qp.condensed_A, qp.slack_P.toarray(), qp.slack_A.toarray()]
    for a, b in zip(before, after):
        np.testing.assert_array_equal(a, b)


def test_an_infeasible_request_gets_a_flagged_best_effort(smoother):
    """Braking at −7 m/s² (beyond the EPDMS −4.05) up to t0: the history-prepended series fails HC
    whatever comes next. The answer is a smooth best effort, flagged, not the input."""
    speed, decel = 15.0, -7.0
    t = -np.arange(15, 0, -1) * DT
    history = np.column_stack([speed * t + 0.5 * decel * t**2, np.zeros(15), np.zeros(15)])
    xyh = straight(speed)
    ego = InitialState(speed, decel, 0.0, history)
    res = smoother.smooth(xyh, ego)
    assert res.success and not res.comfort_ok and res.soft_violation > 0.0
    assert "lon_accel_min_mps2" in comfort_violations(res.comfort, smoother.bounds)
    assert not np.array_equal(res.xyh, xyh)
    for arr in (res.xyh, res.dense_xyh, res.velocity_mps, res.accel_mps2):
        assert np.all(np.isfinite(arr))
    check_initial_state(res, ego)
    # the best effort brakes out of the bad state: the acceleration is back inside by 2 s
    assert res.accel_mps2[20:, 0].min() > smoother.bounds.lon_accel_min_mps2


def test_a_corridor_conflict_leaves_the_corridor_not_the_comfort(smoother):
    xyh = straight(10.0)
    xyh[0, 1] = 3.0  # 3 m sideways after 0.5 s: no comfortable path within the corridor
    ego = InitialState(10.0, 0.0)
    res = smoother.smooth(xyh, ego)
    assert res.success and res.comfort_ok and res.soft_violation > 0.0
    assert res.xyh[0, 1] < 2.0, "the corridor gave way"
    check_initial_state(res, ego)


def test_a_reversing_request_does_not_reverse(smoother):
    xyh = straight(-4.0)
    res = smoother.smooth(xyh, InitialState(0.0, 0.0))
    assert res.success and res.comfort_ok
    assert np.all(res.velocity_mps[:, 0] >= -0.05), "no reversing (OSQP: to its 1 % tolerance)"


def test_the_comfort_check_includes_the_history():
    """With a history the check is the scorer's: metrics of history + the 41 states."""
    smoother = KinematicSmoother(SmootherConfig(backend="daqp"))
    speed = 10.0
    t = -np.arange(15, 0, -1) * DT
    history = np.column_stack([speed * t, np.zeros(15), np.zeros(15)])
    res = smoother.smooth(straight(speed), InitialState(speed, 0.0, 0.0, history))
    full = np.vstack([history, res.dense_xyh])
    assert res.comfort == pytest.approx(comfort_metrics(full[:, :2], full[:, 2], DT))
    assert res.comfort_ok


SHARP_TURN = np.array([[3.15, -0.96, -0.63], [5.01, -4.33, -1.18], [7.09, -7.68, -1.08], [9.11, -11.94, -1.04],
                       [12.04, -15.66, -1.0], [14.14, -19.34, -0.97], [16.59, -22.67, -0.94], [20.09, -26.2, -0.9]])
"""A recorded right turn that starts at t0 (DEU_Muc-21_2, 7.3 m/s) with 0.3 m of noise: the first
pass's linearisation is far off, so it takes passes about the improving solutions to meet HC."""


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_sharp_turn_from_t0_comes_out_comfortable(backend):
    ego = InitialState(7.33, 0.10)
    res = KinematicSmoother(SmootherConfig(backend=backend)).smooth(SHARP_TURN, ego)
    check_initial_state(res, ego)
    assert res.passes > 1
    assert within_comfort(comfort_metrics(res.dense_xyh[:, :2], res.dense_xyh[:, 2], DT))


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_history_out_of_bounds_on_its_own_still_gets_a_comfortable_future(backend):
    """The recorded past leaves the bounds (a 0.4 m sideways step 1.2 s before t0), so HC fails
    whatever follows; the passes still bring every sample at or after t0 inside the bounds."""
    speed = 7.33
    t = -np.arange(15, 0, -1) * DT
    history = np.column_stack([speed * t, np.zeros(15), np.zeros(15)])
    history[:3, 1] = 0.4
    res = KinematicSmoother(SmootherConfig(backend=backend)).smooth(SHARP_TURN, InitialState(speed, 0.1, 0.0,
                                                                                           history))
    assert res.success and not res.comfort_ok
    full = np.vstack([history, res.dense_xyh])
    series = comfort_series(full[:, :2], np.unwrap(full[:, 2]), DT)
    bounds = ComfortBounds()
    assert np.abs(series["jerk_mps3"][:15]).max() > bounds.jerk_mps3  # the past alone fails
    future = {name: values[15:] for name, values in series.items()}
    assert bounds.lon_accel_min_mps2 < future["lon_accel_mps2"].min()
    assert future["lon_accel_mps2"].max() < bounds.lon_accel_max_mps2
    for name in ("lat_accel_mps2", "jerk_mps3", "lon_jerk_mps3", "yaw_rate_radps", "yaw_accel_radps2"):
        assert np.abs(future[name]).max() < getattr(bounds, name), name


@pytest.mark.parametrize("backend", BACKENDS)
def test_warm_start_across_calls_cuts_iterations(backend, noisy_futures):
    """A second, similar problem (0.02 m more noise) solved warm needs fewer iterations."""
    rng = np.random.default_rng(7)
    warm_total = cold_total = 0
    warm = KinematicSmoother(SmootherConfig(backend=backend, max_passes=1))
    cold = KinematicSmoother(SmootherConfig(backend=backend, max_passes=1))
    for _, noisy, ego in noisy_futures[:12]:
        similar = noisy.copy()
        similar[:, :2] += rng.normal(0.0, 0.02, size=(len(noisy), 2))
        warm.smooth(noisy, ego)
        again = warm.smooth(similar, ego)
        cold.reset()
        fresh = cold.smooth(similar, ego)
        warm_total += again.iterations
        cold_total += fresh.iterations
    assert cold_total > 0
    assert warm_total < 0.8 * cold_total


def test_real_noisy_futures_come_out_comfortable_and_never_raw(noisy_results):
    bounds = ComfortBounds()
    feasible = [(clean, noisy, ego, r) for clean, noisy, ego, r in noisy_results
                if bounds.lon_accel_min_mps2 < ego.accel_mps2 < bounds.lon_accel_max_mps2]
    assert len(feasible) >= 25
    ok = 0
    for clean, noisy, ego, res in noisy_results:
        assert res.success and not np.array_equal(res.xyh, noisy)
        check_initial_state(res, ego, tol=1e-8)
        m = comfort_metrics(res.dense_xyh[:, :2], res.dense_xyh[:, 2], DT)
        assert m == pytest.approx(res.comfort) and res.comfort_ok == within_comfort(m, bounds)
    for *_, res in feasible:
        ok += res.comfort_ok
    assert ok == len(feasible), f"{len(feasible) - ok} of {len(feasible)} requests inside the bounds at t0 fail HC"


def test_noisy_inputs_were_uncomfortable_before(noisy_futures):
    """The comfort test above is not vacuous: the noisy inputs themselves fail HC."""
    uncomfortable = 0
    for _, noisy, ego in noisy_futures:
        ref_xy, ref_heading = dense_reference(noisy, 5, ego, DT)
        uncomfortable += not within_comfort(comfort_metrics(ref_xy, ref_heading, DT))
    assert uncomfortable >= 0.8 * len(noisy_futures)


def test_the_output_stays_near_the_reference(noisy_results):
    """The corridor is soft, but outside conflicts with comfort the output keeps to it."""
    cfg = SmootherConfig()
    inside = []
    for _, noisy, ego, res in noisy_results:
        ref_xy, _ = dense_reference(noisy, 5, ego, DT)
        inside.append(np.max(np.hypot(*(res.dense_xyh[:, :2] - ref_xy).T)) <= np.hypot(cfg.corridor_lon_m,
                                                                                    cfg.corridor_lat_m) + 1e-3)
    assert np.mean(inside) >= 0.9


def test_back_ends_agree_on_the_objective(noisy_futures):
    """Same QP through every back end: equal objectives (one pass, tight tolerances)."""
    cases = [(noisy, ego) for _, noisy, ego in noisy_futures[:: max(1, len(noisy_futures) // 6)]]
    tight = OsqpSettings(eps_abs=1e-7, eps_rel=1e-7, max_iter=50000)
    reference = KinematicSmoother(SmootherConfig(max_passes=1, backend="clarabel"))
    expected = [reference.smooth(noisy, ego).objective for noisy, ego in cases]
    for backend in ("osqp", "daqp", "piqp", "proxqp", "qpsolvers:osqp"):
        other = KinematicSmoother(SmootherConfig(max_passes=1, backend=backend, osqp=tight))
        for (noisy, ego), want in zip(cases, expected):
            res = other.smooth(noisy, ego)
            assert res.success, backend
            assert res.objective == pytest.approx(want, rel=2e-3), backend


def test_bad_inputs_raise(smoother):
    with pytest.raises(ValueError, match="NaN"):
        smoother.smooth(np.full((8, 3), np.nan), InitialState(1.0, 0.0))
    with pytest.raises(ValueError, match="horizon"):
        smoother.smooth(np.zeros((7, 3)), InitialState(1.0, 0.0), dt_s=0.5)
    with pytest.raises(ValueError, match="speed_mps"):
        InitialState(-1.0, 0.0)
    with pytest.raises(ValueError, match="history_xyh"):
        InitialState(1.0, 0.0, 0.0, np.zeros((4, 2)))


@pytest.mark.parametrize("backend", BACKENDS)
def test_the_closed_form_is_the_unconstrained_optimum_only_where_no_row_binds(backend):
    """`ComfortQP.closed_form`: −H⁻¹f where every row holds, None as soon as one row is pushed past
    its bound; the back end's answer on the open problem is the same point."""
    mode = KinematicSmoother(SmootherConfig(backend=backend, osqp=OsqpSettings(eps_abs=1e-9, eps_rel=1e-9,
                                                                               max_iter=100000)))._mode(0)
    qp = mode.qp
    rng = np.random.default_rng(5)
    f = qp.linear_cost(rng.normal(size=(qp.k, 2)), rng.normal(size=(qp.k, 2)))
    lower, upper = np.full(qp.m, -np.inf), np.full(qp.m, np.inf)
    free = qp.closed_form(f, lower, upper)
    expected = -np.linalg.solve(qp.condensed_H, f)
    np.testing.assert_allclose(free, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    np.testing.assert_array_equal(qp.free_of(qp.accel_of(free)), free)
    sol = mode.backend.solve(f, lower, upper)
    np.testing.assert_allclose(qp.free_of(sol.accel), free, rtol=1e-6, atol=1e-6 * np.abs(expected).max())
    rows = qp.row_values(free)
    row = int(np.argmax(np.abs(rows)))
    upper[row] = 0.5 * rows[row] if rows[row] > 0 else np.inf
    lower[row] = 0.5 * rows[row] if rows[row] < 0 else -np.inf
    assert qp.closed_form(f, lower, upper) is None


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_comfortable_request_is_solved_in_closed_form_as_the_back_end_solves_it(backend, noisy_futures):
    """Straight driving binds no row: the one pass is the closed form, with no solver iteration and
    the back end's trajectory (to its tolerance). A noisy future that needs its rows goes to the back end."""
    ego = InitialState(12.0, 0.0)
    closed = KinematicSmoother(SmootherConfig(backend=backend)).smooth(straight(12.0), ego)
    solver = KinematicSmoother(SmootherConfig(backend=backend, closed_form=False)).smooth(straight(12.0), ego)
    assert closed.closed_form_passes == closed.passes == 1 and closed.iterations == 0 and closed.comfort_ok
    assert solver.closed_form_passes == 0 and solver.iterations > 0
    np.testing.assert_allclose(closed.dense_xyh, solver.dense_xyh, atol=1e-3)
    smoother = KinematicSmoother(SmootherConfig(backend=backend))
    results = [smoother.smooth(noisy, ego) for _, noisy, ego in noisy_futures[:20]]
    assert any(r.closed_form_passes < r.passes and r.iterations > 0 for r in results)
    assert all(r.success and r.closed_form_passes <= r.passes for r in results)
