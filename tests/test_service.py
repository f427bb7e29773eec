"""The service shell on python-can's in-process ``virtual`` bus: cyclic outputs and their
counters, the stop, shutdown, the fail-safe after an exception, filters, timestamps, the
CLI's exit codes, and sd_notify over a real AF_UNIX socket."""

from __future__ import annotations

import gc
import itertools
import os
import socket
import statistics
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest
import rigs
from rigs import GW, PAPER_START, PATIENCE_S, Listener, RunningService, SensorNodes, wait_for

from gateway import cli
from gateway.core.decide import GatewayCore
from gateway.core.latches import Decision, Event, EventKind
from gateway.network.codec import Codec
from gateway.network.e2e import counter_delta
from gateway.network.faults import Fault, FaultKind, kinds_from_bits
from gateway.network.messages import LIMITS, OUTPUTS, STATUS, STOP
from gateway.network.values import LimitsCommand, Mode, StatusReport, StopCommand, StopReason
from gateway.shell.cyclic import CyclicFrame, CyclicPages, TxE2E
from gateway.shell.logfmt import LogfmtFormatter, logfmt
from gateway.shell.sdnotify import SdNotifier
from gateway.shell.service import GatewayService, receive_filters

LIMITS_ID = GW.frame_id(LIMITS)
STOP_ID = GW.frame_id(STOP)
STATUS_ID = GW.frame_id(STATUS)
POSE = PAPER_START


def counter_of(data: bytes) -> int:
    """The alive counter of a GatewayLimits, GatewayStop or GatewayStatus payload (the DBC
    puts it in the same place in all three: test_counter_sits_alike_in_our_frames)."""
    return rigs.counter_of(LIMITS, data)


def steps(values: list[int]) -> list[int]:
    return [counter_delta(b, a) for a, b in itertools.pairwise(values)]


def test_counter_sits_alike_in_our_frames():
    places = {(e.byte, e.shift, e.mask) for e in (TxE2E(GW, name) for name in OUTPUTS)}
    assert len(places) == 1


@pytest.fixture
def channel() -> str:
    return f"test-service-{uuid.uuid4().hex}"


@pytest.fixture
def rig(
    channel: str, model
) -> Iterator[Callable[..., tuple[RunningService, Listener, SensorNodes]]]:
    made: list = []

    def make(core=None, sensors: bool = True, **kwargs):
        listener = Listener(channel)
        nodes = SensorNodes(channel, model)
        running = RunningService(channel, core or GatewayCore(model, GW.tables), **kwargs)
        if sensors:
            nodes.start()
        made.append((running, listener, nodes))
        return running, listener, nodes

    # As `crane-gateway run` does: after a long test session a full garbage collection of
    # everything alive stalls every thread for tens of ms, longer than a sensor timeout.
    gc.collect()
    gc.freeze()
    switch = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)
    try:
        yield make
    finally:
        for running, listener, nodes in made:
            running.service.request_stop()
            nodes.close()
            listener.close()
        sys.setswitchinterval(switch)
        gc.unfreeze()


# --- a normal session -------------------------------------------------------------------


def test_a_normal_session_sends_limits_with_advancing_counters_never_a_jump(rig):
    running, listener, _ = rig()

    def normal() -> bool:
        decision = running.service.last_decision  # None until the service has started
        return decision is not None and decision.mode is Mode.NORMAL

    wait_for(normal, "NORMAL")
    t0 = time.monotonic()
    wait_for(lambda: len(listener.of(LIMITS_ID, since=t0)) >= 50, "50 GatewayLimits")
    frames = listener.of(LIMITS_ID, since=t0)
    assert running.stop() == 0
    assert all(GW.check_e2e("GatewayLimits", m.data) for m in frames)
    moves = steps([counter_of(m.data) for m in frames])
    assert set(moves) <= {0, 1}, moves  # +1 per new decision sent, never a jump
    assert 1 in moves  # it advances (a loop behind its period repeats, as it may here)
    signals = GW.decode_signals("GatewayLimits", frames[-1].data)
    status = [GW.decode_signals("GatewayStatus", m.data) for m in listener.of(STATUS_ID)]
    faults = [kinds_from_bits(int(p["Faults"])) for p in status if p["StatusPage"] == 0][-3:]
    assert signals["Mode"] == Mode.NORMAL, faults
    assert running.service.last_decision.mode in (Mode.STOP,)  # the shutdown decision


