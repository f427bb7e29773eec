"""Statics invariants, hand-computed cases, scalar == batch, and properties over the ranges."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rigs import PAPER_START

from gateway.crane.joints import Joints
from gateway.crane.params import G
from gateway.crane.stability import CraneModel, indicator, slew_direction

START = PAPER_START


def moment_about_edge(model, i, x, z):
    """Signed distance of (x, z) from edge i, positive inside (independent of the model)."""
    (x0, z0), (x1, z1) = model.contour.supports[i], model.contour.supports[(i + 1) % 4]
    cx, cz = np.mean(model.contour.supports, axis=0)
    nx, nz = -(z1 - z0), x1 - x0
    norm = math.hypot(nx, nz)
    d = (nx * (x - x0) + nz * (z - z0)) / norm
    inside = (nx * (cx - x0) + nz * (cz - z0)) / norm
    return d if inside > 0 else -d


@pytest.mark.parametrize(
    ("slew_deg", "toward"),
    [(0.0, (-1.0, 0.0)), (90.0, (0.0, -1.0)), (180.0, (1.0, 0.0)), (270.0, (0.0, 1.0))],
)
def test_slew_zero_is_over_the_cab_and_a_positive_slew_turns_toward_k1(model, slew_deg, toward):
    """eps = 0: the boom over the cab (-x) along the truck; 90 deg: over the -z side (k1)."""
    q = Joints.from_human(slew_deg, 112.0, 139.8, 2.4)
    assert slew_direction(q.slew) == pytest.approx(toward, abs=1e-12)
    points = model.boom_points(q)
    (ax, _, az), (tx, _, tz) = points["slew_axis"], points["tip"]
    reach = math.hypot(tx - ax, tz - az)
    assert ((tx - ax) / reach, (tz - az) / reach) == pytest.approx(toward, abs=1e-12)
    arrays = slew_direction(np.array([q.slew]), np.cos, np.sin)
    assert [float(a[0]) for a in arrays] == pytest.approx(toward, abs=1e-12)


def test_sum_of_reactions_is_total_weight(model):
    s = model.evaluate(START)
    assert sum(s.reactions_n) == pytest.approx(s.total_weight_n, rel=1e-12)
    assert s.total_weight_n == pytest.approx((model.self_mass_kg + 560.0) * G)


def test_reaction_moments_equal_weight_moments_about_every_axis(model):
    s = model.evaluate(START)
    x, _, z = s.cog_m
    for i in range(4):
        from_reactions = sum(
            r * moment_about_edge(model, i, *model.contour.supports[k])
            for k, r in enumerate(s.reactions_n)
        )
        from_weights = s.total_weight_n * moment_about_edge(model, i, x, z)
        assert from_reactions == pytest.approx(from_weights, rel=1e-9)
        assert s.dm_nm[i] == pytest.approx(from_weights, rel=1e-9)


def test_system_cog_is_the_mass_weighted_mean_of_the_elements(model):
    elements = model.element_cogs(START, 560.0)
    assert set(elements) >= {
        "truck",
        "base",
        "column",
        "inner_arm",
        "outer_arm",
        "inner_cylinder",
        "outer_cylinder",
        "telescope",
        "hook",
        "sling",
        "cargo",
    }
    mass = sum(e[0] for e in elements.values())
    cog = [sum(e[0] * e[k] for e in elements.values()) / mass for k in (1, 2, 3)]
    assert cog == pytest.approx(list(model.evaluate(START, 560.0).cog_m), abs=1e-12)


def symmetric(params, cog_x=0.0, cog_z=0.0):
    """A square contour on equal springs with the crane folded onto its axis: everything
    about (cog_x, cog_z)."""
    return dataclasses.replace(
        params,
        truck_cog_m=(cog_x, 1.0, cog_z),
        base_cog_m=(cog_x, 1.0, cog_z),
        column_axis_m=(cog_x, cog_z),
        supports_m=((-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0)),
        support_stiffness_n_m=(2.0e6,) * 4,
    )


def test_centred_cog_gives_equal_reactions_and_wb_one(params):
    model = CraneModel(symmetric(params))
    # slew irrelevant with no boom reach: put every rotating mass on the slew axis
    flat = dataclasses.replace(model.params, payload_kg=0.0)
    model = CraneModel(flat)
    s = model.evaluate(START, 0.0)
    x, _, z = s.cog_m
    # the boom still reaches out; move the truck so that the system CoG is centred
    m = model.self_mass_kg
    shift_x, shift_z = -x * m / flat.truck_mass_kg, -z * m / flat.truck_mass_kg
    centred = CraneModel(dataclasses.replace(flat, truck_cog_m=(shift_x, 1.0, shift_z)))
    s = centred.evaluate(START, 0.0)
    assert s.cog_m[0] == pytest.approx(0.0, abs=1e-9)
    assert s.cog_m[2] == pytest.approx(0.0, abs=1e-9)
    assert s.reactions_n == pytest.approx([s.total_weight_n / 4] * 4, rel=1e-9)
    assert s.wb == pytest.approx(1.0, abs=1e-9)


def test_hand_computed_offset_cog(params):
    """Square 4 x 4 m, equal springs: R_i = Gu/4 (1 + sx ex/A + sz ez/B), A = B = 2."""
    model = CraneModel(symmetric(params))
    s = model.evaluate(START, 0.0)
    x, _, z = s.cog_m
    gu = s.total_weight_n
    signs = [(-1, -1), (1, -1), (1, 1), (-1, 1)]
    expected = [gu / 4 * (1 + sx * x / 2 + sz * z / 2) for sx, sz in signs]
    assert s.reactions_n == pytest.approx(expected, rel=1e-9)
    assert s.axis_distance_m == pytest.approx([z + 2, 2 - x, 2 - z, x + 2], abs=1e-12)


def test_hand_computed_lifted_support(params):
    """CoG at (1.5, 1.5) on the 4 x 4 square: the 4-spring solution gives R1 = -Gu/8, so S1
    lifts and S2, S3, S4 carry it by the lever rule (barycentric weights of the CoG)."""
    p = symmetric(params)
    model = CraneModel(p)
    s = model._statics(1.5, 1.0, 1.5, 1000.0)
    # triangle S2 (2,-2), S3 (2,2), S4 (-2,2): (1.5, 1.5) = 0.125 S2 + 0.75 S3 + 0.125 S4
    assert s.reactions_n == pytest.approx([0.0, 125.0, 750.0, 125.0], abs=1e-9)
    assert s.wb == pytest.approx(indicator(0.0, 1000.0, p.k1, p.k2))
    assert s.wb == pytest.approx(-p.k2 / (1 - p.k2))


def test_cog_outside_the_contour_is_tipping_with_wb_at_the_floor(params):
    model = CraneModel(symmetric(params))
    s = model._statics(2.5, 1.0, 0.0, 1000.0)
    assert s.axis_distance_m[1] == pytest.approx(-0.5)
    assert s.governing_axis == 1
    assert s.dm_nm[1] < 0
    assert sum(s.reactions_n) == pytest.approx(1000.0)
    assert min(s.reactions_n) == 0.0


def test_wb_is_zero_when_least_support_carries_k1_k2_gu():
    gu, k1, k2 = 1000.0, 0.25, 0.05
    assert indicator(k1 * k2 * gu, gu, k1, k2) == pytest.approx(0.0, abs=1e-15)
    assert indicator(gu / 4, gu, k1, k2) == pytest.approx(1.0)


def test_scalar_equals_batch_over_random_configurations(model, params):
    rng = np.random.default_rng(7)
    r = params.joint_ranges
    lows = [r[j].low for j in ("slew", "inner", "outer", "telescope")]
    highs = [r[j].high for j in ("slew", "inner", "outer", "telescope")]
    lifted = total = 0
    for payload in rng.uniform(0, 1500, size=20):  # one payload per batch, as callers have
        q = rng.uniform(lows, highs, size=(100, 4))
        batch = model.evaluate_batch(q, float(payload))
        for k in range(q.shape[0]):
            s = model.evaluate(Joints(*q[k]), float(payload))
            assert batch.reactions_n[k] == pytest.approx(s.reactions_n, rel=1e-9, abs=1e-6)
            assert batch.dm_nm[k] == pytest.approx(s.dm_nm, rel=1e-9, abs=1e-6)
            assert batch.cog_m[k] == pytest.approx(s.cog_m, abs=1e-12)
            assert batch.wb[k] == pytest.approx(s.wb, abs=1e-12)
            assert batch.governing_axis[k] == s.governing_axis
            lifted += min(s.reactions_n) == 0.0
            total += 1
    assert 0 < lifted < total  # both branches of the active set were exercised


def test_other_contour(model):
    narrow = model.with_supports(((-1.4, -0.8), (1.4, -0.8), (1.4, 1.55), (-1.4, 1.55)))
    assert narrow.evaluate(START).wb != pytest.approx(model.evaluate(START).wb)


joint_values = st.tuples(
    st.floats(0.0, 2 * math.pi),
    st.floats(math.radians(34.13), math.radians(185.16)),
    st.floats(math.radians(9.9), math.radians(182.5)),
    st.floats(0.0, 11.85),
)


@settings(max_examples=300, deadline=None)
@given(joint_values, st.floats(0.0, 3000.0))
def test_properties_over_the_whole_joint_ranges(model, q, payload):
    s = model.evaluate(Joints(*q), payload)
    values = [*s.reactions_n, *s.dm_nm, *s.cog_m, s.wb]
    assert all(math.isfinite(v) for v in values)
    assert s.wb <= 1.0 + 1e-9
    assert min(s.reactions_n) >= 0.0
    assert sum(s.reactions_n) == pytest.approx(s.total_weight_n, rel=1e-9)
    for i in range(4):
        assert s.dm_nm[i] == pytest.approx(s.total_weight_n * s.axis_distance_m[i], rel=1e-9)
    assert s.dm_nm[s.governing_axis] == min(s.dm_nm)
    if s.dm_min_nm < 0:  # CoG outside the contour: the crane tips, Wb at its floor
        assert s.wb == pytest.approx(-model.params.k2 / (1 - model.params.k2))


def test_min_reaction_fast_path_equals_evaluate(model, params):
    rng = np.random.default_rng(3)
    r = params.joint_ranges
    lows = [r[j].low for j in ("slew", "inner", "outer", "telescope")]
    highs = [r[j].high for j in ("slew", "inner", "outer", "telescope")]
    for q in rng.uniform(lows, highs, size=(500, 4)):
        full = model.evaluate(Joints(*q), 700.0)
        low, gu = model.min_reaction(tuple(q), 700.0)
        assert low == pytest.approx(full.min_reaction_n, abs=1e-6)
        assert gu == pytest.approx(full.total_weight_n)


def test_one_joint_probes_equal_min_reaction_at_the_moved_poses(model, params):
    """The gateway's per-direction probes: the same least reaction as ``min_reaction`` at
    each moved pose, lifted supports and tipping included (uniform poses: ~15 % lifted)."""
    rng = np.random.default_rng(4)
    r = params.joint_ranges
    lows = [r[j].low for j in ("slew", "inner", "outer", "telescope")]
    highs = [r[j].high for j in ("slew", "inner", "outer", "telescope")]
    lifted = 0
    for q in rng.uniform(lows, highs, size=(300, 4)):
        here = tuple(float(v) for v in q)
        moves = tuple((k, rng.uniform(lows[k], highs[k])) for k in (0, 0, 1, 1, 2, 2, 3, 3))
        probes, gu = model.min_reactions_after_moves(here, 650.0, moves)
        for (k, value), low in zip(moves, probes, strict=True):
            moved = list(here)
            moved[k] = value
            want, want_gu = model.min_reaction(tuple(moved), 650.0)
            assert low == pytest.approx(want, rel=1e-9, abs=1e-6)
            assert gu == pytest.approx(want_gu, rel=1e-12)
            lifted += min(model.evaluate(Joints(*moved), 650.0).reactions_n) < 1e-9
    assert lifted > 100  # the lifted-support and tipping branches were exercised


def test_reactions_are_evaluates_to_the_bit(model, params):
    """The gateway's payload probe: ``reactions`` gives ``evaluate``'s reactions exactly,
    on four supports, with one lifted and tipping (uniform poses, heavy cargo)."""
    rng = np.random.default_rng(5)
    r = params.joint_ranges
    lows = [r[j].low for j in ("slew", "inner", "outer", "telescope")]
    highs = [r[j].high for j in ("slew", "inner", "outer", "telescope")]
    branches = {"four": 0, "lifted": 0, "tipping": 0}
    for payload in (0.0, 700.0, 4000.0):
        for q in rng.uniform(lows, highs, size=(300, 4)):
            pose = Joints(*(float(v) for v in q))
            full = model.evaluate(pose, payload)
            assert model.reactions(pose, payload) == full.reactions_n
            if full.dm_min_nm < 0:
                branches["tipping"] += 1
            elif min(full.reactions_n) == 0.0:
                branches["lifted"] += 1
            else:
                branches["four"] += 1
    assert min(branches.values()) > 10, branches
