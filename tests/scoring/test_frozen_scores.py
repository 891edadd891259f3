"""The scorer gives exactly the scores it gave before it was made faster and consolidated (`frozen_scores.py`)."""

import numpy as np
import pytest

from hybridplan.scoring import EPDMScorer, load_scoring_config

from frozen_scores import FIXTURE, METRICS, load, table_values


CONTINUOUS = {"ep", "epdms", "progress_m", "ep_normaliser_m", "proposals"}
LAST_BITS = 1e-12
"""Gates, sub-scores in {0, 0.5, 1} and validity must be equal. Continuous values are equal bit for bit
on the machine that wrote the fixture (measured); another CPU's OpenBLAS kernels or numpy's SIMD
functions may move their last bits (a plan's simulated states already depend in the last bit on the
shape of the batch it is simulated in), so those are compared to 1e-12."""


def assert_same(got, want, name: str, msg: str) -> None:
    if name in CONTINUOUS:
        np.testing.assert_allclose(got, want, rtol=0, atol=LAST_BITS, err_msg=msg)
    else:
        np.testing.assert_array_equal(got, want, err_msg=msg)


@pytest.fixture(scope="module")
def cases():
    if not FIXTURE.is_file():
        pytest.fail(f"{FIXTURE} is missing")
    return load()


ONE_FUTURE_PER_AGENT = {"rank": ["robust.brake_lead.enabled=false"], "eval": []}
"""What the scorer judged before the robust rule: the forecaster's single future per agent (the rule keeps
every row of a single-hypothesis forecast; the braking lead is the one addition)."""


@pytest.mark.parametrize("mode", ["rank", "eval"])
def test_scores_equal_the_frozen_ones(cases, mode):
    compared = 0
    config = load_scoring_config(overrides=ONE_FUTURE_PER_AGENT[mode])
    for case in cases:
        scene = case["scene"].observation() if mode == "rank" else case["scene"]
        want = case["expected"]
        scorer = EPDMScorer(config, mode=mode)
        for when in ("cold", "warm"):
            got = table_values(scorer.score(scene, case["plans"], previous=case["previous"]))
            for m in METRICS:
                assert_same(got[m], want[f"{mode}_{when}"][m], m, f"{scene.scene_id} {mode} {when} {m}")
                compared += got[m].size
        assert_same(scorer.context(scene).proposals.poses_xyh, want[f"{mode}_proposals_xyh"], "proposals",
                    f"{scene.scene_id} {mode} proposals")
    assert len(cases) >= 20 and compared >= 20 * 2 * 35 * len(METRICS)


def test_robust_rule_off_gives_the_frozen_rank_scores(cases):
    scorer = EPDMScorer(load_scoring_config(overrides=["robust.enabled=false"]), mode="rank")
    for case in cases[::3]:
        got = table_values(scorer.score(case["scene"].observation(), case["plans"], previous=case["previous"]))
        for m in METRICS:
            assert_same(got[m], case["expected"]["rank_cold"][m], m, m)


def test_the_frozen_scenes_hold_collisions_ttc_hits_and_red_lights(cases):
    """What the comparison covers: candidates that collide, TTC hits, DAC and TLC failures, EC both ways."""
    for mode in ("rank", "eval"):
        tables = [c["expected"][f"{mode}_cold"] for c in cases]
        cat = {m: np.concatenate([t[m] for t in tables]) for m in METRICS}
        assert (cat["nc"] == 0).sum() >= 50 and (cat["ttc"] == 0).sum() >= 50, mode
        assert (cat["dac"] == 0).sum() >= 50 and (cat["tlc"] == 0).sum() >= 10, mode
        assert (cat["ec"] == 0).sum() >= 10 and (cat["ec"] == 1).sum() >= 100, mode
        assert 0 < (cat["epdms"] > 0.5).mean() < 1, mode
