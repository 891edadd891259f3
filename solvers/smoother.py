r"""Comfort smoother: constant-matrix QPs about a base trajectory, never infeasible, checked exactly.

The planner's last stage polishes the chosen trajectory so that it passes the EPDMS comfort
check (HC) while staying near it, so the smoothing cannot undo what the scorer chose.

Formulation
-----------
Samples ``t_k = kΔt``, ``k = 0..N`` (Δt = 0.1 s, N = 40), start frame (x along ψ₀; the input is
rotated there and the output back).

1. *Reference*: the input poses (8 at 0.5 s, or 40 at 0.1 s) and the start (0, 0, ψ₀) give
   p_ref (cubic spline in time, initial slope v₀) and ψ_ref (spline of the unwrapped headings).
2. *Base* (`solvers.frenet`): the unconstrained optimum of the cost below in Cartesian
   coordinates with w_acc and w_jerk × ``base_smoothing`` (10: a frame that turns less keeps
   the rows' linearisation, which leaves out the frame's turning, closer), started exactly in the
   initial state (a fixed linear map), and its frame (origin B_k, heading θ_k ≈ the base's
   direction of travel, the reference heading at rest).
3. *QP* (`solvers.problem`, matrices built once per history length): the output is the base
   plus an along-track deviation δs and a lateral deviation d in the frame, each a
   piecewise-jerk chain with ``δs_0 = δṡ_0 = δs̈_0 = 0`` and ``d_0 = ḋ_0 = 0`` (hard, by
   construction: the initial state is exact). Variables: the accelerations δs̈_1..N, d̈_0..N
   (81; OSQP and qpsolvers add one slack per soft row). Cost, with c the frame-axis
   acceleration of the linearisation point less its deviation part::

       J = w_ref Σ_k (δs_k − δs_ref,k)² + (d_k − d_ref,k)²
         + w_acc Σ_k (δs̈_k + c_lon,k)² + (d̈_k + c_lat,k)²
         + w_jerk Σ_k (Δ(δs̈ + c_lon)_k/Δt)² + (Δ(d̈ + c_lat)_k/Δt)²  + Σ_soft ρ/2 w²

   Rows, all but *progress* soft (violation w in fractions of the row's bound, cost ρ/2 w²,
   ρ = comfort_weight ≫ corridor_weight, so comfort wins where both cannot hold)::

       corridor        |δs_k − δs_ref,k| ≤ r_lon,   |d_k − d_ref,k| ≤ r_lat              k ≥ 1
       progress        v_lon,k ≥ 0  (hard)                                                k ≥ 1
       side slip       |v_lat,k| ≤ max_slip·(max(v_lon,k, 0) + 0.1 m/s)                   k ≥ 1
       comfort         the HC metric's own rows, k = 0..N:  lon. accel ∈ [lo_k, hi_k],
                       |lon. jerk| ≤ m·J_lon, |lat. accel| ≤ m·a_lat, |lat. jerk| ≤ m·√(J² − J_lon²),
                       |yaw rate| ≤ m·ω, |yaw accel| ≤ m·ω̇

   The comfort rows are the Savitzky-Golay filters of `solvers.comfort` composed with the
   second gradient, applied to δs (longitudinal rows) and d (lateral rows) for the accelerations
   and jerks, and to ḋ for the yaw rows; with a history, the filter rows of the samples after
   t0 in the history-prepended series (the history's part is a constant). m is the comfort
   margin (× a per-row tightening factor); ``[lo_k, hi_k]`` is ``m·[a_min, a_max]`` widened at
   the start to reach a measured a₀ outside it at the jerk limit (never beyond the EPDMS bound;
   an a₀ beyond it makes those rows give way, it is not refused). The (lon, lat) jerk box bounds
   the rate of the acceleration magnitude.

   *Linearised, and where.* Each row bounds ``value(x_lin) + row·(x − x_lin)``: the exact
   quantity at the linearisation point x_lin (the metric of the composed trajectory, its
   speeds) plus the row's change. The rows leave out how the frame turns (θ̇ ḋ, θ̈ d, ...) and
   how the heading's offset from θ rotates the projections; the next pass's value(x_lin)
   picks that up. The heading ψ = θ + atan2(ḋ + θ̇ δs, W), W = hypot(v_lon, v_floor), is
   linearised in ḋ with slope 1/W_eff, ``W_eff = (W² + (ḋ + θ̇δs)²)/W`` (`heading_gain`),
   multiplied through so the yaw rows keep constant coefficients: W_eff enters their bounds.
   The first pass linearises at the base (x_lin = 0), a later pass at the previous solution (or
   about it, in its own frame: step 5).

4. *Compose* the output from the accelerations alone (integrated exactly, so the chain and the
   initial state hold to rounding whatever the solver's tolerance) and the frame.
5. *Check* with `solvers.comfort`, the HC metric's own Savitzky-Golay filters, on the 41 states
   with the ego history prepended when `InitialState.history_xyh` is given, as the scorer does.
   A failed check at or after t0 starts another pass (up to ``max_passes``; a failure in the
   recorded past alone does not), with the rows of the failing metric tightened near the failing
   samples (bound × tighten × bound / value). Where this solution is the most comfortable pass
   so far and more comfortable than the point its pass was linearised at, the next pass works
   about it in its own frame (`BaseFit.frame_along`: the deviations, and the frame-turn terms
   the rows leave out, start at 0 again); otherwise it is relinearised at this solution in the
   same frame. Comfort is measured at or after t0 (the history's own part is fixed): the pass
   closest to the bounds there is returned, `comfort_ok` saying whether the whole series,
   history included, is inside them.

A pass whose unconstrained optimum −H⁻¹f meets every row takes it (``closed_form``: then it is
the QP's exact optimum, no solver runs; about 45 % of the passes on noisy human futures); the
others go to the back end. A call changes only q, l and u; the matrices are built once (OSQP
refactorises only where its adaptive rho changes, DAQP keeps its factorisation), and the previous
solution is always a valid warm start. The QP cannot be infeasible (every row that could conflict
with the initial state is soft), so a request outside the comfort bounds gets a best-effort smooth
result with ``comfort_ok=False``, never the raw input. The per-call arithmetic of steps 2, 4 and 5
(base and frame, composition, comfort check) runs compiled (`solvers.kernels`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from solvers import kernels
from solvers.backends import BackendSolution, make_backend
from solvers.comfort import (ABS_METRICS, ACCEL_WINDOW, JERK_WINDOW, SERIES, YAW_ACCEL_WINDOW, ComfortBounds,
                             comfort_operators, comfort_violations)
from solvers.config import SmootherConfig
from solvers.frenet import BaseFit, Composition, Frame
from solvers.problem import LAT, LON, ComfortQP, GroupSpec
from solvers.qp import QPStatus
from solvers.trajectory import InitialState, check_poses, dense_reference, two_columns, wrap_angle

__all__ = ["SmoothResult", "KinematicSmoother"]

_STRICT = 1.0 - 1e-3
"""Bounds that must hold strictly are applied at this fraction of themselves."""
_SPEED_NOMINAL_MPS = 10.0
"""Scale of the yaw and side-slip rows (lateral velocity per radian of heading)."""
_SLIP_SPEED_MPS = 0.1
"""Side-slip allowed at standstill is max_slip × this (m/s)."""
_TIGHTEN = {
    "lon_accel_min_mps2": ("lon_accel",),
    "lon_accel_max_mps2": ("lon_accel",),
    "lat_accel_mps2": ("lat_accel",),
    "lon_jerk_mps3": ("lon_jerk",),
    "jerk_mps3": ("lon_jerk", "lat_jerk"),
    "yaw_rate_radps": ("yaw_rate", "sideslip"),
    "yaw_accel_radps2": ("yaw_accel",),
}
"""The QP rows tightened where a metric fails."""
_RADIUS = {name: ACCEL_WINDOW // 2 for name in ("lon_accel_min_mps2", "lon_accel_max_mps2", "lat_accel_mps2")}
_RADIUS.update({"lon_jerk_mps3": (JERK_WINDOW + ACCEL_WINDOW) // 2, "jerk_mps3": (JERK_WINDOW + ACCEL_WINDOW) // 2,
                "yaw_rate_radps": YAW_ACCEL_WINDOW // 2 + 1, "yaw_accel_radps2": YAW_ACCEL_WINDOW // 2 + 1})
"""Samples on each side of a failing one whose rows are tightened (the filters' half-windows)."""
_COLUMN = {"lon_accel_min_mps2": 0, "lon_accel_max_mps2": 0, **{name: SERIES.index(name) for name in ABS_METRICS}}
"""The `series_from_raw` column of each metric."""
_LAT_JERK = 6
_HUGE = 1e20
"""Vector entries beyond this stop the passes (OSQP reads 1e30 as infinite)."""
_NO_HISTORY = np.empty((0, 3))


@dataclass(frozen=True)
class SmoothResult:
    """Output of `KinematicSmoother.smooth`."""

    xyh: np.ndarray
    """(M, 3) (x_m, y_m, heading_rad) at the input's times: the smoothed trajectory (the base,
    an unconstrained fit, where no solver returned a point)."""
    dense_xyh: np.ndarray
    """(N+1, 3) states at t = 0, Δt, ..., horizon."""
    velocity_mps: np.ndarray
    """(N+1, 2) velocities in the ego frame."""
    accel_mps2: np.ndarray
    """(N+1, 2) accelerations in the ego frame."""
    status: QPStatus
    """The last solve's status."""
    success: bool
    """A QP was solved and `xyh` is its solution."""
    comfort_ok: bool
    """`dense_xyh` (history prepended where given) is strictly inside every comfort bound."""
    comfort: dict[str, float]
    """`solvers.comfort.comfort_metrics` of `dense_xyh` (history prepended where given)."""
    iterations: int
    """Solver iterations summed over passes (-1 if the back end does not report them)."""
    passes: int
    closed_form_passes: int
    """Passes whose unconstrained optimum met every row, taken without the back end."""
    solve_time_s: float
    """Solver time summed over passes (see `solvers.backends.BackendSolution`)."""
    wall_time_s: float
    """Wall time of the whole `smooth` call."""
    objective: float
    """The QP's cost at the returned pass (sum of squares, soft penalty included)."""
    max_violation: float
    """Largest violation of a hard row (no reversing, m/s) of the returned pass."""
    soft_violation: float
    """Largest violation of a soft row (comfort, corridor) as a fraction of its bound: 0 when
    the QP met every row, > 0 for a best-effort answer."""
    backend: str


@dataclass(frozen=True)
class _Pass:
    """One solved pass: the QP point, its trajectory and the exact comfort check."""

    frame: Frame
    """The frame the pass's deviations are about."""
    signals: np.ndarray | None
    """(2, 3, K), None: the frame's own trajectory (all deviations 0)."""
    free: np.ndarray | None
    """The condensed QP's variables (free accelerations), None: the frame's own trajectory."""
    comp: Composition
    series: np.ndarray
    """(H + K, 7) `series_from_raw` of the history-prepended trajectory."""
    metrics: dict[str, float]
    bad: list[str]
    """The metrics outside their bounds (history included)."""
    pending: list[str]
    """The metrics outside their bounds at or after t0: what another pass can still mend."""
    excess: float
    """Σ over the `pending` metrics of the relative excess beyond the bound, at or after t0 (0:
    comfortable there)."""


class _Mode:
    """The QP and its persistent back end for one history length (0: no history): the metric's
    rows near t0 depend on the samples before it, so each length has its own constant matrices."""

    def __init__(self, smoother: "KinematicSmoother", n_history: int):
        cfg, b, k = smoother.config, smoother.bounds, smoother._k
        self.n_history = n_history
        ops = comfort_operators(n_history + k, cfg.dt_s)
        future = slice(n_history, n_history + k)
        accel = (ops.accel_smooth @ ops.second)[future, future]
        jerk = (ops.jerk_of_raw @ ops.second)[future, future]
        every, later = np.arange(k), np.arange(1, k)
        unit = np.eye(k)[1:]
        comfort, corridor = cfg.comfort_weight, cfg.corridor_weight
        specs = [
            GroupSpec("corridor_lon", LON, "pos", unit, later, corridor, cfg.corridor_lon_m),
            GroupSpec("progress", LON, "vel", unit, later, 0.0, 1.0),
            GroupSpec("lon_accel", LON, "pos", accel, every, comfort, b.lon_accel_max_mps2),
            GroupSpec("lon_jerk", LON, "pos", jerk, every, comfort, b.lon_jerk_mps3),
            GroupSpec("corridor_lat", LAT, "pos", unit, later, corridor, cfg.corridor_lat_m),
            GroupSpec("lat_accel", LAT, "pos", accel, every, comfort, b.lat_accel_mps2),
            GroupSpec("lat_jerk", LAT, "pos", jerk, every, comfort, b.jerk_mps3),
            GroupSpec("sideslip", LAT, "vel", unit, later, comfort, _SPEED_NOMINAL_MPS * cfg.max_slip),
            GroupSpec("yaw_rate", LAT, "vel", ops.yaw_rate[future, future], every, comfort,
                      b.yaw_rate_radps * _SPEED_NOMINAL_MPS),
            GroupSpec("yaw_accel", LAT, "vel", ops.yaw_accel[future, future], every, comfort,
                      b.yaw_accel_radps2 * _SPEED_NOMINAL_MPS),
        ]
        self.qp = qp = ComfortQP(cfg.steps, cfg.dt_s, cfg.w_ref, cfg.w_acc, cfg.w_jerk, specs)
        self.metric_ops = kernels.metric_operators(n_history + k, cfg.dt_s)
        self.backend = make_backend(cfg.backend, qp, cfg.osqp, cfg.daqp, cfg.backend_eps)
        g = qp.groups
        m = smoother._margin
        lo, hi = np.empty(qp.m), np.empty(qp.m)
        for name, bound in (("corridor_lon", cfg.corridor_lon_m), ("corridor_lat", cfg.corridor_lat_m),
                            ("lon_jerk", m.lon_jerk_mps3), ("lat_accel", m.lat_accel_mps2),
                            ("lat_jerk", smoother._lat_jerk), ("yaw_rate", m.yaw_rate_radps),
                            ("yaw_accel", m.yaw_accel_radps2)):
            lo[g[name].rows], hi[g[name].rows] = -bound, bound
        lo[g["progress"].rows], hi[g["progress"].rows] = 0.0, np.inf
        lo[g["sideslip"].rows], hi[g["sideslip"].rows] = -1.0, 1.0  # × the per-pass slip speed
        self.lower, self.upper = lo, hi
        """Row bounds on the exact quantities; the lon. acceleration's are set per call."""
        self.lon_accel = g["lon_accel"].rows
        self.sideslip = g["sideslip"].rows
        self.yaw = slice(g["yaw_rate"].rows.start, g["yaw_accel"].rows.stop)
        """Both yaw groups (adjacent, K rows each): their bounds scale with the heading gain."""


class KinematicSmoother:
    """Smooths (x, y, heading) trajectories for comfort; see the module docstring for the QP.

    `bounds` are the EPDMS HC bounds to meet (the planner passes its scoring config's); the
    QP's rows use them × ``config.comfort_margin``. One instance holds the back end's
    persistent solver (one per history length seen) and its warm start, so it is not
    thread-safe.
    """

    def __init__(self, config: SmootherConfig | None = None, bounds: ComfortBounds = ComfortBounds()):
        self.config = cfg = config or SmootherConfig()
        self.bounds = bounds
        self._k = k = cfg.steps + 1
        self._margin = m = bounds.scaled(cfg.comfort_margin)
        self._lat_jerk = float(np.sqrt(max(m.jerk_mps3**2 - m.lon_jerk_mps3**2, 0.0)))
        self._t = np.arange(k) * cfg.dt_s
        self._modes: dict[int, _Mode] = {}
        gradient = comfort_operators(k, cfg.dt_s).gradient
        self._mode(0)
        qp = self._modes[0].qp
        self._base = BaseFit(qp.pos_map, qp.vel_map, gradient, cfg.dt_s, cfg.w_ref, cfg.w_acc * cfg.base_smoothing,
                             cfg.w_jerk * cfg.base_smoothing, cfg.heading_speed_floor_mps)

    # ----- public -------------------------------------------------------------------------
    @property
    def margin_bounds(self) -> ComfortBounds:
        """The bounds the QP's comfort rows aim at: `bounds` × ``config.comfort_margin``."""
        return self._margin

    @property
    def qp(self) -> ComfortQP:
        """The QP of calls without history (its matrices are those of every such call)."""
        return self._modes[0].qp

    def reset(self) -> None:
        """Drop the back ends' warm starts (the next call sets the solver up again)."""
        for mode in self._modes.values():
            mode.backend.reset()

    def smooth(self, xyh: np.ndarray, ego: InitialState, dt_s: float | None = None) -> SmoothResult:
        """Smooth `xyh`: (M, 3) poses at dt_s, 2·dt_s, ..., horizon (dt_s defaults to horizon / M,
        so 8 poses mean 0.5 s and 40 poses 0.1 s). Always returns a smooth trajectory that
        starts exactly in `ego`; `comfort_ok` says whether it meets the bounds."""
        start = time.perf_counter()
        cfg = self.config
        poses, step = check_poses(xyh, dt_s, cfg.horizon_s, cfg.dt_s)
        turn = ego.heading_rad
        history = ego.history_xyh
        if turn:
            poses, history = _rotated(poses, -turn), None if history is None else _rotated(history, -turn)
        mode = self._mode(0 if history is None else len(history))
        rotated_ego = InitialState(ego.speed_mps, ego.accel_mps2) if turn else ego  # heading 0 in the start frame
        ref_xy, ref_heading = dense_reference(poses, step, rotated_ego, cfg.dt_s)
        frame = self._base.frame(ref_xy, ref_heading, ego.speed_mps, ego.accel_mps2)
        lower, upper = mode.lower.copy(), mode.upper.copy()
        lower[mode.lon_accel], upper[mode.lon_accel] = self._lon_accel_bounds(ego.accel_mps2)
        scales = np.ones(mode.qp.m)
        lin = self._evaluate(mode, frame, None, history)
        best, best_vectors, status = None, None, QPStatus.UNSOLVED
        iterations, solve_time_s, passes, closed = 0, 0.0, 0, 0
        for passes in range(1, cfg.max_passes + 1):
            vectors = self._vectors(mode, lin, lower * scales, upper * scales)
            if passes > 1 and not _usable(*vectors[:3]):  # the first pass is about the base: always sane
                break
            sol, in_closed_form = self._solve(mode, *vectors[:3])
            closed += in_closed_form
            iterations = -1 if min(iterations, sol.iterations) < 0 else iterations + sol.iterations
            solve_time_s += sol.solve_time_s
            status = sol.status
            if sol.accel is None:
                break
            current = self._evaluate(mode, lin.frame, sol.accel, history)
            if best is None or current.excess <= best.excess:
                best, best_vectors = current, vectors
            if not current.pending or not self._tighten(mode, scales, current):
                break
            if current is best and current.excess < lin.excess:  # work about it, in its own frame
                lin = self._evaluate(mode, self._frame_along(current, ref_xy, ref_heading), None, history)
            else:
                lin = current
        success = best is not None
        if not success:
            best, best_vectors = lin, self._vectors(mode, lin, lower * scales, upper * scales)
        return self._result(mode, best, best_vectors, step, turn, status, success, iterations, passes, closed,
                            solve_time_s, start)

    # ----- pieces -------------------------------------------------------------------------
    def _mode(self, n_history: int) -> _Mode:
        mode = self._modes.get(n_history)
        if mode is None:
            mode = self._modes[n_history] = _Mode(self, n_history)
        return mode

    def _solve(self, mode: _Mode, f: np.ndarray, lower: np.ndarray, upper: np.ndarray
               ) -> tuple[BackendSolution, bool]:
        """One pass's QP, and whether it was solved in closed form (no row binds: 0 iterations)
        rather than by the back end."""
        if self.config.closed_form:
            start = time.perf_counter()
            free = mode.qp.closed_form(f, lower, upper)
            if free is not None:
                return BackendSolution(mode.qp.accel_of(free), QPStatus.SOLVED, 0, time.perf_counter() - start), True
        return mode.backend.solve(f, lower, upper), False

    def _lon_accel_bounds(self, accel_mps2: float) -> tuple[np.ndarray, np.ndarray]:
        """m·[a_min, a_max], widened at the start to reach a₀ at the jerk limit, within the
        EPDMS bound."""
        m, b = self._margin, self.bounds
        hi = np.minimum(np.maximum(m.lon_accel_max_mps2, accel_mps2 - m.lon_jerk_mps3 * self._t),
                        b.lon_accel_max_mps2 * _STRICT)
        lo = np.maximum(np.minimum(m.lon_accel_min_mps2, accel_mps2 + m.lon_jerk_mps3 * self._t),
                        b.lon_accel_min_mps2 * _STRICT)
        return lo, hi

    def _evaluate(self, mode: _Mode, frame: Frame, accel: np.ndarray | None, history: np.ndarray | None) -> _Pass:
        """Compose the QP's accelerations ((K, 2), None: the base) with the frame and run the
        exact comfort check (history first; `solvers.kernels.comfort_check`)."""
        signals = None if accel is None else mode.qp.signals(accel)
        comp = self._base.compose(frame, signals)
        series, everywhere, future = kernels.comfort_check(mode.metric_ops.matrices, mode.metric_ops.band,
                                                            _NO_HISTORY if history is None else history, comp.xy,
                                                            comp.heading)
        metrics = dict(zip(kernels.METRICS, everywhere.tolist()))
        bad = comfort_violations(metrics, self.bounds)
        future = metrics if history is None else dict(zip(kernels.METRICS, future.tolist()))
        pending = bad if history is None else comfort_violations(future, self.bounds)
        excess = sum(max(0.0, future[name] / getattr(self.bounds, name) - 1.0) for name in pending)
        free = None if accel is None else mode.qp.free_of(accel)
        return _Pass(frame, signals, free, comp, series, metrics, bad, pending, excess)

    def _frame_along(self, solved: _Pass, ref_xy: np.ndarray, ref_heading: np.ndarray) -> Frame:
        """The frame of a solved pass's trajectory: the next pass works about it, so its
        deviations stay small and the frame-turn terms its rows leave out stay small too."""
        comp, frame = solved.comp, solved.frame
        velocity = comp.world(frame, two_columns(comp.v_lon, comp.v_lat))
        return self._base.frame_along(comp.xy, velocity, comp.world(frame, comp.accel_frame), ref_xy, ref_heading)

    def _vectors(self, mode: _Mode, lin: _Pass, lo: np.ndarray, hi: np.ndarray):
        """(f, l, u, acceleration offsets) of a pass linearised at `lin`: each row bounds
        its quantity's value at `lin` plus the row's change from `lin`."""
        qp, h = mode.qp, mode.n_history
        comp, series, frame = lin.comp, lin.series, lin.frame
        if lin.signals is None:
            pos, offset, rows = np.zeros((2, self._k)), comp.accel_frame, np.zeros(qp.m)
        else:
            pos = lin.signals[:, 0]
            offset, rows = comp.accel_frame - lin.signals[:, 2].T, qp.row_values(lin.free)
        future = series[h:]
        value = np.concatenate([
            pos[LON, 1:] - frame.ref_dev[1:, 0], comp.v_lon[1:], future[:, 0], future[:, 3],
            pos[LAT, 1:] - frame.ref_dev[1:, 1], future[:, 1], future[:, _LAT_JERK], comp.v_lat[1:], future[:, 4],
            future[:, 5]])
        slip = self.config.max_slip * (np.maximum(comp.v_lon[1:], 0.0) + _SLIP_SPEED_MPS)
        lower, upper = kernels.row_bounds(value, lo, hi, qp.inv_nominal, rows, mode.sideslip.start, slip,
                                          mode.yaw.start, comp.heading_gain)
        return qp.linear_cost(frame.ref_dev, offset), lower, upper, offset

    def _tighten(self, mode: _Mode, scales: np.ndarray, current: _Pass) -> bool:
        """Scale down the rows of each failing metric near its failing samples at or after t0;
        False when there are none (the failure is in the recorded past alone)."""
        changed = False
        for name in current.pending:
            values = current.series[:, _COLUMN[name]]
            bound = getattr(self.bounds, name)
            ratio = np.abs(values) / bound if name in ABS_METRICS else values / bound
            failing = np.flatnonzero(ratio[mode.n_history:] >= 1.0) + mode.n_history
            if not len(failing):
                continue
            samples, factors = failing - mode.n_history, self.config.tighten / ratio[failing]
            for group in _TIGHTEN[name]:
                g = mode.qp.groups[group]
                near = np.abs(g.samples[:, None] - samples[None, :]) <= _RADIUS[name]
                factor = np.min(np.where(near, factors[None, :], 1.0), axis=1)
                if np.any(factor < 1.0):
                    scales[g.rows] *= factor
                    changed = True
        return changed

    def _result(self, mode: _Mode, best: _Pass, vectors, step: int, turn: float, status: QPStatus,
                success: bool, iterations: int, passes: int, closed: int, solve_time_s: float,
                start: float) -> SmoothResult:
        _, lower, upper, offset = vectors
        qp, comp, frame = mode.qp, best.comp, best.frame
        signals = np.zeros((2, 3, self._k)) if best.signals is None else best.signals
        rows = np.zeros(qp.m) if best.free is None else qp.row_values(best.free)
        excess, hard_violation, soft_violation = kernels.row_excess(rows, lower, upper, qp.soft)
        xy, heading = comp.xy, comp.heading
        velocity = comp.world(frame, two_columns(comp.v_lon, comp.v_lat))
        accel = comp.world(frame, comp.accel_frame)
        if turn:
            xy, velocity, accel, heading = (_rotated_xy(xy, turn), _rotated_xy(velocity, turn),
                                            _rotated_xy(accel, turn), heading + turn)
        dense = np.empty((self._k, 3))
        dense[:, :2], dense[:, 2] = xy, wrap_angle(heading)
        return SmoothResult(
            xyh=dense[step::step].copy(),
            dense_xyh=dense,
            velocity_mps=velocity,
            accel_mps2=accel,
            status=status,
            success=success,
            comfort_ok=not best.bad,
            comfort=best.metrics,
            iterations=iterations,
            passes=passes,
            closed_form_passes=closed,
            solve_time_s=solve_time_s,
            wall_time_s=time.perf_counter() - start,
            objective=qp.objective(signals, frame.ref_dev, offset, excess),
            max_violation=hard_violation,
            soft_violation=soft_violation,
            backend=mode.backend.name,
        )


def _usable(f: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> bool:
    """The QP's vectors are ordered and finite (a bound may be infinite) and inside what solvers read
    as finite: a pass about a wild point stops the passes instead."""
    size = np.abs(np.concatenate([f, lower, upper]))
    with np.errstate(invalid="ignore"):
        return bool(np.all(lower <= upper) and np.all((size < _HUGE) | (size == np.inf)) and np.all(np.isfinite(f)))


def _rotated_xy(xy: np.ndarray, angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return two_columns(c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1])


def _rotated(xyh: np.ndarray, angle_rad: float) -> np.ndarray:
    """Poses rotated by `angle_rad` about the origin."""
    return np.column_stack([_rotated_xy(xyh[:, :2], angle_rad), xyh[:, 2] + angle_rad])
