#!/usr/bin/env bash
# tools/vm/run_in_vm.sh CMD [ARGS...]: run one command inside a small Linux VM that has kernel CAN.
#
# What it boots: the Debian kernel installed on this machine (linux-image-amd64, /boot/vmlinuz-*),
# under qemu, with no disk of its own:
#   - the host's / is the guest's root, read-only (9p), with a tmpfs over it (writes stay in RAM);
#   - the project folder (VM_SHARE, default: the current folder) is shared read-write at the same path,
#     and the command runs there;
#   - the project's .venv and the Python it was made from go in as read-only ext4 images (9p costs a
#     round trip per file, and under TCG that makes `import numpy` several times slower);
#   - in the guest: lo up, `modprobe vcan`, vcan0 made by tools/setup_vcan.sh (VM_VCAN=0: left to CMD).
# The command's stdout and stderr come back on two serial ports, byte for byte; its exit status
# through a shared control folder. Exit status: CMD's; 124 the VM outlived VM_TIMEOUT; 125 the VM ended
# before CMD did (its console's tail is printed); 130 interrupted; 2 a bad call.
#
# Environment: VM_SHARE, VM_TIMEOUT (s, 900), VM_SMP (2), VM_MEM (4G), VM_ACCEL (tcg | kvm: kvm only
# where /dev/kvm runs a stock kernel), VM_VCAN (1), VM_VERBOSE (1: the guest's console on stderr),
# VM_KEEP (1: keep the run folder), VM_BASE (the cache: kernel, initramfs, images; /tmp/sdins-vm).
# Needs: root (9p passes the host's files through as they are), qemu-system-x86, linux-image-amd64,
# busybox-static, cpio, e2fsprogs (mkfs.ext4 -d). tools/vm/ensure.sh installs them with apt.
set -euo pipefail

BASE=${VM_BASE:-/tmp/sdins-vm}
SHARE=$(realpath "${VM_SHARE:-$PWD}")
TIMEOUT=${VM_TIMEOUT:-900}
ACCEL=${VM_ACCEL:-tcg}
HERE=$(cd "$(dirname "$0")" && pwd)
[ $# -ge 1 ] || { echo "usage: $0 CMD [ARGS...]" >&2; exit 2; }
case "$SHARE" in *[[:space:]]*) echo "run_in_vm: the shared folder's path may not hold spaces: $SHARE" >&2; exit 2 ;; esac
if ! reason=$("$HERE/ensure.sh" --check); then echo "run_in_vm: $reason" >&2; exit 2; fi
t_start=$(date +%s.%N)

# --- the kernel as an ELF vmlinux (qemu boots it through its PVH note: no firmware, no decompressor)
VMLINUZ=${VM_KERNEL:-$(ls -1 /boot/vmlinuz-* | sort -V | tail -1)}
KVER=${VMLINUZ##*/vmlinuz-}
mkdir -p "$BASE/boot"
VMLINUX=$BASE/boot/vmlinux-$KVER
INITRD=$BASE/boot/initramfs-$KVER.cpio
[ -s "$VMLINUX" ] || python3 "$HERE/extract_vmlinux.py" "$VMLINUZ" "$VMLINUX"

# --- stage 1, a busybox initramfs: the modules that reach the shared folders, then the new root
if [ ! -s "$INITRD" ]; then
  R=$(mktemp -d "$BASE/boot/initramfs.XXXXXX")
  mkdir -p "$R/bin" "$R/mod"
  cp "$(command -v busybox)" "$R/bin/busybox"
  for m in virtio_ring virtio virtio_pci_modern_dev virtio_pci_legacy_dev virtio_pci \
    9pnet 9pnet_virtio netfs fscache 9p overlay; do
    f=$(modinfo -k "$KVER" -n "$m" 2> /dev/null) || continue # (built into this kernel)
    case "$f" in
      *.ko) cp "$f" "$R/mod/$m.ko" ;;
      *.ko.xz) xz -dc "$f" > "$R/mod/$m.ko" ;;
      *.ko.zst) zstd -dcq "$f" > "$R/mod/$m.ko" ;;
      *) continue ;; # ("(builtin)")
    esac
    echo "$m" >> "$R/modules"
  done
  cp "$HERE/stage1.sh" "$R/init"
  chmod +x "$R/init"
  (cd "$R" && find . | cpio --quiet -o -H newc) > "$INITRD.tmp"
  mv "$INITRD.tmp" "$INITRD"
  rm -rf "$R"
fi

# --- the Python trees as read-only ext4 images, rebuilt when anything under them is newer
DRIVES=()
IMAGES=""
mkdir -p "$BASE/img"
for src in "$BASE"/img/*.img.src; do # (an image of a tree that is gone, a fresh clone's removed: pruned)
  [ -e "$src" ] || continue
  [ -d "$(cat "$src")" ] || { echo "run_in_vm: pruned the image of $(cat "$src") (gone)" >&2; rm -f "${src%.src}" "$src"; }
done
if [ -f "$SHARE/.venv/pyvenv.cfg" ]; then
  home=$(sed -n 's/^home *= *//p' "$SHARE/.venv/pyvenv.cfg")
  n=0
  for d in ${home:+"$(dirname "$home")"} "$SHARE/.venv"; do
    d=$(realpath "$d")
    img=$BASE/img/$(printf '%s' "$d" | tr -c 'A-Za-z0-9._-' '_').img
    if [ ! -s "$img" ] || [ -n "$(find "$d" -newer "$img" -print -quit)" ]; then
      kb=$(du -sk "$d" | cut -f1)
      files=$(find "$d" | wc -l)
      echo "run_in_vm: an image of $d ($((kb / 1024)) MiB, $files files)" >&2
      mkfs.ext4 -q -F -O ^has_journal -N $((files * 12 / 10 + 4096)) -d "$d" "$img.tmp" "$((kb * 12 / 10 + 65536))K" > /dev/null
      mv "$img.tmp" "$img"
    fi
    printf '%s\n' "$d" > "$img.src"
    DRIVES+=(-drive "file=$img,format=raw,if=none,readonly=on,id=img$n" -device "virtio-blk-pci,drive=img$n,serial=sdinsimg$n")
    IMAGES+="sdinsimg$n $d"$'\n'
    n=$((n + 1))
  done
