"""README's embedding example, run as written: it gives what ``drsc simulate path1`` gives, bit for bit."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from drsc_rt import scenario

README = Path(__file__).resolve().parents[1] / "README.md"


def _first_python_block(section: str) -> str:
    text = README.read_text()
    body = text[text.index(section) :]
    return re.search(r"```python\n(.*?)```", body, re.S).group(1)


def test_the_readme_embedding_loop_reproduces_drsc_simulate_path1():
    code = _first_python_block("## Embedding `step()` in your own loop")
    assert "scenario.build(" in code and "ctrl.step(x, y)" in code
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - the documentation's own example
    ctrl, x = ns["ctrl"], ns["x"]
    resolved = scenario.resolve(scenario.load("path1"))
    sim = scenario.simulate(resolved)
    assert int(ctrl.state[0]["tick"]) == len(sim.t_s) == 3000
    assert np.array_equal(x, sim.x_mm[-1])  # the last measurement, bit for bit
    assert ctrl.state[0]["tau_s"] == sim.tau_s[-1] and ctrl.state[0]["l_s"] == sim.l_s[-1]
    assert np.array_equal(ns["y"], sim.command_v[-1])
    # the figure the README quotes next to the example is the run's
    figure = f"{scenario.summary(sim)['max_sync_error_mm']:.3f}"
    assert f"max sync error {figure} mm" in README.read_text().replace("\n", " ")
