"""AnchDrive: hybrid (static + dynamic) anchors refined by truncated diffusion; and the ego-status MLP."""

from hybridplan.model.checkpoint import CheckpointError
from hybridplan.model.command import CommandProvider, SceneCommandProvider, TextCommandProvider, command_from_text
from hybridplan.model.ego_mlp import EgoMLPPolicy
from hybridplan.model.policy import AnchDrivePolicy, Proposals

__all__ = ["AnchDrivePolicy", "CheckpointError", "CommandProvider", "EgoMLPPolicy", "Proposals", "SceneCommandProvider",
           "TextCommandProvider", "command_from_text"]
