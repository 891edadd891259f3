"""Evaluation: plan every sample (and the sample 0.5 s earlier, for EC), score in eval mode
against the recorded futures, apply the human filter, aggregate the paper's Table 1 columns.

Samples are independent work items (planner state is reset before each), so the result is the
same for any worker count and for the local and Ray back ends. Every planner is built in the
calling process first, so a bad planner name or checkpoint fails before any sample is scored.
Worker processes end with the evaluation: on an interrupt or error they are terminated, and
each one exits by itself when its parent process is gone.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import tempfile
import threading
import time
from argparse import Namespace
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from tqdm import tqdm

from hybridplan.config import CONFIG_DIR, load_config, to_dict
from hybridplan.data.cache import SampleRow, SceneCache, build_cache
from hybridplan.data.record import DataError
from hybridplan.eval.output import EvalError, RunFolder
from hybridplan.eval.subsets import FAMILIES, family_of, hard_subset, parse_split, sample_id
from hybridplan.planner import METRICS
from hybridplan.scene import Scene
from hybridplan.scoring import apply_human_filter

CHUNK = 8
ROW_FIELDS = ("sample", "map", "family", "planner", *METRICS, "latency_ms", "has_previous", "previous_error",
              "fallbacks", "error")
"""Columns of `per_sample.csv`, one row per sample and planner. `previous_error`: why the sample 0.5 s
earlier does not build where the ego is recorded for it (the sample is then scored without a previous
plan: EC left out), else empty."""
PARENT_POLL_S = 0.5


@dataclass(frozen=True)
class EvalJob:
    cache_root: str
    planners: tuple[str, ...]
    planner_config: str | None
    scoring_config: str


class Interrupted(KeyboardInterrupt):
    """The evaluation was stopped by a signal (SIGTERM); `signum` says which."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _existing(data: str | Path) -> Path:
    path = Path(data)
    if not path.exists():
        raise EvalError(f"--data {path}: no such file or folder")
    return path


def open_data(data: str | Path, workdir: Path) -> SceneCache:
    """A cache folder as is, or a folder/file of CommonRoad XML converted into a cache under `workdir`."""
    path = _existing(data)
    if (path / "summary.json").is_file():
        return SceneCache(path)
    build_cache(path, workdir / "cache", progress=False)
    return SceneCache(workdir / "cache")


def evenly_spread(rows: Sequence[SampleRow], max_samples: int | None) -> list[SampleRow]:
    if max_samples is None or max_samples >= len(rows):
        return list(rows)
    idx = np.unique(np.linspace(0, len(rows) - 1, max_samples).round().astype(int))
    return [rows[i] for i in idx]


class _Worker:
    """Holds the planners, scorer and cache of one process."""

    def __init__(self, job: EvalJob):
        from hybridplan.eval.planners import make_planner
        from hybridplan.scoring import EPDMScorer, ScoringConfig

        self.job = job
        self.cache = SceneCache(job.cache_root)
        self.scorer = EPDMScorer(load_config(ScoringConfig, job.scoring_config), mode="eval")
        self.planners = [make_planner(spec, job.planner_config) for spec in job.planners]

    def _score(self, scene: Scene, traj: np.ndarray, previous: np.ndarray | None):
        return self.scorer.score(scene, np.asarray(traj, dtype=np.float64)[None], previous=previous)

    def run(self, row: SampleRow) -> list[dict]:
        scene = self.cache.scene(row)
        try:
            prev, prev_error = self.cache.previous(scene), ""
        except DataError as exc:  # e.g. the ego's path from 0.5 s earlier lies on no lanelet: this sample counts
            prev, prev_error = None, str(exc)
        truth = scene.require_truth()
        human_prev = None if prev is None else scene.from_frame_of(prev, prev.require_truth().ego_future_xyh)
        human = self._score(scene, truth.ego_future_xyh, human_prev)
        out = []
        for planner in self.planners:
            planner.reset()
            view = scene if planner.reads_truth else scene.observation()
            previous, error = None, ""
            if prev is not None:  # the plan made 0.5 s earlier, for EC (and as input to planners that use it)
                try:
                    prev_view = prev if planner.reads_truth else prev.observation()
                    previous = scene.from_frame_of(prev, planner.plan(prev_view))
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
            out.append({"sample": sample_id(row), "map": row.map_name, "family": family_of(row),
                        "planner": planner.name, **{m: sub[m] for m in METRICS}, "latency_ms": latency_ms,
                        "has_previous": prev is not None, "previous_error": prev_error,
                        "fallbacks": ";".join(planner.notes()), "error": error})
        return out


_WORKER: _Worker | None = None


