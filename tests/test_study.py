"""The batch engine (issue 11 items 1-3): added move time, SPECs, the plan, validation first, backends agree.

Backend equivalence runs the same dozen variants serially, on a process
pool of 2 and on a Dask LocalCluster of 2 workers (one module-scoped
cluster), and compares the rows field by field, floats by their bits.
"""

from __future__ import annotations

import copy
import json
import math
import threading

import numpy as np
import pytest

from drsc_rt import scenario as S
from drsc_rt.cli import main
from drsc_rt.errors import ConfigError
from drsc_rt.study import _worker, backends, engine, spec

# ----------------------------------------------------------------- item 3: added move time


def test_settle_time_by_hand():
    t = np.arange(10) * 0.1
    x = np.array([5.0, 3.0, 1.0, 0.04, 0.0, 0.06, 0.0, 0.01, -0.02, 0.0])  # in the band from 0.3 s, out at 0.5 s
    assert S.settle_time(t, x, 0.0, 0.05) == pytest.approx(0.6)
    assert S.settle_time(t, x, 0.0, 0.07) == pytest.approx(0.3)  # 0.06 is inside a wider band
    assert S.settle_time(t, x, 0.0, 10.0) == 0.0
    assert S.settle_time(t, np.append(x[:-1], 0.2), 0.0, 0.05) is None  # outside at the end: never settled
    two = np.column_stack([x, np.where(t < 0.75, 1.0, 0.0)])  # the second axis comes in last, at 0.8 s
    assert S.settle_time(t, two, 0.0, 0.05) == pytest.approx(0.8)
    assert S.settle_time(t, np.where(t > 0.5, np.nan, 0.0), 0.0, 0.05) is None


def test_summary_added_time_of_a_synthetic_result(scenarios):
    result = S.simulate(scenarios.shorten(scenarios.resolved("path1"), 0.2))
    n = len(result.t_s)
    target = S.summary(result)["target_mm"]
    ref = np.full(n, target)
    ref[:50] = target - 1.0  # x_ref(t) reaches the target at 50 ms
    x = np.full((n, 2), target)
    x[:120, 0] = target + 0.5
    x[:90, 1] = target - 0.5  # axis 1 settles at 120 ms, the last
    result.x_ref_undelayed_mm, result.x_mm = ref, x
    s = S.summary(result)
    assert s["settle_time_s"] == pytest.approx(0.120) and s["added_time_s"] == pytest.approx(0.070)
    x[-1, 1] = target + 0.1
    s = S.summary(result)
    assert s["settle_time_s"] is None and s["added_time_s"] is None


def test_added_time_of_drsc_path1_is_about_the_final_delay():
    """With a band wide enough that the creep into the contact does not count, the added time is tau."""
    r = S.simulate(S.resolve(S.load("path1")))
    tau = float(r.tau_s[-1])
    wide = S.summary(r, settle_tolerance_mm=1.0)
    assert tau > 1.0 and wide["added_time_s"] == pytest.approx(tau, rel=0.1)
    tight = S.summary(r)  # the default 0.05 mm: the delay, then the axes' own settling
    assert tight["added_time_s"] >= tau
    indep = S.summary(S.simulate(S.resolve(S.apply_overrides(S.load("path1"), controller="independent"))))
    assert indep["final_delay_s"] == 0.0 and 0.0 < indep["added_time_s"] < tight["added_time_s"]
    assert tight["added_time_s"] - tau < indep["added_time_s"]  # the delayed reference arrived closer in


# ----------------------------------------------------------------- SPEC grammar and the plan


