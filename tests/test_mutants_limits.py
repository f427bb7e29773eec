"""gateway.core.limits rule by rule, each at its edge (table-driven, as panda's safety
tests): the cases that mutation testing (tools/mutation.py) found unchecked. The settings
are binary fractions, so every edge is exact."""

from __future__ import annotations

import dataclasses

import pytest

from gateway.core.limits import (
    ALL_ZERO,
    DIRECTIONS,
    IMPROVING_EPS,
    RETRACT,
    LimitPolicy,
    SafeMode,
    limits_command,
)
from gateway.crane.params import GatewaySettings
from gateway.network.values import Mode

S = dataclasses.replace(
    GatewaySettings(),
    lookahead_margin=2.0,
    wb_band_min=1 / 32,
    wb_stop=0.25,
    min_share_pct=12.5,
    fault_creep_pct=25.0,
    wb_hysteresis=1 / 16,
)
N = len(DIRECTIONS)
STOP = 0.25
BAND = 0.125  # 2.0 x |dwb| for dwb = -1/16


def test_the_directions_and_the_retract_direction() -> None:
    assert N == 8 and DIRECTIONS[0] == ("slew", 1) and DIRECTIONS[1] == ("slew", -1)
    assert DIRECTIONS[-1] == RETRACT == ("telescope", -1)
    assert ALL_ZERO == (0.0,) * 8
    assert SafeMode.NORMAL.value < SafeMode.REDUCING.value < SafeMode.RETRACT.value
    assert SafeMode.RETRACT.value < SafeMode.ALL_STOP.value


@pytest.mark.parametrize(
    ("wb", "dwb", "expected"),
    [
        (STOP + BAND * 0.5, -1 / 16, 0.5),  # half the band: half the speed
        (STOP + BAND * 0.5, +1 / 16, 0.5),  # the band takes |dwb|
        (STOP + BAND, -1 / 16, 1.0),  # the band's top
        (STOP + BAND * 4, -1 / 16, 1.0),  # above: never more than 1
        (STOP + BAND * 0.125, -1 / 16, 0.125),  # min_share exactly: kept
        (STOP + BAND * 0.0625, -1 / 16, 0.0),  # below min_share: 0
        (STOP + BAND * 0.124, -1 / 16, 0.0),  # just below it (min_share_pct / 100)
        (STOP, -1 / 16, 0.0),  # at the stop bound
        (STOP - 0.125, -1 / 16, 0.0),  # below it
        (STOP + 1 / 64, -1 / 128, 0.5),  # band_min (1/32) when 2 x |dwb| = 1/64 is narrower
        (STOP + 1 / 64, 0.0, 0.5),  # a standing joint: band_min
    ],
)
def test_ramp_at_each_edge(wb, dwb, expected) -> None:
    assert LimitPolicy(S).ramp(wb, dwb) == expected


def test_a_policy_starts_from_full_limits_and_keeps_its_settings() -> None:
    p = LimitPolicy(S)
    assert p.settings is S
    # falls at once from the initial 1.0: the ramp, nothing held from before
    assert p.limits(STOP + BAND * 0.5, (-1 / 16,) * N, SafeMode.NORMAL) == (0.5,) * N


@pytest.mark.parametrize("dwb", [None, (-1.0,) * N, (1.0,) * N])
def test_all_stop_is_all_zero_whatever_the_pose(dwb) -> None:
    assert LimitPolicy(S).limits(1.0, dwb, SafeMode.ALL_STOP) == ALL_ZERO


@pytest.mark.parametrize(
    ("mode", "dwb"),
    [
        (SafeMode.RETRACT, (1.0,) * N),  # retract mode, even with every direction improving
        (SafeMode.RETRACT, None),
        (SafeMode.NORMAL, None),  # pose unknown
        (SafeMode.REDUCING, None),
    ],
)
def test_retract_only_is_the_telescope_in_at_creep(mode, dwb) -> None:
    out = LimitPolicy(S).limits(1.0, dwb, mode)
    assert out == (0.0,) * 7 + (0.25,)