def test_status_pages_go_out_numbered_per_frame(rig):
    running, listener, _ = rig()
    t0 = time.monotonic()
    wait_for(lambda: len(listener.of(STATUS_ID, since=t0)) >= 30, "30 GatewayStatus pages")
    frames = listener.of(STATUS_ID, since=t0)
    running.stop()
    pages = [GW.decode_signals("GatewayStatus", m.data)["StatusPage"] for m in frames]
    assert set(pages) == {0, 1, 2}
    assert all(GW.check_e2e("GatewayStatus", m.data) for m in frames)
    moves = steps([counter_of(m.data) for m in frames])
    assert set(moves) <= {0, 1} and 1 in moves  # one counter across the pages, per frame


def test_filters_are_what_we_receive_plus_our_own_ids(rig, model):
    running, _listener, nodes = rig()
    wait_for(lambda: running.service.stats.frames > 0, "a frame through the filters")
    ids = {f["can_id"] for f in running.bus.filters}
    assert ids == {c.frame_id for c in GW.tables.rx} | {LIMITS_ID, STOP_ID, STATUS_ID}
    assert all(f["can_mask"] == 0x7FF and f["extended"] is False for f in running.bus.filters)
    assert receive_filters(GW) == running.bus.filters
    before = running.service.stats.frames
    for _ in range(50):  # unrelated traffic never reaches the shell's loop
        nodes.bus.send(can.Message(arbitration_id=0x7A0, data=b"\0" * 8, is_extended_id=False))
        nodes.bus.send(can.Message(arbitration_id=0x110, data=b"\0" * 4, is_extended_id=True))
    wait_for(lambda: running.service.stats.frames > before, "sensor frames after the noise")
    running.stop()
    assert running.service.core.validator.unknown_frames == 0
    assert running.service.stats.frames > before


def test_a_spoofed_gateway_limits_is_seen_by_the_core(rig):
    running, _listener, nodes = rig()
    wait_for(lambda: running.service.stats.decisions > 10, "decisions")
    fake = Codec().encode_output(LimitsCommand(100, 100, 100, 100, 100, 100, 100, 100, Mode.NORMAL))
    nodes.extra.append((LIMITS_ID, fake[0].data))
    spoofed = Fault("GatewayLimits", FaultKind.SPOOFED_TX)
    wait_for(lambda: spoofed in running.service.last_decision.faults, "SPOOFED_TX")
    decision = running.service.last_decision
    running.stop()
    assert Fault("GatewayLimits", FaultKind.SPOOFED_TX) in decision.faults
    assert decision.mode is Mode.FAULT


# --- the stop and the end -----------------------------------------------------------------


def _decision(t: float, mode: Mode, pct: float, stop: StopReason | None, events=()) -> Decision:
    status = StatusReport(0.5, 0.5, 0.5, 1e4, 1, 0.1, 0.2, 560.0, frozenset())
    limits = LimitsCommand(*([pct] * 8), mode)
    return Decision(
        t,
        mode,
        limits,
        None if stop is None else StopCommand(stop),
        status,
        frozenset(),
        tuple(events),
        0.5,
    )


