"""The crane's sensor nodes: joint encoders, outrigger load cells, the anemometer.

Each message goes out at its DBC cycle (``GenMsgCycleTime``; a node's messages share
one: the encoder node sends its four together), through a ``Sender``
(counter, CRC and the scenario's faults by the codec), with Status OK. A value is what
the real sensor would read: the true value from ``CraneMotion``, through the sensor's lag,
plus seeded Gaussian noise, saturated at the DBC range (the sensor's measuring range) and
quantised by the DBC scaling when it is encoded.

Defaults (``SensorConfig``): encoders 0.02 deg (telescope 0.5 mm) noise and no lag; load
cells a 20 ms first-order lag and 0.2 % of the reading + 0.1 kN noise (1 sigma),
extension 1 mm; wind 0.3 m/s gusts on the ``[truth]`` mean.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from firmware_model.crane import CraneMotion
from firmware_model.injection import Sender
from firmware_model.node import Cycle
from gateway.network.codec import Codec
from gateway.network.messages import ENCODER_SIGNAL, ENCODERS, OUTRIGGERS, WIND
from gateway.network.values import RawFrame
from gateway.study.scenario import FaultInjection

#: encoder message -> (joint index, signal)
ENCODER_MESSAGES: dict[str, tuple[int, str]] = {
    name: (k, ENCODER_SIGNAL[name]) for k, name in enumerate(ENCODERS)
}
STATUS_OK = 1


@dataclass(frozen=True)
class SensorConfig:
    encoder_noise_deg: float = 0.02
    telescope_noise_m: float = 0.0005
    load_lag_s: float = 0.02
    load_noise_rel: float = 0.002  # of the reading
    load_noise_kn: float = 0.1
    extension_noise_m: float = 0.001
    wind_gust_m_s: float = 0.3


def rng_for(seed: int, name: str) -> random.Random:
    """A node's own random stream: the same for the same seed, whatever the other nodes do."""
    return random.Random(f"crane-gateway/{seed}/{name}")


def _senders(
    codec: Codec, names: Sequence[str], faults: Mapping[str, Sequence[FaultInjection]]
) -> dict[str, Sender]:
    return {name: Sender(codec, name, faults.get(name, ())) for name in names}


def _limits(codec: Codec, message: str, signal: str) -> tuple[float, float]:
    sig = codec.database.get_message_by_name(message).get_signal_by_name(signal)
    return float(sig.minimum), float(sig.maximum)


class _Periodic:
    """Messages sent together every cycle (the messages' common DBC cycle time)."""

    name = "node"
    rx_ids: frozenset[int] = frozenset()

    def __init__(self, senders: dict[str, Sender], phase_s: float) -> None:
        self.senders = senders
        cycles = {s.cycle_s for s in senders.values()}
        if len(cycles) != 1:
            raise ValueError(f"{self.name}: messages with different cycle times {cycles}")
        self.cycle = Cycle(cycles.pop(), phase_s)
        self._order = list(senders.items())

    def next_due_s(self) -> float:
        return self.cycle.next_s

    def step(self, t_s: float) -> list[RawFrame]:
        self.cycle.advance(t_s)
        frames = []
        for name, sender in self._order:
            frame = sender.emit(t_s, self.signals(name, t_s))
            if frame is not None:
                frames.append(frame)
        return frames

    def on_frame(self, frame: RawFrame, t_s: float) -> tuple:
        return ()

    def signals(self, message: str, t_s: float) -> dict[str, float]:
        raise NotImplementedError


