"""The codec: frames <-> typed values, on top of cantools and the one DBC (shell side).

cantools does the packing, scaling and value tables; this module adds what the crane's
network needs on top (docs/network.md):

- E2E: on encode the 4-bit alive counter ``Counter`` (the codec keeps one per message
  unless the caller passes one) and the ``CRC`` (``gateway.network.e2e``); the validator checks
  both on receive.
- Units: a decoded frame becomes a typed reading from ``gateway.network.values`` in SI units
  (deg -> rad, kN -> N); the typed outputs of the core are encoded back, saturated to the
  DBC range (limits rounded *down* to the DBC step).
- Tables: ``build_tables`` turns the DBC into the validator's receive and transmit
  tables (``gateway.network.validation.NetworkTables``), so the core never needs cantools.

``Codec.decode`` never raises, whatever the (id, data): a frame it cannot make sense of
comes back without a reading and the validator names the reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple, cast

import cantools
from cantools.database.can import Database, Message, Signal
from cantools.database.errors import DecodeError, EncodeError

from gateway.crane.joints import RAD_PER_DEG, to_si
from gateway.errors import DbcError
from gateway.network import e2e
from gateway.network.decoders import Decoder, compile_decoder, decoder_source, layouts
from gateway.network.faults import FAULT_BITS, fault_bits
from gateway.network.messages import (
    CONTRACT,
    COUNTER,
    CRC,
    ENCODER_OF_JOINT,
    ENCODER_SIGNAL,
    LIMIT_SIGNALS,
    LIMITS,
    OPERATOR,
    OUTRIGGERS,
    STOP,
    VALVES,
    WIND,
)
from gateway.network.messages import STATUS as STATUS_MESSAGE
from gateway.network.messages import STATUS_SIGNAL as STATUS
from gateway.network.validation import NetworkTables, RxCheck, SignalRange, TxCheck
from gateway.network.values import (
    DecodedFrame,
    JointReading,
    LimitsCommand,
    MessageReading,
    OperatorCommand,
    OutriggerReading,
    RawFrame,
    Reading,
    StatusReport,
    StopCommand,
    StopReason,
    ValveReading,
    WatchdogState,
    WindReading,
    sensor_status,
)
from gateway.network.values import Mode as GatewayMode

#: The DBC shipped with the package (a symlink to dbc/crane.dbc in the source tree).
DEFAULT_DBC = resources.files("gateway") / "data" / "crane.dbc"
#: Receive timeout in cycle periods: up to four frames in a row may be lost.
TIMEOUT_PERIODS = 5
#: Received messages whose absence is not a fault until they have been seen once.
# Fitted on some cranes only, or not needed for the safety function: these fault only once
# seen (the anemometer is an option; the valve controller guards itself with its watchdog).
OPTIONAL_MESSAGES: frozenset[str] = frozenset({WIND, VALVES})
#: The gateway's node name in the DBC.
GATEWAY_NODE = "Gateway"

_NOT_RANGED = frozenset({COUNTER, CRC, STATUS})

#: DBC unit -> (SI unit, factor to SI). A unit not listed here is a DbcError.
SI_UNITS: dict[str, tuple[str, float]] = {
    "": ("", 1.0),
    "deg": ("rad", RAD_PER_DEG),
    "kN": ("N", 1000.0),
    "m": ("m", 1.0),
    "m/s": ("m/s", 1.0),
    "kg": ("kg", 1.0),
    "%": ("%", 1.0),
}

#: GatewayStatus is multiplexed into this many pages (StatusPage 0, 1, 2).
STATUS_PAGES = 3

Signals = Mapping[str, float]


def load_database(path: str | Path | None = None) -> Database:
    """Load a DBC strictly (cantools ``strict=True``); the packaged one by default."""
    source = str(path) if path is not None else str(DEFAULT_DBC)
    try:
        if path is None:
            text = DEFAULT_DBC.read_text(encoding="utf-8")
        else:
            text = Path(path).read_text(encoding="utf-8")
        database = cantools.database.load_string(text, database_format="dbc", strict=True)
    except (OSError, UnicodeError) as exc:
        raise DbcError(f"{source}: cannot read: {exc}") from exc
    except Exception as exc:  # cantools/textparser raise several unrelated types
        raise DbcError(f"{source}: not a usable DBC: {exc}") from exc
    if not isinstance(database, Database):
        raise DbcError(f"{source}: not a CAN database")
    return database


def _attribute(message: Message, name: str) -> Any:
    dbc = message.dbc
    if dbc is None or name not in dbc.attributes:
        return None
    return dbc.attributes[name].value


def _e2e_layout(message: Message) -> tuple[bool, int | None, int | None]:
    """(has counter, CRC byte index, data ID) of a message, checked against our scheme."""
    names = {signal.name: signal for signal in message.signals}
    counter = names.get(COUNTER)
    bits = e2e.COUNTER_BITS
    if counter is not None and (counter.length != bits or counter.is_signed or counter.scale != 1):
        raise DbcError(f"{message.name}: {COUNTER} must be a {bits}-bit unsigned raw signal")
    crc = names.get(CRC)
    if crc is None:
        return counter is not None, None, None
    if (
        crc.length != 8
        or crc.start % 8
        or crc.is_signed
        or crc.scale != 1
        or crc.offset != 0
        or crc.byte_order != "little_endian"
    ):
        raise DbcError(f"{message.name}: {CRC} must be one whole unsigned raw byte")
    data_id = _attribute(message, "E2EDataID")
    if not isinstance(data_id, int) or not 0 <= data_id <= 0xFFFF:
        raise DbcError(f"{message.name}: E2EDataID must be set (0..65535), got {data_id!r}")
    return counter is not None, crc.start // 8, data_id


def _si(message: Message, signal: Signal) -> tuple[str, float]:
    unit = signal.unit or ""
    if unit not in SI_UNITS:
        raise DbcError(f"{message.name}.{signal.name}: unit {unit!r} has no SI conversion")
    return SI_UNITS[unit]


def _ranged(message: Message) -> tuple[Signal, ...]:
    return tuple(signal for signal in message.signals if signal.name not in _NOT_RANGED)


def _range(message: Message, signal: Signal) -> SignalRange:
    unit, factor = _si(message, signal)
    if signal.minimum is None or signal.maximum is None:
        raise DbcError(f"{message.name}.{signal.name}: [min|max] must be given")
    half = abs(signal.scale) / 2.0  # a raw value that decodes to the limit must pass
    return SignalRange(
        signal.name, (signal.minimum - half) * factor, (signal.maximum + half) * factor, unit
    )


def _period_s(message: Message) -> float:
    """The cycle time in s (for an on-event message: the cycle while active)."""
    cycle = message.cycle_time
    if not cycle or cycle <= 0:
        raise DbcError(f"{message.name}: GenMsgCycleTime must be > 0 ms, got {cycle!r}")
    return cycle / 1000.0


def build_tables(
    database: Database,
    node: str = GATEWAY_NODE,
    *,
    timeout_periods: float = TIMEOUT_PERIODS,
    optional: Iterable[str] = OPTIONAL_MESSAGES,
) -> NetworkTables:
    """The receive and transmit tables of ``node``, from the DBC.

    A message is received by ``node`` when ``node`` is among its receivers, sent when
    ``node`` is its sender. ``timeout_s = timeout_periods x GenMsgCycleTime``; the bus
    timeout is the shortest receive timeout of a required cyclic message.
    """
    if node not in {n.name for n in database.nodes}:
        known = ", ".join(n.name for n in database.nodes)
        raise DbcError(f"node {node!r} is not in the DBC (nodes: {known})")
    optional = frozenset(optional)
    rx: list[RxCheck] = []
    tx: list[TxCheck] = []
    for message in sorted(database.messages, key=lambda m: m.frame_id):
        if message.is_extended_frame or message.is_container:
            continue
        cyclic = message.send_type != "IfActive"
        counter, crc_byte, data_id = _e2e_layout(message)
        period = _period_s(message)
        if node in message.senders:
            tx.append(
                TxCheck(
                    message.name,
                    message.frame_id,
                    message.length,
                    period,
                    cyclic,
                    counter,
                    crc_byte,
                    data_id,
                )
            )
        elif node in message.receivers:
            rx.append(
                RxCheck(
                    message=message.name,
                    frame_id=message.frame_id,
                    length=message.length,
                    period_s=period,
                    timeout_s=timeout_periods * period,
                    sender=message.senders[0] if message.senders else "",
                    required=cyclic and message.name not in optional,
                    cyclic=cyclic,
                    counter=counter,
                    crc_byte=crc_byte,
                    data_id=data_id,
                    ranges=tuple(_range(message, s) for s in _ranged(message)),
                    has_status=any(s.name == STATUS for s in message.signals),
                )
            )
    required = [check.timeout_s for check in rx if check.required]
    cyclic_rx = [check.timeout_s for check in rx if check.cyclic]
    bus_timeout = min(required or cyclic_rx or [1.0])
    return NetworkTables(node, tuple(rx), tuple(tx), bus_timeout)


# --- readings: one builder per message, from physical values in DBC units ---------------
# A builder names the signals it takes, in order, and makes the reading from their values;
# the generated decoders (gateway.network.decoders) and cantools' decode both call it.


class Builder(NamedTuple):
    signals: tuple[str, ...]
    build: Callable[..., Reading]


def _joint_builder(joint: str, signal: str) -> Builder:
    factor = to_si(joint, 1.0)  # rad per deg, or 1 for the telescope's m

    def build(value: float, status: int) -> Reading:
        return JointReading(joint, value * factor, sensor_status(status))

    return Builder((signal, STATUS), build)


def _outrigger_builder(index: int) -> Builder:
    def build(reaction: float, extension: float, status: int) -> Reading:
        return OutriggerReading(index, reaction * 1000.0, float(extension), sensor_status(status))

    return Builder(("Reaction", "Extension", STATUS), build)


def _operator(slew: float, inner: float, outer: float, telescope: float) -> Reading:
    return OperatorCommand(float(slew), float(inner), float(outer), float(telescope))


def _valve(slew: float, inner: float, outer: float, telescope: float, watchdog: int) -> Reading:
    # an undefined watchdog value -> ValueError -> no reading
    return ValveReading(
        float(slew), float(inner), float(outer), float(telescope), WatchdogState(watchdog)
    )


def _limits(*values: float) -> Reading:
    return LimitsCommand.of(tuple([float(v) for v in values[:8]]), GatewayMode(int(values[8])))


_BUILDERS: dict[str, Builder] = {
    **{
        name: _joint_builder(joint, ENCODER_SIGNAL[name])
        for joint, name in ENCODER_OF_JOINT.items()
    },
    **{name: _outrigger_builder(i) for i, name in enumerate(OUTRIGGERS)},
    OPERATOR: Builder(
        ("SlewRequest", "InnerBoomRequest", "OuterBoomRequest", "TelescopeRequest"), _operator
    ),
    WIND: Builder(("WindSpeed",), lambda speed: WindReading(float(speed))),
    VALVES: Builder(
        ("SlewApplied", "InnerBoomApplied", "OuterBoomApplied", "TelescopeApplied", "Watchdog"),
        _valve,
    ),
    LIMITS: Builder((*LIMIT_SIGNALS, "Mode"), _limits),
    STOP: Builder(("StopReason",), lambda reason: StopCommand(StopReason(reason))),
}


def _generic_builder(name: str) -> Callable[[Mapping[str, Any]], Reading]:
    def build(s: Mapping[str, Any]) -> Reading:
        return MessageReading(name, tuple((k, v) for k, v in s.items() if k != CRC))

    return build


def _from_signals(builder: Builder) -> Callable[[Mapping[str, Any]], Reading]:
    """``builder`` over cantools' decoded signals (the path without a generated decoder)."""
    names, build = builder

    def from_signals(s: Mapping[str, Any]) -> Reading:
        return build(*[s[name] for name in names])

    return from_signals