class ScriptedCore:
    """A stand-in core: NORMAL at 100 %, a stop between two decision counts, and an
    exception from ``decide`` at ``raise_at`` (and from ``fail_safe`` if asked)."""

    def __init__(self, stop_at=None, release_at=None, raise_at=None, fail_safe_raises=False):
        self.n = 0
        self.stop_at, self.release_at, self.raise_at = stop_at, release_at, raise_at
        self.fail_safe_raises = fail_safe_raises
        self.stop_decided_at: float | None = None
        self.times: list[float] = []
        self.ids: list[int] = []

    def receive(self, frame, now_s: float) -> bool:
        self.times.append(now_s)
        self.ids.append(frame.arbitration_id)
        return False

    def decide(self, now_s: float) -> Decision:
        self.n += 1
        self.times.append(now_s)
        if self.raise_at is not None and self.n >= self.raise_at:
            raise RuntimeError("injected")
        stopped = self.stop_at is not None and self.stop_at <= self.n
        if stopped and self.release_at is not None and self.n >= self.release_at:
            ev = (
                (Event(now_s, EventKind.STOP_RELEASED, reason=StopReason.WB_LIMIT),)
                if self.n == self.release_at
                else ()
            )
            return _decision(now_s, Mode.LIMITING, 50.0, None, ev)
        if stopped:
            ev = ()
            if self.n == self.stop_at:
                self.stop_decided_at = time.monotonic()
                ev = (Event(now_s, EventKind.STOP, reason=StopReason.WB_LIMIT),)
            return _decision(now_s, Mode.STOP, 0.0, StopReason.WB_LIMIT, ev)
        return _decision(now_s, Mode.NORMAL, 100.0, None)

    def shutdown(self, now_s: float) -> Decision:
        return _decision(
            now_s,
            Mode.STOP,
            0.0,
            StopReason.SHUTDOWN,
            (Event(now_s, EventKind.STOP, reason=StopReason.SHUTDOWN),),
        )

    def fail_safe(self, now_s: float) -> Decision:
        if self.fail_safe_raises:
            raise RuntimeError("fail_safe broken too")
        return _decision(
            now_s,
            Mode.FAULT,
            0.0,
            StopReason.FAULT,
            (Event(now_s, EventKind.STOP, reason=StopReason.FAULT),),
        )


def test_a_stop_is_sent_at_once_then_cyclic_while_active_then_released(rig):
    core = ScriptedCore(stop_at=20, release_at=50)
    running, listener, _ = rig(core, sensors=False)
    wait_for(lambda: core.n >= 60, "60 decisions")
    stats = running.service.stats
    assert stats.stops_sent >= 1  # the first at once through bus.send, not by the task
    running.stop()

    def reason(m) -> int:
        return GW.decode_signals("GatewayStop", m.data)["StopReason"]

    stops = listener.of(STOP_ID)
    assert all(GW.check_e2e("GatewayStop", m.data) for m in stops)
    active = [m for m in stops if reason(m) == StopReason.WB_LIMIT]
    assert len(active) >= 3  # at once, then cyclic while it is active
    assert all(s in (0, 1) for s in steps([counter_of(m.data) for m in active]))
    rest = stops[len(active) :]
    assert stops[: len(active)] == active  # the stop's frames come first, in one run
    assert all(reason(m) == StopReason.SHUTDOWN for m in rest)  # after the release: only
    #                                                           the final shutdown stop


def test_stop_request_sends_a_final_stop_and_stops_every_task(rig):
    core = ScriptedCore()
    running, listener, _ = rig(core, sensors=False)
    wait_for(lambda: core.n >= 10, "10 decisions")
    t_request = time.monotonic()
    assert running.stop() == 0
    stops = listener.of(STOP_ID, since=t_request)
    reasons = {GW.decode_signals("GatewayStop", m.data)["StopReason"] for m in stops}
    assert reasons == {StopReason.SHUTDOWN}
    last_limits = listener.of(LIMITS_ID, since=t_request)[-1]
    signals = GW.decode_signals("GatewayLimits", last_limits.data)
    assert all(signals[name] == 0 for name in signals if name.endswith("Limit"))
    assert signals["Mode"] == Mode.STOP
    n = len(listener.frames)
    time.sleep(0.1)
    assert len(listener.frames) == n  # every cyclic task stopped
    assert running.bus._periodic_tasks == []


