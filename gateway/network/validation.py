"""Receive checks: which decoded frames the core may use, and which faults are active.

Pure (no bus, no clock, no cantools): time is always an argument in seconds. Modelled on
opendbc's CANParser and panda's rx checks: what may be received and sent is *data* (the
``NetworkTables`` the codec builds from the DBC); the code below is generic over it.

Theory of operation, per frame (``on_frame``), in this order; the first failing check
rejects the frame and nothing of it is used:

1. ID. Not ours to receive: an ID in our transmit table means another node sends under
   our name (``SPOOFED_TX``, latched until a new state); any other is ignored and counted.
2. Length must equal the DBC's (``BAD_LENGTH``, scored).
3. E2E CRC over data ID and payload (``BAD_CRC``, scored).
4. It must decode, e.g. a multiplexer page or enum value exists (``OUT_OF_RANGE``).
5. Alive counter (AUTOSAR E2E's states, opendbc's score). The step from the last counter
   accepted, modulo 16:

   * +1: in order, accepted.
   * 0 with the same bytes: a repeat, "no new data" (a stalled sender whose broadcast
     manager repeats its last frame, or CAN's rare double reception): dropped, not
     fresh; if only repeats arrive the message goes ``STALE`` at its timeout. With other
     bytes: a second source on the ID, as below.
   * +2 .. +``max_counter_step(check)`` (+6 for a timeout of five periods): 1 to 5 frames
     were lost, "lost data": accepted, and ``BAD_COUNTER`` scored (an occasional loss is
     tolerated); while ``BAD_COUNTER`` is active these frames are dropped too.
   * any larger step: the frame is behind the one accepted last. A sender never steps
     back within its timeout (a restart takes longer), so two sources share the ID (an
     old frame replayed) or something reorders them: dropped, the counter stays where
     it was, and ``BAD_COUNTER`` is raised at once (score to the maximum), so that an
     interleaved replay can never keep the score low by alternating with the sender.

   After a gap longer than the timeout (no accepted frame: the message is in TIMEOUT)
   the counter resynchronises on the next frame without penalty.
6. Every range-checked signal within its DBC [min, max], in SI (``OUT_OF_RANGE``).
7. The sender's Status is OK or DEGRADED (``SENSOR_FAULT``).

Scored faults use opendbc's counter score: each failure +1, each accepted frame -1,
saturating at ``SCORE_MAX``. The fault is raised when the score reaches ``SCORE_MAX`` and
cleared when it is back to 0 (hysteresis: one glitch is no fault, a burst is, and five
good frames in a row clear it). The other (content) faults are raised by the failing
frame and cleared by the next accepted frame of that message.

A fault raised by a frame is reported at least once, however soon it clears: the core
samples the active faults once per decision (``check_timeouts``, then ``active_faults``),
and drains every frame that came in since the last decision first. A sensor that reports
FAULT in one frame, followed by a valid one in the same drain (a loop that woke late,
frames back to back), would otherwise have its SENSOR_FAULT raised and cleared between
two decisions and never latched: no stop. So ``check_timeouts`` also reports, until it is
called again, the faults raised since its last call that have already cleared
("transient"): as if a decision had been made between the two frames.

Freshness (``check_timeouts``): a cyclic message without an accepted frame for its
``timeout_s`` is ``TIMEOUT`` (``STALE`` when repeats were all that arrived); a required
message is ``TIMEOUT`` from the start until its first accepted frame, an optional one
(the anemometer) only once it has been seen; on-event messages (GatewayStop) never time
out. No accepted frame at all for ``bus_timeout_s`` is ``BUS_TIMEOUT`` (also from the
start). Thus: no active fault of a message implies a fresh, checked reading of it.

State: ``ValidatorState`` is a small *mutable* object, owned by exactly one caller (the
decision core), changed in place by ``on_frame`` and ``check_timeouts`` only. At 9,000
frames/s a frozen copy per frame would cost more than the checks themselves; the
functions stay deterministic (same state, frames and times in, same results out), and
``copy_state`` gives an independent snapshot for tests or look-ahead.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from gateway.network.e2e import (
    COUNTER_MODULO,
    counter_delta,
    crc_from_register,
    data_id_register,
)
from gateway.network.faults import BUS, Fault, FaultKind
from gateway.network.values import USABLE_STATUS, DecodedFrame, Reading

#: Score at which a scored fault (length, CRC, counter) is raised; like opendbc's
#: MAX_BAD_COUNTER. Cleared when the score is back to 0.
SCORE_MAX = 5
#: Cap on the number of distinct unknown IDs counted one by one (the rest only in total).
UNKNOWN_IDS_MAX = 64


@dataclass(frozen=True, slots=True)
class SignalRange:
    """A signal's plausible range in SI units (DBC [min, max] widened by half an LSB)."""

    signal: str
    minimum: float
    maximum: float
    unit: str


