"""The crane model over many configurations at once (numpy arrays): trajectories, search,
the bench's true statics. Pure, like gateway/crane/stability.py, whose ``CraneModel`` it
extends (``CraneModel.evaluate_batch`` calls it).

A module of its own because the compiled build (mypyc) compiles the scalar model, whose
types are plain floats, and must leave this one as it is. The payload is one number for
all rows (every caller has one cargo per trajectory), so the model's affine terms come
from the same float-typed helpers as in the scalar path: one formula, the same numbers
whichever build runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gateway.crane.params import G
from gateway.crane.stability import CraneModel, indicator, slew_direction


@dataclass(frozen=True)
class StabilityBatch:
    """The statics of N configurations as arrays (shapes (N,) or (N, 4) / (N, 3))."""

    cog_m: np.ndarray
    total_weight_n: np.ndarray
    reactions_n: np.ndarray
    dm_nm: np.ndarray
    axis_distance_m: np.ndarray
    governing_axis: np.ndarray
    wb: np.ndarray


def evaluate_batch(
    model: CraneModel, joints: np.ndarray, payload_kg: float | None = None
) -> StabilityBatch:
    """``joints``: (N, 4) array of (slew rad, inner rad, outer rad, telescope m)."""
    p = model.params
    q = np.asarray(joints, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"joints must have shape (N, 4), got {q.shape}")
    cargo = float(p.payload_kg if payload_kg is None else payload_kg)
    # the scalar path's terms, for the one cargo of every row
    hub_x, hub_z, mass = model._hub(cargo)
    r0, y0, a, b, c0, c1, d = model._boom_terms(cargo)
    sa, ca = np.sin(q[:, 1]), np.cos(q[:, 1])
    sb, cb = np.sin(q[:, 2]), np.cos(q[:, 2])
    c = c0 + c1 * q[:, 3]
    sum_r = r0 + a * sa + b * ca + c * sb + d * cb
    sum_y = y0 + b * sa - a * ca + d * sb - c * cb
    ux, uz = slew_direction(q[:, 0], np.cos, np.sin)
    x = (hub_x + sum_r * ux) / mass
    z = (hub_z + sum_r * uz) / mass
    y = (model._fixed_moment[1] + sum_y) / mass
    gu = np.broadcast_to(mass * G, x.shape)
    return _statics(model, x, y, z, gu)


def _statics(model: CraneModel, x, y, z, gu) -> StabilityBatch:
    # Work in (4, N) rows: reductions over the four supports then run along memory.
    contour = model.contour
    n = np.asarray(contour.edge_normal)  # (4, 3)
    dist = n[:, 0:1] * x + n[:, 1:2] * z + n[:, 2:3]
    coef = np.asarray(contour.all_four)  # explicit products, no BLAS threads
    share = coef[:, 0:1] + coef[:, 1:2] * x + coef[:, 2:3] * z
    lifted = np.flatnonzero(share.min(axis=0) < 0.0)
    if lifted.size:
        maps = np.asarray(contour.lifted)[share[:, lifted].argmin(axis=0)]  # (M, 4, 3)
        xl, zl = x[lifted, None], z[lifted, None]
        share3 = maps[:, :, 0] + maps[:, :, 1] * xl + maps[:, :, 2] * zl  # (M, 4)
        tipping = share3.min(axis=1) < 0.0
        if tipping.any():
            share3[tipping] = _tipping(
                model, xl[tipping, 0], zl[tipping, 0], dist[:, lifted].T[tipping]
            )
        share[:, lifted] = share3.T
    reactions = share * gu
    p = model.params
    return StabilityBatch(
        cog_m=np.column_stack([x, y, z]),
        total_weight_n=gu,
        reactions_n=reactions.T,
        dm_nm=(dist * gu).T,
        axis_distance_m=dist.T,
        governing_axis=dist.argmin(axis=0),
        wb=indicator(reactions.min(axis=0), gu, p.k1, p.k2),
    )


def _tipping(model: CraneModel, x, z, dist) -> np.ndarray:
    """``CraneModel._tipping`` for arrays: the lever rule on each row's governing edge."""
    pts = np.asarray(model.contour.supports)
    gov = dist.argmin(axis=1)
    nxt = (gov + 1) % 4
    start, edge = pts[gov], pts[nxt] - pts[gov]
    t = ((x - start[:, 0]) * edge[:, 0] + (z - start[:, 1]) * edge[:, 1]) / (
        edge[:, 0] ** 2 + edge[:, 1] ** 2
    )
    t = np.clip(t, 0.0, 1.0)
    share = np.zeros((x.size, 4))
    rows = np.arange(x.size)
    share[rows, gov] = 1.0 - t
    share[rows, nxt] = t
    return share
