"""``crane-gateway monitor`` as a command: piped output over a log, and bad input as one
line on stderr with exit code 2 (no traceback)."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest
from rigs import ShippedLog

from gateway.cli import main
from gateway.network.messages import STOP

SESSION = Path(__file__).resolve().parents[1] / "sessions" / "slew_overload_closed_loop.log"
LOG = ShippedLog(SESSION)
BIN = Path(sys.executable).parent


def test_piped_it_prints_the_events_and_the_final_state_of_a_log(capsys):
    assert main(["monitor", str(SESSION), "--speed", "200"]) == 0
    out = capsys.readouterr().out.splitlines()
    stops = LOG.times_of(STOP)
    first_stop = next(line for line in out if " s stop " in line)
    assert first_stop.startswith(f"{stops[0]:.3f} s stop ")  # when the gateway sent it
    assert any(line.endswith("mode LIMITING -> STOP") for line in out)
    assert out[-1] == "end of log"
    assert out[-2].startswith(f"t {LOG.span_s:.2f} s  mode ")
    assert "stop none" in out[-2]  # the stop was released before the end


def test_until_holds_the_log_at_a_moment(capsys):
    until = round(LOG.times_of(STOP)[0] + 0.1, 2)  # the gateway holds a stop then
    assert main(["monitor", str(SESSION), "--speed", "200", "--until", str(until)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[-2].startswith(f"t {until:.2f} s  mode STOP  stop ")
    assert "stop none" not in out[-2]


def test_a_log_that_breaks_is_played_up_to_the_break(tmp_path, capsys):
    lines = SESSION.read_text().splitlines()
    log = tmp_path / "broken.log"
    log.write_text("\n".join([*lines[:100], "not a frame", *lines[100:200]]) + "\n")
    assert main(["monitor", str(log), "--speed", "200"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "frames 100" in out[-2]
    assert out[-1].startswith("end of log (ValueError")


@pytest.mark.parametrize(
    ("content", "name", "problem"),
    [
        (None, "missing.log", "no such file"),
        ("hello\n", "bad.log", "cannot read as a CAN log"),
        ("", "empty.log", "no readable frames"),
        ("# notes\n", "notes.md", "cannot read as a CAN log"),
    ],
)
def test_a_bad_file_is_one_line_and_exit_2(tmp_path, capsys, content, name, problem):
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    assert main(["monitor", str(path)]) == 2
    err = capsys.readouterr().err
    assert err == f"error: {path}: {err.split(': ', 2)[2]}"
    assert problem in err and err.count("\n") == 1


@pytest.mark.parametrize(
    ("args", "problem"),
    [
        ([], "give a LOG, or a bus with -i/--interface and -c/--channel"),
        ([str(SESSION), "-i", "virtual", "-c", "x"], "not both"),
        (["-c", "x"], "give a LOG"),  # a channel, and no interface anywhere
        ([str(SESSION), "--speed", "0"], "--speed: must be > 0"),
        ([str(SESSION), "--web", "localhost:http"], "--web: expected [HOST:]PORT"),
        ([str(SESSION), "--web", "70000"], "port must be 0..65535"),
        (["-i", "nosuchbus", "-c", "x"], "unknown CAN interface 'nosuchbus'"),
        ([str(SESSION), "--config", "/nonexistent.toml"], "/nonexistent.toml: cannot read"),
    ],
)
def test_bad_arguments_are_one_line_and_exit_2(capsys, args, problem):
    assert main(["monitor", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and problem in err and err.count("\n") == 1, err


def test_a_port_in_use_is_one_line_and_exit_2(capsys):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["monitor", str(SESSION), "--web", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --web: 127.0.0.1:{port}: cannot listen") and err.count("\n") == 1


def test_the_installed_command_shows_no_traceback(tmp_path):
    bad = tmp_path / "bad.log"
    bad.write_text("hello\n")
    done = subprocess.run(
        [str(BIN / "crane-gateway"), "monitor", str(bad)], capture_output=True, text=True
    )
    assert done.returncode == 2
    assert done.stderr.startswith(f"error: {bad}: cannot read as a CAN log")
    assert "Traceback" not in done.stderr and done.stdout == ""
