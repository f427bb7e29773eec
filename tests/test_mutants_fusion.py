"""gateway.core.fusion rule by rule, each at its edge (table-driven, as panda's safety
tests): the cases that mutation testing (tools/mutation.py) found unchecked."""

from __future__ import annotations

import dataclasses

import pytest

from gateway.core.fusion import (
    Channels,
    CrossMonitor,
    k2_effective,
    low_pass,
    measured_wb,
    payload_from_total,
)
from gateway.crane.params import G, GatewaySettings

# distinct numbers, so that a swapped operand or a changed constant shows
S = dataclasses.replace(
    GatewaySettings(),
    k2_per_wind_m_s=0.01,
    k2_wind_free_m_s=8.0,
    k2_motion=0.05,
    k2_motion_free_share=1.0,
    k2_max=0.3,
)


@pytest.mark.parametrize(
    ("k2_0", "wind", "share", "expected"),
    [
        (0.06, 0.0, 0.0, 0.06),  # calm, still: k2_0
        (0.06, 8.0, 1.0, 0.06),  # at both free bounds: still k2_0
        (0.06, 10.0, 1.0, 0.06 + 0.01 * 2.0),  # wind above its free bound
        (0.06, 7.0, 1.0, 0.06),  # below: not negative
        (0.06, 8.0, 3.0, 0.06 + 0.05 * 2.0),  # motion above its free share
        (0.06, 8.0, 0.5, 0.06),  # below: not negative
        (0.06, 12.0, 2.0, 0.06 + 0.04 + 0.05),  # both add
        (0.06, 40.0, 1.0, 0.3),  # capped at k2_max
        (0.29, 9.0, 1.0, 0.3),  # 0.30 exactly: the cap
        (0.35, 0.0, 0.0, 0.3),  # even a k2_0 above it
    ],
)
def test_k2_effective_at_each_edge(k2_0, wind, share, expected) -> None:
    assert k2_effective(S, k2_0, wind, share) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("reactions", "k1", "k2", "expected_wb", "expected_gu"),
    [
        ((1.0, 1.0, 1.0, 1.0), 0.25, 0.0, 1.0, 4.0),  # four equal supports: Wb = 1
        ((2.0, 1.0, 3.0, 4.0), 0.25, 0.2, 1.0 / (10.0 * 0.25 * 0.8) - 0.25, 10.0),
        ((0.0, 5.0, 5.0, 10.0), 0.25, 0.1, -0.1 / 0.9, 20.0),  # one lifted off
        ((0.0, 0.0, 0.0, 0.0), 0.25, 0.2, -0.25, 0.0),  # nothing on the supports
        ((-1.0, 0.0, 0.0, 0.0), 0.25, 0.2, -0.25, 0.0),  # a negative total is nothing too
        ((-1.0, 0.0, 0.0, 2.0), 0.5, 0.5, -1.0 / (1.0 * 0.5 * 0.5) - 1.0, 1.0),
    ],
)
def test_measured_wb_eq_5_1_and_the_empty_supports(
    reactions, k1, k2, expected_wb, expected_gu
) -> None:
    wb, gu = measured_wb(reactions, k1, k2)
    assert wb == pytest.approx(expected_wb, abs=1e-12)
    assert gu == pytest.approx(expected_gu, abs=1e-12)


@pytest.mark.parametrize(
    ("last", "value", "dt", "tau", "expected"),
    [
        (1.0, 3.0, 0.0, 1.0, 1.0),  # no time: unchanged
        (1.0, 3.0, -0.5, 1.0, 1.0),  # time backwards: unchanged, never away from value
        (1.0, 3.0, 0.25, 1.0, 1.5),  # a quarter of the way
        (1.0, 3.0, 0.5, 2.0, 1.5),  # dt / tau, not dt * tau
        (1.0, 3.0, 1.0, 1.0, 3.0),  # one tau: value whole
        (1.0, 3.0, 5.0, 1.0, 3.0),  # more: value whole, no overshoot
        (3.0, 1.0, 0.25, 1.0, 2.5),  # downward too
    ],
)
def test_low_pass_steps(last, value, dt, tau, expected) -> None:
    assert low_pass(last, value, dt, tau) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("total_n", "self_mass", "expected"),
    [
        (1000.0 * G, 800.0, 200.0),
        (800.0 * G, 800.0, 0.0),
        (700.0 * G, 800.0, 0.0),  # never negative
        (0.0, 0.0, 0.0),
    ],
)
def test_payload_from_total(total_n, self_mass, expected) -> None:
    assert payload_from_total(total_n, self_mass) == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize(
    ("model", "measured", "fused", "disagreement"),
    [(0.5, 0.2, 0.2, 0.3), (0.2, 0.5, 0.2, 0.3), (-0.1, 0.4, -0.1, 0.5), (0.3, 0.3, 0.3, 0.0)],
)
def test_channels_fuse_to_the_lower_and_disagree_by_the_distance(
    model, measured, fused, disagreement
) -> None:
    c = Channels(model, measured)
    assert c.wb_fused == fused
    assert c.disagreement == pytest.approx(disagreement, abs=1e-12)


def test_cross_monitor_debounces_at_its_edges() -> None:
    m = CrossMonitor(tolerance=0.25, debounce_s=0.5)
    assert m.agreeing() is True
    assert m.update(Channels(0.5, 0.25), 0.0) is False  # exactly the tolerance: agreeing
    assert m.agreeing() is True
    assert m.update(Channels(0.5, 0.2), 1.0) is False  # above it: the debounce starts
    assert m.agreeing() is False
    assert m.update(Channels(0.5, 0.2), 1.49) is False  # not yet
    assert m.update(Channels(0.2, 0.5), 1.5) is True  # exactly the debounce: raised
    assert m.update(Channels(0.5, 0.2), 9.0) is True  # still since 1.0
    assert m.update(Channels(0.5, 0.26), 9.1) is False  # back inside: reset at once
    assert m.agreeing() is True
    assert m.update(Channels(0.5, 0.0), 10.0) is False  # a new start, a new debounce
    assert m.update(Channels(0.5, 0.0), 10.4) is False
    assert m.update(Channels(0.5, 0.0), 10.5) is True


def test_cross_monitor_with_no_debounce_raises_at_once() -> None:
    m = CrossMonitor(tolerance=0.1, debounce_s=0.0)
    assert m.update(Channels(0.5, 0.3), 2.0) is True
