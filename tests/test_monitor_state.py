"""The monitor's state model on frames built through the real DBC (Codec.encode): what the
bus shows in, the snapshot out; time advanced through the arguments, never a clock."""

from __future__ import annotations

import math

import pytest

import gateway.monitor.state as state_module
from gateway.crane.params import load_params
from gateway.monitor.source import build_config
from gateway.monitor.state import (
    EVENTS_KEPT,
    TREND_STEP_S,
    TREND_WINDOW_S,
    EventKind,
    MonitorState,
)
from gateway.network.codec import Codec
from gateway.network.faults import FaultKind
from gateway.network.messages import CONTRACT, STATUS
from gateway.network.values import (
    DecodedFrame,
    LimitsCommand,
    Mode,
    StatusReport,
    StopCommand,
    StopReason,
)

T0 = 1000.0  # an arbitrary bus time: the snapshot counts from the first frame


@pytest.fixture(scope="module")
def codec() -> Codec:
    return Codec()


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture
def monitor(codec, params) -> MonitorState:
    return MonitorState(build_config(codec, params), codec.check_e2e)


def frame(codec: Codec, name: str, signals: dict, counter: int | None = None) -> DecodedFrame:
    ident = codec.frame_id(name)
    return codec.decode(ident, codec.encode(name, signals, counter=counter))


def raw(codec: Codec, ident: int, data: bytes) -> DecodedFrame:
    return codec.decode(ident, data)


def status(codec: Codec, **fields) -> list[DecodedFrame]:
    """The three GatewayStatus pages of a StatusReport, as the gateway encodes them."""
    report = StatusReport(
        **{
            "wb_model": 0.2,
            "wb_measured": 0.25,
            "wb_fused": 0.2,
            "min_reaction_n": 20_000.0,
            "tip_axis": 4,
            "cog_x_m": -0.5,
            "cog_z_m": 0.3,
            "payload_kg": 560.0,
            "faults": frozenset(),
            **fields,
        }
    )
    return [raw(codec, f.arbitration_id, f.data) for f in codec.encode_output(report)]


def limits(codec: Codec, mode: Mode, pct: float = 100.0) -> DecodedFrame:
    cmd = LimitsCommand(*([pct] * 8), mode=mode)
    (f,) = codec.encode_output(cmd)
    return raw(codec, f.arbitration_id, f.data)


def stop(codec: Codec, reason: StopReason) -> DecodedFrame:
    (f,) = codec.encode_output(StopCommand(reason))
    return raw(codec, f.arbitration_id, f.data)


def take_all(monitor: MonitorState, frames: list[DecodedFrame], t: float) -> None:
    for f in frames:
        monitor.take(f, t)


# --- names and purity --------------------------------------------------------------------------


def test_the_names_the_model_reads_are_the_dbc_contract():
    for name in (
        state_module.WB_FUSED,
        state_module.WB_MODEL,
        state_module.WB_MEASURED,
        state_module.TIP_AXIS,
        state_module.FAULTS,
        state_module.MIN_REACTION,
        state_module.COG_X,
        state_module.COG_Z,
        state_module.PAYLOAD,
    ):
        assert name in CONTRACT[STATUS]


# --- GatewayStatus, GatewayLimits, GatewayStop -----------------------------------------------


def test_status_pages_give_wb_cog_axis_and_reactions(codec, monitor):
    take_all(monitor, status(codec), T0)
    snap = monitor.snapshot(T0)
    assert snap.wb_fused == pytest.approx(0.2, abs=0.0005)
    assert snap.wb_model == pytest.approx(0.2, abs=0.0005)
    assert snap.wb_measured == pytest.approx(0.25, abs=0.0005)
    assert snap.min_reaction_n == pytest.approx(20_000.0, abs=5.0)  # 0.01 kN steps
    assert snap.cog_m == pytest.approx((-0.5, 0.3), abs=0.0005)
    assert snap.payload_kg == pytest.approx(560.0, abs=0.5)
    assert snap.tip_axis == 4
    assert snap.as_json()["governing_axis"] == "k4"
    assert snap.t_s == 0.0


def test_no_estimate_sent_as_the_dbc_minimum_shows_as_none(codec, monitor):
    nan = math.nan
    pages = status(codec, wb_model=nan, wb_measured=nan, wb_fused=nan, cog_x_m=nan, tip_axis=0)
    take_all(monitor, pages, T0)
    snap = monitor.snapshot(T0)
    assert (snap.wb_fused, snap.wb_model, snap.wb_measured, snap.cog_m) == (None, None, None, None)
    assert snap.tip_axis == 0
    assert snap.as_json()["governing_axis"] is None
    # the first estimate replaces it
    take_all(monitor, status(codec, wb_fused=0.0), T0 + 0.05)
    assert monitor.snapshot(T0 + 0.05).wb_fused == 0.0


