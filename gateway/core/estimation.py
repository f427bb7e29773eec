"""Joint position and speed from the encoders: one small Kalman filter per joint. Pure.

A joint's speed follows the speed its valve applies (ValveStatus, % of the drive speed)
with the hydraulics' lag; the encoder reads its position with a known noise. So each
filter has two states, position x and speed v, and the valve as its input u:

    predict over dt:  x += v dt,   v += (1 - a) (u - v),   a = exp(-dt / lag)
                      (no valid ValveStatus: v is held, a constant-speed model)
    update:           the encoder reading, noise ``noise`` (1 sigma, resolution included)

The process noise is an unmodelled acceleration (load, dead time, the ramp the lag
approximates): up to a drive speed within the valves' reaction time (1 sigma). The point
of the filter is its uncertainty: a joint is *moving* when its speed estimate stands out
of its own standard deviation (``significance`` sigmas), not out of a fixed share of the
drive speed; a standing crane with a quiet valve gets a speed near 0 with a small sigma,
and encoder noise no longer reads as motion.
"""

from __future__ import annotations

import math


class JointFilter:
    """Position (rad or m) and speed (per s) of one joint, with their variances."""

    def __init__(
        self, noise: float, lag_s: float, drive_speed: float, reaction_s: float, wraps: bool
    ) -> None:
        """``noise``: the encoder's 1-sigma error; ``lag_s``: the hydraulics' lag behind
        the applied valve speed (0: none); ``drive_speed``: the joint's full speed;
        ``reaction_s``: the valves' reaction time; ``wraps``: the coordinate wraps at
        2 pi (the slew)."""
        self.r = noise * noise
        self.lag_s = lag_s
        accel_sigma = drive_speed / reaction_s
        self.q = accel_sigma * accel_sigma
        self.speed0_var = drive_speed * drive_speed  # before the first two readings
        self.wraps = wraps
        self.x = 0.0
        self.v = 0.0
        self.t: float | None = None  # of the last reading; None: no reading yet
        # covariance [[pxx, pxv], [pxv, pvv]]
        self.pxx = self.pxv = self.pvv = 0.0

    def reset(self, value: float, now_s: float) -> None:
        """Start again from one reading: the speed unknown (as fast as the noise allows)."""
        self.x, self.v, self.t = value, 0.0, now_s
        self.pxx, self.pxv = self.r, 0.0
        self.pvv = self.speed0_var

    def update(self, value: float, now_s: float, applied: float | None) -> None:
        """Take the reading ``value`` at ``now_s``; ``applied``: the speed the valve
        applies now (None: unknown)."""
        t = self.t
        if t is None:
            self.reset(value, now_s)
            return
        dt = now_s - t
        if dt <= 0.0:  # a second reading at one instant: take it as a position only
            dt = 0.0
        x, v = self.x, self.v
        pxx, pxv, pvv = self.pxx, self.pxv, self.pvv
        # predict: F = [[1, dt], [0, a]] (a = 1 without an input)
        x += v * dt
        a = 1.0  # no input: the speed held
        if applied is not None:
            a = math.exp(-dt / self.lag_s) if self.lag_s > 0.0 else 0.0
            v += (1.0 - a) * (applied - v)
        q = self.q
        pxx, pxv, pvv = (
            pxx + 2.0 * dt * pxv + dt * dt * pvv + q * dt**4 / 4.0,
            a * (pxv + dt * pvv) + q * dt**3 / 2.0,
            a * a * pvv + q * dt * dt,
        )
        # update with the reading
        innovation = value - x
        if self.wraps:  # across 0 / 2 pi
            innovation = (innovation + math.pi) % (2.0 * math.pi) - math.pi
        s = pxx + self.r
        kx, kv = pxx / s, pxv / s
        self.x = x + kx * innovation
        if self.wraps:
            self.x %= 2.0 * math.pi
        self.v = v + kv * innovation
        self.pxx, self.pxv, self.pvv = (1.0 - kx) * pxx, (1.0 - kx) * pxv, pvv - kv * pxv
        self.t = now_s

    @property
    def speed_sigma(self) -> float:
        return math.sqrt(max(0.0, self.pvv))

    def assured_speed(self, significance: float) -> float:
        """How fast the joint moves at least (either way), at ``significance`` sigmas."""
        return max(0.0, abs(self.v) - significance * self.speed_sigma)

    def significant_speed(self, significance: float) -> float:
        """The speed estimate where it stands out of its noise by ``significance`` sigmas,
        else 0 (the joint stands)."""
        return self.v if abs(self.v) > significance * self.speed_sigma else 0.0
