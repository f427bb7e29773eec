"""How the scenario suite (tools/suite.py) scores its runs: the metrics of one closed-loop
run (``run_metrics``), the summaries per limiter (``report``) and the printed tables.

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
* task_time_ratio_oracle: the same over the oracle's task time (tools/suite.py
  ``oracle_plan``: the same moves at the fastest speeds that keep the true Wb >= the stop
  bound with the valves' lag), mean over the runs both completed.
* cutting_share: ``needless_biting_share`` under the issue's name (both are kept).
* ci95: 95 % intervals, ``CI_METHOD`` (Wilson for the unsafe runs, a bootstrap over runs
  for the shares and ratios).
* faults: an injected fault is detected when the limiter raises a fault event (``Event``
  kind "fault") for that message, or the cross-monitoring's MODEL_MISMATCH, at or after
  the injection; detection time = that event's time - ``at_s``. A fault on a message
  the limiter does not read (the baseline reads no encoder) is "not an input", not a miss.

``tools/suite.py --json`` prints one object: ``{"gateway": S, "baseline": S, "reference":
S, "suite": {...}, "scenarios": [...]}`` with S = ``{"runs", "unsafe_runs", "started_unsafe",
"wb_below_zero_runs", "tipped_runs", "needless_share", "needless_biting_share",
"cutting_share", "fault_limit_share", "task_time_ratio", "task_time_ratio_oracle" (and
their "_runs"), "ci95": {"unsafe_share", "needless_share", "cutting_share",
"fault_limit_share", "task_time_ratio", "task_time_ratio_oracle": [lo, hi] or null},
"detection_s": {KIND: {"p50", "max", "detected", "injected", "not_an_input",
"after_moving_p50", "after_moving_max", "by_message": {MESSAGE: s or null}}},
"completed", "given_up", "false_alarm_runs", "faults": {"injected", "detected",
"on_inputs", "detection_s": {"p50", "max"}, "by_kind": {KIND: {"injected", "detected",
"detection_s", "after_moving_s", "by_message", "via", "missed", "not_an_input"}}},
"groups": {...}}``; "reference" (open loop) has the safety counts only;
"oracle": ``oracle_summary``. Definitions and the measured table: docs/suite.md.
``python tools/suite_report.py FILE.json`` prints the README's tables from such an object.
"""

from __future__ import annotations

import math
import statistics
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from firmware_model.sim import SimConfig, SimResult
from gateway.core.latches import EventKind
from gateway.network.codec import Codec
from gateway.network.messages import ENCODERS, OPERATOR, OUTRIGGERS, SENSORS
from gateway.network.values import Mode
from gateway.study.scenario import FAULT_KINDS, Scenario

LIMITERS = ("gateway", "baseline")
GROUPS = ("paper", "overload", "faults", "limit", "random")
SENSOR_MESSAGES = (*SENSORS, OPERATOR)  # the core's, in DBC order
NEEDLESS_WB = 0.05  # the fixed reference band of the needless-intervention metric
WORSE_TOL = 1e-3  # a run that started unsafe is unsafe if Wb falls this far below start


class CaseLike(Protocol):
    """What the summaries need of a suite case (tools/suite.py ``Case``)."""

    name: str
    group: str


# -- one run ------------------------------------------------------------------------------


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
        {"t_s": e.t_s, "message": e.fault.message, "kind": e.fault.kind.name}
        for e in result.gateway_events
        if e.kind is EventKind.FAULT and e.fault is not None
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
        "injected": [
            {
                "t_s": f.at_s,
                "message": f.message,
                "kind": f.kind,
                "moving_s": _moving_from(result, f.at_s, ENCODERS.index(f.message))
                if f.message in ENCODERS
                else _moving_from(result, f.at_s),
            }
            for f in sc.faults
        ],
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
    rid = _CODEC.frame_id(OPERATOR)
    times, values = [], []
    for f in result.frames:
        if f.frame.arbitration_id == rid and f.sender == "Remote":
            try:
                sig = _CODEC.decode_signals(OPERATOR, f.frame.data)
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


# -- summary --------------------------------------------------------------------------------


def _pcts(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "max": None}
    return {"p50": float(statistics.median(values)), "max": float(max(values))}


#: The crane "moves" once a joint is this far from where it stood (rad; telescope m).
MOVED = (math.radians(0.5), math.radians(0.5), math.radians(0.5), 0.005)


