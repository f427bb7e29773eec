"""The crane's static stability model (Kacalak, Budniak & Majewski 2018, secs. 1, 4, 5).

Theory of operation
-------------------
Frames: world Oxz is the ground plane, y up, x along the truck (the cab at -x). The slew
axis stands at ``column_axis_m``; the boom's vertical plane points along
u(eps) = (-cos eps, 0, -sin eps) (``slew_direction``): eps = 0 over the cab along the
truck's long axis, eps = 90 deg over the -z side (edge k1), docs/contracts.md. In that plane,
(r, y) are the radial distance from the slew axis and the height above ground:

* inner arm: pivot P1 on the column; elevation alpha - 90 deg (alpha from the column's
  downward axis, so alpha = 90 deg is horizontal, 180 deg vertical);
* outer arm: pivot at the knuckle K = P1 + L1 e1; elevation beta - 90 deg. Both arm
  angles are measured from the vertical, as the paper's are ("measured vertically") and as
  a crane's boom inclinometers give them;
* telescope: the six members lumped into one (sec. 4), sliding out along the outer arm;
  boom tip T = K + (L2 + dt) e2; hook, sling and cargo hang vertically below T.

Every element is a point mass in its link frame, (along, normal) from the link's pivot. A
cylinder's CoG is the midpoint of its eyes, i.e. half its mass at each eye. Since all
rotating elements share one vertical plane, the system CoG needs only the sums of m*r and
m*y: those are affine in (sin alpha, cos alpha, sin beta, cos beta) with
dt-linear coefficients (``CraneModel._boom_terms``, from per-link sums precomputed once
per parameter set, ``_FrameSums``); the scalar, batch and probe paths share them.

Statics: the chassis is rigid on four elastic supports. The plate deflection
w = q0 + q1 x + q2 z with R_i = k_i w(S_i) satisfying sum R = Gu and the moment balance is
an affine map (X, Z) -> R, precomputed. A support whose reaction comes out negative lifts
off; the other three then carry the load (statically determinate, also affine). If the
CoG is outside that triangle too, the crane is tipping: the load goes to the two supports
of the governing edge by the lever rule, and Wb bottoms out at -k2/(1-k2).

Tip-over moments (eqs. 1.1-1.4): dM_i = Gu d_i, d_i the signed distance of the system
CoG from edge k_i (S1S2, S2S3, S3S4, S4S1), positive inside. Indicator (eq. 5.1):
wb = min R / (Gu k1 (1-k2)) - k2/(1-k2) at one instant; Wb is its minimum over time.

Two paths give the same numbers: ``CraneModel.evaluate`` (plain floats, for the gateway's
10 ms loop) and ``CraneModel.evaluate_batch`` (numpy arrays, for trajectories and search).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple, overload

import numpy as np

from gateway.crane.joints import Joints
from gateway.crane.params import CraneParams, G

if TYPE_CHECKING:
    from gateway.crane.stability_batch import StabilityBatch

AXES = ("k1", "k2", "k3", "k4")
"""Tip-over axes: k1 = S1S2, k2 = S2S3, k3 = S3S4, k4 = S4S1 (the contour's edges)."""


def slew_direction(
    eps: Any, cos: Callable[[Any], Any] = math.cos, sin: Callable[[Any], Any] = math.sin
) -> tuple[Any, Any]:
    """(ux, uz) of the boom's plane at slew ``eps`` rad: eps = 0 over the cab (-x), a
    positive slew turns it toward -z. Pass numpy's cos and sin for arrays."""
    return -cos(eps), -sin(eps)


@overload
def indicator(min_reaction_n: float, total_weight_n: float, k1: float, k2: float) -> float: ...
@overload
def indicator(
    min_reaction_n: np.ndarray, total_weight_n: np.ndarray, k1: float, k2: float
) -> np.ndarray: ...
def indicator(min_reaction_n: Any, total_weight_n: Any, k1: float, k2: float) -> Any:
    """Eq. 5.1 at one instant: 1 with four equal supports, 0 at min R = k1 k2 Gu (for one
    configuration, or element by element for the batch model's arrays)."""
    return min_reaction_n / (total_weight_n * k1 * (1.0 - k2)) - k2 / (1.0 - k2)


class Stability(NamedTuple):
    """The statics of one configuration. Forces N, moments N m, lengths m."""

    cog_m: tuple[float, float, float]
    total_weight_n: float
    reactions_n: tuple[float, float, float, float]
    dm_nm: tuple[float, float, float, float]
    axis_distance_m: tuple[float, float, float, float]
    governing_axis: int  # 0..3 for k1..k4: the edge with the least dM
    wb: float  # eq. 5.1 at this instant, with the parameter set's k1, k2

    @property
    def min_reaction_n(self) -> float:
        return min(self.reactions_n)

    @property
    def dm_min_nm(self) -> float:
        return self.dm_nm[self.governing_axis]


# --------------------------------------------------------------------------------------
# Kinematics: where each element sits in the boom plane


@dataclass(frozen=True)
class _Point:
    """A point mass in a link frame: frame 'column' | 'inner' | 'outer'.

    along = along_m + along_per_dt * dt; hanging parts add a vertical drop below it.
    """

    name: str
    mass_kg: float
    frame: str
    along_m: float
    normal_m: float
    along_per_dt: float = 0.0
    drop_m: float = 0.0


def _points(p: CraneParams) -> list[_Point]:
    """The rotating elements (without the cargo) as point masses in their link frames."""
    tip = p.outer_arm_length_m
    return [
        _Point("column", p.column.mass_kg, "column", p.column.along_m, p.column.normal_m),
        _Point(
            "inner_arm", p.inner_arm.mass_kg, "inner", p.inner_arm.along_m, p.inner_arm.normal_m
        ),
        _Point(
            "outer_arm", p.outer_arm.mass_kg, "outer", p.outer_arm.along_m, p.outer_arm.normal_m
        ),
        _Point(
            "inner_cylinder", p.inner_cylinder.mass_kg / 2, "column", *p.inner_cylinder.base_eye_m
        ),
        _Point(
            "inner_cylinder", p.inner_cylinder.mass_kg / 2, "inner", *p.inner_cylinder.rod_eye_m
        ),
        _Point(
            "outer_cylinder", p.outer_cylinder.mass_kg / 2, "inner", *p.outer_cylinder.base_eye_m
        ),
        _Point(
            "outer_cylinder", p.outer_cylinder.mass_kg / 2, "outer", *p.outer_cylinder.rod_eye_m
        ),
        _Point(
            "telescope",
            p.telescope.mass_kg,
            "outer",
            p.telescope.along_m,
            p.telescope.normal_m,
            p.telescope_cog_per_extension,
        ),
        _Point("hook", p.hook_mass_kg, "outer", tip, 0.0, 1.0, p.hook_drop_m),
        _Point(
            "sling", p.sling_mass_kg, "outer", tip, 0.0, 1.0, p.hook_drop_m + p.sling_length_m / 2
        ),
    ]


def _cargo_drop(p: CraneParams) -> float:
    return p.hook_drop_m + p.sling_length_m + p.cargo_drop_m


@dataclass(frozen=True)
class _FrameSums:
    """Sums of m, m*along, m*normal, m*drop per frame: the system CoG needs nothing else."""

    mass: float
    along: float
    along_per_dt: float
    normal: float
    drop: float

    @classmethod
    def of(cls, points: list[_Point], frame: str) -> _FrameSums:
        chosen = [pt for pt in points if pt.frame == frame]
        return cls(
            mass=sum(pt.mass_kg for pt in chosen),
            along=sum(pt.mass_kg * pt.along_m for pt in chosen),
            along_per_dt=sum(pt.mass_kg * pt.along_per_dt for pt in chosen),
            normal=sum(pt.mass_kg * pt.normal_m for pt in chosen),
            drop=sum(pt.mass_kg * pt.drop_m for pt in chosen),
        )


# --------------------------------------------------------------------------------------
# Statics: the support contour


@dataclass(frozen=True)
class _Contour:
    """Edge lines and the affine maps (X, Z) -> reactions / Gu, precomputed."""

    supports: tuple[tuple[float, float], ...]
    edge_normal: tuple[tuple[float, float, float], ...]  # (nx, nz, c): d = nx X + nz Z + c
    all_four: tuple[tuple[float, float, float], ...]  # R_i / Gu = a + b X + c Z
    lifted: tuple[tuple[tuple[float, float, float], ...], ...]  # [j][i]: support j off

    @classmethod
    def of(cls, supports: tuple[tuple[float, float], ...], stiffness: tuple[float, ...]):
        pts = np.asarray(supports, dtype=float)
        centroid = pts.mean(axis=0)
        edges = []
        for i in range(4):
            (x0, z0), (x1, z1) = pts[i], pts[(i + 1) % 4]
            length = math.hypot(x1 - x0, z1 - z0)
            nx, nz = -(z1 - z0) / length, (x1 - x0) / length
            if nx * (centroid[0] - x0) + nz * (centroid[1] - z0) < 0:  # make it point inward
                nx, nz = -nx, -nz
            edges.append((nx, nz, -(nx * x0 + nz * z0)))
        return cls(
            supports=tuple(map(tuple, pts)),
            edge_normal=tuple(edges),
            all_four=_reaction_map(pts, np.asarray(stiffness), range(4)),
            lifted=tuple(
                _reaction_map(pts, np.asarray(stiffness), [i for i in range(4) if i != j])
                for j in range(4)
            ),
        )


def _reaction_map(pts: np.ndarray, stiffness: np.ndarray, active) -> tuple:
    """Rows (a, b, c) with R_i / Gu = a + b X + c Z for the active supports, 0 for the rest.

    Plate deflection w = q . (1, x, z); R_i = k_i w(S_i); sum R = Gu and the moments about
    the x and z lines give K q = Gu (1, X, Z) with K = sum k_i phi_i phi_i^T.
    """
    active = list(active)
    phi = np.column_stack([np.ones(4), pts[:, 0], pts[:, 1]])
    k_matrix = sum(stiffness[i] * np.outer(phi[i], phi[i]) for i in active)
    inverse = np.linalg.inv(k_matrix)
    rows = []
    for i in range(4):
        row = stiffness[i] * phi[i] @ inverse if i in active else np.zeros(3)
        rows.append(tuple(float(v) for v in row))
    return tuple(rows)


def _affine4(rows, x: float, z: float) -> tuple[float, float, float, float]:
    """a + b x + c z for each of four (a, b, c) rows: the contour's maps, spelt out since
    the gateway evaluates them some ten times per decision."""
    (a0, b0, c0), (a1, b1, c1), (a2, b2, c2), (a3, b3, c3) = rows
    return (a0 + b0 * x + c0 * z, a1 + b1 * x + c1 * z, a2 + b2 * x + c2 * z, a3 + b3 * x + c3 * z)


# --------------------------------------------------------------------------------------


class CraneModel:
    """Forward kinematics and statics of one crane; immutable after construction."""

    def __init__(
        self, params: CraneParams, supports: tuple[tuple[float, float], ...] | None = None
    ) -> None:
        self.params = params
        points = _points(params)
        self._column = _FrameSums.of(points, "column")
        self._inner = _FrameSums.of(points, "inner")
        self._outer = _FrameSums.of(points, "outer")
        self._rotating_kg = self._column.mass + self._inner.mass + self._outer.mass
        self._fixed_kg = params.truck_mass_kg + params.base_mass_kg
        tx, ty, tz = params.truck_cog_m
        bx, by, bz = params.base_cog_m
        m_t, m_b = params.truck_mass_kg, params.base_mass_kg
        self._fixed_moment = (m_t * tx + m_b * bx, m_t * ty + m_b * by, m_t * tz + m_b * bz)
        self._cargo_drop = _cargo_drop(params)
        self.contour = _Contour.of(supports or params.supports_m, params.support_stiffness_n_m)

    def with_supports(self, supports: tuple[tuple[float, float], ...]) -> CraneModel:
        """The same crane on another support contour (e.g. an outrigger half extended)."""
        return CraneModel(self.params, supports)

    @property
    def self_mass_kg(self) -> float:
        return self._fixed_kg + self._rotating_kg

    # -- one configuration, plain floats -------------------------------------------------

    def evaluate(self, joints: Joints, payload_kg: float | None = None) -> Stability:
        cargo = self.params.payload_kg if payload_kg is None else payload_kg
        x, y, z, mass = self._cog(joints.slew, joints.inner, joints.outer, joints.telescope, cargo)
        return self._statics(x, y, z, mass * G)

    def reactions(self, joints: Joints, payload_kg: float) -> tuple[float, float, float, float]:
        """``evaluate``'s reactions only (N), the same numbers: the gateway's probe of
        each support's reaction per kg of cargo."""
        x, _, z, mass = self._cog(*joints, payload_kg)
        return self._reactions(x, z, mass * G)

    def min_reaction(
        self, joints: tuple[float, float, float, float], payload_kg: float
    ) -> tuple[float, float]:
        """(least reaction N, Gu N) only: ``evaluate``'s statics without the rest, for the
        gateway's look-ahead probes (the same numbers, a third of the time)."""
        x, _, z, mass = self._cog(*joints, payload_kg)
        gu = mass * G
        return self._least_share(x, z) * gu, gu

    def min_reactions_after_moves(
        self,
        joints: tuple[float, float, float, float],
        payload_kg: float,
        moves: tuple[tuple[int, float], ...],
    ) -> tuple[list[float], float]:
        """([least reaction N after each move], Gu N), a move = (joint index, new value).

        The gateway's per-direction probes: the numbers of ``min_reaction`` at each moved
        pose for a fraction of the cost, since a move changes one joint's terms only.
        """
        slew, inner, outer, tele = joints
        hub_x, hub_z, mass = self._hub(payload_kg)
        r0, _, a, b, c0, c1, d = self._boom_terms(payload_kg)
        sa, ca, sb, cb = math.sin(inner), math.cos(inner), math.sin(outer), math.cos(outer)
        inner_r = a * sa + b * ca
        outer_r = (c0 + c1 * tele) * sb + d * cb
        ux, uz = slew_direction(slew)
        gu = mass * G
        lows = []
        for k, value in moves:
            vx, vz = ux, uz
            if k == 0:
                r = r0 + inner_r + outer_r
                vx, vz = slew_direction(value)
            elif k == 1:
                r = r0 + a * math.sin(value) + b * math.cos(value) + outer_r
            elif k == 2:
                r = r0 + inner_r + (c0 + c1 * tele) * math.sin(value) + d * math.cos(value)
            else:
                r = r0 + inner_r + (c0 + c1 * value) * sb + d * cb
            lows.append(self._least_share((hub_x + r * vx) / mass, (hub_z + r * vz) / mass) * gu)
        return lows, gu

    def _least_share(self, x: float, z: float) -> float:
        """The least reaction / Gu with the system CoG at (x, z), a lifted support at 0."""
        shares = _affine4(self.contour.all_four, x, z)
        low = min(shares)
        if low < 0.0:
            low = max(0.0, min(_affine4(self.contour.lifted[shares.index(low)], x, z)))
        return low

    def _hub(self, cargo: float) -> tuple[float, float, float]:
        """(sum m*x, sum m*z) of the crane with the boom's moment about the column axis
        left out, and the total mass: the horizontal CoG is (hub + moment * u(slew)) / mass."""
        cx, cz = self.params.column_axis_m
        fx, _, fz = self._fixed_moment
        rot_mass = self._rotating_kg + cargo
        return fx + rot_mass * cx, fz + rot_mass * cz, self._fixed_kg + self._rotating_kg + cargo

    def _boom_terms(self, cargo: float) -> tuple[float, float, float, float, float, float, float]:
        """(r0, y0, A, B, C0, C1, D): the first moments of the rotating parts in the boom
        plane (r from the column axis, y up from the chassis frame) are

            sum m*r = r0 + A sin(alpha) + B cos(alpha) + C sin(beta) + D cos(beta)
            sum m*y = y0 + B sin(alpha) - A cos(alpha) + D sin(beta) - C cos(beta)

        with C = C0 + C1 dt: A, B the inner arm's moments along and normal to it (A with
        the knuckle's load: everything the outer arm carries), C, D the outer arm's with
        the telescope and the cargo at the tip. The inner frame is e1 = (sa, -ca),
        n1 = (ca, sa); the outer e2 = (sb, -cb), n2 = (cb, sb); the knuckle sits at
        P1 + L1 e1, the tip at K + (L2 + dt) e2, the cargo hangs below it.
        """
        p = self.params
        rp, yp = p.inner_pivot_m
        col, inn, out = self._column, self._inner, self._outer
        out_mass = out.mass + cargo
        arm_mass = inn.mass + out_mass
        return (
            col.along + arm_mass * rp,
            col.normal + arm_mass * yp - out.drop - cargo * self._cargo_drop,
            inn.along + out_mass * p.inner_arm_length_m,
            inn.normal,
            out.along + cargo * p.outer_arm_length_m,
            out.along_per_dt + cargo,
            out.normal,
        )

    def _cog(
        self, slew: float, inner: float, outer: float, dt: float, cargo: float
    ) -> tuple[float, float, float, float]:
        """System CoG (x, y, z) m and total mass kg."""
        hub_x, hub_z, mass = self._hub(cargo)
        r0, y0, a, b, c0, c1, d = self._boom_terms(cargo)
        sa, ca, sb, cb = math.sin(inner), math.cos(inner), math.sin(outer), math.cos(outer)
        c = c0 + c1 * dt
        sum_r = r0 + a * sa + b * ca + c * sb + d * cb
        sum_y = y0 + b * sa - a * ca + d * sb - c * cb
        ux, uz = slew_direction(slew)
        return (
            (hub_x + sum_r * ux) / mass,
            (self._fixed_moment[1] + sum_y) / mass,
            (hub_z + sum_r * uz) / mass,
            mass,
        )

    def _statics(self, x: float, y: float, z: float, gu: float) -> Stability:
        dist = self._axis_distances(x, z)
        reactions = self._reactions(x, z, gu)
        gov = dist.index(min(dist))
        p = self.params
        return Stability(
            cog_m=(x, y, z),
            total_weight_n=gu,
            reactions_n=reactions,
            dm_nm=(gu * dist[0], gu * dist[1], gu * dist[2], gu * dist[3]),
            axis_distance_m=dist,
            governing_axis=gov,
            wb=indicator(min(reactions), gu, p.k1, p.k2),
        )

    def _axis_distances(self, x: float, z: float) -> tuple[float, float, float, float]:
        """The CoG's distance (m) inside each tipping axis of the contour."""
        (n0, m0, c0), (n1, m1, c1), (n2, m2, c2), (n3, m3, c3) = self.contour.edge_normal
        return (
            n0 * x + m0 * z + c0,
            n1 * x + m1 * z + c1,
            n2 * x + m2 * z + c2,
            n3 * x + m3 * z + c3,
        )

    def _reactions(self, x: float, z: float, gu: float) -> tuple[float, float, float, float]:
        """The four support reactions (N) with the CoG at (x, z): all four supports, or
        three with the lifted one at 0, or the lever rule once the CoG is outside."""
        contour = self.contour
        shares = _affine4(contour.all_four, x, z)
        low = min(shares)
        if low < 0.0:
            shares = _affine4(contour.lifted[shares.index(low)], x, z)
            low = min(shares)
        if low < 0.0:
            return self._tipping(x, z, gu)
        return (gu * shares[0], gu * shares[1], gu * shares[2], gu * shares[3])

    def _tipping(self, x: float, z: float, gu: float) -> tuple[float, float, float, float]:
        """Lever rule on the governing edge: what is left when the CoG leaves the contour."""
        dist = self._axis_distances(x, z)
        gov = dist.index(min(dist))
        (x0, z0), (x1, z1) = self.contour.supports[gov], self.contour.supports[(gov + 1) % 4]
        ex, ez = x1 - x0, z1 - z0
        t = min(1.0, max(0.0, ((x - x0) * ex + (z - z0) * ez) / (ex * ex + ez * ez)))
        r = [0.0, 0.0, 0.0, 0.0]
        r[gov] = gu * (1.0 - t)
        r[(gov + 1) % 4] = gu * t
        return (r[0], r[1], r[2], r[3])

    # -- many configurations, numpy arrays ------------------------------------------------

    def evaluate_batch(self, joints: np.ndarray, payload_kg: float | None = None) -> StabilityBatch:
        """``joints``: (N, 4) array of (slew rad, inner rad, outer rad, telescope m), one
        payload for all; the numbers of ``evaluate`` for each row
        (gateway/crane/stability_batch.py: numpy, never compiled)."""
        from gateway.crane.stability_batch import evaluate_batch

        return evaluate_batch(self, joints, payload_kg)

    # -- where each element is (plots, evaluate --json, tests) ----------------------------

    def element_cogs(
        self, joints: Joints, payload_kg: float | None = None
    ) -> dict[str, tuple[float, float, float, float]]:
        """Each element's (mass kg, x, y, z): the slow, explicit twin of ``evaluate``."""
        p = self.params
        cargo = p.payload_kg if payload_kg is None else payload_kg
        sa, ca = math.sin(joints.inner), math.cos(joints.inner)
        sb, cb = math.sin(joints.outer), math.cos(joints.outer)
        rp, yp = p.inner_pivot_m
        rk, yk = rp + p.inner_arm_length_m * sa, yp - p.inner_arm_length_m * ca
        ux, uz = slew_direction(joints.slew)
        cx, cz = p.column_axis_m

        def place(pt: _Point) -> tuple[float, float]:
            along = pt.along_m + pt.along_per_dt * joints.telescope
            if pt.frame == "column":
                return along, pt.normal_m
            if pt.frame == "inner":
                return rp + along * sa + pt.normal_m * ca, yp - along * ca + pt.normal_m * sa
            return (
                rk + along * sb + pt.normal_m * cb,
                yk - along * cb + pt.normal_m * sb - pt.drop_m,
            )

        sums: dict[str, list[float]] = {}
        cargo_point = _Point(
            "cargo", cargo, "outer", p.outer_arm_length_m, 0.0, 1.0, self._cargo_drop
        )
        for pt in [*_points(p), cargo_point]:
            r, y = place(pt)
            acc = sums.setdefault(pt.name, [0.0, 0.0, 0.0, 0.0])
            acc[0] += pt.mass_kg
            acc[1] += pt.mass_kg * (cx + r * ux)
            acc[2] += pt.mass_kg * y
            acc[3] += pt.mass_kg * (cz + r * uz)
        out = {"truck": (p.truck_mass_kg, *p.truck_cog_m), "base": (p.base_mass_kg, *p.base_cog_m)}
        for name, (m, mx, my, mz) in sums.items():
            out[name] = (m, mx / m, my / m, mz / m) if m > 0 else (0.0, cx, 0.0, cz)
        return out

    def boom_points(self, joints: Joints) -> dict[str, tuple[float, float, float]]:
        """World (x, y, z) of the pivots and the boom tip, for drawing the crane."""
        p = self.params
        sa, ca = math.sin(joints.inner), math.cos(joints.inner)
        sb, cb = math.sin(joints.outer), math.cos(joints.outer)
        rp, yp = p.inner_pivot_m
        rk, yk = rp + p.inner_arm_length_m * sa, yp - p.inner_arm_length_m * ca
        tip = p.outer_arm_length_m + joints.telescope
        rt, yt = rk + tip * sb, yk - tip * cb
        ux, uz = slew_direction(joints.slew)
        cx, cz = p.column_axis_m

        def world(r: float, y: float) -> tuple[float, float, float]:
            return (cx + r * ux, y, cz + r * uz)

        return {
            "slew_axis": world(0.0, 0.0),
            "inner_pivot": world(rp, yp),
            "knuckle": world(rk, yk),
            "tip": world(rt, yt),
        }
