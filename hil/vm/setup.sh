#!/usr/bin/env bash
# Install what hil/vm/run_in_vm.sh needs to boot a small VM with a real
# SocketCAN vcan0: qemu, a Debian kernel with modules (vcan.ko), busybox,
# iproute2 + kmod (the guest runs the host's root filesystem, so `ip` and
# `modprobe` must exist on the host), and virtme-ng (in its own venv).
#
# Idempotent: when everything is present it prints one line and exits 0.
# Needs root (apt-get). Works on a fresh Debian/Ubuntu machine.
#
# Environment:
#   VNG_VENV      where virtme-ng is installed (default /opt/virtme-ng)
#   VNG_VERSION   pip requirement for virtme-ng (default virtme-ng==1.42)
set -euo pipefail

VNG_VENV="${VNG_VENV:-/opt/virtme-ng}"
VNG_VERSION="${VNG_VERSION:-virtme-ng==1.42}"
APT_PKGS=(qemu-system-x86 linux-image-amd64 busybox-static iproute2 kmod)

log() { printf 'hil/vm/setup.sh: %s\n' "$*"; }

# Newest kernel image that has a matching vcan module installed.
kernel_ok() {
    local img ver
    for img in /boot/vmlinuz-*; do
        [ -e "$img" ] || continue
        ver="${img#/boot/vmlinuz-}"
        if [ -r "$img" ] && find "/lib/modules/$ver" -name 'vcan.ko*' 2>/dev/null | grep -q .; then
            return 0
        fi
    done
    return 1
}

missing_pkgs() {
    local p
    for p in "${APT_PKGS[@]}"; do
        if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed'; then
            printf '%s\n' "$p"
        fi
    done
}

vng_ok() { [ -x "$VNG_VENV/bin/virtme-run" ] && "$VNG_VENV/bin/vng" --version >/dev/null 2>&1; }

mapfile -t MISSING < <(missing_pkgs)

if [ "${#MISSING[@]}" -eq 0 ] && kernel_ok && vng_ok; then
    log "already installed (apt: ${APT_PKGS[*]}; virtme-ng in $VNG_VENV); nothing to do"
    exit 0
fi

if [ "$(id -u)" -ne 0 ]; then
    log "error: must run as root to install: ${MISSING[*]:-} ${VNG_VENV}" >&2
    exit 1
fi

if [ "${#MISSING[@]}" -gt 0 ] || ! kernel_ok; then
    log "apt-get update"
    DEBIAN_FRONTEND=noninteractive apt-get update -q >/dev/null
    log "apt-get install ${APT_PKGS[*]} (missing: ${MISSING[*]:-kernel modules})"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
        "${APT_PKGS[@]}" >/dev/null
    kernel_ok || { log "error: no /boot/vmlinuz-* with a vcan module after install" >&2; exit 1; }
fi

if ! vng_ok; then
    # A dedicated venv, so the project's venv (and pyenv shims) stay untouched.
    PY="$(command -v python3 || true)"
    [ -n "$PY" ] || { log "error: python3 not found" >&2; exit 1; }
    if ! "$PY" -m venv --help >/dev/null 2>&1 || ! "$PY" -c 'import ensurepip' >/dev/null 2>&1; then
        log "apt-get install python3-venv (python3 has no venv/ensurepip)"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends python3-venv >/dev/null
    fi
    log "creating venv $VNG_VENV with $PY ($("$PY" -V 2>&1))"
    rm -rf "$VNG_VENV"
    "$PY" -m venv "$VNG_VENV"
    log "pip install $VNG_VERSION into $VNG_VENV"
    PIP_DISABLE_PIP_VERSION_CHECK=1 "$VNG_VENV/bin/pip" install -q "$VNG_VERSION"
    vng_ok || { log "error: vng/virtme-run not found in $VNG_VENV/bin after pip install" >&2; exit 1; }
fi

log "done: $("$VNG_VENV/bin/vng" --version 2>&1 | head -n1); $(qemu-system-x86_64 --version | head -n1)"
