"""Scenario files: the docs/contracts.md form, SI inside, and one-line errors naming the field."""

import math

import numpy as np
import pytest

from gateway.errors import ConfigError
from gateway.study.paper import variant_path
from gateway.study.scenario import load_scenario, parse_scenario
from gateway.study.trajectory import joint_path, run, schedule

GOOD = """
name = "t"
payload_kg = 100.0
[initial]
slew = 90.0
inner = 112.0
outer = 139.8
telescope = 2.0
[[move]]
joint = "slew"
delta = -90.0
[[move]]
joint = "telescope"
delta = 1.5
parallel = true
[[move]]
joint = "outer"
delta = 5.0
[[fault]]
at_s = 1.0
message = "OutriggerLoad2"
kind = "stuck"
[truth]
payload_kg = 200.0
"""


def test_scenario_in_si():
    sc = parse_scenario(GOOD, "t.toml")
    assert sc.initial.slew == pytest.approx(math.pi / 2)
    assert sc.moves[0].delta == pytest.approx(-math.pi / 2)
    assert sc.moves[1].parallel and sc.moves[1].delta == 1.5
    assert sc.faults[0].kind == "stuck" and sc.truth == {"payload_kg": 200.0}


def test_schedule_parallel_and_sequential(params):
    sc = parse_scenario(GOOD, "t.toml")
    plan = schedule(sc.moves, params.drive_speeds)
    # slew 90 deg at 18 deg/s = 5 s; telescope 1.5 m at 0.3 m/s = 5 s in parallel; outer after
    windows = [t for m in plan for t in (m.start_s, m.end_s)]
    assert windows == pytest.approx([0.0, 5.0, 0.0, 5.0, 5.0, 6.0], abs=1e-9)
    q = joint_path(np.array(sc.initial.as_tuple()), plan, np.array([0.0, 2.5, 5.0, 6.0]))
    assert q[1, 0] == pytest.approx(math.radians(45.0))
    assert q[-1, 3] == pytest.approx(3.5)
    assert q[-1, 2] == pytest.approx(math.radians(144.8))


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ('joint = "slew"', 'joint = "boom"', "move[0].joint"),
        ("delta = -90.0", 'delta = "x"', "move[0].delta"),
        ('kind = "stuck"', 'kind = "melted"', "fault[0].kind"),
        ("payload_kg = 100.0", "payload_kg = -1.0", "payload_kg"),
        ("slew = 90.0\n", "", "initial.slew"),
        ("[truth]", "[truth]\ncolour = 3\n[other]", "other"),
        ("parallel = true", "parallel = 1", "move[1].parallel"),
    ],
)
def test_bad_scenarios(old, new, field):
    with pytest.raises(ConfigError) as info:
        parse_scenario(GOOD.replace(old, new, 1), "t.toml")
    assert str(info.value).startswith(f"t.toml: {field}: ")


def test_trajectory_step_and_duration(model):
    tr = run(model, load_scenario(variant_path("III")), step_s=0.01)
    assert tr.duration_s == pytest.approx(7.2 / 5 + 2.1 / 0.3 + 189 / 18 + 5.2 / 5, abs=1e-9)
    assert np.diff(tr.t_s).max() <= 0.01 + 1e-9
    assert tr.joints[-1, 0] == pytest.approx(math.radians(135 - 189))
