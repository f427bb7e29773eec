"""Our cyclic frames on the bus: GatewayLimits, GatewayStop and the GatewayStatus pages as
cyclic tasks (``bus.send_periodic``) whose payload each decision replaces, with a live E2E
alive counter and CRC.

The shell, not the codec, numbers what it sends, so that the counter advances once per
*new* frame on the bus: two decisions between two transmissions never make the receiver
see a jump, and a period without a decision makes the task repeat its
frame unchanged (a repeat, which the valve controller ignores). With python-can's thread
the counter is set right before each transmission (exact); with the broadcast manager,
which cannot call back, it advances once the kernel has looped the frame with the current
counter back to us (i.e. it is on the bus), or, without such echoes, at most once per
transmit period; the status pages are numbered in the order the tasks will send them
(staggered by a third of their cycle, their send times re-anchored on the echoes). If
the loop stalls, the task repeats one frozen counter and the valve controller's counter
check stops the crane: a stalled gateway turns into a stop, never into stale permission.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Sequence

import can

from gateway.codec import Codec
from gateway.e2e import crc_from_register, data_id_register
from gateway.errors import DbcError

log = logging.getLogger("gateway.service")  # the service's log: one stream for the operator

#: Payloads per cyclic task remembered for its counter bookkeeping.
RECENT = 8
#: Payloads per ID remembered to recognise the kernel's echo of our own frames: enough for
#: tens of seconds, so that a loop that fell behind does not take its own echoes for a
#: spoofer (a latched SPOOFED_TX needs a restart).
ECHO_MEMORY = 4096
#: Predicted counters: a status page is not modified this soon after its predicted send,
#: which may still be pending (it would go out numbered for the send after).
PAGE_GUARD_S = 0.005
#: Echoed counters while our own frames have come back within this time. Once the kernel
#: echoes them, a missing echo means a send not done yet (a late broadcast manager) or a
#: loop behind the bus: the counter then waits, a repeat at worst, instead of advancing on
#: a guess, which skips a counter when the send was late (seen in the VM: a receiver
#: scores that as BAD_COUNTER). A loop that far behind is in FAULT by its inputs' ages.
ECHOED_FOR_S = 1.0
#: ``bus.send`` of the immediate GatewayStop blocks at most this long.
SEND_TIMEOUT_S = 0.005


def frame_message(frame_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, check=False)


class TxE2E:
    """Where a transmitted message's counter and CRC go (from the DBC), and how to set them."""

    def __init__(self, codec: Codec, name: str) -> None:
        tx = codec.tables.tx_check(name)
        signal = codec.database.get_message_by_name(name).get_signal_by_name("Counter")
        if (
            signal.byte_order != "little_endian"
            or signal.start % 8 + signal.length > 8
            or tx.crc_byte is None
            or tx.data_id is None
        ):
            raise DbcError(f"{name}: Counter must lie within one byte and the CRC be set")
        self.name = name
        self.frame_id = tx.frame_id
        self.period_s = tx.period_s
        self.byte = signal.start // 8
        self.shift = signal.start % 8
        self.mask = ((1 << signal.length) - 1) << self.shift
        self.modulo = 1 << signal.length
        self.crc_byte = tx.crc_byte
        self.register = data_id_register(tx.data_id)

    def stamp(self, data: bytes, counter: int) -> bytes:
        """``data`` with ``counter`` in the Counter field and a fresh CRC."""
        out = bytearray(data)
        i = self.byte
        out[i] = (out[i] & ~self.mask & 0xFF) | ((counter << self.shift) & self.mask)
        out[self.crc_byte] = crc_from_register(self.register, out, self.crc_byte)
        return bytes(out)


