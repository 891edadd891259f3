"""The scorer's fast paths give the numbers of their plain definitions (docs/scoring.md, "Performance")."""

import numpy as np
import shapely
from scipy.interpolate import CubicSpline

from hybridplan.data.synthetic import all_scenes
from hybridplan.scene import HISTORY_TIMES_S
from hybridplan.scoring import EPDMScorer
from hybridplan.scoring.comfort import history_poses
from hybridplan.scoring.oracle import ShapelyCollisionChecker

from scoring_helpers import constant_speed_plan


def _plans(scene, rng, k=12):
    if scene.truth is None:
        base = constant_speed_plan(max(float(scene.ego.history_speed_mps[-1]), 1.0))
    else:
        base = scene.truth.ego_future_xyh
    out = np.repeat(base[None], k, axis=0).copy()
    out[:, :, :2] *= rng.uniform(0.3, 1.6, k)[:, None, None]
    out[:, :, 1] += rng.uniform(-4.0, 4.0, k)[:, None] * np.linspace(0.2, 1.0, 8)
    return out


def _scenes(real_scenes, n=40):
    rng = np.random.default_rng(3)
    picks = rng.choice(len(real_scenes), size=min(n, len(real_scenes)), replace=False)
    return list(all_scenes()) + [real_scenes[i] for i in picks]


def test_lazy_ep_normaliser_equals_judging_every_proposal(real_scenes):
    """The normaliser judges proposals in decreasing progress and stops early; it must equal
    max(progress × NC·DAC·DDC·TLC) over all of them."""
    rng = np.random.default_rng(0)
    for mode in ("eval", "rank"):
        scorer = EPDMScorer(mode=mode)
        for scene in _scenes(real_scenes):
            scene = scene if mode == "eval" else scene.observation()
            scorer.score(scene, _plans(scene, rng))
            ctx = scorer.context(scene)
            full = scorer._evaluate(ctx, scorer._simulate(ctx, ctx.proposals.poses_xyh))
            expected = float(np.max(full.progress_m * full.multiplicative, initial=0.0))
            assert ctx.reference_progress_m == expected, scene.scene_id


def test_cold_and_warm_calls_score_alike(real_scenes):
    rng = np.random.default_rng(1)
    scorer = EPDMScorer(mode="eval")
    for scene in _scenes(real_scenes, 20):
        plans = _plans(scene, rng)
        cold = scorer.score(scene, plans)
        warm = scorer.score(scene, plans)
        for m in ("nc", "dac", "ddc", "tlc", "ttc", "lk", "hc", "epdms"):
            np.testing.assert_array_equal(cold.metric(m), warm.metric(m), err_msg=f"{scene.scene_id} {m}")


def test_nc_without_ttc_equals_nc_with_ttc(real_scenes):
    rng = np.random.default_rng(2)
    scorer = EPDMScorer(mode="eval")
    oracle = ShapelyCollisionChecker(scorer.config.collision, scorer.config.ttc)
    for scene in _scenes(real_scenes, 30):
        inp = scorer.collision_inputs(scene, _plans(scene, rng))
        objs = scorer.context(scene).agent_objects
        a = scorer.checker.check(inp, objs)
        b = scorer.checker.check(inp, objs, with_ttc=False)
        np.testing.assert_array_equal(a.first_step, b.first_step)
        np.testing.assert_array_equal(a.nc, b.nc)
        assert np.all(b.ttc == 1.0) and np.all(b.ttc_step == -1)
        np.testing.assert_array_equal(a.ttc_step, oracle.check(inp).ttc_step)


def test_route_distance_and_projection_equal_shapely(real_scenes):
    rng = np.random.default_rng(4)
    scorer = EPDMScorer(mode="rank")
    for scene in _scenes(real_scenes, 30):
        obs = scene.observation()
        table = scorer.score(obs, _plans(obs, rng))
        route = scorer.context(obs).route
        line = route.centerline_xy_m
        pts = np.concatenate([table.states.xy_m.reshape(-1, 2), line, 0.5 * (line[1:] + line[:-1]),
                              rng.normal(0.0, 40.0, (300, 2)), [[1e3, -2e3]]])
        np.testing.assert_array_equal(route.distance(pts), shapely.distance(route.line, shapely.points(pts)))
        np.testing.assert_array_equal(route.project(pts), shapely.line_locate_point(route.line, shapely.points(pts)))


def test_lane_keeping_equals_the_counter_loop():
    rng = np.random.default_rng(5)
    scorer = EPDMScorer(mode="eval")
    cfg = scorer.config.lk
    dist = rng.uniform(0.0, 0.6, (400, 41)) + rng.uniform(0.0, 0.5, (400, 1))
    inter = rng.random((400, 41)) < rng.uniform(0.0, 0.5, (400, 1))
    count = np.zeros(400, dtype=np.int64)
    fail = np.zeros(400, dtype=bool)
    for t in range(41):
        count = np.where(inter[:, t], count, np.where(dist[:, t] > cfg.max_offset_m, count + 1, 0))
        fail |= count >= cfg.max_steps
    got = scorer._lane_keeping(dist, inter)
    np.testing.assert_array_equal(got, (~fail).astype(np.float64))
    assert 0 < got.sum() < 400


