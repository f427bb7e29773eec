"""The terminal view's pictures: a snapshot in, rich ``Text`` of a given size out.

Pure functions of (snapshot, width, height), so the TUI's panels redraw from the latest
snapshot at their own size and a test can render them without a terminal. Every function
copes with any size, 0 x 0 included (it returns less, never raises). The plan view and
the trend are drawn in braille cells (2 x 4 dots a character): a terminal cell is about
twice as tall as wide, so a dot is about square and the contour keeps its shape.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from rich.text import Text

from gateway.crane.joints import JOINTS, ROTARY_JOINTS, from_si
from gateway.monitor.state import EventKind, Snapshot

#: The Wb gauges' scale (linear; a value beyond is shown at the end with an arrow).
GAUGE_LOW, GAUGE_HIGH = -0.1, 0.5

_DOTS = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))
_JOINT_LABEL = {
    "slew": "slew",
    "inner": "inner arm",
    "outer": "outer arm",
    "telescope": "telescope",
}
_MODE_STYLE = {"NORMAL": "bold green", "LIMITING": "bold yellow", "STOP": "bold white on red"}
_MODE_STYLE["FAULT"] = "bold white on magenta"


def fmt(value: float | None, digits: int = 3, unit: str = "") -> str:
    """A number for a person, ``-`` where there is none."""
    if value is None or math.isnan(value):
        return "-"
    return f"{value:.{digits}f}{unit}"


class Braille:
    """A dot canvas of ``cols`` x ``rows`` characters (2 x 4 dots each), one style a cell."""

    def __init__(self, cols: int, rows: int) -> None:
        self.cols, self.rows = max(0, cols), max(0, rows)
        self.width, self.height = 2 * self.cols, 4 * self.rows
        self._bits = [[0] * self.cols for _ in range(self.rows)]
        self._style: list[list[str]] = [[""] * self.cols for _ in range(self.rows)]
        self._chars: dict[tuple[int, int], tuple[str, str]] = {}

    def dot(self, x: float, y: float, style: str = "") -> None:
        """Set the dot at (x, y), dots from the top left."""
        px, py = round(x), round(y)
        if 0 <= px < self.width and 0 <= py < self.height:
            row, col = py // 4, px // 2
            self._bits[row][col] |= _DOTS[py % 4][px % 2]
            if style:
                self._style[row][col] = style

    def line(self, x0: float, y0: float, x1: float, y1: float, style: str = "") -> None:
        steps = max(1, round(max(abs(x1 - x0), abs(y1 - y0))))
        for i in range(steps + 1):
            f = i / steps
            self.dot(x0 + (x1 - x0) * f, y0 + (y1 - y0) * f, style)

    def char(self, x: float, y: float, text: str, style: str = "") -> None:
        """Put ``text`` over the cells from the one holding dot (x, y) rightwards."""
        col, row = math.floor(x / 2), math.floor(y / 4)
        for i, ch in enumerate(text):
            if 0 <= col + i < self.cols and 0 <= row < self.rows:
                self._chars[(row, col + i)] = (ch, style)

    def text(self) -> Text:
        out = Text()
        chars = self._chars
        for row in range(self.rows):
            bits, styles = self._bits[row], self._style[row]
            run: list[str] = []
            run_style = ""
            for col in range(self.cols):  # runs of one style: one append each
                over = chars.get((row, col))
                if over is not None:
                    ch, style = over
                else:
                    ch, style = (chr(0x2800 + bits[col]) if bits[col] else " "), styles[col]
                if style != run_style and run:
                    out.append("".join(run), run_style)
                    run = []
                run_style = style
                run.append(ch)
            if run:
                out.append("".join(run), run_style)
            if row < self.rows - 1:
                out.append("\n")
        return out


def contour(snap: Snapshot, cols: int, rows: int) -> Text:
    """Plan view (x along the truck to the right, z across it upwards): the support
    contour with its edges k1..k4 (the governing one highlighted), S1..S4, the CoG trail
    and the CoG."""
    if cols < 6 or rows < 3:
        return Text("")
    canvas = Braille(cols, rows)
    supports = snap.supports_m
    points = list(supports) + list(snap.cog_trail_m) + ([snap.cog_m] if snap.cog_m else [])
    xs = [p[0] for p in points]
    zs = [p[1] for p in points]
    margin = 0.35
    x_lo, x_hi = min(xs) - margin, max(xs) + margin
    z_lo, z_hi = min(zs) - margin, max(zs) + margin
    scale = min((canvas.width - 1) / (x_hi - x_lo), (canvas.height - 1) / (z_hi - z_lo))
    x_mid, z_mid = (x_lo + x_hi) / 2, (z_lo + z_hi) / 2

    def at(x: float, z: float) -> tuple[float, float]:
        return (
            (canvas.width - 1) / 2 + (x - x_mid) * scale,
            (canvas.height - 1) / 2 - (z - z_mid) * scale,
        )

    for i in range(len(supports)):
        if snap.tip_axis != i + 1:
            a, b = at(*supports[i]), at(*supports[(i + 1) % len(supports)])
            canvas.line(*a, *b, "grey62")
    for x, z in snap.cog_trail_m:
        canvas.dot(*at(x, z), "cyan")
    if snap.tip_axis:  # drawn last so that it wins the cells it shares
        i = snap.tip_axis - 1
        a, b = at(*supports[i]), at(*supports[(i + 1) % len(supports)])
        canvas.line(*a, *b, "bold red")
        mx, my = (a[0] + b[0]) / 2, (a[1] + b[1]) / 2
        canvas.char(mx, my, f"k{snap.tip_axis}", "bold red")
    cx, cy = canvas.width / 2, canvas.height / 2
    for i, (x, z) in enumerate(supports):
        px, py = at(x, z)
        label = f"S{i + 1}"
        # labels outside the contour, beside their corner
        lx = px + (2 if px >= cx else -2 * len(label) - 2)
        ly = py + (4 if py >= cy else -4)
        canvas.char(lx, ly, label, "bold")
    if snap.cog_m is not None:
        canvas.char(*at(*snap.cog_m), "●", "bold yellow")
    return canvas.text()


def trend(snap: Snapshot, cols: int, rows: int, window_s: float = 60.0) -> Text:
    """Wb of the three channels over the last ``window_s``, with the stop bound and the
    top of the warning band; the value axis on the left."""
    label_w = 7
    rows -= 1  # the time axis
    if cols < label_w + 8 or rows < 2:
        return Text("")
    canvas = Braille(cols - label_w, rows)
    values = [v for p in snap.wb_trend for v in p[1:] if v is not None]
    lo = min([snap.wb_stop - 0.02, *values])
    hi = max([snap.wb_warn + 0.02, *values])
    now = snap.t_s or 0.0
    # until the window has filled, the time axis spans what there is
    span = min(window_s, max(1.0, now - snap.wb_trend[0][0])) if snap.wb_trend else window_s

    def y(v: float) -> float:
        return (canvas.height - 1) * (hi - v) / (hi - lo)

    def x(t: float) -> float:
        return (canvas.width - 1) * (1 - (now - t) / span)

    for px in range(0, canvas.width, 2):
        canvas.dot(px, y(snap.wb_stop), "red")
        canvas.dot(px, y(snap.wb_warn), "yellow")
    for column, style in ((3, "green"), (2, "blue"), (1, "bold white")):  # fused on top
        previous = None
        for p in snap.wb_trend:
            v = p[column]
            if v is None:
                previous = None
                continue
            here = (x(p[0]), y(v))
            if previous is not None:
                canvas.line(*previous, *here, style)
            else:
                canvas.dot(*here, style)
            previous = here
    body = canvas.text().split("\n")
    out = Text()
    for row, line in enumerate(body):
        if row == 0:
            label = f"{hi:+.2f} "
        elif row == len(body) - 1:
            label = f"{lo:+.2f} "
        else:
            label = ""
        out.append(label.rjust(label_w), "dim")
        out.append_text(line)
        out.append("\n")
    axis = f"-{span:.0f} s"
    out.append(" " * label_w + axis + "now".rjust(canvas.cols - len(axis)), "dim")
    return out


def gauge(label: str, value: float | None, stop: float, warn: float, width: int) -> Text:
    """One Wb channel: name, value, and a bar on [GAUGE_LOW, GAUGE_HIGH] in the colour of
    the value's zone (red below the stop bound, yellow in the warning band, green above),
    the zones shown dimmed beyond it."""
    head = f"{label:<9}{fmt(value):>7} "
    out = Text(head, "bold" if label == "fused" else "")
    n = width - len(head)
    if n < 3:
        return out
    span = GAUGE_HIGH - GAUGE_LOW
    filled = -1
    if value is not None:
        filled = round((min(max(value, GAUGE_LOW), GAUGE_HIGH) - GAUGE_LOW) / span * (n - 1))

    def zone(v: float) -> str:
        return "red" if v < stop else "yellow" if v < warn else "green"

    fill = zone(value) if value is not None else ""
    cells: list[tuple[str, str]] = []
    for i in range(n):  # the bar in the value's colour over the zones, dimmed
        if i <= filled:
            ch = "▶" if value is not None and value > GAUGE_HIGH and i == n - 1 else "█"
            cells.append((ch, fill))
        else:
            cells.append(("░", f"dim {zone(GAUGE_LOW + span * (i + 0.5) / n)}"))
    i = 0
    while i < n:  # runs of one style: one append each
        j = i
        while j < n and cells[j][1] == cells[i][1]:
            j += 1
        out.append("".join(c for c, _ in cells[i:j]), cells[i][1])
        i = j
    return out


def gauges(snap: Snapshot, width: int) -> Text:
    out = Text()
    for label, value in (
        ("fused", snap.wb_fused),
        ("model", snap.wb_model),
        ("measured", snap.wb_measured),
    ):
        out.append_text(gauge(label, value, snap.wb_stop, snap.wb_warn, width))
        out.append("\n")
    out.append(
        f"scale {GAUGE_LOW:+.1f} .. {GAUGE_HIGH:+.1f}; stop bound {snap.wb_stop:g}, "
        f"warning band to {snap.wb_warn:g}",
        "dim",
    )
    return out


def _bar(fraction: float, n: int, style: str) -> Text:
    k = round(max(0.0, min(1.0, fraction)) * n)
    return Text("█" * k, style) + Text("░" * (n - k), "dim")


def reactions(snap: Snapshot, width: int) -> Text:
    """Ry1..Ry4 as bars (kN); the least loaded support in yellow."""
    kn = [None if r is None else r / 1e3 for r in snap.reactions_n]
    known = [r for r in kn if r is not None]
    top = max(60.0, 20.0 * math.ceil(max(known, default=0.0) / 20.0))
    least = min(known) if known else None
    out = Text()
    n = max(0, width - 16)
    for i, r in enumerate(kn):
        style = "yellow" if r is not None and r == least else "cyan"
        out.append(f"Ry{i + 1} {fmt(r, 1):>7} kN ")
        if n:
            out.append_text(_bar(0.0 if r is None else r / top, n, style))
        out.append("\n")
    out.append(
        f"min {fmt(None if snap.min_reaction_n is None else snap.min_reaction_n / 1e3, 2)} kN"
        f"  payload {fmt(snap.payload_kg, 0)} kg",
        "dim",
    )
    return out


def limits(snap: Snapshot, width: int) -> Text:
    """The allowed speed per joint and direction (GatewayLimits), with bars."""
    out = Text()
    n = max(0, (width - 28) // 2)
    for i, joint in enumerate(JOINTS):
        out.append(f"{_JOINT_LABEL[joint]:<10}")
        for k, sign in ((0, "+"), (1, "-")):
            pct = None if snap.limits_pct is None else snap.limits_pct[2 * i + k]
            style = "green" if pct == 100 else "red" if pct == 0 else "yellow"
            out.append(f" {sign}{fmt(pct, 0, '%'):>5}", style if pct is not None else "")
            if n:
                out.append(" ")
                out.append_text(_bar(0.0 if pct is None else pct / 100.0, n, style))
        out.append("\n")
    joints = []
    for joint, v in zip(JOINTS, snap.joints, strict=True):
        joints.append(
            fmt(None if v is None else from_si(joint, v), 1, "°")
            if joint in ROTARY_JOINTS
            else fmt(v, 2, " m")
        )
    out.append("joints " + "  ".join(joints), "dim")
    return out


def state(snap: Snapshot) -> Text:
    """Mode, stop reason, active faults by name, the valve controller's watchdog."""
    out = Text("Mode  ")
    mode = snap.mode or "-"
    out.append(f" {mode} ", _MODE_STYLE.get(mode, "bold"))
    out.append("\nStop  ")
    if snap.stop:
        out.append(f" {snap.stop} ", "bold white on red")
    else:
        out.append("none", "green")
        if snap.last_stop is not None:
            out.append(f"  (last {snap.last_stop[1]} at {snap.last_stop[0]:.2f} s)", "dim")
    out.append("\nFaults ")
    if snap.faults:
        out.append(", ".join(snap.faults), "bold red")
    else:
        out.append("none", "green")
    out.append(f"\nWatchdog {snap.watchdog or '-'}   wind {fmt(snap.wind_m_s, 1, ' m/s')}")
    return out