def _moving_from(result: SimResult, t0: float, joint: int | None = None) -> float | None:
    """The first time at or after ``t0`` at which the true crane has moved (``MOVED``)
    from where it was at ``t0``: ``joint`` (an index; an encoder shows only its own
    joint's motion), or any; None if it never does."""
    i0 = int(np.searchsorted(result.t_s, t0))
    if i0 >= result.t_s.size:
        return None
    q = result.true_joints
    away = np.abs(q[i0:] - q[i0]) > np.array(MOVED)
    moved = away[:, joint] if joint is not None else away.any(axis=1)
    k = int(np.argmax(moved))
    return float(result.t_s[i0 + k]) if moved[k] else None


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
                # after the crane first moved (negative: caught while it still stood)
                "after_moving_s": (
                    hit["t_s"] - inj["moving_s"]
                    if hit and inj.get("moving_s") is not None
                    else None
                ),
                "via": hit["kind"] if hit else None,
            }
        )
    return out


#: The sensor messages each limiter reads; a fault elsewhere is "not an input", not missed.
INPUTS = {"gateway": frozenset(SENSOR_MESSAGES), "baseline": frozenset([*OUTRIGGERS, OPERATOR])}


def _ratios(runs: list[dict], refs: list[dict] | None) -> dict[int, float]:
    """case index -> task time / the reference's, where both completed."""
    out: dict[int, float] = {}
    if refs is not None:
        for i, (r, o) in enumerate(zip(runs, refs, strict=True)):
            if r["completed"] and o["completed"] and o["task_s"] > 0:
                out[i] = r["task_s"] / o["task_s"]
    return out


# -- confidence intervals ---------------------------------------------------------------------

Z95 = 1.959963984540054  # the normal quantile of a two-sided 95 % interval
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20240416  # fixed: the same runs give the same intervals
CI_METHOD = (
    "unsafe runs: Wilson score interval on the count of runs; shares of time and task "
    f"time ratios: percentile bootstrap over runs ({BOOTSTRAP_RESAMPLES} resamples, fixed "
    "seed), the share recomputed as sum / sum on each resample"
)


def wilson(k: int, n: int, z: float = Z95) -> list[float] | None:
    """The Wilson score interval of a share k / n (None for n = 0)."""
    if n <= 0:
        return None
    p = k / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / den
    lo = 0.0 if k == 0 else max(0.0, mid - half)  # exact at the ends, not 1e-19 off
    hi = 1.0 if k == n else min(1.0, mid + half)
    return [lo, hi]


def bootstrap(num: list[float], den: list[float] | None = None) -> list[float] | None:
    """95 % percentile bootstrap over runs of sum(num) / sum(den) (den None: the mean
    of num). None without runs."""
    x = np.asarray(num, dtype=float)
    if x.size == 0:
        return None
    y = np.ones_like(x) if den is None else np.asarray(den, dtype=float)
    if y.sum() <= 0:
        return None
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    idx = rng.integers(0, x.size, size=(BOOTSTRAP_RESAMPLES, x.size))
    top, bottom = x[idx].sum(axis=1), y[idx].sum(axis=1)
    values = top[bottom > 0] / bottom[bottom > 0]
    lo, hi = np.percentile(values, [2.5, 97.5])
    point = x.sum() / y.sum()
    # a percentile interval can miss a skewed estimate by a rounding: never exclude it
    return [float(min(lo, point)), float(max(hi, point))]


