#!/usr/bin/env bash
# CI: the cross toolchains and emulators the export tests use, from Debian packages (issue 10, item 2).
# Tolerant: a package that cannot be installed (no root, no network, not in this release) is reported
# here and the tests that need it skip, naming the missing tool; this script itself never fails CI.
# One `install_or_report PKG...` line per group: add yours as a line of its own.
set -u

if [ "$(id -u)" -eq 0 ]; then SUDO=""; elif command -v sudo >/dev/null 2>&1; then SUDO="sudo -n"; else SUDO=none; fi

apt_ready=0
if [ "$SUDO" != none ] && command -v apt-get >/dev/null 2>&1; then
    if $SUDO apt-get update -qq >/dev/null 2>&1; then apt_ready=1; else echo "toolchains: apt-get update failed" >&2; fi
else
    echo "toolchains: no apt-get as root here: nothing installed" >&2
fi

install_or_report() {
    local pkg
    for pkg in "$@"; do
        if dpkg -s "$pkg" >/dev/null 2>&1; then
            continue
        fi
        if [ "$apt_ready" -eq 1 ] && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "$pkg" >/dev/null 2>&1; then
            echo "toolchains: installed $pkg" >&2
        else
            echo "toolchains: NOT INSTALLED: $pkg (the tests that need it will skip)" >&2
        fi
    done
}

# ARM: Linux aarch64 / armhf under qemu-user, Cortex-M7 bare metal under qemu-system-arm (tests/test_export_targets.py)
install_or_report gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user
install_or_report gcc-arm-linux-gnueabihf libc6-dev-armhf-cross
install_or_report gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm
exit 0
