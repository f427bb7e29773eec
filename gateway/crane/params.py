"""Crane parameters: the TOML file a person writes, checked field by field.

A parameter file describes one crane on one truck: every element of the paper's Fig. 1
with its mass and its centre of gravity in its own link frame, the link lengths and pivot
offsets, the four supports of the tip-over contour (stabilisers or an axle's tyres), and
the indicator constants k1, k2. Files carry
human units where a person reads them (deg, m, kg, N/m); the dataclasses here hold SI
(rad for angles) so nothing downstream converts again.

Every problem is a ``ConfigError`` naming the file and the dotted field, e.g.
``crane.toml: elements.truck.mass_kg: must be > 0, got -5.0``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any, cast

from gateway.crane.joints import RAD_PER_DEG, ROTARY_JOINTS, from_si, human_unit, to_si
from gateway.errors import ConfigError
from gateway.tomlfile import number, parse_toml, quote, read_toml

G = 9.80665  # m/s^2, standard gravity: weights are mass x G


@dataclass(frozen=True)
class JointRange:
    low: float  # rad or m
    high: float
    wraps: bool = False  # a full turn and more (the slew): no end stops, 0 = 360 deg

    def contains(self, value: float) -> bool:
        return self.low <= value <= self.high

    def problem(self, joint: str, value: float) -> str | None:
        """Why ``value`` (SI) is no coordinate of ``joint`` within this range, in the words
        of the joint's unit (deg, m); None if it is one. A wrapping range takes any angle."""
        unit = human_unit(joint)
        if not math.isfinite(value):
            return f"must be a finite number, got {value}"
        if self.wraps or self.contains(value):
            return None
        return (
            f"{from_si(joint, value):g} {unit} outside the crane's range "
            f"{from_si(joint, self.low):.2f}..{from_si(joint, self.high):.2f} {unit}"
        )


@dataclass(frozen=True)
class Link:
    """A rigid element carried by a link: mass and CoG (along, normal) in the link frame, m."""

    mass_kg: float
    along_m: float
    normal_m: float


@dataclass(frozen=True)
class Cylinder:
    """A hydraulic cylinder between two eyes; its CoG is taken at the midpoint of the eyes."""

    mass_kg: float
    base_eye_m: tuple[float, float]  # in the frame of the link that carries the barrel
    rod_eye_m: tuple[float, float]  # in the frame of the link the rod pushes


def _setting(default: float, low: float, high: float, *, above: bool = False) -> Any:
    """A ``[gateway]`` setting: its default and the physical range a file may set it in
    (``above``: the low end itself excluded, e.g. a time constant of 0)."""
    return field(default=default, metadata={"range": (low, high, above)})


