"""Move plans for a handling task: the Wb-optimal one and the fastest one above a Wb bound.

The paper proposes both problems (sec. 5: maximise Wb_min with time as a constraint, or
minimise time with Wb as a constraint) and solves neither. A task here is the scenario's
start and end configuration. The scenario's first and last moves, when they are boom
moves (inner/outer), are kept in place as lift-off and set-down: the cargo has to clear
the ground before it travels and is put down last. The transfer between them is searched:

* every order of the remaining joints' net moves, each junction either sequential or
  parallel (the next move starts with the previous, at its own drive speed);
* the slew either way round (e.g. -189 deg or +171 deg);
* the telescope split into "go to a travel length, slew, go to the end length" over a grid
  of travel lengths (variant II of the paper retracts before slewing);
* lift-off and set-down sequential or parallel with their neighbour.

Each plan is a scenario of its own, run through the same trajectory code as the paper's
variants, so the numbers are comparable with them.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from gateway.crane.joints import JOINTS, from_si, human_unit
from gateway.crane.stability import CraneModel
from gateway.errors import ConfigError
from gateway.study.scenario import Move, Scenario
from gateway.study.trajectory import run

#: The default Wb_min bound of the fastest plan: a plan that keeps it runs untouched by
#: the gateway (in closed loop variant I, Wb_min 0.047, is never limited; variant III,
#: 0.002, is limited for 4.8 s near its minimum), so the plan's duration is what the crane
#: achieves with the gateway fitted. For the paper's task no plan keeps more than 0.0526
#: (the end pose, the cargo set down, has just that): the old default 0.1 was never met.
#: Measured over its 340 plans: 208 keep Wb_min >= 0, 118 keep >= 0.05, the fastest of
#: them (10.54 s) is the Wb-optimal plan itself.
DEFAULT_BOUND = 0.05


@dataclass(frozen=True)
class Plan:
    moves: tuple[Move, ...]
    duration_s: float
    wb_min: float
    t_wb_min_s: float


@dataclass(frozen=True)
class Optimum:
    wb_optimal: Plan
    time_optimal: Plan | None  # None: no plan keeps Wb_min above the bound
    bound: float
    plans_searched: int


def _net_deltas(scenario: Scenario) -> dict[str, float]:
    net = dict.fromkeys(JOINTS, 0.0)
    for move in scenario.moves:
        net[move.joint] += move.delta
    return net


def _split_ends(scenario: Scenario) -> tuple[Move | None, Move | None, dict[str, float]]:
    moves = list(scenario.moves)
    boom = ("inner", "outer")
    lift = moves.pop(0) if moves and moves[0].joint in boom else None
    lower = moves.pop() if len(moves) > 0 and moves[-1].joint in boom else None
    middle = dict.fromkeys(JOINTS, 0.0)
    for move in moves:
        middle[move.joint] += move.delta
    return lift, lower, middle


def candidate_plans(
    scenario: Scenario, model: CraneModel, telescope_levels: int = 13
) -> list[tuple[Move, ...]]:
    lift, lower, middle = _split_ends(scenario)
    p = model.params
    start = dict(zip(JOINTS, scenario.initial.as_tuple(), strict=True))
    dt0 = start["telescope"] + (lift.delta if lift and lift.joint == "telescope" else 0.0)
    dt_end = dt0 + middle["telescope"]
    lo, hi = p.joint_ranges["telescope"].low, p.joint_ranges["telescope"].high
    travel_lengths = sorted(
        {round(v, 3) for v in [dt0, dt_end, *np.linspace(lo, hi, telescope_levels)]}
    )
    slew_options = [middle["slew"]]
    if abs(middle["slew"]) > 1e-9:
        other = middle["slew"] - math.copysign(2 * math.pi, middle["slew"])
        slew_options.append(other)
    others = [Move(j, middle[j]) for j in ("inner", "outer") if abs(middle[j]) > 1e-9]

    plans: set[tuple[Move, ...]] = set()
    for slew, travel in itertools.product(slew_options, travel_lengths):
        core: list[Move] = []
        if abs(travel - dt0) > 1e-9:
            core.append(Move("telescope", travel - dt0))
        if abs(slew) > 1e-9:
            core.append(Move("slew", slew))
        if abs(dt_end - travel) > 1e-9:
            core.append(Move("telescope", dt_end - travel))
        # The two telescope legs keep their places around the slew; the other joints'
        # moves may go anywhere between lift-off and set-down.
        for order in _insertions(core, others):
            seq = [m for m in (lift, *order, lower) if m is not None]
            for flags in itertools.product((False, True), repeat=max(len(seq) - 1, 0)):
                plan = [replace(seq[0], parallel=False)] + [
                    replace(m, parallel=f) for m, f in zip(seq[1:], flags, strict=True)
                ]
                if _legal(plan):
                    plans.add(tuple(plan))
    return sorted(plans, key=repr)


def _insertions(core: list[Move], others: list[Move]) -> list[list[Move]]:
    orders = [core]
    for extra in others:
        orders = [[*o[:i], extra, *o[i:]] for o in orders for i in range(len(o) + 1)]
    return orders


def _legal(moves: list[Move]) -> bool:
    """A joint cannot run two moves at once: no parallel group may repeat a joint."""
    group: set[str] = set()
    for move in moves:
        if not move.parallel:
            group = set()
        if move.joint in group:
            return False
        group.add(move.joint)
    return True


def optimize(
    scenario: Scenario, model: CraneModel, bound: float = DEFAULT_BOUND, step_s: float = 0.02
) -> Optimum:
    """ConfigError if the scenario's moves net to zero: its task ends where it starts, so
    there is no transfer to plan (the order of moves that cancel out is no task)."""
    net = _net_deltas(scenario)
    turns = net["slew"] / (2 * math.pi)
    if (
        all(abs(v) < 1e-9 for j, v in net.items() if j != "slew")
        and abs(turns - round(turns)) < 1e-9
    ):
        raise ConfigError(
            scenario.source,
            "move",
            "the moves net to zero: the task ends where it starts, there is nothing to plan",
        )
    evaluated = []
    for moves in candidate_plans(scenario, model):
        tr = run(model, replace(scenario, moves=moves), step_s)
        i = tr.i_min
        evaluated.append(Plan(moves, tr.duration_s, float(tr.statics.wb[i]), float(tr.t_s[i])))
    if not evaluated:
        tr = run(model, scenario, step_s)
        evaluated.append(
            Plan(
                scenario.moves,
                tr.duration_s,
                float(tr.statics.wb[tr.i_min]),
                float(tr.t_s[tr.i_min]),
            )
        )
    best = max(evaluated, key=lambda p: (round(p.wb_min, 6), -p.duration_s))
    feasible = [p for p in evaluated if p.wb_min >= bound]
    fastest = min(feasible, key=lambda p: (round(p.duration_s, 6), -p.wb_min)) if feasible else None
    return Optimum(best, fastest, bound, len(evaluated))


def describe(moves: tuple[Move, ...]) -> str:
    parts = []
    for move in moves:
        unit, value = human_unit(move.joint), from_si(move.joint, move.delta)
        parts.append(f"{'+ ' if move.parallel else ''}{move.joint} {value:+.1f} {unit}")
    return " | ".join(parts).replace(" | + ", " & ")
