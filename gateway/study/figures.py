"""Figures as PNG (matplotlib, Agg, no screen): the paper's Figs. 5 to 8 from our
trajectories, and ``analyze --plot``'s figures of one recorded session.

Each figure is first built as a ``Figure`` (``paper_figure_set``, ``analysis_figure_set``,
what the tests inspect), then written. Annotations that carry a value are placed where
no curve, contour edge, label or legend is (``_place``): that needs the final layout, so
every figure is laid out and frozen (``_freeze``) before its annotations are placed.
Values are SI inside; axes show kN, kN m, m and s.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.lines import Line2D
from matplotlib.text import Annotation, Text
from matplotlib.transforms import Bbox, blended_transform_factory

from gateway.crane.joints import Joints
from gateway.crane.stability import AXES, CraneModel
from gateway.errors import ConfigError
from gateway.network.messages import ENCODERS, OUTRIGGERS
from gateway.network.values import Mode
from gateway.study.paper import Findings
from gateway.study.trajectory import Trajectory

COLOURS = {"I": "tab:blue", "II": "tab:green", "III": "tab:red"}
SUPPORT_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")
NEUTRAL = "0.15"  # event markers: never mistaken for a variant's or a support's colour
STOP_COLOUR = "tab:red"
DPI = 130
STYLE = {
    "font.size": 10,
    "axes.titlesize": 11,
    "axes.labelsize": 10,
    "legend.fontsize": 9,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
}
PAPER_FIGURES = (
    "fig5_cog_paths.png",
    "fig6_wb.png",
    "fig7_min_reaction_dm.png",
    "fig8_variant_iii.png",
)
ANALYSIS_FIGURES = ("wb_channels.png", "cog_path.png", "reactions.png")


# --------------------------------------------------------------------------------------
# Where the figures go


def figure_dir(path: str | Path) -> Path:
    """The directory ``--plot`` names, created if need be. A ``.png`` name or an existing
    file is a ConfigError naming the path (the figures are several, named by the tool)."""
    out = Path(path)
    if out.suffix.lower() == ".png":
        raise ConfigError(
            str(out), "", "--plot takes a directory; the figures are named after the session"
        )
    if out.exists() and not out.is_dir():
        raise ConfigError(str(out), "", "--plot takes a directory; this is an existing file")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(
            str(out), "", f"cannot create the figures' directory: {exc.strerror}"
        ) from exc
    return out


def log_stem(log: str | Path) -> str:
    """The name a session's figures start with: the log's name without its suffixes
    (``run.log.gz`` -> ``run``), ``stdin`` for ``-``."""
    if str(log) == "-":
        return "stdin"
    name = Path(log).name
    if name.lower().endswith(".gz"):
        name = name[:-3]
    return Path(name).stem or name


def _save(fig: Figure, path: Path) -> Path:
    try:
        fig.savefig(path, dpi=DPI, bbox_inches="tight", pad_inches=0.08)
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot write the figure: {exc.strerror}") from exc
    finally:
        plt.close(fig)
    return path


def _write(figures: dict[str, Figure], out_dir: str | Path) -> list[Path]:
    out = figure_dir(out_dir)
    paths = []
    try:
        for name, fig in figures.items():
            paths.append(_save(fig, out / name))
    finally:
        for fig in figures.values():
            plt.close(fig)
    return paths


# --------------------------------------------------------------------------------------
# Placing labels where nothing else is


def _freeze(fig: Figure) -> None:
    """Lay the figure out once for good: annotations placed after this stay clear of the
    curves only if nothing moves afterwards."""
    fig.canvas.draw()
    fig.set_layout_engine("none")


def _text_box(text: Text, renderer) -> Bbox:
    if isinstance(text, Annotation):
        text.update_positions(renderer)
    return Text.get_window_extent(text, renderer)  # the text alone, not an arrow


def _taken(ax, renderer) -> list[Bbox]:
    """Boxes already in use in ``ax``: its texts and every legend of the figure."""
    boxes = [_text_box(t, renderer) for t in ax.texts if t.get_visible() and t.get_text()]
    legends = [a for a in (*ax.get_children(), *ax.figure.get_children()) if isinstance(a, Legend)]
    boxes += [leg.get_window_extent(renderer) for leg in legends]
    return boxes


def _pixels(ax, polyline, spacing: float = 1.5) -> np.ndarray:
    """A polyline (data coordinates, NaN breaks it) as display points at most ``spacing``
    px apart: a steep stretch between two samples is a curve too."""
    pts = ax.transData.transform(np.asarray(polyline, dtype=float).reshape(-1, 2))
    ok = np.isfinite(pts).all(axis=1)
    out = [pts[ok]]
    seg = ok[:-1] & ok[1:]
    a, b = pts[:-1][seg], pts[1:][seg]
    n = np.minimum(np.ceil(np.hypot(*(b - a).T) / spacing), 10_000).astype(int)
    for k in np.flatnonzero(n > 1):
        f = np.linspace(0.0, 1.0, n[k] + 1)[1:-1, None]
        out.append(a[k] + f * (b[k] - a[k]))
    return np.vstack(out)


class _Occupancy:
    """Which pixels of an axes' frame a curve passes: an integral image over a grid of
    ``cell`` px, so that whether a box is empty costs four look-ups."""

    def __init__(self, frame: Bbox, px: np.ndarray, cell: float = 2.0) -> None:
        self.frame, self.cell = frame, cell
        nx, ny = int(frame.width / cell) + 2, int(frame.height / cell) + 2
        grid = np.zeros((ny, nx), dtype=np.int32)
        if px.size:
            ij = np.floor((px - (frame.x0, frame.y0)) / cell).astype(int)
            ok = (ij[:, 0] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] >= 0) & (ij[:, 1] < ny)
            grid[ij[ok, 1], ij[ok, 0]] = 1
        self.sat = np.zeros((ny + 1, nx + 1), dtype=np.int32)
        self.sat[1:, 1:] = grid.cumsum(axis=0).cumsum(axis=1)
        self.shape = (nx, ny)

    def count(self, x0, y0, x1, y1) -> np.ndarray:
        """Occupied cells in boxes given in display px (arrays or scalars)."""
        nx, ny = self.shape
        c, f = self.cell, self.frame

        def index(v, origin, n, end):
            return np.clip(np.floor((np.asarray(v) - origin) / c).astype(int) + end, 0, n)

        i0, i1 = index(x0, f.x0, nx, 0), index(x1, f.x0, nx, 1)
        j0, j1 = index(y0, f.y0, ny, 0), index(y1, f.y0, ny, 1)
        s = self.sat
        return s[j1, i1] - s[j0, i1] - s[j1, i0] + s[j0, i0]

    def crossings(
        self, a: np.ndarray, b: np.ndarray, box: Bbox, clearance: float, spare: float
    ) -> int:
        """How much of the segment a -> b (in samples of a cell) comes within ``clearance``
        px of a curve, outside ``box`` and but for its last ``spare`` px (the curve there
        is what it points at): a clean crossing costs a few, running along a curve many."""
        length = float(np.hypot(*(b - a)))
        if length <= spare:
            return 0
        f = np.linspace(0.0, 1.0 - spare / length, max(2, int(length / self.cell)))[:, None]
        p = a + f * (b - a)
        x, y = p[:, 0], p[:, 1]
        p = p[~((x >= box.x0) & (x <= box.x1) & (y >= box.y0) & (y <= box.y1))]
        if not p.size:
            return 0
        r = clearance
        return int(np.count_nonzero(self.count(p[:, 0] - r, p[:, 1] - r, p[:, 0] + r, p[:, 1] + r)))


def _markers(ax) -> np.ndarray:
    """Where the axes' markers are (data coordinates): lines drawn as markers only."""
    points = [
        np.column_stack([np.atleast_1d(line.get_xdata()), np.atleast_1d(line.get_ydata())])
        for line in ax.lines
        if line.get_marker() not in (None, "None", "", " ") and line.get_linestyle() == "None"
    ]
    return np.vstack(points).astype(float) if points else np.empty((0, 2))


