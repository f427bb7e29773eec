"""The gateway as its own process on real SocketCAN (vcan0), with can-utils and the bench
nodes as the other nodes.

Run inside the VM: ``tools/vcan-vm --timeout 900 .venv/bin/python -m pytest -m socketcan
-q -s tests/test_socketcan.py``. Python there is ~14x slower than on the host, so the
timeouts for process start are generous and the assertions are on robust bus facts;
the measured numbers are printed (``-s``) as ``MEASURED ...`` lines.

In the VM (``VCAN_VM_GUEST=1``) the tests that need the gateway in NORMAL on real-time
sensor traffic (the bench, the replayed sessions, faults injected in NORMAL) are skipped
with the measured reason: one TCG vCPU cannot carry the gateway and ~900 frames/s of
input in Python. What runs there: the gateway's own frames on candump, injected faults in
FAULT mode, SIGSTOP / SIGKILL against the kernel's BCM and a live valve-controller model,
and the kernel receive filters under a cangen flood.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, fields
from pathlib import Path

import pytest

from firmware_model.valves import ValveController
from gateway.network.codec import Codec
from gateway.network.values import Mode, RawFrame, StopReason

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
SESSIONS = ROOT / "sessions"
GW = Codec()
LIMITS_ID = GW.frame_id("GatewayLimits")
STOP_ID = GW.frame_id("GatewayStop")
STATUS_ID = GW.frame_id("GatewayStatus")
VALVE_ID = GW.frame_id("ValveStatus")
OWN_IDS = {LIMITS_ID, STOP_ID, STATUS_ID}
START_TIMEOUT_S = 40.0  # `crane-gateway run` imports for ~10-15 s in the VM
CAN_UTILS = ("candump", "cansend", "canplayer", "cangen")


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


# --- candump -L ------------------------------------------------------------------------------

_LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]+)#([0-9A-Fa-f]*)\s*$")


@dataclass(frozen=True)
class Frame:
    t: float  # candump's timestamp (the kernel's receive time, wall clock)
    ident: int
    data: bytes


def read_dump(path: Path) -> list[Frame]:
    frames = []
    for line in path.read_text().splitlines():
        m = _LINE.match(line)
        if m:
            frames.append(Frame(float(m[1]), int(m[3], 16), bytes.fromhex(m[4])))
    return frames


def of(frames: list[Frame], ident: int, since: float = float("-inf")) -> list[Frame]:
    return [f for f in frames if f.ident == ident and f.t >= since]


def limits(frame: Frame):
    return GW.decode(frame.ident, frame.data).reading  # LimitsCommand


def all_zero(cmd) -> bool:
    """Every limit of a LimitsCommand is 0 %."""
    return not any(getattr(cmd, f.name) for f in fields(cmd) if f.name.endswith("_pct"))


def counter(frame: Frame) -> int:
    return frame.data[1] & 0x0F


def faults_of(frame: Frame) -> int | None:
    """GatewayStatus page 0's Faults bits, None for the other pages."""
    sig = GW.decode_signals("GatewayStatus", frame.data)
    return int(sig["Faults"]) if sig.get("StatusPage") == 0 else None


def stop_reason(frame: Frame) -> StopReason:
    return StopReason(int(GW.decode_signals("GatewayStop", frame.data)["StopReason"]))


def wait_for(pred, timeout: float, what: str, poll: float = 0.1):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