@pytest.mark.parametrize("fail_safe_raises", [False, True])
def test_an_exception_in_the_loop_leaves_no_permissive_task_running(rig, fail_safe_raises):
    core = ScriptedCore(raise_at=25, fail_safe_raises=fail_safe_raises)
    running, listener, _ = rig(core, sensors=False)
    code = running.join(PATIENCE_S)
    assert code == 1 and running.error is None
    n = len(listener.frames)
    time.sleep(0.1)
    assert len(listener.frames) == n  # nothing is sent any more
    assert running.bus._periodic_tasks == []
    limits = listener.of(LIMITS_ID)
    signals = GW.decode_signals("GatewayLimits", limits[-1].data)
    assert signals["Mode"] == Mode.FAULT
    assert all(signals[name] == 0 for name in signals if name.endswith("Limit"))
    permissive = [m for m in limits if GW.decode_signals("GatewayLimits", m.data)["Mode"] == 0]
    assert permissive and permissive[-1].timestamp < limits[-1].timestamp
    stops = listener.of(STOP_ID)
    assert stops and GW.decode_signals("GatewayStop", stops[0].data)["StopReason"] == 3


def test_keyboard_interrupt_in_the_loop_is_fail_safe_and_propagates(channel):
    class Interrupting(ScriptedCore):
        def decide(self, now_s):
            if self.n >= 3:
                raise KeyboardInterrupt
            return super().decide(now_s)

    listener = Listener(channel)
    bus = can.Bus(interface="virtual", channel=channel)
    service = GatewayService(bus, Interrupting(), GW, linger_s=0.0)
    with pytest.raises(KeyboardInterrupt):
        service.run()
    time.sleep(0.05)
    bus.shutdown()
    listener.close()
    assert bus._periodic_tasks == []
    assert GW.decode_signals("GatewayStop", listener.of(STOP_ID)[0].data)["StopReason"] == 3


# --- pieces -------------------------------------------------------------------------------


class FakeTask:
    """A native (kernel) task: it cannot call back."""

    def __init__(self) -> None:
        self.data: list[bytes] = []
        self.started = False

    def start(self) -> None:
        self.started = True

    def modify_data(self, msg: can.Message) -> None:
        self.data.append(bytes(msg.data))

    def stop(self) -> None:
        pass


class FakeBus:
    def __init__(self) -> None:
        self.tasks: list[FakeTask] = []

    def send_periodic(self, msg: can.Message, period: float, autostart: bool = True) -> FakeTask:
        task = FakeTask()
        task.data.append(bytes(msg.data))
        task.started = autostart
        self.tasks.append(task)
        return task


def _limits_payloads() -> tuple[bytes, bytes, bytes]:
    return tuple(
        GW.encode_output(LimitsCommand(*([pct] * 8), Mode.LIMITING))[0].data
        for pct in (40.0, 20.0, 10.0)
    )


def test_without_echoes_the_counter_advances_at_most_once_per_transmit_period():
    base, other, _ = _limits_payloads()
    bus = FakeBus()
    cyc = CyclicFrame(bus, TxE2E(GW, "GatewayLimits"), base, 7, now_s=100.0)  # 100.00, 100.01, ...
    task = bus.tasks[0]
    cyc.update(base, 100.004)  # before the next send: same slot, same frame
    assert [counter_of(d) for d in task.data] == [7]
    cyc.update(other, 100.006)  # new data, same slot: same counter, new CRC
    cyc.update(other, 100.012)  # next slot: +1
    cyc.update(other, 100.042)  # three slots later (a stalled loop): still +1
    assert [counter_of(d) for d in task.data] == [7, 7, 8, 9]
    assert all(GW.check_e2e("GatewayLimits", d) for d in task.data)


