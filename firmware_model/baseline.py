"""A baseline limiter that thresholds the measured Wb only: what the gateway is measured
against in the scenario suite (``tools/suite.py``, docs/suite.md).

It stands for the classic loader-crane overload / stability protection: no crane model,
no encoders, no look-ahead, no per-direction analysis. It has the same interface as
``gateway.core.decide.GatewayCore`` (``receive``, ``decide``, ``shutdown``, ``fail_safe``; built
as ``BaselineLimiter(model, tables)``), so ``firmware_model.gateway_node.GatewayNode``
drives it and sends its ``Decision`` objects unchanged (``simulate(...,
gateway_core=BaselineLimiter)``).

Theory of operation
-------------------
1. Validation: the same ``gateway.network.validation`` receive checks over the same network
   tables as the core (E2E CRC, alive counter, length, range, Status, freshness, bus
   timeout). Only the inputs it uses can latch a fault: the four load cells, the
   operator remote (for "levers neutral") and the bus as a whole. The joint encoders,
   the anemometer and the valve controller's status are validated and then ignored.
2. Wb_measured from the load cells only (eq. 5.1, ``gateway.core.fusion.measured_wb``), with
   the parameter set's constant k2 (no wind, no motion speed: it knows neither), on the
   reactions low-passed with the core's ``reaction_tau_s``.
3. Trip: when Wb_measured falls below ``trip_wb`` (default the gateway's own stop bound,
   ``wb_stop`` = 0, the paper's lower limit of safe operation) the moment-increasing
   functions of a knuckle-boom loader crane are cut to 0 %, the way classic overload
   protection dumps those valve sections: boom down (inner and outer arm, the coordinate
   falling), telescope out, and slewing either way (it cannot tell which way is safer).
   Boom up and telescope in stay at 100 % so the operator can get out. The cut holds
   until Wb_measured is back above ``trip_wb + hysteresis`` (default 0.01). No
   GatewayStop for a trip: classic protection cuts functions, it does not halt the crane.
4. Faults: a latched load-cell fault cuts the same functions, leaves boom up / telescope
   in at ``fault_creep_pct`` (20 %) and sends GatewayStop(FAULT) once; a whole-bus
   timeout stops everything; an operator-remote fault changes nothing (the valves treat a
   bad request as neutral). A latch clears as in the core: its input valid for
   ``latch_clear_valid_s`` and the levers neutral at that moment. Until all four load
   cells have given a reading the limiter is in FAULT with everything at 0.

Which directions "increase the moment" is a fixed table (``CUT``), true for a knuckle
boom working above the horizontal (the paper's task): raising an arm or retracting the
telescope brings the load in. It is the baseline's honest weakness, as are the missing
look-ahead (it reacts only once the measured Wb is already at the bound, so the crane
coasts on through the valves' reaction time) and the blocked slew (a task that needs to
slew on through a low-Wb stretch is given up even where it would have stayed stable).
"""

from __future__ import annotations

import math

from gateway.core.fusion import low_pass, measured_wb, payload_from_total
from gateway.core.latches import (
    Decision,
    Event,
    Latches,
    levers_neutral,
    next_mode,
    terminal_decision,
)
from gateway.core.limits import ALL_ZERO, DIRECTIONS, limits_command
from gateway.crane.params import GatewaySettings
from gateway.crane.stability import CraneModel
from gateway.network.faults import BUS, INTERNAL, Fault, FaultKind
from gateway.network.messages import OPERATOR, OUTRIGGERS
from gateway.network.validation import (
    NetworkTables,
    active_faults,
    check_timeouts,
    new_state,
    on_frame,
)
from gateway.network.values import (
    Mode,
    OperatorCommand,
    OutriggerReading,
    StatusReport,
    StopCommand,
    StopReason,
)

#: The inputs whose faults the baseline latches (it ignores everything else).
USED = frozenset([*OUTRIGGERS, OPERATOR, BUS])

#: (joint, direction) cut when tripped: boom down, telescope out, slew either way.
CUT = frozenset({("slew", 1), ("slew", -1), ("inner", -1), ("outer", -1), ("telescope", 1)})
#: (joint, direction) always left to the operator: boom up, telescope in.
ALLOWED = frozenset(DIRECTIONS) - CUT

DEFAULT_TRIP_WB = 0.0  # the gateway's stop bound (paper: Wb = 0)
DEFAULT_HYSTERESIS = 0.01  # the cut lifts when Wb_measured is this much above the trip


