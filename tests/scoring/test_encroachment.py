"""Post-encroachment time against crossing agents (rank mode): hand-built tracks with known gaps."""

import numpy as np
import pytest

from hybridplan.data.synthetic import AgentSpec, straight_road
from hybridplan.scene import AgentType
from hybridplan.scoring import AgentTracks, EPDMScorer
from hybridplan.scoring.config import CrossingConfig
from hybridplan.scoring.encroachment import crossing_gaps_s

from scoring_helpers import braking_plan, constant_speed_plan

DT_S = 0.1
T = np.arange(41) * DT_S
DISC_M = 1.8          # length = width: each body is one disc of this diameter


def ego_along_x(speed_mps: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """(1, 41, 2) centres and (1, 41) headings of an ego driving along x from the origin."""
    xy = np.stack([speed_mps * T, np.zeros_like(T)], axis=-1)[None]
    return xy, np.zeros((1, len(T)))


def tracks(xy: np.ndarray, heading_rad: float, speed_mps: float, valid: np.ndarray | None = None) -> AgentTracks:
    """One agent row of a square box (one disc) with the given centres (41, 2)."""
    n = len(T)
    return AgentTracks(np.array([int(AgentType.CAR)]), np.array([DISC_M]), np.array([DISC_M]), xy[None],
                       np.full((1, n), heading_rad), np.full((1, n), speed_mps),
                       np.ones((1, n), bool) if valid is None else valid[None])


def gaps(agent: AgentTracks, ignored=None, **cfg) -> float:
    xy, h = ego_along_x()
    return float(crossing_gaps_s(xy, h, DISC_M, DISC_M, agent, CrossingConfig(**cfg), DT_S, ignored)[0])


def crossing_at(x_m: float, t_cross_s: float) -> AgentTracks:
    """An agent driving along +y at 10 m/s through (x_m, 0) at t_cross_s."""
    return tracks(np.stack([np.full_like(T, x_m), 10.0 * (T - t_cross_s)], axis=-1), np.pi / 2, 10.0)


def test_the_gap_of_an_agent_crossing_ahead_is_the_smallest_step_difference_of_touching_discs():
    # ego centre (10 t_e, 0), agent (20, 10 (t_a - 1)); discs touch below 1.8 m: with u = 10 t_e - 20 and
    # w = 10 t_a - 10 integers, u² + w² < 3.24 holds at best for (-1, 1): t_e = 1.9 s, t_a = 1.1 s
    assert gaps(crossing_at(20.0, 1.0)) == pytest.approx(0.8)


def test_no_gap_where_the_ego_passes_first_or_follows_or_the_agent_stands():
    assert gaps(crossing_at(20.0, 3.0)) == np.inf                     # the ego is through before it comes
    lead = tracks(np.stack([30.0 + 10.0 * T, np.zeros_like(T)], axis=-1), 0.0, 10.0)
    assert gaps(lead) == np.inf                                       # same heading: TTC's, not a crossing
    standing = tracks(np.tile([20.0, 0.0], (len(T), 1)), np.pi / 2, 0.0)
    assert gaps(standing) == np.inf                                   # standing: NC's


def test_ignored_and_invalid_agents_do_not_count():
    agent = crossing_at(20.0, 1.0)
    assert gaps(agent, ignored=np.array([True])) == np.inf
    hidden = tracks(agent.xy_m[0], np.pi / 2, 10.0, valid=np.arange(len(T)) < 5)   # gone before the crossing
    assert gaps(hidden) == np.inf


def test_the_angle_threshold_decides_what_crosses():
    assert gaps(crossing_at(20.0, 1.0), min_angle_rad=1.6) == np.inf  # 90° is not above 1.6 rad


def test_the_rank_scorer_reports_the_gap_where_asked_and_the_eval_scorer_never():
    scene = straight_road(speed_mps=10.0, agents=[AgentSpec((20.0, -10.0), heading_rad=np.pi / 2, speed_mps=10.0)])
    plans = np.stack([constant_speed_plan(10.0), braking_plan(10.0, 4.0)])
    scorer = EPDMScorer(mode="rank")
    rank = scorer.score(scene.observation(), plans, crossing=True)
    assert rank.crossing_gap_s.shape == (2,)
    assert 0.0 < rank.crossing_gap_s[0] < 1.5                          # reaches x = 20 m 1 s after the agent
    assert rank.crossing_gap_s[1] == np.inf                            # stops 12.5 m on: never reaches it
    assert np.all(rank.nc == 1.0)                                      # no plan meets the forecast itself
    assert scorer.score(scene.observation(), plans).crossing_gap_s is None     # not asked for
    assert EPDMScorer(mode="eval").score(scene, plans).crossing_gap_s is None
    with pytest.raises(ValueError, match="rank-mode"):
        EPDMScorer(mode="eval").score(scene, plans, crossing=True)
