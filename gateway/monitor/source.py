"""Where the monitor's frames come from, and the feed the views read (the shell).

Two sources, one decode path: a live bus read in batches on its own thread
(``BusReader``), or a recorded session played in time (``LogPlayer``, ``--speed``). Both
hand batches of ``can.Message`` to ``Feed.take``, which decodes them with
``Codec.decode`` outside the lock and folds them into the ``MonitorState`` under it, so a
view taking a snapshot waits for one batch at most, and the reader never waits for a
view: the views poll at their own rate (TUI 10 Hz, stream 20 Hz), whatever the bus rate.

Clocks: a live bus stamps frames on the wall clock (SocketCAN's kernel and python-can's
virtual bus do), so frame times and "now" are ``time.time()``; a stamp more than
``CLOCK_TOLERANCE_S`` off is on a device's clock and the receive time is used instead. A
log runs on its own time: ``LogClock`` maps the wall clock onto the log's (times the
speed), stops while paused and holds at the last frame when the log is over.

Nothing here sends: the monitor only ever calls ``recv`` on its bus.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import can

from gateway.crane.params import CraneParams
from gateway.monitor.state import (
    COG_X,
    COG_Z,
    MIN_REACTION,
    PAYLOAD,
    WB_FUSED,
    WB_MEASURED,
    WB_MODEL,
    MessageInfo,
    MonitorConfig,
    MonitorState,
    Snapshot,
)
from gateway.network.codec import TIMEOUT_PERIODS, Codec
from gateway.network.messages import STATUS, STOP

#: A frame stamp further than this from the wall clock is on another clock.
CLOCK_TOLERANCE_S = 1.0
#: At most this many frames are folded in under one lock (9,000 frames/s: 10 ms' worth).
MAX_BATCH = 100
#: How long a reader waits in one ``recv`` before it looks whether it should stop.
POLL_S = 0.1

_NO_VALUE_SIGNALS = (WB_FUSED, WB_MODEL, WB_MEASURED, MIN_REACTION, COG_X, COG_Z, PAYLOAD)


def build_config(codec: Codec, params: CraneParams) -> MonitorConfig:
    """The model's fixed inputs from the DBC and the crane parameter file."""
    messages = sorted(codec.database.messages, key=lambda m: m.frame_id)
    rx = {check.message: check for check in codec.tables.rx}
    tx = {check.message: check for check in codec.tables.tx}
    infos = []
    for m in messages:
        if m.is_extended_frame:
            continue
        check = rx.get(m.name) or tx.get(m.name)
        cyclic = check.cyclic if check is not None else bool(m.cycle_time)
        required = rx[m.name].required if m.name in rx else cyclic
        timeout = TIMEOUT_PERIODS * (m.cycle_time or 0) / 1000.0
        infos.append(
            MessageInfo(m.name, m.senders[0] if m.senders else "", timeout, cyclic, required)
        )
    status = codec.database.get_message_by_name(STATUS)
    no_value = {
        s.name: float(s.minimum)
        for s in status.signals
        if s.name in _NO_VALUE_SIGNALS and s.minimum is not None
    }
    stop = codec.tables.tx_check(STOP)
    return MonitorConfig(
        messages=tuple(infos),
        crane=params,
        wb_stop=params.gateway.wb_stop,
        stop_timeout_s=TIMEOUT_PERIODS * stop.period_s,
        no_value=no_value,
    )


@dataclass(frozen=True, slots=True)
class Playback:
    """Where the frames come from and how far it got (shown in the views' header)."""

    kind: str  # "bus" or "log"
    name: str  # "interface channel" or the log's path
    speed: float | None = None  # log playback speed
    until_s: float | None = None  # log playback stops there (s from the first frame)
    paused: bool = False
    ended: bool = False  # the log is over (the view holds its last state)
    broke: str | None = None  # why reading stopped early (a log's parse error, bus error)

    def as_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "name": self.name,
            "speed": self.speed,
            "until_s": self.until_s,
            "paused": self.paused,
            "ended": self.ended,
            "broke": self.broke,
        }


class Feed:
    """The state model behind a lock, with the clock of its frames: what the views read."""

    def __init__(
        self,
        state: MonitorState,
        codec: Codec,
        playback: Playback,
        clock: Callable[[], float],
    ) -> None:
        self.state = state
        self._decode = codec.decode
        self._lock = threading.Lock()
        self.playback = playback
        self.clock = clock
        #: called after each batch with (frames so far, the batch's bus times): the bench
        self.on_batch: Callable[[int, list[float]], None] | None = None

    def take(self, messages: list[can.Message], times: list[float]) -> None:
        """Decode a batch (outside the lock) and fold it in (under it)."""
        decode = self._decode
        frames = [decode(m.arbitration_id, m.data, m.is_extended_id) for m in messages]
        with self._lock:
            take = self.state.take
            for frame, t in zip(frames, times, strict=True):
                take(frame, t)
            count = self.state.frames
        if self.on_batch is not None:
            self.on_batch(count, times)

    def set_playback(self, **changes: Any) -> None:
        with self._lock:
            self.playback = replace(self.playback, **changes)

    def view(self) -> tuple[Snapshot, Playback]:
        """The snapshot now, and the playback state."""
        now = self.clock()
        with self._lock:
            return self.state.snapshot(now), self.playback

    def as_json(self) -> dict[str, Any]:
        """One message of the stream (snapshot.schema.json)."""
        snapshot, playback = self.view()
        return {"source": playback.as_json(), **snapshot.as_json()}


