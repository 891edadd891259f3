"""Writes `VAL_METRICS.md` beside the shipped checkpoints from the metrics stored in them."""

from __future__ import annotations

from pathlib import Path

import torch

ROWS = (("anchdrive", "AnchDrive (16 static + 4 dynamic anchors)"),
        ("static_anchors", "Static anchors only (DiffusionDrive-like, 16 anchors)"),
        ("ablation/heads_bev", "+BEV head (Table 2)"), ("ablation/heads_bev_objects", "+BEV, objects heads (Table 2)"),
        ("ablation/heads_bev_objects_map", "+BEV, objects, map heads (Table 2)"),
        ("ablation/heads_all", "+BEV, objects, map, command heads (Table 2)"),
        ("ego_mlp", "Ego-status MLP (ego history + command)"))


def _fmt(m: dict, key: str) -> str:
    v = m.get(key)
    return "–" if v is None else (f"{100 * v:.1f} %" if key in ("collision_rate", "top_is_oracle") else f"{v:.3f}")


def write_val_report(checkpoint_dir: str | Path) -> Path:
    """Table of val ADE, FDE, min FDE and collision rate for every checkpoint present, with the
    constant-velocity extrapolation on the same samples."""
    d = Path(checkpoint_dir)
    lines = ["# Validation metrics of the shipped checkpoints", "",
             "Measured on the val split of the shared data (maps unseen in training) by the training run",
             "that produced each checkpoint (its best epoch); the top mode as the model chooses it for ADE /",
             "FDE (4 s) / collisions / jerk proxy, min over all modes for min FDE; top = oracle: how often the",
             "top mode is the mode closest to the human future. Collision: the ego box at one of the 8 pose",
             "times overlaps a recorded agent box. Constant velocity: the t0 speed held along the t0 heading.", "",
             "| model | val samples | ADE m | FDE m | min FDE m | collision | top = oracle | jerk m/s³ |",
             "|---|---|---|---|---|---|---|---|"]
    cv = None
    for name, label in ROWS:
        path = d / f"{name}.pt"
        if not path.is_file():
            continue
        ck = torch.load(path, map_location="cpu", weights_only=True)
        m = ck.get("val_metrics") or {}
        cv = ck.get("cv_val_metrics") or cv
        lines.append(f"| {label} | {ck.get('val_samples', '–')} | {_fmt(m, 'ade_m')} | {_fmt(m, 'fde_m')} | "
                     f"{_fmt(m, 'min_fde_m')} | {_fmt(m, 'collision_rate')} | {_fmt(m, 'top_is_oracle')} | "
                     f"{_fmt(m, 'jerk_proxy_top')} |")
    if cv:
        lines.append(f"| Constant velocity | same | {_fmt(cv, 'ade_m')} | {_fmt(cv, 'fde_m')} | "
                     f"{_fmt(cv, 'min_fde_m')} | {_fmt(cv, 'collision_rate')} | – | – |")
    out = d / "VAL_METRICS.md"
    out.write_text("\n".join(lines) + "\n")
    return out
