"""Shared fixtures: a thread-leak guard and quick scenario builders.

``NUMBA_CACHE_DIR`` should point at a writable folder before numba is
imported (the kernels are compiled with ``cache=True``); it defaults to
/tmp/nbcache_tests here. numba's cache does not notice edits in a callee
module: if results look stale, delete that folder.
"""

from __future__ import annotations

import copy
import os
import threading

os.environ.setdefault("NUMBA_CACHE_DIR", "/tmp/nbcache_tests")

import pytest  # noqa: E402

from drsc_rt import scenario as S  # noqa: E402

# ---------------------------------------------------------------- thread leaks


@pytest.fixture(autouse=True)
def no_thread_leak():
    """Fail a test that leaves a thread running (python-can's conftest idea)."""
    before = set(threading.enumerate())
    yield
    leaked = [t for t in threading.enumerate() if t not in before]
    for t in leaked:
        t.join(timeout=1.0)  # a thread that is just finishing gets a moment
    leaked = [t for t in leaked if t.is_alive()]
    if leaked:
        pytest.fail(f"test leaked {len(leaked)} thread(s): {', '.join(t.name for t in leaked)}", pytrace=False)


# ------------------------------------------------------------ scenario helpers


class Scenarios:
    """Build scenarios quickly from the built-in files, with test-sized changes.

    Every method takes the scenario name and these keyword changes:

    * ``mode`` ("independent", "master-slave", "drsc"), ``k``, ``duration_s``,
      ``substeps``, ``start_delay_s``;
    * ``controller``: a dict merged into ``[controller]``;
    * ``controller_axis`` / ``plant_axis``: a dict merged into every
      ``[controller.axisN]`` / ``[plant.axisN]``;
    * ``moves``: a list replacing ``[[path.move]]``;
    * ``n_axes``: add axes (copies of axis 1) or drop trailing ones.
    """

    @staticmethod
    def raw(name: str = "path1", **changes) -> dict:
        data = copy.deepcopy(S.load(name))
        n_axes = changes.pop("n_axes", None)
        if n_axes is not None:
            for i in range(3, n_axes + 1):
                data["plant"][f"axis{i}"] = copy.deepcopy(data["plant"]["axis1"])
                data["controller"][f"axis{i}"] = copy.deepcopy(data["controller"]["axis1"])
            for i in range(n_axes + 1, len(data["plant"]) + 1):
                data["plant"].pop(f"axis{i}", None)
                data["controller"].pop(f"axis{i}", None)
        if changes.get("mode") is not None:
            data["controller"]["mode"] = changes.pop("mode")
        if changes.get("k") is not None:
            data["controller"]["k"] = changes.pop("k")
        for key in ("duration_s", "substeps"):
            if changes.get(key) is not None:
                data["scenario"][key] = changes.pop(key)
        if changes.get("start_delay_s") is not None:
            data["path"]["start_delay_s"] = changes.pop("start_delay_s")
        if changes.get("moves") is not None:
            data["path"]["move"] = copy.deepcopy(changes.pop("moves"))
        data["controller"].update(changes.pop("controller", None) or {})
        for table, key in (("controller", "controller_axis"), ("plant", "plant_axis")):
            extra = changes.pop(key, None) or {}
            for ax in [k for k in data[table] if k.startswith("axis")]:
                data[table][ax].update(extra)
        for key in ("mode", "k", "duration_s", "substeps", "start_delay_s", "moves"):
            changes.pop(key, None)  # given as None: keep the file's value
        if changes:
            raise TypeError(f"unknown scenario change(s): {sorted(changes)}")
        return data

    def resolved(self, name: str = "path1", **changes) -> dict:
        return S.resolve(self.raw(name, **changes))

    def build(self, name: str = "path1", **changes):
        """(controller, plant, resolved scenario), both reset to the same rest state."""
        r = self.resolved(name, **changes)
        ctrl, plant = S.build(r)
        return ctrl, plant, r

    def simulate(self, name: str = "path1", **changes):
        return S.simulate(self.resolved(name, **changes))

    @staticmethod
    def shorten(resolved: dict, duration_s: float) -> dict:
        """A copy of a resolved scenario that runs for ``duration_s`` only."""
        out = copy.deepcopy(resolved)
        out["scenario"]["duration_s"] = float(duration_s)
        return out


@pytest.fixture(scope="session")
def scenarios() -> Scenarios:
    """Scenario factory (session scoped, so hypothesis tests may use it too)."""
    return Scenarios()
