"""gateway.core.schedule: one decision per send, margin_s before it, at any clock's magnitude."""

from __future__ import annotations

import itertools

import pytest

from gateway.core.schedule import Schedule


@pytest.mark.parametrize("anchor", [0.0, 3.7, 1_704_067_200.000190, 8e9])
def test_decisions_follow_the_sends_once_each(anchor: float) -> None:
    s = Schedule(0.010, 0.0025, anchor)
    t = anchor - 0.0025
    times = []
    for _ in range(1000):
        t_next = s.next_decision_after(t)
        assert t_next > t  # always progresses, even where floats are coarse
        times.append(t_next)
        t = t_next
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert min(gaps) == pytest.approx(0.010, abs=1e-6)
    assert max(gaps) == pytest.approx(0.010, abs=1e-6)
    assert times[0] == pytest.approx(anchor + 0.010 - 0.0025, abs=1e-6)


def test_a_late_decision_is_for_the_next_send_and_the_grid_goes_on() -> None:
    s = Schedule(0.010, 0.002, 100.0)  # sends at 100.00, 100.01, ...; decisions at .008, ...
    assert s.next_decision_after(100.008) == pytest.approx(100.018, abs=1e-9)
    # decided at 100.0095 (late: 1.5 ms after it was due, before the send of 100.01):
    assert s.next_decision_after(100.0095) == pytest.approx(100.018, abs=1e-9)
    # decided after the send it was for (100.0105): the next one is still on the grid
    assert s.next_decision_after(100.0105) == pytest.approx(100.018, abs=1e-9)
    # a loop 35 ms behind: the next decision is the grid's next, no catching up
    assert s.next_decision_after(100.043) == pytest.approx(100.048, abs=1e-9)


def test_the_margin_must_fit_in_the_period() -> None:
    with pytest.raises(ValueError):
        Schedule(0.010, 0.010, 0.0)
