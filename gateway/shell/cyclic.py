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
import time
from collections import deque
from collections.abc import Callable
from enum import Enum

import can

from gateway.core.schedule import periods_since
from gateway.errors import DbcError
from gateway.network.codec import Codec
from gateway.network.e2e import crc_from_register, data_id_register

log = logging.getLogger("gateway.shell.service")  # the service's log: one stream for the operator

#: Payloads per cyclic task remembered for its counter bookkeeping.
RECENT = 8
#: Payloads per ID remembered to recognise the kernel's echo of our own frames: enough for
#: tens of seconds, so that a loop that fell behind does not take its own echoes for a
#: spoofer (a latched SPOOFED_TX needs a restart).
ECHO_MEMORY = 4096
#: Echoed counters while our own frames have come back within this time. Once the kernel
#: echoes them, a missing echo means a send not done yet (a late broadcast manager) or a
#: loop behind the bus: the counter then waits, a repeat at worst, instead of advancing on
#: a guess, which skips a counter when the send was late (seen in the VM: a receiver
#: scores that as BAD_COUNTER). A loop that far behind is in FAULT by its inputs' ages.
ECHOED_FOR_S = 1.0
#: The send phase is the earliest send seen over this many sends: a timer is late now and
#: then (a busy machine), never early, and a decision aimed at a late send's phase would
#: be late for every on-time send after it.
PHASE_WINDOW = 50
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

    def counter_of(self, data: bytes) -> int:
        """The alive counter in a payload of this message."""
        return (data[self.byte] & self.mask) >> self.shift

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


class CounterMode(Enum):
    """How a cyclic task's alive counter advances (module docstring), from what the bus
    offers: chosen when the task is made (``start_task``), ECHOED / PREDICTED by whether
    the kernel's echoes come back."""

    HOOKED = "hooked"  # python-can's thread calls us before each send: exact
    ECHOED = "echoed"  # a native task whose frames come back (SocketCAN's broadcast manager)
    PREDICTED = "predicted"  # a native task without echoes: at most once per period


def start_task(
    bus: can.BusABC,
    msg: can.Message,
    period_s: float,
    on_send: Callable[[can.Message], None],
    made: can.broadcastmanager.CyclicSendTaskABC | None = None,
) -> tuple[can.broadcastmanager.CyclicSendTaskABC, bool]:
    """(the started task, whether python-can's thread runs it and calls ``on_send`` before
    each transmission). Public python-can API only: a task made without starting it shows
    which kind the bus makes (SocketCAN would fall back to a thread, with a warning, if it
    were given the callback); ``made``: that task, made already by the caller."""
    task = made if made is not None else bus.send_periodic(msg, period_s, autostart=False)
    if isinstance(task, can.broadcastmanager.ThreadBasedCyclicSendTask):
        task.stop()  # never started: nothing was sent
        return bus.send_periodic(msg, period_s, modifier_callback=on_send), True
    task.start()  # type: ignore[attr-defined]  # autostart=False implies a restartable task
    return task, False


class AliveCounter:
    """The alive counter of one message: the counter of the frame sent (or stamped) last.
    Shared by the tasks of a multi-page message."""

    __slots__ = ("lock", "value")

    def __init__(self, value: int = 0) -> None:
        self.value = value
        self.lock = threading.Lock()


