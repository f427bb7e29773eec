"""gateway.network.validation at its edges (table-driven, as panda's safety tests): the
rules and counters that mutation testing (tools/mutation.py) found unchecked."""

from __future__ import annotations

import dataclasses

import pytest

from gateway.network.codec import Codec
from gateway.network.faults import BUS, Fault, FaultKind
from gateway.network.validation import (
    SCORE_MAX,
    UNKNOWN_IDS_MAX,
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

K = FaultKind
CODEC = Codec()
TABLES = CODEC.tables
GOOD = {
    "SlewEncoder": {"SlewAngle": 135.0, "Status": 1},
    "InnerBoomEncoder": {"InnerBoomAngle": 112.0, "Status": 1},
    "WindSpeed": {"WindSpeed": 3.0},
}


class Bus:
    def __init__(self) -> None:
        self.state = new_state(TABLES)

    def feed(self, frame_id: int, data: bytes, t: float, extended: bool = False):
        return on_frame(self.state, CODEC.decode(frame_id, data, extended), t)

    def send(self, name: str, t: float, counter: int | None = None, **signals):
        data = CODEC.encode(name, {**GOOD[name], **signals}, counter=counter)
        return self.feed(CODEC.frame_id(name), data, t)


def _check(**changes):
    return dataclasses.replace(TABLES.rx_check("SlewEncoder"), **changes)


# --- the counter step ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cyclic", "period", "timeout", "expected"),
    [
        (True, 0.01, 0.05, 6),  # 5 frames in the timeout, plus one
        (True, 0.1, 0.3, 4),  # 0.3 / 0.1 = 2.999...: still 3 frames (the 1e-9)
        (True, 0.1, 0.05, 1),  # a timeout shorter than the period: at least 1
        (True, 0.01, 1.0, 8),  # at most half a turn
        (True, 0.01, 0.07, 8),  # 7 + 1 = 8 exactly: half a turn
        (True, 0.01, 0.06, 7),
        (True, 0.0, 0.05, 8),  # no period: half a turn, no division
        (True, -0.01, 0.05, 8),
        (False, 0.1, 0.3, 8),  # on-event: half a turn whatever the period
        (False, 0.0, 0.3, 8),
    ],
)
def test_the_largest_counter_step(cyclic, period, timeout, expected) -> None:
    step = max_counter_step(_check(cyclic=cyclic, period_s=period, timeout_s=timeout))
    assert step == expected and type(step) is int


# --- the tables ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [e.message for e in TABLES.tx])
def test_tx_check_finds_each_entry_by_name(name) -> None:
    entry = TABLES.tx_check(name)
    assert entry.message == name and entry.frame_id == CODEC.frame_id(name)


@pytest.mark.parametrize("name", [c.message for c in TABLES.rx])
def test_rx_check_finds_each_check_by_name(name) -> None:
    assert TABLES.rx_check(name).message == name


def test_tables_refuse_unknown_names() -> None:
    with pytest.raises(KeyError):
        TABLES.tx_check("SlewEncoder")
    with pytest.raises(KeyError):
        TABLES.rx_check("GatewayLimits")


def test_fitted_makes_a_cyclic_message_required_and_leaves_the_rest() -> None:
    assert TABLES.rx_check("WindSpeed").required is False
    fitted = TABLES.fitted("WindSpeed", True)
    assert fitted.rx_check("WindSpeed").required is True
    assert [c.message for c in fitted.rx] == [c.message for c in TABLES.rx]
    for check in TABLES.rx:
        if check.message != "WindSpeed":
            assert fitted.rx_check(check.message) == check
    assert fitted.tx == TABLES.tx and fitted.node == TABLES.node
    # an on-event message fitted is still not required (it never times out)
    event = dataclasses.replace(TABLES, rx=(_check(message="Event", cyclic=False),))
    assert event.fitted("Event", True).rx_check("Event").required is False


