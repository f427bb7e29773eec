"""The bench nodes in real time on a live bus, against a gateway running elsewhere.

The same nodes as the virtual-clock simulation (firmware_model/sim.py) without the
gateway: the encoder node, the load cells, the anemometer where the scenario asks for one,
the operator remote and the valve controller, whose watchdog now guards the crane against
the real gateway's frames. The clock is ``time.monotonic``; frames go out with
``bus.send`` the moment a node is due, received frames reach the nodes that listen to
them. The crane's true Wb is sampled as the task runs, so a verdict can be given:

``[expect]`` keys of a scenario (all optional; none given: the true Wb must stay >= 0):

* ``wb_min_above``: the true Wb never below this;
* ``stop_within_ms``: a GatewayStop seen within this long after the first injected fault;
* ``done_within_s``: the task completed within this long after the operator began;
* ``max_stops``: at most this many GatewayStop events (a stop repeated cyclically counts
  once).
"""

from __future__ import annotations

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
from gateway.network.messages import STOP
from gateway.network.values import RawFrame
from gateway.study.scenario import Scenario

EXPECT_KEYS = ("wb_min_above", "stop_within_ms", "done_within_s", "max_stops")
STOP_GAP_S = 0.1  # GatewayStop frames closer than this belong to one stop


@dataclass
class LiveResult:
    duration_s: float
    frames_sent: int
    frames_received: int
    wb_min: float
    task: TaskReport
    stops_s: list[float] = field(default_factory=list)
    late_s: float = 0.0  # the worst lateness of a node behind its due time

    def verdict(self, scenario: Scenario, first_fault_s: float | None) -> tuple[bool, list[str]]:
        expect = dict(scenario.expect)
        unknown = set(expect) - set(EXPECT_KEYS)
        reasons = [f"unknown [expect] key {k!r}" for k in sorted(unknown)]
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
) -> LiveResult:
    """Play the scenario's nodes on ``bus`` in real time until the task ends (+ tail);
    ``database``: the network's DBC (default: the shipped one)."""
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
    stop_id = Codec(database).frame_id(STOP)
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
            if msg.arbitration_id == stop_id:
                if now - last_stop_s > STOP_GAP_S:  # a new stop, not one held cyclically
                    stops.append(now)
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
    )
