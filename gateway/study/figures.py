"""Figures as PNG (matplotlib, no screen): the paper's Figs. 5 to 8 from our trajectories."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from gateway.crane.stability import AXES, CraneModel
from gateway.study.paper import Findings
from gateway.study.trajectory import Trajectory

COLOURS = {"I": "tab:blue", "II": "tab:green", "III": "tab:red"}
SUPPORT_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")


def draw_contour(ax, model: CraneModel) -> None:
    """The support contour S1..S4 with its tip-over axes k1..k4 labelled."""
    pts = np.asarray(model.contour.supports)
    ring = np.vstack([pts, pts[:1]])
    ax.plot(ring[:, 0], ring[:, 1], "k-", lw=1.5)
    centre = pts.mean(axis=0)
    for i, (x, z) in enumerate(pts):
        off = (np.array([x, z]) - centre) * 0.06
        ax.plot(x, z, "ks", ms=6)
        ax.annotate(f"S{i + 1}", (x + off[0], z + off[1]), ha="center", va="center")
        mid = (pts[i] + pts[(i + 1) % 4]) / 2
        inward = (centre - mid) * 0.1
        ax.annotate(
            AXES[i],
            (mid[0] + inward[0], mid[1] + inward[1]),
            ha="center",
            va="center",
            color="0.35",
            style="italic",
        )
    cx, cz = model.params.column_axis_m
    ax.plot(cx, cz, "k+", ms=10)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal")


def _mark_time(
    ax, tr: Trajectory, y: np.ndarray, colour: str, f: Findings, label_once: dict
) -> None:
    """Paper's Fig. 6 markers: start/end (circle), slewing (square), axis change (triangle)."""

    def once(key: str, text: str) -> str | None:
        return None if label_once.setdefault(key, False) or label_once.update({key: True}) else text

    for t in (tr.t_s[0], tr.t_s[-1]):
        ax.plot(
            t,
            np.interp(t, tr.t_s, y),
            "o",
            color=colour,
            ms=6,
            label=once("ends", "start / end of movement"),
        )
    for t in f.slew_s:
        ax.plot(
            t,
            np.interp(t, tr.t_s, y),
            "s",
            color=colour,
            mfc="white",
            ms=6,
            label=once("slew", "start / end of slewing"),
        )
    for t, a, b in f.axis_changes:
        ax.plot(
            t,
            np.interp(t, tr.t_s, y),
            "v",
            color=colour,
            mfc="white",
            ms=8,
            label=once("axis", "change of tip-over axis"),
        )
        ax.annotate(
            f"{AXES[a]}→{AXES[b]}",
            (t, np.interp(t, tr.t_s, y)),
            textcoords="offset points",
            xytext=(4, 6),
            fontsize=7,
            color=colour,
        )


