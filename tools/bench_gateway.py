"""Benchmark of the gateway service: ``bench_gateway() -> dict`` (``tools/bench.py gateway``).

What is measured, and how (every figure of a run; ratios against a baseline of the same
round where the machine's speed matters):

- ``cpu_vs_bare_2000fps``, ``cpu_vs_bare_9000fps``: the gateway process's CPU share
  (CPU time over wall time after a 1.5 s warm-up) over the share of a process that only
  receives the same frames through python-can with the same filters (``run_bare_receive``:
  what the machine's wake-ups and python-can's ``recv`` cost before the gateway does
  anything), the two run back to back in each of ``rounds`` rounds; min / median / max
  of the paired ratios. The absolute shares are kept as ``cpu_share_*``. The bare loop
  wakes per frame, the gateway once per tick: that ratio is also one of the machine's
  wake-up cost to its Python speed. ``cpu_vs_bare_tick_2000fps`` is the gateway's share
  over a bare loop woken as the gateway is (``tick_s``: once per GatewayLimits period,
  then ``recv(0)`` until empty), in the same rounds: what the gateway does beyond
  receiving its frames.
- ``e2e_ms`` (9,000 frames/s offered for 30 s: the sensors at their DBC rates on a clock
  0.12 % slow, so that their phase against the gateway's sends sweeps through every
  value, plus filler under IDs we do not receive): for every delivered sensor frame, its
  send time -> the first GatewayLimits frame on the bus whose payload comes from a
  decision that included it (p50, mean, p99, max). The generator plays the kernel, so it
  knows both times; the gateway side logs, per decision, how many frames the core had
  and the payload it published.
- ``stop_ms``: the generator now and then sends a TelescopeEncoder frame with Status
  FAULT (one frame; the next is valid again); from its send to the first GatewayStop on
  the bus, within ``STOP_ANSWER_S`` and before the next such frame. ``stops_missed``:
  injected faults with no such GatewayStop: not a latency (the next fault's stop would
  be, about ``STOP_EVERY_S`` later, or the shutdown's at the end), counted apart; 0 is
  the target.
- ``counter_repeats_per_1000_ticks``: GatewayLimits frames that repeat their counter
  (a decision that missed its send) per 1,000 sends, after the warm-up; ``lost``:
  frames dropped at a full socket, or delivered and never read.
- ``p50_ms``, ``p99_ms``, ``max_ms``: the loop's own latency, from a decision's due time
  (``decision_margin_s`` before its send) to its GatewayLimits payload handed over:
  what the margin has to cover.
- ``core_steps_per_s``: the decision core alone (no bus, no clock): one step = the frames
  of one 10 ms cycle (4 encoders, 4 load cells, every other cycle OperatorRequest and
  ValveStatus), each ``receive``d, then one ``decide``. ``shell_fps``: frames per
  second through the whole shell on python-can's ``virtual`` bus, 30,000 sensor frames
  queued up and drained by ``GatewayService.poll``.
- ``*_userspace``: the CPU share with SocketCAN's kernel work done in the gateway's
  process instead (below).
- ``--margins 1.5,2,2.5,3``: late decisions against e2e latency per decision margin, in
  interleaved rounds (how the default ``decision_margin_s`` was chosen).

The generator is a separate *process* (this file with ``--generate``), so its CPU is not
the gateway's and its Python does not compete for the gateway's GIL. The virtual bus is
in-process only, so for these runs the "bus" is an AF_UNIX SOCK_SEQPACKET socket pair
behind a small ``BusABC``: one datagram per frame, one ``recv`` syscall per frame as with
SocketCAN, the frame's timestamp the generator's ``time.time()`` at send (so the
service's bus-time conversion applies as on SocketCAN). The generator sends without
blocking and counts a frame it cannot queue (the gateway's socket full, about as deep as
SocketCAN's default receive buffer) as lost. Everything in the gateway's process is the
real thing: real core and service, the data recorder writing to a temporary directory,
the process settings of ``crane-gateway run`` (thread switch interval, ``gc.freeze()``).

What SocketCAN does in the kernel, the generator does (``KernelPipeBus``, over a second
socket pair): the receive filters (a filler frame never reaches the gateway's socket)
and the broadcast manager (``send_periodic`` without a Python thread: the generator
sends each cyclic frame every period, takes ``modify_data`` without restarting the
timer, and loops each frame back to the gateway with ``is_rx`` False, as the kernel does
for the other sockets on the interface). So the service runs its SocketCAN path: native
cyclic tasks whose counters advance on their echoes. The ``*_userspace`` runs put both
into the gateway's process instead (``PipeBus``): filters applied before a Message is
made, python-can's thread-based cyclic tasks, no echoes.
"""

