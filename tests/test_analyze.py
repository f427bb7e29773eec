"""analyze over recorded sessions (written through python-can's own writers) and replay."""

from __future__ import annotations

import json
import math
import threading

import can
import pytest
from rigs import Sensors

from gateway.cli import main
from gateway.crane.joints import Joints

EPOCH = 1_700_000_000.0


def write_session(path, model, seconds=3.0, payload=560.0, silent_from=None, pose=None):
    """A candump/ASC/BLF log of the sensor nodes at a slewing pose, 10 ms cycle."""
    sensors = Sensors(model, payload)
    q0 = pose or Joints.from_human(100.0, 112.0, 147.0, 4.5)
    with can.Logger(str(path)) as log:
        for k in range(round(seconds / 0.01)):
            t = k * 0.01
            q = Joints(q0.slew - math.radians(18.0) * t, q0.inner, q0.outer, q0.telescope)
            skip = (
                frozenset({"InnerBoomEncoder"}) if silent_from and t >= silent_from else frozenset()
            )
            for f in sensors.frames(q, skip):
                log(
                    can.Message(
                        timestamp=EPOCH + t,
                        arbitration_id=f.arbitration_id,
                        data=f.data,
                        is_extended_id=False,
                        channel="can0",
                    )
                )
    return path


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_analyze_json_contract_and_values(tmp_path, model, capsys, suffix):
    log = write_session(tmp_path / f"s{suffix}", model)
    assert main(["analyze", str(log), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"frames", "duration_s", "wb", "stops", "limit_time_s", "faults"} <= set(out)
    assert out["frames"] == 300 * 9
    assert out["duration_s"] == pytest.approx(2.99, abs=0.011)
    for channel in ("model", "measured", "fused"):
        assert set(out["wb"][channel]) == {"min", "t_s"}
    # the truth along the slew: the minimum the model predicts for the same poses
    truth = min(
        model.evaluate(
            Joints(
                math.radians(100.0 - 18.0 * k * 0.01), math.radians(112), math.radians(147.0), 4.5
            ),
            560.0,
        ).wb
        for k in range(300)
    )
    assert out["wb"]["model"]["min"] == pytest.approx(truth, abs=0.01)
    assert out["wb"]["fused"]["min"] <= out["wb"]["model"]["min"] + 1e-12


def test_analyze_reports_faults_and_stops(tmp_path, model, capsys):
    log = write_session(tmp_path / "fault.log", model, silent_from=2.0)
    assert main(["analyze", str(log), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    kinds = {(f["message"], f["kind"]) for f in out["faults"]}
    assert ("InnerBoomEncoder", "TIMEOUT") in kinds
    fault_t = min(f["t_s"] for f in out["faults"] if f["message"] == "InnerBoomEncoder")
    assert 2.0 < fault_t <= 2.1
    assert any(
        s["reason"] == "FAULT" and s["t_s"] == pytest.approx(fault_t, abs=1e-6)
        for s in out["stops"]
    )
    assert out["limit_time_s"] > 0.5


def test_analyze_corrupt_line_is_skipped_counted_and_the_log_goes_on(tmp_path, model, capsys):
    log = write_session(tmp_path / "s.log", model, seconds=1.0)
    lines = log.read_text().splitlines()
    lines.insert(450, "(garbage) this is no frame")
    log.write_text("\n".join(lines) + "\n")
    assert main(["analyze", str(log), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frames"] == 900 and out["broke"] is None
    assert out["skipped_lines"] == {"count": 1, "first": "line 451: not a candump -L frame"}


def test_analyze_a_non_utf8_byte_skips_that_line_only(tmp_path, model, capsys):
    log = write_session(tmp_path / "s.log", model, seconds=1.0)
    data = log.read_bytes().splitlines(keepends=True)
    data[100] = data[100][:20] + b"\xff\xfe" + data[100][22:]
    log.write_bytes(b"".join(data))
    assert main(["analyze", str(log)]) == 0
    out = capsys.readouterr().out
    assert "899 frames" in out
    assert "warning: 1 unreadable lines skipped (the first line 101: not ASCII)" in out


def test_analyze_truncated_log(tmp_path, model, capsys):
    log = write_session(tmp_path / "s.log", model, seconds=1.0)
    text = log.read_text()
    log.write_text(text[: len(text) // 2 + 7])  # cut inside a line
    assert main(["analyze", str(log), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert 400 <= out["frames"] <= 460


def test_analyze_unreadable_log_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.log"
    bad.write_text("not a log\n")
    assert main(["analyze", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {bad}: no readable frames") and err.count("\n") == 1
    assert main(["analyze", str(tmp_path / "missing.log")]) == 2


def test_analyze_plots(tmp_path, model, capsys):
    log = write_session(tmp_path / "s.log", model, seconds=1.0, silent_from=0.5)
    assert main(["analyze", str(log), "--plot", str(tmp_path / "figs")]) == 0
    names = sorted(p.name for p in (tmp_path / "figs").glob("*.png"))
    assert names == ["s_cog_path.png", "s_reactions.png", "s_wb_channels.png"]


def test_replay_onto_a_virtual_bus(tmp_path, model, capsys):
    log = write_session(tmp_path / "s.log", model, seconds=0.5)
    received = []
    with can.Bus(interface="virtual", channel="replay-test") as bus:

        def listen():
            while len(received) < 450:
                msg = bus.recv(timeout=2.0)
                if msg is None:
                    return
                received.append(msg)

        thread = threading.Thread(target=listen)
        thread.start()
        assert (
            main(
                [
                    "replay",
                    str(log),
                    "--interface",
                    "virtual",
                    "--channel",
                    "replay-test",
                    "--speed",
                    "5",
                ]
            )
            == 0
        )
        thread.join(timeout=5)
    assert len(received) == 450
    span = received[-1].timestamp - received[0].timestamp
    assert 0.49 / 5 * 0.8 <= span <= 0.49 / 5 + 0.2  # faithful timing at 5x
    assert "450 frames" in capsys.readouterr().out


def test_replay_unknown_interface_exits_2(tmp_path, model, capsys):
    log = write_session(tmp_path / "s.log", model, seconds=0.1)
    assert main(["replay", str(log), "--interface", "nonsense", "--channel", "x"]) == 2
    assert capsys.readouterr().err.startswith("error: --interface: unknown CAN interface")