def test_history_operator_equals_cubic_spline():
    scene = all_scenes()[0]
    ego = scene.ego
    xy, h = history_poses(ego, 0.1, 0.07)
    t = np.asarray(HISTORY_TIMES_S)
    heading = np.unwrap(np.asarray(ego.history_heading_rad))
    v0 = float(ego.history_speed_mps[-1])
    tq = t[0] + 0.1 * np.arange(15)
    end = v0 * np.array([np.cos(heading[-1]), np.sin(heading[-1])])
    ref_xy = CubicSpline(t, ego.history_xy_m, axis=0, bc_type=((2, np.zeros(2)), (1, end)))(tq)
    ref_h = CubicSpline(t, heading, bc_type=((2, 0.0), (1, 0.07)))(tq)
    np.testing.assert_allclose(xy, ref_xy, rtol=0, atol=1e-9)
    np.testing.assert_allclose(h, ref_h, rtol=0, atol=1e-12)


def test_lane_membership_and_tolerance_equal_shapely(real_scenes):
    """The compiled point-in-lane test is shapely's `contains` (a point on an edge is outside), and
    the tolerance test is `dwithin`, on simulated boxes, random points, points on the lane edges and
    points about the tolerance away from them; the points the kernels leave undecided (shapely's then)
    are few but there."""
    from hybridplan.geometry import box_corners
    from hybridplan.scoring.geometry import _points_in_boxes
    rng = np.random.default_rng(8)
    scorer = EPDMScorer(mode="eval")
    tested = on_edges = 0
    simulated, hard = [0, 0, 0], [0, 0, 0]          # undecided inside, undecided near, points
    for scene in _scenes(real_scenes, 30):
        ctx = scorer.context(scene)
        geom = ctx.geom
        if not geom.lanes:
            continue
        states = scorer._simulate(ctx, _plans(scene, rng))
        corners = box_corners(states.xy_m, states.heading_rad, scene.ego.length_m, scene.ego.width_m)
        edge_pts = np.vstack([np.vstack([lane.left_xy_m, lane.right_xy_m,
                                         0.5 * (lane.left_xy_m[1:] + lane.left_xy_m[:-1])]) for lane in geom.lanes])
        step = np.vstack([np.diff(lane.left_xy_m, axis=0) for lane in geom.lanes])
        normal = np.column_stack([-step[:, 1], step[:, 0]]) / np.maximum(np.linalg.norm(step, axis=1), 1e-9)[:, None]
        mids = np.vstack([0.5 * (lane.left_xy_m[1:] + lane.left_xy_m[:-1]) for lane in geom.lanes])
        at_tolerance = np.vstack([mids + 0.05 * normal, mids - 0.05 * normal])
        pts = np.vstack([corners.reshape(-1, 2), states.xy_m.reshape(-1, 2), edge_pts, at_tolerance,
                         rng.normal(0.0, 30.0, (500, 2))])
        member = geom.membership(pts)
        for j, poly in enumerate(geom.polygons):
            np.testing.assert_array_equal(member[:, j], shapely.contains_xy(poly, pts[:, 0], pts[:, 1]),
                                          err_msg=f"{scene.scene_id} lane {geom.lanes[j].id}")
        for tol in (0.05, 0.5):
            plain = np.zeros(len(pts), dtype=bool)
            for poly in geom.polygons:
                plain |= shapely.dwithin(poly, shapely.points(pts), tol)
            np.testing.assert_array_equal(geom.near_any_lane(pts, tol), plain, err_msg=scene.scene_id)
        n_sim = corners.size // 2 + states.xy_m.size // 2         # the simulated boxes come first in `pts`
        lanes = np.arange(len(geom.lanes))
        for part, count in ((slice(None, n_sim), simulated), (slice(n_sim, None), hard)):
            x, y = np.ascontiguousarray(pts[part, 0]), np.ascontiguousarray(pts[part, 1])
            start, idx = _points_in_boxes(x, y, np.ascontiguousarray(geom.bounds + [-0.05, -0.05, 0.05, 0.05]))
            count[0] += int((geom._edges.interior(x, y, lanes, start, idx) < 0).sum())
            count[1] += int((geom._edges.within(x, y, lanes, start, idx, 0.05) < 0).sum())
            count[2] += len(x)
        tested += len(pts)
        on_edges += int((shapely.distance(shapely.union_all(geom.polygons).boundary, shapely.points(edge_pts)) == 0).sum())
    assert tested > 50_000 and on_edges > 1_000
    assert hard[0] > 100 and hard[1] > 100, hard                                    # shapely decides these
    assert simulated[0] + simulated[1] <= simulated[2] / 1000, simulated             # and hardly any box corner


def test_locate_on_polylines_equals_shapely_on_each_polyline():
    """One flat table of polylines (repeated points included) located at once: GEOS' arclength and distance."""
    from hybridplan.geometry import locate_on_polylines
    rng = np.random.default_rng(9)
    lines = [np.cumsum(rng.normal(0.0, 5.0, (n, 2)), axis=0) for n in (2, 3, 7, 20)]
    lines[2][3] = lines[2][2]                                  # a zero-length segment
    first = np.cumsum([0] + [len(line) for line in lines[:-1]])
    n_seg = np.array([len(line) - 1 for line in lines])
    pts = rng.normal(0.0, 20.0, (400, 2))
    which = rng.integers(0, len(lines), len(pts))
    s, d, seg = locate_on_polylines(np.vstack(lines), first, n_seg, pts, which)
    for w, line in enumerate(lines):
        sel = which == w
        geoms = shapely.points(pts[sel])
        np.testing.assert_array_equal(s[sel], shapely.line_locate_point(shapely.LineString(line), geoms))
        np.testing.assert_array_equal(d[sel], shapely.distance(shapely.LineString(line), geoms))
        assert np.all((seg[sel] >= first[w]) & (seg[sel] < first[w] + n_seg[w]))
