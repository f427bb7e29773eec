"""Offline analysis: the gateway core over a recorded session, no bus, as fast as possible.

The log is read with python-can's ``LogReader`` (candump -L .log, .asc, .blf, .trc, ...).
Frames under our own transmit IDs (a closed-loop session holds the gateway's answers) are
counted and skipped: the core makes its own, and would otherwise take them for spoofing.
Until such a frame shows that a gateway was on the bus, the valves are not held to the
core's limits (a session recorded without a gateway has valves that never saw any).
The core decides on the service's schedule (gateway/core/schedule.py) in log time: once per
GatewayLimits period from the first frame, with every frame received until then, so the
limits and stops reported are the ones the gateway would have sent.

A log that breaks (a corrupt or truncated line) is analysed up to the break; the break is
reported. Only a log with nothing readable is an error.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from gateway.core.decide import GatewayCore
from gateway.core.latches import Decision, EventKind
from gateway.core.schedule import Schedule
from gateway.crane.stability import CraneModel
from gateway.errors import LogError
from gateway.network.codec import Codec
from gateway.network.messages import LIMITS
from gateway.network.values import Mode


@dataclass
class Analysis:
    """What the core made of a session. Times in s from the first frame."""

    frames: int = 0
    own_frames: int = 0  # frames under our TX IDs, skipped
    duration_s: float = 0.0
    t_s: list[float] = field(default_factory=list)  # one entry per decision
    wb_model: list[float] = field(default_factory=list)
    wb_measured: list[float] = field(default_factory=list)
    wb_fused: list[float] = field(default_factory=list)
    mode: list[int] = field(default_factory=list)
    cog_m: list[tuple[float, float]] = field(default_factory=list)
    reactions_n: list[tuple[float, ...]] = field(default_factory=list)
    min_limit_pct: list[float] = field(default_factory=list)
    stops: list[tuple[float, str]] = field(default_factory=list)
    faults: list[tuple[float, str, str]] = field(default_factory=list)
    broke: str | None = None  # where and why reading stopped early

    def minimum(self, series: str) -> tuple[float, float]:
        """(min, t) of one Wb series, NaN where the channel had no estimate."""
        values = np.asarray(getattr(self, series), dtype=float)
        if values.size == 0 or np.all(np.isnan(values)):
            return math.nan, math.nan
        i = int(np.nanargmin(values))
        return float(values[i]), self.t_s[i]

    @property
    def limit_time_s(self) -> float:
        """Time with any direction limited below 100 % (stops and faults included)."""
        if len(self.t_s) < 2:
            return 0.0
        t = np.asarray(self.t_s)
        limited = np.asarray(self.min_limit_pct[:-1]) < 100.0
        return float(np.sum(np.diff(t)[limited]))

    def as_json(self) -> dict:
        def w(series: str) -> dict:
            value, t = self.minimum(series)
            return {
                "min": None if math.isnan(value) else value,
                "t_s": None if math.isnan(t) else t,
            }

        return {
            "frames": self.frames,
            "own_frames_skipped": self.own_frames,
            "duration_s": self.duration_s,
            "wb": {"model": w("wb_model"), "measured": w("wb_measured"), "fused": w("wb_fused")},
            "stops": [{"t_s": t, "reason": reason} for t, reason in self.stops],
            "limit_time_s": self.limit_time_s,
            "faults": [{"t_s": t, "message": m, "kind": k} for t, m, k in self.faults],
            "broke": self.broke,
        }


class _Recorder:
    """Takes the core's decisions into an Analysis."""

    def __init__(self, result: Analysis, core: GatewayCore, t0: float) -> None:
        self.result, self.core, self.t0 = result, core, t0

    def take(self, d: Decision) -> None:
        r = self.result
        s = d.status
        r.t_s.append(d.t_s - self.t0)
        r.wb_model.append(s.wb_model)
        r.wb_measured.append(s.wb_measured)
        r.wb_fused.append(s.wb_fused)
        r.mode.append(int(d.mode))
        r.cog_m.append((s.cog_x_m, s.cog_z_m))
        r.reactions_n.append(d.reactions_n)
        r.min_limit_pct.append(min(d.limits.percentages()))
        for e in d.events:
            if e.kind is EventKind.STOP and e.reason is not None:
                r.stops.append((e.t_s - self.t0, e.reason.name))
            elif e.kind is EventKind.FAULT and e.fault is not None:
                r.faults.append((e.t_s - self.t0, e.fault.message, e.fault.kind.name))


def analyze_messages(
    messages: Iterable[can.Message],
    model: CraneModel,
    codec: Codec | None = None,
    on_frame: Callable[[int], None] | None = None,
    on_decision: Callable[[Decision], None] | None = None,
) -> Analysis:
    """The core over a stream of messages (absolute timestamps, any origin);
    ``on_decision`` sees every decision as it is taken."""
    codec = codec or Codec()
    # the valves are held to our limits once the log shows a gateway sending limits
    core = GatewayCore(model, codec.tables, valves_follow=False)
    own = {check.frame_id for check in codec.tables.tx}
    margin = core.settings.decision_margin_s
    schedule = Schedule(codec.tables.tx_check(LIMITS).period_s, margin, 0.0)
    result = Analysis()
    recorder: _Recorder | None = None
    decode, receive = codec.decode, core.receive
    if on_decision is None:
        decide = core.decide
    else:

        def decide(now_s: float) -> Decision:
            decision = core.decide(now_s)
            on_decision(decision)
            return decision

    next_decision = math.inf
    t = 0.0
    frames = 0
    received = False  # a frame since the last decision
    iterator = iter(messages)
    while True:
        try:
            msg = next(iterator)
        except StopIteration:
            break
        except Exception as exc:  # a reader's own parse error: keep what we have
            result.broke = f"after frame {frames}: {type(exc).__name__}: {exc}"
            break
        t = msg.timestamp
        if recorder is None:
            recorder = _Recorder(result, core, t)
            schedule.anchor_s = t + margin  # decisions at the first frame, then every period
            next_decision = t
        while next_decision < t:  # the frames at a decision's time are in it
            recorder.take(decide(next_decision))
            next_decision = schedule.next_decision_after(next_decision)
            received = False
        frames += 1
        if on_frame is not None:
            on_frame(frames)
        ident = msg.arbitration_id
        if ident in own and not msg.is_extended_id:
            result.own_frames += 1
            core.set_valves_follow(True)
            continue
        receive(decode(ident, msg.data, msg.is_extended_id), t)
        received = True
    if recorder is not None and received:  # the decision the service would take next
        recorder.take(decide(next_decision))
    result.frames = frames
    if recorder is not None:
        result.duration_s = t - recorder.t0
    return result


def analyze_log(
    path: str | Path,
    model: CraneModel,
    on_frame: Callable[[int], None] | None = None,
    codec: Codec | None = None,
    on_decision: Callable[[Decision], None] | None = None,
) -> Analysis:
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    try:
        reader = can.LogReader(str(path))
    except (ValueError, OSError) as exc:
        raise LogError(f"{path}: cannot read as a CAN log: {exc}") from exc
    try:
        result = analyze_messages(reader, model, codec, on_frame, on_decision)
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()
    if result.frames == 0:
        why = f" ({result.broke})" if result.broke else ""
        raise LogError(f"{path}: no readable frames{why}")
    return result


def mode_name(value: int) -> str:
    return Mode(value).name
