"""Builds and finds vcan-vm's cache: a Debian kernel and a busybox initramfs.

Nothing is installed on the host for this: the Debian packages are fetched
with `apt-get download`, unpacked with `dpkg-deb -x` into a scratch dir, and
only the kernel (uncompressed) and a small initramfs are kept, in
${VCAN_VM_CACHE:-${XDG_CACHE_HOME:-~/.cache}/crane-gateway/vcan-vm}.
"""

import bz2
import fcntl
import gzip
import hashlib
import io
import json
import lzma
import os
import re
import shutil
import subprocess
import tempfile
import zlib
from pathlib import Path

HERE = Path(__file__).resolve().parent
INIT_SCRIPT = HERE / "init.sh"

KERNEL_META = "linux-image-amd64"  # resolved to today's linux-image-X.Y.Z-N-amd64
BUSYBOX_PKG = "busybox-static"

# Modules the guest loads; dependencies (read from each module's modinfo) are
# added and ordered automatically.  Ones built into the kernel are skipped.
REQUIRED_MODULES = [
    # virtio-mmio transport and the 9p file system the guest gets its files from
    "virtio_ring", "virtio", "virtio_mmio", "9pnet", "9pnet_virtio", "netfs", "fscache", "9p",
    # SocketCAN
    "can", "can-raw", "can-bcm", "can-gw", "can-dev", "vcan",
]  # fmt: skip
OPTIONAL_MODULES = ["can-isotp", "vxcan", "can-j1939"]


class CacheError(Exception):
    pass


