"""Checkpoint files: a dict of plain tensors, numbers and strings read with `weights_only=True`.

Layout: format (str), format_version (int), kind ("anchdrive" | "ego_mlp"), config_json (str),
state_dict (str → tensor), static_anchors_xyh (tensor, AnchDrive only) and optional training
state (epoch, step, optimizer, rng) and metrics.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import torch

FORMAT = "hybridplan-checkpoint"
FORMAT_VERSIONS = {"anchdrive": 2, "ego_mlp": 1}
"""Format version per model kind; AnchDrive 2 holds residual-basis anchors (`model/basis.py`)."""


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable, of another kind or version, or does not fit the model."""


def save_checkpoint(path: str | Path, kind: str, config: dict, state_dict: dict[str, torch.Tensor],
                    **extra: Any) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {"format": FORMAT, "format_version": FORMAT_VERSIONS[kind], "kind": kind,
               "config_json": json.dumps(config, sort_keys=True),
               "state_dict": {k: v.detach().cpu() for k, v in state_dict.items()}, **extra}
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def load_checkpoint(path: str | Path, kind: str) -> dict:
    """Read and check a checkpoint; every failure is a `CheckpointError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path}: not a readable checkpoint ({first})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a hybridplan checkpoint")
    stored = data.get("kind")
    if stored in FORMAT_VERSIONS and stored != kind:
        raise CheckpointError(f"{path}: holds a {stored!r} model, expected {kind!r}")
    if data.get("format_version") != FORMAT_VERSIONS[kind]:
        raise CheckpointError(f"{path}: checkpoint format version {data.get('format_version')}, "
                              f"this code reads {FORMAT_VERSIONS[kind]} (retrain or use a matching release)")
    if stored != kind:
        raise CheckpointError(f"{path}: holds a {stored!r} model, expected {kind!r}")
    try:
        data["config"] = json.loads(data["config_json"])
    except (KeyError, TypeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: stored config is unreadable ({exc})") from None
    if not isinstance(data.get("state_dict"), dict):
        raise CheckpointError(f"{path}: no model weights")
    return data


def load_state(path: str | Path, module: torch.nn.Module, state_dict: dict) -> None:
    """Load weights, turning a key or shape mismatch into a `CheckpointError` naming the file."""
    try:
        module.load_state_dict(state_dict, strict=True)
    except RuntimeError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        raise CheckpointError(f"{path}: weights do not fit the model ({' '.join(lines[:3])[:400]})") from None


def export_run(run_dir: str | Path, out_checkpoint: str | Path) -> Path:
    """Copy a training run's best checkpoint (`best.pt`, else the last) without optimizer state to
    `out_checkpoint`, with its CSV logs beside it as `<stem>_train_log.csv` (and `<stem>_forecast_log.csv`,
`<stem>_own_mode_log.csv` after those stages); returns the written path."""
    run_dir, out_checkpoint = Path(run_dir), Path(out_checkpoint)
    source = run_dir / "best.pt" if (run_dir / "best.pt").is_file() else run_dir / "checkpoint.pt"
    ck = torch.load(source, map_location="cpu", weights_only=True)
    ck.pop("optimizer", None)
    out_checkpoint.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ck, out_checkpoint)
    logs = ["train_log"] + [log for log in ("forecast_log", "own_mode_log") if (run_dir / f"{log}.csv").is_file()]
    for log in logs:
        shutil.copyfile(run_dir / f"{log}.csv", out_checkpoint.with_name(f"{out_checkpoint.stem}_{log}.csv"))
    return out_checkpoint
