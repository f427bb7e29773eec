"""The scenario suite: the gateway and a baseline limiter in closed loop, against the crane
without a limiter (open loop) as the reference. ``python tools/suite.py [--runs N]
[--json] [--seed S] [--workers W] [--only GROUPS] [--baseline-trip WB] [--write DIR]
[--bisect]``.

Every scenario runs three times on the bench's virtual clock (``firmware_model.simulate``):
closed loop with ``gateway.core.GatewayCore``, closed loop with the baseline
(``firmware_model.baseline.BaselineLimiter``: a threshold on the measured Wb only), and
open loop (no limiter: the valves pass the operator's requests). Groups (docs/suite.md):

* ``paper``: the three variants of Table 1;
* ``overload``: the same with more real cargo (``[truth] payload_kg``) than the operator
  thinks (``payload_kg``): 3 % above the payload at which the open-loop run first gets
  below Wb = 0 (``--bisect`` recomputes it; scenarios/overload_*.toml);
* ``faults``: every fault kind (``FAULT_KINDS``) on every sensor message (the four
  encoders, the four load cells, OperatorRequest), permanent, injected 3 s into the slew
  of variant III (scenarios/iii_slew.toml), 1.8 s before its Wb minimum;
* ``limit``: the operator drives straight at the limit and holds the lever
  (scenarios/operator_at_limit*.toml; stall_s = 1e9, release_s = 0);
* ``random``: ``--runs N`` seeded random operator sessions (start pose, payload, 2 to 4
  moves with random parallel flags; some stay safe, some do not without a limiter).

Definitions (per limiter; the operator's task starts at ``RemoteConfig.start_s``, 1 s):

* unsafe run: the true Wb fell below 0 at any time. A run whose start pose is already
  below 0 (nothing any limiter can prevent; the heavy variants I and II) is counted in
  ``started_unsafe`` instead, and is unsafe only if the true Wb fell more than
  ``WORSE_TOL`` below its start value (the limiter let an unsafe crane get worse).
  ``wb_below_zero_runs`` counts every run below 0 at any time, start or not.
* intervention: the latest decision has a limit below 100 % or a stop. It is needless
  while the true Wb stays above ``NEEDLESS_WB`` (a fixed reference band: the gateway's
  own band is dynamic) over the whole look-ahead [t, t + valve_reaction_s]. Fault-mode
  decisions (mode FAULT: a latched fault, or no estimate yet) are not counted there;
  their intervention time is ``fault_limit_share``. ``needless_share`` = needless time /
  operating time, operating time = the task time, from the operator's start to the
  task's end (completed or given up), summed over all runs. ``needless_biting_share``:
  the part of it in which the decision cuts what the operator's levers ask for (decoded
  from the OperatorRequest frames); a limit on a direction nobody uses is not biting.
* task_time_ratio: the task's completion time (from the operator's start) over the open-
  loop run's, mean over the runs where both completed; ``given_up`` counts the tasks the
  operator gave up (no progress for 10 s) with the limiter.
* faults: an injected fault is detected when the limiter raises a fault event (``Event``
  kind "fault") for that message, or the cross-monitoring's MODEL_MISMATCH, at or after
  the injection; detection time = that event's time - ``at_s``. A fault on a message
  the limiter does not read (the baseline reads no encoder) is "not an input", not a miss.

A run whose faults its limiter does not read (``READS``: in open loop only the operator's
request reaches the valves; the baseline ignores the encoders) is made once without them
and shared. Runs go to ``--workers`` processes (default min(2, CPUs)).

``--json`` prints one object: ``{"gateway": S, "baseline": S, "reference": S, "suite":
{...}, "scenarios": [...]}`` with S = ``{"runs", "unsafe_runs", "started_unsafe",
"wb_below_zero_runs", "tipped_runs", "needless_share", "needless_biting_share",
"fault_limit_share", "task_time_ratio", "completed", "given_up", "faults": {"injected",
"detected", "on_inputs", "detection_s": {"p50", "max"}, "by_kind": {KIND: {"injected",
"detected", "detection_s", "via", "missed", "not_an_input"}}}, "groups": {...}}``;
"reference" (open loop) has the safety counts only. Definitions and the measured table:
docs/suite.md.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import random
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from firmware_model.baseline import BaselineLimiter
from firmware_model.remote import RemoteConfig
from firmware_model.sim import SimConfig, SimResult, simulate
from gateway.codec import Codec
from gateway.core import ENCODERS, OUTRIGGERS
from gateway.inputs import JOINTS, Mode
from gateway.paper import load_variants
from gateway.params import CraneParams, load_params
from gateway.scenario import FAULT_KINDS, FaultInjection, Move, Scenario, parse_scenario
from gateway.stability import CraneModel, Joints
from gateway.trajectory import run as trajectory
from gateway.trajectory import schedule

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"

LIMITERS = ("gateway", "baseline")
GROUPS = ("paper", "overload", "faults", "limit", "random")
SENSOR_MESSAGES = (*ENCODERS, *OUTRIGGERS, "OperatorRequest")  # the core's, in DBC order
#: Message-level faults: caught by the receive checks alone.
MESSAGE_LEVEL = ("bad_crc", "bad_counter", "silence", "out_of_range", "dropout")
FAULT_AT_S = 4.0  # 3 s into the slew of scenarios/iii_slew.toml (operator starts at 1 s)
NEEDLESS_WB = 0.05  # the fixed reference band of the needless-intervention metric
WORSE_TOL = 1e-3  # a run that started unsafe is unsafe if Wb falls this far below start
OVERLOAD_MARGIN = 1.03  # the overloaded variants: 3 % above the bisection's payload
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
    """A scenario as the TOML of DESIGN.md (degrees and metres)."""
    deg = {j: j != "telescope" for j in JOINTS}

    def human(joint: str, value: float) -> float:
        return math.degrees(value) if deg[joint] else value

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
    text = path.read_text(encoding="utf-8")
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
        base = parse_scenario(base.read_text(encoding="utf-8"), str(base))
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
            start[j] = round(rng.uniform(lo, hi), 1 if j != "telescope" else 2)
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
        delta = math.radians(size) if joint != "telescope" else size
        if joint != "slew":  # stay well inside the joint range (an end stop: a stall)
            r = ranges[joint]
            margin = 0.05 * (r.high - r.low)
            delta = min(max(pose[joint] + delta, r.low + margin), r.high - margin) - pose[joint]
        if joint == "telescope":
            delta = round(delta, 2)
        else:
            delta = math.radians(round(math.degrees(delta), 1))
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


def _params() -> CraneParams:
    global _PARAMS
    if _PARAMS is None:
        _PARAMS = load_params()
    return _PARAMS


#: The fault-carrying messages that change a run, per limiter. In open loop only the valve
#: controller reads a sensor-side message (the operator's request); the baseline reads no
#: encoder. A fault elsewhere changes nothing but the bus timing by a few frames, so the
#: run is made without it and shared by every scenario that differs only in it (its
#: ``injected`` still lists the case's faults).
READS: dict[str, frozenset[str] | None] = {
    "open": frozenset({"OperatorRequest"}),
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
    if limiter == "open":
        result = simulate(sc, params, closed_loop=False, seed=case.seed, config=config)
    elif limiter == "gateway":
        result = simulate(sc, params, closed_loop=True, seed=case.seed, config=config)
    elif limiter == "baseline":
        core = partial(BaselineLimiter, trip_wb=baseline_trip)
        result = simulate(
            sc, params, closed_loop=True, seed=case.seed, config=config, gateway_core=core
        )
    else:
        raise ValueError(f"unknown limiter {limiter!r}")
    return run_metrics(result, sc, config, params.gateway.valve_reaction_s)


def run_metrics(result: SimResult, sc: Scenario, config: SimConfig, horizon_s: float) -> dict:
    """What the suite keeps of one run (see the module docstring for the definitions)."""
    task = result.task
    start_s = config.remote.start_s
    end_s = task.completed_s if task.completed_s is not None else task.given_up_s
    end_s = result.duration_s if end_s is None else end_s
    wb = result.true_wb
    wb_start = float(wb[0])
    wb_min = float(wb.min())
    started_unsafe = wb_start < 0.0
    unsafe = wb_min < wb_start - WORSE_TOL if started_unsafe else wb_min < 0.0
    # min of the true Wb over [t, t + horizon] on the crane's sample grid
    k = max(1, round(horizon_s / config.sample_s))
    ahead = sliding_window_view(np.pad(wb, (0, k), mode="edge"), k + 1).min(axis=1)
    needless = biting = fault_limit = intervene = 0.0
    decisions = result.decisions
    req_t, req_v = _requests(result)
    for i, d in enumerate(decisions):
        t0 = max(d.t_s, start_s)
        t1 = min(decisions[i + 1].t_s if i + 1 < len(decisions) else result.duration_s, end_s)
        if t1 <= t0:
            continue
        pairs = _limit_pairs(d.limits)
        if d.stop is None and min(min(pair) for pair in pairs) >= 100.0 - 1e-9:
            continue
        if d.mode is Mode.FAULT:
            fault_limit += t1 - t0
            continue
        intervene += t1 - t0
        j = min(round(t0 / config.sample_s), ahead.size - 1)
        if ahead[j] > NEEDLESS_WB:
            needless += t1 - t0
            k = int(np.searchsorted(req_t, t0, side="right")) - 1
            if k >= 0 and _bites(d.stop is not None, pairs, req_v[k]):
                biting += t1 - t0
    faults = [
        {"t_s": e.t_s, "message": e.detail.split(" ")[0], "kind": e.detail.split(" ")[-1]}
        for e in result.gateway_events
        if e.kind == "fault"
    ]
    return {
        "wb_min": wb_min,
        "t_wb_min_s": result.t_wb_min_s,
        "wb_start": wb_start,
        "started_unsafe": started_unsafe,
        "unsafe": bool(unsafe),
        "below_zero": wb_min < 0.0,
        "tipped_s": result.tipped_s,
        "completed": task.completed_s is not None,
        "task_s": (task.completed_s - start_s) if task.completed_s is not None else None,
        "given_up_s": task.given_up_s,
        "operating_s": max(0.0, end_s - start_s),
        "intervention_s": intervene,
        "needless_s": needless,
        "needless_biting_s": biting,
        "fault_limit_s": fault_limit,
        "stops": [{"t_s": t, "reason": r} for t, r in result.stops],
        "faults": faults,
        "injected": [{"t_s": f.at_s, "message": f.message, "kind": f.kind} for f in sc.faults],
        "sim_s": result.duration_s,
        "cpu_s": result.cpu_s,
    }


_CODEC: Codec | None = None
LEVER_SIGNALS = ("SlewRequest", "InnerBoomRequest", "OuterBoomRequest", "TelescopeRequest")
NEUTRAL_PCT = 2.0  # a lever within this counts as neutral (as the core)
LIMIT_STEP_PCT = 2.0  # GatewayLimits carries 2 % steps, rounded down


def _requests(result: SimResult) -> tuple[np.ndarray, list[tuple[float, ...]]]:
    """The operator's lever requests as the remote sent them: (times, signed % per joint)."""
    global _CODEC
    if _CODEC is None:
        _CODEC = Codec()
    rid = _CODEC.frame_id("OperatorRequest")
    times, values = [], []
    for f in result.frames:
        if f.frame.arbitration_id == rid and f.sender == "Remote":
            try:
                sig = _CODEC.decode_signals("OperatorRequest", f.frame.data)
            except ValueError:
                continue
            times.append(f.t_s)
            values.append(tuple(float(sig[name]) for name in LEVER_SIGNALS))
    return np.asarray(times), values


