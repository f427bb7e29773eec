"""The bench in virtual time: every node of the crane's bus, optionally the gateway, one
discrete-event loop, as fast as the machine allows.

``simulate(scenario, params, closed_loop=True, seed=0)`` builds the crane (its motion and
true statics) and the nodes (encoder node, four load cells, the anemometer when ``[truth]
wind_m_s`` or a WindSpeed fault asks for it, the operator remote, the valve controller
and, in closed loop, the gateway core), then jumps from one due time to the next: a node's
timer, or the end of the frame on the bus (``VirtualBus``: arbitration by ID, worst-case
frame length at the DBC baud rate). Before a node runs at time t the crane is moved to t,
so every sensor reads the crane where it is (a frame's reception needs no crane: no node
reads it on receipt); the true Wb series is the crane's pose resampled every
``sample_s`` (1 ms) and evaluated in one batch at the end. The run ends ``tail_s`` after
the operator finished (task done or given up), or at ``max_duration_s``.

Open loop (``closed_loop=False``): no gateway fitted; the valve controller's watchdog is
off and the requests pass unlimited (else it would stop everything). The recorded session
then is what a crane without the gateway does, and can be fed to ``analyze``.

``gateway_core`` (closed loop): builds the decision core instead of ``GatewayCore``,
``gateway_core(model, tables)`` (``firmware_model.gateway_node.CoreFactory``), e.g. the
baseline limiter of ``firmware_model.baseline``.

Same scenario, parameters, seed and configuration: the same frames at the same times.
"""

from __future__ import annotations

import heapq
import math
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from cantools.database.can import Database

from firmware_model.crane import SAMPLE_S, CraneMotion
from firmware_model.gateway_node import CoreFactory, GatewayNode
from firmware_model.injection import check_fault
from firmware_model.node import Node
from firmware_model.remote import OperatorRemote, RemoteConfig, TaskReport
from firmware_model.sensors import Anemometer, EncoderNode, LoadCellNode, SensorConfig
from firmware_model.valves import ValveConfig, ValveController
from firmware_model.virtual_bus import DEFAULT_BITRATE, BusFrame, VirtualBus
from gateway.core.decide import GatewayCore
from gateway.core.latches import Decision, Event, EventKind
from gateway.crane.params import STABILISER, CraneParams, load_params
from gateway.crane.stability import AXES, CraneModel
from gateway.errors import ConfigError, DbcError
from gateway.network.codec import GATEWAY_NODE, Codec, load_database
from gateway.network.messages import OPERATOR, VALVES, WIND
from gateway.network.values import Mode
from gateway.study.scenario import FaultInjection, Scenario
from gateway.study.trajectory import schedule

#: Fixed start offsets of the nodes' cycles (s): unsynchronised nodes, so their frames do
#: not all queue for the bus at one instant.
PHASES_S: dict[str, float] = {
    "EncoderNode": 0.0,
    "LoadCell1": 0.0013,
    "LoadCell2": 0.0037,
    "LoadCell3": 0.0061,
    "LoadCell4": 0.0089,
    "Remote": 0.0021,
    "ValveController": 0.0043,
    "Anemometer": 0.0071,
    "Gateway": 0.0052,
}


@dataclass(frozen=True)
class SimConfig:
    sensors: SensorConfig = field(default_factory=SensorConfig)
    valves: ValveConfig = field(default_factory=ValveConfig)
    remote: RemoteConfig = field(default_factory=RemoteConfig)
    gateway_start_s: float = 0.0  # the gateway service starts (closed loop)
    tail_s: float = 1.0  # run on this long after the operator finished
    max_duration_s: float | None = None  # None: 3 x the planned duration + give-up + 10 s
    sample_s: float = SAMPLE_S


