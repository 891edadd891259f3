"""Schema of `configs/scoring.yaml`: every EPDMS weight, threshold and bound, with the spec's defaults."""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Mapping

from pydantic import Field, model_validator
from solvers.comfort import ComfortBounds

from hybridplan.config import CONFIG_DIR, StrictModel, load_config
from hybridplan.metrics import DEFAULT_WEIGHTS, Metric
from hybridplan.sim.simulate import SimConfig

DEFAULT_CONFIG_PATH = CONFIG_DIR / "scoring.yaml"


class Weights(StrictModel):
    """Weights of the averaged metrics: EPDMS = mult × (ep·EP + ttc·TTC + lk·LK + hc·HC + ec·EC) / sum."""

    ep: float = Field(DEFAULT_WEIGHTS[Metric.EP], ge=0)
    ttc: float = Field(DEFAULT_WEIGHTS[Metric.TTC], ge=0)
    lk: float = Field(DEFAULT_WEIGHTS[Metric.LK], ge=0)
    hc: float = Field(DEFAULT_WEIGHTS[Metric.HC], ge=0)
    ec: float = Field(DEFAULT_WEIGHTS[Metric.EC], ge=0)

    @model_validator(mode="after")
    def _positive_sum(self):
        if self.ep + self.ttc + self.lk + self.hc + self.ec <= 0:
            raise ValueError("weights must not all be 0")
        return self


class CollisionConfig(StrictModel):
    stopped_ego_speed_mps: float = Field(0.05, ge=0)
    stopped_agent_speed_mps: float = Field(0.05, ge=0)
    """An agent at most this fast at its first recorded step is a stopped track (nuPlan's
    `is_track_stopped`, 0.05 m/s; the spec's 0.005 is the TTC ego threshold)."""
    behind_angle_deg: float = Field(150.0, gt=0, le=180)
    """Angle from the ego's rear axle heading to the agent centre beyond which the agent is behind."""
    at_fault_score: float = Field(0.0, ge=0, le=1)
    """NC for an at-fault collision with a road user: vehicle, motorcycle, bicycle, pedestrian."""
    static_object_score: float = Field(0.5, ge=0, le=1)
    """NC for an at-fault collision with any other object: static objects and unknown types."""
    ignore_agents_overlapping_at_t0: bool = True
    """Agents whose box overlaps the ego box at t0 are data artefacts no plan can avoid."""


class TTCConfig(StrictModel):
    deltas_s: list[float] = Field(default_factory=lambda: [0.0, 0.3, 0.6, 0.9])
    last_step: int = Field(31, ge=0, le=40)
    ahead_angle_deg: float = Field(30.0, gt=0, le=180)
    """An agent is ahead when the angle from the ego's rear axle heading to its centre is below
    this (nuPlan's `is_agent_ahead` default, which NAVSIM's TTC uses)."""
    min_speed_mps: float = Field(0.005, ge=0)

    @model_validator(mode="after")
    def _fits(self):
        for d in self.deltas_s:
            steps = round(d / 0.1)
            if d < 0 or abs(steps * 0.1 - d) > 1e-9 or self.last_step + steps > 40:
                raise ValueError(f"deltas_s: {d} must be a multiple of 0.1 s with last_step + delta within 4 s")
        return self


class AreaConfig(StrictModel):
    drivable_tolerance_m: float = Field(0.05, ge=0, le=1.0)
    """A corner in no lane but this close to one is on the road: adjacent lanelets of real maps
    leave sub-millimetre gaps between their shared bounds."""
    map_edge_extension_m: float = Field(100.0, ge=0)
    """Lanes cut by the edge of the mapped area continue straight this far past their end, and
    back before their start (0: not at all)."""


class DDCConfig(StrictModel):
    window_steps: int = Field(11, ge=2, le=41)
    full_score_below_m: float = Field(2.0, ge=0)
    half_score_below_m: float = Field(6.0, ge=0)


