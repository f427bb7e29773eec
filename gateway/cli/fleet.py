"""``crane-gateway fleet``: analyze over many sessions as Dask tasks; tables and a report."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
from collections.abc import Iterator
from types import FrameType
from typing import Any

HELP = "analyze over many sessions as Dask tasks: Parquet tables and a report"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "paths",
        nargs="+",
        metavar="PATH",
        help="session logs: files, directories (searched recursively) or globs",
    )
    parser.add_argument(
        "--out", default="fleet", metavar="DIR", help="tables and report (default ./fleet)"
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="an existing Dask scheduler, e.g. tcp://host:8786 (default: a local cluster)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="worker processes of the local cluster (default: one per core)",
    )
    parser.add_argument("--config", metavar="F", help="crane parameter file (TOML)")
    parser.add_argument(
        "--crane-from",
        metavar="REGEX",
        help="the crane id from the path: group 'crane', else group 1, else the match "
        "(default: a crane.txt beside the log, else the log's directory name)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")


class _Bar:
    """A rich progress bar over the sessions, on stderr."""

    def __init__(self) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=Console(stderr=True),
            transient=True,
        )
        self.task: Any = None
        self.frames = self.errors = 0

    def start(self, total: int, done: int) -> None:
        self.progress.start()
        self.task = self.progress.add_task("sessions", total=total, completed=done, info="")

    def advance(self, row: dict[str, Any]) -> None:
        self.frames += row.get("frames") or 0
        self.errors += row.get("error") is not None
        info = f"{self.frames:,} frames, {self.errors} unreadable"
        self.progress.update(self.task, advance=1, info=info)

    def phase(self, text: str, total: int) -> None:
        self.progress.remove_task(self.task)
        self.task = self.progress.add_task(text, total=total, info="")

    def step(self) -> None:
        self.progress.update(self.task, advance=1)

    def stop(self) -> None:
        self.progress.stop()


@contextlib.contextmanager
def _term_is_interrupt() -> Iterator[None]:
    """SIGTERM (a batch system's stop) ends the run as Ctrl-C does: finished rows kept."""

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run(args: argparse.Namespace) -> int:
    from gateway.fleet.run import run_fleet

    bar = _Bar() if sys.stderr.isatty() and not args.json else None
    try:
        with _term_is_interrupt():
            summary = run_fleet(
                args.paths,
                args.out,
                scheduler=args.scheduler,
                workers=args.workers,
                config_path=args.config,
                crane_from=args.crane_from,
                progress=bar,
                quiet=not args.debug,
            )
    except KeyboardInterrupt:
        if bar is not None:
            bar.stop()
        print(
            f"interrupted: what was finished is in {args.out}; run again to go on", file=sys.stderr
        )
        raise
    if bar is not None:
        bar.stop()
    for note in summary.notes:
        print(f"note: {note}", file=sys.stderr)
    if args.json:
        print(json.dumps(summary.as_json()))
    else:
        _print(summary)
    if summary.lost:
        print(
            f"error: {summary.lost} session(s) not analysed (their task never came back); "
            "run again",
            file=sys.stderr,
        )
        return 1
    return 0


def _print(s: Any) -> None:
    rate = f", {s.frames / s.analyse_s:,.0f} frames/s" if s.analyse_s > 0 and s.frames else ""
    print(
        f"fleet: {s.sessions} sessions: {s.analysed} analysed ({s.frames:,} frames in "
        f"{s.analyse_s:.1f} s{rate}), {s.unchanged} unchanged; {s.errors} unreadable; "
        f"{s.cranes} cranes in {s.out}"
    )
    if s.worst:
        w = s.worst
        print(f"lowest Wb_min {w['wb_fused_min']:.4f}: crane {w['crane']}, {w['path']}")
    print(
        f"wrote {s.out}/sessions.parquet, {s.out}/events.parquet, {s.out}/report.html "
        f"(figures of the worst sessions: {s.plotted} made)"
    )
