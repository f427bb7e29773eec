"""gateway.core.decide's small parts rule by rule, each at its edge (table-driven, as
panda's safety tests): the safe-state table, the valve check, the readings' estimates.
The cases that mutation testing (tools/mutation.py) found unchecked."""

from __future__ import annotations

import dataclasses
import math

import pytest
from rigs import GW, PAPER_START, PERIOD, CoreRig
from test_core import CELL, bad_crc, flip_crc, valve_status, wind_frames, wind_rig

from gateway.core.decide import (
    SAFE_STATES,
    SPEED_SIGNIFICANCE,
    VALVE_SLACK_S,
    VALVE_TOLERANCE_PCT,
    Readings,
    ValveCheck,
    _over,
    safe_state,
)
from gateway.core.fusion import k2_effective
from gateway.core.limits import SafeMode
from gateway.crane.joints import JOINTS, Joints
from gateway.crane.params import GatewaySettings
from gateway.crane.stability import CraneModel, indicator
from gateway.network.faults import BUS, FUSION, INTERNAL, Fault, FaultKind
from gateway.network.messages import ENCODERS, OPERATOR, OUTRIGGERS, SENSORS, VALVES, WIND
from gateway.network.values import (
    JointReading,
    Mode,
    OutriggerReading,
    SensorStatus,
    StopReason,
    ValveReading,
    WatchdogState,
)

K = FaultKind
OK = SensorStatus.OK


@pytest.mark.parametrize(
    ("message", "kind", "expected"),
    [
        *[(m, K.TIMEOUT, (SafeMode.RETRACT, StopReason.FAULT)) for m in ENCODERS],
        *[(m, K.BAD_CRC, (SafeMode.REDUCING, StopReason.FAULT)) for m in OUTRIGGERS],
        (FUSION, K.MODEL_MISMATCH, (SafeMode.REDUCING, StopReason.MODEL_MISMATCH)),
        (VALVES, K.VALVE_MISMATCH, (SafeMode.ALL_STOP, StopReason.VALVE)),
        (BUS, K.BUS_TIMEOUT, (SafeMode.ALL_STOP, StopReason.FAULT)),
        (INTERNAL, K.INTERNAL, (SafeMode.ALL_STOP, StopReason.FAULT)),
        (OPERATOR, K.TIMEOUT, (SafeMode.NORMAL, None)),
        (WIND, K.TIMEOUT, (SafeMode.NORMAL, None)),
        ("SomethingElse", K.TIMEOUT, (SafeMode.ALL_STOP, StopReason.FAULT)),  # strictest
        # never clearing kinds: the strictest whatever the source
        (OPERATOR, K.SPOOFED_TX, (SafeMode.ALL_STOP, StopReason.FAULT)),
        (WIND, K.INTERNAL, (SafeMode.ALL_STOP, StopReason.FAULT)),
    ],
)
def test_the_safe_state_of_each_fault(message, kind, expected) -> None:
    assert safe_state(Fault(message, kind)) == expected


def test_the_safe_state_table_has_every_source() -> None:
    assert set(SAFE_STATES) == {
        *ENCODERS,
        *OUTRIGGERS,
        FUSION,
        VALVES,
        BUS,
        INTERNAL,
        OPERATOR,
        WIND,
    }


LIMITS = (50.0, 40.0, 30.0, 20.0, 10.0, 0.0, 100.0, 60.0)  # pos, neg per joint


@pytest.mark.parametrize(
    ("applied", "over"),
    [
        ((0.0, 0.0, 0.0, 0.0), False),
        ((65.0, -35.0, 25.0, -75.0), False),  # every one at limit + tolerance exactly
        ((65.01, 0.0, 0.0, 0.0), True),  # slew +: 50 + 15
        ((-55.01, 0.0, 0.0, 0.0), True),  # slew -: 40 + 15
        ((-55.0, 0.0, 0.0, 0.0), False),
        ((0.0, 45.01, 0.0, 0.0), True),  # inner +: 30 + 15
        ((0.0, 45.0, 0.0, 0.0), False),
        ((0.0, -35.01, 0.0, 0.0), True),  # inner -: 20 + 15
        ((0.0, 0.0, 25.01, 0.0), True),  # outer +: 10 + 15
        ((0.0, 0.0, -15.01, 0.0), True),  # outer -: 0 + 15
        ((0.0, 0.0, -15.0, 0.0), False),
        ((0.0, 0.0, 0.0, 115.01), True),  # telescope +: 100 + 15
        ((0.0, 0.0, 0.0, -75.01), True),  # telescope -: 60 + 15
        ((0.0, 0.0, 0.0, 115.0), False),
    ],
)
def test_over_a_limit_by_the_tolerance(applied, over) -> None:
    assert VALVE_TOLERANCE_PCT == 15.0
    assert _over(applied, LIMITS) is over


