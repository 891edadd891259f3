"""Typed, validated settings of the smoother and the refiner (`configs/solver.yaml`).

Every class has defaults equal to the YAML file and a `from_dict` that rejects an unknown key
(naming it and the allowed keys) and a bad value (naming the field), so a typo never falls
back silently to a default.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import Any, Mapping, TypeVar, get_type_hints

__all__ = ["SolverConfigError", "OsqpSettings", "DaqpSettings", "BACKENDS", "SmootherConfig", "RefinerConfig",
           "SolverConfig"]

T = TypeVar("T")


class SolverConfigError(ValueError):
    """A solver config has an unknown key or a bad value; the message names it."""


class _FieldError(SolverConfigError):
    """A bad value found by a dataclass's own check; `_from_dict` prefixes the key path."""

    def __init__(self, owner: str, name: str, message: str):
        super().__init__(f"{owner}.{name}: {message}")
        self.name, self.message = name, message


def _from_dict(cls: type[T], data: Mapping[str, Any], where: str) -> T:
    """Build dataclass `cls` from `data`, recursing into nested dataclass fields."""
    if not isinstance(data, Mapping):
        raise SolverConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = get_type_hints(cls)
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise SolverConfigError(f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(known)})")
    values = {}
    for name, value in data.items():
        kind = hints[name]
        path = f"{where}.{name}"
        if is_dataclass(kind):
            values[name] = _from_dict(kind, value, path)
        elif kind is bool:
            if not isinstance(value, bool):
                raise SolverConfigError(f"{path}: expected true or false, got {value!r}")
            values[name] = value
        elif kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise SolverConfigError(f"{path}: expected an integer, got {value!r}")
            values[name] = value
        elif kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise SolverConfigError(f"{path}: expected a number, got {value!r}")
            values[name] = float(value)
        elif kind is str:
            if not isinstance(value, str):
                raise SolverConfigError(f"{path}: expected a string, got {value!r}")
            values[name] = value
        else:
            values[name] = value
    try:
        return cls(**values)
    except _FieldError as exc:
        raise SolverConfigError(f"{where}.{exc.name}: {exc.message}") from None


def _require(obj: object, name: str, ok: bool, rule: str) -> None:
    if not ok:
        raise _FieldError(type(obj).__name__, name, f"{rule}, got {getattr(obj, name)!r}")


