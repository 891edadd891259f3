"""Entry lanes seen live: where road users entered the map before t0 (`MapData.entry_lane_ids`)."""

import numpy as np
import pytest

from hybridplan.data.record import ScenarioRecord, Track
from hybridplan.data.samples import build_scene
from hybridplan.data.synthetic import lane_from_center, straight
from hybridplan.scene import AgentType, MapData, SceneValidationError


def _track(track_id, kind, first_step, x0, y0, heading_rad, speed_mps, steps):
    t = np.arange(steps) * 0.1
    xy = np.column_stack([x0 + speed_mps * t * np.cos(heading_rad), y0 + speed_mps * t * np.sin(heading_rad)])
    states = np.column_stack([xy, np.full(steps, heading_rad), np.full(steps, speed_mps), np.zeros(steps)])
    return Track(track_id, kind, kind.name.lower(), 4.5, 1.9, first_step, states)


def _record():
    """Ego road along x (lane 1; the ego is recorded from the record's first step, 4 m from its start);
    lane 2 along +y at x = 40 m from y = -30 m, and
    lane 3 its successor. Road users first recorded after the start: a car at lane 2's start at step 60
    (an entry), a pedestrian there at step 20, a car in the middle of lane 1 at step 30 and one at lane 2's
    start heading the wrong way at step 40 (neither an entry)."""
    road = lane_from_center(1, straight(-100.0, 200.0, 0.0, 61))
    ys = np.linspace(-30.0, 30.0, 13)
    cross = lane_from_center(2, np.column_stack([np.full_like(ys, 40.0), ys]), successors=(3,))
    ys = np.linspace(30.0, 60.0, 7)
    after = lane_from_center(3, np.column_stack([np.full_like(ys, 40.0), ys]), predecessors=(2,))
    tracks = {
        1: _track(1, AgentType.CAR, 0, -96.0, 0.0, 0.0, 8.0, 200),
        2: _track(2, AgentType.CAR, 60, 40.5, -29.0, np.pi / 2, 6.0, 50),
        3: _track(3, AgentType.PEDESTRIAN, 20, 41.0, -30.0, np.pi / 2, 1.2, 50),
        4: _track(4, AgentType.CAR, 30, 60.0, 0.0, 0.0, 8.0, 50),
        5: _track(5, AgentType.CAR, 40, 40.0, -28.0, -np.pi / 2, 6.0, 20),
    }
    return ScenarioRecord(path="hand-built", stem="HAND-1_1_T-1", map_name="HAND-1", lanes=[road, cross, after],
                          intersection_lane_ids=frozenset(), tracks=tracks)


def test_a_lane_is_an_entry_from_the_step_a_road_user_entered_on_it():
    record = _record()
    assert build_scene(record, 1, 50).map.entry_lane_ids == frozenset()          # before the car enters
    # (lane 1 has no predecessors either, and the ego started near its start heading along it, but at the
    # record's first step: present from the start, not entering)
    assert build_scene(record, 1, 60).map.entry_lane_ids == frozenset({2})       # from its first step on
    assert build_scene(record, 1, 100).map.entry_lane_ids == frozenset({2})


def test_entry_lane_ids_must_name_lanes_of_the_map():
    with pytest.raises(SceneValidationError, match="entry_lane_ids"):
        MapData((lane_from_center(1, straight(0.0, 10.0, 0.0)),), entry_lane_ids=frozenset({7}))
