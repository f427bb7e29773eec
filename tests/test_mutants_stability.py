"""gateway.crane.stability by hand-computed cases (as panda's safety tests: each rule at
its edge): the lever rule with its clamps, the boom's geometry, the element list, the
contour's orientation. The cases that mutation testing (tools/mutation.py) found
unchecked."""

from __future__ import annotations

import dataclasses
import math

import pytest
from rigs import PAPER_START

from gateway.crane.joints import Joints
from gateway.crane.params import G
from gateway.crane.stability import AXES, CraneModel, Stability, indicator

SQUARE = ((-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0))


def square(params):
    return dataclasses.replace(params, supports_m=SQUARE, support_stiffness_n_m=(2.0e6,) * 4)


@pytest.mark.parametrize(
    ("x", "z", "axis", "reactions"),
    [
        # outside edge k2 (S2 (2,-2) -> S3 (2,2)): the lever rule along it, t = (z + 2) / 4
        (2.5, 1.0, 1, (0.0, 250.0, 750.0, 0.0)),
        (2.5, -1.0, 1, (0.0, 750.0, 250.0, 0.0)),
        # past S3 along k2: t clamped to 1, all on S3
        (2.5, 2.2, 1, (0.0, 0.0, 1000.0, 0.0)),
        # outside k3 (S3 (2,2) -> S4 (-2,2)) past S3: t clamped to 0, all on S3
        (2.5, 3.0, 2, (0.0, 0.0, 1000.0, 0.0)),
        # outside k4 (S4 (-2,2) -> S1 (-2,-2)): t = (2 - z) / 4 of it on S1
        (-3.0, 1.0, 3, (250.0, 0.0, 0.0, 750.0)),
        # outside k1 (S1 -> S2): t = (x + 2) / 4
        (0.0, -2.5, 0, (500.0, 500.0, 0.0, 0.0)),
    ],
)
def test_the_lever_rule_on_the_governing_edge(params, x, z, axis, reactions) -> None:
    model = CraneModel(square(params))
    s = model._statics(x, 1.0, z, 1000.0)
    assert s.governing_axis == axis
    assert s.reactions_n == pytest.approx(reactions, abs=1e-9)
    assert s.wb == pytest.approx(-params.k2 / (1.0 - params.k2))
    assert s.min_reaction_n == 0.0
    assert s.dm_min_nm == s.dm_nm[axis] == min(s.dm_nm) < 0.0


@pytest.mark.parametrize(
    ("x", "z", "distances"),
    [
        (0.0, 0.0, (2.0, 2.0, 2.0, 2.0)),
        (1.0, 0.5, (2.5, 1.0, 1.5, 3.0)),
        (-1.5, -1.0, (1.0, 3.5, 3.0, 0.5)),
    ],
)
def test_axis_distances_point_inward_whatever_the_supports_order(params, x, z, distances) -> None:
    model = CraneModel(square(params))
    s = model._statics(x, 1.0, z, 1000.0)
    assert s.axis_distance_m == pytest.approx(distances, abs=1e-12)
    assert s.dm_nm == pytest.approx(tuple(1000.0 * d for d in distances), abs=1e-9)
    # the same contour clockwise: the edges' normals still point inside
    clockwise = model.with_supports(tuple(reversed(SQUARE)))
    back = clockwise._statics(x, 1.0, z, 1000.0)
    assert sorted(back.axis_distance_m) == pytest.approx(sorted(distances), abs=1e-12)
    assert sum(back.reactions_n) == pytest.approx(1000.0)


def test_a_model_on_other_supports(model) -> None:
    other = model.with_supports(SQUARE)
    assert other.params is model.params
    assert other.contour.supports == SQUARE
    assert model.contour.supports == tuple(map(tuple, model.params.supports_m))
    assert other.self_mass_kg == model.self_mass_kg


def test_the_self_mass_is_every_element_without_the_cargo(model) -> None:
    elements = model.element_cogs(PAPER_START, 0.0)
    assert model.self_mass_kg == pytest.approx(sum(e[0] for e in elements.values()), rel=1e-12)
    s = model.evaluate(PAPER_START, 0.0)
    assert s.total_weight_n == pytest.approx(model.self_mass_kg * G, rel=1e-12)


