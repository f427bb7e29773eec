"""The hydraulic valve controller: the operator's requests within the gateway's limits.

Per joint, every control period: applied = the request, cut to the GatewayLimits limit of
the requested direction (a request of +80 % under a PosLimit of 30 % gives +30 %; the
other direction is not touched). The hydraulics follow the commanded value after a dead
time and with a ramp (``ValveConfig``: 0.15 s, 0.2 s for a full 0 -> 100 % change). A
stop from full speed thus travels as far as 0.15 + 0.2 / 2 = 0.25 s at full speed, well
inside the gateway's look-ahead horizon (``valve_reaction_s``, 0.35 s), which must also
cover the sensors' lag and one decision period.

Watchdog (``ValveStatus.Watchdog``):

* INIT: no valid GatewayLimits yet, all stopped.
* ACTIVE: a *valid* GatewayLimits (E2E CRC correct, limits within 0..100 %, and an alive
  counter that advanced) within ``watchdog_timeout_s`` (5 GatewayLimits cycles of the DBC:
  50 ms). A gateway that
  died or stalled while the kernel repeats its last frame sends a frozen counter: no
  longer valid, so the crane stops.
* TRIPPED: the timeout expired: all stopped, at the instant the timer runs out.
* STOPPED: GatewayStop frames (CRC correct) are arriving (fresh within
  ``stop_timeout_s``, 5 GatewayStop cycles): all stopped, and after they end, until a
  GatewayLimits arrives.

From INIT and TRIPPED the controller re-arms only with valid limits *and* every lever
neutral (no unexpected restart with a lever held over). An OperatorRequest older than
``request_timeout_s`` (5 of its cycles; or with a bad CRC or frozen counter) counts as all
levers neutral. Every timeout is so many cycles of the DBC the node is given, so a profile
with longer cycles (the VM's, tools/vcanvm/profile.py) scales the watchdog with the gateway.

Without a gateway (``gateway_fitted=False``, the open-loop bench: "no gateway fitted") the
watchdog is off, always ACTIVE, and requests pass unlimited.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from firmware_model.injection import Sender
from firmware_model.node import TIME_EPS_S, Cycle
from gateway.network.codec import Codec
from gateway.network.messages import LIMITS, OPERATOR, STOP, VALVES
from gateway.network.values import (
    LimitsCommand,
    OperatorCommand,
    RawFrame,
    StopCommand,
    WatchdogState,
)
from gateway.study.scenario import FaultInjection


@dataclass(frozen=True)
class ValveConfig:
    dead_time_s: float = 0.15  # command -> the spool starts to move
    ramp_s: float = 0.2  # a full 0 -> 100 % change of the applied speed takes this long
    control_period_s: float = 0.005
    # timeouts in cycles of the message (its GenMsgCycleTime in the DBC)
    watchdog_cycles: float = 5  # GatewayLimits: valid limits at least this recent
    stop_cycles: float = 5  # GatewayStop counts as ended after this without a frame
    request_cycles: float = 5  # OperatorRequest: older counts as levers neutral
    neutral_pct: float = 2.0  # a lever within this counts as neutral (re-arm)


class ValveController:
    """The valve controller node (DBC node ValveController); also the crane's actuators."""

    name = "ValveController"

    def __init__(
        self,
        codec: Codec,
        *,
        gateway_fitted: bool = True,
        faults: Sequence[FaultInjection] = (),
        config: ValveConfig | None = None,
        phase_s: float = 0.0,
    ) -> None:
        self.codec = codec
        self.config = config or ValveConfig()
        self.gateway_fitted = gateway_fitted
        self.sender = Sender(codec, VALVES, faults)
        self._status_cycle = Cycle(self.sender.cycle_s, phase_s)
        self._control = Cycle(self.config.control_period_s, phase_s)
        cycle_s = {name: codec.database.get_message_by_name(name).cycle_time / 1000.0
                   for name in (LIMITS, STOP, OPERATOR)}  # fmt: skip
        self.watchdog_timeout_s = self.config.watchdog_cycles * cycle_s[LIMITS]
        self.stop_timeout_s = self.config.stop_cycles * cycle_s[STOP]
        self.request_timeout_s = self.config.request_cycles * cycle_s[OPERATOR]
        self._id_limits = codec.frame_id(LIMITS)
        self._id_stop = codec.frame_id(STOP)
        self._id_request = codec.frame_id(OPERATOR)
        self.rx_ids = frozenset({self._id_limits, self._id_stop, self._id_request})
        self.watchdog = WatchdogState.INIT if gateway_fitted else WatchdogState.ACTIVE
        self.limits = (0.0,) * 8 if gateway_fitted else (100.0,) * 8  # pos, neg per joint
        self._limits_s: float | None = None
        self._limits_counter: int | None = None
        self._stop_s: float | None = None
        self.request = (0.0, 0.0, 0.0, 0.0)
        self._request_s: float | None = None
        self._request_counter: int | None = None
        self.commanded = (0.0, 0.0, 0.0, 0.0)
        # the hydraulics: output follows the command after the dead time, ramped
        self.output = [0.0, 0.0, 0.0, 0.0]
        self._target = (0.0, 0.0, 0.0, 0.0)
        self._steady = True  # the output is at its target
        self._pending: deque[tuple[float, tuple[float, float, float, float]]] = deque()
        self._t = 0.0
        self._rate = 100.0 / self.config.ramp_s if self.config.ramp_s > 0 else math.inf
        self.events: list[tuple[float, str]] = []  # (t, "OLD->NEW") watchdog transitions
        self.rejected = {LIMITS: 0, STOP: 0, OPERATOR: 0}

    # -- bus side ----------------------------------------------------------------------------

    def next_due_s(self) -> float:
        due = min(self._status_cycle.next_s, self._control.next_s)
        if (
            self.gateway_fitted
            and self.watchdog is WatchdogState.ACTIVE
            and self._limits_s is not None
        ):
            due = min(due, self._limits_s + self.watchdog_timeout_s + TIME_EPS_S)
        return due

    def on_frame(self, frame: RawFrame, t_s: float) -> tuple:
        fid = frame.arbitration_id
        if fid == self._id_request:
            self._take_request(frame, t_s)
        elif not self.gateway_fitted:
            return ()
        elif fid == self._id_limits:
            self._take_limits(frame, t_s)
        elif fid == self._id_stop:
            if self.codec.check_e2e(STOP, frame.data) and isinstance(
                self.codec.decode(fid, frame.data).reading, StopCommand
            ):
                self._stop_s = t_s
                self._control_step(t_s)  # a stop acts at once, not at the next tick
            else:
                self.rejected[STOP] += 1
        return ()

    def _take_limits(self, frame: RawFrame, t_s: float) -> None:
        decoded = self.codec.decode(frame.arbitration_id, frame.data)
        cmd = decoded.reading
        valid = (
            isinstance(cmd, LimitsCommand)
            and self.codec.check_e2e(LIMITS, frame.data)
            and decoded.counter != self._limits_counter
        )
        if valid:
            values = cmd.percentages()
            valid = all(0.0 <= v <= 100.0 for v in values)
        if not valid:
            self.rejected[LIMITS] += 1
            return
        self.limits = values
        self._limits_s = t_s
        self._limits_counter = decoded.counter

    def _take_request(self, frame: RawFrame, t_s: float) -> None:
        decoded = self.codec.decode(frame.arbitration_id, frame.data)
        cmd = decoded.reading
        valid = (
            isinstance(cmd, OperatorCommand)
            and self.codec.check_e2e(OPERATOR, frame.data)
            and decoded.counter != self._request_counter
        )
        if valid:
            values = (cmd.slew_pct, cmd.inner_pct, cmd.outer_pct, cmd.telescope_pct)
            valid = all(-100.0 <= v <= 100.0 for v in values)
        if not valid:
            self.rejected[OPERATOR] += 1
            return
        self.request = values
        self._request_s = t_s
        self._request_counter = decoded.counter

    def step(self, t_s: float) -> list[RawFrame]:
        self._control_step(t_s)  # a control tick, the status cycle or the watchdog timer
        if self._control.is_due(t_s):
            self._control.advance(t_s)
        frames = []
        if self._status_cycle.is_due(t_s):
            self._status_cycle.advance(t_s)
            frame = self.sender.emit(t_s, self._status_signals())
            if frame is not None:
                frames.append(frame)
        return frames

    def _status_signals(self) -> dict[str, float]:
        out = [max(-100, min(100, round(v))) for v in self.output]
        return {
            "Watchdog": int(self.watchdog),
            "SlewApplied": out[0],
            "InnerBoomApplied": out[1],
            "OuterBoomApplied": out[2],
            "TelescopeApplied": out[3],
        }

    # -- control -----------------------------------------------------------------------------

    def _levers(self, t_s: float) -> tuple[float, float, float, float]:
        if self._request_s is None or t_s - self._request_s > self.request_timeout_s:
            return (0.0, 0.0, 0.0, 0.0)
        return self.request

    def _control_step(self, t_s: float) -> None:
        cfg = self.config
        levers = self._levers(t_s)
        if self.gateway_fitted:
            self._update_watchdog(t_s, levers)
        if self.watchdog is WatchdogState.ACTIVE:
            lim = self.limits
            cmd = tuple(
                min(r, lim[2 * i]) if r > 0 else -min(-r, lim[2 * i + 1]) if r < 0 else 0.0
                for i, r in enumerate(levers)
            )
        else:
            cmd = (0.0, 0.0, 0.0, 0.0)
        if cmd != self.commanded:
            self.commanded = cmd
            self._pending.append((t_s + cfg.dead_time_s, cmd))

    def _update_watchdog(self, t_s: float, levers: tuple[float, ...]) -> None:
        cfg = self.config
        old = self.watchdog
        limits_fresh = self._limits_s is not None and t_s - self._limits_s < self.watchdog_timeout_s
        stop_fresh = self._stop_s is not None and t_s - self._stop_s <= self.stop_timeout_s
        neutral = all(abs(v) < cfg.neutral_pct for v in levers)
        new = old
        if stop_fresh:
            new = WatchdogState.STOPPED
        elif old is WatchdogState.STOPPED:
            ended = self._stop_s + self.stop_timeout_s  # type: ignore[operator]
            if limits_fresh and self._limits_s > ended:  # type: ignore[operator]
                new = WatchdogState.ACTIVE
            elif not limits_fresh:
                new = WatchdogState.TRIPPED
        elif not limits_fresh:
            if old is WatchdogState.ACTIVE:
                new = WatchdogState.TRIPPED
        elif old in (WatchdogState.INIT, WatchdogState.TRIPPED) and neutral:
            new = WatchdogState.ACTIVE
        if new is not old:
            self.watchdog = new
            self.events.append((t_s, f"{old.name}->{new.name}"))

    # -- the hydraulics (the crane calls this) -------------------------------------------------

    def advance(self, t_s: float) -> tuple[float, float, float, float]:
        """Integral of the applied speed (% x s) per joint from the last call to ``t_s``."""
        acc = [0.0, 0.0, 0.0, 0.0]
        pending = self._pending
        while pending and pending[0][0] <= t_s:
            t_eff, target = pending.popleft()
            self._integrate(t_eff, acc)
            self._target = target
            self._steady = False
        self._integrate(t_s, acc)
        return (acc[0], acc[1], acc[2], acc[3])

    def _integrate(self, t1: float, acc: list[float]) -> None:
        dt = t1 - self._t
        if dt <= 0.0:
            return
        out, target, rate = self.output, self._target, self._rate
        if self._steady:
            for j in range(4):
                acc[j] += out[j] * dt
            self._t = t1
            return
        for j in range(4):
            o, g = out[j], target[j]
            if o == g:
                acc[j] += o * dt
                continue
            reach = abs(g - o) / rate
            if reach >= dt:
                o1 = o + math.copysign(rate * dt, g - o)
                acc[j] += 0.5 * (o + o1) * dt
                out[j] = o1
            else:
                acc[j] += 0.5 * (o + g) * reach + g * (dt - reach)
                out[j] = g
        self._t = t1
        self._steady = (
            out[0] == target[0]
            and out[1] == target[1]
            and (out[2] == target[2] and out[3] == target[3])
        )
