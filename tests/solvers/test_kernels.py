"""The smoother's compiled kernels (`solvers.kernels`) equal the numpy expressions they stand for."""

from __future__ import annotations

import numpy as np
import pytest

from solvers import kernels
from solvers.comfort import comfort_metrics, comfort_operators, metrics_of_series, raw_body_accel, series_from_raw
from solvers.frenet import BaseFit
from solvers.problem import integration_maps
from solvers.trajectory import InitialState, dense_reference

DT, K = 0.1, 41
T = np.arange(K) * DT


def _wavy(rng, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A smooth curving trajectory (positions, unwrapped heading) with some noise."""
    t = np.arange(n) * DT
    xy = np.column_stack([9.0 * t + 0.4 * t**2, 2.0 * np.sin(0.6 * t)]) + rng.normal(0.0, 0.02, (n, 2))
    heading = np.arctan2(np.gradient(xy[:, 1]), np.gradient(xy[:, 0])) + 0.01 * rng.normal(size=n)
    return xy, heading


def test_banded_keeps_each_rows_span_of_nonzero_columns():
    matrix = np.array([[1.0, 2.0, 0.0, 0.0], [0.0, 3.0, 0.0, 4.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 5.0]])
    ops = kernels.banded(matrix, 2.0 * matrix)
    assert ops.band[0].tolist() == [[0, 2], [1, 4], [0, 0], [3, 4]]
    np.testing.assert_array_equal(ops.matrices[1], 2.0 * matrix)


def test_a_constant_acceleration_on_a_line_has_exactly_that_acceleration_and_no_jerk():
    xy = np.column_stack([5.0 * T + 0.5 * 1.2 * T**2, np.zeros(K)])
    ops = kernels.metric_operators(K, DT)
    series, everywhere, future = kernels.comfort_check(ops.matrices, ops.band, np.empty((0, 3)), xy, np.zeros(K))
    np.testing.assert_allclose(series[:, 0], 1.2, atol=1e-9)
    np.testing.assert_allclose(series[:, 1:], 0.0, atol=1e-9)
    np.testing.assert_allclose(everywhere, [1.2, 1.2, 0, 0, 0, 0, 0], atol=1e-9)
    np.testing.assert_array_equal(everywhere, future)


@pytest.mark.parametrize("n_history", [0, 15])
def test_the_comfort_series_is_the_hc_metric_with_the_history_first(n_history):
    rng = np.random.default_rng(3)
    xy, heading = _wavy(rng, n_history + K)
    history = np.column_stack([xy[:n_history], heading[:n_history] + 6.0 * np.pi])  # whole turns apart
    ops = kernels.metric_operators(n_history + K, DT)
    series, everywhere, future = kernels.comfort_check(ops.matrices, ops.band, history, xy[n_history:],
                                                        heading[n_history:])
    numpy_ops = comfort_operators(n_history + K, DT)
    expected = series_from_raw(numpy_ops, *raw_body_accel(numpy_ops, xy, heading), heading)
    np.testing.assert_allclose(series, expected, rtol=1e-10, atol=1e-9)
    metrics = comfort_metrics(xy, heading, DT)
    np.testing.assert_allclose(everywhere, [metrics[name] for name in kernels.METRICS], rtol=1e-10, atol=1e-9)
    tail = metrics_of_series(expected[n_history:])
    np.testing.assert_allclose(future, [tail[name] for name in kernels.METRICS], rtol=1e-10, atol=1e-9)


def test_a_nan_sample_makes_its_metrics_nan():
    xy, heading = _wavy(np.random.default_rng(4), K)
    heading[20] = np.nan
    ops = kernels.metric_operators(K, DT)
    _, everywhere, _ = kernels.comfort_check(ops.matrices, ops.band, np.empty((0, 3)), xy, heading)
    assert np.isnan(everywhere).all()   # the heading enters every body-frame quantity


def _fit() -> BaseFit:
    pos_map, vel_map = integration_maps(K, DT)
    return BaseFit(pos_map, vel_map, comfort_operators(K, DT).gradient, DT, 1.0, 0.2, 0.01, 1.0)


def test_the_frame_and_the_composition_are_the_stated_formulas():
    rng = np.random.default_rng(5)
    ref_xy, ref_heading = _wavy(rng, K)
    ref_xy[0], ref_heading[0] = 0.0, 0.0
    fit = _fit()
    frame = fit.frame(ref_xy, ref_heading, 9.0, 0.4)
    gradient = comfort_operators(K, DT).gradient
    along = np.cos(ref_heading) * frame.vel[:, 0] + np.sin(ref_heading) * frame.vel[:, 1]
    across = np.cos(ref_heading) * frame.vel[:, 1] - np.sin(ref_heading) * frame.vel[:, 0]
    theta = ref_heading + np.arctan2(across, np.hypot(np.maximum(along, 0.0), 1.0))
    c, s = np.cos(theta), np.sin(theta)
    np.testing.assert_allclose(frame.heading, theta, atol=1e-12)
    np.testing.assert_allclose(frame.rate, gradient @ theta, atol=1e-10)
    np.testing.assert_allclose(frame.rate2, gradient @ gradient @ theta, atol=1e-8)
    np.testing.assert_allclose(frame.v_lon, c * frame.vel[:, 0] + s * frame.vel[:, 1], atol=1e-12)
    dev = ref_xy - frame.xy
    np.testing.assert_allclose(frame.ref_dev[:, 1], c * dev[:, 1] - s * dev[:, 0], atol=1e-12)

    pos_map, vel_map = integration_maps(K, DT)
    accel = np.column_stack([0.3 * np.sin(T), 0.2 * np.cos(2.0 * T)])
    accel[0, 0] = 0.0
    maps = kernels.banded(pos_map, vel_map)
    signals = kernels.signals(accel, maps.matrices, maps.band)
    np.testing.assert_allclose(signals[:, 0].T, pos_map @ accel, atol=1e-12)
    np.testing.assert_allclose(signals[:, 1].T, vel_map @ accel, atol=1e-12)
    comp = fit.compose(frame, signals)
    (ds, dsv, dsa), (d, dv, da) = signals
    w, w2 = frame.rate, frame.rate2
    v_lon = frame.v_lon + dsv - w * d
    floor = np.hypot(np.maximum(v_lon, 0.0), 1.0)
    np.testing.assert_allclose(comp.xy, frame.xy + np.column_stack([ds * c - d * s, ds * s + d * c]), atol=1e-12)
    np.testing.assert_allclose(comp.heading, theta + np.arctan2(dv + w * ds, floor), atol=1e-12)
    np.testing.assert_allclose(comp.accel_frame[:, 1], frame.acc_frame[:, 1] + da + 2 * w * dsv + w2 * ds - w * w * d,
                               atol=1e-10)
    np.testing.assert_allclose(comp.world(frame, comp.accel_frame),
                               np.column_stack([comp.accel_frame[:, 0] * c - comp.accel_frame[:, 1] * s,
                                                comp.accel_frame[:, 0] * s + comp.accel_frame[:, 1] * c]), atol=1e-12)


def test_the_objective_adds_half_the_weighted_squared_excess():
    signals = np.zeros((2, 3, K))
    signals[0, 0] = 0.5                          # 0.5 m from a zero reference at every sample
    weights, excess = np.array([2.0, 0.0, 4.0]), np.array([0.5, 3.0, 1.0])
    value = kernels.objective(signals, np.zeros((K, 2)), np.zeros((K, 2)), weights, excess, 3.0, 1.0, 1.0, DT)
    assert value == pytest.approx(3.0 * K * 0.25 + 0.5 * (2.0 * 0.25 + 4.0 * 1.0))


def test_the_dense_reference_passes_through_the_poses_and_unwraps_their_headings():
    """`dense_reference` (the spline maps applied by `kernels.spline_reference`): a constant speed along
    a line is reproduced exactly, the knots are met, a heading crossing ±π comes out continuous, and
    poses on the grid itself come back as they are."""
    t_poses = 0.5 * np.arange(1, 9)
    poses = np.column_stack([7.0 * t_poses, np.zeros(8), np.zeros(8)])
    ref_xy, ref_heading = dense_reference(poses, 5, InitialState(7.0, 0.0), DT)
    np.testing.assert_allclose(ref_xy, np.column_stack([7.0 * T, np.zeros(K)]), atol=1e-10)
    np.testing.assert_allclose(ref_heading, 0.0, atol=1e-12)
    rng = np.random.default_rng(6)
    heading = np.pi - 0.2 + 0.05 * np.arange(1, 9)                           # crosses π between poses 4 and 5
    poses = np.column_stack([rng.normal(size=(8, 2)).cumsum(axis=0), np.angle(np.exp(1j * heading))])
    ref_xy, ref_heading = dense_reference(poses, 5, InitialState(3.0, 0.0, np.pi - 0.2), DT)
    np.testing.assert_allclose(ref_xy[5::5], poses[:, :2], atol=1e-10)
    np.testing.assert_allclose(ref_heading[5::5], heading, atol=1e-10)
    assert ref_heading[0] == pytest.approx(np.pi - 0.2)
    grid = np.column_stack([rng.normal(size=(K - 1, 2)), np.full(K - 1, 0.4)])   # poses on the 0.1 s grid
    ref_xy, ref_heading = dense_reference(grid, 1, InitialState(3.0, 0.0, 0.3), DT)
    np.testing.assert_array_equal(ref_xy[1:], grid[:, :2])
    np.testing.assert_allclose(ref_heading, np.r_[0.3, np.full(K - 1, 0.4)], atol=1e-15)


def test_the_row_excess_is_the_distance_outside_the_bounds_per_kind_of_row():
    rows = np.array([0.5, 2.0, -3.0, 1.0])
    lower, upper = np.array([0.0, -1.0, -1.0, -np.inf]), np.array([1.0, 1.5, 1.0, np.inf])
    excess, hard, soft = kernels.row_excess(rows, lower, upper, np.array([True, True, False, False]))
    np.testing.assert_allclose(excess, [0.0, 0.5, 2.0, 0.0])
    assert (hard, soft) == (2.0, 0.5)