@dataclass(frozen=True, slots=True)
class RxCheck:
    """Everything the validator checks of one received message (one row of the rx table)."""

    message: str
    frame_id: int
    length: int  # bytes, exactly
    period_s: float  # DBC GenMsgCycleTime
    timeout_s: float  # no accepted frame for longer: TIMEOUT / STALE
    sender: str
    required: bool  # TIMEOUT from the start until the first accepted frame
    cyclic: bool  # False: sent on event (GenMsgSendType IfActive), never times out
    counter: bool  # carries the 4-bit alive counter ``Counter``
    crc_byte: int | None  # byte index of the E2E ``CRC``; None: not protected
    data_id: int | None  # E2E data ID (DBC attribute E2EDataID)
    ranges: tuple[SignalRange, ...]  # range-checked signals, in DecodedFrame.values order
    has_status: bool  # carries the sender's ``Status``


@dataclass(frozen=True, slots=True)
class TxCheck:
    """One message we may send (one row of the tx table; transmit is default-deny)."""

    message: str
    frame_id: int
    length: int
    period_s: float  # cycle time; for an on-event message the cycle while active
    cyclic: bool
    counter: bool
    crc_byte: int | None
    data_id: int | None


@dataclass(frozen=True, slots=True)
class NetworkTables:
    """What one node (``node``) receives and sends, built from the DBC by the codec."""

    node: str
    rx: tuple[RxCheck, ...]
    tx: tuple[TxCheck, ...]
    bus_timeout_s: float

    def rx_check(self, message: str) -> RxCheck:
        """The receive check of ``message`` (KeyError if we do not receive it)."""
        for check in self.rx:
            if check.message == message:
                return check
        raise KeyError(message)

    def fitted(self, message: str, fitted: bool) -> NetworkTables:
        """These tables for a crane on which the sender of ``message`` is fitted or not
        (configuration, never inferred from the bus): fitted, the message is required
        (TIMEOUT from the start until its first accepted frame); not fitted, it is not
        received at all (its frames are ignored, counted as another node's)."""
        rx = tuple(
            replace(check, required=check.cyclic) if check.message == message else check
            for check in self.rx
            if fitted or check.message != message
        )
        return replace(self, rx=rx)

    def tx_check(self, message: str) -> TxCheck:
        """The transmit entry of ``message`` (KeyError if we may not send it)."""
        for entry in self.tx:
            if entry.message == message:
                return entry
        raise KeyError(message)


#: What ``on_frame`` returns: (the reading to use, None) when the frame is accepted,
#: (None, the reason) when it is rejected, (None, None) when it was not for us.
RxOutcome = tuple[Reading | None, FaultKind | None]

IGNORED: RxOutcome = (None, None)
_REJECTED: dict[FaultKind, RxOutcome] = {kind: (None, kind) for kind in FaultKind}

_SCORED = (FaultKind.BAD_LENGTH, FaultKind.BAD_CRC, FaultKind.BAD_COUNTER)
# Bits of a track's ``active`` mask cleared by an accepted frame of that message.
_CLEARED_BY_ACCEPT = (
    FaultKind.TIMEOUT.mask
    | FaultKind.STALE.mask
    | FaultKind.OUT_OF_RANGE.mask
    | FaultKind.SENSOR_FAULT.mask
)
_TIMEOUT = FaultKind.TIMEOUT
_STALE = FaultKind.STALE
_BAD_LENGTH = FaultKind.BAD_LENGTH
_BAD_CRC = FaultKind.BAD_CRC
_BAD_COUNTER = FaultKind.BAD_COUNTER
_OUT_OF_RANGE = FaultKind.OUT_OF_RANGE
_SENSOR_FAULT = FaultKind.SENSOR_FAULT
_TIMEOUT_MASK = _TIMEOUT.mask
_STALE_MASK = _STALE.mask
_BAD_COUNTER_MASK = _BAD_COUNTER.mask
_BUS_TIMEOUT = Fault(BUS, FaultKind.BUS_TIMEOUT)


