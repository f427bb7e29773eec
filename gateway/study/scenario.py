"""Scenario files (docs/contracts.md): a start pose, a move sequence, faults, truth.

Degrees and metres in the file, SI (rad, m) in the dataclasses. Every problem is a
``ConfigError`` naming the file and the field (``variant_iii.toml: move[2].joint: ...``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gateway.crane.joints import JOINTS, Joints, from_si, human_unit, to_si
from gateway.crane.params import JOINT_LIMITS, MAX_ELEMENT_KG, SPEED_LIMITS, CraneParams
from gateway.errors import ConfigError
from gateway.tomlfile import number, parse_toml, quote, read_toml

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


#: ``[expect]`` keys (what ``bench`` holds a run to) and the range each may take. Any
#: other key is an error when the file is read, in every command that reads scenarios.
EXPECT_KEYS: dict[str, tuple[float, float, str]] = {
    "wb_min_above": (-1.0, 1.0, "the true Wb never below this"),
    "stop_within_ms": (1.0, 600_000.0, "a GatewayStop within this long after the first fault"),
    "done_within_s": (0.1, 36_000.0, "the task completed within this long"),
    "max_stops": (0.0, 10_000.0, "at most this many GatewayStop events"),
}
#: ``[truth]`` values the bench knows (firmware_model/crane.py) and their physical ranges;
#: another key is the bench's to refuse (it lists what it knows).
TRUTH_RANGES: dict[str, tuple[float, float]] = {
    "payload_kg": (0.0, MAX_ELEMENT_KG),
    "truck_mass_error_kg": (-MAX_ELEMENT_KG, MAX_ELEMENT_KG),
    "cog_error_x_m": (-5.0, 5.0),
    "cog_error_z_m": (-5.0, 5.0),
    **{f"stiffness_factor_s{i}": (0.01, 100.0) for i in range(1, 5)},
    "wind_m_s": (0.0, 60.0),
}
#: A move is at most this large, in the file's units: the slew two turns, the arms a turn.
MAX_MOVE = {"slew": 720.0, "inner": 360.0, "outer": 360.0, "telescope": 30.0}
MAX_TIME_S = 36_000.0  # a fault's time and duration: within a ten-hour shift
MAX_NAME_CHARS = 200
MAX_ITEMS = 100  # moves, faults: a handling task has a handful
MAX_TASK_S = 3600.0  # the moves at the drive speeds: an hour, or the file is no task


class _Reader:
    """Pops checked fields out of a TOML table so that what is left over is unknown."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, problem: str) -> ConfigError:
        return ConfigError(self.source, where, problem)

    def number(
        self,
        table: dict,
        key: str,
        where: str,
        required: bool = True,
        default: float | None = None,
        bounds: tuple[float, float] | None = None,
        unit: str = "",
    ) -> float | None:
        if key not in table:
            if required:
                raise self.fail(where, "missing")
            return default
        try:
            value = number(table.pop(key))
        except ValueError as exc:
            raise self.fail(where, str(exc)) from None
        if bounds is not None and not bounds[0] <= value <= bounds[1]:
            unit = f" {unit}" if unit else ""
            raise self.fail(
                where, f"must be in [{bounds[0]:g}, {bounds[1]:g}]{unit}, got {value:g}"
            )
        return value

    def done(self, table: dict, where: str) -> None:
        for key in table:
            raise self.fail(f"{where}.{key}" if where else key, "unknown key")


def load_scenario(path: str | Path, params: CraneParams | None = None) -> Scenario:
    """Read and check a scenario file (gateway/tomlfile.py reads it); with ``params``, its
    start pose and every move are also held to that crane's joint ranges."""
    path = Path(path)
    return check_scenario(read_toml(path), str(path), path.stem, params)


def parse_scenario(
    text: str,
    source: str,
    default_name: str = "scenario",
    params: CraneParams | None = None,
) -> Scenario:
    return check_scenario(parse_toml(text, source), source, default_name, params)


