"""``crane-gateway paper``: the three variants of Table 1, findings and Figs. 5 to 8."""

from __future__ import annotations

import argparse
import json

from gateway.paper import REPORTED, format_table, reproduce
from gateway.params import load_params
from gateway.stability import CraneModel


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plot", metavar="DIR", help="write the figures as PNG into DIR")
    parser.add_argument("--config", metavar="F", help="crane parameter file (TOML)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    model = CraneModel(load_params(args.config))
    trajectories, findings = reproduce(model)
    figures = []
    if args.plot:
        from gateway.figures import paper_figures  # matplotlib only when asked

        figures = [str(p) for p in paper_figures(model, trajectories, findings, args.plot)]
    if args.json:
        print(
            json.dumps(
                {"variants": {n: f.as_json() for n, f in findings.items()}, "figures": figures}
            )
        )
        return 0
    print("Kacalak, Budniak & Majewski (2018), Table 1: three variants of the handling task")
    print(f"crane: {model.params.source}\n")
    print(format_table(findings))
    iii = findings["III"]
    worst = min(findings, key=lambda n: findings[n].wb_min)
    print("\npaper reports                      reproduced")
    print(
        f"  {REPORTED['stable']:32s} "
        f"{'yes' if all(f.wb_min > 0 for f in findings.values()) else 'NO'}: "
        + ", ".join(f"{n} {f.wb_min:.3f}" for n, f in findings.items())
    )
    print(f"  worst variant {REPORTED['worst']:18s} {worst}")
    print(f"  III Wb_min {REPORTED['wb_min_iii']:<21} {iii.wb_min:.4f}")
    lo, hi = REPORTED["t_wb_min_iii_s"]
    print(f"  III minimum at {lo:.0f}-{hi:.0f} s{'':14s} {iii.t_wb_min_s:.2f} s")
    print(
        f"  CoG to S1S4 {REPORTED['cog_s1s4_distance_m']} m{'':16s} {iii.cog_s1s4_distance_m:.3f} m"
    )
    print(
        f"  {REPORTED['axis_change']:32s} "
        + "; ".join(
            f"{n}: "
            + ", ".join(
                f"k{a + 1}->k{b + 1}"
                for t, a, b in f.axis_changes
                if f.slew_s[0] <= t <= f.slew_s[1]
            )
            for n, f in findings.items()
        )
    )
    for path in figures:
        print(f"figure: {path}")
    return 0
