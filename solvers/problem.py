r"""The smoother's QP: constant matrices, two piecewise-jerk blocks, soft comfort and corridor rows.

Each block (``LON``: the along-track deviation δs, ``LAT``: the lateral deviation d, both from
a base trajectory, see `solvers.frenet`) holds a signal per sample ``k = 0..N``: position,
velocity and acceleration, tied by piecewise-constant jerk::

    v_{k+1} = v_k + Δt (a_k + a_{k+1})/2,    p_{k+1} = p_k + Δt v_k + Δt² (a_k/3 + a_{k+1}/6)

with ``p_0 = v_0 = 0`` (and ``a_0 = 0`` for LON): the base already carries the initial state.
The free variables are the accelerations (LON a_1..a_N, LAT a_0..a_N); every signal is a fixed
linear map of them (`integration_maps`). Cost and rows are written on the signals
(`GroupSpec`) and condensed once.

Every row and every cost term is a fixed linear map of the signals, so the matrices never
change; a call changes only q (the targets) and the row bounds l, u. The QP is *condensed*:
the variables are the free accelerations, every row a dense row of them (the chain and the
initial state hold by construction, there are no equality rows). Two forms of one QP:

* DAQP takes it as it is, the soft rows as its soft constraints (penalty ``ρ/2 (violation)²``);
* OSQP and qpsolvers get one slack per soft row, ``l ≤ r·x − w ≤ u`` with cost ``ρ/2 w²``.

Rows are divided by a nominal value of their bound (`RowGroup.nominal`), so a slack is a
fraction of a bound; each group has its weight ρ (comfort rows far above the corridor's, so
that comfort wins where both cannot hold).

Where no row binds, the optimum of either form is the unconstrained one, ``x = −H⁻¹f`` with every
slack 0 (`ComfortQP.closed_form`: one product with the constant −H⁻¹ and one with A), so a pass
needs a solver only where some row is active.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from solvers import kernels

__all__ = ["LON", "LAT", "GroupSpec", "RowGroup", "ComfortQP", "integration_maps"]

LON, LAT = 0, 1
_SIGNAL = {"pos": 0, "vel": 1, "acc": 2}


def integration_maps(k: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(k, k) maps from the accelerations at the samples to the positions and velocities of the
    piecewise-constant-jerk motion started at rest at 0."""
    eye = np.eye(k)
    pos, vel = np.zeros((k, k)), np.zeros((k, k))
    for j in range(k - 1):
        vel[j + 1] = vel[j] + 0.5 * dt_s * (eye[j] + eye[j + 1])
        pos[j + 1] = pos[j] + dt_s * vel[j] + dt_s**2 * (eye[j] / 3.0 + eye[j + 1] / 6.0)
    return pos, vel


@dataclass(frozen=True)
class RowGroup:
    """One kind of row, one row per sample in `samples`, in its block's signals."""

    name: str
    block: int
    matrix: sp.csr_matrix
    """(R, 3K) rows over the block's signals [pos; vel; acc], divided by `nominal`."""
    samples: np.ndarray
    """The sample k each row bounds."""
    weight: float
    """ρ of the soft penalty ρ/2·w² (w: violation as a fraction of `nominal`); 0: a hard row."""
    nominal: float
    rows: slice
    """Where the group's rows stand in the stacked bounds."""


@dataclass(frozen=True)
class GroupSpec:
    """A row group: ``operator @ signal`` of `block` for the samples `samples`."""

    name: str
    block: int
    signal: str
    operator: np.ndarray
    """(R, K) rows on the signal's K samples."""
    samples: np.ndarray
    weight: float
    nominal: float


def _signal_rows(k: int, signal: str, operator: np.ndarray) -> sp.csr_matrix:
    """`operator` (R, K) on one signal, as rows over a block's signals (3K columns)."""
    out = np.zeros((operator.shape[0], 3 * k))
    out[:, _SIGNAL[signal] * k:(_SIGNAL[signal] + 1) * k] = operator
    out[np.abs(out) < 1e-12 * max(np.abs(operator).max(), 1.0)] = 0.0
    return sp.csr_matrix(out)


