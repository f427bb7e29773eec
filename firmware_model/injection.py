"""The scenario's ``[[fault]]`` kinds, applied to the frames of one message.

Every bench node sends each of its messages through a ``Sender``; the in-loop gateway's
frames go through one too (``relay``), so a scenario can also break GatewayLimits to test
the valve controller's watchdog. What each kind does (``at_s`` .. ``at_s + duration_s``,
no ``duration_s``: to the end, except dropout):

=============  ===========================================================================
kind           effect on the frames
=============  ===========================================================================
stuck          every value signal frozen at its value at ``at_s``; counter and CRC valid
drift          the message's primary signal drifts away from the truth (``DRIFT``: e.g.
               1 deg/s for an angle, 1 %/s of the reading for a load cell)
dropout        frames lost on the way (default 0.2 s): the sender's counter runs on, so
               the first frame after it shows a counter jump
out_of_range   the primary signal beyond its DBC range (max + 10 % of the span, within
               the raw field), encoded with ``strict=False``; counter and CRC valid
bad_crc        the CRC byte wrong (xor 0xA5); the counter runs on
bad_counter    the alive counter jumps (+``COUNTER_JUMP`` instead of +1 every frame)
silence        the sender sends nothing: no frames, the counter stands still
=============  ===========================================================================

The primary signal of a message is its first signal in DBC order that is neither E2E
(``CRC``, ``Counter``), a ``Status``, a multiplexer nor an enum (a signal with a value
table): the angle of an encoder, ``Reaction`` of a load cell, ``SlewRequest``,
``SlewPosLimit``, ... A message with none (GatewayStop) falls back to its first enum for
``out_of_range`` (a raw value without a meaning) and cannot ``drift``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from cantools.database.can import Signal

from gateway.network.codec import Codec
from gateway.network.e2e import COUNTER_MODULO, next_counter
from gateway.network.values import RawFrame
from gateway.study.scenario import FaultInjection

DEFAULT_DROPOUT_S = 0.2
COUNTER_JUMP = 2  # bad_counter: the counter advances by this much per frame
CRC_XOR = 0xA5
#: drift per second by DBC unit: (absolute per s, relative to the reading per s)
DRIFT: dict[str, tuple[float, float]] = {
    "deg": (1.0, 0.0),
    "m": (0.01, 0.0),
    "kN": (0.0, 0.01),
    "%": (1.0, 0.0),
    "m/s": (0.1, 0.0),
    "kg": (10.0, 0.0),
    "": (0.01, 0.0),
}
_E2E = frozenset({"CRC", "Counter"})
_VALUE_KINDS = frozenset({"stuck", "drift", "out_of_range"})


def _primary(signals: Sequence[Signal]) -> Signal | None:
    plain = [s for s in signals if s.name not in _E2E and s.name != "Status"]
    for signal in plain:
        if not signal.is_multiplexer and not signal.choices:
            return signal
    for signal in plain:
        if not signal.is_multiplexer:
            return signal
    return None


def raw_range(signal: Signal) -> tuple[float, float]:
    """The physical values the raw field can carry (wider than the DBC [min, max])."""
    if signal.is_signed:
        raw = (-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1)
    else:
        raw = (0, (1 << signal.length) - 1)
    ends = sorted(r * signal.scale + signal.offset for r in raw)
    return ends[0], ends[1]


def out_of_range_value(signal: Signal) -> float:
    """A value beyond the DBC maximum that the raw field can still carry."""
    low = signal.minimum if signal.minimum is not None else 0.0
    high = signal.maximum if signal.maximum is not None else 0.0
    top = raw_range(signal)[1]
    if signal.choices:  # an enum: the next raw value without a meaning
        return min(high + 1, top)
    return min(high + 0.1 * (high - low), top)


def check_fault(codec: Codec, fault: FaultInjection) -> str | None:
    """Why ``fault`` cannot be applied to its message (None: it can)."""
    message = codec.database.get_message_by_name(fault.message)
    primary = _primary(message.signals)
    if fault.kind in ("drift", "out_of_range") and primary is None:
        return f"{fault.message} has no value signal to {fault.kind.replace('_', ' ')}"
    if fault.kind == "drift" and primary is not None and primary.choices:
        return f"{fault.message} has only enum signals ({primary.name}): nothing to drift"
    if fault.duration_s is not None and fault.duration_s <= 0:
        return f"duration_s must be > 0, got {fault.duration_s}"
    return None


class Sender:
    """One message of one node: encoded through the codec, with the faults injected.

    ``emit`` for a bench node (this object owns the alive counter), ``relay`` for frames
    already encoded elsewhere (the gateway core's, through ``Codec.encode_output``).

    The nodes saturate their values to the DBC range themselves (a sensor's measuring
    range), so ``emit`` encodes with cantools' ``strict=False``: half the cost of an
    encode, and the frames are the same.
    """

    def __init__(self, codec: Codec, name: str, faults: Sequence[FaultInjection] = ()) -> None:
        self.codec = codec
        self.name = name
        self.frame_id = codec.frame_id(name)
        message = codec.database.get_message_by_name(name)
        self.cycle_s = (message.cycle_time or 0) / 1000.0
        self.faults = tuple(sorted(faults, key=lambda f: f.at_s))
        for fault in self.faults:
            if fault.message != name:
                raise ValueError(f"fault for {fault.message} given to the sender of {name}")
        self._primary = _primary(message.signals)
        self._oor = out_of_range_value(self._primary) if self._primary is not None else 0.0
        self._raw_range = raw_range(self._primary) if self._primary is not None else (0.0, 0.0)
        self._mux = next((s.name for s in message.signals if s.is_multiplexer), None)
        self._counter = 0  # emit: the next alive counter
        self._offset = 0  # relay: how far bad_counter has moved the encoder's counter
        self._stuck: dict[Any, dict[str, Any]] = {}  # per multiplexer page
        self._drift_base: dict[int, float] = {}
        self.sent = 0
        self.suppressed = 0

    def active(self, t_s: float) -> list[FaultInjection]:
        """The faults in force at ``t_s``."""
        out = []
        for fault in self.faults:
            if t_s < fault.at_s:
                break
            duration = fault.duration_s
            if duration is None and fault.kind == "dropout":
                duration = DEFAULT_DROPOUT_S
            if duration is None or t_s < fault.at_s + duration:
                out.append(fault)
        return out

    # -- sending ---------------------------------------------------------------------------

    def emit(self, t_s: float, signals: Mapping[str, Any]) -> RawFrame | None:
        """The next frame of this message at ``t_s`` from ``signals`` (DBC units), or None
        when a fault swallows it."""
        if not self.faults or not self.active(t_s):
            counter = self._counter
            self._counter = next_counter(counter)
            self.sent += 1
            data = self.codec.encode(self.name, signals, counter=counter, strict=False)
            return RawFrame(self.frame_id, data)
        active = self.active(t_s)
        return self._faulted(t_s, dict(signals), active, None)

    def relay(self, t_s: float, frame: RawFrame) -> RawFrame | None:
        """A frame already encoded (counter and CRC set) with the faults applied."""
        if not self.faults:
            self.sent += 1
            return frame
        active = self.active(t_s)
        if not active:
            self.sent += 1
            return frame
        signals = self.codec.decode_signals(self.name, frame.data)
        return self._faulted(t_s, signals, active, int(signals["Counter"]))

    def _faulted(
        self,
        t_s: float,
        signals: dict[str, Any],
        active: list[FaultInjection],
        counter: int | None,
    ) -> RawFrame | None:
        kinds = {f.kind for f in active}
        if "silence" in kinds:
            self.suppressed += 1
            return None
        step = COUNTER_JUMP if "bad_counter" in kinds else 1
        if counter is None:  # our own counter
            counter = self._counter
            self._counter = (counter + step) % COUNTER_MODULO
        else:  # the encoder's counter, shifted by the jumps so far
            self._offset = (self._offset + step - 1) % COUNTER_MODULO
            counter = (counter + self._offset) % COUNTER_MODULO
        signals.pop("CRC", None)
        signals.pop("Counter", None)
        for fault in active:
            if fault.kind in _VALUE_KINDS:
                self._apply_value_fault(fault, t_s, signals)
        data = self.codec.encode(self.name, signals, counter=counter, strict=False)
        if "bad_crc" in kinds:
            out = bytearray(data)
            out[0] ^= CRC_XOR
            data = bytes(out)
        if "dropout" in kinds:
            self.suppressed += 1
            return None
        self.sent += 1
        return RawFrame(self.frame_id, data)

    def _apply_value_fault(self, fault: FaultInjection, t_s: float, signals: dict) -> None:
        """Change ``signals`` in place (the result may be beyond the DBC range)."""
        page = signals.get(self._mux) if self._mux else None
        if fault.kind == "stuck":
            frozen = self._stuck.setdefault(page, dict(signals))
            signals.clear()
            signals.update(frozen)
            return
        primary = self._primary
        if primary is None or primary.name not in signals:
            return
        if fault.kind == "out_of_range":
            signals[primary.name] = self._oor
            return
        absolute, relative = DRIFT.get(primary.unit or "", (0.0, 0.0))
        elapsed = t_s - fault.at_s
        value = float(signals[primary.name])
        value += absolute * elapsed + relative * elapsed * value
        low, high = self._raw_range
        signals[primary.name] = min(max(value, low), high)  # a drift ends at the raw field's end