class BaselineLimiter:
    """A threshold on the measured Wb (see the module docstring). No I/O, no clock."""

    def __init__(
        self,
        model: CraneModel,
        tables: NetworkTables,
        settings: GatewaySettings | None = None,
        *,
        trip_wb: float = DEFAULT_TRIP_WB,
        hysteresis: float = DEFAULT_HYSTERESIS,
    ) -> None:
        self.params = model.params
        self.self_mass_kg = model.self_mass_kg
        self.settings = s = settings or model.params.gateway
        self.trip_wb = trip_wb
        self.hysteresis = hysteresis
        self.validator = new_state(tables)
        self.reaction_n: list[float | None] = [None] * 4
        self.reaction_time: list[float | None] = [None] * 4
        self.operator: OperatorCommand | None = None
        self.tripped = False
        self.latches = Latches(s.latch_clear_valid_s, s.stop_release_neutral_s)
        self._fresh: set[str] = set()
        self._mode = Mode.FAULT

    # -- input --------------------------------------------------------------------------

    def receive(self, frame, now_s: float) -> bool:
        """Validate and take one decoded frame; True when all four load cells have a
        fresh reading since the last decision."""
        reading, _ = on_frame(self.validator, frame, now_s)
        if isinstance(reading, OutriggerReading):
            i = reading.support
            last, t = self.reaction_n[i], self.reaction_time[i]
            if last is None or t is None:
                self.reaction_n[i] = reading.reaction_n
            else:
                tau_s = self.settings.reaction_tau_s
                self.reaction_n[i] = low_pass(last, reading.reaction_n, now_s - t, tau_s)
            self.reaction_time[i] = now_s
            self._fresh.add(frame.message)
            return self._fresh.issuperset(OUTRIGGERS)
        if isinstance(reading, OperatorCommand):
            self.operator = reading
        return False

    # -- decision -----------------------------------------------------------------------

    def decide(self, now_s: float) -> Decision:
        s = self.settings
        latches = self.latches
        events: list[Event] = []
        self._fresh.clear()
        check_timeouts(self.validator, now_s)
        everything = active_faults(self.validator)
        active = latches.coming_up((f for f in everything if f.message in USED), now_s)
        remote_ok = not any(f.message == OPERATOR for f in everything)
        # without a valid remote never neutral: it has no encoders to see the crane stand
        op = self.operator
        latches.neutral(now_s, remote_ok and op is not None and levers_neutral(op))

        cells_ok = None not in self.reaction_n and not any(f.message in OUTRIGGERS for f in active)
        wb = min_reaction = total = math.nan
        if None not in self.reaction_n:
            reactions = tuple(float(r) for r in self.reaction_n)  # type: ignore[arg-type]
            wb, total = measured_wb(reactions, self.params.k1, self.params.k2)
            min_reaction = min(reactions)
        if cells_ok:
            if wb < self.trip_wb:
                self.tripped = True
            elif wb > self.trip_wb + self.hysteresis:
                self.tripped = False

        latches.update_faults(active, now_s, events)  # as the core's
        cell_fault = any(f.message in OUTRIGGERS for f in latches.faults)
        all_stop = any(f.message == BUS for f in latches.faults) or math.isnan(wb)
        stopping = frozenset(f for f in latches.faults if f.message != OPERATOR)
        new_fault = latches.new_stopping_fault(stopping)
        latches.stop(StopReason.FAULT if new_fault else None, now_s, events)

        if latches.stop_reason is not None or all_stop:
            shares = ALL_ZERO
        elif cell_fault:
            creep = s.fault_creep_pct / 100.0
            shares = tuple(creep if key in ALLOWED else 0.0 for key in DIRECTIONS)
        elif self.tripped:
            shares = tuple(1.0 if key in ALLOWED else 0.0 for key in DIRECTIONS)
        else:
            shares = (1.0,) * len(DIRECTIONS)
        faulted = bool(latches.faults) or all_stop
        stopped = latches.stop_reason is not None
        mode = self._mode = next_mode(self._mode, faulted, stopped, min(shares), now_s, events)
        payload = payload_from_total(total, self.self_mass_kg) if total == total else 0.0
        status = StatusReport(
            wb_model=math.nan,
            wb_measured=wb,
            wb_fused=wb,
            min_reaction_n=min_reaction,
            tip_axis=0,
            cog_x_m=math.nan,
            cog_z_m=math.nan,
            payload_kg=payload,
            faults=frozenset(f.kind for f in latches.faults),
        )
        reason = latches.stop_reason
        return Decision(
            now_s,
            mode,
            limits_command(shares, mode),
            StopCommand(reason) if reason is not None else None,
            status,
            frozenset(latches.faults),
            tuple(events),
            wb,
            tuple(math.nan if r is None else r for r in self.reaction_n),
        )

    def shutdown(self, now_s: float) -> Decision:
        """The final decision of a stopping service: all zero, GatewayStop(SHUTDOWN)."""
        return self._terminal(now_s, StopReason.SHUTDOWN, Mode.STOP)

    def fail_safe(self, now_s: float) -> Decision:
        """What to send when the shell caught an unexpected error: all zero, FAULT."""
        self.latches.faults[Fault(INTERNAL, FaultKind.INTERNAL)] = now_s
        return self._terminal(now_s, StopReason.FAULT, Mode.FAULT)

    def _terminal(self, now_s: float, reason: StopReason, mode: Mode) -> Decision:
        self.latches.stop_reason = reason
        return terminal_decision(now_s, reason, mode, self.latches.faults, 0.0)
