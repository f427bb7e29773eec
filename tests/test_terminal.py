"""Every command in a terminal: stdin, stdout and stderr a pseudo-terminal (the pty module),
where progress bars and colours switch on, as a user at a laptop runs them."""

from __future__ import annotations

import os
import pty
import re
import select
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SESSIONS = REPO / "sessions"
SCENARIOS = REPO / "gateway" / "data" / "scenarios"
#: Not a timing bound: a command that hangs fails here instead of holding the suite.
HANG_S = 300
#: A terminal's control sequences (the progress bar clears its line).
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


def in_terminal(argv: list[str], cwd: Path) -> tuple[int, str]:
    """Run ``crane-gateway ARGV`` on a new pseudo-terminal; its exit code and screen."""
    master, slave = pty.openpty()
    process = subprocess.Popen(
        [sys.executable, "-m", "gateway.cli", *argv],
        stdin=slave, stdout=slave, stderr=slave, cwd=cwd, close_fds=True,
        env={**os.environ, "COLUMNS": "100", "LINES": "30", "TERM": "xterm-256color"},
    )  # fmt: skip
    os.close(slave)
    screen = bytearray()
    try:
        while True:
            ready, _, _ = select.select([master], [], [], HANG_S)
            if not ready:
                process.kill()
                pytest.fail(f"{argv} hung; screen so far: {bytes(screen[-500:])!r}")
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the terminal's last writer is gone
                break
            if not chunk:
                break
            screen += chunk
    finally:
        os.close(master)
    return process.wait(timeout=HANG_S), screen.decode("utf-8", errors="replace")


#: replay onto a virtual bus of its own, fast
REPLAY = ["-i", "virtual", "-c", "terminal", "--speed", "50"]
COMMANDS = {
    "paper": (["paper"], "III"),
    "evaluate": (["evaluate", "--joints", "135,112,139.8,2.4"], "Wb"),
    "analyze": (["analyze", str(SESSIONS / "slew_overload_closed_loop.log")], "Wb"),
    "analyze-blf": (["analyze", str(SESSIONS / "variant_iii_open_loop.blf")], "Wb"),
    "analyze-plot": (
        ["analyze", str(SESSIONS / "encoder_fault_closed_loop.log"), "--plot", "figs"],
        "Wb",
    ),
    "simulate": (["simulate", str(SESSIONS / "encoder_fault.toml"), "--out", "s.log"], "s.log"),
    "optimize": (["optimize", str(SCENARIOS / "variant_iii.toml")], "Wb-optimal"),
    "replay": (["replay", str(SESSIONS / "encoder_fault_closed_loop.log"), *REPLAY], "frames"),
    "fleet": (["fleet", str(SESSIONS), "--out", "fleet", "--workers", "1"], "session"),
}


@pytest.mark.parametrize("name", COMMANDS)
def test_each_command_in_a_terminal(name: str, tmp_path: Path) -> None:
    argv, shows = COMMANDS[name]
    code, screen = in_terminal(argv, tmp_path)
    assert "Traceback" not in screen, screen
    assert code == 0, screen[-2000:]
    assert shows in screen


@pytest.mark.parametrize("name", sorted({argv[0] for argv, _ in COMMANDS.values()}))
def test_each_help_in_a_terminal(name: str, tmp_path: Path) -> None:
    code, screen = in_terminal([name, "--help"], tmp_path)
    assert code == 0 and "usage: crane-gateway" in screen and "Traceback" not in screen


def test_a_bad_file_in_a_terminal_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.log"
    bad.write_bytes(b"\xff\xfe not a log\n")
    code, screen = in_terminal(["analyze", str(bad)], tmp_path)
    lines = [ANSI.sub("", line) for line in screen.splitlines()]
    lines = [line for line in lines if line.strip()]
    assert code == 2 and "Traceback" not in screen
    assert lines[-1].startswith(f"error: {bad}: ")
