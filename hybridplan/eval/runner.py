"""Evaluation: plan every sample (and the sample 0.5 s earlier, for EC), score in eval mode
against the recorded futures, apply the human filter, aggregate the paper's Table 1 columns.

Samples are independent work items (planner state is reset before each), so the result is the
same for any worker count and for the local and Ray back ends.
"""

from __future__ import annotations

import csv
import json
import tempfile
import time
from argparse import Namespace
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from tqdm import tqdm

from hybridplan.config import CONFIG_DIR, load_config
from hybridplan.data.cache import SampleRow, SceneCache, build_cache
from hybridplan.scene import Scene
from hybridplan.scoring import apply_human_filter

METRICS = ("NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC", "EC", "EPDMS")
FILTERED = ("NC", "DAC", "DDC", "TLC", "EP", "TTC", "LK", "HC")
CHUNK = 8


@dataclass(frozen=True)
class EvalJob:
    cache_root: str
    planners: tuple[str, ...]
    planner_config: str | None
    scoring_config: str


def open_data(data: str | Path, workdir: Path) -> SceneCache:
    """A cache folder as is, or a folder/file of CommonRoad XML converted into a cache under `workdir`."""
    path = Path(data)
    if (path / "summary.json").is_file():
        return SceneCache(path)
    build_cache(path, workdir / "cache", progress=False)
    return SceneCache(workdir / "cache")


def evenly_spread(rows: Sequence[SampleRow], max_samples: int | None) -> list[SampleRow]:
    if max_samples is None or max_samples >= len(rows):
        return list(rows)
    idx = np.unique(np.linspace(0, len(rows) - 1, max_samples).round().astype(int))
    return [rows[i] for i in idx]


def to_current_frame(prev: Scene, scene: Scene, traj_xyh: np.ndarray) -> np.ndarray:
    """A plan made in `prev`'s ego frame, expressed in `scene`'s ego frame."""
    xy = scene.frame.to_ego(prev.frame.to_source(traj_xyh[:, :2]))
    heading = scene.frame.heading_to_ego(prev.frame.heading_to_source(traj_xyh[:, 2]))
    return np.column_stack([xy, heading])


class _Worker:
    """Holds the planners, scorer and cache of one process."""

    def __init__(self, job: EvalJob):
        from hybridplan.eval.planners import make_planner
        from hybridplan.scoring import EPDMScorer, ScoringConfig

        self.cache = SceneCache(job.cache_root)
        self.scorer = EPDMScorer(load_config(ScoringConfig, job.scoring_config), mode="eval")
        self.planners = [make_planner(spec, job.planner_config) for spec in job.planners]

    def _score(self, scene: Scene, traj: np.ndarray, previous: np.ndarray | None):
        return self.scorer.score(scene, np.asarray(traj, dtype=np.float64)[None], previous=previous)

    def run(self, row: SampleRow) -> list[dict]:
        scene = self.cache.scene(row)
        prev = self.cache.previous(scene)
        truth = scene.require_truth()
        human_prev = None if prev is None else to_current_frame(prev, scene, prev.require_truth().ego_future_xyh)
        human = self._score(scene, truth.ego_future_xyh, human_prev)
        out = []
        for planner in self.planners:
            planner.reset()
            view = scene if planner.reads_truth else scene.observation()
            previous, error = None, ""
            if prev is not None:  # the plan made 0.5 s earlier, for EC (and as input to planners that use it)
                try:
                    prev_view = prev if planner.reads_truth else prev.observation()
                    previous = to_current_frame(prev, scene, np.asarray(planner.plan(prev_view), dtype=np.float64))
                except Exception as exc:
                    error = f"previous plan: {type(exc).__name__}: {exc}"
            t = time.perf_counter()
            try:
                args = (view, previous) if planner.uses_previous else (view,)
                traj = np.asarray(planner.plan(*args), dtype=np.float64)
            except Exception as exc:  # a planner that raises scores 0 and is reported, not fatal
                traj, error = np.full((8, 3), np.nan), f"{type(exc).__name__}: {exc}"
            latency_ms = (time.perf_counter() - t) * 1e3
            table = self._score(scene, traj, previous)
            # the human row is the recorded future scored as is; every other row gets the human filter
            if not planner.reads_truth:
                table = apply_human_filter(table, human, self.scorer.config.weights)
            sub = {m.upper(): v for m, v in table.row(0).items()}
            out.append({"sample": f"{row.stem}:{row.ego_id}:{row.t0_step}", "map": row.map_name,
                        "planner": planner.name, **{m: sub[m] for m in METRICS}, "latency_ms": latency_ms,
                        "has_previous": prev is not None, "error": error})
        return out


_WORKER: _Worker | None = None


def _init_worker(job: EvalJob) -> None:
    global _WORKER
    import torch

    torch.set_num_threads(1)
    _WORKER = _Worker(job)


def _run_chunk(rows: list[SampleRow]) -> list[dict]:
    assert _WORKER is not None
    return [r for row in rows for r in _WORKER.run(row)]


def _run_chunk_ray(job: EvalJob, rows: list[SampleRow]) -> list[dict]:
    if _WORKER is None:
        _init_worker(job)
    return _run_chunk(rows)


