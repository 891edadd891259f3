"""SinD (CommonRoad 2020a) files: lights, stop lines, intersections, road users, time steps, joined windows.

Expected values are read from the XML independently (ElementTree), not through commonroad-io.
"""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from hybridplan.data import DataConfig, DataWarning, load_commonroad
from hybridplan.data.commonroad import read_group
from hybridplan.data.samples import HISTORY_STEPS, FUTURE_STEPS, ego_travel_m
from hybridplan.scene import AGENT_FUTURE_STEPS, AgentType, LightState
from tests.data.conftest import SIND_FILE, SIND_PAIR

_CODES = {"red": LightState.RED, "redYellow": LightState.RED, "yellow": LightState.YELLOW,
          "green": LightState.GREEN, "inactive": LightState.UNKNOWN}
RATIO = 5
"""SinD's 0.5 s step in 0.1 s steps."""


def _xml_light_codes(path, n_steps: int) -> dict[int, np.ndarray]:
    """Each light's state at file steps 0..n_steps-1 from its `cycle` (cyclic, shifted by `timeOffset`)."""
    out = {}
    for tl in ET.parse(path).getroot().findall("trafficLight"):
        cycle = tl.find("cycle")
        durations = [int(e.findtext("duration")) for e in cycle.findall("cycleElement")]
        colors = [e.findtext("color") for e in cycle.findall("cycleElement")]
        offset = int(cycle.findtext("timeOffset", "0"))
        starts = np.cumsum([0] + durations)
        codes = []
        for k in range(n_steps):
            position = (k - offset) % starts[-1]
            codes.append(int(_CODES[colors[int(np.searchsorted(starts, position, side="right")) - 1]]))
        out[int(tl.get("id"))] = np.array(codes)
    return out


def _assert_lights_match(record, path):
    n_file_steps = (len(next(iter(record.light_states.values()))) - 1) // RATIO + 1
    expected = _xml_light_codes(path, n_file_steps)
    assert sorted(record.light_states) == sorted(expected) and len(expected) == 4
    for lid, codes in expected.items():
        got = record.light_states[lid]
        for k, code in enumerate(codes):
            held = got[k * RATIO: (k + 1) * RATIO]  # a file step's state holds until the next one
            assert np.all(held == code), (lid, k)


def test_light_states_match_the_xml_cycles(sind_dir, sind_record):
    _assert_lights_match(sind_record, sind_dir / SIND_FILE)
    # the file holds every colour of the cycle, so the comparison is not trivially all-red
    assert {0, 1, 2} <= set(np.concatenate(list(sind_record.light_states.values())).tolist())


def test_light_time_offset_is_honoured(sind_dir, tmp_path):
    text = (sind_dir / SIND_FILE).read_text()
    first_cycle_end = text.index("</cycle>")
    shifted = tmp_path / SIND_FILE
    shifted.write_text(text[:first_cycle_end] + "<timeOffset>7</timeOffset>" + text[first_cycle_end:])
    records, _ = read_group([shifted], DataConfig())
    _assert_lights_match(records[0], shifted)


def test_governed_lanes_and_stop_lines_follow_the_xml(sind_record, sind_dir):
    root = ET.parse(sind_dir / SIND_FILE).getroot()
    expected, lines = set(), {}
    for ll in root.findall("lanelet"):
        stop = ll.find("stopLine")
        refs = {int(r.get("ref")) for r in ll.findall("trafficLightRef")}
        if stop is not None:
            refs |= {int(r.get("ref")) for r in stop.findall("trafficLightRef")}
            pts = np.array([[float(p.findtext("x")), float(p.findtext("y"))] for p in stop.findall("point")])
        for succ in ll.findall("successor"):
            for light in refs:
                expected.add((light, int(succ.get("ref"))))
                lines[(light, int(succ.get("ref")))] = pts
    got = {(g.light_id, g.lane_id): g.stop_line_xy_m for g in sind_record.governed_lanes}
    assert set(got) == expected and len(expected) > 20
    for key, pts in lines.items():
        np.testing.assert_allclose(got[key], pts)


def test_intersection_lanes_come_from_the_element(sind_record, sind_dir):
    root = ET.parse(sind_dir / SIND_FILE).getroot()
    successors = {int(ll.get("id")): {int(s.get("ref")) for s in ll.findall("successor")}
                  for ll in root.findall("lanelet")}
    incoming, inside = set(), set()
    for group in root.find("intersection").findall("incoming"):
        lanes = {int(r.get("ref")) for r in group.findall("incomingLanelet")}
        incoming |= lanes
        inside |= {int(r.get("ref")) for tag in ("successorsRight", "successorsStraight", "successorsLeft")
                   for r in group.findall(tag)}
        inside |= set().union(*(successors[lid] for lid in lanes))
    assert sind_record.intersection_lane_ids == inside - incoming
    assert not sind_record.intersection_lane_ids & incoming