def _valves(*pct: float, watchdog=WatchdogState.ACTIVE) -> ValveReading:
    return ValveReading(*pct, watchdog)


def test_a_tripped_watchdog_is_a_fault_even_when_the_valves_are_not_followed() -> None:
    check = ValveCheck(0.35, follows=False)
    active: set[Fault] = set()
    check.check(_valves(0, 0, 0, 0, watchdog=WatchdogState.TRIPPED), 0.0, active)
    assert active == {Fault(VALVES, K.VALVE_WATCHDOG)}
    active = set()
    check.check(_valves(100, 100, 100, 100), 0.0, active)
    for t in (1.0, 2.0):  # never followed: never a mismatch
        check.check(_valves(100, 100, 100, 100), t, active)
    assert active == set()


@pytest.mark.parametrize(
    "watchdog", [WatchdogState.INIT, WatchdogState.ACTIVE, WatchdogState.STOPPED]
)
def test_other_watchdog_states_are_no_fault(watchdog) -> None:
    active: set[Fault] = set()
    ValveCheck(0.35).check(_valves(0, 0, 0, 0, watchdog=watchdog), 0.0, active)
    assert active == set()


def test_valves_over_the_limits_for_longer_than_the_slack_are_a_mismatch() -> None:
    check = ValveCheck(0.35)
    mismatch = Fault(VALVES, K.VALVE_MISMATCH)
    check.sent(0.0, (0.0,) * 8)
    over = _valves(50, 0, 0, 0)
    for t, expected in [(0.0, False), (0.1, False), (VALVE_SLACK_S, False), (0.2001, True)]:
        active: set[Fault] = set()
        check.check(over, t, active)
        assert (mismatch in active) is expected, t
    active = set()
    check.check(_valves(0, 0, 0, 0), 0.3, active)  # back within: the slack starts again
    check.check(over, 0.4, active)
    check.check(over, 0.6, active)
    assert active == set()


def test_nothing_sent_yet_is_nothing_to_be_over() -> None:
    active: set[Fault] = set()
    check = ValveCheck(0.35)
    for t in (0.0, 1.0, 2.0):
        check.check(_valves(100, 100, 100, 100), t, active)
    assert active == set()


def test_the_valves_are_held_to_the_highest_limit_of_their_reaction_time() -> None:
    check = ValveCheck(0.35)  # horizon 0.55 s
    assert check.horizon_s == pytest.approx(0.35 + VALVE_SLACK_S)
    check.sent(0.0, (100.0,) * 8)
    check.sent(0.5, (0.0,) * 8)  # falling: the valves may still follow the 100 %
    active: set[Fault] = set()
    for t in (0.5, 0.55, 0.6):
        check.check(_valves(90, 0, 0, 0), t, active)
    assert active == set()
    check.sent(0.56, (0.0,) * 8)  # 0.56 - 0.0 > 0.55: the 100 % has left the window
    for t in (0.6, 0.7, 0.85):
        check.check(_valves(90, 0, 0, 0), t, active)
    assert Fault(VALVES, K.VALVE_MISMATCH) in active


def test_the_window_keeps_a_limit_sent_the_horizon_ago_exactly() -> None:
    check = ValveCheck(0.3)
    h = check.horizon_s
    check.sent(0.0, (100.0,) * 8)
    check.sent(h, (0.0,) * 8)  # h - 0 is not above the horizon: the 100 % stays
    active: set[Fault] = set()
    for t in (h, h + 0.1, h + 0.3):
        check.check(_valves(90, 0, 0, 0), t, active)
    assert active == set()


