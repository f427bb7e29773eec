"""Boots one vcan-vm guest for one command and relays its output and status."""

import contextlib
import ctypes
import os
import re
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

EXIT_TIMEOUT = 124  # --timeout expired (as coreutils timeout)
EXIT_VM_FAILED = 125  # the VM, not the command, failed (as env/timeout/git bisect)

BOOT_ATTEMPTS = 3
# --cpus: two, so that the gateway and the bench get a vCPU each; 150 boots
# with two under TCG, none failed or needed a retry (docs/vcan-vm.md).
DEFAULT_CPUS = 2


class VMError(Exception):
    pass


class Timeout(Exception):
    pass


# --- host facts -----------------------------------------------------------


def kvm_usable():
    """True only for real hardware virtualisation usable by this user.

    A PVM /dev/kvm (module kvm_pvm, as on some cloud sandboxes) exists and
    opens, but cannot boot a stock kernel: treat it as no KVM.
    """
    if os.path.isdir("/sys/module/kvm_pvm"):
        return False
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    if not re.search(r"^flags\s*:.*\b(vmx|svm)\b", flags, re.M):
        return False
    try:
        os.close(os.open("/dev/kvm", os.O_RDWR))
    except OSError:
        return False
    return True


def host_tsc_khz():
    """The host TSC frequency in kHz, or None.

    Under TCG the guest's TSC runs at the host's rate.  Passed as
    tsc_early_khz, it spares the kernel measuring the TSC against the PIT
    (microvm has no HPET), which is slow and sometimes hangs under TCG, and
    it sets the guest clock's rate: it must be right.
    """
    try:
        r = subprocess.run(["dmesg"], capture_output=True, text=True, timeout=5)
        log = r.stdout
    except (OSError, subprocess.SubprocessError):
        log = ""
    for pat in (
        r"tsc: Refined TSC clocksource calibration: ([\d.]+) MHz",
        r"tsc: Detected ([\d.]+) MHz",
    ):
        m = re.findall(pat, log)
        if m:
            return round(float(m[-1]) * 1000)
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    # x86 bogomips is derived from the TSC (2 x MHz); 'cpu MHz' may be the
    # current, scaled, core clock on bare metal, so it is the last resort.
    m = re.search(r"^bogomips\s*:\s*([\d.]+)", info, re.M)
    if m:
        return round(float(m.group(1)) * 500)
    m = re.search(r"^cpu MHz\s*:\s*([\d.]+)", info, re.M)
    if m:
        return round(float(m.group(1)) * 1000)
    return None


def _qarg(s):
    return str(s).replace(",", ",,")  # QEMU's escape for commas in option values


def qemu_command(qemu, build, jobdir, accel, memory, cpus=DEFAULT_CPUS):
    append = "console=ttyS0 quiet loglevel=3 panic=-1 mitigations=off rodata=off cryptomgr.notests"
    append += " tsc=reliable rdinit=/init"
    khz = host_tsc_khz()
    if khz:
        append += f" tsc_early_khz={khz}"
    # QEMU writes 9p files with the guest's owners when it runs as root;
    # otherwise it can't chown, and 'none' ignores that instead of failing.
    model = "passthrough" if os.geteuid() == 0 else "none"
    cmd = [qemu]
    if accel == "kvm":
        cmd += ["-accel", "kvm", "-cpu", "host"]
    else:
        # thread=multi: one host thread per vCPU (MTTCG).
        # la57=off: 4-level paging, one page-walk level less to emulate.
        cmd += ["-accel", "tcg,thread=multi", "-cpu", "max,la57=off"]
    cmd += [
        "-M", "microvm,x-option-roms=off,rtc=on",
        "-smp", str(cpus),
        "-m", memory,
        "-nodefaults", "-no-user-config", "-display", "none", "-monitor", "none",
        "-no-reboot",
        "-chardev", f"file,id=con,path={_qarg(jobdir / 'console.log')},append=on",
        "-serial", "chardev:con",
        "-kernel", str(Path(build["dir"]) / build["kernel"]),
        "-initrd", str(Path(build["dir"]) / build["initrd"]),
        "-append", append,
        # the host's whole file system; multidevs=remap keeps inode numbers
        # unique across the host's mounts
        "-fsdev", f"local,id=root,path=/,security_model={model},multidevs=remap",
        "-device", "virtio-9p-device,fsdev=root,mount_tag=hostroot",
        "-fsdev", f"local,id=job,path={_qarg(jobdir)},security_model={model}",
        "-device", "virtio-9p-device,fsdev=job,mount_tag=job",
    ]  # fmt: skip
    return cmd


