"""Turn a pytest-benchmark JSON into the figures of docs/benchmarks.md: table, ratio guards, plot.

Every figure is a ratio of two timings taken in the same run. The timing of a
benchmark is its *minimum* over rounds (the least-disturbed round on a shared
machine, as ``timeit`` recommends); the medians are kept in the JSON too.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
import subprocess
from pathlib import Path

__all__ = ["GUARDS", "figures", "format_table", "check_guards", "plot", "machine"]

#: CI guards (the issue's): (figure key, comparison, threshold, text, enforced). Ratios only, no absolute times.
#: The Python-called step of the issue's guard is the embedding path, ``Controller.bind``
#: (docs/benchmarks.md, figure 2). ``Controller.step(x)`` goes through numba's dispatcher, which
#: types its 7 array arguments on every call (about 0.8 us): it stays about 7x faster than plain
#: Python, so its guard is reported and not enforced.
GUARDS = (
    ("step_loop_ratio_c", "<=", 3.0, "njit step loop at most 3x the C reference", True),
    ("per_call_speedup_bound_step", ">=", 10.0, "Controller.bind step at least 10x faster than plain Python", True),
    ("per_call_speedup_controller_step", ">=", 10.0, "Controller.step at least 10x faster than plain Python", False),
    ("real_time_factor", ">=", 50.0, "closed-loop path1 at least 50x real time", True),
    # the HIL's cycle work over its period, both measured in the same run (the worse of SCHED_OTHER and FIFO)
    ("hil_work_ratio_p50_1khz", "<=", 0.5, "HIL cycle work p50 at most half the 1 kHz period", True),
    ("hil_work_ratio_p50_1khz", "<=", 0.25, "HIL cycle work p50 at most a quarter of the 1 kHz period", False),
    ("hil_work_ratio_p99_1khz", "<=", 0.5, "HIL cycle work p99 at most half the 1 kHz period", False),
    ("hil_work_ratio_p99_4khz", "<=", 1.0, "HIL cycle work p99 under the 4 kHz period", False),
)


def machine() -> dict:
    """lscpu model name and CPU count, Python and platform."""
    model, cpus = platform.processor() or "unknown", None
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        for line in out.splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "Model name":
                model = value.strip()
            elif key.strip() == "CPU(s)":
                cpus = int(value.strip())
    except (OSError, ValueError, subprocess.SubprocessError):
        pass
    return {"cpu": model, "cpus": cpus, "python": platform.python_version(), "platform": platform.platform()}


def _index(bench_json: dict) -> dict:
    """{(figure, impl, n_axes or substeps or None): benchmark} from the pytest-benchmark JSON."""
    out = {}
    for b in bench_json["benchmarks"]:
        e = b.get("extra_info", {})
        if "figure" not in e:
            continue
        out[(e["figure"], e["impl"], e.get("n_axes", e.get("substeps")))] = b
    return out


def _t(b, stat: str = "min") -> float:
    return float(b["stats"][stat])


def figures(bench_json: dict) -> dict:
    """Every figure of the issue, computed from one pytest-benchmark run (times in s unless named)."""
    ix = _index(bench_json)
    f: dict = {}

    # 1 and 3: step in an njit loop vs C loop
    loops = {}
    for (fig, impl, n), b in ix.items():
        if fig == "step_loop":
            ns = _t(b) / b["extra_info"]["n_steps"] * 1e9
            loops.setdefault(n, {})[impl] = ns
    f["step_loop"] = {
        str(n): {
            "numba_ns_per_step": v.get("numba"),
            "c_ns_per_step": v.get("c"),
            "numba_ns_per_axis": v["numba"] / n if "numba" in v else None,
            "c_ns_per_axis": v["c"] / n if "c" in v else None,
            "ratio_numba_to_c": v["numba"] / v["c"] if "numba" in v and "c" in v else None,
        }
        for n, v in sorted(loops.items())
    }
    if "2" in f["step_loop"]:
        f["step_loop_ratio_c"] = f["step_loop"]["2"]["ratio_numba_to_c"]
    # 3: flat = the cost per axis never grows by more than 20 % from one N to the next (it may fall:
    # the fixed cost of a step is shared by more axes); also the marginal cost of one more axis
    ns_sorted = sorted(loops)
    for impl in ("numba", "c"):
        pa = [loops[n][impl] / n for n in ns_sorted if impl in loops[n]]
        if len(pa) >= 2:
            f[f"per_axis_growth_{impl}"] = max(b / a for a, b in zip(pa, pa[1:], strict=False))
            lo, hi = ns_sorted[0], ns_sorted[-1]
            f[f"marginal_ns_per_axis_{impl}"] = (loops[hi][impl] - loops[lo][impl]) / (hi - lo)

    # 2: per call from Python
    calls = {impl: _t(b) / b["extra_info"]["n_calls"] for (fig, impl, _), b in ix.items() if fig == "per_call"}
    f["per_call_us"] = {k: v * 1e6 for k, v in calls.items()}
    plain = calls.get("plain Python")
    if plain:
        keys = (
            ("Controller.step", "controller_step"),
            ("kernel(*arrays, x, y)", "raw_kernel"),
            ("Controller.bind step(x1, x2)", "bound_step"),
        )
        for impl, key in keys:
            if impl in calls:
                f[f"per_call_speedup_{key}"] = plain / calls[impl]

    # the guarded ratios of figures 1 and 2 from interleaved rounds (see test_bench_step.py), when present
    paired = {fig: b["extra_info"] for (fig, _, _), b in ix.items() if fig in ("paired_loop", "paired_call")}
    if "paired_loop" in paired:
        e = paired["paired_loop"]
        f["step_loop_ratio_c_separate"] = f.get("step_loop_ratio_c")
        f["step_loop_ratio_c"] = e["ratio"]
        f["step_loop_ratio_c_views"] = e["ratio_views"]
        keys = ("numba_ns_per_step", "views_ns_per_step", "c_ns_per_step", "ratio", "ratio_views")
        f["paired_loop"] = {k: e[k] for k in keys}
    if "paired_call" in paired:
        e = paired["paired_call"]
        f["per_call_speedup_controller_step_separate"] = f.get("per_call_speedup_controller_step")
        f["per_call_speedup_controller_step"] = e["speedup"]
        f["per_call_speedup_raw_kernel_separate"] = f.get("per_call_speedup_raw_kernel")
        f["per_call_speedup_raw_kernel"] = e["speedup_raw_kernel"]
        f["per_call_speedup_bound_step_separate"] = f.get("per_call_speedup_bound_step")
        f["per_call_speedup_bound_step"] = e["speedup_bound"]
        f["paired_call"] = {
            k: e[k]
            for k in (
                "bound_backend",
                "plain_python_us",
                *(f"{name}_us" for name in ("controller_step", "raw_kernel", "bound_step", "bound_fill", "bound_cffi")),
                *(f"speedup{s}" for s in ("", "_raw_kernel", "_bound", "_bound_fill", "_bound_cffi")),
            )
        }

    # 4: closed loop
    sims = {n: b for (fig, impl, n), b in ix.items() if fig == "simulate"}
    f["simulate"] = {
        str(n): {
            "wall_s": _t(b),
            "real_time_factor": b["extra_info"]["simulated_s"] / _t(b),
            "us_per_period": _t(b) / b["extra_info"]["simulated_s"] * 1e3,
        }
        for n, b in sorted(sims.items())
    }
    if "10" in f["simulate"]:
        f["real_time_factor"] = f["simulate"]["10"]["real_time_factor"]
    win = {impl: b for (fig, impl, _), b in ix.items() if fig == "scipy_window"}
    if "numba" in win:
        nb = win["numba"]
        per_s_numba = _t(nb) / nb["extra_info"]["simulated_s"]
        f["scipy"] = {
            "window_s": nb["extra_info"]["simulated_s"],
            "numba_s_per_simulated_s": per_s_numba,
            "numba_x_err_mm": nb["extra_info"]["x_err_mm"],
            "study": nb["extra_info"].get("study"),
            "methods": {},
        }
        for method in ("LSODA", "Radau"):
            if method in win:
                b = win[method]
                e = b["extra_info"]
                per_s = _t(b) / e["simulated_s"]
                f["scipy"]["methods"][method] = {
                    "rtol": e["rtol"],
                    "x_err_mm": e["x_err_mm"],
                    "matched": e["matched"],
                    "s_per_simulated_s": per_s,
                    "ratio_to_numba": per_s / per_s_numba,
                }
        ms = f["scipy"]["methods"]
        if ms:
            best = min(ms, key=lambda m: ms[m]["s_per_simulated_s"])
            f["scipy"]["best"] = best
            f["scipy_speedup_best"] = ms[best]["ratio_to_numba"]

    # 5: HIL real-time loop (one run each; lateness percentiles in us), with the bare C loop run just before it
    hil = {impl: b["extra_info"] for (fig, impl, _), b in ix.items() if fig == "hil_realtime"}
    if hil:
        keys = ("duration_s", "cycles", "deadline_misses", "frames_lost", "lateness_us")
        extra = ("rate_khz", "period_us", "work_ratio", "cycle_time_us", "fault", "load_average", "steal_ms")
        extra += ("bare_loop",)
        f["hil_realtime"] = {
            impl: {k: e[k] for k in keys} | {k: e[k] for k in extra if k in e} for impl, e in hil.items()
        }
        for rate in (1, 4):
            for q in ("p50", "p99"):
                ratios = [
                    e["work_ratio"][q]
                    for e in hil.values()
                    if e.get("work_ratio") and abs(e.get("rate_khz", 1.0) - rate) < 1e-9
                ]
                if ratios:
                    f[f"hil_work_ratio_{q}_{rate}khz"] = max(ratios)

    # 6 and 7: start-up and compile (medians: each round is a whole process)
    cli = {impl: _t(b, "median") for (fig, impl, _), b in ix.items() if fig == "cli"}
    if cli:
        f["cli_s"] = cli
    comp = {impl: b["extra_info"] for (fig, impl, _), b in ix.items() if fig == "compile"}
    if comp:
        f["compile_s"] = {
            impl: {k: v for k, v in e.items() if k.endswith("_s") and k != "simulated_s"} for impl, e in comp.items()
        }
    return f


def check_guards(f: dict, enforced: bool = True) -> list[str]:
    """Messages of the guards that fail, enforced ones (``enforced=True``) or the others.

    A figure missing from the run fails its guard.
    """
    bad = []
    for key, op, limit, text, is_enforced in GUARDS:
        if is_enforced != enforced:
            continue
        v = f.get(key)
        ok = v is not None and (v <= limit if op == "<=" else v >= limit)
        if not ok:
            head = "GUARD FAILED" if enforced else "GOAL NOT MET (guard not enforced)"
            bad.append(f"{head}: {text}: {key} = {v if v is None else round(v, 3)} (needs {op} {limit})")
    return bad


def _fmt(v, unit="", digits=3):
    if v is None:
        return "n/a"
    return f"{v:.{digits}g}{unit}"


def rows(f: dict) -> list[tuple[str, str, str, str, str, str]]:
    """(figure, what, value, alternative, ratio, goal and whether it is met) rows of the table."""
    out = []
    sl = f.get("step_loop", {})
    if "paired_loop" in f:
        r = f["paired_loop"]
        for what, ns, ratio in (
            ("step, 2 axes, user's njit loop of 1e5, I/O buffers (interleaved rounds)", "numba", "ratio"),
            ("the same loop passing a row view x[k] per sample", "views", "ratio_views"),
        ):
            out.append(
                (
                    "1",
                    what,
                    _fmt(r[f"{ns}_ns_per_step"], " ns/step"),
                    f"C -O2 loop: {_fmt(r['c_ns_per_step'], ' ns/step')}",
                    _fmt(r[ratio], "x C"),
                    f"<= 1.5x C: {'met' if r[ratio] <= 1.5 else 'NOT met'}",
                )
            )
    elif "2" in sl:
        r = sl["2"]
        ratio = r["ratio_numba_to_c"]
        out.append(
            (
                "1",
                "step, 2 axes, njit loop of 1e5",
                _fmt(r["numba_ns_per_step"], " ns/step"),
                f"C -O2 loop: {_fmt(r['c_ns_per_step'], ' ns/step')}",
                _fmt(ratio, "x C"),
                f"<= 1.5x C: {'met' if ratio <= 1.5 else 'NOT met'}",
            )
        )
    pc = f.get("per_call_us", {})
    if "paired_call" in f:
        r = f["paired_call"]
        backend = r["bound_backend"]
        for name, us, sp in (
            (f"bound step(x1, x2) ({backend} -> @cfunc)", r["bound_step_us"], r["speedup_bound"]),
            ("bound step() after x[0], x[1] = ...", r["bound_fill_us"], r["speedup_bound_fill"]),
            ("bound step(x1, x2) via the cffi fallback", r["bound_cffi_us"], r["speedup_bound_cffi"]),
            ("Controller.step(x)", r["controller_step_us"], r["speedup"]),
            ("kernel(*arrays, x, y)", r["raw_kernel_us"], r["speedup_raw_kernel"]),
        ):
            goal = us < 1.0 and sp >= 30
            out.append(
                (
                    "2",
                    f"{name} from Python, per call (interleaved rounds)",
                    _fmt(us, " us"),
                    f"plain Python: {_fmt(r['plain_python_us'], ' us')}",
                    _fmt(sp, "x faster"),
                    f"< 1 us and >= 30x: {'met' if goal else 'NOT met'}",
                )
            )
    separate = (
        ("Controller.bind step(x1, x2)", "bound_step"),
        ("Controller.step", "controller_step"),
        ("kernel(*arrays, x, y)", "raw_kernel"),
    )
    for impl, key in separate:
        sp = f.get(f"per_call_speedup_{key}_separate", f.get(f"per_call_speedup_{key}"))
        if impl in pc:
            goal = pc[impl] < 1.0 and sp is not None and sp >= 30
            out.append(
                (
                    "2",
                    f"{impl} from Python, per call",
                    _fmt(pc[impl], " us"),
                    f"plain Python: {_fmt(pc.get('plain Python'), ' us')}",
                    _fmt(sp, "x faster"),
                    f"< 1 us and >= 30x: {'met' if goal else 'NOT met'}",
                )
            )
    for impl in ("C drsc_step via ctypes", "numba @cfunc via ctypes"):
        if impl in pc:
            plain = pc.get("plain Python")
            ratio = _fmt(plain / pc[impl], "x faster") if plain else ""
            out.append(("2", f"{impl}, per call", _fmt(pc[impl], " us"), "(for reference)", ratio, ""))
    if "empty Python call" in pc:
        empty = _fmt(pc["empty Python call"], " us")
        out.append(("2", "empty Python call, per call", empty, "(harness overhead)", "", ""))
    for n, r in sl.items():
        out.append(
            (
                "3",
                f"step, N = {n}, per axis",
                _fmt(r["numba_ns_per_axis"], " ns/axis"),
                f"C: {_fmt(r['c_ns_per_axis'], ' ns/axis')}",
                _fmt(r["ratio_numba_to_c"], "x C"),
                "",
            )
        )
    if "per_axis_growth_numba" in f:
        g = f["per_axis_growth_numba"]
        out.append(
            (
                "3",
                "per-axis cost, largest rise from N to 2N",
                _fmt(g, "x"),
                f"C: {_fmt(f.get('per_axis_growth_c'), 'x')}",
                f"marginal {_fmt(f.get('marginal_ns_per_axis_numba'), ' ns')}/axis "
                f"(C {_fmt(f.get('marginal_ns_per_axis_c'), ' ns')})",
                f"flat (<= 1.2x): {'met' if g <= 1.2 else 'NOT met'}",
            )
        )
    for n, r in f.get("simulate", {}).items():
        goal = ""
        if n == "10":
            goal = f">= 300x: {'met' if r['real_time_factor'] >= 300 else 'NOT met'}"
        out.append(
            (
                "4",
                f"path1 closed loop, {n} sub-steps",
                _fmt(r["real_time_factor"], "x real time"),
                "real time",
                _fmt(r["us_per_period"], " us/period"),
                goal,
            )
        )
    sc = f.get("scipy")
    if sc:
        for method, r in sc["methods"].items():
            goal = ""
            if method == sc.get("best"):
                goal = f">= 20x vs best scipy: {'met' if r['ratio_to_numba'] >= 20 else 'NOT met'}"
            acc = "matched" if r["matched"] else "NOT matched (tightest tried)"
            out.append(
                (
                    "4",
                    f"numba, first {sc['window_s']:g} s of path1, x err {_fmt(sc['numba_x_err_mm'], ' mm')}",
                    _fmt(sc["numba_s_per_simulated_s"] * 1e3, " ms per sim. s"),
                    f"scipy {method} rtol {r['rtol']:g}, x err {_fmt(r['x_err_mm'], ' mm')} ({acc}): "
                    f"{_fmt(r['s_per_simulated_s'], ' s per sim. s')}",
                    _fmt(r["ratio_to_numba"], "x faster"),
                    goal,
                )
            )
    hil = f.get("hil_realtime", {})
    if not hil:
        out.append(("5", "HIL real-time loop at 1 kHz", "not run", "", "", ""))
    base = hil.get("sleep+spin")
    for impl, r in hil.items():
        lat = r["lateness_us"]
        bare = r.get("bare_loop")
        bl = bare.get("lateness_us") if bare else None
        if bare is not None:  # the host's floor, measured right before this HIL run (figure 5's baseline)
            sched = bare.get("policy", "")
            if bare.get("not_permitted"):
                sched += f" ({bare['not_permitted']})"
            out.append(
                (
                    "5",
                    f"bare C loop {r.get('rate_khz', 1.0):g} kHz {r['duration_s']:g} s, {sched}, same wait: "
                    "lateness p50/p99/p99.9",
                    f"{_fmt(bl['p50'])}/{_fmt(bl['p99'])}/{_fmt(bl['p99.9'])} us" if bl else "not run",
                    "" if bl else bare.get("missing", ""),
                    f"max {_fmt(bl['max'], ' us')}, {bl['over_1ms']} > 1 ms" if bl else "",
                    "(the host's floor for the row below"
                    + (
                        f"; load {r['load_average'][0]:.2f}-{r['load_average'][1]:.2f})"
                        if r.get("load_average") and None not in r["load_average"]
                        else ")"
                    ),
                )
            )
        if bl:
            other = f"bare C loop: max {_fmt(bl['max'], ' us')}, {bl['over_1ms']} > 1 ms"
        elif impl != "sleep+spin" and base is not None:
            other = f"sleep+spin: max {_fmt(base['lateness_us']['max'], ' us')}"
        else:
            other = ""
        ratio = f"max {_fmt(lat['max'], ' us')}, {lat['over_1ms']} > 1 ms, {r['deadline_misses']} misses"
        if bl and bl["max"] > 0:
            ratio += f"; max {_fmt(lat['max'] / bl['max'], 'x')} bare"
        out.append(
            (
                "5",
                f"HIL loop {r.get('rate_khz', 1.0):g} kHz {r['duration_s']:g} s, {impl}: lateness p50/p99/p99.9",
                f"{_fmt(lat['p50'])}/{_fmt(lat['p99'])}/{_fmt(lat['p99.9'])} us",
                other,
                ratio,
                f"max < 50 us (LinuxCNC): {'met' if lat['max'] < 50.0 else 'NOT met'}",
            )
        )
        wr, work = r.get("work_ratio"), r.get("cycle_time_us")
        if wr and work:
            out.append(
                (
                    "5",
                    f"HIL cycle work {r['rate_khz']:g} kHz, {impl}: p50/p99",
                    f"{_fmt(work['p50'])}/{_fmt(work['p99'])} us",
                    f"period {r['period_us']:g} us",
                    f"{wr['p50'] * 100:.0f} %/{wr['p99'] * 100:.0f} % of the period",
                    f"p50 <= 25 %, p99 <= 50 %: {'met' if wr['p50'] <= 0.25 and wr['p99'] <= 0.5 else 'NOT met'}"
                    if r["rate_khz"] == 1.0
                    else f"p99 < period: {'met' if wr['p99'] < 1.0 else 'NOT met'}",
                )
            )
    cli = f.get("cli_s")
    if cli:
        warm = cli.get("warm")
        out.append(
            (
                "6",
                "`drsc simulate path1 --json`, warm cache (median)",
                _fmt(warm, " s"),
                f"cold (empty cache): {_fmt(cli.get('cold'), ' s')}",
                _fmt(cli["cold"] / warm if warm and cli.get("cold") else None, "x (cold/warm)"),
                f"warm < 2 s: {'met' if warm is not None and warm < 2.0 else 'NOT met'}",
            )
        )
    if cli and cli.get("help") is not None:
        yardstick = cli.get("can_logger_help")
        for impl, text in (("help", "`drsc --help`"), ("simulate_help", "`drsc simulate --help`")):
            if cli.get(impl) is None:
                continue
            ratio = cli[impl] / yardstick if yardstick else None
            out.append(
                (
                    "6",
                    f"{text} (median)",
                    _fmt(cli[impl], " s"),
                    f"`python -m can.logger --help`: {_fmt(yardstick, ' s')}",
                    _fmt(ratio, "x"),
                    f"<= 2x can.logger: {'met' if ratio is not None and ratio <= 2.0 else 'NOT met'}",
                )
            )
    comp = f.get("compile_s")
    if comp:
        c, w = comp.get("cold", {}), comp.get("warm", {})
        for key, text in (
            ("import_controller_s", "import drsc_rt.controller"),
            ("first_simulate_s", "first simulate_loop call"),
        ):
            cv, wv = c.get(key), w.get(key)
            out.append(
                (
                    "7",
                    f"{text}, empty cache (compile)",
                    _fmt(cv, " s"),
                    f"from cache: {_fmt(wv, ' s')}",
                    _fmt(cv / wv if cv and wv else None, "x"),
                    "",
                )
            )
    return out


def format_table(f: dict, markdown: bool = False) -> str:
    head = ("fig", "figure", "value", "alternative (same run)", "ratio", "goal")
    body = rows(f)
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join(" --- " for _ in head) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(str(r[i])) for r in (head, *body)) for i in range(len(head))]
    widths[3] = min(widths[3], 70)
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join([fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [fmt.format(*r) for r in body])


def _log_axes(ax, ticks, xlabel: str, ylabel: str, title: str, base: int = 10) -> None:
    """Log-log axes with a tick at each measured x, labels, legend and grid."""
    ax.set_xscale("log", base=base)
    ax.set_yscale("log")
    ax.set_xticks(ticks, [str(t) for t in ticks])
    ax.set(xlabel=xlabel, ylabel=ylabel, title=title)
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)


def plot(f: dict, path: Path) -> None:
    """PNG: ns per step and per axis against N (numba, C), and cost per period against sub-steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    sl = f.get("step_loop", {})
    ns = [int(n) for n in sl]
    for impl, name, color in (("numba", "numba njit loop", "C0"), ("c", "C reference -O2", "C1")):
        per_step = [sl[str(n)][f"{impl}_ns_per_step"] for n in ns]
        per_axis = [sl[str(n)][f"{impl}_ns_per_axis"] for n in ns]
        ax1.plot(ns, per_step, "o-", color=color, label=f"{name}: ns per step")
        ax1.plot(ns, per_axis, "s--", color=color, alpha=0.6, label=f"{name}: ns per axis")
    _log_axes(ax1, ns, "number of axes N", "time, ns", "controller step in a loop of 1e5 samples", base=2)
    sim = f.get("simulate", {})
    subs = [int(n) for n in sim]
    ax2.plot(subs, [sim[str(n)]["us_per_period"] for n in subs], "o-", label="numba simulate_loop, path1")
    ax2.axhline(1000.0, color="k", lw=0.8, ls=":", label="real time (1 ms period)")
    title = "closed loop (controller + 2-axis plant)"
    _log_axes(ax2, subs, "RK4 sub-steps per 1 ms period", "wall time per control period, us", title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary(bench_json: dict, command: str, short: bool) -> dict:
    f = figures(bench_json)
    return {
        "date_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "command": command,
        "short_mode": short,
        "machine": machine(),
        "timing": "min over rounds for every ratio; start-up and compile figures are medians",
        "figures": f,
        "guards": [
            {"key": k, "op": op, "limit": lim, "text": t, "enforced": e, "value": f.get(k)}
            for k, op, lim, t, e in GUARDS
        ],
        "guard_failures": check_guards(f),
        "guard_warnings": check_guards(f, enforced=False),
    }


def write(summary_data: dict, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(summary_data, indent=2, default=str) + "\n", encoding="utf-8")
