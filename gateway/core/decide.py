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
2. Estimates: joint positions and speeds (low-passed encoder deltas), reactions
   (low-passed load cells), payload = measured total - self weight, the support contour
   from the measured outrigger extensions, k2 from wind and motion speed (fusion.py).
3. Two channels: Wb_model (crane model at the encoder pose) and Wb_measured (eq. 5.1 on
   the load cells); fused = the lower; cross-monitored (MODEL_MISMATCH).
4. Look-ahead: for every joint direction the model's change of Wb over one valve reaction
   time at full drive speed, added to the fused value; and the same for the joints'
   measured speeds (where the crane will be when the valves have reacted).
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
anemometer lost after it was seen          NORMAL       none (k2 for ``wind_unknown_m_s``)
=========================================  ===========  ===================================

RETRACT: only telescope retraction, at ``fault_creep_pct``. REDUCING: the directions that
raise Wb by the model, at ``fault_creep_pct``. A latch clears when its input has had no
fault for ``latch_clear_valid_s`` *and* the levers are neutral at that moment; a spoofed
own ID and internal errors never clear (restart the service).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from gateway.core.fusion import (
    Channels,
    CrossMonitor,
    k2_effective,
    low_pass,
    measured_wb,
    payload_from_total,
)
from gateway.core.limits import ALL_ZERO, DIRECTIONS, LimitPolicy, SafeMode, Shares, limits_command
from gateway.core.plausibility import FrozenCheck, MotionCheck
from gateway.crane.joints import JOINTS, Joints
from gateway.crane.params import STABILISER, GatewaySettings
from gateway.crane.stability import CraneModel, indicator
from gateway.network.faults import BUS, FUSION, INTERNAL, Fault, FaultKind
from gateway.network.messages import ENCODERS, OPERATOR, OUTRIGGERS, SENSORS, VALVES, WIND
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
    LimitsCommand,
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
NEUTRAL_PCT = 2.0  # a lever within +-2 % counts as neutral
VALVE_TOLERANCE_PCT = 15.0  # applied above every limit of the last reaction time ...
VALVE_SLACK_S = 0.2  # ... for longer than this (ten ValveStatus frames) is VALVE_MISMATCH
MOVING_EPS = 1e-4  # |dWb| over the horizon below this counts as no motion
SPEED_DEADBAND = 0.15  # measured speeds below this share of the drive speed: encoder noise
STARTUP_GRACE_S = 1.0  # missing inputs are not latched as faults in the first second


def safe_state(fault: Fault) -> tuple[SafeMode, StopReason | None]:
    if fault.kind in _NEVER_CLEARS:
        return (SafeMode.ALL_STOP, StopReason.FAULT)
    return SAFE_STATES.get(fault.message, _UNKNOWN_SOURCE)


@dataclass(frozen=True, slots=True)
class Event:
    """Something a person or the data recorder wants to know about, at time ``t_s``.

    kind: "mode" (detail "OLD->NEW"), "fault" / "fault_cleared" (detail "MESSAGE KIND"),
    "stop" / "stop_released" (detail: the reason).
    """

    t_s: float
    kind: str
    detail: str


@dataclass(frozen=True, slots=True)
class Decision:
    """One decision. The shell puts ``limits`` and ``status`` into its cyclic tasks, sends
    GatewayStop at once when a "stop" event appears, and cyclically while ``stop`` is set."""

    t_s: float
    mode: Mode
    limits: LimitsCommand
    stop: StopCommand | None
    status: StatusReport
    faults: frozenset[Fault]
    events: tuple[Event, ...]
    wb_ahead: float  # fused Wb expected after one reaction time at the measured speeds


def latch_stop(
    reason: StopReason | None,
    since_s: float,
    request: StopReason | None,
    neutral_since: float | None,
    now_s: float,
    release_s: float,
    events: list[Event],
) -> tuple[StopReason | None, float]:
    """A stop starts on ``request`` and holds until the levers have been neutral for
    ``release_s`` *after* it began. Returns the (reason, start) to keep."""
    if request is not None and reason is None:
        events.append(Event(now_s, "stop", request.name))
        return request, now_s
    if (
        reason is not None
        and neutral_since is not None
        and now_s - max(neutral_since, since_s) >= release_s
    ):
        events.append(Event(now_s, "stop_released", reason.name))
        return None, since_s
    return reason, since_s


