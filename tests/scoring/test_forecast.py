"""Rank-mode forecasts: lane following on the map, constant velocity where no lane fits."""

from dataclasses import replace

import numpy as np
import pytest
import shapely

from hybridplan.config import ConfigError, default_data_dir
from hybridplan.data.synthetic import (LANE_WIDTH_M, all_scenes, curve, lane_from_center, oncoming_lane, straight,
                                       straight_road)
from hybridplan.lanegraph import LaneIndex, build_route, project
from hybridplan.scene import Agents, AgentType, MapData
from hybridplan.scoring import EPDMScorer, load_scoring_config
from hybridplan.scoring.config import ForecastConfig
from hybridplan.scoring.forecast import (ConstantVelocityForecaster, LaneFollowingForecaster, make_forecaster,
                                        observed_accel_mps2)

T = np.arange(41) * 0.1
CV = ConstantVelocityForecaster()


def agents_at(xy, heading, speed, kinds=None):
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    heading = np.asarray(heading, dtype=np.float64).reshape(-1)
    speed = np.asarray(speed, dtype=np.float64).reshape(-1)
    n = len(xy)
    kinds = np.full(n, int(AgentType.CAR)) if kinds is None else np.asarray(kinds)
    vel = speed[:, None] * np.column_stack([np.cos(heading), np.sin(heading)])
    return Agents(np.arange(1, n + 1), kinds, xy, heading, np.full(n, 4.5), np.full(n, 1.8), vel)