class ComfortQP:
    """The constant matrices of both assemblies and the row layout (`specs` in the order of the
    stacked bounds)."""

    def __init__(self, steps: int, dt_s: float, w_ref: float, w_acc: float, w_jerk: float, specs: list[GroupSpec]):
        self.k = k = steps + 1
        self.dt_s = dt_s
        self.pos_map, self.vel_map = integration_maps(k, dt_s)
        maps = kernels.banded(self.pos_map, self.vel_map)
        self._integration = (maps.matrices, maps.band)
        self.free = (np.arange(1, k), np.arange(k))
        """Free accelerations of LON (a_0 = 0 fixed) and LAT."""
        self.signal_maps = [np.vstack([self.pos_map[:, f], self.vel_map[:, f], np.eye(k)[:, f]]) for f in self.free]
        """Per block, the (3K, n_free) map from its free accelerations to its signals."""
        groups, start = [], 0
        for spec in specs:
            matrix = _signal_rows(k, spec.signal, spec.operator / spec.nominal)
            groups.append(RowGroup(spec.name, spec.block, matrix, spec.samples, spec.weight, spec.nominal,
                                   slice(start, start + matrix.shape[0])))
            start += matrix.shape[0]
        self.groups = {g.name: g for g in groups}
        self.m = start
        self.weights = np.concatenate([np.full(g.matrix.shape[0], g.weight) for g in groups])
        """Per row ρ (0: hard)."""
        self.soft = self.weights > 0
        self.inv_nominal = np.concatenate([np.full(g.matrix.shape[0], 1.0 / g.nominal) for g in groups])
        self.w_ref = w_ref
        self.w_acc = w_acc
        self.w_jerk = w_jerk
        diff = np.diff(np.eye(k), axis=0) / dt_s
        self.accel_cost = 2.0 * (w_acc * np.eye(k) + w_jerk * diff.T @ diff)
        """q of the acceleration part is ``accel_cost @ offset`` (the cost is on acc + offset)."""
        block_hessian = np.zeros((3 * k, 3 * k))
        block_hessian[:k, :k] = 2.0 * w_ref * np.eye(k)
        block_hessian[2 * k:, 2 * k:] = self.accel_cost
        self.signal_hessian = block_hessian
        self._condensed(groups)
        self._linear_cost_map()
        self._with_slacks()

    # ----- assemblies --------------------------------------------------------------------
    def _condensed(self, groups: list[RowGroup]) -> None:
        """H, A (dense) over the free accelerations of both blocks."""
        sizes = [len(f) for f in self.free]
        self.n_condensed = sum(sizes)
        self.condensed_cols = (slice(0, sizes[0]), slice(sizes[0], sizes[0] + sizes[1]))
        A = np.zeros((self.m, self.n_condensed))
        for g in groups:
            A[g.rows, self.condensed_cols[g.block]] = g.matrix @ self.signal_maps[g.block]
        self.condensed_A = A
        H = np.zeros((self.n_condensed, self.n_condensed))
        for block in (LON, LAT):
            T, cols = self.signal_maps[block], self.condensed_cols[block]
            H[cols, cols] = T.T @ self.signal_hessian @ T
        self.condensed_H = H
        self._neg_inverse_H = -np.linalg.inv(H)
        """−H⁻¹ (H is constant and positive definite): the unconstrained optimum is ``−H⁻¹ f``."""

    def _linear_cost_map(self) -> None:
        """The (n, 4K) map from [ref LON, ref LAT, offset LON, offset LAT] to f: per block,
        ``Tᵀ q`` with q's position part −2 w_ref ref and its acceleration part accel_cost @ c."""
        k = self.k
        f_map = np.zeros((self.n_condensed, 4 * k))
        for block in (LON, LAT):
            T, cols = self.signal_maps[block], self.condensed_cols[block]
            f_map[cols, block * k:(block + 1) * k] = -2.0 * self.w_ref * T[:k].T
            f_map[cols, (2 + block) * k:(3 + block) * k] = T[2 * k:].T @ self.accel_cost
        self._f_map = f_map

    def _with_slacks(self) -> None:
        """The same QP for solvers without soft constraints: one slack w per soft row,
        ``l ≤ A x − w ≤ u`` and cost ρ/2 w² (P upper triangle and A as csc)."""
        soft = np.flatnonzero(self.soft)
        self.n_slack = len(soft)
        self.slack_P = sp.block_diag([sp.csc_matrix(self.condensed_H), sp.diags(self.weights[soft])], format="csc")
        slack = sp.csr_matrix((-np.ones(self.n_slack), (soft, np.arange(self.n_slack))), shape=(self.m, self.n_slack))
        self.slack_A = sp.hstack([sp.csr_matrix(self.condensed_A), slack], format="csc")

    # ----- per call ----------------------------------------------------------------------
    def linear_cost(self, ref_m: np.ndarray, accel_offset: np.ndarray) -> np.ndarray:
        """f (the condensed QP's q) of the cost ``w_ref Σ (p − ref)² + w_acc Σ (a + c)²
        + w_jerk Σ (Δa/Δt + Δc/Δt)²``, ref and offsets c (K, 2) with columns LON, LAT."""
        return self._f_map @ np.concatenate([ref_m.T.reshape(-1), accel_offset.T.reshape(-1)])

    def signals(self, accel: np.ndarray) -> np.ndarray:
        """(2, 3, K) [block][pos, vel, acc][k] of the accelerations (K, 2) (columns LON, LAT):
        ``pos_map @ accel``, ``vel_map @ accel`` and ``accel`` (`solvers.kernels.signals`)."""
        return kernels.signals(np.ascontiguousarray(accel, dtype=np.float64), *self._integration)

    def closed_form(self, f: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray | None:
        """The condensed variables of the optimum where no row binds: ``−H⁻¹f`` if it meets every
        row's bounds (then it is the optimum of both forms, every slack 0), else None."""
        free = self._neg_inverse_H @ f
        rows = self.condensed_A @ free
        return free if bool(np.all(rows >= lower) and np.all(rows <= upper)) else None

    def accel_of(self, free: np.ndarray) -> np.ndarray:
        """(K, 2) accelerations of LON and LAT from the condensed variables (the first
        `n_condensed` entries of `free`); the inverse of `free_of`."""
        accel = np.zeros((self.k, 2))
        accel[self.free[LON], 0] = free[self.condensed_cols[LON]]
        accel[self.free[LAT], 1] = free[self.condensed_cols[LAT]]
        return accel

    def free_of(self, accel: np.ndarray) -> np.ndarray:
        """The condensed variables (free accelerations) of accelerations (K, 2)."""
        return np.concatenate([accel[self.free[LON], 0], accel[self.free[LAT], 1]])

    def row_values(self, free: np.ndarray) -> np.ndarray:
        """Every row's value (normalised) at the free accelerations `free`."""
        return self.condensed_A @ free

    def objective(self, signals: np.ndarray, ref_m: np.ndarray, accel_offset: np.ndarray,
                  excess: np.ndarray) -> float:
        """The QP's cost at `signals`, with the constant term that makes it a sum of squares and
        the soft rows' penalty for their `excess` (back ends agree on this number)."""
        return kernels.objective(signals, ref_m, accel_offset, self.weights, excess, self.w_ref, self.w_acc,
                                 self.w_jerk, self.dt_s)

