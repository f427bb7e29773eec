"""The plausibility checks (gateway/core/plausibility.py): encoders against the valves, load cells
against the model. Sensor noise as the bench's (0.02 deg encoders), seeded."""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plausibility_lag import healthy_session  # tools/plausibility_lag.py

from gateway.core.plausibility import FrozenCheck, MotionCheck
from gateway.crane.params import GATEWAY_DEFAULTS

DT = 0.01
DEG = math.radians(1.0)
SPEEDS = (math.radians(18.0), math.radians(2.5), math.radians(5.0), 0.3)
RANGES = (
    None,
    (math.radians(34.13), math.radians(185.16)),
    (math.radians(9.9), math.radians(182.5)),
    (0.0, 11.85),
)
CREEP = (GATEWAY_DEFAULTS["creep_rad_s"],) * 3 + (GATEWAY_DEFAULTS["creep_m_s"],)
NOISE = (0.02 * DEG, 0.02 * DEG, 0.02 * DEG, 0.0005)


def check() -> MotionCheck:
    return MotionCheck(
        SPEEDS,
        RANGES,
        GATEWAY_DEFAULTS["plausibility_window_s"],
        GATEWAY_DEFAULTS["plausibility_tolerance"],
        CREEP,
        GATEWAY_DEFAULTS["plausibility_lag_s"],
    )


def drive(applied, duration_s, start=(1.0, 1.5, 2.0, 3.0), encoder=None, seed=0, t0=0.0):
    """Run a crane that moves as the valves apply; ``encoder(k, t, true)`` is what the
    encoder reads (default: the truth plus noise). Returns (time, bad joints) of each step."""
    rng = random.Random(seed)
    c = check()
    q = list(start)
    out = []
    for n in range(round(duration_s / DT) + 1):
        t = t0 + n * DT
        pct = applied(t)
        if n:
            for k in range(4):
                q[k] += pct[k] / 100.0 * SPEEDS[k] * DT
                if RANGES[k] is not None:
                    q[k] = min(max(q[k], RANGES[k][0]), RANGES[k][1])
        read = [q[k] + rng.gauss(0.0, NOISE[k]) for k in range(4)]
        if encoder is not None:
            read = [encoder(k, t, read[k]) for k in range(4)]
        read[0] %= 2 * math.pi
        out.append((t, c.update(t, tuple(read), tuple(float(p) for p in pct))))
    return out


def ever_bad(steps) -> set[int]:
    return {k for _, bad in steps for k in bad}


def operator(t):
    """Every joint back and forth at changing speeds, through slew 0 / 360 deg."""
    return (
        round(100 * math.sin(0.7 * t)),
        round(60 * math.sin(1.3 * t)),
        round(-80 * math.sin(0.9 * t + 1)),
        round(40 * math.sin(0.5 * t)),
    )


def test_a_healthy_crane_driven_every_way_is_plausible():
    assert ever_bad(drive(operator, 30.0, seed=1)) == set()
    assert ever_bad(drive(lambda t: (0, 0, 0, 0), 10.0, seed=2)) == set()


def test_a_push_against_the_end_stop_is_no_command():
    # inner boom up against its top, telescope out against its end: the joints stand
    start = (1.0, RANGES[1][1] - 0.5 * DEG, 2.0, 11.8)
    assert ever_bad(drive(lambda t: (0, 100, 0, 100), 5.0, start=start)) == set()


def test_a_stuck_encoder_on_a_driven_joint_is_implausible_within_a_window():
    stuck_at = {}

    def encoder(k, t, value):
        if k == 0 and t >= 2.0:
            return stuck_at.setdefault(k, value)
        return value

    steps = drive(lambda t: (50, 0, 0, 0), 5.0, encoder=encoder)
    first = next(t for t, bad in steps if bad)
    assert {k for _, bad in steps for k in bad} == {0}
    assert 2.0 < first <= 3.0


