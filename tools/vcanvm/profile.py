"""A bus profile the machine can carry: the crane's DBC with every cycle time N times longer.

The product takes every timing from its DBC (receive timeouts are 5 cycles, the decision
period is GatewayLimits' cycle, the valve controller's watchdog is 5 GatewayLimits cycles),
so a DBC whose cycle times are N times longer runs the same gateway, the same kernel
filters and broadcast manager and the same E2E at 1/N of the frame rate. N comes from
:func:`measure_load`, the CPU share the gateway's core needs for the shipped session's
traffic at full rate on this machine: 1 on an ordinary host, more under an emulator
(tools/vcan-vm), where the socketcan suite is to run on it.

Unlike the rest of tools/vcanvm (stdlib only), this module imports the gateway and
cantools: it runs in the project's venv, in the tests.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterable
from pathlib import Path

import cantools

from gateway.network.codec import Codec, load_database

#: The share of one CPU that the core may take at full rate before the profile slows the
#: bus down. The live gateway costs several times the core alone (python-can's receive,
#: the broadcast manager's updates, its echoes, a wake-up per frame: under TCG far more
#: than on a host) and shares the machine with the bench, candump and the test itself.
#: Measured (median of 3, the first second of the shipped session): the core took ~0.04
#: of a CPU on a busy 2-core host (N = 1); 0.35-0.80 of a vCPU in tools/vcan-vm under TCG
#: on that host (N = 10-16), where N = 5-6 was too little (the gateway's loop fell seconds
#: behind and the bench's valve watchdog tripped).
LOAD_BUDGET = 0.04
#: The largest N the shipped crane parameters allow: the gateway refuses a decision period
#: above a tenth of its plausibility window (gateway.crane.params.check_cadence: 1 s, 10
#: periods of the shipped 10 ms at N = 10). The parameter file is the product's, so N stops
#: there rather than the profile rewriting it.
MAX_N = 10


def scaled_dbc_text(n: int, dbc: str | Path | None = None) -> str:
    """The DBC (the shipped one by default) as text, every message's cycle time x ``n``;
    everything else (IDs, layout, E2E data IDs, attributes) as it was."""
    if n < 1 or n != int(n):
        raise ValueError(f"N must be a whole number >= 1, got {n!r}")
    database = load_database(dbc)
    for message in database.messages:
        if message.cycle_time:
            message.cycle_time *= int(n)
    return database.as_dbc_string()


def write_profile(path: str | Path, n: int, dbc: str | Path | None = None) -> Path:
    """Write the profile of ``n`` to ``path`` and check that it loads strictly."""
    path = Path(path)
    text = scaled_dbc_text(n, dbc)
    path.write_text(text, encoding="utf-8")
    load_codec(path)
    return path


def load_codec(path: str | Path) -> Codec:
    """The gateway's codec on a profile, loaded as ``--dbc`` loads it (strict)."""
    return Codec(
        cantools.database.load_string(
            Path(path).read_text(encoding="utf-8"), database_format="dbc", strict=True
        )
    )


_LOG_LINE = re.compile(r"^\((\d+)\.(\d+)\)(.*)$")


_ID = re.compile(r"^\s+\S+\s+([0-9A-Fa-f]+)#")


def stretch_log(src: str | Path, dst: str | Path, n: int, drop: Iterable[int] = ()) -> Path:
    """A candump ``-L`` log with its time line stretched ``n`` times from its first frame
    (the same frames, in the same order, at 1/``n`` of the rate), for canplayer; the
    frames of the IDs in ``drop`` left out."""
    lines = Path(src).read_text().splitlines()
    out, t0, drop = [], None, set(drop)
    for line in lines:
        m = _LOG_LINE.match(line)
        if not m:
            out.append(line)
            continue
        ident = _ID.match(m[3])
        if ident and int(ident[1], 16) in drop:
            continue
        # integer microseconds: no float rounding can reorder two frames
        us = int(m[1]) * 1_000_000 + int(m[2].ljust(6, "0")[:6])
        t0 = us if t0 is None else t0
        t = t0 + (us - t0) * n
        out.append(f"({t // 1_000_000}.{t % 1_000_000:06d}){m[3]}")
    Path(dst).write_text("\n".join(out) + "\n")
    return Path(dst)


def measure_load(log: str | Path, span_s: float = 2.0) -> tuple[float, float, float]:
    """(CPU share, seconds taken, seconds of traffic): the gateway's core (as
    ``analyze``) over the first ``span_s`` of the session ``log``, the frames read
    beforehand, timed on the wall clock: what one CPU of this machine needs for the
    session's traffic at full rate."""
    import can

    from gateway.crane.params import load_params
    from gateway.crane.stability import CraneModel
    from gateway.shell.analysis import analyze_messages

    with can.LogReader(str(log)) as reader:
        messages = []
        for msg in reader:
            if messages and msg.timestamp - messages[0].timestamp > span_s:
                break
            messages.append(msg)
    traffic = messages[-1].timestamp - messages[0].timestamp
    model = CraneModel(load_params(None))
    codec = Codec()
    analyze_messages(messages[:50], model, codec)  # warm-up: first calls, lazy imports
    start = time.perf_counter()
    analyze_messages(messages, model, codec)
    taken = time.perf_counter() - start
    return taken / traffic, taken, traffic


def choose_n(load: float, budget: float = LOAD_BUDGET) -> int:
    """The smallest N that brings the core's share of a CPU under ``budget``."""
    return max(1, min(MAX_N, math.ceil(load / budget - 1e-9)))
