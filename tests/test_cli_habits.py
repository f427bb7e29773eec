"""What CAN tool users expect of every command: python-can's bus options and
configuration, the common options after the command too, and a quiet end in a pipe."""

from __future__ import annotations

import subprocess
import sys

import pytest

from gateway.cli import build_parser
from gateway.errors import BusError
from gateway.shell.bus import bus_config, open_bus, resolve


@pytest.fixture
def no_can_config(monkeypatch, tmp_path):
    """No ~/.canrc either (conftest clears the CAN_* environment): only what a test sets."""
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.chdir(tmp_path)


def test_python_can_configuration_fills_what_the_command_line_does_not_give(
    no_can_config, monkeypatch
):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "habits")
    config = resolve({})
    assert config["interface"] == "virtual" and config["channel"] == "habits"
    bus = open_bus()
    try:
        assert bus.channel_info.endswith("habits") or "habits" in str(bus.channel_info)
    finally:
        bus.shutdown()


def test_the_command_line_wins_over_the_environment(no_can_config, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    args = build_parser().parse_args(["run", "-i", "virtual", "-c", "mine", "-b", "250000"])
    config = bus_config(args)
    assert (config["interface"], config["channel"], config["bitrate"]) == (
        "virtual",
        "mine",
        250000,
    )


def test_canrc_is_read(no_can_config, tmp_path):
    (tmp_path / ".canrc").write_text("[default]\ninterface = virtual\nchannel = rc\n")
    assert resolve({})["channel"] == "rc"


@pytest.mark.parametrize(
    ("given", "words"),
    [
        ({}, "no CAN interface"),
        ({"interface": "nosuchbus"}, "unknown CAN interface 'nosuchbus'"),
        ({"interface": "udp_multicast"}, "udp_multicast is not supported"),
    ],
)
def test_a_bus_that_cannot_be_chosen_is_one_line(no_can_config, given, words):
    with pytest.raises(BusError, match=words) as raised:
        resolve(given)
    assert "\n" not in str(raised.value)


def test_bus_kwargs_reach_the_bus(no_can_config):
    args = build_parser().parse_args(
        ["run", "-i", "virtual", "-c", "k", "--bus-kwargs", "preserve_timestamps=True"]
    )
    assert bus_config(args)["preserve_timestamps"] is True


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_and_log_level_before_or_after_the_command(where):
    options = ["--debug", "--log-level", "debug"]
    argv = [*options, "paper"] if where == "before" else ["paper", *options]
    args = build_parser().parse_args(argv)
    assert args.debug is True and args.log_level == "debug"


def test_the_level_given_before_the_command_is_kept():
    args = build_parser().parse_args(["--log-level", "error", "paper"])
    assert args.log_level == "error" and args.debug is False


def _crane_gateway(*argv: str) -> list[str]:
    return [
        sys.executable,
        "-c",
        "import sys; from gateway.cli import main; sys.exit(main(sys.argv[1:]))",
        *argv,
    ]


def test_version():
    done = subprocess.run(_crane_gateway("--version"), capture_output=True, text=True)
    assert done.returncode == 0 and done.stdout.startswith("crane-gateway ")


def test_a_pipe_closed_early_ends_quietly():
    """``crane-gateway paper | head -1``: exit 0 and nothing on stderr, as cat does."""
    gateway = subprocess.Popen(
        _crane_gateway("paper"), stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    assert gateway.stdout is not None
    gateway.stdout.close()  # the reader is gone before the first line: every write fails
    _, err = gateway.communicate(timeout=300)
    assert gateway.returncode == 0, err
    assert b"Traceback" not in err and b"BrokenPipe" not in err
