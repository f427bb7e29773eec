"""Opening a CAN bus for a person: python-can's errors become one-line ``BusError``s."""

from __future__ import annotations

from typing import Any

import can

from gateway.errors import BusError


def open_bus(interface: str, channel: str, **kwargs: Any) -> can.BusABC:
    """``can.Bus`` for ``interface``/``channel``; an unknown interface or a channel that
    cannot be opened is a ``BusError`` naming both."""
    if interface not in can.VALID_INTERFACES:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise BusError(f"--interface: unknown CAN interface {interface!r} (known: {known})")
    if interface == "udp_multicast":  # its frames leave loopback: never on this product
        raise BusError(
            "--interface: udp_multicast is not supported (its traffic leaves the "
            "host); use socketcan, or virtual for tests"
        )
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise BusError(f"{interface} channel {channel!r}: cannot open: {exc}") from exc
