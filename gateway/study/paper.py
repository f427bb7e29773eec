"""The paper's handling task (Table 1): the three variants and their findings (sec. 5)."""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from gateway.crane.joints import Joints
from gateway.crane.stability import AXES, CraneModel
from gateway.study.scenario import Scenario, load_scenario
from gateway.study.trajectory import Trajectory, run

VARIANTS = ("I", "II", "III")

# What the paper reports (sec. 5, Figs. 5-8), and how close counts as reproduced
# Wb_min within 0.005, the CoG's distance from S1S4 within 0.05 m.
WB_MIN_III = 0.002
WB_MIN_TOLERANCE = 0.005
WINDOW_III_S = (14.0, 16.0)  # Wb, min Ry and dM lowest "between the 14th and 16th second"
COG_S1S4_M = 0.34
COG_S1S4_TOLERANCE_M = 0.05


def variant_path(name: str) -> Path:
    return Path(
        str(resources.files("gateway") / "data" / "scenarios" / f"variant_{name.lower()}.toml")
    )


def load_variants() -> dict[str, Scenario]:
    return {name: load_scenario(variant_path(name)) for name in VARIANTS}


@functools.cache
def start_pose() -> Joints:
    """The start pose of the handling task (Table 1), the same in all three variants: the
    variant files are its one home."""
    return load_scenario(variant_path(VARIANTS[0])).initial


@dataclass(frozen=True)
class Findings:
    """One variant's row of the findings table (SI)."""

    duration_s: float
    wb_min: float
    t_wb_min_s: float
    min_reaction_n: float
    dm_min_nm: float  # least tip-over moment margin over the whole cycle
    axis_at_min: int  # governing axis at the Wb minimum, 0..3 for k1..k4
    cog_axis_distance_m: float  # CoG to that axis at the Wb minimum
    cog_s1s4_distance_m: float  # CoG to S1S4 (k4) at the Wb minimum: the paper's 0.34 m
    reactions_at_min_n: tuple[float, float, float, float]  # Ry1..Ry4 at the Wb minimum
    t_dm_s1s4_min_s: float  # when dM about S1S4 (k4) is lowest
    slew_s: tuple[float, float]
    axis_changes: tuple[tuple[float, int, int], ...]

    @classmethod
    def of(cls, tr: Trajectory) -> Findings:
        st, i = tr.statics, tr.i_min
        gov = int(st.governing_axis[i])
        slew = tr.windows("slew")
        return cls(
            duration_s=tr.duration_s,
            wb_min=float(st.wb[i]),
            t_wb_min_s=float(tr.t_s[i]),
            min_reaction_n=float(st.reactions_n.min()),
            dm_min_nm=float(st.dm_nm.min()),
            axis_at_min=gov,
            cog_axis_distance_m=float(st.axis_distance_m[i, gov]),
            cog_s1s4_distance_m=float(st.axis_distance_m[i, 3]),
            reactions_at_min_n=tuple(float(r) for r in st.reactions_n[i]),
            t_dm_s1s4_min_s=float(tr.t_s[int(np.argmin(st.dm_nm[:, 3]))]),
            slew_s=slew[0] if slew else (0.0, 0.0),
            axis_changes=tuple(tr.axis_changes()),
        )

    def slew_axis_changes(self) -> list[tuple[float, int, int]]:
        """The governing axis's changes while the boom slews."""
        lo, hi = self.slew_s
        return [c for c in self.axis_changes if lo <= c[0] <= hi]

    def lowest_two(self) -> tuple[int, int]:
        """The two least loaded supports at the Wb minimum (0..3 for S1..S4), in order."""
        order = sorted(range(4), key=lambda k: self.reactions_at_min_n[k])
        return order[0], order[1]

    def as_json(self) -> dict:
        return {
            "duration_s": self.duration_s,
            "wb_min": self.wb_min,
            "t_wb_min_s": self.t_wb_min_s,
            "min_reaction_kn": self.min_reaction_n / 1e3,
            "dm_min_knm": self.dm_min_nm / 1e3,
            "axis_at_min": AXES[self.axis_at_min],
            "cog_axis_distance_m": self.cog_axis_distance_m,
            "cog_s1s4_distance_m": self.cog_s1s4_distance_m,
            "reactions_at_min_kn": [r / 1e3 for r in self.reactions_at_min_n],
            "t_dm_s1s4_min_s": self.t_dm_s1s4_min_s,
            "slew_s": list(self.slew_s),
            "axis_changes": [
                {"t_s": t, "from": AXES[a], "to": AXES[b]} for t, a, b in self.axis_changes
            ],
        }


def reproduce(
    model: CraneModel, step_s: float = 0.01
) -> tuple[dict[str, Trajectory], dict[str, Findings]]:
    trajectories = {name: run(model, sc, step_s) for name, sc in load_variants().items()}
    return trajectories, {name: Findings.of(tr) for name, tr in trajectories.items()}


