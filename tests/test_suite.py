"""The scenario suite (tools/suite.py) in small, and the baseline limiter it compares with.

A fast subset of ``python tools/suite.py``: overloaded variants I and III, the operator at
the limit and two random sessions with both limiters, ``--json`` on one session, and every
message-level fault on every sensor message with the gateway, each run cut off 0.3 s after
the injection (only the detection is looked at); the oracle on its own (trajectory model
only), the two random sessions once more in one process (parallel == serial), a
checkpoint, the intervals, and the README's tables against the stored measurement.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from rigs import PAPER_START, CoreRig

from firmware_model.baseline import ALLOWED, CUT, BaselineLimiter
from gateway.core.latches import EventKind
from gateway.core.limits import DIRECTIONS
from gateway.crane.joints import Joints
from gateway.crane.stability import CraneModel
from gateway.network.codec import Codec
from gateway.network.values import Mode, StopReason
from gateway.study.scenario import Move, load_scenario, parse_scenario
from gateway.study.trajectory import run as trajectory

ROOT = Path(__file__).resolve().parent.parent
import suite  # noqa: E402  (tools/suite.py; the worker processes unpickle suite._job by name)
import suite_report  # noqa: E402
from suite_report import bootstrap, detection, markdown_tables, report, wilson  # noqa: E402

from firmware_model.crane import truth_params  # noqa: E402
from firmware_model.valves import ValveConfig  # noqa: E402

SHORT = """
name = "short slew"
payload_kg = 560.0
[initial]
slew = 135.0
inner = 112.0
outer = 147.0
telescope = 4.5
[[move]]
joint = "slew"
delta = -40.0
"""
MESSAGE_LEVEL = ("bad_crc", "bad_counter", "silence", "out_of_range")
AT_S = 1.2


@pytest.fixture(scope="module")
def printed():
    """``tools/suite.py --json`` on one short random session: what it prints."""
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        code = suite.main(["--json", "--only", "random", "--runs", "1"])
    assert code == 0
    return buffer.getvalue()


@pytest.fixture(scope="module")
def result():
    """The overloaded variants I and III, the operator at the limit and
    two random sessions (one unsafe without a limiter, one safe), with both limiters."""
    names = ("overload I", "overload III", "operator at limit (slew)")
    cases = [c for c in suite.fixed_cases() if c.name in names]
    cases += suite.random_cases(2, seed=0)
    runs = suite.run_all(cases, workers=2)
    return json.loads(json.dumps(suite.report(cases, runs, {})))


@pytest.fixture(scope="module")
def fault_runs():
    base = parse_scenario(SHORT, "short.toml")
    cases = suite.fault_cases(base, kinds=MESSAGE_LEVEL, at_s=AT_S, max_s=AT_S + 0.3)
    runs = suite.run_all(cases, workers=2, limiters=("gateway",))
    return cases, runs


def test_json_is_one_object_with_the_keys(printed, result):
    assert printed.count("\n") == 1  # exactly one JSON object, on one line
    for res in (json.loads(printed), result):
        for name in ("gateway", "baseline"):
            s = res[name]
            for key in ("runs", "unsafe_runs", "needless_share", "task_time_ratio", "faults"):
                assert key in s, (name, key)
            assert set(s["faults"]) >= {"injected", "detected", "detection_s"}
            assert set(s["faults"]["detection_s"]) == {"p50", "max"}
        assert {"reference", "suite", "scenarios"} <= set(res)
    assert result["gateway"]["runs"] == result["baseline"]["runs"] == 5
    for res in (json.loads(printed), result):
        for name in ("gateway", "baseline"):
            s = res[name]
            assert isinstance(s["cutting_share"], float)
            assert s["cutting_share"] == s["needless_biting_share"]
            assert 0.0 <= s["cutting_share"] <= s["needless_share"] <= 1.0
            ratio = s["task_time_ratio_oracle"]
            assert ratio is None or (isinstance(ratio, float) and ratio > 0.0)
            assert isinstance(s["task_time_ratio_oracle_runs"], int)
            assert isinstance(s["detection_s"], dict)
            assert set(s["ci95"]) >= {"unsafe_share", "needless_share", "cutting_share"}
        assert {"runs", "feasible", "completed", "slowed_groups"} <= set(res["oracle"])


def test_the_gateway_keeps_overloads_and_the_operator_at_the_limit_safe(result):
    groups = result["gateway"]["groups"]
    assert groups["overload"]["unsafe_runs"] == 0
    assert groups["limit"]["unsafe_runs"] == 0
    assert groups["random"]["unsafe_runs"] == 0
    # ... where the crane without a limiter does go below Wb = 0, from a safe start
    rows = {row["name"]: row for row in result["scenarios"]}
    for name in ("overload I", "overload III", "operator at limit (slew)", "random 0"):
        assert rows[name]["open"]["wb_min"] < 0.0, name
        assert rows[name]["open"]["started_unsafe"] is False, name


def test_the_readme_table_is_printed_from_the_json(result, fault_runs):
    table = markdown_tables(result).splitlines()
    assert table[0] == "| | gateway | baseline | no limiter |"
    labels = [line.split("|")[1].strip() for line in table[2:]]
    assert labels[0] == "runs" and any(label.startswith("task time / oracle") for label in labels)
    assert all(line.count("|") == 5 for line in table)
    cases, runs = fault_runs
    faults = markdown_tables(
        json.loads(json.dumps(report(cases, {**runs, "baseline": runs["gateway"]}, {})))
    )
    assert "| bad_crc | 9/9, " in faults


def test_the_readmes_suite_tables_are_the_stored_measurement():
    """The suite tables of README.md and docs/suite.md are what tools/suite_report.py
    prints from the stored summary of the measured run (docs/suite-measured.json; made
    by ``--readme``)."""
    stored = json.loads(suite_report.MEASURED.read_text(encoding="utf-8"))
    for path in (suite_report.README, suite_report.DOCS):
        text = path.read_text(encoding="utf-8")
        assert suite_report.readme_section(text) == suite_report.readme_block(stored), path
    assert stored["gateway"]["unsafe_runs"] == 0


def test_the_baselines_numbers_are_computed(result):
    b = result["baseline"]
    assert isinstance(b["unsafe_runs"], int) and 0 <= b["unsafe_runs"] <= b["runs"]
    assert 0.0 <= b["needless_share"] <= 1.0
    assert b["task_time_ratio"] is None or b["task_time_ratio"] > 0.0
    # the one robust comparison: the baseline is never safer than the gateway here
    assert b["unsafe_runs"] >= result["gateway"]["unsafe_runs"]


def test_message_level_faults_are_detected_within_100_ms(fault_runs):
    cases, runs = fault_runs
    for case, run in zip(cases, runs["gateway"], strict=True):
        (d,) = detection(run)
        assert d["detected"], case.name
        # OperatorRequest has a 20 ms cycle: its timeout and counter score take 5 cycles
        # (100 ms) plus up to one decision period; every sensor has 10 ms
        limit = 0.11 if d["message"] == "OperatorRequest" else 0.1
        assert 0.0 < d["detection_s"] <= limit, (case.name, d)


#: Value faults that keep counter and CRC valid, on sensors the short slew exercises: the
#: slew encoder stuck while it is driven, the other encoders drifting while they stand, and
#: the load cells whose support the slew loads or unloads, frozen.
VALUE_FAULTS = (
    "SlewEncoder stuck",
    "InnerBoomEncoder drift",
    "OuterBoomEncoder drift",
    "TelescopeEncoder drift",
    "OutriggerLoad1 stuck",
    "OutriggerLoad2 stuck",
    "OutriggerLoad3 stuck",
)


def test_stuck_and_drifting_sensors_are_caught_by_plausibility():
    base = parse_scenario(SHORT, "short.toml")
    cases = suite.fault_cases(base, kinds=("stuck", "drift"), at_s=AT_S, max_s=AT_S + 2.5)
    cases = [c for c in cases if c.name in VALUE_FAULTS]
    assert len(cases) == len(VALUE_FAULTS)
    runs = suite.run_all(cases, workers=2, limiters=("gateway",))
    for case, run in zip(cases, runs["gateway"], strict=True):
        (d,) = detection(run)
        assert d["detected"] and d["via"] == "IMPLAUSIBLE", (case.name, d)
        assert 0.0 < d["detection_s"] <= 2.0, (case.name, d)
        assert not run["unsafe"], case.name


def test_random_sessions_are_seeded_and_mixed(params, model):
    a = suite.random_cases(8, seed=3, params=params)
    assert [c.toml for c in a] == [c.toml for c in suite.random_cases(8, 3, params)]
    assert [c.toml for c in a] != [c.toml for c in suite.random_cases(8, 4, params)]
    wb = [suite.open_loop_wb_min(c, model) for c in a]
    assert any(w < 0 for w in wb) and any(w > 0 for w in wb)
    for case in a:
        sc = case.scenario()
        assert model.evaluate(sc.initial, sc.payload_kg).wb >= suite.START_WB[0] - 1e-3


def test_every_scenario_of_the_suite_is_a_loadable_file(tmp_path):
    assert suite.main(["--write", str(tmp_path), "--runs", "3"]) == 0
    files = sorted(tmp_path.glob("*.toml"))
    assert len(files) == 3 + 3 + 9 * 7 + 2 + 3
    for path in files:
        load_scenario(path)
    for path in sorted((ROOT / "scenarios").rglob("*.toml")):
        sc = load_scenario(path)
        again = parse_scenario(suite.scenario_toml(sc), "again.toml")
        assert [(m.joint, m.parallel) for m in again.moves] == [
            (m.joint, m.parallel) for m in sc.moves
        ]
        for a, b in zip(again.moves, sc.moves, strict=True):
            assert math.isclose(a.delta, b.delta, abs_tol=1e-9)
        for a, b in zip(again.initial.as_tuple(), sc.initial.as_tuple(), strict=True):
            assert math.isclose(a, b, abs_tol=1e-9)
        assert again.truth == sc.truth and again.payload_kg == sc.payload_kg


# -- the oracle, the intervals, the parallel runs ----------------------------------------------


def _oracle_cases(params):
    names = ("variant III", "overload I", "overload III", "operator at limit (slew)")
    cases = [c for c in suite.fixed_cases() if c.name in names]
    return cases + suite.random_cases(10, seed=0, params=params)


def test_the_oracle_keeps_the_true_wb_above_the_stop_bound_on_its_own_plan(params):
    for case in _oracle_cases(params):
        sc = case.scenario()
        plan = suite.oracle_plan(sc, params)
        truth, payload = truth_params(params, sc)
        path = trajectory(CraneModel(truth), sc, 0.001, payload).statics.wb  # its own model
        if plan["feasible"]:
            assert plan["wb_min"] >= params.gateway.wb_stop, case.name
            assert path.min() >= params.gateway.wb_stop - 1e-4, case.name  # finer grid
            assert len(plan["scales"]) == len(plan["full_s"]) >= 1
            assert all(suite.ORACLE_S_MIN <= s <= 1.0 for s in plan["scales"]), case.name
        else:  # not feasible only where the moves themselves go below the bound
            assert path.min() < params.gateway.wb_stop + 1e-4, case.name
            assert plan["blocked_group"] is not None


def test_the_oracle_slows_a_move_that_would_coast_past_the_bound_and_no_more(params):
    """The telescope run out at the limit, cut to end just above Wb = 0: at full speed the
    valves' lag would carry it below, so the oracle slows it, to the fastest safe speed."""
    sc = load_scenario(ROOT / "scenarios" / "operator_at_limit_telescope.toml")
    model = CraneModel(params)
    q0 = np.asarray(sc.initial.as_tuple())

    def wb_at(extra_m):
        q = q0.copy()
        q[3] += extra_m
        return model.evaluate_batch(q[None, :], sc.payload_kg).wb[0]

    lo, hi = 0.0, 5.0  # the extension at which Wb = 0.0005
    while hi - lo > 1e-6:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if wb_at(mid) > 0.0005 else (lo, mid)
    short = dataclasses.replace(sc, moves=(Move("telescope", lo),))
    plan = suite.oracle_plan(short, params)
    assert plan["feasible"]
    (s,) = plan["scales"]
    assert 0.0 < s < 1.0
    v = params.drive_speeds["telescope"]
    valves = ValveConfig()

    def coasted(scale):  # the telescope let go at the target at this speed
        return wb_at(lo + scale * v * suite.coast_s(scale, valves))

    assert coasted(s) >= 0.0 > coasted(min(1.0, s + 2 * suite.ORACLE_TOL))
    assert plan["extra_s"] == pytest.approx(plan["full_s"][0] * (1 / s - 1))