def test_scene_lights_are_t0_states_and_truth_over_the_horizon(sind_scenes, sind_record):
    scene = next(s for s in sind_scenes if len(np.unique(s.truth.light_states)) > 1)
    assert len(scene.map.traffic_lights) == len(scene.truth.light_states) > 0
    for row, light in enumerate(scene.map.traffic_lights):
        codes = sind_record.light_states[light.light_id]
        assert light.state == codes[scene.t0_step] == scene.truth.light_states[row, 0]
        np.testing.assert_array_equal(scene.truth.light_states[row], codes[scene.t0_step: scene.t0_step + 41])
    assert scene.observation().truth is None  # the planner keeps the t0 states only


def test_every_road_user_class_is_kept_with_its_box(sind_scenes, sind_dir):
    root = ET.parse(sind_dir / SIND_FILE).getroot()
    boxes = {}
    for obs in root.findall("dynamicObstacle"):
        rect, circle = obs.find("shape/rectangle"), obs.find("shape/circle")
        boxes[int(obs.get("id"))] = ((float(rect.findtext("length")), float(rect.findtext("width"))) if rect is not None
                                     else (2 * float(circle.findtext("radius")),) * 2)
    seen = set()
    for scene in sind_scenes:
        for table in (scene.agents, scene.truth.other_agents):
            seen |= set(table.type.tolist())
            for k, tid in enumerate(table.id):
                np.testing.assert_allclose([table.length_m[k], table.width_m[k]], boxes[int(tid)])
    assert {AgentType.CAR, AgentType.BUS, AgentType.BICYCLE, AgentType.PEDESTRIAN, AgentType.MOTORCYCLE} <= seen


