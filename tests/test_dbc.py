"""dbc/crane.dbc: the contract (docs/contracts.md), a sane schedule, clean loads in two tools."""

from __future__ import annotations

import contextlib
import io
import logging
import math
import re
import warnings
from pathlib import Path

import canmatrix.formats
import cantools
import pytest

from gateway.network.codec import DEFAULT_DBC, load_database
from gateway.network.faults import FAULT_BITS, FaultKind
from gateway.network.values import Mode, SensorStatus, StopReason, WatchdogState

DBC = Path(__file__).resolve().parent.parent / "dbc" / "crane.dbc"

# docs/contracts.md's table, written out independently of the code (the codec has its own copy).
CONTRACT = {
    "SlewEncoder": {"SlewAngle", "Status"},
    "InnerBoomEncoder": {"InnerBoomAngle", "Status"},
    "OuterBoomEncoder": {"OuterBoomAngle", "Status"},
    "TelescopeEncoder": {"TelescopeExtension", "Status"},
    "OutriggerLoad1": {"Reaction", "Extension", "Status"},
    "OutriggerLoad2": {"Reaction", "Extension", "Status"},
    "OutriggerLoad3": {"Reaction", "Extension", "Status"},
    "OutriggerLoad4": {"Reaction", "Extension", "Status"},
    "OperatorRequest": {"SlewRequest", "InnerBoomRequest", "OuterBoomRequest", "TelescopeRequest"},
    "WindSpeed": {"WindSpeed"},
    "GatewayLimits": {
        "SlewPosLimit",
        "SlewNegLimit",
        "InnerBoomPosLimit",
        "InnerBoomNegLimit",
        "OuterBoomPosLimit",
        "OuterBoomNegLimit",
        "TelescopePosLimit",
        "TelescopeNegLimit",
        "Mode",
    },
    "GatewayStop": {"StopReason"},
    "GatewayStatus": {
        "WbModel",
        "WbMeasured",
        "WbFused",
        "MinReaction",
        "TipAxis",
        "CogX",
        "CogZ",
        "PayloadMass",
        "Faults",
    },
    "ValveStatus": {
        "SlewApplied",
        "InnerBoomApplied",
        "OuterBoomApplied",
        "TelescopeApplied",
        "Watchdog",
    },
}
UNITS = {
    "SlewAngle": "deg",
    "InnerBoomAngle": "deg",
    "OuterBoomAngle": "deg",
    "TelescopeExtension": "m",
    "Reaction": "kN",
    "Extension": "m",
    "WindSpeed": "m/s",
    "MinReaction": "kN",
    "CogX": "m",
    "CogZ": "m",
    "PayloadMass": "kg",
}
# Joint ranges from docs/contracts.md (deg, m).
JOINT_RANGES = {
    "SlewAngle": (0.0, 360.0),
    "InnerBoomAngle": (34.13, 185.16),
    "OuterBoomAngle": (9.9, 182.5),
    "TelescopeExtension": (0.0, 11.85),
}
CYCLE_MS = {
    "SlewEncoder": 10,
    "InnerBoomEncoder": 10,
    "OuterBoomEncoder": 10,
    "TelescopeEncoder": 10,
    "OutriggerLoad1": 10,
    "OutriggerLoad2": 10,
    "OutriggerLoad3": 10,
    "OutriggerLoad4": 10,
    "OperatorRequest": 20,
    "WindSpeed": 100,
    "GatewayLimits": 10,
    "GatewayStop": 10,
    "GatewayStatus": 50,
    "ValveStatus": 20,
}
SENDERS = {
    **{name: "EncoderNode" for name in CONTRACT if name.endswith("Encoder")},
    **{f"OutriggerLoad{i}": f"LoadCell{i}" for i in range(1, 5)},
    "OperatorRequest": "Remote",
    "WindSpeed": "Anemometer",
    "GatewayLimits": "Gateway",
    "GatewayStop": "Gateway",
    "GatewayStatus": "Gateway",
    "ValveStatus": "ValveController",
}


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    return cantools.database.load_file(str(DBC), strict=True)


def _raw_range(signal) -> tuple[float, float]:
    if signal.is_signed:
        low, high = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    else:
        low, high = 0, (1 << signal.length) - 1
    ends = (low * signal.scale + signal.offset, high * signal.scale + signal.offset)
    return min(ends), max(ends)


# --- loads cleanly ------------------------------------------------------------------------


def test_cantools_strict_load_has_no_warnings(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cantools.database.load_file(str(DBC), strict=True)
    assert [str(w.message) for w in caught] == []
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.INFO] == []


