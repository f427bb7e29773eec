"""The validator, opendbc style: frames built through the real DBC, time through the argument.

Sweeps over every ID and length (rejected unless listed), every range boundary including
0, every CRC bit, counter hysteresis, stale counters, timeouts, spoofed transmit IDs, and a
fuzz of random frames into codec + validator.
"""

from __future__ import annotations

import ast
import math
import random
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.network.codec import Codec
from gateway.network.faults import BUS, Fault, FaultKind
from gateway.network.validation import (
    SCORE_MAX,
    ValidatorState,
    active_faults,
    check_timeouts,
    copy_state,
    faulty_messages,
    is_fresh,
    max_counter_step,
    new_state,
    on_frame,
    summary,
)
from gateway.network.values import (
    DecodedFrame,
    JointReading,
    MessageReading,
    OperatorCommand,
    OutriggerReading,
    StatusReport,
    ValveReading,
    WindReading,
)

K = FaultKind
GOOD: dict[str, dict[str, float]] = {
    "SlewEncoder": {"SlewAngle": 135.0, "Status": 1},
    "InnerBoomEncoder": {"InnerBoomAngle": 112.0, "Status": 1},
    "OuterBoomEncoder": {"OuterBoomAngle": 139.8, "Status": 1},
    "TelescopeEncoder": {"TelescopeExtension": 2.4, "Status": 1},
    **{
        f"OutriggerLoad{i}": {"Reaction": 30.0, "Extension": 2.0, "Status": 1} for i in (1, 2, 3, 4)
    },
    "OperatorRequest": {
        "SlewRequest": 0,
        "InnerBoomRequest": 0,
        "OuterBoomRequest": 0,
        "TelescopeRequest": 0,
    },
    "WindSpeed": {"WindSpeed": 3.0},
    "ValveStatus": {
        "SlewApplied": 0,
        "InnerBoomApplied": 0,
        "OuterBoomApplied": 0,
        "TelescopeApplied": 0,
        "Watchdog": 1,
    },
    "GatewayLimits": {
        **{
            f"{j}{d}Limit": 100
            for j in ("Slew", "InnerBoom", "OuterBoom", "Telescope")
            for d in ("Pos", "Neg")
        },
        "Mode": 0,
    },
    "GatewayStop": {"StopReason": 1},
}
READING_TYPES = {
    "SlewEncoder": JointReading,
    "InnerBoomEncoder": JointReading,
    "OuterBoomEncoder": JointReading,
    "TelescopeEncoder": JointReading,
    **{f"OutriggerLoad{i}": OutriggerReading for i in (1, 2, 3, 4)},
    "OperatorRequest": OperatorCommand,
    "WindSpeed": WindReading,
    "ValveStatus": ValveReading,
}
CODEC = Codec()
RX = [check.message for check in CODEC.tables.rx]
TX = [entry.message for entry in CODEC.tables.tx]
REQUIRED = [check.message for check in CODEC.tables.rx if check.required]


class Bus:
    """One node's validator fed with frames encoded through the real DBC."""

    def __init__(self, node: str = "Gateway") -> None:
        self.codec = Codec(CODEC.database, node=node)
        self.tables = self.codec.tables
        self.state: ValidatorState = new_state(self.tables)

    def frame(self, name: str, counter: int | None = None, strict: bool = True, **signals) -> bytes:
        return self.codec.encode(name, {**GOOD[name], **signals}, counter=counter, strict=strict)

    def feed(self, frame_id: int, data: bytes, t: float, extended: bool = False):
        return on_frame(self.state, self.codec.decode(frame_id, data, extended), t)

    def send(self, name: str, t: float, counter: int | None = None, **signals):
        return self.feed(self.codec.frame_id(name), self.frame(name, counter, **signals), t)

    def send_all(self, t: float) -> None:
        for name in RX:
            reading, rejected = self.send(name, t)
            assert reading is not None, (name, rejected)

    def faults(self, t: float) -> frozenset[Fault]:
        return check_timeouts(self.state, t)

    def kinds(self, name: str, t: float | None = None) -> set[FaultKind]:
        faults = active_faults(self.state) if t is None else self.faults(t)
        return {f.kind for f in faults if f.message == name}


