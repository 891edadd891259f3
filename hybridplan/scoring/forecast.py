"""Agent forecasts for rank mode: the `Forecaster` protocol, constant velocity and lane following.

A moving agent (speed above `min_speed_mps`, moving forward along its heading) that stands in a
lane whose direction is within `max_heading_diff_rad` of its heading drives along that lane's
centerline, continued through the straightest successor at each lane end (`build_route` /
`_pick_successor` with `Command.STRAIGHT`). Along it, it keeps `accel_gain` times the acceleration
seen at t0 (`observed_accel_mps2`, clipped to `accel_limits_mps2`: by default braking only) for
`accel_time_s`, then the speed reached, and a braking agent stops and stays (`along_track`);
`accel_gain` 0 gives the t0 speed. It keeps its signed lateral offset from the centerline
(decayed with time constant `offset_decay_time_s` when set) and its box takes the path's tangent
heading after t0. Past the end of the lane graph it goes straight on along the last tangent.
Every other agent, and every agent when no map is given, gets exactly the constant-velocity
forecast.

All agents are handled with a handful of array operations over one flat table of the map's
centerline points (built once per `LaneIndex`): one STRtree query for the containing lanes, one
compiled projection of the agents onto their candidate centerlines (`hybridplan.geometry
.locate_on_polylines`, which the route uses too), and one `searchsorted` over the concatenated
successor chains for all agents and steps.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np
import shapely

from hybridplan.geometry import locate_on_polylines
from hybridplan.lanegraph import LaneIndex
from hybridplan.scene import AGENT_FUTURE_STEPS, DT_S, HISTORY_TIMES_S, Agents, MapData, wrap_angle
from hybridplan.scoring.agents import AgentTracks, tracks_from_states
from hybridplan.scoring.cache import IdentityCache

if TYPE_CHECKING:
    from hybridplan.scoring.config import ForecastConfig

_CHAIN_MARGIN_M = 5.0
"""Chains reach this far past the last forecast arclength (then the path is extrapolated straight)."""
_DUPLICATE_M = 1e-3
"""Consecutive chain points closer than this are merged (as `lanegraph._join`)."""


class Forecaster(Protocol):
    """Predicts agent states from what is known at t0 only (boxes, headings, velocities, the map).

    Returns rows whose `agent_index` are rows of `agents`; several rows of one agent are hypotheses
    (with their probabilities). `map_data` / `lane_index` (a `LaneIndex` of `map_data.lanes`, passed
    to save rebuilding it) are optional; a forecaster that needs the map falls back to constant
    velocity without it.
    """

    def forecast(self, agents: Agents, n_steps: int = AGENT_FUTURE_STEPS, dt_s: float = DT_S,
                 map_data: MapData | None = None, lane_index: LaneIndex | None = None) -> AgentTracks: ...


class ConstantVelocityForecaster:
    """Each agent keeps its t0 velocity vector; the box keeps its t0 heading. The map is not used."""

    def forecast(self, agents: Agents, n_steps: int = AGENT_FUTURE_STEPS, dt_s: float = DT_S,
                 map_data: MapData | None = None, lane_index: LaneIndex | None = None) -> AgentTracks:
        n = len(agents)
        t = np.arange(n_steps) * dt_s
        vel = np.asarray(agents.velocity_mps, dtype=np.float64).reshape(n, 2)
        xy = np.asarray(agents.xy_m, dtype=np.float64).reshape(n, 1, 2) + vel[:, None, :] * t[None, :, None]
        heading = np.repeat(np.asarray(agents.heading_rad, dtype=np.float64).reshape(n, 1), n_steps, axis=1)
        speed = np.repeat(np.linalg.norm(vel, axis=1)[:, None], n_steps, axis=1)
        return tracks_from_states(agents, xy, heading, speed, np.ones((n, n_steps), dtype=bool))


def observed_accel_mps2(agents: Agents) -> np.ndarray:
    """Per agent, the acceleration over its last history interval: the t0 speed against the mean speed
    between the last two history samples, over half their interval. 0 where the earlier sample is
    unobserved. (A minmod of this and the interval before, which ignores NGSIM's position noise,
    forecast better but ranked no better on val: docs/RESULTS.md.)"""
    hist = np.asarray(agents.history_xy_m, dtype=np.float64)
    if len(agents) == 0 or hist.shape[1] < 2:
        return np.zeros(len(agents))
    dt = float(HISTORY_TIMES_S[-1] - HISTORY_TIMES_S[-2])
    v_mid = np.linalg.norm(hist[:, -1] - hist[:, -2], axis=1) / dt
    v0 = np.linalg.norm(np.asarray(agents.velocity_mps, dtype=np.float64), axis=1)
    accel = (v0 - v_mid) / (0.5 * dt)
    return np.where(np.asarray(agents.history_valid)[:, -2] & np.isfinite(accel), accel, 0.0)


def along_track(speed_mps: np.ndarray, accel_mps2: np.ndarray, accel_time_s: float,
                t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance driven (A, T) and speed (A, T) at times `t_s` from t0 speeds (A,) under a constant
    acceleration (A,) kept for `accel_time_s`, then constant speed; a decelerating agent stops and stays."""
    v0, a = speed_mps[:, None], accel_mps2[:, None]
    if not np.any(accel_mps2):
        return v0 * t_s[None, :], np.repeat(v0, len(t_s), axis=1)
    t_stop = np.where(a < 0, v0 / np.maximum(-a, 1e-12), np.inf)
    t_acc = np.minimum(np.minimum(t_s[None, :], accel_time_s), t_stop)
    v_end = np.maximum(v0 + a * t_acc, 0.0)
    dist = v0 * t_acc + 0.5 * a * t_acc ** 2 + np.where(t_acc < t_stop, v_end, 0.0) * (t_s[None, :] - t_acc)
    return dist, v_end


