"""`HybridPlanner`: AnchDrive proposals → plausibility → EPDMS ranking → OSQP comfort smoothing → plan.

Every stage can be switched off in `configs/planner.yaml`, so the baselines and ablations are
configs, not code forks. `plan` never raises for a valid `Scene`: a failing stage falls back
and the result says which fallback fired.

Ranking score of candidate i (weights in `ranking`)::

    r_i = P_i · Π_{m ∈ gates} u_mi · Σ_m w_m u_mi / Σ_m w_m  +  w_conf · confidence_i,
    u_mi = rule_mi^(1 − λ_m) · learned_mi^λ_m

with the gates NC, DAC, DDC, TLC and the weighted sub-scores EP, TTC, LK, HC, EC of the rank-mode
scorer (forecasts from the t0 boxes, route from the command), each blended geometrically with the
model's learned prediction of the same eval-mode sub-score (`learned.blend` λ; 0 = the rule alone,
and a rule score of 0 stays 0), the model's confidence, and the plausibility P_i (0 for a plan that
drives backwards against the t0 heading or flips its heading; such plans always rank last). A
"brake in lane along the current heading" candidate is always in the pool, so a plausible plan
always exists; where the caller passes its plan from 0.5 s earlier, that plan's continuations join
the pool (`continued_plan`, `continued_motion_plans`), so a plan consistent with it is on offer.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from pydantic import Field, field_validator, model_validator

from hybridplan import metrics
from hybridplan.config import CONFIG_DIR, StrictModel, deep_merge, load_config, resolve_path
from hybridplan.scene import AGENT_FUTURE_STEPS, DT_S, FUTURE_TIMES_S, Scene, wrap_angle
from hybridplan.scoring.forecast import along_track
from hybridplan.sim.simulate import STEPS_PER_POSE, SimStart, SimulatedStates, sim_start_at

GATES = tuple(m.name for m in metrics.GATES)
WEIGHTED = tuple(m.name for m in metrics.WEIGHTED)
METRICS = (*GATES, *WEIGHTED, metrics.EPDMS.upper())
"""The upper-case labels of `hybridplan.metrics` that the ranking config, the evaluation and the tables read."""
PET = "PET"
"""`PlanResult.sub_scores` key of the rank-mode post-encroachment time (s) where the scorer gives it."""
PET_ENTERING = "PETe"
"""`PlanResult.sub_scores` key of the post-encroachment time (s) against the cars that may enter the map."""
IMPLAUSIBLE_RANK = -1.0
"""Ranking score of an implausible candidate: below any plausible one in every ranking mode."""
MAX_ABS_PREVIOUS_M = 1e4
"""A previous plan with a coordinate beyond this is ignored like a non-finite one."""


class ModelStage(StrictModel):
    enabled: bool = True
    checkpoint: str = "checkpoints/anchdrive.pt"
    denoising_steps: int | None = Field(1, ge=1, le=5)
    """DDIM steps from the hybrid anchors (null: the checkpoint's, 2). One is as good on val (+0.09 ± 0.12
    EPDMS, docs/RESULTS.md) for one decoder pass less."""
    device: str = "cpu"
    seed: int = 0
    torch_threads: int | None = Field(1, ge=1)
    """Intra-op threads for inference (process-wide); batch-1 inference of this small model gains nothing
    from more, and extra threads spinning against other work on a 2-core machine cost 100× (null = torch's choice)."""
    trace: bool = True
    """Run the network through TorchScript traces, one per input shape (`hybridplan.model.traced`): the
    same outputs bit for bit at about half the CPU time of the eager network at batch 1."""


class ProposalStage(StrictModel):
    include_pdm: bool = True
    """Rank the PDM-Closed proposals (route-following IDM × lateral offsets) beside the model's candidates."""
    brake_decel_mps2: float = Field(3.0, gt=0)
    """Deceleration of the always-present "brake in lane along the current heading" candidate, at least:
    an ego already braking harder keeps its own deceleration, up to `brake_max_decel_mps2`."""
    brake_max_decel_mps2: float = Field(8.0, gt=0)
    previous_plan: bool = True
    """Where the caller passes the plan from 0.5 s earlier, rank it too, advanced by one step
    (`continued_plan`): a candidate that keeps the plan where it is still good (temporal consistency, EC)."""
    previous_blend_s: list[float] = Field(default_factory=lambda: [1.5, 2.0, 2.5, 3.0, 4.0])
    """With `previous_plan`, also the previous plan's simulated motion driven from the current state
    (`continued_motion_plans`), the difference at t0 fading over each of these times (s); [] for none.
    Chosen on val (docs/RESULTS.md): these five pass EC more often than 2 s alone."""

    @field_validator("previous_blend_s")
    @classmethod
    def _positive_blends(cls, blends: list[float]) -> list[float]:
        if any(not np.isfinite(b) or b <= 0 for b in blends):
            raise ValueError(f"proposals.previous_blend_s: every time must be > 0 s, got {blends}")
        return blends

    @model_validator(mode="after")
    def _brake_range(self):
        if self.brake_max_decel_mps2 < self.brake_decel_mps2:
            raise ValueError(f"proposals.brake_max_decel_mps2: must be >= brake_decel_mps2 "
                             f"({self.brake_decel_mps2}), got {self.brake_max_decel_mps2}")
        return self


class PlausibilityStage(StrictModel):
    """What makes a plan implausible (it then ranks last whatever its scores)."""

    max_backward_m: float = Field(1.0, gt=0)
    """A pose further than this behind the t0 position, measured along the t0 heading."""
    max_heading_step_rad: float = Field(1.5, gt=0)
    """A heading change larger than this between consecutive poses (0.5 s apart, t0 included): a flip."""
    max_reverse_step_m: float = Field(0.5, gt=0)
    """A step between consecutive poses moving more than this backwards along the heading at either end."""


class ScorerStage(StrictModel):
    enabled: bool = True
    config: str = "configs/scoring.yaml"
    robust: dict[str, Any] | None = Field(default_factory=lambda: {
        "enabled": True, "brake_lead": {"enabled": False}, "accelerating": {"enabled": True},
        "follower": {"enabled": True}})
    """The rank-mode robust rule (several futures per agent, `docs/scoring.md`) for this planner's
    ranking: keys of the scoring config's `robust` block, merged over it (null: that block as it is,
    which PDM-Closed keeps). Shipped (val, docs/RESULTS.md): no braking lead (with the learned NC and
    TTC in the ranking, the lead's most likely future scored best), the accelerating-crosser
    hypothesis (a vehicle crossing or oncoming the route may accelerate) and the standing follower (a
    vehicle standing right behind the ego may move off)."""
    robust_model_candidates: bool = False
    """NC and TTC of the model's candidates judged by the robust rule (a second rank-mode scorer with
    `robust.enabled`), the other candidates' by `robust` above. PDM proposals keep their distance to the
    forecast leader by construction (IDM); the model's modes do not, and most of the planner's
    collisions that its rule half avoids are model modes driving into a lead that slows. Off: on val it
    changed EPDMS by +0.01 ± 0.08 for one more rank-mode context per plan (docs/RESULTS.md). The result's
    `sub_scores["EPDMS"]` stays the one-future score; the ranking reads the sub-scores."""

    @field_validator("robust", mode="before")
    @classmethod
    def _robust_block(cls, value):
        """A block of the scoring config's `robust` keys, checked against them here so a bad key is named
        in the planner config; null passes."""
        if value is None:
            return None
        if not isinstance(value, Mapping):
            raise ValueError(f"expected a block of the scoring config's robust keys (e.g. {{enabled: false}}) or "
                             f"null, got {value!r}")
        from pydantic import ValidationError

        from hybridplan.scoring.config import RobustConfig
        try:
            RobustConfig.model_validate(deep_merge(RobustConfig().model_dump(), value))
        except ValidationError as exc:
            raise ValueError("; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors()))
        return dict(value)


class CrossingPenalty(StrictModel):
    """A plan that reaches a crossing agent's forecast path soon after the agent ranks lower: its score
    is multiplied by 1 − weight · clip(1 − PET / horizon_s, 0, 1), PET being the rank scorer's
    post-encroachment time (`hybridplan.scoring.encroachment`). A gap of 0 costs `weight`, one of
    `horizon_s` or more nothing. Chosen on val (docs/RESULTS.md)."""

    weight: float = Field(0.3, ge=0, le=1)
    horizon_s: float = Field(2.0, gt=0)

    def factor(self, pet_s: np.ndarray) -> np.ndarray:
        return 1.0 - self.weight * np.clip(1.0 - np.asarray(pet_s, dtype=np.float64) / self.horizon_s, 0.0, 1.0)


class RankingWeights(StrictModel):
    EP: float = Field(5.0, ge=0)
    TTC: float = Field(5.0, ge=0)
    LK: float = Field(2.0, ge=0)
    HC: float = Field(2.0, ge=0)
    EC: float = Field(2.0, ge=0)
    confidence: float = Field(0.0, ge=0)
    use_previous_plan: bool = True
    """Where the caller passes the plan from 0.5 s earlier, rank EC against it (temporal consistency)."""
    gates: list[str] = Field(default_factory=lambda: list(GATES))
    crossing: CrossingPenalty = Field(default_factory=CrossingPenalty)
    entering: CrossingPenalty = Field(default_factory=CrossingPenalty)
    """The same penalty for the post-encroachment time against the cars that may enter the map at its
    live entry lanes (the rank scorer's `entering_gap_s`, `hybridplan.scoring.entering`); weight 0 = off.
    Chosen on val (docs/RESULTS.md)."""

    @field_validator("gates")
    @classmethod
    def _known_metrics(cls, gates: list[str]) -> list[str]:
        allowed = (*GATES, *WEIGHTED)
        for g in gates:
            if g not in allowed:
                raise ValueError(f"unknown metric {g!r}; gates are metric names from {', '.join(allowed)}")
        if len(set(gates)) != len(gates):
            raise ValueError(f"a metric is named twice in {gates}")
        return gates

    @model_validator(mode="after")
    def _some_weight(self) -> "RankingWeights":
        if not any(getattr(self, m) > 0 for m in WEIGHTED):
            raise ValueError(f"at least one of {', '.join(WEIGHTED)} must be > 0 (all 0 ranks every candidate equal)")
        return self


class SmootherStage(StrictModel):
    enabled: bool = True
    config: str = "configs/solver.yaml"
    recheck: bool = True
    """Score the smoothed plan again; keep the raw winner when smoothing fails a gate the raw winner passed
    or lowers the ranking score by more than `recheck_tolerance`."""
    recheck_tolerance: float = Field(0.02, ge=0)
    skip_comfortable: bool = True
    """Leave a raw winner that already passes the rank-mode HC and EC as it is: there is nothing to polish,
    and neither the smoother nor the re-check runs (`smoothing_skipped`)."""


class LearnedStage(StrictModel):
    """How the model's learned sub-scores enter the ranking (issue #12): per metric the weight λ of the
    learned probability in the geometric blend with the rule score. Metrics not named keep the rule."""

    forecasts: bool = False
    """Rank-mode NC and TTC judged against the model's multimodal agent forecasts (with the robust rule:
    every mode above `robust.min_probability`); agents it does not forecast keep the rule's. Off by the
    val choice (docs/RESULTS.md): the lane-following rule's futures ranked better."""
    blend: dict[str, float] = Field(default_factory=lambda: {"NC": 0.5, "TTC": 0.5})
    """Chosen on val (docs/RESULTS.md): the learned NC and TTC at half weight; the rule alone elsewhere."""

    @field_validator("blend")
    @classmethod
    def _known(cls, blend: dict[str, float]) -> dict[str, float]:
        from hybridplan.model.heads import SUBSCORE_NAMES

        for name, weight in blend.items():
            if name not in SUBSCORE_NAMES:
                raise ValueError(f"unknown learned sub-score {name!r}; the model predicts {', '.join(SUBSCORE_NAMES)}")
            if not 0.0 <= weight <= 1.0:
                raise ValueError(f"blend weight of {name} must lie in [0, 1], got {weight}")
        return blend


class FallbackStage(StrictModel):
    pdm_closed: bool = True
    """Use PDM-Closed proposals when the model is off or fails."""


class PlannerConfig(StrictModel):
    model: ModelStage = Field(default_factory=ModelStage)
    proposals: ProposalStage = Field(default_factory=ProposalStage)
    plausibility: PlausibilityStage = Field(default_factory=PlausibilityStage)
    scorer: ScorerStage = Field(default_factory=ScorerStage)
    ranking: RankingWeights = Field(default_factory=RankingWeights)
    learned: LearnedStage = Field(default_factory=LearnedStage)
    smoother: SmootherStage = Field(default_factory=SmootherStage)
    fallback: FallbackStage = Field(default_factory=FallbackStage)


@dataclass
class PlanResult:
    """Everything `plan` decided, for inspection and figures. Arrays are in the ego frame at t0."""

    trajectory_xyh: np.ndarray
    """(8, 3) the output plan: poses at 0.5 s .. 4 s."""
    raw_trajectory_xyh: np.ndarray
    """(8, 3) the chosen candidate before smoothing."""
    candidates_xyh: np.ndarray
    """(M, 8, 3) every candidate ranked."""
    anchors_xyh: np.ndarray
    """(M, 8, 3) the anchor each candidate started from (equal to the candidate for PDM proposals)."""
    anchor_source: tuple[str, ...]
    """Per candidate: static / a dynamic head name / pdm_closed / constant_velocity / brake / previous."""
    model_scores: np.ndarray
    sub_scores: dict[str, np.ndarray]
    """The rank-mode rule scores per metric (M,)."""
    ranking_scores: np.ndarray
    plausible: np.ndarray
    """(M,) False for a candidate that drives backwards against the t0 heading or flips its heading."""
    chosen_index: int
    smoothed: bool
    fallbacks: list[str] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)
    unsafe: bool = False
    """Every plausible candidate failed a gate; the least bad one was taken."""
    proposal_source: str = "model"
    learned_scores: dict[str, np.ndarray] | None = None
    """The model's learned sub-score probabilities per metric (M,), where the model ran."""


@dataclass(frozen=True)
class _Candidates:
    """The pool to rank: (M, 8, 3) plans, their anchors, labels and model confidences."""

    plans_xyh: np.ndarray
    anchors_xyh: np.ndarray
    labels: tuple[str, ...]
    confidence: np.ndarray
    source: str
    from_model: np.ndarray     # (M,) bool: the model's own candidates


class HybridPlanner:
    """The model → scorer → smoother pipeline. Build with `from_config`."""

    def __init__(self, config: PlannerConfig):
        self.config = config
        self.policy = None
        self.model_error: str | None = None
        if config.model.enabled:
            import torch

            from hybridplan.model import AnchDrivePolicy

            if config.model.torch_threads:
                torch.set_num_threads(config.model.torch_threads)

            try:
                self.policy = AnchDrivePolicy.from_checkpoint(
                    resolve_path(config.model.checkpoint), device=config.model.device,
                    denoising_steps=config.model.denoising_steps, seed=config.model.seed,
                    trace=config.model.trace)
            except Exception as exc:  # a missing or corrupt checkpoint must not stop planning
                self.model_error = f"{type(exc).__name__}: {exc}"
        from hybridplan.scoring import EPDMScorer, ScoringConfig

        robust = None if config.scorer.robust is None else {"robust": config.scorer.robust}
        self.scorer = EPDMScorer(load_config(ScoringConfig, resolve_path(config.scorer.config), robust), mode="rank")
        self._ranks_crossing = config.ranking.crossing.weight > 0
        self._ranks_entering = config.ranking.entering.weight > 0
        self.robust_scorer = EPDMScorer(load_config(ScoringConfig, resolve_path(config.scorer.config),
                                                    {"robust": {"enabled": True}}), mode="rank") \
            if config.scorer.robust_model_candidates else None
        self.smoother = None
        if config.smoother.enabled:
            from solvers import ComfortBounds, KinematicSmoother, SolverConfig

            self.smoother = KinematicSmoother(SolverConfig.from_yaml(resolve_path(config.smoother.config)).smoother,
                                              ComfortBounds(**self.scorer.config.history_comfort.model_dump()))

    @classmethod
    def from_config(cls, source: str | Path | Mapping | None = None,
                    overrides: Sequence[str] | Mapping | None = None) -> "HybridPlanner":
        """`source`: a YAML path, a dict, or None for `configs/planner.yaml`; overrides as `key=value`."""
        if source is None:
            source = CONFIG_DIR / "planner.yaml"
        return cls(load_config(PlannerConfig, source, overrides))

    @property
    def static_anchors_xyh(self) -> np.ndarray | None:
        return None if self.policy is None else self.policy.static_anchors_xyh

    # ------------------------------------------------------------------------------------
    def plan(self, scene: Scene, previous_xyh: np.ndarray | None = None) -> PlanResult:
        """Plan one scene. `previous_xyh`: this planner's plan from 0.5 s earlier, (8, 3) in this
        scene's ego frame; when given, the ranking's EC term favours candidates consistent with it.
        A previous plan of another shape is a `ValueError`; a non-finite one is ignored and flagged."""
        return self.plan_batch([scene], None if previous_xyh is None else [previous_xyh])[0]

    def plan_batch(self, scenes: Sequence[Scene],
                   previous_xyh: Sequence[np.ndarray | None] | None = None) -> list[PlanResult]:
        """Plan several scenes; the model runs once on the whole batch."""
        if previous_xyh is not None and len(previous_xyh) != len(scenes):
            raise ValueError(f"previous_xyh: {len(previous_xyh)} plans for {len(scenes)} scenes")
        previous = [_previous_plan(p) for p in (previous_xyh if previous_xyh is not None else [None] * len(scenes))]
        observations = [s.observation() for s in scenes]
        fallbacks: list[list[str]] = [[] for _ in scenes]
        # the PDM-Closed proposals and the previous plan's continuations first, so the model's head call
        # scores them beside its own modes
        rule, rule_ms, extra = [None] * len(scenes), [0.0] * len(scenes), None
        rule_tracks, continued = [None] * len(scenes), [None] * len(scenes)
        for k, obs in enumerate(observations):
            t = time.perf_counter()
            continued[k] = self._continued(obs, previous[k][0], fallbacks[k])
            if self.policy is not None and self.config.proposals.include_pdm:
                rule[k] = self._fallback_proposals(obs, fallbacks[k])
                if rule[k][1] == "pdm_closed":  # the rank context is built: the model reuses its forecasts
                    rule_tracks[k] = self._model_rule_tracks(obs)
            rule_ms[k] = (time.perf_counter() - t) * 1e3
        if self.policy is not None and self.config.proposals.include_pdm:
            extra = [np.concatenate([r[0], self._brake(obs)[None], c])
                     for r, obs, c in zip(rule, observations, continued)]
        t0 = time.perf_counter()
        model_pass, model_failure = None, None
        if self.policy is not None:
            try:
                model_pass = self.policy.run(observations, forecasts=self.config.learned.forecasts, extra_xyh=extra,
                                             rule_tracks=rule_tracks)
            except Exception as exc:
                model_failure = f"model_failed: {type(exc).__name__}: {exc}"
        model_ms = (time.perf_counter() - t0) * 1e3 / max(1, len(scenes))
        results = []
        for k, obs in enumerate(observations):
            notes = []
            if self.config.model.enabled and self.policy is None:
                notes.append(f"model_unavailable: {self.model_error}")
            if model_failure:
                notes.append(model_failure)
            if self.policy is not None and self.policy.trace_error:
                notes.append(f"model_trace_failed: {self.policy.trace_error}; the eager network used")
            prev, note = previous[k]
            if note:
                notes.append(note)
            fallbacks[k][:0] = notes
            props = model_pass.proposals[k] if model_pass is not None else None
            learned = None if model_pass is None else _LearnedScorer(model_pass, k, fallbacks[k])
            results.append(self._finish(obs, props, learned, fallbacks[k], model_ms, prev, continued[k], rule[k],
                                        rule_ms[k]))
        return results

    def _finish(self, scene: Scene, props, learned: "_LearnedScorer | None", fallbacks: list[str], model_ms: float,
                previous: np.ndarray | None, continued: np.ndarray, rule: tuple[np.ndarray, str] | None = None,
                rule_ms: float = 0.0) -> PlanResult:
        timings = {"model": model_ms}
        # 1. the candidate pool: model (+ PDM-Closed) or fallback proposals, plus braking in lane and the
        #    previous plan's continuations; the model's learned sub-scores of every candidate (on the
        #    scene it already encoded)
        t = time.perf_counter()
        forecast = self._learned_forecast(scene, props, fallbacks)
        pool = self._candidates(scene, props, fallbacks, continued, rule)
        learned_scores = None
        if (learned is not None and pool.source == "model" and props.subscores is not None
                and self.config.learned.blend):
            learned_scores = learned.pool(props, pool.plans_xyh)
        timings["proposals"] = rule_ms + (time.perf_counter() - t) * 1e3

        # 2. plausibility: nothing that drives backwards or flips its heading may win
        plausible = plausible_plans(pool.plans_xyh, scene, self.config.plausibility)

        # 3. scores and ranking; the least bad plausible candidate when every plausible one fails a gate
        t = time.perf_counter()
        sub, ranking = self._rank(scene, pool.plans_xyh, pool.confidence, learned_scores, fallbacks, previous,
                                  forecast, pool.from_model)
        timings["scoring"] = (time.perf_counter() - t) * 1e3
        gate = np.prod([sub[g] for g in self.config.ranking.gates], axis=0) if sub else np.ones(len(plausible))
        unsafe = bool(sub) and not np.any((gate > 0) & plausible)
        if unsafe:
            ranking = self.least_bad_score(sub, pool.confidence)
            fallbacks.append("all_candidates_unsafe: least bad candidate taken")
        top = int(np.argmax(ranking))
        ranking = np.where(plausible, ranking, IMPLAUSIBLE_RANK)
        best = int(np.argmax(ranking))
        if not plausible[top]:
            fallbacks.append(f"implausible_winner_dropped: #{top} ({pool.labels[top]}) drives backwards or flips "
                             f"heading; #{best} ({pool.labels[best]}) taken")
        raw = np.asarray(pool.plans_xyh[best], dtype=np.float64)

        # 4. smoothing, kept only if the smoothed plan is still plausible
        t = time.perf_counter()
        recheck_learned = None if learned_scores is None else (lambda plan: learned.scores(plan))
        final, smoothed = self._smooth(scene, raw, sub, ranking[best], pool.confidence[best], best, fallbacks,
                                       previous, recheck_learned, forecast)
        if smoothed and not plausible_plans(final[None], scene, self.config.plausibility)[0]:
            fallbacks.append("smoothing_rejected: the smoothed plan is implausible; raw winner kept")
            final, smoothed = raw, False
        timings["smoothing"] = (time.perf_counter() - t) * 1e3
        timings["total"] = sum(timings.values())
        return PlanResult(trajectory_xyh=final, raw_trajectory_xyh=raw, candidates_xyh=np.asarray(pool.plans_xyh),
                          anchors_xyh=np.asarray(pool.anchors_xyh), anchor_source=pool.labels,
                          model_scores=pool.confidence, sub_scores=sub, ranking_scores=ranking, plausible=plausible,
                          chosen_index=best, smoothed=smoothed, fallbacks=fallbacks, timings_ms=timings,
                          unsafe=unsafe, proposal_source=pool.source, learned_scores=learned_scores)

    def _learned_forecast(self, scene: Scene, props, fallbacks: list[str]):
        """The model's multimodal forecasts as rank-mode agent tracks (`learned.forecasts`), else None
        (the scorer's rule forecaster). The same object serves every scorer call of this plan."""
        if not self.config.learned.forecasts or props is None or props.forecast is None:
            return None
        from hybridplan.scoring import tracks_from_modes

        fc = props.forecast
        try:
            return tracks_from_modes(scene.agents, fc.agent_rows, fc.xy_m, fc.heading_rad, fc.probs)
        except ValueError as exc:
            fallbacks.append(f"learned_forecast_unusable: {exc}; rule forecasts used")
            return None

    def _candidates(self, scene: Scene, props, fallbacks: list[str], continued: np.ndarray,
                    rule: tuple[np.ndarray, str] | None = None) -> _Candidates:
        """The pool: the model's modes, the PDM-Closed proposals (`rule` when already computed, else
        computed here if needed), braking in lane and the previous plan's continuations (`_continued`)."""
        if props is not None and _finite(props.trajectories_xyh):
            cands, anchors, labels, conf = (props.trajectories_xyh, props.anchors_xyh, tuple(props.anchor_source),
                                            np.asarray(props.scores, dtype=np.float64))
            source, n_model = "model", len(props.trajectories_xyh)
            if self.config.proposals.include_pdm:
                pdm, pdm_source = rule or self._fallback_proposals(scene, fallbacks)
                cands, anchors = np.concatenate([cands, pdm]), np.concatenate([anchors, pdm])
                labels, conf = labels + (pdm_source,) * len(pdm), np.concatenate([conf, np.zeros(len(pdm))])
        else:
            if props is not None:
                fallbacks.append("model_output_not_finite")
            cands, source = rule or self._fallback_proposals(scene, fallbacks)
            anchors, labels, conf, n_model = cands, (source,) * len(cands), np.zeros(len(cands)), 0
        tail = np.concatenate([self._brake(scene)[None], continued])
        tail_labels = ("brake",) + ("previous",) * (len(tail) - 1)
        return _Candidates(plans_xyh=np.concatenate([np.asarray(cands, dtype=np.float64), tail]),
                           anchors_xyh=np.concatenate([np.asarray(anchors, dtype=np.float64), tail]),
                           labels=labels + tail_labels, confidence=np.concatenate([conf, np.zeros(len(tail))]),
                           source=source, from_model=np.arange(len(labels) + len(tail)) < n_model)

    def _continued(self, scene: Scene, previous: np.ndarray | None, fallbacks: list[str]) -> np.ndarray:
        """The previous plan's continuations (P, 8, 3): advanced by one step, and its simulated motion
        from the current state; none (0, 8, 3) without a previous plan or `proposals.previous_plan`."""
        cfg = self.config.proposals
        none = np.empty((0, len(FUTURE_TIMES_S), 3))
        if previous is None or not cfg.previous_plan:
            return none
        plans = continued_plan(previous)[None]
        if cfg.previous_blend_s:
            try:
                run, start = self.scorer.previous_run(scene, previous), sim_start_at(scene.ego, -1)
                plans = np.concatenate([plans, continued_motion_plans(run, start, cfg.previous_blend_s)])
            except Exception as exc:
                fallbacks.append(f"previous_motion_failed: {type(exc).__name__}: {exc}; its poses continued alone")
        if not np.all(np.isfinite(plans)):
            fallbacks.append("previous_continuation_not_finite: dropped")
            return none
        return plans

    def _brake(self, scene: Scene) -> np.ndarray:
        """The brake candidate: `brake_decel_mps2`, or the ego's own deceleration where it brakes harder."""
        cfg = self.config.proposals
        decel = min(max(cfg.brake_decel_mps2, -scene.ego.accel_mps2), cfg.brake_max_decel_mps2)
        return brake_in_lane_plan(scene, decel)

    def _model_rule_tracks(self, scene: Scene):
        """The model's lane-following rule forecast of every agent, from the built rank context: its own
        forecasts where the scorer forecasts with the same rule (`FeatureExtractor.rule`), else the rule
        run on the context's lane index."""
        ctx = self.scorer.context(scene)
        rule = self.policy.features.rule
        if (self.scorer.forecaster == rule and self.scorer.config.sim.dt_s == DT_S
                and ctx.likely_tracks.xy_m.shape[1] == AGENT_FUTURE_STEPS):
            return ctx.likely_tracks
        return rule.forecast(scene.agents, AGENT_FUTURE_STEPS, DT_S, map_data=scene.map, lane_index=ctx.geom.lane_index)

    def _fallback_proposals(self, scene: Scene, fallbacks: list[str]) -> tuple[np.ndarray, str]:
        """PDM-Closed proposals (the rank scorer's reference set, with the rule forecasts: the rule half
        proposes as PDM-Closed does, whatever forecasts the ranking uses), else constant velocity."""
        if self.config.fallback.pdm_closed:
            try:
                return np.asarray(self.scorer.context(scene).proposals.poses_xyh), "pdm_closed"
            except Exception as exc:
                fallbacks.append(f"pdm_closed_failed: {type(exc).__name__}: {exc}")
        return constant_velocity_plan(scene)[None], "constant_velocity"

    def _rank(self, scene: Scene, cands: np.ndarray, conf: np.ndarray, learned: Mapping[str, np.ndarray] | None,
              fallbacks: list[str], previous: np.ndarray | None, forecast=None, model_rows: np.ndarray | None = None):
        if not self.config.scorer.enabled:
            return {}, conf.copy()
        sub = None
        if previous is not None:
            try:
                sub = sub_scores(self.scorer.score(scene, cands, previous=previous, forecast=forecast,
                                                    crossing=self._ranks_crossing,
                                                    entering=self._ranks_entering))
            except Exception as exc:  # rank without EC's previous plan before giving up the gates
                fallbacks.append(f"previous_plan_ignored: scoring with it failed ({type(exc).__name__}: {exc})")
        if sub is None:
            try:
                sub = sub_scores(self.scorer.score(scene, cands, forecast=forecast, crossing=self._ranks_crossing,
                                                    entering=self._ranks_entering))
            except Exception as exc:
                fallbacks.append(f"scorer_failed: {type(exc).__name__}: {exc}; model confidence used")
                return {}, conf.copy()
        if self.robust_scorer is not None and model_rows is not None and model_rows.any():
            try:
                robust = self.robust_scorer.score(scene, cands[model_rows], forecast=forecast)
                for name in ("NC", "TTC"):
                    sub[name] = sub[name].copy()
                    sub[name][model_rows] = robust.metric(name.lower())
            except Exception as exc:
                fallbacks.append(f"robust_scoring_failed: {type(exc).__name__}: {exc}; one future per agent used")
        return sub, self.ranking_score(sub, conf, learned)

    def blended(self, sub: Mapping[str, np.ndarray], learned: Mapping[str, np.ndarray] | None) -> dict:
        """The rule scores blended with the learned ones: rule^(1 − λ) · learned^λ per `learned.blend`."""
        if not learned:
            return dict(sub)
        out = dict(sub)
        for name, lam in self.config.learned.blend.items():
            if lam > 0 and name in learned:
                out[name] = np.asarray(sub[name]) ** (1.0 - lam) * np.clip(learned[name], 1e-6, 1.0) ** lam
        return out

    def ranking_score(self, sub: Mapping[str, np.ndarray], conf: np.ndarray,
                      learned: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
        w = self.config.ranking
        sub = self.blended(sub, learned)
        gate = np.prod([sub[g] for g in w.gates], axis=0) if w.gates else np.ones(len(conf))
        weights = {m: getattr(w, m) for m in WEIGHTED}
        weighted = sum(weights[m] * sub[m] for m in WEIGHTED) / sum(weights.values())
        if PET in sub:
            weighted = weighted * w.crossing.factor(sub[PET])
        if PET_ENTERING in sub:
            weighted = weighted * w.entering.factor(sub[PET_ENTERING])
        return gate * weighted + w.confidence * conf

    def least_bad_score(self, sub: Mapping[str, np.ndarray], conf: np.ndarray) -> np.ndarray:
        """When every candidate fails a gate: in order, NC (a collision is the worst failure, and a map
        gate that every candidate fails says more about the map than about the plans), the number of
        map gates (DAC, DDC, TLC) passed, then the weighted score. A lexicographic order written as one
        score: each level's weight exceeds everything the levels below it can add."""
        w = self.config.ranking
        maps = [g for g in w.gates if g != "NC"]
        nc = sub["NC"] if "NC" in w.gates else np.ones(len(conf))
        weighted = self.ranking_score({**sub, **{g: np.ones(len(conf)) for g in w.gates}}, conf)
        below_nc = 2.0 * len(maps) + 2.0        # > 2 · (map gates) + the weighted score (at most 1)
        return (2.0 * below_nc * nc + 2.0 * sum((sub[g] for g in maps), np.zeros(len(conf)))
                + weighted / (1.0 + w.confidence + 1e-9))

    def _smooth(self, scene: Scene, raw: np.ndarray, sub, raw_rank: float, raw_conf: float, best: int,
                fallbacks: list[str], previous: np.ndarray | None, learned=None,
                forecast=None) -> tuple[np.ndarray, bool]:
        if self.smoother is None:
            return raw, False
        if self.config.smoother.skip_comfortable and sub and sub["HC"][best] >= 1.0 and sub["EC"][best] >= 1.0:
            fallbacks.append("smoothing_skipped: the raw winner passes HC and EC")
            return raw, False
        from solvers import InitialState

        history = None
        if self.config.scorer.enabled:  # the scorer's HC history, so the smoother checks what it scores
            try:
                ctx = self.scorer.context(scene, forecast)
                history = np.column_stack([ctx.history_xy_m, ctx.history_heading_rad])
            except Exception as exc:
                fallbacks.append(f"smoother_history_unavailable: {type(exc).__name__}: {exc}")
        try:
            res = self.smoother.smooth(raw, InitialState(max(0.0, scene.ego.speed_mps), scene.ego.accel_mps2, 0.0,
                                                         history))
        except Exception as exc:
            fallbacks.append(f"smoother_failed: {type(exc).__name__}: {exc}")
            return raw, False
        if not res.success:
            fallbacks.append(f"smoother_failed: {res.status.value}; raw winner kept")
            return raw, False
        if not res.comfort_ok:
            fallbacks.append("smoother_best_effort: comfort bounds not met")
        out = np.asarray(res.xyh, dtype=np.float64)
        if self.config.smoother.recheck and sub and self.config.scorer.enabled:
            try:
                check = sub_scores(self.scorer.score(scene, out[None], previous=previous, forecast=forecast,
                                                      crossing=self._ranks_crossing,
                                                      entering=self._ranks_entering))
            except Exception as exc:
                fallbacks.append(f"recheck_failed: {type(exc).__name__}: {exc}; raw winner kept")
                return raw, False
            # worse: a gate lost (then the smoothed plan's learned scores are not needed) or the score down
            worse = (any(check[g][0] < sub[g][best] for g in self.config.ranking.gates)
                     or self.ranking_score(check, np.array([raw_conf]), None if learned is None else learned(out))[0]
                     < raw_rank - self.config.smoother.recheck_tolerance)
            if worse:
                fallbacks.append("smoothing_rejected: the re-check scored it worse; raw winner kept")
                return raw, False
        return out, True


class _LearnedScorer:
    """The model's learned sub-scores of one scene's candidates, from the pass that encoded it."""

    def __init__(self, model_pass, index: int, fallbacks: list[str]):
        self.model_pass, self.index, self.fallbacks = model_pass, index, fallbacks

    def pool(self, props, plans_xyh: np.ndarray) -> dict[str, np.ndarray] | None:
        """Learned scores of the whole pool: the model's own candidates, then the extra ones."""
        n = len(props.trajectories_xyh)
        extra = props.extra_subscores
        if extra is None or len(next(iter(extra.values()))) != len(plans_xyh) - n:
            extra = self.scores(plans_xyh[n:])
        if extra is None:
            return None
        return {k: np.concatenate([v, extra[k]]) for k, v in props.subscores.items()}

    def scores(self, plans_xyh: np.ndarray) -> dict[str, np.ndarray] | None:
        try:
            return self.model_pass.subscores(self.index, np.asarray(plans_xyh).reshape(-1, len(FUTURE_TIMES_S), 3))
        except Exception as exc:  # rank with the rule scores alone rather than fail
            self.fallbacks.append(f"learned_scores_failed: {type(exc).__name__}: {exc}; rule scores alone")
            return None


def sub_scores(table) -> dict[str, np.ndarray]:
    """A ScoreTable's metrics keyed by their upper-case names (NC … EC, EPDMS), and in rank mode the
    post-encroachment time against crossing agents in s (PET, inf without a conflict) and against the
    cars that may enter the map (PETe), where the table has them."""
    out = {m: np.asarray(table.metric(m.lower()), dtype=np.float64) for m in METRICS}
    if table.crossing_gap_s is not None:
        out[PET] = np.asarray(table.crossing_gap_s, dtype=np.float64)
    if table.entering_gap_s is not None:
        out[PET_ENTERING] = np.asarray(table.entering_gap_s, dtype=np.float64)
    return out


def _previous_plan(previous) -> tuple[np.ndarray | None, str | None]:
    """The caller's previous plan checked at the API border: (plan or None, fallback note or None)."""
    if previous is None:
        return None, None
    try:
        arr = np.asarray(previous, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"previous_xyh: not a numeric array ({exc})") from None
    if arr.shape != (len(FUTURE_TIMES_S), 3):
        raise ValueError(f"previous_xyh: expected shape ({len(FUTURE_TIMES_S)}, 3) (x, y, heading at 0.5 .. 4 s "
                         f"in this scene's ego frame), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) >= MAX_ABS_PREVIOUS_M):
        return None, "previous_plan_ignored: not finite or beyond 1e4 m; EC ranked without it"
    return arr, None


def _along_t0_heading(scene: Scene, distance_m: np.ndarray) -> np.ndarray:
    """(8, 3) poses `distance_m` ahead of the t0 pose along the t0 heading."""
    xy0, h0 = scene.ego.history_xy_m[-1], float(scene.ego.history_heading_rad[-1])
    xy = xy0 + distance_m[:, None] * np.array([np.cos(h0), np.sin(h0)])
    return np.column_stack([xy, np.full(len(distance_m), h0)])


def constant_velocity_plan(scene: Scene) -> np.ndarray:
    """Keep the current speed and heading for 4 s: (8, 3) poses."""
    return _along_t0_heading(scene, max(0.0, scene.ego.speed_mps) * FUTURE_TIMES_S)


def brake_in_lane_plan(scene: Scene, decel_mps2: float) -> np.ndarray:
    """Brake at `decel_mps2` to a stop along the t0 heading: (8, 3) poses (always plausible)."""
    dist, _ = along_track(np.array([max(0.0, scene.ego.speed_mps)]), np.array([-decel_mps2]), np.inf, FUTURE_TIMES_S)
    return _along_t0_heading(scene, dist[0])


def continued_plan(previous_xyh: np.ndarray) -> np.ndarray:
    """The plan from 0.5 s earlier, in this scene's ego frame (its poses lie 0 .. 3.5 s from now),
    advanced by one step: (8, 3) poses, its own at 0.5 .. 3.5 s and one at 4 s that repeats its last
    step turned by its last heading change (constant speed and yaw rate)."""
    p = np.asarray(previous_xyh, dtype=np.float64)
    turn = float(wrap_angle(p[-1, 2] - p[-2, 2]))
    c, s = np.cos(turn), np.sin(turn)
    dx, dy = p[-1, :2] - p[-2, :2]
    last = np.array([p[-1, 0] + c * dx - s * dy, p[-1, 1] + s * dx + c * dy, p[-1, 2] + turn])
    return np.vstack([p[1:], last])


def continued_motion_plans(previous_run: SimulatedStates, start: SimStart, blends_s: Sequence[float]) -> np.ndarray:
    """The previous plan's simulated motion from 0.5 s on (its acceleration and heading rate, 0.1 s
    steps; the last ones held to 4 s) driven from the current `start`, the difference to the start's
    acceleration and yaw rate fading linearly over each blend time: (B, 8, 3) poses. EC compares a
    plan's simulated acceleration and heading features with exactly that run's, so tracking such a
    plan starts where the ego is and joins the previous motion without a jump. Euler steps, speed
    clamped at 0 (s_k = max(0, s_k-1 + a_k dt), in closed form: the running minimum of the unclamped sums)."""
    dt = previous_run.dt_s
    n = STEPS_PER_POSE * len(FUTURE_TIMES_S)
    accel = previous_run.accel_mps2[0, STEPS_PER_POSE:-1]
    rate = np.diff(np.unwrap(previous_run.heading_rad[0, STEPS_PER_POSE:])) / dt
    accel = np.concatenate([accel, np.full(n - len(accel), accel[-1])])
    rate = np.concatenate([rate, np.full(n - len(rate), rate[-1])])
    fade = np.clip(1.0 - np.arange(n)[None] * dt / np.asarray(blends_s, dtype=np.float64)[:, None], 0.0, 1.0)
    accel = accel + (start.accel_mps2 - accel[0]) * fade                    # (B, n)
    rate = rate + (start.yaw_rate_radps - rate[0]) * fade
    unclamped = start.speed_mps + np.cumsum(accel * dt, axis=1)
    speed = unclamped - np.minimum(0.0, np.minimum.accumulate(unclamped, axis=1))
    heading = start.heading_rad + np.cumsum(rate * dt, axis=1)
    step = speed * dt
    xy = np.asarray(start.xy_m, dtype=np.float64) + np.cumsum(
        np.stack([step * np.cos(heading), step * np.sin(heading)], axis=-1), axis=1)
    at = slice(STEPS_PER_POSE - 1, None, STEPS_PER_POSE)
    return np.concatenate([xy[:, at], heading[:, at, None]], axis=-1)


def plausible_plans(plans_xyh: np.ndarray, scene: Scene, cfg: PlausibilityStage) -> np.ndarray:
    """(M,) False where a plan (M, 8, 3) is non-finite, reaches more than `max_backward_m` behind the
    t0 pose along the t0 heading, turns by more than `max_heading_step_rad` between consecutive
    poses (t0 included), or moves more than `max_reverse_step_m` backwards along its own heading (at
    either end of a 0.5 s step)."""
    plans = np.asarray(plans_xyh, dtype=np.float64)
    finite = np.all(np.isfinite(plans), axis=(1, 2))
    plans = np.nan_to_num(plans)
    xy0, h0 = scene.ego.history_xy_m[-1], float(scene.ego.history_heading_rad[-1])
    rel = plans[..., :2] - xy0
    behind = (rel @ np.array([np.cos(h0), np.sin(h0)])).min(axis=1) < -cfg.max_backward_m
    heading = np.concatenate([np.full((len(plans), 1), h0), plans[..., 2]], axis=1)
    turn = wrap_angle(np.diff(heading, axis=1))
    flip = np.abs(turn).max(axis=1) > cfg.max_heading_step_rad
    step = np.diff(np.concatenate([np.zeros((len(plans), 1, 2)), rel], axis=1), axis=1)[:, :, None]
    ends = np.stack([heading[:, :-1], heading[:, 1:]], axis=-1)          # the heading at each end of a step
    forward = step[..., 0] * np.cos(ends) + step[..., 1] * np.sin(ends)
    reverse = forward.min(axis=(1, 2)) < -cfg.max_reverse_step_m
    return finite & ~behind & ~flip & ~reverse


def _finite(x) -> bool:
    return x is not None and bool(np.all(np.isfinite(np.asarray(x))))


def format_score_table(result: PlanResult, top: int = 10) -> str:
    """The candidates' sub-scores as a text table, best-ranked first (implausible ones marked `!`);
    PET and PETe in s, `inf` without a conflict."""
    cols = [c for c in (*METRICS, PET, PET_ENTERING) if c in result.sub_scores]
    head = f"{'#':>3} {'source':<8} {'conf':>5} " + " ".join(f"{c:>5}" for c in cols) + f" {'rank':>6}"
    lines = [head, "-" * len(head)]
    order = np.argsort(-result.ranking_scores, kind="stable")[:top]
    for i in order:
        mark = "*" if i == result.chosen_index else "!" if not result.plausible[i] else " "
        vals = " ".join(f"{result.sub_scores[c][i]:5.2f}" for c in cols)
        lines.append(f"{i:>2}{mark} {result.anchor_source[i]:<8} {result.model_scores[i]:5.2f} {vals} "
                     f"{result.ranking_scores[i]:6.3f}")
    lines.append(f"chosen #{result.chosen_index} ({result.anchor_source[result.chosen_index]}), "
                 f"smoothed={result.smoothed}, unsafe={result.unsafe}, proposals={result.proposal_source}, "
                 f"fallbacks={result.fallbacks or 'none'}")
    lines.append("timings ms: " + ", ".join(f"{k} {v:.2f}" for k, v in result.timings_ms.items()))
    return "\n".join(lines)