def _die_with_parent():
    # If vcan-vm is SIGKILLed (CI timeout), take QEMU down too.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


# --- one run --------------------------------------------------------------


class Relay:
    """Copies what the guest appends to a job file on to one of our fds."""

    def __init__(self, path, fd):
        self.src = os.open(path, os.O_RDONLY)
        self.fd = fd
        self.broken = False

    def pump(self):
        while True:
            data = os.read(self.src, 65536)
            if not data:
                return
            while data and not self.broken:
                try:
                    data = data[os.write(self.fd, data) :]
                except BrokenPipeError:
                    self.broken = True  # reader went away (| head): keep running

    def close(self):
        os.close(self.src)


def _sh_quote(arg):
    """arg (str, as from os.environ/sys.argv) as one POSIX-sh word, byte-exact."""
    b = os.fsencode(arg)
    return b"'" + b.replace(b"'", b"'\\''") + b"'"


def run_script(argv, jobdir, merge):
    """The job's run.sh: runs argv exactly as the caller would, in the guest.

    Plain sh with the host's coreutils/util-linux (in the chroot), because a
    Python runner would cost ~1 s of guest start-up time under TCG.
    """
    q = _sh_quote
    umask = os.umask(0)
    os.umask(umask)
    env = dict(os.environ, VCAN_VM_GUEST="1")  # lets the command know where it runs
    cmd = [b"env", b"-i", b"--"] + [q(f"{k}={v}") for k, v in env.items()]
    if "=" in argv[0]:
        # env would take it for a variable: let sh exec it instead
        cmd += [b"/bin/sh", b"-c", b"'exec \"$@\"'", b"sh"]
    cmd += [q(a) for a in argv]
    if os.getuid() != 0:
        # util-linux setpriv: drop to the caller's uid, gid and groups
        groups = ",".join(str(g) for g in os.getgroups()).encode()
        ids = [b"--reuid=%d" % os.getuid(), b"--regid=%d" % os.getgid()]
        ids.append(b"--groups=" + groups if groups else b"--clear-groups")
        cmd = [b"setpriv", *ids, b"--", *cmd]
    j = q(str(jobdir))
    try:
        cwd = q(os.getcwd())
    except OSError as e:
        raise VMError(f"cannot tell the current directory: {e.strerror}") from None
    no_cwd = b"{ echo 'vcan-vm: no such directory in the VM: '%s >&2; echo 125 >%s/rc; exit; }"
    no_cwd %= (cwd, j)
    lines = [
        b"# written by tools/vcan-vm for one run; run by the guest's /init",
        b"PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
        b"exec </dev/null >>" + j + b"/stdout " + (b"2>&1" if merge else b"2>>" + j + b"/stderr"),
        b"cd " + cwd + b" || " + no_cwd,
        b"umask %04o" % umask,
        b" ".join(cmd),
        b"echo $? >" + j + b"/rc",
    ]
    return b"\n".join(lines) + b"\n"


def _write_job(jobdir, argv, merge):
    (jobdir / "run.sh").write_bytes(run_script(argv, jobdir, merge))
    (jobdir / "hostpath").write_text(f"{jobdir}\n")
    (jobdir / "hostname").write_text(socket.gethostname() + "\n")
    for name in ("stdout", "stderr"):
        (jobdir / name).write_bytes(b"")


JOB_PREFIX = "vcan-vm-"


def _remove_stale_jobdirs():
    # Job dirs of runs that were SIGKILLed (no finally block ran) linger in
    # the temp dir; their owner.pid names a process that is gone.
    tmp = Path(tempfile.gettempdir())
    for d in tmp.glob(JOB_PREFIX + "*"):
        try:
            if d.stat().st_uid != os.getuid():
                continue
            pid = int((d / "owner.pid").read_text())
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except (OSError, ValueError):
            pass  # no owner.pid (kept by --keep), or not ours to judge


def _same_file(fd1, fd2):
    try:
        a, b = os.fstat(fd1), os.fstat(fd2)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _failure(jobdir, default):
    what = _tail(jobdir / "init-error", 5) or default
    return (
        f"{what}\n--- guest console (tail) ---\n{_tail(jobdir / 'console.log')}"
        f"\n--- qemu (tail) ---\n{_tail(jobdir / 'qemu.log', 10)}"
    )


def _tail(path, n=30):
    try:
        lines = Path(path).read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join(lines[-n:])


def boot_record(attempt, result, accel, cpus, boot_s):
    """The machine-readable line `-v` logs for each boot attempt (key=value)."""
    boot = f"{boot_s:.2f}" if boot_s is not None else "-"
    return f"boot: attempt={attempt} result={result} accel={accel} cpus={cpus} boot_s={boot}"