def test_the_oracle_at_full_speed_takes_the_unlimited_runs_time(result):
    for row in result["scenarios"]:
        o, open_run = row["oracle"], row["open"]
        if not o["completed"]:
            continue
        assert o["task_s"] >= open_run["task_s"], row["name"]  # never faster than unlimited
        if all(s == 1.0 for s in o["scales"]):
            assert o["task_s"] == open_run["task_s"], row["name"]
    rows = {row["name"]: row for row in result["scenarios"]}
    # random 1 stays safe at full speed: the oracle completes it, unslowed
    assert rows["random 1"]["oracle"]["completed"] and rows["random 1"]["open"]["wb_min"] > 0
    assert rows["random 1"]["oracle"]["task_s"] == rows["random 1"]["open"]["task_s"]
    assert not rows["overload I"]["oracle"]["feasible"]  # its own set-down is below 0
    g = result["gateway"]
    assert g["task_time_ratio_oracle_runs"] <= result["oracle"]["completed"]


def _without_timing(rows):
    def strip(value):
        return {k: v for k, v in value.items() if k != "cpu_s"}

    return [{k: strip(v) if isinstance(v, dict) else v for k, v in row.items()} for row in rows]


def test_parallel_runs_give_the_serial_runs_results(result):
    cases = suite.random_cases(2, seed=0)
    serial = report(cases, suite.run_all(cases, workers=1), {})
    parallel = [row for row in result["scenarios"] if row["name"] in ("random 0", "random 1")]
    assert _without_timing(json.loads(json.dumps(serial["scenarios"]))) == _without_timing(parallel)


