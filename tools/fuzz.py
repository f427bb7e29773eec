"""Fuzzed frames through the gateway's receive path and core, at the service's cadence.

    python tools/fuzz.py [--frames N] [--seed S] [--rate R] [--json]

A shipped session is played over and over with its frames mangled the ways a damaged bus,
a bad node or an attacker would: bits flipped, lengths changed, payloads replaced, IDs
replaced (standard, extended, remote, error frames), frames repeated, replayed from the
past, reordered and dropped. They go through the offline path the service's loop shares
(``gateway.shell.analysis.analyze_messages``: classify, decode, validate, receive, decide
on the GatewayLimits grid). Counted: exceptions (must be 0), decisions, decisions with a
fault (the gateway should see most of what is mangled), and decisions with a fault whose
limits exceed the safe state (every direction at most ``fault_creep_pct``, README "Safe
states"; must be 0).
"""

from __future__ import annotations

import argparse
import json
import random
from collections.abc import Iterator
from pathlib import Path

import can

from gateway.crane.params import load_params
from gateway.crane.stability import CraneModel
from gateway.shell.analysis import analyze_messages

SESSION = Path(__file__).resolve().parents[1] / "sessions" / "slew_overload_closed_loop.log"
#: How a frame is mangled, in shares of the mangled frames (``rate``: of all frames).
MANGLES = {
    "bit_flip": 0.15,
    "length": 0.05,
    "payload": 0.05,
    "standard_id": 0.04,
    "extended_id": 0.02,
    "remote": 0.02,
    "error_frame": 0.01,
    "repeat": 0.05,
    "replay_old": 0.05,
    "swap": 0.04,
    "drop": 0.04,
}


def _copy(m: can.Message, **change) -> can.Message:
    fields = {
        "timestamp": m.timestamp,
        "arbitration_id": m.arbitration_id,
        "is_extended_id": m.is_extended_id,
        "is_remote_frame": m.is_remote_frame,
        "is_error_frame": m.is_error_frame,
        "dlc": m.dlc,
        "data": bytes(m.data),
        "check": False,
    }
    fields.update(change)
    return can.Message(**fields)


def fuzzed(frames: int, seed: int, rate: float, counts: dict[str, int]) -> Iterator[can.Message]:
    rng = random.Random(seed)
    recorded = list(can.LogReader(str(SESSION)))
    span = recorded[-1].timestamp - recorded[0].timestamp + 0.01
    total = sum(MANGLES.values())
    kinds = [*MANGLES, "clean"]
    weights = [rate * w / total for w in MANGLES.values()] + [1.0 - rate]
    past: list[can.Message] = []
    held: can.Message | None = None  # a frame held back to come after the next (swap)
    sent = lap = 0
    while sent < frames:
        for m in recorded:
            m = _copy(m, timestamp=m.timestamp + lap * span)
            kind = rng.choices(kinds, weights)[0]
            counts[kind] = counts.get(kind, 0) + 1
            data = bytearray(m.data)
            if kind == "bit_flip" and data:
                data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
                m = _copy(m, data=bytes(data))
            elif kind == "length":
                n = rng.randrange(9)
                m = _copy(m, data=bytes(data[:n]) + bytes(max(0, n - len(data))), dlc=n)
            elif kind == "payload":
                m = _copy(m, data=rng.randbytes(len(data)))
            elif kind == "standard_id":
                m = _copy(m, arbitration_id=rng.randrange(0x800))
            elif kind == "extended_id":
                m = _copy(m, arbitration_id=rng.randrange(1 << 29), is_extended_id=True)
            elif kind == "remote":
                m = _copy(m, is_remote_frame=True, data=b"")
            elif kind == "error_frame":
                m = _copy(m, is_error_frame=True)
            elif kind == "drop":
                continue
            elif kind == "replay_old" and past:
                old = past[rng.randrange(len(past))]
                m = _copy(old, timestamp=m.timestamp)
            out = [m]
            if kind == "repeat":
                out.append(_copy(m))
            if held is not None:
                out.append(_copy(held, timestamp=m.timestamp))
                held = None
            if kind == "swap":
                held, out = m, out[1:]
            for frame in out:
                yield frame
                sent += 1
            past.append(m)
            if len(past) > 2000:
                past = past[-1000:]
            if sent >= frames:
                return
        lap += 1


def fuzz(frames: int = 100_000, seed: int = 0, rate: float = 0.05) -> dict:
    params = load_params()
    creep = params.gateway.fault_creep_pct
    tally = {"decisions": 0, "with_faults": 0, "above_safe_state": 0, "worst_pct_in_fault": 0.0}
    counts: dict[str, int] = {}

    def check(decision) -> None:
        tally["decisions"] += 1
        if decision.faults:
            tally["with_faults"] += 1
            worst = max(decision.limits.percentages())
            tally["worst_pct_in_fault"] = max(tally["worst_pct_in_fault"], worst)
            tally["above_safe_state"] += worst > creep

    exceptions = []
    try:
        analyze_messages(fuzzed(frames, seed, rate, counts), CraneModel(params), on_decision=check)
    except Exception as exc:  # the count this tool exists for
        exceptions.append(f"{type(exc).__name__}: {exc}")
    return {
        "frames": frames,
        "seed": seed,
        "rate": rate,
        "exceptions": len(exceptions),
        "exception_first": exceptions[0] if exceptions else None,
        **tally,
        "fault_creep_pct": creep,
        "mangled": dict(sorted(counts.items())),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--rate", type=float, default=0.05, help="share of the frames mangled (default 0.05)"
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = fuzz(args.frames, args.seed, args.rate)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:22s} {value}")
    return 1 if result["exceptions"] or result["above_safe_state"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
