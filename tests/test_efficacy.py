"""The estimates behind "as safe, far less in the way": joint speeds out of the encoders'
noise, a payload that one wrong load cell cannot drag, load-cell residuals, and a
MODEL_MISMATCH that clears only once the cells have followed the model (issue #16)."""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import pytest
from rigs import GW, PERIOD
from rigs import CoreRig as Rig

from gateway.core.estimation import JointFilter
from gateway.core.fusion import payload_fit
from gateway.core.plausibility import ResidualCheck
from gateway.crane.joints import Joints
from gateway.crane.stability import CraneModel
from gateway.network.codec import Codec
from gateway.network.faults import Fault, FaultKind
from gateway.network.messages import OUTRIGGERS
from gateway.network.values import Mode, RawFrame

NOISE_RAD = math.radians(0.02)  # the bench's encoders (firmware_model/sensors.py)
DRIVE = math.radians(2.5)  # the inner boom's drive speed


# -- the joint filter ----------------------------------------------------------------------


def _filter(lag_s: float = 0.2) -> JointFilter:
    return JointFilter(math.radians(0.0202), lag_s, DRIVE, 0.35, wraps=False)


def test_a_standing_joint_with_a_quiet_valve_does_not_move_however_noisy_the_encoder():
    rng = random.Random(7)
    f = _filter()
    moving = 0
    for i in range(3000):
        f.update(1.0 + rng.gauss(0.0, NOISE_RAD), i * PERIOD, 0.0)
        moving += f.significant_speed(3.0) != 0.0
    # 3 sigma two-sided: some 0.3 % by chance; a fixed 15 % deadband read 7.5 % as motion
    assert moving <= 0.005 * 3000
    assert f.speed_sigma < 0.1 * DRIVE


def test_the_speed_follows_the_valve_and_the_encoder():
    rng = random.Random(3)
    f = _filter()
    x = 1.0
    for i in range(200):  # the valve applies full speed; the joint gets there after a lag
        t = i * PERIOD
        x += DRIVE * min(1.0, max(0.0, (t - 0.15) / 0.2)) * PERIOD
        f.update(x + rng.gauss(0.0, NOISE_RAD), t, DRIVE)
    assert f.v == pytest.approx(DRIVE, rel=0.1)
    assert f.significant_speed(3.0) == f.v


def test_noise_on_a_joint_at_its_drive_speed_never_reads_as_faster():
    """k2 grows with the speed share beyond the drive speeds: the share the filter vouches
    for (``assured_speed``) stays below 1 however the noise falls, while the estimate
    itself is above the drive speed in some of the readings."""
    rng = random.Random(11)
    f = _filter()
    above = 0
    for i in range(2000):
        t = i * PERIOD
        f.update(1.0 + DRIVE * t + rng.gauss(0.0, NOISE_RAD), t, DRIVE)
        if i > 100:
            above += f.v > DRIVE
            assert 0.5 * DRIVE < f.assured_speed(3.0) < DRIVE
    assert above > 100  # the raw estimate does go beyond it


def test_without_a_valid_valve_the_speed_is_the_encoders_alone():
    f = _filter()
    for i in range(300):
        f.update(1.0 - 0.5 * DRIVE * i * PERIOD, i * PERIOD, None)
    assert f.v == pytest.approx(-0.5 * DRIVE, rel=0.02)


def test_an_encoder_that_moves_while_its_valve_is_closed_shows_the_motion():
    f = _filter()
    for i in range(300):  # a joint creeping at 40 % of its drive speed, the valve at 0
        f.update(1.0 + 0.4 * DRIVE * i * PERIOD, i * PERIOD, 0.0)
    assert f.significant_speed(3.0) > 0.2 * DRIVE


def test_the_slew_is_unwrapped_across_zero():
    f = JointFilter(NOISE_RAD, 0.2, 0.3, 0.35, wraps=True)
    for i in range(100):
        f.update((2 * math.pi - 0.05 + 0.001 * i) % (2 * math.pi), i * PERIOD, None)
    assert f.v == pytest.approx(0.1, rel=0.02)
    assert 0.0 <= f.x < 2 * math.pi


