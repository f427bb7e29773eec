"""``crane-gateway replay``: play a recorded session onto a bus with faithful timing."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator

import can

from gateway.errors import ConfigError, LogError
from gateway.shell.bus import add_bus_arguments, bus_config, open_bus

HELP = "play a recorded session onto a CAN bus with faithful timing"

LATE_S = 0.001  # a frame sent more than 1 ms after its time counts as late


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG", help="recorded session (.log, .asc, .blf, .trc)")
    add_bus_arguments(parser)
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="playback speed, 2 = twice as fast (default 1)",
    )


def _scaled(reader, speed: float) -> Iterator[can.Message]:
    """The log's messages with timestamps divided by the speed (MessageSync keeps time)."""
    for msg in reader:
        msg.timestamp /= speed
        yield msg


def run(args: argparse.Namespace) -> int:
    if not args.speed > 0:
        raise ConfigError("--speed", "", f"must be > 0, got {args.speed}")
    try:
        reader = can.LogReader(args.log)
    except (ValueError, OSError) as exc:
        raise LogError(f"{args.log}: cannot read as a CAN log: {exc}") from exc
    bus = open_bus(**bus_config(args))
    frames = late = 0
    worst = 0.0
    broke = None
    show = sys.stderr.isatty()
    t_start = time.perf_counter()
    first_ts = None
    try:
        sync = iter(can.MessageSync(_scaled(reader, args.speed), timestamps=True))
        while True:
            try:
                msg = next(sync)
            except StopIteration:
                break
            except Exception as exc:  # the reader's parse error: stop there, say where
                broke = f"after frame {frames}: {type(exc).__name__}: {exc}"
                break
            if first_ts is None:
                first_ts, t_start = msg.timestamp, time.perf_counter()
            lateness = time.perf_counter() - t_start - (msg.timestamp - first_ts)
            worst = max(worst, lateness)
            late += lateness > LATE_S
            msg.channel = None
            bus.send(msg)
            frames += 1
            if show and frames % 500 == 0:
                print(
                    f"\rreplayed {frames:,} frames, {msg.timestamp - first_ts:8.2f} s",
                    end="",
                    file=sys.stderr,
                )
    except KeyboardInterrupt:
        broke = "interrupted"
    finally:
        bus.shutdown()
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()
    if show:
        print(file=sys.stderr)
    duration = time.perf_counter() - t_start
    print(
        f"{args.log}: {frames:,} frames in {duration:.2f} s (speed {args.speed:g}), "
        f"{late:,} late by more than {LATE_S * 1e3:.0f} ms, worst {worst * 1e3:.1f} ms"
    )
    if broke:
        print(f"warning: stopped {broke}")
    if frames == 0:
        raise LogError(f"{args.log}: no readable frames")
    return 0
