"""crane-gateway fleet: ~20 simulated sessions on a LocalCluster of 2 workers.

Each row and its events must equal ``analyze --json`` of the same file; a corrupt file
is a row with its error; a second run makes no Dask task at all; an interrupted run
keeps what it finished; the report loads nothing from elsewhere.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import itertools
import json
import pickle
import re
import shutil
import time
from collections import Counter
from pathlib import Path

import distributed
import pyarrow.parquet as pq
import pytest

from firmware_model import simulate
from firmware_model.logfile import write_log
from gateway.cli import main
from gateway.errors import ConfigError
from gateway.fleet import cluster
from gateway.fleet.cluster import open_client
from gateway.fleet.run import run_fleet
from gateway.fleet.sessions import CraneNamer, discover
from gateway.fleet.tables import EVENTS, SESSIONS, Store
from gateway.fleet.task import Job, analyze_session, events_from_json, load_config, row_from_json
from gateway.shell.analysis import analyze_log
from gateway.study.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]
WB_CHANNELS = ("model", "measured", "fused")
WORST = 6  # the report's figures cost ~1 s of a worker each: fewer than 20 here


def _scenario(path: Path, slew: float, payload: float = 560.0, fault: str = "") -> Path:
    """A short slew from variant III's pose (about 1.5 s plus the bench's lead-in)."""
    path.write_text(
        f"""name = "{path.stem}"
payload_kg = {payload}
[initial]
slew = 135.0
inner = 112.0
outer = 147.0
telescope = 4.5
[[move]]
joint = "slew"
delta = {slew}
{fault}"""
    )
    return path


def _simulate(scenario: Path, out: Path, params, seed: int = 0, closed: bool = False) -> Path:
    result = simulate(load_scenario(scenario), params, closed_loop=closed, seed=seed)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_log(result.frames, out)
    return out


def _fault(message: str, kind: str, at_s: float = 1.5) -> str:
    return f'[[fault]]\nat_s = {at_s}\nmessage = "{message}"\nkind = "{kind}"\n'


@pytest.fixture(scope="module")
def data(tmp_path_factory, params) -> Path:
    """Sessions of three cranes: craneA by its directory, craneB by a crane.txt sidecar,
    plus the repository's sample sessions (stops, faults, own frames) under craneC."""
    root = tmp_path_factory.mktemp("fleet-data")
    scen = tmp_path_factory.mktemp("scenarios")
    short = [_scenario(scen / f"slew{k}.toml", -15.0 - 5 * k, 540.0 + 10 * k) for k in range(4)]
    for k in range(7):
        _simulate(short[k % 4], root / "craneA" / f"shift{k}.log", params, seed=k)
    _simulate(short[0], root / "craneA" / "shift7.asc", params, seed=7)
    _simulate(short[1], root / "craneA" / "shift8.blf", params, seed=8)
    (root / "craneB").mkdir()
    (root / "craneB" / "crane.txt").write_text("CB-042\n")
    for k in range(3):
        _simulate(short[k], root / "craneB" / f"s{k}.log", params, seed=10 + k)
    crc = _scenario(scen / "crc.toml", -25.0, fault=_fault("InnerBoomEncoder", "bad_crc"))
    _simulate(crc, root / "craneB" / "crc.log", params, seed=20)
    silent = _scenario(scen / "silent.toml", -25.0, fault=_fault("OutriggerLoad2", "silence"))
    _simulate(silent, root / "craneB" / "silent.log", params, seed=21, closed=True)
    heavy = _scenario(scen / "heavy.toml", -30.0, payload=700.0)
    _simulate(heavy, root / "craneB" / "heavy.log", params, seed=22, closed=True)
    for name in ("slew_overload_open_loop.log", "encoder_fault_closed_loop.log"):
        (root / "craneC").mkdir(exist_ok=True)
        shutil.copy(REPO / "sessions" / name, root / "craneC" / name)
    sample = (REPO / "sessions" / "slew_overload_closed_loop.log").read_bytes()
    (root / "craneC" / "overload.log.gz").write_bytes(gzip.compress(sample))
    good = (root / "craneA" / "shift0.log").read_text().splitlines(keepends=True)
    (root / "craneC" / "truncated.log").write_text("".join(good[:200]) + "(17040672 vcan0 11")
    (root / "craneC" / "corrupt.log").write_bytes(bytes(range(256)) * 8)
    (root / "craneC" / "notes.txt").write_text("not a log: passed over\n")
    return root