def test_the_payload_defaults_to_the_parameter_files(model) -> None:
    p = model.params
    assert model.evaluate(PAPER_START) == model.evaluate(PAPER_START, p.payload_kg)
    heavier = model.evaluate(PAPER_START, p.payload_kg + 100.0)
    assert heavier.total_weight_n == pytest.approx(
        model.evaluate(PAPER_START).total_weight_n + 100.0 * G, rel=1e-12
    )
    assert model.element_cogs(PAPER_START) == model.element_cogs(PAPER_START, p.payload_kg)
    assert model.element_cogs(PAPER_START)["cargo"][0] == p.payload_kg


def test_a_massless_element_sits_on_the_slew_axis(params) -> None:
    light = CraneModel(dataclasses.replace(params, hook_mass_kg=0.0))
    cx, cz = params.column_axis_m
    elements = light.element_cogs(PAPER_START, 0.0)
    assert elements["hook"] == (0.0, cx, 0.0, cz)
    assert elements["cargo"] == (0.0, cx, 0.0, cz)
    assert elements["sling"][0] == params.sling_mass_kg


def test_the_hanging_parts_hang_below_the_tip(model) -> None:
    p = model.params
    q = Joints.from_human(135.0, 112.0, 139.8, 2.4)
    tip = model.boom_points(q)["tip"]
    e = model.element_cogs(q, 500.0)
    assert e["hook"][1:] == pytest.approx((tip[0], tip[1] - p.hook_drop_m, tip[2]), abs=1e-9)
    # a light cargo (a 0.5 kg sling bag) hangs there too, with its mass
    light = model.element_cogs(q, 0.5)["cargo"]
    assert light[0] == 0.5 and light[1] == pytest.approx(e["cargo"][1], abs=1e-9)
    sling_y = tip[1] - p.hook_drop_m - p.sling_length_m / 2
    assert e["sling"][1:] == pytest.approx((tip[0], sling_y, tip[2]), abs=1e-9)
    cargo_y = tip[1] - p.hook_drop_m - p.sling_length_m - p.cargo_drop_m
    assert e["cargo"][1:] == pytest.approx((tip[0], cargo_y, tip[2]), abs=1e-9)
    assert e["cargo"][0] == 500.0


@pytest.mark.parametrize(
    ("human", "telescope"),
    [
        ((0.0, 90.0, 90.0, 0.0), 0.0),
        ((90.0, 135.0, 60.0, 3.0), 3.0),
        ((200.0, 180.0, 180.0, 11.0), 11.0),
    ],
)
def test_the_boom_points_are_the_arms_apart(model, human, telescope) -> None:
    p = model.params
    q = Joints.from_human(*human)
    pts = model.boom_points(q)
    cx, cz = p.column_axis_m
    assert pts["slew_axis"] == pytest.approx((cx, 0.0, cz), abs=1e-12)
    rp, yp = p.inner_pivot_m
    pivot = pts["inner_pivot"]
    assert pivot[1] == pytest.approx(yp)
    assert math.hypot(pivot[0] - cx, pivot[2] - cz) == pytest.approx(abs(rp), abs=1e-12)
    assert math.dist(pivot, pts["knuckle"]) == pytest.approx(p.inner_arm_length_m, abs=1e-9)
    assert math.dist(pts["knuckle"], pts["tip"]) == pytest.approx(
        p.outer_arm_length_m + telescope, abs=1e-9
    )
    # the arms' angles from the downward vertical
    rise_inner = pts["knuckle"][1] - pivot[1]
    assert rise_inner == pytest.approx(-p.inner_arm_length_m * math.cos(q.inner), abs=1e-9)
    rise_outer = pts["tip"][1] - pts["knuckle"][1]
    tip_len = p.outer_arm_length_m + telescope
    assert rise_outer == pytest.approx(-tip_len * math.cos(q.outer), abs=1e-9)


def test_stability_names_its_axes() -> None:
    assert AXES == ("k1", "k2", "k3", "k4")
    s = Stability(
        (0.0, 0.0, 0.0),
        4.0,
        (1.0, 2.0, 0.5, 3.0),
        (4.0, 3.0, 5.0, 6.0),
        (1.0, 0.75, 1.25, 1.5),
        1,
        0.5,
    )
    assert s.min_reaction_n == 0.5 and s.dm_min_nm == 3.0


