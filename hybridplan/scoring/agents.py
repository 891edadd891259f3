"""Agent states over the 41 scored steps: recorded futures (evaluation) or forecasts from t0 (ranking).

One physical agent may have several rows (hypotheses): `agent_index` names the agent of each row
(its row in the scene's agent table) and `probability` the row's probability among that agent's
futures. Recorded futures and the rule forecasts have one row per agent with probability 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from hybridplan.scene import DT_S, AgentFutures, Agents, AgentType

ROAD_USERS = frozenset({AgentType.CAR, AgentType.TRUCK, AgentType.BUS, AgentType.MOTORCYCLE, AgentType.BICYCLE,
                        AgentType.PEDESTRIAN})
"""NAVSIM's agents (nuPlan's vehicle, bicycle and pedestrian classes; nuPlan files motorcycles with
the bicycles): an at-fault collision with one scores NC = 0. Every other object, unknown types
included (nuPlan's generic objects), is a static object: always a stopped track, NC 0.5."""


@dataclass(frozen=True)
class AgentTracks:
    """N rows over T steps at 0.1 s from t0 (ego frame); boxes centred at `xy_m`.

    `valid` is False where an agent is not present; such states are never collided with.
    `agent_index` (default: row i is agent i) and `probability` (default 1) make rows hypotheses of
    the agents they name.
    """

    type: np.ndarray          # (N,) AgentType codes
    length_m: np.ndarray      # (N,)
    width_m: np.ndarray       # (N,)
    xy_m: np.ndarray          # (N, T, 2)
    heading_rad: np.ndarray   # (N, T)
    speed_mps: np.ndarray     # (N, T)
    valid: np.ndarray         # (N, T) bool
    agent_index: np.ndarray | None = None   # (N,) int: the physical agent of each row
    probability: np.ndarray | None = None   # (N,) the row's probability among its agent's rows

    def __post_init__(self):
        n = len(self.type)
        if self.agent_index is None:
            object.__setattr__(self, "agent_index", np.arange(n, dtype=np.int64))
        if self.probability is None:
            object.__setattr__(self, "probability", np.ones(n))
        t = np.shape(self.xy_m)[1] if np.ndim(self.xy_m) == 3 else -1
        for name, shape in (("length_m", (n,)), ("width_m", (n,)), ("xy_m", (n, t, 2)), ("heading_rad", (n, t)),
                            ("speed_mps", (n, t)), ("valid", (n, t)), ("agent_index", (n,)), ("probability", (n,))):
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"AgentTracks.{name}: expected shape {shape} for {n} rows, "
                                 f"got {np.shape(getattr(self, name))}")

    def __len__(self) -> int:
        return len(self.type)

    @cached_property
    def is_static(self) -> np.ndarray:
        """(N,) objects that are not road users (static objects, unknown types)."""
        return ~np.isin(self.type, [int(t) for t in ROAD_USERS])

    @cached_property
    def initial_speed_mps(self) -> np.ndarray:
        """(N,) speed at each row's first valid step (0 for a row never valid): what nuPlan's
        stopped-track test reads (the object as first seen in the horizon)."""
        if not len(self):
            return np.zeros(0)
        first = np.argmax(self.valid, axis=1)
        return np.where(self.valid.any(axis=1), self.speed_mps[np.arange(len(self)), first], 0.0)

    def subset(self, rows) -> "AgentTracks":
        """The rows selected by a mask or an index array."""
        return AgentTracks(self.type[rows], self.length_m[rows], self.width_m[rows], self.xy_m[rows],
                           self.heading_rad[rows], self.speed_mps[rows], self.valid[rows], self.agent_index[rows],
                           self.probability[rows])

    def concat(self, other: "AgentTracks") -> "AgentTracks":
        """Rows of `self` followed by the rows of `other`."""
        return AgentTracks(*(np.concatenate([getattr(self, f), getattr(other, f)]) for f in _FIELDS))

    def in_agent_order(self) -> "AgentTracks":
        """The rows sorted by agent (stably: an agent's rows keep their order); `self` if already so."""
        if np.all(self.agent_index[1:] >= self.agent_index[:-1]):
            return self
        return self.subset(np.argsort(self.agent_index, kind="stable"))

    @cached_property
    def most_likely_rows(self) -> np.ndarray:
        """(N,) bool: the row of highest probability of each agent (its first such row on ties)."""
        out = np.zeros(len(self), dtype=bool)
        if len(self):
            order = np.lexsort((np.arange(len(self)), -self.probability, self.agent_index))
            out[order[np.r_[True, np.diff(self.agent_index[order]) != 0]]] = True
        return out

    def most_likely(self) -> "AgentTracks":
        """One row per agent, its most likely future, in row order; `self` where every agent has one row."""
        rows = self.most_likely_rows
        return self if rows.all() else self.subset(rows)


