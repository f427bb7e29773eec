"""gateway.core.plausibility at its edges (table-driven, as panda's safety tests): exact
binary-fraction motions, so each bound is met exactly. The cases that mutation testing
(tools/mutation.py) found unchecked."""

from __future__ import annotations

import math

import pytest

from gateway.core.plausibility import MAX_GAP_S, FrozenCheck, MotionCheck

DT = 0.0625
RANGES = (None, (0.0, 10.0), (0.0, 10.0), (0.0, 10.0))


def check(tolerance=0.5, creep=(0.0,) * 4, lag=0.0, window=1.0) -> MotionCheck:
    return MotionCheck((1.0,) * 4, RANGES, window, tolerance, creep, lag)


def run(c, rate, pct, steps, start=5.0, t0=0.0, joint=1):
    """Joint ``joint`` moving at ``rate``/s with ``pct`` applied on it: the bad lists."""
    out = []
    for n in range(steps):
        q = [1.0, 5.0, 5.0, 5.0]
        q[joint] = start + rate * DT * n
        applied = [0.0] * 4
        applied[joint] = pct
        out.append(c.update(t0 + DT * n, tuple(q), tuple(applied)))
    return out


W = round(1.0 / DT)  # steps in a window


@pytest.mark.parametrize(
    ("rate", "pct", "bad"),
    [
        (0.0, 0.0, False),  # standing, nothing applied
        (1.0, 100.0, False),  # as commanded
        (0.5, 100.0, False),  # half the travel off: the tolerance exactly
        (0.4375, 100.0, True),  # more than that
        (0.0, 100.0, True),  # commanded, not moving
        (-1.0, 100.0, True),  # the wrong way
        (0.5, 0.0, True),  # moving with nothing applied
        (-0.5, -100.0, False),  # backwards, half
        (-0.4375, -100.0, True),
        (1.5, 100.0, False),  # half again as fast: beyond the envelope by the tolerance
        (1.5625, 100.0, True),
    ],
)
def test_travel_against_the_applied_speed(rate, pct, bad) -> None:
    out = run(check(), rate, pct, W + 3)
    assert all(b == [] for b in out[:W])  # less than a window: nothing judged
    assert (out[W] == [1]) is bad  # the window's span exactly: judged
    assert (out[-1] == [1]) is bad


def test_creep_is_allowed_per_second() -> None:
    creep = (0.0, 0.25, 0.0, 0.0)
    assert run(check(creep=creep), 0.25, 0.0, W + 1)[-1] == []
    assert run(check(creep=creep), 0.3125, 0.0, W + 1)[-1] == [1]


def test_a_second_sample_at_one_instant_changes_nothing() -> None:
    c = check()
    out = run(c, 0.0, 100.0, W + 1)
    assert out[-1] == [1]
    t = DT * W
    assert c.update(t, (1.0, 9.0, 5.0, 5.0), (0.0,) * 4) == [1]  # the same time: ignored


def test_a_gap_restarts_the_window() -> None:
    c = check()
    run(c, 0.0, 100.0, W + 1)
    t = DT * W + MAX_GAP_S + 0.01  # more than MAX_GAP_S on
    assert c.update(t, (1.0, 5.0, 5.0, 5.0), (0.0, 100.0, 0.0, 0.0)) == []
    assert c.bad == []
    out = run(c, 0.0, 100.0, W + 1, t0=t + DT)
    assert out[W - 2] == [] and out[-1] == [1]


def test_a_step_of_max_gap_exactly_goes_on() -> None:
    c = check()
    run(c, 0.0, 100.0, W + 1, t0=-1.0)  # up to t = 0.0, a window of it
    assert MAX_GAP_S == 0.1
    assert c.update(0.1, (1.0, 5.0, 5.0, 5.0), (0.0, 100.0, 0.0, 0.0)) == [1]


def test_a_missing_input_resets_and_needs_a_whole_window_again() -> None:
    c = check()
    run(c, 0.0, 100.0, W + 1)
    assert c.update(DT * (W + 1), None, (0.0,) * 4) == []
    assert c.bad == []
    assert c.update(DT * (W + 2), (1.0, 5.0, 5.0, 5.0), None) == []
    out = run(c, 0.0, 100.0, W + 1, t0=DT * (W + 3))
    assert out[W - 1] == [] and out[W] == [1]


