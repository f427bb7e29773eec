"""``crane-gateway paper``: the three variants of Table 1, findings and Figs. 5 to 8."""

from __future__ import annotations

import argparse
import json

from gateway.crane.params import load_params
from gateway.crane.stability import CraneModel
from gateway.study.paper import compare, format_table, load_variants, reproduce
from gateway.study.scenario import check_reach

HELP = "the paper's three handling variants: table of findings and figures"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plot", metavar="DIR", help="write the figures as PNG into DIR")
    parser.add_argument("--config", metavar="F", help="crane parameter file (TOML)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    model = CraneModel(load_params(args.config))
    for scenario in load_variants().values():  # a crane whose joints cannot hold the task
        check_reach(scenario, model.params)
    trajectories, findings = reproduce(model)
    figures = []
    if args.plot:
        from gateway.study.figures import paper_figures  # matplotlib only when asked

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
    print("\npaper reports (sec. 5, Figs. 5-8)                 reproduced")
    for reported, ours, holds in compare(findings):
        print(f"  {reported:48s} {'' if holds else 'NOT MET: '}{ours}")
    for path in figures:
        print(f"figure: {path}")
    return 0
