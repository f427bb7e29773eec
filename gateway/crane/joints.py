"""The crane's joints: their names, order and units (one home for each).

Inside everything is SI: the slew and both arms in rad, the telescope in m. Files, the
CLI and the DBC speak degrees for the angles; ``to_si`` and ``from_si`` are the only
conversions, at those edges.
"""

from __future__ import annotations

import math
from typing import NamedTuple

#: The crane's joints, in the order the DBC and the paper list them (eps, alpha, beta, dt).
JOINTS: tuple[str, ...] = ("slew", "inner", "outer", "telescope")
#: Joints whose coordinate is an angle (rad inside, deg at the edges); the telescope's is a
#: length (m).
ROTARY_JOINTS: frozenset[str] = frozenset({"slew", "inner", "outer"})


#: One degree in rad: the factor of every deg -> rad conversion (``math.radians``'s).
RAD_PER_DEG = math.radians(1.0)


def human_unit(joint: str) -> str:
    """The unit a person reads a joint's coordinate in: "deg" or "m"."""
    return "deg" if joint in ROTARY_JOINTS else "m"


def to_si(joint: str, value: float) -> float:
    """A coordinate in ``human_unit(joint)`` in SI (deg -> rad; m stays m)."""
    return math.radians(value) if joint in ROTARY_JOINTS else value


def from_si(joint: str, value: float) -> float:
    """A coordinate in SI in ``human_unit(joint)`` (rad -> deg; m stays m)."""
    return math.degrees(value) if joint in ROTARY_JOINTS else value


class Joints(NamedTuple):
    """A crane configuration, SI: slew, inner, outer in rad, telescope in m."""

    slew: float
    inner: float
    outer: float
    telescope: float

    @classmethod
    def from_human(cls, slew_deg: float, inner_deg: float, outer_deg: float, tele_m: float):
        return cls(
            *(
                to_si(j, v)
                for j, v in zip(JOINTS, (slew_deg, inner_deg, outer_deg, tele_m), strict=True)
            )
        )

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.slew, self.inner, self.outer, self.telescope)