class EncoderNode(_Periodic):
    """The joint encoder node (DBC node EncoderNode): the four joint messages."""

    name = "EncoderNode"

    def __init__(
        self,
        codec: Codec,
        crane: CraneMotion,
        *,
        seed: int = 0,
        faults: Mapping[str, Sequence[FaultInjection]] | None = None,
        config: SensorConfig | None = None,
        phase_s: float = 0.0,
    ) -> None:
        super().__init__(_senders(codec, list(ENCODER_MESSAGES), faults or {}), phase_s)
        self.crane = crane
        self.config = config or SensorConfig()
        self.rng = rng_for(seed, self.name)
        self.ranges = {m: _limits(codec, m, sig) for m, (_, sig) in ENCODER_MESSAGES.items()}

    def signals(self, message: str, t_s: float) -> dict[str, float]:
        index, signal = ENCODER_MESSAGES[message]
        true = self.crane.position[index]
        if index == 3:
            value = true + self.rng.gauss(0.0, self.config.telescope_noise_m)
        else:
            value = math.degrees(true) + self.rng.gauss(0.0, self.config.encoder_noise_deg)
            if index == 0:
                value %= 360.0
        low, high = self.ranges[message]
        return {signal: min(max(value, low), high), "Status": STATUS_OK}


class LoadCellNode(_Periodic):
    """One support's load cell and extension sensor (DBC node LoadCell1..4): a stabiliser's,
    or the axle load sensor of the tyres on one side, whose Extension is 0 (no beam)."""

    def __init__(
        self,
        codec: Codec,
        crane: CraneMotion,
        index: int,
        *,
        extension_m: float,
        seed: int = 0,
        faults: Mapping[str, Sequence[FaultInjection]] | None = None,
        config: SensorConfig | None = None,
        phase_s: float = 0.0,
    ) -> None:
        self.message = OUTRIGGERS[index]
        self.name = f"LoadCell{index + 1}"
        super().__init__(_senders(codec, [self.message], faults or {}), phase_s)
        self.crane = crane
        self.index = index
        self.extension_m = extension_m
        self.config = config or SensorConfig()
        self.rng = rng_for(seed, self.name)
        self.range_kn = _limits(codec, self.message, "Reaction")
        self._lagged_kn: float | None = None
        self._last_true_kn = 0.0
        self._last_t = 0.0

    def true_kn(self) -> float:
        return self.crane.statics().reactions_n[self.index] / 1000.0

    def signals(self, message: str, t_s: float) -> dict[str, float]:
        cfg = self.config
        true = self.true_kn()
        if self._lagged_kn is None:
            self._lagged_kn = true
        else:  # first-order lag, the input taken linear between samples (trapezoid)
            a = 1.0 - math.exp(-(t_s - self._last_t) / cfg.load_lag_s) if cfg.load_lag_s else 1.0
            self._lagged_kn += a * (0.5 * (true + self._last_true_kn) - self._lagged_kn)
        self._last_true_kn, self._last_t = true, t_s
        sigma = cfg.load_noise_rel * abs(self._lagged_kn) + cfg.load_noise_kn
        low, high = self.range_kn
        reading = min(max(self._lagged_kn + self.rng.gauss(0.0, sigma), low), high)
        extension = self.extension_m + self.rng.gauss(0.0, cfg.extension_noise_m)
        return {"Reaction": reading, "Extension": extension, "Status": STATUS_OK}


class Anemometer(_Periodic):
    """The optional wind sensor at the boom tip (DBC node Anemometer)."""

    name = "Anemometer"

    def __init__(
        self,
        codec: Codec,
        wind_m_s: float,
        *,
        seed: int = 0,
        faults: Mapping[str, Sequence[FaultInjection]] | None = None,
        config: SensorConfig | None = None,
        phase_s: float = 0.0,
    ) -> None:
        super().__init__(_senders(codec, [WIND], faults or {}), phase_s)
        self.wind_m_s = wind_m_s
        self.config = config or SensorConfig()
        self.rng = rng_for(seed, self.name)
        self.range = _limits(codec, WIND, "WindSpeed")  # the message's signal of that name

    def signals(self, message: str, t_s: float) -> dict[str, float]:
        value = self.wind_m_s + self.rng.gauss(0.0, self.config.wind_gust_m_s)
        return {"WindSpeed": min(max(value, self.range[0]), self.range[1])}