def test_limits_and_mode_changes_are_events_in_order(codec, monitor):
    monitor.take(limits(codec, Mode.FAULT, 0.0), T0)
    monitor.take(limits(codec, Mode.FAULT, 0.0), T0 + 0.01)  # no change, no event
    monitor.take(limits(codec, Mode.NORMAL), T0 + 0.02)
    cmd = LimitsCommand(100, 40, 100, 0, 100, 100, 30, 100, mode=Mode.LIMITING)
    (f,) = codec.encode_output(cmd)
    monitor.take(raw(codec, f.arbitration_id, f.data), T0 + 0.03)
    snap = monitor.snapshot(T0 + 0.03)
    assert snap.mode == "LIMITING"
    assert snap.limits_pct == (100, 40, 100, 0, 100, 100, 30, 100)
    assert [(e.kind, e.previous, e.name) for e in snap.events] == [
        (EventKind.MODE, None, "FAULT"),
        (EventKind.MODE, "FAULT", "NORMAL"),
        (EventKind.MODE, "NORMAL", "LIMITING"),
    ]
    assert [e.t_s for e in snap.events] == pytest.approx([0.0, 0.02, 0.03], abs=1e-9)
    assert snap.as_json()["limits_pct"]["inner"] == {"pos": 100, "neg": 0}


def test_a_stop_holds_while_its_frames_come_and_is_released_when_they_cease(codec, monitor):
    timeout = monitor.config.stop_timeout_s
    assert timeout == pytest.approx(0.05, abs=1e-12)  # 5 x GatewayStop's 10 ms cycle
    for k in range(10):
        monitor.take(stop(codec, StopReason.LOOKAHEAD), T0 + 0.01 * k)
    last = T0 + 0.09
    assert monitor.snapshot(last).stop == "LOOKAHEAD"
    assert monitor.snapshot(last + timeout).stop == "LOOKAHEAD"  # the boundary: still held
    assert monitor.snapshot(last + timeout + 1e-6).stop is None
    snap = monitor.snapshot(last + 1.0)
    assert snap.last_stop == (pytest.approx(0.0, abs=1e-9), "LOOKAHEAD")
    kinds = [e.kind for e in snap.events]
    assert kinds == [EventKind.STOP]  # the release is seen with the next frame
    monitor.take(limits(codec, Mode.LIMITING), last + timeout + 0.001)
    snap = monitor.snapshot(last + timeout + 0.001)
    assert [(e.kind, e.name) for e in snap.events][-2:] == [
        (EventKind.STOP_RELEASED, "LOOKAHEAD"),
        (EventKind.MODE, "LIMITING"),
    ]


def test_a_stop_whose_reason_changes_is_a_new_stop(codec, monitor):
    monitor.take(stop(codec, StopReason.LOOKAHEAD), T0)
    monitor.take(stop(codec, StopReason.WB_LIMIT), T0 + 0.01)
    snap = monitor.snapshot(T0 + 0.01)
    assert snap.stop == "WB_LIMIT"
    assert snap.last_stop == (pytest.approx(0.01, abs=1e-9), "WB_LIMIT")
    assert [(e.kind, e.name) for e in snap.events] == [
        (EventKind.STOP, "LOOKAHEAD"),
        (EventKind.STOP, "WB_LIMIT"),
    ]


def test_faults_appear_and_clear_by_name(codec, monitor):
    take_all(monitor, status(codec, faults=frozenset({FaultKind.BAD_CRC, FaultKind.TIMEOUT})), T0)
    assert monitor.snapshot(T0).faults == ("TIMEOUT", "BAD_CRC")  # bit order
    take_all(monitor, status(codec, faults=frozenset({FaultKind.BAD_CRC})), T0 + 0.05)
    take_all(monitor, status(codec), T0 + 0.1)
    snap = monitor.snapshot(T0 + 0.1)
    assert snap.faults == ()
    assert [(e.kind, e.name) for e in snap.events] == [
        (EventKind.FAULT, "TIMEOUT"),
        (EventKind.FAULT, "BAD_CRC"),
        (EventKind.FAULT_CLEARED, "TIMEOUT"),
        (EventKind.FAULT_CLEARED, "BAD_CRC"),
    ]


