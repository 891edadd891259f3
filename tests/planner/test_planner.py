"""End-to-end planning on synthetic and real scenes; each fallback forced; config validation."""

from dataclasses import replace

import numpy as np
import pytest

from hybridplan import HybridPlanner
from hybridplan.config import ConfigError
from hybridplan.data import synthetic
from hybridplan.planner import CrossingPenalty, PlanResult


ALWAYS_SMOOTH = "smoother.skip_comfortable=false"
"""The smoother runs on every winner, a comfortable one too (the tests of its fallbacks plan easy scenes)."""


@pytest.fixture(scope="module")
def planner():
    return HybridPlanner.from_config()


def _check(result: PlanResult):
    assert result.trajectory_xyh.shape == (8, 3)
    assert np.all(np.isfinite(result.trajectory_xyh))
    m = len(result.candidates_xyh)
    assert result.candidates_xyh.shape == (m, 8, 3) and result.anchors_xyh.shape == (m, 8, 3)
    assert 0 <= result.chosen_index < m
    assert result.ranking_scores.argmax() == result.chosen_index
    assert {"model", "scoring", "smoothing", "total"} <= set(result.timings_ms)


@pytest.mark.parametrize("name", list(synthetic.ALL_BUILDERS))
def test_plans_every_synthetic_scene(planner, name):
    scene = synthetic.ALL_BUILDERS[name]()
    result = planner.plan(scene)
    _check(result)
    assert result.proposal_source == "model"
    assert result.anchor_source.count("static") == 16 and result.anchor_source.count("pdm_closed") == 15
    assert {"bev", "objects", "map", "command"} <= set(result.anchor_source)


def test_plans_real_scenes_without_truth(planner, real_scenes):
    for scene in real_scenes[::20]:
        result = planner.plan(scene.observation())
        _check(result)
        assert not any(f.startswith("model") for f in result.fallbacks)


def test_stops_for_a_stopped_car(planner):
    scene = synthetic.stopped_car(distance_m=25.0, speed_mps=8.0)
    result = planner.plan(scene)
    assert result.sub_scores["NC"][result.chosen_index] == 1.0
    # the plan ends behind the stopped car's rear bumper (car centre 25 m, length 4.5 m, ego half-length 2.4 m)
    assert result.trajectory_xyh[-1, 0] < 25.0 - 2.25 - 2.4 + 0.5


def test_plan_batch_matches_plan(planner, real_scenes):
    scenes = list(real_scenes[:3])
    batch = planner.plan_batch(scenes)
    for scene, res in zip(scenes, batch):
        planner.smoother.reset()
        single = planner.plan(scene)
        np.testing.assert_allclose(res.raw_trajectory_xyh, single.raw_trajectory_xyh, atol=1e-4)


def test_model_failure_falls_back_to_pdm(monkeypatch):
    planner = HybridPlanner.from_config()

    def boom(scenes, **kwargs):
        raise RuntimeError("forced")

    monkeypatch.setattr(planner.policy, "run", boom)
    result = planner.plan(synthetic.straight_road())
    _check(result)
    assert result.proposal_source == "pdm_closed"
    assert any(f.startswith("model_failed: RuntimeError: forced") for f in result.fallbacks)


def test_missing_checkpoint_falls_back(tmp_path):
    planner = HybridPlanner.from_config(overrides=[f"model.checkpoint={tmp_path / 'none.pt'}"])
    result = planner.plan(synthetic.straight_road())
    _check(result)
    assert result.proposal_source == "pdm_closed"
    assert any(f.startswith("model_unavailable") for f in result.fallbacks)


def test_non_finite_model_output_falls_back(monkeypatch):
    planner = HybridPlanner.from_config()
    real = planner.policy.run

    def nan_props(scenes, **kwargs):
        out = real(scenes, **kwargs)
        out.proposals = [replace(p, trajectories_xyh=np.full_like(p.trajectories_xyh, np.nan)) for p in out.proposals]
        return out

    monkeypatch.setattr(planner.policy, "run", nan_props)
    result = planner.plan(synthetic.straight_road())
    _check(result)
    assert "model_output_not_finite" in result.fallbacks
    assert result.learned_scores is None, "the fallback pool is ranked by the rules alone"
    assert not any(f.startswith("learned_scores_failed") for f in result.fallbacks)


def test_smoother_failure_keeps_raw_winner(monkeypatch):
    planner = HybridPlanner.from_config(overrides=[ALWAYS_SMOOTH])

    def boom(*a, **k):
        raise RuntimeError("forced")

    monkeypatch.setattr(planner.smoother, "smooth", boom)
    result = planner.plan(synthetic.straight_road())
    assert not result.smoothed
    np.testing.assert_array_equal(result.trajectory_xyh, result.raw_trajectory_xyh)
    assert any(f.startswith("smoother_failed") for f in result.fallbacks)


