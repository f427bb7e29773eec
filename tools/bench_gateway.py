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
- ``*_userspace``: the same two with SocketCAN's kernel work done in the gateway's
  process instead (below): the conservative bound.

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
from collections.abc import Sequence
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

# wall-clock send time (s), standard ID, length (| LOCAL: sent from this host), payload
_FRAME = struct.Struct("<dHB8s")
LOCAL = 0x80  # SocketCAN's MSG_DONTROUTE: python-can's Message.is_rx False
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
        self.frames_local = 0  # of frames_in, looped back from this host (our own)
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
            stamp, ident, flags, data = _FRAME.unpack(self._sock.recv(64))
            dlc = flags & 0x0F
            self.frames_in += 1
            if flags & LOCAL:
                self.frames_local += 1
            if self._accept is None or ident in self._accept:
                break
            self.frames_filtered += 1  # SocketCAN would not even have woken us
        msg = can.Message(
            timestamp=stamp,
            arbitration_id=ident,
            is_extended_id=False,
            dlc=dlc,
            data=data[:dlc],
            is_rx=not flags & LOCAL,
            channel=self.channel,
            check=False,
        )
        return msg, True

    def fileno(self) -> int:
        return self._sock.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        data = bytes(msg.data)
        self._sock.send(_FRAME.pack(time.time(), msg.arbitration_id, len(data), data))

    def shutdown(self) -> None:
        super().shutdown()
        self._sock.close()


# control datagrams to the other process's "kernel": op, task, period s, ID, length, data
_CONTROL = struct.Struct("<cHdHB8s")


class KernelPipeBus(PipeBus):
    """PipeBus with SocketCAN's kernel side where SocketCAN has it, in the other process
    (over a second socket pair, ``control``): the receive filters (a frame we do not
    accept never reaches our socket, never wakes us) and the broadcast manager
    (``send_periodic``: the other process sends the frame every period, takes
    ``modify_data`` without restarting the timer, and loops each frame back to us as the
    kernel does to the other sockets on the interface). So the service runs its SocketCAN
    path: native cyclic tasks, counters advanced by their echoes."""

    def __init__(
        self, sock: socket.socket, control: socket.socket, channel: str = "pipe0", **kwargs: Any
    ) -> None:
        self._control = control
        self._tasks = 0
        super().__init__(sock, channel, **kwargs)

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        super()._apply_filters(filters)  # checks them
        if self._accept is None:
            self._control.send(b"A")
        else:
            ids = sorted(self._accept)
            self._control.send(b"F" + struct.pack(f"<{len(ids)}H", *ids))
        self._accept = None  # the kernel filters: nothing left to drop here

    def _send_periodic_internal(
        self,
        msgs: can.Message | Sequence[can.Message],
        period: float,
        duration: float | None = None,
        autostart: bool = True,
        modifier_callback: Any = None,
    ) -> can.broadcastmanager.CyclicSendTaskABC:
        if duration is not None or modifier_callback is not None or not autostart:
            raise NotImplementedError("KernelPipeBus: start-now tasks without end only")
        self._tasks += 1
        return _KernelTask(self._control, self._tasks, msgs, period)

    def shutdown(self) -> None:
        super().shutdown()
        self._control.close()


class _KernelTask(can.broadcastmanager.ModifiableCyclicTaskABC):
    """A broadcast-manager task of KernelPipeBus: set up, modified and deleted by one
    control datagram each, as SocketCAN's TX_SETUP / TX_DELETE."""

    def __init__(
        self,
        control: socket.socket,
        task: int,
        msgs: can.Message | Sequence[can.Message],
        period: float,
    ) -> None:
        super().__init__(msgs, period)
        if len(self.messages) != 1:
            raise NotImplementedError("KernelPipeBus: one frame per task")
        self._control, self._task = control, task
        self._command(b"S", self.messages[0])

    def _command(self, op: bytes, msg: can.Message | None = None) -> None:
        data = b"" if msg is None else bytes(msg.data)
        ident = 0 if msg is None else msg.arbitration_id
        self._control.send(_CONTROL.pack(op, self._task, self.period, ident, len(data), data))

    def modify_data(self, messages: can.Message | Sequence[can.Message]) -> None:
        self.messages = self._check_and_convert_messages(messages)
        self._command(b"M", self.messages[0])

    def stop(self) -> None:
        with contextlib.suppress(OSError):  # the bus may be shut down already
            self._command(b"X")


