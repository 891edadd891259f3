"""Pure numeric optimisation for the planner's last stage: arrays in, arrays out.

- `KinematicSmoother`: constant-matrix comfort QP on a planned trajectory, never infeasible
  (OSQP or DAQP, persistent and warm; or any qpsolvers back end), `SmoothResult`.
- `BicycleRefiner`: kinematic-bicycle tracking NLP (CasADi Opti + IPOPT), `RefineResult`;
  CasADi is imported only when a refiner is built.
- `comfort_metrics`, `within_comfort`, `ComfortBounds`: the EPDMS history-comfort quantities
  and the one definition of their bounds.
- `solvers.qp`: typed QP helpers (`solve_qp_osqp`, `solve_qp_qpsolvers`, `OsqpWorkspace`).

Nothing here imports the planner (`hybridplan`).
"""

from solvers.bicycle import BicycleRefiner, RefineResult
from solvers.comfort import (
    ComfortBounds,
    comfort_metrics,
    comfort_operators,
    comfort_series,
    comfort_violations,
    within_comfort,
)
from solvers.config import (DaqpSettings, OsqpSettings, RefinerConfig, SmootherConfig, SolverConfig,
                            SolverConfigError)
from solvers.qp import QP, QPResult, QPStatus, solve_qp, solve_qp_osqp, solve_qp_qpsolvers
from solvers.smoother import KinematicSmoother, SmoothResult
from solvers.trajectory import InitialState

__all__ = [
    "BicycleRefiner",
    "ComfortBounds",
    "DaqpSettings",
    "InitialState",
    "KinematicSmoother",
    "OsqpSettings",
    "QP",
    "QPResult",
    "QPStatus",
    "RefineResult",
    "RefinerConfig",
    "SmoothResult",
    "SmootherConfig",
    "SolverConfig",
    "SolverConfigError",
    "comfort_metrics",
    "comfort_operators",
    "comfort_series",
    "comfort_violations",
    "solve_qp",
    "solve_qp_osqp",
    "solve_qp_qpsolvers",
    "within_comfort",
]
