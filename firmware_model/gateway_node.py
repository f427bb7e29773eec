"""The gateway under test inside the bench's loop: ``gateway.core.decide.GatewayCore`` and the
least shell that drives it the way the service would.

* every received frame: ``Codec.decode`` -> ``GatewayCore.receive``;
* ``decide`` on the service's schedule (gateway/core/schedule.py): ``decision_margin_s``
  before each GatewayLimits cycle (10 ms), with every frame received until then; then
  GatewayLimits from that decision at the cycle;
* GatewayStop: at once when a decision brings a "stop" event, then every cycle while the
  decision's ``stop`` is set;
* GatewayStatus: its three pages back to back every 50 ms.

Frames are encoded by ``Codec.encode_output`` and go through a ``Sender`` each, so a
scenario's ``[[fault]]`` on a gateway message (e.g. GatewayLimits ``bad_crc``) tests the
valve controller's watchdog.

``core_factory(model, tables)`` builds the decision core (default ``GatewayCore``); any
object with the same ``receive(decoded, now_s) -> bool`` and ``decide(now_s) -> Decision``
can stand in, e.g. the baseline limiter of ``firmware_model.baseline``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from firmware_model.injection import Sender
from firmware_model.node import TIME_EPS_S, Cycle
from gateway.core.decide import GatewayCore
from gateway.core.latches import Decision, DecisionCore
from gateway.core.schedule import Schedule
from gateway.crane.params import GATEWAY_DEFAULTS
from gateway.crane.stability import CraneModel
from gateway.network.codec import Codec
from gateway.network.messages import LIMITS, STATUS, STOP
from gateway.network.validation import NetworkTables
from gateway.network.values import RawFrame
from gateway.study.scenario import FaultInjection

#: Builds a decision core from the gateway's crane model and the network tables.
CoreFactory = Callable[[CraneModel, NetworkTables], DecisionCore]


class GatewayNode:
    name = "Gateway"

    def __init__(
        self,
        codec: Codec,
        model: CraneModel,
        *,
        faults: Mapping[str, Sequence[FaultInjection]] | None = None,
        start_s: float = 0.0,
        core_factory: CoreFactory = GatewayCore,
        decision_margin_s: float = GATEWAY_DEFAULTS["decision_margin_s"],
    ) -> None:
        faults = faults or {}
        self.codec = codec
        self.core = core_factory(model, codec.tables)
        self.start_s = start_s
        self.rx_ids = frozenset(check.frame_id for check in codec.tables.rx)
        self.senders = {
            name: Sender(codec, name, faults.get(name, ())) for name in (LIMITS, STOP, STATUS)
        }
        limits_s = self.senders[LIMITS].cycle_s
        self._limits = Cycle(limits_s, start_s)
        self._status = Cycle(self.senders[STATUS].cycle_s, start_s)
        self.schedule = Schedule(limits_s, decision_margin_s, start_s)
        self._next_decision_s = start_s  # the first decision as the service starts
        self.decision: Decision | None = None
        self.decisions: list[Decision] = []
        self._stop_sent_s: float | None = None

    def next_due_s(self) -> float:
        return min(self._next_decision_s, self._limits.next_s, self._status.next_s)

    def on_frame(self, frame: RawFrame, t_s: float) -> list[RawFrame]:
        if t_s >= self.start_s:
            decoded = self.codec.decode(frame.arbitration_id, frame.data, frame.is_extended_id)
            self.core.receive(decoded, t_s)
        return []

    def _decide(self, t_s: float) -> list[RawFrame]:
        decision = self.core.decide(t_s)
        self.decision = decision
        self.decisions.append(decision)
        self._next_decision_s = self.schedule.next_decision_after(t_s)
        if decision.stop is not None and decision.starts_stop:
            return self._send(t_s, STOP, decision.stop)
        return []

    def _send(self, t_s: float, name: str, output) -> list[RawFrame]:
        sender = self.senders[name]
        frames = []
        for frame in self.codec.encode_output(output):
            out = sender.relay(t_s, frame)
            if out is not None:
                frames.append(out)
        if name == STOP:
            self._stop_sent_s = t_s
        return frames

    def step(self, t_s: float) -> list[RawFrame]:
        frames: list[RawFrame] = []
        if t_s >= self._next_decision_s - TIME_EPS_S:
            frames += self._decide(t_s)
        if self._limits.is_due(t_s):
            self._limits.advance(t_s)
            decision = self.decision
            assert decision is not None
            frames += self._send(t_s, LIMITS, decision.limits)
            stop_sent_now = self._stop_sent_s is not None and abs(self._stop_sent_s - t_s) < (
                TIME_EPS_S
            )
            if decision.stop is not None and not stop_sent_now:
                frames += self._send(t_s, STOP, decision.stop)
        if self._status.is_due(t_s):
            self._status.advance(t_s)
            if self.decision is not None:
                frames += self._send(t_s, STATUS, self.decision.status)
        return frames
