"""`HybridPlanner`: AnchDrive proposals → EPDMS ranking → OSQP comfort smoothing → re-check → plan.

Every stage can be switched off in `configs/planner.yaml`, so the baselines and ablations are
configs, not code forks. `plan` never raises for a valid `Scene`: a failing stage falls back
and the result says which fallback fired.

Ranking score of candidate i (weights in `ranking`)::

    r_i = Π_{m ∈ gates} m_i · Σ_m w_m m_i / Σ_m w_m  +  w_conf · confidence_i

with the gates NC, DAC, DDC, TLC and the weighted sub-scores EP, TTC, LK, HC, EC of the rank-mode
scorer (forecasts from the t0 boxes, route from the command), and the model's confidence.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
from pydantic import Field

from hybridplan.config import CONFIG_DIR, StrictModel, load_config
from hybridplan.scene import FUTURE_TIMES_S, Scene

PROJECT_ROOT = CONFIG_DIR.parent
GATES = ("NC", "DAC", "DDC", "TLC")
WEIGHTED = ("EP", "TTC", "LK", "HC", "EC")


class ModelStage(StrictModel):
    enabled: bool = True
    checkpoint: str = "checkpoints/anchdrive.pt"
    denoising_steps: int | None = Field(None, ge=1, le=5)
    device: str = "cpu"
    seed: int = 0
    torch_threads: int | None = Field(1, ge=1)
    """Intra-op threads for inference (process-wide); batch-1 inference of this small model gains nothing
    from more, and extra threads spinning against other work on a 2-core machine cost 100× (null = torch's choice)."""


class ProposalStage(StrictModel):
    include_pdm: bool = True
    """Rank the PDM-Closed proposals (route-following IDM × lateral offsets) beside the model's candidates."""


class ScorerStage(StrictModel):
    enabled: bool = True
    config: str = "configs/scoring.yaml"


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


class SmootherStage(StrictModel):
    enabled: bool = True
    config: str = "configs/solver.yaml"
    recheck: bool = True
    """Score the smoothed plan again; keep the raw winner when smoothing fails a gate the raw winner passed
    or lowers the ranking score by more than `recheck_tolerance`."""
    recheck_tolerance: float = Field(0.02, ge=0)


class FallbackStage(StrictModel):
    pdm_closed: bool = True
    """Use PDM-Closed proposals when the model is off or fails."""


class PlannerConfig(StrictModel):
    model: ModelStage = Field(default_factory=ModelStage)
    proposals: ProposalStage = Field(default_factory=ProposalStage)
    scorer: ScorerStage = Field(default_factory=ScorerStage)
    ranking: RankingWeights = Field(default_factory=RankingWeights)
    smoother: SmootherStage = Field(default_factory=SmootherStage)
    fallback: FallbackStage = Field(default_factory=FallbackStage)


def resolve_path(path: str) -> Path:
    """Config paths are relative to the project root unless absolute."""
    p = Path(path)
    return p if p.is_absolute() else PROJECT_ROOT / p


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
    model_scores: np.ndarray
    sub_scores: dict[str, np.ndarray]
    ranking_scores: np.ndarray
    chosen_index: int
    smoothed: bool
    fallbacks: list[str] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)
    unsafe: bool = False
    """Every candidate failed a gate; the least bad one was taken."""
    proposal_source: str = "model"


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
                    denoising_steps=config.model.denoising_steps, seed=config.model.seed)
            except Exception as exc:  # a missing or corrupt checkpoint must not stop planning
                self.model_error = f"{type(exc).__name__}: {exc}"
        from hybridplan.scoring import EPDMScorer, ScoringConfig

        self.scorer = EPDMScorer(load_config(ScoringConfig, resolve_path(config.scorer.config)), mode="rank")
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
        scene's ego frame; when given, the ranking's EC term favours candidates consistent with it."""
        return self.plan_batch([scene], None if previous_xyh is None else [previous_xyh])[0]

    def plan_batch(self, scenes: Sequence[Scene],
                   previous_xyh: Sequence[np.ndarray | None] | None = None) -> list[PlanResult]:
        """Plan several scenes; the model runs once on the whole batch."""
        observations = [s.observation() for s in scenes]
        t0 = time.perf_counter()
        proposals, model_failure = None, None
        if self.policy is not None:
            try:
                proposals = self.policy.propose_batch(observations)
            except Exception as exc:
                model_failure = f"model_failed: {type(exc).__name__}: {exc}"
        model_ms = (time.perf_counter() - t0) * 1e3 / max(1, len(scenes))
        results = []
        for k, obs in enumerate(observations):
            fallbacks = []
            if self.config.model.enabled and self.policy is None:
                fallbacks.append(f"model_unavailable: {self.model_error}")
            if model_failure:
                fallbacks.append(model_failure)
            props = proposals[k] if proposals is not None else None
            prev = None if previous_xyh is None else previous_xyh[k]
            results.append(self._finish(obs, props, fallbacks, model_ms, prev))
        return results

    def _finish(self, scene: Scene, props, fallbacks: list[str], model_ms: float,
                previous: np.ndarray | None) -> PlanResult:
        timings = {"model": model_ms}
        t = time.perf_counter()
        source = "model"
        if props is not None and _finite(props.trajectories_xyh):
            cands, anchors, labels, conf = (props.trajectories_xyh, props.anchors_xyh, tuple(props.anchor_source),
                                            np.asarray(props.scores, dtype=np.float64))
            if self.config.proposals.include_pdm:
                pdm, pdm_source = self._fallback_proposals(scene, fallbacks)
                cands, anchors = np.concatenate([cands, pdm]), np.concatenate([anchors, pdm])
                labels, conf = labels + (pdm_source,) * len(pdm), np.concatenate([conf, np.zeros(len(pdm))])
        else:
            if props is not None:
                fallbacks.append("model_output_not_finite")
            cands, source = self._fallback_proposals(scene, fallbacks)
            anchors, labels, conf = cands, (source,) * len(cands), np.zeros(len(cands))
        timings["proposals"] = (time.perf_counter() - t) * 1e3

        t = time.perf_counter()
        sub, ranking = self._rank(scene, cands, conf, fallbacks, previous)
        timings["scoring"] = (time.perf_counter() - t) * 1e3
        gate = np.prod([sub[g] for g in self.config.ranking.gates], axis=0) if sub else np.ones(len(cands))
        unsafe = bool(sub) and not np.any(gate > 0)
        if unsafe:
            ranking = self.least_bad_score(sub, conf)
            fallbacks.append("all_candidates_unsafe: least bad candidate taken")
        best = int(np.argmax(ranking))
        raw = np.asarray(cands[best], dtype=np.float64)

        t = time.perf_counter()
        final, smoothed = self._smooth(scene, raw, sub, ranking[best], conf[best], best, fallbacks, previous)
        timings["smoothing"] = (time.perf_counter() - t) * 1e3
        timings["total"] = sum(timings.values())
        return PlanResult(final, raw, np.asarray(cands), np.asarray(anchors), labels, conf, sub, ranking, best,
                          smoothed, fallbacks, timings, unsafe, source)

    def _fallback_proposals(self, scene: Scene, fallbacks: list[str]) -> tuple[np.ndarray, str]:
        """PDM-Closed proposals (the rank scorer's reference set), else constant velocity."""
        if self.config.fallback.pdm_closed:
            try:
                return np.asarray(self.scorer.context(scene).proposals.poses_xyh), "pdm_closed"
            except Exception as exc:
                fallbacks.append(f"pdm_closed_failed: {type(exc).__name__}: {exc}")
        return constant_velocity_plan(scene)[None], "constant_velocity"

    def _rank(self, scene: Scene, cands: np.ndarray, conf: np.ndarray, fallbacks: list[str],
              previous: np.ndarray | None):
        if not self.config.scorer.enabled:
            return {}, conf.copy()
        try:
            sub = sub_scores(self.scorer.score(scene, cands, previous=previous))
        except Exception as exc:
            fallbacks.append(f"scorer_failed: {type(exc).__name__}: {exc}; model confidence used")
            return {}, conf.copy()
        return sub, self.ranking_score(sub, conf)

    def ranking_score(self, sub: Mapping[str, np.ndarray], conf: np.ndarray) -> np.ndarray:
        w = self.config.ranking
        gate = np.prod([sub[g] for g in w.gates], axis=0) if w.gates else np.ones(len(conf))
        weights = {m: getattr(w, m) for m in WEIGHTED}
        total = sum(weights.values()) or 1.0
        weighted = sum(weights[m] * sub[m] for m in WEIGHTED) / total
        return gate * weighted + w.confidence * conf

    def least_bad_score(self, sub: Mapping[str, np.ndarray], conf: np.ndarray) -> np.ndarray:
        """When every candidate fails a gate: most gates passed first, the map gates (DAC, DDC, TLC,
        certain) counting twice the forecast-based NC, then the weighted score."""
        w = self.config.ranking
        passed = np.zeros(len(conf))
        for g in w.gates:
            passed = passed + (1.0 if g == "NC" else 2.0) * sub[g]
        weighted = self.ranking_score({**sub, **{g: np.ones(len(conf)) for g in w.gates}}, conf)
        return passed + weighted / (1.0 + w.confidence + 1e-9)

    def _smooth(self, scene: Scene, raw: np.ndarray, sub, raw_rank: float, raw_conf: float, best: int,
                fallbacks: list[str], previous: np.ndarray | None) -> tuple[np.ndarray, bool]:
        if self.smoother is None:
            return raw, False
        from solvers import InitialState

        history = None
        if self.config.scorer.enabled:  # the scorer's HC history, so the smoother checks what it scores
            try:
                ctx = self.scorer.context(scene)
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
                check = sub_scores(self.scorer.score(scene, out[None], previous=previous))
            except Exception as exc:
                fallbacks.append(f"recheck_failed: {type(exc).__name__}: {exc}; raw winner kept")
                return raw, False
            worse_gate = any(check[g][0] < sub[g][best] for g in self.config.ranking.gates)
            new_rank = self.ranking_score(check, np.array([raw_conf]))[0]
            if worse_gate or new_rank < raw_rank - self.config.smoother.recheck_tolerance:
                fallbacks.append("smoothing_rejected: the re-check scored it worse; raw winner kept")
                return raw, False
        return out, True


def sub_scores(table) -> dict[str, np.ndarray]:
    """A ScoreTable's metrics keyed by their upper-case names (NC … EC, EPDMS)."""
    return {m: np.asarray(table.metric(m.lower()), dtype=np.float64) for m in (*GATES, *WEIGHTED, "EPDMS")}


def constant_velocity_plan(scene: Scene) -> np.ndarray:
    """Keep the current speed and heading for 4 s: (8, 3) poses."""
    x = max(0.0, scene.ego.speed_mps) * FUTURE_TIMES_S
    return np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])