_EVENT_STYLE = {
    EventKind.MODE: "cyan",
    EventKind.STOP: "bold red",
    EventKind.STOP_RELEASED: "green",
    EventKind.FAULT: "bold magenta",
    EventKind.FAULT_CLEARED: "green",
}
_EVENT_LABEL = {
    EventKind.MODE: "mode",
    EventKind.STOP: "stop",
    EventKind.STOP_RELEASED: "released",
    EventKind.FAULT: "fault",
    EventKind.FAULT_CLEARED: "cleared",
}


def events(snap: Snapshot, rows: int) -> Text:
    """The newest ``rows`` events, oldest first."""
    out = Text()
    shown = snap.events[-rows:] if rows > 0 else ()
    if not shown:
        return Text("no events yet", "dim")
    for i, e in enumerate(shown):
        what = f"{e.previous} -> {e.name}" if e.kind is EventKind.MODE and e.previous else e.name
        out.append(f"{e.t_s:8.2f} s ", "dim")
        out.append(f"{_EVENT_LABEL[e.kind]:<9}", _EVENT_STYLE[e.kind])
        out.append(what)
        if i < len(shown) - 1:
            out.append("\n")
    return out


def sensors(snap: Snapshot, rows: int, width: int) -> Text:
    """Per message: the sender's Status, the age of its last valid frame, bad frames."""
    out = Text()
    two = width >= 88 and rows < len(snap.sensors)  # two columns where it is wide enough
    cells = []
    for s in snap.sensors:
        age = "never" if s.age_s is None else f"{s.age_s * 1e3:7.0f} ms"
        cell = Text(f"{s.message:<17}")
        cell.append(f"{(s.status or ''):<9}", "yellow" if s.status not in (None, "OK") else "")
        cell.append(f"{age:>10}", "red" if s.stale else "")
        cell.append(f" {s.invalid:>4} bad" if s.invalid else "", "red")
        cells.append(cell)
    per_column = math.ceil(len(cells) / 2) if two else len(cells)
    lines: list[Text] = []
    for row in range(min(per_column, max(rows, 0))):
        line = cells[row].copy()
        if two and row + per_column < len(cells):
            line.pad_right(44 - len(line.plain))
            line.append_text(cells[row + per_column])
        lines.append(line)
    for i, line in enumerate(lines):
        out.append_text(line)
        if i < len(lines) - 1:
            out.append("\n")
    return out


