"""Schema of `configs/data.yaml`: sampling windows, crop radii, the command rule, splits."""

from __future__ import annotations

from pydantic import Field, model_validator

from hybridplan.config import StrictModel


class CommandRule(StrictModel):
    """Command from the route: heading change of the route centerline `lookahead_m` ahead.

    LEFT when the change exceeds +turn_heading_rad, RIGHT below -turn_heading_rad, STRAIGHT
    otherwise; UNKNOWN when less than `min_route_ahead_m` of route lies ahead of the ego.
    """

    lookahead_m: float = Field(40.0, gt=0)
    turn_heading_rad: float = Field(0.5, gt=0, lt=3.2)
    min_route_ahead_m: float = Field(10.0, ge=0)


class SplitFractions(StrictModel):
    train: float = Field(0.7, gt=0, lt=1)
    val: float = Field(0.15, gt=0, lt=1)
    test: float = Field(0.15, gt=0, lt=1)

    @model_validator(mode="after")
    def _sum_to_one(self):
        total = self.train + self.val + self.test
        if abs(total - 1.0) > 1e-6:
            raise ValueError(f"train + val + test must be 1, got {total}")
        return self


class DataConfig(StrictModel):
    stride_s: float = Field(1.0, gt=0)
    ego_types: list[str] = Field(default_factory=lambda: ["car", "truck", "bus"])
    agent_radius_m: float = Field(80.0, gt=0)
    map_radius_m: float = Field(120.0, gt=0)
    route_min_length_m: float = Field(150.0, gt=0)
    require_previous: bool = True
    """Start each ego's t0 grid 0.5 s later so the sample 0.5 s earlier always exists (EC)."""
    default_speed_limit_mps: float = Field(13.9, gt=0)
    speed_limit_by_map_prefix_mps: dict[str, float] = Field(default_factory=lambda: {"USA_US101": 29.1})
    command: CommandRule = Field(default_factory=CommandRule)
    splits: SplitFractions = Field(default_factory=SplitFractions)
