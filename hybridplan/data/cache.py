"""Dataset cache: one pickled `ScenarioRecord` per file or joined recording, `summary.json` and `samples.csv`.

Scenes are rebuilt from records on demand (a rigid transform and a lane trace per sample), so
the cache stays small: tracks and lanelets are stored once per record, not once per sample.
Splits are by map (family plus map number) for CommonRoad maps and by recording for SinD (one
map), so no road (SinD: no recording) appears in two splits. The cache is a trusted local artefact
written by `build_cache`; it is not an exchange format.
"""

from __future__ import annotations

import csv
import hashlib
import json
import pickle
import time
import warnings
from collections import Counter, OrderedDict, defaultdict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from tqdm import tqdm

from hybridplan.data.commonroad import read_group, source_files
from hybridplan.data.config import DataConfig
from hybridplan.data.record import RECORD_VERSION, DataError, LoadReport, ScenarioRecord, family_prefix, stem_of
from hybridplan.data.recording import group_files
from hybridplan.data.samples import build_scene, previous_scene, record_stem_of, red_or_yellow_ahead, skip_reason
from hybridplan.data.source import DataWarning
from hybridplan.scene import Scene

CACHE_VERSION = 2
SPLITS = ("train", "val", "test")
_COLUMNS = ("stem", "map_name", "family", "ego_id", "t0_step", "split", "red_or_yellow_ahead")
_REBUILD = "rebuild it with `hybridplan data build --source DIR [DIR ...] --out DIR`"


@dataclass(frozen=True)
class SampleRow:
    """One sample of the cache. `map_name` is the split unit: the map, or for SinD the recording."""

    stem: str
    map_name: str
    ego_id: int
    t0_step: int
    split: str
    family: str = "other"
    red_or_yellow_ahead: bool = False


@dataclass(frozen=True)
class _Built:
    stem: str
    map_name: str
    samples: list


def _build_group(args) -> tuple[list[_Built], LoadReport]:
    """Read a group of files into records, keep the samples that build (flagging lights ahead),
    count the others by reason, and write each record to `records/`."""
    files, cfg_dict, out = args
    config = DataConfig(**cfg_dict)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)  # the report names these files
        records, report = read_group([Path(f) for f in files], config)
    built = []
    for record in records:
        kept = []
        for spec in record.samples:
            try:
                scene = build_scene(record, spec.ego_id, spec.t0_step, config)
            except DataError as exc:
                report.samples_skipped[skip_reason(str(exc))] += 1
                continue
            spec.red_or_yellow_ahead = red_or_yellow_ahead(scene)
            kept.append(spec)
        record.samples = kept
        report.samples += len(kept)
        with open(Path(out) / "records" / f"{record.stem}.pkl", "wb") as fh:
            pickle.dump(record, fh, protocol=pickle.HIGHEST_PROTOCOL)
        built.append(_Built(record.stem, record.map_name, kept))
    return built, report


def assign_splits(samples_per_map: dict[str, int], config: DataConfig) -> dict[str, list[str]]:
    """Deterministic split-unit (map, or SinD recording) splits, balanced by sample count per prefix.

    Within a prefix (`USA_US101`, `CHN_SIND`, ...), units are taken largest first (ties broken by a
    hash of the name) and each goes to the split furthest below its target share of the prefix's
    samples. A prefix of two units puts the larger in train and the other in test; a single unit
    goes to train.
    """
    fr = config.splits
    target = {"train": fr.train, "val": fr.val, "test": fr.test}
    by_family: dict[str, list[str]] = defaultdict(list)
    for name in samples_per_map:
        by_family[family_prefix(name)].append(name)
    out: dict[str, list[str]] = {s: [] for s in SPLITS}
    for family in sorted(by_family):
        maps = sorted(by_family[family],
                      key=lambda m: (-samples_per_map[m], hashlib.sha1(m.encode()).hexdigest()))
        if len(maps) == 1:
            out["train"].extend(maps)
            continue
        if len(maps) == 2:
            out["train"].append(maps[0])
            out["test"].append(maps[1])
            continue
        total = sum(samples_per_map[m] for m in maps)
        have = {s: 0 for s in SPLITS}
        count = {s: 0 for s in SPLITS}
        for name in maps:
            empty = [s for s in ("test", "val") if count[s] == 0 and len(maps) - sum(count.values()) <= 2]
            split = empty[0] if empty else max(SPLITS, key=lambda s: target[s] * total - have[s])
            out[split].append(name)
            have[split] += samples_per_map[name]
            count[split] += 1
    return {s: sorted(v) for s, v in out.items()}


