"""The EPDMS metric names in one place: which are gates, which are averaged and with what default weight,
which the human filter masks (../shared/docs/epdms-spec.md; NAVSIM v2).

A `Metric` is a lower-case string (`Metric.NC == "nc"`, the `ScoreTable` field); `Metric.NC.name` is
the upper-case label of tables and of the planner's ranking config.
"""

from __future__ import annotations

from enum import Enum
from types import MappingProxyType


class Metric(str, Enum):
    NC = "nc"
    """No at-fault collision."""
    DAC = "dac"
    """Drivable area compliance."""
    DDC = "ddc"
    """Driving direction compliance."""
    TLC = "tlc"
    """Traffic light compliance."""
    EP = "ep"
    """Ego progress."""
    TTC = "ttc"
    """Time to collision."""
    LK = "lk"
    """Lane keeping."""
    HC = "hc"
    """History comfort."""
    EC = "ec"
    """Extended (two-frame) comfort."""

    __str__ = str.__str__
    __format__ = str.__format__


EPDMS = "epdms"
"""The aggregate: the product of the gates times the weighted mean of the averaged metrics."""
GATES = (Metric.NC, Metric.DAC, Metric.DDC, Metric.TLC)
"""Multiplied together: one failing gate zeroes the score."""
WEIGHTED = (Metric.EP, Metric.TTC, Metric.LK, Metric.HC, Metric.EC)
"""Averaged with weights."""
DEFAULT_WEIGHTS = MappingProxyType({Metric.EP: 5.0, Metric.TTC: 5.0, Metric.LK: 2.0, Metric.HC: 2.0,
                                    Metric.EC: 2.0})
HUMAN_FILTERED = (Metric.NC, Metric.DAC, Metric.DDC, Metric.TLC, Metric.TTC, Metric.LK)
"""What NAVSIM's human filter can mask: it scores the human future alone (so its EP is
self-normalised, never 0) and without its past (so its HC is always 1), and never EC."""