def make_forecaster(config: "ForecastConfig | str") -> Forecaster:
    """The forecaster of a `ForecastConfig` (or of a kind name, with default thresholds)."""
    kind = config if isinstance(config, str) else config.kind
    if kind == "constant_velocity":
        return ConstantVelocityForecaster()
    if kind == "lane_following":
        return LaneFollowingForecaster() if isinstance(config, str) else LaneFollowingForecaster.from_config(config)
    raise ValueError(f"forecast.kind: unknown forecaster {kind!r}")


def merge_forecast(rule: AgentTracks, given: AgentTracks, n_agents: int) -> AgentTracks:
    """The given rows, and the rule forecaster's rows of every agent they do not cover, in agent order.

    `given.agent_index` must be rows of the scene's `n_agents` agents and `given` must have the rule
    forecast's steps; anything else raises a ValueError naming the field."""
    if given.xy_m.shape[1:] != rule.xy_m.shape[1:]:
        raise ValueError(f"forecast.xy_m: expected {rule.xy_m.shape[1]} steps at the scorer's time step, got shape "
                         f"{given.xy_m.shape}")
    idx = given.agent_index
    if len(idx) and (idx.min() < 0 or idx.max() >= n_agents):
        raise ValueError(f"forecast.agent_index: values must be rows of the scene's {n_agents} agents, "
                         f"got {idx.min()}..{idx.max()}")
    if not np.all(np.isfinite(given.probability)) or np.any((given.probability < 0) | (given.probability > 1)):
        raise ValueError("forecast.probability: values must be finite and in [0, 1]")
    uncovered = ~np.isin(rule.agent_index, idx)
    return rule.subset(uncovered).concat(given).in_agent_order()