S = dataclasses.replace(GatewaySettings(), reaction_tau_s=0.25, outrigger_full_extension_m=1.25)
SPEEDS = {"slew": 0.2, "inner": 0.05, "outer": 0.05, "telescope": 0.3}


def test_readings_start_empty() -> None:
    r = Readings(S, frozenset({"slew"}), SPEEDS)
    assert r.joint_speed == {"slew": 0.0, "inner": 0.0, "outer": 0.0, "telescope": 0.0}
    assert r.extension_m == [1.25] * 4
    assert r.reaction_n == [None] * 4 and r.reading_n == [None] * 4
    assert all(math.isnan(x) for x in r.reactions_or_nan())
    assert r.payload_kg is None and r.operator is None and r.wind_m_s is None
    assert r.valve is None and r.fresh == set()


def test_each_joint_filter_has_its_own_encoders_noise() -> None:
    r = Readings(S, frozenset({"slew"}), SPEEDS)
    assert r.filters["telescope"].r == S.telescope_noise_m**2
    for j in ("slew", "inner", "outer"):
        assert r.filters[j].r == S.encoder_noise_rad**2
    assert [j for j, f in r.filters.items() if f.wraps] == ["slew"]


def test_joint_speed_is_the_filters_where_it_stands_out_of_its_noise() -> None:
    r = Readings(S, frozenset({"slew"}), SPEEDS)
    r.take_joint(JointReading("inner", 1.0, OK), 10.0)
    assert r.joint_speed["inner"] == 0.0  # one reading: no speed yet
    for i in range(1, 51):  # 0.04 rad/s, as the valve applies
        r.take_joint(JointReading("inner", 1.0 + 0.0004 * i, OK), 10.0 + 0.01 * i, 0.04)
    assert r.joint_speed["inner"] == pytest.approx(0.04, rel=0.05)
    assert r.joint_value["inner"] == pytest.approx(1.02)  # the pose is the reading
    for i in range(51, 101):  # stands, the valve closed
        r.take_joint(JointReading("inner", 1.02, OK), 10.0 + 0.01 * i, 0.0)
    assert r.joint_speed["inner"] == 0.0


def test_a_wrapping_joint_is_unwrapped_and_the_others_are_not() -> None:
    r = Readings(S, frozenset({"slew"}), SPEEDS)
    for i in range(40):  # 0.1 rad/s across 0 / 2 pi
        q = (2 * math.pi - 0.02 + 0.001 * i) % (2 * math.pi)
        r.take_joint(JointReading("slew", q, OK), 0.01 * i)
        r.take_joint(JointReading("telescope", 3.0 - 0.0025 * i, OK), 0.01 * i)
    assert r.joint_speed["slew"] == pytest.approx(0.1, rel=0.05)
    assert r.joint_speed["telescope"] == pytest.approx(-0.25, rel=0.05)


def test_reactions_are_low_passed_from_the_first_reading() -> None:
    r = Readings(S, frozenset(), SPEEDS)
    r.take_outrigger(OutriggerReading(2, 1000.0, 0.5, OK), 1.0)
    assert r.reaction_n[2] == 1000.0 and r.reading_n[2] == 1000.0
    assert r.extension_m == [1.25, 1.25, 0.5, 1.25]
    r.take_outrigger(OutriggerReading(2, 2000.0, 0.75, OK), 1.125)  # dt / tau = 0.5
    assert r.reaction_n[2] == pytest.approx(1500.0)
    assert r.reading_n[2] == 2000.0 and r.reaction_time[2] == 1.125
    assert r.reactions_or_nan()[2] == pytest.approx(1500.0)
    assert math.isnan(r.reactions_or_nan()[0])


def test_joints_in_order() -> None:
    r = Readings(S, frozenset(), SPEEDS)
    for j, v in [("telescope", 4.0), ("slew", 1.0), ("outer", 3.0), ("inner", 2.0)]:
        r.take_joint(JointReading(j, v, OK), 0.0)
    q = r.joints()
    assert (q.slew, q.inner, q.outer, q.telescope) == (1.0, 2.0, 3.0, 4.0)


