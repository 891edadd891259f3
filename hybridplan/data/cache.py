"""Dataset cache: one pickled `ScenarioRecord` per source file plus `summary.json` and `samples.csv`.

Scenes are rebuilt from records on demand (a rigid transform and a lane trace per sample), so
the cache stays small: tracks and lanelets are stored once per file, not once per sample.
Splits are by map (family plus map number), so no road appears in two splits.
The cache is a trusted local artefact written by `build_cache`; it is not an exchange format.
"""

from __future__ import annotations

import csv
import hashlib
import json
import pickle
from collections import Counter, OrderedDict, defaultdict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from hybridplan.data.commonroad import (DataError, LoadReport, ScenarioRecord, build_scene, iter_files,
                                        parse_commonroad, previous_scene, record_report, skip_reason)
from hybridplan.data.config import DataConfig
from hybridplan.scene import Scene

CACHE_VERSION = 1
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class SampleRow:
    stem: str
    map_name: str
    ego_id: int
    t0_step: int
    split: str


def _parse_one(args) -> tuple[str, ScenarioRecord | None, str | None, Counter]:
    """Parse a file and keep only the samples that build, counting the others by reason."""
    path, cfg_dict = args
    config = DataConfig(**cfg_dict)
    try:
        record = parse_commonroad(path, config)
    except DataError as exc:
        return str(path), None, str(exc), Counter()
    rejected: Counter = Counter()
    kept = []
    for spec in record.samples:
        try:
            build_scene(record, spec.ego_id, spec.t0_step, config)
            kept.append(spec)
        except DataError as exc:
            rejected[skip_reason(str(exc))] += 1
    record.samples = kept
    return str(path), record, None, rejected


def _family(map_name: str) -> str:
    return map_name.split("-")[0]


def assign_splits(samples_per_map: dict[str, int], config: DataConfig) -> dict[str, list[str]]:
    """Deterministic map-level splits, balanced by sample count within each scenario family.

    Within a family, maps are taken largest first (ties broken by a hash of the name) and each goes
    to the split furthest below its target share of the family's samples. A family of two maps
    puts the larger in train and the other in test; a single-map family goes to train.
    """
    fr = config.splits
    target = {"train": fr.train, "val": fr.val, "test": fr.test}
    by_family: dict[str, list[str]] = defaultdict(list)
    for name in samples_per_map:
        by_family[_family(name)].append(name)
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


def build_cache(source: str | Path, out: str | Path, config: DataConfig | None = None, workers: int = 2,
                progress: bool = True) -> dict:
    """Parse every CommonRoad file of `source` into `out`; returns the summary written to summary.json."""
    config = config or DataConfig()
    source, out = Path(source), Path(out)
    files = iter_files(source) if source.is_dir() else [source]
    if not files:
        raise DataError(f"{source}: folder holds no .xml files")
    (out / "records").mkdir(parents=True, exist_ok=True)
    report = LoadReport()
    records: dict[str, ScenarioRecord] = {}
    jobs = [(f, config.model_dump()) for f in files]
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            results = list(tqdm(pool.map(_parse_one, jobs, chunksize=1), total=len(jobs), disable=not progress,
                                desc="parse", unit="file"))
    else:
        results = [_parse_one(j) for j in tqdm(jobs, disable=not progress, desc="parse", unit="file")]
    for path, record, error, rejected in results:
        if record is None:
            report.files_skipped["unreadable"] += 1
            report.errors[Path(path).name] = error
            continue
        rep = record_report(record)
        rep.samples = len(record.samples)
        rep.samples_skipped.update(rejected)
        report.merge(rep)
        records[record.stem] = record
        with open(out / "records" / f"{record.stem}.pkl", "wb") as fh:
            pickle.dump(record, fh, protocol=pickle.HIGHEST_PROTOCOL)
    per_map: dict[str, int] = defaultdict(int)
    for rec in records.values():
        per_map[rec.map_name] += len(rec.samples)
    splits = assign_splits(dict(per_map), config)
    split_of = {m: s for s, maps in splits.items() for m in maps}
    rows = [SampleRow(rec.stem, rec.map_name, spec.ego_id, spec.t0_step, split_of[rec.map_name])
            for rec in sorted(records.values(), key=lambda r: r.stem) for spec in rec.samples]
    with open(out / "samples.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["stem", "map_name", "ego_id", "t0_step", "split"])
        for r in rows:
            writer.writerow([r.stem, r.map_name, r.ego_id, r.t0_step, r.split])
    summary = {
        "version": CACHE_VERSION, "source": str(source), "samples": len(rows),
        "samples_per_split": {s: sum(r.split == s for r in rows) for s in SPLITS},
        "splits": splits, "report": report.to_dict(), "config": config.model_dump(),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


class SceneCache:
    """Read access to a cache folder: sample rows by split and scenes built on demand."""

    def __init__(self, root: str | Path, max_records: int = 64):
        self.root = Path(root)
        summary_path = self.root / "summary.json"
        if not summary_path.is_file():
            raise DataError(f"{self.root}: not a dataset cache (no summary.json); build one with "
                            "`hybridplan data build --source DIR --out DIR`")
        self.summary = json.loads(summary_path.read_text())
        if self.summary.get("version") != CACHE_VERSION:
            raise DataError(f"{summary_path}: cache version {self.summary.get('version')}, expected {CACHE_VERSION}")
        self.config = DataConfig(**self.summary["config"])
        with open(self.root / "samples.csv", newline="") as fh:
            self.rows = [SampleRow(r["stem"], r["map_name"], int(r["ego_id"]), int(r["t0_step"]), r["split"])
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
        except (OSError, pickle.UnpicklingError, EOFError) as exc:
            raise DataError(f"{path}: cannot read cache record ({exc})") from None
        self._records[stem] = rec
        if len(self._records) > self._max_records:
            self._records.popitem(last=False)
        return rec

    def scene(self, row: SampleRow) -> Scene:
        return build_scene(self.record(row.stem), row.ego_id, row.t0_step, self.config)

    def previous(self, scene: Scene) -> Scene | None:
        return previous_scene(self.record(Path(scene.source).stem), scene, self.config)
