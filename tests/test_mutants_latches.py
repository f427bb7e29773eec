"""gateway.core.latches rule by rule, each at its edge (table-driven, as panda's safety
tests): the cases that mutation testing (tools/mutation.py) found unchecked."""

from __future__ import annotations

import math

import pytest

from gateway.core.latches import (
    NEUTRAL_PCT,
    STARTUP_GRACE_S,
    Decision,
    Event,
    EventKind,
    Latches,
    levers_neutral,
    next_mode,
    terminal_decision,
    unknown_status,
)
from gateway.network.faults import BUS, Fault, FaultKind
from gateway.network.values import Mode, OperatorCommand, StopReason

K = FaultKind
TIMEOUT = Fault("SlewEncoder", K.TIMEOUT)
BUS_TIMEOUT = Fault(BUS, K.BUS_TIMEOUT)
CRC = Fault("SlewEncoder", K.BAD_CRC)
RANGE = Fault("InnerBoomEncoder", K.OUT_OF_RANGE)


@pytest.mark.parametrize(
    ("levers", "neutral"),
    [
        ((0.0, 0.0, 0.0, 0.0), True),
        ((1.99, -1.99, 1.99, -1.99), True),
        ((NEUTRAL_PCT, 0.0, 0.0, 0.0), False),  # at the bound: not neutral
        ((0.0, -NEUTRAL_PCT, 0.0, 0.0), False),  # either sign
        ((0.0, 0.0, 2.5, 0.0), False),
        ((0.0, 0.0, 0.0, -50.0), False),  # every lever counts
    ],
)
def test_levers_neutral_within_2_percent(levers, neutral) -> None:
    assert NEUTRAL_PCT == 2.0
    assert levers_neutral(OperatorCommand(*levers)) is neutral


@pytest.mark.parametrize(
    ("faulted", "stopped", "min_share", "mode"),
    [
        (True, True, 0.0, Mode.FAULT),  # a fault before a stop
        (True, False, 1.0, Mode.FAULT),
        (False, True, 1.0, Mode.STOP),  # a stop before a limit
        (False, False, 0.999, Mode.LIMITING),
        (False, False, 1.0, Mode.NORMAL),  # exactly full: normal
    ],
)
def test_next_mode_and_its_event(faulted, stopped, min_share, mode) -> None:
    for previous in Mode:
        events: list[Event] = []
        assert next_mode(previous, faulted, stopped, min_share, 3.0, events) is mode
        if previous is mode:
            assert events == []
        else:
            assert events == [Event(3.0, EventKind.MODE, mode=mode, previous=previous)]
            assert events[0].detail == f"{previous.name}->{mode.name}"


@pytest.mark.parametrize(
    ("event", "detail"),
    [
        (Event(0.0, EventKind.FAULT, fault=CRC), "SlewEncoder BAD_CRC"),
        (Event(0.0, EventKind.STOP, reason=StopReason.WIND), "WIND"),
        (Event(0.0, EventKind.MODE, mode=Mode.STOP), ""),  # no previous: nothing to say
        (Event(0.0, EventKind.MODE, previous=Mode.STOP), ""),
        (Event(0.0, EventKind.MODE), ""),
    ],
)
def test_event_detail(event, detail) -> None:
    assert event.detail == detail


def test_unknown_status_and_the_terminal_decision() -> None:
    s = unknown_status(560.0, [CRC, RANGE, Fault("x", K.BAD_CRC)])
    assert math.isnan(s.wb_model) and s.payload_kg == 560.0
    for value in (s.wb_measured, s.wb_fused, s.min_reaction_n, s.cog_x_m, s.cog_z_m):
        assert math.isnan(value)
    assert s.tip_axis == 0  # 0 = no tip axis (1..4 = k1..k4)
    assert s.faults == frozenset({K.BAD_CRC, K.OUT_OF_RANGE})
    d = terminal_decision(7.0, StopReason.SHUTDOWN, Mode.FAULT, [CRC], 560.0)
    assert d.t_s == 7.0 and d.mode is Mode.FAULT and d.faults == frozenset({CRC})
    assert d.limits.percentages() == (0.0,) * 8 and d.limits.mode is Mode.FAULT
    assert d.stop is not None and d.stop.reason is StopReason.SHUTDOWN
    assert d.events == (Event(7.0, EventKind.STOP, reason=StopReason.SHUTDOWN),)
    assert d.starts_stop is True and math.isnan(d.wb_ahead)
    assert all(math.isnan(r) for r in d.reactions_n) and len(d.reactions_n) == 4
    quiet = Decision(0.0, Mode.NORMAL, d.limits, None, s, frozenset(), (), 0.0)
    assert quiet.starts_stop is False


def test_missing_inputs_are_not_faults_for_the_first_second_only() -> None:
    assert STARTUP_GRACE_S == 1.0
    lat = Latches(2.0, 0.5)
    active = {TIMEOUT, BUS_TIMEOUT, CRC}
    assert lat.coming_up(active, 10.0) == {CRC}  # the grace runs from the first call
    assert lat.coming_up(active, 10.999) == {CRC}
    assert lat.coming_up(active, 11.0) == active  # one second on: everything
    assert lat.coming_up(active, 10.5) == {CRC}  # (the start does not move)


def test_neutral_since() -> None:
    lat = Latches(2.0, 0.5)
    assert lat.neutral(1.0, False) is None
    assert lat.neutral(2.0, True) == 2.0
    assert lat.neutral(3.0, True) == 2.0  # since when, not now
    assert lat.neutral(4.0, False) is None
    assert lat.neutral(5.0, True) == 5.0


