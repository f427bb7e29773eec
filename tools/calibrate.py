"""Fit the truck and the support layout of the default crane to the paper's findings.

The paper publishes no masses or dimensions, so the few numbers that decide where the
system CoG runs relative to the support contour are fitted here (differential evolution)
within what a three-axle truck with a 10-12 t m crane behind the cab allows (``FREE``);
everything else in gateway/data/hiab_xs111.toml is a class estimate. The shipped file
holds a fit rounded (README.md, "Calibration"). Needs scipy (``pip install scipy``), which
the product itself does not.

    python tools/calibrate.py [--generations N] [--seed S] [--fix NAME=VALUE ...] [--literal]
    python tools/calibrate.py --check [--config F]

The layout fitted: the crane's stabilisers S1 (-z) and S4 (+z) on one line across the
truck, the rear support S2, S3 the rear bogie's tyres on a narrower track behind them, the
origin midway between the two lines on the centreline; the slew axis (and the crane base
under it) a little behind the stabilisers. Targets: ``gateway.study.paper.compare``,
I and II taking k1 -> k4 too where the layout allows.

``--literal`` reads eps as the paper's text does literally, 0 across the truck in the
plane Ozy: the model's slew angle is the paper's minus 90 deg. ``--check`` prints a
parameter file's findings against the paper, their robustness (truck +-0.5 t, the rear
support +-0.3 m along the truck) and the same crane under the literal reading of eps and
with beta read as the knuckle angle.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys

import numpy as np
from scipy.optimize import differential_evolution

from gateway.crane.params import TYRES, CraneParams, load_params
from gateway.crane.stability import AXES, CraneModel
from gateway.study.paper import (
    COG_S1S4_M,
    VARIANTS,
    WB_MIN_III,
    WINDOW_III_S,
    Findings,
    compare,
    load_variants,
)
from gateway.study.trajectory import Trajectory, run

# name: (low, high) and why; m, kg. "behind": along +x from the stabilisers' line.
FREE = {
    "truck_mass_kg": (8000.0, 12000.0),  # 3-axle chassis, cab, body, subframe: 8-12 t
    "truck_cog_behind_m": (0.0, 2.5),  # between the front axle and the rear bogie
    "truck_cog_z_m": (-0.08, 0.08),  # tanks, batteries, spare wheel all on one side at most
    "column_behind_m": (0.0, 0.6),  # the base carries the stabiliser housings under the column
    "rear_behind_m": (3.0, 5.0),  # the rear bogie's middle: 3-axle wheelbase less the cab
    "front_spread_m": (3.5, 5.5),  # pad to pad, beams out: 10-12 t m cranes
    "rear_track_m": (1.7, 2.1),  # the twin tyres' middles
    "rear_stiffness_ratio": (0.3, 1.0),  # tyres and suspension in series, softer than a pad
}


def _literal(q: np.ndarray) -> np.ndarray:
    """eps read literally, 0 across the truck (plane Ozy): ours is 90 deg on from it."""
    q = q.copy()
    q[:, 0] -= math.pi / 2
    return q


def _knuckle(q: np.ndarray) -> np.ndarray:
    """beta read as the knuckle angle between the arms (180 deg: in line, folding down):
    the outer arm's angle from the downward vertical is then alpha + beta - 180 deg."""
    q = q.copy()
    q[:, 2] = q[:, 1] + q[:, 2] - math.pi
    return q


#: How the paper's joint angles may be read: ours, and two others (README "Calibration").
READINGS = {"ours": None, "literal": _literal, "knuckle": _knuckle}


