"""Typed helpers for convex QPs in OSQP form, on OSQP directly or on any qpsolvers back end.

The problem is always

    minimise    ½ xᵀ P x + qᵀ x
    subject to  l ≤ A x ≤ u           (rows with l == u are equalities)

with P symmetric positive semidefinite. OSQP reads only the upper triangle of P, so a P that
holds only its lower triangle would silently give another answer: every helper here takes the
full symmetric P by default and rejects a non-symmetric one, unless the caller says which
triangle it stores (``triangle="upper"`` or ``"lower"``).

qpsolvers builds a fresh solver per call and returns no solution unless solved; equality rows
go to it as equalities ``A x = b`` and only the inequality rows become ``G x ≤ h``. It is
imported on first use (it imports every installed solver).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum
from typing import Literal, Mapping

import numpy as np
import osqp
import scipy.sparse as sp

__all__ = [
    "QP",
    "QPResult",
    "QPStatus",
    "OsqpWorkspace",
    "QPSOLVERS_BACKENDS",
    "upper_triangle",
    "full_symmetric",
    "make_qp",
    "osqp_status",
    "split_constraints",
    "tolerance_settings",
    "solve_qp",
    "solve_qp_osqp",
    "solve_qp_qpsolvers",
]

Triangle = Literal["full", "upper", "lower"]

QPSOLVERS_BACKENDS = ("clarabel", "proxqp", "piqp", "osqp", "daqp")
"""Back ends reachable through qpsolvers (``backend="osqp"`` alone means the direct OSQP path)."""

_SYMMETRY_RTOL = 1e-10


class QPStatus(str, Enum):
    """Solver outcome; OSQP's `info.status_val` codes map one to one, qpsolvers gives two."""

    SOLVED = "solved"
    SOLVED_INACCURATE = "solved_inaccurate"
    PRIMAL_INFEASIBLE = "primal_infeasible"
    PRIMAL_INFEASIBLE_INACCURATE = "primal_infeasible_inaccurate"
    DUAL_INFEASIBLE = "dual_infeasible"
    DUAL_INFEASIBLE_INACCURATE = "dual_infeasible_inaccurate"
    MAX_ITER_REACHED = "max_iter_reached"
    TIME_LIMIT_REACHED = "time_limit_reached"
    NON_CONVEX = "non_convex"
    INTERRUPTED = "interrupted"
    UNSOLVED = "unsolved"
    NOT_FOUND = "not_found"
    """A qpsolvers back end returned no solution (infeasible, failed or out of iterations)."""

    @property
    def solved(self) -> bool:
        """A usable primal solution exists (exact or within OSQP's looser inaccurate tolerance)."""
        return self in (QPStatus.SOLVED, QPStatus.SOLVED_INACCURATE)


_OSQP_STATUS = {
    1: QPStatus.SOLVED,
    2: QPStatus.SOLVED_INACCURATE,
    3: QPStatus.PRIMAL_INFEASIBLE,
    4: QPStatus.PRIMAL_INFEASIBLE_INACCURATE,
    5: QPStatus.DUAL_INFEASIBLE,
    6: QPStatus.DUAL_INFEASIBLE_INACCURATE,
    7: QPStatus.MAX_ITER_REACHED,
    8: QPStatus.TIME_LIMIT_REACHED,
    9: QPStatus.NON_CONVEX,
    10: QPStatus.INTERRUPTED,
    11: QPStatus.UNSOLVED,
}


def osqp_status(status_val: int) -> QPStatus:
    """The `QPStatus` of an OSQP `info.status_val` code."""
    return _OSQP_STATUS.get(int(status_val), QPStatus.UNSOLVED)