def test_a_checkpoint_resumes_without_running_again(tmp_path, monkeypatch):
    base = parse_scenario(SHORT, "short.toml")
    cases = suite.fault_cases(
        base, messages=("SlewEncoder",), kinds=("bad_crc",), at_s=AT_S, max_s=AT_S + 0.2
    )
    path = tmp_path / "runs.jsonl"
    first = suite.run_all(cases, workers=1, limiters=("gateway",), checkpoint=path)
    assert len(path.read_text().splitlines()) == 2  # the gateway's run and the open loop's

    def no_more(*args):
        raise AssertionError("run again")

    monkeypatch.setattr(suite, "_job", no_more)
    again = suite.run_all(cases, workers=1, limiters=("gateway",), checkpoint=path)
    assert json.loads(json.dumps(first)) == again


def test_detection_per_kind_is_null_where_never_detected(fault_runs):
    cases, runs = fault_runs
    res = report(cases, runs, {})
    det = res["gateway"]["detection_s"]
    assert set(det) == set(MESSAGE_LEVEL)
    for d in det.values():
        assert d["detected"] == d["injected"] == len(suite.SENSOR_MESSAGES)
        assert 0.0 < d["p50"] <= d["max"] <= 0.11
    blind = {k: [dict(r, faults=[]) for r in v] if k == "gateway" else v for k, v in runs.items()}
    for d in report(cases, blind, {})["gateway"]["detection_s"].values():
        assert d["p50"] is None and d["max"] is None and d["detected"] == 0


