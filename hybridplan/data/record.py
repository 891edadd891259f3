"""The parsed form of a data file or a joined recording: tracks, lanes and lights in the source frame.

Everything here lives on the internal 0.1 s grid (`DT_S`): step k is k * 0.1 s after the record's
start, whatever the time step of the source files (they are resampled when the record is made).
No file reading here: `source.py` reads CommonRoad XML, `recording.py` turns what it read into
records, `samples.py` turns records into scenes.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hybridplan.lanegraph import LaneIndex
from hybridplan.scene import AgentType, Lane, Scene

RECORD_VERSION = 2
"""Bumped whenever `ScenarioRecord` changes shape; a cache holding other records must be rebuilt."""
STATE_COLUMNS = ("x_m", "y_m", "heading_rad", "speed_mps", "accel_mps2")


class DataError(ValueError):
    """A data file cannot be read or holds no usable content; the message names the file."""


@dataclass
class Track:
    """One obstacle's states at every 0.1 s step from `first_step`: columns `STATE_COLUMNS`
    (source frame, heading unwrapped)."""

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

    def window(self, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States at `steps` (the nearest recorded state outside the track) and where it is recorded."""
        steps = np.asarray(steps)
        valid = (steps >= self.first_step) & (steps <= self.last_step)
        idx = np.clip(steps, self.first_step, self.last_step) - self.first_step
        return self.states[idx], valid


@dataclass(frozen=True)
class GovernedLane:
    """Light `light_id` governs entering lane `lane_id` across `stop_line_xy_m` (2 points, source frame).

    The lane is a successor of a lanelet that references the light: CommonRoad puts the light and
    the stop line at the end of the referencing lanelet, so the lane past the line is the one a
    red light closes.
    """

    light_id: int
    lane_id: int
    stop_line_xy_m: np.ndarray


@dataclass
class SampleSpec:
    """One sample of a record; `red_or_yellow_ahead` is set when the cache build checks the sample."""

    ego_id: int
    t0_step: int
    red_or_yellow_ahead: bool = False


@dataclass
class ScenarioRecord:
    """A parsed file (or the joined windows of one recording) and its sample grid.

    `light_states[light_id]` holds the `LightState` code of each light at every step from 0 to the
    record's last step. `files` names the source files (several when windows were joined).
    """

    path: str
    stem: str
    map_name: str
    lanes: list[Lane]
    intersection_lane_ids: frozenset[int]
    tracks: dict[int, Track]
    files: tuple[str, ...] = ()
    intersections_from_file: bool = False
    """The file has intersection elements: `intersection_lane_ids` and the route through them follow it."""
    source_step_s: float = 0.1
    light_states: dict[int, np.ndarray] = field(default_factory=dict)
    governed_lanes: tuple[GovernedLane, ...] = ()
    stop_lines_xy_m: tuple[np.ndarray, ...] = ()
    samples: list[SampleSpec] = field(default_factory=list)
    version: int = RECORD_VERSION
    derived: dict = field(default_factory=dict, repr=False, compare=False)
    """Lookups derived from the rest on first use (lane index, track spans, ...); never pickled."""

    @property
    def lane_index(self) -> LaneIndex:
        if "lane_index" not in self.derived:
            self.derived["lane_index"] = LaneIndex(self.lanes)
        return self.derived["lane_index"]

    def tracks_between(self, start: int, end: int) -> list[Track]:
        """The tracks recorded at some step of [start, end], in the record's order."""
        spans = self.derived.get("spans")
        if spans is None:
            spans = np.array([(t.id, t.first_step, t.last_step) for t in self.tracks.values()],
                             dtype=np.int64).reshape(-1, 3)
            self.derived["spans"] = spans
        hit = spans[(spans[:, 1] <= end) & (spans[:, 2] >= start), 0]
        return [self.tracks[int(i)] for i in hit]

    def __getstate__(self):
        return {**self.__dict__, "derived": {}}


@dataclass
class LoadReport:
    """What a load read, made and dropped, by reason; the dicts name files (and obstacles)."""

    files_read: int = 0
    records: int = 0
    windows_joined: int = 0
    samples: int = 0
    files_skipped: Counter = field(default_factory=Counter)
    obstacles_skipped: Counter = field(default_factory=Counter)
    samples_skipped: Counter = field(default_factory=Counter)
    seams_not_joined: Counter = field(default_factory=Counter)
    reader_warnings: int = 0
    errors: dict[str, str] = field(default_factory=dict)
    bad_values: dict[str, list[str]] = field(default_factory=dict)
    header_mismatch: dict[str, str] = field(default_factory=dict)

    def merge(self, other: "LoadReport") -> None:
        for name in ("files_read", "records", "windows_joined", "samples", "reader_warnings"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        for name in ("files_skipped", "obstacles_skipped", "samples_skipped", "seams_not_joined"):
            getattr(self, name).update(getattr(other, name))
        for name in ("errors", "bad_values", "header_mismatch"):
            getattr(self, name).update(getattr(other, name))

    def to_dict(self) -> dict:
        return {name: (dict(value) if isinstance(value, dict) else value) for name, value in self.__dict__.items()}

    def __str__(self) -> str:
        def fmt(c: Counter) -> str:
            return ", ".join(f"{k}: {v}" for k, v in sorted(c.items())) or "none"
        text = (f"files read: {self.files_read}; records: {self.records} ({self.windows_joined} windows joined); "
                f"samples: {self.samples}; files skipped: {fmt(self.files_skipped)}; "
                f"obstacles skipped: {fmt(self.obstacles_skipped)}; samples skipped: {fmt(self.samples_skipped)}; "
                f"reader warnings: {self.reader_warnings}")
        if self.seams_not_joined:
            text += f"; seams not joined: {fmt(self.seams_not_joined)}"
        if self.header_mismatch:
            text += f"; files whose speeds disagree with their time step: {len(self.header_mismatch)}"
        return text


class SceneList(list):
    """A list of scenes with the `LoadReport` of the load that made it."""

    def __init__(self, scenes: list[Scene] = (), report: LoadReport | None = None):
        super().__init__(scenes)
        self.report = report or LoadReport()


def stem_of(path: str | Path) -> str:
    """File name without `.xml` and without the `.cr` of 2020a names (`X.cr.xml` → `X`)."""
    name = Path(path).name
    for suffix in (".xml", ".cr"):
        if name.lower().endswith(suffix):
            name = name[: -len(suffix)]
    return name


def map_name_of(stem: str) -> str:
    """`USA_US101-10_1_T-1` → `USA_US101-10` (scenario family plus map number).

    For a window `CHN_SIND-<recording>_<start>_T-<end>` this is the recording, `CHN_SIND-<recording>`:
    SinD has one map, so the recording is its split unit.
    """
    base = re.sub(r"_[TS]-\d+$", "", stem)
    return base.rsplit("_", 1)[0] if re.search(r"-\d+_\d+$", base) else base


def family_prefix(map_name: str) -> str:
    """`USA_US101-10` → `USA_US101`."""
    return map_name.split("-")[0]