def check_scenario(
    raw: dict[str, Any],
    source: str,
    default_name: str = "scenario",
    params: CraneParams | None = None,
) -> Scenario:
    """Check a parsed scenario field by field (``params``: see ``load_scenario``)."""
    raw = dict(raw)
    r = _Reader(source)
    name = raw.pop("name", default_name)
    if not isinstance(name, str) or len(name) > MAX_NAME_CHARS or not name.isprintable():
        raise r.fail("name", f"must be a line of text, got {quote(name)}")
    payload = r.number(raw, "payload_kg", "payload_kg", bounds=(0.0, MAX_ELEMENT_KG), unit="kg")

    initial_table = _table(r, raw.pop("initial", None), "initial")
    initial = Joints(
        *(
            to_si(
                j,
                r.number(
                    initial_table, j, f"initial.{j}", bounds=JOINT_LIMITS[j], unit=human_unit(j)
                ),
            )
            for j in JOINTS
        )
    )
    r.done(initial_table, "initial")

    speeds = None
    if "speeds" in raw:
        speed_table = _table(r, raw.pop("speeds"), "speeds")
        speeds = {}
        for j in JOINTS:
            value = r.number(
                speed_table, j, f"speeds.{j}", bounds=SPEED_LIMITS[j], unit=f"{human_unit(j)}/s"
            )
            speeds[j] = to_si(j, value)
        r.done(speed_table, "speeds")

    moves = []
    for i, item in enumerate(_array(r, raw.pop("move", []), "move")):
        where = f"move[{i}]"
        joint = item.pop("joint", None)
        if joint not in JOINTS:
            raise r.fail(
                f"{where}.joint", f"must be one of {', '.join(JOINTS)}, got {quote(joint)}"
            )
        most = MAX_MOVE[joint]
        delta = r.number(
            item, "delta", f"{where}.delta", bounds=(-most, most), unit=human_unit(joint)
        )
        parallel = item.pop("parallel", False)
        if not isinstance(parallel, bool):
            raise r.fail(f"{where}.parallel", f"must be true or false, got {quote(parallel)}")
        if parallel and i == 0:
            raise r.fail(f"{where}.parallel", "the first move has no previous move")
        r.done(item, where)
        moves.append(Move(joint, to_si(joint, delta), parallel))

    faults = []
    for i, item in enumerate(_array(r, raw.pop("fault", []), "fault")):
        where = f"fault[{i}]"
        at_s = r.number(item, "at_s", f"{where}.at_s", bounds=(0.0, MAX_TIME_S), unit="s")
        message = item.pop("message", None)
        if not isinstance(message, str) or not message or len(message) > 64:
            raise r.fail(f"{where}.message", f"must be a DBC message name, got {quote(message)}")
        kind = item.pop("kind", None)
        if kind not in FAULT_KINDS:
            raise r.fail(
                f"{where}.kind", f"must be one of {', '.join(FAULT_KINDS)}, got {quote(kind)}"
            )
        duration = r.number(
            item,
            "duration_s",
            f"{where}.duration_s",
            required=False,
            bounds=(1e-3, MAX_TIME_S),
            unit="s",
        )
        r.done(item, where)
        faults.append(FaultInjection(at_s, message, kind, duration))

    truth_table = _table(r, raw.pop("truth", {}), "truth")
    truth = {
        key: r.number(truth_table, key, f"truth.{key}", bounds=TRUTH_RANGES.get(key))
        for key in list(truth_table)
    }
    expect_table = _table(r, raw.pop("expect", {}), "expect")
    expect = {}
    for key in list(expect_table):
        if key not in EXPECT_KEYS:
            raise r.fail(f"expect.{key}", f"unknown key (known: {', '.join(EXPECT_KEYS)})")
        low, high, _ = EXPECT_KEYS[key]
        expect[key] = r.number(expect_table, key, f"expect.{key}", bounds=(low, high))
    r.done(raw, "")
    scenario = Scenario(
        name, source, payload, initial, speeds, tuple(moves), tuple(faults), truth, expect
    )
    if params is not None:
        check_reach(scenario, params)
    return scenario


def check_reach(scenario: Scenario, params: CraneParams) -> None:
    """ConfigError unless the start pose lies within the crane's joint ranges, no move
    drives a joint beyond its end stops (the slew wraps where the crane's range does) and
    the moves take at most ``MAX_TASK_S`` at the drive speeds."""
    speeds = scenario.drive_speeds(params)
    group_start = group_end = 0.0
    for move in scenario.moves:  # as gateway/study/trajectory.py schedules them
        if not move.parallel:
            group_start = group_end
        group_end = max(group_end, group_start + abs(move.delta) / speeds[move.joint])
    if group_end > MAX_TASK_S:
        raise ConfigError(
            scenario.source,
            "move",
            f"the moves take {group_end:,.0f} s at the drive speeds, more than {MAX_TASK_S:,.0f} s",
        )
    position = dict(zip(JOINTS, scenario.initial.as_tuple(), strict=True))
    for joint in JOINTS:
        problem = params.joint_ranges[joint].problem(joint, position[joint])
        if problem is not None:
            raise ConfigError(scenario.source, f"initial.{joint}", problem)
    for i, move in enumerate(scenario.moves):
        rng = params.joint_ranges[move.joint]
        position[move.joint] += move.delta
        if rng.wraps:
            continue
        at = position[move.joint]
        if not rng.low - 1e-9 <= at <= rng.high + 1e-9:
            unit = human_unit(move.joint)
            raise ConfigError(
                scenario.source,
                f"move[{i}].delta",
                f"drives {move.joint} to {from_si(move.joint, at):g} {unit}, beyond its end "
                f"stops {from_si(move.joint, rng.low):.2f}..{from_si(move.joint, rng.high):.2f} "
                f"{unit}",
            )


def _table(r: _Reader, value: Any, where: str) -> dict:
    if value is None:
        raise r.fail(where, "missing")
    if not isinstance(value, dict):
        raise r.fail(where, f"must be a table, got {quote(value)}")
    return dict(value)


def _array(r: _Reader, value: Any, where: str) -> list[dict]:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise r.fail(where, "must be an array of tables ([[...]])")
    if len(value) > MAX_ITEMS:
        raise r.fail(where, f"at most {MAX_ITEMS} of them, got {len(value):,}")
    return [dict(v) for v in value]
