"""Benchmark of the `solvers` package on real human futures from the shared CommonRoad data.

500 recorded ego futures (8 poses at 0.5 s, `hybridplan.data.load_commonroad`), each with
N(0, 0.3 m) noise on x and y (seeds fixed), go through:

- OSQP direct: warm (one persistent `KinematicSmoother` over the whole sequence) and cold
  (the workspace dropped before each call, so OSQP is set up again);
- each qpsolvers back end (a fresh solver per call, so cold only);
- the CasADi `BicycleRefiner`: warm (the Function built once, warm-started) and cold (the
  NLP rebuilt per call, on the first 30 trajectories only: a rebuild alone takes ~0.1 s).

Times: OSQP's own run time (update or set-up, iterations, polish) and, beside it, the wall
time of the whole `smooth` call (reference spline, row assembly, comfort check); qpsolvers and
CasADi: wall time of the solver call. Comfort: the share of trajectories outside an EPDMS HC
bound before (the noisy input on the 0.1 s grid) and after smoothing (the smoothed states, or
the input itself where the smoother refused or failed).

The last line printed is one JSON object. Run: ``.venv/bin/python benchmarks/bench_solvers.py``
(``--n`` and ``--files`` change the sample; ``HYBRIDPLAN_DATA`` points at another data folder).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from solvers import BicycleRefiner, InitialState, KinematicSmoother, SmootherConfig  # noqa: E402
from solvers.comfort import comfort_metrics, within_comfort  # noqa: E402
from solvers.trajectory import dense_reference  # noqa: E402

NOISE_M = 0.3
SEED_SAMPLE, SEED_NOISE = 0, 1
BACKENDS = ("clarabel", "proxqp", "piqp", "qpsolvers:osqp")


def data_dir() -> Path:
    env = os.environ.get("HYBRIDPLAN_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data" / "commonroad"


def load_samples(n: int, n_files: int) -> list[tuple[str, np.ndarray, np.ndarray, InitialState]]:
    """(scene id, clean future, noisy future, ego state) for n scenes drawn from `n_files` files
    spread over the sorted folder."""
    from hybridplan.data import load_commonroad

    files = sorted(data_dir().glob("*.xml"))
    if not files:
        raise SystemExit(f"no CommonRoad files in {data_dir()} (set HYBRIDPLAN_DATA)")
    picked = files[:: max(1, len(files) // n_files)][:n_files]
    scenes = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for path in picked:
            scenes.extend(load_commonroad(path))
    if len(scenes) < n:
        raise SystemExit(f"only {len(scenes)} scenes in {len(picked)} files; raise --files")
    rng = np.random.default_rng(SEED_SAMPLE)
    chosen = [scenes[i] for i in sorted(rng.choice(len(scenes), size=n, replace=False))]
    noise = np.random.default_rng(SEED_NOISE)
    out = []
    for scene in chosen:
        clean = np.array(scene.truth.ego_future_xyh, dtype=np.float64)
        noisy = clean.copy()
        noisy[:, :2] += noise.normal(0.0, NOISE_M, size=(len(clean), 2))
        ego = InitialState(max(0.0, float(scene.ego.speed_mps)), float(scene.ego.accel_mps2), 0.0)
        out.append((scene.scene_id, clean, noisy, ego))
    return out


def ms(values) -> tuple[float, float]:
    arr = 1e3 * np.asarray(values, dtype=np.float64)
    return (float(np.median(arr)), float(np.percentile(arr, 95))) if len(arr) else (float("nan"),) * 2


def run_smoother(smoother: KinematicSmoother, samples, cold: bool = False) -> list:
    results = []
    for _, _, noisy, ego in samples:
        if cold:
            smoother.reset()
        results.append(smoother.smooth(noisy, ego))
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=500)
    parser.add_argument("--files", type=int, default=12)
    parser.add_argument("--casadi-cold", type=int, default=30)
    args = parser.parse_args()

    t_load = time.perf_counter()
    samples = load_samples(args.n, args.files)
    t_load = time.perf_counter() - t_load
    cfg = SmootherConfig()
    dt = cfg.dt_s

    before = []
    for _, _, noisy, ego in samples:
        ref_xy, ref_heading = dense_reference(noisy, 5, ego, dt)
        before.append(not within_comfort(comfort_metrics(ref_xy, ref_heading, dt)))

    warm = run_smoother(KinematicSmoother(cfg), samples)
    cold = run_smoother(KinematicSmoother(cfg), samples, cold=True)
    solved = [r.success for r in warm]
    refused = [r.status.value == "initial_state_infeasible" for r in warm]
    after = [not (r.comfort_ok if r.success else within_comfort(r.comfort)) for r in warm]
    after_solved = [not r.comfort_ok for r in warm if r.success]
    deviation = [np.max(np.hypot(*(r.xyh[:, :2] - clean[:, :2]).T)) for r, (_, clean, _, _) in zip(warm, samples)
                 if r.success]
    noise_dev = [np.max(np.hypot(*(noisy[:, :2] - clean[:, :2]).T)) for r, (_, clean, noisy, _) in zip(warm, samples)
                 if r.success]

    rows = []

    def add(name, mode, times, iters=None, ok=None):
        med, p95 = ms(times)
        it = f"{np.median(iters):.0f}" if iters else "-"
        rate = f"{np.mean(ok):.3f}" if ok is not None else "-"
        rows.append((name, mode, med, p95, it, rate))
        return med, p95

    ok_w = [r for r in warm if r.success]
    osqp_warm = add("osqp (direct)", "warm", [r.solve_time_s for r in ok_w], [r.iterations for r in ok_w], solved)
    osqp_warm_wall = add("osqp (direct)", "warm, whole call", [r.wall_time_s for r in ok_w])
    ok_c = [r for r in cold if r.success]
    osqp_cold = add("osqp (direct)", "cold", [r.solve_time_s for r in ok_c], [r.iterations for r in ok_c],
                    [r.success for r in cold])
    add("osqp (direct)", "cold, whole call", [r.wall_time_s for r in ok_c])

    backend_stats = {}
    objective_gap = {}
    for backend in BACKENDS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = run_smoother(KinematicSmoother(SmootherConfig(backend=backend)), samples)
        ok = [r for r in res if r.success]
        med, p95 = add(backend, "cold (fresh solver)", [r.solve_time_s for r in ok], None, [r.success for r in res])
        backend_stats[backend] = {"ms_median": med, "ms_p95": p95, "solved": float(np.mean([r.success for r in res]))}
        gaps = [abs(a.objective - b.objective) / max(abs(b.objective), 1e-9) for a, b in zip(warm, res)
                if a.success and b.success and a.passes == b.passes == 1]
        objective_gap[backend] = float(np.median(gaps)) if gaps else float("nan")

    refiner = BicycleRefiner()
    ref_res = [refiner.refine(noisy, ego) for _, _, noisy, ego in samples]
    ok_r = [r for r in ref_res if r.success]
    casadi = add("casadi/ipopt", "warm (built once)", [r.solve_time_s for r in ok_r], [r.iterations for r in ok_r],
                 [r.success for r in ref_res])
    cold_times = []
    for _, _, noisy, ego in samples[: args.casadi_cold]:
        start = time.perf_counter()
        BicycleRefiner().refine(noisy, ego)
        cold_times.append(time.perf_counter() - start)
    casadi_cold = add("casadi/ipopt", f"cold (rebuild, first {len(cold_times)})", cold_times)

    print(f"solvers benchmark: {len(samples)} human futures + N(0, {NOISE_M} m) noise, "
          f"{args.files} files loaded in {t_load:.1f} s; {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} CPUs")
    print(f"{'solver':<18}{'mode':<30}{'median ms':>10}{'p95 ms':>10}{'iters':>8}{'solved':>8}")
    for name, mode, med, p95, it, rate in rows:
        print(f"{name:<18}{mode:<30}{med:>10.3f}{p95:>10.3f}{it:>8}{rate:>8}")
    statuses = {}
    for r in warm:
        statuses[r.status.value] = statuses.get(r.status.value, 0) + 1
    print(f"smoother statuses: {statuses}; passes: "
          f"{ {p: sum(r.passes == p for r in ok_w) for p in sorted({r.passes for r in ok_w})} }")
    print(f"comfort violations: before {np.mean(before):.3f}, after {np.mean(after):.3f} "
          f"(solved only: {np.mean(after_solved):.4f}, {sum(after_solved)} of {len(after_solved)}); "
          f"refused (a0 outside the HC bound) {np.mean(refused):.3f}, QP infeasible or failed "
          f"{np.mean([not s and not f for s, f in zip(solved, refused)]):.3f}")
    print(f"max distance to the clean human future (solved): noisy input median {np.median(noise_dev):.3f} m, "
          f"smoothed median {np.median(deviation):.3f} m")
    print(f"objective gap to direct OSQP (median relative, one-pass cases): {objective_gap}")
    summary = {
        "n": len(samples),
        "osqp_warm_ms_median": osqp_warm[0],
        "osqp_warm_ms_p95": osqp_warm[1],
        "osqp_warm_wall_ms_median": osqp_warm_wall[0],
        "osqp_cold_ms_median": osqp_cold[0],
        "osqp_cold_ms_p95": osqp_cold[1],
        "casadi_ms_median": casadi[0],
        "casadi_ms_p95": casadi[1],
        "casadi_cold_ms_median": casadi_cold[0],
        "speedup_vs_casadi": casadi[0] / osqp_warm[0],
        "speedup_vs_casadi_whole_call": casadi[0] / osqp_warm_wall[0],
        "qpsolvers": backend_stats,
        "violations_before": float(np.mean(before)),
        "violations_after": float(np.mean(after)),
        "violations_after_solved": float(np.mean(after_solved)),
        "solved": float(np.mean(solved)),
        "refused_initial_state": float(np.mean(refused)),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
