"""Figure helpers every output uses: a headless figure, ``save``, and the panels of a run. Not RT-safe.

The figures are drawn on ``matplotlib.figure.Figure`` objects with an
explicit Agg canvas rather than through pyplot after ``matplotlib.use("Agg")``:
the result is the same headless rendering, but importing this module
never switches the backend of a user's own pyplot session, and no figure is
left open in pyplot's global registry. matplotlib (the ``plot`` extra) is
imported on the first figure, not with this module.
"""

from __future__ import annotations

from pathlib import Path

from drsc_rt._atomic import atomic_write
from drsc_rt.simulation import PA_PER_BAR, SimResult
from plant.layout import P_AMBIENT_PA

__all__ = [
    "new_figure",
    "save",
    "NO_DATE",
    "SVG_SALT",
    "plot_positions",
    "plot_references",
    "plot_commands",
    "plot_pressures",
]


def new_figure(nrows: int = 1, height_in: float = 3.0, width_in: float = 8.0):
    """A headless figure with ``nrows`` stacked axes sharing the time axis."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, 1.0 + height_in * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


# savefig metadata without the creation date, and a fixed salt for the SVG's element ids: the same
# run gives the same SVG or PDF bytes (a figure under version control changes only when the run does)
NO_DATE = {"png": None, "svg": {"Date": None}, "pdf": {"CreationDate": None}}
SVG_SALT = {"svg.hashsalt": "drsc_rt"}


def save(fig, path: Path, xlabel: str = "t (s)", legend_outside: bool = False) -> Path:
    """Finish (grid, legends, ``xlabel`` under the last axes) and write ``fig``; the format is ``path``'s suffix.

    ``legend_outside``: each legend right of its axes, where it covers no data (for panels with many
    entries). One of FORMATS (drsc_rt.vocabulary); written atomically, with NO_DATE and SVG_SALT.
    """
    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            if legend_outside:
                ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
            else:
                ax.legend(fontsize="small")
    fig.axes[-1].set_xlabel(xlabel)
    fmt = path.suffix[1:]
    from matplotlib import rc_context

    with atomic_write(path, "wb") as f, rc_context(SVG_SALT):
        fig.savefig(f, format=fmt, dpi=110, metadata=NO_DATE[fmt])
    return path


def plot_positions(ax, r: SimResult, title: str) -> None:
    for i in range(r.x_mm.shape[1]):
        ax.plot(r.t_s, r.x_mm[:, i], label=f"x{i + 1}")
    ax.plot(r.t_s, r.x_ref_undelayed_mm, "k:", label="x_ref(t)")
    ax.set(ylabel="position (mm)", title=title)


def plot_references(ax, r: SimResult, title: str) -> None:
    ax.plot(r.t_s, r.x_ref_undelayed_mm, "k:", label="x_ref(t), undelayed")
    mode = r.controller.mode
    master = int(r.controller.params[0]["master_axis"])  # 0-based
    for i in range(r.x_ref_mm.shape[1]):
        if mode == "drsc":
            label = f"x_ref{i + 1} = x_ref(l), delayed (tracked by axis {i + 1})"
        elif mode == "master-slave" and i != master:
            label = f"x_ref{i + 1} = x{master + 1} measured (axis {i + 1} follows the master)"
        else:
            label = f"x_ref{i + 1} = x_ref(t) (tracked by axis {i + 1})"
        ax.plot(r.t_s, r.x_ref_mm[:, i], label=label)
    ax.set(ylabel="reference (mm)", title=title)


def plot_commands(ax, r: SimResult, title: str) -> None:
    for i in range(r.command_v.shape[1]):
        ax.plot(r.t_s, r.command_v[:, i], label=f"y{i + 1}")
    ax.set(ylabel="command (V)", title=title)


def plot_pressures(axes, r: SimResult, name: str) -> None:
    """One axes per cylinder: both chamber pressures in bar abs, with its supply and tank (absolute) if known."""
    plant = r.meta.get("plant", {})  # the resolved scenario; a HIL run's result may carry none
    ambient_bar = P_AMBIENT_PA / PA_PER_BAR
    for i, ax in enumerate(axes):
        ax.plot(r.t_s, r.pa_pa[:, i] / PA_PER_BAR, label=f"pa{i + 1}_bar_abs (chamber A)")
        ax.plot(r.t_s, r.pb_pa[:, i] / PA_PER_BAR, label=f"pb{i + 1}_bar_abs (chamber B)")
        table = plant.get(f"axis{i + 1}")
        if table is not None:  # the scenario's pressures are gauge: add the ambient
            ax.axhline(table["supply_pressure_bar"] + ambient_bar, color="k", ls=":", lw=0.8, label="supply")
            ax.axhline(table["tank_pressure_bar"] + ambient_bar, color="k", ls="--", lw=0.8, label="tank")
        ax.set(ylabel=f"axis {i + 1} pressure (bar abs)")
    axes[0].set_title(f"{name}: chamber pressures, absolute (gauge + {ambient_bar:g} bar)")
