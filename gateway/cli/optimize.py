"""``crane-gateway optimize``: Wb-optimal and time-optimal move plans for a scenario."""

from __future__ import annotations

import argparse
import json
import math

from gateway.crane.joints import JOINTS, Joints, from_si
from gateway.crane.params import load_params
from gateway.crane.stability import CraneModel
from gateway.errors import ConfigError
from gateway.study.optimize import DEFAULT_BOUND, Plan, describe, optimize
from gateway.study.scenario import load_scenario

HELP = "Wb-optimal and time-optimal move plans for a scenario"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", metavar="SCENARIO", help="scenario file (TOML)")
    parser.add_argument(
        "--min-wb",
        type=float,
        default=DEFAULT_BOUND,
        metavar="WB",
        help=f"Wb_min bound for the fastest plan (default {DEFAULT_BOUND:g}: a plan that keeps "
        "it runs untouched by the gateway; the paper's task reaches at most 0.0526, "
        "its end pose)",
    )
    parser.add_argument("--config", metavar="F", help="crane parameter file (TOML)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def _plan_json(plan: Plan | None) -> dict | None:
    if plan is None:
        return None
    return {
        "moves": [
            {
                "joint": m.joint,
                "delta": from_si(m.joint, m.delta),
                "parallel": m.parallel,
            }
            for m in plan.moves
        ],
        "duration_s": plan.duration_s,
        "wb_min": plan.wb_min,
        "t_wb_min_s": plan.t_wb_min_s,
    }


def run(args: argparse.Namespace) -> int:
    if not -1.0 <= args.min_wb <= 1.0:  # nan too: Wb lies in about -0.06..1
        raise ConfigError("--min-wb", "", f"must be in [-1, 1], got {args.min_wb}")
    params = load_params(args.config)
    scenario = load_scenario(args.scenario, params)
    model = CraneModel(params)
    result = optimize(scenario, model, bound=args.min_wb)
    if args.json:
        print(
            json.dumps(
                {
                    "scenario": scenario.name,
                    "bound": result.bound,
                    "plans_searched": result.plans_searched,
                    "wb_optimal": _plan_json(result.wb_optimal),
                    "time_optimal": _plan_json(result.time_optimal),
                }
            )
        )
        return 0
    print(f"{scenario.name}: {result.plans_searched} plans searched")
    best = result.wb_optimal
    print(
        f"Wb-optimal:   Wb_min {best.wb_min:.4f} at {best.t_wb_min_s:.2f} s, "
        f"{best.duration_s:.2f} s\n  {describe(best.moves)}"
    )
    fast = result.time_optimal
    if fast is None:
        end = list(scenario.initial.as_tuple())  # every plan starts and ends here
        for move in scenario.moves:
            end[JOINTS.index(move.joint)] += move.delta
        end[0] %= 2 * math.pi
        wb_start = model.evaluate(scenario.initial, scenario.payload_kg).wb
        wb_end = model.evaluate(Joints(*end), scenario.payload_kg).wb
        print(
            f"time-optimal: no plan keeps Wb_min >= {result.bound} "
            f"(the start configuration has Wb {wb_start:.4f}, the end {wb_end:.4f})"
        )
    else:
        print(
            f"time-optimal (Wb_min >= {result.bound}): Wb_min {fast.wb_min:.4f}, "
            f"{fast.duration_s:.2f} s\n  {describe(fast.moves)}"
        )
    return 0