from __future__ import annotations

import bisect
import contextlib
import gc
import itertools
import json
import logging
import math
import os
import random
import select
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Sequence
from typing import Any

import can

import gateway
from firmware_model.pipebus import FRAME, KernelPipeBus, PipeBus, PipeKernel
from gateway.cli.run import realtime_hygiene
from gateway.core.decide import GatewayCore
from gateway.crane.joints import JOINTS, from_si
from gateway.crane.params import load_params
from gateway.crane.stability import CraneModel
from gateway.network.codec import Codec
from gateway.network.e2e import COUNTER_MODULO, counter_delta, next_counter
from gateway.network.messages import (
    INNER_ENCODER,
    LIMITS,
    OPERATOR,
    OUTER_ENCODER,
    OUTRIGGERS,
    SENSORS,
    SLEW_ENCODER,
    STOP,
    TELESCOPE_ENCODER,
    VALVES,
)
from gateway.shell.cyclic import TxE2E
from gateway.shell.recorder import Recorder
from gateway.shell.service import _LIMIT_FIELDS as LIMIT_FIELDS
from gateway.shell.service import GatewayService, receive_filters
from gateway.study.paper import start_pose

PAYLOAD_KG = 560.0
FILLER_IDS = tuple(range(0x400, 0x500))
WARMUP_S = 1.5
#: The sensors' clock against the gateway's: 0.12 % slow (module docstring).
SENSOR_CLOCK = 1.0012
#: The encoder whose Status FAULT frame makes the stops of ``stop_ms``, and how often.
STOP_MESSAGE = TELESCOPE_ENCODER
STOP_EVERY_S = 3.2
#: A GatewayStop later than this after a stopping frame is not its answer (``stops_missed``):
#: a hundred times the target, and shorter than the latch and the stop hold.
STOP_ANSWER_S = 1.0
SENSOR_MESSAGES = frozenset(SENSORS)
#: The generator sends what is due within this in one burst (a full bus is back to back).
BURST_S = 0.001


# --- frames of the crane's nodes ------------------------------------------------------------


def node_payloads(codec: Codec, status: int = 1) -> dict[str, tuple[float, list[bytes]]]:
    """Message -> (period s, its payload for each of the 16 counter values); the sensors
    report ``status`` (1 OK, 3 FAULT)."""
    model = CraneModel(load_params())
    q = start_pose()  # the paper's (Table 1)
    pose = [from_si(j, v) for j, v in zip(JOINTS, q, strict=True)]
    st = model.evaluate(q, PAYLOAD_KG)
    signals: dict[str, dict[str, float]] = {
        SLEW_ENCODER: {"SlewAngle": pose[0], "Status": status},
        INNER_ENCODER: {"InnerBoomAngle": pose[1], "Status": status},
        OUTER_ENCODER: {"OuterBoomAngle": pose[2], "Status": status},
        TELESCOPE_ENCODER: {"TelescopeExtension": pose[3], "Status": status},
        OPERATOR: dict.fromkeys(
            ("SlewRequest", "InnerBoomRequest", "OuterBoomRequest", "TelescopeRequest"), 0
        ),
        VALVES: {
            **dict.fromkeys(
                ("SlewApplied", "InnerBoomApplied", "OuterBoomApplied", "TelescopeApplied"), 0
            ),
            "Watchdog": 1,
        },
        "WindSpeed": {"WindSpeed": 3.0},
    }
    for i, reaction in enumerate(st.reactions_n):
        signals[OUTRIGGERS[i]] = {
            "Reaction": reaction / 1e3,
            "Extension": 1.1,
            "Status": status,
        }
    out = {}
    for name, values in signals.items():
        period = codec.tables.rx_check(name).period_s
        out[name] = (period, [codec.encode(name, values, counter=c) for c in range(COUNTER_MODULO)])
    return out


# --- the generator process -------------------------------------------------------------------


