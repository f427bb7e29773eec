"""The monitor's state model: decoded frames with their times in, a snapshot out.

Pure, like the decision core: no bus, no clock, no threads. The shell (``source.py``)
decodes every frame with ``Codec.decode`` and hands it over with its time
(``MonitorState.take``); a view asks for ``snapshot(now_s)``, ``now_s`` on the same clock
as the frames. Same frames at the same times in, same snapshot out.

What it keeps is only what the bus shows (so it works against a gateway on real
hardware): the gateway's GatewayStatus pages (Wb of each channel, CoG, governing axis,
active fault kinds), GatewayLimits (the eight limits and the mode), GatewayStop (the stop
reason while its frames keep coming), the sensors' readings, and per message the age of
its last valid frame. A frame is valid when its length is the DBC's and its E2E CRC is
good (``Codec.check_e2e``, handed in); only valid frames change a value. Alive counters,
ranges and timeouts are the gateway's business: it reports what it makes of them in
GatewayStatus.Faults.

Events (mode changes, stops and their release, fault kinds appearing and clearing) are
derived from changes on the bus, in the order they were seen. A stop is active while
GatewayStop frames keep coming (the gateway sends it every cycle while a stop holds): no
frame for ``stop_timeout_s`` and the stop is over.

Units: SI inside (rad, m, N, s); percent where the network speaks percent (``_pct``);
``Snapshot.as_json`` converts at the edge (deg, kN) and names the unit in every key.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

from gateway.crane.joints import JOINTS, from_si, human_unit
from gateway.crane.params import CraneParams
from gateway.network.faults import FaultKind, kinds_from_bits
from gateway.network.messages import STATUS
from gateway.network.values import (
    DecodedFrame,
    JointReading,
    LimitsCommand,
    MessageReading,
    OperatorCommand,
    OutriggerReading,
    StopCommand,
    StopReason,
    ValveReading,
    WindReading,
    sensor_status,
)

#: GatewayStatus's signals (messages.CONTRACT has the same names; a test checks).
WB_FUSED, WB_MODEL, WB_MEASURED = "WbFused", "WbModel", "WbMeasured"
TIP_AXIS, FAULTS, MIN_REACTION = "TipAxis", "Faults", "MinReaction"
COG_X, COG_Z, PAYLOAD = "CogX", "CogZ", "PayloadMass"

#: How far back the Wb trend and the CoG trail reach.
TREND_WINDOW_S = 60.0
#: One trend point per step: the lowest Wb of each channel within it (the worst is what
#: matters), and the last CoG; 600 points a series over the window.
TREND_STEP_S = 0.1
#: Events kept for the views (the newest last).
EVENTS_KEPT = 32
#: Width of the display's warning band above the stop bound. The gateway's own ramp band
#: depends on the joint speeds and is not on the bus; Mode LIMITING says when it is in it.
WARN_BAND = 0.05


class EventKind(Enum):
    """What changed on the bus."""

    MODE = "mode"  # GatewayLimits.Mode changed (``previous`` -> ``name``)
    STOP = "stop"  # a GatewayStop appeared, or its reason changed
    STOP_RELEASED = "stop_released"  # GatewayStop frames ceased
    FAULT = "fault"  # a fault kind appeared in GatewayStatus.Faults
    FAULT_CLEARED = "fault_cleared"  # ... and cleared


@dataclass(frozen=True, slots=True)
class Event:
    """One change seen on the bus, ``t_s`` from the first frame."""

    t_s: float
    kind: EventKind
    name: str  # the mode, the stop reason or the fault kind
    previous: str | None = None  # MODE: the mode before (None for the first)


@dataclass(frozen=True, slots=True)
class MessageInfo:
    """What the model needs to know of one DBC message (built by the shell)."""

    name: str
    sender: str
    timeout_s: float  # no valid frame for longer: shown as stale
    cyclic: bool = True  # False: sent on event (GatewayStop), never stale
    required: bool = True  # False: stale only once it has been seen (an option, e.g. wind)


@dataclass(frozen=True, slots=True)
class MonitorConfig:
    """The model's fixed inputs: the DBC's messages and the crane file's contour."""

    messages: tuple[MessageInfo, ...]  # every DBC message, in frame ID order
    crane: CraneParams  # the contour: CraneParams.supports_at the measured extensions
    wb_stop: float  # the gateway's stop bound
    stop_timeout_s: float  # no GatewayStop frame for longer: the stop is over
    #: GatewayStatus signal -> the value that means "no estimate" (the DBC minimum: the
    #: gateway sends NaN as the minimum; none of these is physically reachable)
    no_value: Mapping[str, float]