def compact(snap: Snapshot, width: int, rows: int) -> Text:
    """Everything that matters most, a line each, for a terminal too small for the panels."""
    lines: Sequence[Text] = [
        Text.assemble(
            ("Mode ", ""),
            (snap.mode or "-", _MODE_STYLE.get(snap.mode or "", "bold")),
            ("  Stop ", ""),
            (snap.stop or "none", "bold red" if snap.stop else "green"),
        ),
        Text(
            f"Wb fused {fmt(snap.wb_fused)} model {fmt(snap.wb_model)} "
            f"measured {fmt(snap.wb_measured)}"
        ),
        Text("Faults " + (", ".join(snap.faults) or "none"), "bold red" if snap.faults else ""),
        Text(
            "Ry "
            + " ".join(fmt(None if r is None else r / 1e3, 1) for r in snap.reactions_n)
            + " kN"
        ),
        Text(
            "Limits "
            + ("-" if snap.limits_pct is None else " ".join(f"{p:.0f}" for p in snap.limits_pct))
            + " %"
        ),
    ]
    if snap.last_stop is not None:
        lines = [*lines, Text(f"last stop {snap.last_stop[1]} at {snap.last_stop[0]:.2f} s")]
    if snap.events:
        e = snap.events[-1]
        lines = [*lines, Text(f"event {e.t_s:.2f} s {_EVENT_LABEL[e.kind]} {e.name}")]
    out = Text()
    for i, line in enumerate(lines[: max(rows, 0)]):
        line.truncate(max(width, 0))
        out.append_text(line)
        if i < min(len(lines), rows) - 1:
            out.append("\n")
    return out
