"""What every decision core on the crane's bus shares: its decisions and events, and what
it latches between them (the faults, the stop). Pure (time is an argument).

Two cores use one implementation: the gateway's (gateway/core/decide.py) and the
bench's baseline limiter (firmware_model/baseline.py). The rules:

* a fault is latched when it is active; it clears once its input has had no fault for
  ``clear_s`` *and* the operator's levers are neutral at that moment; some kinds never
  clear (a restart does);
* a stop starts on a request and holds until the levers have been neutral for
  ``release_s`` after it began; a request in the decision that releases one starts the
  next;
* the mode the limits go out in: FAULT over STOP over LIMITING (a share below 1) over
  NORMAL;
* in the first ``STARTUP_GRACE_S`` the nodes are still coming up: a missing input is no
  fault yet.

Events come in the same order in every process (faults sorted), so a log analysed
anywhere gives the same events.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from enum import Enum
from typing import Protocol

from gateway.network.faults import Fault, FaultKind
from gateway.network.values import (
    DecodedFrame,
    LimitsCommand,
    Mode,
    OperatorCommand,
    StatusReport,
    StopCommand,
    StopReason,
)

#: Missing inputs are not latched as faults in the first second (the nodes coming up).
STARTUP_GRACE_S = 1.0
#: A lever within +-2 % counts as neutral.
NEUTRAL_PCT = 2.0
_COMING_UP = (FaultKind.TIMEOUT, FaultKind.BUS_TIMEOUT)


class EventKind(Enum):
    """What an ``Event`` says happened (its value: the word in logs and the recorder)."""

    MODE = "mode"  # the mode changed (``previous`` -> ``mode``)
    FAULT = "fault"  # a fault was latched (``fault``)
    FAULT_CLEARED = "fault_cleared"  # a latched fault cleared (``fault``)
    STOP = "stop"  # a stop began (``reason``): GatewayStop goes out at once
    STOP_RELEASED = "stop_released"  # a stop was released (``reason``)


@dataclass(frozen=True, slots=True)
class Event:
    """Something a person or the data recorder wants to know about, at time ``t_s``."""

    t_s: float
    kind: EventKind
    fault: Fault | None = None  # FAULT, FAULT_CLEARED
    reason: StopReason | None = None  # STOP, STOP_RELEASED
    mode: Mode | None = None  # MODE: the mode entered
    previous: Mode | None = None  # MODE: the mode left

    @property
    def detail(self) -> str:
        """The event in words: "OLD->NEW", "MESSAGE KIND" or the stop reason."""
        if self.fault is not None:
            return f"{self.fault.message} {self.fault.kind.name}"
        if self.reason is not None:
            return self.reason.name
        if self.mode is not None and self.previous is not None:
            return f"{self.previous.name}->{self.mode.name}"
        return ""


@dataclass(frozen=True, slots=True)
class Decision:
    """One decision. The shell puts ``limits`` and ``status`` into its cyclic tasks, sends
    GatewayStop at once when a STOP event appears, and cyclically while ``stop`` is set."""

    t_s: float
    mode: Mode
    limits: LimitsCommand
    stop: StopCommand | None
    status: StatusReport
    faults: frozenset[Fault]
    events: tuple[Event, ...]
    wb_ahead: float  # fused Wb expected after one reaction time at the measured speeds
    # the four support reactions the decision rests on (N; NaN where none is known)
    reactions_n: tuple[float, ...] = (math.nan,) * 4

    @property
    def starts_stop(self) -> bool:
        """Whether a stop began with this decision (GatewayStop at once)."""
        return any(e.kind is EventKind.STOP for e in self.events)


class DecisionCore(Protocol):
    """What a shell (the service, analyze, the bench's gateway node) needs of a decision
    core: the gateway's, or the baseline limiter."""

    def receive(self, frame: DecodedFrame, now_s: float) -> bool: ...
    def decide(self, now_s: float) -> Decision: ...
    def shutdown(self, now_s: float) -> Decision: ...
    def fail_safe(self, now_s: float) -> Decision: ...


def unknown_status(payload_kg: float, faults: Iterable[Fault]) -> StatusReport:
    """GatewayStatus with nothing estimated (NaN: the codec sends each at its minimum)."""
    nan = math.nan
    kinds = frozenset(f.kind for f in faults)
    return StatusReport(nan, nan, nan, nan, 0, nan, nan, payload_kg, kinds)


def terminal_decision(
    now_s: float, reason: StopReason, mode: Mode, faults: Iterable[Fault], payload_kg: float
) -> Decision:
    """All zero and a stop (a service shutting down, or after an internal error)."""
    latched = frozenset(faults)
    return Decision(
        now_s,
        mode,
        LimitsCommand.of((0.0,) * 8, mode),
        StopCommand(reason),
        unknown_status(payload_kg, latched),
        latched,
        (Event(now_s, EventKind.STOP, reason=reason),),
        math.nan,
    )


def levers_neutral(op: OperatorCommand) -> bool:
    """Every lever of ``op`` within ``NEUTRAL_PCT``."""
    return (
        max(abs(op.slew_pct), abs(op.inner_pct), abs(op.outer_pct), abs(op.telescope_pct))
        < NEUTRAL_PCT
    )


def next_mode(
    previous: Mode,
    faulted: bool,
    stopped: bool,
    min_share: float,
    now_s: float,
    events: list[Event],
) -> Mode:
    """The mode the limits go out in (module docstring), with a MODE event when it
    changes; ``min_share``: the lowest allowed share of any direction."""
    if faulted:
        mode = Mode.FAULT
    elif stopped:
        mode = Mode.STOP
    elif min_share < 1.0:
        mode = Mode.LIMITING
    else:
        mode = Mode.NORMAL
    if mode is not previous:
        events.append(Event(now_s, EventKind.MODE, mode=mode, previous=previous))
    return mode


class Latches:
    """The latched faults and the stop of one core (module docstring), and since when the
    levers are neutral. Explicit small state, owned by the core; no clock."""

    def __init__(
        self, clear_s: float, release_s: float, never_clear: frozenset[FaultKind] = frozenset()
    ) -> None:
        self.clear_s, self.release_s, self.never_clear = clear_s, release_s, never_clear
        self.faults: dict[Fault, float] = {}  # latched fault -> when it was last active
        self.stop_reason: StopReason | None = None
        self._stop_since = 0.0
        self._stopped_for: frozenset[Fault] = frozenset()  # faults whose stop was sent
        self._neutral_since: float | None = None
        self._started_s: float | None = None

    def coming_up(self, active: Iterable[Fault], now_s: float) -> set[Fault]:
        """``active`` without what is only missing while the nodes come up."""
        if self._started_s is None:
            self._started_s = now_s
        if now_s - self._started_s < STARTUP_GRACE_S:
            return {f for f in active if f.kind not in _COMING_UP}
        return set(active)

    def neutral(self, now_s: float, is_neutral: bool) -> float | None:
        """Since when the levers are neutral (None: they are not), given whether they are
        now (how a core knows: its own business)."""
        if not is_neutral:
            self._neutral_since = None
        elif self._neutral_since is None:
            self._neutral_since = now_s
        return self._neutral_since

    def update_faults(self, active: set[Fault], now_s: float, events: list[Event]) -> None:
        """Latch what is active; clear what has been gone ``clear_s`` with levers neutral."""
        for fault in sorted(active):  # sorted: events in the same order in every process
            if fault not in self.faults:
                events.append(Event(now_s, EventKind.FAULT, fault=fault))
            self.faults[fault] = now_s
        neutral = self._neutral_since is not None
        for fault, last_seen in list(self.faults.items()):
            if fault in active or fault.kind in self.never_clear:
                continue
            if now_s - last_seen >= self.clear_s and neutral:
                del self.faults[fault]
                events.append(Event(now_s, EventKind.FAULT_CLEARED, fault=fault))

    def new_stopping_fault(self, stops: frozenset[Fault]) -> bool:
        """Whether a latched fault that needs a stop (``stops``, of the latched ones) is new
        since the last call: its stop goes out once, not at every decision."""
        new = bool(stops - self._stopped_for)
        self._stopped_for = stops
        return new

    def stop(self, request: StopReason | None, now_s: float, events: list[Event]) -> None:
        """A stop starts on ``request`` and holds until the levers have been neutral for
        ``release_s`` after it began. The release is judged first: a request in the
        decision that releases a stop starts the next one (a new fault's stop is never
        lost, and no decision goes out unstopped between the two)."""
        neutral = self._neutral_since
        if (
            self.stop_reason is not None
            and neutral is not None
            and now_s - max(neutral, self._stop_since) >= self.release_s
        ):
            events.append(Event(now_s, EventKind.STOP_RELEASED, reason=self.stop_reason))
            self.stop_reason = None
        if request is not None and self.stop_reason is None:
            events.append(Event(now_s, EventKind.STOP, reason=request))
            self.stop_reason, self._stop_since = request, now_s

    def hold(self, reason: StopReason, now_s: float) -> None:
        """A stop for good from ``now_s`` (shutdown, fail-safe): no event, no release."""
        self.stop_reason, self._stop_since = reason, now_s
