"""Benchmark of the `solvers` package on real human futures from the shared CommonRoad data.

500 recorded ego futures (8 poses at 0.5 s, `hybridplan.data.load_commonroad`), each with
N(0, 0.3 m) noise on x and y (seeds fixed), go through, one thread, over ALL calls (the
requests whose recorded a₀ lies outside the comfort bound included):

- the smoother on OSQP and on DAQP (each one persistent `KinematicSmoother`, warm across the
  sequence), OSQP again with every pass handed to the solver (``closed_form=False``: no pass taken
  as the unconstrained optimum, ``osqp_solver_only``) and the CasADi `BicycleRefiner` (built once,
  warm), interleaved in blocks of 25 inputs, so the ratios come from the same minutes of a shared
  machine; then the first 100 inputs again alternating solver by solver on every input, so each
  call finds its caches filled by the others, as in `plan()` (``*_alternating``);
- each qpsolvers back end (a fresh solver per call, so cold only), one after the other;
- OSQP again with the scorer's ego history prepended to the comfort check (what the planner does).

Times: the wall time of the whole call (reference, base, QP passes, exact comfort check) and,
beside it, the solver's own time. Comfort: the share of trajectories outside an EPDMS HC bound
before (the noisy input on the 0.1 s grid) and after smoothing, over the requests whose a₀ is
inside the bound ("feasible"); with the history, a failure counts only where it reaches t ≥ 0
(before that the recorded past alone decides). `raw_returned` counts results that are the
input itself (the old smoother's answer to an infeasible QP).

The last line printed is one JSON object. Run: ``.venv/bin/python benchmarks/bench_solvers.py``
(``--n`` and ``--files`` change the sample; ``HYBRIDPLAN_DATA`` points at another data folder).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from solvers import BicycleRefiner, ComfortBounds, InitialState, KinematicSmoother, SmootherConfig  # noqa: E402
from solvers.comfort import comfort_metrics, comfort_series, within_comfort  # noqa: E402
from solvers.trajectory import dense_reference  # noqa: E402

NOISE_M = 0.3
SEED_SAMPLE, SEED_NOISE = 0, 1
QPSOLVERS = ("clarabel", "proxqp", "piqp")


def data_dir() -> Path:
    env = os.environ.get("HYBRIDPLAN_DATA")
    return Path(env) if env else ROOT.parent / "shared" / "data" / "commonroad"


def load_samples(n: int, n_files: int) -> list[tuple[str, np.ndarray, np.ndarray, InitialState, np.ndarray]]:
    """(scene id, clean future, noisy future, ego state, history (15, 3) as the scorer builds it)
    for n scenes drawn from `n_files` files spread over the sorted folder."""
    from hybridplan.data import load_commonroad
    from hybridplan.scoring.comfort import history_poses
    from hybridplan.sim.simulate import sim_start_at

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
        xy, heading = history_poses(scene.ego, 0.1, sim_start_at(scene.ego, -1).yaw_rate_radps)
        out.append((scene.scene_id, clean, noisy, ego, np.column_stack([xy, heading])))
    return out


def ms(values) -> tuple[float, float]:
    arr = 1e3 * np.asarray(values, dtype=np.float64)
    return (float(np.median(arr)), float(np.percentile(arr, 95))) if len(arr) else (float("nan"),) * 2


def fails_after_t0(res, history: np.ndarray, bounds: ComfortBounds) -> bool:
    """The history-prepended output leaves a bound at a sample at or after t0."""
    full = np.vstack([history, res.dense_xyh])
    series = comfort_series(full[:, :2], np.unwrap(full[:, 2]), 0.1)
    after = slice(len(history), None)
    lon = series["lon_accel_mps2"][after]
    bad = np.any(lon <= bounds.lon_accel_min_mps2) or np.any(lon >= bounds.lon_accel_max_mps2)
    for name in ("lat_accel_mps2", "jerk_mps3", "lon_jerk_mps3", "yaw_rate_radps", "yaw_accel_radps2"):
        bad |= bool(np.any(np.abs(series[name][after]) >= getattr(bounds, name)))
    return bool(bad)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=500)
    parser.add_argument("--files", type=int, default=12)
    parser.add_argument("--block", type=int, default=25, help="inputs per solver turn in the interleaved run")
    parser.add_argument("--alternate", type=int, default=100, help="inputs of the run alternating on every input")
    args = parser.parse_args()

    t_load = time.perf_counter()
    samples = load_samples(args.n, args.files)
    t_load = time.perf_counter() - t_load
    bounds = ComfortBounds()
    dt = SmootherConfig().dt_s
    feasible = np.array([bounds.lon_accel_min_mps2 < ego.accel_mps2 < bounds.lon_accel_max_mps2
                         for *_, ego, _ in samples])
    before = []
    for _, _, noisy, ego, _ in samples:
        ref_xy, ref_heading = dense_reference(noisy, 5, ego, dt)
        before.append(not within_comfort(comfort_metrics(ref_xy, ref_heading, dt), bounds))

    # interleaved in blocks of `--block` inputs: OSQP, DAQP, CasADi, next block
    direct = {name: KinematicSmoother(SmootherConfig(backend=name)) for name in ("osqp", "daqp")}
    direct["osqp_solver_only"] = KinematicSmoother(SmootherConfig(backend="osqp", closed_form=False))
    refiner = BicycleRefiner()
    results = {name: [] for name in direct}
    casadi_wall, casadi_ok = [], []
    for first in range(0, len(samples), args.block):
        block = samples[first:first + args.block]
        for name, smoother in direct.items():
            results[name].extend(smoother.smooth(noisy, ego) for _, _, noisy, ego, _ in block)
        for _, _, noisy, ego, _ in block:
            start = time.perf_counter()
            casadi_ok.append(refiner.refine(noisy, ego).success)
            casadi_wall.append(time.perf_counter() - start)
    # the same, alternating on every input: each solver finds the caches filled by the others (as
    # in plan(), where the model and the scorer run between two smoother calls)
    alternating = {name: [] for name in ("osqp", "daqp")}
    for _, _, noisy, ego, _ in samples[:args.alternate]:
        for name in alternating:
            alternating[name].append(direct[name].smooth(noisy, ego).wall_time_s)
        refiner.refine(noisy, ego)
    with_history = KinematicSmoother(SmootherConfig(backend="osqp"))
    history_results = [with_history.smooth(noisy, InitialState(ego.speed_mps, ego.accel_mps2, 0.0, history))
                       for _, _, noisy, ego, history in samples]
    for name in QPSOLVERS:
        smoother = KinematicSmoother(SmootherConfig(backend=name))
        results[name] = [smoother.smooth(noisy, ego) for _, _, noisy, ego, _ in samples]

    rows, stats = [], {}
    for name, res in results.items():
        call, solve = ms([r.wall_time_s for r in res]), ms([r.solve_time_s for r in res])
        ok = np.array([r.comfort_ok for r in res])
        stats[name] = {
            "call_ms_median": call[0], "call_ms_p95": call[1], "solve_ms_median": solve[0], "solve_ms_p95": solve[1],
            "iterations_median": float(np.median([r.iterations for r in res])),
            "passes_mean": float(np.mean([r.passes for r in res])),
            "closed_form_pass_fraction": float(sum(r.closed_form_passes for r in res) / sum(r.passes for r in res)),
            "violations_after_feasible": float(np.mean(~ok[feasible])),
            "raw_returned": int(sum(np.array_equal(r.xyh, s[2]) for r, s in zip(res, samples))),
            "solved": float(np.mean([r.success for r in res])),
        }
        rows.append((name, "warm" if name in direct else "cold (fresh solver)", *call, *solve,
                     stats[name]["iterations_median"], stats[name]["violations_after_feasible"]))
    casadi = ms(casadi_wall)
    rows.append(("casadi/ipopt", "warm (built once)", *casadi, *casadi, float("nan"), float("nan")))
    fastest = min(stats, key=lambda name: stats[name]["call_ms_median"])
    hist_fail = np.array([fails_after_t0(r, s[4], bounds) for r, s in zip(history_results, samples)])
    osqp = results["osqp"]
    objective_gap = {name: float(np.median([abs(a.objective - b.objective) / max(abs(b.objective), 1e-9)
                                            for a, b in zip(osqp, results[name])])) for name in results}

    print(f"solvers benchmark: {len(samples)} human futures + N(0, {NOISE_M} m) noise, {args.files} files loaded "
          f"in {t_load:.1f} s; {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, one thread; "
          f"{int(np.sum(~feasible))} requests with a0 outside the comfort bound")
    print(f"{'back end':<18}{'mode':<22}{'call ms':>9}{'p95':>9}{'solve ms':>10}{'p95':>9}{'iters':>7}"
          f"{'viol.':>8}")
    for name, mode, c_med, c_p95, s_med, s_p95, it, viol in rows:
        print(f"{name:<18}{mode:<22}{c_med:>9.3f}{c_p95:>9.3f}{s_med:>10.3f}{s_p95:>9.3f}{it:>7.0f}{viol:>8.4f}")
    passes = np.bincount([r.passes for r in osqp])
    print(f"osqp passes per call: { {p: int(c) for p, c in enumerate(passes) if c} }; comfort violations: before "
          f"{np.mean(before):.3f}, after (feasible, osqp) {stats['osqp']['violations_after_feasible']:.4f}; with the "
          f"history, failing at t >= 0: {np.mean(hist_fail[feasible]):.4f} of feasible requests "
          f"(failing anywhere: {np.mean([not r.comfort_ok for r in history_results]):.3f})")
    deviation = [np.max(np.hypot(*(r.xyh[:, :2] - s[1][:, :2]).T)) for r, s in zip(osqp, samples)]
    noise_dev = [np.max(np.hypot(*(s[2][:, :2] - s[1][:, :2]).T)) for s in samples]
    print(f"max distance to the clean human future: noisy input median {np.median(noise_dev):.3f} m, smoothed "
          f"(osqp) median {np.median(deviation):.3f} m")
    print("passes taken in closed form (no row binds): "
          + ", ".join(f"{name} {stats[name]['closed_form_pass_fraction']:.3f}" for name in stats))
    print(f"alternating on every input (first {args.alternate}): osqp {ms(alternating['osqp'])[0]:.3f} ms, "
          f"daqp {ms(alternating['daqp'])[0]:.3f} ms median per call")
    print(f"objective gap to OSQP (median relative): {objective_gap}")
    summary = {
        "n": len(samples),
        "osqp_call_ms_median": stats["osqp"]["call_ms_median"],
        "osqp_call_ms_p95": stats["osqp"]["call_ms_p95"],
        "osqp_solve_ms_median": stats["osqp"]["solve_ms_median"],
        "osqp_solver_only_call_ms_median": stats["osqp_solver_only"]["call_ms_median"],
        "osqp_solver_only_call_ms_p95": stats["osqp_solver_only"]["call_ms_p95"],
        "closed_form_pass_fraction": stats["osqp"]["closed_form_pass_fraction"],
        "daqp_call_ms_median": stats["daqp"]["call_ms_median"],
        "daqp_call_ms_p95": stats["daqp"]["call_ms_p95"],
        "osqp_call_ms_median_alternating": ms(alternating["osqp"])[0],
        "daqp_call_ms_median_alternating": ms(alternating["daqp"])[0],
        "fastest_backend": fastest,
        "fastest_call_ms_median": stats[fastest]["call_ms_median"],
        "casadi_ms_median": casadi[0],
        "casadi_ms_p95": casadi[1],
        "speedup_vs_casadi": casadi[0] / stats["osqp"]["call_ms_median"],
        "speedup_fastest_vs_casadi": casadi[0] / stats[fastest]["call_ms_median"],
        "violations_before": float(np.mean(before)),
        "distance_to_clean_m_median": float(np.median(deviation)),
        "violations_after_feasible": stats["osqp"]["violations_after_feasible"],
        "violations_after_feasible_history_t0": float(np.mean(hist_fail[feasible])),
        "raw_returned": int(sum(s["raw_returned"] for s in stats.values())),
        "infeasible_requests": int(np.sum(~feasible)),
        "casadi_solved": float(np.mean(casadi_ok)),
        "backends": stats,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
