"""``crane-gateway bench``: the nodes in real time on a live (virtual) bus against the
gateway service in another thread; the verdict from the scenario's [expect] table."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from rigs import GW, RunningService

from gateway.cli import main
from gateway.core.decide import GatewayCore

FAULT_SCENARIO = """
name = "encoder fault on the live bench"
payload_kg = 560.0
[initial]
slew = 135.0
inner = 112.0
outer = 139.8
telescope = 2.4
[[move]]
joint = "outer"
delta = 5.0
[[fault]]
at_s = 2.0
message = "InnerBoomEncoder"
kind = "bad_crc"
[expect]
wb_min_above = 0.0
stop_within_ms = {stop_ms}
"""


@pytest.fixture
def gateway(model):
    """The gateway service on virtual channel 'bench-live', in a thread."""
    running = RunningService("bench-live", GatewayCore(model, GW.tables))
    yield running.service
    running.stop(timeout=5.0)


# PASS: a bound only a hung gateway misses; FAIL: one no gateway can meet (the fault takes
# five 10 ms frames to latch). What the stop's delay is, tools/bench.py measures.
@pytest.mark.parametrize(("stop_ms", "verdict", "code"), [(10_000, "PASS", 0), (1, "FAIL", 1)])
def test_bench_verdict_against_a_live_gateway(gateway, tmp_path, capsys, stop_ms, verdict, code):
    scenario = tmp_path / "fault.toml"
    scenario.write_text(FAULT_SCENARIO.format(stop_ms=stop_ms))
    rc = main(
        [
            "bench",
            str(scenario),
            "--interface",
            "virtual",
            "--channel",
            "bench-live",
            "--max-s",
            "3.5",
            # the gateway is a thread of this process: on a loaded machine it may miss its
            # cycle, which is timing (tools/bench.py), not the verdict under test here
            "--limits-gap-ms",
            "3500",
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert (rc, out["verdict"]) == (code, verdict), out
    # the fault's stop (a starved gateway thread may also stop earlier on its inputs' ages,
    # which is its safe state, not the verdict under test)
    stops = list(zip(out["stops_s"], out["stop_reasons"], strict=True))
    assert any(t > 2.0 and reason == "FAULT" for t, reason in stops), stops
    assert out["frames_received"] > 0  # the gateway's limits, status and stop frames
    if code:
        assert "GatewayStop after the fault" in out["reasons"][0]


def test_bench_unknown_expect_key_is_refused_when_read(tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    scenario.write_text(FAULT_SCENARIO.format(stop_ms=150).replace("wb_min_above", "colour"))
    argv = ["bench", str(scenario), "--interface", "virtual", "--channel", "nobody"]
    assert main([*argv, "--max-s", "2.5", "--json"]) == 2  # before a frame is sent
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.splitlines() == [
        f"error: {scenario}: expect.colour: unknown key "
        "(known: wb_min_above, stop_within_ms, done_within_s, max_stops)"
    ]


def test_bench_fails_with_nobody_on_the_bus(capsys):
    """The issue's run: no gateway, so no GatewayLimits: FAIL, never PASS."""
    session = Path(__file__).resolve().parents[1] / "sessions" / "encoder_fault.toml"
    argv = ["bench", str(session), "--interface", "virtual", "--channel"]
    assert main([*argv, "v0-nobody", "--max-s", "2.0", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert out["verdict"] == "FAIL"
    assert out["limits_received"] == 0 and out["limits_worst_gap_s"] is None
    assert out["reasons"][0].startswith("no valid GatewayLimits received")
    # no [expect]: the defaults hold the task to an end too
    assert any("no GatewayStop gave a reason" in r for r in out["reasons"])


def _result(limits_s, *, duration=5.0, late=0.0, completed=4.0, given_up=None, stops=()):
    from firmware_model.live import LiveResult
    from firmware_model.remote import TaskReport

    task = TaskReport(groups=1, completed_s=completed, given_up_s=given_up)
    return LiveResult(
        duration,
        100,
        len(limits_s),
        0.3,
        task,
        [t for t, _ in stops],
        late,
        list(limits_s),
        0,
        [r for _, r in stops],
    )


def _scenario(expect=""):
    from gateway.study.scenario import parse_scenario

    text = FAULT_SCENARIO.split("[[fault]]")[0] + (f"[expect]\n{expect}" if expect else "")
    return parse_scenario(text, "s.toml")


CYCLE = [i * 0.01 for i in range(501)]  # every 10 ms from 0 to 5 s


@pytest.mark.parametrize(
    ("limits", "late", "passed", "why"),
    [
        (CYCLE, 0.0, True, None),
        ([], 0.0, False, "no valid GatewayLimits received"),
        ([t for t in CYCLE if not 2.0 < t < 2.2], 0.0, False, "0 ms without a valid one"),
        ([t for t in CYCLE if not 2.0 < t < 2.2], 0.3, True, None),  # the bench was late
        ([t for t in CYCLE if t > 1.5], 0.0, False, "after the task began"),
        (CYCLE[:300], 0.0, False, "not at their cycle"),  # the gateway went quiet at 3 s
    ],
)
def test_verdict_needs_limits_at_their_cycle(limits, late, passed, why):
    ok, reasons = _result(limits, late=late).verdict(_scenario("wb_min_above = 0.0"), None)
    assert ok is passed, reasons
    if why:
        assert why in reasons[0]


@pytest.mark.parametrize(
    ("completed", "given_up", "stops", "passed"),
    [
        (4.0, None, (), True),
        (None, 3.0, (), False),  # given up, nobody said why
        (None, 3.0, ((2.5, "WB_LIMIT"),), True),  # stopped with a reason
        (None, 3.0, ((2.5, "NONE"),), False),
        (None, None, (), False),  # still running at the end
    ],
)
def test_default_expectations_without_expect(completed, given_up, stops, passed):
    result = _result(CYCLE, completed=completed, given_up=given_up, stops=stops)
    ok, reasons = result.verdict(_scenario(), None)
    assert ok is passed, reasons
    # with an [expect] table, only what it asks is held (besides the limits and Wb)
    assert result.verdict(_scenario("max_stops = 5"), None)[0] is True
