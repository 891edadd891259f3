"""The loader on real shared files, and every bad-input path."""

import shutil

import numpy as np
import pytest
import shapely

from hybridplan.data import DataConfig, DataError, build_scene, load_commonroad, parse_commonroad, previous_scene
from hybridplan.data.samples import FUTURE_STEPS, HISTORY_STEPS, PREVIOUS_STEPS
from tests.conftest import SMALL_REAL_FILE


def _expected_sample_count(path, stride_steps=10):
    """Independent count straight from commonroad-io: eligible egos × t0 grid."""
    from commonroad.common.file_reader import CommonRoadFileReader

    scenario, _ = CommonRoadFileReader(str(path)).open()
    n = 0
    for obs in scenario.dynamic_obstacles:
        if obs.obstacle_type.value not in ("car", "truck", "bus"):
            continue
        first = obs.initial_state.time_step
        last = obs.prediction.trajectory.state_list[-1].time_step
        n += len(range(first + HISTORY_STEPS + PREVIOUS_STEPS, last - FUTURE_STEPS + 1, stride_steps))
    return n


def test_sample_count_matches_an_independent_count(data_dir, real_scenes):
    assert len(real_scenes) == _expected_sample_count(data_dir / SMALL_REAL_FILE) > 50
    assert real_scenes.report.files_read == 1
    assert real_scenes.report.samples == len(real_scenes)


def test_ego_frame_conventions(real_scenes):
    for scene in real_scenes:
        assert scene.ego.history_xy_m[-1] == pytest.approx([0, 0], abs=1e-9)
        assert scene.ego.history_heading_rad[-1] == pytest.approx(0, abs=1e-9)
        first = scene.truth.ego_future_xyh[0]
        # the first future pose (0.5 s) lies about half a second of driving ahead, nearly on the x axis
        assert np.hypot(*first[:2]) <= 0.5 * scene.ego.speed_mps + 1.5
        assert abs(first[1]) < 1.5 and abs(first[2]) < 0.3
        assert scene.truth.route.lane_ids


def test_frame_maps_back_to_source(real_scenes, data_dir):
    from commonroad.common.file_reader import CommonRoadFileReader

    scene = real_scenes[5]
    scenario, _ = CommonRoadFileReader(str(data_dir / SMALL_REAL_FILE)).open()
    obs = scenario.obstacle_by_id(scene.ego_track_id)
    state = obs.state_at_time(scene.t0_step + 40)
    back = scene.frame.to_source(scene.truth.ego_future_xyh[-1, :2])
    np.testing.assert_allclose(back, state.position, atol=1e-6)


def test_agent_boxes_land_on_lanes(real_scenes):
    inside = total = 0
    for scene in real_scenes[::5]:
        area = shapely.union_all([shapely.Polygon(p) for p in scene.map.drivable_polygons_xy_m]).buffer(0.5)
        cars = scene.agents.type <= 2
        pts = scene.agents.xy_m[cars]
        inside += int(shapely.contains_xy(area, pts[:, 0], pts[:, 1]).sum())
        total += len(pts)
    assert total > 100
    assert inside / total > 0.95


def test_previous_sample_is_half_a_second_earlier(data_dir, real_scenes):
    record = parse_commonroad(data_dir / SMALL_REAL_FILE)
    scene = real_scenes[3]
    prev = previous_scene(record, scene)
    assert prev is not None and prev.t0_step == scene.t0_step - 5
    # the previous sample's ego at its t0 is the current scene's history at -0.5 s
    np.testing.assert_allclose(scene.frame.to_ego(prev.frame.origin_xy_m), scene.ego.history_xy_m[-2], atol=1e-9)


def test_agent_radius_is_respected(data_dir):
    scenes = load_commonroad(data_dir / SMALL_REAL_FILE, {"agent_radius_m": 20.0})
    for scene in scenes:
        assert np.all(np.hypot(*scene.agents.xy_m.T) <= 20.0 + 1e-9)


def test_set_based_file_is_reported_not_silent(data_dir):
    scenes = load_commonroad(data_dir / "USA_US101-1_1_S-1.xml")
    assert len(scenes) == 0
    assert scenes.report.obstacles_skipped["set_based_prediction"] >= 1
    assert scenes.report.files_skipped["no_ego_with_5.5s_trajectory"] == 1


def test_corrupt_file_raises_naming_it(tmp_path, data_dir):
    bad = tmp_path / "broken.xml"
    bad.write_text((data_dir / SMALL_REAL_FILE).read_text()[:5000])
    with pytest.raises(DataError, match="broken.xml"):
        load_commonroad(bad)


def test_corrupt_file_in_folder_is_counted(tmp_path, data_dir):
    shutil.copy(data_dir / SMALL_REAL_FILE, tmp_path / SMALL_REAL_FILE)
    (tmp_path / "broken.xml").write_text("<commonRoad><lanelet>")
    scenes = load_commonroad(tmp_path)
    assert scenes.report.files_read == 1
    assert scenes.report.files_skipped["unreadable"] == 1
    assert "broken.xml" in scenes.report.errors
    assert len(scenes) > 0


