"""Opening a CAN bus for a person: python-can's errors become one-line ``BusError``s."""

from __future__ import annotations

from typing import Any

import can

from gateway.errors import BusError


def open_bus(
    interface: str, channel: str, *, bitrate: int | None = None, **kwargs: Any
) -> can.BusABC:
    """``can.Bus`` for ``interface``/``channel`` with ``receive_own_messages`` off; an
    unknown interface or a channel that cannot be opened is a ``BusError`` naming both."""
    if interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(set(can.VALID_INTERFACES) - {"udp_multicast"}))
        raise BusError(f"--interface: unknown CAN interface {interface!r} (known: {known})")
    if interface == "udp_multicast":  # its frames leave loopback: never on this product
        raise BusError(
            "--interface: udp_multicast is not supported (its traffic leaves the "
            "host); use socketcan, or virtual for tests"
        )
    kwargs.setdefault("receive_own_messages", False)
    if bitrate is not None:
        kwargs["bitrate"] = bitrate
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, TypeError, ImportError, NotImplementedError) as exc:
        raise BusError(f"{interface} channel {channel!r}: cannot open: {exc}") from exc
