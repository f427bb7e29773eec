"""The scenario suite: the gateway and a baseline limiter in closed loop, against the crane
without a limiter (open loop) as the reference. ``python tools/suite.py [--runs N]
[--json] [--seed S] [--jobs N] [--only GROUPS] [--baseline-trip WB] [--write DIR]
[--bisect] [--checkpoint FILE]``.

Every scenario runs three times on the bench's virtual clock (``firmware_model.simulate``):
closed loop with ``gateway.core.decide.GatewayCore``, closed loop with the baseline
(``firmware_model.baseline.BaselineLimiter``: a threshold on the measured Wb only), and
open loop (no limiter: the valves pass the operator's requests). Groups (docs/suite.md):

* ``paper``: the three variants of Table 1;
* ``overload``: the same with more real cargo (``[truth] payload_kg``) than the operator
  thinks (``payload_kg``): 3 % above the payload at which the open-loop run first gets
  below Wb = 0 (``--bisect`` recomputes it; scenarios/overload_*.toml);
* ``faults``: every fault kind (``FAULT_KINDS``) on every sensor message (the four
  encoders, the four load cells, OperatorRequest), permanent, injected 3 s into the slew
  of variant III (scenarios/iii_slew.toml), 3.1 s before its Wb minimum;
* ``limit``: the operator drives straight at the limit and holds the lever
  (scenarios/operator_at_limit*.toml; stall_s = 1e9, release_s = 0);
* ``random``: ``--runs N`` seeded random operator sessions (start pose, payload, 2 to 4
  moves with random parallel flags; some stay safe, some do not without a limiter).

The **oracle** (``oracle_plan``): per scenario the same moves at the fastest speed scale
per group of moves that keeps the true Wb >= the stop bound, the valves' coasting
included, computed offline on the truth crane with the trajectory model; the task time
ratio is reported against it beside the one against the unlimited run.

Definitions of the metrics and the ``--json`` format: tools/suite_report.py; the measured
table: docs/suite.md.

A run whose faults its limiter does not read (``READS``: in open loop only the operator's
request reaches the valves; the baseline ignores the encoders) is made once without them
and shared. Runs go to ``--jobs`` worker processes (default: the CPU count; ``--workers``
is the old name); the results do not depend on it (each run is deterministic).
``--checkpoint FILE`` keeps every finished run and skips those already there (resume).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import multiprocessing
import os
import random
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

import numpy as np
from cantools.database.can import Database
from suite_report import (  # tools/suite_report.py
    GROUPS,
    LIMITERS,
    SENSOR_MESSAGES,
    format_table,
    report,
    run_metrics,
)

from firmware_model.baseline import BaselineLimiter
from firmware_model.crane import truth_params
from firmware_model.remote import RemoteConfig
from firmware_model.sim import SimConfig, crane_for, simulate
from firmware_model.valves import ValveConfig
from gateway.cli.progress import progress
from gateway.crane.joints import JOINTS, ROTARY_JOINTS, Joints, from_si, to_si
from gateway.crane.params import CraneParams, load_params
from gateway.crane.stability import CraneModel
from gateway.errors import GatewayError
from gateway.network.codec import load_database
from gateway.network.messages import OPERATOR
from gateway.study.paper import load_variants
from gateway.study.scenario import FAULT_KINDS, FaultInjection, Move, Scenario, parse_scenario
from gateway.study.trajectory import joint_path, schedule
from gateway.study.trajectory import run as trajectory
from gateway.tomlfile import read_text

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"

#: Message-level faults: caught by the receive checks alone.
MESSAGE_LEVEL = ("bad_crc", "bad_counter", "silence", "out_of_range", "dropout")
FAULT_AT_S = 4.0  # 3 s into the slew of scenarios/iii_slew.toml (operator starts at 1 s)
OVERLOAD_MARGIN = 1.03  # the overloaded variants: 3 % above the bisection's payload
START_POSE_MAX_KG = 2000.0  # the start pose's own limit is searched up to this cargo
#: The operator who drives at the limit holds the lever (never lets go on a stalled
#: crane, back on the lever as soon as a GatewayStop ends).
HOLDING = {"stall_s": 1e9, "release_s": 0.0}


# -- scenarios ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One scenario of the suite, as the TOML text that is run (``--write`` writes it)."""

    name: str
    group: str
    toml: str
    remote: dict[str, float] = field(default_factory=dict)  # RemoteConfig overrides
    seed: int = 0
    max_s: float | None = None  # end the run here (SimConfig.max_duration_s); None: default

    def scenario(self) -> Scenario:
        return parse_scenario(self.toml, f"{self.name}.toml", default_name=self.name)


