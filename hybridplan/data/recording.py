"""`SourceFile`s → `ScenarioRecord`: windows of one recording joined, states resampled to 0.1 s.

Resampling: each file's states sit at its own time step (0.1 s for 2018b, 0.5 s for SinD, ...).
A record holds every state at every 0.1 s step: positions, unwrapped headings, speeds and
accelerations interpolated linearly between recorded states; light states held from one recorded
step to the next. A file at 0.1 s comes out unchanged.

Joining: files named `<recording>_<start>_T-<end>` (end > start) are consecutive windows of one
recording when they are adjacent in name, share the map and the lights, and the obstacles that run
across the seam continue: the last state of window A, moved on at its recorded velocity, meets
the first state of window B after a gap that is the same for all of them (SinD: 0.1 s). Joined
windows become one record whose tracks are concatenated by obstacle id on the shared time line;
an id that is missing from a window and comes back later starts a new track (a new id, counted).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybridplan.data.record import LoadReport, ScenarioRecord, Track, map_name_of, stem_of
from hybridplan.data.source import SourceFile, SourceTrack
from hybridplan.scene import DT_S

_WINDOW_NAME = re.compile(r"^(?P<recording>.+)_(?P<start>\d+)_T-(?P<end>\d+)$")
SEGMENT_ID_STRIDE = 100_000_000
"""An obstacle id that reappears after a gap of a window starts a new track, id + n * this."""
SEAM_MIN_SPEED_MPS = 1.0
"""Obstacles slower than this at a seam say too little about its gap."""


@dataclass(frozen=True)
class WindowName:
    recording: str
    start: int
    end: int


def window_name(path: str | Path) -> WindowName | None:
    """The recording and span a file name encodes, or None when it is not a window of a recording
    (`USA_US101-10_1_T-1` is configuration 1 of a map, not a window: its end is not after its start)."""
    m = _WINDOW_NAME.match(stem_of(path))
    if m is None or int(m["end"]) <= int(m["start"]):
        return None
    return WindowName(m["recording"], int(m["start"]), int(m["end"]))


def group_files(files: list[Path]) -> list[list[Path]]:
    """Files in groups to read together: the windows of one recording (in time order) or one file alone."""
    windows: dict[tuple[Path, str], list[tuple[int, Path]]] = {}
    groups: list[list[Path]] = []
    for file in files:
        name = window_name(file)
        if name is None:
            groups.append([file])
        else:
            windows.setdefault((file.parent, name.recording), []).append((name.start, file))
    groups.extend([f for _, f in sorted(members)] for members in windows.values())
    return groups


def seam_gap_s(a: SourceFile, b: SourceFile) -> tuple[float | None, str]:
    """Time from window `a`'s last step to window `b`'s first, or None and the reason they do not join."""
    na, nb = window_name(a.path), window_name(b.path)
    if na is None or nb is None or not 0 <= nb.start - na.end <= 1:
        return None, "windows_not_adjacent"
    if a.step_s != b.step_s:
        return None, "time_step_differs"
    if not _same_map(a, b):
        return None, "map_differs"
    if set(a.lights) != set(b.lights) or [(g.light_id, g.lane_id) for g in a.governed_lanes] != \
            [(g.light_id, g.lane_id) for g in b.governed_lanes]:
        return None, "lights_differ"
    gaps = []
    for tid in set(a.tracks) & set(b.tracks):
        ta, tb = a.tracks[tid], b.tracks[tid]
        if ta.static or tb.static or len(ta.steps) < 2 or ta.steps[-1] != a.last_step or tb.steps[0] != 0:
            continue
        velocity = (ta.states[-1, :2] - ta.states[-2, :2]) / a.step_s
        speed2 = float(velocity @ velocity)
        if speed2 < SEAM_MIN_SPEED_MPS ** 2:
            continue
        gaps.append(float((tb.states[0, :2] - ta.states[-1, :2]) @ velocity) / speed2)
    if not gaps:
        return None, "no_moving_obstacle_across_seam"
    gap = float(np.median(gaps))
    spread = float(np.median(np.abs(np.array(gaps) - gap)))
    if not (-DT_S / 2 <= gap <= 2 * a.step_s) or spread > a.step_s / 2:
        return None, "states_do_not_continue"
    return round(gap / DT_S) * DT_S, ""


def _same_map(a: SourceFile, b: SourceFile) -> bool:
    if [lane.id for lane in a.lanes] != [lane.id for lane in b.lanes]:
        return False
    return all(la.left_xy_m.shape == lb.left_xy_m.shape and la.right_xy_m.shape == lb.right_xy_m.shape
               and np.allclose(la.left_xy_m, lb.left_xy_m) and np.allclose(la.right_xy_m, lb.right_xy_m)
               for la, lb in zip(a.lanes, b.lanes))


def join_runs(sources: list[SourceFile], report: LoadReport) -> list[list[tuple[SourceFile, float]]]:
    """Split time-ordered windows into runs that join, each window with its start time (s) in its run."""
    runs: list[list[tuple[SourceFile, float]]] = []
    for k, src in enumerate(sources):
        if k:
            prev, prev_start = runs[-1][-1]
            gap, reason = seam_gap_s(prev, src)
            if gap is not None:
                runs[-1].append((src, prev_start + prev.last_step * prev.step_s + gap))
                continue
            report.seams_not_joined[reason] += 1
        runs.append([(src, 0.0)])
    return runs


def resample(times_steps: np.ndarray, values: np.ndarray) -> tuple[int, np.ndarray]:
    """Values (N, C) at times `times_steps` (N,) in 0.1 s units, increasing → (first step, (T, C)) at
    every whole step they span, interpolated linearly (exact at the recorded steps)."""
    times = np.round(np.asarray(times_steps, dtype=np.float64), 6)
    first, last = int(np.ceil(times[0])), int(np.floor(times[-1]))
    grid = np.arange(first, last + 1, dtype=np.float64)
    if len(times) == 1:
        return first, np.repeat(values[:1], len(grid), axis=0)
    out = np.column_stack([np.interp(grid, times, values[:, c]) for c in range(values.shape[1])])
    return first, out


def hold(times_steps: np.ndarray, codes: np.ndarray, n_steps: int) -> np.ndarray:
    """Codes recorded at `times_steps` held until the next recorded time, at steps 0..n_steps-1."""
    times = np.round(np.asarray(times_steps, dtype=np.float64), 6)
    idx = np.searchsorted(times, np.arange(n_steps) + 1e-6, side="right") - 1
    return np.asarray(codes)[np.clip(idx, 0, len(codes) - 1)]


def to_record(run: list[tuple[SourceFile, float]], report: LoadReport) -> ScenarioRecord:
    """One record from a run of windows (or a single file), resampled to the 0.1 s grid."""
    first = run[0][0]
    pieces: dict[int, list[tuple[SourceTrack, np.ndarray, np.ndarray]]] = {}
    latest: dict[int, int] = {}  # obstacle id -> record id of its latest segment
    light_times: dict[int, list[np.ndarray]] = {i: [] for i in first.lights}
    light_codes: dict[int, list[np.ndarray]] = {i: [] for i in first.lights}
    for k, (src, start_s) in enumerate(run):
        prev = run[k - 1][0] if k else None
        for tid, track in src.tracks.items():
            times = (start_s + track.steps * src.step_s) / DT_S
            rid = latest.get(tid)
            if rid is not None and _continues(prev, tid, track):
                keep = times > pieces[rid][-1][1][-1] + 1e-6
                pieces[rid].append((track, times[keep], track.states[keep]))
                continue
            if rid is not None:
                rid = tid + SEGMENT_ID_STRIDE * (1 + rid // SEGMENT_ID_STRIDE)
                report.obstacles_skipped["track_split_at_gap(kept)"] += 1
            latest[tid] = rid = tid if rid is None else rid
            pieces[rid] = [(track, times, track.states)]
        for lid in light_times:
            codes = src.lights.get(lid)
            times = (start_s + np.arange(len(codes)) * src.step_s) / DT_S
            if light_times[lid]:
                keep = times > light_times[lid][-1][-1] + 1e-6
                times, codes = times[keep], codes[keep]
            light_times[lid].append(times)
            light_codes[lid].append(codes)
    last_src, last_start = run[-1]
    n_steps = int(np.floor(round((last_start + last_src.last_step * last_src.step_s) / DT_S, 6))) + 1
    tracks = {rid: _joined_track(rid, parts, n_steps) for rid, parts in pieces.items()}
    lights = {lid: hold(np.concatenate(light_times[lid]), np.concatenate(light_codes[lid]), n_steps)
              for lid in sorted(light_times)}
    if len(run) == 1:
        stem, path = first.stem, first.path
    else:
        head, tail = window_name(first.path), window_name(last_src.path)
        stem = f"{head.recording}_{head.start}_T-{tail.end}"
        path = str(Path(first.path).parent / stem)
        report.windows_joined += len(run)
    report.records += 1
    return ScenarioRecord(
        path=path, stem=stem, map_name=map_name_of(stem), lanes=first.lanes,
        intersection_lane_ids=first.intersection_lane_ids, tracks=tracks,
        intersections_from_file=first.intersections_from_file,
        files=tuple(src.path for src, _ in run), source_step_s=first.step_s, light_states=lights,
        governed_lanes=first.governed_lanes,
        stop_lines_xy_m=first.stop_lines_xy_m)


def _continues(prev: SourceFile | None, tid: int, track: SourceTrack) -> bool:
    """Obstacle `tid` runs from the previous window's last step into this window's first (or stands
    in both: a static obstacle)."""
    if prev is None or tid not in prev.tracks:
        return False
    before = prev.tracks[tid]
    return (before.static and track.static) or (before.steps[-1] == prev.last_step and track.steps[0] == 0)


def _joined_track(track_id: int, parts: list[tuple[SourceTrack, np.ndarray, np.ndarray]], n_steps: int) -> Track:
    head = parts[0][0]
    if head.static:
        states = np.repeat(head.states[:1], n_steps, axis=0)
        return Track(track_id, head.type, head.type_name, head.length_m, head.width_m, 0, states)
    times = np.concatenate([t for _, t, _ in parts])
    states = np.concatenate([s for _, _, s in parts])
    states[:, 2] = np.unwrap(states[:, 2])
    first_step, resampled = resample(times, states)
    return Track(track_id, head.type, head.type_name, head.length_m, head.width_m, first_step, resampled)