class CyclicFrame:
    """One cyclic task of one frame, and how its alive counter advances (``CounterMode``).

    HOOKED (python-can's thread-based task: the virtual bus and every interface without
    native cyclic sending): the task keeps one message object; the loop only hands over
    the new payload (``_pending``), and python-can's thread, right before each
    transmission, calls ``_on_send``, which copies a payload it has not taken yet into
    the message with the next counter. Exact: +1 per new decision sent, a repeat of the
    frame as it was if none came (and no window in which python-can could send a message
    we swapped in between its callback and its send, as with ``modify_data``).

    ECHOED (SocketCAN's broadcast manager: nothing calls back, but the kernel loops each
    frame it sends back to our socket, ``observe``): the counter advances when the frame
    with the current one has been seen on the bus, else a new payload keeps it.
    PREDICTED (no echo seen for ``ECHOED_FOR_S``: another native implementation): the
    counter advances at most once per transmit period.

    ``anchor`` = (t, n): send number n went out at t (monotonic s); the sends follow every
    period from there. The echoes (ECHOED) and the callback (HOOKED) re-anchor it on the
    real transmit times, so that ``next_send_after`` tells the loop when to have a new
    payload ready.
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
        clock: Callable[[], float] = time.monotonic,
        made: can.broadcastmanager.CyclicSendTaskABC | None = None,
    ) -> None:
        self.e2e = e2e
        self.period_s = e2e.period_s
        self.seq = seq if seq is not None else AliveCounter()
        self.seq.value = counter % e2e.modulo
        self.data = e2e.stamp(base, self.seq.value)
        # payloads of this task, and of every task of this message (``seen``, the
        # service's: it outlives the task, for echoes that come after a stop)
        self.recent: deque[bytes] = deque([self.data], maxlen=RECENT)
        self.sent = seen if seen is not None else RecentPayloads(ECHO_MEMORY)
        self.sent.append(self.data)
        self._clock = clock
        self._pending: tuple[bytes] = (base,)  # a new tuple per decision: identity counts
        self._taken = self._pending
        # the task sends its first frame when it starts; one tuple: the hook's thread
        # replaces it whole
        self.anchor: tuple[float, int] = (now_s, 0)
        self._phases: deque[float] = deque(maxlen=PHASE_WINDOW)  # send time - number * period
        self.slot: int | None = 0
        self.echo_s = -math.inf  # when the loop last handled an echo of our frame
        self.seen = False  # the frame with the current counter has come back
        msg = frame_message(e2e.frame_id, self.data)
        self.task, hooked = start_task(bus, msg, self.period_s, self._on_send, made)
        self._native_mode = None if hooked else CounterMode.PREDICTED

    @property
    def counter(self) -> int:
        return self.seq.value

    def mode(self, now_s: float) -> CounterMode:
        if self._native_mode is None:
            return CounterMode.HOOKED
        return CounterMode.ECHOED if now_s - self.echo_s <= ECHOED_FOR_S else CounterMode.PREDICTED

    def _seen_send(self, t_s: float, number: int) -> None:
        """Send ``number`` went out at ``t_s``: the anchor on the earliest phase of late."""
        phases = self._phases
        phases.append(t_s - number * self.period_s)
        self.anchor = (min(phases) + number * self.period_s, number)

    def _on_send(self, msg: can.Message) -> None:
        """python-can's cyclic thread, just before it sends ``msg`` (HOOKED)."""
        self._seen_send(self._clock(), self.anchor[1] + 1)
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
        """The number of the task's last send at or before ``now_s``, by its anchor."""
        t, n = self.anchor
        return n + periods_since(now_s, t, self.period_s)

    def next_send(self, t_s: float) -> tuple[float, int]:
        """(time, number) of the task's first send after ``t_s``."""
        t, n = self.anchor
        k = self.slot_of(t_s) + 1
        return t + (k - n) * self.period_s, k

    def next_send_after(self, t_s: float) -> float:
        return self.next_send(t_s)[0]

    def sent_current(self, now_s: float) -> bool:
        """Whether the current payload has gone out (HOOKED: taken by the thread; ECHOED:
        its echo seen; PREDICTED: a send slot passed since it was set)."""
        mode = self.mode(now_s)
        if mode is CounterMode.HOOKED:
            return self._pending is self._taken
        if mode is CounterMode.ECHOED:
            return self.seen
        return self.slot is None or self.slot_of(now_s) != self.slot

    def update(self, base: bytes, now_s: float, counter: int | None = None) -> None:
        """The payload of a new decision (``counter``: set by the caller, predicted mode)."""
        mode = self.mode(now_s)
        if mode is CounterMode.HOOKED:  # python-can's thread takes (and numbers) it next
            self._pending = (base,)
            return
        if counter is None:
            slot = self.slot_of(now_s)
            # echoed: the current counter is on the bus; predicted: a new transmit period
            advance = self.seen if mode is CounterMode.ECHOED else slot != self.slot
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
            self.task.modify_data(frame_message(self.e2e.frame_id, data))  # type: ignore[attr-defined]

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
        is on the bus if it is the current payload; re-anchor the sends on the real
        transmit time. Echoed mode holds while the loop keeps handling echoes, however far
        behind the bus it is: a loop seconds behind then repeats its counter, never skips."""
        handled = now_s if now_s is not None else t_s
        if handled is not None:
            self.echo_s = handled
        if data == self.data:
            self.seen = True
        if t_s is not None:
            t, n = self.anchor
            self._seen_send(t_s, n + round((t_s - t) / self.period_s))


class PageSequence:
    """The pages of a multiplexed message as one python-can thread-based task (HOOKED):
    ``send_periodic`` of the n page frames at ``period / n``, which sends them in turn
    (page j every period, a third of the cycle after page j - 1), and calls ``_on_send``
    right before each transmission. One thread numbers and sends every frame of the
    message, so the frames reach the bus in the order of their counters: a task per page
    would number in one thread and send in another, and a page's repeat would step the
    shared counter back (below).

    The counter is per frame of the message: a page whose new payload (``update``) has not
    been taken yet goes out with the next counter; one without a new payload goes out as
    it was, under the counter of the frame before it (a repeat, step 0: the receiver
    ignores it as it does a single-frame message's repeat; its old counter would be a step
    back, -(n - 1)). A stalled loop thus freezes the counter, as for every other message.

    ``anchor`` = (t, n): send number n (page n % count) went out at t; re-anchored by the
    callback, so that ``next_send`` tells the loop when each page sends next. Duck-types
    what the service asks of a ``CyclicFrame`` (``task``, ``e2e``, ``recent``,
    ``observe``)."""

    def __init__(
        self,
        bus: can.BusABC,
        e2e: TxE2E,
        bases: list[bytes],
        now_s: float,
        seen: RecentPayloads | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.e2e = e2e
        self.count = len(bases)
        self.period_s = e2e.period_s / self.count  # of the task: one frame each
        self.seq = AliveCounter(e2e.modulo - 1)  # the first frame gets 0
        self.recent: deque[bytes] = deque(maxlen=RECENT * self.count)
        self.sent = seen if seen is not None else RecentPayloads(ECHO_MEMORY)
        self._clock = clock
        # per page: a new tuple per decision (identity counts), and the one taken last
        self._pending: list[tuple[bytes]] = [(base,) for base in bases]
        self._taken: list[tuple[bytes] | None] = [None] * self.count
        self._data: list[bytes] = [e2e.stamp(base, 0) for base in bases]
        self._sends = 0  # callbacks so far: the number of the next send
        self.anchor: tuple[float, int] = (now_s, 0)  # send 0 (page 0) when the task starts
        self._phases: deque[float] = deque(maxlen=PHASE_WINDOW)
        msgs = [frame_message(e2e.frame_id, data) for data in self._data]
        self._page_of = {id(msg): j for j, msg in enumerate(msgs)}
        self.task = bus.send_periodic(msgs, self.period_s, modifier_callback=self._on_send)

    def _on_send(self, msg: can.Message) -> None:
        """python-can's cyclic thread, just before it sends ``msg`` (page j's frame)."""
        number, self._sends = self._sends, self._sends + 1
        phases = self._phases
        phases.append(self._clock() - number * self.period_s)
        self.anchor = (min(phases) + number * self.period_s, number)
        j = self._page_of[id(msg)]
        pending = self._pending[j]
        seq = self.seq
        with seq.lock:
            if pending is not self._taken[j]:  # a new frame: the next counter
                self._taken[j] = pending
                seq.value = (seq.value + 1) % self.e2e.modulo
            data = self.e2e.stamp(pending[0], seq.value)
        if data != self._data[j]:
            self._data[j] = data
            self.recent.append(data)
            self.sent.append(data)
        msg.data[:] = data

    def next_send(self, j: int, t_s: float) -> tuple[float, int]:
        """(time, number) of page j's first send after ``t_s``."""
        t, n = self.anchor
        last = n + periods_since(t_s, t, self.period_s)
        k = last + 1 + (j - (last + 1)) % self.count
        return t + (k - n) * self.period_s, k

    def update(self, j: int, base: bytes) -> None:
        """Page j's payload of a new decision: its next frame takes (and numbers) it."""
        self._pending[j] = (base,)

    def observe(self, t_s: float | None, data: bytes, now_s: float | None = None) -> None:
        """An echo of our frame: nothing to do, the callback numbers and anchors."""


