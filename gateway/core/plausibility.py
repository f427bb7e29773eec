"""Plausibility: the sensors held against each other, for what counter and CRC cannot see.

A stuck or drifting sensor still sends well-formed frames. Two cross-checks, pure (time is
an argument), which the core runs at every ValveStatus and every decision:

* **Encoder against valves** (``MotionCheck``). Over the last ``plausibility_window_s`` a
  joint's travel by its encoder is compared with the travel that the valve controller's
  applied speeds give (ValveStatus, signed % of the drive speed). Off by more than a creep
  allowance (``creep_rad_s``, telescope ``creep_m_s``, times the window) plus
  ``plausibility_tolerance`` of the commanded travel: the encoder is implausible. The
  motion may lag the applied speed by up to ``plausibility_lag_s`` (tools/
  plausibility_lag.py measures what that takes). This catches an encoder that stands
  while its joint is driven, and one that moves while its valve is closed (a drift, or a
  joint creeping away under load). A push beyond a range
  end counts as no command: the cylinder is at its stop. Not seen: an encoder stuck on a
  joint nobody drives (its value is still right), and a drift slower than the allowance or
  inside the tolerance of a fast motion (seen once the joint stands). A ValveStatus that
  lies looks the same; the fault names the encoder, and either way the pose is not trusted.
* **Load cell against model** (``FrozenCheck``). A reaction that has not changed by one
  LSB while the model's reaction of that support moved by more than ``frozen_reaction_n``
  is implausible: a working load cell's noise alone moves its reading (0.01 kN LSB).
* **Load cell residuals** (``ResidualCheck``). Per cell, measured minus the model's
  reaction at the payload estimate, less what a change of the cargo explains
  (gateway/core/fusion.py ``payload_fit``): a CUSUM of that part beyond
  ``residual_allowance_n``; past ``residual_alarm_n_s`` the cell is implausible. This
  catches a drifting or stuck cell whether or not the crane moves, and it is why one
  stuck cell can no longer drag the payload estimate: its change is not cargo-shaped.
"""

from __future__ import annotations

import math
from collections import deque

MAX_GAP_S = 0.1  # samples further apart than this: the travel integral starts again


class MotionCheck:
    """Per joint: encoder travel against the travel the applied valve speeds command.

    The hydraulics follow the spool with a lag (oil column, cylinder, load), so the joint's
    speed at ``t`` may be anything between the lowest and the highest applied speed of
    [t - lag_s, t]: the encoder travel of the window is held to that envelope's travel.
    """

    def __init__(
        self,
        speeds: tuple[float, ...],
        ranges: tuple[tuple[float, float] | None, ...],
        window_s: float,
        tolerance: float,
        creep: tuple[float, ...],
        lag_s: float = 0.0,
    ) -> None:
        """``speeds``: drive speed per joint (rad/s, m/s); ``ranges``: (low, high) per joint,
        None for a joint without end stops (a freely turning slew); ``creep``: per joint;
        ``lag_s``: how far the motion may lag behind the applied speed."""
        self.window_s, self.tolerance, self.creep, self.lag_s = window_s, tolerance, creep, lag_s
        self._per_pct = tuple(v / 100.0 for v in speeds)
        self._wraps = tuple(r is None for r in ranges)
        # a push within this of a range end is at the stop: well above the encoders' noise,
        # a quarter of what the window allows to creep (the joint may travel that far more)
        margin = [0.25 * c * window_s for c in creep]
        self._stops = tuple(
            (-math.inf, math.inf) if r is None else (r[0] + m, r[1] - m)
            for r, m in zip(ranges, margin, strict=True)
        )
        # per sample: (time, running sums) of, joint by joint, the encoder travel (slew
        # unwrapped), the envelope's lowest and highest travel, and the commanded travel
        # regardless of sign (what the tolerance scales with)
        self._history: deque[tuple[float, tuple[float, ...]]] = deque()
        # the applied speeds of the last lag_s (and the sample before), per joint
        self._recent_t: deque[float] = deque()
        self._recent: tuple[deque[float], ...] = tuple(deque() for _ in speeds)
        self.reset()

    def reset(self) -> None:
        self._history.clear()
        self._recent_t.clear()
        for d in self._recent:
            d.clear()
        self._t: float | None = None
        self._q: tuple[float, ...] = ()
        self._sums = [0.0] * 16
        self.bad: list[int] = []  # the implausible joints, as of the last update

    def update(
        self, now_s: float, q: tuple[float, ...] | None, applied_pct: tuple[float, ...] | None
    ) -> list[int]:
        """Take the pose and the applied valve speeds at ``now_s``; the implausible joints.

        Either input None (invalid or missing) stops the check until a whole window of
        valid inputs has passed again."""
        if q is None or applied_pct is None:
            if self._t is not None:
                self.reset()
            return []
        t = self._t
        if t is not None and now_s == t:  # a second sample at one instant
            return self.bad
        restart = t is None or not 0.0 < now_s - t <= MAX_GAP_S  # first sample, or a gap
        if restart:
            self.reset()
        dt = 0.0 if restart else now_s - t  # type: ignore[operator]
        recent_t, recent = self._recent_t, self._recent
        recent_t.append(now_s)
        lag_s = self.lag_s
        while len(recent_t) > 2 and now_s - recent_t[1] >= lag_s:
            recent_t.popleft()  # keep the sample before the lag span: it covers its start
            for d in recent:
                d.popleft()
        sums, last_q, stops, per_pct = self._sums, self._q, self._stops, self._per_pct
        wraps = self._wraps
        for k in range(4):
            v = applied_pct[k] * per_pct[k]
            if v:
                low, high = stops[k]
                x = q[k]
                if (v > 0.0 and x >= high) or (v < 0.0 and x <= low):
                    v = 0.0  # at the end stop
            speeds = recent[k]
            speeds.append(v)
            if restart:
                continue
            dq = q[k] - last_q[k]
            if wraps[k]:  # unwrap across 0 / 2 pi
                dq = (dq + math.pi) % (2.0 * math.pi) - math.pi
            i = 4 * k
            sums[i] += dq
            sums[i + 1] += min(speeds) * dt
            sums[i + 2] += max(speeds) * dt
            sums[i + 3] += 0.5 * (abs(v) + abs(speeds[-2])) * dt
        self._t, self._q = now_s, q
        history = self._history
        history.append((now_s, tuple(sums)))
        while len(history) > 1 and now_s - history[1][0] >= self.window_s:
            history.popleft()
        t0, old = history[0]
        span = now_s - t0
        bad = self.bad = []
        if span < self.window_s:
            return bad
        for k in range(4):
            i = 4 * k
            moved = sums[i] - old[i]
            beyond = max(sums[i + 1] - old[i + 1] - moved, moved - (sums[i + 2] - old[i + 2]))
            if beyond > self.creep[k] * span + self.tolerance * (sums[i + 3] - old[i + 3]):
                bad.append(k)
        return bad


