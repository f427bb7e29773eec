"""The terminal view: a full-screen textual app over a ``Feed``.

It redraws at ``REDRAW_HZ`` from the feed's latest snapshot, whatever the bus rate: the
readers fold frames in on their own threads, the app only reads. Each panel draws itself
at its own size (``draw.py``); below ``FULL_SIZE`` the panels give way to one compact
panel, and anything down to 1 x 1 draws what fits rather than failing.

Keys: ``q`` (or Ctrl-C) quits, ``space`` pauses and resumes a log's playback.
"""

from __future__ import annotations

from collections.abc import Callable

from rich.text import Text
from textual import events
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.widget import Widget

from gateway.monitor import draw
from gateway.monitor.source import Feed, LogPlayer, Playback
from gateway.monitor.state import Snapshot

#: Redraws per second (10 to 20 Hz: smooth to the eye, cheap for the host).
REDRAW_HZ = 10.0
#: Smaller than this (columns, rows): the compact layout.
FULL_SIZE = (100, 32)


def header(snap: Snapshot, playback: Playback) -> str:
    """One line: the source, where it is, how many frames."""
    where = f"{playback.kind} {playback.name}"
    if playback.speed is not None and playback.speed != 1:
        where += f" x{playback.speed:g}"
    t = "-" if snap.t_s is None else f"{snap.t_s:.2f} s"
    state = ""
    if playback.ended and playback.until_s is not None:
        state = f"  [held at --until {playback.until_s:g} s]"
    elif playback.ended:
        state = "  [end of log]"
    elif playback.paused:
        state = "  [paused]"
    if playback.broke:
        state += f"  [stopped: {playback.broke}]"
    bad = f", {snap.invalid_frames:,} invalid" if snap.invalid_frames else ""
    return f"{where}  t {t}  {snap.frames:,} frames{bad}{state}"


class Panel(Widget):
    """A bordered panel that draws the app's current snapshot at its own size."""

    DEFAULT_CSS = """
    Panel { border: round $primary-darken-1; padding: 0 1; height: 1fr; width: 1fr; }
    """

    def __init__(self, title: str, paint: Callable[[Snapshot, int, int], Text], *, id: str) -> None:
        super().__init__(id=id)
        self.border_title = title
        self._paint = paint
        self._text: Text | None = None
        self._for: tuple[int, int] = (-1, -1)  # the size _text was drawn for

    def update_from(self, snap: Snapshot) -> None:
        """Draw ``snap``; refresh only if the picture changed (textual's compositing of a
        panel costs far more than drawing it)."""
        size = self.content_size
        text = self._paint(snap, size.width, size.height)
        if text != self._text or self._for != (size.width, size.height):
            self._text, self._for = text, (size.width, size.height)
            self.refresh()

    def render(self) -> Text:
        snap = getattr(self.app, "shown", None)
        if snap is None:
            return Text("waiting for frames", "dim")
        size = self.content_size
        if self._text is None or self._for != (size.width, size.height):  # resized
            self._text, self._for = (
                self._paint(snap, size.width, size.height),
                (size.width, size.height),
            )
        return self._text


class Line(Widget):
    """The header and the footer: one line of text from the app."""

    DEFAULT_CSS = "Line { height: 1; width: 1fr; }"

    def __init__(self, paint: Callable[[], Text], *, id: str) -> None:
        super().__init__(id=id)
        self._paint = paint

    def render(self) -> Text:
        return self._paint()


