#!/usr/bin/env bash
# tools/vm/ensure.sh [--check]: what the vcan VM needs, installed with apt where it can be.
# --check: install nothing; print what is missing (one line) and exit 1, or exit 0 when all is there.
# Without --check: install what is missing (root or sudo -n, apt-get), then check again.
set -uo pipefail
PACKAGES="qemu-system-x86 linux-image-amd64 busybox-static can-utils cpio e2fsprogs"

missing() {
  local m=()
  command -v qemu-system-x86_64 > /dev/null || m+=(qemu-system-x86_64)
  compgen -G "/boot/vmlinuz-*" > /dev/null || m+=("a kernel in /boot")
  command -v busybox > /dev/null || m+=(busybox)
  command -v cpio > /dev/null || m+=(cpio)
  command -v mkfs.ext4 > /dev/null || m+=(mkfs.ext4)
  command -v cansend > /dev/null || m+=("can-utils (cansend)")
  if [ ${#m[@]} -gt 0 ]; then
    local IFS=,
    echo "${m[*]}"
  fi
}

need=$(missing)
if [ -z "$need" ] && [ "$(id -u)" = 0 ]; then exit 0; fi
if [ "${1:-}" = --check ]; then
  [ "$(id -u)" = 0 ] || { echo "not root: qemu's 9p shares of the host's / need root"; exit 1; }
  echo "missing: $need (tools/vm/ensure.sh installs them with apt)"
  exit 1
fi
[ "$(id -u)" = 0 ] || { echo "vm: not root: qemu's 9p shares of the host's / need root; the vcan tests skip"; exit 1; }
command -v apt-get > /dev/null || { echo "vm: no apt-get here to install $need; the vcan tests skip"; exit 1; }
echo "vm: installing $PACKAGES (Debian's packages) for the vcan VM"
log=$(mktemp)
export DEBIAN_FRONTEND=noninteractive
if ! apt-get install -y -q --no-install-recommends $PACKAGES > "$log" 2>&1; then
  apt-get update -q >> "$log" 2>&1
  apt-get install -y -q --no-install-recommends $PACKAGES >> "$log" 2>&1 || { tail -5 "$log"; echo "vm: the install failed"; rm -f "$log"; exit 1; }
fi
rm -f "$log"
need=$(missing)
[ -z "$need" ] || { echo "vm: still missing after the install: $need"; exit 1; }