def _place(ax, text: str, xy, avoid: Iterable, gap: float = 16.0, **kw) -> Annotation:
    """Annotate ``xy`` with ``text`` in the free spot nearest to it: the box inside the
    axes, on no point of ``avoid`` (data coordinates, sampled densely), on no marker, text
    or legend already there, at least ``gap`` px from ``xy``; of those spots, one whose
    leader crosses the fewest curves (none where there is such a spot)."""
    fig = ax.figure
    renderer = fig.canvas.get_renderer()
    px = [_pixels(ax, a) for a in avoid]
    marks = _markers(ax)
    if marks.size:  # a marker is a square of about 20 px
        square = np.stack(np.meshgrid(np.arange(-10, 11, 2), np.arange(-10, 11, 2)), -1)
        centres = ax.transData.transform(marks[np.isfinite(marks).all(axis=1)])
        px.append((centres[:, None, :] + square.reshape(1, -1, 2)).reshape(-1, 2))
    px = np.vstack(px or [np.empty((0, 2))])
    frame = ax.get_window_extent(renderer)
    taken = _taken(ax, renderer)
    target = ax.transData.transform(np.asarray(xy, dtype=float))
    style = {
        "textcoords": "offset points",
        "ha": "center",
        "va": "center",
        "fontsize": 9,
        "bbox": {"boxstyle": "round,pad=0.3", "fc": "white", "ec": "0.6", "lw": 0.6},
        "arrowprops": {"arrowstyle": "-", "color": "0.35", "lw": 0.8, "shrinkB": 5},
        **kw,
    }
    ann = ax.annotate(text, xy, xytext=(0.0, 0.0), **style)
    box = _text_box(ann, renderer).padded(5)
    w, h = box.width, box.height
    free = _Occupancy(frame, px)
    step = 5.0
    cx, cy = np.meshgrid(
        np.arange(frame.x0 + w / 2 + 1, frame.x1 - w / 2, step),
        np.arange(frame.y0 + h / 2 + 1, frame.y1 - h / 2, step),
    )
    cx, cy = cx.ravel(), cy.ravel()
    empty = free.count(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2) == 0
    dist = np.hypot(
        np.maximum(np.abs(cx - target[0]) - w / 2, 0.0),
        np.maximum(np.abs(cy - target[1]) - h / 2, 0.0),
    )
    order = np.flatnonzero(empty & (dist >= gap))
    order = order[np.argsort(dist[order], kind="stable")]
    points = 72.0 / fig.dpi  # px -> points: offsets in points survive savefig's dpi
    best: tuple[int, int] | None = None
    for k in order[:4000]:  # the nearest few thousand spots are plenty to choose from
        here = Bbox.from_bounds(cx[k] - w / 2, cy[k] - h / 2, w, h)
        if any(here.overlaps(b) for b in taken):
            continue
        # near its target a leader may run along the curve it points at
        n = free.crossings(np.array([cx[k], cy[k]]), target, here, 3.0, 2 * gap)
        if best is None or n < best[0]:
            best = (n, k)
        if n == 0:
            break
    if best is None:  # nowhere free: near, rather than no value at all
        ann.xyann = (20.0, 20.0)
    else:
        k = best[1]
        ann.xyann = ((cx[k] - target[0]) * points, (cy[k] - target[1]) * points)
    return ann


# --------------------------------------------------------------------------------------
# The support contour


def contour_ring(model: CraneModel) -> np.ndarray:
    pts = np.asarray(model.contour.supports, dtype=float)
    return np.vstack([pts, pts[:1]])


