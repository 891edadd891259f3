"""Issue #12 in the planner: the model's learned sub-scores blended into the ranking, its forecasts in rank mode."""

import numpy as np
import pytest

from hybridplan import HybridPlanner
from hybridplan.config import ConfigError
from hybridplan.data import synthetic
from hybridplan.planner import GATES, WEIGHTED


def _rule_only(blend: str) -> HybridPlanner:
    return HybridPlanner.from_config(overrides=["model.enabled=false", f"learned.blend={blend}"])


def test_blend_known_answer():
    planner = _rule_only("{NC: 0.5, EP: 1.0}")
    ones = np.ones(3)
    sub = {m: ones.copy() for m in (*GATES, *WEIGHTED)}
    sub["NC"] = np.array([1.0, 1.0, 0.0])
    learned = {"NC": np.array([0.25, 1.0, 1.0]), "EP": np.array([1.0, 0.5, 1.0]), "DAC": np.array([0.0, 0.0, 0.0])}
    got = planner.blended(sub, learned)
    np.testing.assert_allclose(got["NC"], [0.5, 1.0, 0.0])       # sqrt(1 * 0.25); a rule 0 stays 0
    np.testing.assert_allclose(got["EP"], [1.0, 0.5, 1.0])       # blend 1: the learned score alone
    np.testing.assert_allclose(got["DAC"], 1.0)                  # not named: the rule alone
    rank = planner.ranking_score(sub, np.zeros(3), learned)
    w = {"EP": 5, "TTC": 5, "LK": 2, "HC": 2, "EC": 2}
    np.testing.assert_allclose(rank, [0.5, (16 - 5 * 0.5) / 16, 0.0])
    np.testing.assert_allclose(planner.ranking_score(sub, np.zeros(3)), [1.0, 1.0, 0.0]), "without learned scores"
    assert sum(w.values()) == 16


@pytest.mark.parametrize("blend, key", [("{XX: 0.5}", "XX"), ("{NC: 1.5}", "NC"), ("{EC: 0.5}", "EC")])
def test_blend_config_is_validated(blend, key):
    with pytest.raises(ConfigError, match=key):
        _rule_only(blend)


@pytest.fixture(scope="module")
def learned_planner():
    return HybridPlanner.from_config(overrides=["learned.blend={NC: 0.5, DAC: 0.5}", "learned.forecasts=true"])


def test_plan_ranks_with_the_models_scores_and_forecasts(learned_planner, monkeypatch):
    scene = synthetic.lead_vehicle_braking().observation()
    seen = {}
    real_score = learned_planner.scorer.score

    def spy(scene_, plans, previous=None, forecast=None, **kwargs):
        seen.setdefault("forecast", forecast)
        return real_score(scene_, plans, previous=previous, forecast=forecast, **kwargs)

    monkeypatch.setattr(learned_planner.scorer, "score", spy)
    result = learned_planner.plan(scene)
    m = len(result.candidates_xyh)
    assert result.learned_scores is not None and all(v.shape == (m,) for v in result.learned_scores.values())
    own = learned_planner.policy.run([scene])
    props = own.proposals[0]
    n = len(props.trajectories_xyh)
    np.testing.assert_allclose(result.learned_scores["NC"][:n], props.subscores["NC"], atol=1e-6)
    extra = own.subscores(0, result.candidates_xyh[n:])
    np.testing.assert_allclose(result.learned_scores["DAC"][n:], extra["DAC"], atol=1e-6)
    tracks = seen["forecast"]
    assert tracks is not None, "the model's forecasts go to the rank scorer"
    assert len(tracks) > len(scene.agents) and set(tracks.agent_index) == set(range(len(scene.agents)))
    expect = learned_planner.ranking_score(result.sub_scores, result.model_scores, result.learned_scores)
    np.testing.assert_allclose(result.ranking_scores[result.plausible], expect[result.plausible])


def test_learned_scores_off_leave_the_rule_ranking():
    planner = HybridPlanner.from_config(overrides=["learned.blend={}", "learned.forecasts=false"])
    result = planner.plan(synthetic.straight_road().observation())
    assert result.learned_scores is None
    np.testing.assert_allclose(result.ranking_scores[result.plausible],
                               planner.ranking_score(result.sub_scores, result.model_scores)[result.plausible])