class LightsConfig(StrictModel):
    """Traffic lights: what counts as red, and where a light's area begins."""

    yellow_stop_decel_mps2: float = Field(3.0, gt=0)
    """What the planner knows at t0 (rank mode, the reference proposals): a yellow light counts as
    red when the ego can stop before its line at this deceleration, else as green. Eval mode
    counts recorded red only (NAVSIM)."""
    stop_line_at_end_m: float = Field(1.0, ge=0)
    """A stop line this close to the governed lane's end (CommonRoad: the incoming lanelet) makes
    the lane's successors the light's area; otherwise the area is the lane past the line."""


class EPConfig(StrictModel):
    min_normaliser_m: float = Field(5.0, ge=0)


class LKConfig(StrictModel):
    max_offset_m: float = Field(0.5, gt=0)
    max_steps: int = Field(20, ge=1)


_HC = ComfortBounds()


class HistoryComfortConfig(StrictModel):
    """HC bounds; every value must lie strictly inside. Defaults: `solvers.ComfortBounds`, the one
    definition of the EPDMS values."""

    lon_accel_min_mps2: float = Field(_HC.lon_accel_min_mps2, lt=0)
    lon_accel_max_mps2: float = Field(_HC.lon_accel_max_mps2, gt=0)
    lat_accel_mps2: float = Field(_HC.lat_accel_mps2, gt=0)
    jerk_mps3: float = Field(_HC.jerk_mps3, gt=0)
    lon_jerk_mps3: float = Field(_HC.lon_jerk_mps3, gt=0)
    yaw_rate_radps: float = Field(_HC.yaw_rate_radps, gt=0)
    yaw_accel_radps2: float = Field(_HC.yaw_accel_radps2, gt=0)


class ExtendedComfortConfig(StrictModel):
    """EC: root-mean-square differences between consecutive plans over their common 3.5 s."""

    accel_rms_mps2: float = Field(0.7, gt=0)
    jerk_rms_mps3: float = Field(0.5, gt=0)
    yaw_rate_rms_radps: float = Field(0.1, gt=0)
    yaw_accel_rms_radps2: float = Field(0.1, gt=0)
    overlap_states: int = Field(36, ge=4, le=41)


class IDMConfig(StrictModel):
    min_gap_m: float = Field(1.0, ge=0)
    headway_s: float = Field(1.5, ge=0)
    accel_max_mps2: float = Field(1.5, gt=0)
    decel_mps2: float = Field(3.0, gt=0)
    exponent: float = Field(4.0, gt=0)


class ReferenceConfig(StrictModel):
    """PDM-Closed-like reference proposals (EP normaliser and the `pdm_closed` planner)."""

    lateral_offsets_m: list[float] = Field(default_factory=lambda: [0.0, -1.0, 1.0], min_length=1)
    speed_fractions: list[float] = Field(default_factory=lambda: [0.2, 0.4, 0.6, 0.8, 1.0], min_length=1)
    idm: IDMConfig = Field(default_factory=IDMConfig)
    lead_lateral_margin_m: float = Field(0.0, ge=0)
    """Extra lateral clearance added to the half widths when deciding an agent blocks a path."""

    @model_validator(mode="after")
    def _fractions(self):
        if any(not 0 < f <= 2 for f in self.speed_fractions):
            raise ValueError("speed_fractions: values must be in (0, 2]")
        return self


class RouteConfig(StrictModel):
    command_route_min_length_m: float = Field(150.0, gt=0)
    """Length of the navigation route built from the command in rank mode."""
    fallback_length_m: float = Field(150.0, gt=0)
    """Straight route along the ego heading when the ego stands on no lane."""