def summarise(
    runs: list[dict],
    cases: list[CaseLike],
    opens: list[dict] | None,
    inputs: frozenset[str] = frozenset(SENSOR_MESSAGES),
    oracles: list[dict] | None = None,
) -> dict:
    """S of one limiter (see the module docstring)."""
    operating = sum(r["operating_s"] for r in runs)
    ratio_of = _ratios(runs, opens)  # case index -> task time / the open loop's
    ratios = list(ratio_of.values())
    oracle_of = _ratios(runs, oracles)  # ... / the oracle's
    oracle_ratios = list(oracle_of.values())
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
            "after_moving_s": _pcts(
                [d["after_moving_s"] for d in found if d["after_moving_s"] is not None]
            ),
            "by_message": {d["message"]: d["detection_s"] for d in rows if d["message"] in inputs},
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
            group_oracle = [oracle_of[i] for i in idx if i in oracle_of]
            work = sum(r["operating_s"] for r in sel)
            groups[group] = {
                "runs": len(sel),
                "unsafe_runs": sum(r["unsafe"] for r in sel),
                "started_unsafe": sum(r["started_unsafe"] for r in sel),
                "completed": sum(r["completed"] for r in sel),
                "wb_min": min(r["wb_min"] for r in sel),
                "needless_share": sum(r["needless_s"] for r in sel) / work if work else 0.0,
                "task_time_ratio": float(np.mean(group_ratios)) if group_ratios else None,
                "task_time_ratio_oracle": (float(np.mean(group_oracle)) if group_oracle else None),
            }
    found = [d for d in det if d["detected"]]
    used = [d for d in det if d["message"] in inputs]
    work = [r["operating_s"] for r in runs]
    needless = sum(r["needless_s"] for r in runs) / operating if operating else 0.0
    cutting = sum(r["needless_biting_s"] for r in runs) / operating if operating else 0.0
    unsafe = sum(r["unsafe"] for r in runs)
    ci95 = {
        "unsafe_share": wilson(unsafe, len(runs)),
        "needless_share": bootstrap([r["needless_s"] for r in runs], work),
        "cutting_share": bootstrap([r["needless_biting_s"] for r in runs], work),
        "fault_limit_share": bootstrap([r["fault_limit_s"] for r in runs], work),
        "task_time_ratio": bootstrap(ratios),
        "task_time_ratio_oracle": bootstrap(oracle_ratios),
    }
    detection_s = {
        kind: {
            **k["detection_s"],
            "detected": k["detected"],
            "injected": k["injected"] - len(k["not_an_input"]),
            "not_an_input": len(k["not_an_input"]),
            "after_moving_p50": k["after_moving_s"]["p50"],
            "after_moving_max": k["after_moving_s"]["max"],
            "by_message": k["by_message"],
        }
        for kind, k in by_kind.items()
    }
    return {
        "runs": len(runs),
        "unsafe_runs": unsafe,
        "started_unsafe": sum(r["started_unsafe"] for r in runs),
        "wb_below_zero_runs": sum(r["below_zero"] for r in runs),
        "tipped_runs": sum(r["tipped_s"] is not None for r in runs),
        "wb_min": min(r["wb_min"] for r in runs) if runs else None,
        "operating_s": operating,
        "intervention_s": sum(r["intervention_s"] for r in runs),
        "needless_share": needless,
        "needless_biting_share": cutting,
        "cutting_share": cutting,  # the same: needless and cutting the lever's request
        "fault_limit_share": (
            sum(r["fault_limit_s"] for r in runs) / operating if operating else 0.0
        ),
        "task_time_ratio": float(np.mean(ratios)) if ratios else None,
        "task_time_ratio_runs": len(ratios),
        "task_time_ratio_oracle": float(np.mean(oracle_ratios)) if oracle_ratios else None,
        "task_time_ratio_oracle_runs": len(oracle_ratios),
        # tasks the oracle completes and this limiter does not (given up, or cut off)
        "oracle_completed_missed": (
            sum(o["completed"] and not r["completed"] for r, o in zip(runs, oracles, strict=True))
            if oracles is not None
            else None
        ),
        "ci95": ci95,
        "detection_s": detection_s,
        "completed": sum(r["completed"] for r in runs),
        "given_up": sum(r["given_up_s"] is not None for r in runs),
        "stops": sum(len(r["stops"]) for r in runs),
        # runs with nothing injected in which a fault was latched all the same
        "false_alarm_runs": sum(bool(r["faults"]) and not r["injected"] for r in runs),
        "faults": {
            "injected": len(det),
            "detected": len(found),
            "on_inputs": len(used),  # injected on a message this limiter reads
            "detection_s": _pcts([d["detection_s"] for d in found]),
            "by_kind": by_kind,
        },
        "groups": groups,
    }


