"""The limit policy: which joint directions may move, and how fast. Pure: no bus, no clock.

Per joint and direction the core hands us dWb: how much Wb (by the model, added to the
fused value) would change if that direction ran at full drive speed for one valve
reaction time. Only directions that lower Wb are limited:

    allowed share = clamp((Wb - Wb_stop) / band, 0, 1),
    band = max(lookahead_margin * |dWb|, wb_band_min)

so a direction runs at full speed while the warning band above the stop bound is more
than ``lookahead_margin`` reaction times of full-speed travel away, is ramped down through
the band, and is at 0 % at the stop bound. Whatever the valves do during their reaction
time, a direction at its allowed share uses up at most 1/lookahead_margin of the margin
left. Directions that raise Wb stay at 100 % so the operator can always get out.
Hysteresis: a limit falls at once but rises only as Wb climbs ``wb_hysteresis`` above
the value that set it.

Under a latched fault the safe-mode table below decides instead (docs in README.md,
"Safe states").
"""

from __future__ import annotations

from enum import Enum

from gateway.crane.joints import JOINTS
from gateway.crane.params import GatewaySettings
from gateway.network.values import LimitsCommand, Mode

DIRECTIONS = tuple((joint, sign) for joint in JOINTS for sign in (1, -1))
"""Every (joint, direction): +1 = the joint's coordinate grows (DBC ...PosLimit)."""

RETRACT = ("telescope", -1)  # the one direction allowed while the pose is unknown
IMPROVING_EPS = 1e-4  # dWb above this counts as moment-reducing (deadband against chatter)


class SafeMode(Enum):
    """What stays allowed while a fault is latched, strictest last."""

    NORMAL = 0  # the stability policy as usual (e.g. k2 raised for an unknown wind)
    REDUCING = 1  # moment-reducing directions (by the model) at creep speed, the rest 0
    RETRACT = 2  # pose unknown: only telescope retraction at creep speed
    ALL_STOP = 3  # nothing moves


Shares = tuple[float, ...]
"""Allowed share (0..1) per direction, in ``DIRECTIONS`` order."""

ALL_ZERO: Shares = (0.0,) * len(DIRECTIONS)


class LimitPolicy:
    """Keeps the previous limits for the hysteresis; otherwise a pure function."""

    def __init__(self, settings: GatewaySettings) -> None:
        self.settings = settings
        self._last: Shares = (1.0,) * len(DIRECTIONS)
        self._margin = settings.lookahead_margin
        self._band_min = settings.wb_band_min
        self._wb_stop = settings.wb_stop
        self._min_share = settings.min_share_pct / 100.0
        self._creep = settings.fault_creep_pct / 100.0
        self._retract_only: Shares = tuple(
            self._creep if key == RETRACT else 0.0 for key in DIRECTIONS
        )

    def ramp(self, wb: float, dwb_full: float) -> float:
        """Allowed share (0..1) of a Wb-lowering direction, see the module docstring.

        Below ``min_share_pct`` it is 0: a proportional valve cannot meter less, and a
        crawl that only ever approaches the bound would end on it, not before it.
        """
        band = max(self._margin * abs(dwb_full), self._band_min)
        share = min(1.0, (wb - self._wb_stop) / band)
        return share if share >= self._min_share else 0.0

    def hold(self, shares: Shares) -> None:
        """What was sent instead (e.g. all 0 during a stop): limits rise again from there."""
        self._last = shares

    def limits(
        self,
        wb: float,
        dwb: tuple[float, ...] | None,
        mode: SafeMode,
        hold_increasing: bool = False,
    ) -> Shares:
        """Allowed share per direction. ``dwb`` (per direction, ``DIRECTIONS`` order)
        None: the pose is unknown.

        ``hold_increasing``: moment-increasing directions at 0 whatever the margin (a wind
        above the permitted speed).
        """
        s = self.settings
        if mode is SafeMode.ALL_STOP:
            out = ALL_ZERO
        elif mode is SafeMode.RETRACT or dwb is None:
            out = self._retract_only
        elif mode is SafeMode.REDUCING:
            out = tuple(self._creep if d > IMPROVING_EPS else 0.0 for d in dwb)
        else:
            ramp = self.ramp
            shares = []
            for d, last in zip(dwb, self._last, strict=True):
                if d > IMPROVING_EPS:
                    share = 1.0
                elif hold_increasing:
                    share = 0.0
                else:  # falls at once, rises only with wb_hysteresis more margin
                    share = ramp(wb, d)
                    if share > last:
                        share = max(last, ramp(wb - s.wb_hysteresis, d))
                shares.append(share)
            out = tuple(shares)
        self._last = out
        return out


def limits_command(shares: Shares, mode: Mode) -> LimitsCommand:
    """Allowed shares per direction (0..1) as the GatewayLimits command (%)."""
    return LimitsCommand.of(tuple([100.0 * share for share in shares]), mode)
