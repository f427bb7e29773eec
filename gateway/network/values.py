"""Typed values at the core's boundary: what a frame means once the codec has decoded it.

Pure (no bus, no clock, no cantools). The shell's codec turns a received frame into a
``DecodedFrame`` whose ``reading`` is one of the small immutable values below; the
validator decides whether the core may use it. In the other direction the core hands the
shell a ``LimitsCommand``, ``StopCommand`` or ``StatusReport`` and the codec encodes it.

Units: SI inside (rad, m, N, m/s, kg); percent where the network speaks percent (``_pct``).
The codec converts deg -> rad and kN -> N at the edge. Every field name carries its unit,
except ``JointReading.value``, whose unit depends on the joint (rad, or m for the
telescope). The enums' values are the DBC's raw values (a test keeps them in step with
the DBC's value tables).

What is made per received frame or per decision (the readings, ``StatusReport``,
``DecodedFrame``) is a NamedTuple: immutable like a frozen dataclass, and several times
cheaper to build, which counts at up to 9,000 frames a second.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

from gateway.network.faults import FaultKind


class SensorStatus(IntEnum):
    """A sensor node's own verdict on its value (DBC signal ``Status``)."""

    INIT = 0  # starting up, no valid value yet
    OK = 1
    DEGRADED = 2  # valid but less accurate (e.g. one of two redundant channels lost)
    FAULT = 3  # no valid value


#: Status values that carry a usable value; anything else is a SENSOR_FAULT.
USABLE_STATUS: frozenset[int] = frozenset({SensorStatus.OK, SensorStatus.DEGRADED})


_STATUS_BY_RAW: dict[int, SensorStatus] = {int(s): s for s in SensorStatus}


def sensor_status(raw: int) -> SensorStatus:
    """The ``SensorStatus`` of a raw Status value; an undefined value counts as ``FAULT``."""
    return _STATUS_BY_RAW.get(raw, SensorStatus.FAULT)


class Mode(IntEnum):
    """The gateway's mode, sent in ``GatewayLimits.Mode``."""

    NORMAL = 0  # no limitation in force
    LIMITING = 1  # some joint speeds limited
    STOP = 2  # all movements stopped for stability
    FAULT = 3  # stopped because an input or the gateway itself is faulty


class StopReason(IntEnum):
    """Why the gateway stops the crane (``GatewayStop.StopReason``)."""

    NONE = 0  # no stop (never sent while a stop is active)
    WB_LIMIT = 1  # Wb at or below the stop threshold
    LOOKAHEAD = 2  # Wb predicted after the valves' reaction time below the threshold
    FAULT = 3  # an input fault (see GatewayStatus.Faults)
    MODEL_MISMATCH = 4  # model and measured channel disagree
    SHUTDOWN = 5  # the service is stopping
    WIND = 6  # wind above the permitted speed
    VALVE = 7  # the valve controller does not follow the limits or lost them


class WatchdogState(IntEnum):
    """The valve controller's watchdog on our ``GatewayLimits`` (``ValveStatus.Watchdog``)."""

    INIT = 0  # no valid GatewayLimits received yet: all stopped
    ACTIVE = 1  # valid GatewayLimits within its timeout: applying them
    TRIPPED = 2  # no valid GatewayLimits within its timeout: all stopped
    STOPPED = 3  # GatewayStop received: all stopped


@dataclass(frozen=True, slots=True)
class RawFrame:
    """A CAN frame as the shell got it from the bus (or as the codec made it for sending)."""

    arbitration_id: int
    data: bytes
    is_extended_id: bool = False


class JointReading(NamedTuple):
    """One joint encoder: ``value`` in rad (slew, inner, outer) or m (telescope)."""

    joint: str  # one of JOINTS
    value: float
    status: SensorStatus


class OutriggerReading(NamedTuple):
    """One outrigger support S(index+1): vertical reaction and extension."""

    support: int  # 0..3 for S1..S4
    reaction_n: float
    extension_m: float
    status: SensorStatus