# --- the look-ahead stop, on the whole core ---------------------------------------------


@pytest.mark.parametrize(("payload", "telescope"), [(570.0, 4.5), (620.0, 4.0)])
def test_valves_that_ignore_the_limits_are_stopped_by_the_look_ahead(model, payload, telescope):
    """Variant III's slew with more cargo than it can take, on a crane whose valves do not
    apply the limits (only GatewayStop: the spools ramp to 0 in 0.3 s): the look-ahead at
    the measured speed sends LOOKAHEAD with Wb still above the stop bound, early enough
    that the true Wb never goes below 0 (without it, or with the measured speed left out,
    it goes below)."""
    pose = Joints.from_human(135.0, 112.0, 147.0, telescope)
    r = CoreRig(model, payload_kg=payload, pose=pose)
    r.run(1.5)
    r.sensors.request = (-100.0, 0.0, 0.0, 0.0)
    speed = model.params.drive_speeds["slew"]
    applied, stops, true_wb = 0.0, [], []
    for _ in range(1000):
        target = -100.0 if r.last.stop is None else 0.0
        applied += max(-100.0 * PERIOD / 0.3, min(100.0 * PERIOD / 0.3, target - applied))
        r.pose = r.pose._replace(slew=r.pose.slew + applied / 100.0 * speed * PERIOD)
        r.run(PERIOD)
        true_wb.append(model.evaluate(r.pose, payload).wb)
        if r.last.stop is not None:
            stops.append(r.last)
    first = stops[0]
    assert first.stop.reason is StopReason.LOOKAHEAD
    assert first.status.wb_fused > r.core.settings.wb_stop
    assert min(true_wb) > 0.0, min(true_wb)


# --- receive, the terminal decisions, the estimates on the whole core ------------------


def test_receive_says_when_every_sensor_is_fresh(model) -> None:
    r = CoreRig(model)
    r.run(0.5)
    frames = r.sensors.frames(r.pose)
    decoded = [GW.decode(f.arbitration_id, f.data) for f in frames]
    got = [r.core.receive(d, r.t) for d in decoded]
    # True from the frame that completes the set of sensors (the remote is not one)
    seen = [set(SENSORS) <= {d.message for d in decoded[: i + 1]} for i in range(len(frames))]
    assert got == seen and got[-1] and not got[0]
    r.core.decide(r.t)  # a decision starts the next set
    again = r.sensors.frames(r.pose)
    assert r.core.receive(GW.decode(again[0].arbitration_id, again[0].data), r.t) is False
    rejected = bad_crc(again[1])  # turned down by the validator: nothing new either
    assert r.core.receive(GW.decode(rejected.arbitration_id, rejected.data), r.t) is False
    assert r.core.rejected is FaultKind.BAD_CRC


def test_shutdown_and_fail_safe_are_all_zero_with_their_stop(model) -> None:
    r = CoreRig(model)
    r.run(0.5)
    down = r.core.shutdown(r.t)
    assert down.mode is Mode.STOP and down.stop.reason is StopReason.SHUTDOWN
    assert set(down.limits.percentages()) == {0.0}
    fresh = CoreRig(model).core  # an error before any load cell was read
    fresh.decide(0.0)
    failed = fresh.fail_safe(0.01)
    assert failed.mode is Mode.FAULT and failed.stop.reason is StopReason.FAULT
    assert set(failed.limits.percentages()) == {0.0}
    assert Fault(INTERNAL, K.INTERNAL) in failed.faults
    assert failed.status.payload_kg == 0.0  # no payload known: none reported


def test_the_payload_estimate_follows_a_load_change_by_its_time_constant(model) -> None:
    r = CoreRig(model, payload_kg=560.0)
    r.run(2.0)
    start = r.last.status.payload_kg
    r.sensors.payload_kg = 760.0
    r.run(0.5)  # 50 cycles 10 ms apart
    # two first-order low-passes in turn: the load cells' reactions, then the payload
    settings = r.core.settings
    cells = payload = 0.0  # shares of the step
    for _ in range(50):
        cells += (1.0 - cells) * PERIOD / settings.reaction_tau_s
        payload += (cells - payload) * PERIOD / settings.payload_tau_s
    want = start + (760.0 - start) * payload
    assert r.last.status.payload_kg == pytest.approx(want, abs=3.0)