class _Track:
    """Per received message: the check, E2E and freshness bookkeeping, active faults."""

    __slots__ = (
        "accepted",
        "active",
        "check",
        "faults",
        "last_counter",
        "last_counter_s",
        "last_data",
        "last_fresh_s",
        "last_repeat_s",
        "max_step",
        "register",
        "rejected",
        "scores",
    )

    def __init__(self, check: RxCheck) -> None:
        self.check = check
        self.register = data_id_register(check.data_id or 0)
        self.max_step = max_counter_step(check)
        self.last_counter: int | None = None
        self.last_counter_s = 0.0
        self.last_data = b""  # of the frame that set last_counter
        self.last_fresh_s: float | None = None
        self.last_repeat_s: float | None = None
        self.scores = {kind: 0 for kind in _SCORED}
        self.active = 0  # bit mask of FaultKind
        self.faults = {kind: Fault(check.message, kind) for kind in FaultKind}
        self.accepted = 0
        self.rejected = {kind: 0 for kind in FaultKind}

    def copy(self) -> _Track:
        new = _Track(self.check)
        new.last_counter = self.last_counter
        new.last_counter_s = self.last_counter_s
        new.last_data = self.last_data
        new.last_fresh_s = self.last_fresh_s
        new.last_repeat_s = self.last_repeat_s
        new.scores = dict(self.scores)
        new.active = self.active
        new.accepted = self.accepted
        new.rejected = dict(self.rejected)
        return new


class ValidatorState:
    """The validator's explicit mutable state (see the module docstring); make with
    ``new_state``, change only through ``on_frame`` and ``check_timeouts``."""

    __slots__ = (
        "_faulty",
        "_frozen",
        "_raised",
        "bus_fault",
        "bus_last_s",
        "faults",
        "foreign_frames",
        "spoofed",
        "tables",
        "tracks",
        "transient",
        "tx_names",
        "unknown_frames",
        "unknown_ids",
    )

    def __init__(self, tables: NetworkTables) -> None:
        self.tables = tables
        self.tracks: dict[int, _Track] = {check.frame_id: _Track(check) for check in tables.rx}
        self.tx_names: dict[int, str] = {entry.frame_id: entry.message for entry in tables.tx}
        self.bus_last_s: float | None = None
        self.bus_fault = True
        self.spoofed: set[Fault] = set()
        self.faults: set[Fault] = {_BUS_TIMEOUT}
        self._frozen: frozenset[Fault] | None = None
        self._faulty: frozenset[str] = frozenset()  # the messages of _frozen
        # raised by a frame since the last check_timeouts; of those, the ones that had
        # cleared again by it, reported by active_faults until the next (module docstring)
        self._raised: set[Fault] = set()
        self.transient: frozenset[Fault] = frozenset()
        self.unknown_frames = 0
        self.unknown_ids: dict[int, int] = {}
        self.foreign_frames = 0  # listed in the DBC, but neither received nor sent by us
        for track in self.tracks.values():
            if track.check.required and track.check.cyclic:
                _raise(self, track, FaultKind.TIMEOUT)
        self._raised.clear()  # the start's TIMEOUTs are no frame's


def max_counter_step(check: RxCheck) -> int:
    """The largest alive-counter step that still means "frames lost": as many frames as a
    sender sends within the timeout, plus one for its jitter (more lost, and the message
    has timed out and resynchronises instead); at most half a turn of the counter, so
    that a step back is never read as one forward."""
    half_turn = COUNTER_MODULO // 2
    if not check.cyclic or check.period_s <= 0.0:
        return half_turn
    return max(1, min(half_turn, int(check.timeout_s / check.period_s + 1e-9) + 1))


def new_state(tables: NetworkTables) -> ValidatorState:
    """A fresh validator: every required message in TIMEOUT, the bus in BUS_TIMEOUT."""
    return ValidatorState(tables)


def copy_state(state: ValidatorState) -> ValidatorState:
    """An independent copy of ``state`` (the tables and checks are shared: immutable).
    Field by field rather than ``copy.deepcopy``, which the compiled build's classes do
    not support; a test holds the copy equal and independent."""
    new = ValidatorState(state.tables)
    for frame_id, track in state.tracks.items():
        new.tracks[frame_id] = track.copy()
    new.bus_last_s = state.bus_last_s
    new.bus_fault = state.bus_fault
    new.spoofed = set(state.spoofed)
    new.faults = set(state.faults)
    new._frozen = state._frozen
    new._faulty = state._faulty
    new._raised = set(state._raised)
    new.transient = state.transient
    new.unknown_frames = state.unknown_frames
    new.unknown_ids = dict(state.unknown_ids)
    new.foreign_frames = state.foreign_frames
    return new


