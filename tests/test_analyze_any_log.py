"""analyze on any log (issue 14 sec. 3, issue 13): damaged BLF, directories, timestamp
jumps, bytes that are not UTF-8, remote frames (the same decisions as the service),
every rejected frame reported, bounded memory, stdin."""

from __future__ import annotations

import io
import json
import math
import sys
import uuid

import can
import pytest
from test_analyze import EPOCH, write_session

from gateway.cli import main
from gateway.core.decide import GatewayCore
from gateway.core.schedule import Schedule
from gateway.network.codec import Codec
from gateway.network.messages import LIMITS
from gateway.shell.analysis import SERIES_BUCKETS, Series, analyze_log, analyze_messages
from gateway.shell.logread import JUMP_S, SNIFF_BYTES
from gateway.shell.service import GatewayService

GW = Codec()
ENCODER_ID = GW.frame_id("InnerBoomEncoder")
LOAD_ID = GW.frame_id("OutriggerLoad3")


def _strict(text: str) -> dict:
    def refuse(name):
        raise AssertionError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def _json(capsys, *argv) -> dict:
    assert main(["analyze", *map(str, argv), "--json"]) == 0
    return _strict(capsys.readouterr().out)


def _error(capsys, *argv) -> str:
    assert main(["analyze", *map(str, argv)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    return err


def _messages(path) -> list[can.Message]:
    return list(can.LogReader(str(path)))


def _write(path, messages) -> None:
    with can.Logger(str(path)) as log:
        for m in messages:
            log(m)


# --- 1. BLF that cannot be read, or is cut short; a directory -----------------------------


def test_a_truncated_blf_is_analysed_up_to_the_cut_with_the_logs_warning(tmp_path, model, capsys):
    log = write_session(tmp_path / "s.blf", model, seconds=2.0)
    data = log.read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(data[: len(data) * 2 // 3])
    out = _json(capsys, cut)
    assert 0 < out["frames"] < 1800
    assert out["broke"].startswith(f"after frame {out['frames']}: truncated")
    assert main(["analyze", str(cut)]) == 0
    assert "warning: the log broke after frame" in capsys.readouterr().out


@pytest.mark.parametrize(
    "content",
    [
        b"LOGG",  # the header cut short: struct.error in python-can
        b"NOPE" + bytes(200),  # not a BLF: BLFParseError
        b"",  # empty
    ],
)
def test_an_unreadable_blf_is_one_line_and_exit_2(tmp_path, capsys, content):
    bad = tmp_path / "bad.blf"
    bad.write_bytes(content)
    err = _error(capsys, bad)
    assert str(bad) in err and ": error:" not in err


def test_a_blf_whose_objects_are_garbage_after_the_header(tmp_path, model, capsys):
    log = write_session(tmp_path / "s.blf", model, seconds=0.5)
    data = bytearray(log.read_bytes())
    header = int.from_bytes(data[4:8], "little")
    data[header : header + 4] = b"XXXX"  # the first object's signature
    log.write_bytes(bytes(data))
    err = _error(capsys, log)
    assert "no readable frames" in err and "BLFParseError" in err


def test_a_directory_is_said_to_be_one(tmp_path, capsys):
    assert "is a directory" in _error(capsys, tmp_path)
    assert "no such file" in _error(capsys, tmp_path / "missing.log")


# --- 2. timestamp jumps --------------------------------------------------------------------


def _jumped(tmp_path, model, suffix, jump) -> tuple:
    log = write_session(tmp_path / f"s{suffix}", model, seconds=1.0)
    msgs = _messages(log)
    jump(msgs)
    out = tmp_path / f"jumped{suffix}"
    if suffix == ".log":  # the candump writer cannot write inf: the line by hand
        lines = [
            f"({m.timestamp:f}) can0 {m.arbitration_id:03X}#{bytes(m.data).hex().upper()}"
            for m in msgs
        ]
        out.write_text("\n".join(lines) + "\n")
    else:
        _write(out, msgs)
    return out, msgs


def _shift_from(k, by):
    def jump(msgs):
        for m in msgs[k:]:
            m.timestamp += by

    return jump


def _one(k, value):
    def jump(msgs):
        msgs[k].timestamp = (
            value
            if not isinstance(value, float) or math.isinf(value)
            else (msgs[k].timestamp + value)
        )

    return jump


@pytest.mark.parametrize(
    ("name", "jump", "kind"),
    [
        ("8e9 s forward from frame 450", _shift_from(450, 8e9), "forward"),
        ("one frame at inf", _one(450, math.inf), "outlier"),
        ("one flipped digit: +8e7 s", _one(450, 8e7), "outlier"),
        ("8e7 s back from frame 450", _shift_from(450, -8e7), "backward"),
    ],
)
def test_a_timestamp_jump_is_reported_and_not_stepped_through(tmp_path, model, name, jump, kind):
    log, _ = _jumped(tmp_path, model, ".log", jump)
    decisions = []
    result = analyze_log(log, model, on_decision=decisions.append)
    assert result.frames == 900
    assert result.damage.jump_count == 1
    (entry,) = result.damage.jumps
    assert entry["kind"] == kind and entry["frame"] == 451
    # never more decisions than a second of frames and one silence of JUMP_S give
    assert len(decisions) <= 100 + JUMP_S / 0.01 + 2
    times = [d.t_s for d in decisions]
    assert all(math.isfinite(t) for t in times) and times == sorted(times)
    json.dumps(result.as_json(), allow_nan=False)  # the report is strict JSON
    assert 0.0 <= entry["t_s"] <= 1.0  # from the first frame


def test_a_jump_is_in_the_json_and_the_text(tmp_path, model, capsys):
    log, _ = _jumped(tmp_path, model, ".log", _shift_from(450, 8e9))
    out = _json(capsys, log)
    assert out["jumps"]["count"] == 1
    assert out["jumps"]["listed"][0]["jump_s"] == pytest.approx(8e9, rel=1e-6)
    assert main(["analyze", str(log)]) == 0
    assert "warning: 1 timestamp jumps" in capsys.readouterr().out


def test_a_jump_in_a_blf(tmp_path, model):
    log, _ = _jumped(tmp_path, model, ".blf", _shift_from(450, 8e7))
    decisions = []
    result = analyze_log(log, model, on_decision=decisions.append)
    assert result.damage.jump_count == 1 and len(decisions) <= 100 + JUMP_S / 0.01 + 2


# --- 4. remote frames: one rule for the service and analyze -------------------------------


def _with_remote_and_error_frames(tmp_path, model):
    log = write_session(tmp_path / "s.log", model, seconds=2.0)
    msgs = _messages(log)
    out = []
    for i, m in enumerate(msgs):
        out.append(m)
        if i % 9 == 0 and 0.5 <= m.timestamp - EPOCH < 1.5:  # a request for an encoder
            out.append(
                can.Message(
                    timestamp=m.timestamp,
                    arbitration_id=ENCODER_ID,
                    is_remote_frame=True,
                    dlc=4,
                    is_extended_id=False,
                )
            )
        if i == 300:
            out.append(can.Message(timestamp=m.timestamp, is_error_frame=True))
    return out


def _service_decisions(messages, model) -> list:
    """The service's frame handling (``_on_message``) on the analyze schedule's times."""
    core = GatewayCore(model, GW.tables, valves_follow=False)
    bus = can.Bus(interface="virtual", channel=f"test-any-log-{uuid.uuid4().hex}")
    try:
        service = GatewayService(bus, core, GW)
        schedule = Schedule(GW.tables.tx_check(LIMITS).period_s, core.settings.decision_margin_s, 0)
        decisions, next_s = [], None
        for m in messages:
            t = m.timestamp
            if next_s is None:
                schedule.anchor_s = t + schedule.margin_s
                next_s = t
            while next_s < t:
                decisions.append(core.decide(next_s))
                next_s = schedule.next_decision_after(next_s)
            service._on_message(m, t, 0.0)  # the bus stamps on our clock
        decisions.append(core.decide(next_s))
        return decisions, service.stats
    finally:
        bus.shutdown()


def test_the_service_and_analyze_take_the_same_decisions_from_one_log(tmp_path, model):
    from decisions import line  # tools/decisions.py: a decision as exact text

    msgs = _with_remote_and_error_frames(tmp_path, model)
    offline = []
    result = analyze_messages(msgs, model, on_decision=offline.append)
    live, stats = _service_decisions(msgs, model)
    assert stats.ignored == result.ignored_frames == 101
    assert [line(d) for d in live] == [line(d) for d in offline]
    assert result.faults == [] and result.stops == []  # no BAD_LENGTH, no FAULT stop


def test_remote_frames_are_no_bad_length(tmp_path, model, capsys):
    log = tmp_path / "remote.log"
    _write(log, _with_remote_and_error_frames(tmp_path, model))
    out = _json(capsys, log)
    assert out["ignored_frames"] == 101
    assert not any(f["kind"] == "BAD_LENGTH" for f in out["faults"])
    assert not any(s["reason"] == "FAULT" for s in out["stops"])
    assert out["rejected"] == []


# --- 5. every rejected frame reported --------------------------------------------------------


def test_five_bit_flipped_load_cell_frames_are_reported(tmp_path, model, capsys):
    log = write_session(tmp_path / "s.log", model, seconds=2.0)
    msgs = _messages(log)
    flipped = [i for i, m in enumerate(msgs) if m.arbitration_id == LOAD_ID][50:150:20]
    for i in flipped:
        msgs[i].data[2] ^= 0x10
    _write(log, msgs)
    out = _json(capsys, log)
    assert out["faults"] == []  # scored, never latched: what the report showed before
    first = msgs[flipped[0]].timestamp - msgs[0].timestamp
    last = msgs[flipped[-1]].timestamp - msgs[0].timestamp
    (entry,) = out["rejected"]
    assert entry["message"] == "OutriggerLoad3" and entry["kind"] == "bad_crc"
    assert entry["count"] == 5
    assert entry["first_s"] == pytest.approx(first, abs=1e-6)
    assert entry["last_s"] == pytest.approx(last, abs=1e-6)
    assert out["start"] == pytest.approx(EPOCH)
    assert main(["analyze", str(log)]) == 0
    text = capsys.readouterr().out
    assert f"  OutriggerLoad3: 5 bad_crc ({first:.2f} - {last:.2f} s)" in text


def test_replayed_frames_are_reported_as_repeated_counters(tmp_path, model, capsys):
    log = write_session(tmp_path / "s.log", model, seconds=1.0)
    msgs = _messages(log)
    i = next(i for i, m in enumerate(msgs) if m.arbitration_id == ENCODER_ID and i > 400)
    again = can.Message(
        timestamp=msgs[i].timestamp + 0.001,
        arbitration_id=ENCODER_ID,
        data=bytes(msgs[i].data),
        is_extended_id=False,
    )
    _write(log, [*msgs[: i + 1], again, *msgs[i + 1 :]])
    out = _json(capsys, log)
    assert [(r["message"], r["kind"], r["count"]) for r in out["rejected"]] == [
        ("InnerBoomEncoder", "repeated_counter", 1)
    ]


def test_a_log_of_another_network_says_nothing_matches_the_dbc(tmp_path, capsys):
    log = tmp_path / "other.log"
    _write(
        log,
        [
            can.Message(
                timestamp=EPOCH + k * 0.01,
                arbitration_id=0x7E0 + k % 2,
                data=b"\1\2",
                is_extended_id=False,
            )
            for k in range(2000)
        ],
    )
    assert main(["analyze", str(log)]) == 0
    text = capsys.readouterr().out
    assert "0 of 2,000 frames match crane.dbc; unknown IDs: 0x7E0, 0x7E1" in text
    out = _json(capsys, log)
    assert out["matched_frames"] == 0 and out["unknown_ids"] == {"0x7E0": 1000, "0x7E1": 1000}
    assert {(r["message"], r["kind"], r["count"]) for r in out["rejected"]} == {
        ("0x7E0", "unknown_id", 1000),
        ("0x7E1", "unknown_id", 1000),
    }


# --- 6. bounded memory ----------------------------------------------------------------------


def test_the_series_are_decimated_into_buckets_keeping_every_extreme():
    series = Series(buckets=64)
    n = 100_000
    values = [math.sin(k / 997.0) + (5.0 if k == 77_777 else 0.0) for k in range(n)]
    for k, v in enumerate(values):
        nan_or = math.nan if 10_000 <= k < 20_000 else -v  # a channel without an estimate
        series.add(k * 0.01, k % 5, (v, -v), (v, nan_or, v, 100.0, v, v, v, v))
    assert len(series.buckets) <= 64
    rows = series.rows()
    assert len(rows["t_s"]) <= 128 and rows["t_s"] == sorted(rows["t_s"])
    assert max(rows["wb_model"]) == max(values) == values[77_777]
    assert min(rows["wb_model"]) == min(values)
    assert min(v for v in rows["wb_measured"] if v == v) == -max(values)
    assert max(rows["mode"]) == 4
    assert rows["t_s"][0] == 0.0 and rows["t_s"][-1] == (n - 1) * 0.01


def test_the_series_are_exact_while_they_fit():
    series = Series()
    for k in range(SERIES_BUCKETS):
        series.add(k * 0.01, 0, (0.0, 0.0), (k * 1.0,) * 8)
    assert series.rows()["wb_fused"] == [k * 1.0 for k in range(SERIES_BUCKETS)]


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf", ".trc"])
def test_a_2gb_sparse_file_is_refused_without_being_read(tmp_path, capsys, suffix):
    big = tmp_path / f"sparse{suffix}"
    with big.open("wb") as f:
        f.truncate(2 << 30)
    err = _error(capsys, big)
    assert str(big) in err


def test_a_log_of_garbage_is_refused_after_the_first_mebibyte(tmp_path, capsys):
    big = tmp_path / "garbage.log"
    line = b"garbage line that is no frame\n"
    big.write_bytes(line * (2 * SNIFF_BYTES // len(line)))
    assert "no candump -L frame in its first" in _error(capsys, big)


# --- 7. stdin --------------------------------------------------------------------------------


def test_analyze_dash_reads_candump_from_stdin(tmp_path, model, capsys, monkeypatch):
    log = write_session(tmp_path / "s.log", model, seconds=1.0)
    expected = _json(capsys, log)
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(log.read_bytes())))
    out = _json(capsys, "-")
    assert out["frames"] == expected["frames"] == 900
    assert out["wb"] == expected["wb"]


def test_a_first_frame_without_a_time_takes_the_next_ones(tmp_path, model, capsys):
    log, msgs = _jumped(tmp_path, model, ".log", _one(0, math.inf))
    out = _json(capsys, log)  # strict JSON: no Infinity anywhere
    assert out["start"] == pytest.approx(msgs[1].timestamp)
    assert out["duration_s"] == pytest.approx(msgs[-1].timestamp - msgs[1].timestamp)
    assert out["jumps"]["listed"] == [{"frame": 1, "t_s": 0.0, "kind": "outlier", "jump_s": "inf"}]


def test_unknown_ids_are_listed_up_to_a_bound(tmp_path, capsys):
    log = tmp_path / "many.log"
    _write(
        log,
        [
            can.Message(timestamp=EPOCH + k * 0.001, arbitration_id=0x1000 + k, data=b"\1")
            for k in range(500)
        ],
    )
    out = _json(capsys, log)
    assert len(out["unknown_ids"]) == 65 and out["unknown_ids"]["other"] == 500 - 64
    assert len(out["rejected"]) == 65
