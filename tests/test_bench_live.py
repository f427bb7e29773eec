"""``crane-gateway bench``: the nodes in real time on a live (virtual) bus against the
gateway service in another thread; the verdict from the scenario's [expect] table."""

from __future__ import annotations

import json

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
            "--json",
        ]
    )
    out = json.loads(capsys.readouterr().out)
    assert (rc, out["verdict"]) == (code, verdict), out
    assert out["stops_s"] and out["stops_s"][0] > 2.0  # after the fault, not before
    assert out["frames_received"] > 0  # the gateway's limits, status and stop frames
    if code:
        assert "GatewayStop after the fault" in out["reasons"][0]


def test_bench_unknown_expect_key_fails(gateway, tmp_path, capsys):
    scenario = tmp_path / "s.toml"
    scenario.write_text(FAULT_SCENARIO.format(stop_ms=150).replace("wb_min_above", "colour"))
    assert (
        main(
            [
                "bench",
                str(scenario),
                "--interface",
                "virtual",
                "--channel",
                "bench-live",
                "--max-s",
                "2.5",
                "--json",
            ]
        )
        == 1
    )
    assert "unknown [expect] key 'colour'" in json.loads(capsys.readouterr().out)["reasons"]