def format_table(findings: dict[str, Findings]) -> str:
    rows = [
        ("duration", "s", lambda f: f"{f.duration_s:.2f}"),
        ("Wb min", "", lambda f: f"{f.wb_min:.4f}"),
        ("  at", "s", lambda f: f"{f.t_wb_min_s:.2f}"),
        ("min Ry", "kN", lambda f: f"{f.min_reaction_n / 1e3:.2f}"),
        ("dM min", "kN m", lambda f: f"{f.dm_min_nm / 1e3:.2f}"),
        ("axis at Wb min", "", lambda f: AXES[f.axis_at_min]),
        ("CoG to that axis", "m", lambda f: f"{f.cog_axis_distance_m:.3f}"),
        ("CoG to S1S4", "m", lambda f: f"{f.cog_s1s4_distance_m:.3f}"),
        (
            "Ry1..4 at Wb min",
            "kN",
            lambda f: "/".join(f"{r / 1e3:.1f}" for r in f.reactions_at_min_n),
        ),
        ("dM about S1S4 lowest", "s", lambda f: f"{f.t_dm_s1s4_min_s:.2f}"),
        ("slewing", "s", lambda f: f"{f.slew_s[0]:.2f}-{f.slew_s[1]:.2f}"),
        (
            "axis changes",
            "",
            lambda f: (
                ", ".join(f"{AXES[a]}->{AXES[b]}@{t:.1f}" for t, a, b in f.axis_changes) or "-"
            ),
        ),
    ]
    names = list(findings)
    lines = [f"{'variant':22s}" + "".join(f"{n:>24s}" for n in names)]
    for label, unit, cell in rows:
        head = f"{label} [{unit}]" if unit else label
        lines.append(f"{head:22s}" + "".join(f"{cell(findings[n]):>24s}" for n in names))
    return "\n".join(lines)


def _within(value: float, window: tuple[float, float]) -> bool:
    return window[0] <= value <= window[1]


def _changes(f: Findings) -> str:
    """The axis changes in the slew; where there are none, those outside it."""

    def spell(changes) -> str:
        return ", ".join(f"{AXES[a]}->{AXES[b]} at {t:.2f} s" for t, a, b in changes)

    if f.slew_axis_changes():
        return spell(f.slew_axis_changes())
    if f.axis_changes:
        return f"none in the slew ({spell(f.axis_changes)}, outside it)"
    return "none"


def compare(findings: dict[str, Findings]) -> list[tuple[str, str, bool]]:
    """The paper's findings (sec. 5) against ours: (what the paper reports, what we get,
    whether it holds within the tolerances above)."""
    iii = findings["III"]
    worst = min(findings, key=lambda n: findings[n].wb_min)
    ry = iii.reactions_at_min_n
    low = iii.lowest_two()
    lo, hi = WINDOW_III_S
    return [
        (
            "all three variants stable, Wb > 0",
            ", ".join(f"{n} {f.wb_min:.4f}" for n, f in findings.items()),
            all(f.wb_min > 0 for f in findings.values()),
        ),
        ("variant III the worst", worst, worst == "III"),
        (
            f"III: Wb_min = {WB_MIN_III}",
            f"{iii.wb_min:.4f}",
            abs(iii.wb_min - WB_MIN_III) <= WB_MIN_TOLERANCE,
        ),
        (
            f"reached between {lo:.0f} s and {hi:.0f} s",
            f"{iii.t_wb_min_s:.2f} s (slew {iii.slew_s[0]:.2f}-{iii.slew_s[1]:.2f} s)",
            _within(iii.t_wb_min_s, WINDOW_III_S),
        ),
        (
            f"CoG {COG_S1S4_M} m from tip-over axis S1S4",
            f"{iii.cog_s1s4_distance_m:.3f} m, {AXES[iii.axis_at_min]} governing",
            abs(iii.cog_s1s4_distance_m - COG_S1S4_M) <= COG_S1S4_TOLERANCE_M
            and iii.axis_at_min == 3,
        ),
        (
            "governing axis changes k1 -> k4 during slewing",
            "; ".join(f"{n}: {_changes(f)}" for n, f in findings.items()),
            (0, 3) in [(a, b) for _, a, b in iii.slew_axis_changes()],
        ),
        (
            "Ry2 and Ry3 the lowest (III)",
            "Ry1..Ry4 = "
            + ", ".join(f"{r / 1e3:.2f}" for r in ry)
            + f" kN: Ry{low[0] + 1} and Ry{low[1] + 1} the lowest",
            set(low) == {1, 2},
        ),
        (
            f"dM (about S1S4) lowest between {lo:.0f} s and {hi:.0f} s",
            f"{iii.t_dm_s1s4_min_s:.2f} s",
            _within(iii.t_dm_s1s4_min_s, WINDOW_III_S),
        ),
    ]
