"""The standing-follower hypothesis of rank mode (`robust.follower`): a hand-built queue where the car
standing behind the ego moves off and runs into an ego that creeps, the ego's fault by NAVSIM's rule."""

import numpy as np
import pytest

from hybridplan.data.synthetic import AgentSpec, lane_from_center, make_scene, straight
from hybridplan.scene import AgentType
from hybridplan.scoring import EPDMScorer, load_scoring_config
from hybridplan.scoring.robust import standing_followers

from scoring_helpers import constant_speed_plan

ON = ("robust.brake_lead.enabled=false", "robust.follower.enabled=true")
FOLLOWER_ACCEL = 1.0


def scorer(*overrides: str) -> EPDMScorer:
    return EPDMScorer(load_scoring_config(overrides=list(overrides)), mode="rank")


def queue(xy=(-7.5, 0.0), heading_rad=0.0, speed_mps=0.0, agent_type=AgentType.CAR, ego_mps=0.0):
    """The ego stands (`ego_mps`) on a straight lane; a car stands 7.5 m (centre to centre) behind it and,
    in its recorded future, moves off at 1 m/s² (it followed the recorded driver, who left)."""
    lane = lane_from_center(1, straight(-60.0, 150.0, 0.0))
    follower = AgentSpec(xy, heading_rad, speed_mps, FOLLOWER_ACCEL, agent_type)
    scene = make_scene("queue", [lane], (1,), straight(-60.0, 150.0, 0.0), ego_mps, agents=[follower])
    return scene, scene.observation()


def plans() -> np.ndarray:
    """Standing still, creeping at 0.2 m/s, moving off at 2 m/s²."""
    t = np.arange(1, 9) * 0.5
    off = np.column_stack([t ** 2, np.zeros(8), np.zeros(8)])
    return np.stack([np.zeros((8, 3)), constant_speed_plan(0.2), off])


def test_the_rule_forecast_keeps_the_follower_standing_and_the_hypothesis_moves_it_off():
    scene, obs = queue()
    assert EPDMScorer(mode="eval").score(scene, plans()).nc.tolist() == [1.0, 0.0, 1.0]   # the recorded future
    assert scorer(ON[0]).score(obs, plans()).nc.tolist() == [1.0, 1.0, 1.0]               # it stands in the forecast
    assert scorer(*ON).score(obs, plans()).nc.tolist() == [1.0, 0.0, 1.0]
    ctx = scorer(*ON).context(obs)
    assert ctx.tracks.agent_index.tolist() == [0, 0] and ctx.tracks.probability.tolist() == [1.0, 0.0]
    moving = np.maximum(np.arange(ctx.tracks.xy_m.shape[1]) * 0.1 - 0.5, 0.0)      # from start_s (0.5 s) on
    np.testing.assert_allclose(ctx.tracks.xy_m[1, :, 0], -7.5 + 0.5 * FOLLOWER_ACCEL * moving ** 2, atol=1e-9)
    np.testing.assert_allclose(ctx.tracks.speed_mps[1], FOLLOWER_ACCEL * moving, atol=1e-9)
    assert ctx.tracks.initial_speed_mps[1] == 0.0                                          # a stopped track


def test_the_follower_stands_until_start_s():
    _, obs = queue()
    ctx = scorer(*ON, "robust.follower.start_s=1.0").context(obs)
    t = np.arange(ctx.tracks.xy_m.shape[1]) * 0.1
    moving = np.maximum(t - 1.0, 0.0)
    np.testing.assert_allclose(ctx.tracks.xy_m[1, :, 0], -7.5 + 0.5 * FOLLOWER_ACCEL * moving ** 2, atol=1e-9)
    np.testing.assert_allclose(ctx.tracks.speed_mps[1], FOLLOWER_ACCEL * moving, atol=1e-9)


@pytest.mark.parametrize("case, rows", [
    ({}, [0]),
    ({"xy": (-11.0, 0.8)}, [0]),                              # further back, a little beside the line
    ({"xy": (-13.0, 0.0)}, []),                               # beyond max_behind_m
    ({"xy": (-7.5, 3.5)}, []),                                # in the next lane
    ({"xy": (12.0, 0.0)}, []),                                # ahead
    ({"heading_rad": np.pi}, []),                             # facing the other way
    ({"speed_mps": 2.0}, []),                                 # already moving
    ({"agent_type": AgentType.PEDESTRIAN}, []),               # not a vehicle
])
def test_which_agents_get_the_hypothesis(case, rows):
    _, obs = queue(**case)
    cfg = load_scoring_config(overrides=list(ON)).robust.follower
    assert standing_followers(obs.agents, 0.0, cfg).tolist() == rows


def test_only_while_the_ego_stands():
    """A moving ego, braked, creeps on in the tracked run; the row would fail every plan, so none is added."""
    cfg = load_scoring_config(overrides=list(ON)).robust.follower
    _, obs = queue()
    assert standing_followers(obs.agents, 0.1, cfg).tolist() == [0]
    assert standing_followers(obs.agents, 0.3, cfg).tolist() == []
    _, moving = queue(ego_mps=0.3)
    assert len(scorer(*ON).context(moving).tracks) == 1


def test_off_by_default_in_the_scoring_config_and_with_the_robust_rule_off():
    _, obs = queue()
    assert len(scorer(ON[0]).context(obs).tracks) == 1
    assert len(scorer("robust.enabled=false", ON[1]).context(obs).tracks) == 1


def test_bad_values_are_rejected_with_the_keys_named():
    from hybridplan.config import ConfigError
    with pytest.raises(ConfigError, match="robust.follower.*accel_mps2"):
        load_scoring_config(overrides=["robust.follower.accel_mps2=0"])
