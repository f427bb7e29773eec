"""The figures a crane engineer puts in a report: written, named after their session,
legends and labels present and clear of each other, values as the analysis computed them.

No pixel comparisons: the tests look at the matplotlib artists of each figure (texts,
legends, lines, their boxes on the canvas) before it is written.
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.legend import Legend
from matplotlib.text import Annotation, Text

from gateway.cli import main
from gateway.shell.analysis import analyze_log
from gateway.study import figures as F
from gateway.study.paper import reproduce

SESSIONS = Path(__file__).resolve().parents[1] / "sessions"
CLOSED = SESSIONS / "slew_overload_closed_loop.log"
OPEN = SESSIONS / "slew_overload_open_loop.log"
FAULT = SESSIONS / "encoder_fault_closed_loop.log"
PNG = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------------------
# What a figure holds


def renderer(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def legends(fig) -> list[Legend]:
    found = list(fig.legends)
    for ax in fig.axes:
        found += [a for a in ax.get_children() if isinstance(a, Legend)]
    return found


def legend_labels(fig) -> list[str]:
    return [t.get_text() for leg in legends(fig) for t in leg.get_texts()]


def annotations(ax) -> list[str]:
    return [t.get_text() for t in ax.texts if t.get_text()]


def all_text(fig) -> str:
    parts = [ax.get_title() for ax in fig.axes] + legend_labels(fig)
    for ax in fig.axes:
        parts += annotations(ax)
    return "\n".join(parts)


def drawn_texts(ax, r) -> list[tuple[str, object]]:
    """(text, box) of what the axes shows: its title and texts (an annotation of a point
    out of view is not drawn)."""
    out = []
    if ax.get_title():
        out.append((ax.get_title(), Text.get_window_extent(ax.title, r)))
    x0, x1 = sorted(ax.get_xlim())
    y0, y1 = sorted(ax.get_ylim())
    for t in ax.texts:
        if not t.get_text() or not t.get_visible():
            continue
        if isinstance(t, Annotation) and t.xycoords == "data":
            x, y = t.xy
            if not (x0 <= x <= x1 and y0 <= y <= y1):
                continue
        out.append((t.get_text(), F._text_box(t, r)))
    return out


def pixels(ax, xy) -> np.ndarray:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return ax.transData.transform(xy[np.isfinite(xy).all(axis=1)])


def inside(box, px) -> bool:
    x, y = px[:, 0], px[:, 1]
    return bool(np.any((x > box.x0) & (x < box.x1) & (y > box.y0) & (y < box.y1)))


def the(ax, pattern: str) -> Annotation:
    found = [t for t in ax.texts if re.search(pattern, t.get_text())]
    assert len(found) == 1, (pattern, annotations(ax))
    return found[0]


# --------------------------------------------------------------------------------------
# Fixtures: the paper's figures and three sessions' figures, built once


@pytest.fixture(scope="module")
def paper(model):
    trajectories, findings = reproduce(model)
    figs = F.paper_figure_set(model, trajectories, findings)
    yield trajectories, findings, figs
    for fig in figs.values():
        plt.close(fig)


@pytest.fixture(scope="module")
def sessions(model):
    out = {}
    for log in (CLOSED, OPEN, FAULT):
        analysis = analyze_log(log, model)
        out[log.stem] = (analysis, F.analysis_figure_set(analysis, model, log))
    yield out
    for _, figs in out.values():
        for fig in figs.values():
            plt.close(fig)


def every_figure(paper, sessions):
    yield from paper[2].items()
    for stem, (_, figs) in sessions.items():
        for name, fig in figs.items():
            yield f"{stem}_{name}", fig


# --------------------------------------------------------------------------------------
# Written, and where


def test_paper_plot_writes_the_four_figures(tmp_path, capsys):
    assert main(["paper", "--plot", str(tmp_path / "figs")]) == 0
    written = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert written == sorted(F.PAPER_FIGURES)
    for name in written:
        assert (tmp_path / "figs" / name).read_bytes()[:8] == PNG
    out = capsys.readouterr().out
    assert all(f"figure: {tmp_path / 'figs' / n}" in out for n in F.PAPER_FIGURES)


def test_analyze_plot_names_the_figures_after_the_log(tmp_path, capsys):
    figs = tmp_path / "figs"
    assert main(["analyze", str(CLOSED), "--plot", str(figs)]) == 0
    assert main(["analyze", str(OPEN), "--plot", str(figs)]) == 0
    names = sorted(p.name for p in figs.iterdir())
    # two sessions in one directory: six figures, none overwriting the other's
    assert names == sorted(
        f"{log.stem}_{name}" for log in (CLOSED, OPEN) for name in F.ANALYSIS_FIGURES
    )
    assert all((figs / n).read_bytes()[:8] == PNG for n in names)


def test_figures_without_a_log_keep_the_plain_names(tmp_path, model, sessions):
    analysis, _ = sessions[CLOSED.stem]
    paths = F.analysis_figures(analysis, model, tmp_path)
    assert sorted(p.name for p in paths) == sorted(F.ANALYSIS_FIGURES)


@pytest.mark.parametrize(
    ("log", "stem"),
    [("sessions/run.log", "run"), ("run.blf", "run"), ("x/run.log.gz", "run"), ("-", "stdin")],
)
def test_log_stem(log, stem):
    assert F.log_stem(log) == stem


@pytest.mark.parametrize("command", ["paper", "analyze"])
def test_plot_onto_a_png_name_is_one_line_exit_2(tmp_path, capsys, command):
    target = tmp_path / "fig.png"
    argv = [command, *([str(CLOSED)] if command == "analyze" else []), "--plot", str(target)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {target}: ") and err.count("\n") == 1
    assert "directory" in err
    assert not target.exists()  # never a directory named fig.png


@pytest.mark.parametrize("command", ["paper", "analyze"])
def test_plot_onto_an_existing_file_is_one_line_exit_2(tmp_path, capsys, command):
    target = tmp_path / "figures"
    target.write_text("not a directory\n")
    argv = [command, *([str(CLOSED)] if command == "analyze" else []), "--plot", str(target)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {target}: ") and err.count("\n") == 1
    assert target.read_text() == "not a directory\n"


def test_plot_where_no_directory_can_be_made_is_a_config_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(F.ConfigError, match="cannot create"):
        F.figure_dir(blocker / "sub")


# --------------------------------------------------------------------------------------
# Every figure: labels clear of each other, units on the axes


def test_no_two_labels_overlap(paper, sessions):
    for name, fig in every_figure(paper, sessions):
        r = renderer(fig)
        for ax in fig.axes:
            boxes = drawn_texts(ax, r)
            for i, (a, box_a) in enumerate(boxes):
                for b, box_b in boxes[i + 1 :]:
                    assert not box_a.overlaps(box_b), (name, a, b)
            for leg in legends(fig):
                for a, box in boxes:
                    assert not box.overlaps(leg.get_window_extent(r)), (name, a)


def test_every_axis_names_its_quantity_and_unit(paper, sessions):
    unit = re.compile(r"\S.*\[.+\]")
    for name, fig in every_figure(paper, sessions):
        for ax in fig.axes:
            for label in (ax.get_xlabel(), ax.get_ylabel()):
                if label and label != "slewing":  # the slewing strip's rows are variants
                    assert unit.match(label), (name, label)


def test_legends_are_off_the_curves(paper, sessions):
    """Every legend of a time plot or of the CoG path sits outside the axes' frame."""
    for name, fig in every_figure(paper, sessions):
        if name.startswith("fig5"):
            continue  # fig. 5's legend is the figure's, below both panels: checked next
        r = renderer(fig)
        frames = [ax.get_window_extent(r) for ax in fig.axes]
        for leg in legends(fig):
            box = leg.get_window_extent(r)
            assert not any(box.overlaps(f) for f in frames), name
    fig5 = paper[2]["fig5_cog_paths.png"]
    r = renderer(fig5)
    (leg,) = fig5.legends
    assert all(leg.get_window_extent(r).y1 <= ax.get_window_extent(r).y0 for ax in fig5.axes)