class OperatorCommand(NamedTuple):
    """The operator's lever requests, signed percent of full speed (+ = coordinate grows)."""

    slew_pct: float
    inner_pct: float
    outer_pct: float
    telescope_pct: float


class WindReading(NamedTuple):
    """Wind speed at the boom tip."""

    speed_m_s: float


class ValveReading(NamedTuple):
    """What the valve controller applies, signed percent, and its watchdog state."""

    slew_pct: float
    inner_pct: float
    outer_pct: float
    telescope_pct: float
    watchdog: WatchdogState


@dataclass(frozen=True, slots=True)
class LimitsCommand:
    """Allowed speed per joint and direction (0..100 %), and the gateway's mode.

    Sent as ``GatewayLimits``; the codec rounds every limit *down* to the DBC's 2 % step.
    """

    slew_pos_pct: float
    slew_neg_pct: float
    inner_pos_pct: float
    inner_neg_pct: float
    outer_pos_pct: float
    outer_neg_pct: float
    telescope_pos_pct: float
    telescope_neg_pct: float
    mode: Mode

    @classmethod
    def of(cls, pct: tuple[float, ...], mode: Mode) -> LimitsCommand:
        """From the eight limits in ``percentages()`` order."""
        if len(pct) != 8:
            raise ValueError(f"eight limits (pos, neg per joint), got {len(pct)}")
        return cls(pct[0], pct[1], pct[2], pct[3], pct[4], pct[5], pct[6], pct[7], mode)

    def percentages(self) -> tuple[float, ...]:
        """The eight limits, pos then neg per joint in JOINTS order (the DBC's order)."""
        return (
            self.slew_pos_pct,
            self.slew_neg_pct,
            self.inner_pos_pct,
            self.inner_neg_pct,
            self.outer_pos_pct,
            self.outer_neg_pct,
            self.telescope_pos_pct,
            self.telescope_neg_pct,
        )


@dataclass(frozen=True, slots=True)
class StopCommand:
    """Stop all movements (``GatewayStop``), with the reason."""

    reason: StopReason


class StatusReport(NamedTuple):
    """The gateway's diagnostics (``GatewayStatus``, three pages).

    Values outside the DBC range are saturated by the codec, NaN is sent as the minimum.
    """

    wb_model: float
    wb_measured: float
    wb_fused: float
    min_reaction_n: float
    tip_axis: int  # 0 = none, 1..4 = k1..k4
    cog_x_m: float
    cog_z_m: float
    payload_kg: float
    faults: frozenset[FaultKind]


@dataclass(frozen=True, slots=True)
class MessageReading:
    """Any other message (e.g. one page of GatewayStatus): signal name and DBC-unit value."""

    message: str
    signals: tuple[tuple[str, float], ...]


#: Everything ``DecodedFrame.reading`` can be.
Reading = (
    JointReading
    | OutriggerReading
    | OperatorCommand
    | WindReading
    | ValveReading
    | LimitsCommand
    | StopCommand
    | MessageReading
)


class DecodedFrame(NamedTuple):
    """A received frame after the codec: the raw bytes plus what they decode to.

    Nothing here is checked yet (that is the validator's job). ``message`` is None for an
    ID the DBC does not list. ``reading``, ``counter``, ``status`` and ``values`` are empty
    when the frame could not be decoded (wrong length, undecodable payload). ``values`` are
    the SI values of the message's range-checked signals, in the order of the receive
    table's ``RxCheck.ranges`` (None for a signal absent from this multiplexer page).

    A NamedTuple rather than a frozen dataclass: one is made per received frame, up to
    9,000 a second, and a NamedTuple is several times cheaper to build; it is immutable
    all the same.
    """

    arbitration_id: int
    data: bytes
    message: str | None = None
    is_extended_id: bool = False
    counter: int | None = None
    status: int | None = None
    values: tuple[float | None, ...] = ()
    reading: Reading | None = None
