"""The crane network's messages by name: the contract (docs/contracts.md). The DBC holds
their IDs, layout and cycle times; this module, their names and the signals the gateway
relies on, which the codec checks the DBC for. One home: everything else imports them.
"""

from __future__ import annotations

from gateway.crane.joints import JOINTS

SLEW_ENCODER = "SlewEncoder"
INNER_ENCODER = "InnerBoomEncoder"
OUTER_ENCODER = "OuterBoomEncoder"
TELESCOPE_ENCODER = "TelescopeEncoder"
#: The joint encoders, in ``JOINTS`` order.
ENCODERS: tuple[str, ...] = (SLEW_ENCODER, INNER_ENCODER, OUTER_ENCODER, TELESCOPE_ENCODER)
ENCODER_OF_JOINT: dict[str, str] = dict(zip(JOINTS, ENCODERS, strict=True))
#: Each encoder's value signal (deg, or m for the telescope).
ENCODER_SIGNAL: dict[str, str] = {
    SLEW_ENCODER: "SlewAngle",
    INNER_ENCODER: "InnerBoomAngle",
    OUTER_ENCODER: "OuterBoomAngle",
    TELESCOPE_ENCODER: "TelescopeExtension",
}
#: The load cells of the supports S1..S4, in that order.
OUTRIGGERS: tuple[str, ...] = tuple(f"OutriggerLoad{i}" for i in range(1, 5))
#: What a decision needs fresh: every encoder and every load cell.
SENSORS: tuple[str, ...] = (*ENCODERS, *OUTRIGGERS)
OPERATOR = "OperatorRequest"
WIND = "WindSpeed"
VALVES = "ValveStatus"
LIMITS = "GatewayLimits"
STOP = "GatewayStop"
STATUS = "GatewayStatus"
#: What the gateway sends.
OUTPUTS: tuple[str, ...] = (LIMITS, STOP, STATUS)

COUNTER = "Counter"
CRC = "CRC"
STATUS_SIGNAL = "Status"

#: GatewayLimits' limit signals in LimitsCommand's field order (joint, then Pos before Neg).
LIMIT_SIGNALS: tuple[str, ...] = tuple(
    f"{prefix}{direction}Limit"
    for prefix in ("Slew", "InnerBoom", "OuterBoom", "Telescope")
    for direction in ("Pos", "Neg")
)

#: Message name -> signals the gateway relies on (the DBC may hold more).
CONTRACT: dict[str, tuple[str, ...]] = {
    **{name: (signal, STATUS_SIGNAL, COUNTER, CRC) for name, signal in ENCODER_SIGNAL.items()},
    **{name: ("Reaction", "Extension", STATUS_SIGNAL, COUNTER, CRC) for name in OUTRIGGERS},
    OPERATOR: (
        "SlewRequest",
        "InnerBoomRequest",
        "OuterBoomRequest",
        "TelescopeRequest",
        COUNTER,
        CRC,
    ),
    WIND: ("WindSpeed", COUNTER, CRC),
    LIMITS: (*LIMIT_SIGNALS, "Mode", COUNTER, CRC),
    STOP: ("StopReason", COUNTER, CRC),
    STATUS: (
        "WbModel",
        "WbMeasured",
        "WbFused",
        "MinReaction",
        "TipAxis",
        "CogX",
        "CogZ",
        "PayloadMass",
        "Faults",
        COUNTER,
        CRC,
    ),
    VALVES: (
        "SlewApplied",
        "InnerBoomApplied",
        "OuterBoomApplied",
        "TelescopeApplied",
        "Watchdog",
        COUNTER,
        CRC,
    ),
}
