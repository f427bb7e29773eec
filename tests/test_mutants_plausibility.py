"""gateway.core.plausibility at its edges (table-driven, as panda's safety tests): exact
binary-fraction motions, so each bound is met exactly. The cases that mutation testing
(tools/mutation.py) found unchecked."""

from __future__ import annotations

import math

import pytest

from gateway.core.plausibility import MAX_GAP_S, FrozenCheck, MotionCheck, ResidualCheck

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
        (0.0, 50.0, True),  # slower than 1 unit/s (every real joint is): the same
        (10.0, -50.0, True),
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


def late_stop(lag, late, **kw):
    """100 % for half a window, then 0; the joint goes on moving ``late`` after the sample
    that closed the valve (tolerance 0: any travel beyond the envelope is seen)."""
    c = (
        MotionCheck((1.0,) * 4, RANGES, 1.0, 0.0, (0.0,) * 4, **kw)
        if lag is None
        else check(tolerance=0.0, lag=lag)
    )
    q, out = 5.0, []
    for n in range(W + 1):
        t = DT * n
        out.append(c.update(t, (1.0, q, 5.0, 5.0), (0.0, 100.0 if t < 0.5 else 0.0, 0.0, 0.0)))
        q += DT if t < 0.5 + late else 0.0
    return out[-1]


@pytest.mark.parametrize("lag", [0.125, 0.1875, 0.25])
def test_the_lag_allowed_is_lag_s_no_more_no_less(lag) -> None:
    # the joint's speed seen at a sample is held to the applied speeds of the lag_s before
    # it: motion still seen lag_s after the valve closed is beyond the lag
    assert late_stop(lag, lag - DT) == []
    assert late_stop(lag, lag) == [1]


def test_without_a_lag_argument_the_motion_may_not_lag() -> None:
    assert late_stop(None, 0.0) == []
    assert late_stop(None, DT) == [1]
    assert late_stop(None, DT) == late_stop(0.0, DT)


@pytest.mark.parametrize(("rate", "bad"), [(0.375, False), (0.3125, True)])
def test_the_tolerance_counts_the_travel_commanded_from_the_opening_sample(rate, bad) -> None:
    # the valve opens at 0.25 s, the joint starts a lag (0.25 s) later at ``rate`` of the
    # commanded speed. At 1.0 s: the envelope's lowest travel is 0.5625 (9 samples after the
    # lag), the joint moved 0.5 * rate; commanded since the opening 0.78125 (half a sample
    # at the step, then 12), of which the tolerance 0.5 allows 0.390625: 0.375 is inside
    # (beyond 0.375), 0.3125 not (beyond 0.40625)
    c = check(tolerance=0.5, lag=0.25)
    q, out = 5.0, []
    for n in range(W + 1):
        t = DT * n
        out.append(c.update(t, (1.0, q, 5.0, 5.0), (0.0, 100.0 if t >= 0.25 else 0.0, 0.0, 0.0)))
        q += rate * DT if t >= 0.5 else 0.0
    assert (out[-1] == [1]) is bad


def test_the_end_stop_margin_scales_with_the_window() -> None:
    # window 2 s, creep 0.25/s: the margin is 0.25 * 0.25 * 2 = 0.125 at each end
    creep = (0.0, 0.25, 0.0, 0.0)
    for start, pct, bad in [(9.875, 100.0, []), (9.8125, 100.0, [1]), (0.125, -100.0, [])]:
        c = check(tolerance=0.25, creep=creep, window=2.0)
        assert run(c, 0.0, pct, 2 * W + 1, start=start)[-1] == bad, start


def test_a_check_configured_with_a_joint_missing_is_refused() -> None:
    # three ranges for four joints (or creeps): refused when built, not on the first motion
    with pytest.raises(ValueError):
        MotionCheck((1.0,) * 4, RANGES[:3], 1.0, 0.5, (0.0,) * 4)
    with pytest.raises(ValueError):
        MotionCheck((1.0,) * 4, RANGES, 1.0, 0.5, (0.0,) * 3)


def stands_first(window, stand_steps, steps, tolerance=0.0):
    """Commanded at 100 % throughout; the joint stands for ``stand_steps`` and then follows
    exactly: the bad lists, step by step."""
    c = check(tolerance=tolerance, window=window)
    q, out = 5.0, []
    for n in range(steps):
        out.append(c.update(DT * n, (1.0, q, 5.0, 5.0), (0.0, 100.0, 0.0, 0.0)))
        q += DT if n >= stand_steps else 0.0
    return out


def test_what_is_older_than_the_window_is_forgotten() -> None:
    # the joint stood over the first two steps: judged bad until the window, exactly 1 s,
    # no longer reaches back to them
    out = stands_first(1.0, 2, W + 4)
    assert out[W] == [1] and out[W + 1] == [1]
    assert out[W + 2] == [] and out[W + 3] == []


def test_creep_is_allowed_per_second_of_a_longer_window() -> None:
    creep = (0.0, 0.25, 0.0, 0.0)  # 0.5 over a 2 s window
    assert run(check(creep=creep, window=2.0), 0.25, 0.0, 2 * W + 1)[-1] == []
    assert run(check(creep=creep, window=2.0), 0.3125, 0.0, 2 * W + 1)[-1] == [1]


def test_an_encoder_freezing_after_a_lagged_start_is_seen_at_the_tolerance() -> None:
    # the valve opens at 0.5 s and the joint follows a lag (0.25 s) late at full speed, then its
    # encoder freezes at 2.0 s while the valve stays open. Over the 1 s window the travel
    # missing grows by 1 per second: beyond the tolerance (0.5 of the 1.0 commanded) from
    # 0.5625 s on, whatever the envelope was wide by at the start
    c = check(tolerance=0.5, lag=0.25)
    q, first = 5.0, None
    for n in range(round(3.0 / DT) + 1):
        t = DT * n
        bad = c.update(t, (1.0, q, 5.0, 5.0), (0.0, 100.0 if t >= 0.5 else 0.0, 0.0, 0.0))
        if t < 2.0:
            assert bad == [], t
        elif bad and first is None:
            first = t
        q += DT if 0.75 <= t < 2.0 else 0.0
    assert first == 2.5625


# -- the load cells' residual CUSUM: 1 kN allowance, 500 N s alarm, steps of DT ---------------


def residuals(unexplained, steps, check=None):
    """``check`` (a new one by default) fed ``unexplained`` at 0, DT, ... ``steps`` DT; the
    implausible cells after each update."""
    check = check or ResidualCheck(allowance_n=1000.0, alarm_n_s=500.0)
    return [check.update(DT * n, unexplained) for n in range(steps + 1)], check


def test_the_alarm_is_beyond_the_sum_not_at_it() -> None:
    # 1.6 kN beyond the allowance: 100 N s per step, from 0 at the first update; exactly
    # 500 N s after five steps is not yet the alarm, the sixth is
    out, _ = residuals((0.0, 2600.0, 0.0, 0.0), 6)
    assert out[:6] == [[]] * 6
    assert out[6] == [1]


def test_the_first_residuals_only_start_the_clock() -> None:
    # with no earlier update there is no time to integrate over, however large they are
    check = ResidualCheck(allowance_n=1000.0, alarm_n_s=500.0)
    assert check.update(3.0, (0.0, 0.0, 1e6, 0.0)) == []
    assert check.sums == [0.0] * 4


def test_of_equal_residuals_the_lowest_numbered_cell_accumulates() -> None:
    out, check = residuals((2600.0, 0.0, 2600.0, 0.0), 6)
    assert out[6] == [0]
    assert check.sums[2] == 0.0
