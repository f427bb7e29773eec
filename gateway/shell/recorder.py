"""The data recorder: every limit, stop and fault event with the frames around it.

What is kept: a ring buffer of the last ``pre_s`` seconds of received frames (5 s by
default). When an event arrives (a mode change, a fault raised or cleared, a stop, the
service's own shutdown or fail-safe), the ring's frames of the ``pre_s`` before it are
written, and every frame up to ``post_s`` after it (2 s); overlapping windows are merged,
no frame is written twice. Outside the windows nothing is written.

Files, in ``directory``, one pair per segment::

    crane-gateway-20240501T101500Z-p1234-000.log          candump -L lines
    crane-gateway-20240501T101500Z-p1234-000.events.jsonl one JSON object per event

The ``.log`` is exactly ``candump -L``: ``(1714558500.123456) can0 110#3B158C3C``, so
python-can's ``CanutilsLogReader`` (and so ``crane-gateway analyze`` and ``replay``) read
it back; it holds only frames the gateway *received*, never its own. The events live in
the sidecar (``CanutilsLogReader`` rejects comment lines): ``{"time": wall-clock s (the
log's clock), "t_s": the core's monotonic time, "kind", "detail", ...}``.

Never lose what is recorded: files are opened for append and never truncated; a segment
whose ``.log`` would exceed ``max_bytes`` (64 MiB) is closed and the next one opened, the
old one left as it is. Every batch is flushed to the OS as it is written (a crash of the
process loses at most the last ``flush_interval_s`` of frames still queued); events are
fsync'ed (with the directory when a segment is created), so they survive a power loss.
Old segments are never deleted here: retention is the operator's (docs/service.md).

Threads: ``frame`` and ``event`` are called from the service loop and only append to a
deque (no I/O, no formatting); a writer thread does the rest, so an fsync on slow flash
can never delay a decision. It wakes at once for an event, every ``flush_interval_s``
while a window is open (what it writes), and otherwise only every ``IDLE_S`` to trim the
pre-event ring: a wake-up of a thread is dear on a busy vCPU, and outside the windows
there is nothing to write. A failing disk is logged (rate-limited) and never raises
into the caller.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import re
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from gateway.errors import ConfigError

log = logging.getLogger("gateway.shell.recorder")

PRE_S = 5.0
POST_S = 2.0
MAX_BYTES = 64 * 1024 * 1024
FLUSH_INTERVAL_S = 0.05
#: Outside a window the writer wakes this often, only to move frames into the ring.
IDLE_S = 1.0
#: The inbox holds at most this many items (about 20 s at 9,000 frames/s) if the writer
#: falls behind; beyond that the oldest are dropped rather than memory exhausted.
INBOX_MAX = 200_000
_ERROR_LOG_INTERVAL_S = 60.0
_CHUNK = 512  # lines per write: the writer lets other threads run in between


@dataclass(frozen=True, slots=True)
class _Event:
    t_s: float  # monotonic (the core's time)
    wall_s: float  # the log's clock
    kind: str
    detail: str
    fields: dict[str, Any]


# A frame in the inbox and the ring: (monotonic s, wall-clock s, id, data, extended).
_Frame = tuple[float, float, int, bytes, bool]


def candump_line(
    wall_s: float, channel: str, arbitration_id: int, data: bytes, ext: bool = False
) -> str:
    """One ``candump -L`` line (with the newline): ``(seconds.micros) channel ID#DATA``,
    the time rounded to whole microseconds as integers (no float formatting in between:
    the same frames always give the same bytes)."""
    micros = round(wall_s * 1e6)
    stamp = f"{micros // 1_000_000}.{micros % 1_000_000:06d}"
    ident = f"{arbitration_id:08X}" if ext else f"{arbitration_id:03X}"
    return f"({stamp}) {channel} {ident}#{data.hex().upper()}\n"


def _safe_channel(channel: str) -> str:
    """A channel name that keeps the line's three fields apart (no blanks, no ``#``)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", channel) or "can0"


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [_json_safe(v) for v in value]
    return value