_FIELDS = ("type", "length_m", "width_m", "xy_m", "heading_rad", "speed_mps", "valid", "agent_index", "probability")


def tracks_from_states(agents: Agents, xy, heading, speed, valid) -> AgentTracks:
    """One row per agent from states (N, T, ...); a state with a non-finite value is invalid (and zeroed)."""
    ok = np.isfinite(xy).all(-1) & np.isfinite(heading) & np.isfinite(speed)
    valid = valid & ok
    return AgentTracks(np.asarray(agents.type, dtype=np.int64), np.asarray(agents.length_m, dtype=np.float64),
                       np.asarray(agents.width_m, dtype=np.float64), np.where(ok[..., None], xy, 0.0),
                       np.where(ok, heading, 0.0), np.where(ok, speed, 0.0), valid)


def tracks_from_futures(agents: Agents, futures: AgentFutures) -> AgentTracks:
    """Recorded (log-replayed) agent states; agents that leave the scene are invalid afterwards."""
    speed = np.linalg.norm(futures.velocity_mps, axis=-1)
    return tracks_from_states(agents, np.asarray(futures.xy_m), np.asarray(futures.heading_rad), speed,
                              np.asarray(futures.valid, dtype=bool))


def tracks_from_modes(agents: Agents, agent_rows: np.ndarray, xy_m: np.ndarray, heading_rad: np.ndarray,
                      probability: np.ndarray, dt_s: float = DT_S) -> AgentTracks:
    """Hypothesis rows from multimodal forecasts: agent `agent_rows[i]` (a row of `agents`) has K modes,
    positions `xy_m[i]` (K, T, 2) and headings `heading_rad[i]` (K, T) at `dt_s` from t0 (ego frame),
    with probabilities `probability[i]` (K,).

    Step 0 of every mode is the agent's observed box (as the rule forecasts); speeds are the distances
    driven per step after it. Box sizes and types are the agents'. A mode with a non-finite state is
    invalid there; a bad shape or agent row raises a ValueError naming the argument.
    """
    rows = np.asarray(agent_rows, dtype=np.int64).reshape(-1)
    xy = np.array(xy_m, dtype=np.float64)
    heading = np.array(heading_rad, dtype=np.float64)
    prob = np.asarray(probability, dtype=np.float64)
    n = len(rows)
    if xy.ndim != 4 or xy.shape[0] != n or xy.shape[-1] != 2:
        raise ValueError(f"xy_m: expected shape ({n}, K, T, 2) for {n} agent rows, got {xy.shape}")
    k, t = xy.shape[1:3]
    if heading.shape != (n, k, t):
        raise ValueError(f"heading_rad: expected shape {(n, k, t)}, got {heading.shape}")
    if prob.shape != (n, k) or not np.all(np.isfinite(prob)) or np.any((prob < 0) | (prob > 1)):
        raise ValueError(f"probability: expected finite values in [0, 1] of shape {(n, k)}, got shape {prob.shape}")
    if n and (rows.min() < 0 or rows.max() >= len(agents)):
        raise ValueError(f"agent_rows: values must be rows of the {len(agents)} agents, got {rows.min()}..{rows.max()}")
    if t < 2:
        raise ValueError(f"xy_m: needs at least 2 steps, got {t}")
    xy[:, :, 0] = np.asarray(agents.xy_m, dtype=np.float64)[rows, None]
    heading[:, :, 0] = np.asarray(agents.heading_rad, dtype=np.float64)[rows, None]
    speed = np.empty((n, k, t))
    speed[:, :, 0] = np.linalg.norm(np.asarray(agents.velocity_mps, dtype=np.float64)[rows], axis=-1)[:, None]
    speed[:, :, 1:] = np.linalg.norm(np.diff(xy, axis=2), axis=-1) / dt_s
    per_row = tracks_from_states(agents.subset(np.repeat(rows, k)), xy.reshape(n * k, t, 2),
                                 heading.reshape(n * k, t), speed.reshape(n * k, t), np.ones((n * k, t), dtype=bool))
    return AgentTracks(per_row.type, per_row.length_m, per_row.width_m, per_row.xy_m, per_row.heading_rad,
                       per_row.speed_mps, per_row.valid, np.repeat(rows, k), prob.reshape(n * k))