# --- live bus ----------------------------------------------------------------------------------


def bus_time(stamp: float | None, now: float) -> float:
    """A frame's time on the wall clock: its own stamp where that is on the wall clock."""
    if stamp and abs(stamp - now) <= CLOCK_TOLERANCE_S:
        return min(stamp, now)
    return now


class BusReader:
    """Reads a bus on its own thread: block for one frame, then take what is queued (up to
    ``MAX_BATCH``) and fold it in as one batch. Never sends."""

    def __init__(self, bus: can.BusABC, feed: Feed) -> None:
        self.bus = bus
        self.feed = feed
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="monitor-bus", daemon=True)

    def start(self) -> BusReader:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)

    def _run(self) -> None:
        recv = self.bus.recv
        wall = time.time
        while not self._stop.is_set():
            try:
                msg = recv(POLL_S)
                if msg is None:
                    continue
                batch = [msg]
                while len(batch) < MAX_BATCH and (msg := recv(0.0)) is not None:
                    batch.append(msg)
            except Exception as exc:  # a backend's own error, whatever its type: shown
                self.feed.set_playback(broke=f"bus: {type(exc).__name__}: {exc}")
                return
            now = wall()
            batch = [m for m in batch if not (m.is_error_frame or m.is_remote_frame)]
            self.feed.take(batch, [bus_time(m.timestamp, now) for m in batch])


# --- recorded session --------------------------------------------------------------------------


class LogClock:
    """The log's time as it plays: ``origin + (monotonic - start) x speed``; frozen while
    paused and once held (the log is over)."""

    def __init__(self, speed: float, monotonic: Callable[[], float] = time.monotonic) -> None:
        self.speed = speed
        self._mono = monotonic
        self._lock = threading.Lock()
        self._origin: float | None = None  # log time at _start
        self._start = 0.0
        self._held: float | None = None

    def start(self, log_t: float) -> None:
        with self._lock:
            self._origin, self._start, self._held = log_t, self._mono(), None

    def __call__(self) -> float:
        with self._lock:
            if self._held is not None:
                return self._held
            if self._origin is None:
                return -math.inf
            return self._origin + (self._mono() - self._start) * self.speed

    def hold(self, log_t: float | None = None) -> None:
        """Freeze at ``log_t`` (default: now)."""
        now = self()
        with self._lock:
            self._held = now if log_t is None else log_t

    def release(self) -> None:
        """Run on from where it was held."""
        now = self()
        with self._lock:
            self._origin, self._start, self._held = now, self._mono(), None


class LogPlayer:
    """Plays a recorded session's messages into the feed in time (``LogClock``): every frame
    that is due goes in as one batch, then the player sleeps until the next is due.
    ``until_s`` (from the first frame) stops there and holds the view."""

    def __init__(
        self,
        messages: Iterator[can.Message],
        feed: Feed,
        clock: LogClock,
        until_s: float | None = None,
        on_end: Callable[[], None] | None = None,
    ) -> None:
        self.messages = messages
        self.feed = feed
        self.clock = clock
        self.until_s = until_s
        self.on_end = on_end
        self._stop = threading.Event()
        self._paused = False
        self._thread = threading.Thread(target=self._run, name="monitor-log", daemon=True)

    def start(self) -> LogPlayer:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    @property
    def ended(self) -> bool:
        return self.feed.playback.ended

    def toggle_pause(self) -> bool:
        """Pause or resume; returns True when now paused (nothing to do once ended)."""
        if self.feed.playback.ended:
            return False
        self._paused = not self._paused
        if self._paused:
            self.clock.hold()
        else:
            self.clock.release()
        self.feed.set_playback(paused=self._paused)
        return self._paused

    def _wait_until(self, log_t: float) -> bool:
        """Sleep until the clock reaches ``log_t``; False when told to stop."""
        while not self._stop.is_set():
            ahead = log_t - self.clock()
            if ahead <= 0:
                return True
            self._stop.wait(min(ahead / self.clock.speed, 0.05))
        return False

    def _run(self) -> None:
        batch: list[can.Message] = []
        first: float | None = None
        last: float | None = None
        broke = None
        end_t: float | None = None
        try:
            for msg in self.messages:
                t = msg.timestamp
                if first is None:
                    first = t
                    self.clock.start(t)
                if self.until_s is not None and t - first > self.until_s:
                    end_t = first + self.until_s
                    break
                if t > self.clock() or len(batch) >= MAX_BATCH:
                    due, batch = batch, []
                    self._flush(due)
                    if not self._wait_until(t):
                        return
                batch.append(msg)
                last = t
            due, batch = batch, []
            self._flush(due)
        except Exception as exc:  # a parse error (or any other): stop there, say where
            broke = f"{type(exc).__name__}: {exc}"
            with contextlib.suppress(Exception):
                self._flush(batch)  # what was read before the break
        # whatever happened, the view learns that the log is over (never a silent hang)
        self.clock.hold(last if end_t is None else end_t)
        self.feed.set_playback(ended=True, paused=False, broke=broke)
        if self.on_end is not None:
            self.on_end()

    def _flush(self, batch: list[can.Message]) -> None:
        if batch:
            self.feed.take(batch, [m.timestamp for m in batch])
