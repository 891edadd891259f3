"""Agent states over the 41 scored steps: recorded futures (evaluation) or forecasts from t0 (ranking)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Protocol

import numpy as np

from hybridplan.scene import AGENT_FUTURE_STEPS, DT_S, AgentFutures, Agents, AgentType, MapData

if TYPE_CHECKING:
    from hybridplan.lanegraph import LaneIndex

ROAD_USERS = frozenset({AgentType.CAR, AgentType.TRUCK, AgentType.BUS, AgentType.MOTORCYCLE, AgentType.BICYCLE,
                        AgentType.PEDESTRIAN})
"""NAVSIM's agents (nuPlan's vehicle, bicycle and pedestrian classes; nuPlan files motorcycles with
the bicycles): an at-fault collision with one scores NC = 0. Every other object, unknown types
included (nuPlan's generic objects), is a static object: always a stopped track, NC 0.5."""


@dataclass(frozen=True)
class AgentTracks:
    """N agents over T steps at 0.1 s from t0 (ego frame); boxes centred at `xy_m`.

    `valid` is False where an agent is not present; such states are never collided with.
    """

    type: np.ndarray          # (N,) AgentType codes
    length_m: np.ndarray      # (N,)
    width_m: np.ndarray       # (N,)
    xy_m: np.ndarray          # (N, T, 2)
    heading_rad: np.ndarray   # (N, T)
    speed_mps: np.ndarray     # (N, T)
    valid: np.ndarray         # (N, T) bool

    def __len__(self) -> int:
        return len(self.type)

    @cached_property
    def is_static(self) -> np.ndarray:
        """(N,) objects that are not road users (static objects, unknown types)."""
        return ~np.isin(self.type, [int(t) for t in ROAD_USERS])

    @cached_property
    def initial_speed_mps(self) -> np.ndarray:
        """(N,) speed at each agent's first valid step (0 for an agent never valid): what nuPlan's
        stopped-track test reads (the object as first seen in the horizon)."""
        if not len(self):
            return np.zeros(0)
        first = np.argmax(self.valid, axis=1)
        return np.where(self.valid.any(axis=1), self.speed_mps[np.arange(len(self)), first], 0.0)

    def subset(self, mask: np.ndarray) -> "AgentTracks":
        return AgentTracks(self.type[mask], self.length_m[mask], self.width_m[mask], self.xy_m[mask],
                           self.heading_rad[mask], self.speed_mps[mask], self.valid[mask])


def _sanitised(agents: Agents, xy, heading, speed, valid) -> AgentTracks:
    ok = np.isfinite(xy).all(-1) & np.isfinite(heading) & np.isfinite(speed)
    valid = valid & ok
    return AgentTracks(np.asarray(agents.type, dtype=np.int64), np.asarray(agents.length_m, dtype=np.float64),
                       np.asarray(agents.width_m, dtype=np.float64), np.where(ok[..., None], xy, 0.0),
                       np.where(ok, heading, 0.0), np.where(ok, speed, 0.0), valid)


def tracks_from_futures(agents: Agents, futures: AgentFutures) -> AgentTracks:
    """Recorded (log-replayed) agent states; agents that leave the scene are invalid afterwards."""
    speed = np.linalg.norm(futures.velocity_mps, axis=-1)
    return _sanitised(agents, np.asarray(futures.xy_m), np.asarray(futures.heading_rad), speed,
                      np.asarray(futures.valid, dtype=bool))


class Forecaster(Protocol):
    """Predicts agent states from what is known at t0 only (boxes, headings, velocities, the map).

    `map_data` / `lane_index` (a `LaneIndex` of `map_data.lanes`, passed to save rebuilding it)
    are optional; a forecaster that needs the map falls back to constant velocity without it.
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
        return _sanitised(agents, xy, heading, speed, np.ones((n, n_steps), dtype=bool))


def make_forecaster(config) -> Forecaster:
    """The forecaster of a `ForecastConfig` (or of a kind name, with default thresholds)."""
    kind = config if isinstance(config, str) else config.kind
    if kind == "constant_velocity":
        return ConstantVelocityForecaster()
    if kind == "lane_following":
        from hybridplan.scoring.forecast import LaneFollowingForecaster

        return LaneFollowingForecaster() if isinstance(config, str) else LaneFollowingForecaster.from_config(config)
    raise ValueError(f"forecast.kind: unknown forecaster {kind!r}")
