"""Benchmark of the monitor: ``bench_monitor() -> dict`` (``tools/bench.py monitor``).

``monitor_lag_ms`` is how old a frame is when a state that includes it enters the stream:
for every frame, from its send time on the bus to the first publication of a snapshot
that counts it (``Hub.publish``, where the JSON text is handed to the clients' queues),
p50 / p99 / max over the frames after the first 1.5 s. The stream runs at 20 Hz, so up
to 50 ms of it is the wait for the next tick, by design; ``newest_lag_ms`` is the same
for only the newest frame of each publication (the work, without that wait), and
``ws_lag_ms`` the first measure at a WebSocket client's receive (an aiohttp client in
this process, on its own thread: what a browser would see, plus the client's share of
this process's GIL).

Setup: the gateway bench's generator process (tools/bench_gateway.py: the sensors at
their DBC rates, filler under IDs the DBC does not list up to 9,000 frames/s, each
frame stamped with the generator's ``time.time()`` at send) on the other end of a
``PipeBus`` without receive filters (the monitor takes every frame: it counts the
unknown ones). In this process the real monitor: ``BusReader`` thread, ``Feed``,
``WebServer`` with its 20 Hz hub, one WebSocket client. Not a test: it prints what it
measured.
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
import time
from typing import Any

import aiohttp
from bench_gateway import WARMUP_S, _percentile, _start_generator

from gateway.crane.params import load_params
from gateway.monitor.source import BusReader, Feed, Playback, build_config
from gateway.monitor.state import MonitorState
from gateway.monitor.web import WebServer
from gateway.network.codec import Codec

FPS = 9000.0


def _lags(stamps: list[float], published: list[tuple[float, int]], t_warm: float) -> tuple:
    """(every frame's lag, the newest frame's lag per publication), s."""
    every: list[float] = []
    newest: list[float] = []
    done = 0
    for t_pub, count in published:
        count = min(count, len(stamps))
        if count <= done:
            continue
        every += [t_pub - t for t in stamps[done:count] if t >= t_warm]
        if stamps[count - 1] >= t_warm:
            newest.append(t_pub - stamps[count - 1])
        done = count
    return every, newest


def _ms(values: list[float]) -> dict[str, float]:
    return {
        "p50": 1e3 * _percentile(values, 0.50),
        "p99": 1e3 * _percentile(values, 0.99),
        "max": 1e3 * max(values) if values else math.nan,
    }


def run_monitor(fps: float = FPS, seconds: float = 20.0) -> dict[str, Any]:
    bus, child = _start_generator(fps, seconds, kernel=False)
    codec = Codec()
    feed = Feed(
        MonitorState(build_config(codec, load_params()), codec.check_e2e),
        codec,
        Playback("bus", "pipe0"),
        time.time,
    )
    stamps: list[float] = []
    feed.on_batch = lambda count, times: stamps.extend(times)
    server = WebServer(feed, "127.0.0.1", 0)
    published: list[tuple[float, int]] = []
    hub_publish = server.hub.publish

    def publish() -> str:  # the moment the state enters the stream
        text = hub_publish()
        published.append((time.time(), json.loads(text)["frames"]))
        return text

    server.hub.publish = publish  # type: ignore[method-assign]
    received: list[tuple[float, int]] = []
    stop = threading.Event()

    def client() -> None:
        async def read() -> None:
            async with (
                aiohttp.ClientSession() as http,
                http.ws_connect(f"{server.url}ws", max_msg_size=0) as ws,
            ):
                while not stop.is_set():
                    try:
                        msg = await ws.receive(timeout=0.5)
                    except TimeoutError:
                        continue
                    if msg.type != aiohttp.WSMsgType.TEXT:
                        return
                    received.append((time.time(), json.loads(msg.data)["frames"]))

        asyncio.run(read())

    server.start()
    reader = BusReader(bus, feed)
    watcher = threading.Thread(target=client, daemon=True)
    try:
        time.sleep(1.0)  # the child builds its schedule (it waits for "go" anyway)
        reader.start()
        watcher.start()
        assert child.stdin is not None
        child.stdin.write("go\n")
        child.stdin.flush()
        t_start = time.time()
        cpu0 = time.process_time()
        time.sleep(seconds)
        cpu = time.process_time() - cpu0
        wall = time.time() - t_start
        time.sleep(0.3)  # the last frames into the stream
    finally:
        stop.set()
        watcher.join(2.0)
        reader.stop()
        server.stop()
        bus.shutdown()
        out, _ = child.communicate(timeout=30)
    report = json.loads(out.strip().splitlines()[-1])
    t_warm = t_start + WARMUP_S
    every, newest = _lags(stamps, published, t_warm)
    ws_every, _ = _lags(stamps, received, t_warm)
    lag, ws, new = _ms(every), _ms(ws_every), _ms(newest)
    return {
        "monitor_lag_ms_p50": lag["p50"],
        "monitor_lag_ms_p99": lag["p99"],
        "monitor_lag_ms_max": lag["max"],
        "newest_lag_ms_p50": new["p50"],
        "newest_lag_ms_p99": new["p99"],
        "newest_lag_ms_max": new["max"],
        "ws_lag_ms_p50": ws["p50"],
        "ws_lag_ms_p99": ws["p99"],
        "ws_lag_ms_max": ws["max"],
        "offered_fps": report["offered_fps"],
        "lost": report["lost"] + max(0, report["sent"] - len(stamps)),
        "frames_taken": len(stamps),
        "frames_measured": len(every),
        "publications": len(published),
        "publications_per_s": sum(t_start <= t < t_start + wall for t, _ in published) / wall,
        "ws_messages": len(received),
        "cpu_share": cpu / wall,
        "setup": (
            "generator process over an AF_UNIX socket pair (PipeBus, no filters) at "
            f"{fps:,.0f} frames/s for {seconds:g} s; the real monitor: BusReader thread, "
            "Feed, WebServer at 20 Hz, one WebSocket client in this process; lag = "
            "generator send -> first publication counting the frame"
        ),
    }


def bench_monitor(seconds: float = 20.0) -> dict[str, Any]:
    return run_monitor(FPS, seconds)


if __name__ == "__main__":
    print(json.dumps(bench_monitor(), indent=2))
