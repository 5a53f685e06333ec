#!/usr/bin/env bash
# .ci/toolchains.sh: the C toolchains the export tests build with, from Debian packages (apt).
#
# One package a line in PACKAGES, with what needs it. Each is installed on its own: one that cannot
# be installed (no apt, no network, not root) is reported as SKIPPED and the tests that need it skip,
# each naming the missing tool; this script never fails CI. A failing test (a golden test that is not
# bit for bit) does, in pytest.
set -u

PACKAGES=(
    make            # tests/test_export_c.py: the exported Makefile (lib, example, test)
    gcc             # tests/test_export_c.py: the golden test, strict flags and ASan+UBSan
    clang           # tests/test_export_c.py: the golden test with clang
    cmake           # tests/test_export_c.py: cmake + ctest of the exported folder (the issue's "Done when")
    gcc-aarch64-linux-gnu    # tests/test_export_targets.py: aarch64 Linux golden test (-static)
    libc6-dev-arm64-cross    # tests/test_export_targets.py: its libc and libm
    gcc-arm-linux-gnueabihf  # tests/test_export_targets.py: armhf Linux golden test (-static)
    libc6-dev-armhf-cross    # tests/test_export_targets.py: its libc and libm
    qemu-user                # tests/test_export_targets.py: qemu-aarch64, qemu-arm run them
    gcc-arm-none-eabi        # tests/test_export_targets.py: Cortex-M7 bare-metal golden test
    libnewlib-arm-none-eabi  # tests/test_export_targets.py: newlib with semihosting (rdimon.specs)
    qemu-system-arm          # tests/test_export_targets.py: runs it on machine mps2-an500
    cppcheck                 # tests/test_misra.py: cppcheck --enable=all and its MISRA C:2012 addon
)

say() { echo "ci: toolchains: $*" >&2; }

missing=()
for pkg in "${PACKAGES[@]}"; do
    if dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
        say "$pkg already installed"
    else
        missing+=("$pkg")
    fi
done
[ "${#missing[@]}" -eq 0 ] && exit 0

if ! command -v apt-get > /dev/null; then
    say "SKIPPED ${missing[*]}: no apt-get on this machine (the tests needing them skip)"
    exit 0
fi
sudo=()
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo > /dev/null && sudo -n true 2> /dev/null; then
        sudo=(sudo -n)
    else
        say "SKIPPED ${missing[*]}: not root and no password-less sudo (the tests needing them skip)"
        exit 0
    fi
fi
log=$(mktemp)
"${sudo[@]}" apt-get update -qq > "$log" 2>&1 || say "apt-get update failed ($(tail -n 1 "$log")); trying the install anyway"
for pkg in "${missing[@]}"; do
    if DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "$pkg" > "$log" 2>&1; then
        say "installed $pkg"
    else
        say "SKIPPED $pkg: apt-get install failed: $(tail -n 1 "$log") (the tests needing it skip)"
    fi
done
rm -f "$log"
exit 0
