"""The operator's radio remote: a scenario's moves played as a person would play them.

The moves run in order; a move with ``parallel = true`` joins the previous one's group,
and a group's levers are worked together. For each joint of the group the operator
pushes the lever toward the target (the start pose plus the deltas so far) at 100 %,
easing off over the last ``approach_s`` of full-speed travel (never below
``min_lever_pct``), and lets go once the joint is within its tolerance or has passed
the target. The operator watches the crane, not the gateway: the position is the true
one, so a move the gateway limits simply takes longer.

Like a person:

* GatewayStop received (valid CRC): all levers neutral for ``release_s`` (and until the
  stop frames have ended), then carry on with the task;
* a lever held over while the joint does not move (a limit at 0 %, a tripped valve
  watchdog) for ``stall_s``: let go for ``release_s`` and try again;
* no progress toward the group's targets for ``give_up_s``: give the task up (levers
  neutral to the end); ``TaskReport`` says when and at which move.

``OperatorRequest`` goes out at its DBC cycle (20 ms), signed % of full speed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from firmware_model.crane import CraneMotion
from firmware_model.injection import Sender
from firmware_model.node import Cycle
from gateway.crane.joints import JOINTS, ROTARY_JOINTS, to_si
from gateway.network.codec import Codec
from gateway.network.messages import OPERATOR, STOP
from gateway.network.values import RawFrame
from gateway.study.scenario import FaultInjection, Scenario

_SIGNALS = ("SlewRequest", "InnerBoomRequest", "OuterBoomRequest", "TelescopeRequest")


@dataclass(frozen=True)
class RemoteConfig:
    start_s: float = 1.0  # the operator begins the task (the nodes are up by then)
    approach_s: float = 0.3  # ease off within this many seconds of full-speed travel
    min_lever_pct: float = 5.0
    tolerance_deg: float = 0.1
    tolerance_m: float = 0.005
    release_s: float = 1.0  # levers neutral after a GatewayStop or a stalled crane
    stall_s: float = 0.5
    give_up_s: float = 10.0
    pause_s: float = 0.0  # between two groups of moves


@dataclass
class TaskReport:
    """How the operator's task went. Times in s of the simulation."""

    groups: int
    group_done_s: list[float] = field(default_factory=list)
    completed_s: float | None = None
    given_up_s: float | None = None
    given_up_group: int | None = None  # index of the group (of moves) given up
    given_up_moves: tuple[int, ...] = ()  # indices into the scenario's moves
    releases: list[tuple[float, str]] = field(default_factory=list)  # (t, "stop"|"stalled")

    @property
    def finished(self) -> bool:
        return self.completed_s is not None or self.given_up_s is not None


@dataclass(frozen=True)
class _Group:
    moves: tuple[int, ...]  # indices into scenario.moves
    joints: tuple[int, ...]
    targets: tuple[float, ...]


def task_groups(scenario: Scenario) -> list[_Group]:
    """The scenario's moves as groups worked together, with absolute targets."""
    pose = list(scenario.initial.as_tuple())
    groups: list[list[tuple[int, int, float]]] = []
    for i, move in enumerate(scenario.moves):
        j = JOINTS.index(move.joint)
        pose[j] += move.delta
        if move.parallel and groups:
            groups[-1].append((i, j, pose[j]))
        else:
            groups.append([(i, j, pose[j])])
    out = []
    for g in groups:
        last: dict[int, float] = {}
        for _, j, target in g:
            last[j] = target  # two parallel moves of one joint: the later target holds
        out.append(_Group(tuple(i for i, _, _ in g), tuple(last), tuple(last.values())))
    return out