def test_specs():
    assert spec.parse_spec("0.25,1,4").values == (0.25, 1, 4)
    assert spec.parse_spec("drsc,independent").values == ("drsc", "independent")
    assert spec.parse_spec("0:1:5").values == (0.0, 0.25, 0.5, 0.75, 1.0)
    log = spec.parse_spec("log:0.1:10:3").values
    assert log[0] == pytest.approx(0.1) and log[1] == pytest.approx(1.0) and log[2] == pytest.approx(10.0)
    assert spec.parse_spec("normal:1:0.5").params == (1.0, 0.5)
    assert spec.parse_spec("pct:20").is_distribution
    for bad in (
        "",
        "1,,2",
        "log:0:1:5",
        "log:1:2",
        "0:1:0",
        "0:1:x",
        "normal:1:0",
        "uniform:2:1",
        "pct:0",
        "pct:101",
        "frob:1:2",
        "1:nan:3",
        "0:1:2:3",
    ):
        with pytest.raises(ConfigError):
            spec.parse_spec(bad)
    assert spec.parse_vary("controller.axis1.kp_per_s=1,2") == ("controller.axis1.kp_per_s", spec.parse_spec("1,2"))
    for bad in ("controller.k", "k=1", "controller..k=1", ".k=1"):
        with pytest.raises(ConfigError):
            spec.parse_vary(bad)


def test_plan_grids_product_and_latin_hypercube():
    base = engine.resolve_base("path1")
    runs = spec.plan(base, [spec.parse_vary("controller.k=1,2"), spec.parse_vary("path.move.0.duration_s=0.4,0.5,0.6")])
    assert [(r["controller.k"], r["path.move.0.duration_s"]) for r in runs][:4] == [
        (1, 0.4),
        (1, 0.5),
        (1, 0.6),
        (2, 0.4),
    ]
    varies = [spec.parse_vary("plant.axis2.air_fraction_percent=pct:20"), spec.parse_vary("controller.k=uniform:1:3")]
    a = spec.plan(base, varies, samples=50, seed=3)
    assert a == spec.plan(base, varies, samples=50, seed=3) and a != spec.plan(base, varies, samples=50, seed=4)
    air0 = base["plant"]["axis2"]["air_fraction_percent"]
    air = np.array([r["plant.axis2.air_fraction_percent"] for r in a])
    k = np.array([r["controller.k"] for r in a])
    # a Latin hypercube: one sample in each of the 50 strata of each key
    assert sorted(np.floor((air - 0.8 * air0) / (0.4 * air0) * 50).astype(int)) == list(range(50))
    assert sorted(np.floor((k - 1.0) / 2.0 * 50).astype(int)) == list(range(50))
    mixed = spec.plan(base, [spec.parse_vary("controller.k=1,2"), varies[0]], samples=4, seed=0)
    assert [r["controller.k"] for r in mixed] == [1, 1, 1, 1, 2, 2, 2, 2]  # the same 4 samples for each k
    assert [r["plant.axis2.air_fraction_percent"] for r in mixed[:4]] == [
        r["plant.axis2.air_fraction_percent"] for r in mixed[4:]
    ]


@pytest.mark.parametrize(
    ("vary", "named"),
    [
        ("controller.kk=1,2", "controller.kk"),
        ("plant.axis3.air_fraction_percent=1", "plant.axis3"),
        ("path.move.5.duration_s=1", "path.move.5"),
        ("controller.axis1=1", "is a table"),
        ("scenario.name=a,b", "text of the run"),
        ("controller.k=-1,1", "controller.k = -1"),
        ("plant.axis2.air_fraction_percent=normal:1:50", "plant.axis2.air_fraction_percent"),
        ("controller.k=fast", "controller.k"),
    ],
)
def test_a_bad_key_or_value_is_refused_before_any_run(vary, named, monkeypatch):
    def must_not_run(*args, **kwargs):
        raise AssertionError("a run started before every variant was validated")

    monkeypatch.setattr(_worker, "run_batch", must_not_run)
    base = engine.resolve_base("path1")
    with pytest.raises(ConfigError) as info:
        engine.evaluate(base, spec.plan(base, [spec.parse_vary(vary)], samples=200, seed=0))
    assert named in str(info.value) and "\n" not in str(info.value)


# ----------------------------------------------------------------- item 1: backends give the same rows


def _bits(row: dict) -> dict:
    def b(v):
        if isinstance(v, float):
            return v.hex()
        if isinstance(v, list):
            return [b(x) for x in v]
        return v

    return {k: b(v) for k, v in row.items()}


