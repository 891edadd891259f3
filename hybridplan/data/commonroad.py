"""CommonRoad XML → `ScenarioRecord` (tracks and lanelets in the source frame) → `Scene` samples.

Every recorded car, truck or bus with enough trajectory is an ego at each t0 on a grid of
`stride_s`; the other obstacles present at t0 within `agent_radius_m` are its agents. Anything
dropped is counted by reason in a `LoadReport`; nothing is skipped silently.
"""

from __future__ import annotations

import re
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridplan.config import load_config
from hybridplan.data.config import DataConfig
from hybridplan.lanegraph import LaneIndex, build_route, command_from_route, intersection_lanes, trace_lanes
from hybridplan.scene import (AGENT_FUTURE_STEPS, DT_S, AgentFutures, Agents, AgentType, EgoState, Frame,
                              GroundTruth, Lane, MapData, Scene, SceneValidationError)

HISTORY_STEPS = 15
"""t0 - 1.5 s."""
FUTURE_STEPS = 40
"""t0 + 4.0 s."""
PREVIOUS_STEPS = 5
"""The sample 0.5 s earlier (for EC)."""

_TYPE_MAP = {
    "car": AgentType.CAR, "taxi": AgentType.CAR, "priorityVehicle": AgentType.CAR,
    "parkedVehicle": AgentType.CAR, "truck": AgentType.TRUCK, "bus": AgentType.BUS,
    "bicycle": AgentType.BICYCLE, "pedestrian": AgentType.PEDESTRIAN, "motorcycle": AgentType.MOTORCYCLE,
    "constructionZone": AgentType.STATIC_OBJECT, "roadBoundary": AgentType.STATIC_OBJECT,
    "building": AgentType.STATIC_OBJECT, "pillar": AgentType.STATIC_OBJECT,
    "median_strip": AgentType.STATIC_OBJECT, "train": AgentType.UNKNOWN, "unknown": AgentType.UNKNOWN,
}


class DataError(ValueError):
    """A data file cannot be read or holds no usable content; the message names the file."""


@dataclass
class Track:
    """One obstacle's states at 0.1 s from `first_step`: columns x, y, heading, speed, accel."""

    id: int
    type: AgentType
    type_name: str
    length_m: float
    width_m: float
    first_step: int
    states: np.ndarray

    @property
    def last_step(self) -> int:
        return self.first_step + len(self.states) - 1

    def at(self, step: int) -> np.ndarray:
        return self.states[step - self.first_step]

    def covers(self, start: int, end: int) -> bool:
        return self.first_step <= start and end <= self.last_step


@dataclass
class SampleSpec:
    ego_id: int
    t0_step: int


@dataclass
class ScenarioRecord:
    """A parsed file: lanelets and tracks in the source frame, and the sample grid."""

    path: str
    stem: str
    map_name: str
    lanes: list[Lane]
    intersection_lane_ids: frozenset[int]
    tracks: dict[int, Track]
    samples: list[SampleSpec] = field(default_factory=list)
    skipped_obstacles: Counter = field(default_factory=Counter)
    reader_warnings: int = 0
    _index: LaneIndex | None = field(default=None, repr=False)

    @property
    def lane_index(self) -> LaneIndex:
        if self._index is None:
            self._index = LaneIndex(self.lanes)
        return self._index

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_index"] = None
        return state


@dataclass
class LoadReport:
    """What a load read, made and dropped, by reason."""

    files_read: int = 0
    samples: int = 0
    files_skipped: Counter = field(default_factory=Counter)
    obstacles_skipped: Counter = field(default_factory=Counter)
    samples_skipped: Counter = field(default_factory=Counter)
    reader_warnings: int = 0
    errors: dict[str, str] = field(default_factory=dict)

    def merge(self, other: "LoadReport") -> None:
        self.files_read += other.files_read
        self.samples += other.samples
        self.files_skipped.update(other.files_skipped)
        self.obstacles_skipped.update(other.obstacles_skipped)
        self.samples_skipped.update(other.samples_skipped)
        self.reader_warnings += other.reader_warnings
        self.errors.update(other.errors)

    def to_dict(self) -> dict:
        return {"files_read": self.files_read, "samples": self.samples,
                "files_skipped": dict(self.files_skipped), "obstacles_skipped": dict(self.obstacles_skipped),
                "samples_skipped": dict(self.samples_skipped), "reader_warnings": self.reader_warnings,
                "errors": dict(self.errors)}

    def __str__(self) -> str:
        def fmt(c: Counter) -> str:
            return ", ".join(f"{k}: {v}" for k, v in sorted(c.items())) or "none"
        return (f"files read: {self.files_read}; samples: {self.samples}; "
                f"files skipped: {fmt(self.files_skipped)}; obstacles skipped: {fmt(self.obstacles_skipped)}; "
                f"samples skipped: {fmt(self.samples_skipped)}; reader warnings: {self.reader_warnings}")


