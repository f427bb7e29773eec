"""``crane-gateway analyze``: the gateway core over a recorded session, no bus."""

from __future__ import annotations

import argparse
import json
import math
import sys

from gateway.crane.params import load_params
from gateway.crane.stability import CraneModel
from gateway.shell.analysis import analyze_log

HELP = "the gateway core over a recorded session, no bus"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG", help="recorded session (.log, .asc, .blf, .trc)")
    parser.add_argument("--config", metavar="F", help="crane parameter file (TOML)")
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    parser.add_argument("--plot", metavar="DIR", help="write the figures as PNG into DIR")


def _fmt(value: float, unit: str = "") -> str:
    return "-" if value is None or math.isnan(value) else f"{value:.4f}{unit}"


def run(args: argparse.Namespace) -> int:
    model = CraneModel(load_params(args.config))
    progress = None
    if sys.stderr.isatty() and not args.json:
        from rich.progress import Progress, SpinnerColumn, TextColumn

        progress = Progress(
            SpinnerColumn(),
            TextColumn("{task.description}"),
            TextColumn("{task.completed:,} frames"),
            transient=True,
        )
    if progress is None:
        result = analyze_log(args.log, model)
    else:
        with progress:
            task = progress.add_task(f"analysing {args.log}", total=None)
            result = analyze_log(
                args.log, model, on_frame=lambda n: n % 5000 or progress.update(task, completed=n)
            )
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
    if result.broke:
        print(f"warning: the log broke {result.broke}; analysed up to there")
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
    for path in figures:
        print(f"figure: {path}")
    return 0