def test_with_echoes_the_counter_advances_once_the_current_frame_was_on_the_bus():
    base, other, third = _limits_payloads()
    bus = FakeBus()
    cyc = CyclicFrame(bus, TxE2E(GW, "GatewayLimits"), base, 7, now_s=100.0)
    task = bus.tasks[0]
    cyc.observe(100.0001, cyc.data)  # the kernel looped counter 7 back: it is on the bus
    cyc.update(other, 100.002)  # so a new decision gets 8, in the same period
    cyc.update(third, 100.005)  # 8 not seen yet: new data keeps 8
    cyc.update(third, 100.0125)  # a period later but no echo yet (the BCM runs slow): 8
    assert [counter_of(d) for d in task.data] == [7, 8, 8]
    cyc.observe(100.0106, b"old payload")  # not the current frame: nothing seen
    cyc.update(other, 100.0130)
    assert counter_of(task.data[-1]) == 8
    cyc.observe(100.0131, cyc.data)
    cyc.update(other, 100.0140)
    assert counter_of(task.data[-1]) == 9
    cyc.update(third, 100.0450)  # no echo of 9 for over 3 periods (a late send): 9 waits
    assert counter_of(task.data[-1]) == 9  # predicting here would skip 9 if it was late
    cyc.update(other, 101.5)  # no echo for over a second: no echoes here, predicted: +1
    assert counter_of(task.data[-1]) == 10


def test_status_pages_are_numbered_in_the_order_they_will_be_sent():
    e2e = TxE2E(GW, "GatewayStatus")
    report = StatusReport(0.5, 0.4, 0.4, 1.2e4, 2, 0.3, -0.2, 560.0, frozenset())
    bases = [GW.status_page(report, i) for i in range(3)]
    bus = FakeBus()
    encoded = []

    def encode(page: int) -> bytes:
        encoded.append(page)
        return bases[page]

    pages = CyclicPages(bus, e2e, 3, bases[0], 10.0)  # page 0 at once, sends 10.00, 10.05
    assert len(bus.tasks) == 1 and bus.tasks[0].started
    pages.update(encode, 10.010, lead_s=0.012)  # page 1's stagger (10.0167) not yet
    assert len(bus.tasks) == 1 and encoded == []
    pages.update(encode, 10.020, lead_s=0.012)  # page 1 starts: 10.020, 10.070, ...
    pages.update(encode, 10.030, lead_s=0.012)
    pages.update(encode, 10.040, lead_s=0.012)  # page 2 starts (10.040); page 0 sends 10.05
    assert encoded == [1, 2, 0]
    assert [counter_of(t.data[0]) for t in bus.tasks] == [0, 1, 2]  # first frames in turn
    assert [counter_of(t.data[-1]) for t in bus.tasks] == [3, 1, 2]  # page 0's next is #3
    pages.update(encode, 10.045, lead_s=0.012)  # page 0 has its payload for #3: not again
    pages.update(encode, 10.060, lead_s=0.012)  # page 1's next (10.070) is #4
    pages.update(encode, 10.080, lead_s=0.012)  # page 2's next (10.090) is #5
    pages.update(encode, 10.090, lead_s=0.012)  # page 0's next (10.100) is #6
    assert encoded == [1, 2, 0, 1, 2, 0]
    assert [counter_of(t.data[-1]) for t in bus.tasks] == [6, 4, 5]
    assert all(GW.check_e2e("GatewayStatus", d) for t in bus.tasks for d in t.data)


def test_status_pages_get_a_payload_every_send_when_the_loop_runs_late():
    """Decisions scheduled 2.5 ms before each GatewayLimits send (10.00 + 0.01 m) but each
    run 4 ms late, as in a slow VM (its sleep and drain): page 0, started just after the
    limits (its sends 0.4 ms after theirs), sends after the next decision's send and before
    that decision runs. Each decision used to leave it to the next, which found it past:
    page 0 went out frozen for good. Now every page has a new payload at every send."""
    e2e = TxE2E(GW, "GatewayStatus")
    report = StatusReport(0.5, 0.4, 0.4, 1.2e4, 2, 0.3, -0.2, 560.0, frozenset())
    bases = [GW.status_page(report, i) for i in range(3)]
    bus = FakeBus()
    pages = CyclicPages(bus, e2e, 3, bases[0], 10.0004)
    margin, late = 0.0025, 0.004
    updates: list[list[float]] = [[], [], []]

    def encode(page: int) -> bytes:
        updates[page].append(now)
        return bases[page]

    for m in range(100):  # one second
        scheduled = 10.0 + 0.01 * m - margin
        now = scheduled + late
        pages.update(encode, now, lead_s=scheduled + 0.01 + margin - now)
    for j, page in enumerate(pages.pages):
        sends = [page.anchor[0] + n * page.period_s for n in range(1, 20)]
        for before, send in itertools.pairwise(sends):
            assert any(before < t < send for t in updates[j]), (j, send)
    assert all(GW.check_e2e("GatewayStatus", d) for t in bus.tasks for d in t.data)