@pytest.mark.parametrize(("wind", "held"), [(14.0, False), (14.01, True)])
def test_wind_at_its_maximum_exactly_is_not_too_windy(model, wind, held) -> None:
    assert GatewaySettings().wind_max_m_s == 14.0
    last = wind_rig(model, fitted=True, wind=wind_frames(wind)).last
    assert (0.0 in last.limits.percentages()) is held


@pytest.mark.parametrize(
    ("frame_id", "channel"), [(GW.frame_id("SlewEncoder"), "model"), (CELL, "measured")]
)
def test_a_faulty_sensor_takes_its_channel_out(model, frame_id, channel) -> None:
    # a bad-CRC encoder: no pose, no model Wb and no look-ahead (Wb ahead is Wb); a bad
    # load cell: no measured Wb. The other channel goes on.
    r = CoreRig(model)
    r.run(1.5)
    r.run(0.5, mangle=flip_crc(frame_id))
    s = r.last.status
    other = "measured" if channel == "model" else "model"
    assert math.isnan(getattr(s, f"wb_{channel}"))
    assert not math.isnan(getattr(s, f"wb_{other}"))
    if channel == "model":  # no pose: no tip axis, no centre of gravity either
        assert r.last.wb_ahead == s.wb_fused
        assert s.tip_axis == 0 and math.isnan(s.cog_x_m) and math.isnan(s.cog_z_m)


def test_the_status_reports_the_centre_of_gravity_at_the_pose(model) -> None:
    r = CoreRig(model, payload_kg=560.0)
    r.run(2.0)
    x, _, z = model.evaluate(PAPER_START, r.last.status.payload_kg).cog_m
    assert (r.last.status.cog_x_m, r.last.status.cog_z_m) == pytest.approx((x, z), abs=1e-3)
    assert abs(x - z) > 0.1  # the two apart, so that one cannot stand for the other


def test_a_moment_increasing_motion_in_too_much_wind_is_stopped(model) -> None:
    """16 m/s, above wind_max_m_s: the moment-increasing directions are held at 0, and a
    crane whose valves do not apply the limits and slews that way gets GatewayStop(WIND)
    while Wb is still far from the stop bound."""
    crane = CraneModel(dataclasses.replace(model.params, anemometer=True))
    pose = Joints.from_human(135.0, 112.0, 147.0, 4.5)
    r = CoreRig(crane, payload_kg=600.0, pose=pose)
    wind = wind_frames(16.0)
    r.run(1.5, extra=wind)
    assert r.last.stop is None
    r.sensors.request = (-100.0, 0.0, 0.0, 0.0)
    speed = crane.params.drive_speeds["slew"]
    applied = 0.0
    for _ in range(100):
        applied = max(-100.0, applied - 100.0 * PERIOD / 0.3)
        r.pose = r.pose._replace(slew=r.pose.slew + applied / 100.0 * speed * PERIOD)
        r.run(PERIOD, extra=wind)
        if r.last.stop is not None:
            break
    assert r.last.stop is not None and r.last.stop.reason is StopReason.WIND
    assert r.last.status.wb_fused > 0.2


def test_without_a_remote_a_latch_clears_only_once_the_crane_stands(model) -> None:
    # the remote silent: "levers neutral" is the crane standing still by its encoders. A
    # load-cell fault gone for long enough stays latched while the crane slews slowly
    # (0.05 rad/s), and clears once it stands
    cell = Fault("OutriggerLoad2", K.BAD_CRC)
    r = CoreRig(model)
    r.run(1.5)
    r.run(0.2, skip=frozenset({OPERATOR}), mangle=flip_crc(CELL))
    assert cell in r.last.faults
    clear_s = r.core.settings.latch_clear_valid_s

    def slew(q):
        return q._replace(slew=q.slew + 0.05 * PERIOD)

    r.run(clear_s + 0.2, skip=frozenset({OPERATOR}), move=slew)
    assert cell in r.last.faults  # valid again long enough, but the crane moves
    r.run(clear_s + 0.3, skip=frozenset({OPERATOR}))
    assert cell not in r.last.faults


