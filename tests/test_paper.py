"""The paper's findings (sec. 5) as a regression test of the default parameters."""

import dataclasses
import json
import math

import numpy as np
import pytest

from gateway.cli import main
from gateway.crane.joints import Joints
from gateway.crane.stability import CraneModel
from gateway.study.paper import VARIANTS, compare, load_variants, reproduce
from gateway.study.trajectory import run


@pytest.fixture(scope="module")
def reproduced(model):
    return reproduce(model)


@pytest.fixture(scope="module")
def findings(reproduced):
    return reproduced[1]


# The paper's findings (sec. 5, Figs. 5-8) with the tolerances of gateway.study.paper.


def test_all_variants_stay_stable_and_iii_is_the_lowest(findings):
    assert all(findings[v].wb_min > 0 for v in VARIANTS)
    assert findings["III"].wb_min < min(findings["I"].wb_min, findings["II"].wb_min)


def test_variant_iii_minimum_is_0_002_inside_14_to_16_s(findings):
    iii = findings["III"]
    assert abs(iii.wb_min - 0.002) <= 0.005
    assert 14.0 <= iii.t_wb_min_s <= 16.0


def test_cog_is_0_34_m_from_s1s4_with_k4_governing_at_the_minimum(findings):
    iii = findings["III"]
    assert abs(iii.cog_s1s4_distance_m - 0.34) <= 0.05
    assert iii.axis_at_min == 3  # k4 = S4S1


def test_governing_axis_changes_k1_to_k4_during_the_slew_of_iii(findings):
    assert (0, 3) in [(a, b) for _, a, b in findings["III"].slew_axis_changes()]


def test_what_variants_i_and_ii_give(findings):
    """README "Calibration": I changes k1 -> k4 in its slew; II before it, while the
    telescope retracts, and k4 governs all through its slew."""
    assert (0, 3) in [(a, b) for _, a, b in findings["I"].slew_axis_changes()]
    ii = findings["II"]
    assert not ii.slew_axis_changes()
    assert [(a, b) for t, a, b in ii.axis_changes if t < ii.slew_s[0]] == [(0, 3)]


def test_ry2_and_ry3_are_the_lowest_reactions_at_the_minimum(findings):
    assert set(findings["III"].lowest_two()) == {1, 2}


def test_dm_is_lowest_inside_14_to_16_s(reproduced):
    trajectories, findings = reproduced
    assert 14.0 <= findings["III"].t_dm_s1s4_min_s <= 16.0
    tr = trajectories["III"]
    assert 14.0 <= tr.t_s[np.argmin(tr.statics.dm_nm.min(axis=1))] <= 16.0  # about any axis


def test_every_finding_holds_in_the_comparison_table(findings):
    assert [reported for reported, _, holds in compare(findings) if not holds] == []


# The slew reference (README "Calibration"): eps = 0 over the cab.


def test_the_slew_of_iii_passes_over_k1_at_10_94_s_and_the_cab_at_15_94_s(reproduced, model):
    tr = reproduced[0]["III"]
    for t_s, (ux, uz) in ((10.94, (0.0, -1.0)), (15.94, (-1.0, 0.0))):
        q = tr.joints[np.argmin(abs(tr.t_s - t_s))]
        points = model.boom_points(Joints(*q))
        (ax, _, az), (tx, _, tz) = points["slew_axis"], points["tip"]
        reach = math.hypot(tx - ax, tz - az)
        assert ((tx - ax) / reach, (tz - az) / reach) == pytest.approx((ux, uz), abs=1e-3)


@pytest.mark.parametrize(
    "change",
    [{}, {"truck_mass_kg": 12000.0}, {"column_axis_m": (-1.0, 0.0)}, {"payload_kg": 0.0}],
)
def test_read_literally_dm_about_s1s4_is_lowest_at_10_94_s_whatever_the_crane(params, change):
    """The literal reading (eps = 0 across the truck) is ours 90 deg back: the boom is over
    the front edge at 10.94 s, so the CoG is nearest S1S4 then, not within 14-16 s."""
    model = CraneModel(dataclasses.replace(params, **change))
    tr = run(model, load_variants()["III"], 0.01, change.get("payload_kg"))
    q = tr.joints.copy()
    q[:, 0] -= math.pi / 2
    literal = model.evaluate_batch(q, change.get("payload_kg", 560.0))
    assert tr.t_s[np.argmin(literal.dm_nm[:, 3])] == pytest.approx(10.94, abs=0.011)


def test_paper_json_keys(capsys):
    assert main(["paper", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    keys = {
        "duration_s",
        "wb_min",
        "t_wb_min_s",
        "min_reaction_kn",
        "dm_min_knm",
        "axis_at_min",
        "cog_axis_distance_m",
        "cog_s1s4_distance_m",
        "reactions_at_min_kn",
        "t_dm_s1s4_min_s",
    }
    assert set(out["variants"]) == set(VARIANTS)
    for v in out["variants"].values():
        assert keys <= set(v)
        assert v["axis_at_min"] in {"k1", "k2", "k3", "k4"}


def test_paper_figures_are_written(tmp_path, capsys):
    assert main(["paper", "--plot", str(tmp_path)]) == 0
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == [
        "fig5_cog_paths.png",
        "fig6_wb.png",
        "fig7_min_reaction_dm.png",
        "fig8_variant_iii.png",
    ]
    for p in tmp_path.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000
    assert "III" in capsys.readouterr().out