@pytest.mark.parametrize(
    ("low", "gu", "k1", "k2", "wb"),
    [
        (250.0, 1000.0, 0.25, 0.0, 1.0),
        (0.0, 1000.0, 0.25, 0.2, -0.25),
        (125.0, 1000.0, 0.25, 0.2, 125.0 / (1000.0 * 0.25 * 0.8) - 0.25),
        (100.0, 1000.0, 0.5, 0.5, 100.0 / (1000.0 * 0.5 * 0.5) - 1.0),
    ],
)
def test_indicator_eq_5_1(low, gu, k1, k2, wb) -> None:
    assert indicator(low, gu, k1, k2) == pytest.approx(wb, abs=1e-12)


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_a_probe_of_one_joint_at_its_own_value_is_min_reaction_here(model, k) -> None:
    here = (PAPER_START.slew, PAPER_START.inner, PAPER_START.outer, PAPER_START.telescope)
    (low,), gu = model.min_reactions_after_moves(here, 560.0, ((k, here[k]),))
    want, want_gu = model.min_reaction(here, 560.0)
    assert low == pytest.approx(want, rel=1e-12) and gu == pytest.approx(want_gu, rel=1e-12)
    assert model.min_reactions_after_moves(here, 560.0, ()) == ([], pytest.approx(gu))


def test_the_masses_are_the_parameter_files(model) -> None:
    """Each element weighs what the parameter file says (a cylinder: half at each eye),
    whatever the model does with them: pinned to the file, not to the model itself."""
    p = model.params
    e = model.element_cogs(PAPER_START, 0.0)
    expected = {
        "truck": p.truck_mass_kg,
        "base": p.base_mass_kg,
        "column": p.column.mass_kg,
        "inner_arm": p.inner_arm.mass_kg,
        "outer_arm": p.outer_arm.mass_kg,
        "inner_cylinder": p.inner_cylinder.mass_kg,
        "outer_cylinder": p.outer_cylinder.mass_kg,
        "telescope": p.telescope.mass_kg,
        "hook": p.hook_mass_kg,
        "sling": p.sling_mass_kg,
    }
    for name, mass in expected.items():
        assert e[name][0] == pytest.approx(mass, rel=1e-12), name
    assert model.self_mass_kg == pytest.approx(sum(expected.values()), rel=1e-12)
    s = model.evaluate(PAPER_START, 250.0)
    assert s.total_weight_n == pytest.approx((sum(expected.values()) + 250.0) * G, rel=1e-12)


def test_a_cylinder_weighs_half_at_each_eye(params) -> None:
    """Moving one eye by d moves the system's first moment by m / 2 * d."""
    import dataclasses as dc

    cyl = params.inner_cylinder
    moved = dc.replace(cyl, base_eye_m=(cyl.base_eye_m[0] + 1.0, cyl.base_eye_m[1]))
    a = CraneModel(params).element_cogs(PAPER_START, 0.0)["inner_cylinder"]
    b = CraneModel(dc.replace(params, inner_cylinder=moved)).element_cogs(PAPER_START, 0.0)
    b = b["inner_cylinder"]
    assert a[0] == b[0] == pytest.approx(cyl.mass_kg)
    # the base eye is in the column frame: along the boom's horizontal direction
    shift = math.dist(a[1:], b[1:])
    assert shift == pytest.approx(0.5, rel=1e-9)


# a skewed, narrow quadrilateral: no edge along an axis, the centroid 0.4 m from k1
SKEWED = ((-2.0, -0.4), (2.5, -0.2), (1.5, 0.6), (-1.0, 0.5))


def _inside_distance(supports, i, x, z):
    """Signed distance of (x, z) from edge i, positive on the centroid's side (by hand)."""
    (x0, z0), (x1, z1) = supports[i], supports[(i + 1) % 4]
    cx = sum(p[0] for p in supports) / 4
    cz = sum(p[1] for p in supports) / 4

    def cross(px, pz):
        return ((x1 - x0) * (pz - z0) - (z1 - z0) * (px - x0)) / math.hypot(x1 - x0, z1 - z0)

    return cross(x, z) if cross(cx, cz) > 0 else -cross(x, z)