@dataclass(frozen=True)
class GatewaySettings:
    """How the gateway decides: the optional ``[gateway]`` table of a parameter file.

    Each field: its default and the physical range the loader holds a file's value to;
    README.md ("Limit policy") explains them.
    """

    # decide this long before each GatewayLimits send: the loop's wake-up, drain and
    # decision (tools/bench.py gateway; below the DBC's GatewayLimits cycle: check_cadence)
    decision_margin_s: float = _setting(0.0025, 0.0, 0.1)
    # look-ahead horizon: valve reaction time plus ramp
    valve_reaction_s: float = _setting(0.35, 0.0, 5.0, above=True)
    # the stop bound: moment-increasing directions at 0 % (paper: Wb = 0; a site may set
    # it a little below)
    wb_stop: float = _setting(0.0, -0.5, 0.5)
    # warning band = this x the Wb a full-speed move uses up in one reaction time: full
    # speed above it, ramped through it
    lookahead_margin: float = _setting(2.0, 0.0, 100.0, above=True)
    wb_band_min: float = _setting(0.005, 0.0, 1.0, above=True)  # the band's narrowest
    min_share_pct: float = _setting(5.0, 0.0, 100.0)  # below this share: 0 (valve metering)
    wb_hysteresis: float = _setting(0.005, 0.0, 1.0)  # a limit rises only this much higher
    stop_release_neutral_s: float = _setting(0.5, 0.0, 60.0)  # levers neutral: released
    # inputs valid this long (and levers neutral) clear a fault
    latch_clear_valid_s: float = _setting(2.0, 0.0, 3600.0, above=True)
    mismatch_tolerance: float = _setting(0.15, 0.0, 2.0, above=True)  # |model - measured|
    mismatch_debounce_s: float = _setting(0.5, 0.0, 60.0)  # ... for longer: MODEL_MISMATCH
    # speed allowed for moment-reducing motions under a fault
    fault_creep_pct: float = _setting(20.0, 0.0, 100.0)
    k2_wind_free_m_s: float = _setting(8.3, 0.0, 60.0)  # wind below: neglected (paper sec. 5)
    k2_per_wind_m_s: float = _setting(0.01, 0.0, 1.0)  # k2 increase per m/s above it
    k2_motion: float = _setting(0.05, 0.0, 1.0)  # k2 increase per speed share above ...
    k2_motion_free_share: float = _setting(1.0, 0.0, 10.0)  # ... the share k2 covers already
    k2_max: float = _setting(0.3, 0.0, 0.9, above=True)  # k2 never above (eq. 5.1: 1 - k2)
    wind_max_m_s: float = _setting(14.0, 0.0, 60.0, above=True)  # above: moment-increasing held
    # stabiliser extension at which [supports] positions hold
    outrigger_full_extension_m: float = _setting(1.1, 0.0, 5.0, above=True)
    payload_tau_s: float = _setting(1.0, 0.0, 60.0, above=True)  # low-pass: payload estimate
    reaction_tau_s: float = _setting(0.1, 0.0, 60.0, above=True)  # low-pass: load cells
    # the encoders' 1-sigma error, resolution included (gateway/core/estimation.py: a joint
    # moves when its speed estimate stands out of this noise)
    encoder_noise_rad: float = _setting(0.000353, 0.0, 0.1, above=True)  # 0.0202 deg
    telescope_noise_m: float = _setting(0.000508, 0.0, 0.1, above=True)
    # plausibility (gateway/core/plausibility.py): encoder travel against the valves' over
    # this window (at least 10 decision periods: check_cadence), ...
    plausibility_window_s: float = _setting(1.0, 0.0, 60.0, above=True)
    plausibility_tolerance: float = _setting(0.5, 0.0, 10.0)  # ... this share of it off, ...
    plausibility_lag_s: float = _setting(0.2, 0.0, 5.0)  # ... lagging the valves by this, ...
    creep_rad_s: float = _setting(0.0035, 0.0, 1.0)  # ... plus this creep (0.2 deg/s) ...
    creep_m_s: float = _setting(0.005, 0.0, 1.0)  # ... or this (telescope); a load cell
    frozen_reaction_n: float = _setting(2000.0, 0.0, 1e6, above=True)  # frozen while the
    #                                 model's reaction of its support moves more than this
    # a load cell's residual against the model, beyond what a cargo change explains:
    # this much is allowed (model error, the cells' lag), ...
    residual_allowance_n: float = _setting(1000.0, 0.0, 1e6, above=True)
    residual_alarm_n_s: float = _setting(500.0, 0.0, 1e7, above=True)  # ... CUSUM alarm


#: The defaults of every ``[gateway]`` setting, by name.
GATEWAY_DEFAULTS: dict[str, float] = {
    f.name: cast(float, f.default) for f in fields(GatewaySettings)
}
_SETTING_RANGES: dict[str, tuple[float, float, bool]] = {
    f.name: f.metadata["range"] for f in fields(GatewaySettings)
}


