"""Several futures per agent in rank mode: hypothesis rows, the robust rule, the per-scene forecast input."""

from dataclasses import replace

import numpy as np
import pytest

from hybridplan.data.synthetic import AgentSpec, lane_from_center, make_scene, straight, straight_road
from hybridplan.scene import AgentType
from hybridplan.scoring import AgentTracks, EPDMScorer, load_scoring_config, tracks_from_modes
from hybridplan.scoring.robust import braking_leads

from scoring_helpers import braking_plan, constant_speed_plan

T = np.arange(41) * 0.1
SPEED_MPS = 10.0


def scorer(*overrides: str) -> EPDMScorer:
    return EPDMScorer(load_scoring_config(overrides=list(overrides)), mode="rank")


def queue(lead_decel_mps2: float = 3.5, stopped_ahead: bool = True):
    """The ego at 10 m/s behind a lead at 10 m/s, 13.35 m bumper to bumper, whose recorded future brakes to
    a stop behind a car standing 42 m ahead of it (a queue); the lane-following forecast keeps the lead at
    10 m/s, through the standing car."""
    agents = [AgentSpec((18.0, 0.0), speed_mps=SPEED_MPS, accel_mps2=-lead_decel_mps2)]
    if stopped_ahead:
        agents.append(AgentSpec((60.0, 0.0)))
    return straight_road(speed_mps=SPEED_MPS, agents=agents)


def junction(lead_speed_mps: float = SPEED_MPS):
    """A lane into a junction lane at x = 30 m (an intersection lane) and out again; the lead at 18 m."""
    lanes = [lane_from_center(1, straight(-50.0, 30.0, 0.0), successors=(2,)),
             lane_from_center(2, straight(30.0, 45.0, 0.0, 8), successors=(3,), predecessors=(1,)),
             lane_from_center(3, straight(45.0, 150.0, 0.0), predecessors=(2,))]
    return make_scene("junction", lanes, (1, 2, 3), straight(-50.0, 150.0, 0.0), SPEED_MPS,
                      agents=[AgentSpec((18.0, 0.0), speed_mps=lead_speed_mps)], intersection_ids=frozenset({2}))


def lead_modes(scene, brake_probability: float, brake_decel_mps2: float = 6.0):
    """The lead's two modes: keeps its speed (1 - p), brakes hard to a stop (p)."""
    x0 = float(scene.agents.xy_m[0, 0])
    tt = np.minimum(T, SPEED_MPS / brake_decel_mps2)
    keep = np.column_stack([x0 + SPEED_MPS * T, np.zeros(41)])
    brake = np.column_stack([x0 + SPEED_MPS * tt - 0.5 * brake_decel_mps2 * tt ** 2, np.zeros(41)])
    return tracks_from_modes(scene.agents, np.array([0]), np.stack([keep, brake])[None], np.zeros((1, 2, 41)),
                             np.array([[1.0 - brake_probability, brake_probability]]))


def test_queue_fast_plan_safe_under_the_rule_forecast_alone_but_not_under_the_robust_rule():
    scene = queue()
    obs = scene.observation()
    plans = np.stack([constant_speed_plan(SPEED_MPS), braking_plan(SPEED_MPS, 3.5)])
    judged = EPDMScorer(mode="eval").score(scene, plans)
    assert judged.nc.tolist() == [0.0, 1.0]                         # what really happens: the lead stops
    alone = scorer("robust.brake_lead.enabled=false").score(obs, plans)
    assert alone.nc.tolist() == [1.0, 1.0] and alone.ttc.tolist() == [1.0, 1.0]   # forecast: it keeps going
    robust = scorer().score(obs, plans)
    assert robust.nc.tolist() == [0.0, 1.0] and robust.ttc[0] == 0.0
    assert robust.epdms[1] > robust.epdms[0] == 0.0
    ctx = scorer().context(obs)
    assert ctx.tracks.agent_index.tolist() == [0, 1, 0]             # the lead, the standing car, the lead braking
    assert ctx.tracks.probability.tolist() == [1.0, 1.0, 0.0]       # the braking lead: a constructed row
    assert scorer("robust.enabled=false").score(obs, plans).nc.tolist() == [1.0, 1.0]