@pytest.fixture(scope="module")
def client():
    with open_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def first(data, client, tmp_path_factory):
    out = tmp_path_factory.mktemp("fleet-out")
    summary = run_fleet([str(data)], out, client, worst=WORST)
    return out, summary


def _rows(out: Path) -> dict[str, dict]:
    return {r["path"]: r for r in pq.read_table(out / "sessions.parquet").to_pylist()}


def _events(out: Path) -> list[dict]:
    return pq.read_table(out / "events.parquet").to_pylist()


@pytest.fixture(scope="module")
def expected(first) -> dict[str, dict]:
    """``crane-gateway analyze LOG --json`` of every session that has no error row."""
    out, _ = first
    answers = {}
    for path, row in _rows(out).items():
        if row["error"] is None:
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                assert main(["analyze", path, "--json"]) == 0
            answers[path] = json.loads(buf.getvalue())
    return answers


def test_every_session_is_one_row(data, first):
    out, summary = first
    rows = _rows(out)
    logs = [
        p for p in data.rglob("*") if p.is_file() and p.suffix in {".log", ".asc", ".blf", ".gz"}
    ]
    assert sorted(rows) == sorted(str(p.resolve()) for p in logs)
    assert summary.sessions == summary.submitted == summary.analysed == len(logs) >= 20
    assert summary.lost == 0 and summary.errors == 1
    assert pq.read_table(out / "sessions.parquet").schema.equals(SESSIONS, check_metadata=False)
    assert pq.read_table(out / "events.parquet").schema.equals(EVENTS, check_metadata=False)
    cranes = Counter(r["crane"] for r in rows.values())
    assert cranes == {"craneA": 9, "CB-042": 6, "craneC": 5}


def test_rows_equal_analyze_json(first, expected):
    out, _ = first
    rows = _rows(out)
    assert len(expected) == len(rows) - 1  # all but the corrupt file
    for path, js in expected.items():
        row = rows[path]
        assert row["frames"] == js["frames"]
        assert row["own_frames_skipped"] == js["own_frames_skipped"]
        assert row["duration_s"] == js["duration_s"]
        assert row["limit_time_s"] == js["limit_time_s"]
        assert row["broke"] == js["broke"]
        for ch in WB_CHANNELS:
            assert row[f"wb_{ch}_min"] == js["wb"][ch]["min"], (path, ch)
            assert row[f"wb_{ch}_t_s"] == js["wb"][ch]["t_s"], (path, ch)
        assert row["stops"] == len(js["stops"])
        assert dict(row["stops_by_reason"]) == Counter(s["reason"] for s in js["stops"])
        assert row["faults"] == len(js["faults"])
        assert dict(row["faults_by_kind"]) == Counter(f["kind"] for f in js["faults"])
        assert dict(row["faults_by_sensor"]) == Counter(f["message"] for f in js["faults"])
        if "rejected" in js:
            assert row["rejected_frames"] == sum(r["count"] for r in js["rejected"])
        else:
            assert row["rejected_frames"] is None
        assert row["file_sha256"] and row["config_sha256"] and row["error"] is None