def test_a_second_reading_at_one_instant_and_no_lag_are_taken():
    f = JointFilter(NOISE_RAD, 0.0, DRIVE, 0.35, wraps=False)
    f.update(1.0, 0.0, 0.0)
    f.update(1.0, 0.0, 0.0)  # dt = 0: a position update only
    f.update(1.0 + DRIVE * PERIOD, PERIOD, DRIVE)  # no lag: the speed is the valve's at once
    assert math.isfinite(f.v) and f.v == pytest.approx(DRIVE, rel=0.05)


# -- the payload fit and the residual check --------------------------------------------------


def test_a_cargo_change_is_explained_and_one_wrong_cell_is_not():
    per_kg = (2.0, 3.0, 2.5, 2.31)  # N per kg, S1..S4
    change, unexplained = payload_fit(tuple(100.0 * s for s in per_kg), per_kg)
    assert change == pytest.approx(100.0)
    assert max(abs(e) for e in unexplained) < 1e-9
    change, unexplained = payload_fit((0.0, 0.0, 3000.0, 0.0), per_kg)
    worst = max(range(4), key=lambda i: abs(unexplained[i]))
    assert worst == 2 and abs(unexplained[2]) > 2.0 * max(abs(unexplained[i]) for i in (0, 1, 3))


def test_the_residual_check_names_the_worst_cell_after_its_cusum_and_clears_again():
    check = ResidualCheck(allowance_n=1000.0, alarm_n_s=500.0)
    t = 0.0
    for _ in range(100):  # healthy: within the allowance
        assert check.update(t, (900.0, -900.0, 500.0, 0.0)) == []
        t += PERIOD
    alarmed = None
    for k in range(100):  # S3 3 kN off, some of it spread on the others: 500 / 2000 = 0.25 s
        bad = check.update(t, (-1000.0, -1000.0, 3000.0, -1000.0))
        if bad and alarmed is None:
            alarmed = k * PERIOD
            assert bad == [2]
        t += PERIOD
    assert alarmed == pytest.approx(0.25, abs=1.5 * PERIOD)
    cleared = None
    for k in range(200):  # healthy again: the cap (1000 N s) less the alarm, at 1 kN/s
        if not check.update(t, (0.0, 0.0, 0.0, 0.0)):
            cleared = k * PERIOD
            break
        t += PERIOD
    assert cleared is not None and cleared <= 0.5 + 1.5 * PERIOD
    check.update(t, None)  # no estimate: the sums start again
    assert check.sums == [0.0] * 4


# -- the core --------------------------------------------------------------------------------


def load_cells(offsets_kn: dict[str, float] | None = None):
    """Every load-cell frame with one LSB of noise (a real cell's reading is never still),
    and ``offsets_kn`` more than the truth on the cells it names; counters go on."""
    offsets = offsets_kn or {}
    tx = Codec()
    ids = {GW.frame_id(name): name for name in OUTRIGGERS}

    def mangle(f: RawFrame) -> RawFrame:
        name = ids.get(f.arbitration_id)
        if name is None:
            return f
        d = GW.decode(f.arbitration_id, f.data)
        lsb = 0.01 if d.counter % 2 else -0.01
        kn = d.reading.reaction_n / 1e3 + lsb + offsets.get(name, 0.0)
        signals = {"Reaction": kn, "Extension": 1.1, "Status": 1}
        return tx.encode_frame(name, signals, counter=d.counter)

    return mangle


def test_one_wrong_load_cell_does_not_drag_the_payload_and_is_named(model):
    r = Rig(model)
    r.run(1.5)
    before = r.last.status.payload_kg
    assert before == pytest.approx(560.0, abs=20.0)
    t0 = r.t
    r.run(2.0, mangle=load_cells({"OutriggerLoad3": 4.0}))  # 4 kN too much: 408 kg of cargo?
    d = r.first_after(t0, lambda d: d.mode is Mode.FAULT)
    assert d is not None and d.faults == {Fault("OutriggerLoad3", FaultKind.IMPLAUSIBLE)}
    assert d.t_s - t0 < 1.0
    assert all(abs(x.status.payload_kg - before) < 20.0 for x in r.decisions)


def test_a_cargo_hooked_at_standstill_is_followed_without_a_fault(model):
    r = Rig(model)
    r.run(1.5)
    r.sensors.payload_kg = 900.0  # all four cells in the model's proportions
    r.run(6.0, mangle=load_cells())
    assert r.last.status.payload_kg == pytest.approx(900.0, abs=10.0)
    assert not any(d.faults for d in r.decisions)


