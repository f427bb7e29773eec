"""Opening a CAN bus for a person: the options every CAN tool takes, python-can's own
configuration when none is given, and python-can's errors as one-line ``BusError``s.

The options are python-can's (``can.cli.add_bus_arguments``: ``-i/--interface``,
``-c/--channel``, ``-b/--bitrate``, ``--fd``, ``--data-bitrate``, ``--timing``,
``--bus-kwargs KEY=VALUE ...``), so a command line that works with ``python -m
can.logger`` works here. What is not given comes from python-can's configuration
(``can.util.load_config``: ``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE`` in the
environment, then ``~/.canrc`` / ``can.ini``): ``CAN_INTERFACE=virtual crane-gateway
run`` opens the virtual bus.
"""

from __future__ import annotations

import argparse
import os
from typing import Any

import can
import can.cli

from gateway.errors import BusError

#: The options of ``add_bus_arguments`` that end up as ``can.Bus`` keywords.
_BUS_OPTIONS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing")
BUS_HELP = (
    "what is not given comes from python-can's configuration: CAN_INTERFACE, CAN_CHANNEL, "
    "CAN_BITRATE in the environment, then ~/.canrc (can.util.load_config)"
)


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """python-can's bus options (as ``python -m can.logger`` has them)."""
    can.cli.add_bus_arguments(parser, group_title="CAN bus")
    group = parser._action_groups[-1]  # the group just added: say where defaults come from
    group.description = BUS_HELP
    for action in group._group_actions:
        if action.dest == "interface":  # checked by open_bus: one line, and no udp_multicast
            action.choices = None
            action.metavar = "INTERFACE"
            action.help = "python-can interface: socketcan, virtual, pcan, kvaser, ..."


def bus_config(args: argparse.Namespace) -> dict[str, Any]:
    """The ``can.Bus`` keywords of the command line, what it does not give taken from
    python-can's configuration (``resolve``)."""
    given = {key: getattr(args, key) for key in _BUS_OPTIONS if getattr(args, key, None)}
    given.update(getattr(args, "bus_kwargs", None) or {})
    return resolve(given)


def resolve(given: dict[str, Any]) -> dict[str, Any]:
    """``given`` completed from python-can's configuration and checked: no interface
    anywhere, or an unknown one, is a ``BusError``."""
    given = {key: value for key, value in given.items() if value is not None}
    try:
        config = dict(can.util.load_config(config=given))
    except can.CanInterfaceNotImplementedError:  # none anywhere, or one it does not know
        named = (
            given.get("interface")
            or os.environ.get("CAN_INTERFACE")
            or can.util.load_file_config().get("interface")
        )
        config = {"interface": named} if named else {}
    interface = config.get("interface")
    if interface is None:
        raise BusError(
            "no CAN interface: give -i/--interface (and -c/--channel), or set "
            "CAN_INTERFACE (and CAN_CHANNEL) or ~/.canrc"
        )
    if interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(set(can.VALID_INTERFACES) - {"udp_multicast"}))
        raise BusError(f"--interface: unknown CAN interface {interface!r} (known: {known})")
    if interface == "udp_multicast":  # its frames leave loopback: never on this product
        raise BusError(
            "--interface: udp_multicast is not supported (its traffic leaves the "
            "host); use socketcan, or virtual for tests"
        )
    return config


def open_bus(interface: str | None = None, channel: Any = None, **kwargs: Any) -> can.BusABC:
    """``can.Bus`` with ``receive_own_messages`` off (what is not given: python-can's
    configuration); an interface or a channel that cannot be opened is a ``BusError``
    naming both."""
    config = resolve({"interface": interface, "channel": channel, **kwargs})
    config.setdefault("receive_own_messages", False)
    try:
        return can.Bus(**config)
    except (can.CanError, OSError, ValueError, TypeError, ImportError, NotImplementedError) as exc:
        raise BusError(
            f"{config['interface']} channel {config.get('channel')!r}: cannot open: {exc}"
        ) from exc