def test_canmatrix_load_has_no_warnings(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    out = io.StringIO()
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(out):
        warnings.simplefilter("always")
        matrices = canmatrix.formats.loadp(str(DBC))
    assert [str(w.message) for w in caught] == []
    noisy = [r.getMessage() for r in caplog.records if r.levelno >= logging.INFO]
    assert noisy == []
    assert out.getvalue() == ""  # canmatrix prints parse errors instead of logging them
    (matrix,) = matrices.values()
    assert {frame.name for frame in matrix.frames} == set(CONTRACT)
    for frame in matrix.frames:
        assert frame.cycle_time == CYCLE_MS[frame.name]
        assert not frame.arbitration_id.extended


def test_both_tools_agree(db) -> None:
    (matrix,) = canmatrix.formats.loadp(str(DBC)).values()
    for frame in matrix.frames:
        message = db.get_message_by_name(frame.name)
        assert frame.arbitration_id.id == message.frame_id
        assert frame.size == message.length
        assert int(frame.attributes["E2EDataID"]) == message.dbc.attributes["E2EDataID"].value
        assert {s.name for s in frame.signals} == {s.name for s in message.signals}


def test_packaged_dbc_is_the_source_dbc() -> None:
    assert DEFAULT_DBC.read_text(encoding="utf-8") == DBC.read_text(encoding="utf-8")
    assert {m.name for m in load_database().messages} == set(CONTRACT)


# --- the contract ---------------------------------------------------------------------------


def test_messages_and_signals_of_the_contract(db) -> None:
    assert {m.name for m in db.messages} == set(CONTRACT)
    for name, signals in CONTRACT.items():
        have = {s.name for s in db.get_message_by_name(name).signals}
        assert signals <= have, name
        # nothing but the contract, the E2E fields and GatewayStatus' page selector
        assert have - signals <= {"Counter", "CRC", "StatusPage"}, name


def test_units(db) -> None:
    for message in db.messages:
        for signal in message.signals:
            if signal.name in UNITS:
                assert signal.unit == UNITS[signal.name], (message.name, signal.name)
            elif signal.name.endswith(("Limit", "Request", "Applied")):
                assert signal.unit == "%", (message.name, signal.name)
            else:
                assert signal.unit in (None, ""), (message.name, signal.name)


def test_senders_receivers_and_cycle_times(db) -> None:
    nodes = {n.name for n in db.nodes}
    for message in db.messages:
        assert message.senders == [SENDERS[message.name]]
        assert message.receivers and message.receivers <= nodes
        assert message.cycle_time == CYCLE_MS[message.name]
        assert message.send_type == ("IfActive" if message.name == "GatewayStop" else "Cyclic")
    gateway_rx = {m.name for m in db.messages if "Gateway" in m.receivers}
    # the gateway receives everything it does not send itself
    assert gateway_rx == {name for name, sender in SENDERS.items() if sender != "Gateway"}
    assert "ValveController" in db.get_message_by_name("GatewayLimits").receivers
    assert "ValveController" in db.get_message_by_name("GatewayStop").receivers


# --- identifiers and priorities -------------------------------------------------------------


def test_identifiers_are_unique_11_bit(db) -> None:
    ids = [m.frame_id for m in db.messages]
    assert len(set(ids)) == len(ids)
    assert all(0 < m.frame_id <= 0x7FF and not m.is_extended_frame for m in db.messages)


def test_priorities_safety_outputs_then_sensors_then_diagnostics(db) -> None:
    fid = {m.name: m.frame_id for m in db.messages}
    sensors = [n for n in CONTRACT if n.endswith("Encoder") or n.startswith("OutriggerLoad")]
    assert fid["GatewayStop"] == min(fid.values())
    assert fid["GatewayLimits"] < min(fid[n] for n in sensors)
    assert max(fid[n] for n in sensors) < fid["OperatorRequest"]
    assert (
        max(fid[n] for n in ("OperatorRequest", "ValveStatus", "WindSpeed")) < fid["GatewayStatus"]
    )
    assert fid["GatewayStatus"] == max(fid.values())
    # rate monotonic among what the decision reads: shorter period, higher priority
    rx = [m for m in db.messages if "Gateway" in m.receivers]
    for a in rx:
        for b in rx:
            if a.cycle_time < b.cycle_time:
                assert a.frame_id < b.frame_id, (a.name, b.name)


def test_bus_load_at_500_kbit_s_is_below_half(db) -> None:
    bits_per_s = 0.0
    for message in db.messages:
        n = message.length
        worst_bits = 8 * n + 47 + (34 + 8 * n - 1) // 4  # classic frame, worst-case stuffing
        frames = 1000.0 / message.cycle_time * (3 if message.name == "GatewayStatus" else 1)
        bits_per_s += worst_bits * frames
    assert bits_per_s / 500_000 < 0.5


# --- E2E ------------------------------------------------------------------------------------


def test_every_message_is_e2e_protected(db) -> None:
    data_ids = []
    for message in db.messages:
        crc = message.get_signal_by_name("CRC")
        counter = message.get_signal_by_name("Counter")
        assert (crc.start, crc.length, crc.is_signed, crc.byte_order) == (
            0,
            8,
            False,
            "little_endian",
        )
        assert (counter.start, counter.length, counter.is_signed) == (8, 4, False)
        data_id = message.dbc.attributes["E2EDataID"].value
        assert 0 < data_id <= 0xFFFF and data_id != message.frame_id
        data_ids.append(data_id)
    assert len(set(data_ids)) == len(data_ids)


# --- ranges, resolution, value tables --------------------------------------------------------


def test_joint_encodings_are_wider_than_the_joint_ranges(db) -> None:
    for message in db.messages:
        for signal in message.signals:
            if signal.name not in JOINT_RANGES:
                continue
            low, high = JOINT_RANGES[signal.name]
            assert signal.minimum <= low and signal.maximum >= high
            assert signal.maximum - high <= 1.0 and low - signal.minimum <= 1.0
            raw_low, raw_high = _raw_range(signal)
            # one LSB beyond the DBC range on both sides is representable, hence detectable
            assert raw_low < signal.minimum - signal.scale
            assert raw_high > signal.maximum + signal.scale


def test_every_dbc_range_is_representable(db) -> None:
    for message in db.messages:
        for signal in message.signals:
            raw_low, raw_high = _raw_range(signal)
            assert raw_low <= signal.minimum <= signal.maximum <= raw_high, signal.name


def test_resolutions(db) -> None:
    def scale(message: str, signal: str) -> float:
        return db.get_message_by_name(message).get_signal_by_name(signal).scale

    assert scale("OutriggerLoad1", "Reaction") <= 0.01
    assert scale("GatewayStatus", "MinReaction") <= 0.01
    for wb in ("WbModel", "WbMeasured", "WbFused"):
        signal = db.get_message_by_name("GatewayStatus").get_signal_by_name(wb)
        assert signal.scale <= 0.001 and signal.is_signed
        assert signal.minimum <= -1.0 and signal.maximum >= 1.5
    for name in ("SlewAngle", "InnerBoomAngle", "OuterBoomAngle"):
        message = next(m for m in db.messages if name in {s.name for s in m.signals})
        assert message.get_signal_by_name(name).scale <= 0.01
    limits = db.get_message_by_name("GatewayLimits")
    for signal in limits.signals:
        if signal.name.endswith("Limit"):
            assert (signal.minimum, signal.maximum) == (0, 100)
            assert 100 % signal.scale == 0  # 0 and 100 % exactly representable


def _choices(db, message: str, signal: str) -> dict[int, str]:
    sig = db.get_message_by_name(message).get_signal_by_name(signal)
    return {int(k): str(v) for k, v in sig.choices.items()}


@pytest.mark.parametrize(
    ("message", "signal", "enum"),
    [
        ("GatewayLimits", "Mode", Mode),
        ("GatewayStop", "StopReason", StopReason),
        ("ValveStatus", "Watchdog", WatchdogState),
        *[(f"OutriggerLoad{i}", "Status", SensorStatus) for i in range(1, 5)],
        *[(n, "Status", SensorStatus) for n in CONTRACT if n.endswith("Encoder")],
    ],
)
def test_value_tables_match_the_enums(db, message: str, signal: str, enum) -> None:
    assert _choices(db, message, signal) == {int(m): m.name for m in enum}
    sig = db.get_message_by_name(message).get_signal_by_name(signal)
    assert (sig.minimum, sig.maximum) == (min(enum), max(enum))


def test_tip_axis_table(db) -> None:
    assert _choices(db, "GatewayStatus", "TipAxis") == {
        0: "NONE",
        1: "K1",
        2: "K2",
        3: "K3",
        4: "K4",
    }


def test_faults_bit_field_is_documented_in_the_dbc(db) -> None:
    signal = db.get_message_by_name("GatewayStatus").get_signal_by_name("Faults")
    assert signal.length == FAULT_BITS
    assert max(FaultKind) < FAULT_BITS
    documented = dict(re.findall(r"bit(\d+) ([A-Z_]+)", signal.comment))
    assert {int(k): v for k, v in documented.items()} == {int(k): k.name for k in FaultKind}


def test_gateway_status_pages_fit(db) -> None:
    message = db.get_message_by_name("GatewayStatus")
    assert message.is_multiplexed()
    pages = _choices(db, "GatewayStatus", "StatusPage")
    assert set(pages) == {0, 1, 2}
    for page in pages:
        data = message.encode(
            {
                "CRC": 0,
                "Counter": 0,
                "StatusPage": page,
                **{
                    s.name: 0
                    for s in message.signals
                    if s.multiplexer_ids is not None and page in s.multiplexer_ids
                },
            }
        )
        assert len(data) == 8


def test_no_nan_or_inf_in_any_range(db) -> None:
    for message in db.messages:
        for signal in message.signals:
            assert math.isfinite(signal.minimum) and math.isfinite(signal.maximum)