def test_states_are_resampled_to_the_internal_grid(sind_scenes, sind_dir):
    """At the file's own steps the states are the recorded ones; agent futures have all 41 steps."""
    from commonroad.common.file_reader import CommonRoadFileReader

    scenario, _ = CommonRoadFileReader(str(sind_dir / SIND_FILE)).open()
    scene = sind_scenes[10]
    obs = scenario.obstacle_by_id(scene.ego_track_id)
    for k, t in enumerate((0.5, 1.0, 4.0)):
        state = obs.state_at_time((scene.t0_step + int(t * 10)) // RATIO)
        pose = scene.truth.ego_future_xyh[int(t * 2) - 1]
        np.testing.assert_allclose(scene.frame.to_source(pose[:2]), state.position, atol=1e-9)
    agent = scenario.obstacle_by_id(int(scene.agents.id[0]))
    past = agent.state_at_time((scene.t0_step - 5) // RATIO)
    if scene.agents.history_valid[0, -2]:
        np.testing.assert_allclose(scene.frame.to_source(scene.agents.history_xy_m[0, -2]), past.position, atol=1e-9)
    assert scene.truth.agent_futures.xy_m.shape[1] == AGENT_FUTURE_STEPS


def test_agent_history_marks_unobserved_steps(sind_scenes):
    late = [(s, k) for s in sind_scenes for k in range(len(s.agents)) if not s.agents.history_valid[k, 0]]
    assert late, "some agent appears less than 1.5 s before t0"
    for scene, k in late[:20]:
        ok = scene.agents.history_valid[k]
        assert ok[-1] and np.all(np.diff(ok.astype(int)) >= 0)  # unobserved, then observed up to t0
        first = int(np.argmax(ok))
        np.testing.assert_array_equal(scene.agents.history_xy_m[k, :first],
                                      np.repeat(scene.agents.history_xy_m[k, first][None], first, axis=0))


def test_other_agents_are_every_other_track_of_the_horizon(sind_scenes, sind_record):
    with_late = 0
    for scene in sind_scenes[::7]:
        t0 = scene.t0_step
        expected = {tid for tid, tr in sind_record.tracks.items()
                    if tid != scene.ego_track_id and tr.first_step <= t0 + FUTURE_STEPS and tr.last_step >= t0}
        seen, other = set(scene.agents.id.tolist()), set(scene.truth.other_agents.id.tolist())
        assert not seen & other and seen | other == expected
        agents, futures = scene.recorded_agents()
        assert len(agents) == len(futures.valid) == len(expected)
        ov = scene.truth.other_futures.valid
        for k, tid in enumerate(scene.truth.other_agents.id):
            track = sind_record.tracks[int(tid)]
            assert ov[k, 0] == (track.first_step <= t0)  # appears after t0: not valid at t0
            with_late += not ov[k, 0]
    assert with_late > 0


def test_parked_egos_are_dropped_and_counted(sind_dir, sind_record, sind_scenes):
    keep_all = load_commonroad(sind_dir / SIND_FILE, {"min_ego_travel_m": {}})
    default = sind_scenes
    assert default.report.samples_skipped["ego_parked"] > 0 and "ego_parked" not in keep_all.report.samples_skipped
    assert len(keep_all) == len(default) + default.report.samples_skipped["ego_parked"]
    travel = {s.scene_id: ego_travel_m(sind_record.tracks[s.ego_track_id], s.t0_step) for s in keep_all}
    kept = {s.scene_id for s in default}
    assert all((travel[i] >= 1.0) == (i in kept) for i in travel)
    # the rule: distance from the position at t0 - 1.5 s, over the 5.5 s window
    scene = default[0]
    xy = sind_record.tracks[scene.ego_track_id].states
    first = sind_record.tracks[scene.ego_track_id].first_step
    window = xy[scene.t0_step - HISTORY_STEPS - first: scene.t0_step + FUTURE_STEPS + 1 - first, :2]
    assert travel[scene.scene_id] == pytest.approx(np.max(np.linalg.norm(window - window[0], axis=1)))


def test_wrong_time_step_header_warns_naming_the_file(sind_dir, tmp_path):
    bad = tmp_path / "CHN_SIND-9_1_T-75.cr.xml"
    bad.write_text((sind_dir / SIND_FILE).read_text().replace('timeStepSize="0.5"', 'timeStepSize="0.1"', 1))
    with pytest.warns(DataWarning, match="CHN_SIND-9_1_T-75.cr.xml.*0.5 s would agree"):
        scenes = load_commonroad(bad)
    assert list(scenes.report.header_mismatch) == [bad.name]


def test_right_header_does_not_warn(sind_dir, data_dir, recwarn):
    from hybridplan.data.source import read_source

    assert not read_source(sind_dir / SIND_FILE).report.header_mismatch
    assert not read_source(data_dir / "USA_US101-10_1_T-1.xml").report.header_mismatch
    assert not [w for w in recwarn if issubclass(w.category, DataWarning)]


def test_consecutive_windows_are_joined(sind_dir):
    records, report = read_group([sind_dir / name for name in SIND_PAIR], DataConfig())
    assert len(records) == 1 and report.windows_joined == 2 and not report.seams_not_joined
    record = records[0]
    assert record.stem == "CHN_SIND-8021_75_T-225" and record.map_name == "CHN_SIND-8021"
    alone = [read_group([sind_dir / name], DataConfig())[0][0] for name in SIND_PAIR]
    # window B starts 0.1 s after window A's last state (75 steps of 0.5 s): at 37.6 s
    start_b = 75 * RATIO + 1
    crossing = [tid for tid in alone[0].tracks if tid in alone[1].tracks
                and alone[0].tracks[tid].last_step == 75 * RATIO and alone[1].tracks[tid].first_step == 0]
    assert crossing
    for tid in crossing:
        joined, a, b = record.tracks[tid], alone[0].tracks[tid], alone[1].tracks[tid]
        np.testing.assert_allclose(joined.states[a.first_step - joined.first_step: a.last_step + 1 - joined.first_step],
                                   a.states, atol=1e-9)
        at_b = joined.states[start_b - joined.first_step: start_b + b.last_step + 1 - joined.first_step]
        np.testing.assert_allclose(at_b[:, [0, 1, 3]], b.states[:, [0, 1, 3]], atol=1e-9)
        np.testing.assert_allclose(np.cos(at_b[:, 2] - b.states[:, 2]), 1.0, atol=1e-9)
    for lid, codes in record.light_states.items():
        np.testing.assert_array_equal(codes[:start_b - 1], alone[0].light_states[lid][:start_b - 1])
        np.testing.assert_array_equal(codes[start_b:], alone[1].light_states[lid])
    # samples now run across the seam
    assert any(s.t0_step - HISTORY_STEPS < start_b < s.t0_step + FUTURE_STEPS for s in record.samples)