def _raise(state: ValidatorState, track: _Track, kind: FaultKind) -> None:
    if not track.active & kind.mask:
        track.active |= kind.mask
        fault = track.faults[kind]
        state.faults.add(fault)
        state._raised.add(fault)
        state._frozen = None


def _clear(state: ValidatorState, track: _Track, mask: int) -> None:
    hit = track.active & mask
    if hit:
        track.active &= ~mask
        for kind in FaultKind:
            if hit & kind.mask:
                state.faults.discard(track.faults[kind])
        state._frozen = None


def _score_fail(state: ValidatorState, track: _Track, kind: FaultKind) -> None:
    score = track.scores[kind] + 1
    if score >= SCORE_MAX:
        score = SCORE_MAX
        _raise(state, track, kind)
    track.scores[kind] = score


def _score_pass(state: ValidatorState, track: _Track, kind: FaultKind) -> None:
    score = track.scores[kind]
    if score:
        score -= 1
        track.scores[kind] = score
        if score == 0:
            _clear(state, track, kind.mask)


def _reject(track: _Track, kind: FaultKind) -> RxOutcome:
    track.rejected[kind] += 1
    return _REJECTED[kind]


def on_frame(state: ValidatorState, frame: DecodedFrame, now_s: float) -> RxOutcome:
    """Check one received frame at time ``now_s`` (s).

    Returns ``(reading, None)`` when the core may use the reading, ``(None, kind)`` when
    the frame is rejected (``kind`` names why; whether that is an *active* fault yet is
    ``active_faults``' business), ``(None, None)`` for a frame that is not ours.
    """
    track = None if frame.is_extended_id else state.tracks.get(frame.arbitration_id)
    if track is None:
        return _not_ours(state, frame)
    check = track.check
    data = frame.data
    if len(data) != check.length:
        _score_fail(state, track, _BAD_LENGTH)
        return _reject(track, _BAD_LENGTH)
    crc_byte = check.crc_byte
    if crc_byte is not None and data[crc_byte] != crc_from_register(track.register, data, crc_byte):
        _score_fail(state, track, _BAD_CRC)
        return _reject(track, _BAD_CRC)
    reading = frame.reading
    values = frame.values
    if (
        reading is None
        or len(values) != len(check.ranges)
        or (check.counter and frame.counter is None)
    ):
        _raise(state, track, _OUT_OF_RANGE)
        return _reject(track, _OUT_OF_RANGE)
    counter = frame.counter
    if check.counter and counter is not None:
        last = track.last_counter
        if counter == last:
            if data == track.last_data:  # the same frame again: no new data
                track.last_repeat_s = now_s
                return _reject(track, _STALE)
            # the same counter with other data: a second source on the ID
            track.scores[_BAD_COUNTER] = SCORE_MAX
            _raise(state, track, _BAD_COUNTER)
            return _reject(track, _BAD_COUNTER)
        in_sync = last is not None and now_s - track.last_counter_s <= check.timeout_s
        # 0: not in sync (the first frame, or after a gap): synchronise on this one
        step = counter_delta(counter, last) if in_sync and last is not None else 0
        if step > track.max_step:  # behind the last: replayed or reordered
            track.scores[_BAD_COUNTER] = SCORE_MAX
            _raise(state, track, _BAD_COUNTER)
            return _reject(track, _BAD_COUNTER)
        track.last_counter, track.last_counter_s, track.last_data = counter, now_s, data
        if step == 1:
            if track.scores[_BAD_COUNTER]:
                _score_pass(state, track, _BAD_COUNTER)
        elif step:  # frames lost
            _score_fail(state, track, _BAD_COUNTER)
            if track.active & _BAD_COUNTER_MASK:  # ... too often
                return _reject(track, _BAD_COUNTER)
    for limits, value in zip(check.ranges, values, strict=False):
        if value is not None and not limits.minimum <= value <= limits.maximum:
            _raise(state, track, _OUT_OF_RANGE)
            return _reject(track, _OUT_OF_RANGE)
    if check.has_status and frame.status not in USABLE_STATUS:
        _raise(state, track, _SENSOR_FAULT)
        return _reject(track, _SENSOR_FAULT)
    # accepted
    track.accepted += 1
    track.last_fresh_s = now_s
    state.bus_last_s = now_s
    if track.active & _CLEARED_BY_ACCEPT:
        _clear(state, track, _CLEARED_BY_ACCEPT)
    scores = track.scores
    if scores[_BAD_LENGTH]:
        _score_pass(state, track, _BAD_LENGTH)
    if scores[_BAD_CRC]:
        _score_pass(state, track, _BAD_CRC)
    if state.bus_fault:
        state.bus_fault = False
        state.faults.discard(_BUS_TIMEOUT)
        state._frozen = None
    return (reading, None)