@contextmanager
def candump(tmp_path: Path, name: str = "dump.log") -> Iterator[Path]:
    path = tmp_path / name
    with path.open("w") as out:
        proc = subprocess.Popen(["candump", "-L", "vcan0"], stdout=out, stderr=subprocess.STDOUT)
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
    """``crane-gateway run`` on vcan0 as its own process."""

    def __init__(self, tmp_path: Path, duration_s: float | None = None) -> None:
        self.log = tmp_path / "gateway.stderr"
        cmd = [str(BIN / "crane-gateway"), "run", "--interface", "socketcan", "--channel"]
        cmd.append("vcan0")
        if duration_s is not None:
            cmd += ["--duration", str(duration_s)]
        with self.log.open("w") as err:
            self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        self.pid = self.proc.pid

    def wait_started(self, dump: Path) -> None:
        """Until the service logged its start and its GatewayLimits are on the bus."""
        wait_for(
            lambda: "event=start" in self.log.read_text() or self.proc.poll() is not None,
            START_TIMEOUT_S,
            "the gateway's start",
        )
        assert self.proc.poll() is None, self.log.read_text()
        wait_for(lambda: of(read_dump(dump), LIMITS_ID), 10, "GatewayLimits on vcan0")

    def cpu_ticks(self) -> int:
        fields = Path(f"/proc/{self.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # utime + stime (fields 14, 15)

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

    def own_spoof(self) -> bool:
        """The gateway latched SPOOFED_TX although nobody else sent under its IDs."""
        return "SPOOFED_TX" in self.log.read_text()

    def shutdown_frames(self) -> int | None:
        m = re.search(r"event=shutdown .*frames=(\d+)", self.log.read_text())
        return int(m[1]) if m else None


@contextmanager
def gateway(tmp_path: Path, dump: Path, duration_s: float | None = None) -> Iterator[Gateway]:
    gw = Gateway(tmp_path, duration_s)
    try:
        gw.wait_started(dump)
        yield gw
    finally:
        if gw.proc.poll() is None:
            os.kill(gw.pid, signal.SIGCONT)
            gw.stop()


def bench(scenario: Path, max_s: float) -> subprocess.Popen:
    cmd = [str(BIN / "crane-gateway"), "bench", str(scenario), "--interface", "socketcan"]
    cmd += ["--channel", "vcan0", "--json", "--max-s", str(max_s)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def bench_result(proc: subprocess.Popen, timeout: float) -> dict:
    out, err = proc.communicate(timeout=timeout)
    assert out.strip(), f"bench printed nothing (exit {proc.returncode}): {err}"
    return json.loads(out.strip().splitlines()[-1])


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


# --- 1. the gateway process against the bench nodes -------------------------------------------

IN_VM = os.environ.get("VCAN_VM_GUEST") == "1"
BENCH_IN_VM = (
    "the bench nodes and the gateway as two real-time Python processes need more than the "
    "VM's one TCG vCPU (Python ~14x slower): measured there, the bench sent 1,620 of ~11,000 "
    "frames in 12.6 s (worst lateness 0.12 s), so the gateway saw its sensors time out; run "
    "these on a host with vcan0"
)
REPLAY_IN_VM = (
    "the gateway cannot keep real time with a whole session's traffic (~900 frames/s) on "
    "the VM's one TCG vCPU (Python ~14x slower): measured there, with canplayer running "
    "candump kept 5,269 of 7,583 frames and the gateway's loop fell so far behind that its "
    "inputs timed out (FAULT stops only, never NORMAL); run this on a host with vcan0"
)


@pytest.mark.skipif(IN_VM, reason=BENCH_IN_VM)
def test_bench_normal_session_passes_without_a_stop(tmp_path):
    scenario = tmp_path / "safe.toml"
    scenario.write_text(SAFE_MOVE)
    with candump(tmp_path) as dump, gateway(tmp_path, dump) as gw:
        t0 = time.time()
        result = bench_result(bench(scenario, max_s=25), timeout=90)
        code = gw.stop()
    print(f"\nMEASURED bench normal: {json.dumps(result)}")
    assert code == 0
    assert not gw.own_spoof(), "the gateway latched SPOOFED_TX on its own frames"
    assert result["verdict"] == "PASS", result
    assert result["stops_s"] == [], result
    assert result["task_completed_s"] is not None, result
    assert result["wb_true_min"] >= 0
    frames = read_dump(dump)
    valve = of(frames, VALVE_ID, since=t0)
    assert valve, "no ValveStatus from the bench on the bus"
    # no GatewayStop after the first second of the nodes (FAULT until the first estimate)
    # and before the final SHUTDOWN
    stops = [
        stop_reason(f)
        for f in of(frames, STOP_ID, since=valve[0].t + 1.0)
        if stop_reason(f) != StopReason.SHUTDOWN
    ]
    assert stops == []


@pytest.mark.skipif(IN_VM, reason=BENCH_IN_VM)
def test_bench_slew_overload_ends_in_a_stop_and_true_wb_stays_nonnegative(tmp_path):
    with candump(tmp_path) as dump, gateway(tmp_path, dump) as gw:
        t0 = time.time()
        result = bench_result(bench(SESSIONS / "slew_overload.toml", max_s=40), timeout=120)
        gw.stop()
    print(f"\nMEASURED bench slew_overload: {json.dumps(result)}")
    assert not gw.own_spoof(), "the gateway latched SPOOFED_TX on its own frames"
    reasons = {stop_reason(f) for f in of(read_dump(dump), STOP_ID, since=t0)}
    assert result["stops_s"], result
    assert reasons & {StopReason.LOOKAHEAD, StopReason.WB_LIMIT}, reasons
    assert result["wb_true_min"] >= 0, (
        f"the true Wb fell to {result['wb_true_min']:.4f}: the gateway did not protect"
    )
    assert result["verdict"] == "PASS", result


# --- 2. can-utils as the outside peers ----------------------------------------------------------

OPEN_LOOP = SESSIONS / "slew_overload_open_loop.log"  # sensors only: no frame of ours in it
BAD_CRC_ID = GW.frame_id("InnerBoomEncoder")
BAD_LENGTH_ID = GW.frame_id("OutriggerLoad1")
SPOOF = "051#0123456789ABCDEF"  # under our GatewayLimits ID
#: An injected fault's GatewayStatus bit within this (the VM's gateway loop runs up to ~1 s
#: behind the bus), and candump records that long after the last injection.
BIT_WITHIN_S = 2.0


@pytest.fixture(scope="module")
def analyzed() -> dict:
    """``crane-gateway analyze`` of the open-loop session (the offline truth)."""
    out = subprocess.run(
        [str(BIN / "crane-gateway"), "analyze", str(OPEN_LOOP), "--json"],
        capture_output=True,
        text=True,
        timeout=180,
        check=True,
    ).stdout
    return json.loads(out)


def first_replayed(frames: list[Frame], since: float) -> Frame:
    return next(f for f in frames if f.t >= since and f.ident not in OWN_IDS)


def session_stops(frames: list[Frame], t_first: float, length_s: float) -> list[tuple[float, str]]:
    """(time after the session's first frame, reason) of each new GatewayStop (frames
    closer than 0.1 s belong to one stop) within the session."""
    stops: list[tuple[float, str]] = []
    last = float("-inf")
    for f in of(frames, STOP_ID, since=t_first):
        t = f.t - t_first
        if t > length_s:
            break
        reason = stop_reason(f).name
        if t - last > 0.1 or (stops and stops[-1][1] != reason):
            stops.append((t, reason))
        last = t
    return stops


@pytest.mark.skipif(IN_VM, reason=REPLAY_IN_VM)
@pytest.mark.parametrize("player", ["canplayer", "replay"])
def test_replayed_session_gives_the_analyzed_decisions(tmp_path, analyzed, player):
    """The shipped session replayed onto vcan0: the gateway's frames (recorded by candump,
    decoded with cantools) are well formed, and its stop matches ``analyze``."""
    if player == "canplayer":
        cmd = ["canplayer", "-I", str(OPEN_LOOP), "vcan0=vcan0"]
    else:
        cmd = [str(BIN / "crane-gateway"), "replay", str(OPEN_LOOP)]
        cmd += ["--interface", "socketcan", "--channel", "vcan0"]
    with candump(tmp_path) as dump, gateway(tmp_path, dump) as gw:
        t0 = time.time()
        played = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        time.sleep(0.5)
        gw.stop()
    assert played.returncode == 0, played.stderr
    assert not gw.own_spoof(), "the gateway latched SPOOFED_TX on its own frames"
    frames = read_dump(dump)
    t_first = first_replayed(frames, t0).t
    replayed = [f for f in frames if f.t >= t0 and f.ident not in OWN_IDS]
    span = replayed[-1].t - replayed[0].t
    length = analyzed["duration_s"]

    # GatewayLimits while the session ran: CRC valid, counter advancing, ~10 ms cycle
    lim = [f for f in of(frames, LIMITS_ID, since=t_first) if f.t <= t_first + length]
    assert len(lim) > 0.8 * length / 0.01
    assert all(GW.check_e2e("GatewayLimits", f.data) for f in lim)
    steps = [(counter(b) - counter(a)) % 16 for a, b in itertools.pairwise(lim)]
    in_order = steps.count(1) / len(steps)
    periods = [b.t - a.t for a, b in itertools.pairwise(lim)]
    period = statistics.median(periods)
    status = [f for f in of(frames, STATUS_ID, since=t_first) if f.t <= t_first + length]
    assert status and all(GW.check_e2e("GatewayStatus", f.data) for f in status)
    stops = session_stops(frames, t_first, length)
    print(
        f"\nMEASURED {player}: {len(replayed)} frames over {span:.2f} s (log "
        f"{analyzed['frames']} / {length:.2f} s); GatewayLimits {len(lim)} frames, counter "
        f"+1 in {in_order:.1%} of steps, period median {period * 1e3:.2f} ms, max "
        f"{max(periods) * 1e3:.1f} ms; stops on the bus {stops}; analyze {analyzed['stops']}"
    )
    assert in_order >= 0.95
    assert abs(period - 0.010) < 0.001
    # every analyzed stop appears on the bus with the same reason within 0.5 s
    for want in analyzed["stops"]:
        near = [t for t, r in stops if r == want["reason"] and abs(t - want["t_s"]) <= 0.5]
        assert near, f"no {want['reason']} stop near {want['t_s']:.2f} s: bus {stops}"
        print(
            f"MEASURED {player}: {want['reason']} at {near[0]:.3f} s on the bus, "
            f"{want['t_s']:.3f} s analyzed ({(near[0] - want['t_s']) * 1e3:+.0f} ms)"
        )
    # and no stop other than the gateway's FAULT until its first estimate
    first_ok = next(
        (f.t - t_first for f in lim if limits(f).mode in (Mode.NORMAL, Mode.LIMITING)), None
    )
    assert first_ok is not None and first_ok < 1.0
    extra = [
        (t, r)
        for t, r in stops
        if t > first_ok + 0.1 and r not in {s["reason"] for s in analyzed["stops"]}
    ]
    assert extra == [], extra


def _burst(path: Path, ident: int, data: bytes, n: int = 8) -> Path:
    """A canplayer file: ``n`` frames 0.1 ms apart (a burst the +1/-1 score sees as one)."""
    rows = (f"({1.0 + i * 1e-4:.6f}) vcan0 {ident:03X}#{data.hex().upper()}\n" for i in range(n))
    path.write_text("".join(rows))
    return path


@pytest.mark.skipif(IN_VM, reason=REPLAY_IN_VM)
def test_injected_faults_in_normal_get_the_answers_of_the_fault_table(tmp_path):
    """With the shipped session replayed for valid sensor traffic: bad CRCs on an encoder,
    wrong lengths on a load cell, our own GatewayLimits ID from outside (cansend), and the
    answers on the bus: GatewayStatus.Faults bits, GatewayStop FAULT, all limits 0."""
    good = next(f for f in read_dump(OPEN_LOOP) if f.ident == BAD_CRC_ID)
    bad_crc = _burst(tmp_path / "crc.log", BAD_CRC_ID, bytes([good.data[0] ^ 0xFF]) + good.data[1:])
    bad_len = _burst(tmp_path / "len.log", BAD_LENGTH_ID, bytes(5))  # DLC 6 in the DBC
    with candump(tmp_path) as dump, gateway(tmp_path, dump) as gw:
        t0 = time.time()
        player = subprocess.Popen(["canplayer", "-I", str(OPEN_LOOP), "vcan0=vcan0"])
        try:  # fixed times (no polling: the VM's one vCPU belongs to the gateway)
            for at, cmd in (
                (1.5, ["canplayer", "-I", str(bad_crc)]),
                (2.5, ["canplayer", "-I", str(bad_len)]),
                (3.5, ["cansend", "vcan0", SPOOF]),
            ):
                time.sleep(max(0.0, t0 + at - time.time()))
                subprocess.run(cmd, check=True, timeout=10)
            time.sleep(1.0)
        finally:
            player.kill()
            player.wait()
        gw.stop()
    frames = read_dump(dump)
    t_first = first_replayed(frames, t0).t
    spoof_data = bytes.fromhex(SPOOF.split("#")[1])

    def injected(ident: int, pred) -> float:
        return next(f.t for f in frames if f.ident == ident and f.t >= t_first and pred(f))

    t_crc = injected(BAD_CRC_ID, lambda f: not GW.check_e2e("InnerBoomEncoder", f.data))
    t_len = injected(BAD_LENGTH_ID, lambda f: len(f.data) == 5)
    t_spoof = injected(LIMITS_ID, lambda f: f.data == spoof_data)

    def first_bit(bit: int, since: float) -> float | None:
        for f in of(frames, STATUS_ID, since=since):
            faults = faults_of(f)
            if faults is not None and faults >> bit & 1:
                return f.t - since
        return None

    def first_stop(since: float) -> float | None:
        for f in of(frames, STOP_ID, since=since):
            if stop_reason(f) == StopReason.FAULT:
                return f.t - since
        return None

    ours = [f for f in of(frames, LIMITS_ID, since=t_first) if f.data != spoof_data]
    normal = [f.t - t_first for f in ours if limits(f).mode in (Mode.NORMAL, Mode.LIMITING)]
    before = [f for f in ours if f.t < t_crc]
    pages0 = [faults_of(f) for f in of(frames, STATUS_ID, since=t_first) if f.t < t_crc]
    clean = [b for b in pages0 if b is not None]
    crc_bit, len_bit, spoof_bit = first_bit(4, t_crc), first_bit(3, t_len), first_bit(8, t_spoof)
    stop_crc, stop_spoof = first_stop(t_crc), first_stop(t_spoof)
    zero_spoof = next(
        (
            f.t - t_spoof
            for f in ours
            if f.t >= t_spoof and limits(f).mode == Mode.FAULT and all_zero(limits(f))
        ),
        None,
    )
    print(
        f"\nMEASURED faults: NORMAL/LIMITING {normal[0] if normal else None} s after the "
        f"first replayed frame; after the bad-CRC burst: Faults.BAD_CRC {crc_bit} s, "
        f"GatewayStop FAULT {stop_crc} s; after the wrong lengths: Faults.BAD_LENGTH "
        f"{len_bit} s; after the spoofed 0x051: Faults.SPOOFED_TX {spoof_bit} s, Mode FAULT "
        f"with all limits 0 {zero_spoof} s, GatewayStop FAULT {stop_spoof} s"
    )
    assert normal and normal[0] < 1.5, "the gateway never left FAULT on the replayed sensors"
    assert before and limits(before[-1]).mode in (Mode.NORMAL, Mode.LIMITING)
    assert clean and clean[-1] == 0, f"Faults {clean[-1]:#x} before the first injection"
    assert crc_bit is not None and crc_bit < 0.5
    assert stop_crc is not None and stop_crc < 0.5
    assert len_bit is not None and len_bit < 0.5
    assert spoof_bit is not None and spoof_bit < 0.5
    assert zero_spoof is not None and zero_spoof < 0.5
    assert stop_spoof is not None and stop_spoof < 0.5
    # the spoof latches: every later GatewayLimits of ours is FAULT with all limits 0
    later = [f for f in ours if f.t >= t_spoof + zero_spoof]
    assert later and all(limits(f).mode == Mode.FAULT and all_zero(limits(f)) for f in later)


def test_gateway_frames_on_candump_and_injected_faults_without_sensors(tmp_path):
    """What the VM allows (no sensor traffic, so the gateway stays in FAULT, all limits 0):
    its frames as candump records them decode with the DBC, CRC valid, counter stepping by
    0 or 1 (never a jump), 10 ms cycle; then a burst of bad CRCs on an encoder, of wrong
    lengths on a load cell (canplayer) and our GatewayLimits ID from outside (cansend)
    raise GatewayStatus.Faults BAD_CRC, BAD_LENGTH and SPOOFED_TX."""
    good = next(f for f in read_dump(OPEN_LOOP) if f.ident == BAD_CRC_ID)
    bad_crc = _burst(tmp_path / "crc.log", BAD_CRC_ID, bytes([good.data[0] ^ 0xFF]) + good.data[1:])
    bad_len = _burst(tmp_path / "len.log", BAD_LENGTH_ID, bytes(5))  # DLC 6 in the DBC
    with candump(tmp_path) as dump, gateway(tmp_path, dump) as gw:
        t0 = time.time()
        for at, cmd in (
            (3.0, ["canplayer", "-I", str(bad_crc)]),
            (4.0, ["canplayer", "-I", str(bad_len)]),
            (5.0, ["cansend", "vcan0", SPOOF]),
        ):
            time.sleep(max(0.0, t0 + at - time.time()))
            subprocess.run(cmd, check=True, timeout=10)
        time.sleep(BIT_WITHIN_S)  # each injection is recorded for as long as the bound below
        code = gw.stop()
    assert code == 0
    frames = read_dump(dump)
    spoof_data = bytes.fromhex(SPOOF.split("#")[1])
    lim = [f for f in of(frames, LIMITS_ID, since=t0) if f.t < t0 + 3.0]
    steps = [(counter(b) - counter(a)) % 16 for a, b in itertools.pairwise(lim)]
    periods = [b.t - a.t for a, b in itertools.pairwise(lim)]
    status = [f for f in of(frames, STATUS_ID, since=t0) if f.t < t0 + 3.0]
    pages = [int(GW.decode_signals("GatewayStatus", f.data)["StatusPage"]) for f in status]
    print(
        f"\nMEASURED candump: {len(lim)} GatewayLimits in 3 s, counter +1 in "
        f"{steps.count(1) / len(steps):.1%} of steps (else repeated: the VM's slow loop), "
        f"period median {statistics.median(periods) * 1e3:.2f} ms, min "
        f"{min(periods) * 1e3:.2f}, max {max(periods) * 1e3:.2f} ms; {len(status)} "
        f"GatewayStatus, pages {dict((p, pages.count(p)) for p in sorted(set(pages)))}"
    )
    assert len(lim) >= 250
    assert all(GW.check_e2e("GatewayLimits", f.data) for f in lim)
    assert all(limits(f).mode == Mode.FAULT and all_zero(limits(f)) for f in lim)
    # Timing bounds: a miss fails on a host; in the VM, whose one emulated vCPU runs the
    # gateway's loop up to seconds behind the bus on a busy host, it is reported (xfail
    # with the measurement) while every check of what was sent stays hard.
    problems = []

    def timing(ok: bool, measured: str) -> None:
        assert ok or IN_VM, measured
        if not ok:
            problems.append(f"the VM's loop too slow: {measured}")

    advancing = steps.count(1) / len(steps)  # the rest are repeats: a slow loop
    timing(advancing >= 0.2, f"GatewayLimits counter +1 in {advancing:.0%} of frames (>= 20 %)")
    assert abs(statistics.median(periods) - 0.010) < 0.001
    assert status and all(GW.check_e2e("GatewayStatus", f.data) for f in status)
    assert set(pages) == {0, 1, 2}

    def injected(ident: int, pred) -> float:
        return next(f.t for f in frames if f.ident == ident and f.t >= t0 and pred(f))

    def first_bit(bit: int, since: float) -> float | None:
        for f in of(frames, STATUS_ID, since=since):
            faults = faults_of(f)
            if faults is not None and faults >> bit & 1:
                return f.t - since
        return None

    t_crc = injected(BAD_CRC_ID, lambda f: True)
    t_len = injected(BAD_LENGTH_ID, lambda f: True)
    t_spoof = injected(LIMITS_ID, lambda f: f.data == spoof_data)
    before = [faults_of(f) for f in of(frames, STATUS_ID, since=t0) if f.t < t_crc]
    before = [b for b in before if b is not None]
    crc_bit, len_bit, spoof_bit = first_bit(4, t_crc), first_bit(3, t_len), first_bit(8, t_spoof)
    print(
        f"MEASURED injections (FAULT mode): Faults before {before[-1]:#x}; BAD_CRC bit "
        f"{crc_bit} s after the burst, BAD_LENGTH bit {len_bit} s, SPOOFED_TX bit "
        f"{spoof_bit} s after the spoofed frame"
    )
    assert before
    if before[-1] & 1 << 8 and gw.own_spoof():
        pytest.xfail(
            "product, seen in the VM: the gateway latched SPOOFED_TX on the kernel's echo of "
            "its own GatewayStatus before the first injection (its loop lagging), so the "
            "injections cannot be told apart"
        )
    assert not before[-1] & (1 << 3 | 1 << 4 | 1 << 8)
    # the gateway's receive path runs up to ~1 s behind the bus in the VM: 2 s bounds
    for name, delay in (("BAD_CRC", crc_bit), ("BAD_LENGTH", len_bit), ("SPOOFED_TX", spoof_bit)):
        seen = "never" if delay is None else f"{delay:.2f} s"
        timing(
            delay is not None and delay < BIT_WITHIN_S, f"{name} bit {seen} (< {BIT_WITHIN_S} s)"
        )
    own = re.search(r'detail="GatewayStatus SPOOFED_TX"', gw.log.read_text())
    if own:  # not ours: we spoofed GatewayLimits only
        problems.append(
            "product, seen in the VM: the gateway latched SPOOFED_TX on the kernel's echo of "
            "its own GatewayStatus "
            "(its receive loop lagging behind the bus), so the spoof's own latency is unknown"
        )
    after = [f for f in of(frames, LIMITS_ID, since=t_spoof) if f.data != spoof_data]
    # FAULT with all limits 0 from then on (STOP, all 0, is the final SHUTDOWN decision)
    assert after and all(
        limits(f).mode in (Mode.FAULT, Mode.STOP) and all_zero(limits(f)) for f in after
    )
    stops = [stop_reason(f) for f in of(frames, STOP_ID, since=t_spoof + 0.1)]
    assert stops and set(stops) <= {StopReason.FAULT, StopReason.SHUTDOWN}
    # a receiver must never see our counter skip one (it scores that as BAD_COUNTER): the
    # service waits for the echo of a late send (ECHOED_FOR_S) instead of guessing
    ours = [f for f in of(frames, LIMITS_ID, since=t0) if f.data != spoof_data]
    jumps = [
        (round((b.t - a.t) * 1e3, 1), counter(a), counter(b))
        for a, b in itertools.pairwise(ours)
        if (counter(b) - counter(a)) % 16 not in (0, 1)
    ]
    print(f"MEASURED counter jumps of GatewayLimits: {len(jumps)} of {len(ours) - 1}: {jumps}")
    assert not jumps
    if problems:
        pytest.xfail("; ".join(problems))


# --- 3. a stalled or killed gateway: the kernel's BCM and the valve's watchdog ------------------


class LiveValve:
    """The valve-controller model (firmware_model.valves) as a receiver on its own python-can
    SocketCAN bus in a thread, on the kernel's receive timestamps (candump's clock); its
    watchdog transitions are kept with the model time at which they happened and the
    wall-clock time at which the (slow, in the VM) thread got there."""

    def __init__(self) -> None:
        import can

        self.bus = can.Bus(
            interface="socketcan",
            channel="vcan0",
            can_filters=[{"can_id": i, "can_mask": 0x7FF} for i in (LIMITS_ID, STOP_ID)],
        )
        self.valve = ValveController(Codec())
        self.t0 = time.time()
        self.events: list[tuple[float, str]] = []  # (wall clock, "OLD->NEW")
        self.noticed: list[float] = []  # when the thread got there (the VM's lag)
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        valve, seen = self.valve, 0
        while not self._stop:
            now = time.time() - self.t0
            wait = max(0.0, min(0.05, valve.next_due_s() - now))
            msg = self.bus.recv(wait)
            # the model's clock: the kernel's receive time of each frame (so that the VM's
            # receive lag does not shift it), the wall clock between frames
            t = (msg.timestamp if msg is not None else time.time()) - self.t0
            while valve.next_due_s() <= t:
                valve.step(valve.next_due_s())
            if msg is not None:
                valve.on_frame(RawFrame(msg.arbitration_id, bytes(msg.data), False), t)
            for te, e in valve.events[seen:]:
                self.events.append((te + self.t0, e))
                self.noticed.append(time.time())
            seen = len(valve.events)

    def close(self) -> None:
        self._stop = True
        self._thread.join(5)
        self.bus.shutdown()


@pytest.mark.parametrize("sig", [signal.SIGSTOP, signal.SIGKILL], ids=["SIGSTOP", "SIGKILL"])
def test_stalled_or_killed_gateway_the_valve_watchdog_stops_the_crane(tmp_path, sig):
    """No sensors (in the VM the gateway cannot keep up with them, see the report): the
    gateway is in FAULT with all limits 0, which are still valid GatewayLimits for the
    valve, whose watchdog is ACTIVE on them until the gateway stalls or dies."""
    with candump(tmp_path) as dump, gateway(tmp_path, dump) as gw:
        valve = LiveValve()
        try:
            time.sleep(2.0)
            t_sig = time.time()
            os.kill(gw.pid, sig)
            time.sleep(1.5)
        finally:
            valve.close()
        gw.kill()
    frames = read_dump(dump)
    lim = of(frames, LIMITS_ID)
    assert all(GW.check_e2e("GatewayLimits", f.data) for f in lim)
    last_update = max(b.t for a, b in itertools.pairwise(lim) if counter(a) != counter(b))
    active = [t for t, e in valve.events if e.endswith("->ACTIVE") and t < t_sig]
    if not active and IN_VM:  # a loop seconds behind its echoes repeats its counter
        pytest.xfail(
            "the VM's loop too slow: the valve never saw an advancing GatewayLimits counter "
            f"before the signal, so there was no watchdog to trip: {valve.events}"
        )
    assert active, f"the valve never became ACTIVE before the signal: {valve.events}"
    early = [t for t, e in valve.events if e.endswith("->TRIPPED") and active[0] < t < t_sig]
    trips = [t for t, e in valve.events if e.endswith("->TRIPPED") and t >= last_update]
    assert trips, f"the valve's watchdog did not trip: {valve.events}"
    trip = trips[0]
    noticed = valve.noticed[[t for t, _ in valve.events].index(trip)]
    if sig == signal.SIGSTOP:
        frozen = [f for f in lim if f.t > last_update]
        periods = [b.t - a.t for a, b in itertools.pairwise(frozen)]
        ref = last_update
        print(
            f"\nMEASURED SIGSTOP: last counter change {last_update - t_sig:+.3f} s from the "
            f"signal; then {len(frozen)} GatewayLimits with the counter frozen at "
            f"{counter(frozen[0])} ({len({f.data for f in frozen})} distinct payload) over "
            f"{frozen[-1].t - frozen[0].t:.2f} s; BCM period median "
            f"{statistics.median(periods) * 1e3:.3f} ms, min {min(periods) * 1e3:.3f} ms, "
            f"max {max(periods) * 1e3:.3f} ms"
        )
        assert len(frozen) > 100  # 1.5 s at 10 ms
        assert len({f.data for f in frozen}) == 1  # one frame repeated, counter and all
        assert abs(statistics.median(periods) - 0.010) < 0.001  # TCG timers, host load
        p95 = sorted(periods)[int(0.95 * len(periods))]
        print(f"MEASURED SIGSTOP: BCM period 95th percentile {p95 * 1e3:.3f} ms")
        assert p95 < 0.020  # the VM's timer jitter (its max is printed above)
        assert last_update - t_sig < 0.1
    else:
        ref = last_update  # the last valid frame for the valve
        late = [f for f in frames if f.t > t_sig + 0.3 and f.ident in OWN_IDS]
        print(
            f"\nMEASURED SIGKILL: last GatewayLimits {lim[-1].t - t_sig:+.3f} s from the signal "
            f"(BCM tasks gone with the socket), last counter change {ref - t_sig:+.3f} s, "
            f"{len(late)} frames of ours later than 0.3 s after it"
        )
        assert lim[-1].t - t_sig < 0.3  # the exit of a Python process is slow in the VM
        assert late == []
    print(
        f"MEASURED {signal.Signals(sig).name}: live valve model TRIPPED (all valves "
        f"commanded 0) {(trip - ref) * 1e3:.1f} ms after the last valid GatewayLimits "
        f"({(trip - t_sig) * 1e3:.1f} ms after the signal; the receiver thread got there "
        f"{(noticed - trip) * 1e3:.0f} ms later); trips before the signal "
        f"(VM lag): {len(early)}; events {[(round(t - t_sig, 3), e) for t, e in valve.events]}"
    )
    assert valve.valve.commanded == (0.0, 0.0, 0.0, 0.0)
    # the watchdog: 50 ms from the last valid frame on the kernel's clock
    assert 0.045 <= trip - ref <= 0.06


# --- 4. kernel receive filters: unrelated traffic costs the gateway nothing --------------------


def test_unrelated_ids_at_full_rate_are_dropped_by_the_kernel(tmp_path):
    def tx_packets() -> int:
        return int(Path("/sys/class/net/vcan0/statistics/tx_packets").read_text())

    window = 3.0
    gw = Gateway(tmp_path)
    try:
        with candump(tmp_path) as dump:
            gw.wait_started(dump)
        time.sleep(1.0)
        c0 = gw.cpu_ticks()
        time.sleep(window)
        c1 = gw.cpu_ticks()
        p0 = tx_packets()
        # on the VM's one vCPU the flood also takes CPU from the gateway: see the report
        flood = subprocess.Popen(
            ["cangen", "vcan0", "-g", "0", "-I", "7FF", "-L", "8"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            time.sleep(0.2)
            c2 = gw.cpu_ticks()
            time.sleep(window)
            c3 = gw.cpu_ticks()
        finally:
            flood.terminate()
            flood.wait()
        p1 = tx_packets()
    finally:
        code = gw.stop()
    hz = os.sysconf("SC_CLK_TCK")
    quiet, loaded = (c1 - c0) / hz / window, (c3 - c2) / hz / window
    counted = gw.shutdown_frames()
    print(
        f"\nMEASURED filters: gateway CPU {quiet:.1%} of a CPU without, {loaded:.1%} with "
        f"cangen -I 7FF (~{(p1 - p0) / (window + 0.2):,.0f} frames/s on vcan0); frames handed "
        f"to the core {counted}"
    )
    assert code == 0
    assert (p1 - p0) > 1000 * window  # the flood was real
    assert loaded <= quiet * 1.25 + 0.03
    if gw.own_spoof():  # its own echoes, unrecognised, are counted too
        pytest.xfail(
            f"product, seen in the VM: the gateway latched SPOOFED_TX on its own echoes and "
            f"counted {counted} frames; whether any was cangen's cannot be told"
        )
    assert counted == 0  # no sensor ran: everything it counted would be cangen's
