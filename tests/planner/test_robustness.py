"""Issue #15 regressions: reversing plans, ranking configs that validate but fool plan(), bad previous plans."""

from dataclasses import replace

import numpy as np
import pytest

from hybridplan import HybridPlanner
from hybridplan.config import ConfigError
from hybridplan.data import synthetic
from hybridplan.planner import IMPLAUSIBLE_RANK, PlausibilityStage, brake_in_lane_plan, plausible_plans
from hybridplan.scene import FUTURE_TIMES_S


@pytest.fixture(scope="module")
def planner():
    return HybridPlanner.from_config()


@pytest.fixture(scope="module")
def rule_planner():
    return HybridPlanner.from_config(overrides=["model.enabled=false"])


def shifted_map(scene, dy_m: float):
    """The scene with every lane moved `dy_m` sideways (the ego stays where it is)."""
    lanes = tuple(replace(lane, left_xy_m=lane.left_xy_m + [0.0, dy_m], right_xy_m=lane.right_xy_m + [0.0, dy_m],
                          center_xy_m=lane.center_xy_m + [0.0, dy_m]) for lane in scene.map.lanes)
    return replace(scene, map=replace(scene.map, lanes=lanes))


def _forward(t_s: np.ndarray, speed_mps: float = 10.0) -> np.ndarray:
    return np.column_stack([speed_mps * t_s, np.zeros_like(t_s), np.zeros_like(t_s)])


def test_plausibility_known_answers():
    scene = synthetic.straight_road()
    t = FUTURE_TIMES_S
    turn = np.linspace(0.0, np.pi / 2, 9)[1:]                      # a 90 deg left turn on a 10 m circle
    left = np.column_stack([10 * np.sin(turn), 10 * (1 - np.cos(turn)), turn])
    ends_behind = np.column_stack([-3.0 * t, np.zeros(8), np.full(8, np.pi)])   # turned round at 0.5 s
    flips = _forward(t)
    flips[3:, 2] = np.pi                                          # heading flips while still moving +x
    reverses = _forward(t)
    reverses[4:, 0] = [15.0, 12.0, 9.0, 6.0]                     # 20 m ahead, then backs up 3 m per 0.5 s
    nan = _forward(t)
    nan[2, 1] = np.nan
    plans = np.stack([_forward(t), np.zeros((8, 3)), left, ends_behind, flips, reverses, nan])
    got = plausible_plans(plans, scene, PlausibilityStage())
    assert got.tolist() == [True, True, True, False, False, False, False]


def test_brake_candidate_is_always_in_the_pool(planner):
    result = planner.plan(synthetic.straight_road(speed_mps=10.0))
    assert result.anchor_source[-1] == "brake" and result.plausible[-1]
    brake = result.candidates_xyh[-1]
    # 10 m/s, 3 m/s^2: 4.625 m at 0.5 s, standing from t = 10/3 s at 100/6 m
    assert brake[0, 0] == pytest.approx(4.625) and brake[-1, 0] == pytest.approx(100 / 6)
    np.testing.assert_allclose(brake[:, 1:], 0.0)
    np.testing.assert_allclose(brake, brake_in_lane_plan(synthetic.straight_road(speed_mps=10.0), 3.0))


@pytest.mark.parametrize("accel_mps2, decel_mps2", [(1.0, 3.0), (-2.0, 3.0), (-5.0, 5.0), (-12.0, 8.0)])
def test_the_brake_candidate_brakes_at_least_as_hard_as_the_ego(rule_planner, accel_mps2, decel_mps2):
    """3 m/s² at least; an ego already braking harder at t0 keeps its deceleration, up to 8 m/s²."""
    scene = synthetic.straight_road(speed_mps=10.0)
    accel = scene.ego.history_accel_mps2.copy()
    accel[-1] = accel_mps2
    scene = replace(scene, ego=replace(scene.ego, history_accel_mps2=accel))
    result = rule_planner.plan(scene)
    assert result.anchor_source[-1] == "brake"
    np.testing.assert_allclose(result.candidates_xyh[-1], brake_in_lane_plan(scene, decel_mps2))


@pytest.mark.parametrize("which", ["rule_planner", "planner"])
def test_a_reversing_plan_never_wins(which, request):
    """The issue's scene: the map shifted 3 m so the ego stands in the lane that runs against it. The
    route now starts on the aligned lane beside it (`LaneIndex.best_lane`), so the PDM proposals drive
    forward; whatever the pool, every implausible candidate ranks below every plausible one."""
    p = request.getfixturevalue(which)
    scene = shifted_map(synthetic.oncoming_lane(), -3.0).observation()
    result = p.plan(scene)
    pdm = np.array(result.anchor_source) == "pdm_closed"
    assert pdm.any() and result.plausible[pdm].all(), "the proposals follow the aligned lane"
    assert result.plausible[result.chosen_index]
    if (~result.plausible).any():
        assert result.ranking_scores[~result.plausible].max() < result.ranking_scores[result.plausible].min()
        assert np.all(result.ranking_scores[~result.plausible] == IMPLAUSIBLE_RANK)
    plan = result.trajectory_xyh
    assert plan[-1, 0] > 5.0 and np.all(np.diff(plan[:, 0]) > -0.5) and np.abs(plan[:, 2]).max() < 0.5


