"""The two Wb channels, their cross-monitoring, and the k2 law. Pure: no bus, no clock.

* Model channel: encoders -> crane model -> Wb_model. The payload: first the measured total
  (sum of the load cells) minus the model's self weight; then the change of the cargo
  that explains the cells' residuals against the model (``payload_fit``), low-passed,
  and taken only when it explains every cell (one wrong cell does not drag it).
* Measurement channel: load cells -> Wb_measured, eq. 5.1 with Gu = sum of the measured
  reactions.
* Fusion: the decision takes the more pessimistic channel. A disagreement beyond a
  tolerance for longer than a debounce time is a MODEL_MISMATCH fault: one channel is
  wrong and we do not know which, so it is not a number to average away (EN ISO 13849
  category 3 cross-monitoring).

k2 law (paper sec. 5: k2 grows with wind speed and the speed of the crane's elements;
its 0.05 was set for calm air and the paper's drive speeds):

    k2 = k2_0 + k2_per_wind * max(0, v_wind - v_free)
              + k2_motion * max(0, share - share_free),     capped at k2_max

with v_free = 8.3 m/s (below it the paper neglects wind), share the fastest joint's speed
as a share of its drive speed, and share_free = 1 by default (k2_0 already covers motion
at the drive speeds). With the defaults, 12 m/s of wind gives k2 = 0.087.
"""

from __future__ import annotations

from dataclasses import dataclass

from gateway.crane.params import G, GatewaySettings
from gateway.crane.stability import indicator


def k2_effective(
    settings: GatewaySettings, k2_0: float, wind_m_s: float, speed_share: float
) -> float:
    k2 = (
        k2_0
        + settings.k2_per_wind_m_s * max(0.0, wind_m_s - settings.k2_wind_free_m_s)
        + settings.k2_motion * max(0.0, speed_share - settings.k2_motion_free_share)
    )
    return min(k2, settings.k2_max)


def measured_wb(reactions_n: tuple[float, ...], k1: float, k2: float) -> tuple[float, float]:
    """(Wb_measured, Gu) from the four load cells: eq. 5.1 with Gu = their sum."""
    total = sum(reactions_n)
    if total <= 0.0:  # nothing on the supports: no stability to speak of
        return -k2 / (1.0 - k2), 0.0
    return indicator(min(reactions_n), total, k1, k2), total


def low_pass(last: float, value: float, dt_s: float, tau_s: float) -> float:
    """One step of the estimates' first-order low-pass (time constant ``tau_s``) toward
    ``value`` after ``dt_s``; a step longer than ``tau_s`` takes ``value`` whole."""
    return last + min(1.0, max(0.0, dt_s) / tau_s) * (value - last)


def payload_from_total(total_n: float, self_mass_kg: float) -> float:
    """The cargo that the measured total implies, never negative (kg)."""
    return max(0.0, total_n / G - self_mass_kg)


def payload_fit(
    residuals_n: tuple[float, ...], per_kg_n: tuple[float, ...]
) -> tuple[float, tuple[float, ...]]:
    """(the payload change that best explains the load cells' residuals (measured - model
    reaction, N) in least squares, kg; what it leaves unexplained per cell, N).
    ``per_kg_n``: each support's reaction per kg of cargo at this pose (the model's). A
    change of the cargo moves all four reactions in the model's proportions; one cell
    that is wrong does not, and stays unexplained."""
    norm = sum([s * s for s in per_kg_n])
    change = sum([e * s for e, s in zip(residuals_n, per_kg_n, strict=True)]) / norm
    return change, tuple([e - change * s for e, s in zip(residuals_n, per_kg_n, strict=True)])


@dataclass(frozen=True, slots=True)
class Channels:
    wb_model: float
    wb_measured: float

    @property
    def wb_fused(self) -> float:
        return min(self.wb_model, self.wb_measured)

    @property
    def disagreement(self) -> float:
        return abs(self.wb_model - self.wb_measured)


class CrossMonitor:
    """Debounced disagreement: ``update`` is True while MODEL_MISMATCH should be raised.

    Explicit small state (when the disagreement began), owned by the core.
    """

    def __init__(self, tolerance: float, debounce_s: float) -> None:
        self.tolerance = tolerance
        self.debounce_s = debounce_s
        self._since_s: float | None = None

    def update(self, channels: Channels, now_s: float) -> bool:
        if channels.disagreement <= self.tolerance:
            self._since_s = None
            return False
        if self._since_s is None:
            self._since_s = now_s
        return now_s - self._since_s >= self.debounce_s

    def agreeing(self) -> bool:
        return self._since_s is None
