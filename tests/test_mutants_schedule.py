"""gateway.core.schedule at its edges (table-driven): the cases that mutation testing
(tools/mutation.py) found unchecked. Periods are binary fractions, so the grid is exact."""

from __future__ import annotations

import pytest

from gateway.core.schedule import Schedule, periods_since

P = 0.125


@pytest.mark.parametrize(
    ("t", "anchor", "expected"),
    [
        (0.0, 0.0, 0),
        (P, 0.0, 1),  # on a send: that send
        (P - P * 0.5e-3, 0.0, 1),  # within the slack before it: that send too
        (P - P * 2e-3, 0.0, 0),  # before the slack: the one before
        (2.5 * P, 0.0, 2),
        (10.0 + 3 * P, 10.0, 3),  # from the anchor, not from 0
        (10.0 - P, 10.0, -1),  # before the anchor
        (10.0 - 0.5 * P, 10.0, -1),
    ],
)
def test_periods_since(t, anchor, expected) -> None:
    assert periods_since(t, anchor, P) == expected


@pytest.mark.parametrize(
    ("margin", "ok"),
    [(0.0, True), (P / 2, True), (P - 1e-9, True), (P, False), (P * 2, False), (-1e-9, False)],
)
def test_the_margin_is_in_0_to_the_period(margin, ok) -> None:
    if ok:
        s = Schedule(P, margin, 1.0)
        assert (s.period_s, s.margin_s, s.anchor_s) == (P, margin, 1.0)
    else:
        with pytest.raises(ValueError, match="margin"):
            Schedule(P, margin, 1.0)


@pytest.mark.parametrize(
    ("t", "expected"),
    [
        (1.0, 1.0 + P),  # on a send: the next one, strictly after
        (1.0 + P / 2, 1.0 + P),
        (1.0 + P, 1.0 + 2 * P),
        (1.0 + P - P * 0.5e-3, 1.0 + 2 * P),  # counted as on the send (the slack): next
        (1.0 - P / 2, 1.0),  # before the anchor
        (0.0, 1.0 - 7 * P),
    ],
)
def test_next_send_after(t, expected) -> None:
    s = Schedule(P, P / 4, 1.0)
    send = s.next_send_after(t)
    assert send == pytest.approx(expected, abs=1e-12)
    assert send > t


@pytest.mark.parametrize(
    ("t", "expected"),
    [
        (1.0, 1.0 + P - P / 4),  # decided for the send at 1.0: the next send's decision
        (1.0 - P / 4, 1.0 + P - P / 4),  # the decision for the send at 1.0 itself: the next
        (1.0 - P / 2, 1.0 - P / 4),  # before it: the decision for the send at 1.0
        (1.0 + P / 2, 1.0 + P - P / 4),
    ],
)
def test_next_decision_after(t, expected) -> None:
    s = Schedule(P, P / 4, 1.0)
    assert s.next_decision_after(t) == pytest.approx(expected, abs=1e-12)


def test_the_next_send_is_after_t_even_where_the_grid_is_finer_than_a_float() -> None:
    # at 8e9 s a float's step (9.5e-7 s) is coarser than the slack of a 1 us period:
    # the send the grid gives can round onto t itself; the next one is taken instead
    anchor, period = 8e9, 1e-6
    s = Schedule(period, 0.0, anchor)
    t = 8000000000.000001
    k = periods_since(t, anchor, period) + 1
    assert anchor + k * period == t  # the rounding this guards against
    send = s.next_send_after(t)
    assert send > t
    assert send == anchor + k * period + period
