"""A scenario's move sequence run at the drive speeds into a time series of the statics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.crane.joints import JOINTS
from gateway.crane.stability import CraneModel
from gateway.crane.stability_batch import StabilityBatch
from gateway.study.scenario import Move, Scenario


@dataclass(frozen=True)
class ScheduledMove:
    joint: int  # index into JOINTS
    delta: float  # rad or m
    start_s: float
    end_s: float


def schedule(moves: tuple[Move, ...] | list[Move], speeds: dict[str, float]) -> list[ScheduledMove]:
    """Sequential moves, or groups of parallel ones that start together; each at its speed."""
    plan: list[ScheduledMove] = []
    group_start = group_end = 0.0
    for move in moves:
        if not move.parallel:
            group_start = group_end
        end = group_start + abs(move.delta) / speeds[move.joint]
        plan.append(ScheduledMove(JOINTS.index(move.joint), move.delta, group_start, end))
        group_end = max(group_end, end)
    return plan


def joint_path(initial: np.ndarray, plan: list[ScheduledMove], t: np.ndarray) -> np.ndarray:
    """(N, 4) joints at times t: each move adds its delta linearly over its window."""
    q = np.tile(np.asarray(initial, dtype=float), (t.size, 1))
    for m in plan:
        span = max(m.end_s - m.start_s, 1e-12)
        q[:, m.joint] += m.delta * np.clip((t - m.start_s) / span, 0.0, 1.0)
    return q


@dataclass(frozen=True)
class Trajectory:
    t_s: np.ndarray
    joints: np.ndarray  # (N, 4) SI
    statics: StabilityBatch
    plan: list[ScheduledMove]

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    @property
    def i_min(self) -> int:
        return int(np.argmin(self.statics.wb))

    def windows(self, joint: str) -> list[tuple[float, float]]:
        j = JOINTS.index(joint)
        return [(m.start_s, m.end_s) for m in self.plan if m.joint == j]

    def axis_changes(self) -> list[tuple[float, int, int]]:
        """(t, from axis, to axis) wherever the governing axis changes."""
        axis = self.statics.governing_axis
        idx = np.flatnonzero(axis[1:] != axis[:-1]) + 1
        return [(float(self.t_s[i]), int(axis[i - 1]), int(axis[i])) for i in idx]


def run(
    model: CraneModel, scenario: Scenario, step_s: float = 0.01, payload_kg: float | None = None
) -> Trajectory:
    plan = schedule(scenario.moves, scenario.drive_speeds(model.params))
    duration = max((m.end_s for m in plan), default=0.0)
    steps = max(1, int(np.ceil(duration / step_s - 1e-9)))
    t = np.linspace(0.0, steps * step_s, steps + 1)
    t[-1] = duration if duration > 0 else t[-1]
    joints = joint_path(np.asarray(scenario.initial.as_tuple()), plan, t)
    payload = scenario.payload_kg if payload_kg is None else payload_kg
    return Trajectory(t, joints, model.evaluate_batch(joints, payload), plan)