@pytest.mark.parametrize(
    ("start", "pct", "bad"),
    [
        (10.0, 100.0, False),  # pushing up at the upper stop: not moving is right
        (0.0, -100.0, False),  # down at the lower stop
        (0.0, 100.0, True),  # up at the lower stop: it should move
        (10.0, -100.0, True),
    ],
)
def test_a_push_at_an_end_stop(start, pct, bad) -> None:
    assert (run(check(), 0.0, pct, W + 1, start=start)[-1] == [1]) is bad


def test_the_end_stop_margin_is_a_quarter_of_the_windows_creep() -> None:
    creep = (0.0, 0.5, 0.0, 0.0)  # margin 0.25 * 0.5 * 1.0 = 0.125 at each end
    for start, pct, bad in [(9.875, 100.0, []), (9.75, 100.0, [1]), (0.125, -100.0, [])]:
        c = check(tolerance=0.25, creep=creep)
        assert run(c, 0.0, pct, W + 1, start=start)[-1] == bad, start
    assert run(check(0.25, creep), 0.0, -100.0, W + 1, start=0.25)[-1] == [1]


def test_the_slew_has_no_end_stop_and_unwraps() -> None:
    c = check()
    out = []
    for n in range(W + 1):
        q = ((2 * math.pi - 0.25 + DT * n) % (2 * math.pi), 5.0, 5.0, 5.0)
        out.append(c.update(DT * n, q, (100.0, 0.0, 0.0, 0.0)))
    assert out[-1] == []
    assert run(check(), 0.0, 100.0, W + 1, start=0.0, joint=0)[-1] == [0]


def test_the_lag_lets_the_joint_follow_a_falling_speed_late() -> None:
    # 100 % for half a window, then 0; the joint keeps moving for the lag
    def go(lag, late):
        c = check(tolerance=0.0, lag=lag)
        q, out = 5.0, []
        for n in range(W + 1):
            t = DT * n
            pct = 100.0 if t < 0.5 else 0.0
            out.append(c.update(t, (1.0, q, 5.0, 5.0), (0.0, pct, 0.0, 0.0)))
            q += DT if t < 0.5 + late else 0.0
        return out[-1]

    assert go(0.25, 0.125) == []  # within the lag
    assert go(0.0, 0.125) == [1]  # no lag allowed
    assert go(0.25, 0.0) == []  # on time is within the envelope too


@pytest.mark.parametrize(
    ("steps", "bad"),
    [
        # (readings, model) in turn, and the frozen supports after each
        ([((1.0,), (100.0,), []), ((1.0,), (200.0,), []), ((1.0,), (260.0,), [0])], None),
        ([((1.0,), (100.0,), []), ((1.0,), (250.0,), [])], "150 exactly: not frozen"),
        ([((1.0,), (100.0,), []), ((1.0,), (-60.0,), [0])], "either way"),
        ([((1.0,), (100.0,), []), ((2.0,), (300.0,), []), ((2.0,), (400.0,), [])], "moved"),
        ([((1.0,), (100.0,), []), ((None,), (300.0,), []), ((1.0,), (300.0,), [])], "lost"),
        ([((1.0,), (100.0,), []), ((1.0,), None, []), ((1.0,), (300.0,), [])], "no model"),
    ],
)
def test_frozen_load_cells(steps, bad) -> None:
    c = FrozenCheck(150.0, supports=1)
    for readings, model, expected in steps:
        assert c.update(readings, model) == expected


def test_frozen_load_cells_are_judged_each_on_its_own() -> None:
    c = FrozenCheck(150.0)
    assert c.update((1.0, 2.0, 3.0, 4.0), (0.0, 0.0, 0.0, 0.0)) == []
    assert c.update((1.0, 2.5, 3.0, None), (200.0, 200.0, 0.0, 200.0)) == [0]
    assert c.update((1.0, 2.5, 3.0, 4.0), (200.0, 400.0, 160.0, 200.0)) == [0, 1, 2]
