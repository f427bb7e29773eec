"""The bench nodes in real time on a live bus, against a gateway running elsewhere.

The same nodes as the virtual-clock simulation (firmware_model/sim.py) without the
gateway: the encoder node, the load cells, the anemometer where the scenario asks for one,
the operator remote and the valve controller, whose watchdog now guards the crane against
the real gateway's frames. The clock is ``time.monotonic``; frames go out with
``bus.send`` the moment a node is due, received frames reach the nodes that listen to
them. The crane's true Wb is sampled as the task runs, so a verdict can be given:

A bench never passes what it did not see. Whatever the scenario expects, a run FAILs
unless the gateway's GatewayLimits arrived with a valid E2E CRC from the task's start on,
never further apart than the valve controller's watchdog allows (5 cycles of the DBC: 50
ms with the shipped one; plus the bench's own worst lateness, which is the bench's delay,
not the gateway's), and the true Wb stayed >= 0 (or ``wb_min_above``).

``[expect]`` keys of a scenario (gateway/study/scenario.py, ``EXPECT_KEYS``; any other is
refused when the file is read):

* ``wb_min_above``: the true Wb never below this;
* ``stop_within_ms``: a GatewayStop seen within this long after the first injected fault;
* ``done_within_s``: the task completed within this long after the operator began;
* ``max_stops``: at most this many GatewayStop events (a stop repeated cyclically counts
  once).

A scenario without ``[expect]`` is held to the defaults: the above, and the task either
completed or ended by a GatewayStop with a reason (not given up with nobody saying why).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import can
import numpy as np
from cantools.database.can import Database

from firmware_model.node import Node
from firmware_model.remote import TaskReport
from firmware_model.sim import SimConfig, bench_nodes
from gateway.crane.params import CraneParams
from gateway.network.codec import Codec, load_database
from gateway.network.messages import LIMITS, STOP
from gateway.network.values import RawFrame
from gateway.study.scenario import Scenario

#: GatewayStop frames closer than this many of its cycles (the DBC's) belong to one stop:
#: 0.1 s with the shipped DBC, N times that on a bus profile of N times longer cycles
STOP_GAP_CYCLES = 10
TASK_START_S = 1.0  # the remote starts the task this long after the nodes: limits by then


@dataclass
class LiveResult:
    duration_s: float
    frames_sent: int
    frames_received: int
    wb_min: float
    task: TaskReport
    stops_s: list[float] = field(default_factory=list)
    late_s: float = 0.0  # the worst lateness of a node behind its due time
    limits_s: list[float] = field(default_factory=list)  # GatewayLimits with a valid E2E
    limits_bad: int = 0  # GatewayLimits frames with a bad length or CRC
    stop_reasons: list[str] = field(default_factory=list)  # of each stop in stops_s
    # the longest allowed without a GatewayLimits: the valve controller's watchdog timeout
    watchdog_s: float = 0.05

    def limits_gap_s(self) -> float:
        """The longest time without a valid GatewayLimits, from the task's start (or the
        first frame, if earlier) to the end of the run; inf if none came."""
        if not self.limits_s:
            return math.inf
        times = [min(TASK_START_S, self.limits_s[0]), *self.limits_s, self.duration_s]
        return max(b - a for a, b in itertools.pairwise(times))

    def limits_problem(self) -> str | None:
        """Why the gateway's GatewayLimits were not seen at their cycle; None if they were."""
        if not self.limits_s:
            bad = f" ({self.limits_bad} with a bad E2E CRC)" if self.limits_bad else ""
            return f"no valid GatewayLimits received{bad}: no gateway seen on the bus"
        gap, allowed = self.limits_gap_s(), self.watchdog_s + self.late_s
        if self.limits_s[0] > TASK_START_S + allowed:
            return (
                f"the first valid GatewayLimits came at {self.limits_s[0]:.2f} s, after the "
                f"task began ({TASK_START_S:g} s)"
            )
        if gap > allowed:
            return (
                f"GatewayLimits not at their cycle: {gap * 1e3:.0f} ms without a valid one "
                f"(allowed {self.watchdog_s * 1e3:.0f} ms, the bench was "
                f"up to {self.late_s * 1e3:.0f} ms late)"
            )
        return None

    def verdict(self, scenario: Scenario, first_fault_s: float | None) -> tuple[bool, list[str]]:
        expect = dict(scenario.expect)
        reasons = []
        seen = self.limits_problem()
        if seen is not None:
            reasons.append(seen)
        if not expect:  # the defaults: the task ends, completed or stopped with a reason
            reasons.extend(self._default_task_problems())
        bound = expect.get("wb_min_above", 0.0)
        if not self.wb_min >= bound:
            reasons.append(f"true Wb fell to {self.wb_min:.4f} (expected >= {bound})")
        if "stop_within_ms" in expect:
            limit = expect["stop_within_ms"] / 1e3
            after = [
                t - first_fault_s
                for t in self.stops_s
                if first_fault_s is not None and t >= first_fault_s
            ]
            if first_fault_s is None:
                reasons.append("stop_within_ms given but the scenario injects no fault")
            elif not after or after[0] > limit:
                got = f"{after[0] * 1e3:.0f} ms" if after else "none"
                reasons.append(
                    f"GatewayStop after the fault: {got} (expected <= "
                    f"{expect['stop_within_ms']:.0f} ms)"
                )
        if "done_within_s" in expect:
            done = self.task.completed_s
            if done is None:
                reasons.append("the task was not completed")
            elif done > expect["done_within_s"]:
                reasons.append(
                    f"the task took {done:.2f} s (expected <= {expect['done_within_s']} s)"
                )
        if "max_stops" in expect and len(self.stops_s) > expect["max_stops"]:
            reasons.append(f"{len(self.stops_s)} stops (expected <= {expect['max_stops']:.0f})")
        return not reasons, reasons

    def _default_task_problems(self) -> list[str]:
        if self.task.completed_s is not None:
            return []
        reasoned = [r for r in self.stop_reasons if r not in ("NONE", "?")]
        if reasoned:
            return []
        ended = (
            f"given up at {self.task.given_up_s:.2f} s"
            if self.task.given_up_s is not None
            else "not finished when the run ended"
        )
        return [f"the task was {ended}, and no GatewayStop gave a reason"]