class OperatorRemote:
    """The remote control (DBC node Remote)."""

    name = "Remote"

    def __init__(
        self,
        codec: Codec,
        crane: CraneMotion,
        scenario: Scenario,
        *,
        faults: Sequence[FaultInjection] = (),
        config: RemoteConfig | None = None,
        phase_s: float = 0.0,
    ) -> None:
        self.codec = codec
        self.crane = crane
        self.config = config or RemoteConfig()
        self.sender = Sender(codec, OPERATOR, faults)
        self._cycle = Cycle(self.sender.cycle_s, phase_s)
        self._id_stop = codec.frame_id(STOP)
        self.rx_ids = frozenset({self._id_stop})
        self.groups = task_groups(scenario)
        self.speeds = crane.speeds
        cfg = self.config
        self.tolerance = tuple(
            to_si(j, cfg.tolerance_deg) if j in ROTARY_JOINTS else cfg.tolerance_m for j in JOINTS
        )
        self.report = TaskReport(len(self.groups))
        self.levers = (0, 0, 0, 0)
        self._group = 0
        self._group_start_s: float | None = None
        self._sign: dict[int, float] = {}
        self._done: set[int] = set()
        self._release_until: float | None = None
        self._stop_s: float | None = None
        self._still_since = 0.0
        self._still_pos: tuple[float, ...] = ()
        self._best = math.inf
        self._progress_s = 0.0
        if not self.groups:
            self.report.completed_s = cfg.start_s

    # -- bus side ----------------------------------------------------------------------------

    def next_due_s(self) -> float:
        return self._cycle.next_s

    def on_frame(self, frame: RawFrame, t_s: float) -> tuple:
        if frame.arbitration_id == self._id_stop and self.codec.check_e2e(STOP, frame.data):
            self._stop_s = t_s
            if self._release_until is None and self._working(t_s):
                self._release(t_s, "stop")
        return ()

    def step(self, t_s: float) -> list[RawFrame]:
        self._cycle.advance(t_s)
        self.levers = self._decide(t_s)
        frame = self.sender.emit(t_s, dict(zip(_SIGNALS, self.levers, strict=True)))
        return [frame] if frame is not None else []

    # -- the operator ------------------------------------------------------------------------

    def _working(self, t_s: float) -> bool:
        return t_s >= self.config.start_s and not self.report.finished

    def _release(self, t_s: float, why: str) -> None:
        self._release_until = t_s + self.config.release_s
        self.report.releases.append((t_s, why))

    def _decide(self, t_s: float) -> tuple[int, int, int, int]:
        cfg = self.config
        if not self._working(t_s):
            return (0, 0, 0, 0)
        if self._group_start_s is None:
            self._begin_group(t_s)
        if self._release_until is not None:
            stop_ended = self._stop_s is None or t_s - self._stop_s > 0.05
            if t_s < self._release_until or not stop_ended:
                self._check_progress(t_s)
                return (0, 0, 0, 0)
            self._release_until = None
            self._still_since, self._still_pos = t_s, tuple(self.crane.position)
        if self._group_start_s is not None and t_s < self._group_start_s:
            return (0, 0, 0, 0)  # the pause between groups
        levers = self._group_levers()
        while not any(levers):  # the group is done
            self.report.group_done_s.append(t_s)
            self._group += 1
            if self._group >= len(self.groups):
                self.report.completed_s = t_s
                return (0, 0, 0, 0)
            self._begin_group(t_s + cfg.pause_s)
            if cfg.pause_s > 0:
                return (0, 0, 0, 0)
            levers = self._group_levers()
        self._check_progress(t_s)
        if self.report.given_up_s is not None:
            return (0, 0, 0, 0)
        self._check_stall(t_s, levers)
        if self._release_until is not None:
            return (0, 0, 0, 0)
        return levers

    def _begin_group(self, t_s: float) -> None:
        group = self.groups[self._group]
        pos = self.crane.position
        self._group_start_s = t_s
        self._sign = {
            j: math.copysign(1.0, tgt - pos[j])
            for j, tgt in zip(group.joints, group.targets, strict=True)
        }
        self._done = set()
        self._best = math.inf
        self._progress_s = t_s
        self._still_since, self._still_pos = t_s, tuple(pos)

    def _group_levers(self) -> tuple[int, int, int, int]:
        cfg = self.config
        group = self.groups[self._group]
        pos = self.crane.position
        levers = [0, 0, 0, 0]
        for j, target in zip(group.joints, group.targets, strict=True):
            if j in self._done:
                continue
            err = target - pos[j]
            if abs(err) <= self.tolerance[j] or err * self._sign[j] < 0:
                self._done.add(j)
                continue
            share = abs(err) / (self.speeds[j] * cfg.approach_s)
            pct = min(100.0, max(cfg.min_lever_pct, 100.0 * share))
            levers[j] = round(math.copysign(pct, err))
        return (levers[0], levers[1], levers[2], levers[3])

    def _remaining_s(self) -> float:
        group = self.groups[self._group]
        pos = self.crane.position
        return sum(
            abs(target - pos[j]) / self.speeds[j]
            for j, target in zip(group.joints, group.targets, strict=True)
            if j not in self._done
        )

    def _check_progress(self, t_s: float) -> None:
        remaining = self._remaining_s()
        if remaining < self._best - 0.02:  # 20 ms of full-speed travel is progress
            self._best = remaining
            self._progress_s = t_s
        elif t_s - self._progress_s > self.config.give_up_s:
            group = self.groups[self._group]
            self.report.given_up_s = t_s
            self.report.given_up_group = self._group
            self.report.given_up_moves = group.moves

    def _check_stall(self, t_s: float, levers: tuple[int, ...]) -> None:
        pos = self.crane.position
        moved = any(
            abs(pos[j] - self._still_pos[j]) > 0.01 * self.speeds[j] * self.config.stall_s
            for j in range(4)
        )
        if moved or not any(levers):
            self._still_since, self._still_pos = t_s, tuple(pos)
        elif t_s - self._still_since > self.config.stall_s:
            self._release(t_s, "stalled")
