"""A CAN bus between two processes with SocketCAN's kernel side modelled: the gateway's
benchmark runs the real service against a generator process on it (tools/bench.py
gateway), on a machine whose kernel has no CAN.

``PipeBus``: a connected AF_UNIX SOCK_SEQPACKET socket behind a small ``BusABC``, one
datagram per frame, one ``recv`` syscall per frame as with SocketCAN; received frames carry
the sender's wall-clock time, as SocketCAN's kernel stamps do. ``KernelPipeBus`` adds what
SocketCAN does in the kernel, done by the other process (``PipeKernel``, over a second
socket pair): the receive filters (a frame we do not accept never reaches our socket,
never wakes us) and the broadcast manager (``send_periodic`` without a Python thread: the
other process sends each cyclic frame every period, takes ``modify_data`` without
restarting the timer, and loops each frame back to us with ``is_rx`` False). So the
service runs its SocketCAN path: native cyclic tasks whose counters advance on their
echoes.
"""

from __future__ import annotations

import contextlib
import select
import socket
import struct
import threading
import time
from collections.abc import Sequence
from typing import Any

import can

#: One frame on a pipe: wall-clock send time (s), standard ID, length (| LOCAL: sent from
#: this host), payload.
FRAME = struct.Struct("<dHB8s")
LOCAL = 0x80  # SocketCAN's MSG_DONTROUTE: python-can's Message.is_rx False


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
            stamp, ident, flags, data = FRAME.unpack(self._sock.recv(64))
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
        self._sock.send(FRAME.pack(time.time(), msg.arbitration_id, len(data), data))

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
        if duration is not None or modifier_callback is not None:
            raise NotImplementedError("KernelPipeBus: tasks without end or callback only")
        self._tasks += 1
        task = KernelTask(self._control, self._tasks, msgs, period)
        if autostart:
            task.start()
        return task

    def shutdown(self) -> None:
        super().shutdown()
        self._control.close()


class KernelTask(
    can.broadcastmanager.ModifiableCyclicTaskABC, can.broadcastmanager.RestartableCyclicTaskABC
):
    """A broadcast-manager task of KernelPipeBus: set up (started), modified and deleted by
    one control datagram each, as SocketCAN's TX_SETUP / TX_DELETE."""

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

    def start(self) -> None:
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


class PipeKernel:
    """The other process's side of KernelPipeBus: filters what goes to the gateway, runs its
    cyclic tasks (each frame goes on the bus, ``on_bus``, and is looped back to it).

    One thread, which takes the control datagrams without blocking just before each send
    it makes: SocketCAN's kernel applies a TX_SETUP inside the sender's ``sendmsg`` and
    wakes nobody, so a ``modify_data`` must not wake a thread of ours either (on this
    vCPU a cross-process wake-up cost 140 us, billed to the gateway's send)."""

    def __init__(self, control: socket.socket, sock: socket.socket, on_bus: Any) -> None:
        self.accept: frozenset[int] | None = None
        self.looped_back = self.loop_lost = 0
        self.late_s: list[float] = []  # per cyclic send: how late after its due time
        self._control, self._sock, self._on_bus = control, sock, on_bus
        self._tasks: dict[int, list[Any]] = {}  # task -> [due (monotonic), period, ID, data]
        self._done = threading.Event()
        self.gateway_gone = threading.Event()  # its bus shut down: the control socket closed
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def delivers(self, ident: int) -> bool:
        return self.accept is None or ident in self.accept

    def _take_control(self) -> None:
        """Every control datagram waiting, in order (TX_SETUP, TX_DELETE, filters)."""
        while True:
            try:
                raw = self._control.recv(4096, socket.MSG_DONTWAIT)
            except BlockingIOError:
                return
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
                if op == b"S":  # TX_SETUP with STARTTIMER: the first frame at once
                    self._tasks[task] = [time.monotonic(), period, ident, data[:dlc]]
                elif op == b"M" and task in self._tasks:  # the timer runs on
                    self._tasks[task][2:] = [ident, data[:dlc]]
                elif op == b"X":
                    self._tasks.pop(task, None)

    def _run(self) -> None:
        pack = FRAME.pack
        while not self._done.is_set() and not self.gateway_gone.is_set():
            self._take_control()
            now = time.monotonic()
            due: list[tuple[int, bytes]] = []
            wake = now + 0.001  # new tasks and filters are taken within a millisecond
            for entry in self._tasks.values():
                if entry[0] <= now:
                    due.append((entry[2], entry[3]))
                    self.late_s.append(now - entry[0])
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
        self._thread.join(1.0)
