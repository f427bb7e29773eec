"""What the tests share: the paper's start pose, the crane's sensor nodes (frames through
the real DBC), a decision core fed by them on a virtual clock, and the service on
python-can's in-process ``virtual`` bus (another node listening, the sensor nodes in a
thread, the service in a thread)."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import can

from gateway.core.decide import GatewayCore
from gateway.core.latches import Decision, DecisionCore
from gateway.crane.joints import Joints
from gateway.crane.stability import CraneModel
from gateway.network.codec import Codec
from gateway.network.messages import ENCODER_SIGNAL, ENCODERS, OPERATOR, OUTRIGGERS, STOP
from gateway.network.values import RawFrame
from gateway.shell.bus import open_bus
from gateway.shell.cyclic import TxE2E
from gateway.shell.service import GatewayService
from gateway.study.paper import start_pose

#: The paper's start pose (Table 1): slew 135, inner 112, outer 139.8 deg, telescope 2.4 m.
PAPER_START: Joints = start_pose()
#: The sensors' cycle (the DBC's 10 ms).
PERIOD = 0.01
#: A codec of the gateway's node, for decoding and reading frames in tests.
GW = Codec()
#: How long a test waits for what must happen before it calls the wait a hang: far beyond
#: any machine's delay, so that a slow or loaded machine is never a failure.
PATIENCE_S = 30.0


class Sensors:
    """The encoder, load-cell and remote nodes; each message keeps its own alive counter."""

    def __init__(self, model: CraneModel, payload_kg: float = 560.0) -> None:
        self.model = model
        self.payload_kg = payload_kg
        self.tx = Codec()
        self.request = (0.0, 0.0, 0.0, 0.0)
        self.extension_m = 1.1

    def frames(self, q: Joints, skip: frozenset[str] = frozenset()) -> list[RawFrame]:
        st = self.model.evaluate(q, self.payload_kg)
        values = (
            math.degrees(q.slew) % 360,
            math.degrees(q.inner),
            math.degrees(q.outer),
            q.telescope,
        )
        out = [
            self.tx.encode_frame(name, {ENCODER_SIGNAL[name]: v, "Status": 1})
            for name, v in zip(ENCODERS, values, strict=True)
            if name not in skip
        ]
        for name, r in zip(OUTRIGGERS, st.reactions_n, strict=True):
            if name not in skip:
                out.append(
                    self.tx.encode_frame(
                        name, {"Reaction": r / 1e3, "Extension": self.extension_m, "Status": 1}
                    )
                )
        if OPERATOR not in skip:
            s, i, o, t = self.request
            out.append(
                self.tx.encode_frame(
                    OPERATOR,
                    {
                        "SlewRequest": s,
                        "InnerBoomRequest": i,
                        "OuterBoomRequest": o,
                        "TelescopeRequest": t,
                    },
                )
            )
        return out


class CoreRig:
    """A decision core (by default the gateway's) fed by the sensor nodes at their cycle,
    on a virtual clock: one decision per cycle, after its frames."""

    def __init__(
        self,
        model: CraneModel,
        payload_kg: float = 560.0,
        pose: Joints = PAPER_START,
        core: DecisionCore | None = None,
        t0: float = 0.0,
    ) -> None:
        self.model = model
        self.core = core if core is not None else GatewayCore(model, GW.tables)
        self.sensors = Sensors(model, payload_kg)
        self.pose = pose
        self.t = t0
        self.decisions: list[Decision] = []

    def feed(self, frames: Iterable[RawFrame]) -> None:
        for f in frames:
            self.core.receive(GW.decode(f.arbitration_id, f.data), self.t)

    def run(self, seconds: float, skip=frozenset(), mangle=None, extra=(), move=None) -> None:
        """``extra``: frames (or a function giving them) sent with every cycle's; ``move``:
        a function from the pose to the pose one cycle later."""
        for _ in range(round(seconds / PERIOD)):
            if move is not None:
                self.pose = move(self.pose)
            frames = self.sensors.frames(self.pose, skip)
            if mangle is not None:
                frames = [mangle(f) for f in frames]
            self.feed([*frames, *(extra() if callable(extra) else extra)])
            self.decisions.append(self.core.decide(self.t))
            self.t = round(self.t + PERIOD, 9)

    @property
    def last(self) -> Decision:
        return self.decisions[-1]

    def first_after(self, t0: float, predicate: Callable[[Decision], bool]) -> Decision | None:
        for d in self.decisions:
            if d.t_s >= t0 and predicate(d):
                return d
        return None


class Listener:
    """Another node on the channel: collects every frame, stamped with its send time on
    the monotonic clock."""

    def __init__(self, channel: str, interface: str = "virtual") -> None:
        self.bus = can.Bus(interface=interface, channel=channel)
        self.frames: list[can.Message] = []
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop:
            msg = self.bus.recv(0.005)
            if msg is not None:  # virtual: time.time() at send; SocketCAN: the kernel's
                msg.timestamp += time.monotonic() - time.time()
                self.frames.append(msg)

    def close(self) -> None:
        self._stop = True
        self._thread.join()
        self.bus.shutdown()

    def of(self, frame_id: int, since: float = -math.inf) -> list[can.Message]:
        return [m for m in self.frames if m.arbitration_id == frame_id and m.timestamp >= since]


class SensorNodes:
    """The encoder, load-cell and remote nodes at their 10 ms cycle, in a thread."""

    def __init__(
        self, channel: str, model, period_s: float = PERIOD, interface="virtual", pose=PAPER_START
    ) -> None:
        self.bus = can.Bus(interface=interface, channel=channel)
        self.sensors = Sensors(model)
        self.pose = pose
        self.period_s = period_s
        self.extra: list[tuple[int, bytes]] = []  # sent once with the next cycle
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> SensorNodes:
        self._thread.start()
        return self

    def _run(self) -> None:
        due = time.monotonic()
        while not self._stop:
            for f in self.sensors.frames(self.pose):
                self.bus.send(
                    can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False)
                )
            while self.extra:
                ident, data = self.extra.pop(0)
                self.bus.send(can.Message(arbitration_id=ident, data=data, is_extended_id=False))
            due += self.period_s
            time.sleep(max(0.0, due - time.monotonic()))

    def close(self) -> None:
        self._stop = True
        if self._thread.is_alive():
            self._thread.join()
        self.bus.shutdown()


class RunningService:
    """The service in a thread on its own virtual bus."""

    def __init__(self, channel: str, core, interface: str = "virtual", **kwargs) -> None:
        self.bus = open_bus(interface, channel)
        self.service = GatewayService(self.bus, core, GW, **kwargs)
        self.code: int | None = None
        self.error: BaseException | None = None
        self.stopped_at: float | None = None
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            self.code = self.service.run()
        except BaseException as exc:
            self.error = exc
        self.stopped_at = time.monotonic()

    def stop(self, timeout: float = PATIENCE_S) -> int | None:
        self.service.request_stop()
        return self.join(timeout)

    def join(self, timeout: float = PATIENCE_S) -> int | None:
        self._thread.join(timeout)
        assert not self._thread.is_alive(), "the service did not end"
        self.bus.shutdown()
        return self.code


def wait_for(predicate: Callable[[], object], what: str, timeout_s: float = PATIENCE_S) -> None:
    """Poll ``predicate`` until it holds (a test waits for an event, not for a time)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"never happened within {timeout_s:g} s: {what}")
        time.sleep(0.01)


