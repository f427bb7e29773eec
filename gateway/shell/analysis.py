"""Offline analysis: the gateway core over a recorded session, no bus, as fast as possible.

The log is read by gateway/shell/logread.py (candump -L ``.log`` and stdin itself, every
other format through python-can's ``LogReader``), which survives any damage: see there.
Every frame is first classified as the service classifies it (gateway/network/frames.py):
remote and error frames are counted and ignored; frames under our own transmit IDs (a
closed-loop session holds the gateway's answers) are counted and skipped: the core makes
its own, and would otherwise take them for spoofing. Until such a frame shows that a
gateway was on the bus, the valves are not held to the core's limits (a session recorded
without a gateway has valves that never saw any). The core decides on the service's
schedule (gateway/core/schedule.py) in log time: once per GatewayLimits period from the
first frame, with every frame received until then, so the limits and stops reported are
the ones the gateway would have sent.

Bounded memory, whatever the session's length: the summary (minima, limited time and its
episodes, stops, faults, rejected frames) is kept as it goes; the series for the figures
are decimated into at most ``SERIES_BUCKETS`` buckets of consecutive decisions, each
holding the least and the greatest value of every series (``Series``): exact while the
session has no more decisions than that, a min/max envelope beyond.

A silence longer than ``logread.JUMP_S`` (a timestamp jump) is decided through for
``JUMP_S``, as the service would have (its timeouts latch), and the schedule then resumes
at the next frame instead of stepping through the rest period by period.

A log that breaks (a truncated line or object, a reader's parse error) is analysed up to
the break; the break is reported. Only a log with nothing readable is an error.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import can

from gateway.core.decide import GatewayCore
from gateway.core.latches import Decision, EventKind
from gateway.core.schedule import Schedule
from gateway.crane.stability import CraneModel
from gateway.errors import LogError
from gateway.network.codec import Codec
from gateway.network.faults import FaultKind
from gateway.network.frames import FrameClass, classify
from gateway.network.messages import LIMITS
from gateway.network.values import Mode
from gateway.shell.logread import JUMP_S, LogDamage, Timeline, open_log

#: Buckets of the decimated series (a figure is about 1,500 pixels wide: two points a
#: bucket, min and max, is finer than that).
SERIES_BUCKETS = 4096

#: The names of the rejection reasons in the report (``rejected[].kind``).
REJECT_KINDS = {
    FaultKind.BAD_CRC: "bad_crc",
    FaultKind.BAD_COUNTER: "bad_counter",
    FaultKind.STALE: "repeated_counter",
    FaultKind.BAD_LENGTH: "bad_length",
    FaultKind.OUT_OF_RANGE: "out_of_range",
    FaultKind.SENSOR_FAULT: "sender_status",
    FaultKind.SPOOFED_TX: "spoofed_tx",
}
UNKNOWN_ID = "unknown_id"
#: Unknown IDs listed one by one (the rest together as "other").
UNKNOWN_IDS_LISTED = 64

# the scalar series of a decision, in a bucket's layout order
_SCALARS = ("wb_model", "wb_measured", "wb_fused", "min_limit_pct", "r1", "r2", "r3", "r4")
_K = len(_SCALARS)
# bucket layout: t_first, t_last, count, mode (max), cog first (x, z), cog last (x, z),
# then per scalar: lo, hi, lo_first (whether the least came before the greatest)
_T0, _T1, _N, _MODE, _C0X, _C0Z, _C1X, _C1Z, _S = range(9)


def _bucket(t: float, mode: int, cog: tuple[float, float], values: tuple) -> list:
    b = [t, t, 1, mode, cog[0], cog[1], cog[0], cog[1]]
    for v in values:
        b += (v, v, True)
    return b


def _merge_value(lo_a, hi_a, first_a, lo_b, hi_b, first_b):
    """Two (lo, hi, lo_first) of consecutive buckets as one; NaN (no estimate) skipped
    unless both are."""
    if lo_a != lo_a:  # NaN: a is empty
        return lo_b, hi_b, first_b
    if lo_b != lo_b:
        return lo_a, hi_a, first_a
    lo, lo_in_a = (lo_a, True) if lo_a <= lo_b else (lo_b, False)
    hi, hi_in_a = (hi_a, True) if hi_a >= hi_b else (hi_b, False)
    if lo_in_a == hi_in_a:  # both extremes in one: its order
        return lo, hi, first_a if lo_in_a else first_b
    return lo, hi, lo_in_a


class Series:
    """The per-decision series, decimated: at most ``buckets`` buckets of ``width``
    consecutive decisions each (width doubles when they are full, merging pairs)."""

    def __init__(self, buckets: int = SERIES_BUCKETS) -> None:
        self.capacity = max(2, buckets)
        self.width = 1
        self.buckets: list[list] = []
        self._rows: dict | None = None

    def add(self, t: float, mode: int, cog: tuple[float, float], values: tuple) -> None:
        self._rows = None
        buckets = self.buckets
        if buckets and buckets[-1][_N] < self.width:
            self._fold(buckets[-1], _bucket(t, mode, cog, values))
            return
        buckets.append(_bucket(t, mode, cog, values))
        if len(buckets) > self.capacity:
            merged = []
            for i in range(0, len(buckets) - 1, 2):
                a = buckets[i]
                self._fold(a, buckets[i + 1])
                merged.append(a)
            if len(buckets) % 2:
                merged.append(buckets[-1])
            self.buckets = merged
            self.width *= 2

    @staticmethod
    def _fold(a: list, b: list) -> None:
        """``b`` (the later) into ``a``."""
        a[_T1] = b[_T1]
        a[_N] += b[_N]
        if b[_MODE] > a[_MODE]:
            a[_MODE] = b[_MODE]
        a[_C1X], a[_C1Z] = b[_C1X], b[_C1Z]
        for j in range(_S, _S + 3 * _K, 3):
            a[j], a[j + 1], a[j + 2] = _merge_value(
                a[j], a[j + 1], a[j + 2], b[j], b[j + 1], b[j + 2]
            )

    def rows(self) -> dict:
        """Every series as a list, one entry per decision while each bucket holds one
        decision, else two per bucket (at its first and last time: the extreme that came
        first, then the other)."""
        if self._rows is not None:
            return self._rows
        out: dict[str, list] = {k: [] for k in ("t_s", "mode", "cog_m", *_SCALARS)}
        t_s, mode, cog = out["t_s"], out["mode"], out["cog_m"]
        scalars = [out[k] for k in _SCALARS]
        for b in self.buckets:
            if b[_N] == 1:
                t_s.append(b[_T0])
                mode.append(b[_MODE])
                cog.append((b[_C0X], b[_C0Z]))
                for k, series in enumerate(scalars):
                    series.append(b[_S + 3 * k])
                continue
            t_s += (b[_T0], b[_T1])
            mode += (b[_MODE], b[_MODE])
            cog += ((b[_C0X], b[_C0Z]), (b[_C1X], b[_C1Z]))
            for k, series in enumerate(scalars):
                lo, hi, first = b[_S + 3 * k : _S + 3 * k + 3]
                series += (lo, hi) if first else (hi, lo)
        self._rows = out
        return out


@dataclass
class Rejected:
    """Frames of one message turned down for one reason."""

    message: str
    kind: str
    count: int
    first_s: float
    last_s: float


@dataclass
class Analysis:
    """What the core made of a session. Times in s from the first frame."""

    frames: int = 0
    own_frames: int = 0  # frames under our TX IDs, skipped
    ignored_frames: int = 0  # remote and error frames (the service ignores them too)
    matched_frames: int = 0  # frames under an ID of the DBC (ours included)
    duration_s: float = 0.0
    start: float | None = None  # the first frame's timestamp as the log has it
    decisions: int = 0
    stops: list[tuple[float, str]] = field(default_factory=list)
    faults: list[tuple[float, str, str]] = field(default_factory=list)
    rejected: dict[tuple[str, str], Rejected] = field(default_factory=dict)
    unknown_ids: dict[str, int] = field(default_factory=dict)
    limit_time_s: float = 0.0  # any direction below 100 % (stops and faults included)
    # (t_s, end_s, min_limit_pct, strictest mode) per stretch below 100 %
    limit_episodes: list[tuple[float, float, float, int]] = field(default_factory=list)
    series: Series = field(default_factory=Series)
    damage: LogDamage = field(default_factory=LogDamage)
    _minima: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def broke(self) -> str | None:
        """Where and why reading stopped early."""
        return self.damage.broke

    def minimum(self, series: str) -> tuple[float, float]:
        """(min, t) of one Wb series, NaN where the channel had no estimate."""
        return self._minima.get(series, (math.nan, math.nan))

    # the decimated series, for the figures (gateway/study/figures.py); decorated methods,
    # not property() assignments, which the compiled build (mypyc) does not support
    @property
    def t_s(self) -> list:
        return self.series.rows()["t_s"]

    @property
    def mode(self) -> list:
        return self.series.rows()["mode"]

    @property
    def wb_model(self) -> list:
        return self.series.rows()["wb_model"]

    @property
    def wb_measured(self) -> list:
        return self.series.rows()["wb_measured"]

    @property
    def wb_fused(self) -> list:
        return self.series.rows()["wb_fused"]

    @property
    def min_limit_pct(self) -> list:
        return self.series.rows()["min_limit_pct"]

    @property
    def cog_m(self) -> list:
        return self.series.rows()["cog_m"]

    @property
    def reactions_n(self) -> list[tuple[float, ...]]:
        rows = self.series.rows()
        return list(zip(rows["r1"], rows["r2"], rows["r3"], rows["r4"], strict=True))

    def rejected_list(self) -> list[Rejected]:
        return sorted(self.rejected.values(), key=lambda r: (r.first_s, r.message, r.kind))

    def as_json(self) -> dict:
        def w(series: str) -> dict:
            value, t = self.minimum(series)
            return {
                "min": None if math.isnan(value) else value,
                "t_s": None if math.isnan(t) else t,
            }

        d = self.damage
        return {
            "frames": self.frames,
            "own_frames_skipped": self.own_frames,
            "ignored_frames": self.ignored_frames,
            "matched_frames": self.matched_frames,
            "unknown_ids": dict(self.unknown_ids),
            "start": self.start,
            "duration_s": self.duration_s,
            "decisions": self.decisions,
            "wb": {"model": w("wb_model"), "measured": w("wb_measured"), "fused": w("wb_fused")},
            "stops": [{"t_s": t, "reason": reason} for t, reason in self.stops],
            "limit_time_s": self.limit_time_s,
            "faults": [{"t_s": t, "message": m, "kind": k} for t, m, k in self.faults],
            "rejected": [
                {
                    "message": r.message,
                    "kind": r.kind,
                    "count": r.count,
                    "first_s": r.first_s,
                    "last_s": r.last_s,
                }
                for r in self.rejected_list()
            ],  # fmt: skip  (vars() has nothing to read on a compiled class)
            "broke": self.broke,
            "skipped_lines": {"count": d.skipped, "first": d.first_skipped},
            "jumps": {"count": d.jump_count, "listed": list(d.jumps)},
        }


class _Recorder:
    """Takes the core's decisions into an Analysis, in O(1) memory per decision."""

    def __init__(self, result: Analysis, t0: float) -> None:
        self.result, self.t0 = result, t0
        self.minima = {k: (math.inf, math.nan) for k in ("wb_model", "wb_measured", "wb_fused")}
        self.prev: tuple[float, float, int] | None = None  # t, min limit, mode
        self.episode: list | None = None

    def take(self, d: Decision) -> None:
        r = self.result
        s = d.status
        t = d.t_s - self.t0
        r.decisions += 1
        pct = min(d.limits.percentages())
        mode = int(d.mode)
        minima = self.minima
        for key, value in (
            ("wb_model", s.wb_model),
            ("wb_measured", s.wb_measured),
            ("wb_fused", s.wb_fused),
        ):
            if value < minima[key][0]:  # the first of equal minima, NaN never
                minima[key] = (value, t)
        prev = self.prev
        if prev is not None:
            ep = self.episode
            if prev[1] < 100.0:  # the previous decision's limits held until this one
                r.limit_time_s += t - prev[0]
                if ep is None:
                    self.episode = [prev[0], t, prev[1], prev[2]]
                else:
                    ep[1] = t
                    ep[2] = min(ep[2], prev[1])
                    ep[3] = max(ep[3], prev[2])
            elif ep is not None:
                r.limit_episodes.append(tuple(ep))
                self.episode = None
        self.prev = (t, pct, mode)
        r.series.add(
            t,
            mode,
            (s.cog_x_m, s.cog_z_m),
            (s.wb_model, s.wb_measured, s.wb_fused, pct, *d.reactions_n),
        )
        for e in d.events:
            if e.kind is EventKind.STOP and e.reason is not None:
                r.stops.append((e.t_s - self.t0, e.reason.name))
            elif e.kind is EventKind.FAULT and e.fault is not None:
                r.faults.append((e.t_s - self.t0, e.fault.message, e.fault.kind.name))

    def finish(self) -> None:
        if self.episode is not None:
            self.result.limit_episodes.append(tuple(self.episode))
            self.episode = None
        self.result._minima = {
            k: (v, t) if math.isfinite(v) else (math.nan, math.nan)
            for k, (v, t) in self.minima.items()
        }


