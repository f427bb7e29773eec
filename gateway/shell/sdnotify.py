"""sd_notify(3) by hand: tell systemd that the service is ready, alive, stopping.

The protocol is one AF_UNIX datagram per notification to the socket named in
``$NOTIFY_SOCKET``, holding newline-separated ``KEY=VALUE`` assignments (``READY=1``,
``WATCHDOG=1``, ``STOPPING=1``, ``STATUS=...``). A name starting with ``@`` is in the
abstract namespace (the ``@`` stands for a leading NUL byte). Without ``$NOTIFY_SOCKET``
(not started by systemd, or ``Type=`` other than notify) every call is a no-op.

The watchdog: with ``WatchdogSec=`` systemd sets ``$WATCHDOG_USEC`` (and ``$WATCHDOG_PID``,
which must be our PID); ``keepalive(now_s)`` sends ``WATCHDOG=1`` at most every half of
that interval, as sd_watchdog_enabled(3) recommends. The service calls it after every
decision, so a loop that stops deciding stops the pings and systemd restarts it.

Sending never blocks and never raises: the socket is non-blocking and an error (systemd
gone, queue full) only makes the call return False. Nothing here reads a clock; times are
arguments.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping


def _address(name: str) -> str | bytes:
    """The ``sendto`` address of a ``$NOTIFY_SOCKET`` value (``@name``: abstract)."""
    if name.startswith("@"):
        return b"\0" + name[1:].encode()
    return name


class SdNotifier:
    """A connection to systemd's notification socket (or to nothing)."""

    def __init__(self, socket_name: str | None, watchdog_usec: int | None = None) -> None:
        self.socket_name = socket_name or None
        self.watchdog_interval_s: float | None = (
            watchdog_usec / 2e6 if watchdog_usec and watchdog_usec > 0 else None
        )
        self._address: str | bytes | None = None
        self._sock: socket.socket | None = None
        self._last_ping_s: float | None = None
        if self.socket_name is not None:
            self._address = _address(self.socket_name)
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)

    @classmethod
    def from_environment(
        cls, environ: Mapping[str, str] | None = None, pid: int | None = None
    ) -> SdNotifier:
        """From ``$NOTIFY_SOCKET`` / ``$WATCHDOG_USEC`` / ``$WATCHDOG_PID`` (os.environ)."""
        env = os.environ if environ is None else environ
        pid = os.getpid() if pid is None else pid
        usec: int | None = None
        try:
            usec = int(env.get("WATCHDOG_USEC", "") or 0) or None
            watchdog_pid = env.get("WATCHDOG_PID")
            if watchdog_pid and int(watchdog_pid) != pid:
                usec = None  # the watchdog is meant for another process
        except ValueError:
            usec = None
        return cls(env.get("NOTIFY_SOCKET"), usec)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, *assignments: str) -> bool:
        """Send ``KEY=VALUE`` lines in one datagram; True when it was handed to the kernel."""
        if self._sock is None or self._address is None or not assignments:
            return False
        payload = "\n".join(assignments).encode("utf-8", "replace")
        try:
            self._sock.sendto(payload, self._address)
        except OSError:
            return False
        return True

    def ready(self, status: str | None = None) -> bool:
        """``READY=1`` (and a ``STATUS=`` line): startup finished."""
        return self.notify("READY=1", *([f"STATUS={_one_line(status)}"] if status else []))

    def stopping(self, status: str | None = None) -> bool:
        """``STOPPING=1``: the shutdown has begun."""
        return self.notify("STOPPING=1", *([f"STATUS={_one_line(status)}"] if status else []))

    def status(self, text: str) -> bool:
        """``STATUS=...``: a one-line state for ``systemctl status``."""
        return self.notify(f"STATUS={_one_line(text)}")

    def watchdog(self) -> bool:
        """``WATCHDOG=1`` now, whatever the interval."""
        return self.notify("WATCHDOG=1")

    def keepalive(self, now_s: float) -> bool:
        """``WATCHDOG=1`` if half the watchdog interval has passed since the last one
        (``now_s`` on any monotonic clock). True when a ping was sent."""
        interval = self.watchdog_interval_s
        if interval is None or self._sock is None:
            return False
        last = self._last_ping_s
        if last is not None and now_s - last < interval:
            return False
        self._last_ping_s = now_s
        return self.watchdog()

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _one_line(text: str) -> str:
    return " ".join(text.split())