def cache_root():
    if os.environ.get("VCAN_VM_CACHE"):
        return Path(os.environ["VCAN_VM_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")
    return Path(base) / "crane-gateway" / "vcan-vm"


def build_id():
    # A change to the guest's init or to this builder invalidates old builds.
    h = hashlib.sha256()
    for p in (INIT_SCRIPT, Path(__file__).resolve()):
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def ready():
    """The ready build's info (dict with 'dir', 'kernel', 'initrd', ...) or None."""
    root = cache_root()
    try:
        info = json.loads((root / "current.json").read_text())
    except (OSError, ValueError):
        return None
    if info.get("build_id") != build_id():
        return None
    d = root / info["dir"]
    if not (d / info["kernel"]).is_file() or not (d / info["initrd"]).is_file():
        return None
    info["dir"] = str(d)
    return info


def ensure(log, rebuild=False):
    """Return the ready build's info, building it first when needed."""
    info = None if rebuild else ready()
    if info:
        return info
    root = cache_root()
    root.mkdir(parents=True, exist_ok=True)
    # Concurrent first runs (e.g. parallel CI jobs) build once; the others wait.
    with open(root / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        info = None if rebuild else ready()
        if not info:
            _build(root, log)
            info = ready()
            if not info:
                raise CacheError("cache build finished but is not usable")
    return info


# --- apt ------------------------------------------------------------------

_apt_updated = False


def _run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def apt_update_once(log):
    global _apt_updated
    if _apt_updated or os.geteuid() != 0:
        return False
    log("running apt-get update")
    r = _run(["apt-get", "update"])
    if r.returncode != 0:
        raise CacheError(f"apt-get update failed:\n{r.stderr.strip()}")
    _apt_updated = True
    return True


def ensure_qemu(log):
    """qemu-system-x86_64's path; installs Debian's qemu-system-x86 if missing."""
    qemu = shutil.which("qemu-system-x86_64")
    if qemu:
        return qemu
    if os.geteuid() != 0:
        raise CacheError(
            "qemu-system-x86_64 is missing: apt-get install --no-install-recommends qemu-system-x86"
        )
    apt_update_once(log)
    log("installing qemu-system-x86 (apt-get, --no-install-recommends)")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    r = _run(["apt-get", "install", "-y", "--no-install-recommends", "qemu-system-x86"], env=env)
    qemu = shutil.which("qemu-system-x86_64")
    if r.returncode != 0 or not qemu:
        raise CacheError(
            f"installing qemu-system-x86 failed:\n{r.stdout[-2000:]}{r.stderr[-2000:]}"
        )
    return qemu


def resolve_kernel_package(log):
    """The versioned kernel package linux-image-amd64 currently depends on."""
    for attempt in range(2):
        r = _run(["apt-cache", "depends", KERNEL_META])
        m = re.search(r"^\s*Depends:\s*(linux-image-\d\S*)\s*$", r.stdout, re.M)
        if m:
            return m.group(1)
        if attempt == 0 and not apt_update_once(log):
            break
    raise CacheError(f"cannot resolve {KERNEL_META} with apt-cache depends (run apt-get update?)")


def apt_download(pkgs, dest, log):
    cmd = ["apt-get", "download"]
    if os.geteuid() == 0:
        # root downloading into a dir _apt can't write: skip the sandbox
        cmd += ["-o", "APT::Sandbox::User=root"]
    for attempt in range(2):
        r = _run(cmd + pkgs, cwd=dest)
        if r.returncode == 0:
            return
        # stale package lists give 404s for superseded versions
        if attempt == 0 and not apt_update_once(log):
            break
    raise CacheError(f"apt-get download {' '.join(pkgs)} failed:\n{r.stderr.strip()}")


# --- kernel and modules ---------------------------------------------------


def extract_vmlinux(bzimage):
    """The uncompressed ELF kernel inside a bzImage (as scripts/extract-vmlinux).

    QEMU boots an ELF vmlinux with PVH directly: no firmware, no option ROM,
    no in-guest decompression, which is both faster and more reliable.
    """
    data = bzimage.read_bytes()

    def xz(b):
        return lzma.LZMADecompressor(lzma.FORMAT_XZ).decompress(b)

    def gz(b):
        return zlib.decompressobj(wbits=31).decompress(b)

    def bz(b):
        return bz2.BZ2Decompressor().decompress(b)

    def zstd(b):
        if not shutil.which("zstd"):
            raise ValueError("no zstd")
        return subprocess.run(["zstd", "-dcq"], input=b, capture_output=True).stdout

    for magic, fn in (
        (b"\xfd7zXZ\x00", xz),
        (b"\x1f\x8b\x08", gz),
        (b"\x28\xb5\x2f\xfd", zstd),
        (b"BZh", bz),
    ):
        off = data.find(magic)
        while off >= 0:
            try:
                out = fn(data[off:])
            except (lzma.LZMAError, zlib.error, OSError, ValueError, EOFError):
                out = b""
            if out[:4] == b"\x7fELF":
                return out
            off = data.find(magic, off + 1)
    raise CacheError(f"no compressed ELF kernel found in {bzimage}")


def _module_bytes(path):
    # busybox insmod takes plain .ko only: decompress on the host
    raw = path.read_bytes()
    name = path.name
    if name.endswith(".xz"):
        return lzma.decompress(raw)
    if name.endswith(".gz"):
        return gzip.decompress(raw)
    if name.endswith(".zst"):
        return subprocess.run(["zstd", "-dcq"], input=raw, capture_output=True, check=True).stdout
    return raw


def _norm(name):
    return name.replace("-", "_")


def select_modules(moddir):
    """[(name, bytes, deps)] in load order: the wanted modules and their dependencies."""
    index = {}
    for p in (moddir / "kernel").rglob("*.ko*"):
        index[_norm(re.sub(r"\.ko(\.\w+)?$", "", p.name))] = p
    builtin = set()
    bf = moddir / "modules.builtin"
    if bf.exists():
        builtin = {
            _norm(Path(line.strip()).name.removesuffix(".ko"))
            for line in bf.read_text().splitlines()
        }

    order, seen, blobs, deps = [], set(), {}, {}

    def visit(name, required):
        n = _norm(name)
        if n in seen:
            return
        seen.add(n)
        if n not in index:
            if required and n not in builtin:
                raise CacheError(f"kernel module {name} is neither a module nor built in")
            return
        blob = _module_bytes(index[n])
        m = re.search(rb"(?:^|\x00)depends=([^\x00]*)\x00", blob)
        deps[n] = [_norm(d) for d in (m.group(1).decode().split(",") if m else []) if d]
        for dep in deps[n]:
            visit(dep, True)
        deps[n] = [d for d in deps[n] if d in index]  # built-in ones need no loading
        order.append(n)
        blobs[n] = blob

    for name in REQUIRED_MODULES:
        visit(name, True)
    for name in OPTIONAL_MODULES:
        visit(name, False)
    return [(n, blobs[n], deps[n]) for n in order]


# --- initramfs ------------------------------------------------------------


class Cpio:
    """Writes a cpio 'newc' archive (what the kernel unpacks as initramfs).

    Written by hand so that device nodes need no root and the archive is
    reproducible (fixed owners and times).
    """

    def __init__(self):
        self.buf = io.BytesIO()
        self.ino = 1

    def _entry(self, name, mode, data=b"", rdev=(0, 0)):
        fields = [self.ino, mode, 0, 0, 1, 0, len(data), 0, 0, rdev[0], rdev[1], len(name) + 1, 0]
        self.ino += 1
        hdr = b"070701" + b"".join(b"%08X" % f for f in fields) + name.encode() + b"\0"
        self.buf.write(hdr + b"\0" * (-len(hdr) % 4))
        self.buf.write(data + b"\0" * (-len(data) % 4))

    def dir(self, name):
        self._entry(name, 0o040755)

    def file(self, name, data, mode=0o644):
        self._entry(name, 0o100000 | mode, data)

    def symlink(self, name, target):
        self._entry(name, 0o120777, target.encode())

    def chardev(self, name, major, minor):
        self._entry(name, 0o020600, rdev=(major, minor))

    def finish(self):
        self._entry("TRAILER!!!", 0)
        return self.buf.getvalue()


def build_initramfs(busybox, applets, kver, modules):
    c = Cpio()
    for d in ("bin", "dev", "etc", "host", "job", "lib", "lib/modules", "proc", "sys", "tmp"):
        c.dir(d)
    # init's stdio before devtmpfs is mounted; without it the kernel warns
    # "unable to open an initial console" and init's output is lost
    c.chardev("dev/console", 5, 1)
    c.file("bin/busybox", busybox, 0o755)
    # applet links made here, not by `busybox --install` at boot (~0.1 s)
    for a in applets:
        if a != "busybox":
            c.symlink(f"bin/{a}", "busybox")
    c.file("init", INIT_SCRIPT.read_bytes(), 0o755)
    c.file("etc/modules.list", "".join(f"{n}\n" for n, _, _ in modules).encode())
    # One `modprobe -a` loads them all: each process costs ~30 ms under TCG.
    mdir = f"lib/modules/{kver}"
    c.dir(mdir)
    dep = "".join(f"{n}.ko:{''.join(f' {d}.ko' for d in deps)}\n" for n, _, deps in modules)
    c.file(f"{mdir}/modules.dep", dep.encode())
    for n, blob, _ in modules:
        c.file(f"{mdir}/{n}.ko", blob)
    # Left uncompressed: QEMU loads it straight into guest RAM, and gunzip
    # under TCG would cost boot time for a ~3 MB saving on disk.
    return c.finish()


def busybox_applets(busybox):
    # The static busybox runs on the host too; a minimal set if it can't.
    try:
        out = subprocess.run(
            [str(busybox), "--list"], capture_output=True, text=True, timeout=10
        ).stdout
    except (OSError, subprocess.SubprocessError):
        out = ""
    return out.split() or ["sh"]


def _build(root, log):
    kpkg = resolve_kernel_package(log)
    log(f"building the VM cache in {root} (kernel {kpkg}, busybox)")
    scratch = Path(tempfile.mkdtemp(prefix="build-", dir=root))
    try:
        debs = scratch / "debs"
        debs.mkdir()
        apt_download([kpkg, BUSYBOX_PKG], debs, log)
        tree = scratch / "tree"
        for deb in sorted(debs.glob("*.deb")):
            r = _run(["dpkg-deb", "-x", str(deb), str(tree)])
            if r.returncode != 0:
                raise CacheError(f"dpkg-deb -x {deb.name} failed: {r.stderr.strip()}")

        vmlinuz = sorted((tree / "boot").glob("vmlinuz-*"))
        if not vmlinuz:
            raise CacheError(f"{kpkg} has no /boot/vmlinuz-*")
        kver = vmlinuz[0].name.removeprefix("vmlinuz-")
        moddir = next(
            (
                p
                for p in (tree / "lib/modules" / kver, tree / "usr/lib/modules" / kver)
                if p.is_dir()
            ),
            None,
        )
        if not moddir:
            raise CacheError(f"{kpkg} has no modules dir for {kver}")
        busybox = next(
            (p for p in (tree / "bin/busybox", tree / "usr/bin/busybox") if p.is_file()), None
        )
        if not busybox:
            raise CacheError(f"{BUSYBOX_PKG} has no busybox binary")

        modules = select_modules(moddir)
        out = scratch / "out"
        out.mkdir()
        (out / "vmlinux").write_bytes(extract_vmlinux(vmlinuz[0]))
        initramfs = build_initramfs(busybox.read_bytes(), busybox_applets(busybox), kver, modules)
        (out / "initramfs.cpio").write_bytes(initramfs)

        bid = build_id()
        name = f"{kver}-{bid}"
        info = {
            "dir": name,
            "build_id": bid,
            "kernel_package": kpkg,
            "kernel_version": kver,
            "kernel": "vmlinux",
            "initrd": "initramfs.cpio",
            "modules": [n for n, _, _ in modules],
        }
        (out / "info.json").write_text(json.dumps(info, indent=1) + "\n")
        final = root / name
        if final.exists():
            shutil.rmtree(final)
        out.rename(final)
        tmp = root / "current.json.tmp"
        tmp.write_text(json.dumps(info, indent=1) + "\n")
        tmp.rename(root / "current.json")
        # drop older builds: only current.json's is used
        for p in root.iterdir():
            if p.is_dir() and p.name != name and not p.name.startswith("build-"):
                shutil.rmtree(p, ignore_errors=True)
        log(f"VM cache ready: {final} ({', '.join(info['modules'])})")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
