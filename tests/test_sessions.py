"""The shipped sample sessions, the simulate -> analyze round trip, and a golden-trace check
that the same log gives the same frames out in every process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import can
import pytest

from firmware_model import simulate
from firmware_model.logfile import write_log
from gateway.cli import main
from gateway.network.codec import Codec
from gateway.network.values import StopReason
from gateway.shell.analysis import analyze_log
from gateway.study.paper import variant_path
from gateway.study.scenario import load_scenario
from gateway.study.trajectory import run

ROOT = Path(__file__).resolve().parents[1]
SESSIONS = ROOT / "sessions"


def test_simulate_then_analyze_gives_the_model_trajectory(tmp_path, model, params):
    scenario = load_scenario(variant_path("III"))
    sim = simulate(scenario, params, closed_loop=False, seed=0)
    log = tmp_path / "iii.log"
    write_log(sim.frames, log)
    result = analyze_log(log, model)
    planned = run(model, scenario)
    wb, t = result.minimum("wb_model")
    assert wb == pytest.approx(planned.statics.wb.min(), abs=0.003)
    start = 1.0  # the remote's operator begins the task 1 s after the bus comes up
    assert t - start == pytest.approx(planned.t_s[planned.i_min], abs=1.0)
    assert result.minimum("wb_measured")[0] == pytest.approx(sim.wb_min, abs=0.004)


def readme_session_commands() -> list[list[str]]:
    """The arguments of README.md's ``crane-gateway simulate ... --out sessions/...`` lines."""
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    prefix = ".venv/bin/crane-gateway simulate "
    return [
        line.split()[1:] for line in lines if line.startswith(prefix) and "--out sessions/" in line
    ]


def test_every_shipped_session_is_what_its_readme_command_makes(tmp_path, capsys):
    commands = readme_session_commands()
    made = sorted(Path(args[args.index("--out") + 1]).name for args in commands)
    assert made == sorted(p.name for p in SESSIONS.iterdir() if p.suffix in (".log", ".blf"))
    for args in commands:
        at = args.index("--out")
        shipped = ROOT / args[at + 1]
        mine = tmp_path / shipped.name
        run_args = [str(ROOT / args[1]) if a == args[1] else a for a in args]
        run_args[at + 1] = str(mine)
        assert main(run_args) == 0
        assert mine.read_bytes() == shipped.read_bytes(), shipped.name
    capsys.readouterr()


def stops_sent(log: Path) -> list[tuple[float, str]]:
    """(t from the log's first frame, reason) of each stop in the log's GatewayStop frames:
    a run of them (one every 10 ms while the stop holds) or a new reason is a new stop."""
    codec = Codec()
    stop_id = codec.frame_id("GatewayStop")
    out: list[tuple[float, str]] = []
    t0 = last = None
    for msg in can.LogReader(str(log)):
        t0 = msg.timestamp if t0 is None else t0
        if msg.arbitration_id != stop_id:
            continue
        reason = StopReason(codec.decode_signals("GatewayStop", msg.data)["StopReason"]).name
        if not out or out[-1][1] != reason or msg.timestamp - last > 0.05:
            out.append((msg.timestamp - t0, reason))
        last = msg.timestamp
    return out


def test_shipped_sessions_analyse_as_documented(model):
    open_loop = analyze_log(SESSIONS / "slew_overload_open_loop.log", model)
    assert open_loop.broke is None and open_loop.minimum("wb_measured")[0] < 0.0
    log = SESSIONS / "slew_overload_closed_loop.log"
    closed = analyze_log(log, model)
    assert closed.own_frames > 0 and closed.stops
    # the stops the gateway in the loop sent are in the log: offline, the same ones
    assert [r for _, r in closed.stops] == [r for _, r in stops_sent(log)]
    assert abs(closed.stops[0][0] - stops_sent(log)[0][0]) <= 0.02  # within two decisions
    fault = analyze_log(SESSIONS / "encoder_fault_closed_loop.log", model)
    bad_crc = [t for t, m, k in fault.faults if (m, k) == ("InnerBoomEncoder", "BAD_CRC")]
    assert bad_crc and 3.0 < bad_crc[0] - 0.0 <= 3.1  # injected at 3.0 s
    blf = analyze_log(SESSIONS / "variant_iii_open_loop.blf", model)
    assert blf.frames > 20_000 and 0.0 < blf.minimum("wb_model")[0] < 0.01


GOLDEN = """
import hashlib, sys
from gateway.shell.analysis import analyze_log
from gateway.cli import main
from gateway.network.codec import Codec
from gateway.core.decide import GatewayCore
from gateway.crane.params import load_params
from gateway.crane.stability import CraneModel
import can
codec, out = Codec(), Codec()
core = GatewayCore(CraneModel(load_params()), codec.tables)
digest = hashlib.sha256()
own = {c.frame_id for c in codec.tables.tx}
last = None
for msg in can.LogReader(sys.argv[1]):
    if msg.arbitration_id in own:
        continue
    if last is None or msg.timestamp - last >= 0.01 or core.receive(
            codec.decode(msg.arbitration_id, msg.data), msg.timestamp):
        d = core.decide(msg.timestamp)
        last = msg.timestamp
        for frame in (*out.encode_output(d.limits), *(out.encode_output(d.stop) if d.stop else ())):
            digest.update(frame.data)
        digest.update(repr(d.events).encode())
print(digest.hexdigest())
"""


def test_same_log_same_frames_out_in_every_process(tmp_path):
    script = tmp_path / "golden.py"
    script.write_text(GOLDEN)
    log = SESSIONS / "encoder_fault_closed_loop.log"
    digests = set()
    for seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": seed}
        done = subprocess.run(
            [sys.executable, str(script), str(log)],
            env=env,
            check=True,
            capture_output=True,
            text=True,
            timeout=120,
        )
        digests.add(done.stdout.strip())
    # the digest covers every GatewayLimits/GatewayStop payload and every event
    assert len(digests) == 1 and len(digests.pop()) == 64


def test_the_readme_tables_are_what_the_tools_print_now():
    """README.md's session tables, regenerated (tools/readme_tables.py --write remakes them)."""
    import readme_tables  # tools/readme_tables.py

    made = readme_tables.tables()
    assert readme_tables.differences(readme_tables.README.read_text(encoding="utf-8"), made) == []
    assert all(table.count("\n") >= 4 for table in made.values())  # every row made