def test_scorer_robust_block_is_merged_over_the_scoring_configs():
    def robust(*over):
        return HybridPlanner.from_config(overrides=["model.enabled=false", *over]).scorer.config.robust

    shipped = robust()
    assert shipped.enabled and not shipped.brake_lead.enabled and shipped.accelerating.enabled
    assert shipped.follower.enabled
    assert robust("scorer.robust.enabled=false").enabled is False
    own = robust("scorer.robust=null")                # configs/scoring.yaml's block as it is (PDM-Closed's)
    assert own.enabled and own.brake_lead.enabled and not own.accelerating.enabled and not own.follower.enabled
    assert robust("scorer.robust={}") == own
    with pytest.raises(ConfigError, match=r"planner.yaml: scorer\.robust: .*brake_leed: Extra inputs"):
        robust("scorer.robust.brake_leed.enabled=true")
    with pytest.raises(ConfigError, match=r"scorer\.robust: .*accelerating\.max_mps2"):
        robust("scorer.robust.accelerating.max_mps2=-1")
    with pytest.raises(ConfigError, match=r"scorer\.robust: .*robust keys .* got False"):
        robust("scorer.robust=false")                 # the block, not a bool


def test_robust_rule_for_the_model_candidates_only():
    """A queue (lead 13 m ahead at 10 m/s braking, a car standing beyond it): with
    `scorer.robust_model_candidates` the model's modes get the robust scorer's NC and TTC (a braking lead
    among the futures), every other candidate keeps the one-future scores."""
    from hybridplan.data.synthetic import AgentSpec, straight_road

    scene = straight_road(speed_mps=10.0, agents=[AgentSpec((18.0, 0.0), speed_mps=10.0, accel_mps2=-3.5),
                                                  AgentSpec((60.0, 0.0))]).observation()
    plain = HybridPlanner.from_config(overrides=["smoother.enabled=false"])
    mixed = HybridPlanner.from_config(overrides=["smoother.enabled=false", "scorer.robust_model_candidates=true"])
    a, b = plain.plan(scene), mixed.plan(scene)
    np.testing.assert_allclose(a.candidates_xyh, b.candidates_xyh)
    model = np.array([lab not in ("pdm_closed", "brake") for lab in b.anchor_source])
    assert model.sum() == 20
    robust = mixed.robust_scorer.score(scene, b.candidates_xyh[model])
    np.testing.assert_array_equal(b.sub_scores["NC"][model], robust.nc)
    np.testing.assert_array_equal(b.sub_scores["TTC"][model], robust.ttc)
    for name in ("NC", "TTC"):
        np.testing.assert_array_equal(b.sub_scores[name][~model], a.sub_scores[name][~model])
    assert np.any(robust.nc < a.sub_scores["NC"][model]), "the braking lead condemns a mode one future calls safe"
    assert plain.robust_scorer is None


def test_one_head_call_scores_the_whole_pool(monkeypatch):
    """The PDM and brake candidates are scored in the model pass beside its own modes: one sub-score head
    call per plan (the re-check of a smoothed plan adds one), with the scores of a separate call."""
    planner = HybridPlanner.from_config(overrides=["smoother.enabled=false"])
    net = planner.policy.net
    calls = []
    real = net.subscore_logits

    def counted(ctx, xy):
        calls.append(xy.shape[1])
        return real(ctx, xy)

    monkeypatch.setattr(net, "subscore_logits", counted)
    scene = synthetic.lead_vehicle_braking().observation()
    result = planner.plan(scene)
    m = len(result.candidates_xyh)
    assert calls == [m], "one call over all candidates"
    n = (np.asarray(result.anchor_source) != "pdm_closed").sum() - 1       # the model's modes (not the brake)
    alone = planner.policy.run([scene]).subscores(0, result.candidates_xyh[n:])
    for name, v in alone.items():
        np.testing.assert_allclose(result.learned_scores[name][n:], v, atol=1e-6)