# --------------------------------------------------------------------------------------
# The paper's figures


def test_fig5_legend_names_every_mark(paper):
    labels = legend_labels(paper[2]["fig5_cog_paths.png"])
    for expected in (
        "variant I",
        "variant II",
        "variant III",
        r"hook path $\tau_H$",
        "system CoG $W_u$",
        "Wb minimum",
        "slewing column axis",
        "support $S_i$",
        "CoG start",
        "CoG end",
    ):
        assert expected in labels


def test_fig5_support_labels_are_beside_their_squares(paper, model):
    fig = paper[2]["fig5_cog_paths.png"]
    r = renderer(fig)
    ax = fig.axes[0]
    squares = pixels(ax, model.contour.supports)
    for i in range(4):
        box = F._text_box(the(ax, rf"^\$S_{i + 1}\$$"), r)
        near = squares[i]
        square = np.array([np.add(near, (dx, dy)) for dx in (-5, 0, 5) for dy in (-5, 0, 5)])
        assert not inside(box, square), f"S{i + 1}"


def test_fig5_iii_annotation_holds_the_findings_and_no_path_crosses_it(paper):
    trajectories, findings, figs = paper
    fig = figs["fig5_cog_paths.png"]
    r = renderer(fig)
    ax = fig.axes[1]
    f3 = findings["III"]
    note = the(ax, r"^III: Wb min")
    assert f"{f3.wb_min:.4f}" in note.get_text()
    assert f"{f3.t_wb_min_s:.2f} s" in note.get_text()
    assert f"{f3.cog_s1s4_distance_m:.2f} m" in note.get_text()
    assert the(ax, r"^d = ").get_text() == f"d = {f3.cog_s1s4_distance_m:.2f} m"
    box = F._text_box(note, r)
    for tr in trajectories.values():
        assert not inside(box, pixels(ax, tr.statics.cog_m[:, [0, 2]]))
    # the minima are marked, large enough to find
    marks = [ln for ln in ax.lines if ln.get_marker() == "X"]
    assert len(marks) == 3 and all(ln.get_markersize() >= 10 for ln in marks)