@pytest.mark.parametrize("joint, rate", [(0, 1.0 * DEG), (1, 1.0 * DEG), (2, 1.0 * DEG), (3, 0.01)])
def test_a_drift_of_a_joint_nobody_drives_is_implausible(joint, rate):
    def encoder(k, t, value):
        return value + rate * (t - 2.0) if k == joint and t >= 2.0 else value

    steps = drive(lambda t: (0, 0, 0, 0), 6.0, encoder=encoder)
    first = next(t for t, bad in steps if bad)
    assert ever_bad(steps) == {joint}
    assert 2.0 < first <= 3.5


def test_a_drift_inside_a_fast_motion_is_tolerated_and_seen_when_the_joint_stands():
    def encoder(k, t, value):
        return value + DEG * (t - 1.0) if k == 0 and t >= 1.0 else value

    steps = drive(lambda t: (100, 0, 0, 0) if t < 4.0 else (0, 0, 0, 0), 7.0, encoder=encoder)
    first = next(t for t, bad in steps if bad)
    assert 4.0 < first <= 5.5


def test_missing_inputs_restart_the_window():
    c = check()
    q, applied = (1.0, 1.5, 2.0, 3.0), (0.0, 0.0, 0.0, 0.0)
    for n in range(150):
        c.update(n * DT, q, applied)
    assert c.update(1.5, None, applied) == []
    # the encoder jumps while the inputs were gone: no verdict before a whole window again
    q2 = (1.0, 1.5 + 5 * DEG, 2.0, 3.0)
    verdicts = [c.update(1.5 + n * DT, q2, applied) for n in range(1, 99)]
    assert verdicts == [[]] * 98
    # a gap in the decisions is a restart too
    assert c.update(3.0, (1.0, 1.5 + 9 * DEG, 2.0, 3.0), applied) == []


def test_a_frozen_load_cell_is_implausible_only_when_the_model_moves():
    rng = random.Random(0)
    f = FrozenCheck(GATEWAY_DEFAULTS["frozen_reaction_n"])
    model = [40e3, 30e3, 35e3, 45e3]
    # healthy: noisy readings (0.01 kN steps) while the model moves a lot
    for _ in range(300):
        model[0] += 100.0
        readings = tuple(round(m + rng.gauss(0, 150), -1) for m in model)
        assert f.update(readings, tuple(model)) == []
    # cell 3 frozen, the boom stands: nothing to judge by
    frozen = round(model[2], -1)
    for _ in range(100):
        readings = (model[0] + rng.gauss(0, 150), model[1] + rng.gauss(0, 150), frozen, model[3])
        assert f.update(readings, tuple(model)) == []
    # the model's reaction of S3 moves past 2 kN: frozen cell 3 is implausible
    verdicts = []
    for _ in range(40):
        model[2] += 100.0
        readings = (
            model[0] + rng.gauss(0, 150),
            model[1] + rng.gauss(0, 150),
            frozen,
            model[3] + rng.gauss(0, 150),
        )
        verdicts.append(f.update(readings, tuple(model)))
    assert verdicts[:20] == [[]] * 20 and verdicts[-1] == [2]
    # no model estimate: nothing judged, and the reference starts again
    assert f.update(readings, None) == []
    assert f.update(readings, tuple(model)) == []


SEGMENT = st.tuples(st.floats(0.05, 1.5), st.tuples(*[st.integers(-100, 100)] * 4))


@settings(max_examples=60, deadline=None)
@given(
    segments=st.lists(SEGMENT, min_size=1, max_size=8),
    start=st.tuples(
        st.floats(0.0, 2 * math.pi),
        st.floats(*RANGES[1]),
        st.floats(*RANGES[2]),
        st.floats(*RANGES[3]),
    ),
    dead_s=st.sampled_from([0.0, 0.05, 0.1, 0.15, GATEWAY_DEFAULTS["plausibility_lag_s"]]),
    seed=st.integers(0, 2**16),
)
def test_any_healthy_operation_is_plausible(segments, start, dead_s, seed):
    """Random lever sequences through ramping valves, every joint against its end stops
    at times, the motion behind the spool by up to ``plausibility_lag_s``, noisy encoders
    at the DBC's resolution, applied speeds rounded to 1 % as ValveStatus sends them:
    never implausible (tools/plausibility_lag.py's session)."""
    assert healthy_session(segments, start, dead_s, 0.0, seed) is None
