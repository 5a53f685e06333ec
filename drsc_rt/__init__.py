"""drsc_rt: Delayed Reference Synchronization Control for electrohydraulic axes.

The controller (``Controller``, kernels in ``drsc_rt._kernels``), the closed
loop simulator (``drsc_rt.simulation``) and scenarios (``drsc_rt.scenario``).
The nonlinear plant lives in the sibling package ``plant``.

The names below are loaded on first use (PEP 562), so ``import plant`` (which
uses ``drsc_rt.errors``) does not pull in the controller and numba.
"""

from __future__ import annotations

import importlib

__all__ = [
    "Controller",
    "ConfigError",
    "DrscError",
    "OutputError",
    "ScenarioError",
    "fault_message",
    "MODE_CROSS_COUPLED",
    "MODE_DRSC",
    "MODE_INDEPENDENT",
    "MODE_MASTER_SLAVE",
]
__version__ = "0.1.0"

_WHERE = {
    "Controller": "drsc_rt.controller",
    "ConfigError": "drsc_rt.errors",
    "DrscError": "drsc_rt.errors",
    "OutputError": "drsc_rt.errors",
    "ScenarioError": "drsc_rt.errors",
    "fault_message": "drsc_rt.faults",
    "MODE_CROSS_COUPLED": "drsc_rt.layout",
    "MODE_DRSC": "drsc_rt.layout",
    "MODE_INDEPENDENT": "drsc_rt.layout",
    "MODE_MASTER_SLAVE": "drsc_rt.layout",
}


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'drsc_rt' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
