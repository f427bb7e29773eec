"""``crane-gateway monitor``: a live view of what is on the bus, or of a recorded session.

``monitor -i I -c C`` reads a bus, ``monitor LOG [--speed X]`` plays a log in time; both go
through the same decode path (docs/monitor.md). On a terminal it is a full-screen view
(``q`` quits); piped, it prints the events as they come and a status line a second, and
for a log exits at its end. ``--web [HOST:]PORT`` serves the same view as a local page
(127.0.0.1 unless another host is asked for). It never sends a frame.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can

from gateway.cli.options import add_dbc_argument, codec_from
from gateway.crane.params import load_params
from gateway.errors import BusError, ConfigError, LogError
from gateway.monitor.source import (
    BusReader,
    Feed,
    LogClock,
    LogPlayer,
    Playback,
    build_config,
)
from gateway.monitor.state import MonitorState, Snapshot
from gateway.shell.bus import add_bus_arguments, bus_config, open_bus

HELP = "a live view of the bus or of a recorded session: Wb, CoG, limits, events"

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
#: Piped output: a status line this often (s).
PLAIN_EVERY_S = 1.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "log", metavar="LOG", nargs="?", help="recorded session (.log, .asc, .blf, .trc)"
    )
    parser.add_argument(
        "--speed", type=float, default=1.0, metavar="X", help="log playback speed (default 1)"
    )
    parser.add_argument(
        "--until", type=float, metavar="S", help="stop a log's playback S s in and hold"
    )
    parser.add_argument("--config", metavar="F", help="crane parameter file (TOML): contour")
    add_dbc_argument(parser)
    add_bus_arguments(parser)
    parser.add_argument(
        "--web",
        nargs="?",
        const=f"{DEFAULT_HOST}:{DEFAULT_PORT}",
        metavar="[HOST:]PORT",
        help=f"serve the view as a web page (default {DEFAULT_HOST}:{DEFAULT_PORT}; "
        "port 0: any free port)",
    )


def parse_listen(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); the host is loopback unless one is given."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host = ""
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError("--web", "", f"expected [HOST:]PORT, got {text!r}") from None
    if not 0 <= port <= 65535:
        raise ConfigError("--web", "", f"port must be 0..65535, got {port}")
    return host, port


def open_monitor_bus(args: argparse.Namespace) -> tuple[can.BusABC, str]:
    """The bus to read (the one place that opens it; receive only) and its name."""
    try:
        config = bus_config(args)
    except BusError as exc:
        if "no CAN interface" not in str(exc):
            raise
        raise ConfigError(
            "monitor",
            "",
            "give a LOG, or a bus with -i/--interface and -c/--channel "
            "(or CAN_INTERFACE / ~/.canrc)",
        ) from None
    return open_bus(**config), f"{config['interface']} {config.get('channel')}"


def _log_messages(path: str) -> Iterator[can.Message]:
    """The log's messages; LogError unless it exists and its first frame reads."""
    if not Path(path).is_file():
        raise LogError(f"{path}: no such file")
    try:
        reader = can.LogReader(path)
        iterator = iter(reader)
        first = next(iterator)
    except StopIteration:
        raise LogError(f"{path}: no readable frames") from None
    except Exception as exc:  # python-can's readers raise many kinds on a bad file
        raise LogError(f"{path}: cannot read as a CAN log: {exc}") from exc

    def messages() -> Iterator[can.Message]:
        yield first
        try:
            yield from iterator
        finally:
            stop = getattr(reader, "stop", None)
            if stop is not None:
                stop()

    return messages()


def _status_line(snap: Snapshot) -> str:
    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.3f}"

    t = "-" if snap.t_s is None else f"{snap.t_s:.2f}"
    return (
        f"t {t} s  mode {snap.mode or '-'}  stop {snap.stop or 'none'}  "
        f"Wb fused {f(snap.wb_fused)} model {f(snap.wb_model)} measured {f(snap.wb_measured)}  "
        f"faults {','.join(snap.faults) or 'none'}  frames {snap.frames}"
    )


def _plain(feed: Feed, player: LogPlayer | None, serving: bool) -> None:
    """Piped output: each new event as a line, a status line a second; for a log without
    a web page, the final state at its end."""
    printed = 0
    next_line = 0.0
    while True:
        snap, playback = feed.view()
        fresh = min(snap.event_count - printed, len(snap.events))
        for e in snap.events[len(snap.events) - fresh :]:
            what = f"{e.previous} -> {e.name}" if e.previous else e.name
            print(f"{e.t_s:.3f} s {e.kind.value} {what}", flush=True)
        printed = snap.event_count
        frames_seen = snap.frames
        if playback.ended:
            print(_status_line(snap), flush=True)
            print("end of log" + (f" ({playback.broke})" if playback.broke else ""), flush=True)
            if not serving:
                return
            while True:
                time.sleep(3600)
        now = time.monotonic()
        if now >= next_line and frames_seen:
            print(_status_line(snap), flush=True)
            next_line = now + PLAIN_EVERY_S
        time.sleep(0.1)
        if player is None and playback.broke:
            print(f"warning: {playback.broke}", flush=True)
            return


def run(args: argparse.Namespace) -> int:
    if args.log and (getattr(args, "interface", None) or getattr(args, "channel", None)):
        raise ConfigError("monitor", "", "give a LOG or a bus (-i/-c), not both")
    if not args.speed > 0:
        raise ConfigError("--speed", "", f"must be > 0, got {args.speed}")
    listen = parse_listen(args.web) if args.web else None
    codec = codec_from(args)
    state = MonitorState(build_config(codec, load_params(args.config)), codec.check_e2e)
    bus: can.BusABC | None = None
    reader: BusReader | None = None
    player: LogPlayer | None = None
    server = None
    try:
        if args.log:
            clock = LogClock(args.speed)
            feed = Feed(state, codec, Playback("log", args.log, args.speed, args.until), clock)
            player = LogPlayer(_log_messages(args.log), feed, clock, args.until)
        else:
            bus, name = open_monitor_bus(args)
            feed = Feed(state, codec, Playback("bus", name), time.time)
            reader = BusReader(bus, feed)
        if listen is not None:
            from gateway.monitor.web import WebServer

            server = WebServer(feed, *listen).start()
            print(f"monitor: serving {server.url}", file=sys.stderr, flush=True)
        if player is not None:
            player.start()
        elif reader is not None:
            reader.start()
        # textual draws on stderr: a terminal view only when all three are the terminal
        if all(stream.isatty() for stream in (sys.stdin, sys.stdout, sys.stderr)):
            from gateway.monitor.tui import MonitorApp

            MonitorApp(feed, player, web_url=server.url if server else None).run()
        else:
            _plain(feed, player, serving=server is not None)
    except KeyboardInterrupt:
        pass
    finally:
        for part in (player, reader, server):
            if part is not None:
                part.stop()
        if bus is not None:
            bus.shutdown()
    return 0