@dataclass(frozen=True)
class CraneParams:
    """One crane, SI units throughout. See gateway/data/hiab_xs111.toml for every field."""

    source: str
    k1: float
    k2: float
    joint_ranges: dict[str, JointRange]  # slew/inner/outer in rad, telescope in m
    drive_speeds: dict[str, float]  # rad/s, telescope m/s
    # fixed parts, world frame (x, y, z) m
    truck_mass_kg: float
    truck_cog_m: tuple[float, float, float]
    base_mass_kg: float
    base_cog_m: tuple[float, float, float]
    # the slewing column: its axis stands at (x, z); CoG (radial, height) in the column frame
    column_axis_m: tuple[float, float]
    column: Link  # along = radial offset from the slew axis, normal = height above ground
    inner_pivot_m: tuple[float, float]  # (radial, height) of the inner-arm pivot
    inner_arm_length_m: float  # inner pivot -> knuckle
    outer_arm_length_m: float  # knuckle -> boom tip with the telescope retracted
    inner_arm: Link
    outer_arm: Link
    inner_cylinder: Cylinder  # barrel eye on the column (radial, height), rod eye on the inner arm
    outer_cylinder: Cylinder  # barrel eye on the inner arm, rod eye on the outer arm's lever
    telescope: Link  # CoG with the telescope retracted, in the outer-arm frame
    telescope_cog_per_extension: float  # CoG travel per metre of extension, m/m
    hook_mass_kg: float
    hook_drop_m: float  # boom tip -> hook CoG
    sling_mass_kg: float
    sling_length_m: float
    cargo_drop_m: float  # sling end -> cargo CoG
    payload_kg: float  # default cargo mass
    supports_m: tuple[tuple[float, float], ...]  # S1..S4 (x, z), stabilisers fully out
    support_stiffness_n_m: tuple[float, ...]
    support_kinds: tuple[str, ...]  # S1..S4: STABILISER or TYRES
    gateway: GatewaySettings = GatewaySettings(**GATEWAY_DEFAULTS)
    # An anemometer (WindSpeed) is fitted: configuration, never inferred from the bus.
    # Fitted, its readings are required, and without a valid one the wind is unknown.
    anemometer: bool = False

    def supports_at(
        self, extensions_m: tuple[float | None, ...]
    ) -> tuple[tuple[float, float], ...]:
        """S1..S4 where they stand with the stabilisers' beams run out ``extensions_m``
        (m; None: unknown, taken as full): a beam ``outrigger_full_extension_m -
        extension`` short moves its pad in across the truck, never closer than 5 cm to the
        axis; tyres stay where they are, whatever their node sends as Extension."""
        full = self.gateway.outrigger_full_extension_m
        out = []
        for (x, z), kind, ext in zip(
            self.supports_m, self.support_kinds, extensions_m, strict=True
        ):
            if kind != STABILISER or ext is None:
                out.append((x, z))
                continue
            inward = full - min(full, max(0.0, ext))  # a shorter beam: the pad moves in
            out.append((x, math.copysign(max(abs(z) - inward, 0.05), z)))
        return tuple(out)

    @property
    def self_mass_kg(self) -> float:
        """Everything but the cargo: what the load cells carry with an empty hook."""
        return (
            self.truck_mass_kg
            + self.base_mass_kg
            + self.column.mass_kg
            + self.inner_arm.mass_kg
            + self.outer_arm.mass_kg
            + self.inner_cylinder.mass_kg
            + self.outer_cylinder.mass_kg
            + self.telescope.mass_kg
            + self.hook_mass_kg
            + self.sling_mass_kg
        )


# ---------------------------------------------------------------------------------------
# The schema: each field is (dotted path, checker). A checker gets the raw TOML value and
# returns the SI value or raises _Bad(problem).


class _Bad(Exception):
    pass


def _number(value: Any) -> float:
    try:
        return number(value)
    except ValueError as exc:
        raise _Bad(str(exc)) from None


def _between(low: float, high: float, unit: str, *, above: bool = False) -> Callable[[Any], float]:
    """A number within the physical range [low, high] (``above``: low itself excluded)."""

    def check(value: Any) -> float:
        got = _number(value)
        if got < low or got > high or (above and got == low):
            opening = "(" if above else "["
            raise _Bad(f"must be in {opening}{low:g}, {high:g}] {unit}, got {got:g}")
        return got

    return check


# Physical bounds: what a truck-mounted loader crane can be. They keep 1e308 and 1e-300
# out of the model (NaN and overflow downstream), not any real crane.
MAX_ELEMENT_KG = 50_000.0  # no part of a loader crane, nor its cargo, is heavier
MAX_OFFSET_M = 30.0  # every CoG, pivot, eye and support within this of its frame's origin
MAX_LENGTH_M = 30.0  # an arm, a drop, a sling


def _mass(high: float = MAX_ELEMENT_KG) -> Callable[[Any], float]:
    return _between(0.0, high, "kg", above=True)


def _length(*, positive: bool) -> Callable[[Any], float]:
    return _between(0.0, MAX_LENGTH_M, "m", above=positive)


def _fraction(value: Any) -> float:
    number = _number(value)
    if not 0 < number < 1:
        raise _Bad(f"must be between 0 and 1 (exclusive), got {number:g}")
    return number


def _vector(length: int, bound: float = MAX_OFFSET_M) -> Callable[[Any], tuple[float, ...]]:
    def check(value: Any) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) != length:
            raise _Bad(f"must be a list of {length} numbers, got {quote(value)}")
        numbers = tuple(_number(v) for v in value)
        for v in numbers:
            if abs(v) > bound:
                raise _Bad(f"each coordinate must be within +-{bound:g} m, got {v:g}")
        return numbers

    return check