def test_not_fitted_drops_the_message_and_only_it() -> None:
    gone = TABLES.fitted("WindSpeed", False)
    with pytest.raises(KeyError):
        gone.rx_check("WindSpeed")
    assert [c.message for c in gone.rx] == [
        c.message for c in TABLES.rx if c.message != "WindSpeed"
    ]
    assert isinstance(gone, type(TABLES))


# --- counters of what arrived ----------------------------------------------------------------


def test_a_new_validator_has_counted_nothing() -> None:
    s = summary(new_state(TABLES))
    assert s["unknown_frames"] == 0 and s["unknown_ids"] == {} and s["foreign_frames"] == 0
    assert s["spoofed"] == []
    for name, entry in s["messages"].items():
        assert entry["accepted"] == 0 and entry["rejected"] == {}, name


def test_accepted_and_rejected_frames_are_counted_one_by_one() -> None:
    bus = Bus()
    for i in range(3):
        reading, kind = bus.send("SlewEncoder", 0.01 * i, counter=i)
        assert reading is not None and kind is None
    frame_id = CODEC.frame_id("SlewEncoder")
    assert bus.feed(frame_id, b"\x00" * 3, 0.03) == (None, K.BAD_LENGTH)
    assert bus.feed(frame_id, b"\x00" * 3, 0.031) == (None, K.BAD_LENGTH)
    entry = summary(bus.state)["messages"]["SlewEncoder"]
    assert entry["accepted"] == 3
    assert entry["rejected"] == {"BAD_LENGTH": 2}


def test_a_message_not_fitted_is_a_foreign_frame() -> None:
    state = new_state(TABLES.fitted("WindSpeed", False))
    data = CODEC.encode("WindSpeed", GOOD["WindSpeed"], counter=0)
    frame = CODEC.decode(CODEC.frame_id("WindSpeed"), data, False)
    assert on_frame(state, frame, 0.0) == (None, None)
    assert on_frame(state, frame, 0.1) == (None, None)
    s = summary(state)
    assert s["foreign_frames"] == 2 and s["unknown_frames"] == 0


def test_at_most_unknown_ids_max_ids_are_counted_one_by_one() -> None:
    bus = Bus()
    ids = [0x700 + i for i in range(UNKNOWN_IDS_MAX + 3)]
    for frame_id in ids:
        assert bus.feed(frame_id, b"\x00", 0.0) == (None, None)
    bus.feed(ids[0], b"\x00", 0.0)  # a counted one goes on counting
    bus.feed(ids[-1], b"\x00", 0.0)  # one past the cap stays uncounted
    s = summary(bus.state)
    assert UNKNOWN_IDS_MAX == 64
    assert len(s["unknown_ids"]) == UNKNOWN_IDS_MAX
    assert s["unknown_ids"][f"0x{ids[0]:X}"] == 2
    assert f"0x{ids[UNKNOWN_IDS_MAX - 1]:X}" in s["unknown_ids"]
    assert f"0x{ids[UNKNOWN_IDS_MAX]:X}" not in s["unknown_ids"]
    assert s["unknown_frames"] == len(ids) + 2


def test_an_extended_unknown_id_is_counted_apart_from_the_standard_one() -> None:
    bus = Bus()
    bus.feed(0x7FE, b"\x00", 0.0)
    bus.feed(0x7FE, b"\x00", 0.0, extended=True)
    assert summary(bus.state)["unknown_ids"] == {"0x7FE": 1, "0x800007FE": 1}


# --- scores ----------------------------------------------------------------------------------