def test_fig6_marks_iii_minimum_and_has_neutral_markers_of_its_own(paper):
    trajectories, findings, figs = paper
    ax = figs["fig6_wb.png"].axes[0]
    f3 = findings["III"]
    note = the(ax, r"^III: Wb min")
    assert f"{f3.wb_min:.4f}" in note.get_text() and f"{f3.t_wb_min_s:.2f} s" in note.get_text()
    titles = {leg.get_title().get_text(): leg for leg in legends(figs["fig6_wb.png"])}
    assert set(titles) == {"variants", "markers"}
    markers = [t.get_text() for t in titles["markers"].get_texts()]
    assert "start / end of movement" in markers and "start / end of slewing" in markers
    assert any(m.startswith("change of tip-over axis") for m in markers)
    events = [ln for ln in ax.lines if ln.get_marker() in ("o", "s", "v")]
    assert len(events) == 3 * len(trajectories)
    assert all(ln.get_color() == F.NEUTRAL for ln in events)


def test_fig7_names_its_quantities_and_shows_the_slewing(paper):
    _, findings, figs = paper
    fig = figs["fig7_min_reaction_dm.png"]
    ax_r, ax_m, strip_r, strip_m = fig.axes
    assert ax_r.get_ylabel() == r"$\min(R_{y_i})$ [kN]"
    assert ax_m.get_ylabel() == r"$\Delta M_{\min}$ [kN m]"
    for strip in (strip_r, strip_m):
        bars = [c for c in strip.collections if isinstance(c, PolyCollection)]
        assert len(bars) == len(findings)
        spans = sorted(
            (round(float(p.vertices[:, 0].min()), 6), round(float(p.vertices[:, 0].max()), 6))
            for c in bars
            for p in c.get_paths()
        )
        expected = sorted(
            (round(lo, 6), round(hi, 6)) for lo, hi in (f.slew_s for f in findings.values())
        )
        assert spans == expected
    f3 = findings["III"]
    assert f"{f3.min_reaction_n / 1e3:.2f} kN" in the(ax_r, r"^III:").get_text()
    assert f"{f3.dm_min_nm / 1e3:.2f} kN m" in the(ax_m, r"^III:").get_text()


