"""gateway.network.e2e and .codec: CRC, counter, typed readings, tables, never-raising decode."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.errors import DbcError
from gateway.network import e2e
from gateway.network.codec import DEFAULT_DBC, OPTIONAL_MESSAGES, Codec, build_tables, load_database
from gateway.network.faults import FaultKind, kinds_from_bits
from gateway.network.values import (
    JointReading,
    LimitsCommand,
    MessageReading,
    Mode,
    OperatorCommand,
    OutriggerReading,
    SensorStatus,
    StatusReport,
    StopCommand,
    StopReason,
    ValveReading,
    WatchdogState,
    WindReading,
)

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def codec() -> Codec:
    return Codec()


def _crc8_bitwise(data: bytes, register: int = 0xFF) -> int:
    """Reference CRC-8 SAE J1850, one bit at a time."""
    for byte in data:
        register ^= byte
        for _ in range(8):
            register = ((register << 1) ^ 0x1D) & 0xFF if register & 0x80 else register << 1
    return register ^ 0xFF


# --- e2e ----------------------------------------------------------------------------------


def test_crc8_check_value() -> None:
    assert e2e.crc8_j1850(b"123456789") == 0x4B


@pytest.mark.parametrize(
    ("data", "crc"),
    [  # the test vectors of AUTOSAR's CRC library specification for Crc_CalculateCRC8
        ("00000000", 0x59),
        ("F20183", 0x37),
        ("0FAA0055", 0x79),
        ("00FF5511", 0xB8),
        ("332255AABBCCDDEEFF", 0xCB),
        ("926B55", 0x8C),
        ("FFFFFFFF", 0x74),
    ],
)
def test_crc8_autosar_vectors(data: str, crc: int) -> None:
    assert e2e.crc8_j1850(bytes.fromhex(data)) == crc


@given(st.binary(max_size=16))
def test_crc8_table_equals_bitwise(data: bytes) -> None:
    assert e2e.crc8_j1850(data) == _crc8_bitwise(data)


@given(st.integers(0, 0xFFFF), st.binary(min_size=1, max_size=8), st.integers(0, 7))
def test_e2e_crc_covers_data_id_low_high_then_payload_without_crc_byte(
    data_id: int, data: bytes, crc_byte: int
) -> None:
    crc_byte %= len(data)
    rest = data[:crc_byte] + data[crc_byte + 1 :]
    expected = _crc8_bitwise(bytes([data_id & 0xFF, data_id >> 8]) + rest)
    assert e2e.compute_crc(data_id, data, crc_byte) == expected
    protected = e2e.protect(data_id, data, crc_byte)
    assert protected[crc_byte] == expected and e2e.check_crc(data_id, protected, crc_byte)
    assert not e2e.check_crc(data_id ^ 1, protected, crc_byte)


def test_e2e_check_of_empty_or_short_data_is_false() -> None:
    assert not e2e.check_crc(1, b"", 0)
    assert not e2e.check_crc(1, b"\x00", 3)
    with pytest.raises(ValueError):
        e2e.data_id_register(0x10000)


def test_counter_arithmetic() -> None:
    assert [e2e.next_counter(c) for c in (0, 1, 14, 15)] == [1, 2, 15, 0]
    assert e2e.counter_delta(0, 15) == 1
    assert e2e.counter_delta(5, 5) == 0
    assert e2e.counter_delta(4, 5) == 15


# --- loading ------------------------------------------------------------------------------


def test_default_dbc_is_the_packaged_file() -> None:
    assert DEFAULT_DBC.name == "crane.dbc"
    assert load_database().get_message_by_name("GatewayStop") is not None


def test_missing_file_is_a_dbc_error(tmp_path: Path) -> None:
    with pytest.raises(DbcError, match="cannot read"):
        load_database(tmp_path / "absent.dbc")


def test_garbage_file_is_a_dbc_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a dbc\n", encoding="utf-8")
    with pytest.raises(DbcError, match=r"bad\.dbc"):
        load_database(bad)


def _dbc_text() -> str:
    return DEFAULT_DBC.read_text(encoding="utf-8")


def test_a_dbc_without_a_contract_message_is_refused(tmp_path: Path) -> None:
    text = _dbc_text().replace("BO_ 304 WindSpeed: 4 Anemometer", "BO_ 304 Wind: 4 Anemometer")
    text = text.replace("SG_ WindSpeed : 16", "SG_ Speed : 16")
    path = tmp_path / "renamed.dbc"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(DbcError, match="WindSpeed"):
        Codec.from_file(path)


def test_a_protected_message_without_data_id_is_refused(tmp_path: Path) -> None:
    text = _dbc_text().replace('BA_ "E2EDataID" BO_ 304 49456;\n', "")
    path = tmp_path / "no_id.dbc"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(DbcError, match=r"WindSpeed: E2EDataID"):
        Codec.from_file(path)


def test_unknown_node_is_refused() -> None:
    with pytest.raises(DbcError, match="Crane"):
        build_tables(load_database(), "Crane")


# --- tables -------------------------------------------------------------------------------


def test_gateway_tables(codec: Codec) -> None:
    tables = codec.tables
    assert tables.node == "Gateway"
    assert {t.message for t in tables.tx} == {"GatewayLimits", "GatewayStop", "GatewayStatus"}
    assert {c.message for c in tables.rx} == {
        "SlewEncoder",
        "InnerBoomEncoder",
        "OuterBoomEncoder",
        "TelescopeEncoder",
        "OutriggerLoad1",
        "OutriggerLoad2",
        "OutriggerLoad3",
        "OutriggerLoad4",
        "OperatorRequest",
        "WindSpeed",
        "ValveStatus",
    }
    for check in tables.rx:
        message = codec.database.get_message_by_name(check.message)
        assert check.frame_id == message.frame_id and check.length == message.length
        assert check.period_s == message.cycle_time / 1000
        assert check.timeout_s == pytest.approx(5 * check.period_s, abs=1e-12)
        assert check.counter and check.crc_byte == 0
        assert check.data_id == message.dbc.attributes["E2EDataID"].value
        assert check.cyclic and check.required == (check.message not in OPTIONAL_MESSAGES)
        assert check.sender == message.senders[0]
        assert check.has_status == (check.message.endswith("Encoder") or "Load" in check.message)
    assert tables.bus_timeout_s == pytest.approx(0.05, abs=1e-12)
    stop = tables.tx_check("GatewayStop")
    assert not stop.cyclic and stop.period_s == 0.01 and stop.length == 3


def test_ranges_are_si_and_half_an_lsb_wide(codec: Codec) -> None:
    inner = codec.tables.rx_check("InnerBoomEncoder").ranges
    assert [(r.signal, r.unit) for r in inner] == [("InnerBoomAngle", "rad")]
    assert inner[0].minimum == pytest.approx((33.13 - 0.005) * DEG)
    assert inner[0].maximum == pytest.approx((186.16 + 0.005) * DEG)
    load = {r.signal: r for r in codec.tables.rx_check("OutriggerLoad3").ranges}
    assert load["Reaction"].unit == "N"
    assert load["Reaction"].minimum == pytest.approx(-2005.0)
    assert load["Reaction"].maximum == pytest.approx(160_005.0)
    assert load["Extension"].unit == "m"


def test_valve_controller_tables() -> None:
    tables = build_tables(load_database(), "ValveController")
    assert {c.message for c in tables.rx} == {"GatewayLimits", "GatewayStop", "OperatorRequest"}
    assert {t.message for t in tables.tx} == {"ValveStatus"}
    stop = tables.rx_check("GatewayStop")
    assert not stop.cyclic and not stop.required
    assert tables.bus_timeout_s == pytest.approx(0.05, abs=1e-12)


def test_timeout_periods_is_a_parameter() -> None:
    tables = build_tables(load_database(), timeout_periods=3, optional=())
    assert tables.rx_check("WindSpeed").timeout_s == pytest.approx(0.3, abs=1e-12)
    assert tables.rx_check("WindSpeed").required


# --- decode: typed readings in SI ----------------------------------------------------------


def _roundtrip(codec: Codec, name: str, signals: dict):
    frame = codec.encode_frame(name, signals)
    decoded = codec.decode(frame.arbitration_id, frame.data)
    assert decoded.message == name
    assert codec.check_e2e(name, frame.data)
    return decoded


@pytest.mark.parametrize(
    ("name", "signal", "joint", "value", "si"),
    [
        ("SlewEncoder", "SlewAngle", "slew", 135.0, 135.0 * DEG),
        ("SlewEncoder", "SlewAngle", "slew", 0.0, 0.0),
        ("InnerBoomEncoder", "InnerBoomAngle", "inner", 112.0, 112.0 * DEG),
        ("OuterBoomEncoder", "OuterBoomAngle", "outer", 139.8, 139.8 * DEG),
        ("TelescopeEncoder", "TelescopeExtension", "telescope", 2.4, 2.4),
        ("TelescopeEncoder", "TelescopeExtension", "telescope", 0.0, 0.0),
    ],
)
def test_joint_readings(codec: Codec, name, signal, joint, value, si) -> None:
    decoded = _roundtrip(codec, name, {signal: value, "Status": 1})
    assert decoded.reading == JointReading(joint, pytest.approx(si, abs=1e-9), SensorStatus.OK)
    assert decoded.status == 1 and decoded.values == (pytest.approx(si, abs=1e-9),)


def test_outrigger_reading_in_newton(codec: Codec) -> None:
    decoded = _roundtrip(
        codec, "OutriggerLoad4", {"Reaction": 41.23, "Extension": 2.5, "Status": 2}
    )
    assert decoded.reading == OutriggerReading(
        3, pytest.approx(41230.0), pytest.approx(2.5), SensorStatus.DEGRADED
    )


def test_operator_wind_valve_readings(codec: Codec) -> None:
    request = {"SlewRequest": -100, "InnerBoomRequest": 0, "OuterBoomRequest": 55}
    decoded = _roundtrip(codec, "OperatorRequest", {**request, "TelescopeRequest": 100})
    assert decoded.reading == OperatorCommand(-100.0, 0.0, 55.0, 100.0)
    assert _roundtrip(codec, "WindSpeed", {"WindSpeed": 12.5}).reading == WindReading(12.5)
    valve = {
        "SlewApplied": 10,
        "InnerBoomApplied": -20,
        "OuterBoomApplied": 0,
        "TelescopeApplied": 1,
        "Watchdog": 1,
    }
    assert _roundtrip(codec, "ValveStatus", valve).reading == ValveReading(
        10.0, -20.0, 0.0, 1.0, WatchdogState.ACTIVE
    )


def test_undefined_status_reads_as_fault(codec: Codec) -> None:
    data = codec.encode("SlewEncoder", {"SlewAngle": 1.0, "Status": 9}, strict=False)
    decoded = codec.decode(codec.frame_id("SlewEncoder"), data)
    assert decoded.reading.status is SensorStatus.FAULT and decoded.status == 9


def test_counter_advances_per_message_and_wraps(codec: Codec) -> None:
    fresh = Codec(codec.database)
    counters = [
        fresh.decode(0x110, fresh.encode("SlewEncoder", {"SlewAngle": 1, "Status": 1})).counter
        for _ in range(18)
    ]
    assert counters == [*range(16), 0, 1]
    other = fresh.encode("InnerBoomEncoder", {"InnerBoomAngle": 100, "Status": 1})
    assert fresh.decode(0x111, other).counter == 0
    explicit = fresh.encode("SlewEncoder", {"SlewAngle": 1, "Status": 1}, counter=9)
    assert fresh.decode(0x110, explicit).counter == 9


def test_encode_rejects_out_of_range_unless_told(codec: Codec) -> None:
    with pytest.raises(ValueError, match="InnerBoomEncoder"):
        codec.encode("InnerBoomEncoder", {"InnerBoomAngle": 200.0, "Status": 1})
    data = codec.encode("InnerBoomEncoder", {"InnerBoomAngle": 200.0, "Status": 1}, strict=False)
    assert codec.decode_signals("InnerBoomEncoder", data)["InnerBoomAngle"] == pytest.approx(200)
    with pytest.raises(DbcError):
        codec.encode("NoSuchMessage", {})


# --- encode: the core's outputs ------------------------------------------------------------


def test_limits_are_rounded_down_and_saturated(codec: Codec) -> None:
    command = LimitsCommand(33.3, 100.0, 0.0, 1.99, 2.0, 150.0, math.nan, -5.0, Mode.LIMITING)
    (frame,) = codec.encode_output(command)
    assert frame.arbitration_id == codec.frame_id("GatewayLimits")
    reading = codec.decode(frame.arbitration_id, frame.data).reading
    assert reading == LimitsCommand(32.0, 100.0, 0.0, 0.0, 2.0, 100.0, 0.0, 0.0, Mode.LIMITING)


@pytest.mark.parametrize("value", [0.0, 2.0, 50.0, 98.0, 100.0])
def test_limits_on_the_step_are_exact(codec: Codec, value: float) -> None:
    command = LimitsCommand(*([value] * 8), mode=Mode.NORMAL)
    (frame,) = codec.encode_output(command)
    assert codec.decode(frame.arbitration_id, frame.data).reading == command


def test_stop_frame(codec: Codec) -> None:
    (frame,) = codec.encode_output(StopCommand(StopReason.LOOKAHEAD))
    assert frame.arbitration_id == codec.frame_id("GatewayStop") and len(frame.data) == 3
    assert codec.decode(frame.arbitration_id, frame.data).reading == StopCommand(
        StopReason.LOOKAHEAD
    )


def test_status_report_is_three_pages(codec: Codec) -> None:
    report = StatusReport(
        wb_model=0.41,
        wb_measured=0.402,
        wb_fused=0.402,
        min_reaction_n=12_340.0,
        tip_axis=4,
        cog_x_m=0.34,
        cog_z_m=-1.2,
        payload_kg=560.0,
        faults=frozenset({FaultKind.MODEL_MISMATCH, FaultKind.TIMEOUT}),
    )
    frames = codec.encode_output(report)
    assert len(frames) == 3
    merged: dict = {}
    counters = []
    for frame in frames:
        assert codec.check_e2e("GatewayStatus", frame.data)
        decoded = codec.decode(frame.arbitration_id, frame.data)
        assert isinstance(decoded.reading, MessageReading)
        merged.update(dict(decoded.reading.signals))
        counters.append(decoded.counter)
    assert counters[1] == (counters[0] + 1) % 16 and counters[2] == (counters[1] + 1) % 16
    assert merged["StatusPage"] == 2  # the last page decoded
    assert merged["WbFused"] == pytest.approx(0.402)
    assert merged["WbModel"] == pytest.approx(0.41)
    assert merged["MinReaction"] == pytest.approx(12.34)
    assert merged["TipAxis"] == 4
    assert merged["CogX"] == pytest.approx(0.34) and merged["CogZ"] == pytest.approx(-1.2)
    assert merged["PayloadMass"] == 560
    assert kinds_from_bits(merged["Faults"]) == report.faults


def test_status_report_saturates_and_sends_nan_as_minimum(codec: Codec) -> None:
    report = StatusReport(
        math.nan, 7.0, -3.0, -1e9, 9, math.inf, -math.inf, 1e9, frozenset(FaultKind)
    )
    merged: dict = {}
    for frame in codec.encode_output(report):
        merged.update(codec.decode_signals("GatewayStatus", frame.data))
    assert merged["WbModel"] == pytest.approx(-1.0) and merged["WbMeasured"] == pytest.approx(1.5)
    assert merged["WbFused"] == pytest.approx(-1.0)
    assert merged["MinReaction"] == pytest.approx(-20.0)
    assert merged["TipAxis"] == 4
    assert merged["CogX"] == pytest.approx(30.0) and merged["CogZ"] == pytest.approx(-30.0)
    assert merged["PayloadMass"] == 10_000
    assert kinds_from_bits(merged["Faults"]) == frozenset(FaultKind)


def test_encode_output_refuses_other_types(codec: Codec) -> None:
    with pytest.raises(TypeError):
        codec.encode_output(WindReading(3.0))  # type: ignore[arg-type]


# --- decode never raises -------------------------------------------------------------------


def test_sweep_every_id_and_length(codec: Codec) -> None:
    listed = {m.frame_id: m for m in codec.database.messages}
    for frame_id in range(0x800):
        for length in range(9):
            for fill in (0x00, 0xFF):
                decoded = codec.decode(frame_id, bytes([fill]) * length)
                if frame_id not in listed:
                    assert decoded.message is None and decoded.reading is None
                elif length != listed[frame_id].length:
                    assert decoded.message == listed[frame_id].name
                    assert decoded.reading is None and decoded.values == ()
    extended = codec.decode(0x110, bytes(4), is_extended_id=True)
    assert extended.message is None and extended.is_extended_id


def test_undecodable_multiplexer_page_gives_no_reading(codec: Codec) -> None:
    data = e2e.protect(0xC300, bytes([0, 0xF0, 0, 0, 0, 0, 0, 0]))
    decoded = codec.decode(codec.frame_id("GatewayStatus"), data)
    assert decoded.message == "GatewayStatus" and decoded.reading is None


def test_undefined_enum_value_gives_no_reading(codec: Codec) -> None:
    data = codec.encode("GatewayStop", {"StopReason": 200}, strict=False)
    assert codec.decode(codec.frame_id("GatewayStop"), data).reading is None


@settings(max_examples=300, deadline=None)
@given(
    st.integers(0, 0x1FFF_FFFF),
    st.binary(max_size=8),
    st.booleans(),
)
def test_decode_never_raises(codec: Codec, frame_id: int, data: bytes, extended: bool) -> None:
    decoded = codec.decode(frame_id % 0x800 if not extended else frame_id, data, extended)
    assert decoded.data == data


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([0x50, 0x51, 0x100, 0x110, 0x111, 0x120, 0x121, 0x130, 0x300]), st.data())
def test_decode_of_listed_ids_never_raises(codec: Codec, frame_id: int, data) -> None:
    length = codec.database.get_message_by_frame_id(frame_id).length
    payload = data.draw(st.binary(min_size=length, max_size=length))
    decoded = codec.decode(frame_id, bytearray(payload))
    assert decoded.message is not None
    if decoded.reading is None:
        assert decoded.values == ()
