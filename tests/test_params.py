"""Every kind of bad parameter file is a one-line error naming the file and the field."""

import re

import pytest

from gateway.cli import main
from gateway.errors import ConfigError
from gateway.params import default_params_path, load_params, parse_params

DEFAULT = default_params_path().read_text()


def edit(old: str, new: str) -> str:
    assert old in DEFAULT, old
    return DEFAULT.replace(old, new, 1)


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
    ("negative mass", edit("mass_kg = 25.0", "mass_kg = -25.0"), "hook.mass_kg", "> 0"),
    (
        "zero spacing",
        edit("[-1.40, -1.55], [1.40, -1.55]", "[-1.40, -1.55], [-1.40, -1.55]"),
        "supports.positions_m",
        "zero spacing",
    ),
    (
        "contour not convex",
        edit("[1.40, 1.55], [-1.40, 1.55]]", "[-1.40, 1.55], [1.40, 1.55]]"),
        "supports.positions_m",
        "convex",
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
        "negative stiffness",
        edit("stiffness_n_m = [2.0e6,", "stiffness_n_m = [-2.0e6,"),
        "supports.stiffness_n_m",
        "> 0",
    ),
    ("not finite", edit("mass_kg = 25.0", "mass_kg = nan"), "hook.mass_kg", "finite"),
    (
        "plausibility window shorter than the encoders' noise allows",
        edit("[gateway]", "[gateway]\nplausibility_window_s = 0.05"),
        "gateway.plausibility_window_s",
        "at least 10 decision periods",
    ),
    (
        "negative creep",
        edit("[gateway]", "[gateway]\ncreep_rad_s = -0.01"),
        "gateway.creep_rad_s",
        ">= 0",
    ),
]


def test_default_file_loads(params):
    assert params.k1 == 0.25 and params.k2 == 0.05
    assert params.payload_kg == 560.0
    assert len(params.supports_m) == 4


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
    assert err == [f"error: {bad}: hook.mass_kg: must be > 0, got -25.0"]


def test_cli_missing_config_exits_2(tmp_path, capsys):
    assert main(["paper", "--config", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml" in capsys.readouterr().err


def test_load_params_by_path(tmp_path):
    path = tmp_path / "copy.toml"
    path.write_text(DEFAULT)
    assert load_params(path).source == str(path)
