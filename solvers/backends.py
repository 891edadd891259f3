"""Back ends of the smoother's QP (`solvers.problem.ComfortQP`): one class per solver, one signature.

* `OsqpBackend`: OSQP on the QP with slacks, set up once; a call updates q, l and u only, so
  OSQP never refactorises (fixed rho) and starts from its previous solution.
* `DaqpBackend`: DAQP (dual active set) on the condensed QP with soft constraints, set up once;
  a call updates f and the bounds, the previous working set is the warm start.
* `QpsolversBackend`: the QP with slacks through qpsolvers (Clarabel, ProxQP, PIQP, OSQP,
  DAQP), a fresh solver per call.

`solve(f, lower, upper)` takes the per-call vectors (the condensed QP's linear cost and the
bounds of the stacked rows) and returns the accelerations of both blocks (K, 2), or None where the solver gave no
finite point.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np

from solvers.config import DaqpSettings, OsqpSettings
from solvers.problem import ComfortQP
from solvers.qp import OsqpWorkspace, QPStatus, solve_qp_qpsolvers, tolerance_settings, upper_triangle

__all__ = ["BackendSolution", "OsqpBackend", "DaqpBackend", "QpsolversBackend", "make_backend"]


@dataclass(frozen=True)
class BackendSolution:
    accel: np.ndarray | None
    """(K, 2) accelerations of LON and LAT, None without a finite point."""
    status: QPStatus
    iterations: int
    """-1 where the back end does not report them."""
    solve_time_s: float
    """The solver's own time (OSQP: update and solve; DAQP: solve; qpsolvers: its call)."""


class OsqpBackend:
    name = "osqp"

    def __init__(self, qp: ComfortQP, settings: OsqpSettings):
        self._qp = qp
        self._settings = settings.as_kwargs()
        self._P = upper_triangle(qp.slack_P)
        self._q = np.zeros(qp.n_condensed + qp.n_slack)
        self._workspace: OsqpWorkspace | None = None

    def reset(self) -> None:
        """Forget the warm start (the next call sets OSQP up again)."""
        self._workspace = None

    def solve(self, f: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> BackendSolution:
        self._q[:self._qp.n_condensed] = f
        if self._workspace is None:
            self._workspace = OsqpWorkspace(self._P, self._q, self._qp.slack_A, lower, upper, self._settings)
        else:
            self._workspace.update(q=self._q, l=lower, u=upper)
        res = self._workspace.solve(keep_unsolved=True)
        accel = None if res.x is None else self._qp.accel_of(res.x)
        return BackendSolution(accel, res.status, res.iterations, res.solve_time_s)


_DAQP_STATUS = {1: QPStatus.SOLVED, 2: QPStatus.SOLVED, -4: QPStatus.MAX_ITER_REACHED, -1: QPStatus.PRIMAL_INFEASIBLE}


class DaqpBackend:
    name = "daqp"

    def __init__(self, qp: ComfortQP, settings: DaqpSettings):
        import daqp

        self._daqp = daqp
        self._qp = qp
        self._settings = settings
        self._model = None

    def reset(self) -> None:
        """Forget the working set (the next call sets DAQP up again)."""
        self._model = None

    def _setup(self, f: np.ndarray, lower: np.ndarray, upper: np.ndarray):
        qp = self._qp
        model = self._daqp.Model()
        sense = np.where(qp.soft, 8, 0).astype(np.int32)
        flag, _ = model.setup(qp.condensed_H, f, qp.condensed_A, upper, lower, sense)
        if flag < 0:
            raise RuntimeError(f"DAQP set-up failed (exit flag {flag})")
        inv_weight = 1.0 / np.where(qp.soft, qp.weights, 1.0)
        zero = np.zeros(qp.m)
        model.soft_weights(rho_l=inv_weight, rho_u=inv_weight, w_l=zero, w_u=zero)
        model.settings = {"primal_tol": self._settings.primal_tol, "iter_limit": self._settings.iter_limit}
        return model

    def solve(self, f: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> BackendSolution:
        if self._model is None:
            self._model = self._setup(f, lower, upper)
        else:
            self._model.update(f=f, bupper=upper, blower=lower)
        x, _, flag, info = self._model.solve()
        status = _DAQP_STATUS.get(int(flag), QPStatus.UNSOLVED)
        accel = None
        x = np.asarray(x, dtype=np.float64)
        if flag > 0 and np.all(np.isfinite(x)):
            accel = self._qp.accel_of(x)
        else:
            self._model = None  # a failed solve leaves a working set not worth keeping
        return BackendSolution(accel, status, int(info["iterations"]), float(info["solve_time"]))


class QpsolversBackend:
    """The QP with slacks through qpsolvers: a fresh solver per call, so no warm start."""

    def __init__(self, qp: ComfortQP, solver: str, eps: float, osqp: OsqpSettings):
        self.name = solver
        self._qp = qp
        self._solver = solver.removeprefix("qpsolvers:")
        if self._solver == "osqp":
            self._settings = {k: v for k, v in osqp.as_kwargs().items() if k != "warm_starting"}
        else:
            self._settings = tolerance_settings(self._solver, eps)
        self._q = np.zeros(qp.n_condensed + qp.n_slack)

    def reset(self) -> None:
        """Nothing to forget: every call builds a fresh solver."""

    def solve(self, f: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> BackendSolution:
        qp = self._qp
        self._q[:qp.n_condensed] = f
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # qpsolvers warns on every unsolved problem
            res = solve_qp_qpsolvers(qp.slack_P, self._q, qp.slack_A, lower, upper, self._solver, **self._settings)
        accel = None if res.x is None else qp.accel_of(res.x)
        return BackendSolution(accel, res.status, res.iterations, time.perf_counter() - start)


def make_backend(name: str, qp: ComfortQP, osqp: OsqpSettings, daqp: DaqpSettings, eps: float):
    """The back end called `name` ("osqp", "daqp" or a qpsolvers solver, see `SmootherConfig`)."""
    if name == "osqp":
        return OsqpBackend(qp, osqp)
    if name == "daqp":
        return DaqpBackend(qp, daqp)
    return QpsolversBackend(qp, name, eps, osqp)