def test_the_length_score_raises_at_score_max_and_clears_at_0() -> None:
    bus = Bus()
    frame_id = CODEC.frame_id("SlewEncoder")
    bad = b"\x00" * 3
    for i in range(SCORE_MAX - 1):
        bus.feed(frame_id, bad, 0.001 * i)
    assert K.BAD_LENGTH not in {f.kind for f in active_faults(bus.state)}
    bus.feed(frame_id, bad, 0.01)
    assert Fault("SlewEncoder", K.BAD_LENGTH) in active_faults(bus.state)
    for _ in range(3):  # more failures: capped at SCORE_MAX
        bus.feed(frame_id, bad, 0.01)
    for i in range(SCORE_MAX - 1):
        bus.send("SlewEncoder", 0.02 + 0.01 * i, counter=i)
        assert Fault("SlewEncoder", K.BAD_LENGTH) in active_faults(bus.state), i
    bus.send("SlewEncoder", 0.02 + 0.01 * (SCORE_MAX - 1), counter=SCORE_MAX - 1)
    assert Fault("SlewEncoder", K.BAD_LENGTH) not in active_faults(bus.state)
    assert "SlewEncoder" not in faulty_messages(bus.state)


# --- timeouts and freshness ------------------------------------------------------------------


def test_bus_timeout_is_raised_just_after_the_bus_timeout_not_at_it() -> None:
    bus = Bus()
    assert Fault(BUS, K.BUS_TIMEOUT) in active_faults(bus.state)
    bus.send("SlewEncoder", 0.0, counter=0)  # at 0: now - last is the timeout exactly
    assert Fault(BUS, K.BUS_TIMEOUT) not in active_faults(bus.state)
    t_out = TABLES.bus_timeout_s
    assert Fault(BUS, K.BUS_TIMEOUT) not in check_timeouts(bus.state, t_out)
    assert Fault(BUS, K.BUS_TIMEOUT) in check_timeouts(bus.state, t_out + 1e-6)
    assert BUS in faulty_messages(bus.state)


def test_is_fresh_needs_an_accepted_frame_and_no_fault() -> None:
    bus = Bus()
    assert is_fresh(bus.state, "SlewEncoder") is False  # TIMEOUT from the start
    bus.send("SlewEncoder", 0.0, counter=0)
    assert is_fresh(bus.state, "SlewEncoder") is True
    assert is_fresh(bus.state, "WindSpeed") is False  # optional, never seen: no fault, no frame
    with pytest.raises(KeyError):
        is_fresh(bus.state, "GatewayLimits")


def test_a_copy_counts_on_by_itself() -> None:
    bus = Bus()
    bus.send("SlewEncoder", 0.0, counter=0)
    bus.feed(0x7F0, b"\x00", 0.0)
    copy = copy_state(bus.state)
    bus.send("SlewEncoder", 0.01, counter=1)
    bus.feed(0x7F0, b"\x00", 0.01)
    assert summary(copy)["messages"]["SlewEncoder"]["accepted"] == 1
    assert summary(copy)["unknown_ids"] == {"0x7F0": 1}
    assert summary(bus.state)["messages"]["SlewEncoder"]["accepted"] == 2


# --- what the codec could not decode ---------------------------------------------------------


def _slew_frame(t_counter: int = 0):
    data = CODEC.encode("SlewEncoder", GOOD["SlewEncoder"], counter=t_counter)
    return CODEC.decode(CODEC.frame_id("SlewEncoder"), data, False)


@pytest.mark.parametrize(
    "change",
    [
        {"reading": None},  # undecodable
        {"values": ()},  # fewer values than range checks
        {"values": (1.0, 2.0)},  # more
        {"counter": None},  # a counter message without its counter
    ],
    ids=["no reading", "no values", "extra value", "no counter"],
)
def test_a_frame_the_codec_could_not_decode_is_out_of_range(change) -> None:
    state = new_state(TABLES)
    good = _slew_frame()
    assert good.reading is not None and len(good.values) == 1 and good.counter == 0
    assert on_frame(state, good._replace(**change), 0.0) == (None, K.OUT_OF_RANGE)
    assert Fault("SlewEncoder", K.OUT_OF_RANGE) in active_faults(state)
    assert summary(state)["messages"]["SlewEncoder"]["accepted"] == 0


