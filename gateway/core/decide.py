"""The decision core: decoded frames and time in, limit / stop / status decisions out.

Theory of operation
-------------------
The core does no I/O and reads no clock: the shell (service, analyze, bench) hands it
every decoded frame with its receive time (``receive``) and asks for a decision at least
every decision period (``decide``). Same frames at the same times in, same decisions out.

1. Validation (gateway/network/validation.py): only checked, fresh readings are used; the
   validator's active faults, and the core's own (MODEL_MISMATCH, valve faults, and
   IMPLAUSIBLE: encoders against the valves, load cells against the model,
   gateway/core/plausibility.py), are *latched* here.
2. Estimates: joint speeds (a Kalman filter per joint, the valve as its input;
   estimation.py), reactions (low-passed load cells), the payload (the cargo change that
   explains every cell, low-passed; fusion.py ``payload_fit``), the
   support contour from the measured outrigger extensions, k2 from wind and motion
   speed (fusion.py).
3. Two channels: Wb_model (crane model at the encoder pose) and Wb_measured (eq. 5.1 on
   the load cells); fused = the lower; cross-monitored (MODEL_MISMATCH).
4. Look-ahead: for every joint direction the model's change of Wb over one valve reaction
   time at full drive speed, added to the fused value; and the same at, per joint, the
   worse of its estimated speed and the speed the operator commands within our limits
   (where the crane will be when the valves have reacted).
5. Limits (limits.py): moment-increasing directions ramped down to 0 % at the stop bound,
   moment-reducing ones free; under a latched fault, the safe-mode table below.
6. Stop: GatewayStop when the look-ahead at the measured speeds reaches the stop bound
   while a moment-increasing motion is under way (LOOKAHEAD, or WB_LIMIT when Wb itself is
   there), when a fault that needs it is latched, or when the wind is above its maximum
   during such a motion. A stop holds until the operator's levers have been neutral for
   ``stop_release_neutral_s``; then the limits above apply.

Safe states (which directions stay allowed under which latched fault):

=========================================  ===========  ===================================
latched fault (source)                     safe mode    GatewayStop
=========================================  ===========  ===================================
any joint encoder                          RETRACT      FAULT (pose unknown)
any outrigger load cell                    REDUCING     FAULT (measured channel lost)
model vs measured (MODEL_MISMATCH)         REDUCING     MODEL_MISMATCH
valve controller (watchdog, mismatch)      ALL_STOP     VALVE
whole bus silent, spoofed own ID, internal ALL_STOP     FAULT
operator remote                            NORMAL       none (look-ahead on measured speed)
anemometer fitted, no valid reading        NORMAL, as   WIND (during a moment-increasing
(from power-up, or lost)                   too windy    motion; k2 for ``wind_max_m_s``)
=========================================  ===========  ===================================

"As too windy": moment-increasing directions held at 0, the others by the normal policy.
Whether an anemometer is fitted is the parameter file's ``[sensors] anemometer``, never
inferred from the bus: not fitted, WindSpeed frames are ignored and the wind is calm air.
RETRACT: only telescope retraction, at ``fault_creep_pct``. REDUCING: the directions that
raise Wb by the model, at ``fault_creep_pct``. A latch clears when its input has had no
fault for ``latch_clear_valid_s`` *and* the levers are neutral at that moment; a
MODEL_MISMATCH has no fault only once the channels have agreed over a motion of the crane
(``_shown_healthy``); a spoofed own ID and internal errors never clear (restart the
service).
"""

from __future__ import annotations

import math
from collections import deque
from typing import NamedTuple

from gateway.core.estimation import JointFilter
from gateway.core.fusion import (
    Channels,
    CrossMonitor,
    k2_effective,
    low_pass,
    measured_wb,
    payload_fit,
    payload_from_total,
)
from gateway.core.latches import (
    Decision,
    Event,
    Latches,
    levers_neutral,
    next_mode,
    terminal_decision,
)
from gateway.core.limits import ALL_ZERO, DIRECTIONS, LimitPolicy, SafeMode, Shares, limits_command
from gateway.core.plausibility import FrozenCheck, MotionCheck, ResidualCheck
from gateway.crane.joints import JOINTS, Joints
from gateway.crane.params import STABILISER, CraneParams, GatewaySettings, check_cadence
from gateway.crane.stability import CraneModel, indicator
from gateway.network.faults import BUS, FUSION, INTERNAL, Fault, FaultKind
from gateway.network.messages import (
    ENCODERS,
    LIMITS,
    OPERATOR,
    OUTRIGGERS,
    SENSORS,
    VALVES,
    WIND,
)
from gateway.network.validation import (
    NetworkTables,
    active_faults,
    check_timeouts,
    faulty_messages,
    new_state,
    on_frame,
)
from gateway.network.values import (
    DecodedFrame,
    JointReading,
    Mode,
    OperatorCommand,
    OutriggerReading,
    StatusReport,
    StopCommand,
    StopReason,
    ValveReading,
    WatchdogState,
    WindReading,
)