def _decoder(
    message: Message,
    builder: Builder | None,
    counter: bool,
    has_status: bool,
    ranged: tuple[tuple[str, float], ...],
) -> Decoder | None:
    """The generated decoder of a message with a builder (what the gateway and the bench
    receive), or None where cantools keeps decoding it."""
    signals = layouts(message)
    if builder is None or signals is None:
        return None
    source = decoder_source(
        signals,
        COUNTER if counter else None,
        STATUS if has_status else None,
        ranged,
        builder.signals,
    )
    return compile_decoder(source, builder.build, message.name)


@dataclass(frozen=True, slots=True)
class _Entry:
    """Everything the codec caches per message (frame ID or name lookups hit this)."""

    message: Message
    name: str
    frame_id: int
    length: int
    counter: bool
    crc_byte: int | None
    data_id: int | None
    ranged: tuple[tuple[str, float], ...]  # (signal, factor to SI), RxCheck.ranges order
    has_status: bool
    multiplexed: bool
    build: Callable[[Mapping[str, Any]], Reading]  # from cantools' decoded signals
    decoder: Decoder | None  # generated from the DBC (gateway.network.decoders), None: cantools


# Exceptions cantools or a builder may raise on an undecodable payload.
_DECODE_ERRORS = (DecodeError, ValueError, KeyError, TypeError, IndexError, OverflowError)