def layout(base: CraneParams, v) -> CraneParams:
    """``base`` with the fitted numbers ``v`` (``FREE`` order) put in."""
    mass, truck_behind, truck_z, column_behind, rear_behind, spread, track, ratio = v
    front_x = -rear_behind / 2
    rear_x = front_x + rear_behind
    column_x = front_x + column_behind
    k_front = base.support_stiffness_n_m[0]
    return dataclasses.replace(
        base,
        truck_mass_kg=mass,
        truck_cog_m=(front_x + truck_behind, base.truck_cog_m[1], truck_z),
        base_cog_m=(column_x, base.base_cog_m[1], 0.0),
        column_axis_m=(column_x, 0.0),
        supports_m=(
            (front_x, -spread / 2),
            (rear_x, -track / 2),
            (rear_x, track / 2),
            (front_x, spread / 2),
        ),
        support_stiffness_n_m=(k_front, ratio * k_front, ratio * k_front, k_front),
        support_kinds=(base.support_kinds[0], TYRES, TYRES, base.support_kinds[3]),
    )


def trajectories(
    params: CraneParams, scenarios, reading: str = "ours", step_s: float = 0.02
) -> dict[str, Trajectory]:
    model = CraneModel(params)
    out = {}
    for name, sc in scenarios.items():
        tr = run(model, sc, step_s)
        if READINGS[reading] is not None:
            q = READINGS[reading](tr.joints)
            tr = Trajectory(tr.t_s, q, model.evaluate_batch(q, sc.payload_kg), tr.plan)
        out[name] = tr
    return out


def findings(params, scenarios, reading="ours", step_s=0.02) -> dict[str, Findings]:
    trs = trajectories(params, scenarios, reading, step_s)
    return {name: Findings.of(tr) for name, tr in trs.items()}


def _k1_k4(f: Findings) -> bool:
    return (0, 3) in [(a, b) for _, a, b in f.slew_axis_changes()]


def cost(f: dict[str, Findings]) -> float:
    iii = f["III"]
    lo, hi = WINDOW_III_S
    c = ((iii.wb_min - WB_MIN_III) / 0.0005) ** 2
    c += ((iii.cog_s1s4_distance_m - COG_S1S4_M) / 0.005) ** 2
    c += 1e3 * max(0.0, lo - iii.t_wb_min_s, iii.t_wb_min_s - hi) ** 2
    c += 10.0 * max(0.0, lo + 0.3 - iii.t_wb_min_s, iii.t_wb_min_s - hi + 0.3) ** 2
    c += 1e3 * max(0.0, lo - iii.t_dm_s1s4_min_s, iii.t_dm_s1s4_min_s - hi) ** 2
    c += 100.0 * (iii.axis_at_min != 3) + 100.0 * (set(iii.lowest_two()) != {1, 2})
    c += 100.0 * (not _k1_k4(iii))
    for name in ("I", "II"):
        c += 1e4 * max(0.0, iii.wb_min + 0.01 - f[name].wb_min)  # III the lowest, clearly
        c += 1.0 * (not _k1_k4(f[name]))  # wanted, not required
    return c


def fit(base, scenarios, fixed: dict[str, float], generations: int, seed: int, reading: str):
    free = [n for n in FREE if n not in fixed]

    def full(w) -> list[float]:
        values = dict(zip(free, w, strict=True)) | fixed
        return [values[n] for n in FREE]

    def objective(w) -> float:
        return cost(findings(layout(base, full(w)), scenarios, reading))

    result = differential_evolution(
        objective,
        [FREE[n] for n in free],
        seed=seed,
        maxiter=generations,
        popsize=15,
        polish=False,
        workers=1,
    )
    return full(result.x), float(result.fun)


def _row(tag: str, f: dict[str, Findings]) -> str:
    iii = f["III"]
    changes = " ".join(f"{n}:{'k1->k4' if _k1_k4(f[n]) else '-'}" for n in VARIANTS)
    low = iii.lowest_two()
    return (
        f"  {tag:22s} III Wb_min {iii.wb_min:+.4f} at {iii.t_wb_min_s:5.2f} s, "
        f"CoG {iii.cog_s1s4_distance_m:.3f} m from S1S4 ({AXES[iii.axis_at_min]}), "
        f"lowest Ry{low[0] + 1} Ry{low[1] + 1}, dM(k4) lowest {iii.t_dm_s1s4_min_s:.2f} s; "
        f"I {f['I'].wb_min:+.4f}, II {f['II'].wb_min:+.4f}; {changes}"
    )