def timeout(name: str) -> float:
    return CODEC.tables.rx_check(name).timeout_s


def period(name: str) -> float:
    return CODEC.tables.rx_check(name).period_s


# --- start-up and the happy path -----------------------------------------------------------


def test_initially_every_required_message_is_in_timeout() -> None:
    bus = Bus()
    expected = {Fault(name, K.TIMEOUT) for name in REQUIRED} | {Fault(BUS, K.BUS_TIMEOUT)}
    assert active_faults(bus.state) == expected
    assert bus.faults(0.0) == expected
    assert "WindSpeed" not in REQUIRED


def test_one_good_frame_of_each_clears_every_fault() -> None:
    bus = Bus()
    bus.send_all(0.0)
    assert bus.faults(0.0) == frozenset()
    assert all(is_fresh(bus.state, name) for name in RX)


@pytest.mark.parametrize("name", RX)
def test_a_valid_frame_gives_its_typed_reading(name: str) -> None:
    bus = Bus()
    reading, rejected = bus.send(name, 1.0)
    assert rejected is None and isinstance(reading, READING_TYPES[name])
    assert K.TIMEOUT not in bus.kinds(name, 1.0)


def test_a_steady_stream_stays_fault_free() -> None:
    bus = Bus()
    t = 0.0
    for _ in range(200):
        bus.send_all(t)
        assert bus.faults(t) == frozenset()
        t += 0.01


# --- sweeps: every ID, every length --------------------------------------------------------


def test_sweep_every_id_and_length() -> None:
    bus = Bus()
    rx = {check.frame_id: check for check in bus.tables.rx}
    tx = {entry.frame_id: entry.message for entry in bus.tables.tx}
    t = 0.0
    for frame_id in range(0x800):
        for length in range(9):
            t += 1e-4
            if frame_id in rx:
                data = bus.frame(rx[frame_id].message)
                data = (data + bytes(8))[:length]
            else:
                data = bytes(range(length))
            reading, rejected = bus.feed(frame_id, data, t)
            if frame_id in rx and length == rx[frame_id].length:
                assert reading is not None and rejected is None, hex(frame_id)
            else:
                assert reading is None, (hex(frame_id), length)
                if frame_id in rx:
                    assert rejected is K.BAD_LENGTH
                elif frame_id in tx:
                    assert rejected is K.SPOOFED_TX
                else:
                    assert rejected is None
    assert bus.state.unknown_frames == 9 * (0x800 - len(rx) - len(tx))
    assert {f.message for f in active_faults(bus.state) if f.kind is K.SPOOFED_TX} == set(TX)


def test_extended_ids_are_not_ours_even_with_a_listed_number() -> None:
    bus = Bus()
    assert bus.feed(0x110, bus.frame("SlewEncoder"), 0.0, extended=True) == (None, None)
    assert bus.feed(0x51, bus.frame("SlewEncoder"), 0.0, extended=True) == (None, None)
    assert bus.state.unknown_frames == 2 and not bus.state.spoofed


def test_unknown_ids_are_counted_and_ignored() -> None:
    bus = Bus()
    bus.send_all(0.0)
    for i in range(200):
        assert bus.feed(0x7F0 + i % 3, b"\x01\x02", 0.001 * i) == (None, None)
    assert bus.faults(0.0) == frozenset()
    counts = summary(bus.state)
    assert counts["unknown_frames"] == 200
    assert counts["unknown_ids"] == {"0x7F0": 67, "0x7F1": 67, "0x7F2": 66}


# --- ranges: every boundary, always including 0 --------------------------------------------


def _range_cases() -> list:
    cases = []
    for check in CODEC.tables.rx:
        message = CODEC.database.get_message_by_name(check.message)
        for signal in message.signals:
            if signal.name in ("CRC", "Counter", "Status"):
                continue
            cases.append(pytest.param(check.message, signal, id=f"{check.message}.{signal.name}"))
    return cases


def _representable(signal, value: float) -> bool:
    raw = round((value - signal.offset) / signal.scale)
    if signal.is_signed:
        return -(1 << (signal.length - 1)) <= raw < 1 << (signal.length - 1)
    return 0 <= raw < 1 << signal.length


