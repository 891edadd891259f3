"""Lanes cut by the edge of the mapped area continue; lanes that really end do not."""

from hybridplan.data.synthetic import LANE_WIDTH_M, lane_from_center, make_scene, straight
from hybridplan.scoring import EPDMScorer
from hybridplan.scoring.config import ScoringConfig
from hybridplan.scoring.geometry import map_edge_ends

from scoring_helpers import constant_speed_plan


def _scorer(extension_m: float) -> EPDMScorer:
    cfg = ScoringConfig()
    return EPDMScorer(cfg.model_copy(update={"area": cfg.area.model_copy(update={"map_edge_extension_m": extension_m})}))


def _cropped_road():
    """One lane that stops at x = 30 m with no successor: the map's crop line."""
    lane = lane_from_center(1, straight(-50.0, 30.0, 0.0))
    return make_scene("cropped", [lane], (1,), lane.center_xy_m, speed_mps=10.0)


def _merge():
    """The ego's lane 2 ends at x = 30 m beside lane 1 (on its right), which continues as lane 3."""
    lanes = [lane_from_center(1, straight(-50.0, 30.0, -LANE_WIDTH_M), successors=(3,), left_id=2),
             lane_from_center(2, straight(-50.0, 30.0, 0.0), right_id=1),
             lane_from_center(3, straight(30.0, 150.0, -LANE_WIDTH_M), predecessors=(1,))]
    return lanes, make_scene("merge", lanes, (2,), lanes[1].center_xy_m, speed_mps=10.0)


def test_map_edge_ends_are_crop_lines_not_merge_ends():
    lanes, _ = _merge()
    assert map_edge_ends(lanes) == {3}
    assert map_edge_ends(_cropped_road().map.lanes) == {1}


def test_driving_past_the_crop_line_stays_on_the_road():
    scene = _cropped_road()
    plan = constant_speed_plan(10.0)[None]                # ends at x = 40 m, 10 m past the lane's end
    assert _scorer(0.0).score(scene, plan).dac[0] == 0.0
    table = _scorer(100.0).score(scene, plan)
    assert table.dac[0] == 1.0 and table.lk[0] == 1.0
    assert table.progress_m[0] > 39.0                    # the route continues with the lane


def test_driving_past_a_merge_lane_end_leaves_the_road():
    _, scene = _merge()
    plan = constant_speed_plan(10.0)[None]                # straight on past the end of lane 2
    assert _scorer(100.0).score(scene, plan).dac[0] == 0.0
    short = constant_speed_plan(5.0)[None]                # stops short of it: on the road
    assert _scorer(100.0).score(scene, short).dac[0] == 1.0


def test_human_audit_on_a_curve_of_known_lateral_acceleration():
    from hybridplan.data.synthetic import curve
    from hybridplan.scoring.audit import HumanAudit, recorded_lateral_accel
    # the synthetic poses take the heading of the polyline segment they lie on (90° in 59 segments),
    # so a 0.5 s heading step is off by up to one segment: 0.027 rad × 10 m/s / 0.5 s = 0.53 m/s²
    scene = curve(radius_m=60.0, speed_mps=10.0)
    assert abs(recorded_lateral_accel(scene) - 10.0 ** 2 / 60.0) < 0.55        # v² / R = 1.67 m/s²
    check = HumanAudit().check(scene)
    assert check.plausible and check.tracked_ok and check.replayed_ok
    # 8.3 m/s², beyond the HC bound: the spec's tracker runs wide off the lane, the replay stays on it
    tight = HumanAudit().check(curve(radius_m=12.0, speed_mps=10.0))
    assert not tight.plausible and not tight.tracked_ok and tight.replayed_ok