@pytest.mark.parametrize(
    "slew", [PAPER_START.slew, 2.0 * math.pi - PAPER_START.slew, 0.5 * math.pi]
)
def test_without_a_remote_a_standing_crane_has_nothing_ahead(model, slew) -> None:
    # no valid lever requests: the look-ahead takes the encoders' speeds only, all 0 here;
    # at the paper's start, mirrored and across the truck (where extending the telescope
    # lowers Wb): each joint's direction lowers Wb one way at one of them at least
    r = CoreRig(model, pose=PAPER_START._replace(slew=slew, telescope=1.2))
    r.run(1.5)
    r.run(0.3, skip=frozenset({OPERATOR}))
    assert r.last.wb_ahead == r.last.status.wb_fused


@pytest.mark.parametrize(
    ("joint", "sign", "cut_pct", "share", "slope"),
    [
        (1, -1, 0.0, 0.0, -1.0),
        (2, -1, 50.0, 0.5, -1.0),
        (3, -1, 25.0, 0.25, -1.0),
        (1, 1, 50.0, 0.5, -1.0),
        (0, 1, 0.0, 0.0, -1.0),
        (2, 1, 50.0, 0.5, 0.0),  # a joint Wb does not feel either way: the command, still
    ],
)
def test_the_look_ahead_takes_a_request_cut_to_its_own_directions_limit(
    model, joint, sign, cut_pct, share, slope
) -> None:
    # a full request on one joint whose limit that way is cut, every other limit 100 %,
    # either way of the joint lowering Wb (by ``slope`` at full speed): the pose ahead
    # moves that joint at the cut share of its speed, the others stand
    r = CoreRig(model)
    r.sensors.request = tuple(100.0 * sign if k == joint else 0.0 for k in range(4))
    r.run(1.5)
    core = r.core
    pct = [100.0] * 8
    pct[2 * joint + (sign < 0)] = cut_pct
    core._last_pct = tuple(pct)
    dwb = tuple(slope if i // 2 == joint else 0.0 for i in range(8))
    q = core.readings.joints()
    ahead = core._pose_ahead(q, dwb)
    speed, low, high = core._drives[joint]
    horizon = core.settings.valve_reaction_s
    assert ahead[joint] == min(high, max(low, q[joint] + sign * horizon * share * speed))
    assert [a for k, a in enumerate(ahead) if k != joint] == [
        v for k, v in enumerate(q) if k != joint
    ]


@pytest.mark.parametrize(
    ("pct", "at", "share"),
    [
        (50.0, "mid", 0.5),
        (-25.0, "mid", -0.25),
        (50.0, "high", 0.0),  # toward the end stop it is at: the cylinder stands
        (-50.0, "low", 0.0),
        (-50.0, "high", -0.5),  # away from it: it moves
        (50.0, "low", 0.5),
    ],
)
def test_the_applied_speed_is_the_valves_share_of_the_drive_but_not_into_an_end_stop(
    model, pct, at, share
) -> None:
    r = CoreRig(model)
    r.run(1.5, extra=valve_status((0.0, pct, 0.0, 0.0)))
    core = r.core
    speed, low, high = core._drives[1]
    value = {"mid": 0.5 * (low + high), "high": high, "low": low}[at]
    assert core._applied(JointReading("inner", value, OK)) == share * speed


def test_the_look_ahead_takes_the_measured_speed_where_it_is_the_faster_one(model) -> None:
    # the inner boom rises at 80 % of its drive speed by its encoder while the operator asks
    # for 50 %: the pose ahead follows the encoder, the worse of the two when rising lowers Wb
    r = CoreRig(model)
    speed, _, high = r.core._drives[1]
    r.sensors.request = (0.0, 50.0, 0.0, 0.0)
    r.run(1.5, move=lambda q: q._replace(inner=q.inner + 0.8 * speed * PERIOD))
    core = r.core
    core._last_pct = (100.0,) * 8
    measured = core.readings.joint_speed["inner"]
    assert measured > 0.5 * speed
    q = core.readings.joints()
    ahead = core._pose_ahead(q, (0.0, 0.0, -0.5, -0.5, 0.0, 0.0, 0.0, 0.0))
    assert ahead[1] == min(high, q.inner + core.settings.valve_reaction_s * measured)


def test_without_an_anemometer_the_wind_is_calm_air(model) -> None:
    # no anemometer fitted, no wind-free band: the wind's share of k2 must not change Wb
    assert not model.params.anemometer
    wb = []
    for per_wind in (0.0, 0.05):
        settings = dataclasses.replace(
            model.params.gateway, k2_wind_free_m_s=0.0, k2_per_wind_m_s=per_wind
        )
        r = CoreRig(CraneModel(dataclasses.replace(model.params, gateway=settings)))
        r.run(1.5)
        wb.append(r.last.status.wb_fused)
    assert wb[0] == wb[1]


def test_an_encoder_gone_is_not_judged_against_its_valve(model) -> None:
    # the inner boom's encoder falls silent while its valve drives it: a TIMEOUT, and no
    # IMPLAUSIBLE from its last reading standing still
    r = CoreRig(model)
    r.run(1.5, extra=valve_status((0.0, 0.0, 0.0, 0.0)))
    t0 = r.t
    r.run(1.5, skip=frozenset({"InnerBoomEncoder"}), extra=valve_status((0.0, 50.0, 0.0, 0.0)))
    faults = {f for d in r.decisions if d.t_s >= t0 for f in d.faults}
    assert Fault("InnerBoomEncoder", K.TIMEOUT) in faults
    assert not any(f.kind is K.IMPLAUSIBLE for f in faults), faults


def test_k2_rises_with_the_share_of_its_drive_speed_a_joint_surely_moves_at(model) -> None:
    # a free share below the motion's (the shipped 1.0 covers any speed up to the drive's):
    # the inner boom at 80 % of its drive speed raises k2 by what its filter is sure of
    settings = dataclasses.replace(model.params.gateway, k2_motion_free_share=0.2)
    crane = CraneModel(dataclasses.replace(model.params, gateway=settings))
    r = CoreRig(crane)
    speed = r.core._drives[1][0]
    r.run(
        1.5,
        extra=valve_status((0.0, 80.0, 0.0, 0.0)),
        move=lambda q: q._replace(inner=q.inner + 0.8 * speed * PERIOD),
    )
    core, p = r.core, crane.params
    share = max(
        core.readings.filters[j].assured_speed(SPEED_SIGNIFICANCE) / p.drive_speeds[j]
        for j in JOINTS
    )
    assert 0.5 < share < 0.8  # sure of most of it
    k2 = k2_effective(settings, p.k2, 0.0, share)
    assert k2 > p.k2
    here = core._model().evaluate(core.readings.joints(), core.readings.payload_kg)
    d = core.decide(r.t)
    assert not d.faults
    assert d.status.wb_model == indicator(min(here.reactions_n), here.total_weight_n, p.k1, k2)


def test_the_payload_follows_only_a_cargo_change_that_explains_every_plausible_cell(
    model,
) -> None:
    r = CoreRig(model)
    r.run(1.5)
    core = r.core
    q, payload, crane = core.readings.joints(), core.readings.payload_kg, core._model()
    here = crane.reactions(q, payload)
    more = crane.reactions(q, payload + 1000.0)
    plus_100_kg = tuple(a + 0.1 * (b - a) for a, b in zip(here, more, strict=True))
    one_cell_off = (plus_100_kg[0] + 5000.0, *plus_100_kg[1:])
    for measured, plausible, follows in (
        (plus_100_kg, True, True),
        (plus_100_kg, False, False),  # a cell the checks do not trust: the payload holds
        (one_cell_off, True, False),  # a change no cargo explains: the payload holds
    ):
        core.readings.payload_kg, core._model_lagged = payload, here  # the cells settled
        core._residuals(crane, q, payload, here, measured, PERIOD, plausible)
        assert (core.readings.payload_kg > payload) is follows