def _not_ours(state: ValidatorState, frame: DecodedFrame) -> RxOutcome:
    name = None if frame.is_extended_id else state.tx_names.get(frame.arbitration_id)
    if name is not None:
        fault = Fault(name, FaultKind.SPOOFED_TX)
        if fault not in state.spoofed:
            state.spoofed.add(fault)
            state.faults.add(fault)
            state._raised.add(fault)
            state._frozen = None
        return _REJECTED[FaultKind.SPOOFED_TX]
    if frame.message is None:
        state.unknown_frames += 1
        key = frame.arbitration_id | (0x8000_0000 if frame.is_extended_id else 0)
        counts = state.unknown_ids
        if key in counts or len(counts) < UNKNOWN_IDS_MAX:
            counts[key] = counts.get(key, 0) + 1
    else:
        state.foreign_frames += 1
    return IGNORED


def check_timeouts(state: ValidatorState, now_s: float) -> frozenset[Fault]:
    """Raise the freshness faults due at ``now_s`` (s) and return the active faults,
    with the transient ones: raised by a frame since the last call and cleared again
    (module docstring); ``active_faults`` reports them too, until the next call.

    Call it once per decision, before the decision reads the faults (and at least every
    shortest period).
    """
    for track in state.tracks.values():
        check = track.check
        if not check.cyclic:
            continue
        fresh = track.last_fresh_s
        if fresh is None:
            if track.last_repeat_s is None:
                continue  # never seen: TIMEOUT since the start if required, else nothing
        elif not now_s - fresh > check.timeout_s:
            continue
        repeat = track.last_repeat_s
        if repeat is not None and now_s - repeat <= check.timeout_s:
            if not track.active & _STALE_MASK:  # only repeats arrive: a stalled sender
                _clear(state, track, _TIMEOUT_MASK)
                _raise(state, track, _STALE)
        elif not track.active & _TIMEOUT_MASK:
            _clear(state, track, _STALE_MASK)
            _raise(state, track, _TIMEOUT)
    last = state.bus_last_s
    if not state.bus_fault and last is not None and now_s - last > state.tables.bus_timeout_s:
        state.bus_fault = True
        state.faults.add(_BUS_TIMEOUT)
        state._frozen = None
    raised = state._raised
    if raised or state.transient:
        transient = frozenset(raised - state.faults)
        raised.clear()
        if transient != state.transient:
            state.transient = transient
            state._frozen = None
    return active_faults(state)


def active_faults(state: ValidatorState) -> frozenset[Fault]:
    """The faults active now (as of the last ``on_frame`` / ``check_timeouts``), and the
    transient ones of the last ``check_timeouts``."""
    frozen = state._frozen
    if frozen is None:
        frozen = state._frozen = frozenset(state.faults | state.transient)
        state._faulty = frozenset(f.message for f in frozen)
    return frozen


def faulty_messages(state: ValidatorState) -> frozenset[str]:
    """The messages with an active fault now (``active_faults``' messages)."""
    if state._frozen is None:
        active_faults(state)
    return state._faulty


def is_fresh(state: ValidatorState, message: str) -> bool:
    """True when ``message`` has no active fault and at least one accepted frame."""
    for track in state.tracks.values():
        if track.check.message == message:
            return track.active == 0 and track.last_fresh_s is not None
    raise KeyError(message)


def summary(state: ValidatorState) -> dict[str, object]:
    """Counters for diagnostics and ``analyze --json`` (plain data, no state inside)."""
    return {
        "messages": {
            track.check.message: {
                "accepted": track.accepted,
                "rejected": {kind.name: n for kind, n in track.rejected.items() if n},
                "active": sorted(kind.name for kind in FaultKind if track.active & kind.mask),
            }
            for track in state.tracks.values()
        },
        "unknown_frames": state.unknown_frames,
        "unknown_ids": {f"0x{key:X}": n for key, n in sorted(state.unknown_ids.items())},
        "foreign_frames": state.foreign_frames,
        "spoofed": sorted(fault.message for fault in state.spoofed),
    }
