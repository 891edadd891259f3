"""The typed scene every stage reads: ego, agents, map, command, and ground truth kept apart.

All geometry is in the **ego frame at t0**: origin at the ego box centre, x forward along the
ego heading, y to the left, metres and radians. `Frame` keeps the rigid transform back to the
source (CommonRoad) frame. Times are seconds relative to t0.

What a planner may read lives in `Scene` minus `Scene.truth`; `Scene.observation()` returns the
scene with the truth removed, and every planner is handed that.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from enum import IntEnum

import numpy as np

DT_S = 0.1
"""Time step of the source data and of the simulated plans."""
HISTORY_TIMES_S = np.array([-1.5, -1.0, -0.5, 0.0])
"""Ego history sample times (2 Hz)."""
FUTURE_TIMES_S = np.arange(1, 9) * 0.5
"""Plan pose times: 8 poses at 0.5 s, 1.0 s, ... 4.0 s."""
AGENT_FUTURE_STEPS = 41
"""Agent future states at 0.1 s for t = 0 .. 4 s (t = 0 included)."""


class Command(IntEnum):
    """High-level driving command (4-way, as NAVSIM's driving command)."""

    LEFT = 0
    STRAIGHT = 1
    RIGHT = 2
    UNKNOWN = 3


class AgentType(IntEnum):
    """Surrounding object classes; the scorer treats STATIC_OBJECT collisions as half-penalty."""

    CAR = 0
    TRUCK = 1
    BUS = 2
    BICYCLE = 3
    PEDESTRIAN = 4
    MOTORCYCLE = 5
    STATIC_OBJECT = 6
    UNKNOWN = 7


class PolylineType(IntEnum):
    """Typed map polylines of the sparse branch."""

    CENTERLINE = 0
    LEFT_BOUNDARY = 1
    RIGHT_BOUNDARY = 2
    ROAD_EDGE = 3
    STOP_LINE = 4


class LightState(IntEnum):
    RED = 0
    YELLOW = 1
    GREEN = 2
    UNKNOWN = 3


STOP_STATES = (LightState.RED, LightState.YELLOW)
"""Light states under which a road user is expected to stop at the stop line."""


class SceneValidationError(ValueError):
    """A scene field has a wrong shape, a non-finite value or a non-positive size."""


def _array(name: str, value, shape: tuple, *, dtype=np.float64, finite: bool = True) -> np.ndarray:
    """Coerce `value` to an array of `shape` (-1 = any length) or raise naming `name`."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise SceneValidationError(f"{name}: cannot convert to {np.dtype(dtype).name} array ({exc})") from None
    if arr.ndim != len(shape) or any(s != -1 and s != a for s, a in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + ")"
        raise SceneValidationError(f"{name}: expected shape {want}, got {arr.shape}")
    if finite and arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        raise SceneValidationError(f"{name}: contains NaN or infinite values")
    arr.setflags(write=False)
    return arr


def _positive(name: str, value) -> float | np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise SceneValidationError(f"{name}: must be finite and > 0, got {value!r}")
    return float(arr) if arr.ndim == 0 else arr


def wrap_angle(angle_rad):
    """Wrap angles to [-pi, pi). Twin of `solvers.trajectory.wrap_angle` (tests/test_twins.py)."""
    return (np.asarray(angle_rad) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class Frame:
    """Rigid transform between the source frame and the ego frame at t0."""

    origin_xy_m: np.ndarray
    heading_rad: float

    def __post_init__(self):
        object.__setattr__(self, "origin_xy_m", _array("Frame.origin_xy_m", self.origin_xy_m, (2,)))
        if not np.isfinite(self.heading_rad):
            raise SceneValidationError("Frame.heading_rad: must be finite")
        object.__setattr__(self, "heading_rad", float(self.heading_rad))

    @property
    def _rotation(self) -> np.ndarray:
        c, s = np.cos(self.heading_rad), np.sin(self.heading_rad)
        return np.array([[c, -s], [s, c]])

    def to_ego(self, xy_source_m: np.ndarray) -> np.ndarray:
        """Source-frame points (..., 2) to ego-frame points."""
        return (np.asarray(xy_source_m, dtype=np.float64) - self.origin_xy_m) @ self._rotation

    def to_source(self, xy_ego_m: np.ndarray) -> np.ndarray:
        """Ego-frame points (..., 2) to source-frame points."""
        return np.asarray(xy_ego_m, dtype=np.float64) @ self._rotation.T + self.origin_xy_m

    def heading_to_ego(self, heading_source_rad):
        return wrap_angle(np.asarray(heading_source_rad, dtype=np.float64) - self.heading_rad)

    def heading_to_source(self, heading_ego_rad):
        return wrap_angle(np.asarray(heading_ego_rad, dtype=np.float64) + self.heading_rad)


@dataclass(frozen=True)
class EgoState:
    """Ego history at -1.5, -1.0, -0.5, 0 s (index -1 is t0) and its box size."""

    history_xy_m: np.ndarray
    history_heading_rad: np.ndarray
    history_speed_mps: np.ndarray
    history_accel_mps2: np.ndarray
    length_m: float
    width_m: float

    def __post_init__(self):
        n = len(HISTORY_TIMES_S)
        object.__setattr__(self, "history_xy_m", _array("EgoState.history_xy_m", self.history_xy_m, (n, 2)))
        for name in ("history_heading_rad", "history_speed_mps", "history_accel_mps2"):
            object.__setattr__(self, name, _array(f"EgoState.{name}", getattr(self, name), (n,)))
        object.__setattr__(self, "length_m", _positive("EgoState.length_m", self.length_m))
        object.__setattr__(self, "width_m", _positive("EgoState.width_m", self.width_m))

    @property
    def speed_mps(self) -> float:
        return float(self.history_speed_mps[-1])

    @property
    def accel_mps2(self) -> float:
        return float(self.history_accel_mps2[-1])


@dataclass(frozen=True)
class Agents:
    """Surrounding agents at t0: one row per agent, boxes centred at `xy_m`.

    `history_xy_m` / `history_heading_rad` are the observed box centres and headings at
    `HISTORY_TIMES_S` (index -1 is t0, equal to `xy_m` / `heading_rad`); `history_valid` is False
    where the agent was not yet observed (the arrays then repeat the earliest observed value).
    Left out, the history is the t0 state alone (valid only at t0).
    """

    id: np.ndarray
    type: np.ndarray
    xy_m: np.ndarray
    heading_rad: np.ndarray
    length_m: np.ndarray
    width_m: np.ndarray
    velocity_mps: np.ndarray
    history_xy_m: np.ndarray | None = None
    history_heading_rad: np.ndarray | None = None
    history_valid: np.ndarray | None = None

    def __post_init__(self):
        n = len(np.atleast_1d(self.id))
        object.__setattr__(self, "id", _array("Agents.id", self.id, (n,), dtype=np.int64))
        object.__setattr__(self, "type", _array("Agents.type", self.type, (n,), dtype=np.int64))
        if n and (self.type.min() < 0 or self.type.max() >= len(AgentType)):
            raise SceneValidationError(f"Agents.type: values must be AgentType codes 0..{len(AgentType) - 1}")
        object.__setattr__(self, "xy_m", _array("Agents.xy_m", self.xy_m, (n, 2)))
        object.__setattr__(self, "heading_rad", _array("Agents.heading_rad", self.heading_rad, (n,)))
        for name in ("length_m", "width_m"):
            arr = _array(f"Agents.{name}", getattr(self, name), (n,))
            if n:
                _positive(f"Agents.{name}", arr)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "velocity_mps", _array("Agents.velocity_mps", self.velocity_mps, (n, 2)))
        h = len(HISTORY_TIMES_S)
        given = [v is not None for v in (self.history_xy_m, self.history_heading_rad, self.history_valid)]
        if any(given) and not all(given):
            raise SceneValidationError("Agents.history_*: give history_xy_m, history_heading_rad and history_valid "
                                       "together, or none of them")
        if not any(given):
            hist_xy = np.repeat(self.xy_m[:, None], h, axis=1)
            hist_h = np.repeat(self.heading_rad[:, None], h, axis=1)
            hist_ok = np.zeros((n, h), bool)
            hist_ok[:, -1] = True
        else:
            hist_xy, hist_h, hist_ok = self.history_xy_m, self.history_heading_rad, self.history_valid
        object.__setattr__(self, "history_xy_m", _array("Agents.history_xy_m", hist_xy, (n, h, 2)))
        object.__setattr__(self, "history_heading_rad", _array("Agents.history_heading_rad", hist_h, (n, h)))
        object.__setattr__(self, "history_valid", _array("Agents.history_valid", hist_ok, (n, h), dtype=bool))

    def __len__(self) -> int:
        return len(self.id)

    @classmethod
    def empty(cls) -> "Agents":
        z = np.zeros(0)
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), z, z, z, np.zeros((0, 2)))

    def subset(self, mask: np.ndarray) -> "Agents":
        return Agents(self.id[mask], self.type[mask], self.xy_m[mask], self.heading_rad[mask],
                      self.length_m[mask], self.width_m[mask], self.velocity_mps[mask],
                      self.history_xy_m[mask], self.history_heading_rad[mask], self.history_valid[mask])

    def concat(self, other: "Agents") -> "Agents":
        """Rows of `self` followed by the rows of `other`."""
        return Agents(*(np.concatenate([getattr(self, f), getattr(other, f)]) for f in _AGENT_FIELDS))


_AGENT_FIELDS = ("id", "type", "xy_m", "heading_rad", "length_m", "width_m", "velocity_mps", "history_xy_m",
                 "history_heading_rad", "history_valid")


@dataclass(frozen=True)
class Lane:
    """One lanelet: bounds and centerline ordered in its driving direction, and its graph links.

    `left_id` / `right_id` are -1 when there is no neighbour; `*_same_direction` says whether
    that neighbour drives the same way. `speed_limit_mps` is NaN when the source has none.
    """

    id: int
    left_xy_m: np.ndarray
    right_xy_m: np.ndarray
    center_xy_m: np.ndarray
    successors: tuple[int, ...] = ()
    predecessors: tuple[int, ...] = ()
    left_id: int = -1
    left_same_direction: bool = True
    right_id: int = -1
    right_same_direction: bool = True
    speed_limit_mps: float = float("nan")

    def __post_init__(self):
        tag = f"Lane[{self.id}]"
        for name in ("left_xy_m", "right_xy_m", "center_xy_m"):
            arr = _array(f"{tag}.{name}", getattr(self, name), (-1, 2))
            if len(arr) < 2:
                raise SceneValidationError(f"{tag}.{name}: needs at least 2 points, got {len(arr)}")
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "successors", tuple(int(i) for i in self.successors))
        object.__setattr__(self, "predecessors", tuple(int(i) for i in self.predecessors))
        if not (np.isnan(self.speed_limit_mps) or self.speed_limit_mps > 0):
            raise SceneValidationError(f"{tag}.speed_limit_mps: must be > 0 or NaN, got {self.speed_limit_mps}")

    @property
    def polygon_xy_m(self) -> np.ndarray:
        """Lane area: left bound followed by the reversed right bound."""
        return np.concatenate([self.left_xy_m, self.right_xy_m[::-1]])


@dataclass(frozen=True)
class MapPolyline:
    kind: PolylineType
    xy_m: np.ndarray
    lane_id: int = -1

    def __post_init__(self):
        object.__setattr__(self, "kind", PolylineType(self.kind))
        arr = _array(f"MapPolyline({self.kind.name}).xy_m", self.xy_m, (-1, 2))
        if len(arr) < 2:
            raise SceneValidationError(f"MapPolyline({self.kind.name}).xy_m: needs at least 2 points")
        object.__setattr__(self, "xy_m", arr)


@dataclass(frozen=True)
class TrafficLight:
    """A light governing lane `lane_id`: its state at t0 and its stop line (2 points) on that lane.

    One row per governed lane, so one physical light (`light_id`) that governs three lanes is
    three rows. A lane governed without a stop line in the source gets its entry edge as the line.
    The planner sees `state` at t0 only; the states over the horizon are `GroundTruth.light_states`.
    """

    lane_id: int
    state: LightState
    stop_line_xy_m: np.ndarray
    light_id: int = -1

    def __post_init__(self):
        object.__setattr__(self, "state", LightState(self.state))
        object.__setattr__(self, "lane_id", int(self.lane_id))
        object.__setattr__(self, "light_id", int(self.light_id))
        object.__setattr__(self, "stop_line_xy_m",
                           _array(f"TrafficLight[{self.lane_id}].stop_line_xy_m", self.stop_line_xy_m, (2, 2)))


@dataclass(frozen=True)
class MapData:
    """Lanes with their graph, the derived typed polylines, traffic lights and stop lines.

    The drivable area is the union of the lane polygons (`drivable_polygons_xy_m`).
    `intersection_lane_ids` holds the lanes the loader classified as inside an intersection.
    `entry_lane_ids` holds the lanes without predecessors where road users were seen entering the
    map before t0 (the map bounds the sensed area there, so more may enter during the horizon).
    """

    lanes: tuple[Lane, ...]
    traffic_lights: tuple[TrafficLight, ...] = ()
    stop_lines_xy_m: tuple[np.ndarray, ...] = ()
    intersection_lane_ids: frozenset[int] = frozenset()
    entry_lane_ids: frozenset[int] = frozenset()
    _index: dict = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "lanes", tuple(self.lanes))
        ids = [lane.id for lane in self.lanes]
        if len(set(ids)) != len(ids):
            raise SceneValidationError("MapData.lanes: duplicate lane ids")
        object.__setattr__(self, "_index", {lane.id: lane for lane in self.lanes})
        object.__setattr__(self, "stop_lines_xy_m", tuple(
            _array(f"MapData.stop_lines_xy_m[{i}]", s, (2, 2)) for i, s in enumerate(self.stop_lines_xy_m)))
        object.__setattr__(self, "intersection_lane_ids", frozenset(int(i) for i in self.intersection_lane_ids))
        object.__setattr__(self, "entry_lane_ids", frozenset(int(i) for i in self.entry_lane_ids))
        unknown = self.entry_lane_ids - set(ids)
        if unknown:
            raise SceneValidationError(f"MapData.entry_lane_ids: {sorted(unknown)[:5]} name no lane of the map")

    def lane(self, lane_id: int) -> Lane:
        return self._index[lane_id]

    def has_lane(self, lane_id: int) -> bool:
        return lane_id in self._index

    @property
    def drivable_polygons_xy_m(self) -> tuple[np.ndarray, ...]:
        return tuple(lane.polygon_xy_m for lane in self.lanes)

    def polylines(self) -> list[MapPolyline]:
        """Typed polylines: centerlines, lane boundaries, road edges (outer bounds), stop lines."""
        out = []
        for lane in self.lanes:
            out.append(MapPolyline(PolylineType.CENTERLINE, lane.center_xy_m, lane.id))
            left_kind = PolylineType.LEFT_BOUNDARY if lane.left_id >= 0 else PolylineType.ROAD_EDGE
            right_kind = PolylineType.RIGHT_BOUNDARY if lane.right_id >= 0 else PolylineType.ROAD_EDGE
            out.append(MapPolyline(left_kind, lane.left_xy_m, lane.id))
            out.append(MapPolyline(right_kind, lane.right_xy_m, lane.id))
        for light in self.traffic_lights:
            out.append(MapPolyline(PolylineType.STOP_LINE, light.stop_line_xy_m, light.lane_id))
        for stop in self.stop_lines_xy_m:
            out.append(MapPolyline(PolylineType.STOP_LINE, stop))
        return out


@dataclass(frozen=True)
class Route:
    """A lane sequence and its centerline (ego frame)."""

    lane_ids: tuple[int, ...]
    centerline_xy_m: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "lane_ids", tuple(int(i) for i in self.lane_ids))
        arr = _array("Route.centerline_xy_m", self.centerline_xy_m, (-1, 2))
        if len(arr) < 2:
            raise SceneValidationError("Route.centerline_xy_m: needs at least 2 points")
        object.__setattr__(self, "centerline_xy_m", arr)


@dataclass(frozen=True)
class AgentFutures:
    """Recorded agent states at 0.1 s for t = 0..4 s, rows aligned with an `Agents` table.

    `valid` is False where the agent is not recorded (it has left the scene, or has not yet
    appeared); other arrays hold the nearest valid value there so geometry stays finite.
    """

    @classmethod
    def empty(cls) -> "AgentFutures":
        t = AGENT_FUTURE_STEPS
        return cls(np.zeros((0, t, 2)), np.zeros((0, t)), np.zeros((0, t, 2)), np.zeros((0, t), bool))

    xy_m: np.ndarray
    heading_rad: np.ndarray
    velocity_mps: np.ndarray
    valid: np.ndarray

    def __post_init__(self):
        n = len(np.asarray(self.valid))
        t = AGENT_FUTURE_STEPS
        object.__setattr__(self, "xy_m", _array("AgentFutures.xy_m", self.xy_m, (n, t, 2)))
        object.__setattr__(self, "heading_rad", _array("AgentFutures.heading_rad", self.heading_rad, (n, t)))
        object.__setattr__(self, "velocity_mps", _array("AgentFutures.velocity_mps", self.velocity_mps, (n, t, 2)))
        object.__setattr__(self, "valid", _array("AgentFutures.valid", self.valid, (n, t), dtype=bool))


@dataclass(frozen=True)
class GroundTruth:
    """What only evaluation and training may read.

    `agent_futures` rows follow `Scene.agents`. `other_agents` / `other_futures` are the recorded
    objects the planner does not see at t0 (beyond the observation radius, or appearing after
    t0) that are present at some step of the horizon: NAVSIM scores against every object of the
    horizon. `other_agents` holds each one's box at its first recorded step of the horizon.
    `light_states` (L, 41) are the `LightState` codes of `Scene.map.traffic_lights` (rows
    aligned) at t = 0 .. 4 s in 0.1 s steps; an empty array means the t0 states hold throughout.
    """

    ego_future_xyh: np.ndarray
    agent_futures: AgentFutures
    route: Route
    other_agents: Agents | None = None
    other_futures: AgentFutures | None = None
    light_states: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "ego_future_xyh",
                           _array("GroundTruth.ego_future_xyh", self.ego_future_xyh, (len(FUTURE_TIMES_S), 3)))
        if (self.other_agents is None) != (self.other_futures is None):
            raise SceneValidationError("GroundTruth.other_agents / other_futures: give both or neither")
        if self.other_agents is None:
            object.__setattr__(self, "other_agents", Agents.empty())
            object.__setattr__(self, "other_futures", AgentFutures.empty())
        if len(self.other_futures.valid) != len(self.other_agents):
            raise SceneValidationError(f"GroundTruth.other_futures: {len(self.other_futures.valid)} rows for "
                                       f"{len(self.other_agents)} other agents")
        states = np.zeros((0, AGENT_FUTURE_STEPS), np.int64) if self.light_states is None else self.light_states
        states = _array("GroundTruth.light_states", states, (-1, AGENT_FUTURE_STEPS), dtype=np.int64)
        if states.size and (states.min() < 0 or states.max() >= len(LightState)):
            raise SceneValidationError(f"GroundTruth.light_states: values must be LightState codes 0..{len(LightState) - 1}")
        object.__setattr__(self, "light_states", states)


@dataclass(frozen=True)
class Scene:
    """One planning sample at t0. `truth` is None in what a planner receives."""

    scene_id: str
    frame: Frame
    ego: EgoState
    agents: Agents
    map: MapData
    command: Command
    speed_limit_mps: float
    truth: GroundTruth | None = None
    source: str = ""
    ego_track_id: int = -1
    t0_step: int = 0

    def __post_init__(self):
        object.__setattr__(self, "command", Command(self.command))
        object.__setattr__(self, "speed_limit_mps", _positive("Scene.speed_limit_mps", self.speed_limit_mps))
        if self.truth is not None and len(self.truth.agent_futures.valid) != len(self.agents):
            raise SceneValidationError(
                f"Scene.truth.agent_futures: {len(self.truth.agent_futures.valid)} rows for {len(self.agents)} agents")
        if self.truth is not None and len(self.truth.light_states) not in (0, len(self.map.traffic_lights)):
            raise SceneValidationError(f"Scene.truth.light_states: {len(self.truth.light_states)} rows for "
                                       f"{len(self.map.traffic_lights)} traffic lights")

    def observation(self) -> "Scene":
        """The scene as a planner may see it: ground truth removed."""
        return replace(self, truth=None)

    def from_frame_of(self, earlier: "Scene", xyh: np.ndarray) -> np.ndarray:
        """Poses (N, 3) given in `earlier`'s ego frame, in this scene's ego frame: the plan made for the
        sample 0.5 s before, as `HybridPlanner.plan(scene, previous_xyh=...)` takes it."""
        xyh = np.asarray(xyh, dtype=np.float64)
        xy = self.frame.to_ego(earlier.frame.to_source(xyh[:, :2]))
        heading = self.frame.heading_to_ego(earlier.frame.heading_to_source(xyh[:, 2]))
        return np.column_stack([xy, heading])

    def recorded_agents(self) -> tuple[Agents, AgentFutures]:
        """Every recorded object of the horizon (observed agents, then the truth's other agents) and
        their futures, rows aligned: what evaluation scores against."""
        truth = self.require_truth()
        if not len(truth.other_agents):
            return self.agents, truth.agent_futures
        a, b = truth.agent_futures, truth.other_futures
        futures = AgentFutures(*(np.concatenate([getattr(a, f), getattr(b, f)])
                                 for f in ("xy_m", "heading_rad", "velocity_mps", "valid")))
        return self.agents.concat(truth.other_agents), futures

    def light_states_at(self, steps: np.ndarray) -> np.ndarray:
        """(L, len(steps)) light states at 0.1 s steps after t0: the truth where the scene has it,
        else the t0 states held."""
        steps = np.asarray(steps, dtype=np.int64)
        held = np.array([int(tl.state) for tl in self.map.traffic_lights], dtype=np.int64)
        if self.truth is not None and len(self.truth.light_states):
            return self.truth.light_states[:, np.clip(steps, 0, AGENT_FUTURE_STEPS - 1)]
        return np.repeat(held[:, None], len(steps), axis=1)

    def require_truth(self) -> GroundTruth:
        if self.truth is None:
            raise ValueError(f"scene {self.scene_id}: ground truth is required here but was removed")
        return self.truth