@dataclass
class SimResult:
    """A recorded session and what happened in it. Times in s from the bus start."""

    scenario: str
    closed_loop: bool
    seed: int
    frames: list[BusFrame]
    duration_s: float
    t_s: np.ndarray  # crane samples (every sample_s)
    true_joints: np.ndarray  # (N, 4): slew (unwrapped), inner, outer rad; telescope m
    true_wb: np.ndarray
    true_min_reaction_n: np.ndarray
    true_axis: np.ndarray  # 0..3 = k1..k4
    tipped_s: float | None  # the true CoG left the support contour
    task: TaskReport
    decisions: list[Decision]
    gateway_events: list[Event]
    valve_events: list[tuple[float, str]]
    truth_payload_kg: float
    bus_load: float  # share of the time the bus carried frames
    wall_s: float
    cpu_s: float  # process time of the run (less sensitive to a busy machine than wall_s)
    nodes: dict[str, object] = field(default_factory=dict, repr=False)  # by node name

    @property
    def wb_min(self) -> float:
        return float(self.true_wb.min()) if self.true_wb.size else math.nan

    @property
    def t_wb_min_s(self) -> float:
        return float(self.t_s[int(np.argmin(self.true_wb))]) if self.true_wb.size else math.nan

    @property
    def stops(self) -> list[tuple[float, str]]:
        """(t, reason) of every GatewayStop event."""
        return [(e.t_s, e.detail) for e in self.gateway_events if e.kind is EventKind.STOP]

    @property
    def limit_time_s(self) -> float:
        """How long the gateway's mode was LIMITING (s)."""
        total, since = 0.0, None
        for d in self.decisions:
            if d.mode is Mode.LIMITING and since is None:
                since = d.t_s
            elif d.mode is not Mode.LIMITING and since is not None:
                total += d.t_s - since
                since = None
        if since is not None:
            total += self.duration_s - since
        return total

    @property
    def speed_x(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.duration_s / self.wall_s if self.wall_s > 0 else math.inf

    def frames_by_message(self, codec: Codec | None = None) -> dict[str, int]:
        codec = codec or Codec()
        counts = Counter(f.frame.arbitration_id for f in self.frames)
        return {codec.message_name(i) or f"0x{i:03X}": n for i, n in sorted(counts.items())}

    def summary(self) -> dict[str, object]:
        """Plain data (JSON-ready)."""
        i = int(np.argmin(self.true_wb)) if self.true_wb.size else 0
        return {
            "scenario": self.scenario,
            "closed_loop": self.closed_loop,
            "seed": self.seed,
            "frames": len(self.frames),
            "duration_s": self.duration_s,
            "truth_payload_kg": self.truth_payload_kg,
            "wb_true": {
                "min": self.wb_min,
                "t_s": self.t_wb_min_s,
                "axis": AXES[int(self.true_axis[i])] if self.true_axis.size else None,
            },
            "tipped_s": self.tipped_s,
            "stops": [{"t_s": t, "reason": r} for t, r in self.stops],
            "limit_time_s": self.limit_time_s,
            "task": {
                "completed_s": self.task.completed_s,
                "given_up_s": self.task.given_up_s,
                "given_up_moves": list(self.task.given_up_moves),
                "releases": [{"t_s": t, "why": w} for t, w in self.task.releases],
            },
            "valve_watchdog": [{"t_s": t, "change": c} for t, c in self.valve_events],
            "bus_load": self.bus_load,
            "wall_s": self.wall_s,
            "speed_x": self.speed_x,
        }


def _faults_by_message(
    scenario: Scenario, codec: Codec, senders: Mapping[str, str], closed_loop: bool
) -> dict[str, list[FaultInjection]]:
    out: dict[str, list[FaultInjection]] = {}
    for i, fault in enumerate(scenario.faults):
        where = f"fault[{i}].message"
        try:
            codec.frame_id(fault.message)
        except DbcError:
            raise ConfigError(
                scenario.source, where, f"{fault.message!r} is not a message of the DBC"
            ) from None
        if fault.message not in senders:
            why = "in closed loop only (--closed-loop)" if not closed_loop else "by no node"
            raise ConfigError(scenario.source, where, f"{fault.message} is sent {why}")
        problem = check_fault(codec, fault)
        if problem is not None:
            raise ConfigError(scenario.source, f"fault[{i}]", problem)
        out.setdefault(fault.message, []).append(fault)
    return out


@dataclass
class BenchNodes:
    """The crane's other nodes, built for one scenario (the gateway not among them)."""

    nodes: list[Node]
    crane: CraneMotion
    remote: OperatorRemote
    valve: ValveController
    faults: dict[str, list[FaultInjection]]


def crane_for(scenario: Scenario, params: CraneParams) -> CraneParams:
    """The crane a scenario runs on: the parameter file's, with the anemometer fitted when
    the scenario gives a wind or a WindSpeed fault (the gateway in the loop is configured
    for the same crane)."""
    wind = "wind_m_s" in scenario.truth or any(f.message == WIND for f in scenario.faults)
    return replace(params, anemometer=True) if wind and not params.anemometer else params


def bench_nodes(
    scenario: Scenario,
    params: CraneParams,
    *,
    seed: int,
    config: SimConfig,
    gateway_fitted: bool,
    gateway_on_bench: bool,
    database: Database | None = None,
) -> BenchNodes:
    """Encoder node, load cells, anemometer (where asked for), remote, valve controller and
    the crane's motion. ``gateway_fitted``: the valve controller holds the crane to a
    gateway's limits (watchdog on); ``gateway_on_bench``: the gateway is one of the bench's
    nodes, so faults may be injected into its messages too."""
    cfg = config
    database = database or load_database()
    shared = Codec(database)  # decoding only (stateless); each sender keeps its counter

    wind = scenario.truth.get("wind_m_s")
    has_wind = crane_for(scenario, params).anemometer
    # which bench node sends which message: the DBC's senders, for the nodes on this bench
    on_bench = {"Remote", "ValveController", "EncoderNode", *(f"LoadCell{i}" for i in range(1, 5))}
    if has_wind:
        on_bench.add("Anemometer")
    if gateway_on_bench:
        on_bench.add(GATEWAY_NODE)
    senders = {
        m.name: m.senders[0] for m in database.messages if m.senders and m.senders[0] in on_bench
    }
    faults = _faults_by_message(scenario, shared, senders, gateway_on_bench)

    valve = ValveController(
        Codec(database),
        gateway_fitted=gateway_fitted,
        faults=faults.get(VALVES, ()),
        config=cfg.valves,
        phase_s=PHASES_S["ValveController"],
    )
    crane = CraneMotion(params, scenario, valve, cfg.sample_s)
    nodes: list[Node] = [
        EncoderNode(
            Codec(database),
            crane,
            seed=seed,
            faults=faults,
            config=cfg.sensors,
            phase_s=PHASES_S["EncoderNode"],
        ),
    ]
    for i in range(4):
        beam = params.support_kinds[i] == STABILISER  # tyres have no beam: Extension 0
        nodes.append(
            LoadCellNode(
                Codec(database),
                crane,
                i,
                extension_m=params.gateway.outrigger_full_extension_m if beam else 0.0,
                seed=seed,
                faults=faults,
                config=cfg.sensors,
                phase_s=PHASES_S[f"LoadCell{i + 1}"],
            )
        )
    if has_wind:
        nodes.append(
            Anemometer(
                Codec(database),
                wind or 0.0,
                seed=seed,
                faults=faults,
                config=cfg.sensors,
                phase_s=PHASES_S["Anemometer"],
            )
        )
    remote = OperatorRemote(
        Codec(database),
        crane,
        scenario,
        faults=faults.get(OPERATOR, ()),
        config=cfg.remote,
        phase_s=PHASES_S["Remote"],
    )
    nodes += [remote, valve]
    return BenchNodes(nodes, crane, remote, valve, faults)


def planned_duration_s(scenario: Scenario, params: CraneParams) -> float:
    """The moves at full drive speed, back to back (the paper's time base)."""
    plan = schedule(scenario.moves, scenario.drive_speeds(params))
    return max((m.end_s for m in plan), default=0.0)


def simulate(
    scenario: Scenario,
    params: CraneParams | None = None,
    *,
    closed_loop: bool = True,
    seed: int = 0,
    config: SimConfig | None = None,
    gateway_core: CoreFactory | None = None,
    database: Database | None = None,
) -> SimResult:
    """Run ``scenario`` on the bench models (see the module docstring); ``database``: the
    network's DBC (default: the shipped one), whose cycle times every node keeps."""
    wall0, cpu0 = time.perf_counter(), time.process_time()
    params = crane_for(scenario, params or load_params())
    cfg = config or SimConfig()
    database = database or load_database()
    bench = bench_nodes(
        scenario,
        params,
        seed=seed,
        config=cfg,
        gateway_fitted=closed_loop,
        gateway_on_bench=closed_loop,
        database=database,
    )
    nodes, crane, remote, valve, faults = (
        bench.nodes,
        bench.crane,
        bench.remote,
        bench.valve,
        bench.faults,
    )
    gateway: GatewayNode | None = None
    if closed_loop:
        gateway = GatewayNode(
            Codec(database),
            CraneModel(params),
            faults=faults,
            start_s=cfg.gateway_start_s + PHASES_S["Gateway"],
            core_factory=gateway_core or GatewayCore,
        )
        nodes.append(gateway)

    max_s = cfg.max_duration_s
    if max_s is None:
        max_s = (
            cfg.remote.start_s
            + 3.0 * planned_duration_s(scenario, params)
            + cfg.remote.give_up_s
            + 10.0
        )
    baudrate = database.dbc.attributes.get("Baudrate") if database.dbc else None
    bus = VirtualBus(int(baudrate.value) if baudrate is not None else DEFAULT_BITRATE)
    frames, end_s = _run(nodes, crane, remote.report, bus, max_s, cfg.tail_s)

    t_s, joints, statics = crane.samples()
    outside = np.flatnonzero(statics.axis_distance_m.min(axis=1) < 0.0)
    decisions = gateway.decisions if gateway is not None else []
    return SimResult(
        scenario=scenario.name,
        closed_loop=closed_loop,
        seed=seed,
        frames=frames,
        duration_s=end_s,
        t_s=t_s,
        true_joints=joints,
        true_wb=np.asarray(statics.wb),
        true_min_reaction_n=statics.reactions_n.min(axis=1),
        true_axis=np.asarray(statics.governing_axis, dtype=int),
        tipped_s=float(t_s[outside[0]]) if outside.size else None,
        task=remote.report,
        decisions=decisions,
        gateway_events=[e for d in decisions for e in d.events],
        valve_events=valve.events,
        truth_payload_kg=crane.payload_kg,
        bus_load=bus.busy_s / end_s if end_s > 0 else 0.0,
        wall_s=time.perf_counter() - wall0,
        cpu_s=time.process_time() - cpu0,
        nodes={node.name: node for node in nodes},
    )


def _run(
    nodes: Sequence[Node],
    crane: CraneMotion,
    report: TaskReport,
    bus: VirtualBus,
    max_s: float,
    tail_s: float,
) -> tuple[list[BusFrame], float]:
    """The discrete-event loop. Returns the recorded frames and the end time."""
    heap = [(node.next_due_s(), i) for i, node in enumerate(nodes)]
    heapq.heapify(heap)
    names = [node.name for node in nodes]
    listeners = [
        [(j, node) for j, node in enumerate(nodes) if node.rx_ids and fid in node.rx_ids]
        for fid in range(0x800)
    ]
    frames: list[BusFrame] = []
    record = frames.append
    advance = crane.advance_to
    end_s = max_s
    t = 0.0
    while True:
        t_node = heap[0][0]
        t_bus = bus.done_s
        t = min(t_node, t_bus)
        if t > end_s:
            t = end_s
            break
        if t_bus <= t_node:  # a frame ends: no node reads the crane on receipt
            frame, sender = bus.finish()
            record(BusFrame(t, frame, names[sender]))
            for j, node in listeners[frame.arbitration_id]:
                if j != sender:
                    answer = node.on_frame(frame, t)
                    if answer:
                        bus.submit(answer, j, t)
        else:
            advance(t)  # the sensors and the operator see the crane where it is now
            _, i = heapq.heappop(heap)
            out = nodes[i].step(t)
            if out:
                bus.submit(out, i, t)
            heapq.heappush(heap, (nodes[i].next_due_s(), i))
        if bus.idle and bus.has_pending and heap[0][0] > t:
            bus.start(t)
        if end_s == max_s and report.finished:
            done = report.completed_s if report.completed_s is not None else report.given_up_s
            end_s = min(max_s, max(t, done + tail_s))  # type: ignore[operator]
    crane.advance_to(t)
    return frames, t