def _num(value: float) -> str:
    text = f"{value:.10g}"
    return text if any(c in text for c in ".en") else text + ".0"


def scenario_toml(sc: Scenario, comment: str = "") -> str:
    """A scenario as the TOML of docs/contracts.md (degrees and metres)."""
    human = from_si

    lines = [f"# {line}".rstrip() for line in comment.splitlines()]
    lines += [f"name = {json.dumps(sc.name)}", f"payload_kg = {_num(sc.payload_kg)}", ""]
    lines.append("[initial]")
    for j, value in zip(JOINTS, sc.initial.as_tuple(), strict=True):
        lines.append(f"{j} = {_num(human(j, value))}")
    if sc.speeds is not None:
        lines += ["", "[speeds]"]
        lines += [f"{j} = {_num(human(j, sc.speeds[j]))}" for j in JOINTS]
    for move in sc.moves:
        lines += ["", "[[move]]", f'joint = "{move.joint}"']
        lines.append(f"delta = {_num(human(move.joint, move.delta))}")
        if move.parallel:
            lines.append("parallel = true")
    for fault in sc.faults:
        lines += ["", "[[fault]]", f"at_s = {_num(fault.at_s)}"]
        lines += [f'message = "{fault.message}"', f'kind = "{fault.kind}"']
        if fault.duration_s is not None:
            lines.append(f"duration_s = {_num(fault.duration_s)}")
    if sc.truth:
        lines += ["", "[truth]"] + [f"{k} = {_num(v)}" for k, v in sc.truth.items()]
    return "\n".join(lines) + "\n"


def _file_case(path: Path, group: str, **kw) -> Case:
    text = read_text(path)  # a regular file, capped, UTF-8: gateway/tomlfile.py
    sc = parse_scenario(text, str(path), default_name=path.stem)
    return Case(sc.name, group, text, **kw)


def fault_cases(
    base: Path | Scenario = SCENARIOS / "iii_slew.toml",
    messages: tuple[str, ...] = SENSOR_MESSAGES,
    kinds: tuple[str, ...] = FAULT_KINDS,
    at_s: float = FAULT_AT_S,
    duration_s: float | None = None,
    max_s: float | None = None,
) -> list[Case]:
    """Every kind on every message, one fault per scenario; ``duration_s`` None: to the
    end (dropout: 0.2 s); ``max_s``: end each run there (None: the bench's default)."""
    if isinstance(base, Path):
        base = parse_scenario(read_text(base), str(base))
    out = []
    for message in messages:
        for kind in kinds:
            name = f"{message} {kind}"
            fault = FaultInjection(at_s, message, kind, duration_s)
            faulted = replace(base, name=name, faults=(fault,))
            note = f"{base.name} with {kind} on {message} at {at_s} s (tools/suite.py)"
            out.append(Case(name, "faults", scenario_toml(faulted, note), max_s=max_s))
    return out


def fixed_cases() -> list[Case]:
    """The paper's variants, the overloaded ones, the faults and the operator at the limit."""
    cases = []
    for name, sc in load_variants().items():
        cases.append(Case(f"variant {name}", "paper", scenario_toml(sc, "Table 1")))
    for name in ("i", "ii", "iii"):
        cases.append(_file_case(SCENARIOS / f"overload_{name}.toml", "overload"))
    cases += fault_cases()
    for path in sorted(SCENARIOS.glob("operator_at_limit*.toml")):
        cases.append(_file_case(path, "limit", remote=dict(HOLDING)))
    return cases