def test_every_fault_bit_has_its_name(codec, monitor):
    every = frozenset(FaultKind)
    take_all(monitor, status(codec, faults=every), T0)
    assert monitor.snapshot(T0).faults == tuple(k.name for k in sorted(every))


def test_only_the_newest_events_are_kept_and_all_are_counted(codec, monitor):
    for k in range(EVENTS_KEPT + 5):
        monitor.take(limits(codec, Mode.NORMAL if k % 2 else Mode.LIMITING), T0 + 0.01 * k)
    snap = monitor.snapshot(T0 + 1.0)
    assert len(snap.events) == EVENTS_KEPT
    assert snap.event_count == EVENTS_KEPT + 5
    assert snap.events[-1].t_s == pytest.approx(0.01 * (EVENTS_KEPT + 4), abs=1e-9)


# --- sensors --------------------------------------------------------------------------------


def test_sensor_readings_in_si(codec, monitor):
    for i in range(4):
        signals = {"Reaction": 10.0 * (i + 1), "Extension": 1.1, "Status": 1}
        monitor.take(frame(codec, f"OutriggerLoad{i + 1}", signals), T0)
    monitor.take(frame(codec, "SlewEncoder", {"SlewAngle": 135.0, "Status": 1}), T0)
    monitor.take(frame(codec, "TelescopeEncoder", {"TelescopeExtension": 2.4, "Status": 2}), T0)
    snap = monitor.snapshot(T0)
    assert snap.reactions_n == pytest.approx((10_000.0, 20_000.0, 30_000.0, 40_000.0))
    assert snap.joints[0] == pytest.approx(math.radians(135.0))
    assert snap.joints[3] == pytest.approx(2.4)
    out = snap.as_json()
    assert out["reactions_kn"] == [10.0, 20.0, 30.0, 40.0]
    assert out["joints"]["slew_deg"] == 135.0
    by_name = {s.message: s for s in snap.sensors}
    assert by_name["TelescopeEncoder"].status == "DEGRADED"
    assert by_name["SlewEncoder"].status == "OK"


def test_age_of_the_last_valid_frame_and_staleness(codec, monitor):
    monitor.take(frame(codec, "SlewEncoder", {"SlewAngle": 10.0, "Status": 1}), T0)
    timeout = 0.05  # 5 x the encoder's 10 ms cycle
    at = {s.message: s for s in monitor.snapshot(T0 + timeout).sensors}
    assert at["SlewEncoder"].age_s == pytest.approx(timeout, abs=1e-9)
    assert not at["SlewEncoder"].stale  # the boundary: not yet
    later = {s.message: s for s in monitor.snapshot(T0 + timeout + 1e-6).sensors}
    assert later["SlewEncoder"].stale
    assert later["InnerBoomEncoder"].age_s is None and later["InnerBoomEncoder"].stale
    assert not later["WindSpeed"].stale  # optional: not stale until it has been seen
    assert not later["GatewayStop"].stale  # sent on event: never stale


def test_every_message_is_aged_by_its_valid_frames_only(codec, monitor):
    """A sweep over every DBC message: a good frame refreshes its age, a bad CRC or any
    other length does not and is counted; nothing of a bad frame is used."""
    t = T0
    for message in sorted(codec.database.messages, key=lambda m: m.frame_id):
        name, ident, length = message.name, message.frame_id, message.length
        good = bytes(codec.encode_frame(name, _plausible(codec, name)).data)
        monitor.take(raw(codec, ident, good), t)
        bad_crc = bytes([good[0] ^ 0x5A]) + good[1:]
        monitor.take(raw(codec, ident, bad_crc), t + 0.5)
        for n in range(9):
            if n != length:
                monitor.take(raw(codec, ident, (good + bytes(8))[:n]), t + 0.5)
        ages = {s.message: s for s in monitor.snapshot(t + 0.5).sensors}
        assert ages[name].age_s == pytest.approx(0.5, abs=1e-9), name
        assert ages[name].invalid == 1 + 8, name
        t += 1.0
    snap = monitor.snapshot(t)
    assert snap.invalid_frames == 9 * len(codec.database.messages)


def _plausible(codec: Codec, name: str) -> dict:
    message = codec.database.get_message_by_name(name)
    signals = {}
    for s in message.signals:
        if s.name in ("CRC", "Counter"):
            continue
        if s.multiplexer_ids and 0 not in s.multiplexer_ids:
            continue
        low = s.minimum if s.minimum is not None else 0
        signals[s.name] = 1 if s.name in ("Status", "Watchdog") else max(low, 0)
    return signals