def _reject(result: Analysis, message: str, kind: str, t: float) -> None:
    entry = result.rejected.get((message, kind))
    if entry is None:
        result.rejected[(message, kind)] = Rejected(message, kind, 1, t, t)
    else:
        entry.count += 1
        entry.last_s = t


def analyze_messages(
    messages: Iterable[can.Message],
    model: CraneModel,
    codec: Codec | None = None,
    on_frame: Callable[[int], None] | None = None,
    on_decision: Callable[[Decision], None] | None = None,
    damage: LogDamage | None = None,
) -> Analysis:
    """The core over a stream of messages (absolute timestamps, any origin);
    ``on_decision`` sees every decision as it is taken."""
    codec = codec or Codec()
    # the valves are held to our limits once the log shows a gateway sending limits
    core = GatewayCore(model, codec.tables, valves_follow=False)
    own = {check.frame_id for check in codec.tables.tx}
    margin = core.settings.decision_margin_s
    limits_check = codec.tables.tx_check(LIMITS)
    period, limits_id = limits_check.period_s, limits_check.frame_id
    schedule = Schedule(period, margin, 0.0)
    on_sends = False  # the grid anchored on the log's own GatewayLimits sends
    result = Analysis()
    if damage is not None:
        result.damage = damage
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
    t = t0 = last_frame = 0.0
    frames = 0
    received = False  # a frame since the last decision
    unknown_ids = result.unknown_ids
    for msg, t in Timeline(iter(messages), result.damage):
        if recorder is None:
            t0 = t
            result.start = t  # the log's, unless it was no time at all
            recorder = _Recorder(result, t)
            schedule.anchor_s = t + margin  # decisions at the first frame, then every period
            next_decision = t
            last_frame = t
        while next_decision < t:  # the frames at a decision's time are in it
            if next_decision > last_frame + JUMP_S:  # a silence: decided through JUMP_S
                schedule.anchor_s = t + margin  # then on a new grid from this frame
                next_decision = t
                break
            recorder.take(decide(next_decision))
            following = schedule.next_decision_after(next_decision)
            if not following > next_decision:  # no resolution left in the log's time
                raise LogError(f"timestamps too large to decide on ({t!r} s)")
            next_decision = following
            received = False
        last_frame = t
        frames += 1
        if on_frame is not None:
            on_frame(frames)
        kind = classify(msg, own)
        if kind is FrameClass.IGNORED:
            result.ignored_frames += 1
            continue
        ident = msg.arbitration_id
        if kind is FrameClass.OWN:
            result.own_frames += 1
            result.matched_frames += 1
            core.set_valves_follow(True)
            if ident == limits_id and not on_sends:
                # the gateway that recorded this sent here: decide on its grid from now on
                # (as it did), not on one from the log's first frame
                on_sends = True
                schedule.anchor_s = t
                next_decision = schedule.next_decision_after(t)
            continue
        frame = decode(ident, msg.data, msg.is_extended_id)
        receive(frame, t)
        received = True
        why = core.rejected
        if frame.message is None:
            key = f"0x{ident:08X}" if msg.is_extended_id else f"0x{ident:03X}"
            if key not in unknown_ids and len(unknown_ids) >= UNKNOWN_IDS_LISTED:
                key = "other"  # bounded, whatever the log holds
            unknown_ids[key] = unknown_ids.get(key, 0) + 1
            _reject(result, key, UNKNOWN_ID, t - t0)
            continue
        result.matched_frames += 1
        if why is not None:
            _reject(result, frame.message, REJECT_KINDS.get(why, why.name.lower()), t - t0)
    if recorder is not None and received:  # the decision the service would take next
        recorder.take(decide(next_decision))
    result.frames = frames
    if recorder is not None:
        recorder.finish()
        result.duration_s = t - t0
    return result


def analyze_log(
    path: str | Path,
    model: CraneModel,
    on_frame: Callable[[int], None] | None = None,
    codec: Codec | None = None,
    on_decision: Callable[[Decision], None] | None = None,
) -> Analysis:
    """The core over the log at ``path`` (``-``: candump -L on stdin)."""
    damage = LogDamage()
    frames = open_log(path, damage)
    try:
        result = analyze_messages(frames, model, codec, on_frame, on_decision, damage)
    finally:
        close = getattr(frames, "close", None)
        if close is not None:
            close()
    if result.frames == 0:
        why = f" ({result.broke})" if result.broke else ""
        if damage.skipped:
            why += f" ({damage.skipped} lines skipped, the first {damage.first_skipped})"
        raise LogError(f"{path}: no readable frames{why}")
    return result


def mode_name(value: int) -> str:
    return Mode(value).name