class LaneFollowingForecaster:
    """`forecast(agents, n_steps, dt_s, map_data=None, lane_index=None) -> AgentTracks`.

    `lane_index` (a `LaneIndex` of the scene's lanes, e.g. the scorer's `MapGeometry.lane_index`)
    is used as given; otherwise one is built from `map_data`. Indices and their centerline tables
    are kept for the last few maps (by identity). Without a map the forecast is the
    constant-velocity one.
    """

    def __init__(self, min_speed_mps: float = 0.5, max_heading_diff_rad: float = 0.6,
                 offset_decay_time_s: float | None = None, accel_gain: float = 1.0, accel_time_s: float = 2.0,
                 accel_limits_mps2: tuple[float, float] = (-6.0, 0.0), cache_size: int = 4):
        self.min_speed_mps = float(min_speed_mps)
        self.max_heading_diff_rad = float(max_heading_diff_rad)
        self.offset_decay_time_s = offset_decay_time_s
        self.accel_gain = float(accel_gain)
        self.accel_time_s = float(accel_time_s)
        self.accel_limits_mps2 = (float(accel_limits_mps2[0]), float(accel_limits_mps2[1]))
        self._cv = ConstantVelocityForecaster()
        self._indices = IdentityCache(cache_size)
        self._tables = IdentityCache(cache_size)

    @classmethod
    def from_config(cls, cfg) -> "LaneFollowingForecaster":
        return cls(cfg.min_speed_mps, cfg.max_heading_diff_rad, cfg.offset_decay_time_s, cfg.accel_gain,
                   cfg.accel_time_s, tuple(cfg.accel_limits_mps2))

    def with_acceleration(self, accel_time_s: float, accel_limits_mps2: tuple[float, float]
                          ) -> "LaneFollowingForecaster":
        """The same lane matching with the observed acceleration (gain 1) clipped to `accel_limits_mps2`
        and kept for `accel_time_s`; it shares this forecaster's lane indices and tables."""
        out = LaneFollowingForecaster(self.min_speed_mps, self.max_heading_diff_rad, self.offset_decay_time_s, 1.0,
                                      accel_time_s, accel_limits_mps2)
        out._indices, out._tables = self._indices, self._tables
        return out

    def _settings(self) -> tuple:
        return (self.min_speed_mps, self.max_heading_diff_rad, self.offset_decay_time_s, self.accel_gain,
                self.accel_time_s, self.accel_limits_mps2)

    def __eq__(self, other) -> bool:
        """Forecasters with the same settings forecast the same, whatever their caches hold."""
        return isinstance(other, LaneFollowingForecaster) and self._settings() == other._settings()

    def __hash__(self) -> int:
        return hash(self._settings())

    # ------------------------------------------------------------------ public
    def forecast(self, agents: Agents, n_steps: int = AGENT_FUTURE_STEPS, dt_s: float = DT_S,
                 map_data: MapData | None = None, lane_index: LaneIndex | None = None) -> AgentTracks:
        cv = self._cv.forecast(agents, n_steps, dt_s)
        if lane_index is None and map_data is not None and len(map_data.lanes):
            lane_index = self._indices.get((map_data,), lambda: LaneIndex(map_data.lanes))
        if lane_index is None or not lane_index.lanes or len(agents) == 0 or n_steps < 2:
            return cv
        table = self._table(lane_index)
        match = self.match_lanes(agents, lane_index, table)
        if match is None:
            return cv
        rows, cols, s0, d0 = match
        speed = np.linalg.norm(np.asarray(agents.velocity_mps, dtype=np.float64)[rows], axis=1)
        t = np.arange(n_steps) * dt_s
        accel = self.accel_gain * observed_accel_mps2(agents)[rows] if self.accel_gain else np.zeros_like(speed)
        dist, speed_t = along_track(speed, np.clip(accel, *self.accel_limits_mps2), self.accel_time_s, t)
        xy, heading, usable = self._along_chains(table, cols, s0, d0, dist, t)
        rows, speed_t = rows[usable], speed_t[usable]
        out_xy = cv.xy_m.copy()
        out_h = cv.heading_rad.copy()
        out_v = cv.speed_mps.copy()
        out_xy[rows, 1:] = xy[usable, 1:]  # step 0 stays the observed box, as in the constant-velocity forecast
        out_h[rows, 1:] = heading[usable, 1:]
        out_v[rows, 1:] = speed_t[:, 1:]
        return tracks_from_states(agents, out_xy, out_h, out_v, cv.valid)

    def match_lanes(self, agents: Agents, index: LaneIndex, table: "_LaneTable | None" = None):
        """The agents that follow a lane: (agent rows, lane columns in `index.lanes`, arclength on the
        lane's centerline, signed offset left of it), or None when none does."""
        table = table or self._table(index)
        xy = np.asarray(agents.xy_m, dtype=np.float64).reshape(-1, 2)
        heading = np.asarray(agents.heading_rad, dtype=np.float64).reshape(-1)
        vel = np.asarray(agents.velocity_mps, dtype=np.float64).reshape(-1, 2)
        speed = np.linalg.norm(vel, axis=1)
        forward = (vel[:, 0] * np.cos(heading) + vel[:, 1] * np.sin(heading)) > 0.0
        ok = np.isfinite(xy).all(1) & np.isfinite(heading) & np.isfinite(speed)
        moving = np.flatnonzero(ok & forward & (speed > self.min_speed_mps))
        if not len(moving):
            return None
        p_idx, g_idx = index.tree.query(shapely.points(xy[moving]), predicate="intersects")
        if not len(p_idx):
            return None
        # each (agent, containing lane) pair on that lane's centerline: arclength, closest segment
        pt = xy[moving][p_idx]
        _, _, sj = locate_on_polylines(table.pts, table.pt_start, table.n_seg, pt, g_idx)
        a, d, l2 = table.pts[sj], table.seg_vec[sj], table.seg_len2[sj]
        tt = np.clip(np.sum((pt - a) * d, axis=1) / np.maximum(l2, 1e-12), 0.0, 1.0)
        s = table.cum[sj] - table.cum[table.pt_start[g_idx]] + tt * np.sqrt(l2)
        u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        off = pt - (a + tt[:, None] * d)
        lateral = u[:, 0] * off[:, 1] - u[:, 1] * off[:, 0]
        dh = np.abs(wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - heading[moving][p_idx]))
        # per agent the best aligned lane (as LaneIndex.best_lane), within the heading tolerance
        dh = np.where(dh <= self.max_heading_diff_rad, dh, np.inf)
        order = np.lexsort((dh, p_idx))
        first = order[np.concatenate([[True], np.diff(p_idx[order]) != 0])]
        first = first[np.isfinite(dh[first])]
        if not len(first):
            return None
        return moving[p_idx[first]], g_idx[first], s[first], lateral[first]

    # ------------------------------------------------------------------ internals
    def _table(self, index: LaneIndex) -> "_LaneTable":
        return self._tables.get((index,), lambda: _LaneTable(index))

    def _along_chains(self, table: "_LaneTable", cols, s0, d0, dist, t):
        """Poses (A, T, 2), headings (A, T) of agents driving `dist` (A, T) along their lanes' chains, and
        which are usable."""
        need: dict[int, float] = {}
        for c, s, d in zip(cols.tolist(), s0.tolist(), dist[:, -1].tolist()):
            need[c] = max(need.get(c, 0.0), s + d + _CHAIN_MARGIN_M)
        chain_of = {c: i for i, c in enumerate(need)}
        # one flat array of every chain's points; chains are separated by a 1 m gap in arclength
        point_ids, chain_ids = [], []
        for i, (c, length) in enumerate(need.items()):
            for col in table.chain(c, length):
                point_ids.append(np.arange(table.pt_start[col], table.pt_start[col] + table.n_seg[col] + 1))
                chain_ids.append(np.full(table.n_seg[col] + 1, i))
        ids = np.concatenate(point_ids)
        cid = np.concatenate(chain_ids)
        pts = table.pts[ids]
        step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        new_chain = cid[1:] != cid[:-1]
        keep = np.concatenate([[True], new_chain | (step > _DUPLICATE_M)])
        if not keep.all():
            pts, cid = pts[keep], cid[keep]
            step = np.linalg.norm(np.diff(pts, axis=0), axis=1)
            new_chain = cid[1:] != cid[:-1]
        cum = np.concatenate([[0.0], np.cumsum(np.where(new_chain, 1.0, step))])
        starts = np.flatnonzero(np.concatenate([[True], new_chain]))
        ends = np.concatenate([starts[1:], [len(pts)]]) - 1
        ch = np.array([chain_of[c] for c in cols.tolist()])
        first, last_seg = starts[ch], ends[ch] - 1
        base = cum[first]
        total = cum[ends[ch]] - base
        s = s0[:, None] + dist                                              # (A, T) on each chain
        i = np.searchsorted(cum, base[:, None] + np.minimum(s, total[:, None]), side="right") - 1
        i = np.clip(i, first[:, None], np.maximum(last_seg, first)[:, None])
        seg = pts[np.minimum(i + 1, len(pts) - 1)] - pts[i]
        u = seg / np.maximum(np.linalg.norm(seg, axis=-1), 1e-12)[..., None]
        along = (s - (cum[i] - base[:, None]))[..., None]                   # past the end: straight on
        normal = np.stack([-u[..., 1], u[..., 0]], axis=-1)
        offset = np.broadcast_to(d0[:, None], s.shape)
        if self.offset_decay_time_s:
            offset = offset * np.exp(-t / self.offset_decay_time_s)[None, :]
        xy = pts[i] + along * u + offset[..., None] * normal
        heading = np.arctan2(u[..., 1], u[..., 0])
        return xy, heading, last_seg >= first    # False: the chain collapsed to one point (no direction)