def draw_contour(ax, model: CraneModel) -> list:
    """The support contour S1..S4 with its tip-over axes k1..k4 and the slewing column's
    axis; returns the legend handles. The S labels sit outside the squares, away from the
    contour's centre, so that neither hides the other."""
    pts = np.asarray(model.contour.supports, dtype=float)
    ring = contour_ring(model)
    centre = pts.mean(axis=0)
    (edge,) = ax.plot(ring[:, 0], ring[:, 1], "k-", lw=1.5, label="support contour (tip-over axes)")
    (square,) = ax.plot(pts[:, 0], pts[:, 1], "ks", ms=7, ls="none", label="support $S_i$")
    for i, (x, z) in enumerate(pts):
        u = (np.array([x, z]) - centre) / max(float(np.hypot(*(np.array([x, z]) - centre))), 1e-9)
        ax.annotate(
            f"$S_{i + 1}$",
            (x, z),
            xytext=(11 * u[0], 11 * u[1]),
            textcoords="offset points",
            ha="left" if u[0] > 0.3 else "right" if u[0] < -0.3 else "center",
            va="bottom" if u[1] > 0.3 else "top" if u[1] < -0.3 else "center",
            fontsize=10,
        )
        # k_i outside its edge: inside, the CoG's path runs close to the edges
        mid = (pts[i] + pts[(i + 1) % 4]) / 2
        out = (mid - centre) / max(float(np.hypot(*(mid - centre))), 1e-9)
        ax.annotate(
            f"$k_{i + 1}$",
            mid,
            xytext=(12 * out[0], 12 * out[1]),
            textcoords="offset points",
            ha="center",
            va="center",
            color="0.35",
            fontsize=10,
        )
    cx, cz = model.params.column_axis_m
    (column,) = ax.plot(
        cx, cz, "k+", ms=12, mew=1.5, ls="none", zorder=5, label="slewing column axis"
    )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal")
    return [edge, square, column]


def _pad_limits(ax, points, frac: float = 0.08) -> None:
    """Limits that hold ``points`` with room for the labels around them."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = frac * float(max(hi - lo)) + 0.05
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)


def _direction_arrows(ax, xy: np.ndarray, colour: str, where=(0.3, 0.7)) -> None:
    """Arrowheads along a path (at fractions of its length): which way the CoG went."""
    xy = xy[np.isfinite(xy).all(axis=1)]
    if len(xy) < 3:
        return
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    if s[-1] <= 0:
        return
    for f in where:
        i = int(np.searchsorted(s, f * s[-1]))
        j = int(np.searchsorted(s, min(s[-1], s[i] + 0.01 * s[-1])))
        i, j = min(i, len(xy) - 2), max(min(j, len(xy) - 1), i + 1)
        ax.annotate(
            "",
            xy[j],
            xytext=xy[i],
            arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 0, "mutation_scale": 16},
        )


def _s1s4_foot(model: CraneModel, p: np.ndarray) -> np.ndarray:
    """The foot of the perpendicular from ``p`` onto the tip-over axis S1S4 (k4)."""
    pts = np.asarray(model.contour.supports, dtype=float)
    a, b = pts[3], pts[0]
    u = (b - a) / np.hypot(*(b - a))
    return a + float(np.dot(p - a, u)) * u


# --------------------------------------------------------------------------------------
# The paper's figures


def paper_figures(
    model: CraneModel,
    trajectories: dict[str, Trajectory],
    findings: dict[str, Findings],
    out_dir: str | Path,
) -> list[Path]:
    """Figs. 5 to 8 as PNG into ``out_dir`` (created; a .png name or a file is an error)."""
    figure_dir(out_dir)  # refuse a bad --plot before the work
    return _write(paper_figure_set(model, trajectories, findings), out_dir)


def paper_figure_set(
    model: CraneModel, trajectories: dict[str, Trajectory], findings: dict[str, Findings]
) -> dict[str, Figure]:
    with plt.rc_context(STYLE):
        figures = (
            _fig5(model, trajectories, findings),
            _fig6(trajectories, findings),
            _fig7(trajectories, findings),
            _fig8(trajectories["III"], findings["III"]),
        )
    return dict(zip(PAPER_FIGURES, figures, strict=True))


def _joints(q) -> Joints:
    return Joints(*map(float, q))


def _fig5(model, trajectories, findings) -> Figure:
    """Fig. 5: hook and CoG paths over the support contour, and the paper's detail C."""
    fig, (ax_all, ax_zoom) = plt.subplots(1, 2, figsize=(13, 6.2), layout="constrained")
    ring = contour_ring(model)
    handles = draw_contour(ax_all, model)
    hooks = {}
    for name, tr in trajectories.items():
        every = np.unique(np.r_[0 : len(tr.joints) : 5, len(tr.joints) - 1])  # B included
        tips = np.array([model.boom_points(_joints(q))["tip"] for q in tr.joints[every]])
        hooks[name] = tips[:, [0, 2]]
        ax_all.plot(tips[:, 0], tips[:, 2], ":", color=COLOURS[name], lw=1.3)
        ax_all.plot(tr.statics.cog_m[:, 0], tr.statics.cog_m[:, 2], color=COLOURS[name], lw=2)
    # A and B are the same for every variant (Table 1: one task, three ways of doing it)
    first = next(iter(hooks.values()))
    for point, letter in ((first[0], "A"), (first[-1], "B")):
        ax_all.plot(*point, "D", ms=6, mfc="white", mec=NEUTRAL, mew=1.5)
        ax_all.annotate(
            letter, point, xytext=(7, 5), textcoords="offset points", fontsize=11, weight="bold"
        )
    everything = np.vstack([*hooks.values(), ring])
    _pad_limits(ax_all, everything, 0.06)
    ax_all.set_title("Fig. 5: cargo moved from A to B, hook and CoG paths")

    draw_contour(ax_zoom, model)
    cogs = {n: tr.statics.cog_m[:, [0, 2]] for n, tr in trajectories.items()}
    for name, c in cogs.items():
        ax_zoom.plot(c[:, 0], c[:, 1], color=COLOURS[name], lw=2)
        _direction_arrows(ax_zoom, c, COLOURS[name])
        i = trajectories[name].i_min
        ax_zoom.plot(c[i, 0], c[i, 1], "X", ms=13, mfc=COLOURS[name], mec="k", mew=1.0, zorder=4)
    start, end = next(iter(cogs.values()))[[0, -1]]
    ax_zoom.plot(*start, "o", ms=8, mfc="white", mec=NEUTRAL, mew=1.5, zorder=5)
    ax_zoom.plot(*end, "o", ms=8, color=NEUTRAL, zorder=5)
    # detail C: the CoG's paths and the tip-over axis S1S4 the paper measures them against
    all_cogs = np.vstack(list(cogs.values()))
    foot = _s1s4_foot(model, all_cogs[trajectories["III"].i_min])
    _pad_limits(ax_zoom, np.vstack([all_cogs, foot[None], [model.params.column_axis_m]]), 0.12)
    ax_zoom.set_title("detail C: system CoG paths $W_u$ near the tip-over axis $S_1S_4$")

    variants = [Line2D([], [], color=c, lw=2.5, label=f"variant {n}") for n, c in COLOURS.items()]
    kinds = [
        Line2D([], [], color="0.3", ls=":", lw=1.3, label=r"hook path $\tau_H$"),
        Line2D([], [], color="0.3", lw=2, label="system CoG $W_u$"),
        Line2D([], [], marker="X", ms=11, mfc="0.6", mec="k", ls="none", label="Wb minimum"),
        Line2D([], [], marker="o", ms=7, mfc="white", mec=NEUTRAL, ls="none", label="CoG start"),
        Line2D([], [], marker="o", ms=7, color=NEUTRAL, ls="none", label="CoG end"),
        Line2D(
            [],
            [],
            marker="D",
            ms=6,
            mfc="white",
            mec=NEUTRAL,
            ls="none",
            label="A, B: cargo from, to",
        ),
    ]
    fig.legend(handles=variants + kinds + handles, loc="outside lower center", ncol=6)
    _freeze(fig)

    f3, c3 = findings["III"], cogs["III"][trajectories["III"].i_min]
    foot = _s1s4_foot(model, c3)
    ax_zoom.annotate(
        "",
        foot,
        xytext=c3,
        arrowprops={
            "arrowstyle": "<|-|>",
            "color": NEUTRAL,
            "lw": 1.0,
            "shrinkA": 0,
            "shrinkB": 0,
            "mutation_scale": 10,
        },
    )
    # the distance on its dimension line, in the gap between the axis and the paths
    ax_zoom.annotate(
        f"d = {f3.cog_s1s4_distance_m:.2f} m",
        tuple((c3 + foot) / 2),
        xytext=(0, 3),
        textcoords="offset points",
        ha="center",
        va="bottom",
        fontsize=9,
    )
    avoid = [*cogs.values(), ring, np.vstack([c3, foot])]
    _place(
        ax_zoom,
        f"III: Wb min = {f3.wb_min:.4f} at {f3.t_wb_min_s:.2f} s,\n"
        f"CoG {f3.cog_s1s4_distance_m:.2f} m from $S_1S_4$ ($k_4$)",
        tuple(c3),
        avoid,
    )
    return fig


