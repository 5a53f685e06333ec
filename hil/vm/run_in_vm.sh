#!/usr/bin/env bash
# Run CMD... inside a small virtme-ng VM that has a real SocketCAN vcan0.
#
#   hil/vm/run_in_vm.sh python3 -m pytest tests/test_something.py
#
# The guest runs the host's own root filesystem read-only over 9p (with
# /etc, /usr, /var, /opt, /home, /tmp as throw-away overlays and /var/tmp
# empty); the repo, NUMBA_CACHE_DIR and a private state folder are mounted
# read-write at the same paths, so the guest uses the caller's python3/venv,
# the repo's files and numba's compile cache. Writes anywhere else are lost.
#
# In the guest, before CMD: modprobe vcan; ip link add dev vcan0 type vcan;
# ip link set up vcan0.  CMD runs in the repo's top folder with the caller's
# PATH (the caller's python3 first), VIRTUAL_ENV, NUMBA_CACHE_DIR (default
# <repo>/.ci/numba-cache), NUMBA_CPU_NAME=generic and TEST_VCAN=1.
#
# Exit status: CMD's own exit status (written by the guest to a file in the
# state folder and read back here, independent of vng's exit code), or
#   124  the VM did not finish within VM_TIMEOUT seconds
#   125  the VM did not boot (within VM_BOOT_TIMEOUT), vcan0 could not be
#        created, setup is missing, or CMD's status
#        was lost (guest crash); a message on stderr says which
#
# Environment (all optional):
#   VM_TIMEOUT   seconds for the whole VM run, boot included (default 900)
#   VM_BOOT_TIMEOUT  seconds until the guest script must have started (default 300)
#   VM_KERNEL    kernel image (default: newest /boot/vmlinuz-* with modules)
#   VM_MEMORY    guest memory (default 2G)
#   VM_CPUS      guest CPUs (default: host CPU count)
#   VM_KVM=1     try KVM instead of software emulation (hangs at boot on
#                nested machines such as this project's; default off)
#   VM_PASS_ENV  extra space-separated variable names to pass to the guest
#   VM_PY_CACHE=0  do not re-mount the Python installation with caching
#   VM_DEBUG=1   print the generated guest script
#   VNG_VENV     where hil/vm/setup.sh installed virtme-ng (default /opt/virtme-ng)
set -euo pipefail

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
REPO="$(cd "$HERE/../.." && pwd)"

say() { printf 'run_in_vm: %s\n' "$*" >&2; }
die() { local rc="$1"; shift; say "ERROR: $*"; exit "$rc"; }

[ "$#" -ge 1 ] || die 2 "usage: hil/vm/run_in_vm.sh CMD [ARGS...]"

VM_TIMEOUT="${VM_TIMEOUT:-900}"
VM_BOOT_TIMEOUT="${VM_BOOT_TIMEOUT:-300}"
VM_MEMORY="${VM_MEMORY:-2G}"
VM_CPUS="${VM_CPUS:-$(nproc)}"
VNG_VENV="${VNG_VENV:-/opt/virtme-ng}"

# --- virtme-ng: vng execs virtme-run by name, so its bin folder goes on PATH
if [ -x "$VNG_VENV/bin/vng" ]; then
    VNG_BIN="$VNG_VENV/bin"
elif command -v vng >/dev/null 2>&1 && command -v virtme-run >/dev/null 2>&1; then
    VNG_BIN="$(dirname "$(command -v vng)")"
else
    die 125 "virtme-ng not found in $VNG_VENV/bin nor on PATH; run hil/vm/setup.sh (as root) first"
fi
command -v qemu-system-x86_64 >/dev/null 2>&1 || die 125 "qemu-system-x86_64 not found; run hil/vm/setup.sh first"
for tool in ip modprobe; do
    # The guest runs the host's root filesystem, so these must be on the host.
    PATH="$PATH:/usr/sbin:/sbin" command -v "$tool" >/dev/null 2>&1 \
        || die 125 "'$tool' not found on the host (the guest needs it); run hil/vm/setup.sh first"
done

# --- kernel: newest /boot/vmlinuz-* whose modules (with vcan) are installed
if [ -n "${VM_KERNEL:-}" ]; then
    KERNEL="$VM_KERNEL"
else
    KERNEL=""
    while IFS= read -r img; do
        ver="${img#/boot/vmlinuz-}"
        if [ -r "$img" ] && [ -d "/lib/modules/$ver" ]; then KERNEL="$img"; fi
    done < <(find /boot -maxdepth 1 -name 'vmlinuz-*' 2>/dev/null | sort -V)