@pytest.fixture(scope="module")
def study_runs():
    base = S.resolve(S.load("path1"))
    base["scenario"]["duration_s"] = 1.0  # the move and part of the settling; enough to differ per variant
    varies = [
        spec.parse_vary("controller.mode=drsc,independent"),
        spec.parse_vary("plant.axis2.air_fraction_percent=pct:30"),
        spec.parse_vary("scenario.seed=uniform:0:1000"),
    ]
    runs = spec.plan(base, varies, samples=6, seed=7)
    for r in runs:
        r["scenario.seed"] = int(r["scenario.seed"])  # a distinct noise seed per sample
    return base, runs


@pytest.fixture(scope="module")
def serial_rows(study_runs):
    base, runs = study_runs
    return engine.evaluate(base, runs)


@pytest.fixture(scope="module")
def dask_client():
    pytest.importorskip("distributed")
    from distributed import Client, LocalCluster, utils

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    client = Client(cluster)
    # distributed's process-wide offload thread (it lives as long as the process): started here, not in a test
    utils._offload_executor.submit(lambda: None).result()
    yield client
    client.close()
    cluster.close()


def test_rows_are_one_per_run_with_the_values_and_the_summary(study_runs, serial_rows):
    base, runs = study_runs
    assert [r["index"] for r in serial_rows] == list(range(len(runs)))
    keys = set(S.summary(S.simulate(base)))
    for run, row in zip(runs, serial_rows, strict=True):
        assert keys <= set(row) and {k: row[k] for k in run} == run
        assert row["controller"] == run["controller.mode"]
    assert len({r["max_sync_error_mm"] for r in serial_rows}) == len(runs)  # every variant differs


@pytest.mark.parametrize(
    ("workers", "batch_size", "context"), [(2, None, None), (2, 1, None), (1, 5, None), (2, None, "spawn")]
)
def test_pool_rows_equal_serial_rows_bit_for_bit(study_runs, serial_rows, workers, batch_size, context):
    base, runs = study_runs
    with backends.PoolBackend(workers, context=context) as backend:
        if context is None:  # the default: fork where that is safe (one thread here), else spawn
            assert backend.describe().endswith("fork)" if backends.fork_is_safe() else "spawn)")
        rows = engine.evaluate(base, runs, backend=backend, batch_size=batch_size)
        again = engine.evaluate(base, runs[:3], backend=backend)  # a tuner's second call, on the same workers
    assert [_bits(r) for r in rows] == [_bits(r) for r in serial_rows]
    assert [_bits(r) for r in again] == [_bits(r) for r in serial_rows[:3]]


def test_dask_rows_equal_serial_rows_bit_for_bit(study_runs, serial_rows, dask_client):
    base, runs = study_runs
    with backends.DaskBackend(client=dask_client) as backend:
        rows = engine.evaluate(base, runs, backend=backend, batch_size=4)
        assert backend.workers == 2
    assert [_bits(r) for r in rows] == [_bits(r) for r in serial_rows]
    assert dask_client.status == "running"  # a client passed in is not closed


def test_fork_only_from_one_thread():
    release = threading.Event()
    thread = threading.Thread(target=release.wait)
    thread.start()
    try:
        assert not backends.fork_is_safe()  # another thread's locks would stay locked in a forked worker
        assert backends.PoolBackend(2).describe() == "pool (2 workers, spawn)"
    finally:
        release.set()
        thread.join()


def test_batches_and_memory():
    items = list(range(1000))
    batches = engine.batches_of(items, workers=2)
    assert max(map(len, batches)) == engine.MAX_BATCH and sum(batches, []) == items
    assert max(map(len, engine.batches_of(items[:16], workers=2))) == 2  # 4 tasks per worker
    assert len(batches[-1]) == 1 and max(map(len, batches[-6:])) <= 4  # the tail: small batches
    assert [len(b) for b in engine.batches_of(items, workers=2, batch_size=300)] == [300, 300, 300, 100]
    base = engine.resolve_base("path1")
    engine.check_study_memory([base] * 10, workers=2)
    huge = copy.deepcopy(base)
    huge["scenario"].update(duration_s=1e5, dt_s=1e-4)
    with pytest.raises(ConfigError, match="worker"):
        engine.check_study_memory([huge], workers=2)