def _finite(x) -> bool:
    return x is not None and bool(np.all(np.isfinite(np.asarray(x))))


def format_score_table(result: PlanResult, top: int = 10) -> str:
    """The candidates' sub-scores as a text table, best-ranked first."""
    cols = [c for c in (*GATES, *WEIGHTED, "EPDMS") if c in result.sub_scores]
    head = f"{'#':>3} {'source':<8} {'conf':>5} " + " ".join(f"{c:>5}" for c in cols) + f" {'rank':>6}"
    lines = [head, "-" * len(head)]
    order = np.argsort(-result.ranking_scores)[:top]
    for i in order:
        mark = "*" if i == result.chosen_index else " "
        vals = " ".join(f"{result.sub_scores[c][i]:5.2f}" for c in cols)
        lines.append(f"{i:>2}{mark} {result.anchor_source[i]:<8} {result.model_scores[i]:5.2f} {vals} "
                     f"{result.ranking_scores[i]:6.3f}")
    lines.append(f"chosen #{result.chosen_index} ({result.anchor_source[result.chosen_index]}), "
                 f"smoothed={result.smoothed}, proposals={result.proposal_source}, "
                 f"fallbacks={result.fallbacks or 'none'}")
    lines.append("timings ms: " + ", ".join(f"{k} {v:.2f}" for k, v in result.timings_ms.items()))
    return "\n".join(lines)