def _limit_pairs(lim) -> tuple[tuple[float, float], ...]:
    """(pos, neg) limit per joint, in JOINTS order."""
    return (
        (lim.slew_pos_pct, lim.slew_neg_pct),
        (lim.inner_pos_pct, lim.inner_neg_pct),
        (lim.outer_pos_pct, lim.outer_neg_pct),
        (lim.telescope_pos_pct, lim.telescope_neg_pct),
    )


def _bites(stop: bool, pairs, request: tuple[float, ...]) -> bool:
    """Does the decision cut what the operator asks for (a stop while a lever is worked,
    or a limit below the lever's request)?"""
    for (pos, neg), req in zip(pairs, request, strict=True):
        if abs(req) < NEUTRAL_PCT:
            continue
        if stop or (pos if req > 0 else neg) < min(100.0, abs(req)) - LIMIT_STEP_PCT:
            return True
    return False


def _job(args: tuple[Case, str, float]) -> dict:
    case, limiter, trip = args
    return run_case(case, limiter, trip)


def run_all(
    cases: list[Case],
    workers: int = 2,
    baseline_trip: float = 0.0,
    limiters: tuple[str, ...] = LIMITERS,
) -> dict[str, list[dict]]:
    """Every case with each limiter, and the open-loop references; one run per distinct
    effective scenario (``effective_scenario``). Lists aligned with ``cases``."""
    jobs: list[tuple[Case, str, float]] = []
    index: dict[str, int] = {}
    slots: list[dict[str, int]] = []  # per case: limiter -> index into jobs
    for case in cases:
        slot = {}
        for limiter in ("open", *limiters):
            key = _run_key(case, limiter)
            if key not in index:
                index[key] = len(jobs)
                jobs.append((case, limiter, baseline_trip))
            slot[limiter] = index[key]
        slots.append(slot)
    # closed loop first: the long runs (a stop, then the operator's give-up time) start
    # early, the short open-loop ones fill in at the end
    order = sorted(range(len(jobs)), key=lambda i: jobs[i][1] == "open")
    if workers > 1 and len(jobs) > 1:
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else "spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            done = list(pool.map(_job, [jobs[i] for i in order]))
    else:
        done = [_job(jobs[i]) for i in order]
    results: dict[int, dict] = dict(zip(order, done, strict=True))
    out: dict[str, list[dict]] = {}
    for name in (*limiters, "open"):
        out[name] = []
        for case, slot in zip(cases, slots, strict=True):
            run = dict(results[slot[name]])
            run["job"] = slot[name]  # shared runs have the same job number
            run["injected"] = [
                {"t_s": f.at_s, "message": f.message, "kind": f.kind}
                for f in case.scenario().faults
            ]
            out[name].append(run)
    return out