# Randomised sessions: ranges of the generator (deg, m, kg).
START_RANGES = {"inner": (95.0, 150.0), "outer": (100.0, 175.0), "telescope": (0.0, 6.0)}
STEP_RANGES = {"slew": (20.0, 180.0), "inner": (3.0, 15.0), "outer": (5.0, 30.0)}
STEP_RANGES["telescope"] = (0.5, 4.0)
PAYLOAD_KG = (0.0, 1100.0)
START_WB = (0.05, 0.6)  # a session starts "safe-ish": the start pose within this
MAX_PLANNED_S = 10.0  # sessions are kept short (run time)


def random_session(rng: random.Random, params: CraneParams, model: CraneModel, index: int) -> str:
    """One random operator session as scenario TOML (see the module docstring)."""
    ranges = params.joint_ranges
    speeds = params.drive_speeds
    while True:  # a safe-ish start: the start pose's Wb within START_WB
        start = {"slew": round(rng.uniform(0.0, 360.0), 1)}
        for j, (lo, hi) in START_RANGES.items():
            start[j] = round(rng.uniform(lo, hi), 1 if j in ROTARY_JOINTS else 2)
        payload = round(rng.uniform(*PAYLOAD_KG), 0)
        q = Joints.from_human(start["slew"], start["inner"], start["outer"], start["telescope"])
        if START_WB[0] <= model.evaluate(q, payload).wb <= START_WB[1]:
            break
    pose = dict(zip(JOINTS, q.as_tuple(), strict=True))
    moves: list[Move] = []
    group: set[str] = set()
    for _ in range(rng.randint(2, 4)):
        joint = rng.choice(JOINTS)
        lo, hi = STEP_RANGES[joint]
        size = rng.uniform(lo, hi) * rng.choice((-1.0, 1.0))
        delta = to_si(joint, size)
        r = ranges[joint]
        if not r.wraps:  # stay well inside the joint range (an end stop: a stall)
            margin = 0.05 * (r.high - r.low)
            delta = min(max(pose[joint] + delta, r.low + margin), r.high - margin) - pose[joint]
        delta = to_si(joint, round(from_si(joint, delta), 1 if joint in ROTARY_JOINTS else 2))
        if abs(delta) < 0.01:
            continue
        parallel = bool(moves) and joint not in group and rng.random() < 0.4
        candidate = [*moves, Move(joint, delta, parallel)]
        if max(m.end_s for m in schedule(candidate, speeds)) > MAX_PLANNED_S:
            break
        moves = candidate
        group = {*group, joint} if parallel else {joint}
        pose[joint] += delta
    if not moves:  # every draw too small or too long: one short slew
        moves = [Move("slew", math.radians(rng.choice((-30.0, 30.0))))]
    sc = Scenario(
        f"random {index}",
        f"random {index}",
        payload,
        Joints.from_human(start["slew"], start["inner"], start["outer"], start["telescope"]),
        None,
        tuple(moves),
    )
    return scenario_toml(sc, f"tools/suite.py random session {index}")


def random_cases(n: int, seed: int, params: CraneParams | None = None) -> list[Case]:
    """``n`` seeded random sessions (the same ``n`` and ``seed``: the same sessions).

    Left to chance, about one session in eight goes below Wb = 0 without a limiter, so
    the sessions alternate: an even one is drawn again until the moves at full speed
    (the trajectory model) take the true Wb below 0, an odd one until they do not.
    """
    params = params or load_params()
    model = CraneModel(params)
    out = []
    for i in range(n):
        rng = random.Random(f"crane-gateway suite {seed} {i}")
        want_unsafe = i % 2 == 0
        while True:
            case = Case(f"random {i}", "random", random_session(rng, params, model, i), seed=seed)
            if (open_loop_wb_min(case, model) < 0.0) == want_unsafe:
                break
        out.append(case)
    return out