def _schedule(fps: float, seconds: float, seed: int = 1) -> list[tuple[float, int, str]]:
    """(t s, frame id, message or "") for ``seconds``: sensors at their DBC rates on a clock
    ``SENSOR_CLOCK`` slow (separate oscillators: over a run the sensors' phase against the
    gateway's 10 ms sends sweeps through every value), filler up to ``fps`` total."""
    codec = Codec()
    rng = random.Random(seed)
    events: list[tuple[float, int, str]] = []
    sensor_rate = 0.0
    for check in codec.tables.rx:
        if check.message == STOP or not check.cyclic:
            continue
        period = check.period_s * SENSOR_CLOCK
        sensor_rate += 1.0 / period
        phase = rng.uniform(0.0, period)
        n = int((seconds - phase) / period) + 1
        events += [(phase + k * period, check.frame_id, check.message) for k in range(n)]
    filler = max(0.0, fps - sensor_rate)
    if filler:
        n = int(filler * seconds)
        events += [((k + rng.random()) / filler, rng.choice(FILLER_IDS), "") for k in range(n)]
    events.sort()
    return events


def _stop_times(seconds: float, seed: int = 2) -> list[float]:
    """When the generator makes a stop (``STOP_MESSAGE`` with Status FAULT): after the
    warm-up, then once the last one has been released (the fault latch clears after 2 s
    of valid frames, the stop 0.5 s after that), at a random phase each."""
    rng = random.Random(seed)
    times, t = [], WARMUP_S + 0.5
    while t < seconds - 0.5:
        times.append(t)
        t += STOP_EVERY_S + rng.uniform(0.0, 0.05)
    return times


def generate(
    fd: int, fps: float, seconds: float, stops: bool, control_fd: int | None = None
) -> None:
    """The child: wait for "go" on stdin, send the schedule, report on stdout. ``stops``:
    make stops now and then (``_stop_times``). With ``control_fd``, the kernel side of a
    KernelPipeBus too."""
    me = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
    others = set(range(os.cpu_count() or 1)) - me
    if others:  # bench.py pins the gateway to one CPU: stay off it if there is another
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, others)
    sock = socket.socket(fileno=fd)
    codec = Codec()
    payloads = node_payloads(codec)
    faulty = node_payloads(codec, status=3)[STOP_MESSAGE][1]
    plan = _schedule(fps, seconds)
    stop_at = _stop_times(seconds) if stops else []
    counters = dict.fromkeys(payloads, 0)
    filler = bytes(8)
    limits_id, stop_id = codec.frame_id(LIMITS), codec.frame_id(STOP)
    delivered = frozenset(check.frame_id for check in codec.tables.rx)
    received: dict[int, int] = {}
    limits_on_bus: list[tuple[float, bytes]] = []  # (monotonic s, payload)
    stops_on_bus: list[float] = []
    sent_at: list[float] = []  # per frame the gateway's core gets, in order: send time
    sent_sensor: list[bool] = []  # ... and whether it is a sensor's
    injected_at: list[float] = []
    done = threading.Event()

    def on_bus(ident: int, data: bytes) -> None:  # a frame of the gateway's on the bus
        received[ident] = received.get(ident, 0) + 1
        if ident == limits_id:
            limits_on_bus.append((time.monotonic(), data))
        elif ident == stop_id:
            stops_on_bus.append(time.monotonic())

    kernel = (
        None if control_fd is None else PipeKernel(socket.socket(fileno=control_fd), sock, on_bus)
    )

    def reader() -> None:  # drains what the gateway sends
        while not done.is_set():
            if not select.select([sock], [], [], 0.05)[0]:
                continue
            try:
                raw = sock.recv(64)
            except OSError:
                return
            if not raw:
                return
            _, ident, flags, data = FRAME.unpack(raw)
            on_bus(ident, data[: flags & 0x0F])

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    sys.stdin.readline()  # "go"
    sent = lost = filtered = 0
    t0 = time.monotonic()
    pack = FRAME.pack
    for t, ident, name in plan:
        wait = t0 + t - time.monotonic()
        if wait > BURST_S:  # no busy wait: what is due within BURST_S goes out at once
            time.sleep(wait - BURST_S / 2)
        if name:
            c = counters[name]
            counters[name] = next_counter(c)
            data = payloads[name][1][c]
            if name == STOP_MESSAGE and stop_at and t >= stop_at[0]:
                stop_at.pop(0)  # this frame says the sensor failed: the gateway stops
                data = faulty[c]
                injected_at.append(time.monotonic())
        else:
            data = filler
        if kernel is not None and not kernel.delivers(ident):
            sent += 1  # on the bus; the gateway's socket does not take it
            filtered += 1
            continue
        try:
            stamp = time.monotonic()
            sock.send(
                pack(time.time(), ident, len(data), data.ljust(8, b"\0")), socket.MSG_DONTWAIT
            )
            sent += 1
            # what the gateway's core gets, in order: all the kernel let through (its
            # filters come into force with the gateway's start); without a kernel, the
            # gateway's own filters take what it receives
            if kernel is not None or ident in delivered:
                sent_at.append(stamp)
                sent_sensor.append(name in SENSOR_MESSAGES)
        except BlockingIOError:
            lost += 1
        except OSError:  # the gateway's end is closed: the run is over
            break
    elapsed = time.monotonic() - t0
    if kernel is not None:  # the kernel's tasks run until the gateway's bus shuts down
        kernel.gateway_gone.wait(30.0)
        kernel.close()
    else:
        time.sleep(0.2)
    done.set()
    thread.join(1.0)
    limits_times = [t for t, _ in limits_on_bus]
    gaps = sorted(b - a for a, b in itertools.pairwise(limits_times))
    counter_of = TxE2E(codec, LIMITS).counter_of
    counters = [counter_of(data) for _, data in limits_on_bus]
    steps = [counter_delta(b, a) for a, b in itertools.pairwise(counters)]
    report = {
        "sent": sent,
        "lost": lost,
        "elapsed_s": elapsed,
        "offered_fps": (sent + lost) / elapsed,
        "filtered_by_kernel": filtered,
        "looped_back": 0 if kernel is None else kernel.looped_back,
        "loop_lost": 0 if kernel is None else kernel.loop_lost,
        "kernel_late_p99_ms": 1e3 * _percentile(kernel.late_s, 0.99) if kernel else math.nan,
        "kernel_late_max_ms": 1e3 * max(kernel.late_s, default=math.nan) if kernel else math.nan,
        "limits_frames": len(limits_times),
        "limits_gap_p99_ms": 1e3 * gaps[int(0.99 * (len(gaps) - 1))] if gaps else math.nan,
        "limits_gap_max_ms": 1e3 * gaps[-1] if gaps else math.nan,
        "limits_counter_repeats": steps.count(0),
        "limits_counter_jumps": sum(s not in (0, 1) for s in steps),
        "received_by_id": {f"0x{k:03X}": v for k, v in sorted(received.items())},
        # for the latencies, joined with the gateway's decisions by the parent
        "sent_at": sent_at,
        "sent_sensor": sent_sensor,
        "limits_on_bus": [(t, data.hex()) for t, data in limits_on_bus],
        "injected_at": injected_at,
        "stops_on_bus": stops_on_bus,
    }
    print(json.dumps(report), flush=True)


