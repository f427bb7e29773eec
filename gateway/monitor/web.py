"""The web view: a local page and the snapshot streamed to it over a WebSocket (aiohttp).

Why aiohttp: one well-kept asyncio package that is both the HTTP server and the
WebSocket endpoint, with flow control on every connection, and nothing else to install
(starlette needs uvicorn and its own WebSocket dependency beside it).

Theory of operation
-------------------
The server runs its own asyncio loop on its own thread, so neither the terminal view nor
a browser can hold up the bus reader: the reader folds frames into the feed on its
thread, and the server only takes snapshots.

- ``Hub.run`` makes one JSON text of the feed's snapshot ``PUBLISH_HZ`` times a second
  and offers it to every client (while there is one; a new one gets the state at once).
- Each client has a bounded queue (``QUEUE_DEPTH``): offering to a full one drops its
  oldest state (each message is a whole state, so a newer one supersedes it), and its own
  task sends from it. A client that stops reading blocks only its own task (aiohttp waits
  for the socket to drain past its write-buffer limit), its queue stays at the bound, and
  the others are served as before. ``heartbeat`` closes a connection that stops
  answering pings.

Routes: ``/`` the page, ``/static/...`` its script and style (all in the package: a crane
has no internet, nothing comes from a CDN), ``/ws`` the stream, ``/snapshot.json`` one
snapshot, ``/schema.json`` the stream's JSON schema.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
from collections import deque
from importlib import resources
from pathlib import Path
from typing import Any

from aiohttp import WSMsgType, web

from gateway.errors import ConfigError
from gateway.monitor.source import Feed

#: Stream rate (at most 20 Hz: what the eye can follow).
PUBLISH_HZ = 20.0
#: States waiting per client; a full queue drops its oldest.
QUEUE_DEPTH = 2
#: Browsers served at once (each costs a task and a queue).
MAX_CLIENTS = 32
#: A client that answers no ping within this is closed (s).
HEARTBEAT_S = 10.0

STATIC = Path(str(resources.files("gateway.monitor") / "static"))
LOOPBACK = frozenset({"127.0.0.1", "localhost", "::1"})


def dumps(message: dict[str, Any]) -> str:
    """One stream message as JSON text (NaN never gets here: the model maps it to null)."""
    return json.dumps(message, separators=(",", ":"), allow_nan=False)


class Client:
    """One browser: a bounded queue of JSON texts, newest last. Every state offered is
    dropped, queued, sent or being sent (``_send_loop`` has taken it, its ``send_str``
    not done): ``offered == dropped + len(queue) + sent + (0 or 1)``."""

    def __init__(
        self, depth: int = QUEUE_DEPTH, transport: asyncio.BaseTransport | None = None
    ) -> None:
        self.queue: deque[str] = deque(maxlen=depth)
        self.transport = transport  # its connection (a test looks at what it buffers)
        self.ready = asyncio.Event()
        self.offered = 0
        self.sent = 0
        self.dropped = 0

    def offer(self, text: str) -> None:
        self.offered += 1
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1  # deque(maxlen) drops the oldest itself
        self.queue.append(text)
        self.ready.set()


class Hub:
    """Makes the stream's messages and hands them to every client."""

    def __init__(self, feed: Feed, rate_hz: float = PUBLISH_HZ) -> None:
        self.feed = feed
        self.period_s = 1.0 / rate_hz
        self.clients: set[Client] = set()
        self.published = 0
        self.last: str | None = None

    def publish(self) -> str:
        """The feed's snapshot now, offered to every client; returns the text."""
        message = self.feed.as_json()
        message["seq"] = self.published
        text = dumps(message)
        self.published += 1
        self.last = text
        for client in self.clients:
            client.offer(text)
        return text

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            due = loop.time() + self.period_s
            if self.clients:  # nobody watching: no JSON to make
                self.publish()
            await asyncio.sleep(max(0.0, due - loop.time()))


async def _send_loop(ws: web.WebSocketResponse, client: Client) -> None:
    while not ws.closed:
        await client.ready.wait()
        client.ready.clear()
        while client.queue:
            await ws.send_str(client.queue.popleft())
            client.sent += 1


def make_app(hub: Hub) -> web.Application:
    """The aiohttp application: the page, its files, the stream."""

    async def index(request: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC / "index.html")

    async def snapshot(request: web.Request) -> web.Response:
        return web.Response(text=dumps(hub.feed.as_json()), content_type="application/json")

    async def schema(request: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC / "snapshot.schema.json")

    async def stream(request: web.Request) -> web.StreamResponse:
        if len(hub.clients) >= MAX_CLIENTS:
            raise web.HTTPServiceUnavailable(text="too many viewers")
        ws = web.WebSocketResponse(heartbeat=HEARTBEAT_S, compress=False)
        await ws.prepare(request)
        client = Client(transport=request.transport)
        client.offer(hub.publish())  # the state at once, not at the next tick
        hub.clients.add(client)
        sender = asyncio.create_task(_send_loop(ws, client))
        try:
            async for msg in ws:  # the page sends nothing; this notices the close
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            hub.clients.discard(client)
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError, ConnectionError):
                await sender
        return ws

    app = web.Application()
    app.router.add_get("/", index)
    app.router.add_get("/snapshot.json", snapshot)
    app.router.add_get("/schema.json", schema)
    app.router.add_get("/ws", stream)
    app.router.add_static("/static/", STATIC, show_index=False)
    return app


class WebServer:
    """The web view on its own thread and event loop. ``start`` returns once listening
    (or raises ConfigError naming HOST:PORT); ``stop`` closes every connection."""

    def __init__(
        self,
        feed: Feed,
        host: str,
        port: int,
        *,
        rate_hz: float = PUBLISH_HZ,
        autopublish: bool = True,
    ) -> None:
        self.hub = Hub(feed, rate_hz)
        self.host, self.port = host, port
        self.autopublish = autopublish  # False: the caller publishes (tests)
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._done: asyncio.Event | None = None
        self._thread = threading.Thread(target=self._main, name="monitor-web", daemon=True)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    @property
    def loopback_only(self) -> bool:
        return self.host in LOOPBACK or self.host.startswith("127.")

    def start(self) -> WebServer:
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            raise ConfigError(
                "--web", "", f"{self.host}:{self.port}: cannot listen: {self._error}"
            ) from self._error
        return self

    def call(self, fn: Any, *args: Any) -> Any:
        """Run ``fn(*args)`` on the server's loop and return its result (tests, bench)."""
        assert self._loop is not None

        async def run() -> Any:
            return fn(*args)

        return asyncio.run_coroutine_threadsafe(run(), self._loop).result()

    def stop(self) -> None:
        if self._loop is not None and self._done is not None:
            self._loop.call_soon_threadsafe(self._done.set)
        self._thread.join(5.0)

    def _main(self) -> None:
        try:
            asyncio.run(self._serve())
        except BaseException as exc:  # reported to start(); nothing else to tell it to
            self._error = exc
            self._ready.set()

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._done = asyncio.Event()
        runner = web.AppRunner(
            make_app(self.hub), handle_signals=False, access_log=None, shutdown_timeout=0.5
        )
        await runner.setup()
        try:
            site = web.TCPSite(runner, self.host, self.port)
            await site.start()
            self.port = runner.addresses[0][1]
            self._ready.set()
            ticker = asyncio.create_task(self.hub.run()) if self.autopublish else None
            await self._done.wait()
            if ticker is not None:
                ticker.cancel()
        finally:
            await runner.cleanup()
