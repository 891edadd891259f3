"""The traced network (`hybridplan.model.traced`): the eager network's outputs bit for bit, one trace per
input signature, the weights shared, and the eager network as the fallback."""

from pathlib import Path

import numpy as np
import pytest
import torch

from hybridplan.config import load_config
from hybridplan.model import AnchDrivePolicy
from hybridplan.model.config import ModelConfig
from hybridplan.model.traced import TracedNet

TINY_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "model" / "tiny.yaml"
FIELDS = ("trajectories_xyh", "scores", "anchors_xyh", "selection")


def _pair(**kwargs):
    cfg = load_config(ModelConfig, TINY_CONFIG, ["forecast.base=lane_following"])
    traced = AnchDrivePolicy.from_config(cfg, denoising_steps=2, **kwargs)
    eager = AnchDrivePolicy(traced.net, denoising_steps=2, trace=False)
    return traced, eager


def _same(a, b) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    for k in a.subscores:
        np.testing.assert_array_equal(a.subscores[k], b.subscores[k], err_msg=k)
    if a.extra_subscores is not None:
        for k in a.extra_subscores:
            np.testing.assert_array_equal(a.extra_subscores[k], b.extra_subscores[k], err_msg=k)
    np.testing.assert_array_equal(a.forecast.xy_m, b.forecast.xy_m)
    np.testing.assert_array_equal(a.forecast.probs, b.forecast.probs)


def test_traced_pass_equals_the_eager_one_bit_for_bit(scenes):
    traced, eager = _pair()
    extra = [np.random.default_rng(0).normal(0, 5, (4, 8, 3))] * 2
    for batch, ex in (([scenes[0]], None), ([scenes[1]], extra[:1]), (scenes[2:4], extra)):
        b = eager.run(batch, extra_xyh=ex)
        plan = b.proposals[0].trajectories_xyh[:1]
        sb = b.subscores(0, plan)
        for call in range(2):                      # the first call of a signature runs eager, the second traced
            a = traced.run(batch, extra_xyh=ex)
            for pa, pb in zip(a.proposals, b.proposals):
                _same(pa, pb)
            sa = a.subscores(0, plan)
            assert all(np.array_equal(sa[k], sb[k]) for k in sa), "the re-check's sub-scores"
    assert traced.trace_error is None
    assert len(traced.traced._traces) == 4, "three sample signatures; one of the re-check (a context row, one plan)"


def test_a_one_off_call_is_not_traced(scenes):
    traced, _ = _pair()
    traced.propose(scenes[0])
    assert len(traced.traced._traces) == 0
    traced.propose(scenes[1])                      # the same signature, seen the second time
    assert len(traced.traced._traces) == 1


def test_one_trace_per_signature_and_the_oldest_dropped(scenes):
    traced, eager = _pair()
    traced.traced.max_traces = 1
    for ex in ([np.zeros((2, 8, 3))], [np.zeros((5, 8, 3))], [np.zeros((2, 8, 3))]):
        traced.run([scenes[0]], extra_xyh=ex)
        a, b = traced.run([scenes[0]], extra_xyh=ex), eager.run([scenes[0]], extra_xyh=ex)
        _same(a.proposals[0], b.proposals[0])
        assert len(traced.traced._traces) == 1


def test_traces_read_the_networks_weights_not_copies(scenes):
    traced, eager = _pair()
    traced.propose(scenes[0])
    before = traced.propose(scenes[0])
    assert len(traced.traced._traces) == 1
    with torch.no_grad():
        for p in traced.net.layers[-1].score.parameters():
            p.add_(0.5)
    after, reference = traced.propose(scenes[0]), eager.propose(scenes[0])
    np.testing.assert_array_equal(after.scores, reference.scores)
    assert not np.array_equal(after.scores, before.scores)


def test_a_failing_trace_falls_back_to_the_eager_network(scenes, monkeypatch):
    traced, eager = _pair()

    def broken(*args, **kwargs):
        raise RuntimeError("no tracer here")

    monkeypatch.setattr(TracedNet, "sample", broken)
    _same(traced.propose(scenes[0]), eager.propose(scenes[0]))
    assert traced.trace_error == "sample: RuntimeError: no tracer here" and traced.traced is None


def test_planner_reports_a_failed_trace(monkeypatch):
    from hybridplan import HybridPlanner
    from hybridplan.data import synthetic

    planner = HybridPlanner.from_config(overrides=["smoother.enabled=false"])
    scene = synthetic.straight_road().observation()
    first = planner.plan(scene)
    assert not any(f.startswith("model_trace_failed") for f in first.fallbacks)

    def broken(*args, **kwargs):
        raise RuntimeError("no tracer here")

    monkeypatch.setattr(TracedNet, "sample", broken)
    fresh = HybridPlanner.from_config(overrides=["smoother.enabled=false"])
    result = fresh.plan(scene)
    assert "model_trace_failed: sample: RuntimeError: no tracer here; the eager network used" in result.fallbacks
    np.testing.assert_array_equal(result.trajectory_xyh, first.trajectory_xyh)
    assert HybridPlanner.from_config(overrides=["model.trace=false"]).policy.traced is None


@pytest.mark.parametrize("bad", ["model.trace=maybe"])
def test_trace_switch_is_validated(bad):
    from hybridplan import HybridPlanner
    from hybridplan.config import ConfigError

    with pytest.raises(ConfigError, match="trace"):
        HybridPlanner.from_config(overrides=[bad])
