"""Benchmark of the gateway service: ``bench_gateway() -> dict`` (``tools/bench.py gateway``).

What is measured, and how:

- ``core_steps_per_s``: the decision core alone (no bus, no clock): one step = the frames
  of one 10 ms cycle (4 encoders, 4 load cells, every other cycle OperatorRequest and
  ValveStatus), each ``receive``d, then one ``decide``.
- ``shell_fps``: frames per second through the whole shell on python-can's ``virtual``
  bus: 30,000 sensor frames queued up, then drained by ``GatewayService.poll`` (recv,
  decode, core, a decision per complete set of sensors, cyclic-task updates).
- Latency and loss at 9,000 frames/s offered for 30 s (a full 1 Mbit/s bus): the
  sensors at their DBC rates, each node at its own phase (910 frames/s), plus filler
  under IDs we do not receive up to 9,000/s. Latency = from the moment the generator put
  the frame that completed a set of sensors on the "bus" to the return of the
  GatewayLimits task's ``modify_data`` (``GatewayService.on_published``), p50/p99/max
  over the decisions after the first 1.5 s (the core's start-up grace).
- ``cpu_share_2000fps``: the gateway process's CPU time over wall time at 2,000 frames/s
  offered (910 sensor + filler), as a fraction of one core.
- ``cpu_share_2000fps_bare_receive``: the same for a process that only receives those
  frames through python-can and drops them: what the wake-ups cost on this machine
  before the gateway does anything (in a VM, where a wake-up is dear, a good part).

The generator is a separate *process* (this file with ``--generate``), so its CPU is not
the gateway's and its Python does not compete for the gateway's GIL. The virtual bus is
in-process only, so for these two runs the "bus" is an AF_UNIX SOCK_SEQPACKET socket
pair behind a small ``BusABC`` (``PipeBus``): one datagram per frame, one ``recv``
syscall per frame as with SocketCAN, the frame's timestamp the generator's ``time.time()``
at send (so the service's bus-time conversion applies as on SocketCAN). The generator
sends without blocking and counts a frame it cannot queue (the gateway's socket full,
about as deep as SocketCAN's default receive buffer) as lost. Everything else the service
does is the real thing: real core, python-can's thread-based cyclic tasks, the data
recorder writing to a temporary directory, the process settings of ``crane-gateway run``
(thread switch interval, ``gc.freeze()``).
The service's receive filters are applied where SocketCAN applies them, before a Message
is made (``PipeBus._apply_filters``), but in the gateway's process: conservative against
SocketCAN all the same, since every filler frame still costs the gateway a ``select`` and
a ``recv`` that the kernel's filter would have saved it, and the cyclic tasks are Python
threads (SocketCAN: the kernel's broadcast manager).
"""

from __future__ import annotations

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
import struct
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from typing import Any

import can

from gateway.cli.run import realtime_hygiene
from gateway.codec import Codec
from gateway.core import GatewayCore
from gateway.params import load_params
from gateway.recorder import Recorder
from gateway.service import _LIMIT_FIELDS as LIMIT_FIELDS
from gateway.service import GatewayService, receive_filters
from gateway.stability import CraneModel, Joints

# wall-clock send time (s), standard ID, length, payload
_FRAME = struct.Struct("<dHB8s")
POSE_HUMAN = (135.0, 112.0, 139.8, 2.4)  # the paper's start (Table 1)
PAYLOAD_KG = 560.0
FILLER_IDS = tuple(range(0x400, 0x500))
WARMUP_S = 1.5
#: The generator sends what is due within this in one burst (a full bus is back to back).
BURST_S = 0.001


# --- frames of the crane's nodes ------------------------------------------------------------


