"""Frozen scores: scenes, candidates and the scores the scorer gave them, kept to prove a refactor changes nothing.

`data/frozen_scores.pkl.gz` holds real and synthetic scenes (the scenes themselves, so a change of the
loader or of the synthetic builders does not move them), 35 candidates per scene (20 perturbed human
futures and the 15 rank-mode reference proposals, the planner's mix), a previous plan for every other
scene, and what `EPDMScorer` returned for them in rank and eval mode, cold (fresh context) and warm.
It was written once from `main` at f5f1196, before the scorer was made faster, by

    python tests/scoring/frozen_scores.py          # from the repository root

Regenerate it only for an intended change of the scores, and say so in the commit.
"""

from __future__ import annotations

import dataclasses
import gzip
import pickle
import sys
from pathlib import Path

import numpy as np

FIXTURE = Path(__file__).resolve().parent / "data" / "frozen_scores.pkl.gz"
METRICS = ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc", "ec", "epdms", "valid", "progress_m",
           "ep_normaliser_m")
REAL_FILES = ("CHN_Sha-4_1_T-1.xml", "CHN_Sha-13_1_T-1.xml", "DEU_Muc-7_1_T-1.xml", "DEU_Muc-9_1_T-1.xml",
              "DEU_Muc-15_1_T-1.xml", "USA_US101-19_1_T-1.xml", "USA_US101-22_1_T-1.xml", "USA_Lanker-2_9_T-1.xml")
PER_FILE = 2


def rebuild(obj):
    """A copy of a (nested) scene dataclass built through its constructor, so fields added since it was
    pickled take their defaults and every `__post_init__` check runs."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        values = {f.name: rebuild(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                  if f.init and f.name in obj.__dict__}
        return type(obj)(**values)
    if isinstance(obj, tuple):
        return tuple(rebuild(x) for x in obj)
    if isinstance(obj, frozenset):
        return frozenset(obj)
    return obj


def load() -> list[dict]:
    with gzip.open(FIXTURE, "rb") as f:
        cases = pickle.load(f)
    for case in cases:
        case["scene"] = rebuild(case["scene"])
    return cases


def table_values(table) -> dict[str, np.ndarray]:
    return {m: np.asarray(getattr(table, m)).copy() for m in METRICS}


def _scenes(rng) -> list:
    from hybridplan.config import default_data_dir
    from hybridplan.data import load_commonroad
    from hybridplan.data.synthetic import all_scenes, light_turning_red

    scenes = list(all_scenes()) + [light_turning_red()]
    for name in REAL_FILES:
        samples = load_commonroad(default_data_dir() / name)
        busiest = sorted(range(len(samples)), key=lambda i: -len(samples[i].agents))[:PER_FILE // 2]
        rest = [i for i in rng.permutation(len(samples)) if i not in busiest][:PER_FILE - len(busiest)]
        scenes += [samples[int(i)] for i in sorted(busiest + rest)]
    return scenes


def expected(scene, plans: np.ndarray, previous) -> dict:
    """Scores of today's scorer, rank (on the observation) and eval, cold and warm, and both modes'
    reference proposals."""
    from hybridplan.scoring import EPDMScorer

    out = {}
    for mode, view in (("rank", scene.observation()), ("eval", scene)):
        scorer = EPDMScorer(mode=mode)
        out[f"{mode}_cold"] = table_values(scorer.score(view, plans, previous=previous))
        out[f"{mode}_warm"] = table_values(scorer.score(view, plans, previous=previous))
        ctx = scorer.context(view)
        out[f"{mode}_proposals_xyh"] = ctx.proposals.poses_xyh.copy()
    return out


def make() -> None:
    from hybridplan.scoring import EPDMScorer
    from scoring_helpers import perturbed_plans

    rng = np.random.default_rng(20260101)
    rank = EPDMScorer(mode="rank")
    cases = []
    for i, scene in enumerate(_scenes(rng)):
        human = scene.require_truth().ego_future_xyh
        plans = np.concatenate([perturbed_plans(human, rng, 20), rank.context(scene.observation()).proposals.poses_xyh])
        previous = None
        if i % 2:
            previous = human.copy()
            previous[:, 0] += rng.uniform(-1.0, 1.0)
        cases.append({"scene": scene, "plans": plans, "previous": previous,
                      "expected": expected(scene, plans, previous)})
    FIXTURE.parent.mkdir(exist_ok=True)
    with gzip.open(FIXTURE, "wb") as f:
        pickle.dump(cases, f, protocol=pickle.HIGHEST_PROTOCOL)
    print(f"{FIXTURE}: {len(cases)} scenes, {FIXTURE.stat().st_size / 1e3:.0f} kB")


if __name__ == "__main__":
    sys.path[:0] = [str(Path(__file__).resolve().parents[2]), str(Path(__file__).resolve().parent)]
    make()
