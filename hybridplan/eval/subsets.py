"""Which samples an evaluation runs on: split names (with `-hard` subsets) and scenario families.

Hard subset of a split (after NAVSIM's hard split): drop the samples where the constant-velocity
plan already scores well (EPDMS >= 0.8 in eval mode, human filter applied) and the samples the
recorded human cannot pass (human NC or DAC below 1). It is computed once with the eval-mode
scorer and cached in the dataset cache folder under `subsets/`, keyed by the scoring config, the
cache's sample list and data config, and the rule, so changing any of them recomputes it.
"""

from __future__ import annotations

import hashlib
import json
from typing import Callable, Mapping, Sequence

from hybridplan.data.cache import SPLITS, SampleRow, SceneCache

HARD_SUFFIX = "-hard"
SPLIT_NAMES = tuple(f"{s}{h}" for s in (*SPLITS, "all") for h in ("", HARD_SUFFIX))
EASY_EPDMS = 0.8
"""A sample whose constant-velocity plan scores at least this is not hard."""
HUMAN_MUST_PASS = ("NC", "DAC")
"""A sample where the human future scores below 1 on one of these is dropped (the data is suspect)."""
RULE_VERSION = 1
FAMILY_PREFIXES = (("USA_US101", "ngsim_highway"), ("USA_Lanker", "ngsim_urban"), ("USA_Peach", "ngsim_urban"),
                   ("CHN_Sha", "sumo"), ("DEU_Muc", "sumo"), ("CHN_SIND", "sind"))
FAMILIES = ("ngsim_highway", "ngsim_urban", "sumo", "sind", "other")


def family_of(row) -> str:
    """The scenario family of a sample row: the cache's `family` column where it has one, else
    `family_from_map_name(row.map_name)`."""
    return getattr(row, "family", "") or family_from_map_name(row.map_name)


def family_from_map_name(map_name: str) -> str:
    """USA_US101 → ngsim_highway; USA_Lanker, USA_Peach → ngsim_urban; CHN_Sha, DEU_Muc → sumo;
    CHN_SIND → sind; else other."""
    for prefix, name in FAMILY_PREFIXES:
        if map_name.startswith(prefix):
            return name
    return "other"


def parse_split(name: str) -> tuple[str, bool]:
    """`test-hard` → ("test", True); raises ValueError for a name not in `SPLIT_NAMES`."""
    if name not in SPLIT_NAMES:
        raise ValueError(f"unknown split {name!r}; expected one of {', '.join(SPLIT_NAMES)}")
    return (name[: -len(HARD_SUFFIX)], True) if name.endswith(HARD_SUFFIX) else (name, False)


def is_hard(human: Mapping[str, float], constant_velocity: Mapping[str, float]) -> bool:
    """The hard-subset rule on one sample's eval rows (metrics in [0, 1], upper-case names)."""
    return all(human[m] >= 1.0 for m in HUMAN_MUST_PASS) and constant_velocity["EPDMS"] < EASY_EPDMS


def select_hard(per_sample: Sequence[Mapping]) -> set[str]:
    """Sample ids that pass `is_hard`, from eval rows of the `human` and `constant_velocity` planners."""
    by_planner: dict[str, dict[str, Mapping]] = {"human": {}, "constant_velocity": {}}
    for r in per_sample:
        if r["planner"] in by_planner:
            by_planner[r["planner"]][r["sample"]] = r
    human, cv = by_planner["human"], by_planner["constant_velocity"]
    return {s for s in human if s in cv and is_hard(human[s], cv[s])}


def subset_key(cache: SceneCache, scoring: Mapping) -> str:
    """What the cached hard subset depends on: the scoring config, the sample list, the data config, the rule."""
    samples = hashlib.sha1((cache.root / "samples.csv").read_bytes()).hexdigest()
    payload = {"scoring": scoring, "samples": samples, "data": cache.summary.get("config"),
               "rule": [RULE_VERSION, EASY_EPDMS, list(HUMAN_MUST_PASS)]}
    return hashlib.sha1(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def hard_subset(cache: SceneCache, split: str, scoring: Mapping,
                score: Callable[[list[SampleRow]], list[dict]]) -> tuple[list[SampleRow], str]:
    """The hard rows of `split` and where they came from ("cached" / "computed" / "computed, not cached: …").

    `score(rows)` returns eval rows of the `human` and `constant_velocity` planners for `rows`
    (the runner's `evaluate`); it runs only when no cached subset matches the key.
    """
    rows = cache.split(split)
    path = cache.root / "subsets" / f"{split}{HARD_SUFFIX}-{subset_key(cache, scoring)}.json"
    if path.is_file():
        hard = set(json.loads(path.read_text())["samples"])
        how = "cached"
    else:
        hard = select_hard(score(rows))
        how = "computed"
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(".tmp")
            tmp.write_text(json.dumps({"split": split, "of": len(rows), "samples": sorted(hard)}))
            tmp.replace(path)
        except OSError as exc:
            how = f"computed, not cached: {exc.strerror}"
    return [r for r in rows if sample_id(r) in hard], how


def sample_id(row: SampleRow) -> str:
    return f"{row.stem}:{row.ego_id}:{row.t0_step}"
