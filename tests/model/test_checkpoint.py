from pathlib import Path

import numpy as np
import pytest
import torch

from hybridplan.config import to_dict
from hybridplan.model import AnchDrivePolicy, CheckpointError
from hybridplan.model.checkpoint import save_checkpoint
from hybridplan.model.ego_mlp import EgoMLPPolicy

TINY_CONFIG = Path(__file__).resolve().parents[2] / "configs" / "model" / "tiny.yaml"


def _save(policy: AnchDrivePolicy, path: Path, **over):
    payload = dict(epoch=0, step=1)
    payload.update(over)
    save_checkpoint(path, "anchdrive", to_dict(policy.config), policy.net.state_dict(), **payload)


def test_round_trip(tmp_path, scenes):
    a = AnchDrivePolicy.from_config(TINY_CONFIG)
    _save(a, tmp_path / "m.pt")
    b = AnchDrivePolicy.from_checkpoint(tmp_path / "m.pt", denoising_steps=2, seed=0)
    assert b.config == a.config
    assert np.array_equal(a.static_anchors_xyh, b.static_anchors_xyh)
    pa, pb = a.propose(scenes[0]), b.propose(scenes[0])
    assert np.allclose(pa.trajectories_xyh, pb.trajectories_xyh, atol=1e-6)
    assert np.allclose(pa.scores, pb.scores, atol=1e-7)
    data = torch.load(tmp_path / "m.pt", weights_only=True)
    assert data["format_version"] == 2 and isinstance(data["config_json"], str)


def test_corrupt_file_names_it(tmp_path):
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"\x00not a checkpoint" * 10)
    with pytest.raises(CheckpointError, match="broken.pt"):
        AnchDrivePolicy.from_checkpoint(bad)
    good = tmp_path / "good.pt"
    _save(AnchDrivePolicy.from_config(TINY_CONFIG), good)
    cut = tmp_path / "truncated.pt"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated.pt"):
        AnchDrivePolicy.from_checkpoint(cut)
    with pytest.raises(CheckpointError, match="missing.pt"):
        AnchDrivePolicy.from_checkpoint(tmp_path / "missing.pt")


def test_mismatched_checkpoint(tmp_path):
    policy = AnchDrivePolicy.from_config(TINY_CONFIG)
    state = policy.net.state_dict()
    state["bev_pos"] = torch.zeros(1, 3, 3)
    save_checkpoint(tmp_path / "shape.pt", "anchdrive", to_dict(policy.config), state)
    with pytest.raises(CheckpointError, match="shape.pt.*do not fit"):
        AnchDrivePolicy.from_checkpoint(tmp_path / "shape.pt")
    state = dict(policy.net.state_dict(), static_anchors=torch.zeros(9, 8, 3))
    save_checkpoint(tmp_path / "anchors.pt", "anchdrive", to_dict(policy.config), state)
    with pytest.raises(CheckpointError, match="anchors.pt.*static anchors"):
        AnchDrivePolicy.from_checkpoint(tmp_path / "anchors.pt")
    _save(policy, tmp_path / "kind.pt")
    with pytest.raises(CheckpointError, match="kind.pt.*'anchdrive'"):
        EgoMLPPolicy.from_checkpoint(tmp_path / "kind.pt")
    torch.save({"format": "hybridplan-checkpoint", "format_version": 99}, tmp_path / "version.pt")
    with pytest.raises(CheckpointError, match="version.pt.*version 99"):
        AnchDrivePolicy.from_checkpoint(tmp_path / "version.pt")