def test_reducing_mode_allows_the_improving_directions_at_creep() -> None:
    dwb = (1.0, -1.0, IMPROVING_EPS, 2 * IMPROVING_EPS, 0.0, -IMPROVING_EPS, 0.5, -0.5)
    out = LimitPolicy(S).limits(1.0, dwb, SafeMode.REDUCING)
    assert out == (0.25, 0.0, 0.0, 0.25, 0.0, 0.0, 0.25, 0.0)


def test_normal_mode_improving_full_else_the_ramp() -> None:
    wb = STOP + BAND * 0.5
    dwb = (1.0, -1 / 16, IMPROVING_EPS, 2 * IMPROVING_EPS, -1 / 16, 1 / 16, -1 / 16, 1.0)
    out = LimitPolicy(S).limits(wb, dwb, SafeMode.NORMAL)
    # exactly IMPROVING_EPS is not improving: the ramp (band_min 1/32: share 1.0 at 1/16)
    assert out == (1.0, 0.5, 1.0, 1.0, 0.5, 1.0, 0.5, 1.0)
    out = LimitPolicy(S).limits(STOP + 1 / 128, dwb, SafeMode.NORMAL)
    assert out[2] == 0.25  # (1/128) / band_min


def test_hold_increasing_zeroes_what_is_not_improving() -> None:
    dwb = (1.0, -1 / 16, IMPROVING_EPS, 2 * IMPROVING_EPS, 0.0, 0.0, 0.0, 0.0)
    out = LimitPolicy(S).limits(1.0, dwb, SafeMode.NORMAL, hold_increasing=True)
    assert out == (1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
    out = LimitPolicy(S).limits(1.0, dwb, SafeMode.NORMAL, hold_increasing=False)
    assert out == (1.0,) * N


def test_a_limit_falls_at_once_and_rises_only_with_the_hysteresis() -> None:
    p = LimitPolicy(S)
    d = (-1 / 16,) * N
    assert p.limits(STOP + BAND * 0.5, d, SafeMode.NORMAL)[0] == 0.5
    # wb up by less than the hysteresis: the ramp at wb - 1/16 is 0 -> stays at 0.5
    assert p.limits(STOP + BAND * 0.75, d, SafeMode.NORMAL)[0] == 0.5
    # up by the hysteresis and more: rises to the ramp at wb - 1/16
    assert p.limits(STOP + BAND * 0.5 + 1 / 16 + BAND * 0.25, d, SafeMode.NORMAL)[0] == 0.75
    # falls at once
    assert p.limits(STOP + BAND * 0.25, d, SafeMode.NORMAL)[0] == 0.25
    # equal: no rise needed, the same
    assert p.limits(STOP + BAND * 0.25, d, SafeMode.NORMAL)[0] == 0.25


def test_hold_sets_where_the_limits_rise_from() -> None:
    p = LimitPolicy(S)
    p.hold(ALL_ZERO)
    d = (-1 / 16,) * N
    # from 0: the ramp at wb - hysteresis (1/16 = 0.5 band) -> 0.5, not the ramp's 1.0
    assert p.limits(STOP + BAND, d, SafeMode.NORMAL) == (0.5,) * N
    p.hold((1.0,) * N)
    assert p.limits(STOP + BAND * 0.5, d, SafeMode.NORMAL) == (0.5,) * N


def test_a_fault_mode_is_remembered_as_the_last_limits() -> None:
    p = LimitPolicy(S)
    p.limits(1.0, None, SafeMode.ALL_STOP)
    d = (-1 / 16,) * N
    # after ALL_STOP the limits rise from 0 with the hysteresis
    assert p.limits(STOP + BAND, d, SafeMode.NORMAL) == (0.5,) * N


def test_limits_command_is_percent_in_order() -> None:
    shares = (0.0, 0.125, 0.25, 0.5, 0.75, 1.0, 0.0625, 0.375)
    cmd = limits_command(shares, Mode.NORMAL)
    assert cmd.percentages() == (0.0, 12.5, 25.0, 50.0, 75.0, 100.0, 6.25, 37.5)
    assert cmd.mode is Mode.NORMAL


@pytest.mark.parametrize("n", [N - 1, N + 1])
def test_one_dwb_per_direction_or_an_error(n) -> None:
    with pytest.raises(ValueError):
        LimitPolicy(S).limits(1.0, (-1 / 16,) * n, SafeMode.NORMAL)
