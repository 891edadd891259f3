"""QP helpers: known optima, triangle handling of P, equalities, statuses, workspace checks."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp

from solvers.qp import (QPSOLVERS_BACKENDS, OsqpWorkspace, QPStatus, full_symmetric, solve_qp_osqp,
                        solve_qp_qpsolvers, split_constraints, tolerance_settings, upper_triangle)

TIGHT = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "max_iter": 20000}


def kkt_problem():
    """min ½xᵀPx + qᵀx s.t. Ax = b, with its closed-form optimum from the KKT system."""
    P = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]])
    q = np.array([1.0, -2.0, 0.5])
    A = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, 0.0]])
    b = np.array([1.0, 0.2])
    kkt = np.block([[P, A.T], [A, np.zeros((2, 2))]])
    x = np.linalg.solve(kkt, np.concatenate([-q, b]))[:3]
    return P, q, A, b, x


def test_osqp_matches_the_kkt_optimum():
    P, q, A, b, x_star = kkt_problem()
    res = solve_qp_osqp(sp.csc_matrix(P), q, sp.csc_matrix(A), b, b, settings=TIGHT)
    assert res.status is QPStatus.SOLVED
    np.testing.assert_allclose(res.x, x_star, atol=1e-8)
    assert res.objective == pytest.approx(0.5 * x_star @ P @ x_star + q @ x_star, rel=1e-9)


@pytest.mark.parametrize("solver", QPSOLVERS_BACKENDS)
def test_qpsolvers_back_ends_match_the_kkt_optimum(solver):
    P, q, A, b, x_star = kkt_problem()
    res = solve_qp_qpsolvers(sp.csc_matrix(P), q, sp.csc_matrix(A), b, b, solver, **tolerance_settings(solver, 1e-9))
    assert res.success and res.backend == solver
    np.testing.assert_allclose(res.x, x_star, atol=1e-6)


def test_inequality_optimum_on_the_boundary():
    # min (x0 - 2)² + (x1 - 2)² s.t. x0 + x1 <= 2: the optimum is (1, 1)
    P = sp.csc_matrix(2.0 * np.eye(2))
    q = np.array([-4.0, -4.0])
    A = sp.csc_matrix(np.array([[1.0, 1.0]]))
    res = solve_qp_osqp(P, q, A, np.array([-np.inf]), np.array([2.0]), settings=TIGHT)
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-8)


def test_lower_triangular_P_is_rejected_unless_declared():
    P, q, A, b, x_star = kkt_problem()
    lower = sp.csc_matrix(np.tril(P))
    with pytest.raises(ValueError, match="lower triangle"):
        solve_qp_osqp(lower, q, sp.csc_matrix(A), b, b)
    res = solve_qp_osqp(lower, q, sp.csc_matrix(A), b, b, triangle="lower", settings=TIGHT)
    np.testing.assert_allclose(res.x, x_star, atol=1e-8)


def test_upper_triangle_declared_or_full_give_the_same_answer():
    P, q, A, b, x_star = kkt_problem()
    upper = sp.csc_matrix(np.triu(P))
    with pytest.raises(ValueError, match="upper triangle"):
        solve_qp_osqp(upper, q, sp.csc_matrix(A), b, b)
    res = solve_qp_osqp(upper, q, sp.csc_matrix(A), b, b, triangle="upper", settings=TIGHT)
    np.testing.assert_allclose(res.x, x_star, atol=1e-8)
    np.testing.assert_allclose(full_symmetric(upper, "upper").toarray(), P)
    np.testing.assert_allclose(upper_triangle(P).toarray(), np.triu(P))


def test_non_symmetric_P_and_wrong_triangle_are_rejected():
    with pytest.raises(ValueError, match="not symmetric"):
        full_symmetric(np.array([[1.0, 2.0], [0.5, 1.0]]))
    with pytest.raises(ValueError, match="below the diagonal"):
        full_symmetric(np.array([[1.0, 0.0], [0.5, 1.0]]), "upper")


def test_split_constraints_keeps_equalities_as_equalities():
    A = sp.csc_matrix(np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]))
    l = np.array([1.0, -np.inf, -1.0])
    u = np.array([1.0, 3.0, 2.0])
    G, h, A_eq, b_eq = split_constraints(A, l, u)
    np.testing.assert_allclose(A_eq.toarray(), [[1.0, 0.0]])
    np.testing.assert_allclose(b_eq, [1.0])
    # row 2 has one finite side (u), row 3 two: three inequality rows in all
    np.testing.assert_allclose(G.toarray(), [[0.0, 1.0], [1.0, 1.0], [-1.0, -1.0]])
    np.testing.assert_allclose(h, [3.0, 2.0, 1.0])


def test_infeasible_problem_reports_status_and_no_solution():
    P = sp.csc_matrix(np.eye(1))
    A = sp.csc_matrix(np.array([[1.0], [1.0]]))
    res = solve_qp_osqp(P, np.zeros(1), A, np.array([1.0, -np.inf]), np.array([np.inf, 0.0]))
    assert res.status in (QPStatus.PRIMAL_INFEASIBLE, QPStatus.PRIMAL_INFEASIBLE_INACCURATE)
    assert res.x is None and not res.success and np.isnan(res.objective)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = solve_qp_qpsolvers(P, np.zeros(1), A, np.array([1.0, -np.inf]), np.array([np.inf, 0.0]), "clarabel")
    assert res.status is QPStatus.NOT_FOUND and res.x is None


def test_workspace_rejects_wrong_lengths_and_warm_start_cuts_iterations():
    P, q, A, b, _ = kkt_problem()
    Pu = upper_triangle(P)
    ws = OsqpWorkspace(Pu, q, sp.csc_matrix(A), b, b, {"verbose": False, "check_termination": 1, **TIGHT})
    with pytest.raises(ValueError, match="Px"):
        ws.update(Px=np.ones(Pu.nnz + 1))
    with pytest.raises(ValueError, match="q"):
        ws.update(q=np.ones(4))
    with pytest.raises(ValueError, match="row 1 has l=2.0"):  # OSQP alone prints and solves the old vectors
        ws.update(l=np.array([b[0], 2.0]))
    with pytest.raises(ValueError, match="no NaN"):
        ws.update(u=np.full(len(b), np.nan))
    first = ws.solve()
    ws.update(q=q + 1e-3)
    ws.warm_start(x=first.x, y=ws.y)
    warm = ws.solve()
    cold = solve_qp_osqp(P, q + 1e-3, sp.csc_matrix(A), b, b, settings={"check_termination": 1, **TIGHT})
    assert warm.iterations < cold.iterations
    np.testing.assert_allclose(warm.x, cold.x, atol=1e-7)


def test_bad_inputs_raise():
    P, q, A, b, _ = kkt_problem()
    with pytest.raises(ValueError, match="q"):
        solve_qp_osqp(P, q[:2], A, b, b)
    with pytest.raises(ValueError, match="l <= u"):
        solve_qp_osqp(P, q, A, b + 1.0, b)
    with pytest.raises(ValueError, match="not installed"):
        solve_qp_qpsolvers(P, q, A, b, b, "no_such_solver")