def node_payloads(codec: Codec) -> dict[str, tuple[float, list[bytes]]]:
    """Message -> (period s, its payload for each of the 16 counter values)."""
    model = CraneModel(load_params())
    q = Joints.from_human(*POSE_HUMAN)
    st = model.evaluate(q, PAYLOAD_KG)
    signals: dict[str, dict[str, float]] = {
        "SlewEncoder": {"SlewAngle": POSE_HUMAN[0], "Status": 1},
        "InnerBoomEncoder": {"InnerBoomAngle": POSE_HUMAN[1], "Status": 1},
        "OuterBoomEncoder": {"OuterBoomAngle": POSE_HUMAN[2], "Status": 1},
        "TelescopeEncoder": {"TelescopeExtension": POSE_HUMAN[3], "Status": 1},
        "OperatorRequest": dict.fromkeys(
            ("SlewRequest", "InnerBoomRequest", "OuterBoomRequest", "TelescopeRequest"), 0
        ),
        "ValveStatus": {
            **dict.fromkeys(
                ("SlewApplied", "InnerBoomApplied", "OuterBoomApplied", "TelescopeApplied"), 0
            ),
            "Watchdog": 1,
        },
        "WindSpeed": {"WindSpeed": 3.0},
    }
    for i, reaction in enumerate(st.reactions_n):
        signals[f"OutriggerLoad{i + 1}"] = {
            "Reaction": reaction / 1e3,
            "Extension": 1.1,
            "Status": 1,
        }
    out = {}
    for name, values in signals.items():
        period = codec.tables.rx_check(name).period_s
        out[name] = (period, [codec.encode(name, values, counter=c) for c in range(16)])
    return out


# --- the "bus" between two processes ---------------------------------------------------------


class PipeBus(can.BusABC):
    """A CAN bus over a connected AF_UNIX SOCK_SEQPACKET socket, one datagram per frame.

    Standard IDs, classic CAN only. Received frames carry the sender's wall-clock time as
    their timestamp, as SocketCAN's kernel stamps do.
    """

    def __init__(self, sock: socket.socket, channel: str = "pipe0", **kwargs: Any) -> None:
        self._sock = sock
        self.channel = channel
        self.channel_info = f"pipe bus {channel}"
        self.frames_in = 0
        self.frames_filtered = 0
        self._accept: frozenset[int] | None = None  # None: no filters, everything passes
        super().__init__(channel=channel, **kwargs)

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        """Where SocketCAN filters (in the kernel): here, before a Message is made. Exact
        standard IDs only, which is all the gateway sets."""
        if not filters:
            self._accept = None
            return
        if any(f.get("extended") or f["can_mask"] != 0x7FF for f in filters):
            raise ValueError("PipeBus filters exact standard IDs only")
        self._accept = frozenset(f["can_id"] for f in filters)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + max(0.0, timeout)
        while True:
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            if not select.select([self._sock], [], [], wait)[0]:
                return None, False
            stamp, ident, dlc, data = _FRAME.unpack(self._sock.recv(64))
            self.frames_in += 1
            if self._accept is None or ident in self._accept:
                break
            self.frames_filtered += 1  # SocketCAN would not even have woken us
        msg = can.Message(
            timestamp=stamp,
            arbitration_id=ident,
            is_extended_id=False,
            dlc=dlc,
            data=data[:dlc],
            channel=self.channel,
            check=False,
        )
        return msg, True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        data = bytes(msg.data)
        self._sock.send(_FRAME.pack(time.time(), msg.arbitration_id, len(data), data))

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()


# --- the generator process -------------------------------------------------------------------


def _schedule(fps: float, seconds: float, seed: int = 1) -> list[tuple[float, int, str]]:
    """(t s, frame id, message or "") for ``seconds``: sensors at their DBC rates, filler
    up to ``fps`` total."""
    codec = Codec()
    rng = random.Random(seed)
    events: list[tuple[float, int, str]] = []
    sensor_rate = 0.0
    for check in codec.tables.rx:
        if check.message == "GatewayStop" or not check.cyclic:
            continue
        sensor_rate += 1.0 / check.period_s
        phase = rng.uniform(0.0, check.period_s)
        n = int((seconds - phase) / check.period_s) + 1
        events += [(phase + k * check.period_s, check.frame_id, check.message) for k in range(n)]
    filler = max(0.0, fps - sensor_rate)
    if filler:
        n = int(filler * seconds)
        events += [((k + rng.random()) / filler, rng.choice(FILLER_IDS), "") for k in range(n)]
    events.sort()
    return events