def _pair(value: Any) -> tuple[float, float]:
    x, y = _vector(2)(value)
    return (x, y)


#: Where a joint's end stops may lie at all, in the file's units (deg, m): the slew over
#: at most two turns, the arms' angles from the downward vertical within one, the
#: telescope within 30 m.
JOINT_LIMITS: dict[str, tuple[float, float]] = {
    "slew": (-720.0, 720.0),
    "inner": (0.0, 360.0),
    "outer": (0.0, 360.0),
    "telescope": (0.0, 30.0),
}
#: The drive speeds a crane may have, in the file's units (deg/s, m/s): above the lower
#: end a task of a full range takes minutes, not days; the upper end is no hydraulics.
SPEED_LIMITS: dict[str, tuple[float, float]] = {
    "slew": (0.5, 90.0),
    "inner": (0.1, 45.0),
    "outer": (0.1, 45.0),
    "telescope": (0.01, 5.0),
}


def _range(joint: str) -> Callable[[Any], JointRange]:
    def check(value: Any) -> JointRange:
        low, high = _vector(2, bound=math.inf)(value)
        if not low < high:
            raise _Bad(f"range must be [low, high] with low < high, got [{low:g}, {high:g}]")
        lo, hi = JOINT_LIMITS[joint]
        unit = human_unit(joint)
        if low < lo or high > hi:
            raise _Bad(f"end stops must lie within {lo:g}..{hi:g} {unit}, got [{low:g}, {high:g}]")
        low_si, high_si = to_si(joint, low), to_si(joint, high)
        wraps = joint in ROTARY_JOINTS and high_si - low_si >= 2.0 * math.pi - 1e-9
        return JointRange(low_si, high_si, wraps)

    return check


def _speed(joint: str) -> Callable[[Any], float]:
    lo, hi = SPEED_LIMITS[joint]
    return _between(lo, hi, f"{human_unit(joint)}/s")


MIN_STIFFNESS_N_M = 1e4  # softer than this, no support carries a crane (a tyre: ~1e6)
MAX_STIFFNESS_N_M = 1e10  # stiffer than this is a rigid body the model cannot solve for


SUPPORTS = ("S1", "S2", "S3", "S4")  # round the contour: k1 = S1S2, ..., k4 = S4S1
STABILISER = "stabiliser"  # a beam run out across the truck, a pad: shorter, the pad moves in
TYRES = "tyres"  # an axle group's tyres on one side: they stay where they are
MIN_PAD_OFFSET_M = 0.1  # a stabiliser's pad stands at least this far off the centreline


def _bool(value: Any) -> bool:
    if not isinstance(value, bool):
        raise _Bad(f"must be true or false, got {type(value).__name__} {quote(value)}")
    return value


def _kind(value: Any) -> str:
    if value not in (STABILISER, TYRES):
        raise _Bad(f'must be "{STABILISER}" or "{TYRES}", got {quote(value)}')
    return value


def _contour_problem(
    points: tuple[tuple[float, float], ...], kinds: tuple[str, ...]
) -> tuple[str, str] | None:
    """(support, problem) if S1..S4 are no convex quadrilateral in order, two corners
    coincide, or a stabiliser's pad stands on the centreline; None if the contour is good."""
    for i in range(4):
        (x0, z0), (x1, z1) = points[i], points[(i + 1) % 4]
        if math.hypot(x1 - x0, z1 - z0) < 0.1:
            j = (i + 1) % 4
            problem = f"{SUPPORTS[i]} and {SUPPORTS[j]} are closer than 0.1 m (zero spacing)"
            return SUPPORTS[j], problem
    crosses = []
    for i in range(4):
        (x0, z0), (x1, z1), (x2, z2) = points[i], points[(i + 1) % 4], points[(i + 2) % 4]
        crosses.append((x1 - x0) * (z2 - z1) - (z1 - z0) * (x2 - x1))
    turn = 1.0 if sum(c > 0 for c in crosses) >= 2 else -1.0
    for i, c in enumerate(crosses):
        if c * turn <= 0:
            corner = SUPPORTS[(i + 1) % 4]
            return corner, (
                "S1..S4 must be the corners of a convex quadrilateral, in order "
                f"(the contour turns the other way at {corner})"
            )
    for name, (_, z), kind in zip(SUPPORTS, points, kinds, strict=True):
        if kind == STABILISER and abs(z) < MIN_PAD_OFFSET_M:
            return name, (
                f"a stabiliser's pad stands off the centreline (|z| >= {MIN_PAD_OFFSET_M} m), "
                f"got z = {z}"
            )
    return None