@pytest.mark.parametrize(("name", "signal"), _range_cases())
def test_range_boundaries_including_zero(name: str, signal) -> None:
    bus = Bus()
    inside = [signal.minimum, signal.maximum]
    outside = [signal.minimum - signal.scale, signal.maximum + signal.scale]
    (inside if signal.minimum <= 0 <= signal.maximum else outside).append(0.0)
    t = 0.0
    for value in inside:
        t += period(name)
        reading, rejected = bus.send(name, t, **{signal.name: value})
        assert rejected is None and reading is not None, value
    for value in outside:
        if not _representable(signal, value):
            continue
        t += period(name)
        data = bus.frame(name, strict=False, **{signal.name: value})
        assert bus.feed(bus.codec.frame_id(name), data, t) == (None, K.OUT_OF_RANGE), value
        assert K.OUT_OF_RANGE in bus.kinds(name)
        t += period(name)
        assert bus.send(name, t)[1] is None  # the next good frame clears it
        assert K.OUT_OF_RANGE not in bus.kinds(name)


def test_joint_out_of_its_range_is_detected_in_si() -> None:
    bus = Bus()
    bus.send("InnerBoomEncoder", 0.0, InnerBoomAngle=186.16)
    data = bus.frame("InnerBoomEncoder", strict=False, InnerBoomAngle=186.17)
    assert bus.feed(0x111, data, 0.01) == (None, K.OUT_OF_RANGE)
    reading, _ = bus.send("InnerBoomEncoder", 0.02, InnerBoomAngle=34.13)
    assert reading.value == pytest.approx(math.radians(34.13))


# --- the sender's Status -------------------------------------------------------------------


@pytest.mark.parametrize("name", [n for n in RX if CODEC.tables.rx_check(n).has_status])
def test_status_other_than_ok_or_degraded_is_a_sensor_fault(name: str) -> None:
    bus = Bus()
    t = 0.0
    for raw in range(16):
        t += period(name)
        data = bus.frame(name, strict=False, Status=raw)
        reading, rejected = bus.feed(bus.codec.frame_id(name), data, t)
        if raw in (1, 2):
            assert reading is not None and rejected is None
            assert K.SENSOR_FAULT not in bus.kinds(name)
        else:
            assert (reading, rejected) == (None, K.SENSOR_FAULT), raw
            assert K.SENSOR_FAULT in bus.kinds(name)


def test_a_sensor_reporting_fault_for_long_also_times_out() -> None:
    bus = Bus()
    bus.send_all(0.0)
    t = 0.0
    while t < 0.1:
        t += 0.01
        bus.send("SlewEncoder", t, Status=3)
    assert bus.kinds("SlewEncoder", t) == {K.SENSOR_FAULT, K.TIMEOUT}


def test_a_fault_raised_and_cleared_between_two_checks_is_reported_once() -> None:
    """A one-frame Status FAULT followed by a valid frame before the next decision (both
    in one drain): the next ``check_timeouts`` still reports the SENSOR_FAULT, as does
    ``active_faults`` until the check after, which no longer does."""
    bus = Bus()
    bus.send_all(0.0)
    assert not bus.faults(0.0)
    fault = Fault("TelescopeEncoder", K.SENSOR_FAULT)
    assert bus.send("TelescopeEncoder", 0.004, Status=3) == (None, K.SENSOR_FAULT)
    reading, rejected = bus.send("TelescopeEncoder", 0.008)
    assert reading is not None and rejected is None
    assert fault not in active_faults(bus.state)  # cleared by the valid frame ...
    bus.send_all(0.01)
    assert fault in bus.faults(0.01)  # ... and still reported by the check after it
    assert fault in active_faults(bus.state)
    assert "TelescopeEncoder" in faulty_messages(bus.state)
    assert not bus.faults(0.02)  # once
    # a fault still active at the check is reported as active, not again after it clears
    bus.send("TelescopeEncoder", 0.024, Status=3)
    assert fault in bus.faults(0.025)
    bus.send_all(0.03)
    assert not bus.faults(0.03)