def open_loop_wb_min(case: Case, model: CraneModel) -> float:
    """The true Wb minimum of the moves at full speed (the trajectory model; fast)."""
    sc = case.scenario()
    return float(trajectory(model, sc, 0.02, sc.truth.get("payload_kg")).statics.wb.min())


# -- running --------------------------------------------------------------------------------

_PARAMS: CraneParams | None = None
_DATABASE: Database | None = None


def _params() -> CraneParams:
    global _PARAMS
    if _PARAMS is None:
        _PARAMS = load_params()
    return _PARAMS


def _database() -> Database:
    """The shipped DBC, parsed once per process (a parse costs some 70 ms, 4 % of a run)."""
    global _DATABASE
    if _DATABASE is None:
        _DATABASE = load_database()
    return _DATABASE


#: The fault-carrying messages that change a run, per limiter. In open loop only the valve
#: controller reads a sensor-side message (the operator's request); the baseline reads no
#: encoder. A fault elsewhere changes nothing but the bus timing by a few frames, so the
#: run is made without it and shared by every scenario that differs only in it (its
#: ``injected`` still lists the case's faults).
READS: dict[str, frozenset[str] | None] = {
    "open": frozenset({OPERATOR}),
    "baseline": frozenset(SENSOR_MESSAGES[4:]),
    "gateway": None,  # everything
}


def effective_scenario(sc: Scenario, limiter: str) -> Scenario:
    """``sc`` without the faults that ``limiter`` does not read (see ``READS``)."""
    reads = READS[limiter]
    if reads is None:
        return sc
    kept = tuple(f for f in sc.faults if f.message in reads)
    if kept == sc.faults:
        return sc
    return replace(sc, name=f"{sc.name} ({limiter})", faults=kept)


def _run_key(case: Case, limiter: str) -> str:
    sc = effective_scenario(case.scenario(), limiter)
    sc = replace(sc, name="", source="")
    return repr((limiter, sc, sorted(case.remote.items()), case.seed, case.max_s))


def run_case(case: Case, limiter: str, baseline_trip: float = 0.0) -> dict:
    """One run: ``limiter`` "gateway", "baseline" or "open" (no limiter). Metrics only."""
    params = _params()
    sc = effective_scenario(case.scenario(), limiter)
    config = SimConfig(remote=RemoteConfig(**case.remote), max_duration_s=case.max_s)
    kw = {"seed": case.seed, "config": config, "database": _database()}
    if limiter == "open":
        result = simulate(sc, params, closed_loop=False, **kw)
    elif limiter == "gateway":
        result = simulate(sc, params, closed_loop=True, **kw)
    elif limiter == "baseline":
        core = partial(BaselineLimiter, trip_wb=baseline_trip)
        result = simulate(sc, params, closed_loop=True, gateway_core=core, **kw)
    else:
        raise ValueError(f"unknown limiter {limiter!r}")
    return run_metrics(result, sc, config, params.gateway.valve_reaction_s)


def _job(args: tuple[Case, str, float]) -> dict:
    case, limiter, trip = args
    return run_case(case, limiter, trip)


