#!/usr/bin/env bash
# Bring up a virtual SocketCAN interface (default vcan0) for sdins. Needs root and a kernel with vcan.
set -euo pipefail
iface="${1:-vcan0}"
if ! modprobe vcan 2>/dev/null && ! grep -qw vcan /proc/modules 2>/dev/null; then
  echo "setup_vcan: cannot load the vcan kernel module (no kernel CAN on this machine?)" >&2
  exit 1
fi
if ! ip link show "$iface" >/dev/null 2>&1; then
  ip link add dev "$iface" type vcan
fi
ip link set up "$iface"
ip -details link show "$iface"
