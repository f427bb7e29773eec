"""The VM's bus profile (tools/vcanvm/profile.py): the crane's DBC with every cycle time N
times longer, which the socketcan suite runs the product on. Host only, no CAN needed."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest
from vcanvm import profile

from firmware_model.valves import ValveController
from gateway.network.codec import TIMEOUT_PERIODS, Codec, load_database
from gateway.network.messages import LIMITS

SESSION = str(Path(__file__).resolve().parents[1] / "sessions" / "slew_overload_open_loop.log")


@pytest.mark.parametrize("n", [1, 8])
def test_profile_loads_strictly_with_every_period_n_times_longer(tmp_path, n):
    path = profile.write_profile(tmp_path / "p.dbc", n)
    codec = profile.load_codec(path)  # strict, as --dbc loads it
    assert Codec.from_file(path).database.messages  # and through the product's own loader
    base = {m.name: m for m in load_database().messages}
    got = {m.name: m for m in codec.database.messages}
    assert got.keys() == base.keys()
    for name, message in got.items():
        old = base[name]
        assert message.cycle_time == n * old.cycle_time, name
        assert message.frame_id == old.frame_id
        assert message.length == old.length
        assert sorted((s.name, s.start, s.length) for s in message.signals) == sorted(
            (s.name, s.start, s.length) for s in old.signals
        )
    # the E2E data IDs kept, every period and receive timeout (5 cycles) x n
    shipped = Codec()
    for new, old in ((codec.tables, shipped.tables),):
        assert [c.data_id for c in new.tx] == [c.data_id for c in old.tx]
        assert [c.data_id for c in new.rx] == [c.data_id for c in old.rx]
        assert all(c.data_id is not None for c in new.rx if c.crc_byte is not None)
        for a, b in zip(new.tx, old.tx, strict=True):
            assert a.period_s == pytest.approx(n * b.period_s), a.message
        for a, b in zip(new.rx, old.rx, strict=True):
            assert a.period_s == pytest.approx(n * b.period_s), a.message
            assert a.timeout_s == pytest.approx(n * b.timeout_s), a.message
            assert a.timeout_s == pytest.approx(TIMEOUT_PERIODS * a.period_s), a.message
        assert new.bus_timeout_s == pytest.approx(n * old.bus_timeout_s)
    assert codec.tables.tx_check(LIMITS).period_s == pytest.approx(n * 0.010)


def test_frames_encoded_on_the_profile_are_the_shipped_dbcs(tmp_path):
    """Same E2E data IDs and layout: a frame of one codec checks and decodes in the other."""
    codec = profile.load_codec(profile.write_profile(tmp_path / "p.dbc", 8))
    shipped = Codec()
    for name in ("GatewayLimits", "InnerBoomEncoder", "ValveStatus"):
        message = codec.database.get_message_by_name(name)
        signals = {
            s.name: s.minimum or 0 for s in message.signals if s.name not in ("Counter", "CRC")
        }
        frame = codec.encode_frame(name, signals)
        assert shipped.check_e2e(name, frame.data), name
        assert shipped.encode_frame(name, signals).data == frame.data, name


@pytest.mark.parametrize("n", [1, 8])
def test_valve_watchdog_on_the_profile_is_n_times_50_ms(tmp_path, n):
    codec = profile.load_codec(profile.write_profile(tmp_path / "p.dbc", n))
    valve = ValveController(codec)
    assert valve.watchdog_timeout_s == pytest.approx(n * 0.050)
    assert valve.watchdog_timeout_s == pytest.approx(TIMEOUT_PERIODS * n * 0.010)
    assert valve.stop_timeout_s == pytest.approx(n * 0.050)
    assert valve.request_timeout_s == pytest.approx(n * 0.100)


def test_stretched_log_keeps_every_frame_in_order_n_times_slower(tmp_path):
    import can

    out = profile.stretch_log(SESSION, tmp_path / "x8.log", 8)
    with can.LogReader(SESSION) as a, can.LogReader(str(out)) as b:
        old, new = list(a), list(b)
    assert len(new) == len(old)
    assert [(m.arbitration_id, bytes(m.data)) for m in new] == [
        (m.arbitration_id, bytes(m.data)) for m in old
    ]
    t0 = old[0].timestamp
    assert new[0].timestamp == old[0].timestamp
    for m_old, m_new in zip(old, new, strict=True):
        assert m_new.timestamp - t0 == pytest.approx(8 * (m_old.timestamp - t0), abs=1e-5)
    assert all(b.timestamp >= a.timestamp for a, b in itertools.pairwise(new))


def test_n_from_the_measured_load():
    assert profile.choose_n(0.0) == 1
    assert profile.choose_n(0.04) == 1  # a busy 2-core host
    assert profile.choose_n(profile.LOAD_BUDGET) == 1
    assert profile.choose_n(0.3) == 8
    assert profile.choose_n(0.5) == profile.MAX_N  # tools/vcan-vm under TCG: 13, capped
    assert profile.choose_n(50.0) == profile.MAX_N
    share, taken, traffic = profile.measure_load(SESSION, span_s=0.5)
    assert share == pytest.approx(taken / traffic)
    assert 0.4 < traffic <= 0.5
    assert 1 <= profile.choose_n(share) <= profile.MAX_N


def test_profile_rejects_a_bad_n(tmp_path):
    with pytest.raises(ValueError):
        profile.scaled_dbc_text(0)
    with pytest.raises(ValueError):
        profile.scaled_dbc_text(2.5)


def test_max_n_is_the_most_the_shipped_parameters_allow(tmp_path):
    """At MAX_N the gateway's core accepts the profile; one more and check_cadence refuses
    it (the plausibility window must span 10 decision periods)."""
    from gateway.core.decide import GatewayCore
    from gateway.crane.params import load_params
    from gateway.crane.stability import CraneModel
    from gateway.errors import ConfigError

    model = CraneModel(load_params(None))
    for n in (profile.MAX_N, profile.MAX_N + 1):
        codec = profile.load_codec(profile.write_profile(tmp_path / f"x{n}.dbc", n))
        if n == profile.MAX_N:
            GatewayCore(model, codec.tables)
        else:
            with pytest.raises(ConfigError, match="plausibility_window_s"):
                GatewayCore(model, codec.tables)