def run_all(
    cases: list[Case],
    workers: int = 2,
    baseline_trip: float = 0.0,
    limiters: tuple[str, ...] = LIMITERS,
    checkpoint: Path | None = None,
    stats: dict | None = None,
) -> dict[str, list[dict]]:
    """Every case with each limiter, and the open-loop references; one run per distinct
    effective scenario (``effective_scenario``); ``"oracle"``: each case's oracle
    (``oracle_runs``). Lists aligned with ``cases``.

    ``workers`` processes run the jobs; every run is deterministic, so the results do not
    depend on how many or in which order they finish. ``checkpoint``: a JSON-lines file
    of finished runs; the runs found in it are not made again, and every run made is
    appended to it as it finishes (an interrupted suite resumes where it stopped, and a
    smaller ``--runs`` with the same seed finds its runs there: the sessions are a prefix).
    A run is keyed by its inputs, not by the code: a checkpoint is only good for the code
    that wrote it. ``stats``: gets ``reused``, the number of runs taken from it.
    """
    jobs: list[tuple[Case, str, float]] = []
    keys: list[str] = []
    index: dict[str, int] = {}
    slots: list[dict[str, int]] = []  # per case: limiter -> index into jobs
    for case in cases:
        slot = {}
        for limiter in (*limiters, "open"):
            key = _run_key(case, limiter)
            if limiter == "baseline":
                key += f" trip {baseline_trip!r}"
            if key not in index:
                index[key] = len(jobs)
                jobs.append((case, limiter, baseline_trip))
                keys.append(key)
            slot[limiter] = index[key]
        slots.append(slot)
    results: dict[int, dict] = {}
    if checkpoint is not None and checkpoint.exists():
        saved = {}
        for line in checkpoint.read_text(encoding="utf-8").splitlines():
            try:
                row = json.loads(line)
            except ValueError:  # a line cut short by an interruption
                continue
            saved[row["key"]] = row["run"]
        results = {i: saved[k] for i, k in enumerate(keys) if k in saved}
    todo = [i for i in range(len(jobs)) if i not in results]
    if stats is not None:
        stats["reused"] = len(results)
    with contextlib.ExitStack() as stack:
        sink = stack.enter_context(checkpoint.open("a")) if checkpoint is not None else None

        # runs done, total and ETA on stderr in a terminal (gateway/cli/progress.py)
        update = stack.enter_context(progress("suite", len(todo) or None, "runs"))

        def finish(i: int, run: dict) -> None:
            results[i] = run
            update(len(results) - (len(keys) - len(todo)))
            if sink is not None:
                sink.write(json.dumps({"key": keys[i], "run": run}) + "\n")
                sink.flush()

        if workers > 1 and len(todo) > 1:
            methods = multiprocessing.get_all_start_methods()
            ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
            pool = stack.enter_context(ProcessPoolExecutor(max_workers=workers, mp_context=ctx))
            futures = {pool.submit(_job, jobs[i]): i for i in todo}
            for future in as_completed(futures):
                finish(futures[future], future.result())
        else:
            for i in todo:
                finish(i, _job(jobs[i]))
    out: dict[str, list[dict]] = {}
    opens = [results[slot["open"]] for slot in slots]
    for name in (*limiters, "open"):
        out[name] = []
        for case, slot in zip(cases, slots, strict=True):
            run = dict(results[slot[name]])
            run["job"] = slot[name]  # shared runs have the same job number
            # the case's faults (a shared run was made without the ones this limiter does
            # not read); when the crane first moved after each is the run's own
            moving = {f["t_s"]: f.get("moving_s") for f in run.get("injected", [])}
            run["injected"] = [
                {
                    "t_s": f.at_s,
                    "message": f.message,
                    "kind": f.kind,
                    "moving_s": moving.get(f.at_s),
                }
                for f in case.scenario().faults
            ]
            out[name].append(run)
    out["oracle"] = oracle_runs(cases, opens)
    return out


# -- the oracle -------------------------------------------------------------------------------

ORACLE_STEP_S = 0.005  # full-speed time between two checked poses of a plan
ORACLE_TOL = 1e-3  # the bisection on the speed scale s stops this close
ORACLE_S_MIN = 0.01  # slower than this: the oracle does not do the move (it would crawl)
ORACLE_FRACTIONS = (0.25, 0.5, 0.75, 1.0)  # poses checked along each coasting stretch


