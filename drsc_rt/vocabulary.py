"""The words and numbers every floor shares and the command line shows before anything runs. RT-irrelevant.

Only constants, and no import beyond the standard library: ``drsc --help``
and every ``drsc CMD --help`` build their parsers from these without loading
numpy, numba or the kernels (drsc_rt.cli imports the rest inside each
command). Each constant keeps its public name where it belongs too
(``scenario.MAX_AXES``, ``output.run.FORMATS``, ...), imported from here.
"""

from __future__ import annotations

__all__ = [
    "CONTROLLER_MODES",
    "FORMATS",
    "MAX_AXES",
    "SETTLE_TOLERANCE_MM",
    "DEFAULT_TRADE_TRIALS",
    "SAMPLERS",
    "DEFAULT_BATCH",
    "CONNECT_TIMEOUT_S",
]

#: The controller modes by name, in the order of their codes (drsc_rt.layout.MODE_NAMES, drsc_rt.config.MODES).
CONTROLLER_MODES = ("independent", "master-slave", "drsc", "cross-coupled")
#: Figure formats of the outputs (matplotlib writes each without extra packages).
FORMATS = ("png", "svg", "pdf")
#: Most axes a scenario may have: a CANopen bus has drive node ids 1..126 (127 is the controller's), so a
#: scenario the HIL can run; the simulation's cost grows with the axis count (and DRSC's coupling with its square).
MAX_AXES = 126
#: Half-width of the band around the final target in which the axes must settle (``scenario.settle_time``), mm.
SETTLE_TOLERANCE_MM = 0.05
#: Trials per controller and path of ``drsc reproduce`` (--trials); a shortened reproduction (``duration_s``
#: given, as in the tests) runs reproduce.trade.SHORT_TRADE_TRIALS, a smoke test of the outputs rather than a study.
DEFAULT_TRADE_TRIALS = 64
#: Optuna's samplers of ``drsc tune`` (drsc_rt.study.tune).
SAMPLERS = ("tpe", "nsga2")
#: Trials asked and evaluated together by ``drsc tune`` (drsc_rt.study.tune's docstring: never the number of workers).
DEFAULT_BATCH = 16
#: How long ``drsc sweep`` and ``drsc tune`` try to reach a --scheduler before one line and exit 2, s.
CONNECT_TIMEOUT_S = 10.0