def next_mode(
    previous: Mode,
    faulted: bool,
    stopped: bool,
    shares: Shares,
    now_s: float,
    events: list[Event],
) -> Mode:
    """The mode the limits go out in: FAULT over STOP over LIMITING (any share below 1)
    over NORMAL, with a "mode" event when it changes."""
    if faulted:
        mode = Mode.FAULT
    elif stopped:
        mode = Mode.STOP
    elif min(shares) < 1.0:
        mode = Mode.LIMITING
    else:
        mode = Mode.NORMAL
    if mode is not previous:
        events.append(Event(now_s, "mode", f"{previous.name}->{mode.name}"))
    return mode


def _over(applied: tuple[float, ...], limits_pct: tuple[float, ...]) -> bool:
    """Whether any applied valve speed (signed %) is beyond its limit by the tolerance."""
    return any(
        a > limits_pct[2 * k] + VALVE_TOLERANCE_PCT
        or -a > limits_pct[2 * k + 1] + VALVE_TOLERANCE_PCT
        for k, a in enumerate(applied)
    )


class GatewayCore:
    """No I/O, no clock: the same frames at the same times give the same decisions.

    The state is this object's (explicit, documented fields); one owner drives it.
    """

    def __init__(
        self, model: CraneModel, tables: NetworkTables, settings: GatewaySettings | None = None
    ) -> None:
        self.base_model = model
        self.params = model.params
        self.settings = settings or model.params.gateway
        self.validator = new_state(tables)
        # Whether the valve controller is following our limits, so that ValveStatus can be
        # held to them. analyze clears it for a log recorded with no gateway on the bus.
        self.valves_follow_us = True
        self.policy = LimitPolicy(self.settings)
        self.monitor = CrossMonitor(
            self.settings.mismatch_tolerance, self.settings.mismatch_debounce_s
        )
        s = self.settings
        ranges = self.params.joint_ranges
        self.motion_check = MotionCheck(
            tuple(self.params.drive_speeds[j] for j in JOINTS),
            tuple(None if ranges[j].wraps else (ranges[j].low, ranges[j].high) for j in JOINTS),
            s.plausibility_window_s,
            s.plausibility_tolerance,
            (s.creep_rad_s, s.creep_rad_s, s.creep_rad_s, s.creep_m_s),
            s.plausibility_lag_s,
        )
        self.frozen_check = FrozenCheck(s.frozen_reaction_n)
        # the range the look-ahead holds each joint within (the slew turns freely)
        speeds = self.params.drive_speeds
        holds = tuple(
            (-math.inf, math.inf) if ranges[j].wraps else (ranges[j].low, ranges[j].high)
            for j in JOINTS
        )
        self._wrapping = frozenset(j for j in JOINTS if ranges[j].wraps)
        # per direction, its probe: (joint index, travel in one reaction time at full
        # drive speed, the joint's range); per joint, for the pose ahead: (drive speed,
        # its range)
        self._probe_steps = tuple(
            (k // 2, sign * speeds[j] * s.valve_reaction_s, *holds[k // 2])
            for k, (j, sign) in enumerate(DIRECTIONS)
        )
        self._drives = tuple((speeds[j], *holds[k]) for k, j in enumerate(JOINTS))
        self._model_reactions: tuple[float, ...] | None = None  # at the last decision
        self._models: dict[tuple[int, ...], CraneModel] = {}
        self._model_for: tuple[float, ...] = ()  # the extensions _model_now was made for
        self._model_now = model
        # latest accepted readings
        self.joint_value: dict[str, float] = {}
        self.joint_time: dict[str, float] = {}
        self.joint_speed: dict[str, float] = dict.fromkeys(JOINTS, 0.0)
        self.reaction_n: list[float | None] = [None] * 4  # low-passed
        self.reading_n: list[float | None] = [None] * 4  # as received
        self.extension_m: list[float] = [self.settings.outrigger_full_extension_m] * 4
        self.reaction_time: list[float | None] = [None] * 4
        self.payload_kg: float | None = None
        self.operator: OperatorCommand | None = None
        self.wind_m_s: float | None = None
        self.valve: ValveReading | None = None
        self._fresh: set[str] = set()
        # latches and the stop
        self.latched: dict[Fault, float] = {}  # fault -> time it was last active
        self.stop_reason: StopReason | None = None
        self._neutral_since: float | None = None
        self._stop_since = 0.0
        # the limits (pos, neg per joint, %) sent within the last reaction time
        self._sent: deque[tuple[float, tuple[float, ...]]] = deque()
        self._valve_over_since: float | None = None
        self._stopped_for: set[Fault] = set()  # latched faults whose stop was already sent
        self._started_s: float | None = None
        self._mode = Mode.FAULT  # not ready until the inputs give an estimate
        self._last_pct: tuple[float, ...] = limits_command(ALL_ZERO, Mode.FAULT).percentages()
        self._last_decision_s: float | None = None

    # -- input --------------------------------------------------------------------------

    def receive(self, frame: DecodedFrame, now_s: float) -> bool:
        """Validate and take one received frame. True when every required sensor has a
        fresh reading since the last decision: the shell should decide now."""
        reading, _ = on_frame(self.validator, frame, now_s)
        if reading is None:
            return False
        if isinstance(reading, JointReading):
            self._take_joint(reading, now_s)
        elif isinstance(reading, OutriggerReading):
            self._take_outrigger(reading, now_s)
        elif isinstance(reading, OperatorCommand):
            self.operator = reading
        elif isinstance(reading, WindReading):
            self.wind_m_s = reading.speed_m_s
        elif isinstance(reading, ValveReading):
            self.valve = reading
            self._check_motion(reading, now_s)
        else:
            return False
        if frame.message is not None:  # always, for a frame with a reading
            self._fresh.add(frame.message)
        return self._fresh >= _SENSORS

    def _take_joint(self, r: JointReading, now_s: float) -> None:
        j = r.joint
        if j in self.joint_value:
            dt = now_s - self.joint_time[j]
            if dt > 0:
                dq = r.value - self.joint_value[j]
                if j in self._wrapping:  # unwrap across 0/360 deg
                    dq = (dq + math.pi) % (2 * math.pi) - math.pi
                tau_s = self.settings.speed_tau_s
                self.joint_speed[j] = low_pass(self.joint_speed[j], dq / dt, dt, tau_s)
        self.joint_value[j] = r.value
        self.joint_time[j] = now_s

    def _take_outrigger(self, r: OutriggerReading, now_s: float) -> None:
        i = r.support
        last, t = self.reaction_n[i], self.reaction_time[i]
        if last is None or t is None:
            self.reaction_n[i] = r.reaction_n
        else:
            self.reaction_n[i] = low_pass(
                last, r.reaction_n, now_s - t, self.settings.reaction_tau_s
            )
        self.reaction_time[i] = now_s
        self.reading_n[i] = r.reaction_n
        self.extension_m[i] = r.extension_m

    # -- decision -----------------------------------------------------------------------

    def decide(self, now_s: float) -> Decision:
        """Decide at ``now_s`` (at least every decision period, 10 ms)."""
        s = self.settings
        p = self.params
        events: list[Event] = []
        dt = 0.0 if self._last_decision_s is None else max(0.0, now_s - self._last_decision_s)
        self._last_decision_s = now_s
        self._fresh.clear()
        check_timeouts(self.validator, now_s)
        active = set(active_faults(self.validator))
        if self._started_s is None:
            self._started_s = now_s
        if now_s - self._started_s < STARTUP_GRACE_S:  # the nodes are still coming up
            active = {f for f in active if f.kind not in (FaultKind.TIMEOUT, FaultKind.BUS_TIMEOUT)}
        neutral = self._levers_neutral(now_s)
        bad = {f.message for f in active}  # kept with active as faults are added
        self._check_plausibility(active, bad)

        # --- estimates and the two channels ---
        wind = self._wind()
        share = max(abs(self.joint_speed[j]) / p.drive_speeds[j] for j in JOINTS)
        k2 = k2_effective(s, p.k2, wind, share)
        encoders_ok = bad.isdisjoint(ENCODERS) and len(self.joint_value) == 4
        cells_ok = bad.isdisjoint(OUTRIGGERS) and None not in self.reaction_n
        wb_measured = math.nan
        min_reaction = math.nan
        if cells_ok:
            reactions = tuple(float(r) for r in self.reaction_n)  # type: ignore[arg-type]
            wb_measured, total = measured_wb(reactions, p.k1, k2)
            min_reaction = min(reactions)
            target = payload_from_total(total, self.base_model.self_mass_kg)
            if self.payload_kg is None:
                self.payload_kg = target
            else:
                self.payload_kg = low_pass(self.payload_kg, target, dt, s.payload_tau_s)
        payload = self.payload_kg if self.payload_kg is not None else p.payload_kg
        wb_model = math.nan
        dwb: tuple[float, ...] | None = None
        wb_ahead_model = 0.0
        status_axis, cog = 0, (math.nan, math.nan)
        self._model_reactions = None
        if encoders_ok:
            model = self._model()
            q = self._joints()
            here = model.evaluate(q, payload)
            self._model_reactions = here.reactions_n
            wb_model = indicator(min(here.reactions_n), here.total_weight_n, p.k1, k2)
            status_axis, cog = here.governing_axis + 1, (here.cog_m[0], here.cog_m[2])
            dwb = self._direction_deltas(model, q, payload, k2, wb_model)
            low, gu = model.min_reaction(self._pose_ahead(q), payload)
            wb_ahead_model = indicator(low, gu, p.k1, k2) - wb_model
        channels = Channels(
            wb_model if encoders_ok else wb_measured, wb_measured if cells_ok else wb_model
        )
        wb_fused = channels.wb_fused
        if encoders_ok and cells_ok:
            mismatch = Fault(FUSION, FaultKind.MODEL_MISMATCH)
            raised = self.monitor.update(channels, now_s)
            # a latched mismatch stays active for as long as the channels still disagree
            if raised or (mismatch in self.latched and not self.monitor.agreeing()):
                active.add(mismatch)
        self._check_valves(now_s, active)

        # --- latches ---
        self._update_latches(active, now_s, neutral, events)
        mode_safe, fault_stop = SafeMode.NORMAL, None
        for fault in sorted(self.latched):  # sorted: the same reason in every process
            m, reason = safe_state(fault)
            if m.value > mode_safe.value:
                mode_safe = m
            if reason is not None and fault_stop is None:
                fault_stop = reason
        if math.isnan(wb_fused):  # neither channel: nothing to judge by
            mode_safe = SafeMode.ALL_STOP
            fault_stop = fault_stop or StopReason.FAULT

        # --- look-ahead and the stop ---
        wb_ahead = wb_fused + wb_ahead_model if not math.isnan(wb_fused) else math.nan
        lowering = encoders_ok and wb_ahead_model < -MOVING_EPS
        too_windy = wind > s.wind_max_m_s
        stop_now: StopReason | None = None
        if fault_stop is not None and any(
            f not in self._stopped_for for f in self.latched if safe_state(f)[1] is not None
        ):
            stop_now = fault_stop
        elif lowering and wb_ahead <= s.wb_stop:
            stop_now = StopReason.WB_LIMIT if wb_fused <= s.wb_stop else StopReason.LOOKAHEAD
        elif lowering and too_windy:
            stop_now = StopReason.WIND
        self._stopped_for = {f for f in self.latched if safe_state(f)[1] is not None}
        self.stop_reason, self._stop_since = latch_stop(
            self.stop_reason,
            self._stop_since,
            stop_now,
            neutral,
            now_s,
            s.stop_release_neutral_s,
            events,
        )

        # --- limits ---
        if self.stop_reason is not None:
            shares = ALL_ZERO
            self.policy.hold(shares)  # limits rise again from 0, with the hysteresis
        else:
            shares = self.policy.limits(wb_fused, dwb, mode_safe, hold_increasing=too_windy)
        faulted = bool(self.latched) or math.isnan(wb_fused)
        stopped = self.stop_reason is not None
        mode = self._mode = next_mode(self._mode, faulted, stopped, shares, now_s, events)
        limits = limits_command(shares, mode)
        self._last_pct = limits.percentages()
        self._sent.append((now_s, self._last_pct))
        horizon_s = s.valve_reaction_s + VALVE_SLACK_S
        while now_s - self._sent[0][0] > horizon_s:
            self._sent.popleft()
        faults = frozenset(self.latched)
        status = StatusReport(
            wb_model=wb_model,
            wb_measured=wb_measured,
            wb_fused=wb_fused,
            min_reaction_n=min_reaction,
            tip_axis=status_axis,
            cog_x_m=cog[0],
            cog_z_m=cog[1],
            payload_kg=payload,
            faults=frozenset(f.kind for f in faults),
        )
        stop = StopCommand(self.stop_reason) if self.stop_reason is not None else None
        return Decision(now_s, mode, limits, stop, status, faults, tuple(events), wb_ahead)

    def shutdown(self, now_s: float) -> Decision:
        """The final decision of a stopping service: all zero, GatewayStop(SHUTDOWN)."""
        return self._terminal(now_s, StopReason.SHUTDOWN, Mode.STOP)

    def fail_safe(self, now_s: float) -> Decision:
        """What to send when the shell caught an unexpected error: all zero, FAULT."""
        self.latched[Fault(INTERNAL, FaultKind.INTERNAL)] = now_s
        return self._terminal(now_s, StopReason.FAULT, Mode.FAULT)

    def _terminal(self, now_s: float, reason: StopReason, mode: Mode) -> Decision:
        self.stop_reason = reason
        status = StatusReport(
            math.nan,
            math.nan,
            math.nan,
            math.nan,
            0,
            math.nan,
            math.nan,
            self.payload_kg or 0.0,
            frozenset(f.kind for f in self.latched),
        )
        return Decision(
            now_s,
            mode,
            limits_command(ALL_ZERO, mode),
            StopCommand(reason),
            status,
            frozenset(self.latched),
            (Event(now_s, "stop", reason.name),),
            math.nan,
        )

    # -- helpers ------------------------------------------------------------------------

    def _levers_neutral(self, now_s: float) -> float | None:
        """Since when all levers are neutral (None: not neutral, or no valid remote)."""
        op = self.operator
        if op is None or not self._fresh_ok(OPERATOR):
            still = all(abs(v) < 1e-3 for v in self.joint_speed.values())
            is_neutral = still
        else:
            is_neutral = (
                max(abs(op.slew_pct), abs(op.inner_pct), abs(op.outer_pct), abs(op.telescope_pct))
                < NEUTRAL_PCT
            )
        if not is_neutral:
            self._neutral_since = None
        elif self._neutral_since is None:
            self._neutral_since = now_s
        return self._neutral_since

    def _pose_ahead(self, q: Joints) -> tuple[float, float, float, float]:
        """Where the crane is after the valves' reaction time: per joint at the faster of
        what the operator commands (within our limits) and what the encoders measure
        beyond their noise, whether the valves are still speeding up or still coasting;
        held within the joint ranges (the slew turns freely)."""
        horizon = self.settings.valve_reaction_s
        op = self.operator if self._fresh_ok(OPERATOR) else None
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
            measured = self.joint_speed[JOINTS[k]]
            if abs(measured) < SPEED_DEADBAND * speed:
                measured = 0.0
            value += horizon * (commanded if abs(commanded) >= abs(measured) else measured)
            out.append(min(high, max(low, value)))
        return (out[0], out[1], out[2], out[3])

    def _fresh_ok(self, message: str) -> bool:
        return message not in faulty_messages(self.validator)

    def _wind(self) -> float:
        if self.wind_m_s is None:
            return 0.0  # no anemometer fitted: the paper's calm-air k2
        if not self._fresh_ok(WIND):
            return max(self.wind_m_s, self.settings.wind_unknown_m_s)
        return self.wind_m_s

    def _joints(self) -> Joints:
        v = self.joint_value
        return Joints(v["slew"], v["inner"], v["outer"], v["telescope"])

    def _model(self) -> CraneModel:
        """The crane on the contour the measured stabiliser extensions give (cached, 1 cm);
        tyres stay where they are, whatever their node sends as Extension."""
        extensions = tuple(self.extension_m)
        if extensions == self._model_for:  # the stabilisers stay put for a whole lift
            return self._model_now
        full = self.settings.outrigger_full_extension_m
        key = tuple(
            round(100 * min(full, max(0.0, e))) if kind == STABILISER else round(100 * full)
            for e, kind in zip(self.extension_m, self.params.support_kinds, strict=True)
        )
        model = self._models.get(key)
        if model is None:
            supports = []
            for (x, z), ext_cm in zip(self.params.supports_m, key, strict=True):
                inward = full - ext_cm / 100.0  # a shorter beam: the pad moves in
                supports.append((x, math.copysign(max(abs(z) - inward, 0.05), z)))
            model = self.base_model.with_supports(tuple(supports))
            if len(self._models) > 64:
                self._models.clear()
            self._models[key] = model
        self._model_for, self._model_now = extensions, model
        return model

    def _direction_deltas(
        self, model: CraneModel, q: Joints, payload: float, k2: float, wb_here: float
    ) -> tuple[float, ...]:
        """Per direction (``DIRECTIONS`` order): the change of Wb after one reaction time
        at full drive speed."""
        moves = tuple(
            (i, min(high, max(low, q[i] + step))) for i, step, low, high in self._probe_steps
        )
        lows, gu = model.min_reactions_one_joint_moved(q, payload, moves)
        k1 = self.params.k1
        return tuple([indicator(low, gu, k1, k2) - wb_here for low in lows])

    def _check_motion(self, v: ValveReading, now_s: float) -> None:
        """At each ValveStatus (its 10 ms cycle, off the decision's path): the encoders'
        travel against the speeds the valves apply."""
        encoders_ok = len(self.joint_value) == 4 and faulty_messages(self.validator).isdisjoint(
            ENCODERS
        )
        q = self._joints() if encoders_ok else None
        self.motion_check.update(now_s, q, (v.slew_pct, v.inner_pct, v.outer_pct, v.telescope_pct))

    def _check_plausibility(self, active: set[Fault], bad: set[str]) -> None:
        """IMPLAUSIBLE: the encoders against the valves (while ValveStatus is valid), the
        load cells against the model; added to ``active`` and their messages to ``bad``."""
        implausible = []
        if VALVES not in bad:
            implausible += [ENCODERS[k] for k in self.motion_check.bad]
        cells_ok = bad.isdisjoint(OUTRIGGERS)
        frozen = self.frozen_check.update(
            tuple(self.reading_n), self._model_reactions if cells_ok else None
        )
        implausible += [OUTRIGGERS[i] for i in frozen]
        for message in implausible:
            active.add(Fault(message, FaultKind.IMPLAUSIBLE))
            bad.add(message)

    def _check_valves(self, now_s: float, active: set[Fault]) -> None:
        v = self.valve
        if v is None or not self._fresh_ok(VALVES):
            return
        if v.watchdog is WatchdogState.TRIPPED:
            active.add(Fault(VALVES, FaultKind.VALVE_WATCHDOG))
        if not self.valves_follow_us:
            return
        # the valves follow a falling limit only after their reaction time: compare with
        # the highest limit of that window (kept by decide), not the latest; within the
        # latest limits is within the highest, the usual case, decided without the window
        applied = (v.slew_pct, v.inner_pct, v.outer_pct, v.telescope_pct)
        over = self._sent and _over(applied, self._sent[-1][1])
        if over:
            highest = tuple(max(col) for col in zip(*(pct for _, pct in self._sent), strict=True))
            over = _over(applied, highest)
        if not over:
            self._valve_over_since = None
            return
        if self._valve_over_since is None:
            self._valve_over_since = now_s
        if now_s - self._valve_over_since > VALVE_SLACK_S:  # over for a few frames
            active.add(Fault(VALVES, FaultKind.VALVE_MISMATCH))

    def _update_latches(
        self, active: set[Fault], now_s: float, neutral: float | None, events: list[Event]
    ) -> None:
        for fault in sorted(active):  # sorted: events in the same order in every process
            if fault not in self.latched:
                events.append(Event(now_s, "fault", f"{fault.message} {fault.kind.name}"))
            self.latched[fault] = now_s
        for fault, last_seen in list(self.latched.items()):
            if fault in active or fault.kind in _NEVER_CLEARS:
                continue
            if now_s - last_seen >= self.settings.latch_clear_valid_s and neutral is not None:
                del self.latched[fault]
                events.append(Event(now_s, "fault_cleared", f"{fault.message} {fault.kind.name}"))
