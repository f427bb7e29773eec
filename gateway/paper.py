"""The paper's handling task (Table 1): the three variants and their findings (sec. 5)."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from gateway.scenario import Scenario, load_scenario
from gateway.stability import AXES, CraneModel
from gateway.trajectory import Trajectory, run

VARIANTS = ("I", "II", "III")

# What the paper reports (sec. 5, Figs. 5-8), for the side-by-side table.
REPORTED = {
    "stable": "all three variants, Wb > 0",
    "worst": "III",
    "wb_min_iii": 0.002,
    "t_wb_min_iii_s": (14.0, 16.0),
    "cog_s1s4_distance_m": 0.34,
    "axis_change": "k1 -> k4 during slewing",
}


def variant_path(name: str) -> Path:
    return Path(
        str(resources.files("gateway") / "data" / "scenarios" / f"variant_{name.lower()}.toml")
    )


def load_variants() -> dict[str, Scenario]:
    return {name: load_scenario(variant_path(name)) for name in VARIANTS}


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
            slew_s=slew[0] if slew else (0.0, 0.0),
            axis_changes=tuple(tr.axis_changes()),
        )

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