_SCHEMA: dict[str, Callable[[Any], Any]] = {
    "indicator.k1": _fraction,
    "indicator.k2": _fraction,
    "joints.slew_deg": _range("slew"),
    "joints.inner_deg": _range("inner"),
    "joints.outer_deg": _range("outer"),
    "joints.telescope_m": _range("telescope"),
    "speeds.slew_deg_s": _speed("slew"),
    "speeds.inner_deg_s": _speed("inner"),
    "speeds.outer_deg_s": _speed("outer"),
    "speeds.telescope_m_s": _speed("telescope"),
    "truck.mass_kg": _between(500.0, 100_000.0, "kg"),
    "truck.cog_m": _vector(3),
    "base.mass_kg": _mass(),
    "base.cog_m": _vector(3),
    "column.axis_m": _vector(2),
    "column.mass_kg": _mass(),
    "column.cog_m": _vector(2),
    "column.inner_pivot_m": _vector(2),
    "inner_arm.length_m": _length(positive=True),
    "inner_arm.mass_kg": _mass(),
    "inner_arm.cog_m": _vector(2),
    "outer_arm.length_m": _length(positive=True),
    "outer_arm.mass_kg": _mass(),
    "outer_arm.cog_m": _vector(2),
    "inner_cylinder.mass_kg": _mass(),
    "inner_cylinder.base_eye_m": _vector(2),
    "inner_cylinder.rod_eye_m": _vector(2),
    "outer_cylinder.mass_kg": _mass(),
    "outer_cylinder.base_eye_m": _vector(2),
    "outer_cylinder.rod_eye_m": _vector(2),
    "telescope.mass_kg": _mass(),
    "telescope.cog_m": _vector(2),
    "telescope.cog_per_extension": _fraction,
    "hook.mass_kg": _mass(),
    "hook.drop_m": _length(positive=False),
    "sling.mass_kg": _between(0.0, MAX_ELEMENT_KG, "kg"),
    "sling.length_m": _length(positive=False),
    "cargo.drop_m": _length(positive=False),
    "cargo.mass_kg": _between(0.0, MAX_ELEMENT_KG, "kg"),
    **{f"supports.{name}.kind": _kind for name in SUPPORTS},
    **{f"supports.{name}.position_m": _pair for name in SUPPORTS},
    **{
        f"supports.{name}.stiffness_n_m": _between(MIN_STIFFNESS_N_M, MAX_STIFFNESS_N_M, "N/m")
        for name in SUPPORTS
    },
    "sensors.anemometer": _bool,
}


def _within(low: float, high: float, above: bool) -> Callable[[Any], float]:
    def check(value: Any) -> float:
        number = _number(value)
        if number < low or number > high or (above and number == low):
            opening = "(" if above else "["
            raise _Bad(f"must be in {opening}{low:g}, {high:g}], got {number:g}")
        return number

    return check


_OPTIONAL: dict[str, Callable[[Any], Any]] = {
    f"gateway.{key}": _within(*bounds) for key, bounds in _SETTING_RANGES.items()
}


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{path}."))
        else:
            flat[path] = value
    return flat


def default_params_path() -> Path:
    return Path(str(resources.files("gateway") / "data" / "hiab_xs111.toml"))


def load_params(path: str | Path | None = None) -> CraneParams:
    """Read and check a crane parameter file (default: the shipped HIAB XS 111 set)."""
    path = Path(path) if path is not None else default_params_path()
    return check_params(read_toml(path), str(path))


def parse_params(text: str, source: str) -> CraneParams:
    """Check the parameter file's ``text`` (read already, e.g. by ``read_text``)."""
    return check_params(parse_toml(text, source), source)


