import numpy as np
import pytest

from hybridplan.scene import Agents, EgoState, Frame, Lane, SceneValidationError, wrap_angle


def _ego(**kw):
    args = dict(history_xy_m=np.zeros((4, 2)), history_heading_rad=np.zeros(4), history_speed_mps=np.ones(4),
                history_accel_mps2=np.zeros(4), length_m=4.5, width_m=1.8)
    args.update(kw)
    return EgoState(**args)


def test_frame_round_trip():
    frame = Frame(np.array([10.0, -5.0]), 0.7)
    pts = np.random.default_rng(0).normal(size=(20, 2)) * 30
    np.testing.assert_allclose(frame.to_source(frame.to_ego(pts)), pts, atol=1e-9)
    # a point 1 m ahead along the heading lands on +x
    ahead = frame.origin_xy_m + [np.cos(0.7), np.sin(0.7)]
    np.testing.assert_allclose(frame.to_ego(ahead), [1.0, 0.0], atol=1e-12)
    assert frame.heading_to_ego(0.7 + 0.1) == pytest.approx(0.1)


def test_a_plan_from_an_earlier_frame_is_moved_into_this_one():
    from dataclasses import replace

    from hybridplan.data import synthetic

    earlier = synthetic.straight_road()
    earlier = replace(earlier, frame=Frame(np.array([100.0, 50.0]), 0.0))
    now = replace(earlier, frame=Frame(np.array([105.0, 50.0]), np.pi / 2))   # 5 m on, turned left
    moved = now.from_frame_of(earlier, np.array([[10.0, 0.0, 0.0], [5.0, 0.0, np.pi / 2]]))
    # 10 m ahead in the earlier frame is 5 m ahead of the new origin along the old x: to the new right
    np.testing.assert_allclose(moved, [[0.0, -5.0, -np.pi / 2], [0.0, 0.0, 0.0]], atol=1e-12)


def test_wrap_angle():
    np.testing.assert_allclose(wrap_angle([np.pi * 3, -np.pi * 1.5, 0.25]), [-np.pi, np.pi / 2, 0.25])


@pytest.mark.parametrize("kw, field", [
    (dict(history_xy_m=np.zeros((3, 2))), "EgoState.history_xy_m"),
    (dict(history_speed_mps=[1, 1, np.nan, 1]), "EgoState.history_speed_mps"),
    (dict(history_heading_rad=[0, 0, np.inf, 0]), "EgoState.history_heading_rad"),
    (dict(length_m=0.0), "EgoState.length_m"),
    (dict(width_m=-1.0), "EgoState.width_m"),
])
def test_ego_rejects_bad_fields(kw, field):
    with pytest.raises(SceneValidationError, match=field.replace(".", r"\.")):
        _ego(**kw)


def test_agents_reject_bad_sizes_and_types():
    good = dict(id=[1], type=[0], xy_m=[[0, 0]], heading_rad=[0], length_m=[4], width_m=[2], velocity_mps=[[1, 0]])
    Agents(**good)
    with pytest.raises(SceneValidationError, match="Agents.length_m"):
        Agents(**{**good, "length_m": [0.0]})
    with pytest.raises(SceneValidationError, match="Agents.xy_m"):
        Agents(**{**good, "xy_m": [[0, 0, 0]]})
    with pytest.raises(SceneValidationError, match="Agents.type"):
        Agents(**{**good, "type": [99]})
    assert len(Agents.empty()) == 0


def test_lane_needs_two_points():
    with pytest.raises(SceneValidationError, match=r"Lane\[7\].left_xy_m"):
        Lane(7, [[0, 0]], [[0, 1], [1, 1]], [[0, 0.5], [1, 0.5]])


def test_arrays_are_read_only():
    ego = _ego()
    with pytest.raises(ValueError):
        ego.history_xy_m[0, 0] = 5.0
