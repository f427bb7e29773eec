"""The paper's findings (sec. 5) as a regression test of the default parameters."""

import json

import pytest

from gateway.cli import main
from gateway.paper import VARIANTS, reproduce


@pytest.fixture(scope="module")
def findings(model):
    return reproduce(model)[1]


def test_all_variants_stay_stable(findings):
    assert all(findings[v].wb_min > 0 for v in VARIANTS)


def test_variant_iii_is_the_lowest_near_zero_in_the_window(findings):
    iii = findings["III"]
    assert iii.wb_min < findings["I"].wb_min and iii.wb_min < findings["II"].wb_min
    assert abs(iii.wb_min - 0.002) <= 0.02
    assert 13.0 <= iii.t_wb_min_s <= 17.0
    assert iii.slew_s[0] <= iii.t_wb_min_s <= iii.slew_s[1]


def test_cog_near_s1s4_at_the_minimum(findings):
    iii = findings["III"]
    assert abs(iii.cog_s1s4_distance_m - 0.34) <= 0.2
    assert iii.axis_at_min == 3  # k4 = S4S1 governs there


def test_governing_axis_changes_during_each_slew(findings):
    for v in VARIANTS:
        f = findings[v]
        assert any(f.slew_s[0] <= t <= f.slew_s[1] for t, _, _ in f.axis_changes), v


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
