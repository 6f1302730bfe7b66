#!/bin/busybox sh
# The VM's first stage (the initramfs's /init, busybox only): the modules that reach the shared
# folders, the host's / read-only under a tmpfs overlay, the project folder read-write at its own
# path, the control folder; then stage 2 (the control folder's stage2.sh) as PID 1 in that root.
B=/bin/busybox
$B mkdir -p /proc /sys /dev /lower /upper /newroot /ctl
$B mount -t proc proc /proc
$B mount -t sysfs sys /sys
$B mount -t devtmpfs dev /dev
[ -f /modules ] && for m in $($B cat /modules); do $B insmod "/mod/$m.ko" || echo "stage1: insmod $m failed"; done
fail() { echo "stage1: $1"; $B poweroff -f; }
O=trans=virtio,version=9p2000.L,msize=512000
$B mount -t 9p -o "$O,cache=mmap" ctl /ctl || fail "cannot mount the control folder"
$B mount -t 9p -o "$O,ro,cache=loose" hostroot /lower || fail "cannot mount the host's root"
$B mount -t tmpfs -o mode=755 upper /upper
$B mkdir -p /upper/u /upper/w
$B mount -t overlay -o lowerdir=/lower,upperdir=/upper/u,workdir=/upper/w overlay /newroot || fail "the overlay failed"
WORK=$($B cat /ctl/workdir)
$B mkdir -p "/newroot$WORK"
$B mount -t 9p -o "$O,cache=mmap" work "/newroot$WORK" || fail "cannot mount $WORK"
$B mkdir -p /newroot/run/vmctl
for d in /ctl:/run/vmctl /proc:/proc /sys:/sys /dev:/dev; do $B mount --move "${d%%:*}" "/newroot${d#*:}"; done
exec $B switch_root /newroot /bin/bash /run/vmctl/stage2.sh