class MonitorApp(App[None]):
    """``crane-gateway monitor`` in a terminal."""

    TITLE = "crane-gateway monitor"
    CSS = """
    #full { height: 1fr; }
    #top { height: 1fr; min-height: 12; }
    #middle { height: 8; }
    #bottom { height: 1fr; min-height: 6; }
    #wb { width: 3fr; }
    #contour { width: 2fr; }
    #ry { width: 2fr; }
    #limits { width: 3fr; }
    #state { width: 3fr; }
    #events { width: 2fr; }
    #sensors { width: 3fr; }
    #compact { display: none; border: none; padding: 0; }
    Screen.compact #full { display: none; }
    Screen.compact #compact { display: block; }
    #head { background: $primary-darken-2; color: $text; }
    #foot { color: $text-muted; }
    """
    BINDINGS = [  # noqa: RUF012 (textual's declared class attribute)
        Binding("q", "quit", "quit"),
        Binding("ctrl+c", "quit", "quit", show=False, priority=True),  # as any CLI tool
        Binding("space", "pause", "pause / resume"),
    ]

    def __init__(
        self, feed: Feed, player: LogPlayer | None = None, web_url: str | None = None
    ) -> None:
        super().__init__()
        self.feed = feed
        self.player = player
        self.web_url = web_url  # shown in the footer: the full screen hides stderr
        self.shown: Snapshot | None = None
        self.playback: Playback = feed.playback
        self.redraws = 0

    def compose(self) -> ComposeResult:
        yield Line(self._head, id="head")
        with Vertical(id="full"):
            with Horizontal(id="top"):
                yield Panel("Wb (stability indicator), last 60 s", self._wb, id="wb")
                yield Panel("support contour, CoG and trail (plan)", self._contour, id="contour")
            with Horizontal(id="middle"):
                yield Panel("reactions", lambda s, w, h: draw.reactions(s, w), id="ry")
                yield Panel("limits in force", lambda s, w, h: draw.limits(s, w), id="limits")
                yield Panel("gateway", lambda s, w, h: draw.state(s), id="state")
            with Horizontal(id="bottom"):
                yield Panel("last events", lambda s, w, h: draw.events(s, h), id="events")
                yield Panel(
                    "messages: status, age of the last valid frame",
                    lambda s, w, h: draw.sensors(s, h, w),
                    id="sensors",
                )
        yield Panel("", self._compact, id="compact")
        yield Line(self._foot, id="foot")

    def on_mount(self) -> None:
        self._layout_for(self.size.width, self.size.height)
        self.tick()
        self.set_interval(1.0 / REDRAW_HZ, self.tick)

    def on_resize(self, event: events.Resize) -> None:
        self._layout_for(event.size.width, event.size.height)

    def _layout_for(self, width: int, height: int) -> None:
        small = width < FULL_SIZE[0] or height < FULL_SIZE[1]
        self.screen.set_class(small, "compact")

    def tick(self) -> None:
        """Take the feed's snapshot and redraw (``REDRAW_HZ``)."""
        snap, playback = self.feed.view()
        same = self.shown is not None and (snap.frames, snap.t_s, playback) == (
            self.shown.frames,
            self.shown.t_s,
            self.playback,
        )
        self.shown, self.playback = snap, playback
        if same:  # a held log, or a quiet bus whose clock is the log's: nothing to redraw
            return
        self.redraws += 1
        compact = self.screen.has_class("compact")
        for panel in self.query(Panel):
            if (panel.id == "compact") == compact:  # the hidden layout is not drawn
                panel.update_from(snap)
        for line in self.query(Line):
            line.refresh()

    def action_pause(self) -> None:
        if self.player is not None:
            self.player.toggle_pause()
            self.tick()

    # --- what the panels draw -------------------------------------------------------------

    def _head(self) -> Text:
        if self.shown is None:
            return Text(" waiting for frames")
        return Text(" " + header(self.shown, self.playback), "bold")

    def _foot(self) -> Text:
        keys = " q quit" + ("   space pause/resume" if self.player is not None else "")
        if self.web_url:
            keys += f"   web view {self.web_url}"
        return Text(keys)

    def _wb(self, snap: Snapshot, width: int, height: int) -> Text:
        out = draw.gauges(snap, width)
        if height > 6:
            out.append("\n")
            out.append_text(draw.trend(snap, width, height - 5))
            out.append("\n")
            out.append("fused ", "bold white")
            out.append("model ", "blue")
            out.append("measured ", "green")
            out.append("stop bound ", "red")
            out.append("warning band", "yellow")
        return out

    def _contour(self, snap: Snapshot, width: int, height: int) -> Text:
        axis = f"governing axis k{snap.tip_axis}" if snap.tip_axis else "governing axis -"
        cog = "-" if snap.cog_m is None else f"({snap.cog_m[0]:.2f}, {snap.cog_m[1]:.2f}) m"
        out = draw.contour(snap, width, height - 1)
        out.append("\n" if out.plain else "")
        out.append(f"{axis}   CoG {cog}", "bold")
        return out

    def _compact(self, snap: Snapshot, width: int, height: int) -> Text:
        return draw.compact(snap, width, height)