def test_events_equal_analyze_json(first, expected):
    out, _ = first
    events = _events(out)
    for path, row in _rows(out).items():
        mine = [e for e in events if e["path"] == path]
        assert all(e["file_sha256"] == row["file_sha256"] for e in mine)
        if row["error"] is not None:
            assert mine == []
            continue
        js = expected[path]
        stops = [(e["t_s"], e["reason"]) for e in mine if e["event"] == "stop"]
        assert sorted(stops) == sorted((s["t_s"], s["reason"]) for s in js["stops"])
        faults = [(e["t_s"], e["message"], e["kind"]) for e in mine if e["event"] == "fault"]
        assert sorted(faults) == sorted((f["t_s"], f["message"], f["kind"]) for f in js["faults"])
        limits = [e for e in mine if e["event"] == "limit"]
        # the episodes are limit_time_s cut where the limits were lifted
        assert sum(e["end_s"] - e["t_s"] for e in limits) == pytest.approx(
            js["limit_time_s"], abs=1e-9
        )
        for a, b in itertools.pairwise(limits):
            assert a["end_s"] <= b["t_s"]  # disjoint, in order
        assert all(0.0 <= e["min_limit_pct"] < 100.0 for e in limits)


def test_the_samples_show_stops_faults_and_a_break(data, first):
    out, _ = first
    rows = _rows(out)
    c = data.resolve() / "craneC"
    assert dict(rows[str(c / "slew_overload_open_loop.log")]["stops_by_reason"])["LOOKAHEAD"] >= 1
    fault = rows[str(c / "encoder_fault_closed_loop.log")]
    assert dict(fault["faults_by_sensor"]).get("InnerBoomEncoder", 0) >= 1
    assert fault["own_frames_skipped"] > 0
    assert rows[str(c / "overload.log.gz")]["frames"] > 0  # gzipped candump read as such
    assert rows[str(c / "truncated.log")]["broke"].startswith("after frame 200")
    assert rows[str(data.resolve() / "craneA" / "shift0.log")]["start"].year == 2024


def test_a_corrupt_file_is_a_row_with_its_error(data, first):
    out, _ = first
    row = _rows(out)[str(data.resolve() / "craneC" / "corrupt.log")]
    assert "no readable frames" in row["error"]
    assert row["frames"] is None and row["wb_fused_min"] is None
    assert row["file_sha256"] is not None  # kept: the same bytes are not tried again


def test_report_is_self_contained_and_links_the_worst_figures(first):
    out, summary = first
    page = (out / "report.html").read_text(encoding="utf-8")
    assert not re.search(r"https?://", page)
    assert "<script" not in page and "<link" not in page
    sources = re.findall(r'src="([^"]*)"', page)
    assert len(sources) == 4 and all(s.startswith("data:image/png;base64,") for s in sources)
    links = re.findall(r'href="([^"]*)"', page)
    assert links and all((out / link).is_file() for link in links)
    worst = {Path(link).parent.name for link in links}
    assert len(worst) == summary.plotted == WORST
    assert "corrupt.log" in page  # the table of sessions that could not be analysed


def test_a_second_run_computes_nothing(data, client, first):
    out, _ = first
    before = {name: (out / name).read_bytes() for name in ("sessions.parquet", "events.parquet")}
    began = time.time()  # the workers' clock: the same machine's
    with distributed.get_task_stream(client) as stream:
        again = run_fleet([str(data)], out, client, worst=WORST)
    # not a single Dask task started (the stream may still report the end of the first
    # run's last tasks on a loaded machine)
    assert [t for t in stream.data if min(s["start"] for s in t["startstops"]) >= began] == []
    assert again.submitted == again.analysed == again.plotted == 0
    assert again.unchanged == again.sessions
    assert {n: (out / n).read_bytes() for n in before} == before