# ----------------------------------------------------------------- item 2: drsc sweep


def test_sweep_grid_writes_the_table_summary_and_figure(tmp_path, capsys):
    out = tmp_path / "grid"
    argv = ["sweep", "path1", "--vary", "controller.k=log:0.5:4:3", "--controller", "drsc", "--out", str(out)]
    assert main([*argv, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["runs"] == 3 and summary["controllers"]["drsc"]["faulted"] == 0
    assert json.loads((out / "summary.json").read_text()) == summary
    assert {"runs.csv", "grid.png", "summary.json"} <= {p.name for p in out.iterdir()}
    lines = (out / "runs.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert len(lines) == 4 and {"index", "controller.k", "added_time_s", "final_positions_mm_axis2"} <= set(header)
    ks = [float(line.split(",")[header.index("controller.k")]) for line in lines[1:]]
    assert ks == pytest.approx([0.5, math.sqrt(0.5 * 4), 4.0])


def test_a_sweep_runs_what_simulate_runs_learning_included(capsys):
    # path1_learned has [learning] repeat = 10: a study's worker runs the cycles drsc simulate runs (drsc_rt.runs),
    # on a pool's worker process too; repeat = 1 is the scenario's first cycle alone
    assert main(["simulate", "path1_learned", "--json"]) == 0
    simulated = json.loads(capsys.readouterr().out)
    assert main(["sweep", "path1_learned", "--vary", "learning.repeat=1,10", "--workers", "1", "--json"]) == 0
    once, learned = json.loads(capsys.readouterr().out)["rows"]
    cycles = simulated.pop("cycles")
    assert len(cycles) == 10 and learned.pop("cycles") == 10 and "cycles" not in once
    assert {k: learned[k] for k in simulated} == simulated  # every figure, bit for bit
    assert learned["max_sync_error_mm"] < 0.5 * once["max_sync_error_mm"]  # the learning did happen
    first = cycles[0]
    assert (once["max_sync_error_mm"], once["added_time_s"]) == (first["max_sync_error_mm"], first["added_time_s"])


def test_sweep_monte_carlo_per_controller(tmp_path, capsys):
    out = tmp_path / "mc"
    argv = [
        "sweep",
        "path1",
        "--vary",
        "plant.axis2.air_fraction_percent=pct:20",
        "--controller",
        "drsc,independent",
        "--samples",
        "8",
        "--workers",
        "1",
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "16 runs" in text and "independent" in text
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["controllers"]) == {"drsc", "independent"}
    rho = summary["controllers"]["independent"]["sensitivity_of_max_sync_error"]["plant.axis2.air_fraction_percent"]
    assert rho > 0.5  # more air in axis 2: more lag, more error
    assert {"max_sync_error.png", "sensitivity.png"} <= {p.name for p in out.iterdir()}


def test_the_monte_carlo_histograms_share_their_bins(monkeypatch, tmp_path):
    from matplotlib.axes import Axes

    from drsc_rt.study import outputs

    bins = []
    real_hist = Axes.hist
    monkeypatch.setattr(Axes, "hist", lambda self, x, **kw: (bins.append(kw["bins"]), real_hist(self, x, **kw))[1])
    key = "plant.axis1.air_fraction_percent"
    rows = [{"controller": "drsc", "max_sync_error_mm": 0.3 + 0.001 * i, key: 1.0 + i} for i in range(40)]
    rows += [{"controller": "independent", "max_sync_error_mm": 1.0 + 0.01 * i, key: 1.0 + i} for i in range(60)]
    study = {"keys": {key: "distribution"}, "scenario": "path1"}
    outputs.figures(rows, study, tmp_path)
    assert len(bins) == 2 and np.array_equal(bins[0], bins[1])  # one set of edges for both controllers
    errors = [r["max_sync_error_mm"] for r in rows]
    assert bins[0][0] == min(errors) and bins[0][-1] == max(errors) and len(bins[0]) == 11  # every run, 100 // 10 bins