def e2e_latencies(
    sent_at: Sequence[float],
    sent_sensor: Sequence[bool],
    decisions: Sequence[tuple[float, int, bytes]],
    limits_on_bus: Sequence[tuple[float, bytes]],
    since_s: float,
) -> list[float]:
    """Per sensor frame sent after ``since_s``: its send time -> the first GatewayLimits
    frame on the bus whose payload comes from a decision that included it (s).

    ``decisions``: (time, frames the core had received, payload published) in order; a
    frame on the bus reflects the latest decision with its payload published before it
    (the counter makes payloads unique over 16 frames), and every decision before that.
    """
    by_payload: dict[bytes, list[int]] = {}
    for i, (_, _, payload) in enumerate(decisions):
        by_payload.setdefault(payload, []).append(i)
    times = [t for t, _, _ in decisions]
    first_out = [math.inf] * (len(decisions) + 1)  # per decision: the first frame showing it
    for t_bus, payload in limits_on_bus:
        candidates = by_payload.get(payload)
        if not candidates:
            continue
        j = bisect.bisect_right([times[i] for i in candidates], t_bus) - 1
        if j >= 0:
            d = candidates[j]
            first_out[d] = min(first_out[d], t_bus)
    for d in range(len(decisions) - 1, -1, -1):  # a later decision's frame shows it too
        first_out[d] = min(first_out[d], first_out[d + 1])
    counts = [n for _, n, _ in decisions]
    out = []
    for k, (t_send, sensor) in enumerate(zip(sent_at, sent_sensor, strict=True)):
        if not sensor or t_send < since_s:
            continue
        d = bisect.bisect_left(counts, k + 1)  # the first decision with frame k in it
        if d < len(decisions) and math.isfinite(first_out[d]):
            out.append(first_out[d] - t_send)
    return out


def stop_latencies(
    injected_at: Sequence[float], stops_on_bus: Sequence[float], within_s: float = STOP_ANSWER_S
) -> tuple[list[float], int]:
    """Per injected fault: its frame's send time -> the first GatewayStop on the bus after
    it, within ``within_s`` and before the next injected fault; and how many had none
    (missed: the stop after the next fault is that fault's, the shutdown's at the end is
    the shutdown's, neither a late answer to this one)."""
    out, missed = [], 0
    for k, t in enumerate(injected_at):
        until = t + within_s
        if k + 1 < len(injected_at):
            until = min(until, injected_at[k + 1])
        j = bisect.bisect_right(stops_on_bus, t)
        if j < len(stops_on_bus) and stops_on_bus[j] < until:
            out.append(stops_on_bus[j] - t)
        else:
            missed += 1
    return out, missed


