"""Planners the evaluation knows by name. Each maps an observation to 8 poses in the ego frame.

A name may carry options: `anchdrive:steps=3`, `anchdrive:checkpoint=checkpoints/x.pt`,
`hybrid:config=configs/planner.yaml`, and for `hybrid` any dotted planner-config override,
`hybrid:model.enabled=false`. Only `human` reads ground truth (it *is* the recorded
future); every other planner is handed `scene.observation()`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from hybridplan.config import resolve_path
from hybridplan.planner import constant_velocity_plan
from hybridplan.scene import Scene


class UnknownPlannerError(ValueError):
    pass


@dataclass
class NamedPlanner:
    name: str
    plan: Callable[..., np.ndarray]
    """`plan(scene)` or, with `uses_previous`, `plan(scene, previous_xyh)`: 8 poses in the ego frame."""
    reads_truth: bool = False
    uses_previous: bool = False
    """The planner takes its own plan from 0.5 s earlier (in the current ego frame) as an input."""
    reset: Callable[[], None] = lambda: None
    """Forget state carried between calls (the smoother's warm start) so results do not depend on order."""


def parse_spec(spec: str) -> tuple[str, dict[str, str]]:
    name, _, rest = spec.partition(":")
    opts = {}
    for item in filter(None, rest.split(",")):
        if "=" not in item:
            raise UnknownPlannerError(f"planner {spec!r}: option {item!r} must be key=value")
        k, v = item.split("=", 1)
        opts[k.strip()] = v.strip()
    return name.strip(), opts


def _policy_planner(spec: str, checkpoint: str, opts: dict) -> NamedPlanner:
    from hybridplan.model import AnchDrivePolicy

    steps = int(opts["steps"]) if "steps" in opts else None
    policy = AnchDrivePolicy.from_checkpoint(resolve_path(opts.get("checkpoint", checkpoint)), device="cpu",
                                             denoising_steps=steps, seed=0)

    def plan(scene: Scene) -> np.ndarray:
        props = policy.propose(scene)
        return props.trajectories_xyh[int(np.argmax(props.scores))]

    return NamedPlanner(spec, plan)


def make_planner(spec: str, planner_config: str | None = None) -> NamedPlanner:
    """Build the planner named by `spec` (see module docstring)."""
    name, opts = parse_spec(spec)
    if name == "human":
        return NamedPlanner(spec, lambda scene: scene.require_truth().ego_future_xyh, reads_truth=True)
    if name == "constant_velocity":
        return NamedPlanner(spec, constant_velocity_plan)
    if name == "ego_mlp":
        from hybridplan.model.ego_mlp import EgoMLPPolicy

        mlp = EgoMLPPolicy.from_checkpoint(resolve_path(opts.get("checkpoint", "checkpoints/ego_mlp.pt")))
        return NamedPlanner(spec, mlp.plan)
    if name == "pdm_closed":
        from hybridplan.scoring.pdm import PDMClosedPlanner

        pdm = PDMClosedPlanner(resolve_path(opts.get("config", "configs/scoring.yaml")))
        return NamedPlanner(spec, pdm.plan)
    if name == "static_anchors":
        return _policy_planner(spec, "checkpoints/static_anchors.pt", opts)
    if name == "anchdrive":
        return _policy_planner(spec, "checkpoints/anchdrive.pt", opts)
    if name == "hybrid":
        from hybridplan.planner import HybridPlanner

        overrides = [f"model.denoising_steps={opts['steps']}"] if "steps" in opts else []
        if "checkpoint" in opts:
            overrides.append(f"model.checkpoint={opts['checkpoint']}")
        overrides += [f"{k}={v}" for k, v in opts.items() if "." in k]  # e.g. hybrid:model.enabled=false
        planner = HybridPlanner.from_config(opts.get("config", planner_config), overrides=overrides)

        def reset() -> None:
            if planner.smoother is not None:
                planner.smoother.reset()

        def plan(scene: Scene, previous_xyh: np.ndarray | None = None) -> np.ndarray:
            return planner.plan(scene, previous_xyh).trajectory_xyh

        return NamedPlanner(spec, plan, reset=reset, uses_previous=planner.config.ranking.use_previous_plan)
    raise UnknownPlannerError(f"unknown planner {name!r}; known: {', '.join(PLANNER_NAMES)}")


PLANNER_NAMES = ("human", "constant_velocity", "ego_mlp", "pdm_closed", "static_anchors", "anchdrive", "hybrid")
