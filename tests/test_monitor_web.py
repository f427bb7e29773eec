"""The web view: the stream against its JSON schema, the page in headless Chromium during a
replay through the real command, several browsers with one that stops reading, and a
live bus on which the monitor sends nothing.

The Wb check is the terminal test's (tests/test_monitor_tui.py): the page shows the
gateway's WbFused from the bus, 0.001 steps rounded to the nearest, so it agrees with
``analyze`` within half a step at the moment the last page 0 was sent.

Set CRANE_MONITOR_SCREENSHOTS=DIR to write the page's screenshot there.
"""

from __future__ import annotations

import asyncio
import base64
import bisect
import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
import uuid
from html.parser import HTMLParser
from pathlib import Path

import aiohttp
import can
import pytest
from jsonschema import Draft202012Validator
from rigs import ShippedLog

from gateway.cli.monitor import _log_messages, parse_listen
from gateway.monitor.source import BusReader, Feed, LogClock, LogPlayer, Playback, build_config
from gateway.monitor.state import WB_FUSED, EventKind, MonitorState
from gateway.monitor.web import QUEUE_DEPTH, STATIC, WebServer
from gateway.network.codec import Codec
from gateway.network.faults import FaultKind
from gateway.network.messages import LIMITS, STATUS
from gateway.network.values import Mode, SensorStatus, StopReason, WatchdogState
from gateway.shell.analysis import analyze_log

ROOT = Path(__file__).resolve().parents[1]
SESSION = ROOT / "sessions" / "slew_overload_closed_loop.log"
LOG = ShippedLog(SESSION)
CHROMIUM = Path("/usr/bin/chromium")
HALF_STEP = 0.0005
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
)
needs_chromium = pytest.mark.skipif(
    not CHROMIUM.exists(),
    reason="/usr/bin/chromium missing: apt-get install chromium (.ci/run does)",
)


@pytest.fixture(scope="module")
def schema() -> dict:
    schema = json.loads((STATIC / "snapshot.schema.json").read_text(encoding="utf-8"))
    Draft202012Validator.check_schema(schema)
    return schema


def log_feed(params, speed: float) -> tuple[Feed, LogPlayer]:
    codec = Codec()
    state = MonitorState(build_config(codec, params), codec.check_e2e)
    clock = LogClock(speed)
    feed = Feed(state, codec, Playback("log", SESSION.name, speed), clock)
    return feed, LogPlayer(_log_messages(str(SESSION)), feed, clock)


def wait_for(condition, what: str, bound_s: float = 60.0) -> None:
    """Poll ``condition`` (a bound against a hang, not a timing assertion)."""
    end = time.monotonic() + bound_s
    while not condition():
        if time.monotonic() > end:
            raise AssertionError(f"never happened: {what}")
        time.sleep(0.02)


# --- the stream ----------------------------------------------------------------------------------


def test_every_message_of_the_stream_matches_the_schema(params, schema):
    validator = Draft202012Validator(schema)
    feed, player = log_feed(params, speed=20.0)
    empty = {"seq": 0, **feed.as_json()}  # before any frame: every value null
    validator.validate(empty)
    assert empty["wb"]["fused"] is None and empty["frames"] == 0
    server = WebServer(feed, "127.0.0.1", 0).start()
    messages: list[dict] = []

    async def read() -> dict:
        async with aiohttp.ClientSession() as http:
            async with http.ws_connect(f"{server.url}ws") as ws:
                player.start()
                async for msg in ws:
                    messages.append(json.loads(msg.data))
                    if messages[-1]["source"]["ended"]:
                        break
            async with http.get(f"{server.url}snapshot.json") as response:
                return await response.json()

    try:
        last = asyncio.run(read())
    finally:
        server.stop()
        player.stop()
    assert len(messages) > 2
    for message in [*messages, {"seq": 0, **last}]:
        validator.validate(message)
    assert [m["seq"] for m in messages] == sorted({m["seq"] for m in messages})
    assert last["frames"] == LOG.frames and last["mode"] == "LIMITING"
    assert {e["name"] for e in last["events"] if e["kind"] == "stop"} == {
        reason for _, reason in LOG.stops()
    }


