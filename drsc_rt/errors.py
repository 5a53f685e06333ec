"""Exceptions of the package.

    DrscError                      base of everything raised here
     +-- ConfigError               a parameter is missing, unknown or out of range
     +-- ScenarioError             a scenario cannot be found or parsed
     +-- OutputError               an output folder or file cannot be written

Each message is one line: what was wrong, its unit, and what is allowed.
Real-time kernels never raise; they set fault codes (see drsc_rt.faults).
"""

from __future__ import annotations

__all__ = ["DrscError", "ConfigError", "ScenarioError", "OutputError", "ExportError"]


class DrscError(Exception):
    """Base class of the package's errors."""


class ConfigError(DrscError, ValueError):
    """A configuration value is missing, unknown, or outside its allowed range."""


class ScenarioError(DrscError):
    """A scenario name is unknown or its file cannot be read or parsed."""


class OutputError(DrscError):
    """An output folder or file cannot be created or written."""


class ExportError(DrscError):
    """A scenario or an option ``drsc export`` cannot turn into a library (one line)."""