def _mark_time(ax, tr: Trajectory, y: np.ndarray, f: Findings) -> None:
    """Paper's Fig. 6 markers, in one neutral colour: start/end (●), slewing (■), axis
    change (▽)."""
    at = lambda t: float(np.interp(t, tr.t_s, y))  # noqa: E731
    common = {"color": NEUTRAL, "ls": "none", "zorder": 4}
    ends = (tr.t_s[0], tr.t_s[-1])
    ax.plot(ends, [at(t) for t in ends], "o", ms=6, **common)
    ax.plot(f.slew_s, [at(t) for t in f.slew_s], "s", ms=6, **common)
    changes = [t for t, _, _ in f.axis_changes]
    ax.plot(changes, [at(t) for t in changes], "v", ms=8, mfc="white", mew=1.3, **common)


def _axis_change_label(findings: dict[str, Findings]) -> tuple[str, bool]:
    """The legend's words for ▽, and whether every change is the same (then the legend
    names it and no change needs a label of its own)."""
    kinds = {(a, b) for f in findings.values() for _, a, b in f.axis_changes}
    if len(kinds) == 1:
        a, b = kinds.pop()
        return f"change of tip-over axis $k_{a + 1}$ → $k_{b + 1}$", True
    return "change of tip-over axis", False


def _fig6(trajectories, findings) -> Figure:
    fig, ax = plt.subplots(figsize=(11, 5.2), layout="constrained")
    lines = []
    for name, tr in trajectories.items():
        (line,) = ax.plot(
            tr.t_s, tr.statics.wb, color=COLOURS[name], lw=1.8, label=f"variant {name}"
        )
        lines.append(line)
        _mark_time(ax, tr, tr.statics.wb, findings[name])
    ax.axhline(0.0, color="k", lw=0.8)
    f3 = findings["III"]
    ax.plot(f3.t_wb_min_s, f3.wb_min, "*", ms=15, mfc=COLOURS["III"], mec="k", zorder=5)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("safety indicator Wb [–] (eq. 5.1)")
    ax.set_title("Fig. 6: safety indicator Wb over the handling task")
    ax.grid(alpha=0.3)
    lo, hi = ax.get_ylim()
    ax.set_ylim(min(lo, -0.15 * hi), hi)  # room under Wb = 0 for III's minimum
    axis_label, same = _axis_change_label(findings)
    neutral = {"color": NEUTRAL, "ls": "none"}
    markers = [
        Line2D([], [], marker="o", ms=6, label="start / end of movement", **neutral),
        Line2D([], [], marker="s", ms=6, label="start / end of slewing", **neutral),
        Line2D([], [], marker="v", ms=8, mfc="white", label=axis_label, **neutral),
        Line2D(
            [],
            [],
            marker="*",
            ms=13,
            mfc=COLOURS["III"],
            mec="k",
            ls="none",
            label="Wb minimum of variant III",
        ),
        Line2D([], [], color="k", lw=0.8, label="Wb = 0: limit of stability"),
    ]
    first = ax.legend(handles=lines, title="variants", loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.add_artist(first)
    ax.legend(handles=markers, title="markers", loc="upper left", bbox_to_anchor=(1.01, 0.62))
    _freeze(fig)
    curves = [np.column_stack([tr.t_s, tr.statics.wb]) for tr in trajectories.values()]
    if not same:  # several kinds of change: each ▽ says its own
        for name, f in findings.items():
            tr = trajectories[name]
            for t, a, b in f.axis_changes:
                y = float(np.interp(t, tr.t_s, tr.statics.wb))
                _place(ax, f"{AXES[a]}→{AXES[b]}", (t, y), curves, fontsize=8)
    _place(
        ax,
        f"III: Wb min = {f3.wb_min:.4f}\nat {f3.t_wb_min_s:.2f} s",
        (f3.t_wb_min_s, f3.wb_min),
        [*curves, _hline(ax, 0.0)],
    )
    return fig


def _slew_strip(ax, findings: dict[str, Findings]) -> None:
    """Each variant's slewing as a bar in its colour, one row a variant, in a strip of its
    own under the curves (shared time axis): the minima fall inside these windows."""
    names = list(findings)
    for k, name in enumerate(names):
        lo, hi = findings[name].slew_s
        if hi > lo:
            ax.broken_barh([(lo, hi - lo)], (k - 0.35, 0.7), color=COLOURS[name], lw=0)
    ax.set_yticks(range(len(names)), names)
    ax.set_ylim(len(names) - 0.5, -0.5)
    ax.set_ylabel("slewing", rotation=0, ha="right", va="center")
    ax.grid(axis="x", alpha=0.3)
    ax.set_xlabel("t [s]")


def _hline(ax, y: float) -> np.ndarray:
    """A horizontal line across the axes, as an obstacle for labels."""
    lo, hi = ax.get_xlim()
    return np.array([[lo, y], [hi, y]])


def _vline(ax, x: float) -> np.ndarray:
    """A vertical line across the axes, as an obstacle for labels."""
    lo, hi = ax.get_ylim()
    return np.array([[x, lo], [x, hi]])


def _fig7(trajectories, findings) -> Figure:
    fig, axes = plt.subplots(
        2, 2, figsize=(13, 5.6), sharex=True, height_ratios=(6, 1), layout="constrained"
    )
    (ax_r, ax_m), strips = axes
    series = {
        ax_r: {n: tr.statics.reactions_n.min(axis=1) / 1e3 for n, tr in trajectories.items()},
        ax_m: {n: tr.statics.dm_nm.min(axis=1) / 1e3 for n, tr in trajectories.items()},
    }
    for ax, ys in series.items():
        for name, y in ys.items():
            ax.plot(trajectories[name].t_s, y, color=COLOURS[name], label=f"variant {name}")
        ax.grid(alpha=0.3)
    ax_r.set_title(r"Fig. 7a: least vertical support reaction $\min(R_{y_i})$")
    ax_r.set_ylabel(r"$\min(R_{y_i})$ [kN]")
    ax_m.set_title(r"Fig. 7b: least tip-over moment margin $\Delta M_{\min}$")
    ax_m.set_ylabel(r"$\Delta M_{\min}$ [kN m]")
    for ax in strips:
        _slew_strip(ax, findings)
    handles = [Line2D([], [], color=c, lw=2, label=f"variant {n}") for n, c in COLOURS.items()]
    handles.append(
        Line2D(
            [],
            [],
            marker="*",
            ms=13,
            mfc=COLOURS["III"],
            mec="k",
            ls="none",
            label="minimum of variant III",
        )
    )
    fig.legend(handles=handles, loc="outside lower center", ncol=4)
    _freeze(fig)

    tr, f = trajectories["III"], findings["III"]
    i_r = int(np.argmin(series[ax_r]["III"]))
    i_m = int(np.argmin(series[ax_m]["III"]))
    support = int(np.argmin(tr.statics.reactions_n[i_r]))
    axis = int(np.argmin(tr.statics.dm_nm[i_m]))
    for ax, i, text in (
        (ax_r, i_r, f"III: $R_{{y{support + 1}}}$ = {f.min_reaction_n / 1e3:.2f} kN"),
        (ax_m, i_m, f"III: $\\Delta M_{{k{axis + 1}}}$ = {f.dm_min_nm / 1e3:.2f} kN m"),
    ):
        y = series[ax]["III"]
        ax.plot(tr.t_s[i], y[i], "*", ms=14, mfc=COLOURS["III"], mec="k", zorder=5)
        curves = [np.column_stack([trajectories[n].t_s, v]) for n, v in series[ax].items()]
        _place(ax, f"{text}\nat {tr.t_s[i]:.2f} s", (tr.t_s[i], y[i]), curves)
    return fig


def _fig8(tr: Trajectory, f: Findings) -> Figure:
    fig, (ax_r, ax_m) = plt.subplots(1, 2, figsize=(13, 5.4), layout="constrained")
    ry, dm = tr.statics.reactions_n / 1e3, tr.statics.dm_nm / 1e3
    for i in range(4):
        ax_r.plot(tr.t_s, ry[:, i], color=SUPPORT_COLOURS[i], label=f"$R_{{y{i + 1}}}$")
        edge = f"$S_{i + 1}S_{(i + 1) % 4 + 1}$"
        ax_m.plot(
            tr.t_s,
            dm[:, i],
            color=SUPPORT_COLOURS[i],
            label=f"$\\Delta M_{{k{i + 1}}}$ (about {edge})",
        )
    for ax in (ax_r, ax_m):
        if f.slew_s[1] > f.slew_s[0]:
            ax.axvspan(*f.slew_s, color="0.9", label="slewing", lw=0)
        ax.axvline(
            f.t_wb_min_s, color=NEUTRAL, ls="--", lw=1, label=f"Wb minimum ({f.t_wb_min_s:.2f} s)"
        )
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3)
    ax_r.set_title("Fig. 8a: variant III, vertical support reactions")
    ax_r.set_ylabel("support reaction $R_{y_i}$ [kN]")
    ax_m.set_title("Fig. 8b: variant III, tip-over moment margins")
    ax_m.set_ylabel(r"moment margin $\Delta M_k$ [kN m]")
    _freeze(fig)

    # the paper's reading of Fig. 8: Ry2, Ry3 the lowest, dM about S1S4 lowest at 14-16 s
    i = int(np.argmin(ry.min(axis=1)))
    k = int(np.argmin(ry[i]))
    ax_r.plot(tr.t_s[i], ry[i, k], "*", ms=14, mfc=SUPPORT_COLOURS[k], mec="k", zorder=5)
    curves = [np.column_stack([tr.t_s, ry[:, j]]) for j in range(4)]
    _place(
        ax_r,
        f"least: $R_{{y{k + 1}}}$ = {ry[i, k]:.2f} kN\nat {tr.t_s[i]:.2f} s",
        (tr.t_s[i], ry[i, k]),
        [*curves, _vline(ax_r, f.t_wb_min_s)],
    )
    i = int(np.argmin(dm[:, 3]))
    ax_m.plot(tr.t_s[i], dm[i, 3], "*", ms=14, mfc=SUPPORT_COLOURS[3], mec="k", zorder=5)
    curves = [np.column_stack([tr.t_s, dm[:, j]]) for j in range(4)]
    _place(
        ax_m,
        f"least $\\Delta M_{{k4}}$ = {dm[i, 3]:.2f} kN m\nat {f.t_dm_s1s4_min_s:.2f} s",
        (tr.t_s[i], dm[i, 3]),
        [*curves, _vline(ax_m, f.t_wb_min_s)],
    )
    return fig