class _LaneTable:
    """Every centerline of a `LaneIndex` in one flat point array, with per-lane segment ranges, arclength,
    end headings and the straightest successor of each lane (`lanegraph._pick_successor`, STRAIGHT)."""

    def __init__(self, index: LaneIndex):
        lanes = index.lanes
        self.col = {lane.id: i for i, lane in enumerate(lanes)}
        n_pts = np.array([len(lane.center_xy_m) for lane in lanes])
        self.pts = np.vstack([lane.center_xy_m for lane in lanes]).astype(np.float64)
        self.pt_start = np.concatenate([[0], np.cumsum(n_pts)[:-1]])
        self.n_seg = n_pts - 1
        vec = np.diff(self.pts, axis=0, append=self.pts[-1:])  # segment i runs from point i to point i + 1
        self.seg_vec = vec
        self.seg_len2 = (vec * vec).sum(1)
        seg_len = np.sqrt(self.seg_len2)
        ends = self.pt_start + self.n_seg                     # last point of each lane
        seg_len[ends] = 0.0                                    # no segment from a lane's end to the next lane
        self.cum = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
        self.length = self.cum[ends] - self.cum[self.pt_start]
        last = vec[ends - 1]
        self.end_heading = np.arctan2(last[:, 1], last[:, 0])
        self._lanes = lanes
        self._next: dict[int, int | None] = {}

    def successor(self, c: int) -> int | None:
        """Column of the straightest successor of lane column `c` (None at the end of the graph)."""
        if c in self._next:
            return self._next[c]
        options = [self.col[sid] for sid in self._lanes[c].successors if sid in self.col]
        best = None
        if options:
            h = float(self.end_heading[c])
            best = min(options, key=lambda o: abs(float(wrap_angle(float(self.end_heading[o]) - h))))
        self._next[c] = best
        return best

    def chain(self, c: int, min_length_m: float) -> list[int]:
        """Lane columns from `c` through straightest successors until `min_length_m` (no lane twice)."""
        seq = [c]
        length = float(self.length[c])
        while length < min_length_m:
            nxt = self.successor(seq[-1])
            if nxt is None or nxt in seq:
                break
            seq.append(nxt)
            length += float(self.length[nxt])
        return seq