def run_live(
    scenario: Scenario,
    params: CraneParams,
    bus: can.BusABC,
    *,
    seed: int = 0,
    config: SimConfig | None = None,
    max_s: float = 120.0,
    tail_s: float = 1.0,
    database: Database | None = None,
    limits_gap_s: float | None = None,
) -> LiveResult:
    """Play the scenario's nodes on ``bus`` in real time until the task ends (+ tail).
    ``limits_gap_s``: the longest the run may go without a valid GatewayLimits (None: the
    valve controller's watchdog timeout); ``database``: the network's DBC (default: the
    shipped one)."""
    cfg = config or SimConfig()
    database = database or load_database()
    # the valve controller holds the crane to the real gateway's frames on the bus
    bench = bench_nodes(
        scenario,
        params,
        seed=seed,
        config=cfg,
        gateway_fitted=True,
        gateway_on_bench=False,
        database=database,
    )
    nodes, crane, remote = bench.nodes, bench.crane, bench.remote
    codec = Codec(database)
    stop_id, limits_id = codec.frame_id(STOP), codec.frame_id(LIMITS)
    stop_gap_s = STOP_GAP_CYCLES * database.get_message_by_name(STOP).cycle_time / 1000.0
    limits_s: list[float] = []
    limits_bad = 0
    stop_reasons: list[str] = []
    listeners: dict[int, list[Node]] = {}
    for node in nodes:
        for fid in node.rx_ids:
            listeners.setdefault(fid, []).append(node)
    sent = received = 0
    stops: list[float] = []
    late = 0.0
    last_stop_s = -math.inf
    t0 = time.monotonic()
    end_s = max_s

    def send(frames: list[RawFrame] | tuple[RawFrame, ...], t: float) -> None:
        nonlocal sent
        for f in frames:
            bus.send(
                can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False)
            )
            sent += 1
            # the bench's nodes hear each other as nodes on one bus do (the valve controller
            # the remote's OperatorRequest): the bus gives no sender its own frames back
            for node in listeners.get(f.arbitration_id, ()):
                send(node.on_frame(f, t), t)

    while True:
        now = time.monotonic() - t0
        if now >= end_s:
            break
        due = min(node.next_due_s() for node in nodes)
        msg = bus.recv(timeout=max(0.0, min(due - now, 0.005)))
        now = time.monotonic() - t0
        if msg is not None and not msg.is_error_frame:
            received += 1
            frame = RawFrame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id)
            if msg.arbitration_id == limits_id and not msg.is_extended_id:
                if codec.check_e2e(LIMITS, frame.data):
                    limits_s.append(now)
                else:
                    limits_bad += 1
            if msg.arbitration_id == stop_id:
                if now - last_stop_s > stop_gap_s:  # a new stop, not one held cyclically
                    stops.append(now)
                    stop_reasons.append(_stop_reason(codec, frame.data))
                last_stop_s = now
            for node in listeners.get(msg.arbitration_id, ()):
                send(node.on_frame(frame, now), now)
        crane.advance_to(now)
        for node in nodes:
            if node.next_due_s() <= now:
                late = max(late, now - node.next_due_s())
                send(node.step(now), now)
        report = remote.report
        if end_s == max_s and report.finished:
            done = report.completed_s if report.completed_s is not None else report.given_up_s
            end_s = min(max_s, max(now, (done or now) + tail_s))
    _, _, statics = crane.samples()
    wb = np.asarray(statics.wb)
    return LiveResult(
        time.monotonic() - t0,
        sent,
        received,
        float(wb.min()) if wb.size else math.nan,
        remote.report,
        stops,
        late,
        limits_s,
        limits_bad,
        stop_reasons,
        bench.valve.watchdog_timeout_s if limits_gap_s is None else limits_gap_s,
    )


def _stop_reason(codec: Codec, data: bytes) -> str:
    """The StopReason of a GatewayStop frame by name; "?" if the frame is no good."""
    if not codec.check_e2e(STOP, data):
        return "?"
    try:
        reason = codec.decode_signals(STOP, data, choices=True)["StopReason"]
    except (ValueError, KeyError):
        return "?"
    return str(reason)
