"""When the gateway decides: once per GatewayLimits period, ``margin_s`` before that
frame's next send, with every frame received until then. Pure (time is an argument).

Why on the send's grid and not per frame: the valve controller sees a decision only when
GatewayLimits goes out, and a decision needs all eight sensors of the cycle anyway, so
deciding when each frame completes a set buys no latency; what does is a decision just
before the send, with every frame that has arrived (the loop sleeps in between, so a
frame costs no wake-up of its own). The margin is the time the loop needs to wake, drain
and decide; a decision that comes too late goes out one period later, the frame repeated
meanwhile (a repeated counter, never a jump).

The service anchors the sends on the task's real transmit times (its echoes, or
python-can's callback); analyze and the bench's gateway node have the grid of their own
clock. All three decide at the same instants relative to the sends, so the same frames
give the same decisions live, on the bench and offline.
"""

from __future__ import annotations

import math

#: Slack of a time on a send, in periods, so that floating-point rounding cannot count a
#: time on a send as before it (and schedule a decision twice for one send): 10 us of a
#: 10 ms period, well above a float's resolution at wall-clock times (2.4e-7 s at 1.7e9 s,
#: where the logs' timestamps are).
_EPS_PERIODS = 1e-3


def periods_since(t_s: float, anchor_s: float, period_s: float) -> int:
    """How many whole periods from ``anchor_s`` to ``t_s``: the number of the last send at
    or before ``t_s`` on a grid whose send 0 is at ``anchor_s``."""
    return math.floor((t_s - anchor_s) / period_s + _EPS_PERIODS)


class Schedule:
    """Decision times: ``margin_s`` before each send at ``anchor_s + k period_s``."""

    def __init__(self, period_s: float, margin_s: float, anchor_s: float) -> None:
        if not 0.0 <= margin_s < period_s:
            raise ValueError(f"margin {margin_s} s must be in [0, period {period_s} s)")
        self.period_s = period_s
        self.margin_s = margin_s
        self.anchor_s = anchor_s  # a send time; the service moves it to the real sends

    def next_send_after(self, t_s: float) -> float:
        """The first send strictly after ``t_s``."""
        k = periods_since(t_s, self.anchor_s, self.period_s) + 1
        send = self.anchor_s + k * self.period_s
        return send if send > t_s else send + self.period_s  # always after t_s

    def next_decision_after(self, t_s: float) -> float:
        """The decision for the first send that a decision at ``t_s`` was not for (its
        time may lie in the past when the loop is late: then decide at once)."""
        return self.next_send_after(t_s + self.margin_s) - self.margin_s
