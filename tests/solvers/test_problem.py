"""The QP's building blocks: exact piecewise-jerk integration, the base fit, the frame."""

from __future__ import annotations

import numpy as np
import pytest

from solvers.comfort import comfort_operators
from solvers.frenet import BaseFit
from solvers.problem import integration_maps
from solvers.trajectory import dense_reference, InitialState

from .helpers import circle, straight

DT, K = 0.1, 41
T = np.arange(K) * DT


@pytest.mark.parametrize("jerk", [0.0, 1.7])
def test_integration_is_exact_for_piecewise_constant_jerk(jerk):
    pos_map, vel_map = integration_maps(K, DT)
    accel = 0.8 + jerk * T
    np.testing.assert_allclose(vel_map @ accel, 0.8 * T + 0.5 * jerk * T**2, atol=1e-12)
    np.testing.assert_allclose(pos_map @ accel, 0.4 * T**2 + jerk * T**3 / 6.0, atol=1e-12)


def _base(w_acc=0.02, w_jerk=0.001):
    pos_map, vel_map = integration_maps(K, DT)
    return BaseFit(pos_map, vel_map, comfort_operators(K, DT).gradient, DT, 1.0, w_acc, w_jerk, 1.0)


def test_a_constant_speed_reference_is_its_own_base():
    ego = InitialState(12.0, 0.0)
    ref_xy, ref_heading = dense_reference(straight(12.0), 5, ego, DT)
    frame = _base().frame(ref_xy, ref_heading, ego.speed_mps, ego.accel_mps2)
    np.testing.assert_allclose(frame.xy, ref_xy, atol=1e-9)
    np.testing.assert_allclose(frame.heading, 0.0, atol=1e-12)
    np.testing.assert_allclose(frame.ref_dev, 0.0, atol=1e-9)
    np.testing.assert_allclose(frame.v_lon, 12.0, atol=1e-9)


def test_the_base_starts_in_the_initial_state_and_its_frame_follows_a_circle():
    ego = InitialState(8.0, 0.6)
    ref_xy, ref_heading = dense_reference(circle(8.0, 0.2), 5, ego, DT)
    frame = _base().frame(ref_xy, ref_heading, ego.speed_mps, ego.accel_mps2)
    np.testing.assert_allclose(frame.xy[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(frame.vel[0], [8.0, 0.0], atol=1e-12)
    assert frame.acc[0, 0] == pytest.approx(0.6, abs=1e-12)
    # the base turns with the reference: its frame heading follows its direction of travel
    np.testing.assert_allclose(frame.heading[1:], np.arctan2(frame.vel[1:, 1], frame.vel[1:, 0]), atol=2e-3)
    assert np.max(np.abs(frame.ref_dev)) < 0.2


def test_a_frame_along_a_composed_pass_carries_its_trajectory():
    """`frame_along` of the base is the base's frame; of a composed pass, a frame whose own
    trajectory (zero deviation) is that pass, so the next pass works about it."""
    fit = _base()
    ego = InitialState(8.0, 0.6)
    ref_xy, ref_heading = dense_reference(circle(8.0, 0.2), 5, ego, DT)
    frame = fit.frame(ref_xy, ref_heading, ego.speed_mps, ego.accel_mps2)
    again = fit.frame_along(frame.xy, frame.vel, frame.acc, ref_xy, ref_heading)
    for name in ("xy", "heading", "rate", "v_lon", "v_lat", "acc_frame", "ref_dev"):
        np.testing.assert_allclose(getattr(again, name), getattr(frame, name), atol=1e-12)
    pos_map, vel_map = integration_maps(K, DT)
    lateral = 0.3 * np.sin(np.pi * T / 4.0)  # a lateral acceleration profile, started at rest
    signals = np.zeros((2, 3, K))
    signals[1] = [pos_map @ lateral, vel_map @ lateral, lateral]
    comp = fit.compose(frame, signals)
    moved = fit.frame_along(comp.xy, comp.world(frame, np.column_stack([comp.v_lon, comp.v_lat])),
                            comp.world(frame, comp.accel_frame), ref_xy, ref_heading)
    own = fit.compose(moved, None)
    np.testing.assert_allclose(own.xy, comp.xy, atol=1e-12)
    np.testing.assert_allclose(moved.xy[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(own.heading[1:], np.arctan2(moved.vel[1:, 1], moved.vel[1:, 0]), atol=2e-3)
    np.testing.assert_allclose(own.heading, comp.heading, atol=2e-3)


def test_the_condensed_qp_is_the_stated_cost():
    """½xᵀHx + fᵀx equals the objective (sum of squares on the signals) up to its constant."""
    from solvers import KinematicSmoother

    qp = KinematicSmoother().qp
    rng = np.random.default_rng(0)
    ref, offset = rng.normal(size=(K, 2)), rng.normal(size=(K, 2))
    f = qp.linear_cost(ref, offset)

    def cost(x):
        accel = np.zeros((K, 2))
        accel[qp.free[0], 0], accel[qp.free[1], 1] = x[qp.condensed_cols[0]], x[qp.condensed_cols[1]]
        return qp.objective(qp.signals(accel), ref, offset, np.zeros(qp.m))

    x = rng.normal(size=qp.n_condensed)
    assert cost(x) - cost(0 * x) == pytest.approx(0.5 * x @ qp.condensed_H @ x + f @ x, rel=1e-10)
