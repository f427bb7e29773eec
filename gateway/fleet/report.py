"""report.html: one self-contained page over the whole table (figures inline as PNG).

What a fleet's engineer asks, in the page's order: how close does the fleet run to the
limit (the sessions' Wb_min), which cranes closest (ranked by their lowest Wb_min), how
often the gateway stops them (per operating hour, by reason), which sensors fault, and
the worst sessions themselves, each linking to its ``analyze --plot`` figures. Those
figures are made for the worst sessions only, as Dask tasks (a worker re-runs the
analysis; the figures come back as bytes, so the workers need no access to DIR), once
per session bytes, parameter file and version: a later run links the same files.

The page loads nothing: no script, no font, no style sheet from elsewhere, every image a
``data:`` URI. "Worst" is the lowest fused Wb_min, the value the gateway decides on.
"""

from __future__ import annotations

import base64
import html
import io
import re
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from matplotlib.figure import Figure

from gateway.fleet.run import abbreviated
from gateway.fleet.task import Config, Job, plot_session

if TYPE_CHECKING:
    from distributed import Client

    from gateway.fleet.run import Progress
    from gateway.fleet.tables import Store

REPORT_FILE = "report.html"
PLOTS_DIR = "plots"
RANKED = 25  # cranes in the ranked figures and table
_LEFT = ' class="l"'
_PLOT_ID = re.compile(r"^[0-9a-f]{12}-[0-9a-f]{8}-v[\w.+-]+$")

_CSS = """
body { font: 14px/1.45 system-ui, sans-serif; margin: 2em auto; max-width: 1200px;
       color: #222; padding: 0 1em; }
h1 { font-size: 1.6em; } h2 { font-size: 1.2em; margin-top: 2em; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 13px; }
th, td { border-bottom: 1px solid #ddd; padding: 3px 6px; text-align: right; }
th { background: #f4f4f4; } td.l, th.l { text-align: left; }
td.bad, span.bad { color: #b00; font-weight: 600; }
img { max-width: 100%; } .note { color: #666; } code { font-size: 12px; }
.nw { white-space: nowrap; } .wide { overflow-x: auto; } .wide table { font-size: 12px; }
"""


def plot_id(row: dict[str, Any]) -> str:
    """The figures' folder: one per session bytes, parameter file and gateway version."""
    return f"{row['file_sha256'][:12]}-{row['config_sha256'][:8]}-v{row['gateway_version']}"