class _Kernel:
    """The generator's side of KernelPipeBus: filters what goes to the gateway, runs its
    cyclic tasks (each frame goes on the bus, ``on_bus``, and is looped back to it)."""

    def __init__(self, control: socket.socket, sock: socket.socket, on_bus: Any) -> None:
        self.accept: frozenset[int] | None = None
        self.looped_back = self.loop_lost = 0
        self._control, self._sock, self._on_bus = control, sock, on_bus
        self._tasks: dict[int, list[Any]] = {}  # task -> [due (monotonic), period, ID, data]
        self._lock = threading.Lock()
        self._done = threading.Event()
        self.gateway_gone = threading.Event()  # its bus shut down: the control socket closed
        self._threads = [
            threading.Thread(target=self._read_control, daemon=True),
            threading.Thread(target=self._transmit, daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    def delivers(self, ident: int) -> bool:
        return self.accept is None or ident in self.accept

    def _read_control(self) -> None:
        while not self._done.is_set():
            if not select.select([self._control], [], [], 0.05)[0]:
                continue
            try:
                raw = self._control.recv(4096)
            except OSError:
                raw = b""
            if not raw:
                self.gateway_gone.set()
                return
            op = raw[:1]
            if op == b"A":
                self.accept = None
            elif op == b"F":
                self.accept = frozenset(struct.unpack(f"<{(len(raw) - 1) // 2}H", raw[1:]))
            else:
                _, task, period, ident, dlc, data = _CONTROL.unpack(raw)
                with self._lock:
                    if op == b"S":  # TX_SETUP with STARTTIMER: the first frame at once
                        self._tasks[task] = [time.monotonic(), period, ident, data[:dlc]]
                    elif op == b"M" and task in self._tasks:  # the timer runs on
                        self._tasks[task][2:] = [ident, data[:dlc]]
                    elif op == b"X":
                        self._tasks.pop(task, None)

    def _transmit(self) -> None:
        pack = _FRAME.pack
        while not self._done.is_set():
            now = time.monotonic()
            due: list[tuple[int, bytes]] = []
            with self._lock:
                wake = now + 0.005
                for entry in self._tasks.values():
                    if entry[0] <= now:
                        due.append((entry[2], entry[3]))
                        entry[0] += entry[1]
                        if entry[0] <= now:  # fell behind: on from now, no catch-up burst
                            entry[0] = now + entry[1]
                    wake = min(wake, entry[0])
            for ident, data in due:
                self._on_bus(ident, data)
                if self.delivers(ident):
                    try:
                        frame = pack(time.time(), ident, len(data) | LOCAL, data.ljust(8, b"\0"))
                        self._sock.send(frame, socket.MSG_DONTWAIT)
                        self.looped_back += 1
                    except BlockingIOError:
                        self.loop_lost += 1
                    except OSError:
                        return
            time.sleep(max(0.0, wake - time.monotonic()))

    def close(self) -> None:
        self._done.set()
        for thread in self._threads:
            thread.join(1.0)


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


def generate(fd: int, fps: float, seconds: float, control_fd: int | None = None) -> None:
    """The child: wait for "go" on stdin, send the schedule, report on stdout. With
    ``control_fd``, the kernel side of a KernelPipeBus too."""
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

    def on_bus(ident: int, data: bytes) -> None:  # a frame of the gateway's on the bus
        received[ident] = received.get(ident, 0) + 1
        if ident == 0x051:
            limits_counters.append(data[1] & 0x0F)
            limits_times.append(time.monotonic())

    kernel = None if control_fd is None else _Kernel(socket.socket(fileno=control_fd), sock, on_bus)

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
            on_bus(ident, data)

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    sys.stdin.readline()  # "go"
    sent = lost = filtered = 0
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
        if kernel is not None and not kernel.delivers(ident):
            sent += 1  # on the bus; the gateway's socket does not take it
            filtered += 1
            continue
        try:
            sock.send(
                pack(time.time(), ident, len(data), data.ljust(8, b"\0")), socket.MSG_DONTWAIT
            )
            sent += 1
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
    gaps = sorted(b - a for a, b in itertools.pairwise(limits_times))
    steps = [(b - a) % 16 for a, b in itertools.pairwise(limits_counters)]
    report = {
        "sent": sent,
        "lost": lost,
        "elapsed_s": elapsed,
        "offered_fps": (sent + lost) / elapsed,
        "filtered_by_kernel": filtered,
        "looped_back": 0 if kernel is None else kernel.looped_back,
        "loop_lost": 0 if kernel is None else kernel.loop_lost,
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


def _start_generator(fps: float, seconds: float, kernel: bool) -> tuple[PipeBus, subprocess.Popen]:
    """The generator child on the other end of our bus (it waits for "go" on stdin):
    a KernelPipeBus (SocketCAN's model) or, ``kernel`` False, a PipeBus (filters and
    cyclic tasks in our process, python-can's threads)."""
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    fds = [theirs]
    if kernel:
        control, control_theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        fds.append(control_theirs)
    child = subprocess.Popen(
        [sys.executable, __file__, "--generate", str(fps), str(seconds)]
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


def run_bare_receive(fps: float, seconds: float, kernel: bool = True) -> float:
    """CPU share of a process that only receives the same frames through python-can (the
    service's filters, no decoding, no core, no tasks): the part of the gateway's share
    that the machine's wake-ups and python-can's ``recv`` cost by themselves."""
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
        while (now := time.monotonic()) < t_end:
            if cpu0 is None and now >= t_warm:
                cpu0, wall0 = time.process_time(), now
            bus.recv(0.05)
        share = (time.process_time() - (cpu0 or 0.0)) / (time.monotonic() - (wall0 or t_end))
    finally:
        bus.shutdown()
        child.communicate(timeout=30)
    return share


def run_offered(
    fps: float, seconds: float, record: bool = True, kernel: bool = True
) -> dict[str, Any]:
    """The service against the generator process at ``fps`` for ``seconds``."""
    counter = _EventCounter()
    gateway_log = logging.getLogger("gateway")
    saved = gateway_log.handlers[:], gateway_log.propagate, gateway_log.level
    gateway_log.handlers[:], gateway_log.propagate = [counter], False
    gateway_log.setLevel(logging.INFO)
    bus, child = _start_generator(fps, seconds, kernel)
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
    lat = [out_s - in_s for in_s, out_s in latencies if in_s >= t_warm]
    return {
        "p50_ms": 1e3 * _percentile(lat, 0.50),
        "p99_ms": 1e3 * _percentile(lat, 0.99),
        "max_ms": 1e3 * max(lat) if lat else math.nan,
        "decisions_measured": len(lat),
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
    light_user = run_offered(2000.0, cpu_s, kernel=False)
    bare_user = run_bare_receive(2000.0, cpu_s, kernel=False)
    return {
        "p50_ms": full["p50_ms"],
        "p99_ms": full["p99_ms"],
        "max_ms": full["max_ms"],
        "lost": full["lost"],
        "cpu_share_2000fps": light["cpu_share"],
        "core_steps_per_s": core_steps,
        "shell_fps": shell_fps,
        "cpu_share_2000fps_bare_receive": bare,
        "cpu_share_2000fps_userspace": light_user["cpu_share"],
        "cpu_share_2000fps_userspace_bare_receive": bare_user,
        "cpu_share_9000fps": full["cpu_share"],
        "latency_decisions": full["decisions_measured"],
        "offered_fps": full["generator"]["offered_fps"],
        "limits_gap_p99_ms": full["generator"]["limits_gap_p99_ms"],
        "limits_gap_max_ms": full["generator"]["limits_gap_max_ms"],
        "limits_counter_jumps": full["generator"]["limits_counter_jumps"],
        "limits_counter_repeats": full["generator"]["limits_counter_repeats"],
        "lost_2000fps": light["lost"],
        "p99_ms_2000fps": light["p99_ms"],
        "echoes_2000fps": light["stats"]["echoes"],
        "setup": (
            "generator in another process over AF_UNIX socket pairs (KernelPipeBus); real "
            "core and service, recorder on; SocketCAN's kernel side in the generator: the "
            "receive filters and the broadcast manager (cyclic tasks, modify_data, echoes); "
            "*_userspace: both in the gateway's process instead (PipeBus: filters before a "
            "Message is made, python-can's thread-based tasks); latency = generator send "
            "of the completing sensor frame -> GatewayLimits modify_data returned"
        ),
    }


def main() -> int:
    if len(sys.argv) in (5, 6) and sys.argv[1] == "--generate":
        fds = [int(a) for a in sys.argv[4:]]
        generate(fds[0], float(sys.argv[2]), float(sys.argv[3]), *fds[1:])
        return 0
    short = "--short" in sys.argv
    result = bench_gateway(5.0, 5.0) if short else bench_gateway()
    print(json.dumps(result, indent=None if "--json" in sys.argv else 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
