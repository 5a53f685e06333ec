"""What ``drsc sweep --out DIR`` writes: the table, summary.json and the figures. Not RT-safe.

    runs.csv            one row per run (``flat_row``: a list such as final_positions_mm becomes
                        final_positions_mm_axis1, ...); empty cells for null
    runs.parquet        the same table, where pyarrow is installed
    summary.json        ``aggregate``: the study (keys, SPECs, runs, backend, rate), per controller the
                        quantiles of max_sync_error_mm and added_time_s, faults, runs that never settled,
                        and for a Monte Carlo the sensitivities; strict JSON (null for a missing number)
    grid.png            a 1-D grid: max sync error and added move time against the key, per controller
    max_sync_error.png  Monte Carlo: histogram and CDF of max sync error, per controller
    sensitivity.png     Monte Carlo: Spearman rank correlation of max sync error with each varied key

Every file through drsc_rt._atomic.atomic_write (via drsc_rt.output's
writers), summary.json last (drsc_rt.output.files.write_outputs).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from drsc_rt._atomic import atomic_write
from drsc_rt.output import files as output_files
from drsc_rt.output.figures import new_figure, save

__all__ = ["flat_row", "columns", "write_table", "aggregate", "figures", "write_study"]

QUANTILES = (0.0, 0.5, 0.95, 1.0)


def flat_row(row: dict) -> dict:
    """``row`` with every list value spread over ``KEY_axis1``, ``KEY_axis2``, ... (a table has scalars)."""
    out = {}
    for key, value in row.items():
        if isinstance(value, (list, tuple)):
            out.update({f"{key}_axis{i}": v for i, v in enumerate(value, start=1)})
        else:
            out[key] = value
    return out


def columns(rows: list[dict]) -> list[str]:
    """Every column of the flat rows, in first-seen order."""
    seen: dict[str, None] = {}
    for row in rows:
        seen.update(dict.fromkeys(flat_row(row)))
    return list(seen)


def _cell(v):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    return repr(v) if isinstance(v, float) else v  # repr: the shortest text that reads back the same float


def write_table(rows: list[dict], out_dir: Path) -> list[Path]:
    """runs.csv, and runs.parquet where pyarrow is installed; returns the paths written."""
    cols = columns(rows)
    flat = [flat_row(r) for r in rows]
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(cols)
    for r in flat:
        writer.writerow([_cell(r.get(c)) for c in cols])
    path = out_dir / "runs.csv"
    with atomic_write(path, newline="") as f:
        f.write(text.getvalue())
    paths = [path]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return paths
    table = pa.Table.from_pylist([{c: r.get(c) for c in cols} for r in flat])
    path = out_dir / "runs.parquet"
    with atomic_write(path, "wb") as f:
        pq.write_table(table, f)
    return paths + [path]


def _numbers(rows: list[dict], key: str) -> np.ndarray:
    return np.array([r[key] for r in rows if r.get(key) is not None], dtype=float)


def _mean(values: np.ndarray) -> float:
    """The mean as the first value plus the exact (fsum) mean of the deviations from it: the mean of equal
    values is that value (numpy's sum gives 1.8470000000000002 for three times 1.847)."""
    first = float(values[0])
    return first + math.fsum(float(v) - first for v in values) / len(values)


def _stats(values: np.ndarray) -> dict:
    if len(values) == 0:
        return {"n": 0}
    q = np.quantile(values, QUANTILES)
    return {"n": int(len(values)), "min": q[0], "median": q[1], "p95": q[2], "max": q[3], "mean": _mean(values)}


def _by_controller(rows: list[dict]) -> dict[str, list[dict]]:
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(r["controller"], []).append(r)
    return groups


def sensitivity(rows: list[dict], keys: list[str], of: str = "max_sync_error_mm") -> dict[str, float | None]:
    """Spearman's rank correlation of ``of`` with each key over ``rows`` (None where it is undefined)."""
    from scipy.stats import spearmanr

    out = {}
    y = np.array([r[of] if r.get(of) is not None else np.nan for r in rows], dtype=float)
    for key in keys:
        x = np.array([r[key] for r in rows], dtype=float)
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
            out[key] = None
            continue
        out[key] = float(spearmanr(x[ok], y[ok]).statistic)
    return out


def aggregate(rows: list[dict], study: dict) -> dict:
    """summary.json: ``study`` (what was run) and, per controller, the figures of its runs."""
    dist_keys = [k for k, kind in study["keys"].items() if kind == "distribution"]
    per = {}
    for mode, group in _by_controller(rows).items():
        per[mode] = {
            "runs": len(group),
            "faulted": sum(1 for r in group if r["fault"]),
            "not_settled": sum(1 for r in group if r["settle_time_s"] is None),
            "max_sync_error_mm": _stats(_numbers(group, "max_sync_error_mm")),
            "added_time_s": _stats(_numbers(group, "added_time_s")),
        }
        if dist_keys:
            per[mode]["sensitivity_of_max_sync_error"] = sensitivity(group, dist_keys)
    return {
        **study,
        "runs": len(rows),
        "faulted": sum(1 for r in rows if r["fault"]),
        "not_settled": sum(1 for r in rows if r["settle_time_s"] is None),
        "controllers": per,
    }


def _nan(v) -> float:
    return math.nan if v is None else float(v)


def figures(rows: list[dict], study: dict, out_dir: Path, fmt: str = "png") -> list[Path]:
    """The figures this study has (module docstring); returns their paths."""
    grid_keys = [k for k, kind in study["keys"].items() if kind == "grid" and k != "controller.mode"]
    dist_keys = [k for k, kind in study["keys"].items() if kind == "distribution"]
    groups = _by_controller(rows)
    name = study["scenario"]
    paths = []
    if len(grid_keys) == 1 and not dist_keys:
        key = grid_keys[0]
        fig, (a, b) = new_figure(2)
        for mode, group in groups.items():
            group = sorted(group, key=lambda r: r[key])
            x = [r[key] for r in group]
            a.plot(x, [_nan(r["max_sync_error_mm"]) for r in group], "o-", ms=3, label=mode)
            b.plot(x, [_nan(r["added_time_s"]) for r in group], "o-", ms=3, label=mode)
        a.set(ylabel="max sync error (mm)", title=f"{name}: max sync error and added move time against {key}")
        b.set(ylabel="added move time (s)")
        if study.get("log_keys") and key in study["log_keys"]:
            a.set_xscale("log")
        paths.append(save(fig, out_dir / f"grid.{fmt}", key))
    if dist_keys:
        fig, (a, b) = new_figure(2)
        errors = {mode: np.sort(_numbers(group, "max_sync_error_mm")) for mode, group in groups.items()}
        every = np.concatenate([e for e in errors.values() if len(e)] or [np.zeros(0)])
        # one set of bin edges for every controller, so their histograms compare bar for bar
        edges = np.histogram_bin_edges(every, bins=min(50, max(5, len(every) // 10))) if len(every) else 5
        for mode, e in errors.items():
            if len(e) == 0:
                continue
            a.hist(e, bins=edges, alpha=0.5, label=mode)
            b.plot(e, np.arange(1, len(e) + 1) / len(e), label=mode)
        a.set(ylabel="runs", title=f"{name}: max sync error over {len(rows)} Monte Carlo runs")
        b.set(ylabel="share of runs <= x (CDF)")
        paths.append(save(fig, out_dir / f"max_sync_error.{fmt}", "max sync error (mm)"))

        fig, (ax,) = new_figure(1, height_in=0.5 + 0.45 * len(dist_keys) * len(groups))
        labels, values = [], []
        for mode, group in groups.items():
            for key, rho in sensitivity(group, dist_keys).items():
                labels.append(f"{mode}: {key}")
                values.append(_nan(rho))
        ax.barh(range(len(values)), values)
        ax.set_yticks(range(len(values)), labels, fontsize="small")
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set(xlim=(-1, 1), title=f"{name}: sensitivity of max sync error (Spearman rank correlation)")
        paths.append(save(fig, out_dir / f"sensitivity.{fmt}", "rank correlation with max sync error"))
    return paths


def write_study(rows: list[dict], summary: dict, out_dir: Path, fmt: str = "png") -> list[Path]:
    """The table, the figures, then summary.json (last; ``output_error`` in it if another file failed)."""
    out_dir = Path(out_dir)

    def others() -> list[Path]:
        return [*write_table(rows, out_dir), *figures(rows, summary, out_dir, fmt)]

    return output_files.write_outputs(summary, out_dir / "summary.json", others)
