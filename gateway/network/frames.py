"""What a received frame is, for every path that takes frames off a bus or out of a log.

The service (gateway/shell/service.py) and analyze (gateway/shell/analysis.py) both ask
``classify`` before anything else, so that the same frames lead to the same decisions
live and offline:

- ``IGNORED``: a remote frame (a request, no data: nobody in our network sends them, and
  a DLC without a payload is not a reading of a message) or an error frame. Neither goes
  to the core; both are counted by the caller.
- ``OWN``: a standard frame under one of our transmit IDs. The service tells its own echo
  from a spoof (the spoof goes to the core: SPOOFED_TX); analyze skips them all, as a
  closed-loop session holds the gateway's answers and the core makes its own.
- ``DATA``: everything else goes to the codec and the core (an ID the DBC does not list
  is counted there as unknown).
"""

from __future__ import annotations

from collections.abc import Collection
from enum import IntEnum
from typing import Protocol


class FrameClass(IntEnum):
    IGNORED = 0
    OWN = 1
    DATA = 2


class _Frame(Protocol):  # python-can's Message, duck-typed (this layer imports no bus)
    arbitration_id: int
    is_extended_id: bool
    is_remote_frame: bool
    is_error_frame: bool


def classify(msg: _Frame, own_ids: Collection[int]) -> FrameClass:
    """What ``msg`` is for the gateway (see the module docstring)."""
    if msg.is_error_frame or msg.is_remote_frame:
        return FrameClass.IGNORED
    if not msg.is_extended_id and msg.arbitration_id in own_ids:
        return FrameClass.OWN
    return FrameClass.DATA