def generate(fd: int, fps: float, seconds: float) -> None:
    """The child: wait for "go" on stdin, send the schedule, report on stdout."""
    me = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
    others = set(range(os.cpu_count() or 1)) - me
    if others:  # bench.py pins the gateway to one CPU: stay off it if there is another
        with contextlib.suppress(OSError):
            os.sched_setaffinity(0, others)
    sock = socket.socket(fileno=fd)
    codec = Codec()
    payloads = node_payloads(codec)
    plan = _schedule(fps, seconds)
    counters = dict.fromkeys(payloads, 0)
    filler = bytes(8)
    received: dict[int, int] = {}
    limits_counters: list[int] = []
    limits_times: list[float] = []
    done = threading.Event()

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
            _, ident, _, data = _FRAME.unpack(raw)
            received[ident] = received.get(ident, 0) + 1
            if ident == 0x051:
                limits_counters.append(data[1] & 0x0F)
                limits_times.append(time.monotonic())

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    sys.stdin.readline()  # "go"
    sent = lost = 0
    t0 = time.monotonic()
    pack = _FRAME.pack
    for t, ident, name in plan:
        wait = t0 + t - time.monotonic()
        if wait > BURST_S:  # no busy wait: what is due within BURST_S goes out at once
            time.sleep(wait - BURST_S / 2)
        if name:
            c = counters[name]
            counters[name] = (c + 1) & 0x0F
            data = payloads[name][1][c]
        else:
            data = filler
        try:
            sock.send(
                pack(time.time(), ident, len(data), data.ljust(8, b"\0")), socket.MSG_DONTWAIT
            )
            sent += 1
        except BlockingIOError:
            lost += 1
    elapsed = time.monotonic() - t0
    time.sleep(0.2)
    done.set()
    thread.join(1.0)
    gaps = sorted(b - a for a, b in itertools.pairwise(limits_times))
    steps = [(b - a) % 16 for a, b in itertools.pairwise(limits_counters)]
    report = {
        "sent": sent,
        "lost": lost,
        "elapsed_s": elapsed,
        "offered_fps": (sent + lost) / elapsed,
        "limits_frames": len(limits_times),
        "limits_gap_p99_ms": 1e3 * gaps[int(0.99 * (len(gaps) - 1))] if gaps else math.nan,
        "limits_gap_max_ms": 1e3 * gaps[-1] if gaps else math.nan,
        "limits_counter_repeats": steps.count(0),
        "limits_counter_jumps": sum(s not in (0, 1) for s in steps),
        "received_by_id": {f"0x{k:03X}": v for k, v in sorted(received.items())},
    }
    print(json.dumps(report), flush=True)


# --- the gateway side ---------------------------------------------------------------------------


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


