"""Every YAML under `configs/` is read through its schema. The stage configs equal their schema's
defaults and spell out every key, so each file shows exactly what the code does without it."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

from hybridplan.config import load_config, read_yaml

CONFIGS = Path(__file__).resolve().parents[1] / "configs"

STAGE_CONFIGS = {
    "data.yaml": "hybridplan.data.config:DataConfig",
    "scoring.yaml": "hybridplan.scoring.config:ScoringConfig",
    "solver.yaml": "solvers.config:SolverConfig",
    "planner.yaml": "hybridplan.planner:PlannerConfig",
}
EXPERIMENT_CONFIGS = {
    "model/anchdrive.yaml": "hybridplan.model.config:ModelConfig",
    "model/static_anchors.yaml": "hybridplan.model.config:ModelConfig",
    "model/tiny.yaml": "hybridplan.model.config:ModelConfig",
    "model/ego_mlp.yaml": "hybridplan.model.ego_mlp:EgoMLPConfig",
}
"""Experiment configs differ from their schema's defaults on purpose (`tiny` is the test-sized model,
`static_anchors` has no dynamic heads, `anchdrive` and `ego_mlp` set their own training runs), so they
are only validated, not compared with the defaults."""


def _schema(name: str):
    module, attr = (STAGE_CONFIGS | EXPERIMENT_CONFIGS)[name].split(":")
    return getattr(importlib.import_module(module), attr)


def _load(name: str):
    """The file through the loader the code uses for it (the solvers read theirs without hybridplan)."""
    schema = _schema(name)
    if name == "solver.yaml":
        return schema.from_yaml(CONFIGS / name)
    return load_config(schema, CONFIGS / name)


def _key_paths(data: dict, prefix: str = "") -> set[str]:
    paths = set()
    for key, value in data.items():
        paths.add(prefix + str(key))
        if isinstance(value, dict):
            paths |= _key_paths(value, f"{prefix}{key}.")
    return paths


def test_every_yaml_has_a_schema_here():
    found = {p.relative_to(CONFIGS).as_posix() for p in CONFIGS.rglob("*.yaml")}
    assert found == set(STAGE_CONFIGS) | set(EXPERIMENT_CONFIGS)


@pytest.mark.parametrize("name", sorted(STAGE_CONFIGS))
def test_stage_config_equals_its_schema_defaults(name):
    assert _load(name) == _schema(name)()


@pytest.mark.parametrize("name", sorted(STAGE_CONFIGS))
def test_stage_config_spells_out_every_key(name):
    defaults = _schema(name)().model_dump(mode="json")
    assert _key_paths(read_yaml(CONFIGS / name)) == _key_paths(defaults)


@pytest.mark.parametrize("name", sorted(EXPERIMENT_CONFIGS))
def test_experiment_config_validates(name):
    assert isinstance(_load(name), _schema(name))


def test_a_changed_value_or_a_missing_key_is_noticed(tmp_path):
    """What the two stage checks catch: a value that differs from the default, a key left out."""
    from hybridplan.data.config import DataConfig

    shipped = (CONFIGS / "data.yaml").read_text()
    changed = tmp_path / "changed.yaml"
    changed.write_text(shipped.replace("stride_s: 1.0", "stride_s: 2.0"))
    assert load_config(DataConfig, changed) != DataConfig()
    missing = tmp_path / "missing.yaml"
    missing.write_text("\n".join(line for line in shipped.splitlines() if not line.startswith("stride_s:")))
    assert load_config(DataConfig, missing) == DataConfig()
    assert _key_paths(read_yaml(missing)) != _key_paths(DataConfig().model_dump(mode="json"))


def test_overrides_set_dotted_paths_and_a_mapping_replaces():
    from hybridplan.config import ConfigError
    from hybridplan.planner import PlannerConfig

    base = {"learned": {"blend": {"NC": 0.5, "TTC": 0.5}}}
    assert load_config(PlannerConfig, base, ["learned.blend={}"]).learned.blend == {}
    assert load_config(PlannerConfig, base, ["learned.blend={EP: 0.3}"]).learned.blend == {"EP": 0.3}
    assert load_config(PlannerConfig, base, ["learned.blend.EP=0.3"]).learned.blend == {"NC": 0.5, "TTC": 0.5,
                                                                                        "EP": 0.3}
    assert base == {"learned": {"blend": {"NC": 0.5, "TTC": 0.5}}}, "the source is not modified"
    with pytest.raises(ConfigError, match="'model' was given a value earlier"):
        load_config(PlannerConfig, None, ["model=1", "model.enabled=false"])
