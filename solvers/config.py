"""Typed, validated settings of the smoother and the refiner (`configs/solver.yaml`).

Pydantic schemas like every config of the project, built here on pydantic alone because `solvers`
imports nothing from `hybridplan`. The defaults equal the YAML file (a test checks it). Strict:
an unknown key, a value of the wrong type (no "yes" for true, no 4000.0 for an integer, no string
for a number), a non-finite number or a value out of range is a `SolverConfigError` whose one-line
message names the key path, so a typo never falls back silently to a default.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar, Literal, Mapping, TypeVar, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator

__all__ = ["SolverConfigError", "OsqpSettings", "DaqpSettings", "BACKENDS", "SmootherConfig", "RefinerConfig",
           "SolverConfig"]


S = TypeVar("S", bound="_SolverSchema")


class SolverConfigError(ValueError):
    """A solver config has an unknown key or a bad value; the one-line message names its key path."""


def _message(where: str, cls: type[BaseModel], exc: ValidationError) -> str:
    """One line per pydantic error, joined: `where.key.path: what (got value)`."""
    lines = []
    for err in exc.errors():
        path = [where, *map(str, err["loc"])]
        if err["type"] == "extra_forbidden":
            allowed = ", ".join(_schema_at(cls, path[1:-1]).model_fields)
            lines.append(f"{'.'.join(path[:-1])}: unknown key {path[-1]!r} (allowed: {allowed})")
        else:
            what = str(err["ctx"]["error"]) if err["type"] == "value_error" else err["msg"]
            lines.append(f"{'.'.join(path)}: {what} (got {err['input']!r})")
    return "; ".join(lines)


def _schema_at(cls: type[BaseModel], path: list[str]) -> type[BaseModel]:
    """The nested schema that the key path `path` leads to from `cls`."""
    for name in path:
        cls = cls.model_fields[name].annotation
    return cls


class _RaisesSolverConfigError(type(BaseModel)):
    """Metaclass of the schemas: a schema called directly (`RefinerConfig(steps=0)`) raises a one-line
    `SolverConfigError` too. Nested validation never calls the metaclass, so errors are converted once."""

    def __call__(cls, *args: Any, **kwargs: Any):
        try:
            return super().__call__(*args, **kwargs)
        except ValidationError as exc:
            raise SolverConfigError(_message(cls.__name__, cls, exc)) from None


class _SolverSchema(BaseModel, metaclass=_RaisesSolverConfigError):
    """Base of the solver schemas: frozen, strict types (no "yes" for true, no 4000.0 for an integer),
    unknown keys and inf/NaN rejected, errors raised as `SolverConfigError`."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)
    KEY: ClassVar[str]
    """Root of the key paths in messages from `from_dict` (the schema's key in the YAML file)."""

    @classmethod
    def from_dict(cls: type[S], data: Mapping[str, Any]) -> S:
        """Validate `data` (the schema's part of the YAML file); errors name `KEY.key.path`."""
        if not isinstance(data, Mapping):
            raise SolverConfigError(f"{cls.KEY}: expected a mapping, got {type(data).__name__}")
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise SolverConfigError(_message(cls.KEY, cls, exc)) from None


