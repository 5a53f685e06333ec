#!/usr/bin/env bash
# Create and bring up a virtual SocketCAN interface (default vcan0) for `drsc hil ... --bus socketcan:vcan0`.
#
#   sudo hil/setup_vcan.sh [NAME]
#
# Needs root (or CAP_NET_ADMIN) and a kernel with CAN support (CONFIG_CAN, CONFIG_CAN_RAW,
# CONFIG_CAN_VCAN). Where the kernel has none (AF_CAN missing, as on this project's build
# machine), run the vcan tests in a VM instead:  hil/vm/run_in_vm.sh python3 -m pytest -m vcan tests/test_hil_vcan.py
set -euo pipefail
NAME="${1:-vcan0}"
die() { printf 'setup_vcan: ERROR: %s\n' "$*" >&2; exit 1; }
PATH="$PATH:/usr/sbin:/sbin"

if [ -e "/sys/class/net/$NAME" ]; then
    ip link set up "$NAME" 2>/dev/null || die "$NAME exists but cannot be brought up (need root / CAP_NET_ADMIN)"
    printf 'setup_vcan: %s already exists, up\n' "$NAME"; exit 0
fi
[ "$(id -u)" = 0 ] || die "creating $NAME needs root: sudo $0 $NAME"
command -v ip >/dev/null || die "'ip' (iproute2) not found: apt-get install iproute2"
if ! python3 -c 'import socket, sys; s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW); s.close()' 2>/dev/null; then
    modprobe can_raw 2>/dev/null || true
fi
if ! modprobe vcan 2>/dev/null && [ ! -d /sys/module/vcan ]; then
    if [ ! -d "/lib/modules/$(uname -r)" ]; then
        die "kernel $(uname -r) has no modules folder /lib/modules/$(uname -r): no vcan module for it;" \
            "this kernel (a container or a minimal VM kernel) lacks CAN support. Use hil/vm/run_in_vm.sh"
    fi
    die "modprobe vcan failed: kernel $(uname -r) built without CONFIG_CAN_VCAN (AF_CAN / vcan missing)." \
        "Install a full kernel (linux-image-amd64, linux-modules-extra-\$(uname -r) on Ubuntu) or use hil/vm/run_in_vm.sh"
fi
ip link add dev "$NAME" type vcan || die "ip link add dev $NAME type vcan failed"
ip link set up "$NAME"
printf 'setup_vcan: %s created and up\n' "$NAME"