_SENSORS = frozenset(SENSORS)  # every one fresh: a complete set for a decision

# The safe-mode table (module docstring) as data: fault source -> (mode, stop reason).
SAFE_STATES: dict[str, tuple[SafeMode, StopReason | None]] = {
    **dict.fromkeys(ENCODERS, (SafeMode.RETRACT, StopReason.FAULT)),
    **dict.fromkeys(OUTRIGGERS, (SafeMode.REDUCING, StopReason.FAULT)),
    FUSION: (SafeMode.REDUCING, StopReason.MODEL_MISMATCH),
    VALVES: (SafeMode.ALL_STOP, StopReason.VALVE),
    BUS: (SafeMode.ALL_STOP, StopReason.FAULT),
    INTERNAL: (SafeMode.ALL_STOP, StopReason.FAULT),
    OPERATOR: (SafeMode.NORMAL, None),
    WIND: (SafeMode.NORMAL, None),
}
_UNKNOWN_SOURCE = (SafeMode.ALL_STOP, StopReason.FAULT)  # anything else: strictest
_NEVER_CLEARS = frozenset({FaultKind.SPOOFED_TX, FaultKind.INTERNAL})
VALVE_TOLERANCE_PCT = 15.0  # applied above every limit of the last reaction time ...
VALVE_SLACK_S = 0.2  # ... for longer than this (ten ValveStatus frames) is VALVE_MISMATCH
MOVING_EPS = 1e-4  # |dWb| over the horizon below this counts as no motion
PROBE_KG = 1000.0  # cargo added to the model for each support's reaction per kg
SPEED_SIGNIFICANCE = 3.0  # a speed estimate beyond this many of its sigmas: the joint moves


def safe_state(fault: Fault) -> tuple[SafeMode, StopReason | None]:
    if fault.kind in _NEVER_CLEARS:
        return (SafeMode.ALL_STOP, StopReason.FAULT)
    return SAFE_STATES.get(fault.message, _UNKNOWN_SOURCE)


def _over(applied: tuple[float, ...], limits_pct: tuple[float, ...]) -> bool:
    """Whether any applied valve speed (signed %) is beyond its limit by the tolerance."""
    return any(
        a > limits_pct[2 * k] + VALVE_TOLERANCE_PCT
        or -a > limits_pct[2 * k + 1] + VALVE_TOLERANCE_PCT
        for k, a in enumerate(applied)
    )


class Readings:
    """The latest accepted reading of every input, and what the core estimates from them
    between decisions: joint speeds (a filter per joint), reactions (low-passed load
    cells), the payload (``GatewayCore._residuals``)."""

    def __init__(
        self, settings: GatewaySettings, wrapping: frozenset[str], drive_speeds: dict[str, float]
    ) -> None:
        self._reaction_tau_s = settings.reaction_tau_s
        # per joint, its position and speed (Kalman, the valve as input; estimation.py)
        self.filters = {
            j: JointFilter(
                settings.telescope_noise_m if j == "telescope" else settings.encoder_noise_rad,
                settings.plausibility_lag_s,
                drive_speeds[j],
                settings.valve_reaction_s,
                j in wrapping,
            )
            for j in JOINTS
        }
        self.joint_value: dict[str, float] = {}
        # per joint, the speed estimate where it stands out of its noise, else 0
        self.joint_speed: dict[str, float] = dict.fromkeys(JOINTS, 0.0)
        self.reaction_n: list[float | None] = [None] * 4  # low-passed
        self.reading_n: list[float | None] = [None] * 4  # as received
        self.extension_m: list[float] = [settings.outrigger_full_extension_m] * 4
        self.reaction_time: list[float | None] = [None] * 4
        self.payload_kg: float | None = None
        self.operator: OperatorCommand | None = None
        self.wind_m_s: float | None = None
        self.valve: ValveReading | None = None
        self.fresh: set[str] = set()  # messages with a reading since the last decision

    def take_joint(self, r: JointReading, now_s: float, applied: float | None = None) -> None:
        """The reading of one encoder; ``applied``: the speed its valve applies (None:
        unknown). The pose stays the reading itself (0.02 deg: a filter's lag in a
        transient would cost more than the noise it takes out); the speed is the filter's."""
        j = r.joint
        f = self.filters[j]
        f.update(r.value, now_s, applied)
        self.joint_speed[j] = f.significant_speed(SPEED_SIGNIFICANCE)
        self.joint_value[j] = r.value

    def take_outrigger(self, r: OutriggerReading, now_s: float) -> None:
        i = r.support
        last, t = self.reaction_n[i], self.reaction_time[i]
        if last is None or t is None:
            self.reaction_n[i] = r.reaction_n
        else:
            self.reaction_n[i] = low_pass(last, r.reaction_n, now_s - t, self._reaction_tau_s)
        self.reaction_time[i] = now_s
        self.reading_n[i] = r.reaction_n
        self.extension_m[i] = r.extension_m

    def joints(self) -> Joints:
        v = self.joint_value
        return Joints(v["slew"], v["inner"], v["outer"], v["telescope"])

    def reactions_or_nan(self) -> tuple[float, ...]:
        return tuple([math.nan if r is None else r for r in self.reaction_n])


