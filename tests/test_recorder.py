"""The data recorder: windows around events, candump -L round trip through python-can,
the events sidecar, append-only files, rotation without loss."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import can
import pytest

from gateway.errors import ConfigError
from gateway.shell.recorder import Recorder, candump_line

WALL0 = 1_700_000_000.0


def feed(rec: Recorder, t0: float, t1: float, period: float = 0.01, ident: int = 0x110) -> list:
    """Frames every ``period`` from t0 to t1 (monotonic s); wall = WALL0 + t."""
    sent = []
    n = round((t1 - t0) / period)
    for i in range(n):
        t = round(t0 + i * period, 6)
        data = bytes([i & 0xFF, (i >> 8) & 0xFF, 0x8C, 0x3C])
        rec.frame(t, WALL0 + t, ident, data)
        sent.append((t, ident, data))
    return sent


def read_log(paths: list[Path]) -> list[can.Message]:
    out: list[can.Message] = []
    for path in paths:
        if path.suffix == ".log":
            with can.LogReader(path) as reader:  # what `analyze` and `replay` use
                out.extend(reader)
    return out


def read_events(paths: list[Path]) -> list[dict]:
    return [
        json.loads(line)
        for path in paths
        if path.name.endswith(".events.jsonl")
        for line in path.read_text().splitlines()
    ]


def test_candump_lines_round_trip_through_python_can(tmp_path):
    rec = Recorder(tmp_path, channel="can0")
    sent = feed(rec, 0.0, 1.0)
    rec.frame(1.0, WALL0 + 1.0, 0x1ABCDE0, b"\x01\x02", ext=True)
    rec.frame(1.0, WALL0 + 1.0, 0x7FF, b"")
    rec.event(1.0, WALL0 + 1.0, "fault", "SlewEncoder TIMEOUT", mode="FAULT", wb=float("nan"))
    rec.close()
    got = read_log(rec.paths)
    assert len(got) == len(sent) + 2
    for msg, (t, ident, data) in zip(got, sent, strict=False):
        assert msg.arbitration_id == ident and bytes(msg.data) == data
        assert not msg.is_extended_id and msg.channel == "can0"
        assert msg.timestamp == pytest.approx(WALL0 + t, abs=1e-6)
    assert got[-2].is_extended_id and got[-2].arbitration_id == 0x1ABCDE0
    assert got[-1].dlc == 0
    (event,) = read_events(rec.paths)
    assert event["kind"] == "fault" and event["detail"] == "SlewEncoder TIMEOUT"
    assert event["time"] == WALL0 + 1.0 and event["t_s"] == 1.0
    assert event["mode"] == "FAULT" and event["wb"] is None  # NaN is not JSON


def test_only_the_windows_around_events_are_written_each_frame_once(tmp_path):
    rec = Recorder(tmp_path, pre_s=0.5, post_s=0.2)
    feed(rec, 0.0, 3.0)  # as in the loop: an event comes after the frames before it
    rec.event(3.0, WALL0 + 3.0, "mode", "NORMAL->LIMITING")
    feed(rec, 3.0, 3.1)
    rec.event(3.1, WALL0 + 3.1, "mode", "LIMITING->NORMAL")  # overlaps the first window
    feed(rec, 3.1, 8.0)
    rec.event(8.0, WALL0 + 8.0, "stop", "WB_LIMIT")
    feed(rec, 8.0, 10.0)
    rec.close()
    times = [round(m.timestamp - WALL0, 3) for m in read_log(rec.paths)]
    assert times == sorted(set(times))  # in order, no frame twice
    first = [t for t in times if t < 5]
    assert first[0] == 2.5 and first[-1] == 3.3  # 0.5 s before the first, 0.2 s after the last
    assert len(first) == round((3.3 - 2.5) / 0.01) + 1
    second = [t for t in times if t > 5]
    assert second[0] == 7.5 and second[-1] == 8.2
    assert [e["kind"] for e in read_events(rec.paths)] == ["mode", "mode", "stop"]


def test_the_writer_thread_flushes_and_fsyncs_events(tmp_path, monkeypatch):
    synced: list[int] = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd)))
    rec = Recorder(tmp_path, pre_s=1.0, post_s=0.0, flush_interval_s=0.01).start()
    feed(rec, 0.0, 1.0)
    rec.event(1.0, WALL0 + 1.0, "stop", "LOOKAHEAD")
    for _ in range(200):  # the writer wakes on the event
        if rec.events_written:
            break
        time.sleep(0.01)
    assert rec.events_written == 1 and synced  # written and synced before close
    assert len(read_log(rec.paths)) == 100  # flushed: readable while still open
    rec.close()


def test_files_are_appended_never_truncated(tmp_path):
    first = Recorder(tmp_path, pre_s=1.0, post_s=0.0)
    feed(first, 0.0, 1.0)
    first.event(1.0, WALL0 + 1.0, "fault", "x")
    first.close()
    second = Recorder(tmp_path, pre_s=1.0, post_s=0.0)  # same second, same process: same name
    feed(second, 5.0, 5.5)
    second.event(5.5, WALL0 + 5.5, "fault", "y")
    second.close()
    paths = sorted(set(first.paths) | set(second.paths))
    assert len(read_log(paths)) == 150
    assert [e["detail"] for e in read_events(paths)] == ["x", "y"]


def test_rotation_by_size_keeps_every_frame(tmp_path):
    line = len(candump_line(WALL0, "can0", 0x110, b"\0" * 4, False))
    rec = Recorder(tmp_path, pre_s=10.0, post_s=0.0, max_bytes=100 * line)
    sent = feed(rec, 0.0, 3.5)
    rec.event(3.5, WALL0 + 3.5, "stop", "WB_LIMIT")
    rec.close()
    logs = [p for p in rec.paths if p.suffix == ".log"]
    assert len(logs) == 4  # 350 frames, at most 100 per segment
    assert all(p.stat().st_size <= 100 * line for p in logs)
    assert [bytes(m.data) for m in read_log(rec.paths)] == [d for _, _, d in sent]
    assert len(read_events(rec.paths)) == 1


def test_channel_names_cannot_break_the_line(tmp_path):
    rec = Recorder(tmp_path, channel="test bus#1", pre_s=1.0)
    rec.frame(0.0, WALL0, 0x110, b"\x01")
    rec.event(0.0, WALL0, "stop", "FAULT")
    rec.close()
    (msg,) = read_log(rec.paths)
    assert msg.channel == "test_bus_1"


def test_an_unusable_directory_is_a_config_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ConfigError, match="cannot create"):
        Recorder(blocker / "sub")


def test_a_failing_disk_never_raises_into_the_loop(tmp_path, monkeypatch):
    rec = Recorder(tmp_path, pre_s=1.0)
    feed(rec, 0.0, 0.5)
    rec.event(0.5, WALL0 + 0.5, "stop", "FAULT")

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("builtins.open", broken)
    rec.close()  # logged, counted, not raised
    assert rec.write_errors >= 1 and rec.frames_written == 0