# --------------------------------------------------------------------------------------
# analyze --plot


def analysis_figures(
    analysis, model: CraneModel, out_dir: str | Path, log: str | Path | None = None
) -> list[Path]:
    """``analyze --plot``: the channels over time with the modes shaded, the CoG path over
    the support contour, and the measured reactions, as ``<log stem>_<figure>.png`` (plain
    ``<figure>.png`` without a log)."""
    figure_dir(out_dir)
    prefix = f"{log_stem(log)}_" if log is not None else ""
    figures = analysis_figure_set(analysis, model, log)
    return _write({prefix + name: fig for name, fig in figures.items()}, out_dir)


class _Session:
    """What every figure of one analysis needs, computed once."""

    def __init__(self, analysis, model: CraneModel, log) -> None:
        self.a = analysis
        self.model = model
        self.name = Path(str(log)).name if log is not None and str(log) != "-" else "stdin"
        if log is None:
            self.name = "session"
        self.open_loop = analysis.own_frames == 0
        self.t = np.asarray(analysis.t_s, dtype=float)
        self.mode = np.asarray(analysis.mode, dtype=int)
        self.wb = {
            k: np.asarray(getattr(analysis, k), dtype=float)
            for k in ("wb_model", "wb_measured", "wb_fused")
        }
        # The first decision is taken at the first frame, before any estimate: its FAULT is
        # the start-up's, not the session's, and is left unshaded.
        both = np.isfinite(self.wb["wb_model"]) | np.isfinite(self.wb["wb_measured"])
        self.first = int(np.argmax(both)) if both.any() else len(self.t)

    @property
    def loop(self) -> str:
        if self.open_loop:
            return "open loop (no gateway on the bus): what the gateway would have done"
        return f"closed loop ({self.a.own_frames:,} frames of the gateway's own)"

    def stop_label(self, reason: str) -> str:
        return f"would have stopped: {reason}" if self.open_loop else f"stop: {reason}"

    def mode_labels(self) -> dict[int, tuple[str, str]]:
        if self.open_loop:
            return {
                Mode.LIMITING: ("gold", "would have limited"),
                Mode.STOP: ("tab:red", "would have stopped"),
                Mode.FAULT: ("0.55", "would have stopped (fault)"),
            }
        return {
            Mode.LIMITING: ("gold", "limiting"),
            Mode.STOP: ("tab:red", "stopped"),
            Mode.FAULT: ("0.55", "stopped (fault)"),
        }

    def shade_modes(self, ax, legend: bool = True) -> None:
        t, mode = self.t, self.mode
        for value, (colour, label) in self.mode_labels().items():
            on = mode == value
            on[: self.first] = False
            if not on.any():
                continue
            edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
            for k, (start, end) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
                ax.axvspan(
                    t[start],
                    t[min(end, t.size - 1)],
                    color=colour,
                    alpha=0.22,
                    lw=0,
                    label=label if legend and k == 0 else None,
                )

    def mark_stops(self, ax, labels: bool = True) -> list[Annotation]:
        """A line at every stop, and its reason above the frame, where no curve is (stops
        close together take rows one above the other: ``_stagger``)."""
        where = blended_transform_factory(ax.transData, ax.transAxes)
        texts = []
        for ts, reason in self.a.stops:
            ax.axvline(ts, color=STOP_COLOUR, lw=1.2)
            if labels:
                texts.append(
                    ax.annotate(
                        f"{self.stop_label(reason)}, {ts:.2f} s",
                        (ts, 1.0),
                        xycoords=where,
                        xytext=(0, 3),
                        textcoords="offset points",
                        ha="center",
                        va="bottom",
                        fontsize=8.5,
                        color=STOP_COLOUR,
                        annotation_clip=False,
                    )
                )
        return texts

    def channel_ends(self, series: str) -> list[tuple[int, str]]:
        """(last index with a value, words) wherever a channel stops having an estimate,
        naming the faulted sensors the core reported there."""
        v = self.wb[series]
        ok = np.isfinite(v)
        ends = [i - 1 for i in range(max(1, self.first + 1), len(v)) if ok[i - 1] and not ok[i]]
        sensors = set(ENCODERS) if series == "wb_model" else set(OUTRIGGERS)
        channel = "model" if series == "wb_model" else "measured"
        out = []
        for i in ends:
            t_end = self.t[i + 1]
            near = [(m, k) for tf, m, k in self.a.faults if abs(tf - t_end) <= 0.25]
            named = [(m, k) for m, k in near if m in sensors] or near
            by_sensor: dict[str, list[str]] = {}
            for m, k in named:
                by_sensor.setdefault(m, []).append(k)
            why = "; ".join(f"{m} {', '.join(ks)}" for m, ks in by_sensor.items())
            out.append(
                (i, f"{channel} channel ends at {t_end:.2f} s" + (f":\n{why}" if why else ""))
            )
        return out


