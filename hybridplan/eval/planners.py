"""Planners the evaluation knows by name. Each maps an observation to 8 poses in the ego frame.

A name may carry options: `anchdrive:steps=3`, `anchdrive:checkpoint=checkpoints/x.pt`,
`hybrid:config=configs/planner.yaml`, and for `hybrid` any dotted planner-config override,
`hybrid:model.enabled=false`. An option a planner does not take is an error. Only `human` reads
ground truth (it *is* the recorded future); every other planner is handed `scene.observation()`.

A row labelled `hybrid` is the hybrid planner: where its checkpoint is missing or unreadable,
building it fails (`PlannerUnavailableError`) instead of evaluating the rule-based pipeline
under that name; `hybrid:model.enabled=false` names that pipeline.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from hybridplan.config import ConfigError, load_config, resolve_path
from hybridplan.planner import ModelStage, constant_velocity_plan
from hybridplan.scene import Scene


class PlannerSpecError(ValueError):
    """A planner name or option the evaluation cannot build; the message names the spec."""


class UnknownPlannerError(PlannerSpecError):
    pass


class PlannerUnavailableError(PlannerSpecError):
    """The planner would silently be another one (e.g. `hybrid` without its model)."""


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
    notes: Callable[[], tuple[str, ...]] = lambda: ()
    """The fallback tags of the last `plan` call (empty for planners without fallbacks)."""


OPTIONS = {"human": (), "constant_velocity": (), "ego_mlp": ("checkpoint",), "pdm_closed": ("config",),
           "static_anchors": ("steps", "checkpoint", "t", "selection", "imitation_weight"),
           "anchdrive": ("steps", "checkpoint", "t", "selection", "imitation_weight", "dynamic_log_offset"),
           "hybrid": ("steps", "checkpoint", "config")}
"""The options each planner takes (`hybrid` also takes any dotted planner-config key)."""
PLANNER_NAMES = tuple(OPTIONS)


def parse_spec(spec: str) -> tuple[str, dict[str, str]]:
    """`name:key=value,...` → (name, options), checking the name and that the planner takes each option."""
    name, _, rest = spec.partition(":")
    name = name.strip()
    if name not in OPTIONS:
        raise UnknownPlannerError(f"unknown planner {name!r}; known: {', '.join(PLANNER_NAMES)}")
    opts = {}
    for item in filter(None, rest.split(",")):
        if "=" not in item:
            raise PlannerSpecError(f"planner {spec!r}: option {item!r} must be key=value")
        k, v = (s.strip() for s in item.split("=", 1))
        if k not in OPTIONS[name] and not (name == "hybrid" and "." in k):
            takes = ", ".join(OPTIONS[name]) + (" or a dotted planner-config key" if name == "hybrid" else "")
            raise PlannerSpecError(f"planner {spec!r}: unknown option {k!r} (takes {takes or 'no options'})")
        opts[k] = v
    if "steps" in opts:
        try:
            load_config(ModelStage, None, [f"denoising_steps={opts['steps']}"])
        except ConfigError as exc:
            raise PlannerSpecError(f"planner {spec!r}: {exc}") from None
    return name, opts


def _policy_planner(spec: str, checkpoint: str, opts: dict) -> NamedPlanner:
    from hybridplan.model import AnchDrivePolicy

    steps = int(opts["steps"]) if "steps" in opts else None
    selection = {k: opts[k] for k in ("selection", "imitation_weight", "dynamic_log_offset") if k in opts}
    if "selection" in selection:
        selection["rule"] = selection.pop("selection")
    try:
        policy = AnchDrivePolicy.from_checkpoint(resolve_path(opts.get("checkpoint", checkpoint)), device="cpu",
                                                 denoising_steps=steps, seed=0,
                                                 inference_t=int(opts["t"]) if "t" in opts else None,
                                                 selection=selection or None)
    except (ValueError, ConfigError) as exc:
        raise PlannerSpecError(f"planner {spec!r}: {exc}") from None

    def plan(scene: Scene) -> np.ndarray:
        return policy.propose(scene).best_xyh

    return NamedPlanner(spec, plan)


def _hybrid_planner(spec: str, opts: dict, planner_config: str | None) -> NamedPlanner:
    from hybridplan.planner import HybridPlanner

    overrides = [f"model.denoising_steps={opts['steps']}"] if "steps" in opts else []
    if "checkpoint" in opts:
        overrides.append(f"model.checkpoint={opts['checkpoint']}")
    overrides += [f"{k}={v}" for k, v in opts.items() if "." in k]  # e.g. hybrid:model.enabled=false
    planner = HybridPlanner.from_config(opts.get("config", planner_config), overrides=overrides)
    if planner.config.model.enabled and planner.policy is None:
        raise PlannerUnavailableError(f"planner {spec!r}: no model ({planner.model_error}); its rows would be the "
                                      "rule-based pipeline alone (name that hybrid:model.enabled=false)")
    last: list[str] = []

    def reset() -> None:
        if planner.smoother is not None:
            planner.smoother.reset()

    def plan(scene: Scene, previous_xyh: np.ndarray | None = None) -> np.ndarray:
        last.clear()
        result = planner.plan(scene, previous_xyh)
        last.extend(f.split(":")[0] for f in result.fallbacks)
        return result.trajectory_xyh

    return NamedPlanner(spec, plan, reset=reset, uses_previous=planner.config.ranking.use_previous_plan,
                        notes=lambda: tuple(last))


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
    return _hybrid_planner(spec, opts, planner_config)