class Recorder:
    """Event-triggered recording of received frames (see the module docstring)."""

    def __init__(
        self,
        directory: str | Path,
        *,
        channel: str = "can0",
        pre_s: float = PRE_S,
        post_s: float = POST_S,
        max_bytes: int = MAX_BYTES,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        prefix: str = "crane-gateway",
    ) -> None:
        self.directory = Path(directory)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(str(directory), "", f"cannot create: {exc.strerror or exc}") from exc
        if not os.access(self.directory, os.W_OK | os.X_OK):
            raise ConfigError(str(directory), "", "not writable")
        self.channel = _safe_channel(channel)
        self.pre_s = pre_s
        self.post_s = post_s
        self.max_bytes = max_bytes
        self.flush_interval_s = flush_interval_s
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        self._stem = f"{prefix}-{stamp}-p{os.getpid()}"
        self._inbox: deque[_Frame | _Event] = deque(maxlen=INBOX_MAX)
        self._ring: deque[_Frame] = deque()
        self._post_until = -math.inf
        self._last_s = -math.inf  # the time of the last frame the writer took
        self._segment = -1
        self._log: TextIO | None = None
        self._events: TextIO | None = None
        self._log_bytes = 0
        self._needs_sync = False
        self._last_error_s = -math.inf
        self.paths: list[Path] = []  # every file written, in order
        self.frames_written = 0
        self.events_written = 0
        self.frames_dropped = 0  # lost to write errors
        self.write_errors = 0
        self._wake = threading.Event()
        self._closing = False
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()  # one drainer at a time

    # --- called from the service loop: cheap, no I/O --------------------------------------

    def frame(
        self, t_s: float, wall_s: float, arbitration_id: int, data: bytes, ext: bool = False
    ) -> None:
        """A received frame: ``t_s`` monotonic (the core's), ``wall_s`` the same instant on
        the wall clock (written to the log)."""
        self._inbox.append((t_s, wall_s, arbitration_id, data, ext))

    def event(self, t_s: float, wall_s: float, kind: str, detail: str = "", **fields: Any) -> None:
        """An event at ``t_s`` (monotonic): written to the sidecar with ``fields``, and the
        frames from ``pre_s`` before to ``post_s`` after it to the log."""
        self._inbox.append(_Event(t_s, wall_s, kind, detail, fields))
        self._wake.set()

    # --- the writer -------------------------------------------------------------------------

    def start(self) -> Recorder:
        """Start the writer thread (without it, ``drain`` and ``close`` do the writing)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        while not self._closing:
            in_window = self._last_s <= self._post_until  # the frames now are written
            self._wake.wait(self.flush_interval_s if in_window else IDLE_S)
            self._wake.clear()
            try:
                self.drain()
            except Exception:  # never let the writer die silently
                log.exception("recorder: unexpected error")

    def drain(self) -> None:
        """Process everything queued so far: ring, windows, writes, fsync on events."""
        with self._lock:
            self._drain()

    def _drain(self) -> None:
        inbox = self._inbox
        ring = self._ring
        lines: list[str] = []
        while inbox:
            item = inbox.popleft()
            if type(item) is tuple:
                t_s = self._last_s = item[0]
                if t_s <= self._post_until:
                    lines.append(self._line(item))
                else:
                    ring.append(item)
                    horizon = t_s - self.pre_s
                    while ring[0][0] < horizon:
                        ring.popleft()
                continue
            assert isinstance(item, _Event)
            start = item.t_s - self.pre_s
            lines.extend(self._line(f) for f in ring if f[0] >= start)
            ring.clear()  # written now, or older than the window
            self._write_lines(lines)
            lines = []
            self._write_event(item)
            self._post_until = max(self._post_until, item.t_s + self.post_s)
        self._write_lines(lines)
        if self._needs_sync:
            self._sync()

    def _line(self, f: _Frame) -> str:
        return candump_line(f[1], self.channel, f[2], f[3], f[4])

    def _write_lines(self, lines: list[str]) -> None:
        """Append ``lines`` in chunks, starting a new segment before one would outgrow
        ``max_bytes``. On an OS error the rest of this batch is dropped (and counted)."""
        i, total = 0, len(lines)
        while i < total:
            try:
                if self._log is None:
                    self._open_segment()
                assert self._log is not None
                room = self.max_bytes - self._log_bytes
                start, size = i, 0
                while i < total and i - start < _CHUNK:
                    n = len(lines[i])
                    if size + n > room and (i > start or self._log_bytes > 0):
                        break
                    size += n
                    i += 1
                if i > start:
                    self._log.write("".join(lines[start:i]))
                    self._log.flush()
                    self._log_bytes += size
                    self.frames_written += i - start
                if i < total and size + len(lines[i]) > room:
                    self._open_segment()
            except OSError as exc:
                self._error("log", exc)
                self.frames_dropped += total - i
                return
            if i < total:
                time.sleep(0)  # let the service loop take the GIL between chunks

    def _write_event(self, event: _Event) -> None:
        record = {"time": event.wall_s, "t_s": event.t_s, "kind": event.kind}
        record["detail"] = event.detail
        record.update(event.fields)
        text = json.dumps(_json_safe(record), separators=(",", ":")) + "\n"
        try:
            if self._events is None:
                self._open_segment()
            assert self._events is not None
            self._events.write(text)
            self._events.flush()
            self.events_written += 1
            self._needs_sync = True
        except OSError as exc:
            self._error("events", exc)

    def _open_segment(self) -> None:
        self._close_files()
        self._segment += 1
        base = self.directory / f"{self._stem}-{self._segment:03d}"
        log_path = base.with_name(base.name + ".log")
        events_path = base.with_name(base.name + ".events.jsonl")
        # "a": never truncate, even if a name came back (a restart within one second)
        self._log = open(log_path, "a", encoding="ascii", newline="\n")  # noqa: SIM115
        try:
            self._events = open(events_path, "a", encoding="utf-8", newline="\n")  # noqa: SIM115
        except OSError:
            self._discard_files()
            raise
        self._log_bytes = self._log.tell()
        self.paths += [log_path, events_path]
        self._needs_sync = True
        self._sync_directory()

    def _sync(self) -> None:
        for f in (self._log, self._events):
            if f is not None:
                try:
                    f.flush()
                    os.fsync(f.fileno())
                except OSError as exc:
                    self._error("fsync", exc)
        self._needs_sync = False

    def _sync_directory(self) -> None:
        try:
            fd = os.open(self.directory, os.O_RDONLY | os.O_DIRECTORY)
        except OSError:
            return
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)

    def _close_files(self) -> None:
        if self._log is not None or self._events is not None:
            self._sync()
        for f in (self._log, self._events):
            if f is not None:
                try:
                    f.close()
                except OSError as exc:
                    self._error("close", exc)
        self._log = self._events = None

    def _discard_files(self) -> None:
        """Close without syncing, ignoring errors (after a failed write)."""
        for f in (self._log, self._events):
            if f is not None:
                with contextlib.suppress(OSError):
                    f.close()
        self._log = self._events = None

    def _error(self, what: str, exc: OSError) -> None:
        self.write_errors += 1
        now = time.monotonic()
        if now - self._last_error_s >= _ERROR_LOG_INTERVAL_S:
            self._last_error_s = now
            log.error(
                "recorder error",
                extra={"kv": {"event": "recorder_error", "what": what, "error": str(exc)}},
            )
        if what in ("log", "events"):  # start afresh on the next write (new segment)
            self._discard_files()

    def close(self) -> None:
        """Stop the writer, write what is queued (a pending post-event window is cut
        short), fsync and close. Safe to call twice."""
        self._closing = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        with self._lock:
            self._drain()
            self._close_files()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
