"""``crane-gateway replay``: play a recorded session onto a bus, as ``can.player`` does
(python-can's player options; canplayer's loop and channel mapping)."""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

import can

from gateway.cli.progress import Update, progress
from gateway.errors import ConfigError, LogError
from gateway.shell.bus import add_bus_arguments, bus_config, open_bus

HELP = "play a recorded session onto a CAN bus with faithful timing"

LATE_S = 0.001  # a frame sent more than 1 ms after its time counts as late


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "log", metavar="LOG", help="recorded session (.log, .asc, .blf, .trc, .csv)"
    )
    add_bus_arguments(parser)
    player = parser.add_argument_group("playback (as python -m can.player)")
    player.add_argument(
        "--speed", type=float, default=1.0, metavar="X",
        help="playback speed, 2 = twice as fast (default 1)",
    )  # fmt: skip
    player.add_argument(
        "--ignore-timestamps", action="store_true",
        help="send every frame at once, --gap apart, whatever its time",
    )  # fmt: skip
    player.add_argument(
        "-g", "--gap", type=float, default=0.0001, metavar="S",
        help="at least this long between two frames (default 0.0001 s)",
    )  # fmt: skip
    player.add_argument(
        "-s", "--skip", type=float, default=86400.0, metavar="S",
        help="a pause in the log longer than this is cut to it (default 86400 s)",
    )  # fmt: skip
    player.add_argument(
        "--loop", type=int, default=1, metavar="N",
        help="play the log N times (0: until interrupted; default 1)",
    )  # fmt: skip
    player.add_argument(
        "--map", action="append", default=[], metavar="LOGCH=BUSCH",
        help="send the frames recorded on log channel LOGCH to bus channel BUSCH (repeat "
        "for more; with any --map, frames of other channels are left out), as canplayer",
    )  # fmt: skip
    player.add_argument(
        "--error-frames", action="store_true", help="also send the log's error frames"
    )


def _channel_map(items: list[str]) -> dict[str, str]:
    mapping = {}
    for item in items:
        log_channel, sep, bus_channel = item.partition("=")
        if not sep or not log_channel or not bus_channel:
            raise ConfigError("--map", "", f"must be LOGCH=BUSCH, got {item!r:.80}")
        mapping[log_channel] = bus_channel
    return mapping


def _check(args: argparse.Namespace) -> None:
    # (option, value, whether 0 is allowed): a gap of 0 sends back to back, as can.player
    for name, value, zero in (
        ("--speed", args.speed, False),
        ("--gap", args.gap, True),
        ("--skip", args.skip, False),
    ):
        if not (math.isfinite(value) and (value > 0 or (zero and value == 0))):
            bound = ">= 0" if zero else "> 0"
            raise ConfigError(name, "", f"must be a finite number {bound}, got {value}")
    if args.loop < 0:
        raise ConfigError("--loop", "", f"must be >= 0 (0: forever), got {args.loop}")


def _read(path: str) -> can.LogReader:
    try:
        return can.LogReader(path)
    except (ValueError, OSError) as exc:
        raise LogError(f"{path}: cannot read as a CAN log: {exc}") from exc


def _scaled(reader: Iterable[can.Message], speed: float) -> Iterator[can.Message]:
    """The log's messages with timestamps divided by the speed (MessageSync keeps time)."""
    for msg in reader:
        msg.timestamp /= speed
        yield msg


def _count(path: str) -> int:
    """The frames in the log, for the progress bar's total (up to where it breaks)."""
    frames = 0
    with contextlib.suppress(Exception), _read(path) as reader:
        for _ in reader:
            frames += 1
    return frames


class _Tally:
    """What a replay did: frames sent, left out, late, the worst lateness."""

    def __init__(self) -> None:
        self.frames = self.left_out = self.late = self.passes = 0
        self.worst_s = 0.0
        self.broke: str | None = None


def _play_once(
    args: argparse.Namespace,
    buses: dict[str | None, can.BusABC],
    mapping: dict[str, str],
    tally: _Tally,
    update: Update,
) -> None:
    """One pass through the log, on its own clock (MessageSync restarts per pass)."""
    reader = _read(args.log)
    sync = iter(
        can.MessageSync(
            _scaled(reader, args.speed),
            timestamps=not args.ignore_timestamps,
            gap=args.gap,
            skip=args.skip,
        )
    )
    first_ts = t_first = None
    try:
        while True:
            try:
                msg = next(sync)
            except StopIteration:
                return
            except Exception as exc:  # the reader's parse error: stop there, say where
                tally.broke = f"after frame {tally.frames}: {type(exc).__name__}: {exc}"
                return
            bus = _bus_for(msg, buses, mapping)
            if bus is None or (msg.is_error_frame and not args.error_frames):
                tally.left_out += 1
                continue
            if first_ts is None or t_first is None:
                first_ts, t_first = msg.timestamp, time.perf_counter()
            if not args.ignore_timestamps:
                lateness = time.perf_counter() - t_first - (msg.timestamp - first_ts)
                tally.worst_s = max(tally.worst_s, lateness)
                tally.late += lateness > LATE_S
            msg.channel = None
            bus.send(msg)
            tally.frames += 1
            if tally.frames % 500 == 0:
                update(tally.frames, late=f"{tally.late:,}")
    finally:
        reader.stop()


def _bus_for(
    msg: can.Message, buses: dict[str | None, can.BusABC], mapping: dict[str, str]
) -> can.BusABC | None:
    if not mapping:
        return buses[None]
    target = mapping.get(str(msg.channel))
    return None if target is None else buses[target]


def run(args: argparse.Namespace) -> int:
    _check(args)
    mapping = _channel_map(args.map)
    _read(args.log).stop()  # an unreadable log is an error before any bus is opened
    config = bus_config(args)
    buses: dict[str | None, can.BusABC] = {}
    try:
        for bus_channel in dict.fromkeys(mapping.values()) if mapping else [None]:
            channel = {"channel": bus_channel} if bus_channel else {}
            buses[bus_channel] = open_bus(**{**config, **channel})
        total = None
        if sys.stderr.isatty() and args.loop:  # a bar with its ETA: count the log first
            total = _count(args.log) * args.loop or None
        tally = _Tally()
        t_start = time.perf_counter()
        try:
            with progress(f"replaying {Path(args.log).name}", total, "frames") as update:
                while not tally.broke and (args.loop == 0 or tally.passes < args.loop):
                    tally.passes += 1
                    _play_once(args, buses, mapping, tally, update)
        except KeyboardInterrupt:
            tally.broke = "interrupted"
        duration = time.perf_counter() - t_start
    finally:
        for bus in buses.values():
            bus.shutdown()
    _report(args, tally, duration)
    if tally.frames == 0 and tally.broke != "interrupted":
        raise LogError(f"{args.log}: no frame replayed")
    return 0


def _report(args: argparse.Namespace, tally: _Tally, duration_s: float) -> None:
    timing = (
        "timestamps ignored"
        if args.ignore_timestamps
        else f"{tally.late:,} late by more than {LATE_S * 1e3:.0f} ms, "
        f"worst {tally.worst_s * 1e3:.1f} ms"
    )
    passes = f", {tally.passes} passes" if tally.passes > 1 else ""
    left_out = f", {tally.left_out:,} left out" if tally.left_out else ""
    print(
        f"{args.log}: {tally.frames:,} frames in {duration_s:.2f} s "
        f"(speed {args.speed:g}{passes}), {timing}{left_out}"
    )
    if tally.broke:
        print(f"warning: stopped {tally.broke}")