class Codec:
    """Encode and decode the crane's frames by message name, with E2E counter and CRC.

    One instance per bus user. It holds the per-message alive counters of what it
    encodes (so one instance per sending node); decoding is stateless.
    """

    def __init__(
        self,
        database: Database | None = None,
        *,
        node: str = GATEWAY_NODE,
        timeout_periods: float = TIMEOUT_PERIODS,
        optional: Iterable[str] = OPTIONAL_MESSAGES,
        generated: bool = True,
    ) -> None:
        """``generated``: decode with the decoders generated from the DBC where a message
        allows it (the default); False: cantools for every message (the reference the
        generated ones are tested against)."""
        self.database = database if database is not None else load_database()
        names = {m.name: m for m in self.database.messages}
        for name, signals in CONTRACT.items():
            if name not in names:
                raise DbcError(f"message {name!r} missing from the DBC")
            have = {s.name for s in names[name].signals}
            missing = [s for s in signals if s not in have]
            if missing:
                raise DbcError(f"{name}: signal(s) {', '.join(missing)} missing from the DBC")
        self.tables: NetworkTables = build_tables(
            self.database, node, timeout_periods=timeout_periods, optional=optional
        )
        self._by_id: dict[int, _Entry] = {}
        self._by_name: dict[str, _Entry] = {}
        for message in self.database.messages:
            if message.is_extended_frame or message.is_container:
                continue
            counter, crc_byte, data_id = _e2e_layout(message)
            ranged = tuple((s.name, _si(message, s)[1]) for s in _ranged(message))
            has_status = any(sig.name == STATUS for sig in message.signals)
            builder = _BUILDERS.get(message.name)
            entry = _Entry(
                message,
                message.name,
                message.frame_id,
                message.length,
                counter,
                crc_byte,
                data_id,
                ranged,
                has_status,
                message.is_multiplexed(),
                _from_signals(builder) if builder else _generic_builder(message.name),
                _decoder(message, builder, counter, has_status, ranged) if generated else None,
            )
            self._by_id[message.frame_id] = entry
            self._by_name[message.name] = entry
        self._counters: dict[str, int] = {}
        self._bounds: dict[tuple[str, str], tuple[float, float, float, float]] = {}

    @classmethod
    def from_file(cls, path: str | Path, **kwargs: Any) -> Codec:
        """A codec over the DBC at ``path`` (DbcError if it cannot be used)."""
        return cls(load_database(path), **kwargs)

    # --- lookups ---------------------------------------------------------------------------

    def frame_id(self, name: str) -> int:
        """The frame ID of message ``name`` (DbcError if the DBC has no such message)."""
        return self._entry(name).frame_id

    def message_name(self, frame_id: int) -> str | None:
        """The message sent under standard ID ``frame_id``, or None."""
        entry = self._by_id.get(frame_id)
        return entry.name if entry is not None else None

    def _entry(self, name: str) -> _Entry:
        entry = self._by_name.get(name)
        if entry is None:
            raise DbcError(f"message {name!r} is not in the DBC")
        return entry

    # --- decode ------------------------------------------------------------------------------

    def decode(
        self, arbitration_id: int, data: bytes | bytearray, is_extended_id: bool = False
    ) -> DecodedFrame:
        """Decode one received frame; never raises (bad input gives an empty reading)."""
        data = bytes(data)
        entry = None if is_extended_id else self._by_id.get(arbitration_id)
        if entry is None:
            return DecodedFrame(arbitration_id, data, None, is_extended_id)
        if len(data) != entry.length:
            return DecodedFrame(arbitration_id, data, entry.name)
        decoder = entry.decoder
        if decoder is not None:
            try:
                counter, status, si, reading = decoder(data)
            except _DECODE_ERRORS:
                return DecodedFrame(arbitration_id, data, entry.name)
            return DecodedFrame(
                arbitration_id, data, entry.name, False, counter, status, si, reading
            )
        try:
            # numbers only: decode_choices=False gives no NamedSignalValue
            signals = cast(
                dict[str, float],
                entry.message.decode_simple(data, decode_choices=False, scaling=True),
            )
            reading = entry.build(signals)
        except _DECODE_ERRORS:
            return DecodedFrame(arbitration_id, data, entry.name)
        get = signals.get
        if entry.multiplexed:  # signals of other pages are absent
            values: tuple[float | None, ...] = tuple(
                [None if (v := get(name)) is None else v * factor for name, factor in entry.ranged]
            )
        else:
            values = tuple([signals[name] * factor for name, factor in entry.ranged])
        counter, status = get(COUNTER), get(STATUS)
        return DecodedFrame(
            arbitration_id,
            data,
            entry.name,
            False,
            None if counter is None else int(counter),
            None if status is None else int(status),
            values,
            reading,
        )

    def decode_signals(
        self, name: str, data: bytes | bytearray, *, choices: bool = False
    ) -> dict[str, Any]:
        """Plain cantools decode of message ``name`` in DBC units (for tools and tests).

        Raises ValueError when ``data`` does not decode.
        """
        entry = self._entry(name)
        try:
            return dict(entry.message.decode_simple(bytes(data), decode_choices=choices))
        except _DECODE_ERRORS as exc:
            raise ValueError(f"{name}: cannot decode {bytes(data).hex()}: {exc}") from exc

    def check_e2e(self, name: str, data: bytes | bytearray) -> bool:
        """True when ``data`` has the length and a valid E2E CRC of message ``name``."""
        entry = self._entry(name)
        if len(data) != entry.length:
            return False
        if entry.crc_byte is None or entry.data_id is None:
            return True
        return e2e.check_crc(entry.data_id, data, entry.crc_byte)

    # --- encode ------------------------------------------------------------------------------

    def next_counter(self, name: str) -> int:
        """Take the alive counter for the next frame of ``name`` (0, 1, ... 15, 0, ...)."""
        counter = self._counters.get(name, -1)
        counter = e2e.next_counter(counter) if counter >= 0 else 0
        self._counters[name] = counter
        return counter

    def encode(
        self,
        name: str,
        signals: Signals,
        *,
        counter: int | None = None,
        strict: bool = True,
    ) -> bytes:
        """The payload of message ``name`` from physical values in DBC units.

        ``Counter`` and ``CRC`` are filled in: the counter from ``counter`` or, when None,
        from this codec's own alive counter of ``name`` (advanced per call). ``strict``
        (cantools') rejects values outside the DBC [min, max]; a bench injecting an
        out-of-range value passes ``strict=False``. Raises ValueError on bad values.
        """
        entry = self._entry(name)
        values = dict(signals)
        if entry.counter:
            values[COUNTER] = (
                self.next_counter(name) if counter is None else counter % e2e.COUNTER_MODULO
            )
        if entry.crc_byte is not None:
            values[CRC] = 0
        try:
            data = entry.message.encode(values, scaling=True, padding=False, strict=strict)
        except (EncodeError, KeyError, ValueError, TypeError, OverflowError) as exc:
            raise ValueError(f"{name}: cannot encode {values!r}: {exc}") from exc
        if entry.crc_byte is not None and entry.data_id is not None:
            data = e2e.protect(entry.data_id, data, entry.crc_byte)
        return data

    def encode_frame(self, name: str, signals: Signals, **kwargs: Any) -> RawFrame:
        """Like ``encode`` but returns the frame (ID and payload) ready to send."""
        return RawFrame(self.frame_id(name), self.encode(name, signals, **kwargs))

    def encode_output(
        self, output: LimitsCommand | StopCommand | StatusReport
    ) -> tuple[RawFrame, ...]:
        """The frames of one of the core's outputs (GatewayStatus: three pages).

        Never raises for a well-typed output: values are saturated to the DBC range first
        (so cantools' strict check is not needed and is skipped).
        """
        if isinstance(output, LimitsCommand):
            signals = self._limit_signals(output)
            return (self.encode_frame(LIMITS, signals, strict=False),)
        if isinstance(output, StopCommand):
            signals = {"StopReason": int(output.reason)}
            return (self.encode_frame(STOP, signals, strict=False),)
        if isinstance(output, StatusReport):
            return tuple(
                self.encode_frame(STATUS_MESSAGE, page, strict=False)
                for page in self._status_pages(output)
            )
        raise TypeError(f"not an output of the core: {output!r}")

    def _saturate(self, name: str, signal: str, value: float, *, floor: bool = False) -> float:
        """``value`` clamped to the DBC [min, max] of ``signal``; NaN -> min; optionally
        rounded down to the signal's step (so that cantools' rounding cannot raise it)."""
        key = (name, signal)
        bounds = self._bounds.get(key)
        if bounds is None:
            sig = self._entry(name).message.get_signal_by_name(signal)
            bounds = (
                sig.minimum if sig.minimum is not None else -math.inf,
                sig.maximum if sig.maximum is not None else math.inf,
                float(sig.scale),
                float(sig.offset),
            )
            self._bounds[key] = bounds
        low, high, scale, offset = bounds
        if math.isnan(value):
            value = low
        value = min(max(value, low), high)
        if floor:
            value = math.floor((value - offset) / scale + 1e-9) * scale + offset
            value = min(max(value, low), high)
        return value

    def _limit_signals(self, cmd: LimitsCommand) -> dict[str, float]:
        fields = cmd.percentages()
        signals: dict[str, float] = {
            name: self._saturate(LIMITS, name, float(value), floor=True)
            for name, value in zip(LIMIT_SIGNALS, fields, strict=True)
        }
        signals["Mode"] = int(cmd.mode)
        return signals

    def status_page(self, report: StatusReport, page: int) -> bytes:
        """The payload of one GatewayStatus page (0, 1, 2) of ``report``, counter 0 (the
        shell numbers it), saturated like ``encode_output``."""
        return self.encode(STATUS_MESSAGE, self._status_page(report, page), counter=0, strict=False)

    def _status_pages(self, report: StatusReport) -> tuple[dict[str, float], ...]:
        return tuple(self._status_page(report, page) for page in range(STATUS_PAGES))

    def _status_page(self, report: StatusReport, page: int) -> dict[str, float]:
        sat = self._saturate
        if page == 0:
            bits = fault_bits(report.faults) & ((1 << FAULT_BITS) - 1)
            return {
                "StatusPage": 0,
                "WbFused": sat(STATUS_MESSAGE, "WbFused", report.wb_fused),
                "TipAxis": int(sat(STATUS_MESSAGE, "TipAxis", report.tip_axis)),
                "Faults": bits,
            }
        if page == 1:
            return {
                "StatusPage": 1,
                "WbModel": sat(STATUS_MESSAGE, "WbModel", report.wb_model),
                "WbMeasured": sat(STATUS_MESSAGE, "WbMeasured", report.wb_measured),
                "MinReaction": sat(STATUS_MESSAGE, "MinReaction", report.min_reaction_n / 1e3),
            }
        return {
            "StatusPage": 2,
            "CogX": sat(STATUS_MESSAGE, "CogX", report.cog_x_m),
            "CogZ": sat(STATUS_MESSAGE, "CogZ", report.cog_z_m),
            "PayloadMass": sat(STATUS_MESSAGE, "PayloadMass", report.payload_kg),
        }
