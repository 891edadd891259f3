r"""Trajectory refiner on a kinematic bicycle: a nonlinear program built once, solved by IPOPT.

Model (reference point at the box centre, wheelbase L): state ``(x, y, ψ, v)``, control
``(a, δ)`` (acceleration, steering angle)::

    ẋ = v cos ψ,   ẏ = v sin ψ,   ψ̇ = v tan δ / L,   v̇ = a

integrated with one RK4 step per Δt (controls held over the step), N = 40 steps of 0.1 s.

Problem, with the reference (x, y, ψ)_ref,k from the same spline as the smoother
(`solvers.trajectory.dense_reference`)::

    min  Σ_k w_pos ‖(x_k, y_k) − ref_k‖² + w_heading (ψ_k − ψ_ref,k)²
         + Σ_k w_accel a_k² + w_steer δ_k² + w_jerk ((a_k − a_{k−1})/Δt)² + w_steer_rate ((δ_k − δ_{k−1})/Δt)²
    s.t. x_0 = (0, 0, ψ₀, v₀),  dynamics,  a_min ≤ a_k ≤ a_max,  |δ_k| ≤ δ_max,
         |a_k − a_{k−1}| ≤ J_max Δt,  |δ_k − δ_{k−1}| ≤ δ̇_max Δt (k ≥ 1),  v_k ≥ 0

(a_{−1} = a₀, the measured acceleration, enters only the cost: a measured a₀ outside the limits
must not make the problem infeasible.)

The NLP is written once with `casadi.Opti`, reference and initial state as `opti.parameter`,
and turned into one `casadi.Function` (``opti.to_function``), so a call only passes new
parameter values and the warm start: states from the reference, controls from the previous
solution. IPOPT runs with the exact Hessian, ``expand=True`` (SX graph) and no output.
CasADi is imported when the first refiner is built, not with the package.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from solvers.config import RefinerConfig
from solvers.trajectory import InitialState, check_poses, dense_reference, wrap_angle

if TYPE_CHECKING:
    import casadi as ca

__all__ = ["RefineResult", "BicycleRefiner"]


@dataclass(frozen=True)
class RefineResult:
    """Output of `BicycleRefiner.refine`."""

    xyh: np.ndarray
    """(M, 3) (x_m, y_m, heading_rad) at the input's times: refined if `success`, else the input."""
    dense_xyh: np.ndarray
    """(N+1, 3) states at t = 0, Δt, ..., N·Δt (the reference unless `success`)."""
    speed_mps: np.ndarray
    """(N+1,) speeds: the model's if `success`, else the reference's."""
    accel_mps2: np.ndarray
    """(N,) accelerations (NaN unless `success`)."""
    steer_rad: np.ndarray
    """(N,) steering angles (NaN unless `success`)."""
    status: str
    """IPOPT's return status (``Solve_Succeeded``, ``Infeasible_Problem_Detected``, ...)."""
    success: bool
    iterations: int
    solve_time_s: float
    """Wall time of the solver call."""
    objective: float


