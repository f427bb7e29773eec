"""Scenario files (docs/contracts.md): a start pose, a move sequence, faults, truth.

Degrees and metres in the file, SI (rad, m) in the dataclasses. Every problem is a
``ConfigError`` naming the file and the field (``variant_iii.toml: move[2].joint: ...``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gateway.crane.joints import JOINTS, Joints, to_si
from gateway.crane.params import CraneParams
from gateway.errors import ConfigError

FAULT_KINDS = ("stuck", "drift", "dropout", "out_of_range", "bad_crc", "bad_counter", "silence")


@dataclass(frozen=True)
class Move:
    joint: str  # slew | inner | outer | telescope
    delta: float  # rad or m
    parallel: bool = False  # start together with the previous move


@dataclass(frozen=True)
class FaultInjection:
    at_s: float
    message: str  # a DBC message name
    kind: str  # one of FAULT_KINDS
    duration_s: float | None = None  # None: until the end


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str
    payload_kg: float
    initial: Joints
    speeds: dict[str, float] | None  # rad/s, m/s; None: the crane's drive speeds
    moves: tuple[Move, ...]
    faults: tuple[FaultInjection, ...] = ()
    truth: dict[str, float] = field(default_factory=dict)
    expect: dict[str, float] = field(default_factory=dict)

    def drive_speeds(self, params: CraneParams) -> dict[str, float]:
        return dict(self.speeds) if self.speeds is not None else dict(params.drive_speeds)


class _Reader:
    """Pops checked fields out of a TOML table so that what is left over is unknown."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, problem: str) -> ConfigError:
        return ConfigError(self.source, where, problem)

    def number(
        self, table: dict, key: str, where: str, required: bool = True, default: float | None = None
    ) -> float | None:
        if key not in table:
            if required:
                raise self.fail(where, "missing")
            return default
        value = table.pop(key)
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise self.fail(where, f"must be a finite number, got {value!r}")
        return float(value)

    def done(self, table: dict, where: str) -> None:
        for key in table:
            raise self.fail(f"{where}.{key}" if where else key, "unknown key")


def load_scenario(path: str | Path) -> Scenario:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot read: {exc.strerror or exc}") from exc
    return parse_scenario(text, str(path), default_name=path.stem)


def parse_scenario(text: str, source: str, default_name: str = "scenario") -> Scenario:
    try:
        raw: dict[str, Any] = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "", f"not valid TOML: {exc}") from exc
    r = _Reader(source)
    name = raw.pop("name", default_name)
    if not isinstance(name, str):
        raise r.fail("name", f"must be a string, got {name!r}")
    payload = r.number(raw, "payload_kg", "payload_kg")
    if payload < 0:
        raise r.fail("payload_kg", f"must be >= 0, got {payload}")

    initial_table = _table(r, raw.pop("initial", None), "initial")
    initial = Joints(*(to_si(j, r.number(initial_table, j, f"initial.{j}")) for j in JOINTS))
    r.done(initial_table, "initial")

    speeds = None
    if "speeds" in raw:
        speed_table = _table(r, raw.pop("speeds"), "speeds")
        speeds = {}
        for j in JOINTS:
            value = r.number(speed_table, j, f"speeds.{j}")
            if value <= 0:
                raise r.fail(f"speeds.{j}", f"must be > 0, got {value}")
            speeds[j] = to_si(j, value)
        r.done(speed_table, "speeds")

    moves = []
    for i, item in enumerate(_array(r, raw.pop("move", []), "move")):
        where = f"move[{i}]"
        joint = item.pop("joint", None)
        if joint not in JOINTS:
            raise r.fail(f"{where}.joint", f"must be one of {', '.join(JOINTS)}, got {joint!r}")
        delta = r.number(item, "delta", f"{where}.delta")
        parallel = item.pop("parallel", False)
        if not isinstance(parallel, bool):
            raise r.fail(f"{where}.parallel", f"must be true or false, got {parallel!r}")
        if parallel and i == 0:
            raise r.fail(f"{where}.parallel", "the first move has no previous move")
        r.done(item, where)
        moves.append(Move(joint, to_si(joint, delta), parallel))

    faults = []
    for i, item in enumerate(_array(r, raw.pop("fault", []), "fault")):
        where = f"fault[{i}]"
        at_s = r.number(item, "at_s", f"{where}.at_s")
        if at_s < 0:
            raise r.fail(f"{where}.at_s", f"must be >= 0, got {at_s}")
        message = item.pop("message", None)
        if not isinstance(message, str) or not message:
            raise r.fail(f"{where}.message", f"must be a DBC message name, got {message!r}")
        kind = item.pop("kind", None)
        if kind not in FAULT_KINDS:
            raise r.fail(f"{where}.kind", f"must be one of {', '.join(FAULT_KINDS)}, got {kind!r}")
        duration = r.number(item, "duration_s", f"{where}.duration_s", required=False)
        r.done(item, where)
        faults.append(FaultInjection(at_s, message, kind, duration))

    truth = _numbers(r, raw.pop("truth", {}), "truth")
    expect = _numbers(r, raw.pop("expect", {}), "expect")
    r.done(raw, "")
    return Scenario(
        name, source, payload, initial, speeds, tuple(moves), tuple(faults), truth, expect
    )


def _table(r: _Reader, value: Any, where: str) -> dict:
    if value is None:
        raise r.fail(where, "missing")
    if not isinstance(value, dict):
        raise r.fail(where, f"must be a table, got {value!r}")
    return dict(value)


def _array(r: _Reader, value: Any, where: str) -> list[dict]:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise r.fail(where, "must be an array of tables ([[...]])")
    return [dict(v) for v in value]


def _numbers(r: _Reader, value: Any, where: str) -> dict[str, float]:
    table = _table(r, value, where)
    return {key: r.number(table, key, f"{where}.{key}") for key in list(table)}
