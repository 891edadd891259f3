"""Issue #15 (eval keeps its work, workers end with their parent, hybrid without its model) and
issue #13 (hard subsets, per-family rows, a plain XML folder as one split)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from hybridplan.cli import main
from hybridplan.data.cache import SceneCache, build_cache
from hybridplan.eval.subsets import family_from_map_name, family_of, hard_subset, is_hard, parse_split, select_hard

ROOT = Path(__file__).resolve().parents[2]
MUC = ["DEU_Muc-7_1_T-1.xml", "DEU_Muc-11_1_T-1.xml", "DEU_Muc-17_1_T-1.xml"]
"""Three maps of one family: the map-level split puts one in test, one in val, one in train."""


@pytest.fixture(scope="module")
def muc_xml(xml_folder):
    return xml_folder(MUC)


@pytest.fixture(scope="module")
def muc_cache(tmp_path_factory, muc_xml):
    out = tmp_path_factory.mktemp("muc_cache")
    build_cache(muc_xml, out, workers=1, progress=False)
    return SceneCache(out)


def _eval(capsys, *args: str) -> tuple[int, str, str]:
    rc = main(["eval", *args])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# ---------------------------------------------------------------- issue #13: subsets and families
def _row(sample: str, planner: str, **metrics) -> dict:
    return {"sample": sample, "planner": planner, "NC": 1.0, "DAC": 1.0, "EPDMS": 1.0, **metrics}


def test_hard_rule_known_answers():
    rows = [_row("a", "human"), _row("a", "constant_velocity", EPDMS=0.5),            # hard
            _row("b", "human"), _row("b", "constant_velocity", EPDMS=0.85),           # CV already good
            _row("c", "human"), _row("c", "constant_velocity", EPDMS=0.8),            # at the bound: not hard
            _row("d", "human", NC=0.0), _row("d", "constant_velocity", EPDMS=0.1),    # human collides
            _row("e", "human", DAC=0.0), _row("e", "constant_velocity", EPDMS=0.0),   # human off road
            _row("f", "human", NC=0.5), _row("f", "constant_velocity", EPDMS=0.2),    # human hits an object
            _row("g", "constant_velocity", EPDMS=0.0), _row("g", "pdm_closed", EPDMS=0.0)]   # no human row
    assert select_hard(rows) == {"a"}
    assert is_hard({"NC": 1.0, "DAC": 1.0}, {"EPDMS": 0.79}) and not is_hard({"NC": 1.0, "DAC": 1.0}, {"EPDMS": 0.8})


@pytest.mark.parametrize("map_name, family", [
    ("USA_US101-22", "ngsim_highway"), ("USA_Lanker-1", "ngsim_urban"), ("USA_Peach-4", "ngsim_urban"),
    ("CHN_Sha-12", "sumo"), ("DEU_Muc-7", "sumo"), ("CHN_SIND-8021", "sind"), ("RUS_Bicycle-3", "other"),
    ("ZAM_Over-1", "other"),
])
def test_family_from_the_map_name(map_name, family):
    assert family_from_map_name(map_name) == family
    assert family_of(SimpleNamespace(map_name=map_name)) == family               # a cache without the column


def test_the_cache_family_column_wins():
    assert family_of(SimpleNamespace(map_name="USA_US101-22", family="sind")) == "sind"


def test_split_names():
    assert parse_split("test-hard") == ("test", True) and parse_split("val") == ("val", False)
    with pytest.raises(ValueError, match="unknown split 'banana'"):
        parse_split("banana")


def test_hard_subset_is_cached_under_a_key_of_the_scorer_config(muc_cache):
    calls = []

    def score(rows):  # hand-built eval rows: every odd sample is hard
        calls.append(len(rows))
        out = []
        for k, r in enumerate(rows):
            sample = f"{r.stem}:{r.ego_id}:{r.t0_step}"
            out += [_row(sample, "human"), _row(sample, "constant_velocity", EPDMS=0.3 if k % 2 else 0.9)]
        return out

    test_rows = muc_cache.split("test")
    hard, how = hard_subset(muc_cache, "test", {"weights": 1}, score)
    assert how == "computed" and calls == [len(test_rows)]
    assert hard == test_rows[1::2]
    again, how = hard_subset(muc_cache, "test", {"weights": 1}, score)
    assert how == "cached" and again == hard and calls == [len(test_rows)]
    _, how = hard_subset(muc_cache, "test", {"weights": 2}, score)       # another scorer config
    assert how == "computed" and len(calls) == 2


def test_hard_split_through_the_eval_command(muc_cache, tmp_path, capsys):
    """`--split test-hard` scores the test split once, caches the subset, and every sample it keeps
    passes the rule: the human passes NC and DAC, constant velocity scores below 0.8."""
    args = ["--data", str(muc_cache.root), "--split", "test-hard", "--planners", "human,constant_velocity"]
    rc, out, err = _eval(capsys, *args, "--out", str(tmp_path / "a"))
    assert rc == 0, err
    assert "(computed)" in out
    rows = _rows(tmp_path / "a" / "per_sample.csv")
    human = {r["sample"]: r for r in rows if r["planner"] == "human"}
    cv = {r["sample"]: r for r in rows if r["planner"] == "constant_velocity"}
    assert human and human.keys() == cv.keys()
    assert len(human) < len(muc_cache.split("test"))
    assert all(float(human[s]["NC"]) == 1.0 and float(human[s]["DAC"]) == 1.0 for s in human)
    assert all(float(cv[s]["EPDMS"]) < 0.8 for s in cv)
    assert list((muc_cache.root / "subsets").glob("test-hard-*.json"))
    rc, out, err = _eval(capsys, *args, "--max-samples", "2", "--out", str(tmp_path / "b"))
    assert rc == 0 and "(cached)" in out, err


def test_plain_xml_folder_is_one_split_with_family_rows(muc_xml, tmp_path, capsys):
    out_dir = tmp_path / "out"
    rc, out, err = _eval(capsys, "--data", str(muc_xml), "--planners", "constant_velocity", "--max-samples", "6",
                         "--by-family", "--out", str(out_dir))
    assert rc == 0, err
    assert "evaluating 6 samples of split 'all'" in out
    results = json.loads((out_dir / "results.json").read_text())
    assert results["run"]["split"] == "all" and results["planners"]["constant_velocity"]["samples"] == 6
    maps = {r["map"] for r in _rows(out_dir / "per_sample.csv")}
    assert len(maps) == 3                                   # not only the map the split puts in test
    assert set(results["families"]) == {"sumo"}
    assert results["families"]["sumo"]["constant_velocity"]["samples"] == 6
    md = (out_dir / "results.md").read_text()
    assert "| family | Method |" in md and "| sumo | constant_velocity |" in md
    assert json.loads((out_dir / "run.json").read_text())["status"] == "complete"


def test_results_count_the_fallbacks_of_each_planner():
    from hybridplan.eval.runner import aggregate

    from hybridplan.planner import METRICS

    rows = [{"sample": str(k), "planner": "hybrid", **dict.fromkeys(METRICS, 1.0), "latency_ms": 1.0, "error": "",
             "fallbacks": tags} for k, tags in enumerate(["", "model_failed;smoother_failed", "model_failed"])]
    got = aggregate(rows, ["hybrid"])["planners"]["hybrid"]
    assert got["fallbacks"] == {"model_failed": 2, "smoother_failed": 1} and got["samples"] == 3


def test_a_sample_whose_previous_window_does_not_build_is_scored_without_it(muc_cache, tmp_path, capsys,
                                                                             monkeypatch):
    """The sample 0.5 s earlier can fail to build where the sample itself builds (on SinD's train split the
    ego's path 0.5 s earlier lies on no lanelet once): the evaluation goes on, scores that sample without a
    previous plan (EC left out, as for a sample with no earlier window), and says so per sample and in all."""
    from hybridplan.data.record import DataError

    real = SceneCache.previous
    bad = muc_cache.split("test")[0]
    bad_id = f"{bad.stem}:{bad.ego_id}:{bad.t0_step}"

    def previous(self, scene):
        if scene.scene_id == bad_id:
            raise DataError(f"{bad.stem}: ego {bad.ego_id} at step {bad.t0_step - 5}: the ego future lies on no lanelet")
        return real(self, scene)

    monkeypatch.setattr(SceneCache, "previous", previous)
    rc, out, err = _eval(capsys, "--data", str(muc_cache.root), "--split", "test", "--max-samples", "3",
                         "--planners", "constant_velocity", "--out", str(tmp_path / "o"))
    assert rc == 0, err
    rows = {r["sample"]: r for r in _rows(tmp_path / "o" / "per_sample.csv")}
    assert len(rows) == 3
    hit = rows[bad_id]
    assert hit["has_previous"] == "False" and "lies on no lanelet" in hit["previous_error"] and not hit["error"]
    assert all(r["previous_error"] == "" for r in rows.values() if r is not hit)
    assert json.loads((tmp_path / "o" / "results.json").read_text())["run"]["previous_unbuildable"] == 1
    assert "1 samples scored without a previous plan" in out and "lies on no lanelet" in out


# ---------------------------------------------------------------- issue #15: output folder, model, signals
@pytest.mark.parametrize("make_out", [lambda tmp: tmp / "a_file", lambda tmp: tmp / "a_file" / "below"])
def test_bad_output_folder_fails_before_any_work(make_out, muc_xml, tmp_path, capsys):
    (tmp_path / "a_file").write_text("not a folder")
    t = time.perf_counter()
    rc, out, err = _eval(capsys, "--data", str(muc_xml), "--planners", "constant_velocity",
                         "--out", str(make_out(tmp_path)))
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--out" in err and "a_file" in err
    assert time.perf_counter() - t < 5.0 and "evaluating" not in out      # nothing was loaded or scored


@pytest.mark.parametrize("checkpoint", ["missing.pt", "corrupt.pt"])
def test_hybrid_without_its_model_is_refused(checkpoint, muc_cache, tmp_path, capsys):
    (tmp_path / "corrupt.pt").write_bytes(b"not a checkpoint")
    rc, out, err = _eval(capsys, "--data", str(muc_cache.root), "--max-samples", "2", "--out", str(tmp_path / "o"),
                         "--planners", f"hybrid:model.checkpoint={tmp_path / checkpoint}")
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert checkpoint in err and "rule-based pipeline alone" in err and not (tmp_path / "o" / "results.json").exists()


def _children(pid: int) -> set[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return {int(p) for p in path.read_text().split()} if path.exists() else set()


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def _wait(predicate, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.1)
    return predicate()


def _start_eval(cache: SceneCache, out: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "hybridplan", "eval", "--data", str(cache.root), "--split", "all", "--workers", "2",
           "--planners", "constant_velocity,pdm_closed", "--out", str(out)]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _running_with_workers(proc: subprocess.Popen, out: Path) -> set[int]:
    """Wait until the run has written its first samples; its worker processes then."""
    def started():
        marker = out / "run.json"
        return marker.exists() and json.loads(marker.read_text()).get("samples_done", 0) > 0
    assert _wait(started, 120), proc.stderr.read() if proc.poll() is not None else "no samples after 120 s"
    workers = _children(proc.pid)
    assert len(workers) >= 2
    return workers


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads worker pids from /proc")
def test_sigterm_stops_the_workers_and_marks_the_run(muc_cache, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.json").write_text('{"planners": {"stale": {}}}')         # an earlier run's result
    proc = _start_eval(muc_cache, out)
    workers = _running_with_workers(proc, out)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=15) == 128 + signal.SIGTERM
    assert _wait(lambda: not any(_alive(p) for p in workers), 5.0)
    marker = json.loads((out / "run.json").read_text())
    assert marker["status"] == "interrupted" and "SIGTERM" in marker["reason"]
    assert not (out / "results.json").exists()
    rows = _rows(out / "per_sample.csv")
    assert len(rows) == 2 * marker["samples_done"] > 0                      # two planners per sample
    assert "interrupted by SIGTERM" in proc.stderr.read()


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads worker pids from /proc")
def test_workers_end_when_their_parent_is_killed(muc_cache, tmp_path):
    proc = _start_eval(muc_cache, tmp_path / "out")
    workers = _running_with_workers(proc, tmp_path / "out")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert _wait(lambda: not any(_alive(p) for p in workers), 5.0)
