"""The gateway as its own process on real SocketCAN (vcan0), with can-utils and the bench
nodes as the other nodes.

Run on a Linux host with vcan0/vcan1 (``.venv/bin/python -m pytest -m socketcan``) or, where
the kernel has no CAN, in tools/vcan-vm (``tools/vcan-vm --timeout 1500 .venv/bin/python -m
pytest -m socketcan -p no:cacheprovider --capture=sys``).

The bus profile: at the start of the suite the cost of the gateway's core at full rate is
measured on this machine (tools/vcanvm/profile.py) and N chosen from it, 1 on an ordinary
host, more under an emulator's slow CPU; every test then runs the product on a DBC
generated from dbc/crane.dbc with every cycle time N times longer (``--dbc`` of ``run``
and ``bench``; the valve model and ``analyze`` through the Python API), the shipped session
stretched N times for the players. The chosen N is printed at the start.

The assertions are on what was sent, in which order and with which E2E: CRCs valid,
counters that never skip, modes, limits, stops, fault bits, the bench's verdict. Periods,
delays and rates are measured and printed (``-s``, or ``-rP``) as ``MEASURED ...`` lines,
never asserted: the machine's speed (an emulator on a shared host) is not the product's.
Waits poll the bus up to a give-up time (``GIVE_UP_S``) that only ends a test that hangs.
"""

from __future__ import annotations

import bisect
import itertools
import json
import os
import re
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, fields
from pathlib import Path

import pytest

from firmware_model.valves import ValveController
from gateway.network.codec import Codec
from gateway.network.values import Mode, RawFrame, StopReason, WatchdogState
from gateway.shell.service import CLOCK_TOLERANCE_S

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
SESSIONS = ROOT / "sessions"
GW = Codec()  # decoding only: the profile keeps every ID, layout and E2E data ID
LIMITS_ID = GW.frame_id("GatewayLimits")
STOP_ID = GW.frame_id("GatewayStop")
STATUS_ID = GW.frame_id("GatewayStatus")
VALVE_ID = GW.frame_id("ValveStatus")
OWN_IDS = {LIMITS_ID, STOP_ID, STATUS_ID}
START_TIMEOUT_S = 180.0  # `crane-gateway run` imports for 10-60 s in the VM on a busy host
GIVE_UP_S = 120.0  # a wait for something on the bus: only ends a test that would hang
CAN_UTILS = ("candump", "cansend", "canplayer", "cangen")
OPEN_LOOP = SESSIONS / "slew_overload_open_loop.log"  # sensors only: no frame of ours in it
RUNNING = (Mode.NORMAL, Mode.LIMITING)


