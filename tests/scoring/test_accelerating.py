"""The accelerating-crosser hypothesis of rank mode (`robust.accelerating`): a hand-built crossing where a
car seen accelerating at t0 reaches the ego's road in time only if it keeps accelerating."""

from dataclasses import replace

import numpy as np
import pytest

from hybridplan.data.synthetic import AgentSpec, lane_from_center, make_scene, straight
from hybridplan.scene import AgentType, HISTORY_TIMES_S
from hybridplan.scoring import EPDMScorer, load_scoring_config
from hybridplan.scoring.robust import accelerating_crossers

from scoring_helpers import braking_plan, constant_speed_plan

EGO_MPS = 5.0
CAR_MPS, CAR_ACCEL = 3.0, 1.5
ON = ("robust.brake_lead.enabled=false", "robust.accelerating.enabled=true")


def scorer(*overrides: str) -> EPDMScorer:
    return EPDMScorer(load_scoring_config(overrides=list(overrides)), mode="rank")


def crossing(agent_type=AgentType.CAR, heading_rad=np.pi / 2, accel_seen=CAR_ACCEL):
    """Ego road along x (lane 1); lane 2 along +y at x = 20 m. A car 20 m short of the ego's road at
    3 m/s, accelerating at 1.5 m/s² (its recorded future and, with `accel_seen`, its history)."""
    ego_lane = lane_from_center(1, straight(-50.0, 150.0, 0.0))
    ys = np.linspace(-60.0, 60.0, 49)
    cross = lane_from_center(2, np.column_stack([np.full_like(ys, 20.0), ys]))
    start = (20.0, -20.0) if heading_rad > 0 else (20.0, 20.0)
    scene = make_scene("accelerating_crossing", [ego_lane, cross], (1,), straight(-50.0, 150.0, 0.0), EGO_MPS,
                       agents=[AgentSpec(start, heading_rad, CAR_MPS, CAR_ACCEL, agent_type)])
    return scene, with_history(scene.observation(), accel_seen)


def with_history(obs, accel_mps2: float):
    """`obs` with agent 0's history accelerating at `accel_mps2` up to its t0 state along its heading."""
    a = obs.agents
    t = np.asarray(HISTORY_TIMES_S)
    d = np.array([np.cos(a.heading_rad[0]), np.sin(a.heading_rad[0])])
    s = CAR_MPS * t + 0.5 * accel_mps2 * t ** 2
    hist = (a.xy_m[0][None] + s[:, None] * d)[None]
    agents = replace(a, history_xy_m=hist, history_heading_rad=np.full((1, len(t)), a.heading_rad[0]),
                     history_valid=np.ones((1, len(t)), dtype=bool))
    return replace(obs, agents=agents)


def test_the_rule_forecast_misses_the_accelerating_car_and_the_hypothesis_catches_it():
    scene, obs = crossing()
    plans = np.stack([constant_speed_plan(EGO_MPS), braking_plan(EGO_MPS, 2.0)])
    assert EPDMScorer(mode="eval").score(scene, plans).nc.tolist() == [0.0, 1.0]   # it really arrives in time
    assert scorer(ON[0]).score(obs, plans).nc.tolist() == [1.0, 1.0]               # at its t0 speed it does not
    assert scorer(*ON).score(obs, plans).nc.tolist() == [0.0, 1.0]
    ctx = scorer(*ON).context(obs)
    assert ctx.tracks.agent_index.tolist() == [0, 0] and ctx.tracks.probability.tolist() == [1.0, 0.0]
    y = ctx.tracks.xy_m[:, :, 1]
    np.testing.assert_allclose(y[0, -1], -20.0 + CAR_MPS * 4.0, atol=1e-6)         # the most likely row
    np.testing.assert_allclose(y[1, -1], -20.0 + CAR_MPS * 4.0 + 0.5 * CAR_ACCEL * 16.0, atol=0.05)


def test_the_seen_acceleration_is_clipped_to_the_configured_bounds():
    _, obs = crossing(accel_seen=0.0)
    ctx = scorer(*ON, "robust.accelerating.min_observed_mps2=-1", "robust.accelerating.min_mps2=0.5").context(obs)
    np.testing.assert_allclose(ctx.tracks.xy_m[1, -1, 1], -20.0 + CAR_MPS * 4.0 + 0.5 * 0.5 * 16.0, atol=0.05)
    _, obs = crossing(accel_seen=4.0)
    ctx = scorer(*ON, "robust.accelerating.max_mps2=1.0").context(obs)
    np.testing.assert_allclose(ctx.tracks.xy_m[1, -1, 1], -20.0 + CAR_MPS * 4.0 + 0.5 * 1.0 * 16.0, atol=0.05)


@pytest.mark.parametrize("case, rows", [
    ({}, [0]),                                                     # crossing, seen accelerating
    ({"heading_rad": -np.pi / 2}, [0]),                            # crossing from the other side
    ({"accel_seen": -1.0}, []),                                    # seen braking
    ({"agent_type": AgentType.PEDESTRIAN}, []),                    # not a vehicle
])
def test_which_agents_get_the_hypothesis(case, rows):
    _, obs = crossing(**case)
    ctx = scorer().context(obs)
    cfg = load_scoring_config(overrides=list(ON)).robust.accelerating
    assert accelerating_crossers(obs.agents, ctx.route, 60.0, cfg).tolist() == rows
    assert accelerating_crossers(obs.agents, ctx.route, 10.0, cfg).tolist() == []    # beyond reach


def test_a_vehicle_along_the_route_gets_no_hypothesis():
    ego_lane = lane_from_center(1, straight(-50.0, 150.0, 0.0))
    scene = make_scene("ahead", [ego_lane], (1,), straight(-50.0, 150.0, 0.0), EGO_MPS,
                       agents=[AgentSpec((15.0, 0.0), 0.0, CAR_MPS, CAR_ACCEL)])
    obs = with_history(scene.observation(), CAR_ACCEL)
    cfg = load_scoring_config(overrides=list(ON)).robust.accelerating
    assert accelerating_crossers(obs.agents, scorer().context(obs).route, 60.0, cfg).tolist() == []
    assert len(scorer(*ON).context(obs).tracks) == 1


def test_off_by_default_in_the_scoring_config_and_with_the_robust_rule_off():
    _, obs = crossing()
    assert len(scorer(ON[0]).context(obs).tracks) == 1
    assert len(scorer("robust.enabled=false", ON[1]).context(obs).tracks) == 1


def test_bad_bounds_are_rejected_with_the_keys_named():
    from hybridplan.config import ConfigError
    with pytest.raises(ConfigError, match="robust.accelerating.*min_mps2"):
        load_scoring_config(overrides=["robust.accelerating.min_mps2=3.0"])


def test_the_hypothesis_forecaster_shares_the_rule_forecasters_lanes_and_forecasts_as_a_fresh_one():
    from hybridplan.scoring.forecast import LaneFollowingForecaster

    _, obs = crossing()
    rule = LaneFollowingForecaster()
    fast = rule.with_acceleration(4.0, (0.5, 2.0))
    fresh = LaneFollowingForecaster(accel_gain=1.0, accel_time_s=4.0, accel_limits_mps2=(0.5, 2.0))
    a, b = fast.forecast(obs.agents, map_data=obs.map), fresh.forecast(obs.agents, map_data=obs.map)
    np.testing.assert_array_equal(a.xy_m, b.xy_m)
    assert fast == fresh and fast != rule
    assert len(rule._indices) == 1                   # the index the hypothesis built serves the rule forecaster too
