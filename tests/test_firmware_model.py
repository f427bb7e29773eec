"""The bench models (firmware_model/): nodes, faults, valve watchdog, closed loop.

Frames are checked through the real DBC (the codec decodes what the nodes sent); time is
advanced through the arguments only.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections import defaultdict

import numpy as np
import pytest
from rigs import PAPER_START

from firmware_model import SimConfig, simulate
from firmware_model.crane import CraneMotion, truth_params
from firmware_model.injection import COUNTER_JUMP, DEFAULT_DROPOUT_S
from firmware_model.logfile import write_log
from firmware_model.node import TIME_EPS_S, Cycle, due
from firmware_model.remote import OperatorRemote, RemoteConfig, task_groups
from firmware_model.sim import planned_duration_s
from firmware_model.valves import ValveConfig, ValveController
from firmware_model.virtual_bus import VirtualBus, frame_bits
from gateway.crane.params import STABILISER, TYRES
from gateway.crane.stability import CraneModel
from gateway.errors import ConfigError
from gateway.network.codec import Codec
from gateway.network.values import (
    LimitsCommand,
    Mode,
    RawFrame,
    StopCommand,
    StopReason,
    WatchdogState,
)
from gateway.study.paper import variant_path
from gateway.study.scenario import load_scenario, parse_scenario
from gateway.study.trajectory import run as nominal_run

CODEC = Codec()
DB = CODEC.database

POSE = """
payload_kg = 560.0
[initial]
slew = 135.0
inner = 112.0
outer = 139.8
telescope = 2.4
"""


def scenario_text(moves: str = "", faults: str = "", truth: str = "") -> str:
    text = POSE + moves
    text += faults
    if truth:
        text += "[truth]\n" + truth
    return text


SLEW_MOVE = '[[move]]\njoint = "slew"\ndelta = -30.0\n'


def frames_of(result, name: str) -> list[tuple[float, bytes]]:
    fid = CODEC.frame_id(name)
    return [(f.t_s, f.frame.data) for f in result.frames if f.frame.arbitration_id == fid]


def counter_steps(frames: list[tuple[float, bytes]]) -> list[int]:
    counters = [d[1] & 0x0F for _, d in frames]
    return [(b - a) % 16 for a, b in itertools.pairwise(counters)]


def short_config(**remote) -> SimConfig:
    return SimConfig(remote=RemoteConfig(**{"give_up_s": 3.0, **remote}), tail_s=0.5)


# --- the node API and the bus -------------------------------------------------------------


def test_cycle_has_no_drift_and_skips_missed_cycles():
    cycle = Cycle(0.01, 0.003)
    for _ in range(100_000):
        cycle.advance(cycle.next_s)
    assert cycle.next_s == pytest.approx(0.003 + 100_000 * 0.01, abs=1e-9)
    cycle.advance(cycle.next_s + 0.055)  # a late caller: the missed cycles are skipped
    assert cycle.next_s > 0.003 + 100_000 * 0.01 + 0.055


def test_bus_arbitrates_by_id_and_takes_worst_case_bits():
    bus = VirtualBus(500_000)
    frames = [RawFrame(0x300, bytes(8)), RawFrame(0x050, bytes(3)), RawFrame(0x110, bytes(4))]
    bus.submit(frames, 0, 1.0)
    order, t = [], 1.0
    while bus.has_pending:
        bus.start(t)
        t = bus.done_s
        order.append((bus.finish()[0].arbitration_id, t))
    assert [fid for fid, _ in order] == [0x050, 0x110, 0x300]
    assert frame_bits(3) == 85 and frame_bits(8) == 135  # docs/network.md's table
    assert order[0][1] == pytest.approx(1.0 + 85 / 500_000, abs=1e-9)
    assert order[-1][1] == pytest.approx(1.0 + (85 + 95 + 135) / 500_000, abs=1e-9)


# --- cycle times, E2E, Status ----------------------------------------------------------------


@pytest.fixture(scope="module")
def healthy():
    """Closed loop, a short slew, an anemometer fitted: every message of the DBC on the bus."""
    s = parse_scenario(scenario_text(SLEW_MOVE, truth="wind_m_s = 5.0\n"), "healthy.toml")
    return simulate(s, closed_loop=True, seed=3, config=short_config())


def test_every_message_at_its_dbc_cycle_time(healthy):
    seen = set()
    for message in DB.messages:
        frames = frames_of(healthy, message.name)
        if message.name == "GatewayStop":
            assert frames == []  # on event only; nothing stops this harmless slew
            continue
        seen.add(message.name)
        times = np.array([t for t, _ in frames])
        if message.name == "GatewayStatus":  # three pages back to back per cycle
            times = times[::3]
        gaps = np.diff(times)
        assert np.median(gaps) == pytest.approx(message.cycle_time / 1000.0, abs=2e-4), message.name
        assert gaps.max() < message.cycle_time / 1000.0 + 2e-3, message.name
    assert len(seen) == len(DB.messages) - 1


def test_every_frame_passes_e2e_with_an_advancing_counter_and_status_ok(healthy):
    by_id = defaultdict(list)
    for f in healthy.frames:
        by_id[f.frame.arbitration_id].append(f.frame.data)
    for fid, payloads in by_id.items():
        name = CODEC.message_name(fid)
        assert all(CODEC.check_e2e(name, d) for d in payloads), name
        counters = [d[1] & 0x0F for d in payloads]
        assert all((b - a) % 16 == 1 for a, b in itertools.pairwise(counters)), name
        signals = CODEC.decode_signals(name, payloads[-1])
        if "Status" in signals:
            assert signals["Status"] == 1, name  # OK


def test_sensor_values_are_the_truth_plus_realistic_noise(healthy, params):
    t_enc = np.array([t for t, _ in frames_of(healthy, "OuterBoomEncoder")])
    outer = np.array(
        [
            CODEC.decode_signals("OuterBoomEncoder", d)["OuterBoomAngle"]
            for _, d in frames_of(healthy, "OuterBoomEncoder")
        ]
    )
    truth = np.degrees(np.interp(t_enc, healthy.t_s, healthy.true_joints[:, 2]))
    assert np.std(outer - truth) == pytest.approx(0.02, rel=0.25)  # 0.02 deg, 0.01 deg LSB
    loads = frames_of(healthy, "OutriggerLoad1")
    reaction = np.array([CODEC.decode_signals("OutriggerLoad1", d)["Reaction"] for _, d in loads])
    t_load = np.array([t for t, _ in loads])
    q = np.column_stack(
        [np.interp(t_load - 0.02, healthy.t_s, healthy.true_joints[:, j]) for j in range(4)]
    )  # the 20 ms lag, roughly
    q[:, 0] %= 2 * math.pi
    true_kn = CraneModel(params).evaluate_batch(q, 560.0).reactions_n[:, 0] / 1e3
    error = reaction - true_kn
    assert abs(np.mean(error)) < 0.1
    assert np.std(error) == pytest.approx(0.1 + 0.002 * np.mean(true_kn), rel=0.3)


def test_stabilisers_report_their_extension_tyres_none(healthy, params):
    for i, kind in enumerate(params.support_kinds):
        name = f"OutriggerLoad{i + 1}"
        ext = [CODEC.decode_signals(name, d)["Extension"] for _, d in frames_of(healthy, name)]
        full = params.gateway.outrigger_full_extension_m if kind == STABILISER else 0.0
        assert abs(np.mean(ext) - full) < 0.001 and np.std(ext) < 0.002, name
    assert set(params.support_kinds) == {STABILISER, TYRES}  # both kinds were seen


def test_the_crane_is_traced_densely_enough_for_the_wb_series(healthy):
    assert "Crane" not in healthy.nodes  # the crane is not a bus node
    assert np.diff(healthy.t_s).max() == pytest.approx(0.001, abs=1e-9)
    remote = healthy.nodes["Remote"]
    assert remote.crane.trace_gap_s() < 0.005


# --- every fault kind ---------------------------------------------------------------------

FAULTS = """
[[fault]]
at_s = 1.5
message = "OutriggerLoad2"
kind = "stuck"
duration_s = 0.5
[[fault]]
at_s = 1.5
message = "SlewEncoder"
kind = "drift"
duration_s = 1.0
[[fault]]
at_s = 1.5
message = "OutriggerLoad1"
kind = "dropout"
[[fault]]
at_s = 1.5
message = "TelescopeEncoder"
kind = "out_of_range"
duration_s = 0.5
[[fault]]
at_s = 1.5
message = "InnerBoomEncoder"
kind = "bad_crc"
duration_s = 0.5
[[fault]]
at_s = 1.5
message = "OuterBoomEncoder"
kind = "bad_counter"
duration_s = 0.5
[[fault]]
at_s = 1.5
message = "OutriggerLoad3"
kind = "silence"
duration_s = 0.5
[[fault]]
at_s = 2.0
message = "OutriggerLoad4"
kind = "silence"
[[fault]]
at_s = 1.5
message = "OperatorRequest"
kind = "bad_crc"
duration_s = 0.3
"""


@pytest.fixture(scope="module")
def faulted():
    s = parse_scenario(scenario_text(SLEW_MOVE, FAULTS), "faults.toml")
    return simulate(s, closed_loop=False, seed=1, config=short_config(start_s=1.0))


def _split(frames, t0, t1):
    before = [(t, d) for t, d in frames if t < t0]
    during = [(t, d) for t, d in frames if t0 <= t < t1]
    after = [(t, d) for t, d in frames if t >= t1]
    return before, during, after


def test_fault_stuck_freezes_the_value_with_a_running_counter(faulted):
    _, during, after = _split(frames_of(faulted, "OutriggerLoad2"), 1.5, 2.0)
    values = {
        (s["Reaction"], s["Extension"])
        for s in (CODEC.decode_signals("OutriggerLoad2", d) for _, d in during)
    }
    assert len(during) == 50 and len(values) == 1
    assert set(counter_steps(during)) == {1}
    assert all(CODEC.check_e2e("OutriggerLoad2", d) for _, d in during)
    after_values = {CODEC.decode_signals("OutriggerLoad2", d)["Reaction"] for _, d in after}
    assert len(after_values) > 10  # live again


def test_fault_drift_moves_away_from_the_truth_at_1_deg_per_s(faulted):
    frames = frames_of(faulted, "SlewEncoder")
    _, during, after = _split(frames, 1.5, 2.5)
    t = np.array([t for t, _ in during])
    reading = np.array([CODEC.decode_signals("SlewEncoder", d)["SlewAngle"] for _, d in during])
    truth = np.degrees(np.interp(t, faulted.t_s, faulted.true_joints[:, 0])) % 360
    error = reading - truth
    slope = np.polyfit(t - 1.5, error, 1)[0]
    assert slope == pytest.approx(1.0, abs=0.05)
    assert all(CODEC.check_e2e("SlewEncoder", d) for _, d in during)
    t_a = np.array([t for t, _ in after])
    reading_a = np.array([CODEC.decode_signals("SlewEncoder", d)["SlewAngle"] for _, d in after])
    truth_a = np.degrees(np.interp(t_a, faulted.t_s, faulted.true_joints[:, 0])) % 360
    assert np.abs(reading_a - truth_a).max() < 0.15


def test_fault_dropout_loses_frames_for_0_2_s_and_the_counter_jumps(faulted):
    frames = frames_of(faulted, "OutriggerLoad1")
    before, during, after = _split(frames, 1.5, 1.5 + DEFAULT_DROPOUT_S)
    assert during == []
    assert after[0][0] - before[-1][0] == pytest.approx(DEFAULT_DROPOUT_S + 0.01, abs=0.011)
    lost = round((after[0][0] - before[-1][0]) / 0.01) - 1
    assert counter_steps([before[-1], after[0]]) == [(lost + 1) % 16]


def test_fault_out_of_range_sends_beyond_the_dbc_range_with_valid_e2e(faulted):
    _, during, after = _split(frames_of(faulted, "TelescopeEncoder"), 1.5, 2.0)
    signal = DB.get_message_by_name("TelescopeEncoder").get_signal_by_name("TelescopeExtension")
    values = [CODEC.decode_signals("TelescopeEncoder", d)["TelescopeExtension"] for _, d in during]
    assert len(values) == 50 and all(v > signal.maximum for v in values)
    assert all(CODEC.check_e2e("TelescopeEncoder", d) for _, d in during)
    assert set(counter_steps(during)) == {1}
    assert all(
        CODEC.decode_signals("TelescopeEncoder", d)["TelescopeExtension"] <= signal.maximum
        for _, d in after
    )


def test_fault_bad_crc_corrupts_only_the_crc(faulted):
    before, during, after = _split(frames_of(faulted, "InnerBoomEncoder"), 1.5, 2.0)
    assert len(during) == 50
    assert not any(CODEC.check_e2e("InnerBoomEncoder", d) for _, d in during)
    assert all(CODEC.check_e2e("InnerBoomEncoder", d) for _, d in before + after)
    assert set(counter_steps(before[-1:] + during + after[:1])) == {1}


def test_fault_bad_counter_makes_the_counter_jump(faulted):
    before, during, after = _split(frames_of(faulted, "OuterBoomEncoder"), 1.5, 2.0)
    assert set(counter_steps(during)) == {COUNTER_JUMP}
    assert all(CODEC.check_e2e("OuterBoomEncoder", d) for _, d in during)
    assert set(counter_steps(before)) == {1} and set(counter_steps(after)) == {1}


def test_fault_silence_stops_the_sender_and_its_counter(faulted):
    before, during, after = _split(frames_of(faulted, "OutriggerLoad3"), 1.5, 2.0)
    assert during == [] and after
    assert counter_steps([before[-1], after[0]]) == [1]  # nothing was sent meanwhile
    forever = frames_of(faulted, "OutriggerLoad4")
    assert forever and max(t for t, _ in forever) < 2.0  # no duration: to the end


def test_valve_ignores_a_remote_with_bad_crc(faulted):
    """OperatorRequest bad_crc for 0.3 s: the valves drop the requests after 0.1 s."""
    status = [
        (t, CODEC.decode_signals("ValveStatus", d)) for t, d in frames_of(faulted, "ValveStatus")
    ]
    slewing_before = [s["SlewApplied"] for t, s in status if 1.4 < t < 1.5]
    assert slewing_before and min(slewing_before) <= -90
    # 0.1 s request timeout + 0.15 s dead time + 0.2 s ramp after the last good request
    assert all(s["SlewApplied"] == 0 for t, s in status if 1.5 + 0.46 < t < 1.5 + 0.3 + 0.15)


@pytest.mark.parametrize(
    ("faults", "problem"),
    [
        ('[[fault]]\nat_s = 1.0\nmessage = "NoSuchMessage"\nkind = "stuck"\n', "not a message"),
        ('[[fault]]\nat_s = 1.0\nmessage = "GatewayLimits"\nkind = "stuck"\n', "closed loop"),
    ],
)
def test_unusable_faults_are_config_errors(faults, problem):
    s = parse_scenario(scenario_text(SLEW_MOVE, faults), "bad.toml")
    with pytest.raises(ConfigError, match=problem) as info:
        simulate(s, closed_loop=False)
    assert str(info.value).startswith("bad.toml: fault[0]")


def test_a_negative_fault_duration_is_refused_when_read():
    faults = '[[fault]]\nat_s = 1.0\nmessage = "WindSpeed"\nkind = "silence"\nduration_s = -1.0\n'
    with pytest.raises(ConfigError, match=r"^bad\.toml: fault\[0\]\.duration_s: must be in"):
        parse_scenario(scenario_text(SLEW_MOVE, faults), "bad.toml")


def test_drift_of_an_enum_only_message_is_refused():
    s = parse_scenario(
        scenario_text(
            SLEW_MOVE, '[[fault]]\nat_s = 1.0\nmessage = "GatewayStop"\nkind = "drift"\n'
        ),
        "bad.toml",
    )
    with pytest.raises(ConfigError, match="nothing to drift"):
        simulate(s, closed_loop=True)


# --- truth --------------------------------------------------------------------------------


def test_truth_keys_change_the_simulated_crane(params):
    s = parse_scenario(
        scenario_text(
            SLEW_MOVE,
            truth="payload_kg = 700.0\ncog_error_x_m = 0.05\n"
            "cog_error_z_m = -0.03\ntruck_mass_error_kg = 200.0\n",
        ),
        "t.toml",
    )
    true_params, payload = truth_params(params, s)
    assert payload == 700.0 and true_params.truck_mass_kg == params.truck_mass_kg + 200.0
    q = PAPER_START
    modelled = CraneModel(dataclasses.replace(params, truck_mass_kg=params.truck_mass_kg + 200))
    x0, _, z0 = modelled.evaluate(q, 700.0).cog_m
    x1, _, z1 = CraneModel(true_params).evaluate(q, 700.0).cog_m
    assert (x1 - x0, z1 - z0) == pytest.approx((0.05, -0.03), abs=1e-9)


def test_unknown_truth_key_is_a_config_error(params):
    s = parse_scenario(scenario_text(SLEW_MOVE, truth="payload = 700.0\n"), "t.toml")
    with pytest.raises(ConfigError, match=r"truth\.payload: unknown key"):
        truth_params(params, s)


# --- the valve controller -----------------------------------------------------------------


class ValveBench:
    """The valve controller alone, driven through its node API with hand-made frames:
    OperatorRequest at every 20 ms, GatewayLimits (and GatewayStop) at 5 ms past every 10."""

    REQUEST = ("SlewRequest", "InnerBoomRequest", "OuterBoomRequest", "TelescopeRequest")

    def __init__(self, **config):
        self.valve = ValveController(Codec(), config=ValveConfig(**config))
        self.codec = Codec()  # the gateway's and the remote's encoder
        self.ms = 0
        self.last_limits: RawFrame | None = None

    @property
    def t(self) -> float:
        return self.ms / 1000.0

    def _step_due(self, t: float) -> None:
        while self.valve.next_due_s() <= t + TIME_EPS_S:
            due_s = max(self.valve.next_due_s(), 0.0)
            self.valve.advance(due_s)
            self.valve.step(due_s)

    def run_until(
        self,
        t_end,
        *,
        request=(0, 0, 0, 0),
        limits=100.0,
        send_limits=True,
        limits_frame=None,
        stop=False,
    ):
        while self.ms < round(t_end * 1000):
            t = self.ms / 1000.0
            self._step_due(t - TIME_EPS_S * 2)  # timers due before this millisecond
            self.valve.advance(t)
            if self.ms % 20 == 0:
                frame = self.codec.encode_frame(
                    "OperatorRequest", dict(zip(self.REQUEST, request, strict=True))
                )
                self.valve.on_frame(frame, t)
            if self.ms % 10 == 5 and send_limits:
                frame = limits_frame() if limits_frame else self.limits_frame(limits)
                self.valve.on_frame(frame, t)
            if self.ms % 10 == 5 and stop:
                frame = self.codec.encode_output(StopCommand(StopReason.WB_LIMIT))[0]
                self.valve.on_frame(frame, t)
            self._step_due(t)
            self.ms += 1

    def limits_frame(self, value=100.0) -> RawFrame:
        if isinstance(value, float):
            value = (value,) * 8
        self.last_limits = self.codec.encode_output(LimitsCommand(*value, mode=Mode.NORMAL))[0]
        return self.last_limits


def test_valve_applies_the_limit_of_the_requested_direction_after_dead_time_and_ramp():
    bench = ValveBench()
    bench.run_until(0.5)  # neutral levers, valid limits: armed
    assert bench.valve.watchdog is WatchdogState.ACTIVE
    limits = (30.0, 100.0, 0.0, 0.0, 100.0, 100.0, 0.0, 60.0)  # pos, neg per joint
    bench.run_until(1.0, request=(80, -50, 100, -100), limits=limits)
    # slew +80 under 30 -> 30; inner -50 under neg 0 -> 0; outer +100 -> 100; tele -100 -> -60
    assert bench.valve.commanded == (30.0, 0.0, 100.0, -60.0)
    assert bench.valve.output == pytest.approx([30.0, 0.0, 100.0, -60.0])


def test_valve_dead_time_and_ramp():
    bench = ValveBench()
    bench.run_until(0.5)
    bench.run_until(0.5 + 0.001, request=(100, 0, 0, 0))  # the request arrives at 0.500 s
    t_cmd = 0.5  # the control tick at 0.500 s takes it
    bench.run_until(t_cmd + 0.15, request=(100, 0, 0, 0))
    assert bench.valve.commanded[0] == 100.0 and bench.valve.output[0] == 0.0  # dead time
    bench.run_until(t_cmd + 0.15 + 0.1, request=(100, 0, 0, 0))
    bench.valve.advance(bench.t)
    assert bench.valve.output[0] == pytest.approx(50.0, abs=0.6)  # half way up the ramp
    bench.run_until(t_cmd + 0.15 + 0.2 + 0.002, request=(100, 0, 0, 0))
    assert bench.valve.output[0] == 100.0


@pytest.mark.parametrize("how", ["none", "frozen_counter", "bad_crc"])
def test_valve_watchdog_stops_everything_within_its_timeout(how):
    bench = ValveBench()
    bench.run_until(0.5)
    bench.run_until(1.0, request=(100, 0, 0, 0))
    assert bench.valve.commanded[0] == 100.0
    last_valid = bench.valve._limits_s
    frozen = bench.last_limits  # a stalled gateway: the kernel repeats its last frame

    def bad_crc():
        frame = bench.limits_frame(100.0)
        return RawFrame(frame.arbitration_id, bytes([frame.data[0] ^ 0xFF]) + frame.data[1:])

    kwargs = {
        "none": {"send_limits": False},
        "frozen_counter": {"limits_frame": lambda: frozen},
        "bad_crc": {"limits_frame": bad_crc},
    }[how]
    trip_at = last_valid + 0.05
    bench.run_until(trip_at - 0.001, request=(100, 0, 0, 0), **kwargs)
    assert bench.valve.watchdog is WatchdogState.ACTIVE
    bench.run_until(trip_at + 0.001, request=(100, 0, 0, 0), **kwargs)
    assert bench.valve.watchdog is WatchdogState.TRIPPED
    assert bench.valve.commanded == (0.0, 0.0, 0.0, 0.0)
    tripped_at = bench.valve.events[-1][0]
    assert tripped_at - last_valid <= 0.05 + 1e-6
    # valid limits again: re-armed only once the levers are neutral
    bench.run_until(1.5, request=(100, 0, 0, 0))
    assert bench.valve.watchdog is WatchdogState.TRIPPED
    bench.run_until(1.6)
    assert bench.valve.watchdog is WatchdogState.ACTIVE


def test_valve_stop_holds_until_limits_arrive_after_the_stop_ended():
    bench = ValveBench()
    bench.run_until(0.5)
    bench.run_until(1.0, request=(100, 0, 0, 0))
    bench.run_until(1.3, request=(100, 0, 0, 0), stop=True)
    assert bench.valve.watchdog is WatchdogState.STOPPED
    assert bench.valve.commanded == (0.0,) * 4
    stop_end = bench.valve._stop_s + bench.valve.stop_timeout_s
    bench.run_until(stop_end, request=(100, 0, 0, 0))
    assert bench.valve.watchdog is WatchdogState.STOPPED
    # the limits at stop_end + 10 ms are the first after the end; the next tick takes them
    bench.run_until(stop_end + 0.010 + 0.005 + 0.001, request=(100, 0, 0, 0))
    assert bench.valve.watchdog is WatchdogState.ACTIVE
    assert bench.valve._limits_s > stop_end
    assert bench.valve.commanded[0] == 100.0


# --- the operator remote --------------------------------------------------------------------


def test_parallel_moves_form_one_group_with_absolute_targets():
    s = parse_scenario(
        scenario_text(
            '[[move]]\njoint = "slew"\ndelta = -10.0\n[[move]]\njoint = "telescope"\n'
            'delta = 1.0\nparallel = true\n[[move]]\njoint = "outer"\ndelta = 2.0\n'
        ),
        "p.toml",
    )
    groups = task_groups(s)
    assert [g.moves for g in groups] == [(0, 1), (2,)]
    assert groups[0].joints == (0, 3)
    assert groups[0].targets == pytest.approx((math.radians(125.0), 3.4))
    assert groups[1].targets == pytest.approx((math.radians(141.8),))


def test_remote_releases_the_levers_for_about_a_second_on_gateway_stop(params):
    s = parse_scenario(scenario_text(SLEW_MOVE), "r.toml")
    valve = ValveController(Codec(), gateway_fitted=False)
    crane = CraneMotion(params, s, valve)
    remote = OperatorRemote(Codec(), crane, s, config=RemoteConfig(start_s=0.0))
    stop = Codec().encode_output(StopCommand(StopReason.LOOKAHEAD))[0]
    levers = {}
    t = 0.0
    while t < 3.0:
        crane.advance_to(t)
        if 1.0 <= t < 1.1 and round(t * 1000) % 10 == 0:
            remote.on_frame(stop, t)  # sent cyclically while active
        if due(remote, t):
            frame = remote.step(t)[0]
            levers[round(t, 3)] = CODEC.decode_signals("OperatorRequest", frame.data)
            valve.on_frame(frame, t)
        if due(valve, t):
            valve.step(t)
        t = round(t + 0.001, 6)
    slew = {t: s["SlewRequest"] for t, s in levers.items()}
    assert slew[0.5] == -100
    assert all(v == 0 for t, v in slew.items() if 1.0 < t < 2.0)
    assert min(v for t, v in slew.items() if 2.1 < t < 2.5) == -100  # and on with the task
    assert remote.report.releases == [(1.0, "stop")]


# --- closed loop: the paper's variants ---------------------------------------------------


@pytest.mark.parametrize(
    "variant",
    ["I", "II", "III"],
)
def test_paper_variant_completes_in_closed_loop_without_a_stop(variant, params):
    s = load_scenario(variant_path(variant))
    r = simulate(s, params, closed_loop=True, seed=0, config=short_config())
    assert r.task.completed_s is not None
    assert r.task.completed_s - 1.0 < planned_duration_s(s, params) + 3.0
    assert r.wb_min > 0 and r.tipped_s is None
    assert all(e[1] != "ACTIVE->TRIPPED" for e in r.valve_events)
    assert r.stops == []


def _unsafe_payload(model, scenario) -> tuple[float, float]:
    """(the least payload with Wb_min < 0 over the nominal plan, when it goes below 0)."""
    low, high = scenario.payload_kg, 3000.0
    for _ in range(30):
        mid = 0.5 * (low + high)
        low, high = (
            (low, mid)
            if nominal_run(model, scenario, 0.01, mid).statics.wb.min() < 0
            else (mid, high)
        )
    traj = nominal_run(model, scenario, 0.01, high)
    return high, float(traj.t_s[traj.i_min])


@pytest.fixture(scope="module")
def unsafe_iii(params):
    model = CraneModel(params)
    s = load_scenario(variant_path("III"))
    payload, t_min = _unsafe_payload(model, s)
    heavy = dataclasses.replace(s, truth={"payload_kg": payload + 30.0})
    return payload, t_min, heavy


def test_unsafe_payloads_of_the_paper_variants(params):
    model = CraneModel(params)
    found = {v: _unsafe_payload(model, load_scenario(variant_path(v))) for v in ("I", "II", "III")}
    assert found["III"][0] == pytest.approx(565.3, abs=2.0)  # during the slew
    assert 14.0 < found["III"][1] < 16.0
    for v in ("I", "II"):  # their end pose: the set-down with the boom over the front
        plan = nominal_run(CraneModel(params), load_scenario(variant_path(v)), 0.01)
        assert found[v][0] == pytest.approx(714.7, abs=2.0)
        assert found[v][1] == pytest.approx(plan.duration_s, abs=1e-9)


def test_gateway_stops_the_unsafe_variant_iii_before_wb_reaches_0(unsafe_iii, params):
    _, _, heavy = unsafe_iii
    cfg = dataclasses.replace(short_config(), max_duration_s=18.0)
    open_loop = simulate(heavy, params, closed_loop=False, seed=0, config=cfg)
    assert open_loop.wb_min < -0.01  # without the gateway: unsafe
    closed = simulate(heavy, params, closed_loop=True, seed=0, config=short_config(give_up_s=2.0))
    assert closed.wb_min > 0.0 and closed.tipped_s is None
    first_stop = closed.stops[0][0] if closed.stops else math.inf
    first_limit = next((d.t_s for d in closed.decisions if d.mode is Mode.LIMITING), math.inf)
    assert min(first_stop, first_limit) < open_loop.t_s[np.argmax(open_loop.true_wb < 0)]
    assert closed.task.given_up_s is not None and 2 in closed.task.given_up_moves  # the slew


UNSAFE_START = """
payload_kg = 560.0
[initial]
slew = 45.0
inner = 112.0
outer = 147.0
telescope = 4.5
[[move]]
joint = "slew"
delta = -30.0
[truth]
payload_kg = 650.0
"""


def test_gateway_does_not_let_an_unsafe_start_get_worse(params):
    """Variant III's slew from 45 deg with 650 kg: beyond the limit before any lever moves,
    and the slew the operator asks for runs on toward the minimum (30 deg)."""
    heavy = parse_scenario(UNSAFE_START, "unsafe_start.toml")
    r = simulate(heavy, params, closed_loop=True, seed=0, config=short_config(give_up_s=2.0))
    assert r.true_wb[0] < 0  # unsafe from the start
    assert r.wb_min >= r.true_wb[0] - 0.002 and r.tipped_s is None
    # held where it stood: by a stop, or by limits at 0 before the valves moved at all
    assert np.ptp(r.true_joints[:, 0]) < math.radians(1.0) and r.task.completed_s is None


def test_gateway_limits_fault_trips_the_valve_watchdog_and_the_crane_stops(params):
    s = parse_scenario(
        scenario_text(
            SLEW_MOVE, '[[fault]]\nat_s = 1.5\nmessage = "GatewayLimits"\nkind = "bad_crc"\n'
        ),
        "wd.toml",
    )
    r = simulate(s, params, closed_loop=True, seed=0, config=short_config(start_s=1.0))
    trips = [t for t, change in r.valve_events if change == "ACTIVE->TRIPPED"]
    assert trips and 1.5 < trips[0] <= 1.5 + 0.05 + 0.011
    slew = r.true_joints[:, 0]
    after = r.t_s >= trips[0] + 0.15 + 0.2 + 0.005  # dead time + ramp (+ a control tick)
    assert np.ptp(slew[after]) < 1e-7  # the crane stands
    assert slew[r.t_s < 1.5][-1] < slew[0]  # it was slewing before


# --- determinism and logs -------------------------------------------------------------------


def test_same_scenario_and_seed_give_identical_log_bytes(tmp_path, params):
    s = load_scenario(variant_path("I"))
    cfg = SimConfig(max_duration_s=1.5)
    runs = [simulate(s, params, closed_loop=True, seed=7, config=cfg) for _ in range(2)]
    other = simulate(s, params, closed_loop=True, seed=8, config=cfg)
    for ext in ("log", "asc", "blf", "csv"):  # .trc: its header names the file
        paths = []
        for i, r in enumerate([*runs, other]):
            path = tmp_path / f"run{i}.{ext}"
            write_log(r.frames, path)
            paths.append(path.read_bytes())
        assert paths[0] == paths[1], ext
        assert paths[0] != paths[2], ext