def analysis_figure_set(analysis, model: CraneModel, log=None) -> dict[str, Figure]:
    s = _Session(analysis, model, log)
    with plt.rc_context(STYLE):
        figures = (_wb_channels(s), _cog_path(s), _reactions(s))
    return dict(zip(ANALYSIS_FIGURES, figures, strict=True))


def _stagger(ax, texts: list[Annotation], title: str) -> None:
    """Labels above the frame: one row while they do not overlap, a row more where they
    would; then the title above them all."""
    rows = 0
    if texts:
        fig = ax.figure
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        placed: list[tuple[int, Bbox]] = []
        for text in sorted(texts, key=lambda t: t.xy[0]):
            box = _text_box(text, renderer).padded(3)
            row = 0
            while any(r == row and box.overlaps(b) for r, b in placed):
                row += 1
            text.xyann = (0, 3 + 12 * row)
            placed.append((row, box.translated(0, 12 * row * fig.dpi / 72)))
            rows = max(rows, row + 1)
    ax.set_title(title, pad=6 + 12 * rows)


def _outside_legend(ax, **kw) -> Legend | None:
    """The legend right of the axes, off the curves (none for a session with nothing)."""
    if not kw.get("handles", ax.get_legend_handles_labels()[0]):
        return None
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), **kw)