def _positive(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        _require(obj, name, isinstance(value, (int, float)) and not isinstance(value, bool)
                 and math.isfinite(value) and value > 0, "must be finite and > 0")


@dataclass(frozen=True)
class OsqpSettings:
    """OSQP settings of the direct smoother path (also passed to OSQP through qpsolvers)."""

    eps_abs: float = 1e-2
    """Rows are in fractions of their bound and the smoother keeps a margin of a fifth of each
    bound, so 1% is far inside what the comfort check can notice (the output is rebuilt from
    the accelerations, so nothing else depends on the tolerance)."""
    eps_rel: float = 1e-2
    max_iter: int = 4000
    polishing: bool = False
    """Polishing factorises a reduced system each call, the cost a constant matrix avoids."""
    warm_starting: bool = True
    """Start from the previous call's primal and dual solution (same matrices, always valid)."""
    adaptive_rho: bool = True
    """OSQP refactorises only when it changes rho (the matrices never change); a fixed rho
    needs about 2.5 times the iterations on this QP."""
    check_termination: int = 10
    """Iterations between convergence checks (OSQP's default is 25)."""
    adaptive_rho_interval: int = 0
    """Iterations between rho updates (0: OSQP chooses from the set-up time)."""
    scaling: int = 10
    """Ruiz equilibration iterations."""
    rho: float = 0.1

    def __post_init__(self):
        _positive(self, "eps_abs", "eps_rel", "max_iter", "check_termination", "rho")
        for name in ("scaling", "adaptive_rho_interval"):
            value = getattr(self, name)
            _require(self, name, isinstance(value, int) and value >= 0, "must be an integer >= 0")

    def as_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``osqp.OSQP.setup`` (verbose off)."""
        return {**asdict(self), "verbose": False}


@dataclass(frozen=True)
class DaqpSettings:
    """DAQP settings of the direct smoother path."""

    primal_tol: float = 1e-6
    iter_limit: int = 1000

    def __post_init__(self):
        _positive(self, "primal_tol", "iter_limit")


BACKENDS = ("osqp", "daqp", "clarabel", "proxqp", "piqp", "qpsolvers:osqp", "qpsolvers:clarabel",
            "qpsolvers:proxqp", "qpsolvers:piqp", "qpsolvers:daqp")
"""`SmootherConfig.backend` values: direct OSQP or DAQP (persistent, warm), or a qpsolvers solver."""


@dataclass(frozen=True)
class SmootherConfig:
    """`KinematicSmoother` settings: QP weights, corridor, comfort margin, passes, back end."""

    dt_s: float = 0.1
    """Time step of the QP's samples (t = 0, dt, ..., horizon)."""
    horizon_s: float = 4.0
    w_acc: float = 0.02
    """Weight of Σ‖acceleration‖² ((m/s²)²) over the samples."""
    w_jerk: float = 0.001
    """Weight of Σ‖jerk‖² ((m/s³)²)."""
    w_ref: float = 1.0
    """Weight of Σ‖p − p_ref‖² (m²)."""
    corridor_lon_m: float = 1.5
    """Half-length of the (soft) corridor box along the base heading."""
    corridor_lat_m: float = 1.0
    """Half-width of the (soft) corridor box across the base heading."""
    comfort_margin: float = 0.8
    """Fraction of each EPDMS comfort bound the QP's rows may use."""
    comfort_weight: float = 1.0e5
    """ρ of the comfort rows' penalty ρ/2·w², w the violation as a fraction of the row's bound."""
    corridor_weight: float = 10.0
    """ρ of the corridor rows' penalty: far below `comfort_weight`, so the output leaves the
    corridor where the reference itself is not comfortable within it."""
    heading_speed_floor_mps: float = 1.0
    """Below this speed the output heading leans back on the reference heading."""
    max_slip: float = 0.3
    """Largest lateral speed across the base heading per unit forward speed (soft): a car does
    not slide sideways, least of all at rest."""
    max_passes: int = 5
    """QP solves per call: a pass after the first runs only when the exact comfort check fails,
    relinearised around the previous pass and with the rows tightened where the check failed."""
    tighten: float = 0.9
    """A failing row's bound is scaled by tighten × bound / value of the failing metric."""
    backend: str = "osqp"
    """One of `BACKENDS`: "osqp" / "daqp" (direct, persistent, warm-started) or a qpsolvers
    solver ("clarabel", "proxqp", "piqp", "qpsolvers:osqp", ...)."""
    backend_eps: float = 1e-7
    """Absolute tolerance handed to qpsolvers back ends other than OSQP."""
    osqp: OsqpSettings = field(default_factory=OsqpSettings)
    daqp: DaqpSettings = field(default_factory=DaqpSettings)

    def __post_init__(self):
        _positive(self, "dt_s", "horizon_s", "w_acc", "w_jerk", "w_ref", "corridor_lon_m",
                  "corridor_lat_m", "heading_speed_floor_mps", "backend_eps", "comfort_weight", "corridor_weight",
                  "max_slip")
        steps = self.horizon_s / self.dt_s
        _require(self, "horizon_s", abs(steps - round(steps)) < 1e-9 and round(steps) >= 4,
                 "must be a whole number (>= 4) of dt_s steps")
        _require(self, "comfort_margin", 0 < self.comfort_margin <= 1, "must be in (0, 1]")
        _require(self, "tighten", 0 < self.tighten < 1, "must be in (0, 1)")
        _require(self, "max_passes", isinstance(self.max_passes, int) and self.max_passes >= 1,
                 "must be an integer >= 1")
        _require(self, "backend", self.backend in BACKENDS, f"must be one of {', '.join(BACKENDS)}")

    @property
    def steps(self) -> int:
        """Number of QP steps N (N + 1 samples)."""
        return int(round(self.horizon_s / self.dt_s))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "SmootherConfig":
        return _from_dict(cls, data, "smoother")


@dataclass(frozen=True)
class RefinerConfig:
    """`BicycleRefiner` settings: model, limits, cost weights and IPOPT options."""

    dt_s: float = 0.1
    steps: int = 40
    wheelbase_m: float = 2.8
    max_steer_rad: float = 0.6
    max_steer_rate_radps: float = 0.6
    accel_min_mps2: float = -3.2
    accel_max_mps2: float = 1.9
    max_jerk_mps3: float = 3.3
    w_pos: float = 10.0
    """Weight of Σ‖(x, y) − reference‖² (m²)."""
    w_heading: float = 1.0
    """Weight of Σ(ψ − ψ_ref)² (rad²)."""
    w_accel: float = 0.1
    w_steer: float = 0.1
    w_jerk: float = 0.1
    w_steer_rate: float = 1.0
    max_iter: int = 200
    tol: float = 1e-6
    warm_start: bool = True
    """Start each solve from the previous solution's controls (states from the reference)."""

    def __post_init__(self):
        _positive(self, "dt_s", "steps", "wheelbase_m", "max_steer_rad", "max_steer_rate_radps",
                  "accel_max_mps2", "max_jerk_mps3", "w_pos", "w_heading", "w_accel", "w_steer",
                  "w_jerk", "w_steer_rate", "max_iter", "tol")
        _require(self, "accel_min_mps2", math.isfinite(self.accel_min_mps2) and self.accel_min_mps2 < 0,
                 "must be finite and < 0")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "RefinerConfig":
        return _from_dict(cls, data, "refiner")


@dataclass(frozen=True)
class SolverConfig:
    """The whole of `configs/solver.yaml`."""

    smoother: SmootherConfig = field(default_factory=SmootherConfig)
    refiner: RefinerConfig = field(default_factory=RefinerConfig)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "SolverConfig":
        return _from_dict(cls, data, "solver")

    @classmethod
    def from_yaml(cls, path: str | Path) -> "SolverConfig":
        """Read and validate a YAML file; errors name the file and the key."""
        import yaml

        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise SolverConfigError(f"{path}: cannot read ({exc})") from None
        try:
            return cls.from_dict(data)
        except SolverConfigError as exc:
            raise SolverConfigError(f"{path}: {exc}") from None

