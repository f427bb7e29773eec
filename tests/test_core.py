"""The decision core: sessions, fault answers, limit signs, the stop, determinism, fuzzing."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rigs import GW, PAPER_START, PERIOD
from rigs import CoreRig as Rig

from gateway.core.decide import GatewayCore
from gateway.core.latches import EventKind
from gateway.core.limits import DIRECTIONS
from gateway.crane.joints import Joints
from gateway.crane.params import STABILISER, TYRES
from gateway.crane.stability import CraneModel
from gateway.errors import ConfigError
from gateway.network.codec import Codec
from gateway.network.faults import Fault, FaultKind
from gateway.network.messages import ENCODER_SIGNAL
from gateway.network.values import Mode, RawFrame, StopReason


def limit_of(decision, joint: str, sign: int) -> float:
    name = f"{joint}_{'pos' if sign > 0 else 'neg'}_pct"
    return getattr(decision.limits, name)


@pytest.fixture
def rig(model):
    r = Rig(model)
    r.run(1.5)
    return r


def test_normal_session_at_full_rate(rig):
    rig.run(2.0)
    d = rig.last
    assert d.mode is Mode.NORMAL and not d.faults and d.stop is None
    assert all(limit_of(d, j, s) == 100.0 for j, s in DIRECTIONS)
    expected = rig.model.evaluate(PAPER_START, 560.0)
    assert d.status.wb_model == pytest.approx(expected.wb, abs=2e-3)
    assert d.status.wb_measured == pytest.approx(expected.wb, abs=2e-3)
    assert d.status.wb_fused == min(d.status.wb_model, d.status.wb_measured)
    assert d.status.payload_kg == pytest.approx(560.0, abs=5.0)
    assert d.status.tip_axis == expected.governing_axis + 1
    assert [e.kind for e in rig.decisions[0].events] == [EventKind.MODE]  # FAULT -> NORMAL at start


def flip_crc(name_id: int):
    def mangle(f: RawFrame) -> RawFrame:
        if f.arbitration_id != name_id:
            return f
        return RawFrame(f.arbitration_id, bytes([f.data[0] ^ 0x01]) + f.data[1:])

    return mangle


def freeze(name_id: int):
    seen: dict[int, RawFrame] = {}

    def mangle(f: RawFrame) -> RawFrame:
        if f.arbitration_id != name_id:
            return f
        return seen.setdefault(name_id, f)  # the BCM repeating a stalled sender's frame

    return mangle


def truncate(name_id: int):
    def mangle(f: RawFrame) -> RawFrame:
        return RawFrame(f.arbitration_id, f.data[:-1]) if f.arbitration_id == name_id else f

    return mangle


def replace_with(name: str, signals: dict, counter_step: int = 1):
    """Re-encode every frame of ``name`` with other signal values; the sender's own alive
    counter goes on (or, with ``counter_step``, jumps that far every frame)."""
    tx = Codec()
    frame_id = GW.frame_id(name)
    jumped = [0]

    def mangle(f: RawFrame) -> RawFrame:
        if f.arbitration_id != frame_id:
            return f
        counter = GW.decode(f.arbitration_id, f.data).counter
        if counter_step != 1:
            jumped[0] += counter_step
            counter = jumped[0]
        return tx.encode_frame(name, signals, counter=counter, strict=False)

    return mangle


ENC = GW.frame_id("InnerBoomEncoder")
CELL = GW.frame_id("OutriggerLoad2")

FAULTS = [
    # (what, run kwargs, expected allowed directions, stop reason)
    ("encoder silent", {"skip": frozenset({"InnerBoomEncoder"})}, "retract", StopReason.FAULT),
    ("encoder bad CRC", {"mangle": flip_crc(ENC)}, "retract", StopReason.FAULT),
    ("encoder frozen counter", {"mangle": freeze(ENC)}, "retract", StopReason.FAULT),
    ("encoder wrong length", {"mangle": truncate(ENC)}, "retract", StopReason.FAULT),
    ("load cell silent", {"skip": frozenset({"OutriggerLoad2"})}, "reducing", StopReason.FAULT),
    ("load cell bad CRC", {"mangle": flip_crc(CELL)}, "reducing", StopReason.FAULT),
    (
        "everything silent",
        {
            "skip": frozenset(
                {
                    "SlewEncoder",
                    "InnerBoomEncoder",
                    "OuterBoomEncoder",
                    "TelescopeEncoder",
                    "OutriggerLoad1",
                    "OutriggerLoad2",
                    "OutriggerLoad3",
                    "OutriggerLoad4",
                    "OperatorRequest",
                }
            )
        },
        "none",
        StopReason.FAULT,
    ),
    (
        "encoder counter jumps",
        {
            "mangle": replace_with(
                "InnerBoomEncoder", {"InnerBoomAngle": 112.0, "Status": 1}, counter_step=3
            )
        },
        "retract",
        StopReason.FAULT,
    ),
    (
        "encoder out of range",
        {"mangle": replace_with("InnerBoomEncoder", {"InnerBoomAngle": 200.0, "Status": 1})},
        "retract",
        StopReason.FAULT,
    ),
    (
        "encoder says FAULT",
        {"mangle": replace_with("InnerBoomEncoder", {"InnerBoomAngle": 112.0, "Status": 3})},
        "retract",
        StopReason.FAULT,
    ),
    (
        "load cell says FAULT",
        {
            "mangle": replace_with(
                "OutriggerLoad2", {"Reaction": 18.0, "Extension": 1.1, "Status": 3}
            )
        },
        "reducing",
        StopReason.FAULT,
    ),
    (
        "valve watchdog tripped",
        {
            "extra": (
                Codec().encode_frame(
                    "ValveStatus",
                    {
                        "SlewApplied": 0,
                        "InnerBoomApplied": 0,
                        "OuterBoomApplied": 0,
                        "TelescopeApplied": 0,
                        "Watchdog": 2,
                    },
                ),
            )
        },
        "none",
        StopReason.VALVE,
    ),
    (
        "spoofed GatewayLimits",
        {"extra": (RawFrame(GW.frame_id("GatewayLimits"), bytes(8)),)},
        "none",
        StopReason.FAULT,
    ),
]


@pytest.mark.parametrize(
    ("what", "kwargs", "allowed", "reason"), FAULTS, ids=[f[0] for f in FAULTS]
)
def test_every_fault_is_answered_within_100_ms(rig, what, kwargs, allowed, reason):
    t0 = rig.t
    rig.run(0.3, **kwargs)
    d = rig.first_after(t0, lambda d: d.mode is Mode.FAULT)
    assert d is not None, what
    assert d.t_s - t0 <= 0.100 + 1e-9, f"{what}: answered after {d.t_s - t0:.3f} s"
    assert d.stop is not None and d.stop.reason is reason
    assert d.starts_stop
    # the limits of the safe state, held after the stop is released (levers neutral)
    rig.run(1.0, **kwargs)
    last = rig.last
    assert last.mode is Mode.FAULT and last.stop is None
    creep = rig.core.settings.fault_creep_pct
    shares = {key: limit_of(last, *key) for key in DIRECTIONS}
    if allowed == "none":
        assert set(shares.values()) == {0.0}
    elif allowed == "retract":
        assert shares.pop(("telescope", -1)) == creep
        assert set(shares.values()) == {0.0}
    else:  # reducing: at the start pose (boom over the rear, the +z tyres S3 the least
        # loaded) extending the telescope loads S3, retracting unloads it
        assert shares[("telescope", 1)] == creep and shares[("telescope", -1)] == 0.0
        assert set(shares.values()) <= {0.0, creep}


def test_a_silent_remote_is_a_fault_without_a_stop(rig):
    t0 = rig.t
    rig.run(0.3, skip=frozenset({"OperatorRequest"}))
    d = rig.first_after(t0, lambda d: d.mode is Mode.FAULT)
    assert d is not None and d.t_s - t0 <= 0.1
    assert rig.last.stop is None
    assert all(limit_of(rig.last, j, s) == 100.0 for j, s in DIRECTIONS)  # normal policy


def test_a_latched_fault_clears_only_after_valid_inputs_and_neutral_levers(rig):
    rig.run(0.2, mangle=flip_crc(ENC))
    assert rig.last.mode is Mode.FAULT
    rig.sensors.request = (50.0, 0.0, 0.0, 0.0)  # operator holds the slew lever
    rig.run(3.0)
    assert rig.last.mode is Mode.FAULT  # inputs fine again, but the lever is not neutral
    rig.sensors.request = (0.0, 0.0, 0.0, 0.0)
    rig.run(0.1)
    assert any(e.kind is EventKind.FAULT_CLEARED for d in rig.decisions[-10:] for e in d.events)
    assert rig.last.mode is Mode.STOP  # the stop holds for 0.5 s of neutral levers
    rig.run(0.5)
    assert rig.last.mode is Mode.NORMAL


def _one_fault_frame_cycles(rig, name: str, decide_between: bool):
    """Two sensor cycles 10 ms apart in which ``name``'s first frame says Status FAULT and
    its second is valid again; a decision after each cycle, or (``decide_between`` False:
    a loop that woke late, both cycles in one drain) after the second only."""
    fault = rig.sensors.tx.encode_frame(name, {ENCODER_SIGNAL[name]: 2.4, "Status": 3})
    rig.feed([*rig.sensors.frames(rig.pose, skip=frozenset({name})), fault])
    if decide_between:
        rig.decisions.append(rig.core.decide(rig.t))
    rig.t = round(rig.t + PERIOD, 9)
    rig.feed(rig.sensors.frames(rig.pose))
    rig.decisions.append(rig.core.decide(rig.t))
    rig.t = round(rig.t + PERIOD, 9)


@pytest.mark.parametrize("decide_between", [True, False], ids=["decision between", "one drain"])
def test_a_single_fault_frame_stops_whether_or_not_a_decision_falls_before_the_next(
    rig, decide_between
):
    """A sensor that reports FAULT in one frame only (the gateway bench's stops): its
    SENSOR_FAULT is latched and GatewayStop goes out, also when the next, valid frame of
    that sensor is received before the core decides (the loop woke late, or the sender's
    frames came back to back): the validator clears the content fault on that frame."""
    rig.run(0.5)
    assert rig.last.mode is Mode.NORMAL
    n = len(rig.decisions)
    _one_fault_frame_cycles(rig, "TelescopeEncoder", decide_between)
    rig.run(0.05)
    answered = [d for d in rig.decisions[n:] if d.starts_stop]
    assert answered, [d.faults for d in rig.decisions[n:]]
    d = answered[0]
    assert d.stop is not None and d.stop.reason is StopReason.FAULT
    assert Fault("TelescopeEncoder", FaultKind.SENSOR_FAULT) in d.faults
    assert d is rig.decisions[n]  # the first decision after the fault frame
    assert rig.last.mode is Mode.FAULT  # latched, clears after 2 s of valid frames


#: The valve controller's node: one alive counter across the tests' ValveStatus frames.
VALVES_TX = Codec()


def valve_status(applied: tuple[float, float, float, float]):
    """ValveStatus frames, a new counter each, applying ``applied`` (signed %)."""
    tx = VALVES_TX
    names = ("SlewApplied", "InnerBoomApplied", "OuterBoomApplied", "TelescopeApplied")
    signals = {**dict(zip(names, applied, strict=True)), "Watchdog": 1}
    return lambda: (tx.encode_frame("ValveStatus", signals),)


def test_an_encoder_standing_while_the_valves_drive_its_joint_is_implausible(rig):
    window = rig.core.settings.plausibility_window_s
    rig.run(1.5, extra=valve_status((0.0, 0.0, 0.0, 0.0)))  # valves closed, crane still
    assert rig.last.mode is Mode.NORMAL
    t0 = rig.t
    rig.run(1.5, extra=valve_status((50.0, 0.0, 0.0, 0.0)))  # slew driven, its encoder stands
    d = rig.first_after(t0, lambda d: d.mode is Mode.FAULT)
    assert d is not None and d.t_s - t0 <= window
    assert d.faults == {Fault("SlewEncoder", FaultKind.IMPLAUSIBLE)}
    assert d.stop is not None and d.stop.reason is StopReason.FAULT
    assert d.status.faults == {FaultKind.IMPLAUSIBLE}


def test_a_tripped_watchdog_in_one_frame_stops_even_if_the_next_arrives_before_the_decision(
    rig,
):
    """As a sensor's one-frame FAULT: ValveStatus with Watchdog TRIPPED, then an ACTIVE one
    before the core decides (both in one drain): VALVE_WATCHDOG latched, GatewayStop."""
    rig.run(0.5, extra=valve_status((0.0, 0.0, 0.0, 0.0)))
    n = len(rig.decisions)
    names = ("SlewApplied", "InnerBoomApplied", "OuterBoomApplied", "TelescopeApplied")
    tripped = VALVES_TX.encode_frame("ValveStatus", {**dict.fromkeys(names, 0), "Watchdog": 2})
    rig.feed([*rig.sensors.frames(rig.pose), tripped])
    rig.t = round(rig.t + PERIOD, 9)
    rig.run(0.05, extra=valve_status((0.0, 0.0, 0.0, 0.0)))
    d = rig.decisions[n]
    assert d.starts_stop and d.stop is not None and d.stop.reason is StopReason.VALVE
    assert Fault("ValveStatus", FaultKind.VALVE_WATCHDOG) in d.faults


def test_an_encoder_following_the_valves_is_plausible(rig):
    step = math.radians(9.0) * PERIOD  # 50 % of the 18 deg/s slew
    rig.run(
        3.0,
        extra=valve_status((50.0, 0.0, 0.0, 0.0)),
        move=lambda q: Joints(q.slew + step, q.inner, q.outer, q.telescope),
    )
    assert not any(d.faults for d in rig.decisions), rig.last.faults


def test_a_load_cell_frozen_while_the_boom_moves_is_implausible(rig):
    step = math.radians(18.0) * PERIOD  # full-speed slew
    start, t0 = rig.pose, rig.t
    frozen = rig.model.evaluate(start, 560.0).reactions_n[2] / 1e3  # kN, as sent

    def moved_kn(t: float) -> float:  # how far S3's true reaction is from the frozen value
        k = round((t - t0) / PERIOD) + 1  # the pose moves before each cycle's frames
        q = Joints(start.slew - k * step, start.inner, start.outer, start.telescope)
        return abs(rig.model.evaluate(q, 560.0).reactions_n[2] / 1e3 - frozen)

    rig.run(
        3.0,
        mangle=replace_with("OutriggerLoad3", {"Reaction": frozen, "Extension": 1.1, "Status": 1}),
        move=lambda q: Joints(q.slew - step, q.inner, q.outer, q.telescope),
    )
    d = rig.first_after(t0, lambda d: d.mode is Mode.FAULT)
    assert d is not None, "never detected"
    assert d.faults == {Fault("OutriggerLoad3", FaultKind.IMPLAUSIBLE)}
    assert d.stop is not None and d.stop.reason is StopReason.FAULT
    # when the model's reaction has moved by about the threshold (2 kN), not before
    threshold = rig.core.settings.frozen_reaction_n / 1e3
    crossed = next(x.t_s for x in rig.decisions if x.t_s >= t0 and moved_kn(x.t_s) > threshold)
    assert moved_kn(d.t_s) > 0.5 * threshold
    assert d.t_s - crossed <= 0.3


@pytest.mark.parametrize("extension_m", [1.1, 0.7, 0.5, 0.0])
def test_short_stabilisers_move_their_pads_in_tyres_stay(model, extension_m):
    """Every node reports ``extension_m``: a stabiliser's pad moves in by what its beam is
    short of full extension, the tyres stay where they are whatever their node sends."""
    kinds = (STABILISER, TYRES, TYRES, STABILISER)
    crane = CraneModel(dataclasses.replace(model.params, support_kinds=kinds))
    r = Rig(crane)
    r.sensors.extension_m = extension_m
    r.run(0.2)
    short = crane.params.gateway.outrigger_full_extension_m - extension_m
    got = r.core._model().contour.supports
    for (x, z), (gx, gz), kind in zip(crane.params.supports_m, got, kinds, strict=True):
        assert gx == x
        assert gz == pytest.approx(z - math.copysign(short, z) if kind == STABILISER else z)


def test_model_mismatch_after_the_debounce(model):
    # a model this wrong leaves residuals on the cells, which name one of them first
    # (test_efficacy.py): kept out here to time the cross-monitor alone
    quiet = dataclasses.replace(model.params.gateway, residual_allowance_n=1e5)
    model = CraneModel(dataclasses.replace(model.params, gateway=quiet))
    r = Rig(model)
    r.run(1.5)
    x, y, z = model.params.truck_cog_m  # the real truck's CoG 0.8 m nearer the cab
    r.sensors.model = CraneModel(dataclasses.replace(model.params, truck_cog_m=(x - 0.8, y, z)))
    t0 = r.t
    r.run(1.5)
    d = r.first_after(t0, lambda d: d.mode is Mode.FAULT)
    assert d is not None
    debounce = r.core.settings.mismatch_debounce_s
    assert debounce <= d.t_s - t0 <= debounce + 0.1
    assert d.stop.reason is StopReason.MODEL_MISMATCH


def test_limit_signs_at_hand_picked_poses(model):
    """Variant III at its minimum (14.26 s, eps = 30.2 deg; Wb = 0.002, 0.34 m from k4, the
    turning point of the slew): every direction that moves the cargo out is limited,
    everything that brings it in stays free, and so does the slew, which turns away from
    the minimum either way."""
    worst = Joints.from_human(30.2, 112.0, 147.0, 4.5)
    r = Rig(model, payload_kg=560.0, pose=worst)
    r.run(1.5)
    d = r.last
    assert 0.0 < d.status.wb_fused < 0.005, d.status.wb_fused
    for joint, sign in (("telescope", 1), ("outer", -1), ("inner", -1)):
        assert limit_of(d, joint, sign) < 100.0, (joint, sign)
    for joint, sign in (("telescope", -1), ("outer", 1), ("inner", 1), ("slew", 1), ("slew", -1)):
        assert limit_of(d, joint, sign) == 100.0, (joint, sign)
    assert d.mode is Mode.LIMITING


def test_slew_toward_the_least_loaded_corner_is_limited_away_is_free(model):
    # eps = 55 deg, the +z tyres S3 the least loaded: a negative slew turns the boom on
    # toward the cab, where S3 unloads most; a positive one loads it again
    r = Rig(model, payload_kg=560.0, pose=Joints.from_human(55.0, 112.0, 139.8, 4.5))
    r.run(1.5)
    d = r.last
    assert limit_of(d, "slew", -1) < 50.0
    assert limit_of(d, "slew", 1) == 100.0


class Plant:
    """A crane with lagging valves: applied speed follows min(request, limit) after a dead
    time and a ramp, as the valve controller does (no stop frame can act faster)."""

    def __init__(self, model, pose, dead_time_s=0.15, ramp_s=0.2):
        self.model, self.q = model, list(pose.as_tuple())
        self.dead, self.ramp = dead_time_s, ramp_s
        self.queue: list[tuple[float, list[float]]] = []
        self.applied = [0.0] * 4

    def step(self, t, request_pct, decision):
        allowed = []
        for k, joint in enumerate(("slew", "inner", "outer", "telescope")):
            r = request_pct[k]
            lim = limit_of(decision, joint, 1 if r >= 0 else -1)
            if decision.stop is not None:
                lim = 0.0
            allowed.append(math.copysign(min(abs(r), lim), r))
        self.queue.append((t + self.dead, allowed))
        target = self.applied
        while self.queue and self.queue[0][0] <= t:
            target = self.queue.pop(0)[1]
        rate = 100.0 * PERIOD / self.ramp
        speeds = self.model.params.drive_speeds
        for k, joint in enumerate(("slew", "inner", "outer", "telescope")):
            delta = max(-rate, min(rate, target[k] - self.applied[k]))
            self.applied[k] += delta
            self.q[k] += self.applied[k] / 100.0 * speeds[joint] * PERIOD
        return Joints(*self.q)


@pytest.mark.parametrize(
    ("payload", "telescope"), [(570.0, 4.5), (600.0, 4.5), (620.0, 4.0), (650.0, 3.5)]
)
def test_operator_driving_at_the_limit_is_stopped_before_wb_below_zero(model, payload, telescope):
    """Variant III's slew with more cargo than it can take: the operator holds the slew
    lever at 100 %; the valves lag; the truth would go below Wb = 0 without the gateway."""
    pose = Joints.from_human(135.0, 112.0, 147.0, telescope)
    unlimited = [
        model.evaluate(Joints(math.radians(e), pose.inner, pose.outer, pose.telescope), payload).wb
        for e in range(135, -54, -1)
    ]
    assert unlimited[0] > 0.0 > min(unlimited)  # a real test: the slew is unsafe unlimited
    r = Rig(model, payload_kg=payload, pose=pose)
    r.run(1.5)
    plant = Plant(model, pose)
    r.sensors.request = (-100.0, 0.0, 0.0, 0.0)
    true_wb = []
    for _ in range(800):
        r.run(PERIOD)
        r.pose = plant.step(r.t, r.sensors.request, r.last)
        true_wb.append(model.evaluate(r.pose, payload).wb)
    assert min(true_wb) > 0.0, min(true_wb)
    assert math.degrees(r.pose.slew) < 125.0  # it did move until the gateway held it


def session(model, dropped):
    r = Rig(model)
    encoder = Codec()  # the gateway's own alive counters start afresh
    out = []
    for k in range(300):
        frames = r.sensors.frames(PAPER_START)
        if k in dropped:
            frames = frames[:-2]
        r.feed(frames)
        d = r.core.decide(r.t)
        out.append(b"".join(f.data for f in encoder.encode_output(d.limits)))
        r.t = round(r.t + PERIOD, 9)
    return out


def test_same_frames_give_the_same_frames_out(model):
    a = session(model, set(range(100, 110)))  # a load cell and the remote silent 0.1 s
    b = session(model, set(range(100, 110)))
    assert a == b and len(set(a)) > 16  # counters run, and the fault changes the limits


def _garbage():
    return st.tuples(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, 149), _garbage()), min_size=1, max_size=40))
def test_fuzzed_frames_never_make_the_output_more_permissive(model, junk):
    """Random IDs, lengths and payloads among the valid frames: no exception escapes, and
    no decision allows more than the same session without the junk."""
    clean, fuzzed = Rig(model), Rig(model)
    by_step: dict[int, list[RawFrame]] = {}
    for step, (fid, data) in junk:
        by_step.setdefault(step, []).append(RawFrame(fid, data))
    for step in range(150):
        clean.feed(clean.sensors.frames(PAPER_START))
        fuzzed.feed([*by_step.get(step, []), *fuzzed.sensors.frames(PAPER_START)])
        dc, df = clean.core.decide(clean.t), fuzzed.core.decide(fuzzed.t)
        for key in DIRECTIONS:
            assert limit_of(df, *key) <= limit_of(dc, *key) + 1e-9
        clean.t = fuzzed.t = round(clean.t + PERIOD, 9)


# --- the anemometer: fitted by configuration, never by traffic -----------------------------


def wind_rig(model, fitted: bool, wind=None) -> Rig:
    """A core for the crane with (or without) an anemometer; ``wind``: a function giving
    each cycle's WindSpeed frames (None: it sends nothing)."""
    crane = CraneModel(dataclasses.replace(model.params, anemometer=fitted))
    rig = Rig(crane)
    rig.run(3.0, extra=wind or ())
    return rig


def wind_frames(speed_m_s: float, mangle=None):
    tx = Codec()

    def frames():
        frame = tx.encode_frame("WindSpeed", {"WindSpeed": speed_m_s})
        return (mangle(frame) if mangle else frame,)

    return frames


def bad_crc(frame: RawFrame) -> RawFrame:
    data = bytearray(frame.data)
    data[0] ^= 0xFF
    return RawFrame(frame.arbitration_id, bytes(data), frame.is_extended_id)


def shares(decision) -> dict[tuple[str, int], float]:
    return {(j, sign): limit_of(decision, j, sign) for j, sign in DIRECTIONS}


def test_too_much_wind_holds_the_moment_increasing_directions_only(model):
    calm = wind_rig(model, fitted=True, wind=wind_frames(3.0)).last
    windy = wind_rig(model, fitted=True, wind=wind_frames(16.0)).last
    assert calm.mode is Mode.NORMAL and set(shares(calm).values()) == {100.0}
    held = {d for d, pct in shares(windy).items() if pct == 0.0}
    free = {d for d, pct in shares(windy).items() if pct == 100.0}
    assert held and free and held | free == set(DIRECTIONS)


@pytest.mark.parametrize(
    "anemometer",
    ["silent from power-up", "bad CRCs from power-up", "lost after it was seen"],
)
def test_a_fitted_anemometer_without_a_valid_reading_is_the_wind_safe_state(model, anemometer):
    """The reported case: invalid from t = 0 must not count as calm air; the wind is
    unknown, and unknown is treated as too windy (and so is a lost one)."""
    windy = wind_rig(model, fitted=True, wind=wind_frames(16.0)).last
    if anemometer == "lost after it was seen":
        rig = wind_rig(model, fitted=True, wind=wind_frames(3.0))
        rig.run(1.0)  # then silent
    else:
        frames = wind_frames(3.0, bad_crc) if "CRC" in anemometer else None
        rig = wind_rig(model, fitted=True, wind=frames)
    assert shares(rig.last) == shares(windy)
    assert any(f.message == "WindSpeed" for f in rig.last.faults)


def test_without_an_anemometer_fitted_wind_frames_are_ignored(model):
    rig = wind_rig(model, fitted=False, wind=wind_frames(16.0))
    assert rig.last.mode is Mode.NORMAL and set(shares(rig.last).values()) == {100.0}
    assert rig.core.validator.foreign_frames > 0  # seen, and left alone
    assert not rig.last.faults


def test_a_lost_anemometer_holds_until_valid_again_with_the_levers_neutral(model):
    rig = wind_rig(model, fitted=True, wind=wind_frames(3.0))
    rig.run(1.0)  # silent: held
    assert 0.0 in shares(rig.last).values()
    rig.run(3.0, extra=wind_frames(3.0))  # valid again for longer than the latch needs
    assert set(shares(rig.last).values()) == {100.0} and not rig.last.faults


def _slower_network(factor: float) -> Codec:
    """The shipped DBC with every cycle ``factor`` times longer (a bus profile)."""
    database = Codec().database
    for message in database.messages:
        if message.cycle_time:
            message.cycle_time = round(message.cycle_time * factor)
    return Codec(database)


@pytest.mark.parametrize(
    ("change", "factor", "field"),
    [
        ({"decision_margin_s": 0.01}, 1, "gateway.decision_margin_s"),  # = the 10 ms cycle
        ({}, 11, "gateway.plausibility_window_s"),  # 1 s < 10 cycles of 110 ms
        ({"decision_margin_s": 0.05}, 5, "gateway.decision_margin_s"),
    ],
)
def test_settings_must_fit_the_networks_decision_period(model, change, factor, field):
    """The decision period is the DBC's GatewayLimits cycle, so the settings tied to it are
    checked where the two meet: one line naming the parameter file and the field."""
    settings = dataclasses.replace(model.params.gateway, **change)
    with pytest.raises(ConfigError) as raised:
        GatewayCore(model, _slower_network(factor).tables, settings)
    assert raised.value.field == field and raised.value.source == model.params.source


def test_a_network_ten_times_slower_still_fits_the_shipped_settings(model):
    core = GatewayCore(model, _slower_network(10).tables)
    assert core.settings == model.params.gateway