def test_smoothing_that_makes_things_worse_is_rejected(monkeypatch):
    planner = HybridPlanner.from_config(overrides=[ALWAYS_SMOOTH])
    real = planner.smoother.smooth

    def off_road(xyh, ego, dt_s=None):
        res = real(xyh, ego, dt_s)
        bad = res.xyh.copy()
        bad[:, 1] += np.linspace(1.0, 12.0, len(bad))  # drifts off the road
        return replace(res, xyh=bad)

    monkeypatch.setattr(planner.smoother, "smooth", off_road)
    result = planner.plan(synthetic.straight_road(n_lanes=1))
    assert not result.smoothed
    assert any(f.startswith("smoothing_rejected") for f in result.fallbacks)


def test_scorer_failure_uses_model_confidence(monkeypatch):
    planner = HybridPlanner.from_config()

    def boom(*a, **k):
        raise RuntimeError("forced")

    monkeypatch.setattr(planner.scorer, "score", boom)
    result = planner.plan(synthetic.straight_road())
    _check(result)
    assert result.chosen_index == int(np.argmax(result.model_scores))
    assert any(f.startswith("scorer_failed") for f in result.fallbacks)


def test_all_unsafe_takes_least_bad_and_flags():
    planner = HybridPlanner.from_config()
    # the only lane lies 30 m to the left: every candidate leaves the drivable area (DAC 0)
    lane = synthetic.lane_from_center(1, synthetic.straight(-50.0, 150.0, 30.0))
    scene = synthetic.make_scene("off_map", [lane], (1,), synthetic.straight(-50.0, 150.0, 0.0))
    result = planner.plan(scene)
    _check(result)
    assert result.unsafe
    assert any(f.startswith("all_candidates_unsafe") for f in result.fallbacks)


def test_least_bad_puts_nc_first_then_map_gates_then_the_weighted_score(planner):
    """Every candidate fails a gate: one that collides loses to one that leaves the drivable area and
    the driving direction (NC first); a static-object hit (NC 0.5) sits between; among candidates that
    pass NC, more map gates passed beats a better weighted score, and the weighted score breaks ties."""
    def sub(nc, dac, ddc, ep):
        return dict(NC=nc, DAC=dac, DDC=ddc, TLC=1.0, EP=ep, TTC=1.0, LK=1.0, HC=1.0, EC=1.0)

    rows = [sub(0.0, 1.0, 1.0, 1.0),     # collides, on the road, fastest
            sub(1.0, 0.0, 0.0, 0.2),     # no collision, off the road and against the direction
            sub(0.5, 1.0, 1.0, 1.0),     # hits a static object
            sub(1.0, 0.0, 1.0, 0.1),     # no collision, off the road only, slowest
            sub(1.0, 0.0, 1.0, 0.3)]     # the same, faster
    table = {m: np.array([r[m] for r in rows]) for m in rows[0]}
    score = planner.least_bad_score(table, np.zeros(len(rows)))
    assert list(np.argsort(-score)) == [4, 3, 1, 2, 0]


def test_stages_can_be_switched_off():
    planner = HybridPlanner.from_config(overrides=["model.enabled=false", "smoother.enabled=false"])
    result = planner.plan(synthetic.straight_road())
    _check(result)
    assert result.proposal_source == "pdm_closed" and not result.smoothed
    assert planner.policy is None and planner.smoother is None


