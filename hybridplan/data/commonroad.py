"""Entry points: CommonRoad files or folders → records (`source.py`, `recording.py`) → scenes (`samples.py`).

A folder is read file by file: a file that cannot be read, or an obstacle with a bad value, is
counted and named in the `LoadReport` and the rest of the folder is kept. Consecutive windows of one
recording are joined into one record (`DataConfig.join_windows`).
"""

from __future__ import annotations

from pathlib import Path

from hybridplan.config import load_config
from hybridplan.data.config import DataConfig
from hybridplan.data.record import DataError, LoadReport, ScenarioRecord, SceneList
from hybridplan.data.recording import group_files, join_runs, to_record
from hybridplan.data.samples import sample_grid, scenes_from_record
from hybridplan.data.source import read_source
from hybridplan.scene import Scene


def iter_files(path: Path) -> list[Path]:
    return sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() == ".xml")


def source_files(path: str | Path) -> list[Path]:
    """The XML files a path names (the file itself, or a folder's files); `DataError` when there are none."""
    path = Path(path)
    if path.is_dir():
        files = iter_files(path)
        if not files:
            raise DataError(f"{path}: folder holds no .xml files")
        return files
    if path.is_file():
        return [path]
    raise DataError(f"{path}: no such file or folder")


def read_group(files: list[Path], config: DataConfig) -> tuple[list[ScenarioRecord], LoadReport]:
    """Read a group of files (one file, or the windows of one recording in time order) into records
    with their sample grids. Unreadable files are counted and named, never raised."""
    report = LoadReport()
    sources = []
    for file in files:
        try:
            src = read_source(file)
        except DataError as exc:
            report.files_skipped["unreadable"] += 1
            report.errors[file.name] = str(exc)
            continue
        sources.append(src)
        report.merge(src.report)
    runs = join_runs(sources, report) if config.join_windows else [[(src, 0.0)] for src in sources]
    records = []
    for run in runs:
        record = to_record(run, report)
        record.samples, skipped = sample_grid(record, config)
        report.samples_skipped.update(skipped)
        if not record.samples and not skipped:
            report.files_skipped["no_ego_with_5.5s_trajectory"] += len(run)
        records.append(record)
    return records, report


def parse_commonroad(path: str | Path, config: DataConfig | None = None) -> ScenarioRecord:
    """Read one CommonRoad file into a record with its sample grid. Raises `DataError` naming the file."""
    records, report = read_group([Path(path)], config or DataConfig())
    if not records:
        raise DataError(next(iter(report.errors.values())))
    return records[0]


def load_commonroad(path: str | Path, config: DataConfig | dict | str | None = None) -> SceneList:
    """Scenes from one CommonRoad file or a folder of them; `.report` says what was read and dropped.

    A single unreadable file raises `DataError`; in a folder it is counted and reported instead.
    """
    cfg = config if isinstance(config, DataConfig) else load_config(DataConfig, config)
    path = Path(path)
    files = source_files(path)
    out = SceneList()
    for group in group_files(files):
        records, report = read_group(group, cfg)
        if not records and not path.is_dir():
            raise DataError(next(iter(report.errors.values())))
        for record in records:
            scenes = scenes_from_record(record, cfg, report)
            report.samples += len(scenes)
            out.extend(scenes)
        out.report.merge(report)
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
