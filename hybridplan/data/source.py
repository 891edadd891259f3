"""One CommonRoad XML file (2018b or 2020a) → `SourceFile`: its content at the file's own time step.

What is read: lanelets (bounds, links, speed-limit signs), the intersection element, traffic lights
with their cycles (state at every step, `time_offset` honoured), stop lines and the lanes each light
governs, and every obstacle as a track of its class and box. Values are checked here, per file:
an obstacle with a non-finite or non-positive value is dropped and named (file, obstacle, field);
a file whose recorded speeds disagree with its position differences by a constant factor (a wrong
`timeStepSize` header) is named in a warning. Nothing is resampled here (`recording.py` does it).
"""

from __future__ import annotations

import logging
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridplan.data.record import DataError, GovernedLane, LoadReport, stem_of
from hybridplan.lanegraph import intersection_lanes
from hybridplan.scene import AgentType, Lane, LightState, SceneValidationError

_TYPE_MAP = {
    "car": AgentType.CAR, "taxi": AgentType.CAR, "priorityVehicle": AgentType.CAR,
    "parkedVehicle": AgentType.CAR, "truck": AgentType.TRUCK, "bus": AgentType.BUS,
    "bicycle": AgentType.BICYCLE, "pedestrian": AgentType.PEDESTRIAN, "motorcycle": AgentType.MOTORCYCLE,
    "constructionZone": AgentType.STATIC_OBJECT, "roadBoundary": AgentType.STATIC_OBJECT,
    "building": AgentType.STATIC_OBJECT, "pillar": AgentType.STATIC_OBJECT,
    "median_strip": AgentType.STATIC_OBJECT, "train": AgentType.UNKNOWN, "unknown": AgentType.UNKNOWN,
}
_LIGHT_MAP = {"red": LightState.RED, "redYellow": LightState.RED, "yellow": LightState.YELLOW,
              "green": LightState.GREEN, "inactive": LightState.UNKNOWN}
"""CommonRoad colours → `LightState`; red-yellow (about to turn green) still forbids entering: RED."""

SPEED_CHECK_MIN_MPS = 1.0
"""Recorded speeds below this are too noisy to compare with position differences."""
SPEED_CHECK_MIN_STATES = 20
SPEED_FACTOR_TOLERANCE = 0.2
"""A file warns when the median of recorded speed / position-difference speed is off 1 by more than
this and the middle half of the ratios lies within this of the median (a constant factor)."""


class DataWarning(UserWarning):
    """Data that is read but looks wrong (e.g. a time-step header that disagrees with the speeds)."""


@dataclass
class SourceTrack:
    """One obstacle at the file's own steps: `steps` (N,) and `states` (N, 5) as `record.STATE_COLUMNS`.
    A static obstacle has one state and is present for the whole file."""

    id: int
    type: AgentType
    type_name: str
    length_m: float
    width_m: float
    steps: np.ndarray
    states: np.ndarray
    static: bool = False


@dataclass
class SourceFile:
    """A file's content in its own frame and time step; `lights[id]` is the code at steps 0..last_step."""

    path: str
    stem: str
    step_s: float
    last_step: int
    lanes: list[Lane]
    intersection_lane_ids: frozenset[int]
    tracks: dict[int, SourceTrack]
    intersections_from_file: bool = False
    lights: dict[int, np.ndarray] = field(default_factory=dict)
    governed_lanes: tuple[GovernedLane, ...] = ()
    stop_lines_xy_m: tuple[np.ndarray, ...] = ()
    report: LoadReport = field(default_factory=LoadReport)


class _ReaderLog(logging.Filter):
    """Keeps the reader's log lines off the console: the one line per 2020a `successorsLeft/Right/Straight`
    tag is harmless and dropped; any other line (an invalid scenario tag, ...) is counted as a reader warning."""

    def __init__(self):
        super().__init__()
        self.count = 0

    def filter(self, record: logging.LogRecord) -> bool:
        self.count += "deprecated format" not in record.getMessage()
        return False


def _open(path: Path):
    from commonroad.common.file_reader import CommonRoadFileReader

    logger = logging.getLogger("commonroad.common.reader.file_reader_xml")
    log = _ReaderLog()
    logger.addFilter(log)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            scenario, _ = CommonRoadFileReader(str(path)).open()
        except Exception as exc:  # the reader raises many types (lxml, KeyError, AttributeError, ...)
            raise DataError(f"{path}: cannot read CommonRoad file ({type(exc).__name__}: {exc})") from None
        finally:
            logger.removeFilter(log)
    return scenario, len(caught) + log.count