class ValveCheck:
    """The valve controller held to our limits: what it applies (ValveStatus) may exceed
    no limit sent within its reaction time by more than the tolerance for longer than the
    slack (VALVE_MISMATCH); a tripped watchdog is VALVE_WATCHDOG."""

    def __init__(self, reaction_s: float, follows: bool = True) -> None:
        self.horizon_s = reaction_s + VALVE_SLACK_S
        # Whether the valves follow our limits at all (analyze: a log with no gateway on
        # the bus has valves that never saw any)
        self.follows = follows
        self._sent: deque[tuple[float, tuple[float, ...]]] = deque()  # (t, limits %)
        self._over_since: float | None = None

    def sent(self, now_s: float, pct: tuple[float, ...]) -> None:
        """The limits (pos, neg per joint, %) of a decision at ``now_s``."""
        self._sent.append((now_s, pct))
        while now_s - self._sent[0][0] > self.horizon_s:
            self._sent.popleft()

    def check(self, v: ValveReading, now_s: float, active: set[Fault]) -> None:
        if v.watchdog is WatchdogState.TRIPPED:
            active.add(Fault(VALVES, FaultKind.VALVE_WATCHDOG))
        if not self.follows:
            return
        # the valves follow a falling limit only after their reaction time: compare with
        # the highest limit of that window, not the latest; within the latest limits is
        # within the highest, the usual case, decided without the window
        applied = (v.slew_pct, v.inner_pct, v.outer_pct, v.telescope_pct)
        over = self._sent and _over(applied, self._sent[-1][1])
        if over:
            highest = tuple(max(col) for col in zip(*(pct for _, pct in self._sent), strict=True))
            over = _over(applied, highest)
        if not over:
            self._over_since = None
            return
        if self._over_since is None:
            self._over_since = now_s
        if now_s - self._over_since > VALVE_SLACK_S:  # over for a few frames
            active.add(Fault(VALVES, FaultKind.VALVE_MISMATCH))


class _Estimate(NamedTuple):
    """What one decision knows (step 2 and 3 of the module docstring)."""

    wind_m_s: float | None  # None: an anemometer is fitted, but the wind is unknown
    encoders_ok: bool
    cells_ok: bool
    wb_model: float  # NaN without a valid pose
    wb_measured: float  # NaN without valid load cells
    channels: Channels
    min_reaction_n: float
    payload_kg: float
    dwb: tuple[float, ...] | None  # per direction, full speed for a reaction time
    wb_ahead_model: float  # by the model, at the pose after a reaction time
    tip_axis: int
    cog_m: tuple[float, float]


