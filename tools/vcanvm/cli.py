"""Command line of tools/vcan-vm (see docs/vcan-vm.md)."""

import os
import signal
import sys

from . import cache, vm

USAGE = """\
usage: tools/vcan-vm [OPTIONS] [--] CMD [ARGS...]
       tools/vcan-vm --prepare | --status

Run CMD in a throwaway QEMU VM that sees the host's file system, in the
current directory, as the caller, with the caller's environment, and with
SocketCAN loaded and vcan0, vcan1 up.  CMD's stdout and stderr reach ours;
its stdin is /dev/null.  Our exit status is CMD's, or:
  124  the --timeout expired (the VM was killed)
  125  vcan-vm or the VM failed (not CMD)
  126  CMD found but could not be run     127  CMD not found

options (environment variable in brackets):
  --timeout SECONDS  kill the VM after SECONDS, boot included [VCAN_VM_TIMEOUT]
  --memory SIZE      guest RAM, QEMU syntax (default 2G) [VCAN_VM_MEMORY]
  --cpus N           guest vCPUs, QEMU's -smp (default 2) [VCAN_VM_CPUS]
  --accel auto|kvm|tcg
                     auto: KVM if the CPU has VMX/SVM and /dev/kvm is real
                     (not PVM) and usable, else TCG [VCAN_VM_ACCEL]
  --boot-timeout S   retry a boot not ready to run CMD after S seconds
                     (default 30, 10 with KVM; 3 attempts) [VCAN_VM_BOOT_TIMEOUT]
  -v, --verbose      show the guest console, the QEMU command and timings
                     [VCAN_VM_VERBOSE=1]
  --keep             keep the job dir (files exchanged with the guest)
  --prepare          only download and build the cache (and install QEMU)
  --rebuild          rebuild the cache first
  --status           print whether the cache is ready; exit 0 if it is
  -h, --help         this text

cache: ${VCAN_VM_CACHE:-${XDG_CACHE_HOME:-~/.cache}/crane-gateway/vcan-vm}
"""


def log(msg):
    print(f"vcan-vm: {msg}", file=sys.stderr, flush=True)


class UsageError(Exception):
    pass


class Interrupted(Exception):
    def __init__(self, signum):
        self.signum = signum


def parse(args):
    env = os.environ
    opts = {
        "timeout": env.get("VCAN_VM_TIMEOUT") or None,
        "memory": env.get("VCAN_VM_MEMORY") or "2G",
        "cpus": env.get("VCAN_VM_CPUS") or str(vm.DEFAULT_CPUS),
        "accel": env.get("VCAN_VM_ACCEL") or "auto",
        "boot_timeout": env.get("VCAN_VM_BOOT_TIMEOUT") or None,
        "verbose": env.get("VCAN_VM_VERBOSE", "") not in ("", "0"),
        "keep": False,
        "prepare": False,
        "rebuild": False,
        "status": False,
    }
    valued = {
        "--timeout": "timeout",
        "--memory": "memory",
        "--cpus": "cpus",
        "--accel": "accel",
        "--boot-timeout": "boot_timeout",
    }
    flags = {"-v": "verbose", "--verbose": "verbose", "--keep": "keep", "--prepare": "prepare",
             "--rebuild": "rebuild", "--status": "status"}  # fmt: skip
    i = 0
    # Options stop at the first non-option: the rest is CMD and its own args.
    while i < len(args) and args[i].startswith("-"):
        a = args[i]
        i += 1
        if a == "--":
            break
        if a in ("-h", "--help"):
            print(USAGE, end="")
            sys.exit(0)
        name, eq, val = a.partition("=")
        if name in valued:
            if not eq:
                if i >= len(args):
                    raise UsageError(f"{name} needs a value")
                val, i = args[i], i + 1
            opts[valued[name]] = val
        elif a in flags:
            opts[flags[a]] = True
        else:
            raise UsageError(f"unknown option {a}")
    argv = args[i:]
    for key in ("timeout", "boot_timeout"):
        if opts[key] is not None:
            try:
                opts[key] = float(opts[key])
            except ValueError:
                raise UsageError(f"{key.replace('_', '-')}: not a number: {opts[key]}") from None
            if opts[key] <= 0:
                opts[key] = None  # 0 = no timeout
    try:
        opts["cpus"] = int(opts["cpus"])
    except ValueError:
        raise UsageError(f"cpus: not a whole number: {opts['cpus']}") from None
    if opts["cpus"] < 1:
        raise UsageError(f"cpus: at least 1, not {opts['cpus']}")
    if opts["accel"] not in ("auto", "kvm", "tcg"):
        raise UsageError(f"--accel: auto, kvm or tcg, not {opts['accel']}")
    if not argv and not (opts["prepare"] or opts["status"] or opts["rebuild"]):
        raise UsageError("no command given")
    return opts, argv


def main(args):
    try:
        opts, argv = parse(args)
    except UsageError as e:
        log(f"{e} (see --help)")
        return vm.EXIT_VM_FAILED

    if opts["status"]:
        info = cache.ready()
        import shutil

        qemu = shutil.which("qemu-system-x86_64")
        print(
            f"cache:  {cache.cache_root()}: "
            + (f"ready ({info['kernel_version']})" if info else "not built")
        )
        print(f"qemu:   {qemu or 'not installed'}")
        print(f"accel:  {'kvm' if vm.kvm_usable() else 'tcg'} (auto)")
        return 0 if info and qemu else 1

    # SIGTERM/SIGHUP (a CI job cancelled) unwind like Ctrl-C: the finally
    # blocks kill QEMU and remove the job dir; the exit status says which.
    def on_signal(signum, frame):
        raise Interrupted(signum)

    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, on_signal)
    try:
        qemu = cache.ensure_qemu(log)
        build = cache.ensure(log, rebuild=opts["rebuild"])
        if not argv:
            return 0
        accels = [opts["accel"]]
        if opts["accel"] == "auto":
            accels = ["kvm", "tcg"] if vm.kvm_usable() else ["tcg"]
        boot_timeout = opts["boot_timeout"] or (10.0 if accels[0] == "kvm" else 30.0)
        return vm.run(
            argv,
            qemu=qemu,
            build=build,
            accels=accels,
            memory=opts["memory"],
            cpus=opts["cpus"],
            timeout=opts["timeout"],
            boot_timeout=boot_timeout,
            log=log,
            verbose=opts["verbose"],
            keep=opts["keep"],
        )
    except vm.Timeout:
        log(f"timed out after {opts['timeout']:g} s; the VM was killed")
        return vm.EXIT_TIMEOUT
    except (cache.CacheError, vm.VMError, OSError) as e:
        log(f"VM failure: {e}")
        return vm.EXIT_VM_FAILED
    except KeyboardInterrupt:
        log("interrupted; the VM was killed")
        return 128 + signal.SIGINT
    except Interrupted as e:
        log(f"{signal.Signals(e.signum).name}; the VM was killed")
        return 128 + e.signum
