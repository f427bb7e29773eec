"""Every kind of bad parameter file is a one-line error naming the file and the field."""

import re

import pytest

from gateway.cli import main
from gateway.crane.params import default_params_path, load_params, parse_params
from gateway.errors import ConfigError

DEFAULT = default_params_path().read_text()


def edit(old: str, new: str) -> str:
    assert old in DEFAULT, old
    return DEFAULT.replace(old, new, 1)


def set_support(name: str, key: str, value: str) -> str:
    """DEFAULT with ``key`` of the table [supports.NAME] set to the TOML ``value``."""
    start = DEFAULT.index(f"[supports.{name}]")
    line = re.compile(rf"^{key} = .*$", re.M).search(DEFAULT, start)
    assert line is not None, (name, key)
    return DEFAULT[: line.start()] + f"{key} = {value}" + DEFAULT[line.end() :]


def _position(name: str) -> tuple[float, float]:
    return load_params().supports_m[("S1", "S2", "S3", "S4").index(name)]


def _centroid() -> str:
    points = load_params().supports_m
    return f"[{sum(x for x, _ in points) / 4}, {sum(z for _, z in points) / 4}]"


BAD = [
    # (what, text, field, problem pattern)
    ("unknown key", DEFAULT + "\n[truck2]\nmass_kg = 1.0\n", "truck2.mass_kg", "unknown key"),
    (
        "unknown key in a table",
        edit("[hook]\n", "[hook]\ncolour = 1\n"),
        "hook.colour",
        "unknown key",
    ),
    ("missing key", edit("mass_kg = 25.0", ""), "hook.mass_kg", "missing"),
    ("wrong type", edit("mass_kg = 25.0", 'mass_kg = "heavy"'), "hook.mass_kg", "must be a number"),
    (
        "boolean is no number",
        edit("mass_kg = 25.0", "mass_kg = true"),
        "hook.mass_kg",
        "must be a number",
    ),
    (
        "negative mass",
        edit("mass_kg = 25.0", "mass_kg = -25.0"),
        "hook.mass_kg",
        r"must be in \(0, 50000\] kg, got -25",
    ),
    (
        "joint range upside down",
        edit("inner_deg = [34.13, 185.16]", "inner_deg = [185.16, 34.13]"),
        "joints.inner_deg",
        "low < high",
    ),
    ("k2 out of (0, 1)", edit("k2 = 0.05", "k2 = 1.5"), "indicator.k2", "between 0 and 1"),
    (
        "wrong vector length",
        edit("cog_m = [1.6, 0.05]", "cog_m = [1.6]"),
        "inner_arm.cog_m",
        "list of 2",
    ),
    (
        "zero spacing",
        set_support("S2", "position_m", "[{}, {}]".format(*_position("S1"))),
        "supports.S2.position_m",
        "S1 and S2 are closer than 0.1 m",
    ),
    (
        "contour not convex (S3 pulled inside)",
        set_support("S3", "position_m", _centroid()),
        "supports.S3.position_m",
        "convex quadrilateral, in order .*at S3",
    ),
    (
        "stabiliser on the centreline",
        set_support("S1", "position_m", "[{}, 0.0]".format(_position("S1")[0])),
        "supports.S1.position_m",
        r"off the centreline .*got z = 0.0",
    ),
    (
        "unknown support kind",
        set_support("S2", "kind", '"wheels"'),
        "supports.S2.kind",
        'must be "stabiliser" or "tyres"',
    ),
    (
        "negative stiffness",
        set_support("S3", "stiffness_n_m", "-2.0e6"),
        "supports.S3.stiffness_n_m",
        r"must be in \[10000, 1e\+10\] N/m, got -2e\+06",
    ),
    (
        "a support missing",
        DEFAULT[: DEFAULT.index("[supports.S4]")] + DEFAULT[DEFAULT.index("[gateway]") :],
        "supports.S4.kind",
        "missing",
    ),
    ("not finite", edit("mass_kg = 25.0", "mass_kg = nan"), "hook.mass_kg", "finite"),
    (  # fitted or not is the crane's configuration: never guessed
        "no word on the anemometer",
        edit("anemometer = false\n", ""),
        "sensors.anemometer",
        "missing",
    ),
    (
        "an anemometer that is a number",
        edit("anemometer = false", "anemometer = 1"),
        "sensors.anemometer",
        "must be true or false, got int 1",
    ),
    (
        "negative creep",
        edit("[gateway]", "[gateway]\ncreep_rad_s = -0.01"),
        "gateway.creep_rad_s",
        r"must be in \[0, 1\], got -0.01",
    ),
    (  # the README promises 20 % under an encoder fault: 500 % must not reach the bus
        "a share above 100 %",
        edit("[gateway]", "[gateway]\nfault_creep_pct = 500"),
        "gateway.fault_creep_pct",
        r"must be in \[0, 100\], got 500",
    ),
    (  # a zero time constant divides by zero in the low-pass
        "a zero filter time constant",
        edit("[gateway]", "[gateway]\npayload_tau_s = 0"),
        "gateway.payload_tau_s",
        r"must be in \(0, 60\], got 0",
    ),
]


def test_every_setting_has_a_range_its_default_lies_in():
    from dataclasses import fields

    from gateway.crane.params import GATEWAY_DEFAULTS, GatewaySettings

    for f in fields(GatewaySettings):
        low, high, above = f.metadata["range"]
        assert low < high, f.name
        assert (low < f.default if above else low <= f.default) and f.default <= high, f.name
    assert {f.name: f.default for f in fields(GatewaySettings)} == GATEWAY_DEFAULTS


def test_default_file_loads(params):
    assert params.k1 == 0.25 and params.k2 == 0.05
    assert params.payload_kg == 560.0
    assert len(params.supports_m) == 4
    assert set(params.support_kinds) <= {"stabiliser", "tyres"}


@pytest.mark.parametrize(("what", "text", "field", "problem"), BAD, ids=[b[0] for b in BAD])
def test_bad_parameter_files(what, text, field, problem):
    with pytest.raises(ConfigError) as info:
        parse_params(text, "crane.toml")
    message = str(info.value)
    assert message.startswith(f"crane.toml: {field}: "), message
    assert re.search(problem, message), message
    assert "\n" not in message


def test_broken_toml_names_the_line():
    with pytest.raises(ConfigError, match=r"crane\.toml: not valid TOML: .*line 3"):
        parse_params("[indicator]\nk1 = 0.25\nk2 = = 0.05\n", "crane.toml")


def test_cli_bad_config_exits_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "crane.toml"
    bad.write_text(edit("mass_kg = 25.0", "mass_kg = -25.0"))
    assert main(["evaluate", "--joints", "135,112,139.8,2.4", "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {bad}: hook.mass_kg: must be in (0, 50000] kg, got -25"]


def test_cli_missing_config_exits_2(tmp_path, capsys):
    assert main(["paper", "--config", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml" in capsys.readouterr().err


def test_load_params_by_path(tmp_path):
    path = tmp_path / "copy.toml"
    path.write_text(DEFAULT)
    assert load_params(path).source == str(path)