def test_changed_bytes_and_renamed_cranes(tmp_path, params, client, first):
    """Only a file whose bytes changed is analysed again; a new crane.txt renames the
    crane of kept rows without analysing them."""
    data = tmp_path / "data" / "craneX"
    scen = _scenario(tmp_path / "s.toml", -15.0)
    for k in range(3):
        _simulate(scen, data / f"s{k}.log", params, seed=k)
    out = tmp_path / "out"
    assert run_fleet([str(data.parent)], out, client, report=False).analysed == 3
    _simulate(scen, data / "s1.log", params, seed=99)
    (data / "crane.txt").write_text("X-1")
    again = run_fleet([str(data.parent)], out, client, report=False)
    assert (again.analysed, again.unchanged) == (1, 2)
    assert {r["crane"] for r in _rows(out).values()} == {"X-1"}


class _StopAfter:
    """A progress that presses Ctrl-C after ``n`` sessions came back."""

    def __init__(self, n: int) -> None:
        self.n = n

    def start(self, total: int, done: int) -> None:
        pass

    def advance(self, row: dict) -> None:
        self.n -= 1
        if self.n == 0:
            raise KeyboardInterrupt

    def phase(self, text: str, total: int) -> None:
        pass

    def step(self) -> None:
        pass


def test_an_interrupted_run_keeps_what_it_finished(data, client, tmp_path):
    craneA = data / "craneA"
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        run_fleet([str(craneA)], out, client, progress=_StopAfter(3))
    assert len(_rows(out)) == 3
    rest = run_fleet([str(craneA)], out, client, report=False)
    assert (rest.analysed, rest.unchanged) == (6, 3)


def test_parts_a_killed_run_left_are_merged(data, client, first, tmp_path):
    """A run killed outright (no compaction) leaves part files: the next run merges them
    and does not compute those sessions again."""
    done, _ = first
    out = tmp_path / "out"
    row = _rows(done)[str((data / "craneA" / "shift0.log").resolve())]
    store = Store(out)
    store.add(row, [])
    store.flush()
    store._lock.close()  # killed: no compaction, the lock released by the kernel
    again = run_fleet([str(data / "craneA")], out, client, report=False)
    assert (again.analysed, again.unchanged) == (8, 1)
    assert any("interrupted run" in n for n in again.notes)


def test_a_task_returns_a_row_and_events_not_the_decision_series(model):
    """The Analysis holds per-decision lists; what travels back must stay small."""
    log = str(REPO / "sessions" / "slew_overload_closed_loop.log")
    outcome = analyze_session(Job(log, load_config(None)))
    decisions = len(analyze_log(log, model).t_s)
    assert decisions > 1000
    assert len(pickle.dumps(outcome)) < 5_000 < 50 * decisions


def test_row_from_json_takes_rejected_frames_when_analyze_reports_them():
    js = {
        "frames": 10,
        "own_frames_skipped": 0,
        "duration_s": 1.0,
        "wb": {ch: {"min": 0.1, "t_s": 0.5} for ch in WB_CHANNELS},
        "stops": [],
        "limit_time_s": 0.0,
        "faults": [],
        "broke": None,
        "rejected": [
            {
                "message": "SlewEncoder",
                "kind": "BAD_CRC",
                "count": 3,
                "first_s": 0.1,
                "last_s": 0.2,
            },
            {
                "message": "SlewEncoder",
                "kind": "BAD_COUNTER",
                "count": 1,
                "first_s": 0.3,
                "last_s": 0.3,
            },
            {
                "message": "OutriggerLoad1",
                "kind": "BAD_CRC",
                "count": 2,
                "first_s": 0.4,
                "last_s": 0.9,
            },
        ],
    }
    row = row_from_json(js)
    assert row["rejected_frames"] == 6
    assert row["rejected_by_kind"] == {"BAD_COUNTER": 1, "BAD_CRC": 5}
    assert row["rejected_by_sensor"] == {"OutriggerLoad1": 2, "SlewEncoder": 4}
    rejected = [e for e in events_from_json(js) if e["event"] == "rejected"]
    assert [(e["t_s"], e["end_s"], e["count"]) for e in rejected] == [
        (0.1, 0.2, 3),
        (0.3, 0.3, 1),
        (0.4, 0.9, 2),
    ]