def _vcan(*names: str) -> str | None:
    """None when AF_CAN works and every interface binds, else why not."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no AF_CAN"
    for name in names:
        try:
            with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sock:
                sock.bind((name,))
        except OSError as exc:
            return f"needs AF_CAN and {name} ({exc}; run it in tools/vcan-vm)"
    return None


def _missing_tools() -> str | None:
    from shutil import which

    missing = [t for t in CAN_UTILS if which(t) is None]
    return f"can-utils missing: {', '.join(missing)}" if missing else None


_WHY = _vcan("vcan0", "vcan1") or _missing_tools()
pytestmark = [
    pytest.mark.socketcan,
    pytest.mark.skipif(_WHY is not None, reason=_WHY or ""),
]


# --- the bus profile ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Profile:
    n: int
    dbc: Path  # dbc/crane.dbc with every cycle time x n
    codec: Codec  # the gateway's codec on it (periods, timeouts)
    open_loop: Path  # the shipped open-loop session, its time line stretched x n

    def period_s(self, name: str) -> float:
        return self.codec.database.get_message_by_name(name).cycle_time / 1000.0


@pytest.fixture(scope="session")
def work_root() -> Iterator[Path]:
    """This suite's scratch root, removed at its end (kept with ``CRANE_SOCKETCAN_KEEP=1``).
    Not pytest's basetemp: any other pytest session of the same user removes all but the
    three newest of those, even while this one (slow, in the VM) still writes there."""
    root = Path(tempfile.mkdtemp(prefix="crane-socketcan-"))
    yield root
    if os.environ.get("CRANE_SOCKETCAN_KEEP") != "1":
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture
def tmp_path(work_root, request) -> Path:
    """Each test's own directory under ``work_root`` (overrides pytest's here)."""
    path = work_root / re.sub(r"\W", "_", request.node.name)[:80]
    path.mkdir()
    return path


@pytest.fixture(scope="session")
def prof(work_root, request) -> Profile:
    """N from the measured cost of the core (median of 3: the machine's speed as the other
    jobs on it leave it), or ``CRANE_VCAN_PROFILE_N``."""
    from vcanvm import profile

    runs = [profile.measure_load(OPEN_LOOP, span_s=1.0) for _ in range(3)]
    load = statistics.median(share for share, _, _ in runs)
    forced = os.environ.get("CRANE_VCAN_PROFILE_N")
    n = int(forced) if forced else profile.choose_n(load)
    where = work_root / "profile"
    where.mkdir()
    dbc = profile.write_profile(where / f"crane_x{n}.dbc", n)
    # without its ValveStatus: an open-loop recording's valves obey no gateway, and stretched
    # they would ignore the live gateway's limits N times longer than the crane's valve
    # reaction time (which does not scale), a VALVE stop that analyze, on a log without a
    # gateway, does not check for
    stretched = profile.stretch_log(
        OPEN_LOOP, where / f"{OPEN_LOOP.stem}_x{n}.log", n, drop=[VALVE_ID]
    )
    line = (
        f"MEASURED bus profile: N={n}{' (forced)' if forced else ''}: the gateway's core "
        f"took {', '.join(f'{s:.1%}' for s, _, _ in runs)} of a CPU for 1 s of the shipped "
        f"session at full rate (median {load:.1%}, budget {profile.LOAD_BUDGET:.0%}); every "
        f"cycle time x{n}: GatewayLimits {10 * n} ms, timeouts {50 * n} ms ({dbc})"
    )
    reporter = request.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:  # past the capture, at the start of the suite
        reporter.write_line(line)
    print(line)
    return Profile(n, dbc, profile.load_codec(dbc), stretched)


# --- candump -L ------------------------------------------------------------------------------

_LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]+)#([0-9A-Fa-f]*)\s*$")


@dataclass(frozen=True)
class Frame:
    t: float  # candump's timestamp (the kernel's receive time, wall clock)
    ident: int
    data: bytes


def _parse(lines: list[str]) -> list[Frame]:
    frames = []
    for line in lines:
        m = _LINE.match(line)
        if m:
            frames.append(Frame(float(m[1]), int(m[3], 16), bytes.fromhex(m[4])))
    return frames


def read_dump(path: Path) -> list[Frame]:
    return _parse(path.read_text().splitlines())


class Tail:
    """A growing dump read incrementally (a poll must not cost the gateway's CPU)."""

    def __init__(self, path: Path) -> None:
        self.path, self.offset, self.frames = path, 0, []

    def __call__(self) -> list[Frame]:
        with self.path.open("rb") as f:
            f.seek(self.offset)
            chunk = f.read()
        end = chunk.rfind(b"\n") + 1  # whole lines only
        self.offset += end
        self.frames += _parse(chunk[:end].decode().splitlines())
        return self.frames


def of(frames: list[Frame], ident: int, since: float = float("-inf")) -> list[Frame]:
    return [f for f in frames if f.ident == ident and f.t >= since]


def limits(frame: Frame):
    return GW.decode(frame.ident, frame.data).reading  # LimitsCommand


def all_zero(cmd) -> bool:
    """Every limit of a LimitsCommand is 0 %."""
    return not any(getattr(cmd, f.name) for f in fields(cmd) if f.name.endswith("_pct"))


def counter(frame: Frame) -> int:
    return frame.data[1] & 0x0F


def steps(frames: list[Frame]) -> list[int]:
    """Counter steps between consecutive frames (mod 16)."""
    return [(counter(b) - counter(a)) % 16 for a, b in itertools.pairwise(frames)]


def check_own_e2e(frames: list[Frame], name: str, advancing: bool = True) -> str:
    """Every frame of ours under ``name``: CRC valid; GatewayLimits' alive counter steps by
    +1 or repeats (the broadcast manager sent the frame again before the loop updated it),
    never skips one (a receiver scores that as BAD_COUNTER), and (``advancing``) does
    advance. Returns the measured steps."""
    assert frames, f"no {name} on the bus"
    bad = [f for f in frames if not GW.check_e2e(name, f.data)]
    assert bad == [], f"{len(bad)} {name} with a bad CRC: {bad[:3]}"
    if name != "GatewayLimits":
        return ""
    got = steps(frames)
    pairs = list(itertools.pairwise(frames))
    jumps = [pair for pair, s in zip(pairs, got, strict=True) if s not in (0, 1)]
    assert jumps == [], f"GatewayLimits counter skipped: {jumps[:5]}"
    assert got.count(1) > 0 or not advancing, "GatewayLimits counter never advanced"
    return f"counter +1 in {got.count(1)} of {len(got)} steps, repeated in {got.count(0)}"


def periods_ms(frames: list[Frame]) -> str:
    p = [(b.t - a.t) * 1e3 for a, b in itertools.pairwise(frames)]
    if not p:
        return "-"
    return f"median {statistics.median(p):.2f} ms, min {min(p):.2f}, max {max(p):.2f}"


def faults_of(frame: Frame) -> int | None:
    """GatewayStatus page 0's Faults bits, None for the other pages."""
    sig = GW.decode_signals("GatewayStatus", frame.data)
    return int(sig["Faults"]) if sig.get("StatusPage") == 0 else None


def stop_reason(frame: Frame) -> StopReason:
    return StopReason(int(GW.decode_signals("GatewayStop", frame.data)["StopReason"]))


def first_bit(frames: list[Frame], bit: int, since: float) -> float | None:
    """Delay from ``since`` to the first GatewayStatus with Faults bit ``bit`` set."""
    for f in of(frames, STATUS_ID, since=since):
        faults = faults_of(f)
        if faults is not None and faults >> bit & 1:
            return f.t - since
    return None


def wait_for(pred, what: str, timeout: float = GIVE_UP_S, poll: float = 0.2):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError(f"gave up after {timeout:.0f} s waiting for {what}")


def wait_on_bus(dump: Path, pred, what: str, timeout: float = GIVE_UP_S):
    """Polls the dump until ``pred(frames)`` is true; returns its value."""
    tail = Tail(dump)
    return wait_for(lambda: pred(tail()), what, timeout, poll=0.5)


def running_limits(frames: list[Frame], since: float = float("-inf")) -> list[Frame]:
    return [f for f in of(frames, LIMITS_ID, since) if limits(f).mode in RUNNING]


def settled(frames: list[Frame], since: float) -> bool:
    """GatewayLimits in NORMAL (or LIMITING), then a GatewayStatus with no fault bit: the
    gateway's start-up timeouts are over."""
    running = running_limits(frames, since)
    return bool(running) and 0 in (faults_of(f) for f in of(frames, STATUS_ID, running[0].t))


@contextmanager
def candump(tmp_path: Path, name: str = "dump.log", spec: str = "vcan0") -> Iterator[Path]:
    path = tmp_path / name
    with path.open("w") as out:
        # -r: a receive buffer for seconds of traffic, should the emulator not schedule it
        cmd = ["candump", "-L", "-r", str(8 << 20), spec]
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
    try:
        time.sleep(0.3)
        yield path
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


class Gateway:
    """``crane-gateway run --dbc <profile>`` on ``channel`` (vcan0) as its own process."""

    def __init__(
        self,
        tmp_path: Path,
        prof: Profile,
        duration_s: float | None = None,
        debug: bool = False,
        channel: str = "vcan0",
    ) -> None:
        self.log = tmp_path / "gateway.stderr"
        cmd = [str(BIN / "crane-gateway")]
        if debug:  # each decision's instant and frame count (offline_decisions)
            cmd += ["--log-level", "debug"]
        cmd += ["run", "--interface", "socketcan", "--channel"]
        cmd += [channel, "--dbc", str(prof.dbc)]
        if duration_s is not None:
            cmd += ["--duration", str(duration_s)]
        with self.log.open("w") as err:
            self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        self.pid = self.proc.pid

    def wait_started(self, dump: Path) -> None:
        """Until the service logged its start and its GatewayLimits are on the bus."""
        wait_for(
            lambda: "event=start" in self.log.read_text() or self.proc.poll() is not None,
            "the gateway's start",
            START_TIMEOUT_S,
        )
        assert self.proc.poll() is None, self.log.read_text()
        wait_on_bus(dump, lambda fs: of(fs, LIMITS_ID), "the gateway's GatewayLimits")

    def cpu_s(self) -> float:
        fields = Path(f"/proc/{self.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime + stime

    def stop(self, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)

    def spoofed(self) -> set[str]:
        """The messages of ours on which the gateway latched SPOOFED_TX."""
        return set(re.findall(r'detail="(\w+) SPOOFED_TX"', self.log.read_text()))

    def own_spoof(self) -> bool:
        """The gateway latched SPOOFED_TX although nobody else sent under its IDs."""
        return "SPOOFED_TX" in self.log.read_text()

    def shutdown_frames(self) -> int | None:
        m = re.search(r"event=shutdown .*frames=(\d+)", self.log.read_text())
        return int(m[1]) if m else None


def _stopped(gw: Gateway) -> None:
    """Stopped, if it still runs (and continued first, should a test have stopped it)."""
    if gw.proc.poll() is None:
        os.kill(gw.pid, signal.SIGCONT)
        gw.stop()


@contextmanager
def gateway(tmp_path: Path, dump: Path, prof: Profile, debug: bool = False) -> Iterator[Gateway]:
    gw = Gateway(tmp_path, prof, debug=debug)
    try:
        gw.wait_started(dump)
        yield gw
    finally:
        _stopped(gw)


def bench(scenario: Path, prof: Profile, max_s: float) -> subprocess.Popen:
    cmd = [str(BIN / "crane-gateway"), "bench", str(scenario), "--interface", "socketcan"]
    cmd += ["--channel", "vcan0", "--dbc", str(prof.dbc), "--json", "--max-s", str(max_s)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def bench_result(proc: subprocess.Popen, timeout: float) -> dict:
    out, err = proc.communicate(timeout=timeout)
    assert out.strip(), f"bench printed nothing (exit {proc.returncode}): {err}"
    return json.loads(out.strip().splitlines()[-1])


def player_cmd(tool: str, prof: Profile, channel: str = "vcan0") -> list[str]:
    """``canplayer`` or ``crane-gateway replay`` of the stretched session onto ``channel``."""
    if tool == "canplayer":  # the session was recorded on vcan0
        return ["canplayer", "-I", str(prof.open_loop), f"{channel}=vcan0"]
    cmd = [str(BIN / "crane-gateway"), "replay", str(prof.open_loop)]
    return [*cmd, "--interface", "socketcan", "--channel", channel]


def player(prof: Profile) -> subprocess.Popen:
    """canplayer of the stretched session: valid sensor traffic at the profile's rate."""
    return subprocess.Popen(player_cmd("canplayer", prof))


SAFE_MOVE = """\
name = "short safe move"
payload_kg = 560.0

[initial]
slew = 135.0
inner = 112.0
outer = 139.8
telescope = 2.4

[[move]]
joint = "outer"
delta = 3.0
"""


# --- 1. the gateway process against the bench nodes (another process) --------------------------


def _bench_frames(frames: list[Frame], t0: float, result: dict) -> str:
    lim = of(frames, LIMITS_ID, since=t0)
    e2e = check_own_e2e(lim, "GatewayLimits")
    check_own_e2e(of(frames, STATUS_ID, since=t0), "GatewayStatus")
    if of(frames, STOP_ID, since=t0):
        check_own_e2e(of(frames, STOP_ID, since=t0), "GatewayStop")
    valve = of(frames, VALVE_ID, since=t0)
    assert valve, "no ValveStatus from the bench on the bus"
    assert all(GW.check_e2e("ValveStatus", f.data) for f in valve)
    return (
        f"bench sent {result['frames_sent']} frames, got {result['frames_received']}, worst "
        f"lateness {result['worst_late_s']:.3f} s; GatewayLimits {len(lim)}, {e2e}, period "
        f"{periods_ms(lim)}"
    )


def test_bench_normal_session_passes_without_a_stop(tmp_path, prof):
    """A safe move: the bench's verdict PASS, the task done, no stop between the gateway's
    first NORMAL decision and its final SHUTDOWN."""
    scenario = tmp_path / "safe.toml"
    scenario.write_text(SAFE_MOVE)
    with candump(tmp_path) as dump, gateway(tmp_path, dump, prof) as gw:
        t0 = time.time()
        result = bench_result(bench(scenario, prof, max_s=60), timeout=240)
        code = gw.stop()
    frames = read_dump(dump)
    print(f"\nMEASURED bench normal (N={prof.n}): {json.dumps(result)}")
    print(f"MEASURED bench normal: {_bench_frames(frames, t0, result)}")
    assert code == 0
    assert not gw.own_spoof(), "the gateway latched SPOOFED_TX on its own frames"
    assert result["verdict"] == "PASS", result
    # the bench counts stops from its own start: a FAULT one while the gateway has no
    # estimate yet (the bench's valve node may trip its watchdog before its first
    # GatewayLimits in the VM); none after the gateway ran is checked on the bus below
    assert set(result["stop_reasons"]) <= {"FAULT"}, result
    assert result["task_completed_s"] is not None, result
    assert result["wb_true_min"] >= 0
    running = running_limits(frames, since=t0)
    assert running, "the gateway never left FAULT on the bench's sensors"
    # FAULT (GatewayStop FAULT) until the first estimate; from then on no stop while the
    # bench's nodes sent (once they end, their timeouts are a FAULT until SHUTDOWN)
    last_node = max(f.t for f in frames if f.ident not in OWN_IDS)
    stops = [
        (round(f.t - running[0].t, 3), stop_reason(f).name)
        for f in of(frames, STOP_ID, since=running[0].t)
        if f.t <= last_node
    ]
    assert stops == []
    assert stop_reason(of(frames, STOP_ID)[-1]) == StopReason.SHUTDOWN


def test_bench_slew_overload_ends_in_a_stop_and_true_wb_stays_nonnegative(tmp_path, prof):
    """The slew with the wrong payload: the gateway stops it (LOOKAHEAD or WB_LIMIT) after
    it ran NORMAL, and the true Wb stays >= 0."""
    with candump(tmp_path) as dump, gateway(tmp_path, dump, prof) as gw:
        t0 = time.time()
        result = bench_result(bench(SESSIONS / "slew_overload.toml", prof, max_s=90), timeout=300)
        gw.stop()
    frames = read_dump(dump)
    print(f"\nMEASURED bench slew_overload (N={prof.n}): {json.dumps(result)}")
    print(f"MEASURED bench slew_overload: {_bench_frames(frames, t0, result)}")
    assert not gw.own_spoof(), "the gateway latched SPOOFED_TX on its own frames"
    running = running_limits(frames, since=t0)
    assert running, "the gateway never left FAULT on the bench's sensors"
    reasons = [stop_reason(f) for f in of(frames, STOP_ID, since=running[0].t)]
    assert result["stops_s"], result
    assert {StopReason.LOOKAHEAD, StopReason.WB_LIMIT} & set(reasons), reasons
    assert result["wb_true_min"] >= 0, (
        f"the true Wb fell to {result['wb_true_min']:.4f}: the gateway did not protect"
    )
    assert result["verdict"] == "PASS", result


# --- 2. can-utils as the outside peers ----------------------------------------------------------

BAD_CRC_ID = GW.frame_id("InnerBoomEncoder")
BAD_LENGTH_ID = GW.frame_id("OutriggerLoad1")
SPOOF = "051#0123456789ABCDEF"  # under our GatewayLimits ID
SPOOF_DATA = bytes.fromhex(SPOOF.split("#")[1])
BIT = {"BAD_LENGTH": 3, "BAD_CRC": 4, "SPOOFED_TX": 8}  # GatewayStatus.Faults


@pytest.fixture(scope="module")
def analyzed(prof) -> dict:
    """``analyze`` of the stretched session on the profile, through the Python API: a
    measurement beside the live decisions (the two replays share it)."""
    from gateway.crane.params import load_params
    from gateway.crane.stability import CraneModel
    from gateway.shell.analysis import analyze_log

    model = CraneModel(load_params(None))
    return analyze_log(prof.open_loop, model, codec=prof.codec).as_json()


_KV = re.compile(r'(\w+)=("(?:[^"\\]|\\.)*"|\S*)')
EVENT_KINDS = {"mode", "fault", "fault_cleared", "stop", "stop_released"}


def logfmt_records(text: str) -> list[dict[str, str]]:
    """The service's stderr, one dict per logfmt line (quotes and escapes undone)."""
    out = []
    for line in text.splitlines():
        rec = {}
        for key, value in _KV.findall(line):
            if value.startswith('"'):
                value = re.sub(r"\\(.)", r"\1", value[1:-1])
            rec[key] = value
        out.append(rec)
    return out


def offline_decisions(prof: Profile, records: list[dict[str, str]], received: list[Frame]):
    """The gateway's core in this process over the frames the live gateway received (as
    candump recorded them, the kernel's stamps), deciding at the live gateway's own
    instants with the frames it had by each (its ``event=decision`` debug lines); the
    stamps converted with the offset of the drain that took them (``event=drain``) and
    clamped as the service does (gateway/shell/service.py, ``_frame_time``). Returns the
    decisions."""
    from gateway.core.decide import GatewayCore
    from gateway.crane.params import load_params
    from gateway.crane.stability import CraneModel

    params = load_params(None)
    core = GatewayCore(CraneModel(params), prof.codec.tables, params.gateway)
    drains = [(int(r["first"]), float(r["to_ours"])) for r in records if r.get("event") == "drain"]
    firsts = [first for first, _ in drains]
    decisions, i, t_core = [], 0, float("-inf")
    for rec in records:
        if rec.get("event") != "decision":
            continue
        t_s, k = float(rec["t_s"]), int(rec["frames"])
        assert k <= len(received), f"the gateway had {k} frames, candump only {len(received)}"
        for j in range(i, k):
            f = received[j]
            t = f.t + drains[bisect.bisect_right(firsts, j) - 1][1]
            # a stamp over CLOCK_TOLERANCE_S off: the service takes its receive time (here
            # the decision's, which follows the drain at once)
            t = min(t, t_s) if abs(t - t_s) <= CLOCK_TOLERANCE_S else t_s
            t_core = max(t, t_core)
            core.receive(prof.codec.decode(f.ident, f.data, False), t_core)
        i = k
        t_core = max(t_core, t_s)
        decisions.append(core.decide(t_core))
    return decisions


def event_rows(decisions) -> list[tuple[str, str, str, str]]:
    """(kind, t_s as the service logs it, detail, mode) of every event of ``decisions``."""
    from gateway.shell.logfmt import _logfmt_value

    rows = []
    for d in decisions:
        for e in d.events:
            t = _logfmt_value(e.t_s)
            rows.append((e.kind.value, t, e.detail, d.mode.name))
    return rows


def first_replayed(frames: list[Frame], since: float) -> Frame:
    return next(f for f in frames if f.t >= since and f.ident not in OWN_IDS)


def runs(values: list) -> list:
    """The values with repeats in a row merged: the order in which they came."""
    return [v for v, _ in itertools.groupby(values)]


def not_in_order(part: list, whole: list) -> str | None:
    """None when ``part`` is a subsequence of ``whole``; else which element is not."""
    k = 0
    for n, p in enumerate(part):
        while k < len(whole) and whole[k] != p:
            k += 1
        if k == len(whole):
            return f"{n} of {len(part)}: {p} (after {part[n - 1] if n else None})"
        k += 1
    return None


#: The two players, each onto a bus of its own at the same time, a gateway on each
REPLAYERS = {"canplayer": "vcan0", "replay": "vcan1"}


def test_replayed_session_gives_the_same_decisions_live_and_offline(tmp_path, prof, analyzed):
    """The shipped session, stretched to the profile, replayed by ``canplayer`` onto vcan0
    and by ``crane-gateway replay`` onto vcan1 at the same time, a gateway running on each
    (two buses: the two runs share nothing but the machine). For each: its frames are well
    formed (CRC, counters, every status page with live values), it runs NORMAL and stops;
    and the same frames give the same decisions offline: the core over the frames it
    received (candump's record, checked complete against the gateway's own count),
    deciding at the gateway's own instants, takes every event the gateway logged, in
    order, at the same times, and every GatewayLimits the gateway sent.

    Not compared: ``analyze`` of the log. It decides on a grid of its own (from the log's
    first frame, never late), the gateway on its broadcast manager's sends whenever its
    loop gets there; a marginal event or a timeout inside a stall of the player can fall on
    one grid and not the other. Its stops are printed as a measurement."""
    runs: dict[str, tuple] = {}
    with ExitStack() as stack:
        started = []
        for tool, channel in REPLAYERS.items():
            where = tmp_path / tool
            where.mkdir()
            dump = stack.enter_context(candump(where, spec=channel))
            gw = Gateway(where, prof, debug=True, channel=channel)
            stack.callback(_stopped, gw)
            started.append((tool, channel, dump, gw))
        for _, _, dump, gw in started:  # both start at once: their imports overlap
            gw.wait_started(dump)
        t0 = time.time()
        players = {}
        for tool, channel, _, _ in started:  # output to files: a full pipe would stall one
            out = stack.enter_context((tmp_path / tool / "player.out").open("w"))
            cmd = player_cmd(tool, prof, channel)
            players[tool] = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)
        codes = {tool: p.wait() for tool, p in players.items()}  # then their output, whole
        played = {t: ((tmp_path / t / "player.out").read_text(), codes[t]) for t in codes}
        time.sleep(10 * prof.period_s("GatewayLimits"))
        for tool, _, dump, gw in started:
            runs[tool] = (dump, gw, played[tool], gw.stop())
    for tool, (dump, gw, played_, code) in runs.items():
        _check_replay(tool, prof, analyzed, dump, gw, t0, played_, code)


def _check_replay(
    tool: str,
    prof: Profile,
    analyzed: dict,
    dump: Path,
    gw: Gateway,
    t0: float,
    played: tuple[str, int],
    code: int,
) -> None:
    """The replay test's assertions and measurements for one player's run."""
    print(f"\n{tool} on {REPLAYERS[tool]}:")  # shown with a failure: whose run it was
    output, returncode = played
    assert returncode == 0, f"{tool}: {output}"
    assert code == 0
    assert not gw.own_spoof(), "the gateway latched SPOOFED_TX on its own frames"
    frames = read_dump(dump)
    received = [f for f in frames if f.ident not in OWN_IDS]
    counted = gw.shutdown_frames()
    # candump's record is what the gateway got (every player frame after its start)
    assert received and received[0].t > t0 - 1.0
    assert counted == len(received), f"gateway {counted} frames, candump {len(received)}"

    t_first = first_replayed(frames, t0).t
    lim = of(frames, LIMITS_ID, since=t_first)
    e2e = check_own_e2e(lim, "GatewayLimits")
    status = of(frames, STATUS_ID, since=t_first)
    check_own_e2e(status, "GatewayStatus")
    check_own_e2e(of(frames, STOP_ID, since=t_first), "GatewayStop")
    # every status page carries the decisions' values, not its start-up payload
    values: dict[int, set] = {0: set(), 1: set(), 2: set()}
    for f in status:
        sig = GW.decode_signals("GatewayStatus", f.data)
        page = int(sig.pop("StatusPage"))
        values[page].add(
            tuple(sorted((k, v) for k, v in sig.items() if k not in ("CRC", "Counter")))
        )
    assert all(len(v) > 1 for v in values.values()), {p: len(v) for p, v in values.items()}

    records = logfmt_records(gw.log.read_text())
    decided = offline_decisions(prof, records, received)
    live_events = [
        (r["event"], r["t_s"], r.get("detail", ""), r.get("mode", ""))
        for r in records
        if r.get("event") in EVENT_KINDS
    ]
    offline_events = event_rows(decided)
    shutdown = next(r for r in records if r.get("event") == "shutdown")
    # the gateway's events: those of its decisions, then those of its shutdown
    rest = live_events[len(offline_events) :]
    live_stops = [(t, d) for k, t, d, _ in live_events if k == "stop"]
    off_stops = [(t, d) for k, t, d, _ in offline_events if k == "stop"]
    on_bus = runs([limits(f) for f in lim])
    offline_limits = runs(
        [GW.decode(LIMITS_ID, GW.encode_output(d.limits)[0].data).reading for d in decided]
    )
    shipped = analyzed
    print(
        f"\nMEASURED {tool} (N={prof.n}): {len(received)} frames over "
        f"{received[-1].t - received[0].t:.2f} s (log {shipped['frames']} / "
        f"{shipped['duration_s']:.2f} s); {len(decided)} decisions; GatewayLimits {len(lim)}, "
        f"{e2e}, period {periods_ms(lim)}; status page values {[len(v) for v in values.values()]}"
    )
    print(f"MEASURED {tool}: the gateway's stops {live_stops}; offline at its instants {off_stops}")
    print(
        f"MEASURED {tool}: analyze of the session (its own grid, never late) "
        f"{[(round(x['t_s'], 3), x['reason']) for x in shipped['stops']]}"
    )
    assert [k for k, _, _, _ in live_events].count("stop") >= 2, live_events  # FAULT, then more
    assert live_events[: len(offline_events)] == offline_events
    assert rest and all(t == shutdown["t_s"] for _, t, _, _ in rest), rest
    assert ("stop", shutdown["t_s"], "SHUTDOWN", "STOP") in rest
    assert {d for _, d in live_stops} & {"LOOKAHEAD", "WB_LIMIT"}, live_stops
    assert any(limits(f).mode in RUNNING for f in lim), "never NORMAL on the replayed sensors"
    # what went out: each GatewayLimits one of the decisions', in their order (a decision
    # made twice before one send is overwritten unsent)
    assert not_in_order(on_bus[:-1], offline_limits) is None, not_in_order(
        on_bus[:-1], offline_limits
    )


def _burst(path: Path, ident: int, data: bytes, n: int = 8) -> Path:
    """A canplayer file: ``n`` frames 0.1 ms apart (a burst the +1/-1 score sees as one)."""
    rows = (f"({1.0 + i * 1e-4:.6f}) vcan0 {ident:03X}#{data.hex().upper()}\n" for i in range(n))
    path.write_text("".join(rows))
    return path


def _inject_three_faults(tmp_path: Path, dump: Path) -> dict[str, float]:
    """A burst of bad CRCs on an encoder, of wrong lengths on a load cell (canplayer), then
    our own GatewayLimits ID from outside (cansend), each once the gateway has answered the
    one before with its Faults bit. Returns the kernel's time of each injection."""
    good = next(f for f in read_dump(OPEN_LOOP) if f.ident == BAD_CRC_ID)
    bad_crc = _burst(tmp_path / "crc.log", BAD_CRC_ID, bytes([good.data[0] ^ 0xFF]) + good.data[1:])
    bad_len = _burst(tmp_path / "len.log", BAD_LENGTH_ID, bytes(5))  # DLC 6 in the DBC

    def is_bad_crc(f: Frame) -> bool:
        return f.ident == BAD_CRC_ID and not GW.check_e2e("InnerBoomEncoder", f.data)

    def is_bad_len(f: Frame) -> bool:
        return f.ident == BAD_LENGTH_ID and len(f.data) == 5

    def is_spoof(f: Frame) -> bool:
        return f.ident == LIMITS_ID and f.data == SPOOF_DATA

    injected: dict[str, float] = {}
    for name, cmd, is_it in (
        ("BAD_CRC", ["canplayer", "-I", str(bad_crc)], is_bad_crc),
        ("BAD_LENGTH", ["canplayer", "-I", str(bad_len)], is_bad_len),
        ("SPOOFED_TX", ["cansend", "vcan0", SPOOF], is_spoof),
    ):
        subprocess.run(cmd, check=True, timeout=30)
        t = wait_on_bus(
            dump, lambda fs, is_it=is_it: next((f.t for f in fs if is_it(f)), None), name
        )
        injected[name] = t
        wait_on_bus(
            dump,
            lambda fs, t=t, bit=BIT[name]: first_bit(fs, bit, t) is not None,
            f"Faults.{name} after the injection",
        )
    return injected


def test_injected_faults_in_normal_get_the_answers_of_the_fault_table(tmp_path, prof):
    """With the stretched session replayed for valid sensor traffic, once the gateway runs
    NORMAL: bad CRCs on an encoder, wrong lengths on a load cell, our own GatewayLimits ID
    from outside (cansend), and the answers on the bus: GatewayStatus.Faults bits,
    GatewayStop FAULT, and from the spoof on, FAULT with all limits 0, latched."""
    with candump(tmp_path) as dump, gateway(tmp_path, dump, prof) as gw:
        t0 = time.time()
        play = player(prof)
        try:
            wait_on_bus(dump, lambda fs: settled(fs, t0), "NORMAL and no fault")
            injected = _inject_three_faults(tmp_path, dump)
            time.sleep(10 * prof.period_s("GatewayLimits"))
        finally:
            play.kill()
            play.wait()
        gw.stop()
    frames = read_dump(dump)
    t_first = first_replayed(frames, t0).t
    t_crc, t_spoof = injected["BAD_CRC"], injected["SPOOFED_TX"]

    def first_stop(since: float) -> float | None:
        for f in of(frames, STOP_ID, since=since):
            if stop_reason(f) == StopReason.FAULT:
                return f.t - since
        return None

    ours = [f for f in of(frames, LIMITS_ID, since=t_first) if f.data != SPOOF_DATA]
    e2e = check_own_e2e(ours, "GatewayLimits")
    check_own_e2e(of(frames, STATUS_ID, since=t_first), "GatewayStatus")
    normal = [f.t - t_first for f in ours if limits(f).mode in RUNNING]
    before = [f for f in ours if f.t < t_crc]
    pages0 = [faults_of(f) for f in of(frames, STATUS_ID, since=t_first) if f.t < t_crc]
    clean = [b for b in pages0 if b is not None]
    bits = {name: first_bit(frames, BIT[name], injected[name]) for name in BIT}
    stop_crc, stop_spoof = first_stop(t_crc), first_stop(t_spoof)
    zeroed = [f for f in ours if f.t >= t_spoof and limits(f).mode == Mode.FAULT]
    zero_spoof = next((f.t - t_spoof for f in zeroed if all_zero(limits(f))), None)
    print(
        f"\nMEASURED faults (N={prof.n}): NORMAL/LIMITING {normal[0] if normal else None} s "
        f"after the first replayed frame; GatewayLimits {e2e}; Faults bits after the "
        f"injections {bits} s; GatewayStop FAULT {stop_crc} s after the bad CRCs, "
        f"{stop_spoof} s after the spoof; FAULT with all limits 0 {zero_spoof} s after it"
    )
    assert normal, "the gateway never left FAULT on the replayed sensors"
    assert before and limits(before[-1]).mode in RUNNING
    assert clean and clean[-1] == 0, f"Faults {clean[-1]:#x} before the first injection"
    assert all(delay is not None for delay in bits.values()), bits
    assert stop_crc is not None, "no GatewayStop FAULT after the bad CRCs"
    assert stop_spoof is not None, "no GatewayStop FAULT after the spoof"
    assert zero_spoof is not None
    # the spoof latches: every later GatewayLimits of ours is FAULT with all limits 0 (the
    # final SHUTDOWN decision is STOP, all 0)
    later = [f for f in ours if f.t >= t_spoof + zero_spoof]
    assert later and all(
        limits(f).mode in (Mode.FAULT, Mode.STOP) and all_zero(limits(f)) for f in later
    )
    assert gw.spoofed() == {"GatewayLimits"}, "SPOOFED_TX on a frame of ours nobody spoofed"


def test_gateway_frames_on_candump_and_injected_faults_without_sensors(tmp_path, prof):
    """No sensor traffic, so the gateway stays in FAULT, all limits 0: its frames as candump
    records them decode with the DBC, CRC valid, counter never skipping, every status page;
    then a burst of bad CRCs on an encoder, of wrong lengths on a load cell (canplayer) and
    our GatewayLimits ID from outside (cansend) raise GatewayStatus.Faults BAD_CRC,
    BAD_LENGTH and SPOOFED_TX."""
    with candump(tmp_path) as dump, gateway(tmp_path, dump, prof) as gw:
        t0 = time.time()
        # a few GatewayStatus rounds (3 pages) before the first injection
        wait_on_bus(dump, lambda fs: len(of(fs, STATUS_ID, since=t0)) >= 9, "GatewayStatus")
        injected = _inject_three_faults(tmp_path, dump)
        time.sleep(10 * prof.period_s("GatewayLimits"))
        code = gw.stop()
    assert code == 0
    frames = read_dump(dump)
    t_crc, t_spoof = injected["BAD_CRC"], injected["SPOOFED_TX"]
    lim = [f for f in of(frames, LIMITS_ID, since=t0) if f.t < t_crc]
    status = [f for f in of(frames, STATUS_ID, since=t0) if f.t < t_crc]
    pages = [int(GW.decode_signals("GatewayStatus", f.data)["StatusPage"]) for f in status]
    e2e = check_own_e2e(lim, "GatewayLimits")
    check_own_e2e(status, "GatewayStatus")
    bits = {name: first_bit(frames, BIT[name], injected[name]) for name in BIT}
    before = [b for b in (faults_of(f) for f in status) if b is not None]
    print(
        f"\nMEASURED candump (N={prof.n}): {len(lim)} GatewayLimits before the first "
        f"injection, {e2e}, period {periods_ms(lim)}; {len(status)} GatewayStatus, period "
        f"{periods_ms(status)}, pages {dict((p, pages.count(p)) for p in sorted(set(pages)))}"
    )
    print(
        f"MEASURED injections (FAULT mode): Faults before {before[-1] if before else None}; "
        f"bits after the injections {bits} s"
    )
    assert all(limits(f).mode == Mode.FAULT and all_zero(limits(f)) for f in lim)
    assert set(pages) == {0, 1, 2}
    assert before and not before[-1] & (1 << 3 | 1 << 4 | 1 << 8), before
    assert gw.spoofed() == {"GatewayLimits"}, "SPOOFED_TX on a frame of ours nobody spoofed"
    assert all(delay is not None for delay in bits.values()), bits
    after = [f for f in of(frames, LIMITS_ID, since=t_spoof) if f.data != SPOOF_DATA]
    # FAULT with all limits 0 from then on (STOP, all 0, is the final SHUTDOWN decision)
    assert after and all(
        limits(f).mode in (Mode.FAULT, Mode.STOP) and all_zero(limits(f)) for f in after
    )
    stops = [stop_reason(f) for f in of(frames, STOP_ID, since=t_spoof)]
    assert stops and set(stops) <= {StopReason.FAULT, StopReason.SHUTDOWN}
    # a receiver must never see our counter skip one (it scores that as BAD_COUNTER): the
    # service waits for the echo of a late send (ECHOED_FOR_S) instead of guessing
    check_own_e2e([f for f in of(frames, LIMITS_ID) if f.data != SPOOF_DATA], "GatewayLimits")


# --- 3. a stalled or killed gateway: the kernel's BCM and the valve's watchdog ------------------


class LiveValve:
    """The valve-controller model (firmware_model.valves) on the profile as a receiver on its
    own python-can SocketCAN bus in a thread, on the kernel's receive timestamps (candump's
    clock); its watchdog transitions are kept with the model time at which they happened and
    the wall-clock time at which the thread got there."""

    def __init__(self, prof: Profile) -> None:
        import can
        from vcanvm import profile

        self.bus = can.Bus(
            interface="socketcan",
            channel="vcan0",
            can_filters=[{"can_id": i, "can_mask": 0x7FF} for i in (LIMITS_ID, STOP_ID)],
        )
        self.valve = ValveController(profile.load_codec(prof.dbc))
        self.t0 = time.time()
        self.events: list[tuple[float, str]] = []  # (wall clock, "OLD->NEW")
        self.noticed: list[float] = []  # when the thread got there
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        valve, seen = self.valve, 0
        while not self._stop:
            now = time.time() - self.t0
            wait = max(0.0, min(0.05, valve.next_due_s() - now))
            msg = self.bus.recv(wait)
            # the model's clock: the kernel's receive time of each frame (so that the
            # thread's own lag does not shift it), the wall clock between frames
            t = (msg.timestamp if msg is not None else time.time()) - self.t0
            while valve.next_due_s() <= t:
                valve.step(valve.next_due_s())
            if msg is not None:
                valve.on_frame(RawFrame(msg.arbitration_id, bytes(msg.data), False), t)
            for te, e in valve.events[seen:]:
                self.events.append((te + self.t0, e))
                self.noticed.append(time.time())
            seen = len(valve.events)

    def has(self, suffix: str) -> bool:
        return any(e.endswith(suffix) for _, e in list(self.events))

    def close(self) -> None:
        self._stop = True
        self._thread.join(5)
        self.bus.shutdown()


@pytest.mark.parametrize("sig", [signal.SIGSTOP, signal.SIGKILL], ids=["SIGSTOP", "SIGKILL"])
def test_stalled_or_killed_gateway_the_valve_watchdog_stops_the_crane(tmp_path, prof, sig):
    """No sensors: the gateway is in FAULT with all limits 0, which are still valid
    GatewayLimits for the valve, whose watchdog is ACTIVE on them until the gateway stalls
    (the kernel's BCM repeats its last frame, counter frozen) or dies (its BCM tasks go with
    its socket); then the watchdog trips, 5 GatewayLimits cycles of the profile after the
    last valid frame on the kernel's clock, and every valve is commanded 0."""
    limits_s = prof.period_s("GatewayLimits")
    with candump(tmp_path) as dump, gateway(tmp_path, dump, prof) as gw:
        valve = LiveValve(prof)
        try:
            # the gateway's start-up FAULT stop (GatewayStop frames: the valve STOPPED)
            # released, the valve ACTIVE on its limits alone
            wait_for(lambda: valve.has("STOPPED->ACTIVE"), "the valve's watchdog ACTIVE")
            time.sleep(10 * limits_s)  # ACTIVE for a while on advancing counters
            t_sig = time.time()
            os.kill(gw.pid, sig)
            if sig == signal.SIGKILL:
                gw.proc.wait(30)
                t_dead = time.time()  # the process and its socket (its BCM tasks) are gone
            wait_for(lambda: valve.valve.watchdog is WatchdogState.TRIPPED, "the valve's trip")
            time.sleep(10 * limits_s)  # what the BCM sends (or not) after the trip
        finally:
            valve.close()
        gw.kill()
    watchdog_s = valve.valve.watchdog_timeout_s
    frames = read_dump(dump)
    lim = of(frames, LIMITS_ID)
    check_own_e2e(lim, "GatewayLimits")
    last_update = max(b.t for a, b in itertools.pairwise(lim) if counter(a) != counter(b))
    active = [t for t, e in valve.events if e == "STOPPED->ACTIVE" and t < t_sig]
    early = [t for t, e in valve.events if e.endswith("->TRIPPED") and active[0] < t < t_sig]
    trips = [t for t, e in valve.events if e.endswith("->TRIPPED") and t >= last_update]
    assert active, f"the valve never became ACTIVE before the signal: {valve.events}"
    assert trips, f"the valve's watchdog did not trip: {valve.events}"
    trip = trips[0]
    noticed = valve.noticed[[t for t, _ in valve.events].index(trip)]
    if sig == signal.SIGSTOP:
        frozen = [f for f in lim if f.t > last_update]
        print(
            f"\nMEASURED SIGSTOP (N={prof.n}): last counter change {last_update - t_sig:+.3f} "
            f"s from the signal; then {len(frozen)} GatewayLimits with the counter frozen at "
            f"{counter(frozen[0]) if frozen else None} ({len({f.data for f in frozen})} "
            f"distinct payload) over {frozen[-1].t - frozen[0].t if frozen else 0:.2f} s; BCM "
            f"period {periods_ms(frozen)} (profile {limits_s * 1e3:.0f} ms)"
        )
        # the kernel goes on sending the one frame, counter and all, past the trip: the
        # watchdog trips on the frozen counter, not on silence
        assert len({f.data for f in frozen}) == 1
        assert any(f.t > trip for f in frozen)
    else:
        late = [f for f in frames if f.t > t_dead and f.ident in OWN_IDS]
        print(
            f"\nMEASURED SIGKILL (N={prof.n}): last GatewayLimits {lim[-1].t - t_sig:+.3f} s "
            f"from the signal, process reaped {t_dead - t_sig:+.3f} s, last counter change "
            f"{last_update - t_sig:+.3f} s; {len(late)} frames of ours after it was reaped"
        )
        assert late == []  # the BCM tasks went with the socket
    print(
        f"MEASURED {signal.Signals(sig).name}: live valve model TRIPPED (all valves "
        f"commanded 0) {(trip - last_update) * 1e3:.1f} ms after the last valid "
        f"GatewayLimits on the kernel's clock (watchdog {watchdog_s * 1e3:.0f} ms; "
        f"{(trip - t_sig) * 1e3:.1f} ms after the signal; the receiver thread got there "
        f"{(noticed - trip) * 1e3:.0f} ms later); trips before the signal: {len(early)}; "
        f"events {[(round(t - t_sig, 3), e) for t, e in valve.events]}"
    )
    assert watchdog_s == pytest.approx(5 * limits_s)
    assert valve.valve.commanded == (0.0, 0.0, 0.0, 0.0)
    # the model's watchdog runs on the kernel's timestamps: it trips one watchdog time after
    # the last valid frame, whatever the thread's lag (the same skb time as candump's)
    assert trip - last_update == pytest.approx(watchdog_s, abs=0.002)


# --- 4. kernel receive filters: unrelated traffic does not reach the gateway -------------------


def test_unrelated_traffic_at_full_rate_is_dropped_by_the_kernel(tmp_path, prof):
    """The gateway in NORMAL on the replayed session while ``cangen`` floods vcan0 with an
    ID of nobody's as fast as it can: the kernel's receive filters keep the flood out (the
    gateway handed its core exactly the session's frames), and the gateway stays NORMAL
    with its frames' E2E intact."""

    def tx_packets() -> int:
        return int(Path("/sys/class/net/vcan0/statistics/tx_packets").read_text())

    window = 40 * prof.period_s("GatewayLimits")  # decisions under the flood
    # candump records everything but the flood (its own kernel filter: ID 0x7FF inverted)
    with candump(tmp_path, spec="vcan0,7FF~7FF") as dump:
        gw = Gateway(tmp_path, prof)
        try:
            gw.wait_started(dump)
            t0 = time.time()
            play = player(prof)
            try:
                wait_on_bus(dump, lambda fs: settled(fs, t0), "NORMAL and no fault")
                c0, p0, t_on = gw.cpu_s(), tx_packets(), time.time()
                flood = subprocess.Popen(
                    ["cangen", "vcan0", "-g", "0", "-I", "7FF", "-L", "8"],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
                try:
                    time.sleep(window)
                finally:
                    flood.terminate()
                    flood.wait()
                c1, p1, t_off = gw.cpu_s(), tx_packets(), time.time()
                time.sleep(10 * prof.period_s("GatewayLimits"))
            finally:
                play.kill()
                play.wait()
            time.sleep(5 * prof.period_s("GatewayLimits"))
        finally:
            code = gw.stop()
    frames = read_dump(dump)
    counted = gw.shutdown_frames()
    sensors = [f for f in frames if f.ident not in OWN_IDS]
    during = [f for f in frames if t_on <= f.t <= t_off]
    lim = of(during, LIMITS_ID)
    # advancing not required: in the VM the flood's emulated CPU can starve the gateway's
    # loop for the whole window (its counter then repeats: the valve would stop the crane)
    e2e = check_own_e2e(lim, "GatewayLimits", advancing=False)
    check_own_e2e(of(during, STATUS_ID), "GatewayStatus")
    flooded = (p1 - p0) - len(during)  # vcan0's tx count less everything else on it
    print(
        f"\nMEASURED filters (N={prof.n}): cangen -I 7FF sent ~{flooded:,} frames in "
        f"{t_off - t_on:.2f} s (~{flooded / (t_off - t_on):,.0f}/s) beside "
        f"{len([f for f in during if f.ident not in OWN_IDS])} sensor frames; the gateway "
        f"handed its core {counted} frames, the session's on the bus {len(sensors)}; its "
        f"CPU {(c1 - c0) / (t_off - t_on):.1%} of a CPU under the flood; GatewayLimits "
        f"{len(lim)}, {e2e}, period {periods_ms(lim)}"
    )
    assert code == 0
    assert flooded > len(during), "the flood was not on the bus"
    assert not gw.own_spoof(), "the gateway latched SPOOFED_TX on its own frames"
    # the core got the session's frames, every one, and not one of the flood's
    assert counted == len(sensors)
    # NORMAL (or LIMITING) all through the flood, no stop, no fault
    assert lim and all(limits(f).mode in RUNNING for f in lim)
    assert of(during, STOP_ID) == []
    pages0 = [faults_of(f) for f in of(during, STATUS_ID)]
    assert [b for b in pages0 if b is not None and b != 0] == []