# --- CRC -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", RX)
def test_every_single_bit_flip_is_detected(name: str) -> None:
    bus = Bus()
    frame_id = bus.codec.frame_id(name)
    for bit in range(8 * bus.tables.rx_check(name).length):
        bus.state = new_state(bus.tables)
        assert bus.send(name, 0.0)[0] is not None
        data = bytearray(bus.frame(name))
        data[bit // 8] ^= 1 << bit % 8
        assert bus.feed(frame_id, bytes(data), period(name)) == (None, K.BAD_CRC), bit
        # one lost frame: the next good one is used, and there is no fault
        assert bus.send(name, 2 * period(name))[0] is not None
        assert bus.kinds(name, 2 * period(name)) == set()


def test_a_payload_under_another_messages_id_fails_the_crc() -> None:
    bus = Bus()
    for source, target in [
        ("OutriggerLoad1", "OutriggerLoad2"),
        ("OutriggerLoad4", "OutriggerLoad3"),
        ("SlewEncoder", "InnerBoomEncoder"),
        ("TelescopeEncoder", "WindSpeed"),
        ("OperatorRequest", "ValveStatus"),
    ]:
        data = bus.frame(source)
        assert bus.feed(bus.codec.frame_id(target), data, 0.0) == (None, K.BAD_CRC)


def test_crc_errors_are_scored_with_hysteresis() -> None:
    bus = Bus()
    frame_id = bus.codec.frame_id("OutriggerLoad2")
    t = 0.0
    bus.send("OutriggerLoad2", t)
    for i in range(SCORE_MAX):
        t += 0.01
        data = bytearray(bus.frame("OutriggerLoad2"))
        data[0] ^= 0xFF
        bus.feed(frame_id, bytes(data), t)
        assert (K.BAD_CRC in bus.kinds("OutriggerLoad2")) == (i == SCORE_MAX - 1)
    for i in range(SCORE_MAX):
        t += 0.01
        assert bus.send("OutriggerLoad2", t)[0] is not None  # good frames are used at once
        assert (K.BAD_CRC in bus.kinds("OutriggerLoad2")) == (i < SCORE_MAX - 1)


def test_length_errors_are_scored_with_hysteresis() -> None:
    bus = Bus()
    frame_id = bus.codec.frame_id("SlewEncoder")
    bus.send("SlewEncoder", 0.0)
    for i in range(SCORE_MAX):
        assert bus.feed(frame_id, bus.frame("SlewEncoder") + b"\x00", 0.001 * i)[1] is K.BAD_LENGTH
        assert (K.BAD_LENGTH in bus.kinds("SlewEncoder")) == (i == SCORE_MAX - 1)
    for i in range(SCORE_MAX):
        bus.send("SlewEncoder", 0.01 + 0.001 * i)
    assert K.BAD_LENGTH not in bus.kinds("SlewEncoder")


# --- alive counter -------------------------------------------------------------------------


def _counters(bus: Bus, name: str, counters, t0: float = 0.0):
    outcomes = []
    t = t0
    for counter in counters:
        outcomes.append(bus.send(name, t, counter=counter))
        t += period(name)
    return outcomes, t


def test_one_skipped_counter_is_tolerated() -> None:
    bus = Bus()
    outcomes, _ = _counters(bus, "SlewEncoder", [0, 1, 2, 4, 5, 6, 7])
    assert all(reading is not None for reading, _ in outcomes)
    assert K.BAD_COUNTER not in bus.kinds("SlewEncoder")


def test_alternating_skips_do_not_accumulate() -> None:
    bus = Bus()
    sequence = [0]
    for _ in range(20):
        sequence += [(sequence[-1] + 2) % 16, (sequence[-1] + 3) % 16]
    outcomes, _ = _counters(bus, "SlewEncoder", sequence)
    assert all(reading is not None for reading, _ in outcomes)
    assert K.BAD_COUNTER not in bus.kinds("SlewEncoder")


def test_repeated_skips_fault_and_in_order_frames_clear() -> None:
    bus = Bus()
    skipping = [(2 * i) % 16 for i in range(SCORE_MAX + 3)]
    outcomes, t = _counters(bus, "SlewEncoder", skipping)
    # first frame synchronises; SCORE_MAX skips raise the fault; from then on they are refused
    assert all(r is not None for r, _ in outcomes[:SCORE_MAX])
    assert [k for _, k in outcomes[SCORE_MAX:]] == [K.BAD_COUNTER] * 3
    assert K.BAD_COUNTER in bus.kinds("SlewEncoder")
    last = skipping[-1]
    in_order = [(last + 1 + i) % 16 for i in range(SCORE_MAX)]
    outcomes, _ = _counters(bus, "SlewEncoder", in_order, t)
    assert all(r is not None for r, _ in outcomes)  # each in-order frame is used
    assert K.BAD_COUNTER not in bus.kinds("SlewEncoder")


def test_a_single_repeat_is_ignored_without_penalty() -> None:
    bus = Bus()
    outcomes, _ = _counters(bus, "OuterBoomEncoder", [3, 4, 4, 5, 6])
    assert [k for _, k in outcomes] == [None, None, K.STALE, None, None]
    assert bus.state.tracks[0x112].scores[K.BAD_COUNTER] == 0
    assert bus.kinds("OuterBoomEncoder", 0.04) == set()


def test_a_frozen_counter_is_stale_and_never_used() -> None:
    bus = Bus()
    bus.send_all(0.0)
    t = 0.0
    while t < 1.0:  # the sender stalled, the kernel's BCM repeats its last frame
        t += 0.01
        data = bus.frame("TelescopeEncoder", counter=0)
        assert bus.feed(0x113, data, t)[0] is None
        kinds = bus.kinds("TelescopeEncoder", t)
        if t > timeout("TelescopeEncoder") + 1e-9:
            assert kinds == {K.STALE}
        else:
            assert kinds == set()
    # it comes back to life
    t += 0.01
    assert bus.send("TelescopeEncoder", t, counter=1)[0] is not None
    assert bus.kinds("TelescopeEncoder", t) == set()


def test_stale_turns_into_timeout_when_the_repeats_stop_too() -> None:
    bus = Bus()
    bus.send("SlewEncoder", 0.0, counter=7)
    for i in range(1, 10):
        bus.send("SlewEncoder", 0.01 * i, counter=7)
    assert bus.kinds("SlewEncoder", 0.09) == {K.STALE}
    assert bus.kinds("SlewEncoder", 0.09 + timeout("SlewEncoder") + 0.001) == {K.TIMEOUT}


STEP_RULE = (
    [(0, "other data"), (0, "repeat")]
    + [(1, "in order")]
    + [(k, "lost") for k in range(2, 7)]
    + [(k, "behind") for k in range(7, 16)]
)


def test_the_largest_lost_step_is_the_timeout_in_frames_plus_one() -> None:
    for check in CODEC.tables.rx:
        if check.cyclic:
            assert max_counter_step(check) == round(check.timeout_s / check.period_s) + 1 == 6


@pytest.mark.parametrize(("step", "rule"), STEP_RULE, ids=[f"+{k} {r}" for k, r in STEP_RULE])
def test_each_counter_step_has_its_rule(step: int, rule: str) -> None:
    """docs/network.md: +1 used; 0 with the same bytes dropped (no new data); +2..+6 used
    and scored (frames lost); a step back, or 0 with other bytes, dropped, BAD_COUNTER at
    once, the counter left where it was."""
    bus = Bus()
    name, slew_id = "SlewEncoder", 0x110
    bus.send(name, 0.0, counter=9, SlewAngle=10.0)
    angle = 10.0 if rule == "repeat" else 20.0
    reading, kind = bus.send(name, period(name), counter=(9 + step) % 16, SlewAngle=angle)
    score = bus.state.tracks[slew_id].scores[K.BAD_COUNTER]
    used = reading is not None
    assert (used, kind, score) == {
        "repeat": (False, K.STALE, 0),
        "in order": (True, None, 0),
        "lost": (True, None, 1),
        "behind": (False, K.BAD_COUNTER, SCORE_MAX),
        "other data": (False, K.BAD_COUNTER, SCORE_MAX),
    }[rule]
    assert (K.BAD_COUNTER in bus.kinds(name)) == (rule in ("behind", "other data"))
    # the sender's next frame, +1 from the last one used, is used
    after = (9 + step) % 16 if used else 9
    assert bus.send(name, 2 * period(name), counter=(after + 1) % 16)[0] is not None


@given(lag=st.integers(min_value=1, max_value=200), frames=st.integers(20, 200))
@settings(max_examples=200, deadline=None)
def test_an_interleaved_replay_is_used_at_most_once_before_the_fault(lag, frames) -> None:
    """The attack: each of the sender's frames followed by a copy of the one it sent
    ``lag`` frames earlier (old values, old counter). Whatever the lag, at most one old
    frame is used before BAD_COUNTER stands, and from then on it stands."""
    bus = Bus()
    name = "SlewEncoder"
    sent = [(k % 16, float(k % 300)) for k in range(frames + lag)]  # (counter, angle)
    used_old = 0
    faulted_at = None
    for k in range(lag, frames + lag):
        t = (k - lag) * period(name)
        for when, (counter, angle), old in ((t, sent[k], False), (t + 0.004, sent[k - lag], True)):
            reading, _ = bus.send(name, when, counter=counter, SlewAngle=angle)
            faulted = K.BAD_COUNTER in bus.kinds(name)
            if faulted and faulted_at is None:
                faulted_at = k
            if faulted_at is not None and not faulted:
                raise AssertionError(f"BAD_COUNTER cleared at frame {k} while the replay goes on")
            if reading is not None and old and not faulted:
                used_old += 1
    assert faulted_at is not None and used_old <= (0 if lag % 16 == 0 else 1)


def test_a_reordered_stream_never_goes_back_in_time() -> None:
    """Pairs swapped (k+1 before k): the value used never steps back to an older frame's,
    and BAD_COUNTER stands while the reordering lasts."""
    bus = Bus()
    name = "SlewEncoder"
    order = [0, *[k + d for k in range(1, 200, 2) for d in (1, 0)]]
    used = []
    for i, k in enumerate(order):
        reading, _ = bus.send(name, i * period(name), counter=k % 16, SlewAngle=0.5 * k)
        if reading is not None:
            used.append(reading.value)
    assert used == sorted(used) and len(used) >= 2  # the first two, then none: all jump or go back
    assert K.BAD_COUNTER in bus.kinds(name)


def test_counter_resynchronises_after_a_gap() -> None:
    bus = Bus()
    bus.send("InnerBoomEncoder", 0.0, counter=0)
    t = 1.0
    assert bus.kinds("InnerBoomEncoder", t) == {K.TIMEOUT}
    assert bus.send("InnerBoomEncoder", t, counter=9)[0] is not None
    assert bus.state.tracks[0x111].scores[K.BAD_COUNTER] == 0
    assert bus.kinds("InnerBoomEncoder", t) == set()


# --- freshness -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", RX)
def test_timeout_boundary(name: str) -> None:
    bus = Bus()
    bus.send(name, 10.0)
    limit = 10.0 + timeout(name)
    assert K.TIMEOUT not in bus.kinds(name, limit - 1e-6)
    assert K.TIMEOUT in bus.kinds(name, limit + 1e-6)
    assert bus.send(name, limit + 0.5)[0] is not None
    assert K.TIMEOUT not in bus.kinds(name, limit + 0.5)


def test_optional_message_is_no_fault_until_seen() -> None:
    bus = Bus()
    bus.send_all(0.0)
    t = 0.0
    for _ in range(100):
        t += 0.01
        for name in REQUIRED:
            bus.send(name, t)
    assert bus.kinds("WindSpeed", t) == {K.TIMEOUT}  # seen at 0.0, then silent
    fresh = Bus()
    for name in REQUIRED:
        fresh.send(name, 0.0)
    assert fresh.faults(0.0) == frozenset()
    for name in REQUIRED:
        fresh.send(name, 5.0)
    assert fresh.faults(5.0) == frozenset()  # never fitted: never missed


def test_bus_timeout_when_nothing_valid_arrives() -> None:
    bus = Bus()
    bus.send_all(0.0)
    bus_timeout = bus.tables.bus_timeout_s
    assert Fault(BUS, K.BUS_TIMEOUT) not in bus.faults(bus_timeout)
    for i in range(20):  # only garbage and unknown traffic
        bus.feed(0x7FF, b"\xaa" * 8, 0.001 * i)
        bus.feed(0x110, b"\x00\x00\x00\x00", 0.001 * i)
    faults = bus.faults(bus_timeout + 1e-6)
    assert Fault(BUS, K.BUS_TIMEOUT) in faults
    ten_ms = {name for name in REQUIRED if timeout(name) <= bus_timeout}
    assert {f.message for f in faults if f.kind is K.TIMEOUT} == ten_ms
    bus.send("SlewEncoder", 1.0)
    assert Fault(BUS, K.BUS_TIMEOUT) not in active_faults(bus.state)


def test_on_event_messages_never_time_out() -> None:
    valve = Bus("ValveController")
    assert valve.tables.rx_check("GatewayStop").cyclic is False
    assert Fault("GatewayStop", K.TIMEOUT) not in valve.faults(0.0)
    for i in range(10):  # a burst of stop frames, then silence
        assert valve.send("GatewayStop", 0.01 * i)[0] is not None
    assert valve.kinds("GatewayStop", 5.0) == set()
    # the next burst starts with whatever counter: resynchronised, no penalty
    assert valve.send("GatewayStop", 6.0, counter=13)[0] is not None
    assert valve.kinds("GatewayStop", 6.0) == set()


# --- our own transmit IDs from someone else -------------------------------------------------


@pytest.mark.parametrize("name", TX)
def test_spoofed_tx_id_is_a_latched_fault(name: str) -> None:
    bus = Bus()
    bus.send_all(0.0)
    frame_id = bus.codec.frame_id(name)
    length = bus.tables.tx_check(name).length
    assert bus.feed(frame_id, bytes(length), 0.001) == (None, K.SPOOFED_TX)
    assert Fault(name, K.SPOOFED_TX) in bus.faults(0.001)
    t = 0.0
    for _ in range(100):
        t += 0.01
        bus.send_all(t)
    assert bus.faults(t) == {Fault(name, K.SPOOFED_TX)}
    assert summary(bus.state)["spoofed"] == [name]


# --- multiplexed messages through the same checks ----------------------------------------------


def test_multiplexed_pages_are_checked_page_by_page() -> None:
    remote = Bus("Remote")
    assert {c.message for c in remote.tables.rx} == {"GatewayStatus", "GatewayStop"}
    report = StatusReport(0.5, 0.6, 0.5, 20_000.0, 1, 0.3, -0.2, 560.0, frozenset())
    t = 0.0
    sender = Codec(CODEC.database)
    for _ in range(3):
        for frame in sender.encode_output(report):
            t += 0.001
            reading, rejected = remote.feed(frame.arbitration_id, frame.data, t)
            assert isinstance(reading, MessageReading) and rejected is None
    assert remote.kinds("GatewayStatus", t) == set()
    bad = sender.encode(
        "GatewayStatus",
        {"StatusPage": 1, "WbModel": 9.0, "WbMeasured": 0, "MinReaction": 0},
        strict=False,
    )
    assert remote.feed(0x300, bad, t + 0.001) == (None, K.OUT_OF_RANGE)


# --- determinism, state, purity -------------------------------------------------------------


def _script(seed: int) -> list[tuple[int, bytes, float]]:
    rng = random.Random(seed)
    codec = Codec(CODEC.database)
    frames = []
    t = 0.0
    for _ in range(400):
        t += rng.choice([0.0005, 0.002, 0.01, 0.08])
        name = rng.choice(RX)
        data = bytearray(codec.encode(name, GOOD[name]))
        if rng.random() < 0.1:
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        frames.append((codec.frame_id(name), bytes(data), t))
        if rng.random() < 0.05:
            frames.append((rng.randrange(0x800), bytes(rng.randrange(9)), t))
    return frames


def _run(state: ValidatorState, frames) -> list:
    trace = []
    for frame_id, data, t in frames:
        trace.append(on_frame(state, CODEC.decode(frame_id, data), t))
        trace.append(check_timeouts(state, t))
    return trace


def test_same_inputs_same_outputs() -> None:
    frames = _script(7)
    assert _run(new_state(CODEC.tables), frames) == _run(new_state(CODEC.tables), frames)


def test_copy_state_is_independent() -> None:
    state = new_state(CODEC.tables)
    frames = _script(3)
    _run(state, frames[:100])
    snapshot = copy_state(state)
    assert _run(snapshot, frames[100:]) == _run(state, frames[100:])  # same future
    original = active_faults(state)
    diverged = copy_state(state)
    check_timeouts(diverged, 1e6)  # everything times out in the copy only
    assert active_faults(diverged) != original
    assert active_faults(state) == original


def test_copy_state_copies_every_field() -> None:
    """The copy is written field by field (the compiled build has no deepcopy): a field
    added to the state and not to the copy fails here."""
    from gateway.network.validation import ValidatorState, _Track

    def fields(cls) -> tuple[str, ...]:  # a compiled (mypyc) class lists them elsewhere
        return getattr(cls, "__slots__", None) or cls.__mypyc_attrs__

    state = new_state(CODEC.tables)
    _run(state, _script(5)[:300])
    copied = copy_state(state)
    for name in fields(ValidatorState):
        if name != "tracks":  # compared track by track below
            assert getattr(copied, name) == getattr(state, name), name
    for frame_id, track in state.tracks.items():
        twin = copied.tracks[frame_id]
        assert twin is not track
        for name in fields(_Track):
            value = getattr(track, name)
            assert getattr(twin, name) == value, name
            if isinstance(value, dict | set | list):
                assert getattr(twin, name) is not value, name  # not shared


FORBIDDEN = {"can", "cantools", "time", "threading", "socket", "asyncio", "datetime"}
PURE = [
    "gateway/network/validation.py",
    "gateway/network/faults.py",
    "gateway/network/values.py",
    "gateway/network/e2e.py",
]


@pytest.mark.parametrize("path", PURE)
def test_pure_modules_import_no_bus_no_clock(path: str) -> None:
    root = Path(__file__).resolve().parent.parent
    seen: set[str] = set()
    todo = [root / path]
    while todo:
        source = todo.pop()
        if str(source) in seen:
            continue
        seen.add(str(source))
        for node in ast.walk(ast.parse(source.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in FORBIDDEN, (source.name, name)
                if name.startswith("gateway."):
                    todo.append(root / (name.replace(".", "/") + ".py"))


# --- fuzz ----------------------------------------------------------------------------------

_LISTED = sorted({m.frame_id for m in CODEC.database.messages})
_frame = st.tuples(
    st.one_of(st.sampled_from(_LISTED), st.integers(0, 0x7FF), st.integers(0, 0x1FFF_FFFF)),
    st.binary(max_size=8),
    st.booleans(),
    st.one_of(
        st.floats(0.0, 0.2),
        st.floats(allow_nan=True, allow_infinity=True),
    ),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(_frame, max_size=60))
def test_fuzz_codec_and_validator_never_raise(frames) -> None:
    state = new_state(CODEC.tables)
    rx = {c.frame_id: c for c in CODEC.tables.rx}
    t = 0.0
    for frame_id, data, extended, dt in frames:
        t = t + dt if math.isfinite(dt) else dt
        decoded = CODEC.decode(frame_id, data, extended)
        assert isinstance(decoded, DecodedFrame)
        reading, _ = on_frame(state, decoded, t)
        if reading is not None:
            assert not extended and frame_id in rx and len(data) == rx[frame_id].length
        faults = check_timeouts(state, t)
        assert all(isinstance(f, Fault) for f in faults)
        if not math.isfinite(t):
            t = 0.0


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.tuples(st.sampled_from(RX), st.integers(0, 15), st.floats(0, 0.05)), max_size=80)
)
def test_fuzz_valid_frames_with_random_counters_and_times(frames) -> None:
    bus = Bus()
    t = 0.0
    for name, counter, dt in frames:
        t += dt
        reading, rejected = bus.send(name, t, counter=counter)
        assert (reading is None) != (rejected is None)
        assert rejected in (None, K.STALE, K.BAD_COUNTER)
        bus.faults(t)