@pytest.mark.parametrize("supports", [SKEWED, tuple(reversed(SKEWED))], ids=["ccw", "cw"])
@pytest.mark.parametrize(("x", "z"), [(0.0, 0.0), (0.3, 0.1), (-1.2, 0.2), (3.0, 1.0)])
def test_axis_distances_on_a_skewed_narrow_contour(params, supports, x, z) -> None:
    model = CraneModel(dataclasses.replace(params, supports_m=supports))
    s = model._statics(x, 1.0, z, 1000.0)
    want = [_inside_distance(supports, i, x, z) for i in range(4)]
    assert s.axis_distance_m == pytest.approx(want, abs=1e-12)
    assert _inside_distance(supports, 0 if supports == SKEWED else 2, 0.25, 0.125) < 1.0


# a contour well behind the origin (x about 5 m off, z about 0): the inward side of each
# edge is found from the centroid's own x and z
BEHIND = ((-7.0, -1.0), (-3.0, -1.2), (-3.5, 1.1), (-6.5, 0.9))


@pytest.mark.parametrize("supports", [BEHIND, tuple(reversed(BEHIND))], ids=["ccw", "cw"])
@pytest.mark.parametrize(("x", "z"), [(-5.0, 0.0), (-4.0, 0.5), (-8.0, -0.2)])
def test_axis_distances_on_a_contour_away_from_the_origin(params, supports, x, z) -> None:
    model = CraneModel(dataclasses.replace(params, supports_m=supports))
    s = model._statics(x, 1.0, z, 1000.0)
    want = [_inside_distance(supports, i, x, z) for i in range(4)]
    assert s.axis_distance_m == pytest.approx(want, abs=1e-12)


def test_a_crane_mounted_off_the_centre_line(params) -> None:
    # column and base CoG beside the truck's centre line (z != 0): the system CoG is still
    # the mass-weighted mean of the elements, at any slew, and the probes agree with it
    cx, _ = params.column_axis_m
    bx, by, _ = params.base_cog_m
    off = CraneModel(dataclasses.replace(params, column_axis_m=(cx, 0.3), base_cog_m=(bx, by, 0.2)))
    for slew in (0.0, 1.0, 2.5, 4.0):
        q = PAPER_START._replace(slew=slew)
        elements = off.element_cogs(q, 560.0).values()
        mass = sum(e[0] for e in elements)
        want = tuple(sum(e[0] * e[k] for e in elements) / mass for k in (1, 2, 3))
        assert off.evaluate(q, 560.0).cog_m == pytest.approx(want, abs=1e-9)
        here = (q.slew, q.inner, q.outer, q.telescope)
        (low,), _ = off.min_reactions_after_moves(here, 560.0, ((0, slew),))
        assert low == pytest.approx(off.evaluate(q, 560.0).min_reaction_n, rel=1e-9)


@pytest.mark.parametrize("human", [(135.0, 112.0, 139.8, 2.4), (40.0, 150.0, 90.0, 0.0)])
def test_the_outer_arm_sits_on_the_outer_arm(model, human) -> None:
    # in the outer arm's frame (along it from the knuckle, and normal to it) by hand: the
    # arm and the telescope do not hang below the arm, only the hook, sling and cargo do
    p = model.params
    q = Joints.from_human(*human)
    knuckle, tip = model.boom_points(q)["knuckle"], model.boom_points(q)["tip"]
    length = p.outer_arm_length_m + q.telescope
    e = [(t - k) / length for t, k in zip(tip, knuckle, strict=True)]  # along, unit
    horizontal = math.hypot(e[0], e[2])
    sb, cb = math.sin(q.outer), math.cos(q.outer)
    ux, uz = (e[0] / horizontal, e[2] / horizontal) if horizontal > 1e-9 else (0.0, 0.0)
    n = (cb * ux, sb, cb * uz)  # normal to the arm, in the boom plane, upward
    got = model.element_cogs(q, 0.0)
    arm = p.outer_arm
    want = [k + arm.along_m * a + arm.normal_m * b for k, a, b in zip(knuckle, e, n, strict=True)]
    assert got["outer_arm"][1:] == pytest.approx(want, abs=1e-9)
    along = p.telescope.along_m + p.telescope_cog_per_extension * q.telescope
    want = [k + along * a + p.telescope.normal_m * b for k, a, b in zip(knuckle, e, n, strict=True)]
    assert got["telescope"][1:] == pytest.approx(want, abs=1e-9)