@dataclass(frozen=True)
class QP:
    """``min ½ xᵀPx + qᵀx  s.t.  l ≤ Ax ≤ u``; `P` is the full symmetric matrix (csc)."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray

    def objective(self, x: np.ndarray) -> float:
        """½ xᵀPx + qᵀx."""
        return float(0.5 * x @ (self.P @ x) + self.q @ x)

    def max_violation(self, x: np.ndarray) -> float:
        """Largest amount by which `x` leaves ``l ≤ Ax ≤ u`` (0 when feasible)."""
        ax = self.A @ x
        return float(max(0.0, np.max(ax - self.u, initial=0.0), np.max(self.l - ax, initial=0.0)))


@dataclass(frozen=True)
class QPResult:
    """Outcome of one QP solve. `x` is None unless the status is solved (exact or inaccurate)."""

    x: np.ndarray | None
    status: QPStatus
    iterations: int
    """Solver iterations; -1 where the back end does not report them."""
    solve_time_s: float
    """Wall time of the solver call(s), set-up or update included, Python overhead excluded."""
    objective: float
    """½ xᵀPx + qᵀx at `x`, NaN when there is no solution."""
    backend: str

    @property
    def success(self) -> bool:
        return self.x is not None


def _as_csc(matrix, name: str) -> sp.csc_matrix:
    if not sp.issparse(matrix):
        matrix = np.asarray(matrix, dtype=np.float64)
        if matrix.ndim != 2:
            raise ValueError(f"{name}: expected a 2-D matrix, got shape {matrix.shape}")
    out = sp.csc_matrix(matrix, dtype=np.float64)
    if not np.all(np.isfinite(out.data)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return out


def full_symmetric(P, triangle: Triangle = "full") -> sp.csc_matrix:
    """The full symmetric matrix that `P` stands for.

    ``triangle="full"``: `P` must be symmetric (to a relative 1e-10), else ValueError, because a
    triangular or non-symmetric P is ambiguous. ``"upper"``/``"lower"``: `P` stores that triangle
    of a symmetric matrix (entries in the other triangle raise ValueError) and is mirrored.
    """
    P = _as_csc(P, "P")
    if P.shape[0] != P.shape[1]:
        raise ValueError(f"P: must be square, got shape {P.shape}")
    if triangle == "full":
        asym = abs(P - P.T)
        scale = max(float(abs(P).max()) if P.nnz else 0.0, 1.0)
        if asym.nnz and float(asym.max()) > _SYMMETRY_RTOL * scale:
            only_lower = sp.triu(P, 1).nnz == 0
            only_upper = sp.tril(P, -1).nnz == 0
            hint = (" It holds only its lower triangle: pass triangle='lower'." if only_lower else
                    " It holds only its upper triangle: pass triangle='upper'." if only_upper else "")
            raise ValueError("P: not symmetric; give the full symmetric matrix." + hint)
        return P
    if triangle == "upper":
        if sp.tril(P, -1).nnz:
            raise ValueError("P: triangle='upper' but P has entries below the diagonal")
        half = P
    elif triangle == "lower":
        if sp.triu(P, 1).nnz:
            raise ValueError("P: triangle='lower' but P has entries above the diagonal")
        half = P.T.tocsc()
    else:
        raise ValueError(f"triangle: must be 'full', 'upper' or 'lower', got {triangle!r}")
    return (half + sp.triu(half, 1).T).tocsc()


def upper_triangle(P, triangle: Triangle = "full") -> sp.csc_matrix:
    """The upper triangle (csc, sorted indices) that OSQP must be given for `P`."""
    upper = sp.triu(full_symmetric(P, triangle), format="csc")
    upper.sort_indices()
    return upper


def _check_problem(P: sp.csc_matrix, q, A, l, u) -> tuple[np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray]:
    n = P.shape[0]
    q = np.asarray(q, dtype=np.float64).reshape(-1)
    A = _as_csc(A, "A")
    l = np.asarray(l, dtype=np.float64).reshape(-1)
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    if q.shape != (n,):
        raise ValueError(f"q: expected length {n}, got {q.shape[0]}")
    if A.shape[1] != n:
        raise ValueError(f"A: expected {n} columns, got {A.shape[1]}")
    if l.shape != (A.shape[0],) or u.shape != (A.shape[0],):
        raise ValueError(f"l, u: expected length {A.shape[0]}, got {l.shape[0]} and {u.shape[0]}")
    if not np.all(np.isfinite(q)):
        raise ValueError("q: contains NaN or infinite values")
    if np.any(np.isnan(l)) or np.any(np.isnan(u)) or np.any(l > u):
        raise ValueError("l, u: need l <= u without NaN")
    return q, A, l, u


def make_qp(P, q, A, l, u, *, triangle: Triangle = "full") -> QP:
    """A validated `QP` (P mirrored to full symmetric as `triangle` says)."""
    P = full_symmetric(P, triangle)
    q, A, l, u = _check_problem(P, q, A, l, u)
    return QP(P, q, A, l, u)


class OsqpWorkspace:
    """A persistent OSQP solver: set up once, then `update` vectors/values and solve warm.

    The sparsity pattern of P and A is fixed at construction; `update` takes the new nonzero
    values in the csc order of the matrices given here (``P_upper.data``, ``A.data``).
    """

    def __init__(self, P_upper: sp.csc_matrix, q, A: sp.csc_matrix, l, u, settings: Mapping[str, object]):
        if sp.tril(P_upper, -1).nnz:
            raise ValueError("P_upper: must hold only the upper triangle (use upper_triangle())")
        self._P_nnz, self._A_nnz = P_upper.nnz, A.nnz
        self.m, self.n = A.shape
        self._l, self._u = np.asarray(l, float), np.asarray(u, float)
        self._solver = osqp.OSQP()
        self._solver.setup(P_upper, np.asarray(q, float), A, np.asarray(l, float), np.asarray(u, float),
                           **dict(settings))
        self.y: np.ndarray | None = None
        """Dual solution of the last successful solve."""

    def update(self, *, q=None, l=None, u=None, Px=None, Ax=None) -> None:
        """New vectors and/or matrix values; wrong lengths and l > u (or NaN) raise (OSQP itself only
        prints and keeps solving the previous vectors)."""
        kwargs = {}
        for name, value, size in (("q", q, self.n), ("l", l, self.m), ("u", u, self.m),
                                  ("Px", Px, self._P_nnz), ("Ax", Ax, self._A_nnz)):
            if value is None:
                continue
            value = np.ascontiguousarray(value, dtype=np.float64)
            if value.shape != (size,):
                raise ValueError(f"{name}: expected length {size}, got {value.shape}")
            kwargs[name] = value
        if "l" in kwargs or "u" in kwargs:
            lower, upper = kwargs.get("l", self._l), kwargs.get("u", self._u)
            with np.errstate(invalid="ignore"):
                bad = ~(lower <= upper)
            if bad.any():  # OSQP would print an error and keep solving the previous vectors
                i = int(np.flatnonzero(bad)[0])
                raise ValueError(f"l, u: need l <= u (no NaN); row {i} has l={lower[i]}, u={upper[i]} "
                                 f"({int(bad.sum())} such rows)")
            self._l, self._u = lower.copy(), upper.copy()
        if kwargs:
            self._solver.update(**kwargs)

    def update_settings(self, **settings) -> None:
        """Change settings that need no new set-up (eps_abs, eps_rel, max_iter, polishing...)."""
        self._solver.update_settings(**settings)

    def warm_start(self, x=None, y=None) -> None:
        """Start the next solve from primal `x` and/or dual `y`."""
        self._solver.warm_start(x=None if x is None else np.asarray(x, float),
                                y=None if y is None else np.asarray(y, float))

    def solve(self, keep_unsolved: bool = False) -> QPResult:
        """Solve from the current warm start; `x` is None unless solved, or with `keep_unsolved`
        unless it is finite (the last iterate of a problem whose every point is usable).
        `solve_time_s` is OSQP's run time (set-up or update, solve and polish)."""
        res = self._solver.solve(raise_error=False)
        status = osqp_status(res.info.status_val)
        finite = res.x is not None and bool(np.all(np.isfinite(res.x)))
        ok = finite and (status.solved or keep_unsolved)
        self.y = np.array(res.y) if ok else None
        return QPResult(np.array(res.x) if ok else None, status, int(res.info.iter),
                        float(res.info.run_time), float(res.info.obj_val) if ok else float("nan"), "osqp")