class RecentPayloads:
    """What we sent under one ID lately: a first-in first-out set (O(1) membership)."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: dict[bytes, None] = {}

    def append(self, data: bytes) -> None:
        items = self._items
        items.pop(data, None)
        items[data] = None
        if len(items) > self.size:
            del items[next(iter(items))]

    def __contains__(self, data: object) -> bool:
        return data in self._items


def thread_based(bus: object) -> bool:
    """True when ``bus.send_periodic`` is python-can's thread (no native cyclic sending),
    which can call us back before every transmission."""
    method = getattr(type(bus), "_send_periodic_internal", None)
    return method is can.BusABC._send_periodic_internal


class AliveCounter:
    """The alive counter of one message: the counter of the frame sent (or stamped) last.
    Shared by the tasks of a multi-page message."""

    __slots__ = ("lock", "value")

    def __init__(self, value: int = 0) -> None:
        self.value = value
        self.lock = threading.Lock()


class CyclicFrame:
    """One cyclic task of one frame, and how its alive counter advances.

    *Hooked* (python-can's thread-based task: the virtual bus and every interface without
    native cyclic sending): the task keeps one message object; the loop only hands over
    the new payload (``_pending``), and python-can's thread, right before each
    transmission, calls ``_on_send``, which copies a payload it has not taken yet into
    the message with the next counter. Exact: +1 per new decision sent, a repeat of the
    frame as it was if none came (and no window in which python-can could send a message
    we swapped in between its callback and its send, as with ``modify_data``).

    *Echoed* (SocketCAN's broadcast manager: nothing calls back, but the kernel loops each
    frame it sends back to our socket, ``observe``): the counter advances when the frame
    with the current one has been seen on the bus, else a new payload keeps it.
    *Predicted* (no echo seen for ``ECHOED_FOR_S``: another native implementation):
    the counter advances at most once per transmit period, the period's slot counted from
    ``(phase_s, phase_n)`` (send number ``phase_n`` went out at ``phase_s``).
    """

    def __init__(
        self,
        bus: can.BusABC,
        e2e: TxE2E,
        base: bytes,
        counter: int,
        now_s: float,
        seq: AliveCounter | None = None,
        seen: RecentPayloads | None = None,
    ) -> None:
        self.e2e = e2e
        self.period_s = e2e.period_s
        self.hooked = thread_based(bus)
        self.seq = seq if seq is not None else AliveCounter()
        self.seq.value = counter % e2e.modulo
        self.data = e2e.stamp(base, self.seq.value)
        # payloads of this task, and of every task of this message (``seen``, the
        # service's: it outlives the task, for echoes that come after a stop)
        self.recent: deque[bytes] = deque([self.data], maxlen=RECENT)
        self.sent = seen if seen is not None else RecentPayloads(ECHO_MEMORY)
        self.sent.append(self.data)
        msg = frame_message(e2e.frame_id, self.data)
        self._pending: tuple[bytes] = (base,)  # a new tuple per decision: identity counts
        self._taken = self._pending
        if self.hooked:
            self.task = bus.send_periodic(msg, self.period_s, modifier_callback=self._on_send)
        else:
            self.task = bus.send_periodic(msg, self.period_s)
        self.phase_s = now_s  # the task sends its first frame when it starts
        self.phase_n = 0
        self.slot: int | None = 0
        self.echo_s = -math.inf  # when the loop last handled an echo of our frame
        self.seen = False  # the frame with the current counter has come back

    @property
    def counter(self) -> int:
        return self.seq.value

    def _on_send(self, msg: can.Message) -> None:
        """python-can's cyclic thread, just before it sends ``msg`` (hooked mode)."""
        pending = self._pending
        if pending is self._taken:
            return  # no new decision since: the frame goes out again as it was
        self._taken = pending
        seq = self.seq
        with seq.lock:
            seq.value = (seq.value + 1) % self.e2e.modulo
            data = self.e2e.stamp(pending[0], seq.value)
        msg.data[:] = data
        self.data = data
        self.recent.append(data)
        self.sent.append(data)

    def slot_of(self, now_s: float) -> int:
        return self.phase_n + math.floor((now_s - self.phase_s) / self.period_s)

    def update(self, base: bytes, now_s: float, counter: int | None = None) -> None:
        """The payload of a new decision (``counter``: set by the caller, predicted mode)."""
        if self.hooked:  # python-can's thread takes it (and numbers it) at its next send
            self._pending = (base,)
            return
        if counter is None:
            slot = self.slot_of(now_s)
            echoed = now_s - self.echo_s <= ECHOED_FOR_S
            # echoed: the current counter is on the bus; predicted: a new transmit period
            advance = self.seen if echoed else slot != self.slot
            self.slot = slot
            if advance:
                self.seen = False
                self.seq.value = (self.seq.value + 1) % self.e2e.modulo
            counter = self.seq.value
        data = self.e2e.stamp(base, counter)
        if data != self.data:
            self.data = data
            self.recent.append(data)
            self.sent.append(data)
            self.task.modify_data(frame_message(self.e2e.frame_id, data))

    def send_now(self, bus: can.BusABC, base: bytes, now_s: float) -> None:
        """The next counter at once through ``bus.send``; the task carries on after it."""
        with self.seq.lock:
            self.seq.value = (self.seq.value + 1) % self.e2e.modulo
            data = self.e2e.stamp(base, self.seq.value)
        self.sent.append(data)
        bus.send(frame_message(self.e2e.frame_id, data), timeout=SEND_TIMEOUT_S)
        self.slot = None  # the task's next frame advances again (predicted,
        self.seen = True  # echoed; hooked: update hands over a new payload)
        self.update(base, now_s)

    def observe(self, t_s: float | None, data: bytes, now_s: float | None = None) -> None:
        """Our frame ``data`` came back, sent at bus time ``t_s`` (None: its stamp is not on
        our clock), handled by the loop at ``now_s`` (default ``t_s``): the current counter
        is on the bus if it is the current payload; re-anchor the slots on the real
        transmit time. Echoed mode holds while the loop keeps handling echoes, however far
        behind the bus it is: a loop seconds behind then repeats its counter, never skips."""
        handled = now_s if now_s is not None else t_s
        if handled is not None:
            self.echo_s = handled
        if data == self.data:
            self.seen = True
        if t_s is not None:
            self.phase_n += round((t_s - self.phase_s) / self.period_s)
            self.phase_s = t_s