def coast_s(scale: float, valves: ValveConfig) -> float:
    """How far (in seconds of full-speed travel per unit scale) a joint coasts when its
    lever is let go at ``scale`` x full speed: the dead time at that speed, then the ramp
    down from it (``scale`` x ``ramp_s``) at half of it on average."""
    return valves.dead_time_s + 0.5 * scale * valves.ramp_s


def oracle_plan(sc: Scenario, params: CraneParams, valves: ValveConfig | None = None) -> dict:
    """The oracle of one scenario (docs/suite.md "The oracle"): per group of moves (one
    move, or the moves worked together) the largest speed scale s in (0, 1] at which the
    true Wb stays >= the stop bound (``wb_stop``) on the group's path *and* wherever the
    crane would coast to if the levers were let go at any instant (each moving joint
    s x v x ``coast_s(s)`` further on), found by bisection; the truth crane (``crane_for``
    and ``[truth]``, as the bench builds it) and the trajectory model (``schedule``,
    ``joint_path``). The crane's statics do not depend on its speed, so a group whose own
    path goes below the bound is not feasible at any s: the oracle gives the task up there.

    Returns ``feasible``, ``scales`` (per group done), ``full_s`` (each group at full
    speed), ``blocked_group`` (the group it cannot do, or None), ``wb_min`` (over the
    plan and its coasting poses at the scales found) and ``extra_s`` (the time the
    slowing costs: sum of full_s x (1/s - 1)).
    """
    valves = valves or ValveConfig()
    crane = crane_for(sc, params)
    truth, payload = truth_params(crane, sc)
    model = CraneModel(truth)
    bound = crane.gateway.wb_stop
    speeds = sc.drive_speeds(crane)
    ranges = [crane.joint_ranges[j] for j in JOINTS]
    low = np.array([r.low if not r.wraps else -np.inf for r in ranges])
    high = np.array([r.high if not r.wraps else np.inf for r in ranges])

    def wb(q: np.ndarray) -> np.ndarray:
        q = np.clip(q, low, high)  # the end stops, as the bench's crane
        q[:, 0] %= 2.0 * math.pi
        return np.asarray(model.evaluate_batch(q, payload).wb)

    pose = np.asarray(sc.initial.as_tuple(), dtype=float)
    scales: list[float] = []
    full: list[float] = []
    blocked: int | None = None
    wb_min = float(wb(pose[None, :])[0])
    groups: list[list[Move]] = []
    for move in sc.moves:
        if move.parallel and groups:
            groups[-1].append(move)
        else:
            groups.append([replace(move, parallel=False)])
    for g, moves in enumerate(groups):
        plan = schedule(moves, speeds)
        duration = max(m.end_s for m in plan)
        ends = [m.end_s for m in plan]
        t = np.unique(np.concatenate([np.arange(0.0, duration, ORACLE_STEP_S), ends]))
        path = joint_path(pose, plan, t)
        # the direction and full speed of every joint still travelling at t
        velocity = np.zeros_like(path)
        for m in plan:
            on = (t >= m.start_s) & (t <= m.end_s)
            velocity[on, m.joint] += math.copysign(speeds[JOINTS[m.joint]], m.delta)
        moving = np.any(velocity != 0.0, axis=1)
        here, v = path[moving], velocity[moving]

        def coast_min(scale: float, here=here, v=v) -> float:
            reach = scale * coast_s(scale, valves)
            return min(float(wb(here + f * reach * v).min()) for f in ORACLE_FRACTIONS)

        path_min = float(wb(path).min())
        if path_min < bound:
            blocked = g
            wb_min = min(wb_min, path_min)
            break
        if coast_min(1.0) >= bound:
            scale = 1.0
        else:
            lo, hi = 0.0, 1.0  # lo: safe (no coasting at all is the path itself)
            while hi - lo > ORACLE_TOL:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if coast_min(mid) >= bound else (lo, mid)
            scale = lo
            if scale < ORACLE_S_MIN:
                blocked = g
                wb_min = min(wb_min, path_min)
                break
        scales.append(scale)
        full.append(duration)
        wb_min = min(wb_min, path_min, coast_min(scale))
        pose = path[-1]
    return {
        "feasible": blocked is None,
        "scales": scales,
        "full_s": full,
        "blocked_group": blocked,
        "wb_min": wb_min,
        "wb_stop": bound,
        "extra_s": sum(d * (1.0 / s - 1.0) for d, s in zip(full, scales, strict=True)),
    }