def evaluate(cache: SceneCache, rows: Sequence[SampleRow], planners: Sequence[str], *, workers: int = 1,
             backend: str = "local", planner_config: str | None = None,
             scoring_config: str | None = None, progress: bool = True) -> list[dict]:
    """Per-sample, per-planner filtered metrics, in sample order."""
    job = EvalJob(str(cache.root), tuple(planners), planner_config, scoring_config or str(CONFIG_DIR / "scoring.yaml"))
    chunks = [list(rows[i:i + CHUNK]) for i in range(0, len(rows), CHUNK)]
    bar = tqdm(total=len(rows), disable=not progress, desc="eval", unit="sample")
    results: list[list[dict]] = []
    if backend == "ray":
        import ray

        started = not ray.is_initialized()
        if started:
            ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False,
                     configure_logging=False)
        try:
            remote = ray.remote(_run_chunk_ray)
            refs = [remote.remote(job, chunk) for chunk in chunks]
            for ref, chunk in zip(refs, chunks):
                results.append(ray.get(ref))
                bar.update(len(chunk))
        finally:
            if started:
                ray.shutdown()
    elif workers > 1:
        with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(job,)) as pool:
            for chunk, res in zip(chunks, pool.map(_run_chunk, chunks)):
                results.append(res)
                bar.update(len(chunk))
    else:
        _init_worker(job)
        for chunk in chunks:
            results.append(_run_chunk(chunk))
            bar.update(len(chunk))
    bar.close()
    return [r for chunk in results for r in chunk]


def aggregate(rows: list[dict], planners: Sequence[str]) -> dict:
    """`{"planners": {NAME: {"metrics": {...percent}, "samples": N, "latency_ms": median}}}`."""
    out = {}
    for name in planners:
        mine = [r for r in rows if r["planner"] == name]
        metrics = {m: round(100.0 * float(np.mean([r[m] for r in mine])), 2) for m in METRICS} if mine else {}
        out[name] = {"metrics": metrics, "samples": len(mine),
                     "latency_ms": round(float(np.median([r["latency_ms"] for r in mine])), 2) if mine else None,
                     "latency_ms_p95": round(float(np.percentile([r["latency_ms"] for r in mine], 95)), 2)
                     if mine else None,
                     "errors": sum(bool(r["error"]) for r in mine)}
    return {"planners": out}


def markdown_table(results: dict, title: str = "Method", labels: dict[str, str] | None = None) -> str:
    labels = labels or {}
    head = f"| {title} | " + " | ".join(METRICS) + " | samples | latency ms |"
    lines = [head, "|" + "---|" * (len(METRICS) + 3)]
    for name, res in results["planners"].items():
        m = res["metrics"]
        cells = " | ".join("-" if k not in m else f"{m[k]:.1f}" if k != "EPDMS" else f"**{m[k]:.1f}**"
                           for k in METRICS)
        lines.append(f"| {labels.get(name, name)} | {cells} | {res['samples']} | {res['latency_ms']} |")
    return "\n".join(lines)


def write_outputs(out: Path, rows: list[dict], results: dict, title: str, labels=None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "results.md").write_text(markdown_table(results, title, labels) + "\n")
    with open(out / "per_sample.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0].keys()) if rows else ["sample"])
        writer.writeheader()
        writer.writerows(rows)


HEAD_ABLATION = (("none", "checkpoints/static_anchors.pt"), ("+BEV", "checkpoints/ablation/heads_bev.pt"),
                 ("+objects", "checkpoints/ablation/heads_bev_objects.pt"),
                 ("+map", "checkpoints/ablation/heads_bev_objects_map.pt"), ("+command", "checkpoints/anchdrive.pt"))


def planners_for(args: Namespace) -> tuple[list[str], dict[str, str], str]:
    """Planner specs, display labels and the table's first column title for the chosen table."""
    if args.ablation == "heads":
        specs = [f"anchdrive:checkpoint={ckpt}" for _, ckpt in HEAD_ABLATION]
        return specs, {s: label for s, (label, _) in zip(specs, HEAD_ABLATION)}, "Dynamic heads"
    if args.ablation == "steps":
        specs = [f"anchdrive:steps={k}" for k in range(1, 6)]
        return specs, {s: s.split("=")[1] for s in specs}, "Steps"
    return [p.strip() for p in args.planners.split(",") if p.strip()], {}, "Method"


def run_from_args(args: Namespace) -> int:
    specs, labels, title = planners_for(args)
    out = Path(args.out)
    with tempfile.TemporaryDirectory() as tmp:
        cache = open_data(args.data, Path(tmp))
        is_xml = not (Path(args.data) / "summary.json").is_file()
        split = "all" if is_xml and args.split == "test" and not cache.split("test") else args.split
        rows = evenly_spread(cache.split(split), args.max_samples)
        if not rows:
            print(f"no samples in split {split!r} of {args.data}")
            return 2
        t = time.perf_counter()
        per_sample = evaluate(cache, rows, specs, workers=args.workers, backend=args.backend,
                              planner_config=args.config)
        wall = time.perf_counter() - t
        results = aggregate(per_sample, specs)
        results["run"] = {"data": str(args.data), "split": split, "samples": len(rows), "workers": args.workers,
                          "backend": args.backend, "wall_s": round(wall, 1)}
        write_outputs(out, per_sample, results, title, labels)
        print(markdown_table(results, title, labels))
        print(f"{len(rows)} samples × {len(specs)} planners in {wall:.1f} s; wrote {out}/results.json, results.md, "
              "per_sample.csv")
        if args.figures:
            from hybridplan.eval.figures import save_eval_figures

            paths = save_eval_figures(cache, per_sample, args.figures, out / "figures", args.config)
            print(f"wrote {len(paths)} figures to {out / 'figures'}")
    return 0
