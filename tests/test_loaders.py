"""Loaders never crash or hang (issue #14, "Loaders"): every malformed parameter or
scenario file, through every command that reads that kind of file, is one line on
stderr naming the file and the field, exit code 2, no traceback.

The corpus is tests/corpus/ (made by tests/corpus/make.py); a FIFO, /dev/zero, a
directory and a file over the size cap are made here. Each row: file -> the field (or,
for a file that is refused before any field is read, the words) the error must name.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest

from gateway.cli import main
from gateway.crane.params import GATEWAY_DEFAULTS, load_params
from gateway.errors import ConfigError
from gateway.study.scenario import EXPECT_KEYS, load_scenario
from gateway.tomlfile import MAX_BYTES, QUOTE_CHARS, read_toml

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / "tests" / "corpus"
GOOD_SCENARIO = ROOT / "sessions" / "encoder_fault.toml"
GOOD_LOG = ROOT / "sessions" / "encoder_fault_closed_loop.log"

#: Malformed crane parameter files: corpus name -> what the error line must name.
PARAMS: dict[str, str] = {
    "utf16.toml": "UTF-16",
    "latin1.toml": "not UTF-8 text: byte 0xfc on line 1",
    "nul_bytes.toml": "NUL byte",
    "not_toml.toml": "not valid TOML",
    "int_400_digits.toml": "truck.mass_kg: ",
    "deep_array.toml": "nested deeper than",
    "deep_table.toml": "nested deeper than",
    "mass_1e308.toml": "inner_arm.mass_kg: ",
    "cog_1e308.toml": "truck.cog_m: ",
    "stiffness_1e308.toml": "supports.S2.stiffness_n_m: ",
    "stiffness_tiny.toml": "supports.S3.stiffness_n_m: ",
    "speed_tiny.toml": "speeds.slew_deg_s: ",
    "speed_huge.toml": "speeds.telescope_m_s: ",
    "filter_tau_zero.toml": "gateway.payload_tau_s: ",
    "share_500.toml": "gateway.fault_creep_pct: ",
    "range_1e308.toml": "joints.inner_deg: ",
    "range_upside_down.toml": "joints.outer_deg: ",
    "mass_nan.toml": "hook.mass_kg: ",
    "mass_inf.toml": "base.mass_kg: ",
    "mass_negative.toml": "column.mass_kg: ",
    "long_value.toml": "supports.S1.kind: ",
    "long_list.toml": "base.cog_m: ",
    "key_newline.toml": "a\\nb: unknown key",
}
#: Malformed scenario files: name -> what the error must name. Refused by every command
#: that reads scenarios, except where SCENARIO_ONLY names the commands.
SCENARIOS: dict[str, str] = {
    "utf16.toml": "UTF-16",
    "latin1.toml": "not UTF-8 text",
    "not_toml.toml": "not valid TOML",
    "int_400_digits.toml": "initial.slew: ",
    "deep_array.toml": "nested deeper than",
    "deep_table.toml": "nested deeper than",
    "outer_250.toml": "initial.outer: 250 deg outside the crane's range 9.90..182.50 deg",
    "telescope_20.toml": "initial.telescope: ",
    "inner_nan.toml": "initial.inner: ",
    "move_beyond_stops.toml": "move[0].delta: drives outer to 199.8 deg, beyond its end stops",
    "move_1e9.toml": "move[1].delta: ",
    "payload_1e308.toml": "payload_kg: ",
    "speed_tiny.toml": "speeds.slew: ",
    "expect_unknown.toml": "expect.colour: unknown key",
    "expect_out_of_range.toml": "expect.stop_within_ms: ",
    "fault_at_1e308.toml": "fault[0].at_s: ",
    "truth_wind_1e308.toml": "truth.wind_m_s: ",
    "long_name.toml": "name: ",
    "net_zero.toml": "move: the moves net to zero",
    "moves_101.toml": "move: at most 100 of them, got 101",
    "task_hours.toml": "move: the moves take 4,441 s at the drive speeds",
}
SCENARIO_ONLY = {"net_zero.toml": ("optimize",)}  # an out-and-back task simulates fine
#: Made at test time: not files git can hold.
SPECIAL = {
    "fifo": "is a FIFO, not a regular file",
    "dev_zero": "is a device, not a regular file",
    "directory": "is a directory, not a regular file",
    "oversized": f"larger than {MAX_BYTES:,} bytes",
}


def _special(kind: str, tmp_path: Path) -> Path:
    if kind == "fifo":
        path = tmp_path / "fifo.toml"
        os.mkfifo(path)  # nobody writes: a plain open() would wait for ever
        return path
    if kind == "dev_zero":
        return Path("/dev/zero")  # endless: read() would fill the memory
    if kind == "directory":
        return tmp_path
    path = tmp_path / "big.toml"
    with path.open("wb") as f:
        f.truncate(MAX_BYTES + 1)  # sparse: no disk spent
    return path


def _param_commands(config: Path, tmp: Path) -> dict[str, list[str]]:
    """Every command that reads a crane parameter file, with good other inputs."""
    c = ["--config", str(config)]
    bus = ["--interface", "virtual", "--channel", "loaders-nobody"]
    return {
        "evaluate": ["evaluate", "--joints", "135,112,139.8,2.4", *c],
        "paper": ["paper", *c],
        "optimize": ["optimize", str(GOOD_SCENARIO), *c],
        "analyze": ["analyze", str(GOOD_LOG), *c],
        "simulate": ["simulate", str(GOOD_SCENARIO), "--out", str(tmp / "o.log"), *c],
        "bench": ["bench", str(GOOD_SCENARIO), *bus, "--max-s", "0.5", *c],
        "monitor": ["monitor", str(GOOD_LOG), *c],
        "run": ["run", *bus, "--duration", "0", *c],
        "fleet": ["fleet", str(GOOD_LOG), "--out", str(tmp / "fleet"), *c],
    }


def _scenario_commands(scenario: Path, tmp: Path) -> dict[str, list[str]]:
    """Every command that reads a scenario file."""
    bus = ["--interface", "virtual", "--channel", "loaders-nobody"]
    return {
        "simulate": ["simulate", str(scenario), "--out", str(tmp / "o.log")],
        "bench": ["bench", str(scenario), *bus, "--max-s", "0.5"],
        "optimize": ["optimize", str(scenario)],
    }


def _refused(argv: list[str], capsys, path: Path, expected: str) -> None:
    code = main(argv)
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert code == 2, (argv, captured.out[-300:], captured.err[-300:])
    assert "Traceback" not in captured.err
    assert len(lines) == 1, lines
    line = lines[0]
    assert line.startswith(f"error: {path}: "), line
    assert expected in line, line
    assert captured.out == ""  # nothing half done
    # the offending value is quoted, not spilled: file, field, problem and <= 80 chars
    assert len(line) <= len(f"error: {path}: ") + 120 + 2 + 240, len(line)


PARAM_CASES = [(name, PARAMS[name]) for name in PARAMS] + [
    (f"<{kind}>", words) for kind, words in SPECIAL.items()
]
SCENARIO_CASES = [(name, SCENARIOS[name]) for name in SCENARIOS] + [
    (f"<{kind}>", words) for kind, words in SPECIAL.items()
]


def _path(name: str, folder: str, tmp_path: Path) -> Path:
    if name.startswith("<"):
        return _special(name.strip("<>"), tmp_path)
    return CORPUS / folder / name


def test_the_corpus_is_what_the_tables_say():
    assert sorted(p.name for p in (CORPUS / "params").glob("*.toml")) == sorted(PARAMS)
    assert sorted(p.name for p in (CORPUS / "scenarios").glob("*.toml")) == sorted(SCENARIOS)
    for folder in ("params", "scenarios"):
        for path in (CORPUS / folder).glob("*.toml"):
            assert path.stat().st_size < 20_000, path  # small files


def test_the_corpus_is_remade_by_its_script():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_corpus", CORPUS / "make.py")
    make = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make)
    for folder, files in (("params", make.params_files()), ("scenarios", make.scenario_files())):
        for name, data in files.items():
            assert (CORPUS / folder / name).read_bytes() == data, name


@pytest.mark.parametrize(("name", "expected"), PARAM_CASES, ids=[c[0] for c in PARAM_CASES])
def test_bad_parameter_file_in_every_command(name, expected, tmp_path, capsys):
    path = _path(name, "params", tmp_path)
    for command, argv in _param_commands(path, tmp_path).items():
        _refused(argv, capsys, path, expected)
        assert not (tmp_path / "o.log").exists(), command
        assert not (tmp_path / "fleet").exists(), command


@pytest.mark.parametrize(("name", "expected"), SCENARIO_CASES, ids=[c[0] for c in SCENARIO_CASES])
def test_bad_scenario_file_in_every_command(name, expected, tmp_path, capsys):
    path = _path(name, "scenarios", tmp_path)
    for command, argv in _scenario_commands(path, tmp_path).items():
        if command not in SCENARIO_ONLY.get(name, (command,)):
            continue
        _refused(argv, capsys, path, expected)
        assert not (tmp_path / "o.log").exists(), command


def test_a_refused_file_is_not_the_loaders_fault():
    """The corpus files are one edit away from good ones: the edit is what is refused."""
    assert load_params(CORPUS.parent.parent / "gateway" / "data" / "hiab_xs111.toml")
    base = read_toml(CORPUS / "params" / "mass_1e308.toml")
    base["inner_arm"]["mass_kg"] = 260.0
    from gateway.crane.params import check_params

    assert check_params(base, "x.toml").inner_arm.mass_kg == 260.0
    scenario = read_toml(CORPUS / "scenarios" / "outer_250.toml")
    scenario["initial"]["outer"] = 139.8
    from gateway.study.scenario import check_scenario

    assert check_scenario(scenario, "s.toml", params=load_params()).initial.outer == (
        pytest.approx(math.radians(139.8))
    )


def test_out_and_back_is_a_task_for_simulate(tmp_path, capsys):
    """Moves that net to zero are no task for optimize, but a fine one to simulate."""
    out = tmp_path / "o.log"
    argv = ["simulate", str(CORPUS / "scenarios" / "net_zero.toml"), "--out", str(out)]
    assert main([*argv, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["out"] == str(out)


def test_a_pose_beyond_another_cranes_range(tmp_path):
    """The crane's ranges, not fixed numbers, decide: a crane whose outer arm stops at
    150 deg refuses a start at 160 deg that the shipped crane takes."""
    text = (ROOT / "gateway" / "data" / "hiab_xs111.toml").read_text(encoding="utf-8")
    short = tmp_path / "short.toml"
    short.write_text(text.replace("outer_deg = [9.9, 182.5]", "outer_deg = [9.9, 150.0]"))
    scenario = tmp_path / "s.toml"
    scenario.write_text(
        GOOD_SCENARIO.read_text(encoding="utf-8").replace("outer = 139.8", "outer = 145.0")
    )
    assert load_scenario(scenario, load_params()).initial.outer == pytest.approx(
        math.radians(145.0)
    )
    with pytest.raises(ConfigError, match=r"move\[0\]\.delta: drives outer to 152.2 deg"):
        load_scenario(scenario, load_params(short))


def test_every_gateway_setting_is_held_to_its_range(tmp_path):
    """Each [gateway] setting: just above its range is refused naming it (a share of
    500 %, a time of 1e308 s); its default is taken."""
    from dataclasses import fields

    from gateway.crane.params import GatewaySettings, check_params

    shipped = read_toml(ROOT / "gateway" / "data" / "hiab_xs111.toml")

    def with_setting(name: str, value: float) -> dict:
        raw = {k: dict(v) if isinstance(v, dict) else v for k, v in shipped.items()}
        raw["gateway"] = {**raw.get("gateway", {}), name: value}
        return raw

    for f in fields(GatewaySettings):
        low, high, _ = f.metadata["range"]
        assert math.isfinite(low) and math.isfinite(high), f.name
        for bad in (high * 1.5 + 1.0, low - 1.0, 1e308, math.nan):
            with pytest.raises(ConfigError, match=rf"gateway\.{f.name}: "):
                check_params(with_setting(f.name, bad), "c.toml")
        ok = check_params(with_setting(f.name, GATEWAY_DEFAULTS[f.name]), "c.toml")
        assert getattr(ok.gateway, f.name) == GATEWAY_DEFAULTS[f.name]


def test_expect_keys_are_the_bench_verdicts():
    """Every key the loader lets through is one the bench's verdict reads."""
    source = (ROOT / "firmware_model" / "live.py").read_text(encoding="utf-8")
    for key in EXPECT_KEYS:
        assert f'"{key}"' in source, key


