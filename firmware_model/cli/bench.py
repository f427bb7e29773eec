"""``crane-gateway bench``: the bench nodes in real time on a live bus against a gateway
running elsewhere (another process, or real hardware); PASS exits 0, FAIL exits 1."""

from __future__ import annotations

import argparse
import json
import math

from gateway.cli.options import add_dbc_argument, codec_from
from gateway.crane.params import load_params
from gateway.errors import ConfigError
from gateway.shell.bus import add_bus_arguments, bus_config, open_bus
from gateway.study.scenario import load_scenario

HELP = "the bench nodes in real time on a live bus against a gateway"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", metavar="SCENARIO", help="scenario file (TOML)")
    add_bus_arguments(parser)
    parser.add_argument("--config", metavar="F", help="crane parameter file (TOML)")
    add_dbc_argument(parser)
    parser.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    parser.add_argument(
        "--max-s",
        type=float,
        default=120.0,
        metavar="S",
        help="give the whole run up after this long (default 120 s)",
    )
    parser.add_argument(
        "--limits-gap-ms",
        type=float,
        metavar="MS",
        help="FAIL when the gateway's GatewayLimits stay away longer than this (default: the "
        "valve controller's watchdog, 50 ms; a gateway sharing the bench's CPU may need more)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    from firmware_model.live import run_live  # the bench models only where they run

    gap_s = None
    if args.limits_gap_ms is not None:
        if not 0.0 < args.limits_gap_ms <= 600_000.0:  # nan too
            raise ConfigError(
                "--limits-gap-ms", "", f"must be in (0, 600000] ms, got {args.limits_gap_ms}"
            )
        gap_s = args.limits_gap_ms / 1e3
    if not 0.0 < args.max_s <= 36_000.0:
        raise ConfigError("--max-s", "", f"must be in (0, 36000] s, got {args.max_s}")
    params = load_params(args.config)
    scenario = load_scenario(args.scenario, params)
    database = codec_from(args).database
    bus = open_bus(**bus_config(args))
    try:
        result = run_live(
            scenario,
            params,
            bus,
            seed=args.seed,
            max_s=args.max_s,
            limits_gap_s=gap_s,
            database=database,
        )
    finally:
        bus.shutdown()
    # the remote starts the task 1 s after the nodes; faults are timed on the same clock
    first_fault = min((f.at_s for f in scenario.faults), default=None)
    passed, reasons = result.verdict(scenario, first_fault)
    gap = result.limits_gap_s()
    if args.json:
        print(
            json.dumps(
                {
                    "verdict": "PASS" if passed else "FAIL",
                    "reasons": reasons,
                    "wb_true_min": result.wb_min,
                    "stops_s": result.stops_s,
                    "task_completed_s": result.task.completed_s,
                    "frames_sent": result.frames_sent,
                    "frames_received": result.frames_received,
                    "duration_s": result.duration_s,
                    "worst_late_s": result.late_s,
                    "limits_received": len(result.limits_s),
                    "limits_bad_e2e": result.limits_bad,
                    "limits_worst_gap_s": gap if math.isfinite(gap) else None,
                    "stop_reasons": result.stop_reasons,
                }
            )
        )
    else:
        print(
            f"{scenario.name}: {result.duration_s:.1f} s, {result.frames_sent:,} frames sent, "
            f"{result.frames_received:,} received ({len(result.limits_s):,} valid "
            f"GatewayLimits); true Wb min {result.wb_min:.4f}; "
            f"stops at " + (", ".join(f"{t:.2f} s" for t in result.stops_s) or "none")
        )
        print("PASS" if passed else "FAIL: " + "; ".join(reasons))
    return 0 if passed else 1
