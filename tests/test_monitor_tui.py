"""The terminal view as a person sees it: textual's pilot runs the real app over the shipped
closed-loop session played through the real frame source, and the test reads the
composited screen text.

The Wb on screen is the gateway's own WbFused from GatewayStatus: an int16 in 0.001
steps, rounded to the nearest step when the gateway encodes it, shown with its three
decimals. ``analyze`` recomputes the core's unrounded float from the same log, so the
two agree within half a step (0.0005) at the moment that page was sent: the last
decision of analyze's at or before the frame's time.

Set CRANE_MONITOR_SCREENSHOTS=DIR to write the screenshot there (the README's come from
``CRANE_MONITOR_SCREENSHOTS=docs/img``); it goes to the test's temporary folder otherwise.
"""

from __future__ import annotations

import asyncio
import bisect
import io
import os
import re
import subprocess
from pathlib import Path

import can
import pytest
from rich.console import Console
from rigs import ShippedLog

from gateway.cli.monitor import _log_messages
from gateway.monitor.source import Feed, LogClock, LogPlayer, Playback, build_config
from gateway.monitor.state import WB_FUSED, MonitorState
from gateway.monitor.tui import FULL_SIZE, MonitorApp
from gateway.network.codec import Codec
from gateway.network.messages import STATUS
from gateway.shell.analysis import analyze_log

ROOT = Path(__file__).resolve().parents[1]
SESSION = ROOT / "sessions" / "slew_overload_closed_loop.log"
LOG = ShippedLog(SESSION)
CHROMIUM = Path("/usr/bin/chromium")
HALF_STEP = 0.0005  # half of WbFused's 0.001 resolution (the DBC's scale)


@pytest.fixture(scope="module")
def analysis(model):
    return analyze_log(SESSION, model)


def last_status_page0_s(until_s: float | None = None) -> float:
    """When the last GatewayStatus page 0 (WbFused) was sent, from the first frame."""
    codec = Codec()
    t0 = None
    last = None
    for msg in can.LogReader(str(SESSION)):
        t0 = msg.timestamp if t0 is None else t0
        t = msg.timestamp - t0
        if until_s is not None and t > until_s:
            break
        d = codec.decode(msg.arbitration_id, msg.data)
        if d.message == STATUS and WB_FUSED in dict(d.reading.signals):
            last = t
    assert last is not None
    return last


def analyze_wb_at(analysis, t_s: float) -> float:
    i = bisect.bisect_right(analysis.t_s, t_s) - 1
    return analysis.wb_fused[i]


def screen_text(app: MonitorApp) -> str:
    """The whole composited screen as plain text (as textual's own screenshot makes it)."""
    width, height = app.size
    console = Console(
        width=width,
        height=height,
        file=io.StringIO(),
        record=True,
        force_terminal=True,
        color_system="truecolor",
        legacy_windows=False,
    )
    console.print(app.screen._compositor.render_update(full=True))
    return console.export_text()


def make_app(params, speed: float, until_s: float | None = None) -> tuple[MonitorApp, LogPlayer]:
    codec = Codec()
    state = MonitorState(build_config(codec, params), codec.check_e2e)
    clock = LogClock(speed)
    feed = Feed(
        state, codec, Playback("log", str(SESSION.relative_to(ROOT)), speed, until_s), clock
    )
    player = LogPlayer(_log_messages(str(SESSION)), feed, clock, until_s)
    return MonitorApp(feed, player), player


async def play_to_the_end(app: MonitorApp, player: LogPlayer, pilot) -> str:
    player.start()
    for _ in range(2000):  # a bound against a hang, not a timing assertion
        await pilot.pause(0.02)
        if player.ended:
            break
    assert player.ended
    app.tick()  # the last state, drawn
    await pilot.pause()
    return screen_text(app)


def shown_wb(text: str) -> float:
    match = re.search(r"fused\s+(-?\d+\.\d{3})\s", text)
    assert match, text
    return float(match.group(1))


def test_after_the_stops_the_screen_shows_mode_stop_reason_and_analyzes_wb(params, analysis):
    async def run() -> str:
        app, player = make_app(params, speed=50.0)
        async with app.run_test(size=(160, 50)) as pilot:
            return await play_to_the_end(app, player, pilot)

    text = asyncio.run(run())
    assert re.search(r"Mode\s+LIMITING", text), text
    stops = LOG.stops()
    (last_s, last_reason) = stops[-1]
    assert re.search(rf"Stop\s+none\s+\(last {last_reason} at {last_s:.2f} s\)", text), text
    for t_s, reason in stops:
        assert re.search(rf"{t_s:.2f} s stop\s+{reason}", text), reason
    assert "end of log" in text and f"{LOG.frames:,} frames" in text
    wb = shown_wb(text)
    expected = analyze_wb_at(analysis, last_status_page0_s())
    assert abs(wb - expected) <= HALF_STEP + 1e-9, (wb, expected)
    assert re.search(r"governing axis k\d", text)
    assert "Ry1" in text and "inner arm" in text and "SlewEncoder" in text


