"""One validated way to read configs: YAML file or dict → pydantic model, with key=value overrides.

Every schema in the project derives from `StrictModel`, so an unknown key, a bad value or a
non-finite number is an error that names the file and the key path (`scoring.weights.ep: Input
should be ...`).

Where the shipped files live: in a checkout, the repository's `configs/` and `checkpoints/`
folders; in an installed wheel, the same folders packaged as `hybridplan._configs` and
`hybridplan._checkpoints` (mapped onto the repository folders by `pyproject.toml`, so the
repository holds one copy) and found through `importlib.resources`.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path
from typing import Any, Mapping, Sequence, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

_CHECKOUT = Path(__file__).resolve().parent.parent
IN_CHECKOUT = (_CHECKOUT / "pyproject.toml").is_file() and (_CHECKOUT / "configs").is_dir()
"""True when this package runs from the repository (source tree or editable install), not from a wheel."""


def _shipped_dir(folder: str, package: str) -> Path:
    """The repository's `folder` in a checkout, else the installed resource package `package`."""
    if IN_CHECKOUT:
        return _CHECKOUT / folder
    return Path(importlib.resources.files(package))


CONFIG_DIR = _shipped_dir("configs", "hybridplan._configs")
CHECKPOINT_DIR = _shipped_dir("checkpoints", "hybridplan._checkpoints")
PROJECT_ROOT = _CHECKOUT if IN_CHECKOUT else None
"""The repository root; None in an installed package."""
DATA_ENV_VAR = "HYBRIDPLAN_DATA"
_SHIPPED = {"configs": CONFIG_DIR, "checkpoints": CHECKPOINT_DIR}

M = TypeVar("M", bound=BaseModel)


class ConfigError(ValueError):
    """A config file or dict is unreadable, has an unknown key or a bad value."""


class StrictModel(BaseModel):
    """Base of every config schema: unknown keys are rejected, values are validated on assignment."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True, frozen=False, allow_inf_nan=False)


def resolve_path(path: str | Path) -> Path:
    """A path named in a config: absolute as is; `configs/…` and `checkpoints/…` are the shipped files
    (repository folders or installed resources); anything else is relative to the project root in a
    checkout, to the working directory in an installed package."""
    p = Path(path)
    if p.is_absolute():
        return p
    if p.parts and p.parts[0] in _SHIPPED:
        return _SHIPPED[p.parts[0]].joinpath(*p.parts[1:])
    return (PROJECT_ROOT or Path.cwd()) / p


def default_data_dir() -> Path:
    """The CommonRoad folder: $HYBRIDPLAN_DATA, else ../shared/data/commonroad beside the project
    (beside the working directory in an installed package)."""
    env = os.environ.get(DATA_ENV_VAR)
    if env:
        return Path(env)
    return (PROJECT_ROOT or Path.cwd()).parent / "shared" / "data" / "commonroad"


def read_yaml(path: str | Path) -> dict:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML ({_one_line(exc)})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _override(item: str) -> tuple[list[str], Any]:
    """`"a.b=1"` → (["a", "b"], 1); the value parsed as YAML."""
    if "=" not in item:
        raise ConfigError(f"override {item!r}: expected key=value")
    key, raw = item.split("=", 1)
    parts = key.strip().split(".")
    if not all(parts):
        raise ConfigError(f"override {item!r}: empty key segment")
    try:
        return parts, yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise ConfigError(f"override {item!r}: value is not valid YAML ({_one_line(exc)})") from None


def apply_overrides(data: Mapping, items: Sequence[str]) -> dict:
    """`data` with each `key=value` set at its dotted path, in order. A mapping value replaces what is
    there (`learned.blend={}` clears the blend; `learned.blend.NC=0` changes one entry)."""
    out = dict(data)
    for item in items:
        parts, value = _override(item)
        node = out
        for part in parts[:-1]:
            child = node.get(part, {})
            if not isinstance(child, Mapping):
                raise ConfigError(f"override {item!r}: {part!r} was given a value earlier and has no keys")
            node[part] = dict(child)
            node = node[part]
        node[parts[-1]] = value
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
        data = (deep_merge(data, overrides) if isinstance(overrides, Mapping)
                else apply_overrides(data, overrides))
    try:
        return schema.model_validate(data)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            loc = ".".join(str(p) for p in err["loc"]) or "<root>"
            lines.append(f"{origin}: {loc}: {err['msg']}")
        raise ConfigError("; ".join(lines)) from None


def to_dict(model: BaseModel) -> dict[str, Any]:
    return model.model_dump(mode="json")