@pytest.mark.parametrize("scorer", ["true", "false"])
def test_only_implausible_proposals_leave_the_brake_candidate(scorer, monkeypatch):
    planner = HybridPlanner.from_config(overrides=["model.enabled=false", "smoother.enabled=false",
                                                   f"scorer.enabled={scorer}"])
    backwards = np.stack([np.column_stack([-2.0 * FUTURE_TIMES_S * k, np.zeros(8), np.full(8, np.pi)])
                          for k in (1, 2, 3)])
    monkeypatch.setattr(planner, "_fallback_proposals", lambda scene, fallbacks, forecast=None: (backwards, "pdm_closed"))
    scene = synthetic.straight_road(speed_mps=8.0)
    result = planner.plan(scene)
    assert result.plausible.tolist() == [False, False, False, True]
    assert result.chosen_index == 3 and result.anchor_source[3] == "brake"
    np.testing.assert_allclose(result.trajectory_xyh, brake_in_lane_plan(scene, 3.0))
    if scorer == "false":  # ranked by confidence alone: all 0, the first (backwards) candidate would win
        assert "implausible_winner_dropped: #0 (pdm_closed) drives backwards or flips heading; #3 (brake) taken" \
            in result.fallbacks


@pytest.mark.parametrize("override, key", [
    ("ranking.gates=[XX]", "ranking.gates"), ("ranking.gates=[nc]", "ranking.gates"),
    ("ranking.gates=[NC,NC]", "ranking.gates"), ("ranking.EP=.inf", "ranking.EP"), ("ranking.TTC=1e400", "ranking.TTC"),
    ("ranking.confidence=.nan", "ranking.confidence"), ("plausibility.max_backward_m=0", "plausibility.max_backward_m"),
    ("proposals.brake_max_decel_mps2=2.0", "proposals.brake_max_decel_mps2"),
])
def test_ranking_configs_that_would_fool_plan_are_rejected(override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        HybridPlanner.from_config(overrides=[override])


def test_all_zero_weights_are_rejected():
    zero = {"ranking": {m: 0.0 for m in ("EP", "TTC", "LK", "HC", "EC")}}
    with pytest.raises(ConfigError, match="ranking: .*at least one of EP"):
        HybridPlanner.from_config(overrides=zero)


@pytest.mark.parametrize("previous", [np.zeros((7, 3)), np.zeros((8, 2)), np.zeros(24), [["a"] * 3] * 8])
def test_previous_plan_of_wrong_shape_is_a_clear_error(planner, previous):
    with pytest.raises(ValueError, match="previous_xyh"):
        planner.plan(synthetic.straight_road(), previous_xyh=previous)


def test_previous_plans_must_match_the_scenes(planner):
    with pytest.raises(ValueError, match="2 plans for 1 scenes"):
        planner.plan_batch([synthetic.straight_road()], [None, None])


def test_non_finite_previous_plan_is_ignored_and_flagged(planner):
    scene = synthetic.stopped_car(distance_m=25.0, speed_mps=8.0)
    previous = np.column_stack([-4.0 + 4.0 * np.arange(1, 9), np.zeros(8), np.zeros(8)])
    previous[3, 0] = np.nan
    result = planner.plan(scene, previous_xyh=previous)
    assert any(f.startswith("previous_plan_ignored") for f in result.fallbacks)
    assert np.all(result.sub_scores["EC"] == 1.0)                 # EC without a previous plan
    assert "NC" in result.sub_scores and result.sub_scores["NC"][result.chosen_index] == 1.0
    assert not any(f.startswith("scorer_failed") for f in result.fallbacks)


def test_scoring_that_fails_with_the_previous_plan_keeps_the_gates(monkeypatch):
    planner = HybridPlanner.from_config(overrides=["smoother.enabled=false"])
    real = planner.scorer.score

    def fails_with_previous(scene, plans, previous=None, forecast=None, **kwargs):
        if previous is not None:
            raise RuntimeError("forced")
        return real(scene, plans, forecast=forecast, **kwargs)

    monkeypatch.setattr(planner.scorer, "score", fails_with_previous)
    scene = synthetic.stopped_car(distance_m=25.0, speed_mps=8.0)
    result = planner.plan(scene, previous_xyh=np.column_stack([4.0 * np.arange(1, 9), np.zeros(8), np.zeros(8)]))
    assert any(f.startswith("previous_plan_ignored") for f in result.fallbacks)
    assert not any(f.startswith("scorer_failed") for f in result.fallbacks)
    assert result.sub_scores["NC"][result.chosen_index] == 1.0
    assert result.trajectory_xyh[-1, 0] < 25.0 - 2.25 - 2.4 + 0.5   # still stops behind the car
