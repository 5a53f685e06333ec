"""ST real literals: an LREAL value as text MATIEC accepts and C reads back as exactly that double. Not RT-safe.

Its own module because the translator (drsc_rt.export.translate) and the FB writer (drsc_rt.export.st)
both write literals, and st imports the translator.
"""

from __future__ import annotations

import math

from drsc_rt.errors import ConfigError

__all__ = ["st_real"]

# MATIEC checks every real literal with strtof (constant_folding.cc), so it refuses what a float
# cannot hold; a margin inside FLT_MIN = 1.1754943508222875e-38 and FLT_MAX = 3.4028234663852886e38
_LIT_MIN = 1.2e-38
_LIT_MAX = 3.4e38
_POW2_DOWN = 2.0**-100  # 7.8886090522101181E-31, an exact decimal round trip
_POW2_UP = 2.0**100


def _lit(v: float) -> str:
    return f"{v:.16E}"  # 17 significant digits: reads back as the same double


def st_real(v: float, what: str = "value") -> str:
    """An LREAL literal (or exact product of literals) that MATIEC accepts and C reads as exactly ``v``."""
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(f"{what} is {v}: ST has no literal for a non-finite LREAL")
    if v == 0.0:
        return "-0.0" if math.copysign(1.0, v) < 0 else "0.0"
    a, factors = v, []
    while abs(a) < _LIT_MIN:
        a *= _POW2_UP  # exact: a power of two
        factors.append(_POW2_DOWN)
    while abs(a) > _LIT_MAX:
        a *= _POW2_DOWN
        factors.append(_POW2_UP)
    if not factors:
        return _lit(v)
    text = "(" + " * ".join([_lit(a), *(_lit(f) for f in factors)]) + ")"
    back = a
    for f in factors:
        back *= f
    if back != v:  # cannot happen for a finite double (scaling by powers of two), but never emit a wrong one
        raise ConfigError(f"{what} = {v!r} cannot be written exactly as an ST literal")
    return text