def test_during_the_first_stop_the_screen_shows_it(params, analysis):
    first_s, reason = LOG.stops()[0]
    until_s = first_s + 0.1  # the stop holds longer than this

    async def run() -> str:
        app, player = make_app(params, speed=50.0, until_s=until_s)
        async with app.run_test(size=(160, 50)) as pilot:
            return await play_to_the_end(app, player, pilot)

    text = asyncio.run(run())
    assert re.search(r"Mode\s+STOP", text), text
    assert re.search(rf"Stop\s+{reason}", text), text
    wb = shown_wb(text)
    expected = analyze_wb_at(analysis, last_status_page0_s(until_s))
    assert abs(wb - expected) <= HALF_STEP + 1e-9, (wb, expected)


@pytest.mark.parametrize("size", [(99, 40), (160, 31), (40, 12), (20, 5), (1, 1)])
def test_a_small_terminal_gets_the_compact_layout(params, size):
    async def run() -> tuple[str, bool]:
        app, player = make_app(params, speed=50.0)
        async with app.run_test(size=size) as pilot:
            text = await play_to_the_end(app, player, pilot)
            return text, app.screen.has_class("compact")

    text, compact = asyncio.run(run())
    assert compact
    if size[0] >= 40 and size[1] >= 12:
        assert re.search(r"Mode LIMITING\s+Stop none", text), text
        assert "Wb fused" in text


def test_resizing_while_it_plays_switches_layouts(params):
    async def run() -> list[bool]:
        app, player = make_app(params, speed=5.0)
        seen = []
        async with app.run_test(size=(160, 50)) as pilot:
            player.start()
            for width, height in ((160, 50), (50, 14), (3, 2), (FULL_SIZE[0], FULL_SIZE[1])):
                await pilot.resize_terminal(width, height)
                await pilot.pause(0.05)
                app.tick()
                await pilot.pause()
                screen_text(app)  # draws without failing at every size
                seen.append(app.screen.has_class("compact"))
            player.stop()
        return seen

    assert asyncio.run(run()) == [False, True, True, False]


def test_space_pauses_and_resumes_the_log(params):
    async def run() -> tuple[str, str, str]:
        app, player = make_app(params, speed=1.0)
        async with app.run_test(size=(160, 50)) as pilot:
            player.start()
            for _ in range(500):
                await pilot.pause(0.02)
                if app.shown is not None and app.shown.frames > 0:
                    break
            await pilot.press("space")
            await pilot.pause(0.2)
            app.tick()
            await pilot.pause()
            paused = screen_text(app)
            await pilot.pause(0.2)
            app.tick()
            await pilot.pause()
            still = screen_text(app)
            await pilot.press("space")
            app.tick()
            await pilot.pause()
            resumed = screen_text(app)
            player.stop()
        return paused, still, resumed

    paused, still, resumed = asyncio.run(run())
    assert "[paused]" in paused and "[paused]" not in resumed

    def clock(text: str) -> str:
        return re.search(r"t (\d+\.\d\d) s", text).group(1)

    assert clock(paused) == clock(still)  # the log's clock stands while paused


def test_a_screenshot_of_the_terminal_view(params, tmp_path):
    """The screen at the first stop as SVG (textual) and PNG (headless Chromium)."""
    first_s, reason = LOG.stops()[0]
    if not CHROMIUM.exists():
        pytest.skip("/usr/bin/chromium missing (apt-get install chromium; .ci/run does)")
    out = Path(os.environ.get("CRANE_MONITOR_SCREENSHOTS", tmp_path))
    out.mkdir(parents=True, exist_ok=True)
    svg = tmp_path / "monitor-tui.svg"

    async def run() -> None:
        app, player = make_app(params, speed=50.0, until_s=first_s + 0.1)
        async with app.run_test(size=(160, 50)) as pilot:
            await play_to_the_end(app, player, pilot)
            app.save_screenshot(filename=svg.name, path=str(tmp_path))

    asyncio.run(run())
    text = svg.read_text(encoding="utf-8")
    # rich's SVG asks a CDN for its web font: drop that, the machine's monospace serves
    svg.write_text(re.sub(r"@font-face\s*\{[^}]*\}", "", text), encoding="utf-8")
    box = re.search(r'viewBox="0 0 ([\d.]+) ([\d.]+)"', text)
    assert box
    width, height = (round(float(v)) for v in box.groups())
    png = out / "monitor-tui.png"
    svg_to_png(svg, png, width, height, tmp_path / "chromium")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert reason in text


#: Headless, and nothing that would try the network (the machine has none).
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


def svg_to_png(svg: Path, png: Path, width: int, height: int, profile: Path) -> None:
    subprocess.run(
        [
            str(CHROMIUM),
            *CHROMIUM_FLAGS,
            f"--user-data-dir={profile}",
            f"--window-size={width},{height}",
            f"--screenshot={png}",
            "--hide-scrollbars",
            svg.resolve().as_uri(),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