fi
{ [ -n "$KERNEL" ] && [ -r "$KERNEL" ]; } || die 125 "no readable /boot/vmlinuz-* with matching /lib/modules/<version>; run hil/vm/setup.sh first"
# An x86 bzImage carries "HdrS" at offset 0x202; qemu hangs on anything else.
[ "$(dd if="$KERNEL" bs=1 skip=514 count=4 2>/dev/null | tr -d '\0')" = HdrS ] \
    || die 125 "$KERNEL is not an x86 bzImage kernel"
KVER="${KERNEL##*/vmlinuz-}"
if ! find "/lib/modules/$KVER" -name 'vcan.ko*' 2>/dev/null | grep -q .; then
    say "warning: no vcan.ko under /lib/modules/$KVER (modprobe vcan will fail unless vcan is built in)"
fi

# --- the caller's python3 (resolved through pyenv shims to the real binary)
PY="$(command -v python3 || true)"
[ -n "$PY" ] || die 125 "python3 not on PATH"
PY_REAL="$("$PY" -c 'import sys; print(sys.executable)')"
PY_DIR="$(dirname "$PY_REAL")"
GUEST_PATH="$PY_DIR:$PATH:/usr/local/sbin:/usr/sbin:/sbin"

# --- numba's cache: shared with the host; generic CPU so host and guest match
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-$REPO/.ci/numba-cache}"
export NUMBA_CPU_NAME=generic
export TEST_VCAN=1
mkdir -p "$NUMBA_CACHE_DIR"
NUMBA_CACHE_DIR="$(cd "$NUMBA_CACHE_DIR" && pwd)"

# --- private state folder, shared read-write with the guest
STATE="$(mktemp -d "${TMPDIR:-/tmp}/run_in_vm.XXXXXX")"
STATE="$(cd "$STATE" && pwd -P)"
trap 'rm -rf "$STATE"' EXIT

