"""Inference API: scenes in, refined candidate trajectories with scores and agent forecasts out."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from hybridplan.config import ConfigError, load_config, to_dict
from hybridplan.model.basis import COEFFS, POSE_TIMES_S, TrajectoryBasis, basis_at
from hybridplan.model.checkpoint import CheckpointError, load_checkpoint, load_state
from hybridplan.model.command import CommandProvider, SceneCommandProvider
from hybridplan.model.config import ModelConfig, SelectionConfig
from hybridplan.model.features import POSE_STEPS, RULE_KEY, FeatureExtractor, collate
from hybridplan.model.heads import SUBSCORE_NAMES, AgentState, Forecast
from hybridplan.model.network import AnchDriveNet, Context
from hybridplan.model.traced import TracedNet
from hybridplan.scene import AGENT_FUTURE_STEPS, DT_S, Scene


@dataclass(frozen=True)
class AgentForecast:
    """Learned multimodal futures of the scene's agents at 0.1 s for t = 0 .. 4 s (ego frame at t0).

    Rows follow `agent_rows` (indices into `scene.agents`: the nearest `max_objects` agents);
    agents beyond them have no learned forecast. Mode 0 is trained as the single best forecast (the
    conditional median); `probs` are the modes' probabilities of being the closest to what happens.
    """

    agent_rows: np.ndarray    # (N,) int
    xy_m: np.ndarray          # (N, K, 41, 2)
    heading_rad: np.ndarray   # (N, K, 41)
    probs: np.ndarray         # (N, K)


@dataclass(frozen=True)
class Proposals:
    """Candidates for one scene, ego frame at t0, poses at 0.5 .. 4 s."""

    trajectories_xyh: np.ndarray    # (M, 8, 3) refined candidates
    scores: np.ndarray              # (M,) imitation confidence in [0, 1]
    anchors_xyh: np.ndarray         # (M, 8, 3) hybrid anchor each candidate started from
    anchor_source: tuple[str, ...]  # "static" or the dynamic head name
    selection: np.ndarray           # (M,) the score the top mode is chosen by (`SelectionConfig`)
    subscores: dict[str, np.ndarray] | None = None
    """Learned sub-score probabilities (M,) per name of `SUBSCORE_NAMES`, or None without the head."""
    forecast: AgentForecast | None = None
    extra_subscores: dict[str, np.ndarray] | None = None
    """Learned sub-scores (E,) per name of the `extra_xyh` candidates given to `AnchDrivePolicy.run`."""

    @property
    def best_index(self) -> int:
        return int(np.argmax(self.selection))

    @property
    def best_xyh(self) -> np.ndarray:
        return self.trajectories_xyh[self.best_index]


def scene_noise_seed(scene_id: str, seed: int) -> int:
    """A 63-bit seed from the policy seed and the scene id: fresh noise per scene, the same for the
    same scene and seed in any process (sha1, not Python's salted hash)."""
    digest = hashlib.sha1(f"{seed}:{scene_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


class AnchDrivePolicy:
    """Wraps a trained (or fresh) `AnchDriveNet` with feature extraction and seeded sampling.

    Each scene gets its own noise draw from a generator seeded by `scene_noise_seed(scene_id,
    seed)`, so proposals are deterministic per scene and seed and do not depend on the batch.
    The command comes from `command_provider` (default: `scene.command`). Creating a policy turns
    on torch's flush-denormal mode (process-wide): on CPU, denormal floats in attention made
    inference and training several times slower. With `trace` (the default) the network runs through
    TorchScript traces (`traced.TracedNet`: identical outputs, about half the CPU time at batch 1); a
    trace that fails leaves the eager network in use and its reason in `trace_error`.
    """

    def __init__(self, net: AnchDriveNet, device: str = "cpu", denoising_steps: int | None = None, seed: int = 0,
                 command_provider: CommandProvider | None = None, inference_t: int | None = None,
                 selection: dict | None = None, trace: bool = True):
        torch.set_flush_denormal(True)
        if selection:
            net.config = net.config.model_copy(update={"selection": load_config(
                SelectionConfig, {**net.config.selection.model_dump(), **selection})})
        self.net = net.to(device).eval()
        self.device = torch.device(device)
        self.config: ModelConfig = net.config
        self.denoising_steps = self.config.diffusion.denoising_steps if denoising_steps is None else denoising_steps
        if not 1 <= self.denoising_steps <= 5:
            raise ValueError(f"denoising_steps must be 1..5, got {self.denoising_steps}")
        self.inference_t = self.config.diffusion.inference_t if inference_t is None else inference_t
        self.net.scheduler.inference_timesteps(self.inference_t, self.denoising_steps)  # raises if they do not fit
        self.seed = seed
        self.features = FeatureExtractor(self.config.features)
        self.command_provider = command_provider or SceneCommandProvider()
        self.static_anchors_xyh = self._static_anchor_poses()
        pos, _ = basis_at(np.arange(AGENT_FUTURE_STEPS) * DT_S)
        self._dense_pos = torch.tensor(pos, dtype=torch.float32)
        self._dense_t = torch.arange(AGENT_FUTURE_STEPS, dtype=torch.float32) * DT_S
        self.traced = TracedNet(self.net) if trace else None
        self.trace_error: str | None = None

    @classmethod
    def from_config(cls, config: dict | ModelConfig | str | None = None, static_anchors: np.ndarray | None = None,
                    coeff_scale: np.ndarray | None = None, **kwargs) -> "AnchDrivePolicy":
        """An untrained model (tests, benchmarks); static anchors default to a fan of gentle accelerations
        and lateral moves, the scale to 10 m per coefficient."""
        cfg = config if isinstance(config, ModelConfig) else load_config(ModelConfig, config)
        k = cfg.anchors.num_static
        if static_anchors is None:
            static_anchors = np.zeros((k, COEFFS, 2), np.float32)
            static_anchors[:, 0, 0] = np.linspace(-8.0, 8.0, k)
            static_anchors[:, 0, 1] = np.linspace(-3.0, 3.0, k)[::-1]
        if coeff_scale is None:
            coeff_scale = np.full((COEFFS, 2), 10.0, np.float32)
        torch.manual_seed(cfg.train.seed)
        net = AnchDriveNet(cfg, torch.as_tensor(static_anchors, dtype=torch.float32),
                           torch.as_tensor(coeff_scale, dtype=torch.float32))
        return cls(net, **kwargs)

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "cpu", denoising_steps: int | None = None,
                        seed: int = 0, command_provider: CommandProvider | None = None,
                        inference_t: int | None = None, selection: dict | None = None,
                        trace: bool = True) -> "AnchDrivePolicy":
        data = load_checkpoint(path, "anchdrive")
        try:
            cfg = load_config(ModelConfig, data["config"])
        except ConfigError as exc:
            raise CheckpointError(f"{path}: stored config is invalid ({exc})") from None
        state = data["state_dict"]
        anchors, scale = state.get("static_anchors"), state.get("norm.scale")
        if not isinstance(anchors, torch.Tensor) or not isinstance(scale, torch.Tensor):
            raise CheckpointError(f"{path}: no static anchors or coefficient scale in the weights")
        try:
            net = AnchDriveNet(cfg, anchors, scale)
        except ValueError as exc:
            raise CheckpointError(f"{path}: {exc}") from None
        load_state(path, net, state)
        return cls(net, device=device, denoising_steps=denoising_steps, seed=seed, command_provider=command_provider,
                   inference_t=inference_t, selection=selection, trace=trace)

    def config_dict(self) -> dict:
        return to_dict(self.config)

    def _static_anchor_poses(self) -> np.ndarray:
        """The static anchors as poses at 10 m/s (for figures; at inference they adapt to the t0 speed)."""
        coeffs = self.net.static_anchors.detach().cpu()
        return TrajectoryBasis().poses(coeffs, torch.full((len(coeffs),), 10.0)).numpy().astype(np.float64)

    def _batch(self, scenes: list[Scene]) -> dict[str, torch.Tensor]:
        return self._inputs(scenes)[0]

    def _inputs(self, scenes: list[Scene], rule_tracks: Sequence | None = None
                ) -> tuple[dict[str, torch.Tensor], np.ndarray | None]:
        """The model inputs of `scenes`, and where the forecast head adds its modes to the
        lane-following rule, the rule forecasts at 0.1 s (B, max_objects, 41, 2) (else None).
        `rule_tracks`: per scene the rule's forecast of every agent already made, or None
        (`FeatureExtractor.rule_forecasts`)."""
        feats, rule = [], []
        lane_base = self.net.forecaster is not None and self.net.forecaster.base == "lane_following"
        for k, scene in enumerate(scenes):
            obs = scene.observation()
            cmd = self.command_provider.command(obs)
            if cmd != obs.command:
                obs = replace(obs, command=cmd)
            feats.append(self.features(obs))
            if lane_base:
                rule.append(self.features.rule_forecasts(obs, None if rule_tracks is None else rule_tracks[k]))
        batch = collate(feats)
        dense = None
        if lane_base:
            dense = np.stack(rule)
            batch[RULE_KEY] = torch.from_numpy(dense[:, :, POSE_STEPS])
        return {k: v.to(self.device) for k, v in batch.items()}, dense

    def noise(self, scenes: list[Scene]) -> torch.Tensor:
        """(B, M, 4, 2) standard normal draws, one seeded generator per scene."""
        m = len(self.net.anchor_sources)
        out = [torch.randn((m, COEFFS, 2), generator=torch.Generator().manual_seed(scene_noise_seed(s.scene_id,
                                                                                                    self.seed)))
               for s in scenes]
        return torch.stack(out).to(self.device)

    @torch.inference_mode()
    def run(self, scenes: list[Scene], forecasts: bool = True, extra_xyh: Sequence[np.ndarray] | None = None,
            rule_tracks: Sequence | None = None) -> "ModelPass":
        """One model pass over `scenes`: the proposals, and the encoded scenes for scoring more candidates.
        `forecasts=False` leaves `Proposals.forecast` None (the head still runs: the sub-scores read it),
        saving the conversion to 0.1 s agent tracks (about 1 ms per scene) for callers that do not use them.
        `extra_xyh`: per scene, other candidates (E_i, 8, ≥2) known before the pass (e.g. rule-based
        proposals); their learned sub-scores come from the modes' head call (`Proposals.extra_subscores`).
        `rule_tracks`: per scene the lane-following rule's forecast of every agent (`FeatureExtractor.rule`)
        the caller has already made (the rank scorer's), or None: made here where the forecast base needs it."""
        extra, counts = self._extra(scenes, extra_xyh)
        batch, rule = self._inputs(scenes, rule_tracks)
        out = self._call("sample", batch, self.denoising_steps, self.noise(scenes), self.inference_t, extra)
        poses, scores, anchors = (out.poses.cpu().numpy(), out.scores.cpu().numpy(), out.anchors.cpu().numpy())
        selection = out.selection.cpu().numpy()
        sub = None if out.subscores is None else out.subscores.cpu().numpy()
        extra_sub = None if out.extra_subscores is None else out.extra_subscores.cpu().numpy()
        forecasts = self._forecasts(out.context, scenes, rule) if forecasts else [None] * len(scenes)
        src = self.net.anchor_sources
        proposals = [Proposals(poses[i].astype(np.float64), scores[i].astype(np.float64),
                               anchors[i].astype(np.float64), src, selection[i].astype(np.float64),
                               None if sub is None else _named(sub[i]), forecasts[i],
                               None if extra_sub is None else _named(extra_sub[i, :counts[i]]))
                     for i in range(len(scenes))]
        return ModelPass(self, out.context, proposals)

    def _call(self, name: str, *args):
        """The network's `name` ("sample" or "subscore_logits"), traced unless tracing is off or has failed."""
        if self.traced is not None:
            try:
                return getattr(self.traced, name)(*args)
            except Exception as exc:  # tracing is an optimisation: the eager network gives the same outputs
                self.trace_error = f"{name}: {type(exc).__name__}: {exc}"
                self.traced = None
        return getattr(self.net, name)(*args)

    def _extra(self, scenes: list[Scene], extra_xyh: Sequence[np.ndarray] | None):
        """The extra candidates as one zero-padded tensor (B, max E, 8, 2) and their counts, or (None, None)."""
        if extra_xyh is None:
            return None, None
        if len(extra_xyh) != len(scenes):
            raise ValueError(f"extra_xyh: {len(extra_xyh)} candidate sets for {len(scenes)} scenes")
        arrays = [np.asarray(x, dtype=np.float32).reshape(-1, len(POSE_TIMES_S), np.shape(x)[-1])[..., :2]
                  for x in extra_xyh]
        counts = [len(a) for a in arrays]
        out = np.zeros((len(arrays), max(counts, default=0), len(POSE_TIMES_S), 2), np.float32)
        for i, a in enumerate(arrays):
            out[i, :len(a)] = a
        return torch.from_numpy(out).to(self.device), counts

    def propose_batch(self, scenes: list[Scene]) -> list[Proposals]:
        return self.run(scenes).proposals if scenes else []

    def propose(self, scene: Scene) -> Proposals:
        return self.propose_batch([scene])[0]

    def _forecasts(self, ctx: Context, scenes: list[Scene], rule: np.ndarray | None) -> list[AgentForecast | None]:
        """The forecast head's modes at 0.1 s: positions from the basis at every step (added to constant
        velocity, or to the rule forecasts `rule` (B, N, 41, 2) of a lane-following base), headings
        interpolated between the 8 pose headings (the analytic-velocity rule of `basis`; the direction
        of motion between poses for a lane-following base)."""
        fc: Forecast | None = ctx.forecast
        if fc is None:
            return [None] * len(scenes)
        agents: AgentState = fc.agents
        coeffs = self.net.norm.denormalise(fc.coeffs_n)                                 # (B, N, K, 4, 2)
        local = torch.einsum("tj,bnkjd->bnktd", self._dense_pos, coeffs)
        h0 = agents.heading_rad.cpu().numpy()[..., None, None]
        if rule is None:
            local[..., 0] += agents.speed_mps[..., None, None] * self._dense_t
            xy = agents.to_ego(local).cpu().numpy()
            pose_heading = self.net.basis.poses(coeffs, agents.speed_mps[..., None])[..., 2]  # (B, N, K, 8)
            pose_heading = (pose_heading + agents.heading_rad[..., None, None]).cpu().numpy()
        else:
            n, origin = local.shape[1], agents.xy_m.cpu().numpy()[:, :, None]             # (B, N, 1, 2)
            xy = agents.to_ego(local).cpu().numpy() - origin[..., None, :] + rule[:, :n, None]
            pose_heading = _motion_heading(xy[..., POSE_STEPS, :], np.broadcast_to(origin, xy.shape[:3] + (2,)),
                                           np.broadcast_to(h0[..., 0], xy.shape[:3]))
        h0 = np.broadcast_to(h0, pose_heading.shape[:-1] + (1,))
        knots = np.unwrap(np.concatenate([h0, pose_heading], axis=-1), axis=-1)
        t_knots = np.concatenate([[0.0], POSE_TIMES_S])
        heading = _interp_last_axis(self._dense_t.numpy(), t_knots, knots)
        probs = fc.probs.cpu().numpy()
        out = []
        for i, scene in enumerate(scenes):
            rows = self.features.object_order(scene)
            n = len(rows)
            out.append(AgentForecast(rows, xy[i, :n].astype(np.float64), heading[i, :n].astype(np.float64),
                                     probs[i, :n].astype(np.float64)))
        return out


class ModelPass:
    """The result of `AnchDrivePolicy.run`: `proposals` per scene, and `subscores` of any other
    candidates (e.g. rule-based proposals) on the same encoded scenes, without encoding them again."""

    def __init__(self, policy: AnchDrivePolicy, context: Context, proposals: list[Proposals]):
        self.policy = policy
        self.context = context
        self.proposals = proposals

    @torch.inference_mode()
    def subscores(self, index: int, trajectories_xyh: np.ndarray) -> dict[str, np.ndarray] | None:
        """Learned sub-score probabilities (K,) per name for K trajectories (K, 8, ≥2) of scene `index`."""
        if self.policy.net.subscore_head is None or len(trajectories_xyh) == 0:
            return None
        ctx = _select(self.context, index)
        xy = torch.as_tensor(np.asarray(trajectories_xyh)[None, :, :, :2], dtype=torch.float32,
                             device=self.policy.device)
        return _named(self.policy._call("subscore_logits", ctx, xy).sigmoid()[0].cpu().numpy())


def _select(ctx: Context, index: int) -> Context:
    """The batch row `index` of an encoded context (tensors sliced, the forecast too)."""
    def row(x):
        return x[index:index + 1] if isinstance(x, torch.Tensor) else x

    fc = ctx.forecast
    if fc is not None:
        agents = AgentState(*(row(getattr(fc.agents, f)) for f in ("xy_m", "heading_rad", "speed_mps", "size_m")))
        fc = Forecast(row(fc.xy_m), row(fc.coeffs_n), row(fc.logits), agents)
    return Context(**{f: row(getattr(ctx, f)) for f in Context.__dataclass_fields__ if f != "forecast"}, forecast=fc)


def _named(probs: np.ndarray) -> dict[str, np.ndarray]:
    """(K, 8) sub-score probabilities → {name: (K,)} in `SUBSCORE_NAMES` order."""
    return {n: probs[:, j].astype(np.float64) for j, n in enumerate(SUBSCORE_NAMES)}


def _motion_heading(xy: np.ndarray, start_xy: np.ndarray, h0: np.ndarray, min_step_m: float = 0.25) -> np.ndarray:
    """Headings (..., 8) at the poses (..., 8, 2): the direction of the step that ends at each pose
    (the first from `start_xy` (..., 2)), held (from `h0` (...)) where the step is shorter than
    `min_step_m` (0.5 m/s over 0.5 s) or points backwards, as the basis holds a stopping plan's heading."""
    out = np.empty(xy.shape[:-1])
    last, prev = np.array(h0, dtype=np.float64), start_xy
    for k in range(xy.shape[-2]):
        step = xy[..., k, :] - prev
        prev = xy[..., k, :]
        forward = step[..., 0] * np.cos(last) + step[..., 1] * np.sin(last) > 0
        moving = np.hypot(step[..., 0], step[..., 1]) >= min_step_m
        last = np.where(moving & forward, np.arctan2(step[..., 1], step[..., 0]), last)
        out[..., k] = last
    return out


def _interp_last_axis(t: np.ndarray, t_knots: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation of `values` (..., len(t_knots)) at times `t` along the last axis."""
    j = np.clip(np.searchsorted(t_knots, t, side="right") - 1, 0, len(t_knots) - 2)
    w = (t - t_knots[j]) / (t_knots[j + 1] - t_knots[j])
    return values[..., j] * (1 - w) + values[..., j + 1] * w