def stage_latency(planner: "HybridPlanner", scenes: Sequence[Scene]) -> dict[str, dict[str, float]]:
    """Median and p95 ms of each stage of `plan()` over `scenes` (one warm-up call first)."""
    planner.plan(scenes[0])
    rows = []
    for scene in scenes:
        t = time.perf_counter()
        res = planner.plan(scene)
        rows.append({**res.timings_ms, "plan": (time.perf_counter() - t) * 1e3})
    return {stage: {"median_ms": float(np.median([r[stage] for r in rows])),
                    "p95_ms": float(np.percentile([r[stage] for r in rows], 95))} for stage in rows[0]}


def stage_latency_report(data: str, n_scenes: int = 50, config=None) -> str:
    """A printable table of `stage_latency` over real scenes from `data` (a CommonRoad file or folder)."""
    from hybridplan.data.commonroad import spread_scenes

    scenes = spread_scenes(data, n_scenes)
    stats = stage_latency(HybridPlanner.from_config(config), scenes)
    lines = [f"{'stage':<12}{'median ms':>10}{'p95 ms':>10}   ({len(scenes)} scenes, this machine)"]
    lines += [f"{k:<12}{v['median_ms']:>10.2f}{v['p95_ms']:>10.2f}" for k, v in stats.items()]
    return "\n".join(lines)