# -- summary --------------------------------------------------------------------------------


def _pcts(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "max": None}
    return {"p50": float(statistics.median(values)), "max": float(max(values))}


def detection(run: dict) -> list[dict]:
    """Per injected fault: detected or not, when and by what."""
    out = []
    for inj in run["injected"]:
        hit = next(
            (
                f
                for f in run["faults"]
                if f["t_s"] >= inj["t_s"] - 1e-9
                and (f["message"] == inj["message"] or f["kind"] == "MODEL_MISMATCH")
            ),
            None,
        )
        out.append(
            {
                **inj,
                "detected": hit is not None,
                "detection_s": hit["t_s"] - inj["t_s"] if hit else None,
                "via": hit["kind"] if hit else None,
            }
        )
    return out


#: The sensor messages each limiter reads; a fault elsewhere is "not an input", not missed.
INPUTS = {"gateway": frozenset(SENSOR_MESSAGES), "baseline": frozenset(SENSOR_MESSAGES[4:])}


def summarise(
    runs: list[dict],
    cases: list[Case],
    opens: list[dict] | None,
    inputs: frozenset[str] = frozenset(SENSOR_MESSAGES),
) -> dict:
    """S of one limiter (see the module docstring)."""
    operating = sum(r["operating_s"] for r in runs)
    ratio_of: dict[int, float] = {}  # case index -> task time / the open loop's
    if opens is not None:
        for i, (r, o) in enumerate(zip(runs, opens, strict=True)):
            if r["completed"] and o["completed"] and o["task_s"] > 0:
                ratio_of[i] = r["task_s"] / o["task_s"]
    ratios = list(ratio_of.values())
    det = [d for r in runs for d in detection(r)]
    by_kind = {}
    for kind in FAULT_KINDS:
        rows = [d for d in det if d["kind"] == kind]
        if not rows:
            continue
        found = [d for d in rows if d["detected"]]
        ignored = [d["message"] for d in rows if d["message"] not in inputs]
        via: dict[str, int] = {}
        for d in found:
            via[d["via"]] = via.get(d["via"], 0) + 1
        by_kind[kind] = {
            "injected": len(rows),
            "detected": len(found),
            "detection_s": _pcts([d["detection_s"] for d in found]),
            "via": via,
            "missed": [d["message"] for d in rows if not d["detected"] and d["message"] in inputs],
            "not_an_input": ignored,
        }
    groups = {}
    for group in GROUPS:
        idx = [i for i, c in enumerate(cases) if c.group == group]
        if idx:
            sel = [runs[i] for i in idx]
            group_ratios = [ratio_of[i] for i in idx if i in ratio_of]
            work = sum(r["operating_s"] for r in sel)
            groups[group] = {
                "runs": len(sel),
                "unsafe_runs": sum(r["unsafe"] for r in sel),
                "started_unsafe": sum(r["started_unsafe"] for r in sel),
                "completed": sum(r["completed"] for r in sel),
                "wb_min": min(r["wb_min"] for r in sel),
                "needless_share": sum(r["needless_s"] for r in sel) / work if work else 0.0,
                "task_time_ratio": float(np.mean(group_ratios)) if group_ratios else None,
            }
    found = [d for d in det if d["detected"]]
    used = [d for d in det if d["message"] in inputs]
    return {
        "runs": len(runs),
        "unsafe_runs": sum(r["unsafe"] for r in runs),
        "started_unsafe": sum(r["started_unsafe"] for r in runs),
        "wb_below_zero_runs": sum(r["below_zero"] for r in runs),
        "tipped_runs": sum(r["tipped_s"] is not None for r in runs),
        "wb_min": min(r["wb_min"] for r in runs) if runs else None,
        "operating_s": operating,
        "intervention_s": sum(r["intervention_s"] for r in runs),
        "needless_share": sum(r["needless_s"] for r in runs) / operating if operating else 0.0,
        "needless_biting_share": (
            sum(r["needless_biting_s"] for r in runs) / operating if operating else 0.0
        ),
        "fault_limit_share": (
            sum(r["fault_limit_s"] for r in runs) / operating if operating else 0.0
        ),
        "task_time_ratio": float(np.mean(ratios)) if ratios else None,
        "task_time_ratio_runs": len(ratios),
        "completed": sum(r["completed"] for r in runs),
        "given_up": sum(r["given_up_s"] is not None for r in runs),
        "stops": sum(len(r["stops"]) for r in runs),
        "faults": {
            "injected": len(det),
            "detected": len(found),
            "on_inputs": len(used),  # injected on a message this limiter reads
            "detection_s": _pcts([d["detection_s"] for d in found]),
            "by_kind": by_kind,
        },
        "groups": groups,
    }