def test_the_schema_names_the_codes_values(schema):
    """The schema's enums are the code's (one home: the enums; the schema follows them)."""
    defs = schema["$defs"]
    props = schema["properties"]
    assert set(defs["mode"]["enum"]) - {None} == {m.name for m in Mode}
    assert set(defs["reason"]["enum"]) == {r.name for r in StopReason} - {"NONE"}
    assert set(defs["fault"]["enum"]) == {k.name for k in FaultKind}
    assert set(props["watchdog"]["enum"]) - {None} == {w.name for w in WatchdogState}
    kinds = props["events"]["items"]["properties"]["kind"]["enum"]
    assert set(kinds) == {k.value for k in EventKind}
    status = props["sensors"]["items"]["properties"]["status"]["enum"]
    assert set(status) - {None} == {s.name for s in SensorStatus}


def test_listen_address_is_loopback_unless_a_host_is_asked_for():
    assert parse_listen("8765") == ("127.0.0.1", 8765)
    assert parse_listen(":9000") == ("127.0.0.1", 9000)
    assert parse_listen("0.0.0.0:8765") == ("0.0.0.0", 8765)
    assert parse_listen("[::1]:8765") == ("::1", 8765)


# --- several browsers, one of them stalled ------------------------------------------------------


def _stalled_client(url: str) -> socket.socket:
    """A WebSocket client that completes the handshake and then never reads again."""
    host, port = url.removeprefix("http://").rstrip("/").rsplit(":", 1)
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a slow reader's window
    sock.connect((host, int(port)))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET /ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += sock.recv(1)  # byte by byte: nothing past the headers is taken
    assert head.startswith(b"HTTP/1.1 101"), head
    return sock


def test_a_client_that_stops_reading_neither_grows_nor_delays_the_others(params, monkeypatch):
    # the stalled client must stay connected for the whole test, however long the machine
    # takes: the heartbeat would close it (no pong) HEARTBEAT_S + HEARTBEAT_S / 2 after it
    # connected, and from then on nothing would be offered to it (seen at 17 s, 3 cores' load
    # on one: dropped then stopped short of the last third's offers)
    monkeypatch.setattr("gateway.monitor.web.HEARTBEAT_S", 3600.0)
    feed, player = log_feed(params, speed=1000.0)
    player.start()
    wait_for(lambda: player.ended, "the log played")
    server = WebServer(feed, "127.0.0.1", 0, autopublish=False).start()
    hub = server.hub
    # each about 8 kB: 7 MB offered to the stalled client, more than the kernel's socket
    # buffers take (tcp_wmem's 4 MB at most), so the stall reaches the server itself
    n = 900
    stalled = _stalled_client(server.url)
    wait_for(lambda: len(hub.clients) == 1, "the stalled client registered")
    (slow,) = hub.clients
    received: dict[str, list[int]] = {"a": [], "b": []}
    published: list[int] = []
    buffered: list[int] = []
    # the stalled client's books after each publish, read at once on the server's loop
    # (the only thread that changes them): offered, dropped, queued, sent, still served
    books: list[tuple[int, int, int, int, bool]] = []

    def books_now() -> tuple[int, int, int, int, bool]:
        return slow.offered, slow.dropped, len(slow.queue), slow.sent, slow in hub.clients

    async def run() -> None:
        async with aiohttp.ClientSession() as http:
            a = await http.ws_connect(f"{server.url}ws")
            b = await http.ws_connect(f"{server.url}ws")
            await asyncio.to_thread(wait_for, lambda: len(hub.clients) == 3, "three clients")
            for _ in range(n):
                text = await asyncio.to_thread(server.call, hub.publish)
                published.append(json.loads(text)["seq"])
                for name, ws in (("a", a), ("b", b)):
                    while True:  # a reader gets every state, in order (and the ones
                        seq = json.loads((await ws.receive()).data)["seq"]  # at connect)
                        if seq >= published[-1]:
                            break
                    received[name].append(seq)
                size = await asyncio.to_thread(
                    server.call, lambda: slow.transport.get_write_buffer_size()
                )
                buffered.append(size)
                books.append(await asyncio.to_thread(server.call, books_now))
            await a.close()
            await b.close()

    try:
        asyncio.run(run())
    finally:
        stalled.close()
        server.stop()
    assert received["a"] == received["b"] == published  # the others were not held up
    assert all(served for *_, served in books)  # offered every state to the end
    for offered, dropped, queued, sent, _ in books:  # each state dropped, queued, sent or
        assert queued <= QUEUE_DEPTH  # being sent (one at most); the queue at its bound
        assert offered - (dropped + queued + sent) in (0, 1), (offered, dropped, queued, sent)
    offered, dropped, _, sent, _ = (list(column) for column in zip(*books, strict=True))
    third = 2 * n // 3
    assert offered[-1] - offered[third] == n - 1 - third  # one offer per publish
    assert sent[-1] == sent[third]  # it stalled: for the last third nothing went out
    # ... and those states were dropped, not kept (but the queue's few)
    assert dropped[-1] - dropped[third] >= offered[-1] - offered[third] - QUEUE_DEPTH
    size = len(hub.last or "")
    bound = 2 * 65536 + 2 * size  # aiohttp's write-buffer limit plus a message in flight
    assert max(buffered) <= bound, (max(buffered), bound)


