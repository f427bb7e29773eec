"""Fit the free layout parameters of the default crane to the paper's findings.

The paper publishes no masses or dimensions, so the few numbers that decide where the
system CoG runs relative to the support contour are fitted here; everything else in
gateway/data/hiab_xs111.toml is a class estimate. The shipped file holds these values
rounded (see README.md, "Calibration"). Needs scipy (``pip install scipy``), which the
product itself does not.

Targets (paper sec. 5, issue #2): variant III the lowest, Wb_min = 0.002 between 14 s and
16 s (13-17 s accepted), the CoG 0.34 m from S1S4 (k4) at that moment, all variants
stable with I and II clearly above III, the governing axis changing during each slew
(k1 -> k4 in the paper), and a clear minimum (the slew start of III at least 0.03 higher).

    python tools/calibrate.py [GENERATIONS]
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np
from scipy.optimize import differential_evolution

from gateway.paper import VARIANTS, load_variants
from gateway.params import load_params
from gateway.stability import CraneModel
from gateway.trajectory import run

# name: (low, high), m and kg; x runs along the truck (cab at -x), z across it
FREE = {
    "truck_mass_kg": (6000.0, 12000.0),
    "truck_cog_x": (-1.5, 1.5),
    "truck_cog_z": (-0.15, 0.15),
    "column_behind_front_axis": (0.1, 0.6),
    "front_x": (-3.0, -0.8),
    "rear_x": (0.8, 4.0),
    "half_spread_z": (1.5, 2.6),
}


def layout(base, v):
    truck_mass, truck_x, truck_z, column_offset, front_x, rear_x, spread = v
    column_x = front_x + column_offset
    return dataclasses.replace(
        base,
        truck_mass_kg=truck_mass,
        truck_cog_m=(truck_x, base.truck_cog_m[1], truck_z),
        base_cog_m=(column_x, base.base_cog_m[1], 0.0),
        column_axis_m=(column_x, 0.0),
        supports_m=((front_x, -spread), (rear_x, -spread), (rear_x, spread), (front_x, spread)),
    )


def findings(params, scenarios) -> dict[str, dict]:
    model = CraneModel(params)
    out = {}
    for name, sc in scenarios.items():
        tr = run(model, sc, step_s=0.02)
        i = tr.i_min
        slew = tr.windows("slew")[0]
        changes = [(a, b) for t, a, b in tr.axis_changes() if slew[0] <= t <= slew[1]]
        out[name] = {
            "wb": float(tr.statics.wb[i]),
            "t": float(tr.t_s[i]),
            "d4": float(tr.statics.axis_distance_m[i, 3]),
            "gov": int(tr.statics.governing_axis[i]),
            "k1k4": (0, 3) in changes,
            "change": bool(changes),
            "wb_slew_start": float(np.interp(slew[0], tr.t_s, tr.statics.wb)),
        }
    return out


def cost(v, base, scenarios) -> float:
    f = findings(layout(base, v), scenarios)
    iii = f["III"]
    c = ((iii["wb"] - 0.002) / 0.005) ** 2 + 1e4 * max(0.0, abs(iii["wb"] - 0.002) - 0.015) ** 2
    c += 100 * max(0.0, 13.25 - iii["t"], iii["t"] - 16.5) ** 2  # issue: 13..17 s
    c += max(0.0, 14.0 - iii["t"], iii["t"] - 16.0) ** 2  # paper: 14..16 s
    c += ((iii["d4"] - 0.34) / 0.1) ** 2 + 100 * max(0.0, abs(iii["d4"] - 0.34) - 0.15) ** 2
    c += 0.0 if iii["gov"] == 3 else 4.0
    c += 100 * max(0.0, iii["wb"] + 0.03 - iii["wb_slew_start"])
    for name in ("I", "II"):
        c += 100 * max(0.0, iii["wb"] + 0.05 - f[name]["wb"])
    for name in VARIANTS:
        c += 0.0 if f[name]["k1k4"] else (1.0 if f[name]["change"] else 3.0)
    return c


def main() -> int:
    base = load_params()
    scenarios = load_variants()
    generations = int(sys.argv[1]) if len(sys.argv) > 1 else 80
    result = differential_evolution(
        cost,
        list(FREE.values()),
        args=(base, scenarios),
        seed=1,
        maxiter=generations,
        popsize=20,
        polish=True,
    )
    for name, value in zip(FREE, result.x, strict=True):
        print(f"{name:26s} = {value:9.3f}")
    print(f"cost {result.fun:.3f}")
    print("fitted:", findings(layout(base, result.x), scenarios))
    print("shipped:", findings(base, scenarios))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