def with_braking_history(obs, row: int, decel_mps2: float):
    """`obs` with agent `row`'s history braking at `decel_mps2` up to its t0 state (straight along +x)."""
    a = obs.agents
    times = np.array([-1.5, -1.0, -0.5, 0.0])
    v0 = float(np.linalg.norm(a.velocity_mps[row]))
    hist = np.repeat(a.xy_m[:, None], 4, axis=1).copy()
    hist[row, :, 0] = a.xy_m[row, 0] + v0 * times - 0.5 * decel_mps2 * times ** 2
    valid = np.zeros((len(a), 4), dtype=bool)
    valid[:, -1] = True
    valid[row] = True
    agents = replace(a, history_xy_m=hist, history_heading_rad=np.repeat(a.heading_rad[:, None], 4, axis=1),
                     history_valid=valid)
    return replace(obs, agents=agents)


def test_queue_lead_seen_braking_is_forecast_to_stop_with_the_observed_acceleration():
    obs = with_braking_history(queue(stopped_ahead=False).observation(), 0, 3.5)
    plans = np.stack([constant_speed_plan(SPEED_MPS), braking_plan(SPEED_MPS, 3.5)])
    steady = scorer("robust.enabled=false", "forecast.accel_gain=0.0").score(obs, plans)
    assert steady.nc.tolist() == [1.0, 1.0]                          # the t0 speed: the lead keeps going
    assert scorer("robust.enabled=false").score(queue(stopped_ahead=False).observation(), plans).nc.tolist() == [
        1.0, 1.0]                                                    # no history, no acceleration seen
    for time_s in (2.0, 4.0):                                        # the default keeps the braking for 2 s
        kept = scorer("robust.enabled=false", f"forecast.accel_time_s={time_s}").score(obs, plans)
        assert kept.nc.tolist() == [0.0, 1.0], time_s               # it brakes as seen: the fast plan hits it


def test_braking_lead_triggers_junction_queue_or_always():
    fast = constant_speed_plan(SPEED_MPS)[None]
    assert scorer().score(queue(stopped_ahead=False).observation(), fast).nc[0] == 1.0   # open road: no hypothesis
    assert scorer("robust.brake_lead.trigger=always").score(queue(stopped_ahead=False).observation(), fast).nc[0] == 0.0
    assert scorer().score(junction().observation(), fast).nc[0] == 0.0                    # approaching a junction
    # a lead already stopped is no braking lead (its forecast already stands)
    assert len(scorer().context(junction(lead_speed_mps=0.0).observation()).tracks) == 1