@dataclass(frozen=True, slots=True)
class SensorAge:
    """One message: how long since its last valid frame (None: never seen valid)."""

    message: str
    sender: str
    age_s: float | None
    stale: bool  # a cyclic message older than its timeout (or never seen, if required)
    status: str | None  # the sender's last Status (sensors only)
    invalid: int  # frames with a wrong length or CRC so far


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Everything a view shows, at one moment. Immutable; ``as_json`` for the stream."""

    t_s: float | None  # now, from the first frame (None before any frame)
    frames: int
    invalid_frames: int
    unknown_frames: int  # IDs the DBC does not list
    wb_fused: float | None
    wb_model: float | None
    wb_measured: float | None
    wb_trend: tuple[tuple[float, float | None, float | None, float | None], ...]
    wb_stop: float
    wb_warn: float  # top of the display's warning band
    cog_m: tuple[float, float] | None  # (x, z)
    cog_trail_m: tuple[tuple[float, float], ...]
    supports_m: tuple[tuple[float, float], ...]  # the contour on the measured extensions
    tip_axis: int  # governing axis: 0 none, 1..4 = k1..k4 (k_i = S_i S_i+1)
    reactions_n: tuple[float | None, ...]  # Ry1..Ry4 from the load cells
    min_reaction_n: float | None  # the gateway's (measured channel)
    payload_kg: float | None
    joints: tuple[float | None, ...]  # JOINTS order: rad, telescope m
    operator_pct: tuple[float, ...] | None
    valve_pct: tuple[float, ...] | None
    watchdog: str | None
    wind_m_s: float | None
    limits_pct: tuple[float, ...] | None  # LimitsCommand.percentages() order
    mode: str | None
    stop: str | None  # the active stop's reason
    last_stop: tuple[float, str] | None  # (t_s, reason) of the latest stop
    faults: tuple[str, ...]  # active fault kinds, by bit
    events: tuple[Event, ...]  # the newest EVENTS_KEPT
    event_count: int  # events so far (the number of the newest)
    sensors: tuple[SensorAge, ...]

    def as_json(self) -> dict[str, Any]:
        """A JSON-able dict, units in the keys (the stream's schema: snapshot.schema.json)."""
        trend = self.wb_trend
        limits = None
        if self.limits_pct is not None:
            pct = self.limits_pct
            limits = {j: {"pos": pct[2 * i], "neg": pct[2 * i + 1]} for i, j in enumerate(JOINTS)}
        joints = {
            f"{j}_{human_unit(j)}": _r(None if v is None else from_si(j, v), 3)
            for j, v in zip(JOINTS, self.joints, strict=True)
        }
        return {
            "t_s": _r(self.t_s, 3),
            "frames": self.frames,
            "invalid_frames": self.invalid_frames,
            "unknown_frames": self.unknown_frames,
            "wb": {
                "fused": _r(self.wb_fused, 3),
                "model": _r(self.wb_model, 3),
                "measured": _r(self.wb_measured, 3),
                "stop": self.wb_stop,
                "warn": _r(self.wb_warn, 3),
            },
            "wb_trend": {
                "t_s": [_r(p[0], 2) for p in trend],
                "fused": [_r(p[1], 3) for p in trend],
                "model": [_r(p[2], 3) for p in trend],
                "measured": [_r(p[3], 3) for p in trend],
            },
            "cog_m": None if self.cog_m is None else [_r(c, 3) for c in self.cog_m],
            "cog_trail_m": [[_r(x, 3), _r(z, 3)] for x, z in self.cog_trail_m],
            "supports_m": [[_r(x, 3), _r(z, 3)] for x, z in self.supports_m],
            "governing_axis": f"k{self.tip_axis}" if self.tip_axis else None,
            "reactions_kn": [_r(None if r is None else r / 1e3, 2) for r in self.reactions_n],
            "min_reaction_kn": _r(
                None if self.min_reaction_n is None else self.min_reaction_n / 1e3, 2
            ),
            "payload_kg": _r(self.payload_kg, 0),
            "joints": joints,
            "operator_pct": None if self.operator_pct is None else list(self.operator_pct),
            "valve_pct": None if self.valve_pct is None else list(self.valve_pct),
            "watchdog": self.watchdog,
            "wind_m_s": _r(self.wind_m_s, 2),
            "limits_pct": limits,
            "mode": self.mode,
            "stop": self.stop,
            "last_stop": None
            if self.last_stop is None
            else {"t_s": _r(self.last_stop[0], 3), "reason": self.last_stop[1]},
            "faults": list(self.faults),
            "events": [
                {"t_s": _r(e.t_s, 3), "kind": e.kind.value, "name": e.name, "previous": e.previous}
                for e in self.events
            ],
            "event_count": self.event_count,
            "sensors": [
                {
                    "message": s.message,
                    "sender": s.sender,
                    "age_s": _r(s.age_s, 3),
                    "stale": s.stale,
                    "status": s.status,
                    "invalid": s.invalid,
                }
                for s in self.sensors
            ],
        }


def _r(value: float | None, digits: int) -> float | None:
    """Rounded to the signal's resolution for the stream (None and NaN stay None)."""
    if value is None or math.isnan(value):
        return None
    return round(value, digits)


class _Channel:
    """Per message: last valid frame time, the sender's Status, invalid frame count."""

    __slots__ = ("info", "invalid", "last_s", "status")

    def __init__(self, info: MessageInfo) -> None:
        self.info = info
        self.last_s: float | None = None
        self.status: str | None = None
        self.invalid = 0


class MonitorState:
    """Folds decoded frames into what the monitor shows (see the module docstring)."""

    def __init__(self, config: MonitorConfig, check_e2e: Callable[[str, bytes], bool]) -> None:
        self.config = config
        self._check = check_e2e
        self._channels = {m.name: _Channel(m) for m in config.messages}
        self._t0: float | None = None
        self._last_t: float | None = None
        self.frames = self.invalid_frames = self.unknown_frames = 0
        self._status: dict[str, float | None] = dict.fromkeys(
            (WB_FUSED, WB_MODEL, WB_MEASURED, MIN_REACTION, COG_X, COG_Z, PAYLOAD)
        )
        self._tip_axis = 0
        self._faults: frozenset[FaultKind] = frozenset()
        self._trend: deque[list[Any]] = deque(maxlen=round(TREND_WINDOW_S / TREND_STEP_S) + 1)
        self._trail: deque[list[Any]] = deque(maxlen=round(TREND_WINDOW_S / TREND_STEP_S) + 1)
        self._reactions: list[float | None] = [None] * 4
        self._extensions: list[float | None] = [None] * 4
        self._joints: dict[str, float | None] = dict.fromkeys(JOINTS)
        self._operator: tuple[float, ...] | None = None
        self._valve: tuple[float, ...] | None = None
        self._watchdog: str | None = None
        self._wind: float | None = None
        self._limits: tuple[float, ...] | None = None
        self._mode: str | None = None
        self._stop: StopReason | None = None  # the active stop
        self._stop_frame_s = -math.inf  # its latest frame
        self._last_stop: tuple[float, str] | None = None
        self._events: deque[Event] = deque(maxlen=EVENTS_KEPT)
        self._event_count = 0

    # --- frames in -------------------------------------------------------------------------

    def take(self, frame: DecodedFrame, t_s: float) -> None:
        """One received frame at ``t_s`` (s, on the clock ``snapshot`` is asked on)."""
        if self._t0 is None:
            self._t0 = t_s
        self._last_t = t_s
        self.frames += 1
        if self._stop is not None and t_s - self._stop_frame_s > self.config.stop_timeout_s:
            self._event(t_s, EventKind.STOP_RELEASED, self._stop.name)
            self._stop = None
        name = frame.message
        channel = self._channels.get(name) if name is not None else None
        if channel is None or name is None:
            self.unknown_frames += 1
            return
        if not self._check(name, frame.data):
            channel.invalid += 1
            self.invalid_frames += 1
            return
        channel.last_s = t_s
        if frame.status is not None:  # sensors only: the gateway's messages carry none
            channel.status = sensor_status(frame.status).name
        reading = frame.reading
        if reading is None:  # valid CRC, undecodable content (e.g. an undefined enum)
            return
        if isinstance(reading, OutriggerReading):
            self._reactions[reading.support] = reading.reaction_n
            self._extensions[reading.support] = reading.extension_m
        elif isinstance(reading, JointReading):
            self._joints[reading.joint] = reading.value
        elif isinstance(reading, MessageReading):
            if reading.message == STATUS:
                self._take_status(dict(reading.signals), t_s)
        elif isinstance(reading, LimitsCommand):
            self._limits = reading.percentages()
            mode = reading.mode.name
            if mode != self._mode:
                self._event(t_s, EventKind.MODE, mode, self._mode)
                self._mode = mode
        elif isinstance(reading, StopCommand):
            self._take_stop(reading.reason, t_s)
        elif isinstance(reading, ValveReading):
            self._valve = tuple(reading[:4])
            self._watchdog = reading.watchdog.name
        elif isinstance(reading, OperatorCommand):
            self._operator = tuple(reading)
        elif isinstance(reading, WindReading):
            self._wind = reading.speed_m_s

    def _take_status(self, signals: dict[str, Any], t_s: float) -> None:
        no_value = self.config.no_value
        for key in self._status:
            if key in signals:
                value = float(signals[key])
                self._status[key] = None if value == no_value.get(key) else value
        if WB_FUSED in signals:  # page 0, DECISION
            self._tip_axis = int(signals.get(TIP_AXIS, 0))
            self._take_faults(kinds_from_bits(int(signals.get(FAULTS, 0))), t_s)
            self._trend_point(t_s, 1, self._status[WB_FUSED])
        if WB_MODEL in signals:  # page 1, CHANNELS
            self._trend_point(t_s, 2, self._status[WB_MODEL])
            self._trend_point(t_s, 3, self._status[WB_MEASURED])
        if COG_X in signals:  # page 2, GEOMETRY
            x, z = self._status[COG_X], self._status[COG_Z]
            if x is not None and z is not None:
                step = math.floor(t_s / TREND_STEP_S)
                if self._trail and self._trail[-1][0] == step:
                    self._trail[-1][1:] = [x, z]
                else:
                    self._trail.append([step, x, z])

    def _trend_point(self, t_s: float, column: int, value: float | None) -> None:
        step = math.floor(t_s / TREND_STEP_S)
        if not self._trend or self._trend[-1][0] != step:
            self._trend.append([step, None, None, None])
        point = self._trend[-1]
        if value is not None and (point[column] is None or value < point[column]):
            point[column] = value

    def _take_faults(self, kinds: frozenset[FaultKind], t_s: float) -> None:
        if kinds == self._faults:
            return
        for kind in sorted(kinds - self._faults):
            self._event(t_s, EventKind.FAULT, kind.name)
        for kind in sorted(self._faults - kinds):
            self._event(t_s, EventKind.FAULT_CLEARED, kind.name)
        self._faults = kinds

    def _take_stop(self, reason: StopReason, t_s: float) -> None:
        if reason == StopReason.NONE:  # never sent while a stop is active
            return
        if reason != self._stop:
            self._event(t_s, EventKind.STOP, reason.name)
            self._stop = reason
            self._last_stop = (t_s, reason.name)
        self._stop_frame_s = t_s

    def _event(self, t_s: float, kind: EventKind, name: str, previous: str | None = None) -> None:
        self._events.append(Event(t_s - (self._t0 or 0.0), kind, name, previous))
        self._event_count += 1

    # --- snapshot out ------------------------------------------------------------------------

    def snapshot(self, now_s: float) -> Snapshot:
        """What the views show at ``now_s`` (ages and the stop's activity depend on it)."""
        t0 = self._t0
        rel = 0.0 if t0 is None else t0
        sensors = []
        for ch in self._channels.values():
            info = ch.info
            age = None if ch.last_s is None else max(0.0, now_s - ch.last_s)
            if not info.cyclic:
                stale = False
            else:
                stale = info.required if age is None else age > info.timeout_s
            sensors.append(
                SensorAge(ch.info.name, ch.info.sender, age, stale, ch.status, ch.invalid)
            )
        stop_active = (
            self._stop is not None and now_s - self._stop_frame_s <= self.config.stop_timeout_s
        )
        last_stop = self._last_stop
        if last_stop is not None:
            last_stop = (last_stop[0] - rel, last_stop[1])
        s = self._status
        x, z, min_reaction = s[COG_X], s[COG_Z], s[MIN_REACTION]
        cog = None if x is None or z is None else (x, z)
        return Snapshot(
            t_s=None if t0 is None else now_s - t0,
            frames=self.frames,
            invalid_frames=self.invalid_frames,
            unknown_frames=self.unknown_frames,
            wb_fused=s[WB_FUSED],
            wb_model=s[WB_MODEL],
            wb_measured=s[WB_MEASURED],
            wb_trend=tuple(
                (p[0] * TREND_STEP_S - rel, p[1], p[2], p[3])
                for p in self._trend
                if p[0] * TREND_STEP_S >= now_s - TREND_WINDOW_S
            ),
            wb_stop=self.config.wb_stop,
            wb_warn=self.config.wb_stop + WARN_BAND,
            cog_m=cog,
            cog_trail_m=tuple(
                (p[1], p[2]) for p in self._trail if p[0] * TREND_STEP_S >= now_s - TREND_WINDOW_S
            ),
            supports_m=self.config.crane.supports_at(tuple(self._extensions)),
            tip_axis=self._tip_axis,
            reactions_n=tuple(self._reactions),
            min_reaction_n=None if min_reaction is None else min_reaction * 1e3,
            payload_kg=s[PAYLOAD],
            joints=tuple(self._joints[j] for j in JOINTS),
            operator_pct=self._operator,
            valve_pct=self._valve,
            watchdog=self._watchdog,
            wind_m_s=self._wind,
            limits_pct=self._limits,
            mode=self._mode,
            stop=self._stop.name if stop_active and self._stop is not None else None,
            last_stop=last_stop,
            faults=tuple(k.name for k in sorted(self._faults)),
            events=tuple(self._events),
            event_count=self._event_count,
            sensors=tuple(sensors),
        )
