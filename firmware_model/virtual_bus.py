"""The simulated CAN bus: arbitration by identifier and the time each frame takes.

Classic CAN 2.0A: a frame waits until the bus is idle; of the frames waiting then, the
lowest identifier wins arbitration (ties: first queued). It occupies the bus for its
worst-case length in bits (with bit stuffing, the figure docs/network.md uses for the bus
load) at the DBC's ``Baudrate``; receivers see it at its end of frame. So the recorded
timestamps are distinct and ordered as on a real bus, and a burst of frames queued at one
instant comes out in priority order, each a few hundred microseconds after the other.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable
from dataclasses import dataclass

from gateway.network.values import RawFrame

DEFAULT_BITRATE = 500_000


def frame_bits(dlc: int) -> int:
    """Worst-case bits of a standard data frame with ``dlc`` bytes (stuffing included)."""
    stuffed = 34 + 8 * dlc  # SOF .. CRC are subject to stuffing
    return stuffed + (stuffed - 1) // 4 + 13  # + CRC delimiter, ACK, EOF, intermission


@dataclass(frozen=True, slots=True)
class BusFrame:
    """A frame as recorded: its end of frame ``t_s`` on the bus, and who sent it."""

    t_s: float
    frame: RawFrame
    sender: str


class VirtualBus:
    """One CAN segment in virtual time. Single owner (the runner); no threads."""

    def __init__(self, bitrate: int = DEFAULT_BITRATE) -> None:
        if bitrate <= 0:
            raise ValueError(f"bitrate must be > 0, got {bitrate}")
        self.bit_s = 1.0 / bitrate
        self._pending: list[tuple[int, int, RawFrame, int, float]] = []
        self._seq = 0
        self._on_bus: tuple[RawFrame, int] | None = None
        self.done_s = math.inf  # end of the frame on the bus; inf when idle
        self.busy_s = 0.0  # total time the bus carried frames

    @property
    def idle(self) -> bool:
        return self._on_bus is None

    @property
    def has_pending(self) -> bool:
        return bool(self._pending)

    def submit(self, frames: Iterable[RawFrame], sender: int, t_s: float) -> None:
        """Queue ``frames`` of node index ``sender`` at ``t_s``."""
        for frame in frames:
            self._seq += 1
            heapq.heappush(self._pending, (frame.arbitration_id, self._seq, frame, sender, t_s))

    def start(self, t_s: float) -> None:
        """Arbitrate at ``t_s`` (bus idle): the lowest waiting identifier goes on the bus."""
        if self._on_bus is not None or not self._pending:
            return
        _, _, frame, sender, _ = heapq.heappop(self._pending)
        duration = frame_bits(len(frame.data)) * self.bit_s
        self._on_bus = (frame, sender)
        self.done_s = t_s + duration
        self.busy_s += duration

    def finish(self) -> tuple[RawFrame, int]:
        """The frame whose end of frame is ``done_s``; the bus is idle afterwards."""
        if self._on_bus is None:
            raise RuntimeError("no frame on the bus")
        frame, sender = self._on_bus
        self._on_bus = None
        self.done_s = math.inf
        return frame, sender
