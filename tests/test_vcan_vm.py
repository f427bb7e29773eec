"""Tests of tools/vcan-vm, the throwaway VM with vcan0/vcan1 (docs/vcan-vm.md).

The tests that boot a VM (~3-5 s each under TCG) run only when the VM can
start without downloading anything (its cache is built and QEMU is
installed: `tools/vcan-vm --prepare`), or when CRANE_VCAN_VM=1 asks for
them anyway (then a first run builds the cache).  The others always run.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "tools" / "vcan-vm"

from vcanvm import cache, cli, vm  # noqa: E402


def _why_no_vm():
    """None when the VM tests can run, else why not."""
    if os.environ.get("VCAN_VM_GUEST"):
        return "inside vcan-vm already (a VM in the VM would be far too slow)"
    if os.environ.get("CRANE_VCAN_VM") == "1":
        return None
    if cache.ready() is None or shutil.which("qemu-system-x86_64") is None:
        return "vcan-vm not prepared (run tools/vcan-vm --prepare, or set CRANE_VCAN_VM=1)"
    return None


_NO_VM = _why_no_vm()
needs_vm = pytest.mark.skipif(_NO_VM is not None, reason=_NO_VM or "")


def vcan_vm(*args, cwd=None, env=None, timeout=120):
    return subprocess.run(
        [sys.executable, str(TOOL), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


# --- in a VM ----------------------------------------------------------------


@needs_vm
def test_exit_status_and_output_pass_through():
    r = vcan_vm("sh", "-c", "echo to-stdout; echo to-stderr >&2; exit 3")
    assert r.returncode == 3, r.stderr
    assert r.stdout == "to-stdout\n"
    assert "to-stderr\n" in r.stderr


@needs_vm
def test_cwd_env_and_files_reach_the_vm_and_back(tmp_path):
    env = dict(os.environ, FOO="bar baz")
    script = 'pwd; echo "$FOO"; echo "$VCAN_VM_GUEST"; echo made >in-vm.txt'
    r = vcan_vm("sh", "-c", script, cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == [str(tmp_path), "bar baz", "1"]
    assert (tmp_path / "in-vm.txt").read_text() == "made\n"


@needs_vm
def test_vcan_interfaces_carry_frames():
    # raw AF_CAN, with the caller's own Python (the venv's in CI)
    script = """
import socket, struct
kind = open('/sys/class/net/vcan1/type').read().strip()
tx = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
rx = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
tx.bind(('vcan0',)); rx.bind(('vcan0',)); rx.settimeout(5)
tx.send(struct.pack('=IB3x8s', 0x123, 3, b'abc'))
can_id, dlc, data = struct.unpack('=IB3x8s', rx.recv(16))
print(hex(can_id), data[:dlc].decode(), kind)
"""
    r = vcan_vm(sys.executable, "-c", script)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["0x123", "abc", "280"]  # 280: ARPHRD_CAN


@needs_vm
def test_python_can_on_vcan0():
    pytest.importorskip("can")
    script = """
import can
with can.Bus(interface='socketcan', channel='vcan0') as a, \\
     can.Bus(interface='socketcan', channel='vcan0') as b:
    a.send(can.Message(arbitration_id=0x18FF0001, is_extended_id=True, data=[1, 2]))
    m = b.recv(5)
    print(hex(m.arbitration_id), list(m.data))