def _exit_with_parent(parent_pid: int) -> None:
    """Worker thread: end this process once its parent is gone (SIGKILL leaves no time to stop us)."""
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def _init_worker(job: EvalJob, parent_pid: int | None = None) -> None:
    """Set up this process's worker; in a pool process also tie its life to the parent's."""
    global _WORKER
    if parent_pid is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)    # the parent handles Ctrl-C and stops the pool
        signal.signal(signal.SIGTERM, signal.SIG_DFL)   # a forked worker must not run the parent's handler
        threading.Thread(target=_exit_with_parent, args=(parent_pid,), daemon=True).start()
    if _WORKER is None or _WORKER.job != job:  # a forked worker already holds the parent's
        _WORKER = _Worker(job)
    if "torch" in sys.modules:  # one intra-op thread per worker process (no torch: nothing to set)
        sys.modules["torch"].set_num_threads(1)


def _run_chunk(rows: list[SampleRow]) -> list[dict]:
    assert _WORKER is not None
    return [r for row in rows for r in _WORKER.run(row)]


def _run_chunk_ray(job: EvalJob, rows: list[SampleRow]) -> list[dict]:
    if _WORKER is None:
        _init_worker(job)
    return _run_chunk(rows)


def _run_pool(job: EvalJob, chunks: list[list[SampleRow]], workers: int,
              take: Callable[[list[dict], int], None]) -> None:
    """Chunks on a process pool, results taken in order; on any exception the workers are killed now."""
    before = set(multiprocessing.active_children())
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_init_worker, initargs=(job, os.getpid()))
    mine: set = set()
    try:
        futures = [pool.submit(_run_chunk, chunk) for chunk in chunks]
        mine = set(multiprocessing.active_children()) - before
        for future, chunk in zip(futures, chunks):
            take(future.result(), len(chunk))
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in mine:
            proc.terminate()
        for proc in mine:
            proc.join(timeout=5.0)
        raise
    pool.shutdown()


def _run_ray(job: EvalJob, chunks: list[list[SampleRow]], workers: int,
             take: Callable[[list[dict], int], None]) -> None:
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        remote = ray.remote(_run_chunk_ray)
        refs = [remote.remote(job, chunk) for chunk in chunks]
        for ref, chunk in zip(refs, chunks):
            take(ray.get(ref), len(chunk))
    finally:
        if started:
            ray.shutdown()


def evaluate(cache: SceneCache, rows: Sequence[SampleRow], planners: Sequence[str], *, workers: int = 1,
             backend: str = "local", planner_config: str | None = None, scoring_config: str | None = None,
             progress: bool = True, on_rows: Callable[[list[dict], int], None] | None = None) -> list[dict]:
    """Per-sample, per-planner filtered metrics, in sample order. `on_rows(rows, n_samples)` is called
    as each chunk of samples finishes, in order (to write results as they come)."""
    global _WORKER
    job = EvalJob(str(cache.root), tuple(planners), planner_config, scoring_config or str(CONFIG_DIR / "scoring.yaml"))
    _WORKER = _Worker(job)  # every planner built here first: a bad name or checkpoint fails before any work
    chunks = [list(rows[i:i + CHUNK]) for i in range(0, len(rows), CHUNK)]
    results: list[dict] = []
    with tqdm(total=len(rows), disable=not progress, desc="eval", unit="sample") as bar:
        def take(chunk_rows: list[dict], n_samples: int) -> None:
            results.extend(chunk_rows)
            if on_rows is not None:
                on_rows(chunk_rows, n_samples)
            bar.update(n_samples)

        if backend == "ray":
            _run_ray(job, chunks, workers, take)
        elif workers > 1:
            _run_pool(job, chunks, workers, take)
        else:
            _init_worker(job)
            for chunk in chunks:
                take(_run_chunk(chunk), len(chunk))
    return results


def aggregate(rows: list[dict], planners: Sequence[str]) -> dict:
    """`{"planners": {NAME: {"metrics": {...percent}, "samples": N, "latency_ms": median, ...}}}`. The
    metrics stay unrounded so the tables round them once (rounding here too would turn 91.746 into
    91.75, then 91.8)."""
    out = {}
    for name in planners:
        mine = [r for r in rows if r["planner"] == name]
        metrics = {m: 100.0 * float(np.mean([r[m] for r in mine])) for m in METRICS} if mine else {}
        tags: dict[str, int] = {}
        for r in mine:
            for tag in filter(None, r.get("fallbacks", "").split(";")):
                tags[tag] = tags.get(tag, 0) + 1
        out[name] = {"metrics": metrics, "samples": len(mine),
                     "latency_ms": round(float(np.median([r["latency_ms"] for r in mine])), 2) if mine else None,
                     "latency_ms_p95": round(float(np.percentile([r["latency_ms"] for r in mine], 95)), 2)
                     if mine else None,
                     "errors": sum(bool(r["error"]) for r in mine), "fallbacks": dict(sorted(tags.items()))}
    return {"planners": out}