def test_fig8_marks_the_wb_minimum_and_the_least_moment_about_s1s4(paper):
    _, findings, figs = paper
    fig = figs["fig8_variant_iii.png"]
    f3 = findings["III"]
    labels = legend_labels(fig)
    assert f"Wb minimum ({f3.t_wb_min_s:.2f} s)" in labels and "slewing" in labels
    ax_m = fig.axes[1]
    assert f"at {f3.t_dm_s1s4_min_s:.2f} s" in the(ax_m, r"k4").get_text()


# --------------------------------------------------------------------------------------
# analyze's figures


def test_wb_channels_title_names_the_log_and_says_would_have_for_open_loop(sessions):
    for stem in (CLOSED.stem, OPEN.stem):
        analysis, figs = sessions[stem]
        fig = figs["wb_channels.png"]
        ax = fig.axes[0]
        assert f"{stem}.log" in ax.get_title()
        words = all_text(fig)
        if analysis.own_frames == 0:
            assert "open loop" in ax.get_title()
            assert "would have stopped" in words and "would have limited" in words
        else:
            assert "closed loop" in ax.get_title() and "would have" not in words
    assert sessions[OPEN.stem][0].own_frames == 0 and sessions[CLOSED.stem][0].own_frames > 0


def test_wb_channels_stop_labels_sit_above_the_frame_under_the_title(sessions):
    for analysis, figs in sessions.values():
        fig = figs["wb_channels.png"]
        r = renderer(fig)
        ax = fig.axes[0]
        frame = ax.get_window_extent(r)
        title = Text.get_window_extent(ax.title, r)
        labels = [t for t in ax.texts if "stop" in t.get_text() and t.xycoords != "data"]
        assert len(labels) == len(analysis.stops)
        for (ts, reason), label in zip(analysis.stops, labels, strict=True):
            assert reason in label.get_text() and f"{ts:.2f} s" in label.get_text()
            opening = "would have stopped: " if analysis.own_frames == 0 else "stop: "
            assert label.get_text().startswith(opening)
            box = F._text_box(label, r)
            assert box.y0 >= frame.y1 and not box.overlaps(title)


def test_wb_channels_annotates_the_fused_minimum(sessions):
    for analysis, figs in sessions.values():
        value, t = analysis.minimum("wb_fused")
        text = the(figs["wb_channels.png"].axes[0], r"^fused Wb min").get_text()
        assert f"{value:.4f}" in text and f"{t:.2f} s" in text


def test_the_faulted_sensor_is_named_where_the_model_channel_ends(sessions):
    analysis, figs = sessions[FAULT.stem]
    t_fault, sensor, kind = analysis.faults[0]
    assert sensor.endswith("Encoder")
    wb = the(figs["wb_channels.png"].axes[0], r"^model channel ends").get_text()
    assert f"{t_fault:.2f} s" in wb and sensor in wb and kind in wb
    cog = the(figs["cog_path.png"].axes[0], r"^model CoG ends").get_text()
    assert sensor in cog
    # a channel that never ends says nothing of the kind
    _, clean = sessions[CLOSED.stem]
    assert "channel ends" not in all_text(clean["wb_channels.png"])


