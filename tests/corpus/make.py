"""Writes the malformed-file corpus beside it: ``python tests/corpus/make.py``.

Each file is one kind of bad input (issue #14, "Loaders"): its name says which, and
tests/test_loaders.py holds the field each must be refused for. The parameter files are
the shipped crane's file without its comments and with one thing broken, so that the
loader gets as far as the broken field. A FIFO, /dev/zero, a directory and a file over
the size cap are made by the test itself (git holds none of them).
"""

from __future__ import annotations

import re
from pathlib import Path

HERE = Path(__file__).resolve().parent
SHIPPED = HERE.parents[1] / "gateway" / "data" / "hiab_xs111.toml"


def _plain_params() -> str:
    lines = []
    for line in SHIPPED.read_text(encoding="utf-8").splitlines():
        line = re.sub(r"\s*#.*$", "", line)
        if line.strip():
            lines.append(line)
    return "\n".join(lines) + "\n"


PARAMS = _plain_params()
SCENARIO = """name = "corpus"
payload_kg = 560.0
[initial]
slew = 135.0
inner = 112.0
outer = 139.8
telescope = 2.4
[[move]]
joint = "outer"
delta = 7.2
[[move]]
joint = "slew"
delta = -60.0
"""


def _edit(text: str, table: str, key: str, value: str) -> str:
    """``text`` with ``key`` of ``[table]`` set to ``value`` (added if it is not there)."""
    head = f"[{table}]\n"
    if head not in text:
        return text + f"{head}{key} = {value}\n"
    start = text.index(head) + len(head)
    end = text.find("\n[", start)
    end = len(text) if end < 0 else end + 1
    body = text[start:end]
    pattern = re.compile(rf"^{re.escape(key)} = .*$", re.M)
    body = (
        pattern.sub(f"{key} = {value}", body)
        if pattern.search(body)
        else (body + f"{key} = {value}\n")
    )
    return text[:start] + body + text[end:]


DIGITS_400 = "9" * 400
DEEP_ARRAY = "[" * 5000 + "]" * 5000
DEEP_TABLE = ".".join(["a"] * 5000)
LONG = "x" * 5000


def params_files() -> dict[str, bytes]:
    p = PARAMS
    text = {
        "utf16.toml": None,
        "latin1.toml": None,
        "nul_bytes.toml": None,
        "int_400_digits.toml": _edit(p, "truck", "mass_kg", DIGITS_400),
        "deep_array.toml": p + f"deep = {DEEP_ARRAY}\n",
        "deep_table.toml": p + f"[{DEEP_TABLE}]\nx = 1\n",
        "mass_1e308.toml": _edit(p, "inner_arm", "mass_kg", "1e308"),
        "cog_1e308.toml": _edit(p, "truck", "cog_m", "[1e308, 1.1, -0.08]"),
        "stiffness_1e308.toml": _edit(p, "supports.S2", "stiffness_n_m", "1e308"),
        "stiffness_tiny.toml": _edit(p, "supports.S3", "stiffness_n_m", "1e-300"),
        "speed_tiny.toml": _edit(p, "speeds", "slew_deg_s", "1e-300"),
        "speed_huge.toml": _edit(p, "speeds", "telescope_m_s", "1e308"),
        "filter_tau_zero.toml": _edit(p, "gateway", "payload_tau_s", "0"),
        "share_500.toml": _edit(p, "gateway", "fault_creep_pct", "500"),
        "range_1e308.toml": _edit(p, "joints", "inner_deg", "[-1e308, 1e308]"),
        "range_upside_down.toml": _edit(p, "joints", "outer_deg", "[182.5, 9.9]"),
        "mass_nan.toml": _edit(p, "hook", "mass_kg", "nan"),
        "mass_inf.toml": _edit(p, "base", "mass_kg", "inf"),
        "mass_negative.toml": _edit(p, "column", "mass_kg", "-260.0"),
        "long_value.toml": _edit(p, "supports.S1", "kind", f'"{LONG}"'),
        "long_list.toml": _edit(p, "base", "cog_m", "[" + ", ".join(["1.0"] * 3000) + "]"),
        "key_newline.toml": '"a\\nb" = 1\n' + p,
        "not_toml.toml": p + "k2 = = 0.05\n",
    }
    out = {name: t.encode("utf-8") for name, t in text.items() if t is not None}
    out["utf16.toml"] = p.encode("utf-16")
    out["latin1.toml"] = ("# Kran f\u00fcr den LKW\n" + p).encode("latin-1")
    out["nul_bytes.toml"] = p.encode("utf-8") + b"\x00\x00\x00"
    return out


def scenario_files() -> dict[str, bytes]:
    s = SCENARIO
    text = {
        "int_400_digits.toml": s.replace("slew = 135.0", f"slew = {DIGITS_400}"),
        "deep_array.toml": s.replace('name = "corpus"', f"name = {DEEP_ARRAY}"),
        "deep_table.toml": s + f"[{DEEP_TABLE}]\nx = 1\n",
        "outer_250.toml": s.replace("outer = 139.8", "outer = 250.0"),
        "telescope_20.toml": s.replace("telescope = 2.4", "telescope = 20.0"),
        "inner_nan.toml": s.replace("inner = 112.0", "inner = nan"),
        "move_beyond_stops.toml": s.replace("delta = 7.2", "delta = 60.0"),
        "move_1e9.toml": s.replace("delta = -60.0", "delta = 1e9"),
        "payload_1e308.toml": s.replace("payload_kg = 560.0", "payload_kg = 1e308"),
        "speed_tiny.toml": s
        + "[speeds]\nslew = 1e-300\ninner = 2.5\nouter = 5.0\ntelescope = 0.3\n",
        "expect_unknown.toml": s + "[expect]\nwb_min_above = 0.0\ncolour = 3.0\n",
        "expect_out_of_range.toml": s + "[expect]\nstop_within_ms = -5.0\n",
        "fault_at_1e308.toml": s
        + '[[fault]]\nat_s = 1e308\nmessage = "InnerBoomEncoder"\nkind = "bad_crc"\n',
        "truth_wind_1e308.toml": s + "[truth]\nwind_m_s = 1e308\n",
        "long_name.toml": s.replace('name = "corpus"', f'name = "{LONG}"'),
        "net_zero.toml": s
        + '[[move]]\njoint = "slew"\ndelta = 60.0\n[[move]]\njoint = "outer"\ndelta = -7.2\n',
        "not_toml.toml": s + "[initial\n",
        "moves_101.toml": s + '[[move]]\njoint = "slew"\ndelta = 1.0\n' * 99,
        "task_hours.toml": s
        + "[speeds]\nslew = 0.5\ninner = 2.5\nouter = 5.0\ntelescope = 0.3\n"
        + '[[move]]\njoint = "slew"\ndelta = 720.0\n' * 3,
    }
    out = {name: t.encode("utf-8") for name, t in text.items()}
    out["utf16.toml"] = s.encode("utf-16")
    out["latin1.toml"] = ("# Drehung \u00fcber das Fahrerhaus\n" + s).encode("latin-1")
    return out


def main() -> None:
    for folder, files in (("params", params_files()), ("scenarios", scenario_files())):
        (HERE / folder).mkdir(exist_ok=True)
        for old in (HERE / folder).glob("*.toml"):
            old.unlink()
        for name, data in files.items():
            (HERE / folder / name).write_bytes(data)


if __name__ == "__main__":
    main()
