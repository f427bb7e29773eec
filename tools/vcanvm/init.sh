#!/bin/busybox sh
# /init (PID 1) of the vcan-vm guest; copied verbatim into the initramfs.
#
# Loads the virtio/9p/CAN modules listed in /etc/modules.list, mounts the job
# share (uncached 9p) and the host root (cached 9p), brings up lo, vcan0 and
# vcan1, sets the clock from the host's, then runs the job's run.sh (written
# by the host) with the host's /bin/sh in a chroot of the host root.  run.sh
# runs the command as the caller and writes its exit status to the job share.
# Whatever happens, init then syncs and powers off; the host treats a missing
# exit status as a VM failure.

[ -e /bin/sh ] || /bin/busybox --install -s /bin # normally made in the cpio
# /bin is busybox; the rest serve the host's sh in `chroot /host /bin/sh`
export PATH=/bin:/sbin:/usr/bin:/usr/sbin

# Boot stage timestamps (guest uptime) for `vcan-vm -v`; shell builtins only.
stamp() {
    read -r up _ </proc/uptime
    echo "$up $1" >>/job/timings
}

fail() {
    echo "vcan-vm init: $*" >&2
    echo "vcan-vm init: $*" >/job/init-error 2>/dev/null
    off
}

off() {
    sync
    # poweroff -f normally ends QEMU at once; the others are fallbacks
    # (-no-reboot turns a reboot into a QEMU exit as well).
    poweroff -f
    echo o >/proc/sysrq-trigger
    reboot -f
    sleep 5
    exit 1 # PID 1 exiting panics the kernel; panic=-1 + -no-reboot ends QEMU
}

# The work runs in a subshell: a shell error there must not kill PID 1
# (a kernel panic, which the host would take for a failed boot and retry).
(
mount -t proc proc /proc
read -r up0 _ </proc/uptime
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev

# modules.list is in load order; modules.dep lets one modprobe load them all
modprobe -a $(cat /etc/modules.list) ||
    while read -r mod; do
        insmod "/lib/modules/$(uname -r)/$mod.ko"
    done </etc/modules.list

P9="trans=virtio,version=9p2000.L,msize=262144"
# The job share is uncached so stdout/stderr written here reach the host
# (which tails the files) as soon as the command writes them.
mount -t 9p -o "$P9,cache=none" job /job || fail "cannot mount the job share"
echo "$up0 init" >/job/timings
stamp modules+job-share
read -r jobpath </job/hostpath

# The host root: cache=loose is several times faster for Python imports.
# Safe because the VM is short-lived and the host changes little meanwhile.
mount -t 9p -o "$P9,cache=loose" hostroot /host || fail "cannot mount the host root"
# Make the job dir's own path inside the chroot the uncached view too.
mount --bind /job "/host$jobpath" || fail "cannot bind the job dir"

# The guest's own kernel file systems over the host's (9p can't carry them).
# /tmp stays the host's /tmp, seen through 9p, as the caller would expect.
mount -t proc proc /host/proc
mount -t sysfs sys /host/sys
mount -t devtmpfs dev /host/dev
mkdir -p /host/dev/pts /host/dev/shm
mount -t devpts -o newinstance,ptmxmode=0666 devpts /host/dev/pts
mount -t tmpfs -o mode=1777 shm /host/dev/shm
ln -sf pts/ptmx /host/dev/ptmx
# what udev would add: bash's <(...) needs /dev/fd
ln -s /proc/self/fd /host/dev/fd
ln -s /proc/self/fd/0 /host/dev/stdin
ln -s /proc/self/fd/1 /host/dev/stdout
ln -s /proc/self/fd/2 /host/dev/stderr

stamp mounts
ip link set lo up
for ifc in vcan0 vcan1; do
    # busybox ip passes any "type" through as IFLA_INFO_KIND; if it ever
    # can't, the host's iproute2 (through the chroot) can.
    ip link add dev "$ifc" type vcan 2>/dev/null ||
        chroot /host /bin/sh -c "ip link add dev $ifc type vcan" ||
        fail "cannot create $ifc"
    ip link set "$ifc" up || fail "cannot bring up $ifc"
done

stamp vcan
read -r name </job/hostname && hostname "$name"

# The clock: RTC-based, it starts 0-2 s behind the host's.  A file just
# created on the share carries the HOST's time as its mtime; GNU date (the
# host's, via the chroot, by absolute path: busybox's chroot runs its own
# applets for bare names) reads it and sets it with sub-second precision.
# GNU date is slow to start under TCG (a cold start over 9p): add the time
# since the file was made, and half as much again for `date -s` itself
# (measured; leaves the guest within ~0.05 s of the host).  uptime is in
# 1/100 s; the 1${x}-100 dance keeps leading zeros from reading as octal.
read -r u0 _ </proc/uptime
: >/job/clock
t=$(chroot /host /bin/date -r "$jobpath/clock" +%s.%N 2>/dev/null)
case $t in
[0-9]*.[0-9]*[0-9])
    read -r u1 _ </proc/uptime
    cs=$(( (${u1%.*} - ${u0%.*}) * 100 + 1${u1#*.} - 1${u0#*.} ))
    ns=$(( ${t%.*} * 1000000000 + 1${t#*.} - 1000000000 + cs * 15000000 ))
    chroot /host /bin/date -s "@$(( ns / 1000000000 )).$(printf %09d $(( ns % 1000000000 )))" >/dev/null
    ;;
*) date -s "@$(stat -c %Y /job/clock)" >/dev/null ;; # busybox: whole seconds only
esac
stamp clock

: >/job/booted # for the host's boot watchdog: from here on, no retry
chroot /host /bin/sh "$jobpath/run.sh"
stamp command
)
off