def counter_of(message: str, data: bytes) -> int:
    """The alive counter of one of the gateway's frames, where the DBC puts it."""
    return TxE2E(GW, message).counter_of(data)


class ShippedLog:
    """What a recorded session holds, read straight from its frames: the truth a view of
    it is checked against (so a re-recorded session needs no test edits)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.messages = list(can.LogReader(str(path)))
        self.t0 = self.messages[0].timestamp

    @property
    def frames(self) -> int:
        return len(self.messages)

    @property
    def span_s(self) -> float:
        """From its first frame to its last."""
        return self.messages[-1].timestamp - self.t0

    def times_of(self, name: str) -> list[float]:
        """When it holds frames of message ``name``, s after its first frame."""
        frame_id = GW.database.get_message_by_name(name).frame_id
        return [m.timestamp - self.t0 for m in self.messages if m.arbitration_id == frame_id]

    def stops(self) -> list[tuple[float, str]]:
        """The gateway's stops: (its first GatewayStop frame, s; its reason), one for each
        run of frames with the same reason."""
        stops: list[tuple[float, str]] = []
        for msg in self.messages:
            decoded = GW.decode(msg.arbitration_id, msg.data)
            if decoded.message == STOP:
                reason = decoded.reading.reason.name
                if not stops or stops[-1][1] != reason:
                    stops.append((msg.timestamp - self.t0, reason))
        return stops