def test_the_payload_estimate_follows_the_cells_down_to_no_cargo_and_no_further(model):
    # the cells read 200 kg less than the crane itself, in the model's proportions (a
    # calibration off, not a cell fault): the estimate goes to no cargo, never below
    r = Rig(model)
    r.run(1.5, mangle=load_cells())
    r.sensors.payload_kg = -200.0
    r.run(12.0, mangle=load_cells())
    assert 0.0 <= r.last.status.payload_kg < 0.1
    assert not any(d.faults for d in r.decisions)


MISMATCH = Fault("fusion", FaultKind.MODEL_MISMATCH)


def _mismatched(model: CraneModel):
    """(rig, the gateway's model, the load cells' noise): MODEL_MISMATCH latched, the
    sensors' crane with its truck's CoG 0.8 m off the gateway's. The residual check would
    name a cell first (a model this wrong leaves residuals): it is kept out, to see the
    cross-monitor alone."""
    quiet = dataclasses.replace(model.params.gateway, residual_allowance_n=1e5)
    model = CraneModel(dataclasses.replace(model.params, gateway=quiet))
    r = Rig(model)
    noisy = load_cells()
    r.run(1.5, mangle=noisy)
    x, y, z = model.params.truck_cog_m
    r.sensors.model = CraneModel(dataclasses.replace(model.params, truck_cog_m=(x - 0.8, y, z)))
    r.run(1.5, mangle=noisy)
    assert MISMATCH in r.last.faults
    return r, model, noisy


def test_model_mismatch_clears_only_after_the_channels_agreed_over_a_motion(model):
    r, model, noisy = _mismatched(model)
    r.sensors.model = model  # agreeing again, on a standing crane
    r.run(5.0, mangle=noisy)
    assert MISMATCH in r.last.faults  # agreement without motion proves nothing
    step = math.radians(18.0) * PERIOD  # the slew, one way, then the levers neutral
    r.run(1.0, mangle=noisy, move=lambda q: Joints(q.slew - step, q.inner, q.outer, q.telescope))
    r.run(3.0, mangle=noisy)
    assert MISMATCH not in r.last.faults


def test_model_mismatch_stays_while_a_channel_is_missing_even_over_a_motion(model):
    # as above, but while the crane slews a load cell's frames fail their CRC: the
    # channels cannot agree with one of them gone, so nothing shows the mismatch gone
    r, model, noisy = _mismatched(model)
    r.sensors.model = model
    r.run(1.0, mangle=noisy)
    cell_id = GW.frame_id("OutriggerLoad2")

    def without_a_cell(f: RawFrame) -> RawFrame:
        f = noisy(f)
        if f.arbitration_id != cell_id:
            return f
        return RawFrame(f.arbitration_id, bytes([f.data[0] ^ 0x01]) + f.data[1:])

    step = math.radians(18.0) * PERIOD
    r.run(1.0, mangle=without_a_cell, move=lambda q: q._replace(slew=q.slew - step))
    r.run(3.0, mangle=without_a_cell)
    assert MISMATCH in r.last.faults


def test_model_mismatch_stays_while_the_channels_disagree_within_the_debounce(model):
    # a debounce longer than the latch's clear time: a new disagreement that is not yet
    # a MODEL_MISMATCH of its own is still no agreement, and the latched one holds
    slow = dataclasses.replace(
        model.params.gateway, residual_allowance_n=1e5, mismatch_debounce_s=3.0
    )
    model = CraneModel(dataclasses.replace(model.params, gateway=slow))
    x, y, z = model.params.truck_cog_m
    wrong = CraneModel(dataclasses.replace(model.params, truck_cog_m=(x - 0.8, y, z)))
    r = Rig(model)
    noisy = load_cells()
    r.run(1.5, mangle=noisy)
    r.sensors.model = wrong
    r.run(4.0, mangle=noisy)
    assert MISMATCH in r.last.faults
    r.sensors.model = model
    r.run(1.0, mangle=noisy)
    r.sensors.model = wrong
    r.run(2.8, mangle=noisy)  # longer than latch_clear_valid_s, shorter than the debounce
    assert r.core.settings.latch_clear_valid_s < 2.5
    assert MISMATCH in r.last.faults