def _png(fig: Figure) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _img(fig: Figure, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{_png(fig)}">'


def _f(value: float | None, digits: int = 4) -> str:
    return (
        "-"
        if value is None or (isinstance(value, float) and np.isnan(value))
        else (f"{value:.{digits}f}")
    )


def _ok(sessions: pa.Table) -> pa.Table:
    return sessions.filter(pc.is_null(sessions["error"]))


def worst_sessions(sessions: pa.Table, n: int) -> list[dict[str, Any]]:
    """The ``n`` analysed sessions with the lowest fused Wb_min (none at all last)."""
    ok = _ok(sessions)
    ranked = ok.sort_by([("wb_fused_min", "ascending"), ("path", "ascending")])
    return ranked.slice(0, n).to_pylist()  # sort_by puts nulls at the end


def _cranes(ok: pa.Table, events: pa.Table) -> list[dict[str, Any]]:
    """Per crane: sessions, hours, lowest and median Wb_min, stops (by reason), faults."""
    if ok.num_rows == 0:
        return []
    grouped = ok.group_by("crane").aggregate(
        [
            ("path", "count"),
            ("duration_s", "sum"),
            ("wb_fused_min", "min"),
            ("wb_fused_min", "approximate_median"),
            ("stops", "sum"),
            ("faults", "sum"),
        ]
    )
    cranes = {
        r["crane"]: {
            "crane": r["crane"],
            "sessions": r["path_count"],
            "hours": (r["duration_s_sum"] or 0.0) / 3600.0,
            "wb_min": r["wb_fused_min_min"],
            "wb_median": r["wb_fused_min_approximate_median"],
            "stops": r["stops_sum"] or 0,
            "faults": r["faults_sum"] or 0,
            "by_reason": {},
        }
        for r in grouped.to_pylist()
    }
    stops = _with_crane(events.filter(pc.equal(events["event"], "stop")), ok)
    if stops.num_rows:
        for r in stops.group_by(["crane", "reason"]).aggregate([("t_s", "count")]).to_pylist():
            cranes[r["crane"]]["by_reason"][r["reason"]] = r["t_s_count"]
    return sorted(
        cranes.values(),
        key=lambda c: (c["wb_min"] is None, c["wb_min"] if c["wb_min"] is not None else 0.0),
    )


def _with_crane(events: pa.Table, ok: pa.Table) -> pa.Table:
    keys = ok.select(["path", "file_sha256", "crane"])
    return events.join(keys, keys=["path", "file_sha256"], join_type="inner")


def _fig_distribution(ok: pa.Table) -> str | None:
    series = {
        ch: ok[f"wb_{ch}_min"].drop_null().to_numpy() for ch in ("fused", "model", "measured")
    }
    if series["fused"].size == 0:
        return None
    everything = np.concatenate(list(series.values()))
    bins = np.histogram_bin_edges(everything, bins=min(50, max(10, everything.size // 4)))
    fig = Figure(figsize=(9, 4))
    ax = fig.subplots()
    ax.hist(series["fused"], bins=bins, color="0.3", label="fused (decides)")
    for ch, colour in (("model", "tab:blue"), ("measured", "tab:orange")):
        ax.hist(series[ch], bins=bins, histtype="step", lw=1.5, color=colour, label=ch)
    ax.axvline(0.0, color="tab:red", lw=1.2, label="stop bound, Wb = 0")
    below = int(np.sum(series["fused"] < 0.0))
    ax.set_title(
        f"Wb_min of {series['fused'].size} sessions ({below} below 0 in the fused channel)"
    )
    ax.set_xlabel("session Wb_min")
    ax.set_ylabel("sessions")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _img(fig, "distribution of the sessions' Wb_min")


def _fig_ranked(cranes: list[dict[str, Any]]) -> str | None:
    shown = [c for c in cranes if c["wb_min"] is not None][:RANKED]
    if not shown:
        return None
    fig = Figure(figsize=(9, 0.8 + 0.28 * len(shown)))
    ax = fig.subplots()
    y = np.arange(len(shown))
    lows = np.array([c["wb_min"] for c in shown])
    ax.barh(y, lows, color=np.where(lows < 0.0, "tab:red", "tab:blue"), label="lowest session")
    medians = [np.nan if c["wb_median"] is None else c["wb_median"] for c in shown]
    ax.plot(medians, y, "k|", ms=10, mew=2, label="median session")
    ax.set_yticks(y, [c["crane"] for c in shown], fontsize=8)
    ax.invert_yaxis()
    ax.axvline(0.0, color="tab:red", lw=1)
    ax.set_xlabel("Wb_min (fused)")
    ax.set_title(f"the {len(shown)} cranes closest to the limit (of {len(cranes)})")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return _img(fig, "cranes ranked by margin")


def _stacked(ax: Any, labels: Sequence[str], parts: dict[str, np.ndarray]) -> None:
    y = np.arange(len(labels))
    left = np.zeros(len(labels))
    for name, values in sorted(parts.items()):
        ax.barh(y, values, left=left, label=name)
        left += values
    ax.set_yticks(y, labels, fontsize=8)
    ax.invert_yaxis()
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))


def _fig_stops(cranes: list[dict[str, Any]]) -> str | None:
    rated = [c for c in cranes if c["hours"] > 0 and c["stops"]]
    if not rated:
        return None
    rated.sort(key=lambda c: -c["stops"] / c["hours"])
    shown = rated[:RANKED]
    reasons = sorted({r for c in shown for r in c["by_reason"]})
    parts = {r: np.array([c["by_reason"].get(r, 0) / c["hours"] for c in shown]) for r in reasons}
    fig = Figure(figsize=(9, 0.8 + 0.28 * len(shown)))
    ax = fig.subplots()
    _stacked(ax, [c["crane"] for c in shown], parts)
    ax.set_xlabel("GatewayStops per operating hour")
    ax.set_title(f"stops per operating hour, the {len(shown)} cranes stopped most often")
    return _img(fig, "stops per operating hour")


def _fig_faults(ok: pa.Table, events: pa.Table) -> str | None:
    faults = _with_crane(events.filter(pc.equal(events["event"], "fault")), ok)
    if faults.num_rows == 0:
        return None
    counts = faults.group_by(["message", "kind"]).aggregate([("t_s", "count")]).to_pylist()
    sensors = sorted({r["message"] for r in counts})
    total = {s: sum(r["t_s_count"] for r in counts if r["message"] == s) for s in sensors}
    sensors.sort(key=lambda s: -total[s])
    parts: dict[str, np.ndarray] = {}
    for r in counts:
        parts.setdefault(r["kind"], np.zeros(len(sensors)))[sensors.index(r["message"])] = r[
            "t_s_count"
        ]
    fig = Figure(figsize=(9, 0.8 + 0.32 * len(sensors)))
    ax = fig.subplots()
    _stacked(ax, sensors, parts)
    ax.set_xlabel("faults raised")
    ax.set_title(f"faults per sensor, by kind ({faults.num_rows} in the fleet)")
    return _img(fig, "faults per sensor")


def _table(head: Sequence[str], rows: Sequence[Sequence[str]], left: int = 1) -> str:
    def cells(tag: str, values: Sequence[str]) -> str:
        return "".join(
            f"<{tag}{_LEFT if i < left else ''}>{v}</{tag}>" for i, v in enumerate(values)
        )

    body = "".join(f"<tr>{cells('td', r)}</tr>" for r in rows)
    return f"<table><tr>{cells('th', head)}</tr>{body}</table>"


def _figures_for(
    worst: list[dict[str, Any]],
    out: Path,
    client: Client,
    config: Config,
    progress: Progress,
    notes: list[str],
) -> tuple[dict[str, list[str]], int]:
    """{path: links} of the worst sessions' figures, making those not made before."""
    from distributed import as_completed

    plots = out / PLOTS_DIR
    plots.mkdir(exist_ok=True)
    wanted = {plot_id(r): r for r in worst}
    for old in plots.iterdir():  # figures of sessions no longer among the worst
        if old.is_dir() and old.name not in wanted and _PLOT_ID.match(old.name.lstrip(".")):
            shutil.rmtree(old)
    missing = [pid for pid in wanted if not (plots / pid).is_dir()]
    if missing and client.status != "running":  # the scheduler went away during the run
        notes.append(f"no figures of {len(missing)} session(s): the cluster is gone")
        missing = []
    todo = {
        client.submit(plot_session, Job(wanted[pid]["path"], config), pure=False): pid
        for pid in missing
    }
    made = 0
    failed: list[str] = []
    progress.phase(f"figures of the {len(worst)} worst sessions", len(todo))
    for future in as_completed(list(todo), loop=client.loop):
        progress.step()
        pid = todo[future]
        try:
            figures: dict[str, bytes] = future.result()
        except Exception as exc:
            failed.append(f"{wanted[pid]['path']} ({type(exc).__name__})")
            continue
        tmp = plots / f".{pid}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        for name, data in figures.items():
            (tmp / name).write_bytes(data)
        tmp.rename(plots / pid)  # the folder appears complete or not at all
        made += 1
    if failed:
        notes.append(f"no figures of {len(failed)} session(s): {abbreviated(failed)}")
    links = {
        r["path"]: [f"{PLOTS_DIR}/{pid}/{p.name}" for p in sorted((plots / pid).glob("*.png"))]
        for pid, r in wanted.items()
        if (plots / pid).is_dir()
    }
    return links, made


def write_report(
    store: Store,
    client: Client,
    config: Config,
    worst_n: int,
    progress: Progress,
    notes: list[str],
) -> int:
    """Write DIR/report.html (and the worst sessions' figures); the figures made."""
    sessions, events = store.sessions, store.events
    ok = _ok(sessions)
    worst = worst_sessions(sessions, worst_n)
    links, made = _figures_for(worst, store.out, client, config, progress, notes)
    cranes = _cranes(ok, events)
    hours = sum(c["hours"] for c in cranes)
    stops = sum(c["stops"] for c in cranes)
    errors = sessions.filter(pc.invert(pc.is_null(sessions["error"]))).to_pylist()
    broke = ok.filter(pc.invert(pc.is_null(ok["broke"]))).num_rows
    frames = pc.sum(ok["frames"]).as_py() or 0
    e = html.escape

    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<title>crane-gateway fleet report</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>Fleet report</h1>",
        f"<p>{sessions.num_rows} sessions of {len(cranes)} cranes: {ok.num_rows} analysed "
        f"({broke} of them broke off early: analysed up to the break), "
        f"{len(errors)} unreadable. {hours:,.2f} operating hours, {frames:,} frames, "
        f"{stops} GatewayStops ({stops / hours if hours else 0.0:.2f} per hour).</p>",
        f"<p class='note'>crane parameter file <code>{e(config.source)}</code> "
        f"(sha256 {config.sha256[:12]}); Wb_min is the lowest fused Wb of a session, the "
        "value the gateway decides on; Wb = 0 is the stop bound.</p>",
        "<h2>How close the fleet runs to the limit</h2>",
        _fig_distribution(ok) or "<p>No session with a Wb estimate.</p>",
        "<h2>Cranes ranked by margin</h2>",
        _fig_ranked(cranes) or "<p>No crane with a Wb estimate.</p>",
        _table(
            [
                "crane",
                "sessions",
                "hours",
                "lowest Wb_min",
                "median Wb_min",
                "stops",
                "stops / h",
                "faults",
            ],
            [
                [
                    e(c["crane"]),
                    str(c["sessions"]),
                    f"{c['hours']:.2f}",
                    _f(c["wb_min"]),
                    _f(c["wb_median"]),
                    str(c["stops"]),
                    _f(c["stops"] / c["hours"] if c["hours"] else None, 2),
                    str(c["faults"]),
                ]
                for c in cranes[:RANKED]
            ],
        ),
        "<h2>Stops per operating hour</h2>",
        _fig_stops(cranes) or "<p>No GatewayStop in the fleet.</p>",
        "<h2>Faults per sensor</h2>",
        _fig_faults(ok, events) or "<p>No fault in the fleet.</p>",
        f"<h2>The {len(worst)} worst sessions</h2>",
        _worst_table(worst, links),
    ]
    if errors:
        parts += [
            f"<h2>Sessions that could not be analysed ({len(errors)})</h2>",
            _table(
                ["crane", "path", "error"],
                [[e(r["crane"]), e(r["path"]), e(r["error"])] for r in errors[:100]],
                left=3,
            ),
        ]
    if notes:
        parts += ["<h2>Notes of this run</h2><ul>"]
        parts += [f"<li>{e(n)}</li>" for n in notes] + ["</ul>"]
    parts.append("</body></html>\n")
    path = store.out / REPORT_FILE
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(parts), encoding="utf-8")
    tmp.replace(path)
    return made