def read_source(path: str | Path) -> SourceFile:
    """Read one CommonRoad file. Raises `DataError` naming the file when it is unreadable or its map is bad."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    scenario, n_warn = _open(path)
    step_s = float(scenario.dt)
    if not (np.isfinite(step_s) and step_s > 0):
        raise DataError(f"{path}: timeStepSize must be finite and > 0, got {scenario.dt!r}")
    network = scenario.lanelet_network
    limits = _speed_limit_signs(network)
    try:
        lanes = [_lane_from_lanelet(ll, limits) for ll in network.lanelets]
    except SceneValidationError as exc:
        raise DataError(f"{path}: bad lanelet ({exc})") from None
    report = LoadReport(files_read=1, reader_warnings=n_warn)
    tracks: dict[int, SourceTrack] = {}
    bad: list[str] = []
    for obs in list(scenario.dynamic_obstacles) + list(scenario.static_obstacles):
        track = _track_from_obstacle(obs, step_s, report.obstacles_skipped, bad)
        if track is not None:
            tracks[track.id] = track
    if bad:
        report.bad_values[path.name] = bad
    factor = speed_factor(tracks.values(), step_s)
    if factor is not None:
        message = (f"{path}: recorded speeds are {factor:.3g} x the position differences at the header's time step "
                   f"{step_s:g} s; the header looks wrong (a time step of {step_s / factor:.2g} s would agree)")
        report.header_mismatch[path.name] = message
        warnings.warn(message, DataWarning, stacklevel=2)
    last_step = max((int(t.steps[-1]) for t in tracks.values()), default=0)
    lights, light_end = _light_states(network)
    last_step = max(last_step, light_end)
    known_lights = set(lights)
    return SourceFile(
        path=str(path), stem=stem_of(path), step_s=step_s, last_step=last_step, lanes=lanes,
        intersection_lane_ids=_intersection_ids(network, lanes), tracks=tracks,
        intersections_from_file=bool(network.intersections),
        lights={i: _codes(tl, last_step) for i, tl in lights.items()},
        governed_lanes=_governed_lanes(network, known_lights), stop_lines_xy_m=_plain_stop_lines(network),
        report=report)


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


def _box_of(obs, skipped: Counter) -> tuple[float, float] | None:
    shape = obs.obstacle_shape
    if hasattr(shape, "length") and hasattr(shape, "width"):
        return float(shape.length), float(shape.width)
    if hasattr(shape, "radius"):
        skipped["shape_approximated_by_box(kept)"] += 1
        return 2.0 * float(shape.radius), 2.0 * float(shape.radius)
    if hasattr(shape, "vertices"):
        skipped["shape_approximated_by_box(kept)"] += 1
        span = np.ptp(np.asarray(shape.vertices), axis=0)
        return float(span[0]), float(span[1])
    skipped["unsupported_shape"] += 1
    return None


def _track_from_obstacle(obs, step_s: float, skipped: Counter, bad: list[str]) -> SourceTrack | None:
    """The obstacle's track, or None (counted in `skipped`; a bad value also named in `bad`)."""
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.obstacle import StaticObstacle

    type_name = obs.obstacle_type.value
    box = _box_of(obs, skipped)
    if box is None:
        return None
    length, width = box
    tag = f"obstacle {obs.obstacle_id}"
    if not (np.isfinite(length) and np.isfinite(width)):
        skipped["non_finite_value"] += 1
        bad.append(f"{tag}: box {length} x {width} m is not finite (obstacle dropped)")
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
    steps = np.array([s.time_step for s in states], dtype=np.int64)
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
    # NaN speed or acceleration means "not recorded" (derived below); anything else non-finite is bad
    bad_mask = np.column_stack([~np.isfinite(arr[:, :3]), np.isinf(arr[:, 3:])])
    if bad_mask.any():
        row, col = np.argwhere(bad_mask)[0]
        name = ("position x", "position y", "orientation", "velocity", "acceleration")[col]
        skipped["non_finite_value"] += 1
        bad.append(f"{tag}: {name} is {arr[row, col]} at time step {steps[row]} (obstacle dropped)")
        return None
    arr[:, 2] = np.unwrap(arr[:, 2])
    if np.isnan(arr[:, 3]).any():
        arr[:, 3] = np.linalg.norm(np.gradient(arr[:, :2], step_s, axis=0), axis=1) if len(arr) > 1 else 0.0
    if np.isnan(arr[:, 4]).any():
        arr[:, 4] = np.gradient(arr[:, 3], step_s) if len(arr) > 1 else 0.0
    agent_type = _TYPE_MAP.get(type_name, AgentType.UNKNOWN)
    return SourceTrack(int(obs.obstacle_id), agent_type, type_name, length, width, steps, arr,
                       static=isinstance(obs, StaticObstacle))


