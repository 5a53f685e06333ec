"""The plots of ``drsc identify fit --plots DIR`` (the plot extra). Not RT-safe.

fit.png          per axis: the logged position and the prediction of BASE and of the fit (over the
                 fit's horizon), then the fit's residual of every signal
correlation.png  per axis: the correlation matrix of the fitted parameters (|r| > 0.9 marked)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drsc_rt._atomic import atomic_write
from drsc_rt.errors import OutputError
from drsc_rt.identify import fit as F

__all__ = ["write"]


def _figure(nrows: int, ncols: int, width_in: float, height_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def _save(fig, path: Path) -> Path:
    with atomic_write(path, "wb") as f:
        fig.savefig(f, format="png", dpi=100, metadata={"Software": None})
    return path


def write(out_dir: str, base: dict, result: F.FitResult, log, horizon_s: float) -> list[Path]:
    """Write fit.png and correlation.png into ``out_dir`` (created); return their paths."""
    folder = Path(out_dir)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create --plots folder {folder}: {exc.strerror or exc}") from None
    before = F.prediction(base, log, horizon_s=horizon_s)
    after = F.prediction(result.resolved, log, horizon_s=horizon_s)
    n = log.n_axes
    fig, axes = _figure(2, n, 5.5 * n, 6.5)
    t = log.t_s
    for i in range(n):
        top, bottom = axes[0, i], axes[1, i]
        top.plot(t, log.x_mm[:, i], "k", lw=1.0, label="logged")
        if before[i] is not None:
            top.plot(t, before[i][0][2], lw=0.8, label="BASE's prediction")
        if after[i] is not None:
            top.plot(t, after[i][0][2], "--", lw=0.8, label="fitted prediction")
            for name, _, _, err in after[i]:
                unit = "mm" if name.endswith("_mm") else "bar"
                bottom.plot(t, err, lw=0.6, label=f"{name} ({unit})")
        top.set(title=f"axis {i + 1}: position, horizon {horizon_s:g} s", ylabel="x (mm)")
        bottom.set(title="fitted residual (position less each horizon's mean)", xlabel="t (s)", ylabel="error")
        for ax in (top, bottom):
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize="small")
    paths = [_save(fig, folder / "fit.png")]
    fig, axes = _figure(1, len(result.axes), 5.0 * len(result.axes), 4.8)
    for j, a in enumerate(result.axes):
        ax = axes[0, j]
        c = np.nan_to_num(a.correlation)
        im = ax.imshow(c, vmin=-1.0, vmax=1.0, cmap="RdBu_r")
        labels = [k.replace("_lpm_per_bar", "").replace("_percent", "").replace("_n_s_per_m", "") for k in a.keys]
        ax.set_xticks(range(len(a.keys)), labels, rotation=60, ha="right", fontsize="x-small")
        ax.set_yticks(range(len(a.keys)), labels, fontsize="x-small")
        for r in range(len(a.keys)):
            for s in range(len(a.keys)):
                if r != s and abs(c[r, s]) > F.CORRELATION_LIMIT:
                    ax.text(s, r, f"{c[r, s]:.2f}", ha="center", va="center", fontsize="x-small")
        ax.set_title(f"axis {a.axis}: parameter correlation")
        fig.colorbar(im, ax=ax, shrink=0.8)
    paths.append(_save(fig, folder / "correlation.png"))
    return paths