def _short(path: str) -> str:
    """The log's name and its directory (the full path is the cell's title)."""
    return "/".join(Path(path).parts[-2:])


def _counts(pairs: list[tuple[str, int]]) -> str:
    return "<br>".join(f"<span class='nw'>{html.escape(k)} {v}</span>" for k, v in pairs) or "-"


def _worst_table(worst: list[dict[str, Any]], links: dict[str, list[str]]) -> str:
    e = html.escape
    rows = []
    for i, r in enumerate(worst, 1):
        low = r["wb_fused_min"]
        figures = "<br>".join(
            f'<a href="{e(h)}">{e(Path(h).stem)}</a>' for h in links.get(r["path"], [])
        )
        rows.append(
            [
                str(i),
                e(r["crane"]),
                f'<code title="{e(r["path"])}">{e(_short(r["path"]))}</code>',
                r["start"].strftime("<span class='nw'>%Y-%m-%d %H:%M</span>")
                if r["start"]
                else "-",
                f"{r['duration_s']:.1f}",
                f"{r['frames']:,}",
                f"<span class='{'bad' if low is not None and low < 0 else ''}'>{_f(low)}</span>",
                _f(r["wb_fused_t_s"], 2),
                f"{_f(r['wb_model_min'])}<br>{_f(r['wb_measured_min'])}",
                f"{r['limit_time_s']:.1f}",
                _counts(r["stops_by_reason"]),
                _counts(r["faults_by_sensor"]),
                figures or "-",
            ]
        )
    table = _table(
        [
            "#",
            "crane",
            "session",
            "start (UTC)",
            "s",
            "frames",
            "Wb_min",
            "at s",
            "model<br>measured",
            "limited s",
            "stops",
            "faults",
            "figures",
        ],
        rows,
        left=3,
    )
    return f"<div class='wide'>{table}</div>"