@pytest.mark.parametrize(
    ("joints", "field"),
    [
        ("nan,112,139.8,2.4", "slew"),
        ("135,nan,139.8,2.4", "inner"),
        ("135,112,inf,2.4", "outer"),
        ("135,112,139.8,1e400", "telescope"),
        ("135,112,250,2.4", "outer"),
        ("135,112,139.8,20", "telescope"),
        ("135,112,139.8", ""),
    ],
)
def test_evaluate_bad_joints(joints, field, capsys):
    assert main(["evaluate", "--joints", joints]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: --joints: {field}"), err


def test_evaluate_negative_first_value_without_equals(capsys):
    assert main(["evaluate", "--joints", "-10,112,139.8,2.4", "--json"]) == 0
    negative = json.loads(capsys.readouterr().out)
    assert main(["evaluate", "--joints", "350,112,139.8,2.4", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["wb"] == pytest.approx(negative["wb"])


@pytest.mark.parametrize(
    ("joints", "payload", "state", "words"),
    [
        ("135,112,139.8,2.4", 560, "stable", "stable: CoG "),
        ("180,150,150,11", 9000, "tips_over", "TIPS OVER about k2: supports S1, S4 lifted"),
        ("90,100,100,11", 3000, "tips_over", "TIPS OVER about k1: supports S3, S4 lifted"),
    ],
)
def test_evaluate_says_when_it_tips(joints, payload, state, words, capsys):
    argv = ["evaluate", "--joints", joints, "--payload", str(payload)]
    assert main([*argv, "--json"]) == 0
    tip = json.loads(capsys.readouterr().out)["tipping"]
    assert tip["state"] == state and tip["text"].startswith(words), tip
    if state == "tips_over":
        assert tip["cog_outside_m"] > 0 and "m outside the contour" in tip["text"]
    else:
        assert tip["cog_outside_m"] is None and tip["lifted_supports"] == []
    assert main(argv) == 0
    assert capsys.readouterr().out.splitlines()[-1] == tip["text"]


def test_quote_cuts_long_values():
    from gateway.tomlfile import quote

    assert len(quote("x" * 5000)) == QUOTE_CHARS
    assert quote(10**400) == "an integer of 401 digits"
    assert len(quote(list(range(100_000)))) == QUOTE_CHARS
