"""One tensor file per split, built once in parallel and reused: the model's features and sub-score targets."""

from __future__ import annotations

from multiprocessing import get_context
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
from tqdm import tqdm


def cached_tensors(path: Path, rows: Sequence, chunk: int, work: Callable[[list], dict[str, np.ndarray]],
                   init: Callable[..., None], init_args: tuple, workers: int, progress: bool = True,
                   desc: str = "") -> dict[str, torch.Tensor]:
    """`work` over `rows` in chunks (in `workers` spawned processes, each set up by `init(*init_args, True)`;
    in this process with `init(*init_args, False)` for one worker), concatenated into one file at `path`
    (written atomically); a readable file already there is returned instead."""
    if path.is_file():
        try:
            return torch.load(path, weights_only=True)
        except Exception:
            path.unlink()
    chunks = [list(rows[i:i + chunk]) for i in range(0, len(rows), chunk)]
    parts: list[dict[str, np.ndarray]] = []
    bar = tqdm(total=len(rows), desc=desc, unit="scene", disable=not progress, mininterval=5)
    if workers > 1:
        with get_context("spawn").Pool(workers, init, (*init_args, True)) as pool:
            for n, part in zip(map(len, chunks), pool.imap(work, chunks)):
                parts.append(part)
                bar.update(n)
    else:
        init(*init_args, False)
        for c in chunks:
            parts.append(work(c))
            bar.update(len(c))
    bar.close()
    data = {k: torch.from_numpy(np.concatenate([p[k] for p in parts])) for k in parts[0]}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(data, tmp)
    tmp.replace(path)
    return data
