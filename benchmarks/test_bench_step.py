"""Figures 1-3: the controller step in an njit loop vs C, per call from Python vs plain Python, scaling with N.

Figure 1 is the N = 2 case of the loop benchmarks of figure 3 (same code):
``run_loop`` (a user's njit loop over 1e5 samples, see benchmarks/workloads.py)
against ``drsc_run`` (the C reference looping the same 1e5 samples in C).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from benchmarks.plain_python import PlainController
from benchmarks.workloads import AXES, N_LOOP, Workload, rounds, run_loop, run_loop_views
from drsc_rt.export import build

# ------------------------------------------------------------ figures 1 and 3


@pytest.fixture(scope="module", params=AXES, ids=lambda n: f"N{n}")
def workload(request):
    w = Workload(request.param)
    run_loop(*w.arrays, w.x_series[:10], w.y_series[:10])  # compile (or load) before timing
    w.rewind()
    return w


@pytest.fixture(scope="module")
def numba_outputs():
    """y_series of the numba loop per N, to check the C loop computed the same thing."""
    return {}


def test_step_loop_numba(benchmark, workload, numba_outputs):
    w = workload
    status = benchmark.pedantic(
        run_loop, args=(*w.arrays, w.x_series, w.y_series), setup=w.rewind, rounds=rounds(15, 10), warmup_rounds=1
    )
    assert status == 0, "the benchmark input must keep the controller healthy"
    numba_outputs[w.n_axes] = w.y_series.copy()
    benchmark.extra_info.update(figure="step_loop", impl="numba", n_axes=w.n_axes, n_steps=w.n_ticks)


def test_step_loop_c(benchmark, workload, clib, numba_outputs):
    w = workload
    status = benchmark.pedantic(
        build.run_ctypes,
        args=(clib, w.arrays, w.x_series, w.y_series),
        setup=w.rewind,
        rounds=rounds(15, 10),
        warmup_rounds=1,
    )
    assert status == 0
    if w.n_axes in numba_outputs:  # same work as the numba loop, to the last bit
        np.testing.assert_array_equal(w.y_series, numba_outputs[w.n_axes])
    benchmark.extra_info.update(figure="step_loop", impl="c", n_axes=w.n_axes, n_steps=w.n_ticks)


# ------------------------------------------------------------------ figure 2

N_CALLS = 2000  # samples replayed per round: the first move and the way back


@pytest.fixture(scope="module")
def per_call():
    w = Workload(2, n_ticks=N_LOOP)
    xs = w.x_series[:N_CALLS]
    return w, [np.ascontiguousarray(row) for row in xs], xs.tolist()


def _python_loop(step, xs):
    for x in xs:
        step(x)


def _noop(x):
    return 0


def test_call_empty_python_loop(benchmark, per_call):
    # the harness itself: a Python for loop calling a function that does nothing
    _, xs, _ = per_call
    benchmark.pedantic(_python_loop, args=(_noop, xs), rounds=rounds(30, 8), warmup_rounds=1)
    benchmark.extra_info.update(figure="per_call", impl="empty Python call", n_calls=len(xs))


def test_call_controller_step(benchmark, per_call):
    w, xs, _ = per_call
    ctrl = w.ctrl
    benchmark.pedantic(_python_loop, args=(ctrl.step, xs), setup=w.rewind, rounds=rounds(30, 8), warmup_rounds=1)
    assert ctrl.fault == 0
    benchmark.extra_info.update(figure="per_call", impl="Controller.step", n_calls=len(xs))


def _bound_loop(step, xb, xt):
    for a, b in xt:
        xb[0] = a
        xb[1] = b
        step()


def _kernel_loop(kernel, arrays, xs, y):
    for x in xs:
        kernel(*arrays, x, y)


def test_call_raw_kernel(benchmark, per_call):
    w, xs, _ = per_call
    y = np.zeros(2)
    benchmark.pedantic(
        _kernel_loop, args=(w.ctrl.kernel, w.arrays, xs, y), setup=w.rewind, rounds=rounds(30, 8), warmup_rounds=1
    )
    assert w.ctrl.fault == 0
    benchmark.extra_info.update(figure="per_call", impl="kernel(*arrays, x, y)", n_calls=len(xs))


def _bound_args_loop(step, xt):
    for a, b in xt:
        step(a, b)


def test_call_bound_step(benchmark, per_call):
    # the embedding path: step = ctrl.bind(x, y) once, then step(x1, x2) per sample
    w, xs, _ = per_call
    bound = w.ctrl.bind(np.zeros(2), np.zeros(2))
    xt = [(float(x[0]), float(x[1])) for x in xs]
    benchmark.pedantic(_bound_args_loop, args=(bound, xt), setup=w.rewind, rounds=rounds(30, 8), warmup_rounds=1)
    assert w.ctrl.fault == 0
    benchmark.extra_info.update(figure="per_call", impl="Controller.bind step(x1, x2)", n_calls=len(xs))


def _plain_loop(pc, xs, y):
    for x in xs:
        pc.step(x, y)


def test_call_plain_python(benchmark, per_call):
    w, _, xl = per_call
    y = [0.0, 0.0]

    def setup():
        w.rewind()
        return (PlainController.from_arrays(*w.arrays), xl, y), {}

    pc = benchmark.pedantic(_plain_loop, setup=setup, rounds=rounds(10, 3), warmup_rounds=0)
    assert pc is None
    benchmark.extra_info.update(figure="per_call", impl="plain Python", n_calls=len(xl))


def _ctypes_loop(fn, arg_list):
    for args in arg_list:
        fn(*args)


def _pointer_args(w, xs, y):
    return [build.step_args(w.arrays, x, y) for x in xs]


def test_call_c_ctypes(benchmark, per_call, clib):
    w, xs, _ = per_call
    y = np.zeros(2)
    arg_list = _pointer_args(w, xs, y)  # pointers computed once, as a C host would hold them
    fn = clib.drsc_step
    benchmark.pedantic(_ctypes_loop, args=(fn, arg_list), setup=w.rewind, rounds=rounds(30, 8), warmup_rounds=1)
    assert w.ctrl.fault == 0
    benchmark.extra_info.update(figure="per_call", impl="C drsc_step via ctypes", n_calls=len(xs))


def test_call_cfunc_ctypes(benchmark, per_call):
    from drsc_rt._cfunc import step_cfunc

    w, xs, _ = per_call
    y = np.zeros(2)
    arg_list = _pointer_args(w, xs, y)
    fn = build.STEP_PROTOTYPE(step_cfunc.address)
    benchmark.pedantic(_ctypes_loop, args=(fn, arg_list), setup=w.rewind, rounds=rounds(30, 8), warmup_rounds=1)
    assert w.ctrl.fault == 0
    benchmark.extra_info.update(figure="per_call", impl="numba @cfunc via ctypes", n_calls=len(xs))


# ------------------------------------------------------- paired (interleaved) ratios: figures 1 and 2
#
# On a shared machine a burst of load can hit every round of one benchmark
# and none of the other. The figure-1 and figure-2 ratios (and the CI guards
# on them) therefore come from rounds that alternate A, B, A, B, ...: both
# sides see the same disturbances, and each keeps its best round.


def _paired(runs, setup, n_rounds):
    """Best time of each callable in ``runs``, over n_rounds rounds that run them in turn."""
    best = [float("inf")] * len(runs)
    for _ in range(n_rounds):
        for j, run in enumerate(runs):
            setup()
            t0 = time.perf_counter()
            run()
            best[j] = min(best[j], time.perf_counter() - t0)
    return best


def test_paired_loop_numba_vs_c(benchmark, clib):
    w = Workload(2)
    for loop in (run_loop, run_loop_views):
        loop(*w.arrays, w.x_series[:10], w.y_series[:10])

    def numba_run():
        run_loop(*w.arrays, w.x_series, w.y_series)

    def views_run():
        run_loop_views(*w.arrays, w.x_series, w.y_series)

    def c_run():
        build.run_ctypes(clib, w.arrays, w.x_series, w.y_series)

    runs = (numba_run, views_run, c_run)
    t_nb, t_views, t_c = benchmark.pedantic(_paired, args=(runs, w.rewind, rounds(21, 15)), rounds=1)
    benchmark.extra_info.update(
        figure="paired_loop",
        impl="numba vs C",
        n_axes=2,
        numba_ns_per_step=t_nb / w.n_ticks * 1e9,
        views_ns_per_step=t_views / w.n_ticks * 1e9,
        c_ns_per_step=t_c / w.n_ticks * 1e9,
        ratio=t_nb / t_c,
        ratio_views=t_views / t_c,
    )


def test_paired_call_controller_vs_plain(benchmark, per_call):
    w, xs, xl = per_call
    ctrl = w.ctrl
    y_list = [0.0, 0.0]
    y = np.zeros(2)
    holder = {}

    def setup():
        w.rewind()
        holder["pc"] = PlainController.from_arrays(*w.arrays)

    def controller_run():
        _python_loop(ctrl.step, xs)

    def kernel_run():
        _kernel_loop(ctrl.kernel, w.arrays, xs, y)

    def plain_run():
        _plain_loop(holder["pc"], xl, y_list)

    # Controller.bind: the @cfunc through drsc_rt._bound (or cffi where that is not built), every
    # argument converted once; the positions passed per call (the embedding path), or written into
    # the bound input array first (two numpy item assignments per sample, in the timing)
    from drsc_rt import controller as controller_module

    xb = np.zeros(2)
    yb = np.zeros(2)
    bound = ctrl.bind(xb, yb)
    fast = controller_module._bound
    controller_module._bound = None
    try:
        bound_cffi = ctrl.bind(np.zeros(2), np.zeros(2))
    finally:
        controller_module._bound = fast
    xt = [(float(x[0]), float(x[1])) for x in xs]

    def bound_run():
        _bound_args_loop(bound, xt)

    def bound_fill_run():
        _bound_loop(bound, xb, xt)

    def cffi_run():
        _bound_args_loop(bound_cffi, xt)

    runs = (controller_run, kernel_run, plain_run, bound_run, bound_fill_run, cffi_run)
    t_ctrl, t_kernel, t_plain, t_bound, t_fill, t_cffi = benchmark.pedantic(
        _paired, args=(runs, setup, rounds(15, 10)), rounds=1
    )
    n = len(xs)
    benchmark.extra_info.update(
        figure="paired_call",
        impl="Controller.step, kernel, bind vs plain Python",
        bound_backend="drsc_rt._bound" if fast is not None else "cffi",
        controller_step_us=t_ctrl / n * 1e6,
        raw_kernel_us=t_kernel / n * 1e6,
        plain_python_us=t_plain / n * 1e6,
        speedup=t_plain / t_ctrl,
        speedup_raw_kernel=t_plain / t_kernel,
        bound_step_us=t_bound / n * 1e6,
        speedup_bound=t_plain / t_bound,
        bound_fill_us=t_fill / n * 1e6,
        speedup_bound_fill=t_plain / t_fill,
        bound_cffi_us=t_cffi / n * 1e6,
        speedup_bound_cffi=t_plain / t_cffi,
    )
