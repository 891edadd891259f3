"""Schema of `configs/data.yaml`: sampling windows, crop radii, the command rule, families, splits."""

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


FAMILIES = {"ngsim_highway": ["USA_US101"], "ngsim_urban": ["USA_Lanker", "USA_Peach"],
            "sumo": ["CHN_Sha", "DEU_Muc"], "sind": ["CHN_SIND"]}
OTHER_FAMILY = "other"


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
    families: dict[str, list[str]] = Field(default_factory=lambda: {k: list(v) for k, v in FAMILIES.items()})
    """Family name → map-name prefixes (the part before the first '-'); unlisted prefixes are `other`."""
    min_ego_travel_m: dict[str, float] = Field(default_factory=lambda: {"sind": 1.0})
    """Per family: drop samples whose ego gets less than this far over t0-1.5 s .. t0+4 s (parked)."""
    entry_match_m: float = Field(10.0, gt=0)
    """A road user first recorded after the record's start within this distance of the start of a lane
    without predecessors, heading along it, entered the map there (`MapData.entry_lane_ids`)."""
    join_windows: bool = True
    """Join consecutive windows `<recording>_<start>_T-<end>` of one recording into one record."""

    @model_validator(mode="after")
    def _known_families(self):
        known = set(self.families) | {OTHER_FAMILY}
        unknown = sorted(set(self.min_ego_travel_m) - known)
        if unknown:
            raise ValueError(f"min_ego_travel_m: unknown families {unknown}; families are {sorted(known)}")
        if any(v < 0 for v in self.min_ego_travel_m.values()):
            raise ValueError("min_ego_travel_m: distances must be >= 0")
        seen: dict[str, str] = {}
        for family, prefixes in self.families.items():
            for prefix in prefixes:
                if prefix in seen:
                    raise ValueError(f"families: prefix {prefix!r} is in both {seen[prefix]!r} and {family!r}")
                seen[prefix] = family
        return self

    def family_of(self, map_name: str) -> str:
        """`USA_Lanker-2` → `ngsim_urban`; a prefix no family lists → `other`."""
        prefix = map_name.split("-")[0]
        for family, prefixes in self.families.items():
            if prefix in prefixes:
                return family
        return OTHER_FAMILY
