"""drsc_rt: Delayed Reference Synchronization Control for electrohydraulic axes.

The controller (``Controller``, kernels in ``drsc_rt._kernels``), the closed
loop simulator (``drsc_rt.simulation``) and scenarios (``drsc_rt.scenario``).
The nonlinear plant lives in the sibling package ``plant``.
"""

from drsc_rt.controller import Controller
from drsc_rt.errors import ConfigError, DrscError, OutputError, ScenarioError
from drsc_rt.faults import fault_message
from drsc_rt.layout import MODE_DRSC, MODE_INDEPENDENT, MODE_MASTER_SLAVE

__all__ = [
    "Controller",
    "ConfigError",
    "DrscError",
    "OutputError",
    "ScenarioError",
    "fault_message",
    "MODE_DRSC",
    "MODE_INDEPENDENT",
    "MODE_MASTER_SLAVE",
]
__version__ = "0.1.0"