def test_a_frame_with_a_bad_crc_changes_no_value(codec, monitor):
    data = bytearray(
        codec.encode("OutriggerLoad2", {"Reaction": 42.0, "Extension": 1.1, "Status": 1})
    )
    data[0] ^= 0xFF
    monitor.take(raw(codec, codec.frame_id("OutriggerLoad2"), bytes(data)), T0)
    for f in status(codec):
        bad = bytearray(f.data)
        bad[0] ^= 0x01
        monitor.take(raw(codec, f.arbitration_id, bytes(bad)), T0)
    snap = monitor.snapshot(T0)
    assert snap.reactions_n[1] is None
    assert snap.wb_fused is None and snap.tip_axis == 0
    assert snap.invalid_frames == 4


def test_unknown_ids_are_counted_and_ignored(codec, monitor):
    monitor.take(raw(codec, 0x7FF, bytes(8)), T0)
    monitor.take(codec.decode(0x110, bytes(4), is_extended_id=True), T0)
    snap = monitor.snapshot(T0)
    assert (snap.frames, snap.unknown_frames, snap.invalid_frames) == (2, 2, 0)


# --- trend, trail, contour ----------------------------------------------------------------------


def test_the_trend_keeps_the_lowest_wb_per_step_over_the_window(codec, monitor):
    for k, wb in enumerate((0.30, 0.10, 0.20)):  # within one 0.1 s step
        take_all(monitor, status(codec, wb_fused=wb), T0 + 0.02 * k)
    take_all(monitor, status(codec, wb_fused=0.5), T0 + 1.5 * TREND_STEP_S)
    trend = monitor.snapshot(T0 + 1.5 * TREND_STEP_S).wb_trend
    assert [p[1] for p in trend] == pytest.approx([0.10, 0.5])
    # a minute later the first points are out of the window
    take_all(monitor, status(codec, wb_fused=0.4), T0 + TREND_WINDOW_S + 1.0)
    late = monitor.snapshot(T0 + TREND_WINDOW_S + 1.0)
    assert [p[1] for p in late.wb_trend] == pytest.approx([0.4])
    assert late.cog_trail_m == (pytest.approx((-0.5, 0.3)),)


def test_the_cog_trail_follows_the_geometry_page(codec, monitor):
    for k in range(5):
        take_all(monitor, status(codec, cog_x_m=-0.1 * k), T0 + TREND_STEP_S * (k + 0.5))
    trail = monitor.snapshot(T0 + 0.5).cog_trail_m
    assert [x for x, _ in trail] == pytest.approx([0.0, -0.1, -0.2, -0.3, -0.4])


def test_the_contour_follows_the_measured_outrigger_extensions(codec, monitor, params):
    full = params.gateway.outrigger_full_extension_m
    assert monitor.snapshot(T0).supports_m == params.supports_m  # nothing measured: as set
    monitor.take(
        frame(codec, "OutriggerLoad4", {"Reaction": 20.0, "Extension": full - 0.5, "Status": 1}), T0
    )  # S4: a stabiliser
    moved = monitor.snapshot(T0).supports_m
    assert moved == params.supports_at((None, None, None, full - 0.5)) != params.supports_m


def test_a_short_beam_moves_its_pad_in_never_past_5_cm_and_tyres_stay(params):
    full = params.gateway.outrigger_full_extension_m
    kinds = params.support_kinds
    moved = params.supports_at((0.0,) * len(kinds))  # every beam fully in
    for (x, z), (x0, z0), kind in zip(moved, params.supports_m, kinds, strict=True):
        assert x == x0
        if kind == "tyres":
            assert z == z0
        else:
            assert abs(z) == pytest.approx(max(abs(z0) - full, 0.05)) and z * z0 > 0
    assert params.supports_at((None,) * len(kinds)) == params.supports_m  # unknown: as set


def test_same_frames_same_snapshot(codec, params):
    def run():
        m = MonitorState(build_config(codec, params), codec.check_e2e)
        take_all(m, status(codec, faults=frozenset({FaultKind.STALE})), T0)
        m.take(limits(codec, Mode.STOP, 0.0), T0 + 0.01)
        m.take(stop(codec, StopReason.WIND), T0 + 0.01)
        return m.snapshot(T0 + 0.02)

    assert run() == run()
