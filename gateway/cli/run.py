"""``crane-gateway run``: the gateway service on a CAN bus (docs/service.md).

Exit codes: 0 after SIGTERM / SIGINT / ``--duration`` (GatewayStop SHUTDOWN sent, tasks
stopped); 1 after an unexpected error in the loop (fail-safe frames sent, tasks stopped,
logged; systemd restarts the service); 2 for a bad parameter file, DBC, recorder
directory or a bus that cannot be opened (one line on stderr).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import logging
import signal
import sys
from collections.abc import Iterator
from types import FrameType

from gateway.cli.options import add_dbc_argument, codec_from
from gateway.core.decide import GatewayCore
from gateway.crane.params import load_params
from gateway.crane.stability import CraneModel
from gateway.errors import ConfigError
from gateway.shell.bus import add_bus_arguments, bus_config, open_bus
from gateway.shell.logfmt import LogfmtFormatter
from gateway.shell.recorder import Recorder
from gateway.shell.sdnotify import SdNotifier
from gateway.shell.service import GatewayService

HELP = "the gateway service on a CAN bus"

#: The interpreter's thread switch interval while the service runs (default 5 ms): a
#: thread that wants the GIL (the loop, after the recorder's writer held it) waits at
#: most this long.
SWITCH_INTERVAL_S = 0.0005


def realtime_hygiene() -> float:
    """Process settings for the loop's latency; returns the previous switch interval.

    ``gc.freeze()`` moves everything built at start-up (DBC, crane model, modules: some
    40,000 objects) out of the collector's reach: a full collection of them takes 15 ms
    and more, which would otherwise land in the middle of a decision now and then.
    """
    previous = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    gc.collect()
    gc.freeze()
    return previous


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser)
    parser.add_argument(
        "--config", metavar="F", help="crane parameter file (TOML, with an optional [gateway])"
    )
    add_dbc_argument(parser)
    parser.add_argument(
        "--record", metavar="DIR", help="data recorder: frames around every event into DIR"
    )
    parser.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="run S seconds, then shut down as on SIGTERM (tests, bench)",
    )


@contextlib.contextmanager
def _stop_on_signals(service: GatewayService) -> Iterator[None]:
    """SIGTERM and SIGINT ask the loop to stop (the handler only sets a flag)."""

    def handler(signum: int, frame: FrameType | None) -> None:
        service.request_stop()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@contextlib.contextmanager
def _logging_to_stderr(level: str) -> Iterator[None]:
    """logfmt lines on stderr (journald takes them from there) while the service runs."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(LogfmtFormatter())
    root = logging.getLogger()
    saved = root.handlers[:], root.level
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
    try:
        yield
    finally:
        root.handlers[:], _ = saved
        root.setLevel(saved[1])


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration >= 0:
        raise ConfigError("--duration", "", f"must be >= 0 s, got {args.duration}")
    config = bus_config(args)
    bitrate = config.get("bitrate")
    if bitrate is not None and not (isinstance(bitrate, int) and bitrate > 0):
        raise ConfigError("--bitrate", "", f"must be > 0 bit/s, got {bitrate}")
    params = load_params(args.config)
    codec = codec_from(args)
    core = GatewayCore(CraneModel(params), codec.tables, params.gateway)
    channel = str(config.get("channel") or config["interface"])
    recorder = Recorder(args.record, channel=channel) if args.record else None
    bus = open_bus(**config)
    notifier = SdNotifier.from_environment()
    previous_interval = realtime_hygiene()
    try:
        with _logging_to_stderr(args.log_level or "info"):
            if bitrate is not None and config["interface"] == "socketcan":
                logging.getLogger("gateway.cli").warning(
                    "bitrate ignored",
                    extra={"kv": {"event": "bitrate_ignored", "why": "SocketCAN: ip link"}},
                )
            if recorder is not None:
                recorder.start()
            service = GatewayService(
                bus,
                core,
                codec,
                recorder=recorder,
                notifier=notifier,
                decision_margin_s=params.gateway.decision_margin_s,
            )
            with _stop_on_signals(service):
                return service.run(args.duration)
    finally:
        sys.setswitchinterval(previous_interval)
        gc.unfreeze()
        if recorder is not None:
            recorder.close()
        bus.shutdown()
        notifier.close()
