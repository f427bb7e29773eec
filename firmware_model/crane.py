"""The crane's motion and its true statics: what the sensors measure.

The joints move at the speeds the hydraulic valves apply (applied % / 100 x drive speed,
the scenario's ``[speeds]`` or the crane's), within the joint ranges (end stops); the slew
turns freely when its range is the full circle. The true reactions, CoG and Wb come from
the one crane model, ``gateway.crane.stability.CraneModel``, built from the gateway's parameter
set changed by the scenario's ``[truth]`` table (``TRUTH_KEYS``): the simulated crane
may differ from the model the gateway decides by.

The model is static: past Wb = -k2/(1-k2) (a support lifted) and beyond the contour
(``tipped``) a real crane would fall over; the simulation records when and carries on.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol

import numpy as np

from gateway.crane.joints import JOINTS, Joints
from gateway.crane.params import CraneParams
from gateway.crane.stability import CraneModel, Stability
from gateway.crane.stability_batch import StabilityBatch
from gateway.errors import ConfigError
from gateway.study.scenario import Scenario

#: ``[truth]`` keys: how the simulated crane differs from the gateway's model.
TRUTH_KEYS: dict[str, str] = {
    "payload_kg": "the real cargo (default: the scenario's payload_kg)",
    "truck_mass_error_kg": "the truck is this much heavier than the parameter file says",
    "cog_error_x_m": "the system CoG lies this much further along +x than modelled",
    "cog_error_z_m": "the system CoG lies this much further along +z than modelled",
    "stiffness_factor_s1": "support S1 is this many times as stiff as modelled (S2..S4 alike)",
    "stiffness_factor_s2": "",
    "stiffness_factor_s3": "",
    "stiffness_factor_s4": "",
    "wind_m_s": "mean wind at the boom tip; fits the anemometer (WindSpeed)",
}

#: The crane's statics are sampled this often for the true Wb series (s).
SAMPLE_S = 0.001


def truth_params(params: CraneParams, scenario: Scenario) -> tuple[CraneParams, float]:
    """(the simulated crane's parameters, its real cargo in kg) from ``[truth]``."""
    truth = scenario.truth
    for key in truth:
        if key not in TRUTH_KEYS:
            known = ", ".join(TRUTH_KEYS)
            raise ConfigError(scenario.source, f"truth.{key}", f"unknown key (known: {known})")
    payload = truth.get("payload_kg", scenario.payload_kg)
    if payload < 0:
        raise ConfigError(scenario.source, "truth.payload_kg", f"must be >= 0, got {payload}")
    truck_kg = params.truck_mass_kg + truth.get("truck_mass_error_kg", 0.0)
    if truck_kg <= 0:
        raise ConfigError(
            scenario.source, "truth.truck_mass_error_kg", f"leaves a truck of {truck_kg} kg"
        )
    stiffness = []
    for i, k in enumerate(params.support_stiffness_n_m):
        factor = truth.get(f"stiffness_factor_s{i + 1}", 1.0)
        if factor <= 0:
            raise ConfigError(
                scenario.source, f"truth.stiffness_factor_s{i + 1}", f"must be > 0, got {factor}"
            )
        stiffness.append(k * factor)
    if truth.get("wind_m_s", 0.0) < 0:
        raise ConfigError(scenario.source, "truth.wind_m_s", "must be >= 0")
    # A CoG error: move the truck's CoG so that the system CoG moves by exactly that much.
    total_kg = params.self_mass_kg - params.truck_mass_kg + truck_kg + payload
    tx, ty, tz = params.truck_cog_m
    tx += truth.get("cog_error_x_m", 0.0) * total_kg / truck_kg
    tz += truth.get("cog_error_z_m", 0.0) * total_kg / truck_kg
    changed = dataclasses.replace(
        params,
        truck_mass_kg=truck_kg,
        truck_cog_m=(tx, ty, tz),
        support_stiffness_n_m=tuple(stiffness),
        payload_kg=payload,
    )
    return changed, payload


class Actuators(Protocol):
    """What the crane needs of the valve controller (``ValveController`` is one)."""

    def advance(self, t_s: float) -> tuple[float, float, float, float]:
        """Integral of the applied speed (% x s) per joint since the last call."""
        ...


class CraneMotion:
    """The true crane (not a bus node). The runner calls ``advance_to(t)`` before anything
    else happens at ``t``, so the sensors read the crane where it is at that instant."""

    def __init__(
        self,
        params: CraneParams,
        scenario: Scenario,
        actuators: Actuators,
        sample_s: float = SAMPLE_S,
    ) -> None:
        self.params, self.payload_kg = truth_params(params, scenario)
        self.model = CraneModel(self.params)
        self.actuators = actuators
        self.speeds = tuple(scenario.drive_speeds(params)[j] for j in JOINTS)
        ranges = params.joint_ranges
        self.ranges = tuple((ranges[j].low, ranges[j].high) for j in JOINTS)
        slew = ranges["slew"]
        self.slew_free = slew.high - slew.low >= 2 * math.pi - 1e-9
        self.position = list(scenario.initial.as_tuple())  # slew unwrapped (rad), SI
        self.t_s = 0.0
        self._statics: Stability | None = None
        self.sample_s = sample_s
        # the pose at every instant the runner moved the crane to (a fraction of a ms
        # apart); ``samples`` resamples it on the sample_s grid and adds the statics
        self._trace_t: list[float] = [0.0]
        self._trace_q: list[float] = list(self.position)  # flat, 4 per entry

    # -- motion ------------------------------------------------------------------------------

    def advance_to(self, t_s: float) -> None:
        """Move the crane on to ``t_s`` at the speeds the valves applied meanwhile."""
        if t_s <= self.t_s:
            return
        moved = self.actuators.advance(t_s)
        pos = self.position
        for i in range(4):
            if moved[i]:
                value = pos[i] + moved[i] / 100.0 * self.speeds[i]
                if i or not self.slew_free:
                    low, high = self.ranges[i]
                    value = min(max(value, low), high)
                pos[i] = value
                self._statics = None
        self.t_s = t_s
        self._trace_t.append(t_s)
        self._trace_q.extend(pos)

    def joints(self) -> Joints:
        """The true pose, slew in 0..2 pi."""
        slew, inner, outer, tele = self.position
        return Joints(slew % (2 * math.pi), inner, outer, tele)

    def statics(self) -> Stability:
        """The true statics now (cached until the crane moves)."""
        if self._statics is None:
            self._statics = self.model.evaluate(self.joints(), self.payload_kg)
        return self._statics

    # -- the record ---------------------------------------------------------------------------

    def samples(self) -> tuple[np.ndarray, np.ndarray, StabilityBatch]:
        """(t, joints (N, 4) with the slew unwrapped, the true statics) every sample_s.

        The poses in between the runner's instants are interpolated linearly; those
        instants are a millisecond or two apart at most (``trace_gap_s``; every frame on
        the bus is one), and the motion is smooth (the valves ramp at most 500 %/s, 90
        deg/s^2 of slew), so the error is below 1e-4 deg, far below the encoders' noise.
        """
        trace_t = np.asarray(self._trace_t)
        trace_q = np.asarray(self._trace_q, dtype=float).reshape(trace_t.size, 4)
        n = math.floor(self.t_s / self.sample_s + 1e-9) + 1
        t = np.arange(n) * self.sample_s
        q = np.column_stack([np.interp(t, trace_t, trace_q[:, j]) for j in range(4)])
        wrapped = q.copy()
        wrapped[:, 0] %= 2 * math.pi
        return t, q, self.model.evaluate_batch(wrapped, self.payload_kg)

    def trace_gap_s(self) -> float:
        """The longest time between two instants the crane was moved to."""
        return float(np.diff(self._trace_t).max()) if len(self._trace_t) > 1 else 0.0