def report(cases: list[Case], runs: dict[str, list[dict]], extra: dict) -> dict:
    out: dict = {
        name: summarise(runs[name], cases, runs["open"], INPUTS[name])
        for name in runs
        if name != "open"
    }
    ref = summarise(runs["open"], cases, None)
    out["reference"] = {
        k: ref[k]
        for k in (
            "runs",
            "unsafe_runs",
            "started_unsafe",
            "wb_below_zero_runs",
            "tipped_runs",
            "wb_min",
            "completed",
            "given_up",
            "groups",
        )
    }
    out["suite"] = {
        "needless_wb": NEEDLESS_WB,
        "worse_tol": WORSE_TOL,
        "fault_at_s": FAULT_AT_S,
        **extra,
    }
    names = [name for name in (*LIMITERS, "open") if name in runs]
    out["scenarios"] = [
        {
            "name": case.name,
            "group": case.group,
            **{name: _scenario_row(runs[name][i], name != "open") for name in names},
        }
        for i, case in enumerate(cases)
    ]
    return out


def _scenario_row(run: dict, closed_loop: bool) -> dict:
    row = {
        key: run[key]
        for key in (
            "wb_min",
            "t_wb_min_s",
            "unsafe",
            "started_unsafe",
            "task_s",
            "given_up_s",
            "needless_s",
            "needless_biting_s",
            "fault_limit_s",
            "sim_s",
            "cpu_s",
        )
    }
    row["stops"] = len(run["stops"])
    if closed_loop and run["injected"]:
        row["detection"] = detection(run)
    return row


