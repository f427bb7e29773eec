"""Faults are values: every kind of invalid input or inconsistent state has a name.

Pure (no bus, no clock). ``FaultKind``'s value is its bit index in ``GatewayStatus.Faults``
(the DBC comment of that signal lists the same bits; a test keeps the two in step). A
``Fault`` names the message it concerns (a DBC message name) or one of the pseudo sources
below, and the kind. See docs/network.md for when the validator raises and clears each.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from enum import IntEnum

#: ``Fault.message`` of a fault that concerns the whole bus rather than one message.
BUS = "bus"
#: ``Fault.message`` of the fusion's cross-monitoring (model vs measured channel).
FUSION = "fusion"
#: ``Fault.message`` of a configuration fault.
CONFIG = "config"
#: ``Fault.message`` of an internal error caught by the service loop.
INTERNAL = "internal"

#: Width of ``GatewayStatus.Faults`` in bits.
FAULT_BITS = 24


class FaultKind(IntEnum):
    """What is wrong; the value is the bit index in ``GatewayStatus.Faults``."""

    # No accepted frame of any received message within the bus timeout (cable, bus-off).
    BUS_TIMEOUT = 0
    # A required message had no accepted frame within its timeout (or never arrived).
    TIMEOUT = 1
    # Frames arrive but the alive counter does not advance (sender stalled, BCM repeating).
    STALE = 2
    # A frame of a listed message with a length other than the DBC's (repeatedly).
    BAD_LENGTH = 3
    # The E2E CRC over data ID and payload does not match (repeatedly).
    BAD_CRC = 4
    # The alive counter jumps (frames lost) too often, or steps back or repeats with other
    # data (a replay, a second sender, reordering: at once).
    BAD_COUNTER = 5
    # A signal outside its DBC [min, max] (or a payload that does not decode at all).
    OUT_OF_RANGE = 6
    # The sender's own Status says it has no valid value (INIT, FAULT or undefined).
    SENSOR_FAULT = 7
    # One of our own transmit IDs received from another node (masquerade, loop): latched.
    SPOOFED_TX = 8
    # Model and measured channel disagree beyond tolerance for longer than the debounce.
    MODEL_MISMATCH = 9
    # The valve controller applies more speed than GatewayLimits allows.
    VALVE_MISMATCH = 10
    # The valve controller reports its watchdog tripped (it lost our GatewayLimits).
    VALVE_WATCHDOG = 11
    # Configuration and network do not fit together (found at start or at run time).
    CONFIG = 12
    # An unexpected error inside the gateway; the service went to its safe state.
    INTERNAL = 13
    # Well-formed frames with an implausible value: an encoder whose travel disagrees with
    # the valves', a load cell frozen while the model's reaction moves (plausibility.py).
    IMPLAUSIBLE = 14

    @property
    def mask(self) -> int:
        """The bit of this kind in ``GatewayStatus.Faults``."""
        return 1 << self.value


@dataclass(frozen=True, slots=True, order=True)
class Fault:
    """One active fault: which message (or pseudo source such as ``BUS``) and what kind."""

    message: str
    kind: FaultKind


def fault_bits(kinds: Iterable[FaultKind | Fault]) -> int:
    """The ``GatewayStatus.Faults`` bit field of some fault kinds (or faults)."""
    bits = 0
    for item in kinds:
        kind = item.kind if isinstance(item, Fault) else item
        bits |= 1 << kind.value
    return bits


def kinds_from_bits(bits: int) -> frozenset[FaultKind]:
    """The fault kinds set in a ``GatewayStatus.Faults`` value (unknown bits are dropped)."""
    return frozenset(kind for kind in FaultKind if bits >> kind.value & 1)