class BicycleRefiner:
    """Tracks a reference with a kinematic bicycle (CasADi Opti + IPOPT), built once."""

    def __init__(self, config: RefinerConfig | None = None):
        self.config = config or RefinerConfig()
        self._solver = self._build()
        self._last_controls: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous solution (the next warm start uses zero controls)."""
        self._last_controls = None

    def refine(self, xyh: np.ndarray, ego: InitialState, dt_s: float | None = None) -> RefineResult:
        """Refine `xyh` ((M, 3) poses at dt_s, ..., horizon; dt_s defaults to horizon / M)."""
        cfg = self.config
        poses, step = check_poses(xyh, dt_s, cfg.steps * cfg.dt_s, cfg.dt_s)
        ref_xy, ref_heading = dense_reference(poses, step, ego, cfg.dt_s)
        ref_speed = np.hypot(*np.gradient(ref_xy, cfg.dt_s, axis=0, edge_order=2).T)
        ref = np.vstack([ref_xy.T, ref_heading])
        x_start = np.vstack([ref, ref_speed])
        x_start[:, 0] = [0.0, 0.0, ego.heading_rad, ego.speed_mps]
        if cfg.warm_start and self._last_controls is not None:
            u_start = self._last_controls
        else:
            u_start = np.zeros((2, cfg.steps))
        start = time.perf_counter()
        states, controls, objective = self._solver(ref, [0.0, 0.0, ego.heading_rad, ego.speed_mps],
                                                   ego.accel_mps2, x_start, u_start)
        elapsed = time.perf_counter() - start
        stats = self._solver.stats()
        states, controls = np.array(states), np.array(controls)
        success = bool(stats["success"]) and np.all(np.isfinite(states)) and np.all(np.isfinite(controls))
        iterations = int(stats.get("iter_count", -1))
        status = str(stats.get("return_status", "unknown"))
        if not success:
            nan = np.full(cfg.steps, np.nan)
            return RefineResult(np.array(xyh, dtype=np.float64),
                                np.column_stack([ref_xy, wrap_angle(ref_heading)]),
                                ref_speed, nan, nan.copy(), status, False,
                                iterations, elapsed, float("nan"))
        self._last_controls = controls
        dense = np.column_stack([states[0], states[1], wrap_angle(states[2])])
        return RefineResult(dense[step::step].copy(), dense, states[3].copy(), controls[0].copy(),
                            controls[1].copy(), status, True, iterations, elapsed, float(objective))

    def _build(self) -> "ca.Function":
        """The NLP as one Function (ref, x0, a0, X_init, U_init) -> (X, U, J). CasADi is imported
        here, so that importing `solvers` does not pay for it."""
        import casadi as ca

        cfg = self.config
        n, dt = cfg.steps, cfg.dt_s
        opti = ca.Opti()
        states = opti.variable(4, n + 1)
        controls = opti.variable(2, n)
        ref = opti.parameter(3, n + 1)
        x0 = opti.parameter(4)
        a0 = opti.parameter()

        def rate(x, u):
            return ca.vertcat(x[3] * ca.cos(x[2]), x[3] * ca.sin(x[2]), x[3] * ca.tan(u[1]) / cfg.wheelbase_m, u[0])

        for k in range(n):
            x, u = states[:, k], controls[:, k]
            k1 = rate(x, u)
            k2 = rate(x + 0.5 * dt * k1, u)
            k3 = rate(x + 0.5 * dt * k2, u)
            k4 = rate(x + dt * k3, u)
            opti.subject_to(states[:, k + 1] == x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))
        accel, steer = controls[0, :], controls[1, :]
        accel_prev = ca.horzcat(a0, accel[:-1])
        cost = (cfg.w_pos * ca.sumsqr(states[0:2, :] - ref[0:2, :])
                + cfg.w_heading * ca.sumsqr(states[2, :] - ref[2, :])
                + cfg.w_accel * ca.sumsqr(accel) + cfg.w_steer * ca.sumsqr(steer)
                + cfg.w_jerk * ca.sumsqr((accel - accel_prev) / dt)
                + cfg.w_steer_rate * ca.sumsqr((steer[1:] - steer[:-1]) / dt))
        opti.minimize(cost)
        opti.subject_to(states[:, 0] == x0)
        opti.subject_to(opti.bounded(cfg.accel_min_mps2, accel, cfg.accel_max_mps2))
        opti.subject_to(opti.bounded(-cfg.max_steer_rad, steer, cfg.max_steer_rad))
        jerk_step = cfg.max_jerk_mps3 * dt
        opti.subject_to(opti.bounded(-jerk_step, accel[1:] - accel[:-1], jerk_step))
        steer_step = cfg.max_steer_rate_radps * dt
        opti.subject_to(opti.bounded(-steer_step, steer[1:] - steer[:-1], steer_step))
        opti.subject_to(states[3, :] >= 0)
        opti.solver("ipopt", {
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.hessian_approximation": "exact",
            "ipopt.max_iter": cfg.max_iter,
            "ipopt.tol": cfg.tol,
        })
        return opti.to_function("bicycle_refiner", [ref, x0, a0, states, controls], [states, controls, cost],
                                ["ref", "x0", "a0", "x_init", "u_init"], ["x", "u", "cost"])
