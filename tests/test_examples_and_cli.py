"""The examples run as they are; the CLI prints clear errors without tracebacks."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _run(args, cwd=ROOT, timeout=600):
    return subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("script, args", [
    ("examples/plan_one_scene.py", ["--index", "3"]),
    ("examples/tune_weights.py", ["--scenes", "3"]),
    ("examples/evaluate.py", ["--samples", "4"]),
])
def test_examples_run(script, args, tmp_path, data_dir):
    extra = ["--out", str(tmp_path / "plan.png")] if "plan_one" in script else []
    proc = _run([script, *args, *extra])
    assert proc.returncode == 0, proc.stderr[-3000:]
    if extra:
        assert (tmp_path / "plan.png").stat().st_size > 10_000


def test_plot_scene_and_plan_commands(tmp_path, data_dir):
    scenario = str(data_dir / "USA_US101-22_1_T-1.xml")
    proc = _run(["-m", "hybridplan.cli", "plot-scene", "--scenario", scenario, "--index", "2",
                 "--out", str(tmp_path / "scene.png")])
    assert proc.returncode == 0, proc.stderr
    proc = _run(["-m", "hybridplan.cli", "plan", "--scenario", scenario, "--index", "2",
                 "--out", str(tmp_path / "plan.png")])
    assert proc.returncode == 0, proc.stderr
    assert "chosen #" in proc.stdout and "EPDMS" in proc.stdout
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
