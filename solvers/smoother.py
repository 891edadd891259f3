r"""Comfort smoother: a QP on a planned trajectory, solved by a persistent, warm OSQP.

The planner's last stage polishes the chosen trajectory so that it passes the EPDMS comfort
check (HC) while staying inside a small corridor around it, so the smoothing cannot undo what
the scorer chose.

Model
-----
Samples ``t_k = kΔt``, ``k = 0..N`` (Δt = 0.1 s, N = 40). Per sample the QP has the position
``p_k``, velocity ``v_k`` and acceleration ``a_k`` (each (x, y), ego frame at t0): 6(N+1)
variables, tied by piecewise-constant jerk between samples::

    p_{k+1} = p_k + Δt v_k + Δt² (a_k/3 + a_{k+1}/6),    v_{k+1} = v_k + Δt (a_k + a_{k+1})/2

(positions only, with acceleration and jerk as differences of positions, is the same problem
but its chained difference rows slow OSQP's ADMM to thousands of iterations; this form keeps
every comfort row to 2-6 entries.) The QP's unknowns are the deviations ``e = z − z_ref`` from
the reference and its derivatives, which keeps every row value of order one.

*Reference.* The input poses (8 at 0.5 s, or 40 at 0.1 s) and the start (0, 0, ψ₀) give
``p_ref`` (cubic spline in time through the positions, initial slope ``v₀(cos ψ₀, sin ψ₀)``,
not-a-knot at the end) and ``ψ_ref`` (cubic spline of the unwrapped headings). Comfort rows are
linearised around a heading ψ_k (ψ_ref in the first pass) with axes ``t_k = (cos ψ_k, sin ψ_k)``,
``n_k = (−sin ψ_k, cos ψ_k)``; the corridor and progress rows use ψ_ref's axes.

*Cost* (P constant; only q changes between calls)::

    J = w_ref Σ_k ‖p_k − p_ref,k‖² + w_acc Σ_k ‖a_k‖² + w_jerk Σ_k ‖(a_{k+1} − a_k)/Δt‖²

*Constraints*, with the EPDMS bounds scaled by the comfort margin m::

    initial state   p_0 = 0,  v_0 = v₀ t_0,  t_0·a_0 = a₀           (lateral a_0 free)
    corridor        |t_ref,k·(p_k − p_ref,k)| ≤ r_lon,  |n_ref,k·(p_k − p_ref,k)| ≤ r_lat
    progress        t_ref,k·v_k ≥ 0                                  (no reversing)
    acceleration    lo_k ≤ t_k·a_k ≤ hi_k,  |n_k·a_k| ≤ m·a_lat
    jerk            |Δ(t_k·a_k)|/Δt ≤ m·J_lon,  |Δ(n_k·a_k)|/Δt ≤ m·√(J² − J_lon²)
    yaw             ψ_out,k ≈ ψ_k + δ_k,  δ_k = n_k·v_k / hypot(ū_k, v_floor)
                    |Δψ_out|/Δt ≤ m·ω,  |Δ²ψ_out|/Δt² ≤ m·ω̇

``[lo_k, hi_k]`` is ``m·[a_min, a_max]`` widened at the start to reach a measured a₀ outside it
at the jerk limit, never beyond the EPDMS bound (an a₀ outside that bound is refused before any
solve). The (lon, lat) jerk box bounds the derivative of the acceleration magnitude by J. The
projections use each sample's axes, so the jerk rows include the turning of the axes. ū_k is
the longitudinal speed of the linearisation (the reference's in the first pass).

The HC metric filters with Savitzky-Golay windows; inside the series those filters are weighted
means of the stencils above, but at the ends (`savgol_filter`'s polynomial extrapolation) they
can exceed them by up to 2.4×. Where a metric row amplifies by more than 5% (jerk: 5 samples
at the start, 4 at the end; yaw rate and yaw acceleration: 2 at each end), the strict passes
also carry the metric's own row, linearised the same way. Those dense rows slow ADMM by about
half, so the first pass goes without them.

*Output.* The positions at the input's sampling; heading
``ψ_out,k = ψ_k + atan2(n_k·v_k, hypot(t_k·v_k, v_floor))``: the direction of the velocity
well above v_floor, bending smoothly back to the linearisation (reference) heading as the speed
goes to 0 (a smooth floor, so that the linearised yaw rows stay accurate at low speed).

Each solve is checked with `solvers.comfort` on the 41 output states. A failed check starts
a strict pass (up to ``max_passes`` in all) with the comfort rows relinearised around the
previous pass. An infeasible or failed QP returns the input unchanged with the solver's status; no
result is NaN. Where OSQP stops without a solution and without proving infeasibility (maximum
iterations), or where its polishing failed and the initial state, the corridor or no-reversing
is off by more than ``hard_tol``, the pass is solved again by ``fallback_backend`` (an
interior-point method through qpsolvers, accurate to ``backend_eps``).

Warm path: the sparsity of P and A is fixed at construction (one OSQP workspace for the first
pass, one for the strict passes); each solve does one ``OSQP.update(q=, l=, u=, Ax=)`` and
starts from the previous solution and duals when that solution lies within the corridor
half-width of the new reference (a similar problem, e.g. a re-plan), else from the reference
(e = 0) and zero duals.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from solvers.comfort import ComfortBounds, comfort_metrics, comfort_operators, within_comfort
from solvers.config import SmootherConfig
from solvers.qp import OsqpWorkspace, QPResult, QPStatus, solve_qp_qpsolvers, tolerance_settings, upper_triangle
from solvers.trajectory import InitialState, check_poses, dense_reference, wrap_angle

__all__ = ["SmoothResult", "KinematicSmoother"]

_STRICT = 1.0 - 1e-3
"""Bounds that must hold strictly are applied at this fraction of themselves."""
_EDGE_AMPLIFICATION = 1.05
"""Metric rows that exceed the stencil bounds by more than this get their own QP row."""


@dataclass(frozen=True)
class SmoothResult:
    """Output of `KinematicSmoother.smooth`."""

    xyh: np.ndarray
    """(M, 3) (x_m, y_m, heading_rad) at the input's times: smoothed if `success`, else the
    input itself."""
    dense_xyh: np.ndarray
    """(N+1, 3) states at t = 0, Δt, ..., horizon: smoothed if `success`, else the reference."""
    velocity_mps: np.ndarray
    """(N+1, 2) velocities in the ego frame: the QP's if `success`, else the reference's."""
    accel_mps2: np.ndarray
    """(N+1, 2) accelerations in the ego frame: the QP's if `success`, else the reference's."""
    status: QPStatus
    success: bool
    """A QP was solved and `xyh` is its solution."""
    comfort_ok: bool
    """`dense_xyh` is strictly inside every EPDMS comfort bound."""
    comfort: dict[str, float]
    """`solvers.comfort.comfort_metrics` of `dense_xyh`."""
    iterations: int
    """Solver iterations summed over passes (-1 if the back end does not report them)."""
    passes: int
    solve_time_s: float
    """Solver time summed over passes (OSQP: its own run time, update and polish included;
    qpsolvers: the wall time of its call)."""
    wall_time_s: float
    """Wall time of the whole `smooth` call."""
    objective: float
    """J at `dense_xyh` (NaN unless `success`)."""
    max_violation: float
    """Largest constraint violation of the returned solution (NaN unless `success`)."""
    backend: str
    """The back end that produced the solution ("osqp+clarabel": OSQP's pass re-solved by the
    fallback)."""


def _position_map(k: int, dt_s: float) -> np.ndarray:
    """(k, k) map from knot accelerations to positions of the piecewise-constant-jerk model
    started at rest at the origin."""
    out = np.zeros((k, k))
    for j in range(k):
        accel = np.zeros(k)
        accel[j] = 1.0
        pos = vel = 0.0
        for i in range(k - 1):
            pos = pos + vel * dt_s + (accel[i] / 3.0 + accel[i + 1] / 6.0) * dt_s**2
            vel = vel + 0.5 * (accel[i] + accel[i + 1]) * dt_s
            out[i + 1, j] = pos
    return out


def _amplification(derivative_filter: np.ndarray, order: int, dt_s: float) -> np.ndarray:
    """Per row, the largest |filter @ x| over series whose order-th differences / dt**order are
    at most 1 (a row that annihilates polynomials below `order` is a weighted sum of them)."""
    weights = derivative_filter
    for _ in range(order):
        weights = np.cumsum(weights, axis=1)[:, :-1] * dt_s
    return np.abs(weights).sum(axis=1)


class _Layout:
    """Column indices of the QP variables: x, y, vx, vy, ax, ay, each over k = 0..N."""

    def __init__(self, k: int):
        self.k = k
        self.x, self.y, self.vx, self.vy, self.ax, self.ay = (np.arange(k) + i * k for i in range(6))
        self.n_vars = 6 * k

    def stack(self, xy: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> np.ndarray:
        return np.concatenate([xy.T.reshape(-1), vel.T.reshape(-1), acc.T.reshape(-1)])

    def unstack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        parts = z.reshape(6, self.k)
        return parts[0:2].T, parts[2:4].T, parts[4:6].T


class _Rows:
    """Constraint rows as COO triplets with bounds, added block by block."""

    def __init__(self):
        self.rows, self.cols, self.vals, self.lower, self.upper = [], [], [], [], []
        self.hard: list[np.ndarray] = []
        self.count = 0

    def block(self, terms, lower, upper, hard: bool = False) -> None:
        """Stencil rows: `terms` are (cols, vals) pairs of the block's length. `hard` rows (the
        initial state, the corridor, no reversing) must hold to `hard_tol`."""
        size = len(terms[0][0])
        index = np.arange(self.count, self.count + size)
        for cols, vals in terms:
            self.rows.append(index)
            self.cols.append(cols)
            self.vals.append(_filled(vals, size))
        self.hard.append(np.full(size, hard))
        self._bounds(size, lower, upper)

    def dense(self, terms, mask: np.ndarray, lower, upper) -> None:
        """Matrix rows: `terms` are (cols (K,), matrix (R, K)) pairs, kept where `mask` is True."""
        rows, idx = np.nonzero(mask)
        for cols, matrix in terms:
            self.rows.append(rows + self.count)
            self.cols.append(cols[idx])
            self.vals.append(matrix[rows, idx])
        self.hard.append(np.zeros(mask.shape[0], dtype=bool))
        self._bounds(mask.shape[0], lower, upper)

    def _bounds(self, size: int, lower, upper) -> None:
        self.lower.append(_filled(lower, size))
        self.upper.append(_filled(upper, size))
        self.count += size


def _filled(value, size: int) -> np.ndarray:
    """`value` as a float array of `size` (a scalar repeated)."""
    if np.ndim(value) == 0:
        return np.full(size, float(value))
    return np.asarray(value, dtype=np.float64)


class _Pattern:
    """A fixed csc sparsity pattern for one row set, with its OSQP workspace."""

    def __init__(self, rows: _Rows, n_vars: int):
        r, c = np.concatenate(rows.rows), np.concatenate(rows.cols)
        if len(np.unique(r * n_vars + c)) != len(r):
            raise AssertionError("duplicate (row, col) entries in the constraint layout")
        self.shape = (rows.count, n_vars)
        self.perm = np.lexsort((r, c))
        self.indices = r[self.perm]
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(c, minlength=n_vars))])
        self.hard = np.concatenate(rows.hard)
        self.workspace: OsqpWorkspace | None = None

    def matrix(self, rows: _Rows) -> sp.csc_matrix:
        data = np.concatenate(rows.vals)[self.perm]
        return sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)


class KinematicSmoother:
    """Smooths (x, y, heading) trajectories for comfort; see the module docstring for the QP.

    One instance holds two OSQP workspaces (first pass, strict passes; each set up on first use)
    and the last solution for warm starts, so it is not thread-safe. ``config.backend`` other
    than "osqp" solves the same QP through qpsolvers, with a fresh solver per call.
    """

    def __init__(self, config: SmootherConfig | None = None, bounds: ComfortBounds = ComfortBounds()):
        self.config = cfg = config or SmootherConfig()
        self.bounds = bounds
        self._n = n = cfg.steps
        self._k = k = n + 1
        self._lay = lay = _Layout(k)
        dt = cfg.dt_s
        ops = comfort_operators(k, dt)
        self._grad = ops.gradient
        self._margin = margin = bounds.scaled(cfg.comfort_margin)
        self._lat_jerk_mps3 = float(np.sqrt(max(margin.jerk_mps3**2 - margin.lon_jerk_mps3**2, 0.0)))
        # Metric rows at the series ends (see the module docstring). The metric's raw
        # acceleration is `raw_accel @ a` for the model's accelerations a (exact: the positions
        # are the piecewise-cubic integral of a), its jerk `jerk_filter @ raw acceleration`.
        self._raw_accel = ops.gradient @ ops.gradient @ _position_map(k, dt)
        jerk_filter = ops.jerk @ ops.accel_smooth
        edge = _amplification(jerk_filter @ self._raw_accel, 1, dt) > _EDGE_AMPLIFICATION
        self._jerk_edge = jerk_filter[edge]
        self._jerk_edge_mask = (np.abs(self._jerk_edge) @ np.abs(self._raw_accel)) > 0.0
        self._yaw_edges = []
        for op, order, bound in ((ops.yaw_rate, 1, margin.yaw_rate_radps),
                                 (ops.yaw_accel, 2, margin.yaw_accel_radps2)):
            rows = op[_amplification(op, order, dt) > _EDGE_AMPLIFICATION]
            self._yaw_edges.append((rows, rows != 0.0, bound))
        self._P = self._hessian()
        self._P_upper = upper_triangle(self._P)
        # Fixed sparsity per row set (fast first pass, strict later passes): the structure
        # for generic headings and speeds, so that a value that happens to be 0 keeps its slot.
        rng = np.random.default_rng(0)
        generic = (rng.uniform(-np.pi, np.pi, k), rng.uniform(-np.pi, np.pi, k), rng.uniform(0.1, 1.0, k),
                   np.zeros((k, 2)), InitialState(1.0, 0.0))
        self._last_z: np.ndarray | None = None
        self._patterns = {strict: _Pattern(self._rows(*generic, strict=strict), lay.n_vars)
                          for strict in (False, True)}

    # ----- public -------------------------------------------------------------------------
    def shape(self, strict: bool = False) -> tuple[int, int]:
        """(constraints, variables) of the first-pass QP, or of the strict later passes."""
        return self._patterns[strict].shape

    def reset(self) -> None:
        """Drop the OSQP workspaces and their warm starts (the next call sets OSQP up again)."""
        self._last_z = None
        for pattern in self._patterns.values():
            pattern.workspace = None

    def smooth(self, xyh: np.ndarray, ego: InitialState, dt_s: float | None = None) -> SmoothResult:
        """Smooth `xyh`: (M, 3) poses at dt_s, 2·dt_s, ..., horizon (dt_s defaults to horizon / M,
        so 8 poses mean 0.5 s and 40 poses 0.1 s).

        Returns the smoothed poses at the same times, or the input unchanged with a status that
        says why (infeasible, failed, or an initial state outside the hard bounds).
        """
        start = time.perf_counter()
        cfg, lay = self.config, self._lay
        poses, step = check_poses(xyh, dt_s, cfg.horizon_s, cfg.dt_s)
        ref_xy, ref_heading = dense_reference(poses, step, ego, cfg.dt_s)
        ref_vel = self._grad @ ref_xy
        z_ref = lay.stack(ref_xy, ref_vel, self._grad @ ref_vel)
        if not self.bounds.lon_accel_min_mps2 * _STRICT < ego.accel_mps2 < self.bounds.lon_accel_max_mps2 * _STRICT:
            return self._unchanged(xyh, ref_xy, ref_heading, QPStatus.INITIAL_STATE_INFEASIBLE, 0, 0, 0.0, start)
        q = self._P @ z_ref + self._q(ref_xy)
        lin_heading, inv_speed = ref_heading, self._inverse_speed(ref_vel, ref_heading)
        e_start, use_duals = self._primal_start(z_ref)
        best = None
        iterations, solve_time_s, status, passes = 0, 0.0, QPStatus.UNSOLVED, 0
        for passes in range(1, cfg.max_passes + 1):
            strict = passes > 1
            A, l, u = self._constraints(ref_xy, ref_heading, lin_heading, inv_speed, ego, strict)
            offset = A @ z_ref
            result, violation = self._solve(A, q, l - offset, u - offset, e_start, use_duals,
                                            self._patterns[strict])
            iterations = -1 if min(iterations, result.iterations) < 0 else iterations + result.iterations
            solve_time_s += result.solve_time_s
            status = result.status
            if result.x is None:
                break
            z = z_ref + result.x
            xy, vel, acc = lay.unstack(z)
            heading = self._output_heading(vel, lin_heading)
            metrics = comfort_metrics(xy, heading, cfg.dt_s)
            ok = within_comfort(metrics, self.bounds)
            best = (xy, vel, acc, heading, metrics, ok, self._cost(xy, acc, ref_xy), violation, status,
                    result.backend)
            self._last_z = z
            if ok:
                break
            lin_heading = heading
            inv_speed = self._inverse_speed(vel, heading)
            e_start, use_duals = result.x, False
        if best is None:
            return self._unchanged(xyh, ref_xy, ref_heading, status, iterations, passes, solve_time_s, start)
        xy, vel, acc, heading, metrics, ok, objective, violation, best_status, backend = best
        dense = np.column_stack([xy, wrap_angle(heading)])
        return SmoothResult(dense[step::step].copy(), dense, vel.copy(), acc.copy(), best_status, True, ok,
                            metrics, iterations, passes, solve_time_s, time.perf_counter() - start, objective,
                            violation, backend)

    # ----- pieces -------------------------------------------------------------------------
    def _primal_start(self, z_ref: np.ndarray) -> tuple[np.ndarray, bool]:
        """Warm start of the first pass: the previous solution and its duals when that solution
        lies within the corridor half-width of this reference everywhere (a similar problem,
        e.g. a re-plan); else the reference itself (e = 0) and zero duals, since the duals of an
        unrelated problem slow OSQP down rather than help."""
        zero = np.zeros(self._lay.n_vars)
        if self._last_z is None or not self.config.osqp.warm_starting:
            return zero, False
        start = self._last_z - z_ref
        if np.max(np.hypot(start[self._lay.x], start[self._lay.y])) > self.config.corridor_lat_m:
            return zero, False
        return start, True

    def _unchanged(self, xyh, ref_xy, ref_heading, status, iterations, passes, solve_time_s, start):
        metrics = comfort_metrics(ref_xy, ref_heading, self.config.dt_s)
        vel = self._grad @ ref_xy
        return SmoothResult(np.array(xyh, dtype=np.float64), np.column_stack([ref_xy, wrap_angle(ref_heading)]),
                            vel, self._grad @ vel, status, False, within_comfort(metrics, self.bounds), metrics,
                            iterations, passes, solve_time_s, time.perf_counter() - start, float("nan"),
                            float("nan"), self.config.backend)

    def _inverse_speed(self, vel: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """1 / hypot(max(speed along `heading`, 0), v_floor): d δ / d(n·v) at `vel`."""
        lon = np.cos(heading) * vel[:, 0] + np.sin(heading) * vel[:, 1]
        return 1.0 / np.hypot(np.maximum(lon, 0.0), self.config.heading_speed_floor_mps)

    def _output_heading(self, vel: np.ndarray, lin_heading: np.ndarray) -> np.ndarray:
        """ψ_k + atan2(n_k·v_k, hypot(max(t_k·v_k, 0), v_floor)) (unwrapped)."""
        c, s = np.cos(lin_heading), np.sin(lin_heading)
        lon = c * vel[:, 0] + s * vel[:, 1]
        lat = -s * vel[:, 0] + c * vel[:, 1]
        return lin_heading + np.arctan2(lat, np.hypot(np.maximum(lon, 0.0), self.config.heading_speed_floor_mps))

    def _cost(self, xy: np.ndarray, acc: np.ndarray, ref_xy: np.ndarray) -> float:
        """J of the module docstring."""
        cfg = self.config
        jerk = np.diff(acc, axis=0) / cfg.dt_s
        return float(cfg.w_ref * np.sum((xy - ref_xy) ** 2) + cfg.w_acc * np.sum(acc**2)
                     + cfg.w_jerk * np.sum(jerk**2))

    def _hessian(self) -> sp.csc_matrix:
        """P of J over z = (x, y, vx, vy, ax, ay)."""
        cfg, k = self.config, self._k
        diff = np.diff(np.eye(k), axis=0) / cfg.dt_s
        acc_block = cfg.w_acc * np.eye(k) + cfg.w_jerk * diff.T @ diff
        blocks = [cfg.w_ref * np.eye(k)] * 2 + [np.zeros((k, k))] * 2 + [acc_block] * 2
        return sp.csc_matrix(2.0 * sp.block_diag(blocks).toarray())

    def _q(self, ref_xy: np.ndarray) -> np.ndarray:
        q = np.zeros(self._lay.n_vars)
        q[self._lay.x] = -2.0 * self.config.w_ref * ref_xy[:, 0]
        q[self._lay.y] = -2.0 * self.config.w_ref * ref_xy[:, 1]
        return q

    def _rows(self, lin_heading: np.ndarray, ref_heading: np.ndarray, inv_speed: np.ndarray,
              ref_xy: np.ndarray, ego: InitialState, strict: bool) -> _Rows:
        """The constraint rows of the module docstring in absolute variables z; `strict` adds
        the metric's own rows at the series ends."""
        cfg, lay, n, m, b = self.config, self._lay, self._n, self._margin, self.bounds
        dt = cfg.dt_s
        c, s = np.cos(lin_heading), np.sin(lin_heading)
        cr, sr = np.cos(ref_heading), np.sin(ref_heading)
        c0, s0 = np.cos(ego.heading_rad), np.sin(ego.heading_rad)
        now, nxt, mid, all_k = np.arange(n), np.arange(1, n + 1), np.arange(1, n), np.arange(n + 1)
        out = _Rows()
        # initial state
        out.block([(lay.x[:1], 1.0)], 0.0, 0.0, hard=True)
        out.block([(lay.y[:1], 1.0)], 0.0, 0.0, hard=True)
        out.block([(lay.vx[:1], 1.0)], ego.speed_mps * c0, ego.speed_mps * c0, hard=True)
        out.block([(lay.vy[:1], 1.0)], ego.speed_mps * s0, ego.speed_mps * s0, hard=True)
        out.block([(lay.ax[:1], c0), (lay.ay[:1], s0)], ego.accel_mps2, ego.accel_mps2, hard=True)
        # piecewise-constant jerk between samples (rows divided by dt)
        for p, v, a in ((lay.x, lay.vx, lay.ax), (lay.y, lay.vy, lay.ay)):
            out.block([(p[nxt], 1.0 / dt), (p[now], -1.0 / dt), (v[now], -1.0),
                       (a[now], -dt / 3.0), (a[nxt], -dt / 6.0)], 0.0, 0.0)
            out.block([(v[nxt], 1.0 / dt), (v[now], -1.0 / dt), (a[now], -0.5), (a[nxt], -0.5)], 0.0, 0.0)
        # corridor around the reference, in its own axes; no reversing
        ref_lon = cr * ref_xy[:, 0] + sr * ref_xy[:, 1]
        ref_lat = -sr * ref_xy[:, 0] + cr * ref_xy[:, 1]
        out.block([(lay.x[nxt], cr[nxt]), (lay.y[nxt], sr[nxt])],
                  ref_lon[nxt] - cfg.corridor_lon_m, ref_lon[nxt] + cfg.corridor_lon_m, hard=True)
        out.block([(lay.x[nxt], -sr[nxt]), (lay.y[nxt], cr[nxt])],
                  ref_lat[nxt] - cfg.corridor_lat_m, ref_lat[nxt] + cfg.corridor_lat_m, hard=True)
        out.block([(lay.vx[nxt], cr[nxt]), (lay.vy[nxt], sr[nxt])], 0.0, np.inf, hard=True)
        # accelerations (longitudinal bounds widened at the start to reach a0) and jerks
        t = np.arange(n + 1) * dt
        hi = np.minimum(np.maximum(m.lon_accel_max_mps2, ego.accel_mps2 - m.lon_jerk_mps3 * t),
                        b.lon_accel_max_mps2 * _STRICT)
        lo = np.maximum(np.minimum(m.lon_accel_min_mps2, ego.accel_mps2 + m.lon_jerk_mps3 * t),
                        b.lon_accel_min_mps2 * _STRICT)
        out.block([(lay.ax[nxt], c[nxt]), (lay.ay[nxt], s[nxt])], lo[nxt], hi[nxt])
        out.block([(lay.ax[all_k], -s), (lay.ay[all_k], c)], -m.lat_accel_mps2, m.lat_accel_mps2)
        lat_jerk = self._lat_jerk_mps3
        out.block([(lay.ax[nxt], c[nxt] / dt), (lay.ay[nxt], s[nxt] / dt),
                   (lay.ax[now], -c[now] / dt), (lay.ay[now], -s[now] / dt)], -m.lon_jerk_mps3, m.lon_jerk_mps3)
        out.block([(lay.ax[nxt], -s[nxt] / dt), (lay.ay[nxt], c[nxt] / dt),
                   (lay.ax[now], s[now] / dt), (lay.ay[now], -c[now] / dt)], -lat_jerk, lat_jerk)
        # heading ψ_k + δ_k, δ_k = g_k·v_k: yaw rate and yaw acceleration
        gx, gy = -s * inv_speed, c * inv_speed
        rate = np.diff(lin_heading) / dt
        out.block([(lay.vx[nxt], gx[nxt] / dt), (lay.vy[nxt], gy[nxt] / dt),
                   (lay.vx[now], -gx[now] / dt), (lay.vy[now], -gy[now] / dt)],
                  -m.yaw_rate_radps - rate, m.yaw_rate_radps - rate)
        accel = np.diff(lin_heading, 2) / dt**2
        out.block([(lay.vx[mid + 1], gx[mid + 1] / dt**2), (lay.vy[mid + 1], gy[mid + 1] / dt**2),
                   (lay.vx[mid], -2.0 * gx[mid] / dt**2), (lay.vy[mid], -2.0 * gy[mid] / dt**2),
                   (lay.vx[mid - 1], gx[mid - 1] / dt**2), (lay.vy[mid - 1], gy[mid - 1] / dt**2)],
                  -m.yaw_accel_radps2 - accel, m.yaw_accel_radps2 - accel)
        if strict:
            jerk, raw, mask = self._jerk_edge, self._raw_accel, self._jerk_edge_mask
            out.dense([(lay.ax, (jerk * c) @ raw), (lay.ay, (jerk * s) @ raw)], mask,
                      -m.lon_jerk_mps3, m.lon_jerk_mps3)
            out.dense([(lay.ax, (jerk * -s) @ raw), (lay.ay, (jerk * c) @ raw)], mask, -lat_jerk, lat_jerk)
            for op, mask, bound in self._yaw_edges:
                base = op @ lin_heading
                out.dense([(lay.vx, op * gx), (lay.vy, op * gy)], mask, -bound - base, bound - base)
        return out

    def _constraints(self, ref_xy: np.ndarray, ref_heading: np.ndarray, lin_heading: np.ndarray,
                     inv_speed: np.ndarray, ego: InitialState,
                     strict: bool) -> tuple[sp.csc_matrix, np.ndarray, np.ndarray]:
        """(A, l, u) of one pass in absolute variables, A in its fixed csc pattern."""
        rows = self._rows(lin_heading, ref_heading, inv_speed, ref_xy, ego, strict)
        return self._patterns[strict].matrix(rows), np.concatenate(rows.lower), np.concatenate(rows.upper)

    def _solve(self, A: sp.csc_matrix, q: np.ndarray, l: np.ndarray, u: np.ndarray, e_start: np.ndarray,
               use_duals: bool, pattern: _Pattern) -> tuple[QPResult, float]:
        """Solve for the deviations e; returns the result and its constraint violation."""
        cfg = self.config
        if cfg.backend != "osqp":
            result = self._solve_qpsolvers(cfg.backend, A, q, l, u)
            return result, _violation(A, l, u, result.x)
        if pattern.workspace is None:
            pattern.workspace = OsqpWorkspace(self._P_upper, q, A, l, u, cfg.osqp.as_kwargs())
        else:
            pattern.workspace.update(q=q, l=l, u=u, Ax=A.data)
            if not use_duals:
                pattern.workspace.update_settings(rho=cfg.osqp.rho)
        if cfg.osqp.warm_starting:
            y = pattern.workspace.y
            pattern.workspace.warm_start(x=e_start, y=y if use_duals and y is not None else np.zeros(A.shape[0]))
        result = pattern.workspace.solve()
        off_hard = result.x is not None and _violation(A, l, u, result.x, pattern.hard) > cfg.hard_tol
        unproven = result.x is None and result.status is not QPStatus.PRIMAL_INFEASIBLE
        if (off_hard or unproven) and cfg.fallback_backend != "none":
            fallback = self._solve_qpsolvers(cfg.fallback_backend, A, q, l, u)
            if fallback.x is not None:
                result = QPResult(fallback.x, fallback.status, result.iterations,
                                  result.solve_time_s + fallback.solve_time_s, fallback.objective,
                                  "osqp+" + fallback.backend)
        return result, _violation(A, l, u, result.x)

    def _solve_qpsolvers(self, backend: str, A: sp.csc_matrix, q: np.ndarray, l: np.ndarray,
                         u: np.ndarray) -> QPResult:
        """The same QP through qpsolvers (fresh solver); OSQP there gets this config's settings."""
        name = backend.removeprefix("qpsolvers:")
        if name == "osqp":
            settings = self.config.osqp.as_kwargs()
            settings.pop("warm_starting")
        else:
            settings = tolerance_settings(name, self.config.backend_eps)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # qpsolvers warns on every unsolved problem
            return solve_qp_qpsolvers(self._P, q, A, l, u, name, **settings)


def _violation(A: sp.csc_matrix, l: np.ndarray, u: np.ndarray, x: np.ndarray | None,
               rows: np.ndarray | None = None) -> float:
    """Largest violation of ``l ≤ Ax ≤ u`` (over `rows` if given); NaN without a solution."""
    if x is None:
        return float("nan")
    ax = A @ x
    excess = np.maximum(ax - u, l - ax)
    return float(max(0.0, np.max(excess if rows is None else excess[rows], initial=0.0)))