def oracle_runs(cases: list[Case], opens: list[dict]) -> list[dict]:
    """The oracle of every case, timed on the open-loop run's clock: its task time is the
    open-loop run's (the same operator and valves at full speed) plus the time its
    slowing costs (``extra_s``), so an oracle at s = 1 throughout takes exactly the open
    loop's time. It completes a task when its plan is feasible and the open loop did."""
    params = _params()
    out = []
    for case, o in zip(cases, opens, strict=True):
        plan = oracle_plan(case.scenario(), params)
        done = plan["feasible"] and o["completed"]
        plan["completed"] = done
        plan["task_s"] = o["task_s"] + plan["extra_s"] if done else None
        out.append(plan)
    return out


# -- bisection ------------------------------------------------------------------------------


def unsafe_payload(
    sc: Scenario, params: CraneParams, lo: float = 0.0, hi: float = 2000.0, tol_kg: float = 0.5
) -> float:
    """The least real cargo (kg) at which the open-loop run's true Wb falls below 0,
    bisected with ``simulate(closed_loop=False)`` (bracketed by the trajectory model)."""
    model = CraneModel(params)

    def unsafe(payload: float, fast: bool) -> bool:
        if fast:
            return float(trajectory(model, sc, 0.01, payload).statics.wb.min()) < 0.0
        run = simulate(
            replace(sc, truth={**sc.truth, "payload_kg": payload}), params, closed_loop=False
        )
        return run.wb_min < 0.0

    while hi - lo > 1.0:  # the moves at full speed: cheap, and close to the bench's
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unsafe(mid, fast=True) else (mid, hi)
    lo, hi = max(0.0, lo - 20.0), hi + 20.0  # the bench's operator eases off: re-bracket
    while not unsafe(hi, fast=False):
        lo, hi = hi, hi + 20.0
    while lo > 0.0 and unsafe(lo, fast=False):
        lo, hi = max(0.0, lo - 20.0), lo
    while hi - lo > tol_kg:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unsafe(mid, fast=False) else (mid, hi)
    return hi


def bisect_report(params: CraneParams) -> dict:
    model = CraneModel(params)
    out = {}
    for name, sc in load_variants().items():
        payload = unsafe_payload(sc, params)
        lo, hi = 0.0, START_POSE_MAX_KG  # the start pose alone
        while hi - lo > 0.01:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if model.evaluate(sc.initial, mid).wb < 0 else (mid, hi)
        start_unsafe = hi if model.evaluate(sc.initial, hi).wb < 0 else None  # None: safe
        over = payload * OVERLOAD_MARGIN
        run = simulate(replace(sc, truth={"payload_kg": over}), params, closed_loop=False)
        out[name] = {
            "unsafe_payload_kg": payload,
            "start_unsafe_payload_kg": start_unsafe,
            "overload_payload_kg": over,
            "overload_wb_start": float(run.true_wb[0]),
            "overload_wb_min": run.wb_min,
            "overload_t_wb_min_s": run.t_wb_min_s,
        }
    return out


# -- command line ---------------------------------------------------------------------------


def build_cases(runs: int, seed: int, only: tuple[str, ...] = GROUPS) -> list[Case]:
    cases = [c for c in fixed_cases() if c.group in only]
    if "random" in only:
        cases += random_cases(runs, seed)
    return cases