class SceneList(list):
    """A list of scenes with the `LoadReport` of the load that made it."""

    def __init__(self, scenes=(), report: LoadReport | None = None):
        super().__init__(scenes)
        self.report = report or LoadReport()


def map_name_of(stem: str) -> str:
    """`USA_US101-10_1_T-1` → `USA_US101-10` (scenario family plus map number)."""
    base = re.sub(r"_[TS]-\d+$", "", stem)
    return base.rsplit("_", 1)[0] if re.search(r"-\d+_\d+$", base) else base


def _read_file(path: Path):
    from commonroad.common.file_reader import CommonRoadFileReader

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            scenario, _ = CommonRoadFileReader(str(path)).open()
        except Exception as exc:  # the reader raises many types (lxml, KeyError, AttributeError, ...)
            raise DataError(f"{path}: cannot read CommonRoad file ({type(exc).__name__}: {exc})") from None
    return scenario, len(caught)


def _lane_from_lanelet(ll, speed_limits: dict[int, float]) -> Lane:
    limit = float("nan")
    for sign_id in ll.traffic_signs:
        if sign_id in speed_limits:
            limit = speed_limits[sign_id] if np.isnan(limit) else min(limit, speed_limits[sign_id])
    return Lane(
        id=int(ll.lanelet_id), left_xy_m=ll.left_vertices, right_xy_m=ll.right_vertices,
        center_xy_m=ll.center_vertices, successors=tuple(ll.successor), predecessors=tuple(ll.predecessor),
        left_id=-1 if ll.adj_left is None else int(ll.adj_left),
        left_same_direction=bool(ll.adj_left_same_direction) if ll.adj_left is not None else True,
        right_id=-1 if ll.adj_right is None else int(ll.adj_right),
        right_same_direction=bool(ll.adj_right_same_direction) if ll.adj_right is not None else True,
        speed_limit_mps=limit)


def _speed_limit_signs(network) -> dict[int, float]:
    out = {}
    for sign in network.traffic_signs:
        for element in sign.traffic_sign_elements:
            if "MAX_SPEED" in str(element.traffic_sign_element_id) and element.additional_values:
                try:
                    value = float(element.additional_values[0])
                except ValueError:
                    continue
                if value > 0:
                    out[sign.traffic_sign_id] = value
    return out