def _jobs(sources: Sequence[Path], config: DataConfig, out: Path) -> list[tuple]:
    """One job per group of files (a file, or a recording's windows), largest first; stems unique."""
    groups, owner = [], {}
    for source in sources:
        files = source_files(source)
        for file in files:
            stem = stem_of(file)
            if stem in owner:
                raise DataError(f"{file}: file {stem!r} is also in {owner[stem]}; give each file once")
            owner[stem] = file.parent
        groups.extend(group_files(files) if config.join_windows else [[f] for f in files])
    groups.sort(key=len, reverse=True)
    cfg = config.model_dump()
    return [([str(f) for f in g], cfg, str(out)) for g in groups]


def build_cache(source: str | Path | Sequence[str | Path], out: str | Path, config: DataConfig | None = None,
                workers: int = 2, progress: bool = True) -> dict:
    """Parse every CommonRoad file of one or several sources (files or folders) into the cache `out`;
    returns the summary written to summary.json. Raises `DataError` for a missing source or a folder
    without .xml files (a folder whose files give no sample makes an empty cache, its report says why)."""
    config = config or DataConfig()
    sources = [Path(source)] if isinstance(source, (str, Path)) else [Path(s) for s in source]
    if not sources:
        raise DataError("data build: no source given")
    out = Path(out)
    t_start = time.perf_counter()
    jobs = _jobs(sources, config, out)
    (out / "records").mkdir(parents=True, exist_ok=True)
    bar = dict(total=len(jobs), disable=not progress, desc="read", unit="group")
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(tqdm(pool.map(_build_group, jobs, chunksize=1), **bar))
    else:
        results = [_build_group(j) for j in tqdm(jobs, **bar)]
    report = LoadReport()
    built: list[_Built] = []
    for group_built, group_report in results:
        report.merge(group_report)
        built.extend(group_built)
    built.sort(key=lambda b: b.stem)
    per_unit: dict[str, int] = defaultdict(int)
    for b in built:
        per_unit[b.map_name] += len(b.samples)
    splits = assign_splits(dict(per_unit), config)
    split_of = {m: s for s, maps in splits.items() for m in maps}
    rows = [SampleRow(stem=b.stem, map_name=b.map_name, ego_id=spec.ego_id, t0_step=spec.t0_step,
                      split=split_of[b.map_name], family=config.family_of(b.map_name),
                      red_or_yellow_ahead=spec.red_or_yellow_ahead)
            for b in built for spec in b.samples]
    with open(out / "samples.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(_COLUMNS)
        for r in rows:
            writer.writerow([r.stem, r.map_name, r.family, r.ego_id, r.t0_step, r.split, int(r.red_or_yellow_ahead)])
    summary = {
        "version": CACHE_VERSION, "sources": [str(s) for s in sources], "samples": len(rows),
        "samples_per_split": {s: sum(r.split == s for r in rows) for s in SPLITS},
        "samples_per_family": _per_family(rows, lambda r: True),
        "red_or_yellow_ahead_per_family": _per_family(rows, lambda r: r.red_or_yellow_ahead),
        "build_s": round(time.perf_counter() - t_start, 1),
        "splits": splits, "report": report.to_dict(), "config": config.model_dump(),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def _per_family(rows: list[SampleRow], keep) -> dict[str, dict[str, int]]:
    """{family: {train, val, test, all}} counts of the rows that `keep` accepts."""
    counts: dict[str, Counter] = defaultdict(Counter)
    for r in rows:
        if keep(r):
            counts[r.family][r.split] += 1
    return {f: {**{s: c[s] for s in SPLITS}, "all": sum(c.values())} for f, c in sorted(counts.items())}


def format_summary(summary: dict) -> str:
    """The build summary as printed by `hybridplan data build`: counts per family and split, the report."""
    rep = summary["report"]
    head = f"{'family':<14}" + "".join(f"{s:>8}" for s in (*SPLITS, "all")) + f"{'red/yellow ahead':>18}"
    lines = [f"{summary['samples']} samples from {rep['records']} records of {rep['files_read']} files "
             f"({rep['windows_joined']} windows joined) in {summary['build_s']} s", head]
    lights = summary["red_or_yellow_ahead_per_family"]
    for family, counts in summary["samples_per_family"].items():
        lines.append(f"{family:<14}" + "".join(f"{counts[s]:>8}" for s in (*SPLITS, "all"))
                     + f"{lights.get(family, {}).get('all', 0):>18}")
    lines.append(f"{'total':<14}" + "".join(f"{summary['samples_per_split'][s]:>8}" for s in SPLITS)
                 + f"{summary['samples']:>8}")
    for key in ("files_skipped", "obstacles_skipped", "samples_skipped", "seams_not_joined"):
        lines.append(f"{key.replace('_', ' ')}: {rep[key] or 'none'}")
    for name, err in rep["errors"].items():
        lines.append(f"  unreadable: {err}")
    for name, msgs in rep["bad_values"].items():
        lines.extend(f"  bad value: {name}: {m}" for m in msgs)
    for name, msg in rep["header_mismatch"].items():
        lines.append(f"  time step: {msg}")
    return "\n".join(lines)


class SceneCache:
    """Read access to a cache folder: sample rows by split and scenes built on demand."""

    def __init__(self, root: str | Path, max_records: int = 64):
        self.root = Path(root)
        summary_path = self.root / "summary.json"
        if not summary_path.is_file():
            raise DataError(f"{self.root}: not a dataset cache (no summary.json); build one with "
                            "`hybridplan data build --source DIR --out DIR`")
        try:
            self.summary = json.loads(summary_path.read_text())
        except (OSError, ValueError) as exc:
            raise DataError(f"{summary_path}: cannot read ({exc}); {_REBUILD}") from None
        if not isinstance(self.summary, dict) or self.summary.get("version") != CACHE_VERSION:
            found = self.summary.get("version") if isinstance(self.summary, dict) else None
            raise DataError(f"{summary_path}: cache version {found}, this code reads version {CACHE_VERSION}; "
                            f"{_REBUILD}")
        self.config = DataConfig(**self.summary["config"])
        with open(self.root / "samples.csv", newline="") as fh:
            self.rows = [SampleRow(stem=r["stem"], map_name=r["map_name"], ego_id=int(r["ego_id"]),
                                   t0_step=int(r["t0_step"]), split=r["split"], family=r["family"],
                                   red_or_yellow_ahead=r["red_or_yellow_ahead"] == "1")
                         for r in csv.DictReader(fh)]
        self._records: OrderedDict[str, ScenarioRecord] = OrderedDict()
        self._max_records = max_records

    def split(self, name: str) -> list[SampleRow]:
        if name not in SPLITS and name != "all":
            raise ValueError(f"unknown split {name!r}; expected one of {SPLITS + ('all',)}")
        return [r for r in self.rows if name == "all" or r.split == name]

    def record(self, stem: str) -> ScenarioRecord:
        if stem in self._records:
            self._records.move_to_end(stem)
            return self._records[stem]
        path = self.root / "records" / f"{stem}.pkl"
        try:
            with open(path, "rb") as fh:
                rec = pickle.load(fh)
        except OSError as exc:
            raise DataError(f"{path}: cannot read cache record ({exc})") from None
        except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, TypeError, ValueError) as exc:
            raise DataError(f"{path}: cache record written by another version of the code "
                            f"({type(exc).__name__}: {exc}); {_REBUILD}") from None
        if not isinstance(rec, ScenarioRecord) or vars(rec).get("version") != RECORD_VERSION:
            raise DataError(f"{path}: cache record of another version (want record version {RECORD_VERSION}); "
                            f"{_REBUILD}")
        self._records[stem] = rec
        if len(self._records) > self._max_records:
            self._records.popitem(last=False)
        return rec

    def scene(self, row: SampleRow) -> Scene:
        return build_scene(self.record(row.stem), row.ego_id, row.t0_step, self.config)

    def previous(self, scene: Scene) -> Scene | None:
        return previous_scene(self.record(record_stem_of(scene)), scene, self.config)