def test_frame_times_come_from_the_bus_clock_when_it_is_ours(channel):
    """A bus stamp on the wall clock goes onto ours by the drain's offset (given here, so
    that nothing depends on the machine's clocks or uptime)."""
    core = ScriptedCore()
    bus = can.Bus(interface="virtual", channel=channel)
    service = GatewayService(bus, core, GW)
    now, wall = 5000.0, 1_700_000_000.0  # our clock and the wall clock at this drain
    to_ours = now - wall
    service._t_core = now - 1.0
    late = can.Message(
        arbitration_id=0x110, data=b"\0" * 4, is_extended_id=False, timestamp=wall - 0.020
    )
    service._on_message(late, now, to_ours)
    assert core.times[-1] == pytest.approx(now - 0.020, abs=1e-6)
    device = can.Message(arbitration_id=0x110, data=b"\0" * 4, timestamp=12.5)  # device clock
    service._on_message(device, now + 0.001, to_ours)
    assert core.times[-1] == pytest.approx(now + 0.001, abs=1e-9)
    assert service.stats.clock_fallbacks == 1
    early = can.Message(arbitration_id=0x110, data=b"\0" * 4, timestamp=wall - 0.5)
    service._on_message(early, now + 0.002, to_ours)  # never before what the core saw
    assert core.times[-1] == pytest.approx(now + 0.001, abs=1e-9)
    bus.shutdown()


def test_the_kernels_echo_of_our_own_frames_is_not_a_spoof(channel, model):
    bus = can.Bus(interface="virtual", channel=channel)
    core = GatewayCore(model, GW.tables)
    service = GatewayService(bus, core, GW, linger_s=0.0)
    service.start()
    try:
        own = service._limits.data
        echo = can.Message(
            arbitration_id=LIMITS_ID,
            data=own,
            is_rx=False,
            is_extended_id=False,
            timestamp=time.time(),
        )
        assert service._on_message(echo, time.monotonic()) is False
        assert service.stats.echoes == 1 and service.stats.frames == 0
        foreign = bytes([own[0] ^ 0xFF, *own[1:]])  # local, but not a payload of ours
        local = can.Message(
            arbitration_id=LIMITS_ID, data=foreign, is_rx=False, is_extended_id=False
        )
        service._on_message(local, time.monotonic())
        remote = can.Message(arbitration_id=LIMITS_ID, data=own, is_extended_id=False)  # bus
        service._on_message(remote, time.monotonic())
        assert service.stats.frames == 2
        assert core.validator.spoofed
    finally:
        service.close()
        bus.shutdown()


def test_logfmt_lines_are_one_line_and_quoted():
    assert logfmt({"event": "mode", "detail": "NORMAL->LIMITING", "t_s": 1.5}) == (
        "event=mode detail=NORMAL->LIMITING t_s=1.5"
    )
    assert logfmt({"detail": 'a "b"\nc'}) == 'detail="a \\"b\\"\\nc"'
    import logging

    record = logging.LogRecord("x", logging.WARNING, __file__, 1, "free text", None, None)
    line = LogfmtFormatter().format(record)
    assert "level=warning" in line and 'msg="free text"' in line and "\n" not in line


# --- the command ----------------------------------------------------------------------------


@pytest.fixture
def run_command():
    return cli.main


