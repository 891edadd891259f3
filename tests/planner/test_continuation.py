"""The previous plan continued: advanced by one step, and its simulated motion from the current state."""

import numpy as np
import pytest

from hybridplan import HybridPlanner
from hybridplan.data import synthetic
from hybridplan.planner import continued_motion_plans, continued_plan
from hybridplan.sim.simulate import SimStart, SimulatedStates

STEADY = np.column_stack([5.0 * np.arange(8), np.zeros(8), np.zeros(8)])
"""Made 0.5 s ago at 10 m/s, seen from the current ego frame: its poses lie 0 .. 3.5 s from now."""


def test_a_steady_plan_advances_by_one_step():
    expected = np.column_stack([5.0 * np.arange(1, 9), np.zeros(8), np.zeros(8)])
    np.testing.assert_allclose(continued_plan(STEADY), expected, atol=1e-12)


def test_a_constant_turn_continues_on_its_circle():
    radius, step = 20.0, 0.25                   # 10 m/s on a 20 m circle: 0.25 rad per 0.5 s
    angle = step * np.arange(8)
    plan = np.column_stack([radius * np.sin(angle), radius * (1 - np.cos(angle)), angle])
    last = continued_plan(plan)[-1]
    np.testing.assert_allclose(last, [radius * np.sin(8 * step), radius * (1 - np.cos(8 * step)), 8 * step],
                               atol=1e-9)
    np.testing.assert_allclose(continued_plan(plan)[:-1], plan[1:])


def _run(speed0_mps: float, accel_mps2: float, yaw_rate_radps: float = 0.0) -> SimulatedStates:
    """A previous run of 41 states: constant acceleration and yaw rate along x from the origin."""
    t = np.arange(41) * 0.1
    speed = speed0_mps + accel_mps2 * t
    heading = yaw_rate_radps * t
    xy = np.column_stack([speed0_mps * t + 0.5 * accel_mps2 * t ** 2, np.zeros(41)])
    return SimulatedStates(xy[None], heading[None], speed[None], np.full((1, 41), accel_mps2), np.zeros((1, 41)),
                           np.full((1, 41), yaw_rate_radps), xy[None], heading[None])


def test_the_previous_motion_is_reproduced_from_a_matching_start():
    # accelerating at 1 m/s² from 5 m/s; 0.5 s later the ego is at 5.5 m/s, accelerating as planned
    start = SimStart(np.zeros(2), 0.0, 5.5, 1.0)
    plan = continued_motion_plans(_run(5.0, 1.0), start, [2.0])[0]
    t = 0.5 * np.arange(1, 9)
    # x = 5.5 t + t²/2, up to the Euler steps' a·t·dt/2 (0.2 m at 4 s)
    np.testing.assert_allclose(plan[:, 0], 5.5 * t + 0.5 * t ** 2, atol=0.25)
    np.testing.assert_allclose(plan[:, 1:], 0.0, atol=1e-12)


def test_the_start_difference_fades_over_the_blend_time():
    # the previous run cruised at 10 m/s; the ego now accelerates at 2 m/s² and turns at 0.1 rad/s:
    # both fade linearly to the previous motion's 0 over 2 s (20 steps), after which speed and heading hold
    start = SimStart(np.zeros(2), 0.0, 10.0, 2.0, 0.1)
    plans = continued_motion_plans(_run(10.0, 0.0), start, [2.0, 4.0])
    plan = plans[0]
    fade = np.clip(1 - np.arange(20) * 0.1 / 2.0, 0, 1).sum() * 0.1      # ∫ fade over the 20 steps, 1.05 s
    final_speed, final_heading = 10.0 + 2.0 * fade, 0.1 * fade
    np.testing.assert_allclose(plan[-3:, 2], final_heading, atol=1e-12)
    step = np.hypot(*(plan[-1, :2] - plan[-2, :2]))
    np.testing.assert_allclose(step, 0.5 * final_speed, rtol=1e-9)
    # a longer fade keeps more of the ego's acceleration: faster at the end, and further
    assert np.hypot(*(plans[1, -1, :2] - plans[1, -2, :2])) > step and plans[1, -1, 0] > plan[-1, 0]


def test_a_stop_in_the_previous_motion_never_reverses():
    start = SimStart(np.zeros(2), 0.0, 1.0, -3.0)
    plan = continued_motion_plans(_run(2.0, -3.0), start, [1.5])[0]
    assert np.all(np.diff(plan[:, 0]) >= 0) and plan[-1, 0] < 1.0


@pytest.fixture(scope="module")
def planner():
    return HybridPlanner.from_config()


def test_the_planner_ranks_the_continuations_where_a_previous_plan_is_given(planner):
    scene = synthetic.straight_road(speed_mps=10.0)
    blends = planner.config.proposals.previous_blend_s
    assert "previous" not in planner.plan(scene).anchor_source
    result = planner.plan(scene, previous_xyh=STEADY)
    rows = [i for i, label in enumerate(result.anchor_source) if label == "previous"]
    assert len(rows) == 1 + len(blends) and rows[-1] == len(result.anchor_source) - 1
    np.testing.assert_allclose(result.candidates_xyh[rows[0]], continued_plan(STEADY))
    # the ego drives on as planned 0.5 s ago: its continuations are consistent with it
    assert np.all(result.sub_scores["EC"][rows] == 1.0)
    assert result.learned_scores is not None and len(result.learned_scores["NC"]) == len(result.anchor_source)


def test_the_continuations_can_be_switched_off():
    planner = HybridPlanner.from_config(overrides=["proposals.previous_plan=false"])
    result = planner.plan(synthetic.straight_road(speed_mps=10.0), previous_xyh=STEADY)
    assert "previous" not in result.anchor_source
    rule_half = HybridPlanner.from_config(overrides=["model.enabled=false", "proposals.previous_blend_s=[]"])
    result = rule_half.plan(synthetic.straight_road(speed_mps=10.0), previous_xyh=STEADY)
    assert result.anchor_source.count("previous") == 1 and result.proposal_source == "pdm_closed"


def test_a_failing_motion_continuation_leaves_the_pose_continuation(planner, monkeypatch):
    def fail(*args, **kwargs):
        raise RuntimeError("no simulation")
    monkeypatch.setattr(planner.scorer, "previous_run", fail)
    result = planner.plan(synthetic.straight_road(speed_mps=10.0), previous_xyh=STEADY)
    assert result.anchor_source.count("previous") == 1
    assert any(f.startswith("previous_motion_failed: RuntimeError") for f in result.fallbacks)