def _track_from_obstacle(obs, skipped: Counter) -> Track | None:
    from commonroad.prediction.prediction import TrajectoryPrediction

    type_name = obs.obstacle_type.value
    agent_type = _TYPE_MAP.get(type_name, AgentType.UNKNOWN)
    shape = obs.obstacle_shape
    if hasattr(shape, "length") and hasattr(shape, "width"):
        length, width = float(shape.length), float(shape.width)
    elif hasattr(shape, "radius"):
        length = width = 2.0 * float(shape.radius)
        skipped["shape_approximated_by_box(kept)"] += 1
    elif hasattr(shape, "vertices"):
        span = np.ptp(np.asarray(shape.vertices), axis=0)
        length, width = float(span[0]), float(span[1])
        skipped["shape_approximated_by_box(kept)"] += 1
    else:
        skipped["unsupported_shape"] += 1
        return None
    if not (length > 0 and width > 0):
        skipped["non_positive_size"] += 1
        return None
    states = [obs.initial_state]
    pred = getattr(obs, "prediction", None)
    if pred is not None and not isinstance(pred, TrajectoryPrediction):
        skipped["set_based_prediction"] += 1
        return None
    if pred is not None:
        states += list(pred.trajectory.state_list)
    steps = np.array([s.time_step for s in states])
    if np.any(np.diff(steps) != 1):
        skipped["non_contiguous_time_steps"] += 1
        return None
    rows = []
    for s in states:
        pos = np.asarray(s.position, dtype=np.float64)
        speed = getattr(s, "velocity", None)
        acc = getattr(s, "acceleration", None)
        rows.append([pos[0], pos[1], float(s.orientation), np.nan if speed is None else float(speed),
                     np.nan if acc is None else float(acc)])
    arr = np.array(rows, dtype=np.float64)
    if not np.all(np.isfinite(arr[:, :3])):
        skipped["non_finite_state"] += 1
        return None
    arr[:, 2] = np.unwrap(arr[:, 2])
    if np.isnan(arr[:, 3]).any():
        if len(arr) > 1:
            arr[:, 3] = np.linalg.norm(np.gradient(arr[:, :2], DT_S, axis=0), axis=1)
        else:
            arr[:, 3] = 0.0
    if np.isnan(arr[:, 4]).any():
        arr[:, 4] = np.gradient(arr[:, 3], DT_S) if len(arr) > 1 else 0.0
    return Track(int(obs.obstacle_id), agent_type, type_name, length, width, int(steps[0]), arr)


def parse_commonroad(path: str | Path, config: DataConfig | None = None) -> ScenarioRecord:
    """Read one CommonRoad file into a record with its sample grid. Raises `DataError` naming the file."""
    config = config or DataConfig()
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    scenario, n_warn = _read_file(path)
    network = scenario.lanelet_network
    limits = _speed_limit_signs(network)
    try:
        lanes = [_lane_from_lanelet(ll, limits) for ll in network.lanelets]
    except SceneValidationError as exc:
        raise DataError(f"{path}: bad lanelet ({exc})") from None
    skipped: Counter = Counter()
    tracks: dict[int, Track] = {}
    for obs in list(scenario.dynamic_obstacles) + list(scenario.static_obstacles):
        track = _track_from_obstacle(obs, skipped)
        if track is not None:
            tracks[track.id] = track
    record = ScenarioRecord(str(path), path.stem, map_name_of(path.stem), lanes,
                            frozenset(intersection_lanes(lanes)) if lanes else frozenset(),
                            tracks, skipped_obstacles=skipped, reader_warnings=n_warn)
    record.samples = sample_grid(record, config)
    return record


def sample_grid(record: ScenarioRecord, config: DataConfig) -> list[SampleSpec]:
    """Ego candidates × t0 steps on the stride grid."""
    stride = max(1, int(round(config.stride_s / DT_S)))
    lead = HISTORY_STEPS + (PREVIOUS_STEPS if config.require_previous else 0)
    specs = []
    for track in record.tracks.values():
        if track.type_name not in config.ego_types:
            continue
        for t0 in range(track.first_step + lead, track.last_step - FUTURE_STEPS + 1, stride):
            specs.append(SampleSpec(track.id, t0))
    return specs


def ego_window_ok(record: ScenarioRecord, ego_id: int, t0_step: int) -> bool:
    track = record.tracks.get(ego_id)
    return track is not None and track.covers(t0_step - HISTORY_STEPS, t0_step + FUTURE_STEPS)


