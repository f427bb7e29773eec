"""The README's tables of sessions, made by the commands they quote.

    python tools/readme_tables.py           print the tables
    python tools/readme_tables.py --write   put them into README.md (between the markers)
    python tools/readme_tables.py --check   exit 1 if README.md says anything else

Each table sits between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` in README.md;
``tests/test_sessions.py`` runs ``--check``, so a number in those tables is what the tools
print today, not what they printed once.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import sys
import tempfile
from pathlib import Path

from gateway.cli import main as crane_gateway

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

#: The shipped sessions: file, the simulate arguments that make it (README's commands),
#: and what happens in it, in words.
SESSIONS = (
    (
        "slew_overload_open_loop.log",
        "sessions/slew_overload.toml",
        [],
        "variant III's slew (135 -> 25 deg) with 600 kg where 560 kg were meant, no gateway",
    ),
    (
        "slew_overload_closed_loop.log",
        "sessions/slew_overload.toml",
        ["--closed-loop", "--give-up", "3"],
        "the same with the gateway in the loop",
    ),
    (
        "encoder_fault_closed_loop.log",
        "sessions/encoder_fault.toml",
        ["--closed-loop", "--give-up", "3"],
        "the inner-arm encoder sends bad CRCs from 3.0 s",
    ),
    (
        "variant_iii_open_loop.blf",
        "gateway/data/scenarios/variant_iii.toml",
        [],
        "the paper's variant III (BLF)",
    ),
)
VARIANTS = ("i", "ii", "iii")


def _json(argv: list[str]) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = crane_gateway([*argv, "--json"])
    if code != 0:
        raise SystemExit(f"crane-gateway {' '.join(argv)}: exit {code}")
    return json.loads(out.getvalue())


def _simulate(scenario: str, options: list[str], out: Path) -> dict:
    return _json(["simulate", str(ROOT / scenario), "--out", str(out), *options])


def _events(items: list[dict], label: str) -> str:
    return ", ".join(f"{e[label]} {e['t_s']:.2f} s" for e in items) or "none"


def _true_wb(sim: dict) -> str:
    wb = sim["wb_true"]
    tipped = "" if sim["tipped_s"] is None else f"; CoG out at {sim['tipped_s']:.2f} s"
    return f"{wb['min']:+.4f} at {wb['t_s']:.2f} s{tipped}"


def _task(sim: dict) -> str:
    task = sim["task"]
    if task["completed_s"] is not None:
        return f"done at {task['completed_s']:.2f} s"
    return f"given up at {task['given_up_s']:.2f} s"


def sessions_table(tmp: Path) -> str:
    rows = [
        "| session | `simulate` | what happens | `simulate`: true Wb min, task | "
        "`analyze`: Wb min model / measured / fused, stops, faults, limited |",
        "|---|---|---|---|---|",
    ]
    for name, scenario, options, words in SESSIONS:
        sim = _simulate(scenario, options, tmp / name)
        found = _json(["analyze", str(ROOT / "sessions" / name)])
        wb = found["wb"]
        minima = " / ".join(f"{wb[c]['min']:+.4f}" for c in ("model", "measured", "fused"))
        stops = "stops: " + _events(found["stops"], "reason")
        if not sim["closed_loop"] and found["stops"]:
            stops = "would have stopped: " + _events(found["stops"], "reason")
        faults = ", ".join(f"{f['message']} {f['kind']} {f['t_s']:.2f} s" for f in found["faults"])
        made = " ".join([Path(scenario).name, *options])
        rows.append(
            f"| `{name}` | `{made}` | {words} | {_true_wb(sim)}; {_task(sim)} | "
            f"{minima} (fused at {wb['fused']['t_s']:.2f} s); {stops}; "
            f"faults: {faults or 'none'}; limited {found['limit_time_s']:.2f} s |"
        )
    return "\n".join(rows)


def variants_table(tmp: Path) -> str:
    rows = [
        "| variant | open loop: true Wb min, task | closed loop: true Wb min, task | "
        "closed loop: stops, LIMITING |",
        "|---|---|---|---|",
    ]
    for v in VARIANTS:
        scenario = f"gateway/data/scenarios/variant_{v}.toml"
        free = _simulate(scenario, [], tmp / f"{v}_open.log")
        held = _simulate(scenario, ["--closed-loop"], tmp / f"{v}_closed.log")
        stops = _events(held["stops"], "reason")
        rows.append(
            f"| {v.upper()} | {_true_wb(free)}; {_task(free)} | {_true_wb(held)}; "
            f"{_task(held)} | {stops}; {held['limit_time_s']:.2f} s |"
        )
    return "\n".join(rows)


TABLES = {"sessions": sessions_table, "variants": variants_table}


def tables() -> dict[str, str]:
    with tempfile.TemporaryDirectory() as tmp:
        return {name: make(Path(tmp)) for name, make in TABLES.items()}


def _block(name: str) -> re.Pattern[str]:
    return re.compile(rf"(<!-- {name}:begin -->\n)(.*?)(<!-- {name}:end -->)", re.S)


def differences(text: str, made: dict[str, str]) -> list[str]:
    """The tables whose README text is not what the tools print now."""
    wrong = []
    for name, table in made.items():
        found = _block(name).search(text)
        if found is None or found.group(2) != table + "\n":
            wrong.append(name)
    return wrong


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write", action="store_true", help="update README.md")
    group.add_argument("--check", action="store_true", help="exit 1 if README.md differs")
    args = parser.parse_args()
    made = tables()
    text = README.read_text(encoding="utf-8")
    if args.write:
        for name, table in made.items():
            if not _block(name).search(text):
                raise SystemExit(f"README.md: no <!-- {name}:begin/end --> markers")
            text = _block(name).sub(lambda m, t=table: m.group(1) + t + "\n" + m.group(3), text)
        README.write_text(text, encoding="utf-8")
        return 0
    if args.check:
        wrong = differences(text, made)
        for name in wrong:
            print(f"README.md: the {name} table is not what the tools print now", file=sys.stderr)
        return 1 if wrong else 0
    print("\n\n".join(made.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