def test_braking_lead_is_the_most_likely_path_retimed_to_a_stop():
    obs = queue().observation()
    ctx = scorer().context(obs)
    lead = ctx.tracks.subset(ctx.tracks.probability == 0.0)
    assert len(lead) == 1
    decel = scorer().config.robust.brake_lead.decel_mps2
    tt = np.minimum(T, SPEED_MPS / decel)
    np.testing.assert_allclose(lead.xy_m[0, :, 0], 18.0 + SPEED_MPS * tt - 0.5 * decel * tt ** 2, atol=1e-9)
    np.testing.assert_allclose(lead.xy_m[0, :, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(lead.speed_mps[0, 1:], np.maximum(SPEED_MPS - decel * (T[1:] - 0.05), 0.0),
                               atol=decel * 0.05 + 1e-9)
    assert lead.initial_speed_mps[0] == SPEED_MPS                   # not a stopped track: a rear-end is at fault
    likely = ctx.likely_tracks.subset(np.array([0]))
    assert np.all(lead.xy_m[0, :, 0] <= likely.xy_m[0, :, 0] + 1e-12)


def test_which_agents_get_a_braking_lead():
    specs = [AgentSpec((30.0, 0.0), speed_mps=8.0),                          # 0 ahead in the ego lane: yes
             AgentSpec((-20.0, 0.0), speed_mps=8.0),                         # 1 behind: no
             AgentSpec((30.0, 3.5), speed_mps=8.0),                          # 2 ahead, next lane (3.5 m): no
             AgentSpec((40.0, 0.0), speed_mps=0.5),                          # 3 slower than min_speed_mps: no
             AgentSpec((50.0, 0.0), heading_rad=np.pi, speed_mps=8.0),       # 4 oncoming: no
             AgentSpec((25.0, 1.0), speed_mps=1.5, type=AgentType.PEDESTRIAN),  # 5 pedestrian: no
             AgentSpec((35.0, -1.0), speed_mps=6.0, type=AgentType.BICYCLE),    # 6 bicycle ahead: yes
             AgentSpec((250.0, 0.0), speed_mps=8.0)]                         # 7 beyond the reach: no
    obs = straight_road(speed_mps=SPEED_MPS, agents=specs).observation()
    rank = scorer()
    ctx = rank.context(obs)
    cfg = rank.config.robust.brake_lead.model_copy(update={"trigger": "always"})
    reach = max(SPEED_MPS, obs.speed_limit_mps) * 4.0 + obs.ego.length_m
    leads = braking_leads(ctx.likely_tracks, ctx.geom, ctx.route, 0.0, reach, cfg, 0.1)
    assert leads.agent_index.tolist() == [0, 6]
    assert np.all(leads.probability == 0.0)
    wide = cfg.model_copy(update={"max_lateral_offset_m": 4.0})
    assert braking_leads(ctx.likely_tracks, ctx.geom, ctx.route, 0.0, reach, wide, 0.1).agent_index.tolist() == [0, 2, 6]
    # the default trigger: both run into a slower road user ahead (the bicycle, the crawling car 3)
    assert ctx.tracks.agent_index.tolist() == [0, 1, 2, 3, 4, 5, 6, 7, 0, 6]


def test_forecast_modes_below_the_threshold_are_ignored_and_the_worst_above_counts():
    scene = queue(lead_decel_mps2=0.0)
    obs = scene.observation()
    fast = constant_speed_plan(SPEED_MPS)[None]
    modes_only = "robust.brake_lead.enabled=false"
    for p_brake, threshold, nc in ((0.05, 0.1, 1.0), (0.05, 0.01, 0.0), (0.3, 0.1, 0.0), (0.3, 0.5, 1.0)):
        rank = scorer(modes_only, f"robust.min_probability={threshold}")
        table = rank.score(obs, fast, forecast=lead_modes(obs, p_brake))
        assert table.nc[0] == nc, (p_brake, threshold)
    # the most likely row of each agent is kept whatever its probability
    ctx = scorer(modes_only, "robust.min_probability=0.9").context(obs, lead_modes(obs, 0.4))
    assert ctx.tracks.probability.tolist() == [0.6, 1.0]


def test_reference_proposals_follow_the_most_likely_future():
    obs = queue(lead_decel_mps2=0.0).observation()
    likely_only = tracks_from_modes(obs.agents, np.array([0]), lead_modes(obs, 0.3).xy_m[None, :1],
                                    np.zeros((1, 1, 41)), np.array([[0.7]]))
    a = scorer().context(obs, lead_modes(obs, 0.3)).proposals.poses_xyh
    b = scorer().context(obs, likely_only).proposals.poses_xyh
    np.testing.assert_array_equal(a, b)
    # and so do they without a given forecast, braking lead or not: the proposals do not crawl
    np.testing.assert_array_equal(scorer().context(obs).proposals.poses_xyh,
                                  scorer("robust.enabled=false").context(obs).proposals.poses_xyh)
    braking = tracks_from_modes(obs.agents, np.array([0]), lead_modes(obs, 0.3).xy_m[None, 1:],
                                np.zeros((1, 1, 41)), np.array([[1.0]]))
    assert not np.array_equal(a, scorer().context(obs, braking).proposals.poses_xyh)


def test_a_given_forecast_replaces_the_rule_forecast_of_the_agents_it_covers():
    specs = [AgentSpec((30.0, 0.0), speed_mps=8.0), AgentSpec((20.0, 3.5), speed_mps=9.0)]
    obs = straight_road(speed_mps=SPEED_MPS, agents=specs).observation()
    rank = scorer("robust.brake_lead.enabled=false")
    rule = rank.context(obs).tracks
    modes = np.stack([rule.xy_m[1] + [0.0, 0.5 * k] for k in range(3)])[None]
    given = tracks_from_modes(obs.agents, np.array([1]), modes, np.zeros((1, 3, 41)), np.array([[0.5, 0.3, 0.2]]))
    ctx = rank.context(obs, given)
    assert ctx.tracks.agent_index.tolist() == [0, 1, 1, 1]
    np.testing.assert_array_equal(ctx.tracks.xy_m[0], rule.xy_m[0])      # uncovered: the rule forecaster's
    np.testing.assert_array_equal(ctx.tracks.xy_m[1:], given.xy_m)
    np.testing.assert_array_equal(ctx.likely_tracks.xy_m, np.stack([rule.xy_m[0], given.xy_m[0]]))
    # the context cache keys on the forecast object
    assert rank.context(obs, given) is ctx and rank.context(obs) is not ctx
    same_values = AgentTracks(*(getattr(given, f) for f in ("type", "length_m", "width_m", "xy_m", "heading_rad",
                                                            "speed_mps", "valid", "agent_index", "probability")))
    assert rank.context(obs, same_values) is not ctx


def test_the_rule_forecast_given_back_scores_exactly_as_no_forecast():
    scene = straight_road(speed_mps=SPEED_MPS, agents=[AgentSpec((25.0, 0.0), speed_mps=6.0),
                                                        AgentSpec((10.0, 3.5), speed_mps=12.0)])
    obs = scene.observation()
    plans = np.stack([constant_speed_plan(v, y) for v in (6.0, 10.0, 14.0) for y in (0.0, 1.5, 3.5)])
    rank = scorer()
    given = rank.context(obs).likely_tracks
    a, b = rank.score(obs, plans), scorer().score(obs, plans, forecast=given)
    for m in ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc", "ec", "epdms"):
        np.testing.assert_array_equal(a.metric(m), b.metric(m), err_msg=m)
    assert 0 < a.nc.sum() < len(plans)


def test_bad_forecasts_are_rejected_with_the_field_named():
    obs = queue().observation()
    rank = scorer()
    good = lead_modes(obs, 0.2)
    with pytest.raises(ValueError, match="agent_index"):
        rank.context(obs, AgentTracks(good.type, good.length_m, good.width_m, good.xy_m, good.heading_rad,
                                      good.speed_mps, good.valid, good.agent_index + 5, good.probability))
    with pytest.raises(ValueError, match="forecast.xy_m"):
        rank.context(obs, AgentTracks(good.type, good.length_m, good.width_m, good.xy_m[:, :9], good.heading_rad[:, :9],
                                      good.speed_mps[:, :9], good.valid[:, :9]))
    with pytest.raises(ValueError, match="only rank mode"):
        EPDMScorer(mode="eval").score(queue(), constant_speed_plan(SPEED_MPS)[None], forecast=good)
    with pytest.raises(ValueError, match="agent_rows"):
        tracks_from_modes(obs.agents, np.array([3]), good.xy_m[None], good.heading_rad[None], np.array([[0.8, 0.2]]))
    with pytest.raises(ValueError, match="probability"):
        tracks_from_modes(obs.agents, np.array([0]), good.xy_m[None], good.heading_rad[None], np.array([[1.5, 0.2]]))
    with pytest.raises(ValueError, match="AgentTracks.valid"):
        AgentTracks(good.type, good.length_m, good.width_m, good.xy_m, good.heading_rad, good.speed_mps,
                    good.valid[:, :5])


def test_modes_start_at_the_observed_box_and_most_likely_picks_the_first_of_ties():
    obs = queue().observation()
    xy = lead_modes(obs, 0.5).xy_m[None] + 0.01
    tracks = tracks_from_modes(obs.agents, np.array([0]), xy, np.zeros((1, 2, 41)), np.array([[0.5, 0.5]]))
    np.testing.assert_array_equal(tracks.xy_m[:, 0], np.repeat(obs.agents.xy_m[:1], 2, axis=0))
    np.testing.assert_allclose(tracks.speed_mps[:, 0], SPEED_MPS)
    assert tracks.most_likely_rows.tolist() == [True, False]
    single = tracks.most_likely()
    assert len(single) == 1 and single.most_likely() is single
    both = tracks.concat(single)
    assert both.in_agent_order().agent_index.tolist() == [0, 0, 0]
