"""Profile targets for the figures that miss their goals (run under perf; see docs/benchmarks.md).

    NUMBA_CACHE_DIR=$(mktemp -d) \
        perf record -g -o /tmp/perf.loop.data python3 -m benchmarks.profile_step loop
    perf report -i /tmp/perf.loop.data --no-children --sort symbol

    NUMBA_CACHE_DIR=$(mktemp -d) \
        perf record -g -o /tmp/perf.call.data python3 -m benchmarks.profile_step call

``loop``: the njit loop of figure 1 (2 axes, 1e5 samples) repeated for a
few seconds; ``call``: ``Controller.step`` from Python (figure 2) repeated.
perf cannot name numba's machine code by itself, so this script writes
/tmp/perf-<pid>.map (perf's JIT symbol map) with the address of every
function of the compiled libraries; that needs code compiled in this
process, hence the empty NUMBA_CACHE_DIR.
"""

from __future__ import annotations

import os
import sys
import time

from benchmarks.workloads import Workload, run_loop


def write_perf_map(dispatchers) -> int:
    """Append every function of the dispatchers' compiled libraries to /tmp/perf-<pid>.map; return the count."""
    spans = {}
    for disp in dispatchers:
        for cres in disp.overloads.values():
            lib = cres.library
            module = getattr(lib, "_final_module", None)
            if module is None:  # loaded from the cache: no module to enumerate
                continue
            for fn in module.functions:
                if fn.is_declaration:
                    continue
                addr = lib.get_pointer_to_function(fn.name)
                if addr:
                    spans[addr] = fn.name
    starts = sorted(spans)
    with open(f"/tmp/perf-{os.getpid()}.map", "a") as f:
        for a, b in zip(starts, [*starts[1:], starts[-1] + 4096], strict=True):
            f.write(f"{a:x} {min(b - a, 1 << 16):x} {spans[a]}\n")
    return len(starts)


def main(argv: list[str]) -> int:
    what = argv[0] if argv else "loop"
    seconds = float(argv[1]) if len(argv) > 1 else 5.0
    w = Workload(2)
    run_loop(*w.arrays, w.x_series[:10], w.y_series[:10])
    w.ctrl.step(w.x_series[0])
    w.rewind()
    from drsc_rt import _kernels

    print(f"perf map: {write_perf_map([run_loop, _kernels.step])} functions", file=sys.stderr)
    end = time.perf_counter() + seconds
    n = 0
    if what == "loop":
        while time.perf_counter() < end:
            w.rewind()
            run_loop(*w.arrays, w.x_series, w.y_series)
            n += w.n_ticks
    elif what == "call":
        xs = list(w.x_series[:2000])
        step = w.ctrl.step
        while time.perf_counter() < end:
            w.rewind()
            for x in xs:
                step(x)
            n += len(xs)
    else:
        raise SystemExit(f"unknown target {what!r}: loop or call")
    print(f"{what}: {n} steps in {seconds:g} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
