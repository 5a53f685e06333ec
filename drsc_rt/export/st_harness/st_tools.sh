#!/usr/bin/env bash
# MATIEC's iec2c for the ST export's proof (drsc export st; tests/test_export_st.py; .ci/run).
#
#   st_tools.sh iec2c          print the path of iec2c, building it once when missing
#   st_tools.sh golden DIR     compile DIR/DRSC_*.st with iec2c, the generated C with harness.c,
#                              run the golden test of DIR/test/ bit for bit (exit 0 = passed); with
#                              DIR/test/golden_start.csv the FB starts there (start_here)
#
# iec2c: $IEC2C if set, else the cache ${DRSC_MATIEC_HOME:-$HOME/.cache/drsc/matiec}, built there
# from MATIEC's source snapshot by its own build.sh: the folder $MATIEC_SRC, else
# ../shared/tools/matiec beside the repository (it installs flex, bison, autoconf, automake with
# apt-get when missing). Exit 3 when iec2c cannot be had (the message says why): callers skip.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
CC="${CC:-cc}"

find_iec2c() {
    if [ -n "${IEC2C:-}" ]; then
        [ -x "$IEC2C" ] || { echo "st_tools: IEC2C=$IEC2C is not an executable" >&2; return 3; }
        echo "$IEC2C"; return 0
    fi
    local prefix="${DRSC_MATIEC_HOME:-$HOME/.cache/drsc/matiec}"
    if [ -x "$prefix/matiec/iec2c" ]; then echo "$prefix/matiec/iec2c"; return 0; fi
    local src="${MATIEC_SRC:-}"
    if [ -z "$src" ]; then
        local root
        root="$(cd "$here/../../.." && pwd)"
        src="$root/../shared/tools/matiec"
    fi
    if [ ! -f "$src/build.sh" ] || [ ! -f "$src/matiec-src.tar.gz" ]; then
        echo "st_tools: no MATIEC source (build.sh and matiec-src.tar.gz) in $src; set MATIEC_SRC or IEC2C" >&2
        return 3
    fi
    echo "st_tools: building iec2c into $prefix (once; about a minute)" >&2
    bash "$src/build.sh" "$prefix" || { echo "st_tools: building iec2c failed (see $prefix/build.log)" >&2; return 3; }
}

golden() {
    local dir="$1" iec2c lib st fb n build
    iec2c="$(find_iec2c)" || exit 3
    lib="$(dirname "$iec2c")/lib"
    st="$(ls "$dir"/DRSC_*.st 2>/dev/null | head -n 1)"
    [ -n "$st" ] || { echo "st_tools: no DRSC_*.st in $dir" >&2; exit 2; }
    fb="$(basename "$st" .st)"
    n="$(head -n 1 "$dir/test/golden_in.csv" | tr ',' '\n' | grep -c '^x[0-9]')"
    build="$dir/test/build"
    rm -rf "$build"; mkdir -p "$build/c"
    cat "$st" "$dir/test/iec2c_main.st" > "$build/all.st"
    "$iec2c" -I "$lib" -T "$build/c" "$build/all.st" > "$build/iec2c.log" 2>&1 || {
        echo "st_tools: iec2c refused $st:" >&2; grep -i error "$build/iec2c.log" | head -n 20 >&2; exit 1; }
    # -ffp-contract=off: no fused multiply-add (gcc contracts a*b+c on FMA targets by default),
    # -fno-fast-math: IEEE semantics; both as for the C library, so the golden can hold bit for bit
    # -DDRSC_FPE_TRAP: invalid, division by zero and overflow trap (x86 glibc) or are checked (drsc_fpe.h)
    "$CC" -std=gnu99 -O2 -ffp-contract=off -fno-fast-math -DDRSC_FPE_TRAP -DDRSC_FB="$fb" -DDRSC_N_AXES="$n" \
        -I "$lib/C" -I "$build/c" -I "$here/../templates/test" "$here/harness.c" -lm -o "$build/harness" \
        2> "$build/cc.log" || {
        echo "st_tools: the C of iec2c did not compile:" >&2; head -n 20 "$build/cc.log" >&2; exit 1; }
    local rc=0 extra=()
    # a commanded golden: the FB's move_* and halt_* inputs; a start where the axes are
    [ ! -f "$dir/test/golden_commands.csv" ] || extra+=("$dir/test/golden_commands.csv")
    [ ! -f "$dir/test/golden_start.csv" ] || extra+=("$dir/test/golden_start.csv")
    "$build/harness" "$dir/test/golden_in.csv" "$dir/test/golden_out.csv" "${extra[@]}" || rc=$?
    [ "$rc" -ne 136 ] || echo "st_tools: SIGFPE: a call of the FB raised a trapped floating-point exception" >&2
    return "$rc"
}

case "${1:-}" in
    iec2c) find_iec2c ;;
    golden) [ $# -eq 2 ] || { echo "usage: st_tools.sh golden DIR" >&2; exit 2; }; golden "$2" ;;
    *) echo "usage: st_tools.sh iec2c | golden DIR" >&2; exit 2 ;;
esac