def test_a_fault_latches_once_and_clears_after_clear_s_with_the_levers_neutral() -> None:
    lat = Latches(clear_s=2.0, release_s=0.5)
    events: list[Event] = []
    lat.update_faults({CRC, RANGE}, 1.0, events)
    # sorted: the same order in every process
    assert events == [Event(1.0, EventKind.FAULT, fault=f) for f in sorted([CRC, RANGE])]
    events.clear()
    lat.update_faults({CRC}, 1.5, events)  # still active: no second event
    assert events == [] and set(lat.faults) == {CRC, RANGE}
    assert lat.faults[CRC] == 1.5 and lat.faults[RANGE] == 1.0
    lat.update_faults(set(), 4.0, events)  # gone long enough, but the levers not neutral
    assert events == [] and set(lat.faults) == {CRC, RANGE}
    lat.neutral(4.0, True)
    lat.update_faults(set(), 3.4, events)  # neutral; RANGE gone 2.4 s, CRC 1.9 s
    assert events == [Event(3.4, EventKind.FAULT_CLEARED, fault=RANGE)]
    assert set(lat.faults) == {CRC}
    events.clear()
    lat.update_faults(set(), 3.5, events)  # CRC gone 2.0 s exactly: cleared
    assert events == [Event(3.5, EventKind.FAULT_CLEARED, fault=CRC)] and lat.faults == {}


def test_an_active_or_never_clearing_fault_stays_latched() -> None:
    lat = Latches(clear_s=0.0, release_s=0.0, never_clear=frozenset({K.BAD_CRC}))
    events: list[Event] = []
    lat.neutral(0.0, True)
    lat.update_faults({CRC, RANGE}, 0.0, events)
    events.clear()
    lat.update_faults({RANGE}, 100.0, events)
    assert set(lat.faults) == {CRC, RANGE} and events == []


def test_a_stopping_fault_is_new_once() -> None:
    lat = Latches(2.0, 0.5)
    assert lat.new_stopping_fault(frozenset()) is False
    assert lat.new_stopping_fault(frozenset({CRC})) is True
    assert lat.new_stopping_fault(frozenset({CRC})) is False
    assert lat.new_stopping_fault(frozenset({CRC, RANGE})) is True
    assert lat.new_stopping_fault(frozenset({RANGE})) is False  # one fewer: nothing new
    assert lat.new_stopping_fault(frozenset({CRC})) is True  # back: new again


def test_a_stop_holds_until_the_levers_are_neutral_for_release_s_after_it_began() -> None:
    lat = Latches(clear_s=2.0, release_s=0.5)
    events: list[Event] = []
    lat.neutral(0.0, True)  # neutral long before the stop: counted from the stop
    lat.stop(StopReason.WB_LIMIT, 10.0, events)
    assert events == [Event(10.0, EventKind.STOP, reason=StopReason.WB_LIMIT)]
    assert lat.stop_reason is StopReason.WB_LIMIT
    lat.stop(StopReason.WIND, 10.1, events)  # a second request: the first stop holds
    assert len(events) == 1 and lat.stop_reason is StopReason.WB_LIMIT
    lat.stop(None, 10.25, events)
    assert len(events) == 1
    lat.stop(None, 10.5, events)  # release_s exactly after the stop began
    assert events[-1] == Event(10.5, EventKind.STOP_RELEASED, reason=StopReason.WB_LIMIT)
    assert lat.stop_reason is None
    lat.stop(None, 11.0, events)
    assert len(events) == 2  # released once


def test_a_request_in_the_decision_that_releases_a_stop_starts_the_next() -> None:
    # seen on a real kernel: a load cell's BAD_LENGTH latched in the very decision that
    # released the bad CRC's stop, and got no stop of its own
    lat = Latches(clear_s=2.0, release_s=0.5)
    events: list[Event] = []
    lat.neutral(0.0, True)
    lat.stop(StopReason.FAULT, 10.0, events)
    lat.stop(StopReason.VALVE, 10.5, events)  # due for release, and a new request
    assert events[1:] == [
        Event(10.5, EventKind.STOP_RELEASED, reason=StopReason.FAULT),
        Event(10.5, EventKind.STOP, reason=StopReason.VALVE),
    ]
    assert lat.stop_reason is StopReason.VALVE
    lat.stop(None, 10.75, events)  # the new stop holds release_s from its own start
    assert lat.stop_reason is StopReason.VALVE
    lat.stop(None, 11.0, events)
    assert lat.stop_reason is None


def test_a_held_stop_counts_from_its_own_instant_and_sends_no_event() -> None:
    # shutdown and fail-safe hold a stop without a STOP event of the latches; it holds
    # release_s from that instant, not from the time origin
    lat = Latches(clear_s=2.0, release_s=0.5)
    events: list[Event] = []
    lat.neutral(0.0, True)
    lat.hold(StopReason.SHUTDOWN, 10.0)
    assert lat.stop_reason is StopReason.SHUTDOWN and events == []
    lat.stop(None, 10.25, events)
    assert lat.stop_reason is StopReason.SHUTDOWN and events == []


def test_a_stop_is_released_from_when_the_levers_became_neutral() -> None:
    lat = Latches(clear_s=2.0, release_s=0.5)
    events: list[Event] = []
    lat.stop(StopReason.LOOKAHEAD, 1.0, events)
    lat.stop(None, 5.0, events)  # levers never neutral: held
    assert lat.stop_reason is StopReason.LOOKAHEAD
    lat.neutral(5.0, True)
    lat.stop(None, 5.25, events)
    assert lat.stop_reason is StopReason.LOOKAHEAD
    lat.stop(None, 5.5, events)
    assert lat.stop_reason is None and events[-1].kind is EventKind.STOP_RELEASED