def speed_factor(tracks, step_s: float) -> float | None:
    """The constant factor between recorded speeds and position differences at `step_s`, when it is
    clearly not 1 (a wrong time-step header), else None."""
    ratios = []
    for track in tracks:
        if len(track.steps) < 3:
            continue
        moved = np.linalg.norm(np.gradient(track.states[:, :2], step_s, axis=0), axis=1)
        speed = track.states[:, 3]
        ok = (speed > SPEED_CHECK_MIN_MPS) & (moved > 1e-6)
        ratios.append(speed[ok] / moved[ok])
    ratios = np.concatenate(ratios) if ratios else np.zeros(0)
    if len(ratios) < SPEED_CHECK_MIN_STATES:
        return None
    median = float(np.median(ratios))
    q25, q75 = np.percentile(ratios, [25, 75])
    constant = median * (1 - SPEED_FACTOR_TOLERANCE) <= q25 and q75 <= median * (1 + SPEED_FACTOR_TOLERANCE)
    off = abs(median - 1.0) > SPEED_FACTOR_TOLERANCE
    return median if off and constant else None


def _light_states(network) -> tuple[dict, int]:
    """The file's lights by id, and the last step their recorded cycles cover."""
    lights, end = {}, 0
    for tl in network.traffic_lights:
        lights[int(tl.traffic_light_id)] = tl
        cycle = tl.traffic_light_cycle
        if cycle is not None and cycle.cycle_elements:
            end = max(end, int(cycle.time_offset) + sum(int(e.duration) for e in cycle.cycle_elements) - 1)
    return lights, end


def _codes(tl, last_step: int) -> np.ndarray:
    """`LightState` codes of a light at steps 0..last_step (UNKNOWN when inactive or without a cycle)."""
    cycle = tl.traffic_light_cycle
    if not tl.active or cycle is None or not cycle.cycle_elements or not cycle.active:
        return np.full(last_step + 1, int(LightState.UNKNOWN), dtype=np.int8)
    return np.array([int(_LIGHT_MAP[cycle.get_state_at_time_step(k).value]) for k in range(last_step + 1)],
                    dtype=np.int8)


def _governed_lanes(network, known_lights: set[int]) -> tuple[GovernedLane, ...]:
    """One row per (light, lane past the stop line of a lanelet that references the light)."""
    ids = {ll.lanelet_id for ll in network.lanelets}
    rows = {}
    for ll in network.lanelets:
        refs = set(ll.traffic_lights or ())
        if ll.stop_line is not None and ll.stop_line.traffic_light_ref:
            refs |= set(ll.stop_line.traffic_light_ref)
        refs &= known_lights
        for succ in ll.successor:
            if succ not in ids:
                continue
            nxt = network.find_lanelet_by_id(succ)
            if ll.stop_line is not None and ll.stop_line.start is not None and ll.stop_line.end is not None:
                line = np.array([ll.stop_line.start, ll.stop_line.end], dtype=np.float64)
            else:
                line = np.array([nxt.left_vertices[0], nxt.right_vertices[0]], dtype=np.float64)
            for light in refs:
                rows[(int(light), int(succ))] = GovernedLane(int(light), int(succ), line)
    return tuple(rows[k] for k in sorted(rows))


def _plain_stop_lines(network) -> tuple[np.ndarray, ...]:
    """Stop lines that reference no traffic light (stop signs)."""
    out = []
    for ll in network.lanelets:
        line = ll.stop_line
        if line is not None and not line.traffic_light_ref and line.start is not None and line.end is not None:
            out.append(np.array([line.start, line.end], dtype=np.float64))
    return tuple(out)


def _intersection_ids(network, lanes: list[Lane]) -> frozenset[int]:
    """Lanes inside an intersection: from the file's intersection elements where it has them (the
    successors of every incoming lanelet, listed or linked), else the crossing rule."""
    if not network.intersections:
        return frozenset(intersection_lanes(lanes)) if lanes else frozenset()
    by_id = {lane.id: lane for lane in lanes}
    inside, incoming = set(), set()
    for element in network.intersections:
        for group in element.incomings:
            incoming |= set(group.incoming_lanelets)
            inside |= set(group.outgoing_right) | set(group.outgoing_straight) | set(group.outgoing_left)
            for lid in group.incoming_lanelets:
                inside |= set(by_id[lid].successors) if lid in by_id else set()
    return frozenset(int(i) for i in inside - incoming if i in by_id)