def run(
    argv,
    *,
    qemu,
    build,
    accels,
    memory,
    timeout,
    boot_timeout,
    log,
    cpus=DEFAULT_CPUS,
    verbose=False,
    keep=False,
):
    """Run argv in a fresh VM; return its exit status. Raises VMError/Timeout.

    accels: accelerators to try in turn, e.g. ["kvm", "tcg"]: a KVM that
    looked usable but does not boot falls back to TCG for the next attempt.
    """
    deadline = time.monotonic() + timeout if timeout else None
    _remove_stale_jobdirs()
    jobdir = Path(tempfile.mkdtemp(prefix=JOB_PREFIX)).resolve()
    (jobdir / "owner.pid").write_text(f"{os.getpid()}\n")
    merge = _same_file(1, 2)
    _write_job(jobdir, argv, merge)
    relays = [Relay(jobdir / "stdout", 1)]
    if not merge:
        relays.append(Relay(jobdir / "stderr", 2))
    if verbose:
        (jobdir / "console.log").write_bytes(b"")
        relays.append(Relay(jobdir / "console.log", 2))
    accels = list(accels)
    try:
        for attempt in range(1, BOOT_ATTEMPTS + 1):
            accel = accels[0]
            cmd = qemu_command(qemu, build, jobdir, accel, memory, cpus)
            if verbose:
                log("qemu: " + " ".join(cmd))
            t0 = time.monotonic()
            status, boot_s = _boot(cmd, jobdir, relays, deadline, boot_timeout)
            if verbose:
                log(boot_record(attempt, status, accel, cpus, boot_s))
            if status == "done":
                if verbose:
                    took = time.monotonic() - t0
                    log(f"VM ran for {took:.2f} s ({accel}, boot attempt {attempt})")
                    stages = _tail(jobdir / "timings").replace("\n", ", ")
                    log(f"guest uptime at init stages: {stages}")
                try:
                    return int((jobdir / "rc").read_text())
                except (OSError, ValueError):
                    raise VMError(_failure(jobdir, "the guest wrote no exit status")) from None
            if status == "failed":  # init gave up (and said why): retrying won't help
                break
            # Nothing ran yet, so another boot is safe.
            why = (
                f"was not ready to run the command after {boot_timeout:g} s"
                if status == "stalled"
                else "ended before init"
            )
            if len(accels) > 1:  # a KVM that looked usable but does not boot
                accels.pop(0)
                why += f"; trying {accels[0]}"
            log(f"boot attempt {attempt} ({accel}) {why}")
        raise VMError(_failure(jobdir, f"the VM did not boot in {BOOT_ATTEMPTS} attempts"))
    finally:
        for r in relays:
            r.close()
        if keep:
            (jobdir / "owner.pid").unlink(missing_ok=True)
            log(f"job dir kept: {jobdir}")
        else:
            shutil.rmtree(jobdir, ignore_errors=True)


def _boot(cmd, jobdir, relays, deadline, boot_timeout):
    """One QEMU run: (status, boot_s).

    status: 'done' (init started the command), 'stalled', 'noboot' or 'failed';
    boot_s: seconds from QEMU's start until init was ready to run the command
    (to within the 50 ms poll), None if it never was.
    """
    booted, rc = jobdir / "booted", jobdir / "rc"
    booted.unlink(missing_ok=True)
    with open(jobdir / "qemu.log", "wb") as qlog:
        proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=qlog, stderr=qlog, preexec_fn=_die_with_parent
        )
    start, start_wall = time.monotonic(), time.time()
    rc_seen = booted_at = None
    try:
        while True:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=0.05)  # also paces the output relay
            for r in relays:
                r.pump()
            if proc.returncode is not None:
                break
            now = time.monotonic()
            if deadline and now > deadline:
                raise Timeout()
            if booted_at is None:
                if booted.exists():
                    booted_at = now
                elif now - start > boot_timeout:
                    return ("failed" if (jobdir / "init-error").exists() else "stalled"), None
            elif rc_seen is None:
                if rc.exists():
                    rc_seen = now
            elif now - rc_seen > 10:
                break  # the exit status is in; the guest hung powering off
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for r in relays:
            r.pump()
    if booted.exists():
        if booted_at is None:  # the whole run fitted in one poll: the file's host mtime
            return "done", max(0.0, booted.stat().st_mtime - start_wall)
        return "done", booted_at - start
    return ("failed" if (jobdir / "init-error").exists() else "noboot"), None