def test_run_unknown_interface_is_one_line_and_exit_2(run_command, capsys):
    assert run_command(["run", "--interface", "nosuch", "--channel", "x", "--duration", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("error: --interface: unknown CAN interface 'nosuch'")


def test_run_unopenable_channel_is_one_line_and_exit_2(run_command, capsys):
    code = run_command(["run", "--interface", "socketcan", "--channel", "nosuchcan9"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "socketcan channel 'nosuchcan9': cannot open" in err


def test_run_bad_config_is_exit_2(run_command, capsys, tmp_path):
    bad = tmp_path / "crane.toml"
    bad.write_text("k1 = 'x'\n")
    code = run_command(["run", "--interface", "virtual", "--channel", "x", "--config", str(bad)])
    assert code == 2 and capsys.readouterr().err.startswith("error: ")


def test_run_for_a_duration_on_a_virtual_bus_records_and_exits_0(run_command, channel, tmp_path):
    listener = Listener(channel)
    args = ["run", "--interface", "virtual", "--channel", channel, "--duration", "0.3"]
    assert run_command([*args, "--record", str(tmp_path)]) == 0
    listener.close()
    assert listener.of(LIMITS_ID) and listener.of(STOP_ID)  # the shutdown stop
    events = "".join(p.read_text() for p in tmp_path.glob("*.events.jsonl"))
    assert '"kind":"shutdown"' in events


# --- sd_notify ------------------------------------------------------------------------------


@pytest.fixture
def notify_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    path = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(1.0)
    yield path, sock
    sock.close()


def _datagrams(sock: socket.socket) -> list[str]:
    out = []
    sock.settimeout(0.05)
    try:
        while True:
            out.append(sock.recv(4096).decode())
    except TimeoutError:
        return out


def test_sd_notify_sends_datagrams_and_pings_at_half_the_watchdog(notify_socket):
    path, sock = notify_socket
    notifier = SdNotifier.from_environment({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"})
    assert notifier.enabled and notifier.watchdog_interval_s == 1.0
    assert notifier.ready("deciding")
    assert sock.recv(4096) == b"READY=1\nSTATUS=deciding"
    assert notifier.keepalive(10.0) and not notifier.keepalive(10.9) and notifier.keepalive(11.0)
    assert notifier.stopping()
    assert _datagrams(sock) == ["WATCHDOG=1", "WATCHDOG=1", "STOPPING=1"]
    notifier.close()


def test_sd_notify_abstract_namespace():
    name = f"@crane-gateway-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name[1:].encode())
    sock.settimeout(1.0)
    notifier = SdNotifier.from_environment({"NOTIFY_SOCKET": name})
    assert notifier.status("mode NORMAL\nfaults: none")
    assert sock.recv(4096) == b"STATUS=mode NORMAL faults: none"
    sock.close()


def test_sd_notify_is_a_no_op_without_systemd(tmp_path):
    notifier = SdNotifier.from_environment({})
    assert not notifier.enabled and not notifier.ready() and not notifier.keepalive(0.0)
    gone = SdNotifier.from_environment({"NOTIFY_SOCKET": str(tmp_path / "nobody")})
    assert gone.enabled and not gone.ready()  # nobody listening: no exception
    other = SdNotifier.from_environment(
        {"WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "1"}, pid=os.getpid() + 1
    )
    assert other.watchdog_interval_s is None


def test_the_service_notifies_ready_watchdog_and_stopping(notify_socket, rig):
    path, sock = notify_socket
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"}
    running, _, _ = rig(ScriptedCore(), sensors=False, notifier=SdNotifier.from_environment(env))
    time.sleep(0.3)
    running.stop()
    got = _datagrams(sock)
    assert got[0].startswith("READY=1")
    assert 2 <= got.count("WATCHDOG=1") <= 8  # every 50 ms (WATCHDOG_USEC / 2) for 0.3 s
    assert any(d.startswith("STOPPING=1") for d in got)


# --- real SocketCAN (tools/vcan-vm .venv/bin/python -m pytest -m socketcan) ---------------


def _vcan0() -> bool:
    try:
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sock:
            sock.bind(("vcan0",))
    except (OSError, AttributeError):
        return False
    return True


@pytest.mark.socketcan
@pytest.mark.skipif(not _vcan0(), reason="needs AF_CAN and vcan0 (tools/vcan-vm)")
def test_on_socketcan_the_broadcast_managers_frames_are_ours_and_counters_advance():
    """The kernel's broadcast manager: its frames come back to our raw socket (is_rx False)
    and must be recognised, not taken for a spoof; counters are predicted per period, so a
    receiver never sees one skip. A cheap stand-in core (NORMAL, a stop from its 30th
    decision, released at its 60th), so that this runs in the emulated VM too; what was
    sent is asserted, the periods and how often the counter advanced are measured."""
    listener = Listener("vcan0", "socketcan")
    core = ScriptedCore(stop_at=30, release_at=60)
    running = RunningService("vcan0", core, interface="socketcan")
    end = time.monotonic() + 120.0  # gives up only on a hang
    while core.n < 90 and time.monotonic() < end:
        time.sleep(0.05)
    stats = running.service.stats
    assert running.stop() == 0
    assert core.n >= 90, f"{core.n} decisions"
    time.sleep(0.1)
    n = len(listener.frames)
    time.sleep(0.1)
    listener.close()
    assert len(listener.frames) == n  # TX_DELETE: the kernel sends nothing any more
    assert running.bus._periodic_tasks == []
    limits = listener.of(LIMITS_ID)
    assert stats.echoes > 0  # the BCM's frames came back, recognised ...
    assert stats.frames == 0 and core.ids == []  # ... and none was taken for a spoof
    assert limits and all(GW.check_e2e("GatewayLimits", m.data) for m in limits)
    moves = steps([counter_of(m.data) for m in limits])
    assert [m for m in moves if m not in (0, 1)] == []  # a receiver scores a jump a glitch
    assert moves.count(1) > 0
    # in order: NORMAL, the stop, LIMITING after its release, the shutdown's STOP
    modes = [GW.decode(LIMITS_ID, m.data).reading.mode for m in limits]
    assert [m for m, _ in itertools.groupby(modes)] == [
        Mode.NORMAL,
        Mode.STOP,
        Mode.LIMITING,
        Mode.STOP,
    ]
    stops = [GW.decode_signals("GatewayStop", m.data)["StopReason"] for m in listener.of(STOP_ID)]
    assert stops and all(GW.check_e2e("GatewayStop", m.data) for m in listener.of(STOP_ID))
    assert [r for r, _ in itertools.groupby(stops)] == [StopReason.WB_LIMIT, StopReason.SHUTDOWN]
    status = listener.of(STATUS_ID)
    assert status and all(GW.check_e2e("GatewayStatus", m.data) for m in status)
    pages = {int(GW.decode_signals("GatewayStatus", m.data)["StatusPage"]) for m in status}
    assert pages == {0, 1, 2}
    period = [(b.timestamp - a.timestamp) * 1e3 for a, b in itertools.pairwise(limits)]
    print(
        f"\nMEASURED BCM: {len(limits)} GatewayLimits for {core.n} decisions, counter +1 in "
        f"{moves.count(1)} of {len(moves)} steps ({stats.late} decisions late); period "
        f"median {statistics.median(period):.2f} ms, max {max(period):.2f}; "
        f"{len(status)} GatewayStatus, {stats.echoes} echoes recognised"
    )


def test_own_echoes_are_recognised_long_after_they_were_sent():
    """A loop that fell seconds behind must not take the kernel's echo of its own frames
    for a spoofer (SPOOFED_TX latches until a restart)."""
    from gateway.shell.cyclic import ECHO_MEMORY, RecentPayloads

    recent = RecentPayloads(ECHO_MEMORY)
    payloads = [k.to_bytes(8, "little") for k in range(ECHO_MEMORY + 10)]
    for data in payloads:
        recent.append(data)
    assert payloads[10] in recent and payloads[-1] in recent  # ~40 s of GatewayLimits
    assert payloads[9] not in recent  # first in, first out
    recent.append(payloads[10])  # sent again: fresh again
    recent.append(b"new")
    assert payloads[10] in recent and payloads[11] not in recent
