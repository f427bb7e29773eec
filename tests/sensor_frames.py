"""Frames of the crane's sensor nodes for a given pose, built through the real DBC."""

from __future__ import annotations

import math

from gateway.crane.joints import Joints
from gateway.crane.stability import CraneModel
from gateway.network.codec import Codec
from gateway.network.values import RawFrame

ENCODER_SIGNALS = (
    ("SlewEncoder", "SlewAngle"),
    ("InnerBoomEncoder", "InnerBoomAngle"),
    ("OuterBoomEncoder", "OuterBoomAngle"),
    ("TelescopeEncoder", "TelescopeExtension"),
)


class Sensors:
    """The encoder, load-cell and remote nodes; each message keeps its own alive counter."""

    def __init__(self, model: CraneModel, payload_kg: float = 560.0) -> None:
        self.model = model
        self.payload_kg = payload_kg
        self.tx = Codec()
        self.request = (0.0, 0.0, 0.0, 0.0)
        self.extension_m = 1.1

    def frames(self, q: Joints, skip: frozenset[str] = frozenset()) -> list[RawFrame]:
        st = self.model.evaluate(q, self.payload_kg)
        values = (
            math.degrees(q.slew) % 360,
            math.degrees(q.inner),
            math.degrees(q.outer),
            q.telescope,
        )
        out = [
            self.tx.encode_frame(name, {signal: v, "Status": 1})
            for (name, signal), v in zip(ENCODER_SIGNALS, values, strict=True)
            if name not in skip
        ]
        for i, r in enumerate(st.reactions_n):
            name = f"OutriggerLoad{i + 1}"
            if name not in skip:
                out.append(
                    self.tx.encode_frame(
                        name, {"Reaction": r / 1e3, "Extension": self.extension_m, "Status": 1}
                    )
                )
        if "OperatorRequest" not in skip:
            s, i, o, t = self.request
            out.append(
                self.tx.encode_frame(
                    "OperatorRequest",
                    {
                        "SlewRequest": s,
                        "InnerBoomRequest": i,
                        "OuterBoomRequest": o,
                        "TelescopeRequest": t,
                    },
                )
            )
        return out
