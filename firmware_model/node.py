"""What every bench node is to the runner: timers, frames out, frames in.

A node never reads a clock and never touches a bus. The runner owns time and the bus and
calls, for every node:

* ``next_due_s()``: when the node next wants to run (``math.inf``: never again);
* ``step(t_s) -> frames``: run at ``t_s`` (the runner calls it at or after the due time)
  and hand back the frames to transmit now;
* ``on_frame(frame, t_s) -> frames``: a frame seen on the bus at ``t_s`` (its end of
  frame); a node may answer at once (the gateway's GatewayStop on an event). Only frames
  whose ID is in the node's ``rx_ids`` are handed to it. ``on_frame`` may move the node's
  due time later, never earlier (the virtual-time runner reads it after each ``step``).

The virtual-time runner (``firmware_model.sim``) jumps from one due time to the next; a
real-time runner (a later step: the bench on a live bus) calls the same methods with the
monotonic clock's time and sends the frames through python-can.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

from gateway.network.values import RawFrame

#: Due times closer than this count as equal (float sums of periods).
TIME_EPS_S = 1e-9


class Node(Protocol):
    """A simulated bus participant (see the module docstring)."""

    name: str
    rx_ids: frozenset[int]

    def next_due_s(self) -> float: ...

    def step(self, t_s: float) -> Sequence[RawFrame]: ...

    def on_frame(self, frame: RawFrame, t_s: float) -> Sequence[RawFrame]: ...


def due(node: Node, t_s: float) -> bool:
    """True when ``node`` wants to run at ``t_s`` (for a real-time runner's poll loop)."""
    return t_s >= node.next_due_s() - TIME_EPS_S


class Cycle:
    """A periodic timer: due at ``start_s + k * period_s`` (no accumulated float error)."""

    __slots__ = ("k", "next_s", "period_s", "start_s")

    def __init__(self, period_s: float, start_s: float = 0.0) -> None:
        if not period_s > 0:
            raise ValueError(f"period must be > 0 s, got {period_s}")
        self.period_s = period_s
        self.start_s = start_s
        self.k = 0
        self.next_s = start_s

    def is_due(self, t_s: float) -> bool:
        return t_s >= self.next_s - TIME_EPS_S

    def advance(self, t_s: float) -> None:
        """Move past ``t_s`` (skipping cycles the runner did not call, as a late task would)."""
        self.k += 1
        self.next_s = self.start_s + self.k * self.period_s
        if self.next_s <= t_s + TIME_EPS_S:
            self.k = math.floor((t_s - self.start_s) / self.period_s + TIME_EPS_S) + 1
            self.next_s = self.start_s + self.k * self.period_s