def solve_qp_osqp(P, q, A, l, u, *, triangle: Triangle = "full",
                  settings: Mapping[str, object] | None = None) -> QPResult:
    """Solve once with OSQP. `P` full symmetric unless `triangle` says which half is given."""
    qp = make_qp(P, q, A, l, u, triangle=triangle)
    opts = {"verbose": False, **(settings or {})}
    return OsqpWorkspace(upper_triangle(qp.P), qp.q, qp.A, qp.l, qp.u, opts).solve()


def split_constraints(A: sp.csc_matrix, l: np.ndarray, u: np.ndarray
                      ) -> tuple[sp.csc_matrix | None, np.ndarray | None, sp.csc_matrix | None, np.ndarray | None]:
    """``l ≤ Ax ≤ u`` as ``(G, h, A_eq, b_eq)``: rows with l == u become ``A_eq x = b_eq``, each
    finite side of the other rows a row of ``G x ≤ h``. Absent parts are None."""
    A = sp.csr_matrix(A)
    eq = l == u
    ineq = ~eq
    upper = ineq & np.isfinite(u)
    lower = ineq & np.isfinite(l)
    G_parts, h_parts = [], []
    if upper.any():
        G_parts.append(A[upper])
        h_parts.append(u[upper])
    if lower.any():
        G_parts.append(-A[lower])
        h_parts.append(-l[lower])
    G = sp.vstack(G_parts, format="csc") if G_parts else None
    h = np.concatenate(h_parts) if h_parts else None
    A_eq = sp.csc_matrix(A[eq]) if eq.any() else None
    b_eq = u[eq].copy() if eq.any() else None
    return G, h, A_eq, b_eq