def test_missing_and_empty_paths(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        load_commonroad(tmp_path / "nope.xml")
    with pytest.raises(DataError, match="holds no .xml"):
        load_commonroad(tmp_path)


def test_build_scene_rejects_an_impossible_window(data_dir):
    record = parse_commonroad(data_dir / SMALL_REAL_FILE)
    spec = record.samples[0]
    with pytest.raises(DataError, match="not recorded"):
        build_scene(record, spec.ego_id, spec.t0_step - 100)


def test_bad_data_config_key_is_named():
    from hybridplan.config import ConfigError, load_config

    with pytest.raises(ConfigError, match="agent_radius"):
        load_commonroad("unused", {"agent_radius": 3})
    with pytest.raises(ConfigError, match="stride_s"):
        load_config(DataConfig, {"stride_s": -1})


def _copy_with_value(src, dst, obstacle_id: int, state_index: int, field: str, value: str):
    """A copy of a real file with one trajectory value of one obstacle replaced."""
    import xml.etree.ElementTree as ET

    tree = ET.parse(src)
    obs = next(o for o in tree.getroot() if o.get("id") == str(obstacle_id))
    obs.find("trajectory").findall("state")[state_index].find(f"{field}/exact").text = value
    tree.write(dst)


def test_an_infinite_speed_drops_its_obstacle_not_the_folder(tmp_path, data_dir, real_scenes):
    """Regression (issue #15): one inf speed used to abort a folder load without naming file or obstacle."""
    from hybridplan.data.cache import build_cache

    ego = real_scenes[0].ego_track_id
    _copy_with_value(data_dir / SMALL_REAL_FILE, tmp_path / SMALL_REAL_FILE, ego, 20, "velocity", "inf")
    shutil.copy(data_dir / "USA_US101-15_1_T-1.xml", tmp_path / "USA_US101-15_1_T-1.xml")
    scenes = load_commonroad(tmp_path)
    report = scenes.report
    assert report.bad_values == {SMALL_REAL_FILE: [f"obstacle {ego}: velocity is inf at time step 21 (obstacle dropped)"]}
    assert report.obstacles_skipped["non_finite_value"] == 1 and report.files_read == 2
    from_bad = [s for s in scenes if s.scene_id.startswith(SMALL_REAL_FILE[:-4])]
    assert from_bad and len(from_bad) < len(real_scenes) and len(scenes) > len(from_bad)
    assert all(s.ego_track_id != ego and ego not in s.agents.id for s in from_bad)
    summary = build_cache(tmp_path / SMALL_REAL_FILE, tmp_path / "cache", workers=1, progress=False)
    assert summary["report"]["bad_values"] == report.bad_values and summary["samples"] == len(from_bad)


def test_a_bad_lanelet_skips_its_file_by_name(tmp_path, data_dir):
    text = (data_dir / SMALL_REAL_FILE).read_text()
    i = text.index("<x>", text.index("<lanelet")) + 3
    (tmp_path / "bad_map.xml").write_text(text[:i] + "inf" + text[text.index("</x>", i):])
    shutil.copy(data_dir / SMALL_REAL_FILE, tmp_path / SMALL_REAL_FILE)
    scenes = load_commonroad(tmp_path)
    assert scenes.report.files_skipped["unreadable"] == 1 and "bad_map.xml" in scenes.report.errors
    assert "bad lanelet" in scenes.report.errors["bad_map.xml"] and len(scenes) > 0


def test_static_obstacles_stay_for_the_whole_file(tmp_path, data_dir, real_scenes):
    """A static obstacle has one state; it is an agent at every t0 (within the radius)."""
    import xml.etree.ElementTree as ET

    scene = real_scenes[0]
    tree = ET.parse(data_dir / SMALL_REAL_FILE)
    root = tree.getroot()
    x, y = scene.frame.to_source(np.array([20.0, 0.0]))
    ET.SubElement(root, "obstacle", id="99999").extend(ET.fromstring(
        f"<o><role>static</role><type>parkedVehicle</type><shape><rectangle><length>4.0</length><width>2.0</width>"
        f"</rectangle></shape><initialState><position><point><x>{x}</x><y>{y}</y></point></position>"
        f"<orientation><exact>0.0</exact></orientation><time><exact>0</exact></time></initialState></o>"))
    tree.write(tmp_path / SMALL_REAL_FILE)
    same = build_scene(parse_commonroad(tmp_path / SMALL_REAL_FILE), scene.ego_track_id, scene.t0_step)
    k = list(same.agents.id).index(99999)
    np.testing.assert_allclose(same.agents.xy_m[k], [20.0, 0.0], atol=1e-6)
    assert same.truth.agent_futures.valid[k].all() and np.all(same.truth.agent_futures.velocity_mps[k] == 0)
