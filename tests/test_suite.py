"""The scenario suite (tools/suite.py) in small, and the baseline limiter it compares with.

A fast subset of ``python tools/suite.py``: overloaded variants I and III, the operator at
the limit and two random sessions with both limiters, ``--json`` on one session, and every
message-level fault on every sensor message with the gateway, each run cut off 0.3 s after
the injection (only the detection is looked at).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import pytest
from rigs import PAPER_START, CoreRig

from firmware_model.baseline import ALLOWED, CUT, BaselineLimiter
from gateway.core.latches import EventKind
from gateway.core.limits import DIRECTIONS
from gateway.crane.joints import Joints
from gateway.crane.stability import CraneModel
from gateway.network.codec import Codec
from gateway.network.values import Mode, StopReason
from gateway.study.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parent.parent
import suite  # noqa: E402  (tools/suite.py; the worker processes unpickle suite._job by name)
from suite_report import detection  # noqa: E402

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