class OsqpSettings(_SolverSchema):
    """OSQP settings of the direct smoother path (also passed to OSQP through qpsolvers)."""

    KEY: ClassVar[str] = "osqp"

    eps_abs: float = Field(1e-2, gt=0)
    """Rows are in fractions of their bound and the smoother keeps a margin of a fifth of each
    bound, so 1% is far inside what the comfort check can notice (the output is rebuilt from
    the accelerations, so nothing else depends on the tolerance)."""
    eps_rel: float = Field(1e-2, gt=0)
    max_iter: int = Field(4000, gt=0)
    polishing: bool = False
    """Polishing factorises a reduced system each call, the cost a constant matrix avoids."""
    warm_starting: bool = True
    """Start from the previous call's primal and dual solution (same matrices, always valid)."""
    adaptive_rho: bool = True
    """OSQP refactorises only when it changes rho (the matrices never change); a fixed rho
    needs about 2.5 times the iterations on this QP."""
    check_termination: int = Field(10, gt=0)
    """Iterations between convergence checks (OSQP's default is 25)."""
    adaptive_rho_interval: int = Field(0, ge=0)
    """Iterations between rho updates (0: OSQP chooses from the set-up time)."""
    scaling: int = Field(10, ge=0)
    """Ruiz equilibration iterations."""
    rho: float = Field(0.1, gt=0)

    def as_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``osqp.OSQP.setup`` (verbose off)."""
        return {**self.model_dump(), "verbose": False}


class DaqpSettings(_SolverSchema):
    """DAQP settings of the direct smoother path."""

    KEY: ClassVar[str] = "daqp"

    primal_tol: float = Field(1e-6, gt=0)
    iter_limit: int = Field(1000, gt=0)


Backend = Literal["osqp", "daqp", "clarabel", "proxqp", "piqp", "qpsolvers:osqp", "qpsolvers:clarabel",
                  "qpsolvers:proxqp", "qpsolvers:piqp", "qpsolvers:daqp"]
BACKENDS: tuple[str, ...] = get_args(Backend)
"""`SmootherConfig.backend` values: direct OSQP or DAQP (persistent, warm), or a qpsolvers solver."""


class SmootherConfig(_SolverSchema):
    """`KinematicSmoother` settings: QP weights, corridor, comfort margin, passes, back end."""

    KEY: ClassVar[str] = "smoother"

    dt_s: float = Field(0.1, gt=0)
    """Time step of the QP's samples (t = 0, dt, ..., horizon)."""
    horizon_s: float = Field(4.0, gt=0)
    """A whole number (>= 4) of `dt_s` steps."""
    w_acc: float = Field(0.02, gt=0)
    """Weight of Σ‖acceleration‖² ((m/s²)²) over the samples."""
    w_jerk: float = Field(0.001, gt=0)
    """Weight of Σ‖jerk‖² ((m/s³)²)."""
    w_ref: float = Field(1.0, gt=0)
    """Weight of Σ‖p − p_ref‖² (m²)."""
    corridor_lon_m: float = Field(1.5, gt=0)
    """Half-length of the (soft) corridor box along the base heading."""
    corridor_lat_m: float = Field(1.0, gt=0)
    """Half-width of the (soft) corridor box across the base heading."""
    comfort_margin: float = Field(0.8, gt=0, le=1)
    """Fraction of each EPDMS comfort bound the QP's rows may use."""
    comfort_weight: float = Field(1.0e5, gt=0)
    """ρ of the comfort rows' penalty ρ/2·w², w the violation as a fraction of the row's bound."""
    corridor_weight: float = Field(10.0, gt=0)
    """ρ of the corridor rows' penalty: far below `comfort_weight`, so the output leaves the
    corridor where the reference itself is not comfortable within it."""
    base_smoothing: float = Field(10.0, ge=1)
    """The base (the first pass's linearisation point and frame) minimises the same cost with
    `w_acc` and `w_jerk` × this: a smoother frame turns less, so the rows' linearisation, which leaves
    out the frame's turning, holds better and fewer calls need a second pass (1: the QP's own
    unconstrained optimum)."""
    heading_speed_floor_mps: float = Field(1.0, gt=0)
    """Below this speed the output heading leans back on the reference heading."""
    max_slip: float = Field(0.3, gt=0)
    """Largest lateral speed across the base heading per unit forward speed (soft): a car does
    not slide sideways, least of all at rest."""
    max_passes: int = Field(15, ge=1)
    """QP solves per call: a pass after the first runs only when the exact comfort check fails,
    relinearised around the previous pass and with the rows tightened where the check failed."""
    tighten: float = Field(0.9, gt=0, lt=1)
    """A failing row's bound is scaled by tighten × bound / value of the failing metric."""
    closed_form: bool = True
    """Before calling the back end, a pass takes the QP's unconstrained optimum where it meets every
    row (`ComfortQP.closed_form`: then it is the exact optimum, and no solver needs to run); False
    hands every pass to the back end."""
    backend: Backend = "osqp"
    """One of `BACKENDS`: "osqp" / "daqp" (direct, persistent, warm-started) or a qpsolvers
    solver ("clarabel", "proxqp", "piqp", "qpsolvers:osqp", ...)."""
    backend_eps: float = Field(1e-7, gt=0)
    """Absolute tolerance handed to qpsolvers back ends other than OSQP."""
    osqp: OsqpSettings = Field(default_factory=OsqpSettings)
    daqp: DaqpSettings = Field(default_factory=DaqpSettings)

    @field_validator("horizon_s")
    @classmethod
    def _whole_steps(cls, horizon_s: float, info: ValidationInfo) -> float:
        dt_s = info.data.get("dt_s")
        if dt_s is not None:
            steps = horizon_s / dt_s
            if abs(steps - round(steps)) >= 1e-9 or round(steps) < 4:
                raise ValueError(f"must be a whole number (>= 4) of dt_s steps ({dt_s})")
        return horizon_s

    @property
    def steps(self) -> int:
        """Number of QP steps N (N + 1 samples)."""
        return int(round(self.horizon_s / self.dt_s))


class RefinerConfig(_SolverSchema):
    """`BicycleRefiner` settings: model, limits, cost weights and IPOPT options."""

    KEY: ClassVar[str] = "refiner"

    dt_s: float = Field(0.1, gt=0)
    steps: int = Field(40, gt=0)
    wheelbase_m: float = Field(2.8, gt=0)
    max_steer_rad: float = Field(0.6, gt=0)
    max_steer_rate_radps: float = Field(0.6, gt=0)
    accel_min_mps2: float = Field(-3.2, lt=0)
    accel_max_mps2: float = Field(1.9, gt=0)
    max_jerk_mps3: float = Field(3.3, gt=0)
    w_pos: float = Field(10.0, gt=0)
    """Weight of Σ‖(x, y) − reference‖² (m²)."""
    w_heading: float = Field(1.0, gt=0)
    """Weight of Σ(ψ − ψ_ref)² (rad²)."""
    w_accel: float = Field(0.1, gt=0)
    w_steer: float = Field(0.1, gt=0)
    w_jerk: float = Field(0.1, gt=0)
    w_steer_rate: float = Field(1.0, gt=0)
    max_iter: int = Field(200, gt=0)
    tol: float = Field(1e-6, gt=0)
    warm_start: bool = True
    """Start each solve from the previous solution's controls (states from the reference)."""


class SolverConfig(_SolverSchema):
    """The whole of `configs/solver.yaml`."""

    KEY: ClassVar[str] = "solver"

    smoother: SmootherConfig = Field(default_factory=SmootherConfig)
    refiner: RefinerConfig = Field(default_factory=RefinerConfig)

    @classmethod
    def from_yaml(cls, path: str | Path) -> "SolverConfig":
        """Read and validate a YAML file; errors name the file and the key path."""
        import yaml

        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise SolverConfigError(f"{path}: cannot read ({' '.join(str(exc).split())})") from None
        try:
            return cls.from_dict({} if data is None else data)
        except SolverConfigError as exc:
            raise SolverConfigError(f"{path}: {exc}") from None
