"""``crane-gateway replay`` as ``can.player``: every frame, in order, where it is mapped."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from gateway.cli import main

LOG = Path(__file__).resolve().parents[1] / "sessions" / "encoder_fault_closed_loop.log"


def _recorded() -> list[tuple[int, bytes]]:
    with can.LogReader(LOG) as reader:
        return [(m.arbitration_id, bytes(m.data)) for m in reader]


def _received(bus: can.BusABC) -> list[tuple[int, bytes]]:
    out = []
    while (msg := bus.recv(0)) is not None:
        out.append((msg.arbitration_id, bytes(msg.data)))
    return out


@pytest.fixture
def listener(request):
    bus = can.Bus(interface="virtual", channel=request.node.name, receive_own_messages=False)
    yield bus
    bus.shutdown()


def test_every_frame_in_order(listener, capsys):
    assert main(["replay", str(LOG), "-i", "virtual", "-c", _name(listener),
                 "--ignore-timestamps"]) == 0  # fmt: skip
    assert _received(listener) == _recorded()
    assert f"{len(_recorded()):,} frames" in capsys.readouterr().out


def test_loop_plays_the_log_again(listener):
    assert main(["replay", str(LOG), "-i", "virtual", "-c", _name(listener),
                 "--ignore-timestamps", "--loop", "2"]) == 0  # fmt: skip
    assert _received(listener) == _recorded() * 2


def test_a_mapped_channel_goes_to_its_bus_and_the_rest_is_left_out(listener, capsys):
    recorded_on = {str(m.channel) for m in can.LogReader(LOG)}
    assert recorded_on == {"vcan0"}
    assert main(["replay", str(LOG), "-i", "virtual", "--ignore-timestamps",
                 "--map", f"vcan0={_name(listener)}"]) == 0  # fmt: skip
    assert _received(listener) == _recorded()
    assert main(["replay", str(LOG), "-i", "virtual", "-c", _name(listener),
                 "--ignore-timestamps", "--map", "can9=elsewhere"]) == 2  # fmt: skip
    assert "no frame replayed" in capsys.readouterr().err
    assert _received(listener) == []


@pytest.mark.parametrize(
    ("options", "field"),
    [
        (["--map", "vcan0"], "--map"),
        (["--speed", "0"], "--speed"),
        (["--gap", "-1"], "--gap"),
        (["--skip", "inf"], "--skip"),
        (["--loop", "-1"], "--loop"),
    ],
)
def test_bad_options_are_one_line(listener, capsys, options, field):
    assert main(["replay", str(LOG), "-i", "virtual", "-c", _name(listener), *options]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]
    assert _received(listener) == []


def _name(bus: can.BusABC) -> str:
    return str(bus.channel_id)  # python-can's virtual bus: the channel it joined
