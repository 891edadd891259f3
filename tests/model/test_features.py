import numpy as np
import pytest

from hybridplan.config import load_config
from hybridplan.model.config import FeatureConfig, ModelConfig
from hybridplan.model.features import (EGO_DIM, OBJECT_DIM, RASTER_CHANNELS, FeatureExtractor, collate,
                                       resample_polylines)
from hybridplan.scene import AgentType, PolylineType


def test_shapes_and_masks(scenes):
    cfg = FeatureConfig()
    fx = FeatureExtractor(cfg)
    scene = max(scenes, key=lambda s: len(s.agents))
    f = fx(scene.observation())
    t = cfg.tokens
    assert f.raster.shape == (len(RASTER_CHANNELS), 128, 128) and f.raster.dtype == np.uint8
    assert f.ego.shape == (EGO_DIM,)
    assert f.objects.shape == (t.max_objects, OBJECT_DIM)
    assert f.objects_mask.sum() == min(len(scene.agents), t.max_objects)
    assert np.all(f.objects[~f.objects_mask] == 0)
    assert np.all(f.objects[f.objects_mask, 8:8 + len(AgentType)].sum(1) == 1)
    n_map = f.map_mask.sum()
    assert 0 < n_map <= t.max_polylines
    assert f.map_points.shape == (t.max_polylines, t.points_per_polyline, 2)
    assert np.all(f.map_points[~f.map_mask] == 0)
    assert f.raster[0].max() == 255, "drivable area drawn"
    b = collate([f, f])
    assert b["raster"].shape == (2, len(RASTER_CHANNELS), 128, 128)


def test_features_ignore_truth(scenes):
    fx = FeatureExtractor(FeatureConfig())
    a, b = fx(scenes[0]), fx(scenes[0].observation())
    for key in ("raster", "ego", "objects", "map_points", "map_mask"):
        assert np.array_equal(getattr(a, key), getattr(b, key))


def test_agent_box_lands_in_raster(scenes):
    fx = FeatureExtractor(FeatureConfig())
    scene = next(s for s in scenes if len(s.agents) and np.any(np.abs(s.agents.xy_m[:, 1]) < 20)
                 & np.any((s.agents.xy_m[:, 0] > -10) & (s.agents.xy_m[:, 0] < 40)))
    r = fx.rasterizer
    f = fx(scene.observation())
    inside = (np.abs(scene.agents.xy_m[:, 1]) < 20) & (scene.agents.xy_m[:, 0] > -10) & (scene.agents.xy_m[:, 0] < 40)
    xy = scene.agents.xy_m[np.argmax(inside)]
    u, v = np.floor(r.to_pixels(xy) + 0.5).astype(int)
    box = RASTER_CHANNELS.index("agent_box")
    assert f.raster[box, v, u] == 255
    assert f.raster[box].sum() < f.raster[0].sum() or f.raster[0].sum() == 0


def test_light_state_in_raster_and_map_tokens():
    from hybridplan.data.synthetic import red_light, straight_road
    from hybridplan.model.features import LIGHT_VALUE, NO_LIGHT
    from hybridplan.scene import LightState

    fx = FeatureExtractor(FeatureConfig())
    channel = RASTER_CHANNELS.index("stop_line_light")
    for state in (LightState.RED, LightState.GREEN):
        f = fx(red_light(state=state).observation())
        assert f.raster[channel].max() == LIGHT_VALUE[state], "the stop line is drawn with its light's state"
        stop = f.map_mask & (f.map_type == PolylineType.STOP_LINE)
        assert stop.any() and np.all(f.map_light[stop] == int(state))
        centre = f.map_mask & (f.map_type == PolylineType.CENTERLINE)
        assert int(state) in f.map_light[centre], "the governed lane's tokens carry the state"
        assert NO_LIGHT in f.map_light[centre], "ungoverned lanes carry none"
    plain = fx(straight_road().observation())
    assert np.all(plain.map_light == NO_LIGHT) and plain.raster[channel].max() == 0


def test_resample_polylines_spacing():
    line = np.array([[0.0, 0.0], [70.0, 0.0]])
    stop = np.array([[5.0, 1.0], [5.0, -1.0]])
    pieces, src = resample_polylines([line, stop], 5, 30.0)
    assert list(src) == [0, 0, 0, 1]
    assert np.allclose(pieces[0, :, 0], np.linspace(0, 70 / 3, 5))
    assert np.allclose(pieces[2, -1], [70.0, 0.0])
    assert np.allclose(pieces[3, :, 1], np.linspace(1, -1, 5))


def test_config_rejects_unknown_and_bad_keys():
    from hybridplan.config import ConfigError
    with pytest.raises(ConfigError, match="network.d_modle"):
        load_config(ModelConfig, {"network": {"d_modle": 3}})
    with pytest.raises(ConfigError, match="anchors.dynamic_heads"):
        load_config(ModelConfig, {"anchors": {"dynamic_heads": ["lidar"]}})
    with pytest.raises(ConfigError, match="denoising_steps"):
        load_config(ModelConfig, {"diffusion": {"denoising_steps": 6}})
    assert PolylineType.STOP_LINE == 4


def test_object_tokens_carry_the_observed_past(scenes):
    from hybridplan.model.features import AGENT_HISTORY

    fx = FeatureExtractor(FeatureConfig())
    scene = max(scenes, key=lambda s: int(s.agents.history_valid.sum()))
    f = fx(scene.observation())
    rows = fx.object_order(scene)
    a = scene.agents
    base = 8 + len(AgentType)
    past = f.objects[: len(rows), base:base + 2 * AGENT_HISTORY].reshape(len(rows), AGENT_HISTORY, 2)
    ok = a.history_valid[rows, :AGENT_HISTORY]
    want = (a.history_xy_m[rows, :AGENT_HISTORY] - a.xy_m[rows, None]) / 10.0
    assert ok.any(), "the loader fills the observed past"
    assert np.allclose(past[ok], want[ok], atol=1e-5) and np.all(past[~ok] == 0)
    assert np.array_equal(f.objects[: len(rows), base + 2 * AGENT_HISTORY:], ok)