def assert_same_tracks(a, b):
    for name in ("type", "length_m", "width_m", "xy_m", "heading_rad", "speed_mps", "valid"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_agent_on_the_curve_follows_the_arc():
    radius, speed, a0 = 60.0, 8.0, 0.3
    scene = curve(radius_m=radius)
    lane = scene.map.lanes[0]
    start = [radius * np.sin(a0), radius * (1 - np.cos(a0))]
    agents = agents_at(start, a0, speed)
    tracks = LaneFollowingForecaster().forecast(agents, 41, 0.1, map_data=scene.map)
    poly = shapely.Polygon(lane.polygon_xy_m)
    xy = tracks.xy_m[0]
    assert all(poly.contains(shapely.Point(p)) for p in xy)
    # on the circle (centre (0, R)) at arclength speed × t along it, heading the tangent
    ang = a0 + speed * T / radius
    expect = np.column_stack([radius * np.sin(ang), radius * (1 - np.cos(ang))])
    np.testing.assert_allclose(xy, expect, atol=0.05)
    np.testing.assert_allclose(tracks.heading_rad[0, 1:], ang[1:], atol=0.03)
    np.testing.assert_allclose(tracks.speed_mps[0], speed)
    assert tracks.valid.all()
    # the constant-velocity forecast leaves the lane on the same curve
    cv = CV.forecast(agents)
    assert not poly.contains(shapely.Point(cv.xy_m[0, -1]))


def test_oncoming_car_stays_in_its_lane():
    scene = oncoming_lane()
    ego_lane, other = (shapely.Polygon(lane.polygon_xy_m) for lane in scene.map.lanes)
    tracks = LaneFollowingForecaster().forecast(scene.agents, 41, 0.1, map_data=scene.map)
    xy = tracks.xy_m[0]
    assert all(other.contains(shapely.Point(p)) and not ego_lane.contains(shapely.Point(p)) for p in xy)
    np.testing.assert_allclose(xy[:, 1], LANE_WIDTH_M, atol=1e-9)
    np.testing.assert_allclose(xy[-1, 0], 80.0 - 10.0 * 4.0, atol=1e-6)
    np.testing.assert_allclose(np.abs(tracks.heading_rad[0]), np.pi, atol=1e-9)
    # the rank scorer forecasts the same way from the observation
    ctx = EPDMScorer(mode="rank").context(scene.observation())
    np.testing.assert_allclose(ctx.likely_tracks.xy_m, tracks.xy_m)


def test_agents_off_lane_still_misaligned_or_reversing_keep_constant_velocity():
    scene = straight_road(n_lanes=2)
    forecaster = LaneFollowingForecaster()
    agents = agents_at([[30.0, 40.0],            # off every lane
                        [20.0, 0.0],             # standing still on lane 1
                        [25.0, 0.3],             # creeping below the speed threshold
                        [40.0, 0.0],             # crossing lane 1 at 90°
                        [50.0, 3.5]],            # on lane 2, heading 0.7 rad off its direction
                       [0.0, 0.0, 0.0, np.pi / 2, 0.7], [10.0, 0.0, 0.4, 6.0, 8.0])
    assert_same_tracks(forecaster.forecast(agents, 41, 0.1, map_data=scene.map), CV.forecast(agents, 41, 0.1))
    # reversing: velocity against the heading
    rev = Agents(np.array([1]), np.array([0]), np.array([[10.0, 0.0]]), np.array([0.0]), np.array([4.5]),
                 np.array([1.8]), np.array([[-3.0, 0.0]]))
    assert_same_tracks(forecaster.forecast(rev, 41, 0.1, map_data=scene.map), CV.forecast(rev, 41, 0.1))
    # no map, or an empty one: constant velocity for everyone
    on_lane = agents_at([[10.0, 0.0]], 0.0, 10.0)
    assert_same_tracks(forecaster.forecast(on_lane), CV.forecast(on_lane))
    assert_same_tracks(forecaster.forecast(on_lane, map_data=MapData(())), CV.forecast(on_lane))
    assert len(forecaster.forecast(Agents.empty(), map_data=scene.map)) == 0


def test_mixed_agents_only_lane_followers_change():
    scene = curve()
    agents = agents_at([[60 * np.sin(0.2), 60 * (1 - np.cos(0.2))], [0.0, 30.0], [-20.0, 0.0]],
                       [0.2, 1.0, 0.0], [10.0, 5.0, 0.0])
    lf = LaneFollowingForecaster().forecast(agents, 41, 0.1, map_data=scene.map)
    cv = CV.forecast(agents, 41, 0.1)
    assert not np.allclose(lf.xy_m[0], cv.xy_m[0])
    assert_same_tracks(lf.subset(np.array([False, True, True])), cv.subset(np.array([False, True, True])))
    # t0 is the observed box for everyone
    np.testing.assert_array_equal(lf.xy_m[:, 0], cv.xy_m[:, 0])
    np.testing.assert_array_equal(lf.heading_rad[:, 0], cv.heading_rad[:, 0])


def fork_map():
    """Lane 1 along x to x = 0, then lane 2 straight on and lane 3 bending left."""
    ang = np.linspace(0.0, np.pi / 2, 40)
    left = np.column_stack([30 * np.sin(ang), 30 * (1 - np.cos(ang))])
    lanes = [lane_from_center(1, straight(-40.0, 0.0, 0.0), successors=(3, 2)),
             lane_from_center(2, straight(0.0, 80.0, 0.0), predecessors=(1,)),
             lane_from_center(3, left, predecessors=(1,))]
    return MapData(tuple(lanes))


def test_successors_are_the_straightest_as_build_route():
    map_data = fork_map()
    agents = agents_at([[-10.0, 0.5]], 0.0, 10.0)
    tracks = LaneFollowingForecaster().forecast(agents, 41, 0.1, map_data=map_data)
    np.testing.assert_allclose(tracks.xy_m[0], np.column_stack([-10.0 + 10.0 * T, np.full(41, 0.5)]), atol=1e-9)
    lanes = {lane.id: lane for lane in map_data.lanes}
    route = build_route(lanes, [1], [agents.xy_m[0]], agents.xy_m[0], 60.0)
    assert route.lane_ids == (1, 2)
    assert max(project(route.centerline_xy_m, p)[1] for p in tracks.xy_m[0]) == pytest.approx(0.5, abs=1e-9)


def test_past_the_lane_graph_end_the_path_goes_straight_on():
    lane = lane_from_center(1, np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 10.0]]))
    agents = agents_at([[12.0, 2.0]], np.pi / 4, 10.0)
    xy = LaneFollowingForecaster().forecast(agents, 41, 0.1, map_data=MapData((lane,))).xy_m[0]
    np.testing.assert_allclose(np.linalg.norm(np.diff(xy[1:], axis=0), axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(xy[-1], np.array([12.0, 2.0]) + 40.0 * np.array([1, 1]) / np.sqrt(2), atol=1e-9)


def test_lateral_offset_kept_or_decayed():
    scene = straight_road(n_lanes=1)
    agents = agents_at([[0.0, 0.8]], 0.05, 10.0)
    kept = LaneFollowingForecaster().forecast(agents, 41, 0.1, map_data=scene.map)
    np.testing.assert_allclose(kept.xy_m[0, :, 1], 0.8, atol=1e-9)
    np.testing.assert_allclose(kept.heading_rad[0, 1:], 0.0, atol=1e-12)
    decayed = LaneFollowingForecaster(offset_decay_time_s=1.0).forecast(agents, 41, 0.1, map_data=scene.map)
    np.testing.assert_allclose(decayed.xy_m[0, :, 1], 0.8 * np.exp(-T), atol=1e-9)


def braking_car(v0_mps=10.0, decel_mps2=2.0):
    """A car on the x axis at t0 with speed v0 that has braked at `decel_mps2` over its history."""
    times = np.array([-1.5, -1.0, -0.5, 0.0])
    x = v0_mps * times - 0.5 * decel_mps2 * times ** 2
    agents = agents_at([[0.0, 0.0]], 0.0, v0_mps)
    return Agents(agents.id, agents.type, agents.xy_m, agents.heading_rad, agents.length_m, agents.width_m,
                  agents.velocity_mps, np.column_stack([x, np.zeros(4)])[None], np.zeros((1, 4)),
                  np.ones((1, 4), dtype=bool))


def test_observed_acceleration_of_a_braking_car():
    np.testing.assert_allclose(observed_accel_mps2(braking_car(10.0, 2.0)), [-2.0], atol=1e-9)
    np.testing.assert_array_equal(observed_accel_mps2(agents_at([[0.0, 0.0]], 0.0, 10.0)), [0.0])  # no history
    # only the last interval counts: braking before it, steady since
    steady = braking_car(10.0, 0.0)
    hist = steady.history_xy_m.copy()
    hist[0, :2, 0] += [1.0, 0.5]
    np.testing.assert_allclose(observed_accel_mps2(replace(steady, history_xy_m=hist)), [0.0], atol=1e-9)


def test_braking_lead_forecast_stops_where_the_kinematics_say():
    scene = straight_road(n_lanes=1)
    agents = braking_car(10.0, 2.0)
    kept = LaneFollowingForecaster(accel_gain=1.0, accel_time_s=10.0).forecast(agents, 61, 0.1, map_data=scene.map)
    t = np.arange(61) * 0.1
    expect = np.where(t < 5.0, 10.0 * t - t ** 2, 25.0)   # stops after 5 s, 25 m on
    np.testing.assert_allclose(kept.xy_m[0, :, 0], expect, atol=1e-6)
    np.testing.assert_allclose(kept.speed_mps[0, 1:], np.maximum(10.0 - 2.0 * t[1:], 0.0), atol=1e-6)
    # kept for 2 s at half the gain: -1 m/s2 to 8 m/s, then constant speed
    half = LaneFollowingForecaster(accel_gain=0.5, accel_time_s=2.0).forecast(agents, 41, 0.1, map_data=scene.map)
    np.testing.assert_allclose(half.xy_m[0, [20, 40], 0], [18.0, 34.0], atol=1e-6)
    # clipped: no deceleration kept, the t0-speed forecast exactly
    none = LaneFollowingForecaster(accel_gain=1.0, accel_limits_mps2=(0.0, 3.0)).forecast(agents, 41, 0.1,
                                                                                        map_data=scene.map)
    assert_same_tracks(none, LaneFollowingForecaster(accel_gain=0.0).forecast(agents, 41, 0.1, map_data=scene.map))
    np.testing.assert_allclose(LaneFollowingForecaster().forecast(agents, 41, 0.1, map_data=scene.map).xy_m[0, 20, 0],
                               16.0, atol=1e-6)                    # the default keeps the braking for 2 s


def test_lane_index_is_reused_and_results_match():
    scene = curve()
    agents = agents_at([[60 * np.sin(0.2), 60 * (1 - np.cos(0.2))]], 0.2, 10.0)
    f = LaneFollowingForecaster()
    a = f.forecast(agents, 41, 0.1, map_data=scene.map)
    b = f.forecast(agents, 41, 0.1, lane_index=LaneIndex(scene.map.lanes))
    assert_same_tracks(a, b)
    assert f._indices.get((scene.map,), lambda: None) is f._indices.get((scene.map,), lambda: None) is not None


def test_config_selects_the_forecaster_and_its_thresholds():
    assert ForecastConfig().kind == "lane_following"
    assert isinstance(make_forecaster(ForecastConfig()), LaneFollowingForecaster)
    assert isinstance(make_forecaster("constant_velocity"), ConstantVelocityForecaster)
    cfg = load_scoring_config(None, overrides=["forecast.min_speed_mps=2.0", "forecast.max_heading_diff_rad=0.2"])
    f = make_forecaster(cfg.forecast)
    assert (f.min_speed_mps, f.max_heading_diff_rad) == (2.0, 0.2)
    f = make_forecaster(load_scoring_config(None, overrides=["forecast.accel_gain=0.5", "forecast.accel_time_s=1.0",
                                                             "forecast.accel_limits_mps2=[-4.0, 0.0]"]).forecast)
    assert (f.accel_gain, f.accel_time_s, f.accel_limits_mps2) == (0.5, 1.0, (-4.0, 0.0))
    with pytest.raises(ConfigError, match="accel_limits_mps2"):
        load_scoring_config({"forecast": {"accel_limits_mps2": [1.0, 3.0]}})
    assert isinstance(EPDMScorer(load_scoring_config(None, overrides=["forecast.kind=constant_velocity"]),
                                 mode="rank").forecaster, ConstantVelocityForecaster)
    with pytest.raises(ConfigError, match="forecast.kind"):
        load_scoring_config({"forecast": {"kind": "kalman"}})
    with pytest.raises(ValueError, match="forecast.kind"):
        make_forecaster("kalman")


REAL_FILE = "DEU_Muc-7_1_T-1.xml"


@pytest.fixture(scope="module")
def curved_real_scene():
    from hybridplan.data import load_commonroad

    path = default_data_dir() / REAL_FILE
    if not path.is_file():
        pytest.skip(f"shared CommonRoad data not found: {path}")
    return load_commonroad(path)[31]


def test_real_curve_oncoming_car_no_longer_hits_every_pdm_proposal(curved_real_scene):
    scene = curved_real_scene
    obs = scene.observation()
    cv_cfg = load_scoring_config(None, overrides=["forecast.kind=constant_velocity"])
    tables = {}
    for kind, cfg in (("lane_following", load_scoring_config(None)), ("constant_velocity", cv_cfg)):
        rank = EPDMScorer(cfg, mode="rank")
        ctx = rank.context(obs)
        tables[kind] = (rank.score(obs, ctx.proposals.poses_xyh), ctx)
    lf, lf_ctx = tables["lane_following"]
    cv, cv_ctx = tables["constant_velocity"]
    # the straight-line forecast drives agent 39 into the ego lane: every on-road proposal has an
    # at-fault collision (the one NC = 1 proposal leaves the road), so every proposal scores 0
    assert not np.any((cv.nc == 1) & (cv.dac == 1)) and cv.epdms.max() == 0.0
    assert np.any(lf.nc == 1) and np.any((lf.nc == 1) & (lf.dac == 1)) and lf.epdms.max() > 0.5
    # the oncoming agent (id 39) follows its lane: it never leaves the road
    row = int(np.flatnonzero(scene.agents.id == 39)[0])
    lanes = LaneIndex(scene.map.lanes)
    assert all(lanes.lanes_at(lf_ctx.likely_tracks.xy_m[row])), "left the road"
    # everything else as before: same route, same t0 boxes
    np.testing.assert_array_equal(lf_ctx.route.route.centerline_xy_m, cv_ctx.route.route.centerline_xy_m)
    np.testing.assert_array_equal(lf_ctx.likely_tracks.xy_m[:, 0], cv_ctx.likely_tracks.xy_m[:, 0])


def test_rank_scores_unchanged_where_lanes_are_straight():
    """On the straight synthetic scenes lane following is the constant-velocity forecast."""
    lf = EPDMScorer(mode="rank")
    cv = EPDMScorer(load_scoring_config(None, overrides=["forecast.kind=constant_velocity"]), mode="rank")
    for scene in all_scenes():
        if scene.scene_id == "synthetic:curve":
            continue
        obs = scene.observation()
        np.testing.assert_allclose(lf.context(obs).likely_tracks.xy_m, cv.context(obs).likely_tracks.xy_m, atol=1e-9)
        plans = np.concatenate([scene.truth.ego_future_xyh[None], lf.context(obs).proposals.poses_xyh])
        a, b = lf.score(obs, plans), cv.score(obs, plans)
        for m in ("epdms", "nc", "dac", "ddc", "tlc", "ttc", "ep", "lk", "hc"):
            np.testing.assert_allclose(a.metric(m), b.metric(m), atol=1e-9, err_msg=f"{scene.scene_id} {m}")


def test_eval_mode_is_unaffected_by_the_forecaster(curved_real_scene):
    scene = curved_real_scene
    plans = np.concatenate([scene.truth.ego_future_xyh[None],
                            EPDMScorer(mode="rank").context(scene.observation()).proposals.poses_xyh])
    lf = EPDMScorer(mode="eval").score(scene, plans)
    cv = EPDMScorer(load_scoring_config(None, overrides=["forecast.kind=constant_velocity"]), mode="eval").score(
        scene, plans)
    np.testing.assert_array_equal(lf.epdms, cv.epdms)
    np.testing.assert_array_equal(lf.nc, cv.nc)