class CyclicPages:
    """The multiplexed GatewayStatus: one cyclic task per page, staggered by period / n;
    the counter advances per frame across the pages. Hooked: one shared counter, stamped
    at each send. Predicted: each page's next frame is numbered by its place among the
    frames the tasks will send."""

    def __init__(
        self,
        bus: can.BusABC,
        e2e: TxE2E,
        bases: Sequence[bytes],
        clock: Callable[[], float],
        sleep: Callable[[float], None],
        seen: RecentPayloads | None = None,
    ) -> None:
        self.e2e = e2e
        self.period_s = e2e.period_s
        self.seq = AliveCounter()
        self.next_update_s = -math.inf  # the pages are re-encoded every period / n only
        self.pages: list[CyclicFrame] = []
        for i, base in enumerate(bases):
            if i:
                sleep(self.period_s / len(bases))
            with self.seq.lock:  # page i's first frame is frame i
                page = CyclicFrame(bus, e2e, base, i, clock(), self.seq, seen)
            self.pages.append(page)
        self.hooked = bool(self.pages) and self.pages[0].hooked

    def _sent_by(self, page: CyclicFrame, t_s: float) -> int:
        """How many frames ``page`` has sent at or before ``t_s``."""
        return max(0, page.phase_n + math.floor((t_s - page.phase_s) / self.period_s) + 1)

    def update(self, bases: Sequence[bytes], now_s: float) -> None:
        if self.hooked:
            for page, base in zip(self.pages, bases, strict=True):
                page.update(base, now_s)
            return
        period = self.period_s
        guard = min(PAGE_GUARD_S, period / 4)
        for j, page in enumerate(self.pages):
            k = page.slot_of(now_s) + 1  # the number of page j's next frame
            t_next = page.phase_s + (k - page.phase_n) * period
            if now_s - (t_next - period) < guard:
                continue  # its last send may be late: leave it, the next decision updates
            index = k + sum(self._sent_by(p, t_next) for p in self.pages if p is not page)
            page.update(bases[j], now_s, counter=index % self.e2e.modulo)


def stop_task(task: can.broadcastmanager.CyclicSendTaskABC) -> None:
    """Stop a cyclic task; for python-can's thread-based task also wait for its thread, so
    that nothing is sent after this returns."""
    try:
        task.stop()
    except Exception:
        log.exception("stopping a cyclic task", extra={"kv": {"event": "stop_task"}})
    thread = getattr(task, "thread", None)
    if thread is not None and thread.is_alive():
        thread.join(timeout=1.0)