class GatewayCore:
    """No I/O, no clock: the same frames at the same times give the same decisions.

    The state is this object's: the validator's (``validator``), the readings and
    estimates (``readings``), the latches (``latches``), the limit policy's hysteresis,
    the cross-monitor's debounce, the plausibility checks' windows and the valve check's
    recent limits. One owner drives it.
    """

    def __init__(
        self,
        model: CraneModel,
        tables: NetworkTables,
        settings: GatewaySettings | None = None,
        *,
        valves_follow: bool = True,
    ) -> None:
        """``valves_follow``: the valve controller gets our limits and is held to them
        (False for a log recorded with no gateway on the bus; ``set_valves_follow``)."""
        self.base_model = model
        self.params: CraneParams = model.params
        self.settings = s = settings or model.params.gateway
        check_cadence(s, tables.tx_check(LIMITS).period_s, self.params.source)
        self.validator = new_state(tables.fitted(WIND, self.params.anemometer))
        self.policy = LimitPolicy(s)
        self.monitor = CrossMonitor(s.mismatch_tolerance, s.mismatch_debounce_s)
        self.latches = Latches(s.latch_clear_valid_s, s.stop_release_neutral_s, _NEVER_CLEARS)
        self.valves = ValveCheck(s.valve_reaction_s, valves_follow)
        ranges = self.params.joint_ranges
        wrapping = frozenset(j for j in JOINTS if ranges[j].wraps)
        self.readings = Readings(s, wrapping, self.params.drive_speeds)
        self.rejected: FaultKind | None = None  # why the last frame was rejected
        self.motion_check = MotionCheck(
            tuple(self.params.drive_speeds[j] for j in JOINTS),
            tuple(None if ranges[j].wraps else (ranges[j].low, ranges[j].high) for j in JOINTS),
            s.plausibility_window_s,
            s.plausibility_tolerance,
            (s.creep_rad_s, s.creep_rad_s, s.creep_rad_s, s.creep_m_s),
            s.plausibility_lag_s,
        )
        self.frozen_check = FrozenCheck(s.frozen_reaction_n)
        self.residual_check = ResidualCheck(s.residual_allowance_n, s.residual_alarm_n_s)
        # the range the look-ahead holds each joint within (the slew turns freely)
        speeds = self.params.drive_speeds
        holds = tuple(
            (-math.inf, math.inf) if ranges[j].wraps else (ranges[j].low, ranges[j].high)
            for j in JOINTS
        )
        # per direction, its probe: (joint index, travel in one reaction time at full
        # drive speed, the joint's range); per joint, for the pose ahead: (drive speed,
        # its range)
        self._probe_steps = tuple(
            (k // 2, sign * speeds[j] * s.valve_reaction_s, *holds[k // 2])
            for k, (j, sign) in enumerate(DIRECTIONS)
        )
        self._drives = tuple((speeds[j], *holds[k]) for k, j in enumerate(JOINTS))
        self._model_reactions: tuple[float, ...] | None = None  # at the last decision
        # the load cells' residuals no cargo change explains (N), at the last decision
        self._unexplained: tuple[float, ...] | None = None
        self._model_lagged: tuple[float, ...] | None = None  # the model's, low-passed
        # the pose at which the channels began to agree under a latched mismatch
        self._agreeing_from: Joints | None = None
        self._models: dict[tuple[int, ...], CraneModel] = {}
        self._model_now = model  # on the contour of the last decision
        self._stabilisers = tuple(kind == STABILISER for kind in self.params.support_kinds)
        self._mode = Mode.FAULT  # not ready until the inputs give an estimate
        self._last_pct: tuple[float, ...] = limits_command(ALL_ZERO, Mode.FAULT).percentages()
        self._last_decision_s: float | None = None
        # raised by a frame since the last decision, latched by it whatever came after:
        # a tripped watchdog, the joints the motion check found implausible
        self._watchdog_tripped = False
        self._implausible: set[int] = set()

    def set_valves_follow(self, follows: bool) -> None:
        """Whether the valve controller gets our limits (analyze: once the log shows a
        gateway's frames, the valves were held to limits like ours)."""
        self.valves.follows = follows

    # -- input --------------------------------------------------------------------------

    def receive(self, frame: DecodedFrame, now_s: float) -> bool:
        """Validate and take one received frame. True when every required sensor has a
        fresh reading since the last decision. ``rejected``: why the validator turned
        this frame down (None: taken, or not for us)."""
        reading, self.rejected = on_frame(self.validator, frame, now_s)
        if reading is None:
            return False
        r = self.readings
        if isinstance(reading, JointReading):
            r.take_joint(reading, now_s, self._applied(reading))
        elif isinstance(reading, OutriggerReading):
            r.take_outrigger(reading, now_s)
        elif isinstance(reading, OperatorCommand):
            r.operator = reading
        elif isinstance(reading, WindReading):
            r.wind_m_s = reading.speed_m_s
        elif isinstance(reading, ValveReading):
            r.valve = reading
            if reading.watchdog is WatchdogState.TRIPPED:
                self._watchdog_tripped = True
            self._check_motion(reading, now_s)
        else:
            return False
        if frame.message is not None:  # always, for a frame with a reading
            r.fresh.add(frame.message)
        return r.fresh >= _SENSORS

    # -- decision: the steps of the module docstring -------------------------------------

    def decide(self, now_s: float) -> Decision:
        """Decide at ``now_s`` (at least every decision period, 10 ms)."""
        events: list[Event] = []
        dt = 0.0 if self._last_decision_s is None else max(0.0, now_s - self._last_decision_s)
        self._last_decision_s = now_s
        self.readings.fresh.clear()
        active, bad = self._validate(now_s)  # 1
        est = self._estimate(dt, bad)  # 2, 3
        self._cross_monitor(est, active, now_s)  # 3
        valve = self.readings.valve
        if valve is not None and self._fresh_ok(VALVES):
            self.valves.check(valve, now_s, active)
        if self._watchdog_tripped:  # a TRIPPED frame since the last decision, valid then
            active.add(Fault(VALVES, FaultKind.VALVE_WATCHDOG))
            self._watchdog_tripped = False
        self.latches.update_faults(active, now_s, events)
        safe_mode, fault_stop = self._safe_state(est.channels.wb_fused)
        too_windy = (
            est.wind_m_s is None  # fitted, no valid reading: the wind safe state
            or est.wind_m_s > self.settings.wind_max_m_s
            or any(f.message == WIND for f in self.latches.faults)  # until it clears
        )
        self.latches.stop(self._stop_request(est, fault_stop, too_windy), now_s, events)  # 4, 6
        shares = self._shares(est, safe_mode, too_windy)  # 5
        return self._decision(now_s, est, shares, events)

    def shutdown(self, now_s: float) -> Decision:
        """The final decision of a stopping service: all zero, GatewayStop(SHUTDOWN)."""
        return self._terminal(now_s, StopReason.SHUTDOWN, Mode.STOP)

    def fail_safe(self, now_s: float) -> Decision:
        """What to send when the shell caught an unexpected error: all zero, FAULT."""
        self.latches.faults[Fault(INTERNAL, FaultKind.INTERNAL)] = now_s
        return self._terminal(now_s, StopReason.FAULT, Mode.FAULT)

    def _terminal(self, now_s: float, reason: StopReason, mode: Mode) -> Decision:
        self.latches.hold(reason, now_s)
        payload = self.readings.payload_kg or 0.0
        return terminal_decision(now_s, reason, mode, self.latches.faults, payload)

    def _validate(self, now_s: float) -> tuple[set[Fault], set[str]]:
        """Step 1: the active faults (the validator's, but what is only missing while the
        nodes come up, and the plausibility checks'), and the messages they concern. Also
        notes whether the levers are neutral (the latches need it)."""
        check_timeouts(self.validator, now_s)
        active = self.latches.coming_up(active_faults(self.validator), now_s)
        self.latches.neutral(now_s, self._levers_neutral())
        bad = {f.message for f in active}  # kept with active as faults are added
        self._check_plausibility(active, bad, now_s)
        return active, bad

    def _estimate(self, dt: float, bad: set[str]) -> _Estimate:
        """Steps 2 and 3: the estimates and the two channels."""
        s, p, r = self.settings, self.params, self.readings
        wind = self._wind()
        # k2's speed share: what the joints surely move at, noise does not raise it
        share = max(
            [r.filters[j].assured_speed(SPEED_SIGNIFICANCE) / p.drive_speeds[j] for j in JOINTS]
        )
        # an unknown wind: k2 for the most the crane may work in
        k2 = k2_effective(s, p.k2, s.wind_max_m_s if wind is None else wind, share)
        encoders_ok = bad.isdisjoint(ENCODERS) and len(r.joint_value) == 4
        cells_ok = bad.isdisjoint(OUTRIGGERS) and None not in r.reaction_n
        wb_measured = math.nan
        min_reaction = math.nan
        have_cells = None not in r.reaction_n
        reactions = tuple([float(x) for x in r.reaction_n]) if have_cells else ()  # type: ignore[arg-type]
        # the residuals are taken from valid frames, whatever the plausibility checks say
        received = have_cells and faulty_messages(self.validator).isdisjoint(OUTRIGGERS)
        if cells_ok:
            wb_measured, total = measured_wb(reactions, p.k1, k2)
            min_reaction = min(reactions)
            if r.payload_kg is None:  # the first estimate: the total (then payload_fit)
                r.payload_kg = payload_from_total(total, self.base_model.self_mass_kg)
        payload = r.payload_kg if r.payload_kg is not None else p.payload_kg
        wb_model = math.nan
        dwb: tuple[float, ...] | None = None
        wb_ahead_model = 0.0
        axis, cog = 0, (math.nan, math.nan)
        self._model_reactions = None
        self._unexplained = None
        if encoders_ok:
            model = self._model()
            q = r.joints()
            here = model.evaluate(q, payload)
            self._model_reactions = here.reactions_n
            # residuals only at a trusted pose: a wrong pose would read as a wrong cell
            pose_trusted = not any(f.message in ENCODERS for f in self.latches.faults)
            if received and pose_trusted:
                self._residuals(model, q, payload, here.reactions_n, reactions, dt, cells_ok)
            wb_model = indicator(min(here.reactions_n), here.total_weight_n, p.k1, k2)
            axis, cog = here.governing_axis + 1, (here.cog_m[0], here.cog_m[2])
            dwb = self._direction_deltas(model, q, payload, k2, wb_model)
            low, gu = model.min_reaction(self._pose_ahead(q, dwb), payload)
            wb_ahead_model = indicator(low, gu, p.k1, k2) - wb_model
        channels = Channels(
            wb_model if encoders_ok else wb_measured, wb_measured if cells_ok else wb_model
        )
        return _Estimate(
            wind,
            encoders_ok,
            cells_ok,
            wb_model,
            wb_measured,
            channels,
            min_reaction,
            payload,
            dwb,
            wb_ahead_model,
            axis,
            cog,
        )

    def _cross_monitor(self, est: _Estimate, active: set[Fault], now_s: float) -> None:
        """Step 3: MODEL_MISMATCH while both channels have an estimate; a latched one stays
        active until the channels have been shown to agree (``_shown_healthy``)."""
        mismatch = Fault(FUSION, FaultKind.MODEL_MISMATCH)
        latched = mismatch in self.latches.faults
        if not latched:
            self._agreeing_from = None
        if est.encoders_ok and est.cells_ok:
            raised = self.monitor.update(est.channels, now_s)
            if raised or (latched and not self._shown_healthy(est.payload_kg)):
                active.add(mismatch)
        elif latched:  # a channel is missing: nothing shows the mismatch gone
            self._agreeing_from = None
            active.add(mismatch)

    def _shown_healthy(self, payload_kg: float) -> bool:
        """Whether, since a MODEL_MISMATCH was latched, the channels have agreed over a
        motion of the crane that moves the model's reactions by ``frozen_reaction_n`` (the
        cells followed the model; agreeing on a standing crane proves nothing: a stuck
        cell agrees with a model that does not move)."""
        here = self._model_reactions
        if not self.monitor.agreeing() or here is None:
            self._agreeing_from = None
            return False
        start = self._agreeing_from
        if start is None:
            self._agreeing_from = self.readings.joints()
            return False
        then = self._model_now.evaluate(start, payload_kg).reactions_n  # same cargo, then
        moved = max(abs(a - b) for a, b in zip(here, then, strict=True))
        return moved >= self.settings.frozen_reaction_n

    def _safe_state(self, wb_fused: float) -> tuple[SafeMode, StopReason | None]:
        """The strictest safe mode of the latched faults, and the stop the first of them
        asks for (the safe-state table)."""
        mode_safe, fault_stop = SafeMode.NORMAL, None
        for fault in sorted(self.latches.faults):  # sorted: the same reason in every process
            m, reason = safe_state(fault)
            if m.value > mode_safe.value:
                mode_safe = m
            if reason is not None and fault_stop is None:
                fault_stop = reason
        if math.isnan(wb_fused):  # neither channel: nothing to judge by
            mode_safe = SafeMode.ALL_STOP
            fault_stop = fault_stop or StopReason.FAULT
        return mode_safe, fault_stop

    def _stop_request(
        self, est: _Estimate, fault_stop: StopReason | None, too_windy: bool
    ) -> StopReason | None:
        """Steps 4 and 6: a stop for a newly latched fault that needs one, for the
        look-ahead reaching the stop bound during a moment-increasing motion, or for wind."""
        stops = frozenset(f for f in self.latches.faults if safe_state(f)[1] is not None)
        new_fault = self.latches.new_stopping_fault(stops)
        wb_stop = self.settings.wb_stop
        wb_fused = est.channels.wb_fused
        wb_ahead = self._wb_ahead(est)
        lowering = est.encoders_ok and est.wb_ahead_model < -MOVING_EPS
        if fault_stop is not None and new_fault:
            return fault_stop
        if lowering and wb_ahead <= wb_stop:
            return StopReason.WB_LIMIT if wb_fused <= wb_stop else StopReason.LOOKAHEAD
        if lowering and too_windy:
            return StopReason.WIND
        return None

    @staticmethod
    def _wb_ahead(est: _Estimate) -> float:
        """The fused Wb expected after one reaction time at the measured speeds."""
        wb_fused = est.channels.wb_fused
        return wb_fused + est.wb_ahead_model if not math.isnan(wb_fused) else math.nan

    def _shares(self, est: _Estimate, safe_mode: SafeMode, too_windy: bool) -> Shares:
        """Step 5: the allowed share per direction (all 0 during a stop)."""
        if self.latches.stop_reason is not None:
            self.policy.hold(ALL_ZERO)  # limits rise again from 0, with the hysteresis
            return ALL_ZERO
        return self.policy.limits(
            est.channels.wb_fused, est.dwb, safe_mode, hold_increasing=too_windy
        )

    def _decision(
        self, now_s: float, est: _Estimate, shares: Shares, events: list[Event]
    ) -> Decision:
        latched = self.latches.faults
        wb_fused = est.channels.wb_fused
        faulted = bool(latched) or math.isnan(wb_fused)
        stopped = self.latches.stop_reason is not None
        mode = self._mode = next_mode(self._mode, faulted, stopped, min(shares), now_s, events)
        limits = limits_command(shares, mode)
        self._last_pct = limits.percentages()
        self.valves.sent(now_s, self._last_pct)
        faults = frozenset(latched)
        status = StatusReport(
            wb_model=est.wb_model,
            wb_measured=est.wb_measured,
            wb_fused=wb_fused,
            min_reaction_n=est.min_reaction_n,
            tip_axis=est.tip_axis,
            cog_x_m=est.cog_m[0],
            cog_z_m=est.cog_m[1],
            payload_kg=est.payload_kg,
            faults=frozenset(f.kind for f in faults),
        )
        reason = self.latches.stop_reason
        stop = StopCommand(reason) if reason is not None else None
        return Decision(
            now_s,
            mode,
            limits,
            stop,
            status,
            faults,
            tuple(events),
            self._wb_ahead(est),
            self.readings.reactions_or_nan(),
        )

    # -- helpers ------------------------------------------------------------------------

    def _levers_neutral(self) -> bool:
        """Whether every lever is neutral now; without a valid remote, whether the crane
        stands still by its encoders."""
        r = self.readings
        op = r.operator
        if op is None or not self._fresh_ok(OPERATOR):
            return not any(r.joint_speed.values())  # no joint moves by its estimate
        return levers_neutral(op)

    def _pose_ahead(self, q: Joints, dwb: tuple[float, ...]) -> tuple[float, float, float, float]:
        """Where the crane is after the valves' reaction time: per joint at the worse (by
        the direction deltas ``dwb``) of the speed the operator commands within our limits
        (at once: the valves' lag only makes it slower) and the speed the encoders show
        (their estimate, where it stands out of its noise); held within the joint ranges
        (the slew turns freely)."""
        horizon = self.settings.valve_reaction_s
        op = self.readings.operator if self._fresh_ok(OPERATOR) else None
        pct = self._last_pct
        requests = (
            (op.slew_pct, op.inner_pct, op.outer_pct, op.telescope_pct)
            if op
            else (0.0, 0.0, 0.0, 0.0)
        )
        out = []
        for k, (request, value, (speed, low, high)) in enumerate(
            zip(requests, q, self._drives, strict=True)
        ):
            allowed = min(abs(request), pct[2 * k] if request >= 0 else pct[2 * k + 1]) / 100.0
            commanded = math.copysign(allowed * speed, request)
            measured = self.readings.joint_speed[JOINTS[k]]
            up, down = dwb[2 * k], dwb[2 * k + 1]  # Wb change at full speed, + and -
            by_command = commanded * up if commanded > 0.0 else -commanded * down
            by_measured = measured * up if measured > 0.0 else -measured * down
            worse = commanded if by_command <= by_measured else measured
            out.append(min(high, max(low, value + horizon * worse)))
        return (out[0], out[1], out[2], out[3])

    def _applied(self, reading: JointReading) -> float | None:
        """The speed the valve of the reading's joint applies (ValveStatus; None while that
        is not valid), 0 toward an end stop the joint is at (the cylinder stands there)."""
        v = self.readings.valve
        if v is None or not self._fresh_ok(VALVES):
            return None
        k = JOINTS.index(reading.joint)
        speed, low, high = self._drives[k]
        pct = (v.slew_pct, v.inner_pct, v.outer_pct, v.telescope_pct)[k]
        applied = pct / 100.0 * speed
        if (applied > 0.0 and reading.value >= high) or (applied < 0.0 and reading.value <= low):
            return 0.0
        return applied

    def _fresh_ok(self, message: str) -> bool:
        return message not in faulty_messages(self.validator)

    def _wind(self) -> float | None:
        """The wind (m/s); None when an anemometer is fitted but gives no valid reading
        (never yet, or no longer): the wind is unknown."""
        if not self.params.anemometer:
            return 0.0  # none fitted: the paper's calm-air k2
        wind = self.readings.wind_m_s
        if wind is None or not self._fresh_ok(WIND):
            return None
        return wind

    def _model(self) -> CraneModel:
        """The crane on the contour the measured stabiliser extensions give (cached, 1 cm);
        tyres stay where they are, whatever their node sends as Extension."""
        full = self.settings.outrigger_full_extension_m
        key = tuple(
            [
                round(100 * min(full, max(0.0, e))) if stabiliser else round(100 * full)
                for e, stabiliser in zip(self.readings.extension_m, self._stabilisers, strict=True)
            ]
        )
        model = self._models.get(key)
        if model is None:
            supports = self.params.supports_at(tuple(cm / 100.0 for cm in key))
            model = self.base_model.with_supports(supports)
            if len(self._models) > 64:
                self._models.clear()
            self._models[key] = model
        self._model_now = model
        return model

    def _residuals(
        self,
        model: CraneModel,
        q: Joints,
        payload: float,
        model_n: tuple[float, ...],
        measured_n: tuple[float, ...],
        dt: float,
        plausible: bool,
    ) -> None:
        """The load cells against the model at the payload estimate: what no change of the
        cargo explains (for ``ResidualCheck`` at the next decision), and, where every cell
        is ``plausible`` and a cargo change explains each of them, the payload follows that
        change."""
        tau = self.settings.reaction_tau_s
        lagged = self._model_lagged  # the model through the cells' own low-pass
        if lagged is None:
            lagged = model_n
        else:
            lagged = tuple([low_pass(a, b, dt, tau) for a, b in zip(lagged, model_n, strict=True)])
        self._model_lagged = lagged
        more = model.reactions(q, payload + PROBE_KG)
        per_kg = tuple([(b - a) / PROBE_KG for a, b in zip(model_n, more, strict=True)])
        residuals = tuple([m - x for m, x in zip(measured_n, lagged, strict=True)])
        change, unexplained = payload_fit(residuals, per_kg)
        self._unexplained = unexplained
        # the payload follows a change that explains every cell (a stuck or drifting
        # cell does not; it stays unexplained), with the estimates' low-pass
        if plausible and max(map(abs, unexplained)) <= self.settings.residual_allowance_n:
            target = max(0.0, payload + change)
            r = self.readings
            r.payload_kg = low_pass(payload, target, dt, self.settings.payload_tau_s)

    def _direction_deltas(
        self, model: CraneModel, q: Joints, payload: float, k2: float, wb_here: float
    ) -> tuple[float, ...]:
        """Per direction (``DIRECTIONS`` order): the change of Wb after one reaction time
        at full drive speed."""
        moves = tuple(
            [(i, min(high, max(low, q[i] + step))) for i, step, low, high in self._probe_steps]
        )
        lows, gu = model.min_reactions_after_moves(q, payload, moves)
        k1 = self.params.k1
        return tuple([indicator(low, gu, k1, k2) - wb_here for low in lows])

    def _check_motion(self, v: ValveReading, now_s: float) -> None:
        """At each ValveStatus (its 10 ms cycle, off the decision's path): the encoders'
        travel against the speeds the valves apply."""
        r = self.readings
        encoders_ok = len(r.joint_value) == 4 and faulty_messages(self.validator).isdisjoint(
            ENCODERS
        )
        q = r.joints() if encoders_ok else None
        bad = self.motion_check.update(
            now_s, q, (v.slew_pct, v.inner_pct, v.outer_pct, v.telescope_pct)
        )
        self._implausible.update(bad)  # every ValveStatus's verdict, not only the last's

    def _check_plausibility(self, active: set[Fault], bad: set[str], now_s: float) -> None:
        """IMPLAUSIBLE: the encoders against the valves (while ValveStatus is valid), the
        load cells against the model; added to ``active`` and their messages to ``bad``."""
        implausible = []
        if VALVES not in bad:
            implausible += [ENCODERS[k] for k in sorted(self._implausible)]
        self._implausible.clear()
        cells_ok = bad.isdisjoint(OUTRIGGERS)
        frozen = self.frozen_check.update(
            tuple(self.readings.reading_n), self._model_reactions if cells_ok else None
        )
        implausible += [OUTRIGGERS[i] for i in frozen]
        # the residuals are judged whatever the other checks say of the cells
        unexplained = self.residual_check.update(now_s, self._unexplained)
        implausible += [OUTRIGGERS[i] for i in unexplained]
        for message in implausible:
            active.add(Fault(message, FaultKind.IMPLAUSIBLE))
            bad.add(message)
