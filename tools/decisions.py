"""Digests of every decision the core takes over recorded sessions: ``python
tools/decisions.py [LOG ...]`` (default: every session under sessions/) prints one line
per log, ``sha256 decisions name``.

Two trees or two builds (pure Python and compiled) that print the same lines took the same
decisions to the bit: time, mode, the eight limits, the stop, every status value (floats
by their hex), the latched faults and the events. ``--dump`` prints the decisions
themselves, one per line, to find where two runs part.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import sys
from pathlib import Path

from gateway.core.latches import Decision
from gateway.crane.params import load_params
from gateway.crane.stability import CraneModel
from gateway.shell.analysis import analyze_log

SESSIONS = Path(__file__).resolve().parents[1] / "sessions"


def _number(value: float) -> str:
    return "nan" if math.isnan(value) else float(value).hex()


def line(d: Decision) -> str:
    """One decision as text, exact: what the digest is taken over."""
    s = d.status
    status = [s.wb_model, s.wb_measured, s.wb_fused, s.min_reaction_n, s.cog_x_m, s.cog_z_m]
    return " ".join(
        [
            _number(d.t_s),
            d.mode.name,
            ",".join(_number(p) for p in d.limits.percentages()),
            d.stop.reason.name if d.stop is not None else "-",
            ",".join(_number(v) for v in status),
            str(s.tip_axis),
            _number(s.payload_kg),
            ",".join(sorted(f"{f.message}:{f.kind.name}" for f in d.faults)),
            ";".join(f"{_number(e.t_s)}:{e.kind.value}:{e.detail}" for e in d.events),
            _number(d.wb_ahead),
        ]
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="*", type=Path, help="default: sessions/*.log, *.blf")
    parser.add_argument("--dump", action="store_true", help="every decision, one per line")
    args = parser.parse_args()
    logs = args.logs or sorted(p for p in SESSIONS.iterdir() if p.suffix in (".log", ".blf"))
    model = CraneModel(load_params())
    for log in logs:
        lines: list[str] = []
        analyze_log(log, model, on_decision=lambda d, out=lines: out.append(line(d)))
        if args.dump:
            print("\n".join(f"{log.name} {text}" for text in lines))
        digest = hashlib.sha256("\n".join(lines).encode()).hexdigest()
        print(f"{digest} {len(lines)} {log.name}", file=sys.stderr if args.dump else sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
