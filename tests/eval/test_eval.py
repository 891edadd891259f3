"""The eval command on real files: worker count and back end do not change results; the human row."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hybridplan.eval.runner import METRICS, aggregate, evaluate, evenly_spread, markdown_table, open_data

FILES = ["DEU_Muc-7_1_T-1.xml", "USA_US101-10_1_T-1.xml", "CHN_Sha-12_1_T-1.xml"]
PLANNERS = "human,constant_velocity,pdm_closed,hybrid"


@pytest.fixture(scope="module")
def three_files(xml_folder):
    return xml_folder(FILES)


def _eval(src: Path, out: Path, *extra: str) -> dict:
    cmd = [sys.executable, "-m", "hybridplan.cli", "eval", "--data", str(src), "--planners", PLANNERS,
           "--out", str(out), "--max-samples", "9", *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "PYTHONHASHSEED": "0"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((out / "results.json").read_text())


def test_two_workers_match_one_worker_exactly(three_files, tmp_path):
    one = _eval(three_files, tmp_path / "w1", "--workers", "1")
    two = _eval(three_files, tmp_path / "w2", "--workers", "2")
    for name in PLANNERS.split(","):
        assert one["planners"][name]["metrics"] == two["planners"][name]["metrics"]
        assert one["planners"][name]["samples"] == 9
    def rows(path):
        with open(path, newline="") as fh:
            return [{k: v for k, v in r.items() if k != "latency_ms"} for r in csv.DictReader(fh)]

    assert rows(tmp_path / "w1" / "per_sample.csv") == rows(tmp_path / "w2" / "per_sample.csv")
    md = (tmp_path / "w1" / "results.md").read_text()
    assert "| NC | DAC | DDC | TLC | EP | TTC | LK | HC | EC | EPDMS |" in md


def test_ray_backend_matches_local(three_files, tmp_path):
    pytest.importorskip("ray")
    local = _eval(three_files, tmp_path / "local", "--workers", "1")
    ray_res = _eval(three_files, tmp_path / "ray", "--workers", "2", "--backend", "ray")
    for name in PLANNERS.split(","):
        assert local["planners"][name]["metrics"] == ray_res["planners"][name]["metrics"]


def test_human_row_is_the_scorer_on_recorded_futures(three_files, tmp_path):
    from hybridplan.config import CONFIG_DIR, load_config
    from hybridplan.scoring import EPDMScorer, ScoringConfig

    cache = open_data(three_files, tmp_path)
    rows = evenly_spread(cache.split("all"), 5)
    per_sample = evaluate(cache, rows, ["human"], progress=False)
    scorer = EPDMScorer(load_config(ScoringConfig, CONFIG_DIR / "scoring.yaml"), mode="eval")
    for row, res in zip(rows, per_sample):
        scene = cache.scene(row)
        prev = cache.previous(scene)
        previous = scene.from_frame_of(prev, prev.truth.ego_future_xyh)
        direct = scorer.score(scene, scene.truth.ego_future_xyh[None], previous=previous).row(0)
        for m in ("nc", "dac", "ddc", "ep", "ttc", "lk", "hc", "ec", "epdms"):
            assert res[m.upper()] == pytest.approx(direct[m])
    agg = aggregate(per_sample, ["human"])
    assert agg["planners"]["human"]["samples"] == 5


def test_tables_round_the_means_once():
    """A mean of 0.91746 is 91.7 in the table (rounding to 2 decimals first would give 91.75, then 91.8)."""
    rows = [{"planner": "p", "latency_ms": 1.0, "error": "", "fallbacks": "",
             **{m: 1.0 for m in METRICS}, "EPDMS": v} for v in (0.91746, 0.91746)]
    agg = aggregate(rows, ["p"])
    assert agg["planners"]["p"]["metrics"]["EPDMS"] == pytest.approx(91.746)
    assert "**91.7**" in markdown_table(agg)


def test_evenly_spread_is_deterministic():
    rows = list(range(100))
    assert evenly_spread(rows, 5) == [0, 25, 50, 74, 99]
    assert evenly_spread(rows, None) == rows
    assert np.all(np.diff(evenly_spread(rows, 10)) > 0)


def test_planner_list_keeps_several_options_per_planner():
    from hybridplan.eval.runner import split_planner_list

    assert split_planner_list("human, anchdrive:steps=1,t=0,selection=imitation ,pdm_closed,hybrid:model.seed=1") == [
        "human", "anchdrive:steps=1,t=0,selection=imitation", "pdm_closed", "hybrid:model.seed=1"]


def test_seed_summary_gives_mean_and_spread():
    from hybridplan.eval.runner import METRICS, SEED_MARK, seed_summary

    def res(v):
        return {"metrics": {m: v for m in METRICS}}

    results = {"planners": {"a0": res(80.0), "a1": res(82.0), "a2": res(84.0), "b0": res(70.0)}}
    labels = {"a0": f"+BEV{SEED_MARK}0", "a1": f"+BEV{SEED_MARK}1", "a2": f"+BEV{SEED_MARK}2", "b0": "none"}
    table = seed_summary(results, labels, "Dynamic heads")
    assert "| +BEV | 82.0 ± 2.0 |" in table and table.rstrip().endswith("| 3 |") and "none" not in table