def build_scene(record: ScenarioRecord, ego_id: int, t0_step: int, config: DataConfig | None = None) -> Scene:
    """The sample of ego `ego_id` at `t0_step`, in its ego frame. Raises `DataError` if impossible."""
    config = config or DataConfig()
    tag = f"{record.path}: ego {ego_id} at step {t0_step}"
    if not ego_window_ok(record, ego_id, t0_step):
        raise DataError(f"{tag}: ego not recorded from t0-1.5 s to t0+4 s")
    ego = record.tracks[ego_id]
    x0, y0, h0 = ego.at(t0_step)[:3]
    frame = Frame(np.array([x0, y0]), float(h0))

    hist_steps = t0_step + np.array([-15, -10, -5, 0])
    hist = ego.states[hist_steps - ego.first_step]
    ego_state = EgoState(frame.to_ego(hist[:, :2]), frame.heading_to_ego(hist[:, 2]), hist[:, 3], hist[:, 4],
                         ego.length_m, ego.width_m)

    fut_steps = t0_step + np.arange(5, FUTURE_STEPS + 1, 5)
    fut = ego.states[fut_steps - ego.first_step]
    ego_future = np.column_stack([frame.to_ego(fut[:, :2]), frame.heading_to_ego(fut[:, 2])])

    agents, futures = _agents(record, ego_id, t0_step, frame, config)
    lanes_src = [lane for lane in record.lanes if _near(lane, frame.origin_xy_m, config.map_radius_m)]
    if not lanes_src:
        raise DataError(f"{tag}: no lanelet within {config.map_radius_m} m")

    dense = ego.states[t0_step - ego.first_step: t0_step + FUTURE_STEPS + 1 - ego.first_step]
    trace = trace_lanes(record.lane_index, dense[:, :2], dense[:, 2])
    if not trace.lane_ids:
        raise DataError(f"{tag}: the ego future lies on no lanelet")
    lanes_by_id = record.lane_index.by_id
    route_src = build_route(lanes_by_id, trace.lane_ids, trace.move_points, frame.origin_xy_m,
                            config.route_min_length_m)
    rule = config.command
    command = command_from_route(route_src.centerline_xy_m, frame.origin_xy_m, frame.heading_rad,
                                 rule.lookahead_m, rule.turn_heading_rad, rule.min_route_ahead_m)
    lanes = tuple(_lane_to_ego(lane, frame) for lane in lanes_src)
    kept = {lane.id for lane in lanes}
    map_data = MapData(lanes, intersection_lane_ids=record.intersection_lane_ids & kept)
    route = type(route_src)(route_src.lane_ids, frame.to_ego(route_src.centerline_xy_m))
    truth = GroundTruth(ego_future, futures, route)
    return Scene(
        scene_id=f"{record.stem}:{ego_id}:{t0_step}", frame=frame, ego=ego_state, agents=agents, map=map_data,
        command=command, speed_limit_mps=_speed_limit(record, route_src.lane_ids, config), truth=truth,
        source=record.path, ego_track_id=ego_id, t0_step=t0_step)


def previous_scene(record: ScenarioRecord, scene: Scene, config: DataConfig | None = None) -> Scene | None:
    """The same ego's sample 0.5 s before `scene`, or None where the ego is not recorded long enough."""
    t_prev = scene.t0_step - PREVIOUS_STEPS
    if not ego_window_ok(record, scene.ego_track_id, t_prev):
        return None
    return build_scene(record, scene.ego_track_id, t_prev, config)


def _near(lane: Lane, xy: np.ndarray, radius: float) -> bool:
    pts = np.concatenate([lane.left_xy_m, lane.right_xy_m])
    return bool(np.min(np.sum((pts - xy) ** 2, axis=1)) <= radius * radius)


def _lane_to_ego(lane: Lane, frame: Frame) -> Lane:
    return Lane(lane.id, frame.to_ego(lane.left_xy_m), frame.to_ego(lane.right_xy_m), frame.to_ego(lane.center_xy_m),
                lane.successors, lane.predecessors, lane.left_id, lane.left_same_direction, lane.right_id,
                lane.right_same_direction, lane.speed_limit_mps)


def _speed_limit(record: ScenarioRecord, route_ids, config: DataConfig) -> float:
    by_id = record.lane_index.by_id
    limits = [by_id[i].speed_limit_mps for i in route_ids if i in by_id and not np.isnan(by_id[i].speed_limit_mps)]
    if limits:
        return float(limits[0])
    for prefix, value in config.speed_limit_by_map_prefix_mps.items():
        if record.stem.startswith(prefix):
            return float(value)
    return float(config.default_speed_limit_mps)