class CyclicPages:
    """The multiplexed GatewayStatus, its pages staggered by period / n; the counter
    advances per frame across the pages. HOOKED (python-can's thread): one task sends
    the pages in turn (``PageSequence``), stamped at each send. Otherwise one cyclic task
    per page, each page's next frame numbered by its place among the frames the tasks
    will send.

    A page is encoded once per send of its own (``update``): by the last decision before
    it goes out, not by every decision (cantools' encode of three pages was most of what
    publishing a decision cost). Page 0 starts at once; the native tasks of page j with
    the first update from ``j period / n`` on (the loop never sleeps for the stagger);
    python-can's thread sends page j at ``j period / n`` with the payload of ``later``
    (the first decision's pages 1..n-1) unless an update came first."""

    def __init__(
        self,
        bus: can.BusABC,
        e2e: TxE2E,
        count: int,
        first: bytes,
        now_s: float,
        seen: RecentPayloads | None = None,
        clock: Callable[[], float] = time.monotonic,
        later: list[bytes] | None = None,
    ) -> None:
        self.e2e = e2e
        self.period_s = e2e.period_s
        self.seq = AliveCounter()
        self._bus, self._seen, self._clock = bus, seen, clock
        self._count, self._start_s = count, now_s
        self.pages: list[CyclicFrame | PageSequence] = []
        # the send each page's current payload was made for (by number): one update each
        self._made_for: list[int | None] = [None] * count
        self._until_s: float | None = None  # the last update's sends ended here
        self.sequence: PageSequence | None = None
        made = bus.send_periodic(
            frame_message(e2e.frame_id, e2e.stamp(first, 0)), self.period_s, autostart=False
        )
        if isinstance(made, can.broadcastmanager.ThreadBasedCyclicSendTask):
            made.stop()  # never started: nothing was sent
            bases = [first, *(later or [])]
            if len(bases) != count:
                raise ValueError(f"{e2e.name}: python-can's thread needs all {count} pages")
            self.sequence = PageSequence(bus, e2e, bases, now_s, seen, clock)
            self.pages.append(self.sequence)
            self._made_for = [0, *([None] * (count - 1))]  # page 0's first frame is send 0
            return
        self._start(first, now_s, made)

    def _start(
        self,
        base: bytes,
        now_s: float,
        made: can.broadcastmanager.CyclicSendTaskABC | None = None,
    ) -> None:
        """The next page's task; its first frame is frame j of the message."""
        j = len(self.pages)
        with self.seq.lock:
            page = CyclicFrame(
                self._bus, self.e2e, base, j, now_s, self.seq, self._seen, self._clock, made
            )
        self.pages.append(page)
        self._made_for[j] = page.slot_of(now_s)  # its first frame is this

    def _sent_by(self, page: CyclicFrame, t_s: float) -> int:
        """How many frames ``page`` has sent at or before ``t_s``."""
        return max(0, page.slot_of(t_s) + 1)

    def _lead(self, now_s: float, lead_s: float) -> float:
        """``lead_s`` and how late this update came after the sends the last one was for:
        the next decision will likely be as late. A decision leaves the pages that send
        after the next decision's send to it; a loop late by more than the margin (a slow
        VM: its sleep and drain) starts that one after them, and none would make their
        payload: with the pages' period a multiple of the decisions', the same page then
        falls into that gap send after send, its frame frozen for seconds."""
        until, end = self._until_s, now_s + lead_s
        if math.isfinite(end):
            self._until_s = end  # the next decision's send, where it should come
            if until is not None:
                return lead_s + max(0.0, now_s - until)
        return lead_s

    def _missed(self, j: int, k: int, step: int) -> bool:
        """Whether page j's send before its next (``k``) went out without a payload made
        for it (a loop later than ``_lead`` foresaw): then the page gets one now, for send
        k, which a later decision may still remake (``_made_for`` = the missed send)."""
        made = self._made_for[j]
        if made is None or made >= k - step:
            return False
        self._made_for[j] = k - step
        return True

    def update(self, encode: Callable[[int], bytes], now_s: float, lead_s: float) -> None:
        """New payloads (``encode(page)``) for the pages that send within ``lead_s`` (the
        time to the next decision's send, see ``_lead``) and have none for that send yet,
        or whose last send had none (``_missed``); a page whose stagger time has come
        starts."""
        lead_s = self._lead(now_s, lead_s)
        sequence = self.sequence
        if sequence is not None:
            for j in range(self._count):
                t_next, k = sequence.next_send(j, now_s)
                if self._made_for[j] == k:
                    continue
                if t_next - now_s <= lead_s:
                    self._made_for[j] = k
                elif not self._missed(j, k, self._count):
                    continue
                sequence.update(j, encode(j))
            return
        while len(self.pages) < self._count:
            j = len(self.pages)
            if now_s < self._start_s + j * self.period_s / self._count:
                break
            self._start(encode(j), now_s)
        pages = [p for p in self.pages if isinstance(p, CyclicFrame)]
        for j, page in enumerate(pages):
            t_next, k = page.next_send(now_s)  # k: the number of page j's next frame
            if self._made_for[j] == k:
                continue
            if t_next - now_s <= lead_s:
                self._made_for[j] = k
            elif not self._missed(j, k, 1):
                continue  # a later decision is closer to this page's send
            index = k + sum(self._sent_by(p, t_next) for p in pages if p is not page)
            page.update(encode(j), now_s, counter=index % self.e2e.modulo)

    def refresh(self, encode: Callable[[int], bytes], now_s: float) -> None:
        """Every page now, whatever their sends (the final frames of a shutdown)."""
        self._made_for = [None] * self._count
        self.update(encode, now_s, math.inf)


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