def test_no_load_cell_is_judged_at_a_pose_an_encoder_latch_doubts(model):
    # the inner boom's encoder fails its CRC for 0.2 s, then reads 6 deg off while its
    # latch holds: the model's reactions at that pose are wrong, no cell is to blame and
    # the cargo has not changed
    r = Rig(model)
    r.run(1.5)
    inner_id = GW.frame_id("InnerBoomEncoder")
    tx = Codec()

    def inner(offset_deg: float, crc_ok: bool = True):
        def mangle(f: RawFrame) -> RawFrame:
            if f.arbitration_id != inner_id:
                return f
            if not crc_ok:
                return RawFrame(f.arbitration_id, bytes([f.data[0] ^ 0x01]) + f.data[1:])
            d = GW.decode(f.arbitration_id, f.data)
            deg = math.degrees(d.reading.value) + offset_deg
            return tx.encode_frame(
                "InnerBoomEncoder", {"InnerBoomAngle": deg, "Status": 1}, counter=d.counter
            )

        return mangle

    r.run(0.2, mangle=inner(0.0, crc_ok=False))
    t0 = r.t
    r.run(1.5, mangle=inner(6.0))
    latched = [d for d in r.decisions if d.t_s >= t0]
    assert all(any(f.message == "InnerBoomEncoder" for f in d.faults) for d in latched)
    assert not any(f.message in OUTRIGGERS for d in latched for f in d.faults)
    assert {d.status.payload_kg for d in latched} == {latched[0].status.payload_kg}


def _reference(readings, noise, lag_s, drive, reaction_s, wraps):
    """The filter written as the textbook's matrices (numpy): F, Q, H, the update; what
    ``JointFilter`` must equal step by step."""
    r, q = noise * noise, (drive / reaction_s) ** 2
    x = P = t = None
    out = []
    for value, now, applied in readings:
        if t is None:
            x, P, t = np.array([value, 0.0]), np.diag([r, drive * drive]), now
            out.append((x.copy(), P.copy()))
            continue
        dt = max(0.0, now - t)
        a = 1.0 if applied is None else (math.exp(-dt / lag_s) if lag_s > 0 else 0.0)
        F = np.array([[1.0, dt], [0.0, a]])
        B = np.array([0.0, 1.0 - a])
        x = F @ x + (B * applied if applied is not None else 0.0)
        Q = q * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
        P = F @ P @ F.T + Q
        y = value - x[0]
        if wraps:
            y = (y + math.pi) % (2 * math.pi) - math.pi
        K = P[:, 0] / (P[0, 0] + r)
        x = x + K * y
        if wraps:
            x[0] %= 2 * math.pi
        P = P - np.outer(K, P[0, :])
        t = now
        out.append((x.copy(), P.copy()))
    return out


@pytest.mark.parametrize("lag_s", [0.2, 0.0])
@pytest.mark.parametrize("wraps", [False, True])
def test_the_filter_is_the_textbook_kalman_filter(lag_s, wraps):
    rng = random.Random(5)
    readings, t, q = [], 0.0, 6.2
    for i in range(120):
        t += rng.choice((0.01, 0.01, 0.02, 0.0, 0.013)) if i else 0.0
        q = (q + 0.003 + rng.gauss(0.0, NOISE_RAD)) % (2 * math.pi) if wraps else q + 0.003
        applied = None if i % 17 == 5 else rng.choice((0.0, DRIVE, -DRIVE, 0.3 * DRIVE))
        readings.append((q, t, applied))
    readings.append((q, t - 0.005, 0.0))  # a reading that seems older: a position only
    f = JointFilter(NOISE_RAD, lag_s, DRIVE, 0.35, wraps)
    for (value, now, applied), (x, P) in zip(
        readings, _reference(readings, NOISE_RAD, lag_s, DRIVE, 0.35, wraps), strict=True
    ):
        f.update(value, now, applied)
        assert (f.x, f.v) == pytest.approx((x[0], x[1]), rel=1e-9, abs=1e-12)
        assert (f.pxx, f.pxv, f.pvv) == pytest.approx(
            (P[0, 0], P[0, 1], P[1, 1]), rel=1e-9, abs=1e-15
        )
    assert f.speed_sigma == pytest.approx(math.sqrt(P[1, 1]))