class FrozenCheck:
    """Per support: a load-cell reading that stands still while the model's reaction moves."""

    def __init__(self, threshold_n: float, supports: int = 4) -> None:
        self.threshold_n = threshold_n
        self._reading: list[float | None] = [None] * supports
        self._model_then: list[float] = [0.0] * supports  # model reaction when it last changed

    def update(
        self, readings: tuple[float | None, ...], model_n: tuple[float, ...] | None
    ) -> list[int]:
        """Take the latest raw readings and the model's reactions (None: no valid model
        estimate, nothing judged); the supports whose reading is frozen."""
        bad = []
        for i, reading in enumerate(readings):
            if reading is None or model_n is None:
                self._reading[i] = None
            elif reading != self._reading[i]:
                self._reading[i], self._model_then[i] = reading, model_n[i]
            elif abs(model_n[i] - self._model_then[i]) > self.threshold_n:
                bad.append(i)
        return bad


class ResidualCheck:
    """Per load cell: a CUSUM (N s) of its unexplained residual beyond an allowance.

    Only the cell with the largest unexplained residual accumulates at a time: one wrong
    cell leaves a share of its error on the other three (the least-squares fit spreads
    it), which must not name them too. A sum is capped at twice the alarm, so a cell that
    is healthy again clears within ``alarm / allowance`` seconds."""

    def __init__(self, allowance_n: float, alarm_n_s: float, supports: int = 4) -> None:
        self.allowance_n, self.alarm_n_s = allowance_n, alarm_n_s
        self.sums = [0.0] * supports
        self._t: float | None = None

    def update(self, now_s: float, unexplained_n: tuple[float, ...] | None) -> list[int]:
        """Take the unexplained residuals at ``now_s`` (None: no valid estimate, the sums
        start again); the implausible cells."""
        if unexplained_n is None:
            self.sums = [0.0] * len(self.sums)
            self._t = None
            return []
        t, self._t = self._t, now_s
        dt = 0.0 if t is None else min(max(0.0, now_s - t), MAX_GAP_S)
        worst, largest = 0, -1.0
        for i, e in enumerate(unexplained_n):
            if abs(e) > largest:
                worst, largest = i, abs(e)
        cap = 2.0 * self.alarm_n_s
        bad = []
        for i, e in enumerate(unexplained_n):
            rate = abs(e) - self.allowance_n if i == worst else -self.allowance_n
            g = self.sums[i] = min(cap, max(0.0, self.sums[i] + rate * dt))
            if g > self.alarm_n_s:
                bad.append(i)
        return bad