def test_the_intervals_contain_their_estimates(result):
    for name in ("gateway", "baseline"):
        s = result[name]
        points = {
            "unsafe_share": s["unsafe_runs"] / s["runs"],
            "needless_share": s["needless_share"],
            "cutting_share": s["cutting_share"],
            "fault_limit_share": s["fault_limit_share"],
            "task_time_ratio": s["task_time_ratio"],
            "task_time_ratio_oracle": s["task_time_ratio_oracle"],
        }
        for key, point in points.items():
            ci = s["ci95"][key]
            if point is None:
                assert ci is None, (name, key)
                continue
            assert ci[0] <= point <= ci[1], (name, key, ci, point)
    assert wilson(0, 1000) == [0.0, pytest.approx(0.00383, abs=1e-5)]
    lo, hi = wilson(15, 91)
    assert lo < 15 / 91 < hi
    data = [0.0, 1.0, 0.5, 2.0, 0.0, 3.0]
    assert bootstrap(data, [1.0] * 6) == bootstrap(data, [1.0] * 6)  # seeded
    assert bootstrap([], []) is None


# -- the baseline limiter on its own ---------------------------------------------------------

CODEC = Codec()


def test_baseline_cuts_the_fixed_functions_below_its_threshold(params):
    model = CraneModel(params)
    safe = Joints.from_human(10.0, 112.0, 147.0, 4.5)  # past variant III's minimum
    rig = CoreRig(model, 560.0, safe, core=BaselineLimiter(model, CODEC.tables))
    rig.run(1.5)
    d = rig.last
    assert d.mode is Mode.NORMAL and d.stop is None
    assert d.status.wb_measured == pytest.approx(model.evaluate(safe, 560.0).wb, abs=2e-3)
    assert math.isnan(d.status.wb_model)  # no model channel
    rig.sensors.payload_kg = 750.0  # the same pose, Wb < 0
    assert model.evaluate(safe, 750.0).wb < 0
    rig.run(1.0)
    d = rig.last
    assert d.mode is Mode.LIMITING and d.stop is None  # cut, not stopped
    for joint, sign in DIRECTIONS:
        pct = getattr(d.limits, f"{joint}_{'pos' if sign > 0 else 'neg'}_pct")
        assert pct == (0.0 if (joint, sign) in CUT else 100.0), (joint, sign)
    assert {("inner", 1), ("outer", 1), ("telescope", -1)} == ALLOWED
    rig.sensors.payload_kg = 560.0  # back well above trip + hysteresis: the cut lifts
    rig.run(1.0)
    assert rig.last.mode is Mode.NORMAL


def test_baseline_ignores_the_encoders_but_not_a_load_cell(params):
    model = CraneModel(params)
    rig = CoreRig(model, 560.0, PAPER_START, core=BaselineLimiter(model, CODEC.tables))
    rig.run(1.5)
    rig.run(0.5, skip=frozenset({"SlewEncoder"}))
    assert rig.last.mode is Mode.NORMAL and not rig.last.faults
    done = len(rig.decisions)
    rig.run(0.5, skip=frozenset({"OutriggerLoad3"}))
    decisions, d = rig.decisions[done:], rig.last
    assert d.mode is Mode.FAULT and {f.message for f in d.faults} == {"OutriggerLoad3"}
    assert any(
        e.kind is EventKind.STOP and e.reason is StopReason.FAULT
        for x in decisions
        for e in x.events
    )