class ForecastConfig(StrictModel):
    """Rank-mode agent forecasts (eval mode uses the recorded futures; its reference proposals keep
    constant-velocity leaders)."""

    kind: Literal["lane_following", "constant_velocity"] = "lane_following"
    min_speed_mps: float = Field(0.5, ge=0)
    """lane_following: agents at or below this speed keep the constant-velocity forecast."""
    max_heading_diff_rad: float = Field(0.6, gt=0, le=3.141592653589793)
    """lane_following: a lane is followed only if its direction is this close to the agent heading."""
    offset_decay_time_s: float | None = Field(None, gt=0)
    """lane_following: time constant of the lateral offset's decay to the centerline; null keeps it."""
    accel_gain: float = Field(1.0, ge=0, le=1)
    """lane_following: along its lane an agent keeps this fraction of the acceleration seen over its last
    history interval (`forecast.observed_accel_mps2`) for `accel_time_s`, then its speed; 0 keeps the t0
    speed. The default keeps a lead's braking (val, docs/RESULTS.md)."""
    accel_time_s: float = Field(2.0, gt=0)
    """lane_following: how long the observed acceleration is kept."""
    accel_limits_mps2: tuple[float, float] = (-6.0, 0.0)
    """lane_following: the kept acceleration is clipped to these bounds; the default upper bound 0 keeps
    braking only (a braking agent stops and stays)."""

    @model_validator(mode="after")
    def _limits(self):
        lo, hi = self.accel_limits_mps2
        if not lo <= 0.0 <= hi:
            raise ValueError(f"forecast.accel_limits_mps2: need lower <= 0 <= upper, got {[lo, hi]}")
        return self


class BrakeLeadConfig(StrictModel):
    """The braking-lead hypothesis of rank mode: a moving vehicle ahead on the ego's route may brake to a stop."""

    enabled: bool = True
    decel_mps2: float = Field(3.0, gt=0)
    """Its most likely path re-timed to decelerate at this rate from its t0 speed to a stop (never
    faster than that path)."""
    min_speed_mps: float = Field(1.0, ge=0)
    """Only vehicles faster than this at t0 get it."""
    max_lateral_offset_m: float = Field(2.5, gt=0)
    """Only vehicles whose centre is this close to the route centerline at t0 (the ego's lane)."""
    max_heading_diff_rad: float = Field(0.8, gt=0, le=3.141592653589793)
    """Only vehicles heading this close to the route's direction at their projection (following traffic)."""
    trigger: Literal["always", "junction_or_queue"] = "junction_or_queue"
    """always: every such vehicle; junction_or_queue: only one whose most likely path enters an
    intersection lane, or runs into an object standing ahead of it (at most `min_speed_mps`: a queue),
    within the horizon: where keeping its speed is least likely (issue #12's queues)."""


class AcceleratingConfig(StrictModel):
    """The accelerating-crosser hypothesis of rank mode: a vehicle crossing or oncoming the ego's route
    may accelerate (a queue leaving a junction at green), so it reaches the conflict sooner than its
    most likely future says. Never for a vehicle along the route: for a lead the faster future is the
    safer one."""

    enabled: bool = False
    min_observed_mps2: float = -0.5
    """Only vehicles whose observed acceleration at t0 is at least this (not seen braking harder)."""
    min_mps2: float = Field(0.5, ge=0)
    max_mps2: float = Field(2.0, gt=0)
    """Their observed acceleration, clipped to [min_mps2, max_mps2], is kept for `time_s` along their lanes
    (the lane-following rule with `forecast`'s lane matching, whatever `forecast.kind`)."""
    time_s: float = Field(4.0, gt=0)
    min_heading_diff_rad: float = Field(0.8, ge=0, le=3.141592653589793)
    """Only vehicles heading at least this far from the route's direction at their projection."""

    @model_validator(mode="after")
    def _bounds_ordered(self):
        if self.min_mps2 > self.max_mps2:
            raise ValueError(f"min_mps2 ({self.min_mps2}) must not exceed max_mps2 ({self.max_mps2})")
        return self


class FollowerConfig(StrictModel):
    """The standing-follower hypothesis of rank mode: a vehicle standing right behind the ego in its lane
    may move off when the queue does, without regard for the ego. It stood when first seen, so if it
    then runs into an ego that creeps ahead of it, NAVSIM calls that a stopped-track collision, the
    ego's fault; an ego that stands still (a stopped-ego collision) or moves off does not get it."""

    enabled: bool = False
    max_ego_speed_mps: float = Field(0.1, ge=0)
    """Only while the ego stands at t0 (at most this fast): then standing still stays a plan that passes
    (a moving ego, braked, still creeps for seconds in the tracked run and would fail it with every plan)."""
    max_speed_mps: float = Field(0.1, ge=0)
    """Only vehicles at most this fast at t0 (the hit is the ego's fault only where it is at most the
    collision rule's `stopped_agent_speed_mps`)."""
    max_behind_m: float = Field(12.0, gt=0)
    """Centre behind the ego's centre by at most this along the ego's heading, ..."""
    max_lateral_m: float = Field(1.5, ge=0)
    """... at most this far beside its line, ..."""
    max_heading_diff_rad: float = Field(0.5, ge=0, le=3.141592653589793)
    """... and heading within this of the ego's heading."""
    accel_mps2: float = Field(1.0, gt=0)
    """It moves off at this acceleration, straight along its heading, ..."""
    start_s: float = Field(0.5, ge=0)
    """... from this time after t0 (standing until then)."""


