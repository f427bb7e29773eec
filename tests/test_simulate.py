"""``crane-gateway simulate``: a recorded session from a scenario, by the bench models."""

from __future__ import annotations

import json

import can
import pytest

from gateway.cli import main
from gateway.network.codec import Codec

SCENARIO = """
name = "short slew"
payload_kg = 560.0
[initial]
slew = 135.0
inner = 112.0
outer = 139.8
telescope = 2.4
[[move]]
joint = "slew"
delta = -20.0
[[move]]
joint = "telescope"
delta = 0.3
parallel = true
"""


def cli(argv: list[str]) -> int:
    """``crane-gateway ARGV`` (simulate joins the CLI through its entry point)."""
    return main(argv)


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text(SCENARIO, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("ext", "loop"),
    [("log", ["--closed-loop"]), ("asc", []), ("blf", []), ("trc", []), ("csv", [])],
)
def test_simulate_writes_a_log_python_can_reads_back(scenario, tmp_path, capsys, ext, loop):
    out = tmp_path / f"session.{ext}"
    assert cli(["simulate", str(scenario), "--out", str(out), *loop]) == 0
    text = capsys.readouterr().out
    assert "frames" in text and "x real time" in text and "true Wb min" in text
    frames = list(can.LogReader(str(out)))
    assert len(frames) > 1000
    codec = Codec()
    names = {codec.message_name(m.arbitration_id) for m in frames}
    assert {"ValveStatus", "OperatorRequest", "SlewEncoder", "OutriggerLoad4"} <= names
    assert ("GatewayLimits" in names) == bool(loop)
    assert all(codec.check_e2e(codec.message_name(m.arbitration_id), m.data) for m in frames)
    if ext == "log":  # exactly candump -L
        first = out.read_text(encoding="ascii").splitlines()[0]
        assert first.startswith("(1704067200.") and " vcan0 " in first
        assert first.split()[-1].count("#") == 1


def test_open_loop_has_no_gateway_frames_and_json_summary(scenario, tmp_path, capsys):
    out = tmp_path / "open.log"
    assert cli(["simulate", str(scenario), "--out", str(out), "--json", "--seed", "4"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["closed_loop"] is False and summary["seed"] == 4
    assert summary["task"]["completed_s"] is not None and summary["stops"] == []
    assert summary["wb_true"]["min"] > 0 and summary["frames"] > 1000
    ids = {m.arbitration_id for m in can.LogReader(str(out))}
    assert not ids & {0x050, 0x051, 0x300}  # no gateway fitted


def test_channel_name_goes_into_the_log(scenario, tmp_path, capsys):
    out = tmp_path / "can0.log"
    assert cli(["simulate", str(scenario), "--out", str(out), "--channel", "can0"]) == 0
    assert " can0 " in out.read_text(encoding="ascii").splitlines()[0]


@pytest.mark.parametrize(
    ("text", "field"),
    [
        (SCENARIO + "\n[truth]\nmass = 1.0\n", "truth.mass"),
        (
            SCENARIO + '\n[[fault]]\nat_s = 1.0\nmessage = "Nope"\nkind = "stuck"\n',
            "fault[0].message",
        ),
        (SCENARIO.replace('joint = "slew"', 'joint = "boom"'), "move[0].joint"),
        ("payload_kg = [", ""),
    ],
)
def test_bad_scenario_is_one_line_and_exit_2(text, field, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    assert cli(["simulate", str(path), "--out", str(tmp_path / "x.log")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}") and field in err and err.count("\n") == 1
    assert not (tmp_path / "x.log").exists()


def test_bad_out_suffix_is_exit_2(scenario, tmp_path, capsys):
    assert cli(["simulate", str(scenario), "--out", str(tmp_path / "x.mf4")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --out") and err.count("\n") == 1


def test_missing_scenario_file_is_exit_2(tmp_path, capsys):
    assert cli(["simulate", str(tmp_path / "none.toml"), "--out", str(tmp_path / "x.log")]) == 2
    assert "cannot read" in capsys.readouterr().err
