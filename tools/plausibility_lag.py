"""How much hydraulic lag the encoder-against-valves check (gateway/core/plausibility.py) takes
before it raises a false IMPLAUSIBLE: ``python tools/plausibility_lag.py [--sessions N]``.

Random healthy sessions (1 to 8 lever segments of 0.05 to 1.5 s, every joint at random
signed speeds, the bench's valve ramp of 0.2 s for a full change), the joints following
the spool through a dead time and a first-order lag, encoders with the bench's noise at
the DBC's resolution, ValveStatus rounded to 1 % every 10 ms. ``healthy_session`` is also
what tests/test_plausibility.py's property test runs. Prints, per lag, how many sessions
saw a false alarm. The README's figures come from here.
"""

from __future__ import annotations

import argparse
import functools
import math
import random
from collections import deque

from gateway.core.plausibility import MotionCheck
from gateway.crane.joints import JOINTS
from gateway.crane.params import load_params

DT = 0.01
RAMP_PCT_S = 500.0
NOISE = (math.radians(0.02),) * 3 + (0.0005,)  # the bench's encoders (firmware_model)
LSB = (math.radians(0.01),) * 3 + (0.001,)  # their resolution on the bus (crane.dbc)
#: (dead time s, time constant s)
LAGS = (
    (0.0, 0.0),
    (0.1, 0.0),
    (0.2, 0.0),
    (0.25, 0.0),
    (0.0, 0.05),
    (0.0, 0.1),
    (0.0, 0.15),
    (0.05, 0.05),
    (0.1, 0.1),
)


@functools.cache
def _params():
    return load_params()


def _check() -> tuple[MotionCheck, tuple, tuple]:
    p = _params()
    s = p.gateway
    speeds = tuple(p.drive_speeds[j] for j in JOINTS)
    ranges = tuple(
        None if p.joint_ranges[j].wraps else (p.joint_ranges[j].low, p.joint_ranges[j].high)
        for j in JOINTS
    )
    check = MotionCheck(
        speeds,
        ranges,
        s.plausibility_window_s,
        s.plausibility_tolerance,
        (s.creep_rad_s,) * 3 + (s.creep_m_s,),
        s.plausibility_lag_s,
    )
    return check, speeds, ranges


def healthy_session(
    segments: list[tuple[float, tuple[int, ...]]],
    start: tuple[float, ...],
    dead_s: float,
    tau_s: float,
    seed: int,
) -> float | None:
    """One healthy session: per segment (duration s, lever % per joint), the spool ramps
    toward the levers and the joints follow it through ``dead_s`` and ``tau_s``; encoders
    with noise and the DBC's resolution (0.01 deg, 1 mm). The time of the first false
    IMPLAUSIBLE, or None."""
    rng = random.Random(seed)
    check, speeds, ranges = _check()
    q = list(start)
    spool = [0.0] * 4
    delayed = deque([(0.0,) * 4] * (round(dead_s / DT) + 1), maxlen=round(dead_s / DT) + 1)
    moving = [0.0] * 4
    a = 1.0 - math.exp(-DT / tau_s) if tau_s else 1.0
    n = 0
    for duration_s, target in segments:
        for _ in range(max(1, round(duration_s / DT))):
            step = RAMP_PCT_S * DT
            spool = [s + max(-step, min(step, g - s)) for s, g in zip(spool, target, strict=True)]
            delayed.append(tuple(spool))
            for k in range(4):
                moving[k] += a * (delayed[0][k] - moving[k])
                q[k] += moving[k] / 100.0 * speeds[k] * DT
                if ranges[k] is not None:
                    q[k] = min(max(q[k], ranges[k][0]), ranges[k][1])
            n += 1
            read = [round((q[k] + rng.gauss(0.0, NOISE[k])) / LSB[k]) * LSB[k] for k in range(4)]
            read[0] %= 2 * math.pi
            if check.update(n * DT, tuple(read), tuple(float(round(s)) for s in spool)):
                return n * DT
    return None


def false_alarm(seed: int, dead_s: float, tau_s: float) -> bool:
    """A random healthy session (1 to 8 segments of 0.05 to 1.5 s) from ``seed``."""
    rng = random.Random(seed)
    _, _, ranges = _check()
    start = (rng.uniform(0.0, 2 * math.pi), *(rng.uniform(*ranges[k]) for k in (1, 2, 3)))
    segments = [
        (rng.uniform(0.05, 1.5), tuple(rng.randint(-100, 100) for _ in range(4)))
        for _ in range(rng.randint(1, 8))
    ]
    return healthy_session(segments, start, dead_s, tau_s, seed) is not None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="tools/plausibility_lag.py", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--sessions", type=int, default=300)
    args = ap.parse_args(argv)
    lag = _params().gateway.plausibility_lag_s
    print(f"plausibility_lag_s = {lag} s; false alarms in {args.sessions} random sessions")
    for dead_s, tau_s in LAGS:
        bad = sum(false_alarm(seed, dead_s, tau_s) for seed in range(args.sessions))
        print(f"  dead time {dead_s * 1e3:4.0f} ms, time constant {tau_s * 1e3:4.0f} ms: {bad}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