# --- the Python installation(s), exported again as read-only 9p with the
# guest's page cache on (cache=loose): vng's root mount has no cache, so each
# of import's many stat/open calls is a round trip to the host; this makes
# "import numba" about 3-5x faster in the guest. Skipped for /, /usr, paths
# with unusual characters (vng passes options through sh) and for anything
# that would cover the read-write mounts. VM_PY_CACHE=0 turns it off.
PY_MOUNTS=()
if [ "${VM_PY_CACHE:-1}" = 1 ]; then
    while IFS= read -r prefix; do
        case "$prefix" in /|/usr|/usr/|''|*[!A-Za-z0-9_./+-]*) continue ;; esac
        covers=0
        for rw in "$REPO" "$STATE" "$NUMBA_CACHE_DIR"; do
            case "$rw/" in "$prefix"/*) covers=1 ;; esac
        done
        [ "$covers" = 0 ] && [ -d "$prefix" ] && PY_MOUNTS+=("$prefix")
    done < <("$PY_REAL" -c 'import os, sys
for p in sorted({os.path.realpath(sys.base_prefix), os.path.realpath(sys.prefix)}, key=len):
    print(p)')
fi
QEMU_OPTS=""
for i in "${!PY_MOUNTS[@]}"; do
    QEMU_OPTS="$QEMU_OPTS -fsdev local,id=rvmpy$i,path=${PY_MOUNTS[$i]},security_model=none,readonly=on,multidevs=remap"
    QEMU_OPTS="$QEMU_OPTS -device virtio-9p-pci,fsdev=rvmpy$i,mount_tag=rvmpy$i"
done

# --- the script the guest runs
{
    printf '#!/bin/bash\n# generated by hil/vm/run_in_vm.sh\nset -u\n'
    printf 'STATE=%q\nREPO=%q\nPY_EXPECTED=%q\n' "$STATE" "$REPO" "$PY_REAL"
    printf 'export PATH=%q\n' "$GUEST_PATH"
    for name in TEST_VCAN VIRTUAL_ENV HOME USER LANG LC_ALL LC_CTYPE TZ CI PYTHONPATH PYTHONHASHSEED \
                PYTHONDONTWRITEBYTECODE PYTHONUNBUFFERED PYTEST_ADDOPTS PYENV_ROOT PYENV_VERSION \
                ${VM_PASS_ENV:-} $(compgen -e | grep -E '^NUMBA_' || true); do
        if [ -n "${!name+x}" ]; then printf 'export %s=%q\n' "$name" "${!name}"; fi
    done
    # shellcheck disable=SC2016  # expanded in the guest
    printf '%s\n' \
        'date +%s.%N > "$STATE/booted"' \
        'echo "run_in_vm[guest]: up, kernel $(uname -r), $(nproc) CPU(s)"' \
        '[ -d /dev/shm ] || mkdir -p /dev/shm' \
        'mountpoint -q /dev/shm || mount -t tmpfs -o mode=1777 shm /dev/shm' \
        'if ! { modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0; } > "$STATE/vcan.log" 2>&1; then' \
        '    echo "run_in_vm[guest]: vcan0 setup failed:"; cat "$STATE/vcan.log"' \
        '    touch "$STATE/vcan_failed"; sync; exit 1' \
        'fi' \
        'echo "run_in_vm[guest]: vcan0 up: $(ip -br link show vcan0)"'
    for i in "${!PY_MOUNTS[@]}"; do
        printf 'mount -t 9p -o trans=virtio,version=9p2000.L,cache=loose,msize=512000,ro rvmpy%d %q \\\n' "$i" "${PY_MOUNTS[$i]}"
        printf '    || echo "run_in_vm[guest]: warning: cached mount of %s failed (imports will be slower)"\n' "${PY_MOUNTS[$i]}"
    done
    # shellcheck disable=SC2016  # expanded in the guest
    printf '%s\n' \
        'PY_GUEST="$(command -v python3 || true)"' \
        '[ "$PY_GUEST" = "$PY_EXPECTED" ] || echo "run_in_vm[guest]: warning: python3 is $PY_GUEST, expected $PY_EXPECTED"' \
        'cd "$REPO" || exit 1' \
        'date +%s.%N > "$STATE/started"'
    printf '%q ' "$@"
    printf '\n'
    # shellcheck disable=SC2016  # expanded in the guest
    printf '%s\n' \
        'rc=$?' \
        'echo "$rc" > "$STATE/status.tmp" && mv "$STATE/status.tmp" "$STATE/status"' \
        'sync' \
        'exit "$rc"'
} > "$STATE/guest.sh"
chmod +x "$STATE/guest.sh"
if [ "${VM_DEBUG:-0}" = 1 ]; then say "guest script:"; sed 's/^/    /' "$STATE/guest.sh" >&2; fi

VNG_ARGS=(--run "$KERNEL" --user root --memory "$VM_MEMORY" --cpus "$VM_CPUS"
          --rwdir "$REPO" --rwdir "$STATE" --cwd "$REPO")
case "$NUMBA_CACHE_DIR/" in
    "$REPO"/*) ;;                                  # already inside the repo mount
    *) VNG_ARGS+=(--rwdir "$NUMBA_CACHE_DIR") ;;
esac
if [ "${VM_KVM:-0}" = 1 ]; then
    say "VM_KVM=1: trying KVM (known to hang at boot on nested machines)"
else
    VNG_ARGS+=(--disable-kvm)
fi
VNG_ARGS+=(--exec "$STATE/guest.sh")
[ -z "$QEMU_OPTS" ] || VNG_ARGS+=(--qemu-opts="${QEMU_OPTS# }")   # must stay last

say "kernel $KERNEL ($KVER), $("$VNG_BIN/vng" --version 2>&1 | head -n1), $(qemu-system-x86_64 --version | head -n1)"
say "guest: ${VM_CPUS} CPU(s), ${VM_MEMORY} RAM, timeout ${VM_TIMEOUT}s, python3 $PY_REAL"
say "NUMBA_CACHE_DIR=$NUMBA_CACHE_DIR NUMBA_CPU_NAME=generic TEST_VCAN=1; in $REPO: $*"
[ "${#PY_MOUNTS[@]}" -eq 0 ] || say "page-cached read-only mounts of: ${PY_MOUNTS[*]}"

# qemu opens /proc/self/fd/1 and /proc/self/fd/2 itself (O_TRUNC, offset 0):
# if they were regular files, the guest's output would overwrite the caller's
# log. Hand it FIFOs instead, drained by cat into the real stdout/stderr.
mkfifo "$STATE/.out" "$STATE/.err"
cat "$STATE/.out" & CAT_OUT=$!
cat "$STATE/.err" >&2 & CAT_ERR=$!

T0="$(date +%s.%N)"
# timeout(1) puts itself and its children (vng, qemu) in their own process
# group and, on expiry or on SIGTERM, signals that whole group.
PATH="$VNG_BIN:$PATH" timeout --kill-after=15 "$VM_TIMEOUT" "$VNG_BIN/vng" "${VNG_ARGS[@]}" \
    </dev/null >"$STATE/.out" 2>"$STATE/.err" &
VNG_PID=$!
# On any early exit: stop the VM (timeout's process group is ours), give it
# 5 s, then SIGKILL what is left, and remove the state folder.
# shellcheck disable=SC2317  # called from the EXIT trap
stop_vm() {
    kill -TERM -- "-$VNG_PID" 2>/dev/null || kill -TERM "$VNG_PID" 2>/dev/null || true
    for _ in $(seq 1 25); do kill -0 -- "-$VNG_PID" 2>/dev/null || break; sleep 0.2; done
    kill -KILL -- "-$VNG_PID" 2>/dev/null || true
    rm -rf "$STATE"
}
trap stop_vm EXIT
trap 'say "interrupted: stopping the VM"; exit 130' INT TERM

# Watchdog on the host clock (the emulated guest's clock drifts): note when
# the guest script starts and when CMD ends; stop a VM that does not boot.
BOOTED_AT="" DONE_AT="" BOOT_TIMED_OUT=0
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }
while kill -0 "$VNG_PID" 2>/dev/null; do
    NOW="$(date +%s.%N)"
    if [ -z "$BOOTED_AT" ]; then
        if [ -e "$STATE/booted" ]; then
            BOOTED_AT="$NOW"
        elif awk -v a="$T0" -v b="$NOW" -v t="$VM_BOOT_TIMEOUT" 'BEGIN { exit !(b - a > t) }'; then
            BOOT_TIMED_OUT=1
            kill -TERM "$VNG_PID" 2>/dev/null || true
            break
        fi
    fi
    if [ -z "$DONE_AT" ] && { [ -e "$STATE/status" ] || [ -e "$STATE/vcan_failed" ]; }; then
        DONE_AT="$NOW"
    fi
    sleep 0.2
done
set +e
wait "$VNG_PID"
VNG_RC=$?
set -e
# vng can die before its qemu child: wait for timeout's process group (ours)
# to empty, then SIGKILL what is left, so no VM outlives this script.
for _ in $(seq 1 50); do kill -0 -- "-$VNG_PID" 2>/dev/null || break; sleep 0.2; done
kill -KILL -- "-$VNG_PID" 2>/dev/null || true
T1="$(date +%s.%N)"
wait "$CAT_OUT" "$CAT_ERR" 2>/dev/null || true
trap 'rm -rf "$STATE"' EXIT
[ -n "$BOOTED_AT" ] || [ ! -e "$STATE/booted" ] || BOOTED_AT="$T1"
[ -n "$DONE_AT" ] || [ ! -e "$STATE/status" ] || DONE_AT="$T1"

if [ -n "$BOOTED_AT" ]; then
    TIMING="boot to guest script $(elapsed "$T0" "$BOOTED_AT") s"
    if [ -n "$DONE_AT" ]; then
        TIMING="$TIMING, vcan setup + CMD $(elapsed "$BOOTED_AT" "$DONE_AT") s, power-off $(elapsed "$DONE_AT" "$T1") s"
    fi
    say "timing: $TIMING (host clock, +-0.2 s)"
fi
if [ "$BOOT_TIMED_OUT" = 1 ]; then
    die 125 "the VM did not boot within VM_BOOT_TIMEOUT=${VM_BOOT_TIMEOUT}s (kernel $KERNEL; vng exit $VNG_RC)"
fi
if { [ "$VNG_RC" -eq 124 ] || [ "$VNG_RC" -eq 137 ]; } && [ ! -e "$STATE/status" ]; then
    if [ -e "$STATE/booted" ]; then
        die 124 "timed out after VM_TIMEOUT=${VM_TIMEOUT}s (VM booted; CMD still running): $*"
    fi
    die 124 "timed out after VM_TIMEOUT=${VM_TIMEOUT}s: the VM did not boot (kernel $KERNEL)"
fi
[ -e "$STATE/booted" ] || die 125 "the VM did not boot or could not run the guest script (vng exit $VNG_RC, kernel $KERNEL)"
[ ! -e "$STATE/vcan_failed" ] || die 125 "vcan0 could not be created in the guest: $(tr '\n' ' ' < "$STATE/vcan.log")"
[ -e "$STATE/status" ] || die 125 "CMD's exit status was lost (guest crashed or powered off early; vng exit $VNG_RC): $*"

RC="$(cat "$STATE/status")"
case "$RC" in ''|*[!0-9]*) die 125 "bad status file content '$RC'" ;; esac
if [ "$RC" != "$VNG_RC" ]; then
    say "note: vng exited $VNG_RC, CMD exited $RC; using CMD's"
fi
say "CMD exited $RC; VM total $(elapsed "$T0" "$T1") s"
exit "$RC"