"""
    r = vcan_vm(sys.executable, "-c", script)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["0x18ff0001", "[1,", "2]"]


@needs_vm
def test_cpus_reach_the_guest():
    # each vCPU is online and runs code: a process pinned to the last one runs (nproc --all:
    # plain nproc honours OMP_NUM_THREADS, which the host's environment may have set)
    script = "nproc --all; taskset -c $(($(nproc --all) - 1)) cat /sys/devices/system/cpu/online"
    r = vcan_vm("--cpus", "2", "sh", "-c", script)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["2", "0-1"]
    r = vcan_vm("sh", "-c", "nproc --all", env=dict(os.environ, VCAN_VM_CPUS="1"))
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["1"]


@needs_vm
def test_timeout_kills_the_vm():
    r = vcan_vm("--timeout", "6", "sleep", "60", timeout=60)
    assert r.returncode == vm.EXIT_TIMEOUT
    assert "timed out" in r.stderr


# --- no VM needed -----------------------------------------------------------


def test_options_stop_at_the_command():
    opts, argv = cli.parse(["--timeout", "30", "--memory=1G", "ls", "--timeout", "-l"])
    assert opts["timeout"] == 30 and opts["memory"] == "1G"
    assert argv == ["ls", "--timeout", "-l"]
    _, argv = cli.parse(["--", "--odd-command"])
    assert argv == ["--odd-command"]
    with pytest.raises(cli.UsageError):
        cli.parse(["--bogus", "true"])
    with pytest.raises(cli.UsageError):
        cli.parse([])


def test_cpus_option_sets_qemus_smp(monkeypatch):
    monkeypatch.delenv("VCAN_VM_CPUS", raising=False)
    opts, argv = cli.parse(["true"])
    assert opts["cpus"] == vm.DEFAULT_CPUS
    opts, argv = cli.parse(["--cpus", "2", "nproc"])
    assert opts["cpus"] == 2 and argv == ["nproc"]
    assert cli.parse(["--cpus=3", "nproc"])[0]["cpus"] == 3
    monkeypatch.setenv("VCAN_VM_CPUS", "2")
    assert cli.parse(["nproc"])[0]["cpus"] == 2
    assert cli.parse(["--cpus", "1", "nproc"])[0]["cpus"] == 1  # the option wins
    for bad in ("0", "two", "1.5", "-1"):
        with pytest.raises(cli.UsageError):
            cli.parse(["--cpus", bad, "nproc"])

    build = {"dir": "/cache/b", "kernel": "vmlinux", "initrd": "initramfs.cpio"}
    for accel in ("tcg", "kvm"):
        cmd = vm.qemu_command("qemu", build, Path("/tmp/job"), accel, "2G", 2)
        assert cmd[cmd.index("-smp") + 1] == "2"
        assert cmd.count("-smp") == 1
    cmd = vm.qemu_command("qemu", build, Path("/tmp/job"), "tcg", "2G")
    assert cmd[cmd.index("-smp") + 1] == str(vm.DEFAULT_CPUS)


def test_boot_record_is_one_key_value_line():
    line = vm.boot_record(2, "done", "tcg", 2, 2.514)
    assert line == "boot: attempt=2 result=done accel=tcg cpus=2 boot_s=2.51"
    fields = dict(kv.split("=") for kv in line.removeprefix("boot: ").split())
    assert fields["result"] == "done"
    assert vm.boot_record(1, "stalled", "tcg", 2, None).endswith("boot_s=-")


def test_usage_error_is_exit_125():
    r = vcan_vm("--bogus")
    assert r.returncode == vm.EXIT_VM_FAILED
    assert "unknown option" in r.stderr


def test_run_script_keeps_args_env_and_status_exact(tmp_path, monkeypatch):
    # run.sh is plain sh: run it on the host to check its quoting.
    job = tmp_path / "job"
    job.mkdir()
    work = tmp_path / "it's a dir"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("ODD", "a'b\n$HOME `x` \\")
    argv = [
        sys.executable,
        "-c",
        "import os, sys; print(repr(sys.argv[1:]), repr(os.environ['ODD']), os.getcwd())",
        "",
        "sp ace",
        "q'uote",
        "$(false)",
    ]
    (job / "stdout").write_bytes(b"")
    (job / "stderr").write_bytes(b"")
    (job / "run.sh").write_bytes(vm.run_script(argv, job, merge=False))
    subprocess.run(["/bin/sh", str(job / "run.sh")], check=True)
    assert (job / "rc").read_text() == "0\n", (job / "stderr").read_text()
    out = (job / "stdout").read_text()
    assert out == f"{argv[3:]!r} {os.environ['ODD']!r} {work}\n"


def test_extract_vmlinux_finds_the_elf_after_false_magic(tmp_path):
    import lzma

    elf = b"\x7fELF" + os.urandom(2000)
    blob = b"MZ" + b"\0" * 100 + b"\xfd7zXZ\x00junk" + lzma.compress(elf) + b"\0" * 64
    p = tmp_path / "vmlinuz"
    p.write_bytes(blob)
    assert cache.extract_vmlinux(p) == elf


def test_kvm_is_not_used_on_a_pvm_host():
    if os.path.isdir("/sys/module/kvm_pvm"):
        assert not vm.kvm_usable()