def solve_qp_qpsolvers(P, q, A, l, u, solver: str, *, triangle: Triangle = "full",
                       initvals: np.ndarray | None = None, **solver_settings) -> QPResult:
    """Solve once through ``qpsolvers.solve_problem`` with `solver` (see `QPSOLVERS_BACKENDS`)."""
    import qpsolvers

    if solver not in qpsolvers.available_solvers:
        raise ValueError(f"solver: {solver!r} is not installed for qpsolvers "
                         f"(available: {', '.join(qpsolvers.available_solvers)})")
    qp = make_qp(P, q, A, l, u, triangle=triangle)
    G, h, A_eq, b_eq = split_constraints(qp.A, qp.l, qp.u)
    problem = qpsolvers.Problem(qp.P, qp.q, G, h, A_eq, b_eq)
    if solver == "osqp":
        solver_settings = {"raise_error": False, **solver_settings}
    start = time.perf_counter()
    solution = qpsolvers.solve_problem(problem, solver=solver, initvals=initvals, **solver_settings)
    elapsed = time.perf_counter() - start
    found = bool(solution.found) and solution.x is not None and np.all(np.isfinite(solution.x))
    x = np.asarray(solution.x, dtype=np.float64) if found else None
    iters = _qpsolvers_iterations(solution.extras)
    return QPResult(x, QPStatus.SOLVED if found else QPStatus.NOT_FOUND, iters, elapsed,
                    qp.objective(x) if found else float("nan"), solver)


def tolerance_settings(solver: str, eps: float) -> dict[str, float]:
    """Keyword arguments that set a qpsolvers back end's absolute tolerance to `eps` (their
    defaults differ: ProxQP's 1e-3 is far looser than Clarabel's 1e-8)."""
    if solver == "clarabel":
        return {"tol_gap_abs": eps, "tol_gap_rel": eps, "tol_feas": eps}
    if solver in ("proxqp", "piqp"):
        return {"eps_abs": eps, "eps_rel": 0.0}
    if solver == "osqp":
        return {"eps_abs": eps, "eps_rel": eps, "polishing": True}
    if solver == "daqp":
        return {"primal_tol": eps}
    raise ValueError(f"solver: no tolerance mapping for {solver!r}")


def _qpsolvers_iterations(extras: Mapping[str, object]) -> int:
    info = extras.get("info") if isinstance(extras, Mapping) else None
    for attr in ("iter", "iterations"):
        if info is not None and hasattr(info, attr):
            return int(getattr(info, attr))
    return -1


def solve_qp(qp: QP, backend: str = "osqp", **settings) -> QPResult:
    """Solve `qp` with direct OSQP (``backend="osqp"``) or ``"qpsolvers:<name>"`` / a qpsolvers
    solver name other than osqp."""
    name = backend.removeprefix("qpsolvers:")
    if backend == "osqp":
        return solve_qp_osqp(qp.P, qp.q, qp.A, qp.l, qp.u, settings=settings)
    return solve_qp_qpsolvers(qp.P, qp.q, qp.A, qp.l, qp.u, name, **settings)
