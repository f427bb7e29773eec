"""``crane-gateway analyze``: the gateway core over a recorded session, no bus."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from gateway.cli.options import add_dbc_argument, codec_from
from gateway.cli.progress import progress
from gateway.crane.params import load_params
from gateway.crane.stability import CraneModel
from gateway.network.codec import DEFAULT_DBC
from gateway.shell.analysis import Analysis, analyze_log

HELP = "the gateway core over a recorded session, no bus"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "log",
        metavar="LOG",
        help="recorded session (.log, .asc, .blf, .trc); - reads candump -L from stdin",
    )
    parser.add_argument("--config", metavar="F", help="crane parameter file (TOML)")
    add_dbc_argument(parser)
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--plot", metavar="DIR", help="write the figures as PNG into DIR")


def _bar(args: argparse.Namespace) -> bool:
    """A progress bar in a terminal, never over JSON."""
    return sys.stderr.isatty() and not args.json


def _fmt(value: float, unit: str = "") -> str:
    return "-" if value is None or math.isnan(value) else f"{value:.4f}{unit}"


def run(args: argparse.Namespace) -> int:
    model = CraneModel(load_params(args.config))
    codec = codec_from(args)
    with progress(f"analysing {Path(args.log).name}", None, "frames", show=_bar(args)) as update:
        result = analyze_log(args.log, model, codec=codec, on_frame=lambda n: n % 5000 or update(n))
    figures = []
    if args.plot:
        from gateway.study.figures import analysis_figures

        figures = [str(p) for p in analysis_figures(result, model, args.plot, log=args.log)]
    if args.json:
        out = result.as_json()
        out["figures"] = figures
        print(json.dumps(out))
        return 0
    print(
        f"{args.log}: {result.frames:,} frames ({result.own_frames:,} of the gateway's own "
        f"skipped), {result.duration_s:.2f} s"
    )
    for line in warnings(result, Path(args.dbc or DEFAULT_DBC.name).name):
        print(line)
    for series, label in (
        ("wb_model", "model"),
        ("wb_measured", "measured"),
        ("wb_fused", "fused"),
    ):
        value, t = result.minimum(series)
        print(f"Wb {label:9s} min {_fmt(value)} at {_fmt(t, ' s')}")
    print(
        f"limited {result.limit_time_s:.2f} s; stops: "
        + (", ".join(f"{reason} at {t:.2f} s" for t, reason in result.stops) or "none")
    )
    print("faults: " + (", ".join(f"{m} {k} at {t:.2f} s" for t, m, k in result.faults) or "none"))
    print("rejected frames: none" if not result.rejected else "rejected frames:")
    for line in rejected_lines(result):
        print(f"  {line}")
    for path in figures:
        print(f"figure: {path}")
    return 0


def warnings(result: Analysis, dbc_name: str = DEFAULT_DBC.name) -> list[str]:
    """What was wrong with the log itself, a line each."""
    out = []
    d = result.damage
    if result.broke:
        out.append(f"warning: the log broke {result.broke}; analysed up to there")
    if d.skipped:
        out.append(f"warning: {d.skipped:,} unreadable lines skipped (the first {d.first_skipped})")
    if d.jump_count:
        first = d.jumps[0]
        out.append(
            f"warning: {d.jump_count:,} timestamp jumps (the first a {first['kind']} jump "
            f"of {first.get('jump_s')} s after {first['t_s']:.2f} s "
            f"at frame {first['frame']:,}); the analysis went on from each"
        )
    if result.ignored_frames:
        out.append(f"note: {result.ignored_frames:,} remote or error frames ignored")
    data = result.frames - result.ignored_frames
    if result.matched_frames == 0 and data:
        ids = sorted(result.unknown_ids, key=lambda k: -result.unknown_ids[k])
        shown = ", ".join(ids[:8]) + (", ..." if len(ids) > 8 else "")
        out.append(f"0 of {data:,} frames match {dbc_name}; unknown IDs: {shown}")
    return out


def rejected_lines(result: Analysis) -> list[str]:
    """A line per message: its rejected frames by reason."""
    by_message: dict[str, list] = {}
    for r in result.rejected_list():
        by_message.setdefault(r.message, []).append(r)
    return [
        f"{message}: "
        + ", ".join(
            f"{r.count:,} {r.kind} ({r.first_s:.2f} - {r.last_s:.2f} s)"
            if r.count > 1
            else f"1 {r.kind} at {r.first_s:.2f} s"
            for r in entries
        )
        for message, entries in by_message.items()
    ]
