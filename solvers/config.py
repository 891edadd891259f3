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

__all__ = ["SolverConfigError", "OsqpSettings", "SmootherConfig", "RefinerConfig", "SolverConfig"]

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

    eps_abs: float = 1e-3
    eps_rel: float = 1e-3
    max_iter: int = 1000
    polishing: bool = True
    warm_starting: bool = True
    adaptive_rho: bool = True
    check_termination: int = 5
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
class SmootherConfig:
    """`KinematicSmoother` settings: QP weights, corridor, comfort margin, back end, OSQP."""

    dt_s: float = 0.1
    """Time step of the QP's positions (t = 0, dt, ..., horizon)."""
    horizon_s: float = 4.0
    w_acc: float = 0.02
    """Weight of Σ‖acceleration‖² ((m/s²)²) over the samples."""
    w_jerk: float = 0.001
    """Weight of Σ‖jerk‖² ((m/s³)²)."""
    w_ref: float = 1.0
    """Weight of Σ‖p − p_ref‖² (m²)."""
    corridor_lon_m: float = 1.5
    """Half-length of the corridor box along the reference heading."""
    corridor_lat_m: float = 1.0
    """Half-width of the corridor box across the reference heading."""
    comfort_margin: float = 0.8
    """Fraction of each EPDMS comfort bound the QP may use."""
    heading_speed_floor_mps: float = 1.0
    """Below this speed the output heading leans back on the reference heading."""
    max_passes: int = 3
    """QP solves per call: a pass after the first runs only when the comfort check fails, with
    the bounds relinearised around the previous pass."""
    backend: str = "osqp"
    """"osqp" (direct, persistent, warm-started) or a qpsolvers solver name ("clarabel",
    "proxqp", "piqp", "qpsolvers:osqp")."""
    fallback_backend: str = "clarabel"
    """qpsolvers back end for a pass that OSQP ends without a solution or an infeasibility
    proof (maximum iterations), or with a hard row off by more than `hard_tol`; "none" keeps
    OSQP's answer."""
    backend_eps: float = 1e-7
    """Absolute tolerance handed to qpsolvers back ends other than OSQP."""
    hard_tol: float = 1e-4
    """Largest violation of the initial state, the corridor or no-reversing (m, m/s, m/s²)
    accepted from OSQP (exceeded only where polishing failed) before the pass goes to
    `fallback_backend`."""
    osqp: OsqpSettings = field(default_factory=OsqpSettings)

    def __post_init__(self):
        _positive(self, "dt_s", "horizon_s", "w_acc", "w_jerk", "w_ref", "corridor_lon_m",
                  "corridor_lat_m", "heading_speed_floor_mps", "backend_eps", "hard_tol")
        steps = self.horizon_s / self.dt_s
        _require(self, "horizon_s", abs(steps - round(steps)) < 1e-9 and round(steps) >= 4,
                 "must be a whole number (>= 4) of dt_s steps")
        _require(self, "comfort_margin", 0 < self.comfort_margin <= 1, "must be in (0, 1]")
        _require(self, "max_passes", isinstance(self.max_passes, int) and self.max_passes >= 1,
                 "must be an integer >= 1")
        allowed = ("osqp", "clarabel", "proxqp", "piqp", "qpsolvers:osqp", "qpsolvers:clarabel",
                   "qpsolvers:proxqp", "qpsolvers:piqp")
        _require(self, "backend", self.backend in allowed, f"must be one of {', '.join(allowed)}")
        fallbacks = ("none", "clarabel", "proxqp", "piqp")
        _require(self, "fallback_backend", self.fallback_backend in fallbacks, f"must be one of {', '.join(fallbacks)}")

    @property
    def steps(self) -> int:
        """Number of QP steps N (N + 1 positions)."""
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