@pytest.mark.parametrize("override, key", [
    ("ranking.foo=1", "ranking.foo"), ("ranking.EP=-1", "ranking.EP"),
    ("model.denoising_steps=9", "model.denoising_steps"), ("smoother.enabled=maybe", "smoother.enabled"),
    ("proposals.previous_blend_s=[2.0, 0.0]", "proposals.previous_blend_s"),
])
def test_config_errors_name_the_key(override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        HybridPlanner.from_config(overrides=[override])


def test_config_file_error_names_the_file(tmp_path):
    bad = tmp_path / "planner.yaml"
    bad.write_text("model:\n  enabled: true\n  chekpoint: x.pt\n")
    with pytest.raises(ConfigError, match="planner.yaml: model.chekpoint"):
        HybridPlanner.from_config(bad)


def test_previous_plan_enters_the_ranking_through_ec(planner):
    scene = synthetic.straight_road(speed_mps=10.0)
    alone = planner.plan(scene)
    assert np.all(alone.sub_scores["EC"] == 1.0)          # no previous plan: EC is 1 for every candidate
    # made 0.5 s ago at 10 m/s, seen from the current ego frame: it started 5 m behind
    steady = np.column_stack([-5.0 + 5.0 * np.arange(1, 9), np.zeros(8), np.zeros(8)])
    with_prev = planner.plan(scene, previous_xyh=steady)
    ec = with_prev.sub_scores["EC"]
    assert ec.min() == 0.0 and ec.max() == 1.0             # it now separates consistent from inconsistent plans
    assert ec[with_prev.chosen_index] == 1.0


def _count_smoother_calls(planner, monkeypatch) -> list:
    """A list that grows by one at each call of the planner's smoother (which still runs)."""
    calls = []
    real = planner.smoother.smooth
    monkeypatch.setattr(planner.smoother, "smooth", lambda *a, **k: calls.append(1) or real(*a, **k))
    return calls


def test_a_comfortable_winner_is_left_unsmoothed(monkeypatch):
    planner = HybridPlanner.from_config()
    calls = _count_smoother_calls(planner, monkeypatch)
    result = planner.plan(synthetic.straight_road())   # cruising on a straight road: HC and EC pass
    assert result.sub_scores["HC"][result.chosen_index] == 1.0 and result.sub_scores["EC"][result.chosen_index] == 1.0
    assert not result.smoothed and not calls
    np.testing.assert_array_equal(result.trajectory_xyh, result.raw_trajectory_xyh)
    assert "smoothing_skipped: the raw winner passes HC and EC" in result.fallbacks


def test_an_uncomfortable_winner_is_smoothed(monkeypatch):
    planner = HybridPlanner.from_config()
    calls = _count_smoother_calls(planner, monkeypatch)
    # braking at 6 m/s² from 23 to 14 m/s in the last 1.5 s, beyond HC's 4.05 m/s²: with that history no
    # candidate passes HC, so the winner goes through the smoother
    scene = synthetic.straight_road(speed_mps=14.0)
    t = np.array([-1.5, -1.0, -0.5, 0.0])
    ego = replace(scene.ego, history_xy_m=np.column_stack([14.0 * t + 3.0 * t ** 2, np.zeros(4)]),
                  history_speed_mps=14.0 - 6.0 * t, history_accel_mps2=np.full(4, -6.0))
    result = planner.plan(replace(scene, ego=ego))
    assert result.sub_scores["HC"][result.chosen_index] < 1.0
    assert not any(f.startswith("smoothing_skipped") for f in result.fallbacks)
    assert len(calls) == 1


def test_the_crossing_penalty_scales_the_ranking_by_the_post_encroachment_time(planner):
    from hybridplan.planner import METRICS, PET, CrossingPenalty

    pet = np.array([0.0, 1.0, 2.0, np.inf])
    assert CrossingPenalty(weight=0.3, horizon_s=2.0).factor(pet) == pytest.approx([0.7, 0.85, 1.0, 1.0])
    assert CrossingPenalty(weight=1.0, horizon_s=4.0).factor(pet) == pytest.approx([0.0, 0.25, 0.5, 1.0])
    sub = {m: np.ones(4) for m in METRICS}
    sub[PET] = pet
    shipped = planner.config.ranking.crossing
    assert planner.ranking_score(sub, np.zeros(4)) == pytest.approx(shipped.factor(pet))


def test_plans_through_a_crossing_agents_path_rank_lower_by_the_factor():
    crossing = synthetic.AgentSpec((20.0, -10.0), heading_rad=np.pi / 2, speed_mps=10.0)
    scene = synthetic.straight_road(speed_mps=10.0, agents=[crossing])
    rule_half = ["model.enabled=false"]
    planner = HybridPlanner.from_config(overrides=rule_half)
    with_pet = planner.plan(scene)
    without = HybridPlanner.from_config(overrides=[*rule_half, "ranking.crossing.weight=0"]).plan(scene)
    pet = with_pet.sub_scores["PET"]
    assert "PET" not in without.sub_scores                  # weight 0: the scorer is not asked for the gaps
    assert np.isfinite(pet).any() and (pet < planner.config.ranking.crossing.horizon_s).any()
    assert with_pet.ranking_scores == pytest.approx(without.ranking_scores * planner.config.ranking.crossing.factor(pet))


def test_plans_crossing_an_entry_lane_after_its_earliest_entering_car_rank_lower_by_the_factor():
    scene = synthetic.entry_crossing(speed_mps=5.0)
    rule_half = ["model.enabled=false", "ranking.crossing.weight=0"]
    with_entry = HybridPlanner.from_config(overrides=[*rule_half, "ranking.entering.weight=0.3"]).plan(scene)
    without = HybridPlanner.from_config(overrides=[*rule_half, "ranking.entering.weight=0"]).plan(scene)
    gap = with_entry.sub_scores["PETe"]
    assert "PETe" not in without.sub_scores                 # weight 0: the scorer is not asked for the gaps
    assert np.isfinite(gap).any() and not np.isfinite(gap).all()
    factor = CrossingPenalty(weight=0.3).factor(gap)
    assert with_entry.ranking_scores == pytest.approx(without.ranking_scores * factor)
