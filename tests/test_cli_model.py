"""evaluate and optimize from the command line."""

import json

import pytest

from gateway.cli import main
from gateway.study.paper import variant_path


def test_evaluate_json_contract(capsys, model):
    assert main(["evaluate", "--joints", "135,112,139.8,2.4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"wb", "reactions_kn", "dm_knm", "governing_axis", "cog_m", "total_weight_kn"} <= set(
        out
    )
    assert len(out["reactions_kn"]) == 4 and len(out["dm_knm"]) == 4 and len(out["cog_m"]) == 3
    assert sum(out["reactions_kn"]) == pytest.approx(out["total_weight_kn"])
    assert out["governing_axis"] in {"k1", "k2", "k3", "k4"}


def test_evaluate_payload_lowers_wb(capsys):
    # variant III's minimum: the boom over the cab, the rear tyres unloaded by the cargo
    main(["evaluate", "--joints", "30.3,112,147,4.5", "--json", "--payload", "0"])
    light = json.loads(capsys.readouterr().out)["wb"]
    main(["evaluate", "--joints", "30.3,112,147,4.5", "--json", "--payload", "800"])
    heavy = json.loads(capsys.readouterr().out)["wb"]
    assert heavy < light


@pytest.mark.parametrize(
    ("joints", "field"),
    [
        ("135,112,139.8", "--joints"),
        ("135,200,139.8,2.4", "--joints: inner"),
        ("135,112,139.8,-1", "--joints: telescope"),
        ("135,x,139.8,2.4", "--joints: inner"),
    ],
)
def test_evaluate_bad_joints_exit_2(joints, field, capsys):
    assert main(["evaluate", "--joints", joints]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {field}") and err.count("\n") == 1


def test_optimize_beats_or_matches_the_paper_variants(capsys, model):
    from gateway.study.paper import reproduce

    findings = reproduce(model)[1]
    assert main(["optimize", str(variant_path("III")), "--json", "--min-wb", "0.05"]) == 0
    out = json.loads(capsys.readouterr().out)
    best, fast = out["wb_optimal"], out["time_optimal"]
    assert best["wb_min"] >= max(f.wb_min for f in findings.values()) - 1e-9
    assert fast is not None and fast["wb_min"] >= 0.05
    assert fast["duration_s"] <= min(f.duration_s for f in findings.values() if f.wb_min >= 0.05)
    assert out["plans_searched"] > 50