def oracle_summary(oracles: list[dict], cases: list[CaseLike]) -> dict:
    """What the oracle did (tools/suite.py ``oracle_plan``): plans feasible, tasks
    completed, groups of moves slowed (s < 1), the least s and the least true Wb."""
    scales = [s for o in oracles for s in o["scales"]]
    feasible = [o for o in oracles if o["feasible"]]
    groups = {}
    for group in GROUPS:
        sel = [o for o, c in zip(oracles, cases, strict=True) if c.group == group]
        if sel:
            groups[group] = {
                "runs": len(sel),
                "feasible": sum(o["feasible"] for o in sel),
                "completed": sum(o["completed"] for o in sel),
            }
    return {
        "runs": len(oracles),
        "feasible": len(feasible),
        "completed": sum(o["completed"] for o in oracles),
        "move_groups": len(scales),
        "slowed_groups": sum(s < 1.0 for s in scales),
        "scale_min": min(scales) if scales else None,
        "wb_min_feasible": min((o["wb_min"] for o in feasible), default=None),
        "wb_stop": oracles[0]["wb_stop"] if oracles else None,
        "groups": groups,
    }


def report(cases: list[CaseLike], runs: dict[str, list[dict]], extra: dict) -> dict:
    oracles = runs.get("oracle")
    out: dict = {
        name: summarise(runs[name], cases, runs["open"], INPUTS[name], oracles)
        for name in runs
        if name not in ("open", "oracle")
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
    if oracles is not None:
        out["oracle"] = oracle_summary(oracles, cases)
    out["suite"] = {
        "needless_wb": NEEDLESS_WB,
        "worse_tol": WORSE_TOL,
        "ci95_method": CI_METHOD,
        **extra,
    }
    names = [name for name in (*LIMITERS, "open") if name in runs]
    out["scenarios"] = [
        {
            "name": case.name,
            "group": case.group,
            **{name: _scenario_row(runs[name][i], name != "open") for name in names},
            **({"oracle": _oracle_row(oracles[i])} if oracles is not None else {}),
        }
        for i, case in enumerate(cases)
    ]
    return out


def _oracle_row(o: dict) -> dict:
    keys = ("feasible", "completed", "task_s", "scales", "blocked_group", "wb_min")
    return {key: o[key] for key in keys}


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
    ("  of it cutting a request", "cutting_share", ".2%"),
    ("fault-mode limiting share", "fault_limit_share", ".2%"),
    ("task time / unlimited", "task_time_ratio", ".3f"),
    ("  over runs", "task_time_ratio_runs", "d"),
    ("task time / oracle", "task_time_ratio_oracle", ".3f"),
    ("  over runs", "task_time_ratio_oracle_runs", "d"),
    ("oracle's tasks not completed", "oracle_completed_missed", "d"),
    ("tasks completed", "completed", "d"),
    ("tasks given up", "given_up", "d"),
)


CI_ROWS = (
    ("unsafe_share", ".2%"),
    ("needless_share", ".2%"),
    ("cutting_share", ".2%"),
    ("fault_limit_share", ".1%"),
    ("task_time_ratio", ".3f"),
    ("task_time_ratio_oracle", ".3f"),
)


def _ci(ci: list[float] | None, spec: str) -> str:
    return "-" if ci is None else f"{format(ci[0], spec)} .. {format(ci[1], spec)}"


def format_table(res: dict) -> str:
    """The summary as plain-text tables (what ``tools/suite.py`` prints)."""
    names = [name for name in (*LIMITERS, "reference") if name in res]
    heads = {"gateway": "gateway", "baseline": "baseline", "reference": "no limiter"}
    lines = [f"{'':30s}" + "".join(f"{heads[n]:>12s}" for n in names)]
    for label, key, spec in TABLE_ROWS:
        cells = [_fmt(res[n].get(key), spec) for n in names]
        lines.append(f"{label:30s}" + "".join(f"{c:>12s}" for c in cells))
    limiters = [n for n in LIMITERS if n in res]
    lines += ["", "95 % intervals (" + res.get("suite", {}).get("ci95_method", "") + ")"]
    for key, spec in CI_ROWS:
        cells = [_ci(res[n]["ci95"].get(key), spec) for n in limiters]
        lines.append(f"  {key:28s}" + "".join(f"{c:>24s}" for c in cells))
    if "oracle" in res:
        o = res["oracle"]
        lines += [
            "",
            f"oracle: {o['feasible']}/{o['runs']} plans keep the true Wb >= "
            f"{_fmt(o['wb_stop'], '.2f')}, {o['completed']} tasks completed; "
            f"{o['slowed_groups']} of {o['move_groups']} groups of moves slowed "
            f"(least s {_fmt(o['scale_min'], '.3f')})",
        ]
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


