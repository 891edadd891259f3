"""Checks on real shared CommonRoad scenes: FCL against the shapely oracle, human futures, ranking."""

import numpy as np

from hybridplan.scoring.oracle import ShapelyCollisionChecker
from hybridplan.scoring.pdm import PDMClosedPlanner

from scoring_helpers import perturbed_plans

HUMAN_NC_DAC_MIN = 0.85
"""Measured 0.89 on these files and 0.91 on the test split (benchmarks/bench_scorer.py); most failures are the
spec's LQR lagging through tight, fast turns of the SUMO-simulated files (docs/scoring.md)."""
HUMAN_REPLAYED_NC_DAC_MIN = 0.94
"""The same futures replayed untracked (`sim.tracker: replay`): what the map and the boxes alone say. Measured
0.958 on these files and 0.973 on the test split; the rest are recorded boxes over the road edge."""


def test_fcl_and_shapely_oracle_agree_on_every_decision(scorer, real_scenes):
    rng = np.random.default_rng(7)
    oracle = ShapelyCollisionChecker(scorer.config.collision, scorer.config.ttc)
    picks = rng.choice(len(real_scenes), size=min(60, len(real_scenes)), replace=False)
    situations = collisions = ttc_hits = 0
    for i in picks:
        scene = real_scenes[i]
        inp = scorer.collision_inputs(scene, perturbed_plans(scene.truth.ego_future_xyh, rng))
        ctx = scorer.context(scene)
        a = scorer.checker.check(inp, ctx.agent_objects)
        b = oracle.check(inp)
        np.testing.assert_array_equal(a.first_step, b.first_step, err_msg=scene.scene_id)
        np.testing.assert_array_equal(a.kind, b.kind, err_msg=scene.scene_id)
        np.testing.assert_array_equal(a.nc, b.nc, err_msg=scene.scene_id)
        np.testing.assert_array_equal(a.ttc_step, b.ttc_step, err_msg=scene.scene_id)
        np.testing.assert_array_equal(a.ignored_agents, b.ignored_agents, err_msg=scene.scene_id)
        situations += len(a.nc)
        collisions += int((a.first_step >= 0).sum())
        ttc_hits += int((a.ttc == 0).sum())
    assert situations >= 1000
    assert collisions >= 100 and ttc_hits >= 100, (collisions, ttc_hits)


def test_human_futures_mostly_collision_free_and_on_road(scorer, real_scenes):
    ok = [float(t.nc[0] == 1 and t.dac[0] == 1) for t in (scorer.score_human(s) for s in real_scenes[::3])]
    assert np.mean(ok) >= HUMAN_NC_DAC_MIN, np.mean(ok)


def test_replayed_human_futures_stay_on_the_road(scorer, real_scenes):
    from hybridplan.scoring.audit import HumanAudit
    audit = HumanAudit(scorer.config)
    checks = [audit.check(s) for s in real_scenes[::3]]
    first = checks[0].replayed.states
    np.testing.assert_allclose(first.xy_m[0], first.reference_xy_m[0])
    ok = [float(c.replayed_ok) for c in checks]
    assert np.mean(ok) >= HUMAN_REPLAYED_NC_DAC_MIN, np.mean(ok)


def test_rank_mode_and_pdm_planner_on_real_observations(rank_scorer, scorer, real_scenes):
    planner = PDMClosedPlanner(scorer.config)
    judged = []
    for scene in real_scenes[::25]:
        obs = scene.observation()
        plan = planner.plan(obs)
        assert plan.shape == (8, 3) and np.all(np.isfinite(plan))
        table = rank_scorer.score(obs, np.stack([plan, np.zeros((8, 3))]))
        assert np.all(np.isfinite(table.epdms))
        judged.append(scorer.score(scene, plan[None]).epdms[0])
    assert np.mean(judged) > 0.5
