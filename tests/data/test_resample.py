"""Resampling to the internal 0.1 s grid on hand-built tracks (known answers)."""

import numpy as np
import pytest

from hybridplan.data.record import LoadReport
from hybridplan.data.recording import resample, to_record
from hybridplan.data.source import SourceFile, SourceTrack
from hybridplan.data.synthetic import lane_from_center, straight
from hybridplan.scene import AgentType, LightState


def _source(step_s: float, states: np.ndarray, lights: dict | None = None) -> SourceFile:
    n = len(states)
    track = SourceTrack(id=1, type=AgentType.CAR, type_name="car", length_m=4.0, width_m=2.0,
                        steps=np.arange(n), states=np.asarray(states, dtype=np.float64))
    return SourceFile(path="hand.xml", stem="hand", step_s=step_s, last_step=n - 1,
                      lanes=[lane_from_center(1, straight(-10.0, 50.0, 0.0))], intersection_lane_ids=frozenset(),
                      tracks={1: track}, lights=lights or {})


def test_half_second_track_is_interpolated_at_every_tenth():
    # x at 10 m/s, y bends at 0.5 s, heading wraps through pi, speed and acceleration ramp
    states = [[0.0, 0.0, 3.0, 10.0, 0.0], [5.0, 0.0, -3.0, 12.0, 4.0], [10.0, 1.0, -2.8, 14.0, 4.0]]
    codes = np.array([LightState.GREEN, LightState.YELLOW, LightState.RED], dtype=np.int8)
    record = to_record([(_source(0.5, states, {5: codes}), 0.0)], LoadReport())
    track = record.tracks[1]
    assert track.first_step == 0 and track.last_step == 10
    k = np.arange(11)
    np.testing.assert_allclose(track.states[:, 0], k * 1.0)
    np.testing.assert_allclose(track.states[:, 1], np.where(k <= 5, 0.0, (k - 5) * 0.2))
    unwrapped_mid = -3.0 + 2 * np.pi
    heading = np.where(k <= 5, 3.0 + (unwrapped_mid - 3.0) * k / 5, unwrapped_mid + 0.2 * (k - 5) / 5)
    np.testing.assert_allclose(track.states[:, 2], heading)       # through pi, not back through 0
    np.testing.assert_allclose(track.states[:, 3], 10.0 + 0.4 * k)
    np.testing.assert_allclose(track.states[:, 4], np.minimum(0.8 * k, 4.0))
    np.testing.assert_array_equal(record.light_states[5], [2] * 5 + [1] * 5 + [0])  # held to the next step


def test_a_fifth_of_a_second_track_meets_the_half_second_poses():
    states = [[2.0 * i, 0.0, 0.0, 10.0, 0.0] for i in range(6)]   # 10 m/s at 0.2 s
    track = to_record([(_source(0.2, states), 0.0)], LoadReport()).tracks[1]
    assert track.last_step == 10
    assert track.at(5)[0] == pytest.approx(5.0)                    # 0.5 s lies between two recorded states
    np.testing.assert_allclose(track.states[:, 0], np.arange(11) * 1.0)


def test_a_tenth_of_a_second_track_comes_out_unchanged():
    rng = np.random.default_rng(3)
    states = np.cumsum(rng.normal(size=(30, 5)), axis=0)
    states[:, 2] = np.unwrap(states[:, 2])
    track = to_record([(_source(0.1, states), 0.0)], LoadReport()).tracks[1]
    assert np.array_equal(track.states, states)


def test_resample_starts_at_the_first_whole_step():
    first, values = resample(np.array([2.5, 7.5]), np.array([[0.0], [10.0]]))
    assert first == 3
    np.testing.assert_allclose(values[:, 0], [1.0, 3.0, 5.0, 7.0, 9.0])