fi

# --- this run's control folder: the command, stage 2, and what comes back
mkdir -p "$BASE/runs"
RUN=$(mktemp -d "$BASE/runs/run.XXXXXX")
printf '%s\n' "$SHARE" > "$RUN/workdir"
printf '%s' "$IMAGES" > "$RUN/images"
printf '%s\n' "${VM_VCAN:-1}" > "$RUN/vcan"
{
  printf 'exec'
  printf ' %q' "$@"
  printf '\n'
} > "$RUN/cmd.sh"
cp "$HERE/stage2.sh" "$RUN/stage2.sh"

ACCEL_OPTS=(-accel tcg,thread=multi -cpu max)
[ "$ACCEL" = kvm ] && ACCEL_OPTS=(-accel kvm -cpu host)
mkfifo "$RUN/out" "$RUN/err"
cat < "$RUN/out" &
out_pid=$!
cat < "$RUN/err" >&2 &
err_pid=$!
set +e
timeout -k 10 "$TIMEOUT" qemu-system-x86_64 "${ACCEL_OPTS[@]}" -M pc -smp "${VM_SMP:-2}" -m "${VM_MEM:-4G}" \
  -display none -nodefaults -no-user-config -no-reboot -nic none \
  -kernel "$VMLINUX" -initrd "$INITRD" \
  -append "console=ttyS0 quiet loglevel=3 panic=-1 mitigations=off random.trust_cpu=on 8250.nr_uarts=4" \
  -chardev file,id=con,path="$RUN/console.log" -serial chardev:con \
  -chardev file,id=out,path="$RUN/out" -serial chardev:out \
  -chardev file,id=err,path="$RUN/err" -serial chardev:err \
  -fsdev local,id=root,path=/,security_model=none,readonly=on,multidevs=remap \
  -device virtio-9p-pci,fsdev=root,mount_tag=hostroot \
  -fsdev local,id=work,path="$SHARE",security_model=none,multidevs=remap \
  -device virtio-9p-pci,fsdev=work,mount_tag=work \
  -fsdev local,id=ctl,path="$RUN",security_model=none \
  -device virtio-9p-pci,fsdev=ctl,mount_tag=ctl \
  "${DRIVES[@]}" > "$RUN/qemu.log" 2>&1 &
qemu_pid=$!
stopped=""
trap 'stopped=1; kill "$qemu_pid" 2> /dev/null' INT TERM
[ "${VM_VERBOSE:-0}" = 1 ] && { tail -F "$RUN/console.log" --pid "$qemu_pid" >&2 2> /dev/null & }
wait "$qemu_pid"
qemu_rc=$?
[ -n "$stopped" ] && { wait "$qemu_pid"; qemu_rc=130; }
for f in out err; do # (a FIFO qemu never opened holds its cat: open and close it once)
  exec 5<> "$RUN/$f"
  exec 5>&-
done
wait "$out_pid" "$err_pid"
set -e

if [ -s "$RUN/rc" ]; then
  rc=$(cat "$RUN/rc")
elif [ "$qemu_rc" = 130 ]; then
  echo "run_in_vm: interrupted: the VM was stopped" >&2
  rc=130
elif [ "$qemu_rc" = 124 ] || [ "$qemu_rc" = 137 ]; then
  echo "run_in_vm: the VM ran past VM_TIMEOUT=$TIMEOUT s and was stopped" >&2
  rc=124
else
  echo "run_in_vm: the VM ended (qemu status $qemu_rc) before the command did" >&2
  rc=125
fi
if [ "$rc" -ge 124 ]; then
  echo "--- qemu:" >&2
  tail -20 "$RUN/qemu.log" >&2 || true
  [ -s "$RUN/console.log" ] && { echo "--- the guest's console (its end):" >&2; tr -d '\r' < "$RUN/console.log" | tail -30 >&2; }
fi
if [ -s "$RUN/t_cmd" ]; then
  read -r up cs ce < "$RUN/t_cmd"
  python3 -c 'import sys; a = [float(x) for x in sys.argv[1:]]; print(f"run_in_vm: the guest up in {a[0]:.1f} s, the command {a[2] - a[1]:.1f} s, {a[4] - a[3]:.1f} s in all", file=sys.stderr)' \
    "$up" "$cs" "$ce" "$t_start" "$(date +%s.%N)"
fi
if [ "${VM_KEEP:-0}" = 1 ] || [ "$rc" -ge 124 ]; then echo "run_in_vm: the run's folder is kept: $RUN" >&2; else rm -rf "$RUN"; fi
exit "$rc"