def test_crane_naming(tmp_path):
    for rel in ("site/C-7/2024/a.log", "site/C-7/2024/b.asc", "plain/K9/c.log", "side/d.blf"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("")
    (tmp_path / "side" / "crane.txt").write_text("S-1\n")
    default = {Path(s.path).name: s.crane for s in discover([str(tmp_path)], CraneNamer())}
    assert default == {"a.log": "2024", "b.asc": "2024", "c.log": "K9", "d.blf": "S-1"}
    namer = CraneNamer(r"/site/(?P<crane>[^/]+)/")
    by_regex = {Path(s.path).name: s.crane for s in discover([str(tmp_path)], namer)}
    assert by_regex == {"a.log": "C-7", "b.asc": "C-7", "c.log": "K9", "d.blf": "S-1"}
    assert namer.unmatched == 2
    globbed = discover([str(tmp_path / "site" / "**" / "*.log")], CraneNamer())
    assert [Path(s.path).name for s in globbed] == ["a.log"]
    with pytest.raises(ConfigError, match="no such file"):
        discover([str(tmp_path / "typo")], CraneNamer())
    with pytest.raises(ConfigError, match="--crane-from"):
        CraneNamer("(unclosed")


def test_the_cli_on_an_existing_cluster(data, client, tmp_path, capsys, monkeypatch):
    """--scheduler: the module's cluster stands in for one running elsewhere."""
    out = tmp_path / "out"
    address = client.scheduler.address
    argv = ["fleet", str(data / "craneA"), "--out", str(out), "--scheduler", address, "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["sessions"], summary["analysed"], summary["errors"]) == (9, 9, 0)
    monkeypatch.setattr(cluster, "WORKERS_TIMEOUT_S", 0.5)
    with distributed.LocalCluster(n_workers=0, host="127.0.0.1", dashboard_address=None) as idle:
        argv = [
            "fleet",
            str(data / "craneA"),
            "--out",
            str(out),
            "--scheduler",
            idle.scheduler_address,
        ]
        assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the scheduler has no workers" in err[0]


def test_the_cli_end_to_end_and_its_bad_inputs(data, tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    args = ["fleet", str(data / "craneB" / "s[0-9].log"), "--out", str(out), "--workers", "1"]
    assert main([*args, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["sessions"], summary["analysed"], summary["cranes"]) == (3, 3, 1)
    assert (out / "report.html").is_file()

    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 1.0)
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    bad = {
        "no sessions found": ["fleet", str(tmp_path / "nothing" / "*.log")],
        "no such file": ["fleet", str(tmp_path / "missing.log")],
        "cannot write": ["fleet", str(data / "craneB"), "--out", str(blocker / "sub")],
        "no Dask scheduler answered": [
            "fleet",
            str(data / "craneB"),
            "--scheduler",
            "tcp://127.0.0.1:9",
        ],
        "unknown address scheme": ["fleet", str(data / "craneB"), "--scheduler", "foo://x"],
        "must be >= 1": ["fleet", str(data / "craneB"), "--workers", "0"],
        "not with --scheduler": [
            "fleet",
            str(data / "craneB"),
            "--workers",
            "2",
            "--scheduler",
            "tcp://127.0.0.1:9",
        ],
    }
    (tmp_path / "nothing").mkdir()
    for problem, argv in bad.items():
        if "--out" not in argv:
            argv = [*argv, "--out", str(tmp_path / "never")]
        assert main(argv) == 2, problem
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and problem in err[0], (problem, err)
    assert not (tmp_path / "never").exists()  # a run that failed leaves no empty DIR


def test_docs_name_every_column():
    page = (REPO / "docs" / "fleet.md").read_text()
    for name in SESSIONS.names + EVENTS.names:
        assert f"`{name}`" in page, name