def paper_figures(
    model: CraneModel,
    trajectories: dict[str, Trajectory],
    findings: dict[str, Findings],
    out_dir: str | Path,
) -> list[Path]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    # Fig. 5: CoG paths inside the support contour, and a close-up (the paper's detail C).
    fig, (ax_all, ax_zoom) = plt.subplots(1, 2, figsize=(12, 5.5))
    draw_contour(ax_all, model)
    for name, tr in trajectories.items():
        tips = np.array([model.boom_points(_joints(q))["tip"] for q in tr.joints[::10]])
        ax_all.plot(
            tips[:, 0], tips[:, 2], ":", color=COLOURS[name], lw=1, label=f"{name}: hook path τH"
        )
        ax_all.plot(
            tr.statics.cog_m[:, 0],
            tr.statics.cog_m[:, 2],
            color=COLOURS[name],
            lw=2,
            label=f"{name}: system CoG Wu",
        )
    ax_all.set_title("Fig. 5: hook and CoG paths over the support contour")
    ax_all.legend(fontsize=7, loc="upper right")
    draw_contour(ax_zoom, model)
    cogs = np.vstack([tr.statics.cog_m[:, [0, 2]] for tr in trajectories.values()])
    lo, hi = cogs.min(axis=0), cogs.max(axis=0)
    pad = 0.15 * max(hi - lo) + 0.1
    for name, tr in trajectories.items():
        c = tr.statics.cog_m
        ax_zoom.plot(c[:, 0], c[:, 2], color=COLOURS[name], lw=2, label=f"variant {name}")
        i = tr.i_min
        ax_zoom.plot(c[i, 0], c[i, 2], "x", color=COLOURS[name], ms=9)
    f3 = findings["III"]
    i3 = trajectories["III"].i_min
    c3 = trajectories["III"].statics.cog_m[i3]
    ax_zoom.annotate(
        f"III at Wb min: {f3.cog_s1s4_distance_m:.2f} m from S1S4",
        (c3[0], c3[2]),
        textcoords="offset points",
        xytext=(10, -20),
        fontsize=8,
        arrowprops={"arrowstyle": "-", "color": "0.5"},
    )
    ax_zoom.set_xlim(min(lo[0] - pad, model.contour.supports[0][0] - 0.1), hi[0] + pad)
    ax_zoom.set_ylim(lo[1] - pad, hi[1] + pad)
    ax_zoom.set_title("detail: system CoG paths (x = Wb minimum)")
    ax_zoom.legend(fontsize=8)
    paths.append(_save(fig, out / "fig5_cog_paths.png"))

    # Fig. 6: Wb(t) with the paper's markers.
    fig, ax = plt.subplots(figsize=(9, 5))
    seen: dict = {}
    for name, tr in trajectories.items():
        ax.plot(tr.t_s, tr.statics.wb, color=COLOURS[name], lw=1.8, label=f"variant {name}")
        _mark_time(ax, tr, tr.statics.wb, COLOURS[name], findings[name], seen)
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Wb (eq. 5.1, instantaneous)")
    ax.set_title("Fig. 6: safety indicator Wb over the handling cycle")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    paths.append(_save(fig, out / "fig6_wb.png"))

    # Fig. 7: min Ry(t) and dM_min(t).
    fig, (ax_r, ax_m) = plt.subplots(1, 2, figsize=(12, 4.5))
    for name, tr in trajectories.items():
        ax_r.plot(
            tr.t_s,
            tr.statics.reactions_n.min(axis=1) / 1e3,
            color=COLOURS[name],
            label=f"variant {name}",
        )
        ax_m.plot(
            tr.t_s, tr.statics.dm_nm.min(axis=1) / 1e3, color=COLOURS[name], label=f"variant {name}"
        )
    ax_r.set_title("Fig. 7a: least outrigger reaction min(Ry_i)")
    ax_r.set_ylabel("kN")
    ax_m.set_title("Fig. 7b: least tip-over moment margin ΔM_min")
    ax_m.set_ylabel("kN m")
    for ax in (ax_r, ax_m):
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    paths.append(_save(fig, out / "fig7_min_reaction_dm.png"))

    # Fig. 8: variant III, every reaction and every moment.
    tr = trajectories["III"]
    fig, (ax_r, ax_m) = plt.subplots(1, 2, figsize=(12, 4.5))
    for i in range(4):
        ax_r.plot(
            tr.t_s, tr.statics.reactions_n[:, i] / 1e3, color=SUPPORT_COLOURS[i], label=f"Ry{i + 1}"
        )
        ax_m.plot(
            tr.t_s,
            tr.statics.dm_nm[:, i] / 1e3,
            color=SUPPORT_COLOURS[i],
            label=f"ΔM about {AXES[i]}",
        )
    for ax in (ax_r, ax_m):
        ax.axvspan(*findings["III"].slew_s, color="0.9", label="slewing")
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax_r.set_title("Fig. 8a: variant III, outrigger reactions")
    ax_r.set_ylabel("kN")
    ax_m.set_title("Fig. 8b: variant III, tip-over moment margins")
    ax_m.set_ylabel("kN m")
    paths.append(_save(fig, out / "fig8_variant_iii.png"))
    return paths


def _joints(q):
    from gateway.crane.joints import Joints

    return Joints(*map(float, q))


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


MODE_SHADES = {1: ("gold", "LIMITING"), 2: ("tab:red", "STOP"), 3: ("0.6", "FAULT")}


def analysis_figures(analysis, model: CraneModel, out_dir: str | Path) -> list[Path]:
    """``analyze --plot``: the channels over time with the modes shaded, the CoG path over
    the support contour, and the measured reactions."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = np.asarray(analysis.t_s)
    paths = []

    fig, ax = plt.subplots(figsize=(10, 5))
    mode = np.asarray(analysis.mode)
    shaded: set[int] = set()
    for value, (colour, name) in MODE_SHADES.items():
        on = mode == value
        if not on.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        for start, end in zip(edges[::2], edges[1::2], strict=True):
            ax.axvspan(
                t[start],
                t[min(end, t.size - 1)],
                color=colour,
                alpha=0.25,
                label=None if value in shaded else name,
                lw=0,
            )
            shaded.add(value)
    ax.plot(t, analysis.wb_model, label="Wb model", color="tab:blue", lw=1.2)
    ax.plot(t, analysis.wb_measured, label="Wb measured", color="tab:orange", lw=1.2)
    ax.plot(t, analysis.wb_fused, label="Wb fused", color="k", lw=1.6, ls="--")
    for ts, reason in analysis.stops:
        ax.axvline(ts, color="tab:red", lw=1)
        ax.annotate(
            reason, (ts, ax.get_ylim()[1]), rotation=90, va="top", fontsize=7, color="tab:red"
        )
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("Wb")
    ax.set_title("the gateway's two channels and the fused value")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    paths.append(_save(fig, out / "wb_channels.png"))

    fig, ax = plt.subplots(figsize=(6, 6))
    draw_contour(ax, model)
    cog = np.asarray(analysis.cog_m, dtype=float)
    if cog.size:
        ax.plot(cog[:, 0], cog[:, 1], color="tab:red", lw=1.5, label="system CoG (model)")
        ax.legend(fontsize=8)
    ax.set_title("CoG path over the support contour")
    paths.append(_save(fig, out / "cog_path.png"))

    fig, ax = plt.subplots(figsize=(10, 4.5))
    reactions = np.asarray(analysis.reactions_n, dtype=float) / 1e3
    for i in range(4):
        if reactions.size:
            ax.plot(t, reactions[:, i], color=SUPPORT_COLOURS[i], label=f"Ry{i + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("kN")
    ax.set_title("measured outrigger reactions")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    paths.append(_save(fig, out / "reactions.png"))
    return paths