# --- the gateway side ---------------------------------------------------------------------------


def _spread_ms(values: list[float]) -> dict[str, float]:
    """p50, mean, p99 and max of latencies in s, as ms, and how many."""
    if not values:
        return {"n": 0}
    return {
        "p50": 1e3 * _percentile(values, 0.50),
        "mean": 1e3 * sum(values) / len(values),
        "p99": 1e3 * _percentile(values, 0.99),
        "max": 1e3 * max(values),
        "n": len(values),
    }


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


class _EventCounter(logging.Handler):
    """Counts the service's structured log lines by event (instead of printing them)."""

    def __init__(self) -> None:
        super().__init__()
        self.counts: dict[str, int] = {}

    def emit(self, record: logging.LogRecord) -> None:
        kv = getattr(record, "kv", None) or {}
        key = str(kv.get("event", "other"))
        if key in ("fault", "fault_cleared"):
            key = f"{key}:{kv.get('detail', '')}"
        self.counts[key] = self.counts.get(key, 0) + 1


def _start_generator(
    fps: float, seconds: float, kernel: bool, stops: bool = False
) -> tuple[PipeBus, subprocess.Popen]:
    """The generator child on the other end of our bus (it waits for "go" on stdin):
    a KernelPipeBus (SocketCAN's model) or, ``kernel`` False, a PipeBus (filters and
    cyclic tasks in our process, python-can's threads); ``stops``: it makes stops."""
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    fds = [theirs]
    if kernel:
        control, control_theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        fds.append(control_theirs)
    child = subprocess.Popen(
        [sys.executable, __file__, "--generate", str(fps), str(seconds), str(int(stops))]
        + [str(f.fileno()) for f in fds],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        pass_fds=tuple(f.fileno() for f in fds),
        text=True,
    )
    for f in fds:
        f.close()
    bus = KernelPipeBus(ours, control) if kernel else PipeBus(ours)
    return bus, child


def run_bare_receive(
    fps: float, seconds: float, kernel: bool = True, tick_s: float | None = None
) -> float:
    """CPU share of a process that only receives the same frames through python-can (the
    service's filters, no decoding, no core, no tasks): the part of the gateway's share
    that the machine's wake-ups and python-can's ``recv`` cost by themselves. It wakes per
    frame (``recv`` with a timeout) or, ``tick_s`` given, as the gateway does: once per
    tick, then it drains what came with ``recv(0)``."""
    bus, child = _start_generator(fps, seconds, kernel)
    bus.set_filters(receive_filters(Codec()))
    try:
        time.sleep(1.0)
        assert child.stdin is not None
        child.stdin.write("go\n")
        child.stdin.flush()
        t_warm = time.monotonic() + WARMUP_S
        t_end = t_warm - WARMUP_S + seconds
        cpu0 = wall0 = None
        next_tick = time.monotonic()
        while (now := time.monotonic()) < t_end:
            if cpu0 is None and now >= t_warm:
                cpu0, wall0 = time.process_time(), now
            if tick_s is None:
                bus.recv(0.05)
                continue
            next_tick += tick_s
            time.sleep(max(0.0, next_tick - now))
            while bus.recv(0.0) is not None:
                pass
        share = (time.process_time() - (cpu0 or 0.0)) / (time.monotonic() - (wall0 or t_end))
    finally:
        bus.shutdown()
        child.communicate(timeout=30)
    return share


