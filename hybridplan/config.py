"""One validated way to read configs: YAML file or dict → pydantic model, with key=value overrides.

Every schema in the project derives from `StrictModel`, so an unknown key or a bad value is an
error that names the file and the key path (`scoring.weights.ep: Input should be ...`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
DATA_ENV_VAR = "HYBRIDPLAN_DATA"

M = TypeVar("M", bound=BaseModel)


class ConfigError(ValueError):
    """A config file or dict is unreadable, has an unknown key or a bad value."""


class StrictModel(BaseModel):
    """Base of every config schema: unknown keys are rejected, values are validated on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False)


def default_data_dir() -> Path:
    """The CommonRoad folder: $HYBRIDPLAN_DATA, else ../shared/data/commonroad beside the project."""
    env = os.environ.get(DATA_ENV_VAR)
    if env:
        return Path(env)
    return CONFIG_DIR.parent.parent / "shared" / "data" / "commonroad"


def read_yaml(path: str | Path) -> dict:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML ({exc})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def parse_overrides(items: Sequence[str]) -> dict:
    """`["a.b=1", "c=[1,2]"]` → nested dict; values parsed as YAML scalars."""
    out: dict = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected key=value")
        key, raw = item.split("=", 1)
        node = out
        parts = key.strip().split(".")
        if not all(parts):
            raise ConfigError(f"override {item!r}: empty key segment")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = yaml.safe_load(raw)
    return out


def deep_merge(base: Mapping, update: Mapping) -> dict:
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def load_config(schema: type[M], source: str | Path | Mapping | None = None,
                overrides: Sequence[str] | Mapping | None = None) -> M:
    """Build `schema` from a YAML path, a dict or None (defaults), then apply overrides."""
    origin = "<dict>"
    if source is None:
        data: dict = {}
        origin = "<defaults>"
    elif isinstance(source, Mapping):
        data = dict(source)
    else:
        data = read_yaml(source)
        origin = str(source)
    if overrides:
        extra = parse_overrides(overrides) if not isinstance(overrides, Mapping) else dict(overrides)
        data = deep_merge(data, extra)
    try:
        return schema.model_validate(data)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            loc = ".".join(str(p) for p in err["loc"]) or "<root>"
            lines.append(f"{origin}: {loc}: {err['msg']}")
        raise ConfigError("\n".join(lines)) from None


def to_dict(model: BaseModel) -> dict[str, Any]:
    return model.model_dump(mode="json")