def _start_generator(fps: float, seconds: float) -> tuple[socket.socket, subprocess.Popen]:
    """The generator child on one end of a socket pair (it waits for "go" on stdin)."""
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    child = subprocess.Popen(
        [sys.executable, __file__, "--generate", str(theirs.fileno()), str(fps), str(seconds)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        pass_fds=(theirs.fileno(),),
        text=True,
    )
    theirs.close()
    return ours, child


def run_bare_receive(fps: float, seconds: float) -> float:
    """CPU share of a process that only receives the same frames through python-can (the
    service's filters, no decoding, no core, no tasks): the part of the gateway's share
    that the machine's wake-ups and python-can's ``recv`` cost by themselves."""
    ours, child = _start_generator(fps, seconds)
    bus = PipeBus(ours)
    bus.set_filters(receive_filters(Codec()))
    try:
        time.sleep(1.0)
        assert child.stdin is not None
        child.stdin.write("go\n")
        child.stdin.flush()
        t_warm = time.monotonic() + WARMUP_S
        t_end = t_warm - WARMUP_S + seconds
        cpu0 = wall0 = None
        while (now := time.monotonic()) < t_end:
            if cpu0 is None and now >= t_warm:
                cpu0, wall0 = time.process_time(), now
            bus.recv(0.05)
        share = (time.process_time() - (cpu0 or 0.0)) / (time.monotonic() - (wall0 or t_end))
    finally:
        child.communicate(timeout=30)
        bus.shutdown()
    return share


def run_offered(fps: float, seconds: float, record: bool = True) -> dict[str, Any]:
    """The service against the generator process at ``fps`` for ``seconds``."""
    counter = _EventCounter()
    gateway_log = logging.getLogger("gateway")
    saved = gateway_log.handlers[:], gateway_log.propagate, gateway_log.level
    gateway_log.handlers[:], gateway_log.propagate = [counter], False
    gateway_log.setLevel(logging.INFO)
    ours, child = _start_generator(fps, seconds)
    bus = PipeBus(ours)
    params = load_params()
    codec = Codec()
    core = GatewayCore(CraneModel(params), codec.tables, params.gateway)
    latencies: list[tuple[float, float]] = []
    tmp = tempfile.TemporaryDirectory(prefix="bench-gateway-")
    recorder = Recorder(tmp.name, channel="pipe0").start() if record else None
    service = GatewayService(
        bus,
        core,
        codec,
        recorder=recorder,
        on_published=lambda t_in, t_out: latencies.append((t_in, t_out)),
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
            service.poll()
        cpu = time.process_time() - (cpu_warm or 0.0)
        wall = time.monotonic() - (wall_warm or t_start)
        frames_steady = bus.frames_in - frames_warm
        while select.select([ours], [], [], 0.05)[0]:  # what is still queued
            service.poll(0.0)
        last = service.last_decision
        service.finish()
    finally:
        service.close()
        sys.setswitchinterval(previous)
        gc.unfreeze()
        if recorder is not None:
            recorder.close()
        out, _ = child.communicate(timeout=30)
        bus.shutdown()
        tmp.cleanup()
        gateway_log.handlers[:], gateway_log.propagate, _ = saved
        gateway_log.setLevel(saved[2])
    report = json.loads(out.strip().splitlines()[-1])
    lat = [out_s - in_s for in_s, out_s in latencies if in_s >= t_warm]
    return {
        "p50_ms": 1e3 * _percentile(lat, 0.50),
        "p99_ms": 1e3 * _percentile(lat, 0.99),
        "max_ms": 1e3 * max(lat) if lat else math.nan,
        "decisions_measured": len(lat),
        "lost": report["lost"] + (report["sent"] - bus.frames_in),
        "cpu_share": cpu / wall,
        "frames_in_fps": frames_steady / wall,
        "generator": report,
        "stats": {k: getattr(service.stats, k) for k in service.stats.__slots__},
        "events": counter.counts,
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
        names = cycle + (["OperatorRequest", "ValveStatus"] if k % 2 == 0 else [])
        frames = []
        for name in names:
            c = (k if name in cycle else k // 2) % 16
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
                data = payloads[name][1][k % 16]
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


def bench_gateway(latency_s: float = 30.0, cpu_s: float = 10.0) -> dict[str, Any]:
    """Everything above; the keys of the summary first."""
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
    full = run_offered(9000.0, latency_s)
    light = run_offered(2000.0, cpu_s)
    bare = run_bare_receive(2000.0, cpu_s)
    return {
        "p50_ms": full["p50_ms"],
        "p99_ms": full["p99_ms"],
        "max_ms": full["max_ms"],
        "lost": full["lost"],
        "cpu_share_2000fps": light["cpu_share"],
        "core_steps_per_s": core_steps,
        "shell_fps": shell_fps,
        "cpu_share_2000fps_bare_receive": bare,
        "cpu_share_9000fps": full["cpu_share"],
        "latency_decisions": full["decisions_measured"],
        "offered_fps": full["generator"]["offered_fps"],
        "limits_gap_p99_ms": full["generator"]["limits_gap_p99_ms"],
        "limits_gap_max_ms": full["generator"]["limits_gap_max_ms"],
        "limits_counter_jumps": full["generator"]["limits_counter_jumps"],
        "limits_counter_repeats": full["generator"]["limits_counter_repeats"],
        "lost_2000fps": light["lost"],
        "p99_ms_2000fps": light["p99_ms"],
        "setup": (
            "generator in another process over an AF_UNIX socket pair (PipeBus); real core, "
            "thread-based cyclic tasks, recorder on; filler dropped by the receive filters "
            "in PipeBus (the gateway's process) before a Message is made; latency = "
            "generator send of the completing sensor frame -> GatewayLimits modify_data "
            "returned"
        ),
    }


def main() -> int:
    if len(sys.argv) == 5 and sys.argv[1] == "--generate":
        generate(int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4]))
        return 0
    short = "--short" in sys.argv
    result = bench_gateway(5.0, 5.0) if short else bench_gateway()
    print(json.dumps(result, indent=None if "--json" in sys.argv else 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