def check_params(raw: dict[str, Any], source: str) -> CraneParams:
    """Check a parsed parameter file field by field."""
    flat = _flatten(raw)
    for key in flat:
        if key not in _SCHEMA and key not in _OPTIONAL:
            raise ConfigError(source, key, "unknown key")
    values: dict[str, Any] = {}
    for key, check in _SCHEMA.items():
        if key not in flat:
            raise ConfigError(source, key, "missing")
        try:
            values[key] = check(flat[key])
        except _Bad as exc:
            raise ConfigError(source, key, str(exc)) from None
    settings = dict(GATEWAY_DEFAULTS)
    for key, check in _OPTIONAL.items():
        if key in flat:
            try:
                settings[key.removeprefix("gateway.")] = check(flat[key])
            except _Bad as exc:
                raise ConfigError(source, key, str(exc)) from None
    points = tuple(values[f"supports.{name}.position_m"] for name in SUPPORTS)
    kinds = tuple(values[f"supports.{name}.kind"] for name in SUPPORTS)
    problem = _contour_problem(points, kinds)
    if problem is not None:
        raise ConfigError(source, f"supports.{problem[0]}.position_m", problem[1])
    return _build(values, source, GatewaySettings(**settings))


def _build(v: dict[str, Any], source: str, settings: GatewaySettings) -> CraneParams:
    ranges = {
        "slew": v["joints.slew_deg"],
        "inner": v["joints.inner_deg"],
        "outer": v["joints.outer_deg"],
        "telescope": v["joints.telescope_m"],
    }
    speeds = {
        "slew": v["speeds.slew_deg_s"] * RAD_PER_DEG,
        "inner": v["speeds.inner_deg_s"] * RAD_PER_DEG,
        "outer": v["speeds.outer_deg_s"] * RAD_PER_DEG,
        "telescope": v["speeds.telescope_m_s"],
    }
    return CraneParams(
        source=source,
        k1=v["indicator.k1"],
        k2=v["indicator.k2"],
        joint_ranges=ranges,
        drive_speeds=speeds,
        truck_mass_kg=v["truck.mass_kg"],
        truck_cog_m=v["truck.cog_m"],
        base_mass_kg=v["base.mass_kg"],
        base_cog_m=v["base.cog_m"],
        column_axis_m=v["column.axis_m"],
        column=Link(v["column.mass_kg"], *v["column.cog_m"]),
        inner_pivot_m=v["column.inner_pivot_m"],
        inner_arm_length_m=v["inner_arm.length_m"],
        outer_arm_length_m=v["outer_arm.length_m"],
        inner_arm=Link(v["inner_arm.mass_kg"], *v["inner_arm.cog_m"]),
        outer_arm=Link(v["outer_arm.mass_kg"], *v["outer_arm.cog_m"]),
        inner_cylinder=Cylinder(
            v["inner_cylinder.mass_kg"],
            v["inner_cylinder.base_eye_m"],
            v["inner_cylinder.rod_eye_m"],
        ),
        outer_cylinder=Cylinder(
            v["outer_cylinder.mass_kg"],
            v["outer_cylinder.base_eye_m"],
            v["outer_cylinder.rod_eye_m"],
        ),
        telescope=Link(v["telescope.mass_kg"], *v["telescope.cog_m"]),
        telescope_cog_per_extension=v["telescope.cog_per_extension"],
        hook_mass_kg=v["hook.mass_kg"],
        hook_drop_m=v["hook.drop_m"],
        sling_mass_kg=v["sling.mass_kg"],
        sling_length_m=v["sling.length_m"],
        cargo_drop_m=v["cargo.drop_m"],
        payload_kg=v["cargo.mass_kg"],
        supports_m=tuple(v[f"supports.{name}.position_m"] for name in SUPPORTS),
        support_stiffness_n_m=tuple(v[f"supports.{name}.stiffness_n_m"] for name in SUPPORTS),
        support_kinds=tuple(v[f"supports.{name}.kind"] for name in SUPPORTS),
        gateway=settings,
        anemometer=v["sensors.anemometer"],
    )


def check_cadence(settings: GatewaySettings, decision_period_s: float, source: str) -> None:
    """The settings that must fit the decision period, which is the network's (the DBC's
    GatewayLimits cycle), not the parameter file's: a ``ConfigError`` naming the file and
    the field where one does not."""
    if settings.decision_margin_s >= decision_period_s:
        raise ConfigError(
            source,
            "gateway.decision_margin_s",
            f"must be below the decision period (the DBC's GatewayLimits cycle, "
            f"{decision_period_s:g} s), got {settings.decision_margin_s:g} s",
        )
    if settings.plausibility_window_s < 10 * decision_period_s:
        raise ConfigError(
            source,
            "gateway.plausibility_window_s",
            f"must span at least 10 decision periods ({10 * decision_period_s:g} s: the "
            f"encoders' noise), got {settings.plausibility_window_s:g} s",
        )