# --- the page in a browser ----------------------------------------------------------------------


class Page:
    """Headless Chromium driven over the DevTools protocol (aiohttp's WebSocket client)."""

    def __init__(self, profile: Path, size: tuple[int, int] = (1400, 1000)) -> None:
        profile.mkdir(parents=True, exist_ok=True)
        self.profile = profile
        self.process = subprocess.Popen(
            [
                str(CHROMIUM),
                *CHROMIUM_FLAGS,
                f"--user-data-dir={profile}",
                f"--window-size={size[0]},{size[1]}",
                "--hide-scrollbars",
                "--remote-debugging-address=127.0.0.1",
                "--remote-debugging-port=0",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        port_file = profile / "DevToolsActivePort"
        wait_for(port_file.exists, "Chromium's DevTools port", 120.0)
        wait_for(lambda: len(port_file.read_text().split()) >= 2, "the port written", 10.0)
        self.port = int(port_file.read_text().split()[0])
        self._id = 0

    def close(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(20)
        except subprocess.TimeoutExpired:
            self.process.kill()

    async def connect(self, http: aiohttp.ClientSession) -> None:
        async with http.get(f"http://127.0.0.1:{self.port}/json/list") as response:
            targets = await response.json(content_type=None)
        page = next(t for t in targets if t["type"] == "page")
        self.ws = await http.ws_connect(page["webSocketDebuggerUrl"], max_msg_size=0)

    async def send(self, method: str, **params) -> dict:
        self._id += 1
        await self.ws.send_json({"id": self._id, "method": method, "params": params})
        while True:
            reply = await self.ws.receive_json()
            if reply.get("id") == self._id:
                assert "error" not in reply, reply
                return reply["result"]

    async def evaluate(self, expression: str):
        result = await self.send("Runtime.evaluate", expression=expression, returnByValue=True)
        return result["result"].get("value")


class _Dom(HTMLParser):
    """Text by element id, from a DOM dump."""

    def __init__(self) -> None:
        super().__init__()
        self.text: dict[str, str] = {}
        self._open: list[str | None] = []

    def handle_starttag(self, tag: str, attrs: list) -> None:
        if tag in ("br", "meta", "link", "input", "img"):
            return
        ident = dict(attrs).get("id")
        self._open.append(ident)
        if ident:
            self.text.setdefault(ident, "")

    def handle_endtag(self, tag: str) -> None:
        if self._open and tag not in ("br", "meta", "link", "input", "img"):
            self._open.pop()

    def handle_data(self, data: str) -> None:
        for ident in self._open:
            if ident:
                self.text[ident] += data


@needs_chromium
def test_the_page_in_chromium_during_a_replay(model, tmp_path):
    out = Path(os.environ.get("CRANE_MONITOR_SCREENSHOTS", tmp_path))
    out.mkdir(parents=True, exist_ok=True)
    page = Page(tmp_path / "chromium")
    monitor = None
    try:
        log = str(SESSION.relative_to(ROOT))
        command = [str(Path(sys.executable).parent / "crane-gateway"), "monitor", log]
        monitor = subprocess.Popen(
            [*command, "--speed", "2", "--web", "127.0.0.1:0"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        line = monitor.stderr.readline()
        match = re.search(r"serving (http://127\.0\.0\.1:\d+/)", line)
        assert match, line
        url = match.group(1)
        threading.Thread(target=monitor.stdout.read, daemon=True).start()  # the piped lines

        async def drive() -> tuple[str, bytes, dict]:
            async with aiohttp.ClientSession() as http:
                await page.connect(http)
                await page.send("Page.navigate", url=url)
                for _ in range(3000):  # a bound against a hang, not a timing assertion
                    live = await page.evaluate("document.body && document.body.dataset.seenLive")
                    ended = await page.evaluate("document.body && document.body.dataset.ended")
                    if ended == "true":
                        break
                    await asyncio.sleep(0.05)
                dom = await page.evaluate("document.documentElement.outerHTML")
                shot = await page.send("Page.captureScreenshot", format="png")
                async with http.get(f"{url}snapshot.json") as response:
                    final = await response.json()
                assert live == "true"  # it drew while the log was still playing
                return dom, base64.b64decode(shot["data"]), final

        dom, png, final = asyncio.run(drive())
    finally:
        if monitor is not None:
            monitor.terminate()
            monitor.wait(20)
        page.close()
    (out / "monitor-web.png").write_bytes(png)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    (tmp_path / "monitor-web.html").write_text(dom, encoding="utf-8")
    parsed = _Dom()
    parsed.feed(dom)
    text = parsed.text
    assert text["mode"] == "LIMITING"
    assert text["stop"] == "none"
    stops = LOG.stops()
    assert stops[-1][1] in text["last-stop"]
    assert all(reason in text["events"] for _, reason in stops)
    assert text["playback"] == "end of log"
    assert f"{LOG.frames:,} frames" in text["clock"]
    wb = float(text["wb-fused"])
    assert wb == final["wb"]["fused"]  # the page shows the stream's value
    analysis = analyze_log(SESSION, model)
    t_page = _last_page0_s()
    expected = analysis.wb_fused[bisect.bisect_right(analysis.t_s, t_page) - 1]
    assert abs(wb - expected) <= HALF_STEP + 1e-9, (wb, expected)
    assert 'class="edge governing"' in dom and "<circle" in dom  # contour and CoG drawn


def _last_page0_s() -> float:
    codec = Codec()
    t0 = last = None
    for msg in can.LogReader(str(SESSION)):
        t0 = msg.timestamp if t0 is None else t0
        d = codec.decode(msg.arbitration_id, msg.data)
        if d.message == STATUS and WB_FUSED in dict(d.reading.signals):
            last = msg.timestamp - t0
    assert last is not None
    return last


# --- a live bus: the monitor sends nothing -------------------------------------------------------


class _ReadOnly(can.BusABC):
    """The monitor's bus: a virtual bus whose ``send`` raises (and is recorded)."""

    def __init__(self, channel: str) -> None:
        self._bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.sends: list[can.Message] = []
        super().__init__(channel=channel)

    def _recv_internal(self, timeout):
        return self._bus.recv(timeout), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sends.append(msg)
        raise AssertionError("the monitor sent a frame")

    def shutdown(self) -> None:
        super().shutdown()
        self._bus.shutdown()


def test_on_a_live_bus_the_monitor_sends_nothing(params):
    channel = f"monitor-{uuid.uuid4().hex}"
    sender = can.Bus(interface="virtual", channel=channel)
    observer = can.Bus(interface="virtual", channel=channel)
    bus = _ReadOnly(channel)
    codec = Codec()
    state = MonitorState(build_config(codec, params), codec.check_e2e)
    feed = Feed(state, codec, Playback("bus", f"virtual {channel}"), time.time)
    reader = BusReader(bus, feed).start()
    server = WebServer(feed, "127.0.0.1", 0).start()
    frames = [m for _, m in zip(range(3000), can.LogReader(str(SESSION)), strict=False)]
    seen: list[can.Message] = []
    try:

        async def watch() -> dict:
            async with aiohttp.ClientSession() as http, http.ws_connect(f"{server.url}ws") as ws:
                for msg in frames:
                    sender.send(
                        can.Message(
                            arbitration_id=msg.arbitration_id,
                            data=msg.data,
                            is_extended_id=msg.is_extended_id,
                        )
                    )
                await asyncio.to_thread(
                    wait_for, lambda: feed.state.frames == len(frames), "all frames taken"
                )
                while True:
                    snap = json.loads((await ws.receive()).data)
                    if snap["frames"] == len(frames):
                        return snap

        snap = asyncio.run(watch())
        while (msg := observer.recv(0.2)) is not None:
            seen.append(msg)
    finally:
        server.stop()
        reader.stop()
        for b in (bus, sender, observer):
            b.shutdown()
    assert bus.sends == []
    assert [(m.arbitration_id, bytes(m.data)) for m in seen] == [
        (m.arbitration_id, bytes(m.data)) for m in frames
    ]  # only the sender's frames were on the bus
    sent_modes = [
        d.reading.mode.name
        for d in (codec.decode(m.arbitration_id, m.data) for m in frames)
        if d.message == LIMITS
    ]
    assert snap["source"]["kind"] == "bus" and snap["mode"] == sent_modes[-1]
    assert snap["wb"]["fused"] is not None