def check(params: CraneParams, scenarios) -> None:
    nominal = findings(params, scenarios, step_s=0.01)
    print(f"{params.source}: the paper's findings (step 0.01 s)")
    for reported, ours, holds in compare(nominal):
        print(f"  {'ok ' if holds else 'NO '} {reported:48s} {ours}")
    print("robustness (III; I, II Wb_min; k1 -> k4 in each slew):")
    print(_row("as shipped", nominal))
    for dm in (-500.0, 500.0):
        p = dataclasses.replace(params, truck_mass_kg=params.truck_mass_kg + dm)
        print(_row(f"truck {dm:+.0f} kg", findings(p, scenarios, step_s=0.01)))
    for dx in (-0.3, 0.3):
        s = params.supports_m
        moved = (s[0], (s[1][0] + dx, s[1][1]), (s[2][0] + dx, s[2][1]), s[3])
        p = dataclasses.replace(params, supports_m=moved)
        print(_row(f"rear support {dx:+.1f} m", findings(p, scenarios, step_s=0.01)))
    literal = findings(params, scenarios, "literal", step_s=0.01)
    tr = trajectories(params, scenarios, "literal", step_s=0.01)["III"]
    lo, hi = WINDOW_III_S
    inside = (tr.t_s >= lo) & (tr.t_s <= hi)
    d4 = tr.statics.axis_distance_m[:, 3]
    print("the same crane, eps read literally (0 across the truck):")
    print(_row("literal", literal))
    print(
        f"  III: the boom over the front edge at {literal['III'].t_dm_s1s4_min_s:.2f} s, the "
        f"CoG {d4.min():.3f} m from S1S4 then; within {lo:.0f}-{hi:.0f} s no nearer than "
        f"{d4[inside].min():.3f} m; Wb there at least {tr.statics.wb[inside].min():.4f}"
    )
    print("the same crane, beta read as the knuckle angle (outer = alpha + beta - 180 deg):")
    print(_row("knuckle", findings(params, scenarios, "knuckle", step_s=0.01)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tools/calibrate.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--generations", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--literal", action="store_true", help="fit eps read literally")
    ap.add_argument("--check", action="store_true", help="check a parameter file and exit")
    ap.add_argument("--config", metavar="F", help="parameter file (default: the shipped one)")
    args = ap.parse_args(argv)
    base = load_params(args.config)
    scenarios = load_variants()
    if args.check:
        check(base, scenarios)
        return 0
    fixed = {}
    for item in args.fix:
        name, _, value = item.partition("=")
        if name not in FREE:
            print(f"error: --fix {item}: unknown (known: {', '.join(FREE)})", file=sys.stderr)
            return 2
        fixed[name] = float(value)
    reading = "literal" if args.literal else "ours"
    v, c = fit(base, scenarios, fixed, args.generations, args.seed, reading)
    for name, value in zip(FREE, v, strict=True):
        print(f"{name:22s} = {value:9.4f}{'  (fixed)' if name in fixed else ''}")
    print(f"cost {c:.4f}")
    p = layout(base, v)
    print(
        f"file: truck cog_m x, z = {p.truck_cog_m[0]:.4f}, {p.truck_cog_m[2]:.4f}; column "
        f"axis_m x = {p.column_axis_m[0]:.4f}; supports (x, z) = "
        + ", ".join(f"({x:.4f}, {z:.4f})" for x, z in p.supports_m)
        + f"; rear stiffness {p.support_stiffness_n_m[1]:.4g} N/m"
    )
    f = findings(p, scenarios, reading, step_s=0.01)
    print(_row("fitted" + (" (literal)" if args.literal else ""), f))
    if not args.literal:
        for reported, ours, holds in compare(f):
            print(f"  {'ok ' if holds else 'NO '} {reported:48s} {ours}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