def _wb_channels(s: _Session) -> Figure:
    fig, (ax, ax_lim) = plt.subplots(
        2, 1, figsize=(12, 6.4), sharex=True, height_ratios=(3, 1), layout="constrained"
    )
    s.shade_modes(ax)
    t = s.t
    ax.plot(t, s.wb["wb_model"], label="Wb model (encoders)", color="tab:blue", lw=1.2)
    ax.plot(t, s.wb["wb_measured"], label="Wb measured (load cells)", color="tab:orange", lw=1.2)
    ax.plot(t, s.wb["wb_fused"], label="Wb fused (the lower)", color="k", lw=1.5, ls="--")
    wb_stop = s.model.params.gateway.wb_stop
    ax.axhline(wb_stop, color=STOP_COLOUR, lw=0.9, ls=":", label=f"stop bound Wb = {wb_stop:g}")
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, hi + 0.08 * (hi - lo))  # room for labels above the curves
    stops = s.mark_stops(ax)
    if s.a.stops:
        ax.plot([], [], color=STOP_COLOUR, lw=1.2, label=s.stop_label("reason").split(":")[0])
    ax.set_ylabel("safety indicator Wb [–]")
    ax.grid(alpha=0.3)
    _outside_legend(ax)
    _stagger(ax, stops, f"{s.name}: Wb of the gateway's two channels\n{s.loop}")

    limit = np.asarray(s.a.min_limit_pct, dtype=float)
    limit[: s.first] = np.nan  # the start-up decision's 0 %, before any estimate
    ax_lim.step(t, limit, where="post", color="k", lw=1.2)
    s.shade_modes(ax_lim, legend=False)
    s.mark_stops(ax_lim, labels=False)
    ax_lim.set_ylim(-8, 108)
    ax_lim.set_yticks([0, 50, 100])
    ax_lim.set_ylabel("least limit [%]")
    ax_lim.set_xlabel("t [s]")
    ax_lim.grid(alpha=0.3)
    ax_lim.set_title(
        "the least of the valve limits sent (would have been sent)"
        if s.open_loop
        else "the least of the valve limits sent",
        fontsize=9,
    )
    _freeze(fig)

    curves = [np.column_stack([t, v]) for v in s.wb.values()]
    for series in ("wb_model", "wb_measured"):
        for i, words in s.channel_ends(series):
            v = s.wb[series]
            ax.plot(t[i], v[i], "X", ms=10, mfc="white", mec=NEUTRAL, mew=1.5, zorder=5)
            _place(ax, words, (t[i], v[i]), curves)
    value, when = s.a.minimum("wb_fused")
    if not math.isnan(value):
        ax.plot(when, value, "*", ms=14, mfc="k", mec="white", zorder=6)
        _place(ax, f"fused Wb min = {value:.4f}\nat {when:.2f} s", (when, value), curves)
    return fig