def run_offered(
    fps: float,
    seconds: float,
    record: bool = True,
    kernel: bool = True,
    margin_s: float | None = None,
    stops: bool = False,
) -> dict[str, Any]:
    """The service against the generator process at ``fps`` for ``seconds`` (``margin_s``:
    its decision margin, default the parameter file's; ``stops``: the generator makes
    stops, for ``stop_ms``)."""
    counter = _EventCounter()
    gateway_log = logging.getLogger("gateway")
    saved = gateway_log.handlers[:], gateway_log.propagate, gateway_log.level
    gateway_log.handlers[:], gateway_log.propagate = [counter], False
    gateway_log.setLevel(logging.INFO)
    bus, child = _start_generator(fps, seconds, kernel, stops)
    params = load_params()
    codec = Codec()
    core = GatewayCore(CraneModel(params), codec.tables, params.gateway)
    # per decision: (due, published, frames the core had, GatewayLimits payload)
    decisions: list[tuple[float, float, int, bytes]] = []
    due = [math.nan]
    tmp = tempfile.TemporaryDirectory(prefix="bench-gateway-")
    recorder = Recorder(tmp.name, channel="pipe0").start() if record else None

    def published(decision_s: float, frames: int, payload: bytes) -> None:
        decisions.append((due[0], time.monotonic(), frames, payload))

    service = GatewayService(
        bus,
        core,
        codec,
        recorder=recorder,
        decision_margin_s=margin_s if margin_s is not None else params.gateway.decision_margin_s,
        on_published=published,
    )
    previous = realtime_hygiene()  # as crane-gateway run: switch interval, gc.freeze()
    try:
        time.sleep(1.0)  # let the child build its schedule (it waits for "go" anyway)
        service.start()
        assert child.stdin is not None
        child.stdin.write("go\n")
        child.stdin.flush()
        t_start = time.monotonic()
        t_warm = t_start + WARMUP_S
        t_end = t_start + seconds
        cpu_warm = wall_warm = None
        frames_warm = 0
        while True:
            now = time.monotonic()
            if now >= t_end:
                break
            if cpu_warm is None and now >= t_warm:
                cpu_warm, wall_warm, frames_warm = time.process_time(), now, bus.frames_in
            due[0] = service.next_decision_s
            service.poll()
        cpu = time.process_time() - (cpu_warm or 0.0)
        wall = time.monotonic() - (wall_warm or t_start)
        frames_steady = bus.frames_in - frames_warm
        # what is still queued: until 50 ms without a generator's frame (our echoes go on);
        # the end state is the one at its last frame, before its silence times out
        heard, quiet_since = bus.frames_in - bus.frames_local, time.monotonic()
        last, events = service.last_decision, dict(counter.counts)
        while time.monotonic() - quiet_since < 0.05:
            service.poll(0.01)
            if bus.frames_in - bus.frames_local != heard:
                heard, quiet_since = bus.frames_in - bus.frames_local, time.monotonic()
                last, events = service.last_decision, dict(counter.counts)
        service.finish()
    finally:
        service.close()
        sys.setswitchinterval(previous)
        gc.unfreeze()
        if recorder is not None:
            recorder.close()
        bus.shutdown()
        out, _ = child.communicate(timeout=30)
        tmp.cleanup()
        gateway_log.handlers[:], gateway_log.propagate, _ = saved
        gateway_log.setLevel(saved[2])
    report = json.loads(out.strip().splitlines()[-1])
    lat = [done - d for d, done, _, _ in decisions if d >= t_warm]
    on_bus = [(t, bytes.fromhex(p)) for t, p in report.pop("limits_on_bus")]
    e2e = e2e_latencies(
        report.pop("sent_at"),
        report.pop("sent_sensor"),
        [(done, n, payload) for _, done, n, payload in decisions],
        on_bus,
        t_warm,
    )
    stops, stops_missed = stop_latencies(report.pop("injected_at"), report.pop("stops_on_bus"))
    # repeated counters while the loop ran on, after the warm-up (not its start or end)
    counter_of = TxE2E(codec, LIMITS).counter_of
    measured = [counter_of(data) for t, data in on_bus if t_warm <= t <= t_end]
    steps = [counter_delta(b, a) for a, b in itertools.pairwise(measured)]
    limits, repeats = max(1, len(steps)), steps.count(0)
    return {
        # the loop's own latency: due decision time -> GatewayLimits payload handed over
        "p50_ms": 1e3 * _percentile(lat, 0.50),
        "p99_ms": 1e3 * _percentile(lat, 0.99),
        "max_ms": 1e3 * max(lat) if lat else math.nan,
        "decisions_measured": len(lat),
        "e2e_ms": _spread_ms(e2e),
        "stop_ms": _spread_ms(stops),
        "stops_missed": stops_missed,
        "counter_repeats_per_1000_ticks": 1e3 * repeats / limits,
        # dropped at a full socket, or delivered and never read (our echoes aside)
        "lost": report["lost"]
        + report["loop_lost"]
        + max(
            0, report["sent"] - report["filtered_by_kernel"] - (bus.frames_in - bus.frames_local)
        ),
        "cpu_share": cpu / wall,
        "frames_in_fps": frames_steady / wall,
        "generator": report,
        "stats": {k: getattr(service.stats, k) for k in service.stats.__slots__},
        "events": events,
        "mode_at_end": last.mode.name,
        "limits_at_end_pct": [round(getattr(last.limits, f), 1) for f in LIMIT_FIELDS],
    }


