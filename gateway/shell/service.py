"""The service: a python-can bus in, the decision core in the middle, cyclic frames out.

Theory of operation (docs/service.md has the operator's view)
-------------------------------------------------------------
One thread runs the loop; it is the only one that touches the core and the only place
that reads the clock (``time.monotonic``). Per iteration (``poll``), on the schedule of
gateway/core/schedule.py: once per GatewayLimits period, ``decision_margin_s`` before that
task's next send:

1. Sleep until the decision is due. Frames queue in the socket meanwhile: the loop wakes
   once per period, not once per frame (a wake-up costs more than a frame on a busy
   vCPU, and a decision has to wait for all eight sensors of the cycle anyway).
2. Drain every waiting frame with ``bus.recv(0)``: our own echoes re-anchor the tasks'
   send times (SocketCAN's broadcast manager; on python-can's thread its callback
   does), every other frame is decoded (``Codec.decode``) and given to
   ``core.receive(frame, t)`` in order. ``t`` is the frame's own timestamp converted to
   the monotonic clock when the bus stamps on the wall clock (SocketCAN's kernel stamps
   and the virtual bus's do): ``t = msg.timestamp + (monotonic() - time())``, clamped
   into [the core's last time, now]; a timestamp more than ``CLOCK_TOLERANCE_S`` away
   from now is on another clock (a device's) and the receive time is used instead.
3. Decide once (``core.decide(now)``) and publish: GatewayLimits and the three
   GatewayStatus pages are cyclic tasks (``bus.send_periodic``: the kernel's broadcast
   manager on SocketCAN, a python-can thread elsewhere) whose payload is replaced
   (``modify_data``; on python-can's thread through its ``modifier_callback``, see
   ``CyclicFrame``), the status pages only just before each goes out; GatewayStop is
   sent at once with ``bus.send`` when a stop appears and then by its own cyclic task
   while ``decision.stop`` is set. A decision that misses its send goes out one period
   later (``ServiceStats.late``): the task repeats its frame meanwhile.

Alive counters: gateway/shell/cyclic.py (a stalled loop makes the kernel repeat a frozen counter,
which the valve controller turns into a stop).

Own frames. With ``receive_own_messages`` off we do not get back what the loop's own
socket sends, but on SocketCAN the broadcast manager's frames come back (``is_rx`` False).
A locally sent frame under one of our IDs whose payload is one we published recently is
our own echo and skipped; anything else under our IDs goes to the core (``SPOOFED_TX``).

Ending. ``request_stop`` (SIGTERM, SIGINT): ``core.shutdown`` (all zero, GatewayStop
SHUTDOWN) is published and held for ``linger_s`` with advancing counters, then the tasks
are stopped; exit 0. Any exception in the loop: ``core.fail_safe`` (all zero, FAULT) is
put into the tasks and GatewayStop(FAULT) sent (with payloads built at start, should the
core or codec be what failed), held likewise, the tasks stopped, logged; exit 1. The
tasks are stopped in a ``finally`` whatever happens.

Logging: one line per record, ``key=value`` (logfmt): gateway/shell/logfmt.py.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from gateway.core.latches import Decision, DecisionCore, EventKind, terminal_decision
from gateway.core.schedule import Schedule
from gateway.crane.params import GATEWAY_DEFAULTS
from gateway.network.codec import STATUS_PAGES, Codec
from gateway.network.faults import INTERNAL, Fault, FaultKind
from gateway.network.frames import FrameClass, classify
from gateway.network.messages import LIMITS, OUTPUTS, STATUS, STOP
from gateway.network.values import (
    LimitsCommand,
    Mode,
    StopCommand,
    StopReason,
)
from gateway.shell.cyclic import (
    ECHO_MEMORY,
    SEND_TIMEOUT_S,
    AliveCounter,
    CyclicFrame,
    CyclicPages,
    RecentPayloads,
    TxE2E,
    frame_message,
    stop_task,
)
from gateway.shell.recorder import Recorder
from gateway.shell.sdnotify import SdNotifier

log = logging.getLogger("gateway.shell.service")

#: Events logged as warnings; the rest are information.
_WARNINGS = frozenset({EventKind.FAULT, EventKind.STOP})
#: At most this many frames are taken in one drain (a bus faster than the loop must not
#: keep it from deciding).
MAX_DRAIN = 4096
#: How long the final (shutdown or fail-safe) frames are held before the tasks stop.
LINGER_S = 0.05
#: A frame timestamp further than this from now is on another clock: use the receive time.
CLOCK_TOLERANCE_S = 1.0

_LIMIT_FIELDS = tuple(f.name for f in dataclasses.fields(LimitsCommand) if f.name.endswith("_pct"))


# --- logging ------------------------------------------------------------------------------


def _log(level: int, **fields: object) -> None:
    if log.isEnabledFor(level):
        log.log(level, fields.get("event", ""), extra={"kv": fields})


# --- the bus ------------------------------------------------------------------------------


def receive_filters(codec: Codec) -> list[dict[str, Any]]:
    """Kernel filters: every ID we receive, plus our own transmit IDs (spoof detection)."""
    ids = sorted({c.frame_id for c in codec.tables.rx} | {t.frame_id for t in codec.tables.tx})
    return [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids]


@dataclass(slots=True)
class ServiceStats:
    """Counters of the service loop (plain data; read them from any thread)."""

    frames: int = 0  # frames handed to the core
    decisions: int = 0
    late: int = 0  # decisions published after the send they were for
    echoes: int = 0  # our own cyclic frames looped back by the kernel (SocketCAN)
    ignored: int = 0  # remote and error frames
    clock_fallbacks: int = 0  # frame timestamps not on our clock: receive time used
    stops_sent: int = 0  # immediate GatewayStop frames
    tx_errors: int = 0  # immediate sends that failed (the cyclic task carries on)


def _shell_fail_safe(now_s: float) -> Decision:
    """The fail-safe decision without the core (should ``core.fail_safe`` itself fail)."""
    internal = Fault(INTERNAL, FaultKind.INTERNAL)
    return terminal_decision(now_s, StopReason.FAULT, Mode.FAULT, (internal,), 0.0)


class GatewayService:
    """The loop around one ``GatewayCore`` on one bus (see the module docstring).

    The caller owns ``bus`` (and shuts it down) and ``recorder`` (and closes it).
    ``run`` is the whole life; ``start``, ``poll``, ``finish`` and ``close`` are its
    steps (for tests and the bench). ``on_published(decision_s, frames, payload)`` is
    called after the GatewayLimits task got a decision's payload (``frames``: how many
    frames the core had received by then; ``payload``: the frame as modified, for a
    native task).
    """

    def __init__(
        self,
        bus: can.BusABC,
        core: DecisionCore,
        codec: Codec,
        *,
        recorder: Recorder | None = None,
        notifier: SdNotifier | None = None,
        decision_margin_s: float = GATEWAY_DEFAULTS["decision_margin_s"],
        bus_timestamps: bool = True,
        linger_s: float = LINGER_S,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        sleep: Callable[[float], None] = time.sleep,
        on_published: Callable[[float, int, bytes], None] | None = None,
    ) -> None:
        """``decision_margin_s``: how long before each GatewayLimits send to decide (the
        crane parameter file's ``[gateway] decision_margin_s``)."""
        self.bus = bus
        self.core = core
        self.codec = codec
        self.recorder = recorder
        self.notifier = notifier or SdNotifier(None)
        self.bus_timestamps = bus_timestamps
        self.linger_s = linger_s
        self.clock = clock
        self.wall_clock = wall_clock
        self.sleep = sleep
        self.on_published = on_published
        self.stats = ServiceStats()
        self._e2e = {name: TxE2E(codec, name) for name in OUTPUTS}
        self.decision_period_s = self._e2e[LIMITS].period_s  # the DBC's cycle time
        self.schedule = Schedule(self.decision_period_s, decision_margin_s, 0.0)
        self._tx_ids = {e.frame_id for e in self._e2e.values()}
        # what we sent under each of our IDs lately (echo recognition; outlives the tasks)
        self._sent = {e.frame_id: RecentPayloads(ECHO_MEMORY) for e in self._e2e.values()}
        # built now, so that the fail-safe path needs neither the core nor cantools
        zero = LimitsCommand(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, Mode.FAULT)
        self._fail_limits = codec.encode_output(zero)[0].data
        self._fail_stop = codec.encode_output(StopCommand(StopReason.FAULT))[0].data
        self._limits: CyclicFrame | None = None
        self._stop: CyclicFrame | None = None
        self._status: CyclicPages | None = None
        self._stop_seq = AliveCounter(-1)  # GatewayStop's counter, kept across stops
        self._limits_key: LimitsCommand | None = None
        self._limits_base = self._fail_limits
        self._stop_key: StopCommand | None = None
        self._stop_base = self._fail_stop
        self._t_core = -math.inf  # the latest time handed to the core
        self._next_decision_s = -math.inf
        self._stop_requested = False
        self._mode: Mode | None = None
        self.last_decision: Decision | None = None

    # --- life -------------------------------------------------------------------------------

    @property
    def next_decision_s(self) -> float:
        """When the next decision is due (monotonic s)."""
        return self._next_decision_s

    def request_stop(self) -> None:
        """Ask the loop to shut down (safe from a signal handler or another thread)."""
        self._stop_requested = True

    def run(self, duration_s: float | None = None) -> int:
        """Start, loop until ``request_stop`` (or ``duration_s``), shut down. 0, or 1 after
        an exception (the fail-safe frames were sent and every task stopped)."""
        code = 0
        try:
            self.start()
            end = math.inf if duration_s is None else self.clock() + duration_s
            while not self._stop_requested and self.clock() < end:
                self.poll()
            self.finish()
        except BaseException as exc:
            code = 1
            self.fail_safe(exc)
            if not isinstance(exc, Exception):
                raise
        finally:
            self.close()
        return code

    def start(self) -> None:
        """Filters, the first decision, the cyclic tasks, READY=1."""
        self.bus.set_filters(receive_filters(self.codec))
        now = self.clock()
        self._t_core = now
        self._log_decision(now)
        decision = self.core.decide(now)
        self._limits_base = self._encode_limits(decision.limits)
        limits = self._e2e[LIMITS]
        self._limits = CyclicFrame(
            self.bus,
            limits,
            self._limits_base,
            0,
            self.clock(),
            seen=self._sent[limits.frame_id],
            clock=self.clock,
        )
        self._publish_stop(decision, self.clock())
        status = self._e2e[STATUS]
        self._status = CyclicPages(
            self.bus,
            status,
            STATUS_PAGES,
            self.codec.status_page(decision.status, 0),
            self.clock(),
            self._sent[status.frame_id],
            self.clock,
            [self.codec.status_page(decision.status, j) for j in range(1, STATUS_PAGES)],
        )
        _log(
            logging.INFO,
            event="start",
            channel=str(self.bus.channel_info),
            period_s=self.decision_period_s,
            margin_s=self.schedule.margin_s,
            mode=decision.mode.name,
        )
        self.notifier.ready(f"deciding, mode {decision.mode.name}")
        self._schedule_next(now)
        self._after_decision(decision, now)

    def poll(self, max_wait_s: float | None = None) -> None:
        """One iteration: sleep until the next decision is due (at most ``max_wait_s``),
        take every frame that has arrived, decide if it is due."""
        wait = self._next_decision_s - self.clock()
        if max_wait_s is not None:
            wait = min(wait, max_wait_s)
        if wait > 0.0:
            self.sleep(wait)
        self.drain()
        now = self.clock()
        if now >= self._next_decision_s:
            self.decide(now)

    def drain(self) -> int:
        """Every frame waiting in the bus (at most ``MAX_DRAIN``) to the core, in order."""
        recv, on_message, clock = self.bus.recv, self._on_message, self.clock
        to_ours = self._wall_to_ours()
        first = self.stats.frames
        n = MAX_DRAIN
        for i in range(MAX_DRAIN):  # no counter of our own per frame: this is the hot path
            msg = recv(0.0)
            if msg is None:
                n = i
                break
            on_message(msg, clock(), to_ours)
        if self.stats.frames > first and log.isEnabledFor(logging.DEBUG):
            # the clock offset its frames' stamps were converted with, exact (_log_decision)
            _log(logging.DEBUG, event="drain", first=first, to_ours=repr(to_ours))
        return n

    def _wall_to_ours(self) -> float:
        """What to add to a wall-clock time (a bus stamp) for our monotonic clock's."""
        return self.clock() - self.wall_clock()

    def decide(self, now_s: float) -> None:
        now_s = max(now_s, self._t_core)
        self._log_decision(now_s)
        decision = self.core.decide(now_s)
        self._t_core = now_s
        target = self._limits.next_send_after(now_s) if self._limits is not None else now_s
        self._schedule_next(now_s)
        self._publish(decision, now_s)
        if self._limits is not None and self.clock() > target:
            self.stats.late += 1
        if self.on_published is not None and self._limits is not None:
            self.on_published(now_s, self.stats.frames, self._limits.data)
        self._after_decision(decision, now_s)

    def _log_decision(self, now_s: float) -> None:
        """At debug level, each decision's instant (exact: ``repr``) and how many frames the
        core had by then; with each drain's clock offset (``drain``) and the frames' stamps,
        all it takes to take the same decisions offline (tests/test_socketcan.py)."""
        if log.isEnabledFor(logging.DEBUG):
            _log(logging.DEBUG, event="decision", t_s=repr(now_s), frames=self.stats.frames)

    def _schedule_next(self, now_s: float) -> None:
        """The next decision: on the GatewayLimits task's sends as they really go out."""
        if self._limits is not None:
            self.schedule.anchor_s = self._limits.anchor[0]
        self._next_decision_s = self.schedule.next_decision_after(now_s)

    def finish(self) -> None:
        """The orderly end: the core's shutdown decision, held for ``linger_s``."""
        now = max(self.clock(), self._t_core)
        self.notifier.stopping("shutting down")
        decision = self.core.shutdown(now)
        self._t_core = now
        self._publish(decision, now)
        self._after_decision(decision, now)
        _log(
            logging.INFO,
            event="shutdown",
            t_s=now,
            frames=self.stats.frames,
            decisions=self.stats.decisions,
        )
        self._record(now, "shutdown", "request_stop", decision)
        self._linger(decision)

    def fail_safe(self, exc: BaseException) -> None:
        """After an exception: the fail-safe decision into the tasks, GatewayStop(FAULT)
        at once, held for ``linger_s``. Never raises; each step falls back on the payloads
        built at start."""
        now = max(self.clock(), self._t_core)
        log.error(
            "fail-safe",
            exc_info=exc,
            extra={"kv": {"event": "fail_safe", "t_s": now, "error": repr(exc)}},
        )
        self.notifier.stopping(f"fail-safe after {type(exc).__name__}")
        try:
            decision = self.core.fail_safe(now)
        except Exception:
            log.exception("core.fail_safe failed", extra={"kv": {"event": "fail_safe_core"}})
            decision = _shell_fail_safe(now)
        try:
            self._publish(decision, now)
        except Exception:
            log.exception("fail-safe publish", extra={"kv": {"event": "fail_safe_publish"}})
            self._publish_raw_fail_safe(now)
        with contextlib.suppress(Exception):
            self._record(now, "fail_safe", repr(exc), decision)
        self._linger(decision)

    # --- receive ------------------------------------------------------------------------------

    def _on_message(self, msg: can.Message, now: float, to_ours: float | None = None) -> bool:
        """One received frame at ``now``; ``to_ours``: ``_wall_to_ours()`` (once per drain)."""
        kind = classify(msg, self._tx_ids)  # the same rule as analyze's
        if kind is FrameClass.IGNORED:
            self.stats.ignored += 1
            return False
        if to_ours is None:
            to_ours = self._wall_to_ours()
        ident = msg.arbitration_id
        data = bytes(msg.data)
        if (
            kind is FrameClass.OWN
            and not msg.is_rx
            and self._is_echo(ident, data, msg, now, to_ours)
        ):
            return False
        t = self._frame_time(msg.timestamp, now, to_ours)
        self.stats.frames += 1
        if self.recorder is not None:  # on the wall clock of the events (a device's clock,
            self.recorder.frame(t, t - to_ours, ident, data, msg.is_extended_id)  # or none)
        return self.core.receive(self.codec.decode(ident, data, msg.is_extended_id), t)

    def _frame_time(self, stamp: float | None, now: float, to_ours: float) -> float:
        t = now
        if self.bus_timestamps and stamp:
            converted = stamp + to_ours
            if abs(converted - now) <= CLOCK_TOLERANCE_S:
                t = min(converted, now)
            else:
                self.stats.clock_fallbacks += 1
        if t < self._t_core:
            t = self._t_core
        self._t_core = t
        return t

    def _is_echo(
        self, ident: int, data: bytes, msg: can.Message, now: float, to_ours: float
    ) -> bool:
        if data not in self._sent[ident]:
            return False
        self.stats.echoes += 1
        stamp = msg.timestamp
        t = stamp + to_ours if stamp else math.inf
        on_our_clock = abs(t - now) <= CLOCK_TOLERANCE_S  # else a loop far behind, or no stamp
        tasks = [self._limits, self._stop, *(self._status.pages if self._status else ())]
        for cyc in tasks:
            if cyc is not None and cyc.e2e.frame_id == ident and data in cyc.recent:
                cyc.observe(t if on_our_clock else None, data, now)
                break
        return True

    # --- publish ------------------------------------------------------------------------------

    def _encode_limits(self, limits: LimitsCommand) -> bytes:
        if limits != self._limits_key:
            self._limits_base = self.codec.encode_output(limits)[0].data
            self._limits_key = limits
        return self._limits_base

    def _publish(self, decision: Decision, now: float, *, first: bool = True) -> None:
        """Into the tasks; ``first``: the decision is new (its events are acted on)."""
        if self._limits is not None:  # safety first: limits, then the stop, then status
            self._limits.update(self._encode_limits(decision.limits), now)
        self._publish_stop(decision, now, first=first)
        status = self._status
        if status is not None:

            def encode(page: int) -> bytes:
                return self.codec.status_page(decision.status, page)

            # the pages that send before the next decision's send: that one comes too late
            lead = self._next_decision_s - now + self.schedule.margin_s
            status.update(encode, now, lead if first else math.inf)

    def _publish_stop(self, decision: Decision, now: float, *, first: bool = True) -> None:
        stop: StopCommand | None = decision.stop
        if stop is None:
            if self._stop is not None:
                released, self._stop = self._stop, None
                stop_task(released.task)
            return
        if stop != self._stop_key:
            self._stop_base = self.codec.encode_output(stop)[0].data
            self._stop_key = stop
        new_event = first and decision.starts_stop
        if self._stop is None:
            self._start_stop(self._stop_base, now)
        elif new_event:  # a new reason while stopped: at once, then the task carries it
            try:
                self._stop.send_now(self.bus, self._stop_base, now)
                self.stats.stops_sent += 1
            except can.CanError as exc:
                self._tx_error(exc)
                self._stop.update(self._stop_base, now)
        else:
            self._stop.update(self._stop_base, now)

    def _start_stop(self, base: bytes, now: float) -> None:
        """GatewayStop at once through ``bus.send``, then its cyclic task (the counter goes
        on from the last stop's)."""
        e2e, seq = self._e2e[STOP], self._stop_seq
        seq.value = (seq.value + 1) % e2e.modulo
        data = e2e.stamp(base, seq.value)
        self._sent[e2e.frame_id].append(data)
        try:
            self.bus.send(frame_message(e2e.frame_id, data), SEND_TIMEOUT_S)
            self.stats.stops_sent += 1
        except can.CanError as exc:  # e.g. TX queue full: the cyclic task follows anyway
            self._tx_error(exc)
        self._stop = CyclicFrame(
            self.bus, e2e, base, seq.value + 1, now, seq, self._sent[e2e.frame_id]
        )

    def _tx_error(self, exc: Exception) -> None:
        self.stats.tx_errors += 1
        _log(logging.WARNING, event="tx_error", message=STOP, error=str(exc))

    def _publish_raw_fail_safe(self, now: float) -> None:
        """The last resort: the fail-safe payloads built at start, each step on its own."""
        if self._limits is not None:
            try:
                self._limits.update(self._fail_limits, now)
            except Exception:
                log.exception("fail-safe limits", extra={"kv": {"event": "fail_safe_limits"}})
        try:
            if self._stop is None:
                self._start_stop(self._fail_stop, now)
            else:
                self._stop.send_now(self.bus, self._fail_stop, now)
        except Exception:
            log.exception("fail-safe stop", extra={"kv": {"event": "fail_safe_stop"}})

    def _linger(self, decision: Decision) -> None:
        """Hold the final frames ``linger_s`` with live counters, so that the receivers see
        the stop itself rather than a silent bus; then the caller stops the tasks."""
        end = self.clock() + self.linger_s
        while True:
            now = self.clock()
            if now >= end:
                return
            self.sleep(min(self.decision_period_s, end - now))
            try:
                self._publish(decision, max(self.clock(), self._t_core), first=False)
            except Exception:
                self._publish_raw_fail_safe(self.clock())
                return

    def close(self) -> None:
        """Stop every cyclic task (idempotent); ``run`` does it in its ``finally``."""
        cyclics: list[CyclicFrame | None] = [self._limits, self._stop]
        if self._status is not None:
            cyclics += self._status.pages
        for cyc in cyclics:
            if cyc is not None:
                stop_task(cyc.task)
        try:
            self.bus.stop_all_periodic_tasks()  # anything else started on our bus
        except Exception:
            log.exception("stop_all_periodic_tasks", extra={"kv": {"event": "stop_tasks"}})
        self._limits = self._stop = None
        self._status = None

    # --- after a decision -------------------------------------------------------------------

    def _after_decision(self, decision: Decision, now: float) -> None:
        self.stats.decisions += 1
        self.last_decision = decision
        for event in decision.events:
            level = logging.WARNING if event.kind in _WARNINGS else logging.INFO
            _log(
                level,
                event=event.kind.value,
                t_s=event.t_s,
                detail=event.detail,
                mode=decision.mode.name,
            )
            self._record(event.t_s, event.kind.value, event.detail, decision)
        if decision.mode is not self._mode:
            self._mode = decision.mode
            faults = " ".join(sorted(f"{f.message}:{f.kind.name}" for f in decision.faults))
            self.notifier.status(f"mode {decision.mode.name}; faults: {faults or 'none'}")
        self.notifier.keepalive(now)

    def _record(self, t_s: float, kind: str, detail: str, decision: Decision) -> None:
        if self.recorder is None:
            return
        limits = decision.limits
        self.recorder.event(
            t_s,
            t_s - self._wall_to_ours(),
            kind,
            detail,
            mode=decision.mode.name,
            stop=decision.stop.reason.name if decision.stop is not None else None,
            limits_pct=[getattr(limits, name) for name in _LIMIT_FIELDS],
            faults=sorted(f"{f.message} {f.kind.name}" for f in decision.faults),
            wb_fused=decision.status.wb_fused,
        )
