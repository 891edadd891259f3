"""EPDMS scorer: simulate K plans, test them against the map and the agents, aggregate the metrics.

One scorer serves two uses:
- ``mode="eval"``: agents are every recorded object of the horizon (`Scene.recorded_agents()`), light
  states the recorded ones, the route is the truth route;
- ``mode="rank"``: agents are forecasts from the boxes at t0 (the configured forecaster's, or a given
  per-scene forecast over it), judged by the robust rule (`robust.py`); light states the t0 ones
  held, the route comes from the command; `scene.truth` is never read.
Per-scene geometry (lane polygons, route, agent tracks and FCL boxes, reference proposals and
their scores) is built once per scene, mode and forecast and reused for every call on that scene.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, Mapping

import numpy as np

from hybridplan.geometry import box_corners
from hybridplan.lanegraph import route_from_command
from hybridplan.metrics import EPDMS, GATES, HUMAN_FILTERED, WEIGHTED
from hybridplan.scene import FUTURE_TIMES_S, Route, Scene
from hybridplan.scoring.agents import AgentTracks, tracks_from_futures
from hybridplan.scoring.cache import IdentityCache
from hybridplan.scoring.collision import CollisionInputs, CollisionResult, FclCollisionChecker
from hybridplan.scoring.comfort import comfort_series_batch, history_poses, two_frame_comfort
from hybridplan.scoring.config import ScoringConfig, load_scoring_config
from hybridplan.scoring.encroachment import crossing_gaps_s
from hybridplan.scoring.entering import entering_agents, stopped_at_ego
from hybridplan.scoring.forecast import Forecaster, LaneFollowingForecaster, make_forecaster, merge_forecast
from hybridplan.scoring.geometry import AreaFlags, MapGeometry, RouteGeometry, area_flags
from hybridplan.scoring.lights import LightAreas, light_areas, red_known_at_t0, red_light_entries, red_steps
from hybridplan.scoring.proposals import ReferenceProposals, build_proposals, red_light_stops
from hybridplan.scoring.robust import accelerating_rows, follower_rows, judged_tracks
from hybridplan.sim.simulate import N_STATES, SimStart, SimulatedStates, sim_start_at, simulate_plans

Mode = Literal["eval", "rank"]
MAX_ABS_COORD_M = 1e4
"""Plans with a coordinate beyond this are treated like non-finite ones (invalid)."""


@dataclass(frozen=True)
class ScoreTable:
    """Scores of K candidates of one scene; every metric is an array of shape (K,).

    Invalid candidates (non-finite or absurd poses) score 0 everywhere and have `valid` False.
    Flags are per simulated state (K, 41); `states` are the simulated trajectories.
    `ec_available` is False without a previous plan: EC then reads 1 and EPDMS leaves its weight
    out (NAVSIM's final score drops EC's weight where there is no previous frame).
    """

    nc: np.ndarray
    dac: np.ndarray
    ddc: np.ndarray
    tlc: np.ndarray
    ep: np.ndarray
    ttc: np.ndarray
    lk: np.ndarray
    hc: np.ndarray
    ec: np.ndarray
    epdms: np.ndarray
    valid: np.ndarray
    progress_m: np.ndarray
    ep_normaliser_m: np.ndarray
    non_drivable: np.ndarray
    multiple_lanes: np.ndarray
    oncoming: np.ndarray
    in_intersection: np.ndarray
    states: SimulatedStates = field(repr=False)
    collisions: CollisionResult = field(repr=False)
    mode: str = "eval"
    ec_available: bool = True
    crossing_gap_s: np.ndarray | None = None
    """Rank mode: (K,) post-encroachment time against crossing agents in s, inf without a conflict
    (`scoring/encroachment.py`); None unless `score(..., crossing=True)` asked for it."""
    entering_gap_s: np.ndarray | None = None
    """Rank mode: (K,) post-encroachment time against the cars that may enter the map at its entry
    lanes (`scoring/entering.py`), inf without a conflict; None unless `score(..., entering=True)`."""

    def __len__(self) -> int:
        return len(self.epdms)

    def metric(self, name: str) -> np.ndarray:
        return getattr(self, name)

    def best(self) -> int:
        """Index of the highest EPDMS (first on ties)."""
        return int(np.argmax(self.epdms))

    def row(self, k: int) -> dict[str, float]:
        return {str(m): float(getattr(self, m)[k]) for m in (*GATES, *WEIGHTED, EPDMS)}


def aggregate(metrics: Mapping[str, np.ndarray], weights, with_ec: bool = True) -> np.ndarray:
    """EPDMS = NC·DAC·DDC·TLC × weighted mean of EP, TTC, LK, HC and, `with_ec`, EC."""
    nc, dac, ddc, tlc = (metrics[m] for m in GATES)
    mult = nc * dac * ddc * tlc
    w = {m: getattr(weights, m) for m in WEIGHTED if with_ec or m != "ec"}
    total = sum(w.values())
    if total <= 0:
        return mult
    return mult * sum(w[m] * metrics[m] for m in w) / total


def apply_human_filter(table: ScoreTable, human: ScoreTable, weights) -> ScoreTable:
    """Set a metric to 1 for every candidate where the human future scores exactly 0 on it
    (`HUMAN_FILTERED`: NC, DAC, DDC, TLC, TTC, LK), then re-aggregate (NAVSIM v2.2, whose final
    score follows the filtered sub-scores)."""
    updates = {}
    for m in HUMAN_FILTERED:
        if float(human.metric(m)[0]) == 0.0:
            updates[str(m)] = np.where(table.valid, 1.0, 0.0)
    if not updates:
        return table
    merged = {m: updates.get(m, table.metric(m)) for m in (*GATES, *WEIGHTED)}
    epdms = np.where(table.valid, aggregate(merged, weights, table.ec_available), 0.0)
    return replace(table, **updates, epdms=epdms)


@dataclass
class SceneContext:
    """Everything about one scene that does not depend on the candidates."""

    mode: str
    geom: MapGeometry
    route: RouteGeometry
    tracks: AgentTracks
    """What NC and TTC judge against: the recorded agents (eval), the kept hypotheses (rank)."""
    likely_tracks: AgentTracks
    """Each observed agent's most likely forecast: the reference proposals' IDM leaders."""
    agent_objects: list
    lights: LightAreas
    red_steps: np.ndarray
    """(J, 41) whether each counted light is red at each step (recorded in eval, t0 knowledge in rank)."""
    start: SimStart
    ego_length_m: float
    ego_width_m: float
    rear_axle_offset_m: float
    """Box centre to rear axle, where NAVSIM measures ahead / behind from."""
    history_xy_m: np.ndarray
    history_heading_rad: np.ndarray
    proposals: ReferenceProposals
    reference_progress_m: float | None = None
    """Largest progress × NC·DAC·DDC·TLC over the reference proposals, once scored."""
    previous_plan: tuple[np.ndarray, SimulatedStates] | None = None
    """EC's last previous plan (8, 3) and its simulation (the planner's ranking and its re-check pass the same)."""
    entering_tracks: AgentTracks | None = None
    """Rank mode: the forecasts of the cars that may enter at the entry lanes (`scoring/entering.py`)."""


@dataclass
class _Rows:
    """Unaggregated metrics of R simulated rows."""

    states: SimulatedStates
    flags: AreaFlags
    collisions: CollisionResult
    nc: np.ndarray
    dac: np.ndarray
    ddc: np.ndarray
    tlc: np.ndarray
    ttc: np.ndarray
    lk: np.ndarray
    hc: np.ndarray
    progress_m: np.ndarray

    @property
    def multiplicative(self) -> np.ndarray:
        return self.nc * self.dac * self.ddc * self.tlc


def straight_route(length_m: float) -> Route:
    """Fallback navigation route: straight ahead along the ego heading."""
    return Route((), np.array([[-10.0, 0.0], [length_m, 0.0]]))


class EPDMScorer:
    """`EPDMScorer(config, mode).score(scene, trajectories (K, 8, 3), previous=None, forecast=None) -> ScoreTable`."""

    def __init__(self, config: ScoringConfig | str | Path | Mapping | None = None, mode: Mode = "eval",
                 forecaster: Forecaster | None = None, collision_checker=None, cache_size: int = 8):
        if mode not in ("eval", "rank"):
            raise ValueError(f"mode: expected 'eval' or 'rank', got {mode!r}")
        self.config = load_scoring_config(config) if not isinstance(config, ScoringConfig) else config
        self.mode = mode
        self.forecaster = forecaster or make_forecaster(self.config.forecast)
        acc = self.config.robust.accelerating
        lanes = self.forecaster if isinstance(self.forecaster, LaneFollowingForecaster) \
            else LaneFollowingForecaster.from_config(self.config.forecast)
        self._accelerating = lanes.with_acceleration(acc.time_s, (acc.min_mps2, acc.max_mps2)) \
            if self.config.robust.enabled and acc.enabled else None
        self.checker = collision_checker or FclCollisionChecker(self.config.collision, self.config.ttc,
                                                                self.config.sim.dt_s)
        self._contexts: IdentityCache[SceneContext] = IdentityCache(cache_size)

    # ------------------------------------------------------------------ per-scene context
    def context(self, scene: Scene, forecast: AgentTracks | None = None) -> SceneContext:
        """The cached per-scene geometry for this scorer's mode (built on first use).

        `forecast` (rank mode only): agent futures that replace the configured forecaster's for the
        agents they cover (`AgentTracks` whose `agent_index` are rows of `scene.agents`, 41 steps at
        0.1 s from t0, several rows per agent allowed, e.g. `agents.tracks_from_modes`); every other
        agent keeps the configured forecaster's future, and the robust rule applies to all.

        Keyed by every input the context reads: the identity of the map, agents, ego, forecast and
        (eval) truth, and the command and speed limit by value, so a copy made with
        `dataclasses.replace` that changes any of them gets its own context."""
        if forecast is not None and self.mode != "rank":
            raise ValueError("forecast: only rank mode takes forecasts (eval scores against the recorded futures)")
        truth = scene.truth if self.mode == "eval" else None
        return self._contexts.get((scene.map, scene.agents, scene.ego, truth, forecast),
                                  lambda: self._build_context(scene, forecast),
                                  (int(scene.command), float(scene.speed_limit_mps)))

    def clear_cache(self) -> None:
        """Drop every cached scene context (benchmarks time the cold path with it)."""
        self._contexts.clear()

    def _build_context(self, scene: Scene, forecast: AgentTracks | None) -> SceneContext:
        cfg = self.config
        dt = cfg.sim.dt_s
        # 1. the map's lane areas, the route (the truth's in eval, from the command in rank), the start
        geom = MapGeometry(scene.map, cfg.area.map_edge_extension_m)
        route = RouteGeometry(geom, self._route(scene, geom))
        start = sim_start_at(scene.ego, -1)
        start_s = float(route.project(np.asarray(start.xy_m)[None])[0])
        # 2. agents: the IDM leaders of the reference proposals, and what NC and TTC judge against
        likely, tracks, entering = self._agent_tracks(scene, geom, route, start, start_s, forecast)
        # 3. traffic lights: their areas, the red steps, and the stops PDM-Closed knows at t0
        lights = light_areas(scene, geom, route, cfg.lights)
        stops = red_light_stops(lights, red_known_at_t0(scene, lights, route, cfg.lights),
                                start_s + scene.ego.length_m / 2)
        # 4. the reference proposals (the EP normaliser is scored with the first candidates)
        proposals = build_proposals(route, start, scene.ego.length_m, scene.ego.width_m, scene.speed_limit_mps,
                                    likely, stops, cfg.reference, dt)
        # 5. the ego's history for HC, and the agents' FCL boxes
        hist_xy, hist_h = history_poses(scene.ego, dt, start.yaw_rate_radps)
        objects = FclCollisionChecker.agent_objects(tracks) if isinstance(self.checker, FclCollisionChecker) else None
        return SceneContext(
            mode=self.mode, geom=geom, route=route, tracks=tracks, likely_tracks=likely, agent_objects=objects,
            lights=lights, red_steps=red_steps(scene, lights, route, cfg.lights, self.mode), start=start,
            ego_length_m=scene.ego.length_m, ego_width_m=scene.ego.width_m,
            rear_axle_offset_m=cfg.sim.vehicle.rear_axle_to_center_per_length * scene.ego.length_m,
            history_xy_m=hist_xy, history_heading_rad=hist_h, proposals=proposals,
            entering_tracks=None if entering is None else stopped_at_ego(entering, scene.ego.length_m,
                                                                         scene.ego.width_m))

    def _route(self, scene: Scene, geom: MapGeometry) -> Route:
        if self.mode == "eval":
            return scene.require_truth().route
        route = None
        if geom.lanes:
            route = route_from_command(geom.lanes_by_id, geom.lane_index, np.zeros(2), 0.0, scene.command,
                                       self.config.route.command_route_min_length_m)
        return route or straight_route(self.config.route.fallback_length_m)

    def _agent_tracks(self, scene: Scene, geom: MapGeometry, route: RouteGeometry, start: SimStart,
                      start_s: float, forecast: AgentTracks | None
                      ) -> tuple[AgentTracks, AgentTracks, AgentTracks | None]:
        """(most likely future of each observed agent, the rows NC and TTC judge against, and in rank mode
        the forecasts of the cars that may enter the map, made in the same forecaster call)."""
        cfg = self.config
        n_steps, dt = N_STATES, cfg.sim.dt_s
        if self.mode == "eval":
            # no map: the reference proposals keep constant-velocity leaders (eval does not depend on the forecaster)
            return (self.forecaster.forecast(scene.agents, n_steps, dt), tracks_from_futures(*scene.recorded_agents()),
                    None)
        n = len(scene.agents)
        agents = scene.agents.concat(entering_agents(scene.map, cfg.entering)) if scene.map.entry_lane_ids \
            else scene.agents
        if geom.lanes:
            both = self.forecaster.forecast(agents, n_steps, dt, map_data=scene.map, lane_index=geom.lane_index)
        else:
            both = self.forecaster.forecast(agents, n_steps, dt)
        rule = both if len(agents) == n else both.subset(np.arange(n))
        entering = both.subset(np.arange(n, len(agents)))
        futures = rule if forecast is None else merge_forecast(rule, forecast, n)
        reach_m = max(start.speed_mps, scene.speed_limit_mps) * (n_steps - 1) * dt + scene.ego.length_m
        judged = judged_tracks(futures, geom, route, start_s, reach_m, cfg.robust, dt)
        if self._accelerating is not None:
            lane_index = geom.lane_index if geom.lanes else None
            fast = accelerating_rows(scene.agents, route, reach_m, cfg.robust.accelerating,
                                     lambda a: self._accelerating.forecast(a, n_steps, dt, scene.map, lane_index))
            judged = judged if fast is None else judged.concat(fast)
        if cfg.robust.enabled and cfg.robust.follower.enabled:
            behind = follower_rows(scene.agents, start.speed_mps, cfg.robust.follower, n_steps, dt)
            judged = judged if behind is None else judged.concat(behind)
        return futures.most_likely(), judged, entering

    # ------------------------------------------------------------------ scoring
    def score(self, scene: Scene, trajectories: np.ndarray, previous: np.ndarray | None = None,
              forecast: AgentTracks | None = None, crossing: bool = False, entering: bool = False) -> ScoreTable:
        """Score K plans (K, 8, 3) of box-centre poses in the ego frame at t0.

        `previous` is the plan made 0.5 s earlier, (8, 3) in this scene's ego frame, for EC;
        without it EC reads 1 and EPDMS leaves EC's weight out (`ScoreTable.ec_available`).
        `forecast` (rank mode): per-scene agent futures over the configured forecaster's (`context`).
        `crossing` (rank mode): also give each plan's post-encroachment time against crossing agents
        (`ScoreTable.crossing_gap_s`), for a caller that ranks by it; `entering` the same against the
        cars that may enter the map (`ScoreTable.entering_gap_s`).
        """
        if (crossing or entering) and self.mode != "rank":
            raise ValueError("crossing and entering gaps are a rank-mode input (mode='rank'), not an evaluation metric")
        plans = np.asarray(trajectories, dtype=np.float64)
        if plans.ndim == 2:
            plans = plans[None]
        if plans.ndim != 3 or plans.shape[1:] != (len(FUTURE_TIMES_S), 3):
            raise ValueError(f"trajectories: expected shape (K, 8, 3), got {np.shape(trajectories)}")
        ctx = self.context(scene, forecast)
        valid = np.all(np.isfinite(plans), axis=(1, 2)) & np.all(np.abs(np.nan_to_num(plans)) < MAX_ABS_COORD_M,
                                                                  axis=(1, 2))
        safe = np.where(valid[:, None, None], plans, ctx.proposals.poses_xyh[:1])
        if ctx.reference_progress_m is None:
            cand = self._score_with_reference(ctx, safe)
        else:
            cand = self._evaluate(ctx, self._simulate(ctx, safe))

        own = cand.progress_m * cand.multiplicative
        normaliser = np.maximum(ctx.reference_progress_m, own)
        ep = np.where(normaliser > self.config.ep.min_normaliser_m,
                      np.clip(cand.progress_m / np.maximum(normaliser, 1e-9), 0.0, 1.0), 1.0)
        ec, with_ec = self._extended_comfort(scene, ctx, cand.states, previous)
        metrics = {"nc": cand.nc, "dac": cand.dac, "ddc": cand.ddc, "tlc": cand.tlc, "ep": ep, "ttc": cand.ttc,
                   "lk": cand.lk, "hc": cand.hc, "ec": ec}
        metrics = {m: np.where(valid, v, 0.0) for m, v in metrics.items()}
        epdms = np.where(valid, aggregate(metrics, self.config.weights, with_ec), 0.0)
        f = cand.flags
        gaps = None
        if crossing:
            gaps = crossing_gaps_s(cand.states.xy_m, cand.states.heading_rad, ctx.ego_length_m, ctx.ego_width_m,
                                   ctx.tracks, self.config.crossing, cand.states.dt_s, cand.collisions.ignored_agents)
        entering_gaps = None
        if entering:
            entering_gaps = crossing_gaps_s(cand.states.xy_m, cand.states.heading_rad, ctx.ego_length_m,
                                            ctx.ego_width_m, ctx.entering_tracks, self.config.crossing, cand.states.dt_s)
        return ScoreTable(**metrics, epdms=epdms, valid=valid, progress_m=np.where(valid, cand.progress_m, 0.0),
                          ep_normaliser_m=normaliser, non_drivable=f.non_drivable, multiple_lanes=f.multiple_lanes,
                          oncoming=f.oncoming, in_intersection=f.in_intersection, states=cand.states,
                          collisions=cand.collisions, mode=self.mode, ec_available=with_ec, crossing_gap_s=gaps,
                          entering_gap_s=entering_gaps)

    def score_human(self, scene: Scene) -> ScoreTable:
        """The recorded human future scored by the same pipeline (eval mode only)."""
        if self.mode != "eval":
            raise ValueError("score_human needs mode='eval' (it reads the ground truth)")
        return self.score(scene, scene.require_truth().ego_future_xyh[None])

    def score_filtered(self, scene: Scene, trajectories: np.ndarray,
                       previous: np.ndarray | None = None) -> tuple[ScoreTable, ScoreTable]:
        """(human-filtered table of the candidates, the human's own table)."""
        human = self.score_human(scene)
        table = self.score(scene, trajectories, previous)
        return apply_human_filter(table, human, self.config.weights), human

    def collision_inputs(self, scene: Scene, trajectories: np.ndarray,
                         forecast: AgentTracks | None = None) -> CollisionInputs:
        """What the collision checker sees for these (finite) plans: for comparing checkers."""
        ctx = self.context(scene, forecast)
        states, corners, flags = self._states_and_flags(ctx, np.asarray(trajectories, dtype=np.float64))
        return self._collision_inputs(ctx, states, flags)

    # ------------------------------------------------------------------ stages
    def _states_and_flags(self, ctx: SceneContext, plans: np.ndarray):
        states = self._simulate(ctx, plans)
        corners, flags = self._flags(ctx, states)
        return states, corners, flags

    @staticmethod
    def _collision_inputs(ctx: SceneContext, states: SimulatedStates, flags: AreaFlags) -> CollisionInputs:
        heading = states.heading_rad[..., None]
        rear = states.xy_m - ctx.rear_axle_offset_m * np.concatenate([np.cos(heading), np.sin(heading)], axis=-1)
        return CollisionInputs(states.poses_xyh(), rear, states.speed_mps, ctx.ego_length_m, ctx.ego_width_m,
                               flags.multiple_lanes | flags.non_drivable,
                               flags.multiple_lanes | flags.non_drivable | flags.in_intersection, ctx.tracks)

    def _simulate(self, ctx: SceneContext, plans: np.ndarray) -> SimulatedStates:
        return simulate_plans(plans, ctx.start, ctx.ego_length_m, self.config.sim)

    def _progress(self, ctx: SceneContext, states: SimulatedStates) -> np.ndarray:
        s = ctx.route.project(states.xy_m[:, [0, -1]])
        return np.maximum(0.0, s[:, 1] - s[:, 0])

    def _score_with_reference(self, ctx: SceneContext, plans: np.ndarray) -> _Rows:
        """Candidate rows, and the EP normaliser of the reference proposals stored in `ctx`.

        The normaliser is max over proposals of progress × NC·DAC·DDC·TLC. All rows are simulated in
        one call (the cost is per step, not per row); progress needs only the simulation, and the
        multiplicative part is at most 1, so proposals are judged in decreasing progress: the
        fastest one together with the candidates, then, only where its product falls short, those
        whose progress alone still exceeds the best product. The maximum is the same as judging all.
        """
        k = len(plans)
        states = self._simulate(ctx, np.concatenate([plans, ctx.proposals.poses_xyh]))
        ref_states = states.subset(slice(k, None))
        ref_progress = self._progress(ctx, ref_states)
        order = np.argsort(-ref_progress, kind="stable")
        top = int(order[0])
        ev = self._evaluate(ctx, states.subset(np.r_[np.arange(k), k + top]))
        best = float(ev.progress_m[k] * ev.multiplicative[k])
        rest = order[1:][ref_progress[order[1:]] > best]
        if len(rest):
            mult = self._multiplicative(ctx, ref_states.subset(rest))
            best = max(best, float(np.max(ref_progress[rest] * mult)))
        ctx.reference_progress_m = max(best, 0.0)
        return self._subset(ev, slice(0, k))

    def _multiplicative(self, ctx: SceneContext, states: SimulatedStates) -> np.ndarray:
        """NC·DAC·DDC·TLC of simulated rows (what the EP normaliser needs; no TTC, LK, HC)."""
        _, col, dac, ddc, tlc = self._gates(ctx, states, with_ttc=False)
        return col.nc * dac * ddc * tlc

    def _flags(self, ctx: SceneContext, states: SimulatedStates):
        corners = box_corners(states.xy_m, states.heading_rad, ctx.ego_length_m, ctx.ego_width_m)
        flags = area_flags(ctx.geom, ctx.route, corners, states.xy_m, self.config.area.drivable_tolerance_m)
        return corners, flags

    def _gates(self, ctx: SceneContext, states: SimulatedStates, with_ttc: bool = True):
        """Area flags, collisions, and DAC, DDC, TLC of simulated rows (TTC only `with_ttc`)."""
        corners, flags = self._flags(ctx, states)
        dac = (~flags.non_drivable.any(axis=1)).astype(np.float64)
        ddc = self._ddc(states.xy_m, flags)
        tlc = (~red_light_entries(ctx.lights, ctx.red_steps, corners).any(axis=1)).astype(np.float64)
        inp = self._collision_inputs(ctx, states, flags)
        if isinstance(self.checker, FclCollisionChecker):
            col = self.checker.check(inp, ctx.agent_objects, with_ttc=with_ttc)
        else:
            col = self.checker.check(inp)
        return flags, col, dac, ddc, tlc

    def _evaluate(self, ctx: SceneContext, states: SimulatedStates) -> _Rows:
        flags, col, dac, ddc, tlc = self._gates(ctx, states)
        progress = self._progress(ctx, states)
        lk = self._lane_keeping(ctx.route.distance(states.xy_m), flags.in_intersection)
        hc = self._history_comfort(ctx, states)
        return _Rows(states, flags, col, col.nc, dac, ddc, tlc, col.ttc, lk, hc, progress)

    @staticmethod
    def _subset(ev: _Rows, index) -> _Rows:
        f = ev.flags
        c = ev.collisions
        return _Rows(ev.states.subset(index),
                     AreaFlags(f.non_drivable[index], f.multiple_lanes[index], f.oncoming[index],
                               f.in_intersection[index]),
                     CollisionResult(c.nc[index], c.first_step[index], c.kind[index], c.at_fault[index], c.ttc[index],
                                     c.ttc_step[index], c.ignored_agents, c.pairs_tested),
                     ev.nc[index], ev.dac[index], ev.ddc[index], ev.tlc[index], ev.ttc[index], ev.lk[index],
                     ev.hc[index], ev.progress_m[index])

    def _ddc(self, xy_m: np.ndarray, flags: AreaFlags) -> np.ndarray:
        """Largest distance driven ONCOMING (and not IN_INTERSECTION) within any window of states."""
        cfg = self.config.ddc
        step = np.zeros(xy_m.shape[:2])
        step[:, 1:] = np.linalg.norm(np.diff(xy_m, axis=1), axis=-1)
        step = np.where(flags.oncoming & ~flags.in_intersection, step, 0.0)
        cum = np.concatenate([np.zeros((len(step), 1)), np.cumsum(step, axis=1)], axis=1)
        w = min(cfg.window_steps, step.shape[1])
        worst = np.max(cum[:, w:] - cum[:, :-w], axis=1)
        return np.where(worst < cfg.full_score_below_m, 1.0, np.where(worst < cfg.half_score_below_m, 0.5, 0.0))

    def _lane_keeping(self, distance_m: np.ndarray, in_intersection: np.ndarray) -> np.ndarray:
        """0 once the centre stays off the route centerline for `max_steps` consecutive counted steps."""
        cfg = self.config.lk
        over = distance_m > cfg.max_offset_m
        counted = ~in_intersection
        grown = np.cumsum(over & counted, axis=1)                       # steps counted so far
        # the counter is the number of counted steps since the last reset (a counted step within the
        # offset); `grown` never decreases, so its value at the last reset is its running maximum there
        at_reset = np.maximum.accumulate(np.where(counted & ~over, grown, 0), axis=1)
        fail = np.any(grown - at_reset >= cfg.max_steps, axis=1)
        return (~fail).astype(np.float64)

    def _history_comfort(self, ctx: SceneContext, states: SimulatedStates) -> np.ndarray:
        r = len(states)
        xy = np.concatenate([np.broadcast_to(ctx.history_xy_m, (r,) + ctx.history_xy_m.shape), states.xy_m], axis=1)
        h = np.concatenate([np.broadcast_to(ctx.history_heading_rad, (r, len(ctx.history_heading_rad))),
                            states.heading_rad], axis=1)
        series = comfort_series_batch(xy, h, states.dt_s)
        b = self.config.history_comfort
        ok = (series["lon_accel_mps2"].min(1) > b.lon_accel_min_mps2) & (
            series["lon_accel_mps2"].max(1) < b.lon_accel_max_mps2)
        for name, bound in (("lat_accel_mps2", b.lat_accel_mps2), ("jerk_mps3", b.jerk_mps3),
                            ("lon_jerk_mps3", b.lon_jerk_mps3), ("yaw_rate_radps", b.yaw_rate_radps),
                            ("yaw_accel_radps2", b.yaw_accel_radps2)):
            ok &= np.abs(series[name]).max(1) < bound
        return ok.astype(np.float64)

    def _extended_comfort(self, scene: Scene, ctx: SceneContext, states: SimulatedStates,
                          previous: np.ndarray | None) -> tuple[np.ndarray, bool]:
        """(EC (K,), available): `two_frame_comfort` against the previous plan simulated from the
        recorded state 0.5 s earlier. Without a (finite) previous plan EC is 1 and not available."""
        k = len(states)
        if previous is None:
            return np.ones(k), False
        prev = np.asarray(previous, dtype=np.float64).reshape(1, len(FUTURE_TIMES_S), 3)
        if not np.all(np.isfinite(prev)) or np.any(np.abs(prev) >= MAX_ABS_COORD_M):
            return np.ones(k), False
        return two_frame_comfort(states, self.previous_run(scene, prev[0], ctx), self.config.extended_comfort), True

    def previous_run(self, scene: Scene, previous: np.ndarray, ctx: SceneContext | None = None) -> SimulatedStates:
        """The previous plan (8, 3), this scene's ego frame, simulated from the recorded state 0.5 s
        earlier (history index -2), as EC compares it: once per scene and plan (kept in the context)."""
        ctx = ctx or self.context(scene)
        prev = np.asarray(previous, dtype=np.float64)
        if ctx.previous_plan is None or not np.array_equal(ctx.previous_plan[0], prev):
            ctx.previous_plan = (prev.copy(), simulate_plans(prev[None], sim_start_at(scene.ego, -2),
                                                             ctx.ego_length_m, self.config.sim))
        return ctx.previous_plan[1]