class RobustConfig(StrictModel):
    """Rank-mode NC and TTC over several futures per agent (docs/scoring.md, "Robust rank-mode safety"):
    a candidate is judged against every kept hypothesis, and its NC and TTC are the worst over them."""

    enabled: bool = True
    """false: one future per agent, its most likely row."""
    min_probability: float = Field(0.1, ge=0, le=1)
    """Forecast rows at least this likely are kept (and each agent's most likely row always)."""
    brake_lead: BrakeLeadConfig = Field(default_factory=BrakeLeadConfig)
    accelerating: AcceleratingConfig = Field(default_factory=AcceleratingConfig)
    follower: FollowerConfig = Field(default_factory=FollowerConfig)


class CrossingConfig(StrictModel):
    """Rank mode only: the post-encroachment time against crossing agents (`scoring/encroachment.py`),
    computed where a caller asks for it (`EPDMScorer.score(..., crossing=True)`)."""

    min_angle_rad: float = Field(0.5, gt=0, le=3.141592653589793)
    """Ego and agent headings differ by more than this at the conflict: a crossing or merging path."""
    min_agent_speed_mps: float = Field(0.5, ge=0)
    """Agents at most this fast at t0 are left to NC."""


class EnteringConfig(StrictModel):
    """Rank mode only: the hypothetical cars entering the map's live entry lanes (`scoring/entering.py`),
    forecast with the observed agents when a rank context is built on such a map; their post-encroachment
    time is computed where a caller asks for it (`EPDMScorer.score(..., entering=True)`)."""

    speed_mps: float = Field(8.8, gt=0)
    """Their speed along the lane: the 85th percentile of cars entering SinD's map (train, 0.5 s in)."""
    length_m: float = Field(4.6, gt=0)
    width_m: float = Field(1.9, gt=0)
    skip_red: bool = True
    """No car on an entry lane whose light, or a successor's, is red or yellow at t0."""


class ScoringConfig(StrictModel):
    weights: Weights = Field(default_factory=Weights)
    area: AreaConfig = Field(default_factory=AreaConfig)
    collision: CollisionConfig = Field(default_factory=CollisionConfig)
    ttc: TTCConfig = Field(default_factory=TTCConfig)
    ddc: DDCConfig = Field(default_factory=DDCConfig)
    lights: LightsConfig = Field(default_factory=LightsConfig)
    ep: EPConfig = Field(default_factory=EPConfig)
    lk: LKConfig = Field(default_factory=LKConfig)
    history_comfort: HistoryComfortConfig = Field(default_factory=HistoryComfortConfig)
    extended_comfort: ExtendedComfortConfig = Field(default_factory=ExtendedComfortConfig)
    reference: ReferenceConfig = Field(default_factory=ReferenceConfig)
    route: RouteConfig = Field(default_factory=RouteConfig)
    forecast: ForecastConfig = Field(default_factory=ForecastConfig)
    robust: RobustConfig = Field(default_factory=RobustConfig)
    crossing: CrossingConfig = Field(default_factory=CrossingConfig)
    entering: EnteringConfig = Field(default_factory=EnteringConfig)
    sim: SimConfig = Field(default_factory=SimConfig)


def load_scoring_config(source: str | Path | Mapping | ScoringConfig | None = DEFAULT_CONFIG_PATH,
                        overrides=None) -> ScoringConfig:
    """The scoring config from a YAML path (default `configs/scoring.yaml`), a dict, or defaults (None)."""
    if isinstance(source, ScoringConfig):
        return source if not overrides else load_config(ScoringConfig, source.model_dump(), overrides)
    return load_config(ScoringConfig, source, overrides)