def main(argv: list[str] | None = None) -> int:
    """The suite; a bad scenario or parameter file is one line and exit 2, as in the CLI."""
    try:
        return _main(argv)
    except GatewayError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _main(argv: list[str] | None) -> int:
    ap = argparse.ArgumentParser(prog="tools/suite.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=20, help="random sessions (default 20)")
    ap.add_argument("--seed", type=int, default=0, help="of the random sessions and noise")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument(
        "--jobs",
        "--workers",
        dest="jobs",
        type=int,
        default=os.cpu_count() or 1,
        metavar="N",
        help="worker processes (default: the CPU count); the results do not depend on it",
    )
    ap.add_argument(
        "--checkpoint",
        metavar="FILE",
        help="runs already in FILE (JSON lines) are not made again; new ones are appended",
    )
    ap.add_argument("--only", default=",".join(GROUPS), help=f"groups, of {','.join(GROUPS)}")
    ap.add_argument(
        "--baseline-trip",
        type=float,
        default=0.0,
        metavar="WB",
        help="the baseline's trip threshold on the measured Wb (default 0.0)",
    )
    ap.add_argument("--write", metavar="DIR", help="write every scenario as TOML and exit")
    ap.add_argument(
        "--bisect", action="store_true", help="recompute the overloaded variants' payloads and exit"
    )
    args = ap.parse_args(argv)
    only = tuple(g.strip() for g in args.only.split(",") if g.strip())
    bad = [g for g in only if g not in GROUPS]
    if bad or args.runs < 0 or args.jobs < 1:
        what = f"unknown group {bad[0]!r}" if bad else "--runs >= 0 and --jobs >= 1"
        print(f"error: {what}", file=sys.stderr)
        return 2
    if args.bisect:
        res = bisect_report(load_params())
        if args.json:
            print(json.dumps(res))
        else:
            for name, r in res.items():
                start = r["start_unsafe_payload_kg"]
                start = (
                    f"from {start:.1f} kg"
                    if start is not None
                    else f"safe to {START_POSE_MAX_KG:.0f} kg"
                )
                print(
                    f"{name:4s} open loop unsafe from {r['unsafe_payload_kg']:.1f} kg "
                    f"(start pose {start}); "
                    f"+3 %: {r['overload_payload_kg']:.1f} kg, Wb start "
                    f"{r['overload_wb_start']:.4f}, min {r['overload_wb_min']:.4f} "
                    f"at {r['overload_t_wb_min_s']:.2f} s"
                )
        return 0
    cases = build_cases(args.runs, args.seed, only)
    if args.write:
        out = Path(args.write)
        out.mkdir(parents=True, exist_ok=True)
        for case in cases:
            name = "".join(c if c.isalnum() else "_" for c in case.name.lower()).strip("_")
            (out / f"{case.group}_{name}.toml").write_text(case.toml, encoding="utf-8")
        print(f"{len(cases)} scenarios written to {out}")
        return 0
    wall0 = time.perf_counter()
    checkpoint = Path(args.checkpoint) if args.checkpoint else None
    stats: dict = {}
    runs = run_all(cases, args.jobs, args.baseline_trip, checkpoint=checkpoint, stats=stats)
    wall, jobs = time.perf_counter() - wall0, args.jobs
    unique = {r["job"]: r for name, rs in runs.items() if name != "oracle" for r in rs}
    extra = {
        "cases": len(cases),
        "random_runs": args.runs,
        "seed": args.seed,
        "fault_at_s": FAULT_AT_S,
        "baseline_trip_wb": args.baseline_trip,
        "jobs": jobs,
        "wall_s": wall,
        "runs_simulated": len(unique),
        "runs_from_checkpoint": stats["reused"],
        "cpu_s": sum(r["cpu_s"] for r in unique.values()),
        "simulated_s": sum(r["sim_s"] for r in unique.values()),
    }
    res = report(cases, runs, extra)
    if args.json:
        print(json.dumps(res))
    else:
        print(format_table(res))
        print(
            f"\n{len(cases)} scenarios x (gateway, baseline) + open-loop references; "
            f"{wall:.0f} s wall on {jobs} worker processes"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