# -- the README's tables ----------------------------------------------------------------------


def _pct(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{100.0 * x:.{digits}f} %"


def _pct_ci(ci: list[float] | None, digits: int = 2) -> str:
    if ci is None:
        return ""
    return f" [{100.0 * ci[0]:.{digits}f} - {100.0 * ci[1]:.{digits}f} %]"


def _ratio(s: dict, key: str) -> str:
    value = s.get(key)
    if value is None:
        return f"- ({s[key + '_runs']})"
    ci = s["ci95"].get(key)
    band = f" [{ci[0]:.3f} - {ci[1]:.3f}]" if ci else ""
    return f"{value:.3f}{band} ({s[key + '_runs']} runs)"


def _seconds(x: float | None) -> str:
    if x is None:
        return "-"
    return f"{1e3 * x:.0f} ms" if x < 1.0 else f"{x:.2f} s"


def markdown_tables(res: dict) -> str:
    """The README's suite tables (markdown) from a ``tools/suite.py --json`` object; 95 %
    intervals in square brackets (``suite.ci95_method``)."""
    g, b, ref = res["gateway"], res["baseline"], res["reference"]
    o = res.get("oracle")
    lines = [
        "| | gateway | baseline | no limiter |",
        "|---|---|---|---|",
        f"| runs | {g['runs']} | {b['runs']} | {ref['runs']} |",
    ]
    cells = [f"{s['unsafe_runs']}{_pct_ci(s['ci95']['unsafe_share'])}" for s in (g, b)]
    lines.append(
        f"| unsafe runs (true Wb below 0; gateway must be 0) | **{cells[0]}** | {cells[1]} "
        f"| {ref['unsafe_runs']} |"
    )
    for label, key in (
        ("needless intervention, share of operating time (target <= 1 %)", "needless_share"),
        ("of it cutting a request (target <= 0.3 %)", "cutting_share"),
        ("limiting under a latched fault (share)", "fault_limit_share"),
    ):
        digits = 1 if key == "fault_limit_share" else 2
        cells = [f"{_pct(s[key], digits)}{_pct_ci(s['ci95'][key], digits)}" for s in (g, b)]
        lines.append(f"| {label} | {cells[0]} | {cells[1]} | - |")
    lines.append(
        f"| task time / unlimited (runs both completed) | {_ratio(g, 'task_time_ratio')} "
        f"| {_ratio(b, 'task_time_ratio')} | 1 |"
    )
    if o is not None:
        lines.append(
            "| task time / oracle (runs both completed; target <= 1.05) "
            f"| {_ratio(g, 'task_time_ratio_oracle')} | {_ratio(b, 'task_time_ratio_oracle')} "
            f"| oracle completes {o['completed']} |"
        )
    lines.append(
        f"| tasks completed / given up | {g['completed']} / {g['given_up']} "
        f"| {b['completed']} / {b['given_up']} | {ref['completed']} / {ref['given_up']} |"
    )
    if o is not None:
        lines.append(
            "| of the oracle's tasks, not completed | "
            f"{g['oracle_completed_missed']} of {o['completed']} "
            f"| {b['oracle_completed_missed']} of {o['completed']} | - |"
        )
    lines.append(
        "| runs with nothing injected that latched a fault (false alarms) "
        f"| {g['false_alarm_runs']} | {b['false_alarm_runs']} | - |"
    )
    kinds = [k for k in FAULT_KINDS if k in g["detection_s"] or k in b["detection_s"]]
    if kinds:
        lines += [
            "",
            "| fault kind | gateway: detected / injected, p50 / max | after the crane moved"
            " | baseline |",
            "|---|---|---|---|",
        ]
        for kind in kinds:
            cells = []
            for s in (g, b):
                d = s["detection_s"].get(kind)
                if d is None:
                    cells.append("-")
                    continue
                times = (
                    f", {_seconds(d['p50'])} / {_seconds(d['max'])}"
                    if d["p50"] is not None
                    else ", never"
                )
                other = f" ({d['not_an_input']} not an input)" if d["not_an_input"] else ""
                cells.append(f"{d['detected']}/{d['injected']}{times}{other}")
            d = g["detection_s"].get(kind) or {}
            moved = (
                f"{_seconds(d['after_moving_p50'])} / {_seconds(d['after_moving_max'])}"
                if d.get("after_moving_p50") is not None
                else "-"
            )
            lines.append(f"| {kind} | {cells[0]} | {moved} | {cells[1]} |")
        lines += _by_sensor(g["detection_s"])
    return "\n".join(lines)


def _by_sensor(detection_s: dict) -> list[str]:
    """The gateway's detection time per sensor of the value faults (stuck, drift)."""
    kinds = [k for k in ("stuck", "drift") if detection_s.get(k, {}).get("by_message")]
    if not kinds:
        return []
    listed = detection_s[kinds[0]]["by_message"]
    messages = [m for m in SENSOR_MESSAGES if m in listed]  # DBC order, however stored
    lines = ["", "| sensor | " + " | ".join(f"{k}: detected after" for k in kinds) + " |"]
    lines.append("|---|" + "---|" * len(kinds))
    for m in messages:
        cells = []
        for k in kinds:
            t = detection_s[k]["by_message"].get(m)
            cells.append("never" if t is None else _seconds(t))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return lines


ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = ROOT / "docs" / "suite.md"  # holds the same tables, between the same markers
MEASURED = ROOT / "docs" / "suite-measured.json"  # the README's run, without "scenarios"
MARKERS = ("<!-- suite:begin -->", "<!-- suite:end -->")


def measured_command(res: dict) -> str:
    """The command line that made ``res``, and how long it took."""
    suite = res["suite"]
    trip = suite.get("baseline_trip_wb", 0.0)
    extra = f" --baseline-trip {trip}" if trip else ""
    reused = suite.get("runs_from_checkpoint", 0)
    if reused >= suite["runs_simulated"]:
        wall = "every run taken from a larger suite's --checkpoint"
    else:
        wall = f"{suite['wall_s'] / 60:.0f} min wall on the shared 2-core machine"
        if reused:
            wall += f" for the {suite['runs_simulated'] - reused} not in the --checkpoint"
    return (
        f"Measured with `.venv/bin/python tools/suite.py --runs {suite['random_runs']} "
        f"--seed {suite['seed']} --jobs {suite['jobs']}{extra} --json` ({suite['cases']} "
        f"scenarios, {suite['runs_simulated']} runs simulated in {suite['cpu_s'] / 60:.0f} "
        f"min of CPU, {wall}; `tools/suite_report.py` printed the tables; 95 % intervals "
        "in square brackets):"
    )


def readme_block(res: dict) -> str:
    return "\n".join([MARKERS[0], measured_command(res), "", markdown_tables(res), MARKERS[1]])


def readme_section(text: str) -> str | None:
    """What README.md holds between the markers (None: no markers)."""
    a, b = text.find(MARKERS[0]), text.find(MARKERS[1])
    return None if a < 0 or b < a else text[a : b + len(MARKERS[1])]


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json
    import sys

    ap = argparse.ArgumentParser(
        prog="tools/suite_report.py",
        description="The README's suite tables from a `tools/suite.py --json` output.",
    )
    ap.add_argument("json", help="the file tools/suite.py --json wrote ('-': stdin)")
    ap.add_argument(
        "--readme",
        action="store_true",
        help="put the tables into README.md and docs/suite.md (between the markers) and "
        "the summary into docs/suite-measured.json (tests/test_suite.py compares them)",
    )
    args = ap.parse_args(argv)
    if args.json == "-":
        text = sys.stdin.read()
    else:
        with open(args.json, encoding="utf-8") as f:
            text = f.read()
    res = json.loads(text)
    if not args.readme:
        print(measured_command(res) + "\n\n" + markdown_tables(res))
        return 0
    texts = {path: path.read_text(encoding="utf-8") for path in (README, DOCS)}
    for path, text in texts.items():
        old = readme_section(text)
        if old is None:
            print(f"error: {path} has no {MARKERS[0]} ... {MARKERS[1]}", file=sys.stderr)
            return 1
        texts[path] = text.replace(old, readme_block(res))
    for path, text in texts.items():
        path.write_text(text, encoding="utf-8")
    summary = {k: v for k, v in res.items() if k != "scenarios"}
    MEASURED.write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"README.md, docs/suite.md and {MEASURED.relative_to(ROOT)} written")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