def test_a_message_without_a_counter_is_not_counter_checked() -> None:
    check = dataclasses.replace(TABLES.rx_check("SlewEncoder"), counter=False)
    state = new_state(dataclasses.replace(TABLES, rx=(check,)))
    frame = _slew_frame(3)
    for i in range(4):  # the same frame, even the same "counter": accepted each time
        reading, kind = on_frame(state, frame, 0.01 * i)
        assert reading is not None and kind is None, i
    assert summary(state)["messages"]["SlewEncoder"]["accepted"] == 4


# --- the counter -----------------------------------------------------------------------------


def test_in_sync_up_to_the_timeout_exactly() -> None:
    bus = Bus()
    timeout = TABLES.rx_check("SlewEncoder").timeout_s
    assert bus.send("SlewEncoder", 0.0, counter=5)[1] is None
    # a step back at the timeout exactly: still in sync, so a replay
    assert bus.send("SlewEncoder", timeout, counter=4) == (None, K.BAD_COUNTER)
    other = Bus()
    other.send("SlewEncoder", 0.0, counter=5)
    # just after it: out of sync, resynchronised on the frame
    assert other.send("SlewEncoder", timeout + 1e-6, counter=4)[1] is None


def test_the_frame_that_resynchronises_does_not_count_as_in_order() -> None:
    bus = Bus()
    bad = Fault("SlewEncoder", K.BAD_COUNTER)
    bus.send("SlewEncoder", 0.0, counter=5)
    assert bus.send("SlewEncoder", 0.01, counter=4) == (None, K.BAD_COUNTER)
    assert bad in active_faults(bus.state)
    assert bus.send("SlewEncoder", 1.0, counter=9)[1] is None  # after a gap: resync
    for i in range(1, SCORE_MAX):  # SCORE_MAX in-order frames clear it, not fewer
        assert bus.send("SlewEncoder", 1.0 + 0.01 * i, counter=9 + i)[1] is None
        assert bad in active_faults(bus.state), i
    bus.send("SlewEncoder", 1.0 + 0.01 * SCORE_MAX, counter=9 + SCORE_MAX)
    assert bad not in active_faults(bus.state)


# --- ranges ----------------------------------------------------------------------------------


def test_a_value_on_either_bound_of_its_range_is_accepted_and_just_outside_is_not() -> None:
    limits = TABLES.rx_check("SlewEncoder").ranges[0]
    lo, hi = limits.minimum, limits.maximum
    span = hi - lo
    cases = [
        (lo, None),
        (hi, None),
        (lo - span * 1e-9, K.OUT_OF_RANGE),
        (hi + span * 1e-9, K.OUT_OF_RANGE),
    ]
    for i, (value, expected) in enumerate(cases):
        state = new_state(TABLES)
        frame = _slew_frame()._replace(values=(value,))
        assert on_frame(state, frame, 0.0)[1] is expected, (i, value)
    # a signal absent from this multiplexer page (None) is not range-checked
    assert on_frame(new_state(TABLES), _slew_frame()._replace(values=(None,)), 0.0)[1] is None


def test_only_repeats_for_the_timeout_exactly_is_still_stale() -> None:
    timeout = TABLES.rx_check("SlewEncoder").timeout_s
    for now, kind in [(timeout, K.STALE), (timeout + 1e-6, K.TIMEOUT)]:
        state = new_state(TABLES)
        frame = _slew_frame(0)
        assert on_frame(state, frame, -0.02)[1] is None
        assert on_frame(state, frame, 0.0) == (None, K.STALE)  # the same frame again
        kinds = {f.kind for f in check_timeouts(state, now) if f.message == "SlewEncoder"}
        assert kinds == {kind}, now


def test_faulty_messages_of_a_new_validator() -> None:
    state = new_state(TABLES)
    required = {c.message for c in TABLES.rx if c.required}
    assert faulty_messages(state) == frozenset(required | {BUS})