def bench_core(seconds: float = 2.0) -> float:
    """Decision steps per second of the core alone (see the module docstring)."""
    params = load_params()
    codec = Codec()
    core = GatewayCore(CraneModel(params), codec.tables, params.gateway)
    payloads = node_payloads(codec)
    cycle = [n for n in payloads if n.startswith(("Outrigger", "Slew", "Inner", "Outer", "Tele"))]
    steps: list[list] = []
    for k in range(160):  # 16 counters x 10: every payload decoded once, reused
        names = cycle + ([OPERATOR, VALVES] if k % 2 == 0 else [])
        frames = []
        for name in names:
            c = (k if name in cycle else k // 2) % COUNTER_MODULO
            frames.append(codec.decode(codec.frame_id(name), payloads[name][1][c]))
        steps.append(frames)
    t, n = 0.0, 0
    for frames in steps * 10:  # warm up past the start-up grace (1 s of core time)
        for f in frames:
            core.receive(f, t)
        core.decide(t)
        t += 0.01
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for frames in steps:
            for f in frames:
                core.receive(f, t)
            core.decide(t)
            t += 0.01
            n += 1
    return n / (time.perf_counter() - start)


def bench_shell_virtual(n_frames: int = 30_000) -> float:
    """Frames per second through the shell on the virtual bus (see the module docstring)."""
    channel = f"bench-{uuid.uuid4().hex}"
    bus = can.Bus(interface="virtual", channel=channel)
    sender = can.Bus(interface="virtual", channel=channel)
    params = load_params()
    codec = Codec()
    core = GatewayCore(CraneModel(params), codec.tables, params.gateway)
    service = GatewayService(bus, core, codec, linger_s=0.0)
    payloads = node_payloads(codec)
    names = [n for n in payloads if n.startswith(("Outrigger", "Slew", "Inner", "Outer", "Tele"))]
    try:
        service.start()
        frames = 0
        k = 0
        while frames < n_frames:
            for name in names:
                data = payloads[name][1][k % COUNTER_MODULO]
                sender.send(
                    can.Message(
                        arbitration_id=codec.frame_id(name), data=data, is_extended_id=False
                    )
                )
                frames += 1
            k += 1
        start = time.perf_counter()
        while service.stats.frames < frames:
            service.poll(0.0)
        elapsed = time.perf_counter() - start
    finally:
        service.close()
        sender.shutdown()
        bus.shutdown()
    return frames / elapsed


def spread(values: Sequence[float]) -> dict[str, float]:
    """min / median / max of a measure over the rounds of one run."""
    ordered = sorted(values)
    return {"min": ordered[0], "median": ordered[len(ordered) // 2], "max": ordered[-1]}


def bench_gateway(latency_s: float = 30.0, cpu_s: float = 10.0, rounds: int = 3) -> dict[str, Any]:
    """Everything above; the keys of the summary first.

    The CPU figures are ratios against a bare python-can receive loop on the same traffic,
    measured in the same round right after the gateway's run: the machine's speed drifts,
    a ratio of neighbours much less. ``rounds`` rounds, min / median / max."""
    quiet = logging.getLogger("gateway")
    null = logging.NullHandler()
    saved = quiet.propagate
    quiet.addHandler(null)
    quiet.propagate = False  # the start-up faults of the throughput runs: not on stderr
    try:
        core_steps = bench_core()
        shell_fps = bench_shell_virtual()
    finally:
        quiet.removeHandler(null)
        quiet.propagate = saved
    full = run_offered(9000.0, latency_s, stops=True)
    shares: dict[float, list[float]] = {2000.0: [], 9000.0: []}
    bares: dict[float, list[float]] = {2000.0: [], 9000.0: []}
    bare_ticks: list[float] = []  # 2,000 frames/s, woken as the gateway is: once per tick
    tick_s = TxE2E(Codec(), LIMITS).period_s
    for _ in range(rounds):
        for fps in shares:
            shares[fps].append(run_offered(fps, cpu_s)["cpu_share"])
            bares[fps].append(run_bare_receive(fps, cpu_s))
        bare_ticks.append(run_bare_receive(2000.0, cpu_s, tick_s=tick_s))
    ratios = {fps: [g / b for g, b in zip(shares[fps], bares[fps], strict=True)] for fps in shares}
    tick_ratios = [g / b for g, b in zip(shares[2000.0], bare_ticks, strict=True)]
    light_user = run_offered(2000.0, cpu_s, kernel=False)
    bare_user = run_bare_receive(2000.0, cpu_s, kernel=False)
    median = statistics.median
    return {
        "cpu_vs_bare_2000fps": spread(ratios[2000.0]),
        "cpu_vs_bare_9000fps": spread(ratios[9000.0]),
        "cpu_vs_bare_tick_2000fps": spread(tick_ratios),
        "e2e_ms": full["e2e_ms"],
        "stop_ms": full["stop_ms"],
        "stops_missed": full["stops_missed"],
        "lost": full["lost"],
        "counter_repeats_per_1000_ticks": full["counter_repeats_per_1000_ticks"],
        "p50_ms": full["p50_ms"],
        "p99_ms": full["p99_ms"],
        "max_ms": full["max_ms"],
        "cpu_share_2000fps": median(shares[2000.0]),
        "cpu_share_2000fps_bare_receive": median(bares[2000.0]),
        "cpu_share_2000fps_bare_tick": median(bare_ticks),
        "cpu_share_9000fps": median(shares[9000.0]),
        "cpu_share_9000fps_bare_receive": median(bares[9000.0]),
        "cpu_share_2000fps_userspace": light_user["cpu_share"],
        "cpu_share_2000fps_userspace_bare_receive": bare_user,
        "core_steps_per_s": core_steps,
        "shell_fps": shell_fps,
        "late_decisions": full["stats"]["late"],
        "latency_decisions": full["decisions_measured"],
        "offered_fps": full["generator"]["offered_fps"],
        "limits_gap_p99_ms": full["generator"]["limits_gap_p99_ms"],
        "limits_gap_max_ms": full["generator"]["limits_gap_max_ms"],
        "limits_counter_jumps": full["generator"]["limits_counter_jumps"],
        "limits_counter_repeats": full["generator"]["limits_counter_repeats"],
        "lost_2000fps": light_user["lost"],
        "rounds": rounds,
        "build": gateway.build(),
        "setup": (
            "generator in another process over AF_UNIX socket pairs (KernelPipeBus); real "
            "core and service, recorder on; SocketCAN's kernel side in the generator: the "
            "receive filters and the broadcast manager (cyclic tasks, modify_data, echoes); "
            "sensors on a clock 0.12 % slow; e2e_ms = a sensor frame's send -> the first "
            "GatewayLimits on the bus from a decision that included it; stop_ms = a "
            "Status FAULT encoder frame -> GatewayStop on the bus (stops_missed: none before "
            "the next); p50/p99/max_ms = a "
            "decision's due time -> its GatewayLimits payload handed over; cpu_vs_bare = "
            "gateway CPU share / a bare python-can receive loop's on the same traffic, "
            "paired per round; *_userspace: filters and python-can's thread-based tasks in "
            "the gateway's process instead (PipeBus)"
        ),
    }


def sweep_margins(margins: Sequence[float], seconds: float, rounds: int) -> dict[str, Any]:
    """Per decision margin, in interleaved rounds at 9,000 frames/s: late decisions
    (repeated counters per 1000 sends) against the e2e latency they buy."""
    out: dict[str, Any] = {}
    for _ in range(rounds):
        for margin in margins:
            r = run_offered(9000.0, seconds, record=True, margin_s=margin)
            row = out.setdefault(f"{1e3 * margin:g}ms", {"repeats": [], "e2e_mean": [], "p99": []})
            row["repeats"].append(r["counter_repeats_per_1000_ticks"])
            row["e2e_mean"].append(r["e2e_ms"].get("mean", math.nan))
            row["p99"].append(r["e2e_ms"].get("p99", math.nan))
    return {k: {m: spread(v) for m, v in row.items()} for k, row in out.items()}


def main() -> int:
    if len(sys.argv) in (6, 7) and sys.argv[1] == "--generate":
        fds = [int(a) for a in sys.argv[5:]]
        generate(fds[0], float(sys.argv[2]), float(sys.argv[3]), sys.argv[4] == "1", *fds[1:])
        return 0
    if "--margins" in sys.argv:  # e.g. --margins 1.5,2,2.5,3 (ms): choosing the default
        margins = [float(m) / 1e3 for m in sys.argv[sys.argv.index("--margins") + 1].split(",")]
        print(json.dumps(sweep_margins(margins, 10.0, 3), indent=2))
        return 0
    short = "--short" in sys.argv
    result = bench_gateway(5.0, 5.0, rounds=1) if short else bench_gateway()
    print(json.dumps(result, indent=None if "--json" in sys.argv else 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
