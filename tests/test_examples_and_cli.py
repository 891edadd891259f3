"""The examples run as they are; the CLI prints clear errors without tracebacks."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _run(args, cwd=ROOT, timeout=600):
    """Run with this checkout's package first on the path (also for `examples/*.py`)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


@pytest.mark.parametrize("script, args", [
    ("examples/plan_one_scene.py", ["--index", "3"]),
    ("examples/tune_weights.py", ["--scenes", "3"]),
    ("examples/evaluate.py", ["--samples", "4"]),
    ("examples/replan.py", ["--steps", "3"]),
])
def test_examples_run(script, args, tmp_path, data_dir):
    extra = ["--out", str(tmp_path / "plan.png")] if "plan_one" in script else []
    proc = _run([script, *args, *extra])
    assert proc.returncode == 0, proc.stderr[-3000:]
    if extra:
        assert (tmp_path / "plan.png").stat().st_size > 10_000
    if "replan" in script:   # the first step has no previous plan, the next ones do
        lines = proc.stdout.strip().splitlines()
        assert len(lines) == 3 and "(no previous plan)" in lines[0]
        assert not any("(no previous plan)" in line for line in lines[1:])


def test_plot_scene_and_plan_commands(tmp_path, data_dir):
    scenario = str(data_dir / "USA_US101-22_1_T-1.xml")
    proc = _run(["-m", "hybridplan.cli", "plot-scene", "--scenario", scenario, "--index", "2",
                 "--out", str(tmp_path / "scene.png")])
    assert proc.returncode == 0, proc.stderr
    proc = _run(["-m", "hybridplan.cli", "plan", "--scenario", scenario, "--index", "2",
                 "--out", str(tmp_path / "plan.png")])
    assert proc.returncode == 0, proc.stderr
    assert "chosen #" in proc.stdout and "EPDMS" in proc.stdout and "PET" in proc.stdout
    assert (tmp_path / "scene.png").exists() and (tmp_path / "plan.png").exists()


def test_corrupt_file_gives_one_line_error(tmp_path, data_dir):
    bad = tmp_path / "corrupt.xml"
    bad.write_text((data_dir / "USA_US101-22_1_T-1.xml").read_text()[:3000])
    proc = _run(["-m", "hybridplan.cli", "plot-scene", "--scenario", str(bad)])
    assert proc.returncode == 2
    assert "corrupt.xml" in proc.stderr and "Traceback" not in proc.stderr


def test_bad_override_names_key(tmp_path, data_dir):
    proc = _run(["-m", "hybridplan.cli", "plan", "--scenario", str(data_dir / "USA_US101-22_1_T-1.xml"),
                 "--out", str(tmp_path / "p.png"), "ranking.bogus=1"])
    assert proc.returncode == 2
    assert "ranking.bogus" in proc.stderr and "Traceback" not in proc.stderr


def test_data_build_command(tmp_path, data_dir):
    src = tmp_path / "src"
    src.mkdir()
    (src / "a.xml").symlink_to(data_dir / "DEU_Muc-2_1_T-1.xml")
    (src / "broken.xml").write_text("<commonRoad>")
    proc = _run(["-m", "hybridplan.cli", "data", "build", "--source", str(src), "--out", str(tmp_path / "c"),
                 "--quiet"])
    assert proc.returncode == 0, proc.stderr
    assert "unreadable" in proc.stdout and "broken.xml" in proc.stdout


def test_train_command_reports_a_missing_config(tmp_path):
    proc = _run(["-m", "hybridplan.cli", "train", "--config", str(tmp_path / "missing.yaml"), "--data", str(tmp_path)])
    assert proc.returncode == 2
    assert "missing.yaml" in proc.stderr and "Traceback" not in proc.stderr


def _bad_files(tmp_path):
    (tmp_path / "solver.yaml").write_text("smoother:\n  w_reff: 1.0\n")
    (tmp_path / "planner.yaml").write_text("model: [\n")
    (tmp_path / "a_file").write_text("")


USER_ERRORS = [  # (arguments, what the one line must name); {x} is the scenario, {tmp} a scratch folder
    (["plan", "--scenario", "{x}", "--out", "{tmp}/p.png", "smoother.config={tmp}/solver.yaml"], "w_reff"),
    (["plan", "--scenario", "{x}", "--out", "{tmp}/p.png", "ranking.gates=[NC"], "ranking.gates=[NC"),
    (["plan", "--scenario", "{x}", "--out", "{tmp}/p.png", "ranking.gates=[XX]"], "ranking.gates"),
    (["plan", "--scenario", "{x}", "--config", "{tmp}/planner.yaml"], "planner.yaml: invalid YAML"),
    (["plan", "--scenario", "{x}", "--index", "-1"], "--index"),
    (["plan", "--scenario", "{x}", "--out", "{tmp}/a_file/p.png"], "--out"),
    (["plan", "--scenario", "{tmp}"], "is a folder"),
    (["plot-scene", "--scenario", "{tmp}/missing.xml"], "missing.xml"),
    (["eval", "--data", "{x}", "--split", "banana", "--out", "{tmp}/e"], "--split"),
    (["eval", "--data", "{x}", "--planners", "banana", "--out", "{tmp}/e"], "unknown planner 'banana'"),
    (["eval", "--data", "{x}", "--planners", "anchdrive:steps=0", "--out", "{tmp}/e"], "steps=0"),
    (["eval", "--data", "{x}", "--planners", "human:bogus=1", "--out", "{tmp}/e"], "bogus"),
    (["eval", "--data", "{x}", "--max-samples", "-1", "--out", "{tmp}/e"], "--max-samples"),
    (["eval", "--data", "{x}", "--workers", "0", "--out", "{tmp}/e"], "--workers"),
    (["eval", "--data", "{tmp}/nonexistent", "--out", "{tmp}/e"], "nonexistent: no such file or folder"),
    (["eval", "--data", "{x}", "--out", "{tmp}/a_file"], "is a file"),
    (["bench", "--scenes", "0"], "--scenes"),
    (["banana"], "banana"),
]


@pytest.mark.parametrize("args, names", USER_ERRORS, ids=[" ".join(a[:3]) + f" {n}" for a, n in USER_ERRORS])
def test_user_errors_are_one_line_with_status_2(args, names, tmp_path, data_dir, capsys):
    from hybridplan.cli import main

    _bad_files(tmp_path)
    argv = [a.format(x=data_dir / "USA_US101-10_1_T-1.xml", tmp=tmp_path) for a in args]
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "error" in err[0] and names in err[0] and "Traceback" not in err[0]