def _agents(record: ScenarioRecord, ego_id: int, t0: int, frame: Frame, config: DataConfig):
    rows, fut_xy, fut_h, fut_v, fut_ok = [], [], [], [], []
    r2 = config.agent_radius_m ** 2
    for track in record.tracks.values():
        if track.id == ego_id or not (track.first_step <= t0 <= track.last_step):
            continue
        x, y, h, v, _ = track.at(t0)
        if (x - frame.origin_xy_m[0]) ** 2 + (y - frame.origin_xy_m[1]) ** 2 > r2:
            continue
        steps = t0 + np.arange(AGENT_FUTURE_STEPS)
        valid = steps <= track.last_step
        idx = np.minimum(steps, track.last_step) - track.first_step
        st = track.states[idx]
        vel_src = st[:, 3:4] * np.column_stack([np.cos(st[:, 2]), np.sin(st[:, 2])])
        vel_ego = vel_src @ frame._rotation
        rows.append((track.id, int(track.type), track.length_m, track.width_m))
        fut_xy.append(frame.to_ego(st[:, :2]))
        fut_h.append(frame.heading_to_ego(st[:, 2]))
        fut_v.append(vel_ego)
        fut_ok.append(valid)
    if not rows:
        empty = AgentFutures(np.zeros((0, AGENT_FUTURE_STEPS, 2)), np.zeros((0, AGENT_FUTURE_STEPS)),
                             np.zeros((0, AGENT_FUTURE_STEPS, 2)), np.zeros((0, AGENT_FUTURE_STEPS), bool))
        return Agents.empty(), empty
    ids, types, lengths, widths = map(np.array, zip(*rows))
    xy, hd, vel, ok = np.array(fut_xy), np.array(fut_h), np.array(fut_v), np.array(fut_ok)
    agents = Agents(ids, types, xy[:, 0], hd[:, 0], lengths, widths, vel[:, 0])
    return agents, AgentFutures(xy, hd, vel, ok)


def iter_files(path: Path) -> list[Path]:
    return sorted(p for p in path.iterdir() if p.suffix.lower() == ".xml")


def scenes_from_record(record: ScenarioRecord, config: DataConfig, report: LoadReport) -> list[Scene]:
    scenes = []
    for spec in record.samples:
        try:
            scenes.append(build_scene(record, spec.ego_id, spec.t0_step, config))
        except DataError as exc:
            report.samples_skipped[skip_reason(str(exc))] += 1
    return scenes


def skip_reason(message: str) -> str:
    for key in ("no lanelet within", "lies on no lanelet", "not recorded"):
        if key in message:
            return key.replace(" ", "_")
    return "other"


def record_report(record: ScenarioRecord) -> LoadReport:
    report = LoadReport(files_read=1, reader_warnings=record.reader_warnings)
    report.obstacles_skipped.update(record.skipped_obstacles)
    if not record.samples:
        report.files_skipped["no_ego_with_5.5s_trajectory"] += 1
    return report


def load_commonroad(path: str | Path, config: DataConfig | dict | str | None = None) -> SceneList:
    """Scenes from one CommonRoad file or a folder of them; `.report` says what was read and dropped.

    A single unreadable file raises `DataError`; in a folder it is counted and reported instead.
    """
    cfg = config if isinstance(config, DataConfig) else load_config(DataConfig, config)
    path = Path(path)
    if path.is_dir():
        files = iter_files(path)
        if not files:
            raise DataError(f"{path}: folder holds no .xml files")
    elif path.exists():
        files = [path]
    else:
        raise DataError(f"{path}: no such file or folder")
    out = SceneList()
    for file in files:
        try:
            record = parse_commonroad(file, cfg)
        except DataError as exc:
            if len(files) == 1 and not path.is_dir():
                raise
            out.report.files_skipped["unreadable"] += 1
            out.report.errors[file.name] = str(exc)
            continue
        rep = record_report(record)
        scenes = scenes_from_record(record, cfg, rep)
        rep.samples = len(scenes)
        out.report.merge(rep)
        out.extend(scenes)
    return out


def spread_scenes(path: str | Path, n: int, per_file: int = 10) -> list[Scene]:
    """About `n` scenes from a CommonRoad folder: up to `per_file` evenly spaced samples from
    every stride-th file first, then from the files in between (deterministic)."""
    path = Path(path)
    files = iter_files(path) if path.is_dir() else [path]
    stride = max(1, len(files) // max(1, n // per_file))
    scenes: list[Scene] = []
    for offset in range(stride):
        for file in files[offset::stride]:
            got = load_commonroad(file)
            scenes.extend(got[:: max(1, len(got) // per_file)][:per_file])
            if len(scenes) >= n:
                return scenes[:n]
    return scenes