def aggregate_by_family(rows: list[dict], planners: Sequence[str]) -> dict:
    """`{FAMILY: {NAME: aggregate row}}` for the families present, in `FAMILIES` order."""
    present = {r["family"] for r in rows}
    order = [f for f in FAMILIES if f in present] + sorted(present - set(FAMILIES))
    return {f: aggregate([r for r in rows if r["family"] == f], planners)["planners"] for f in order}


def _cells(metrics: dict) -> str:
    return " | ".join("-" if k not in metrics else f"{metrics[k]:.1f}" if k != "EPDMS" else f"**{metrics[k]:.1f}**"
                      for k in METRICS)


def seed_summary(results: dict, labels: dict[str, str], title: str) -> str:
    """Rows whose labels differ only by `SEED_MARK` k, as mean ± sample standard deviation over the seeds."""
    groups: dict[str, list[dict]] = {}
    for spec, res in results["planners"].items():
        label = labels.get(spec, spec)
        if SEED_MARK in label and res["metrics"]:
            groups.setdefault(label.split(SEED_MARK)[0], []).append(res["metrics"])
    if not groups:
        return ""
    head = f"| {title} | " + " | ".join(METRICS) + " | seeds |"
    lines = [head, "|" + "---|" * (len(METRICS) + 2)]
    for label, runs in groups.items():
        cells = []
        for m in METRICS:
            v = np.array([r[m] for r in runs])
            sd = float(v.std(ddof=1)) if len(v) > 1 else 0.0
            cell = f"{v.mean():.1f} ± {sd:.1f}"
            cells.append(f"**{cell}**" if m == "EPDMS" else cell)
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {len(runs)} |")
    return "\n".join(lines)


def markdown_table(results: dict, title: str = "Method", labels: dict[str, str] | None = None) -> str:
    labels = labels or {}
    head = f"| {title} | " + " | ".join(METRICS) + " | samples | latency ms |"
    lines = [head, "|" + "---|" * (len(METRICS) + 3)]
    for name, res in results["planners"].items():
        cells = f"{_cells(res['metrics'])} | {res['samples']} | {res['latency_ms']}"
        lines.append(f"| {labels.get(name, name)} | {cells} |")
    return "\n".join(lines)


def family_table(families: dict, title: str = "Method", labels: dict[str, str] | None = None) -> str:
    """One row per family and planner (the `--by-family` table)."""
    labels = labels or {}
    lines = [f"| family | {title} | " + " | ".join(METRICS) + " | samples |", "|" + "---|" * (len(METRICS) + 3)]
    for family, planners in families.items():
        for name, res in planners.items():
            lines.append(f"| {family} | {labels.get(name, name)} | {_cells(res['metrics'])} | {res['samples']} |")
    return "\n".join(lines)


HEAD_ABLATION = (("none", "static_anchors.pt"), ("+BEV", "ablation/heads_bev.pt"),
                 ("+objects", "ablation/heads_bev_objects.pt"), ("+map", "ablation/heads_bev_objects_map.pt"),
                 ("+command", "ablation/heads_all.pt"))
"""Table 2's rows and their checkpoints, relative to a checkpoint folder (`checkpoints/` for seed 0): one
training protocol (`scripts/train_checkpoints.py`), so the shipped AnchDrive, with its forecast stage,
is not a row."""
SEED_MARK = " seed "
STEPS_ABLATION_T = 8
"""Table 3's truncation level: 1 to 5 DDIM steps all fit below it (the shipped default t = 2 fits 1 or 2)."""


def split_planner_list(text: str) -> list[str]:
    """`"a,b:x=1,y=2,c"` → `["a", "b:x=1,y=2", "c"]`: a comma starts a new planner only where a known
    planner name follows, so a planner may carry several options."""
    from hybridplan.eval.planners import PLANNER_NAMES

    specs: list[str] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        if specs and part.partition(":")[0].strip() not in PLANNER_NAMES:
            specs[-1] += "," + part
        else:
            specs.append(part)
    return specs