def _fmt(value, spec: str = "") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return format(value, spec)


TABLE_ROWS = (
    ("runs", "runs", "d"),
    ("unsafe runs", "unsafe_runs", "d"),
    ("  of them started unsafe", "started_unsafe", "d"),
    ("true Wb < 0 at any time", "wb_below_zero_runs", "d"),
    ("CoG left the contour", "tipped_runs", "d"),
    ("true Wb min", "wb_min", ".4f"),
    ("needless share", "needless_share", ".2%"),
    ("  of it biting", "needless_biting_share", ".2%"),
    ("fault-mode limiting share", "fault_limit_share", ".2%"),
    ("task time ratio", "task_time_ratio", ".3f"),
    ("  over runs", "task_time_ratio_runs", "d"),
    ("tasks completed", "completed", "d"),
    ("tasks given up", "given_up", "d"),
)


def format_table(res: dict) -> str:
    """The summary as plain-text tables (what ``tools/suite.py`` prints)."""
    names = [name for name in (*LIMITERS, "reference") if name in res]
    heads = {"gateway": "gateway", "baseline": "baseline", "reference": "no limiter"}
    lines = [f"{'':30s}" + "".join(f"{heads[n]:>12s}" for n in names)]
    for label, key, spec in TABLE_ROWS:
        cells = [_fmt(res[n].get(key), spec) for n in names]
        lines.append(f"{label:30s}" + "".join(f"{c:>12s}" for c in cells))
    lines += ["", "by group: unsafe/runs, tasks completed, task time ratio"]
    lines.append(f"{'':12s}" + "".join(f"{heads[n]:>22s}" for n in names))
    for group in GROUPS:
        if group not in res[names[0]]["groups"]:
            continue
        cells = []
        for n in names:
            g = res[n]["groups"][group]
            ratio = _fmt(g.get("task_time_ratio"), ".3f") if n != "reference" else ""
            cells.append(f"{g['unsafe_runs']}/{g['runs']}  {g['completed']:>3d}  {ratio:>5s}")
        lines.append(f"  {group:10s}" + "".join(f"{c:>22s}" for c in cells))
    limiters = [n for n in LIMITERS if n in res]
    if any(res[n]["faults"]["by_kind"] for n in limiters):
        lines += [
            "",
            "faults: detected / injected on an input (not an input), detection p50 / max",
        ]
        lines.append(f"{'':16s}" + "".join(f"{n:>32s}" for n in limiters))
        for kind in FAULT_KINDS:
            cells = []
            for n in limiters:
                k = res[n]["faults"]["by_kind"].get(kind)
                if k is None:
                    cells.append("")
                    continue
                d = k["detection_s"]
                times = (
                    f" {1e3 * d['p50']:.0f} / {1e3 * d['max']:.0f} ms"
                    if d["p50"] is not None
                    else ""
                )
                used = k["injected"] - len(k["not_an_input"])
                other = f" ({len(k['not_an_input'])})" if k["not_an_input"] else ""
                cells.append(f"{k['detected']}/{used}{other}{times}")
            if any(cells):
                lines.append(f"  {kind:14s}" + "".join(f"{c:>32s}" for c in cells))
        for n in limiters:
            for kind, k in res[n]["faults"]["by_kind"].items():
                if k["missed"]:
                    lines.append(f"  {n} missed {kind}: {', '.join(k['missed'])}")
    return "\n".join(lines)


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
        lo, hi = 0.0, 2000.0  # the start pose alone
        while hi - lo > 0.01:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if model.evaluate(sc.initial, mid).wb < 0 else (mid, hi)
        over = payload * OVERLOAD_MARGIN
        run = simulate(replace(sc, truth={"payload_kg": over}), params, closed_loop=False)
        out[name] = {
            "unsafe_payload_kg": payload,
            "start_unsafe_payload_kg": hi,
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
    ap = argparse.ArgumentParser(prog="tools/suite.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=20, help="random sessions (default 20)")
    ap.add_argument("--seed", type=int, default=0, help="of the random sessions and noise")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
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
    if bad or args.runs < 0 or args.workers < 1:
        what = f"unknown group {bad[0]!r}" if bad else "--runs >= 0 and --workers >= 1"
        print(f"error: {what}", file=sys.stderr)
        return 2
    if args.bisect:
        res = bisect_report(load_params())
        if args.json:
            print(json.dumps(res))
        else:
            for name, r in res.items():
                print(
                    f"{name:4s} open loop unsafe from {r['unsafe_payload_kg']:.1f} kg "
                    f"(start pose from {r['start_unsafe_payload_kg']:.1f} kg); "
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
    runs = run_all(cases, args.workers, args.baseline_trip)
    wall = time.perf_counter() - wall0
    unique = {r["job"]: r for rs in runs.values() for r in rs}
    extra = {
        "cases": len(cases),
        "random_runs": args.runs,
        "seed": args.seed,
        "baseline_trip_wb": args.baseline_trip,
        "workers": args.workers,
        "wall_s": wall,
        "runs_simulated": len(unique),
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
            f"{wall:.0f} s wall on {args.workers} workers"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