def measured_cog(reactions_n, supports) -> np.ndarray:
    """The system's CoG (x, z) from the four load cells: the centre of the vertical
    reactions, sum(R_i S_i) / sum(R_i) (moment balance; no model in it). NaN where a cell
    has no reading or nothing stands on the supports."""
    r = np.asarray(reactions_n, dtype=float).reshape(-1, 4)
    total = r.sum(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        cog = (r @ np.asarray(supports, dtype=float)) / total
    cog[~(total[:, 0] > 0)] = np.nan
    return cog


def _edge_distances(model: CraneModel, p: np.ndarray) -> np.ndarray:
    """Distance of ``p`` inside each tip-over axis k1..k4 (negative: outside it)."""
    pts = np.asarray(model.contour.supports, dtype=float)
    centre = pts.mean(axis=0)
    out = []
    for i in range(4):
        a, b = pts[i], pts[(i + 1) % 4]
        n = np.array([-(b - a)[1], (b - a)[0]]) / np.hypot(*(b - a))
        n = n if np.dot(centre - a, n) > 0 else -n  # the normal that points inward
        out.append(float(np.dot(p - a, n)))
    return np.array(out)


def _last_finite(ok: np.ndarray, i: int) -> int | None:
    """The last index at or before ``i`` where ``ok`` holds."""
    before = np.flatnonzero(ok[: i + 1])
    return int(before[-1]) if before.size else None


def _cog_path(s: _Session) -> Figure:
    fig, ax = plt.subplots(figsize=(9.5, 6.6), layout="constrained")
    contour = draw_contour(ax, s.model)
    cog = np.asarray(s.a.cog_m, dtype=float).reshape(-1, 2)
    cells = measured_cog(s.a.reactions_n, s.model.contour.supports)
    ring = contour_ring(s.model)
    ok = np.isfinite(cog).all(axis=1) if cog.size else np.zeros(0, dtype=bool)
    handles = []
    if np.isfinite(cells).all(axis=1).any():
        (line,) = ax.plot(
            cells[:, 0],
            cells[:, 1],
            color="tab:orange",
            lw=1.4,
            ls="--",
            zorder=3,  # over the model's path, which it mostly follows
            label=r"CoG from the load cells, $\sum R_i S_i / \sum R_i$",
        )
        handles.append(line)
    if ok.any():
        (path,) = ax.plot(cog[:, 0], cog[:, 1], color="tab:blue", lw=1.8, label="CoG (model)")
        _direction_arrows(ax, cog, "tab:blue")
        first, last = int(np.argmax(ok)), len(ok) - 1 - int(np.argmax(ok[::-1]))
        ax.plot(*cog[first], "o", ms=8, mfc="white", mec=NEUTRAL, mew=1.5, zorder=5)
        ax.plot(*cog[last], "o", ms=8, color=NEUTRAL, zorder=5)
        handles = [path, *handles]
        handles += [
            Line2D([], [], marker="o", ms=7, mfc="white", mec=NEUTRAL, ls="none", label="start"),
            Line2D([], [], marker="o", ms=7, color=NEUTRAL, ls="none", label="end"),
        ]
    handles += contour
    # a stop where the model has no CoG (a fault stop) is marked where its CoG was last
    stops = []
    for ts, reason in s.a.stops:
        i = int(np.clip(np.searchsorted(s.t, ts), 0, max(len(s.t) - 1, 0)))
        j = _last_finite(ok, min(i, len(ok) - 1)) if ok.size else None
        if j is not None:
            stops.append((ts, reason, j))
            ax.plot(*cog[j], "D", ms=7, color=STOP_COLOUR, mec="k", zorder=6)
    if stops:
        handles.append(
            Line2D(
                [],
                [],
                marker="D",
                ms=7,
                color=STOP_COLOUR,
                mec="k",
                ls="none",
                label=s.stop_label("reason").split(":")[0],
            )
        )
    value, when = s.a.minimum("wb_model")
    i_min = None
    if not math.isnan(value):
        i_min = int(np.argmin(np.abs(s.t - when)))
        ax.plot(*cog[i_min], "X", ms=13, mfc="tab:blue", mec="k", zorder=6)
        handles.append(
            Line2D(
                [],
                [],
                marker="X",
                ms=11,
                mfc="tab:blue",
                mec="k",
                ls="none",
                label="Wb minimum (model)",
            )
        )
    _pad_limits(ax, ring, 0.07)
    ax.set_title(f"{s.name}: system CoG over the support contour\n{s.loop}")
    _outside_legend(ax, handles=handles)
    _freeze(fig)

    avoid = [cog, cells, ring]
    if i_min is not None:
        d = _edge_distances(s.model, cog[i_min])
        k = int(np.argmin(d))
        where = "inside" if d[k] >= 0 else "OUTSIDE"
        _place(
            ax,
            f"Wb model min = {value:.4f} at {when:.2f} s:\n"
            f"CoG {abs(d[k]):.2f} m {where} $k_{k + 1}$",
            tuple(cog[i_min]),
            avoid,
        )
    for ts, reason, i in stops:
        _place(
            ax, f"{s.stop_label(reason)}\nat {ts:.2f} s", tuple(cog[i]), avoid, color=STOP_COLOUR
        )
    for i, words in s.channel_ends("wb_model"):
        if ok[i]:
            _place(ax, words.replace("model channel", "model CoG"), tuple(cog[i]), avoid)
    return fig


def _reactions(s: _Session) -> Figure:
    fig, ax = plt.subplots(figsize=(12, 5.2), layout="constrained")
    s.shade_modes(ax)
    reactions = np.asarray(s.a.reactions_n, dtype=float).reshape(-1, 4)
    t = s.t
    curves = []
    if reactions.size:
        for i in range(4):
            ax.plot(
                t,
                reactions[:, i] / 1e3,
                color=SUPPORT_COLOURS[i],
                lw=1.3,
                label=f"$R_{{y{i + 1}}}$ measured",
            )
            curves.append(np.column_stack([t, reactions[:, i] / 1e3]))
        # min Ry at the stop bound, from eq. 5.1 with Gu = the cells' sum and the nominal k2
        # (the gateway's k2 rises with wind and speed: its bound is then higher)
        p = s.model.params
        wb_stop = p.gateway.wb_stop
        bound = reactions.sum(axis=1) * p.k1 * (p.k2 + wb_stop * (1.0 - p.k2)) / 1e3
        ax.plot(
            t,
            bound,
            color=STOP_COLOUR,
            ls=":",
            lw=1.3,
            label=f"least $R_y$ at Wb = {wb_stop:g} (nominal $k_2$ = {p.k2:g})",
        )
        curves.append(np.column_stack([t, bound]))
    lo, hi = ax.get_ylim()
    ax.set_ylim(min(lo, 0.0), hi + 0.08 * (hi - lo))  # 0 kN in view; room for labels
    stops = s.mark_stops(ax)
    if s.a.stops:
        ax.plot([], [], color=STOP_COLOUR, lw=1.2, label=s.stop_label("reason").split(":")[0])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("support reaction $R_{y_i}$ [kN]")
    ax.grid(alpha=0.3)
    _outside_legend(ax)
    _stagger(ax, stops, f"{s.name}: measured support reactions (load cells)\n{s.loop}")
    _freeze(fig)
    whole = np.isfinite(reactions).all(axis=1)  # decisions with all four cells read
    if whole.any():
        least = np.where(whole, np.nan_to_num(reactions, nan=np.inf).min(axis=1), np.inf)
        i = int(np.argmin(least))
        k = int(np.argmin(reactions[i]))
        ax.plot(t[i], least[i] / 1e3, "*", ms=14, mfc=SUPPORT_COLOURS[k], mec="k", zorder=6)
        _place(
            ax,
            f"least: $R_{{y{k + 1}}}$ = {least[i] / 1e3:.2f} kN\nat {t[i]:.2f} s",
            (t[i], least[i] / 1e3),
            curves,
        )
    return fig