def planners_for(args: Namespace) -> tuple[list[str], dict[str, str], str]:
    """Planner specs, display labels and the table's first column title for the chosen table."""
    if args.ablation == "heads":
        dirs = ["checkpoints", *getattr(args, "seed_dirs", ())]
        specs, labels = [], {}
        for label, ckpt in HEAD_ABLATION:
            for i, folder in enumerate(dirs):
                spec = f"anchdrive:checkpoint={folder}/{ckpt}"
                specs.append(spec)
                labels[spec] = label if len(dirs) == 1 else f"{label}{SEED_MARK}{i}"
        return specs, labels, "Dynamic heads"
    if args.ablation == "steps":
        specs = [f"anchdrive:steps={k},t={STEPS_ABLATION_T}" for k in range(1, 6)]
        return specs, {s: str(k) for k, s in enumerate(specs, 1)}, f"Steps (t = {STEPS_ABLATION_T})"
    specs = split_planner_list(args.planners)
    if not specs:
        raise EvalError("--planners: no planner named")
    return specs, {}, "Method"


@contextmanager
def _sigterm_interrupts():
    """Within: SIGTERM raises `Interrupted` in the main thread (so the run stops and says so)."""
    def handler(signum, frame):
        raise Interrupted(signum)

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _rows_for(args: Namespace, cache: SceneCache, split: str, scoring_config: str) -> list[SampleRow]:
    base, hard = parse_split(split)
    if not hard:
        return cache.split(base)
    from hybridplan.scoring import ScoringConfig

    scoring = to_dict(load_config(ScoringConfig, scoring_config))
    rows, how = hard_subset(cache, base, scoring, lambda todo: evaluate(
        cache, todo, ["human", "constant_velocity"], workers=args.workers, backend=args.backend,
        scoring_config=scoring_config, progress=True))
    print(f"hard subset of {base!r}: {len(rows)} of {len(cache.split(base))} samples ({how})")
    return rows


def run_from_args(args: Namespace) -> int:
    from hybridplan.eval.planners import parse_spec

    specs, labels, title = planners_for(args)
    for spec in specs:  # names and options checked before any work (checkpoints when the planners are built)
        parse_spec(spec)
    _existing(args.data)
    folder = RunFolder(args.out, ROW_FIELDS)  # before any work: a bad --out fails now
    scoring_config = str(CONFIG_DIR / "scoring.yaml")
    with tempfile.TemporaryDirectory() as tmp, _sigterm_interrupts():
        try:
            cache = open_data(args.data, Path(tmp))
            is_xml = not (Path(args.data) / "summary.json").is_file()
            split = args.split or ("all" if is_xml else "test")
            rows = evenly_spread(_rows_for(args, cache, split, scoring_config), args.max_samples)
            if not rows:
                raise EvalError(f"split {split!r} of {args.data} holds no samples")
            note = " (a plain XML folder is one split; --split picks its map-level train/val/test)" \
                if is_xml and args.split is None else ""
            print(f"evaluating {len(rows)} samples of split {split!r} of {args.data}{note}")
            folder.start(data=str(args.data), split=split, samples_total=len(rows), planners=specs,
                         workers=args.workers, backend=args.backend)
            t = time.perf_counter()
            per_sample = evaluate(cache, rows, specs, workers=args.workers, backend=args.backend,
                                  planner_config=args.config, scoring_config=scoring_config, on_rows=folder.add)
            wall = time.perf_counter() - t
        except KeyboardInterrupt as exc:
            folder.stop("interrupted", f"{exc or 'KeyboardInterrupt'} after {folder.info.get('samples_done', 0)} "
                                       "samples")
            raise
        except BaseException as exc:
            folder.stop("failed", f"{type(exc).__name__}: {exc}")
            raise
        results = aggregate(per_sample, specs)
        results["families"] = aggregate_by_family(per_sample, specs)
        no_previous = {r["sample"]: r["previous_error"] for r in per_sample if r["previous_error"]}
        results["run"] = {"data": str(args.data), "split": split, "samples": len(rows), "workers": args.workers,
                          "backend": args.backend, "wall_s": round(wall, 1), "status": "complete",
                          "previous_unbuildable": len(no_previous)}
        markdown = markdown_table(results, title, labels)
        summary = seed_summary(results, labels, title)
        if summary:
            markdown += "\n\n" + summary
        if args.by_family:
            markdown += "\n\n" + family_table(results["families"], title, labels)
        folder.finish(results, markdown)
        print(markdown)
        if no_previous:
            print(f"{len(no_previous)} samples scored without a previous plan (EC left out): the sample 0.5 s "
                  f"earlier does not build (per_sample.csv previous_error; first: {next(iter(no_previous.values()))})")
        print(f"{len(rows)} samples × {len(specs)} planners in {wall:.1f} s; wrote {folder.path}/results.json, "
              "results.md, per_sample.csv, run.json")
        if args.figures:
            from hybridplan.eval.figures import save_eval_figures

            paths = save_eval_figures(cache, per_sample, args.figures, folder.path / "figures", args.config)
            print(f"wrote {len(paths)} figures to {folder.path / 'figures'}")
    return 0
