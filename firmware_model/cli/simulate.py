"""``crane-gateway simulate``: a recorded session from a scenario, by the bench models."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

from gateway.cli.options import add_dbc_argument, codec_from
from gateway.crane.params import load_params
from gateway.errors import ConfigError
from gateway.study.scenario import load_scenario

HELP = "a recorded session from a scenario, by the bench models"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", metavar="SCENARIO", help="scenario file (TOML)")
    parser.add_argument(
        "--out",
        required=True,
        metavar="LOG",
        help="recorded session: .log (candump -L), .asc, .blf, .trc, .csv",
    )
    parser.add_argument("--config", metavar="F", help="crane parameter file (TOML)")
    add_dbc_argument(parser)
    parser.add_argument(
        "--closed-loop",
        action="store_true",
        help="the gateway core in the loop (default: no gateway fitted, requests unlimited)",
    )
    parser.add_argument("--seed", type=int, default=0, metavar="N", help="noise seed (default 0)")
    parser.add_argument(
        "--channel", default="vcan0", metavar="C", help="channel name in the log (default vcan0)"
    )
    parser.add_argument(
        "--give-up",
        type=float,
        metavar="S",
        help="the operator gives a task up after this long without progress (default 10 s)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    from firmware_model import SimConfig, simulate
    from firmware_model.logfile import FORMATS, log_format, write_log

    if log_format(args.out) is None:
        raise ConfigError("--out", "", f"{args.out}: use one of {', '.join(FORMATS)}")
    if not args.channel or any(c.isspace() for c in args.channel):
        raise ConfigError("--channel", "", f"must be a name without spaces, got {args.channel!r}")
    config = SimConfig()
    if args.give_up is not None:
        if not (args.give_up > 0 and math.isfinite(args.give_up)):
            raise ConfigError("--give-up", "", f"must be > 0 s, got {args.give_up}")
        config = dataclasses.replace(
            config, remote=dataclasses.replace(config.remote, give_up_s=args.give_up)
        )
    params = load_params(args.config)
    scenario = load_scenario(args.scenario, params)
    database = codec_from(args).database
    result = simulate(
        scenario,
        params,
        closed_loop=args.closed_loop,
        seed=args.seed,
        config=config,
        database=database,
    )
    try:
        write_log(result.frames, args.out, channel=args.channel)
    except OSError as exc:
        raise ConfigError("--out", "", f"{args.out}: cannot write: {exc.strerror or exc}") from exc
    summary = result.summary()
    summary["out"] = str(args.out)
    if args.json:
        print(json.dumps(summary))
        return 0
    mode = "closed loop" if result.closed_loop else "open loop, no gateway fitted"
    print(
        f"{result.scenario} ({mode}, seed {result.seed}): {len(result.frames):,} frames, "
        f"{result.duration_s:.2f} s simulated in {result.wall_s:.2f} s "
        f"({result.speed_x:.0f}x real time) -> {args.out}"
    )
    wb = summary["wb_true"]
    tipped = (
        f"CoG left the contour at {result.tipped_s:.2f} s"
        if result.tipped_s is not None
        else "CoG inside the contour throughout"
    )
    print(
        f"true Wb min {wb['min']:.4f} at {wb['t_s']:.2f} s ({wb['axis']}), "
        f"cargo {result.truth_payload_kg:.0f} kg; {tipped}"
    )
    if result.closed_loop:
        stops = result.stops
        listed = ", ".join(f"{reason} at {t:.2f} s" for t, reason in stops[:5])
        more = f" (+{len(stops) - 5} more)" if len(stops) > 5 else ""
        print(
            f"gateway: {len(stops)} stop(s){': ' + listed + more if stops else ''}; "
            f"limiting {result.limit_time_s:.2f} s"
        )
    task = result.task
    if task.completed_s is not None:
        outcome = f"completed at {task.completed_s:.2f} s"
    elif task.given_up_s is not None:
        outcome = f"given up at {task.given_up_s:.2f} s, move(s) {list(task.given_up_moves)}"
    else:
        outcome = "not finished when the run ended"
    print(f"task: {outcome}; levers released {len(task.releases)} time(s)")
    return 0