def test_cog_path_marks_start_end_direction_minimum_and_stops(sessions, model):
    for analysis, figs in sessions.values():
        fig = figs["cog_path.png"]
        ax = fig.axes[0]
        labels = legend_labels(fig)
        assert {"start", "end", "Wb minimum (model)", "CoG (model)"} <= set(labels)
        assert any(label.startswith("CoG from the load cells") for label in labels)
        arrows = [t for t in ax.texts if isinstance(t, Annotation) and not t.get_text()]
        assert len(arrows) >= 2  # which way the CoG went
        value, _ = analysis.minimum("wb_model")
        assert f"{value:.4f}" in the(ax, r"^Wb model min").get_text()
        for ts, reason in analysis.stops:
            assert any(reason in a and f"{ts:.2f} s" in a for a in annotations(ax))
        if analysis.stops:
            assert any(label in labels for label in ("stop", "would have stopped"))


def test_cog_path_support_labels_are_all_in_the_picture(sessions):
    _, figs = sessions[CLOSED.stem]
    fig = figs["cog_path.png"]
    r = renderer(fig)
    ax = fig.axes[0]
    frame = ax.get_window_extent(r)
    for i in range(4):
        box = F._text_box(the(ax, rf"^\$S_{i + 1}\$$"), r)
        assert frame.x0 <= box.x0 and box.x1 <= frame.x1, f"S{i + 1}"
        assert frame.y0 <= box.y0 and box.y1 <= frame.y1, f"S{i + 1}"


def test_reactions_mark_the_stops_the_bound_and_the_least(sessions, model):
    for analysis, figs in sessions.values():
        fig = figs["reactions.png"]
        ax = fig.axes[0]
        labels = legend_labels(fig)
        assert [f"$R_{{y{i}}}$ measured" for i in range(1, 5)] == labels[
            labels.index("$R_{y1}$ measured") : labels.index("$R_{y1}$ measured") + 4
        ]
        assert any(label.startswith("least $R_y$ at Wb = 0") for label in labels)
        verticals = {
            round(float(ln.get_xdata()[0]), 6) for ln in ax.lines if len(set(ln.get_xdata())) == 1
        }
        assert {round(ts, 6) for ts, _ in analysis.stops} <= verticals
        r = np.asarray(analysis.reactions_n, dtype=float)
        whole = np.isfinite(r).all(axis=1)
        least = r[whole].min() / 1e3
        assert f"{least:.2f} kN" in the(ax, r"^least: ").get_text()


def test_measured_cog_is_the_centre_of_the_reactions(model):
    supports = np.asarray(model.contour.supports, dtype=float)
    even = F.measured_cog([(1.0, 1.0, 1.0, 1.0)], supports)[0]
    assert np.allclose(even, supports.mean(axis=0))
    on_s3 = F.measured_cog([(0.0, 0.0, 5e3, 0.0)], supports)[0]
    assert np.allclose(on_s3, supports[2])
    nothing = F.measured_cog([(0.0, 0.0, 0.0, 0.0), (math.nan, 1.0, 1.0, 1.0)], supports)
    assert np.isnan(nothing).all()


def test_measured_cog_follows_the_model_in_a_healthy_session(sessions, model):
    analysis, _ = sessions[CLOSED.stem]
    cells = F.measured_cog(analysis.reactions_n, model.contour.supports)
    cog = np.asarray(analysis.cog_m, dtype=float)
    both = np.isfinite(cells).all(axis=1) & np.isfinite(cog).all(axis=1)
    assert both.sum() > 100
    assert np.abs(cells[both] - cog[both]).max() < 0.1  # m: the same CoG, two ways


def test_a_session_without_estimates_still_gets_its_figures(tmp_path, model):
    """Nothing to draw but the contour and the modes: figures, no exception, no warning."""
    from gateway.shell.analysis import Analysis

    nan4 = (math.nan,) * 4
    empty = Analysis(frames=3)
    for t in (0.0, 0.01, 0.02):  # FAULT, no estimate, every limit at 0
        empty.series.add(t, 3, (math.nan, math.nan), (math.nan,) * 3 + (0.0,) + nan4)
    assert len(empty.t_s) == 3 and empty.mode == [3, 3, 3]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for analysis in (Analysis(), empty):
            paths = F.analysis_figures(analysis, model, tmp_path, log="nothing.log")
            assert all(p.read_bytes()[:8] == PNG for p in paths)
