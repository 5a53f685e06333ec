"""Exceptions of the soft-HIL package (a branch of drsc_rt's tree).

    drsc_rt.errors.DrscError
     +-- HilError                  anything the HIL layer rejects or cannot do
          +-- BusError             a CAN bus cannot be opened or used (interface, channel, permissions)
          +-- NodeError            a node did not answer (boot, SDO) or answered wrongly, before the run
          +-- RealtimeError        --rt-priority was asked for but is not permitted here

Faults *during* a run (a lost drive, an EMCY) are not exceptions: they are
latched, reported in the result (``HilFault``) and turned into exit status 1.
"""

from __future__ import annotations

from drsc_rt.errors import DrscError

__all__ = ["HilError", "BusError", "NodeError", "RealtimeError"]


class HilError(DrscError):
    """Base class of the errors of hil/."""


class BusError(HilError):
    """A CAN bus cannot be opened or used."""


class NodeError(HilError):
    """A CANopen node did not come up or answered wrongly while being configured."""


class RealtimeError(HilError):
    """Real-time scheduling (SCHED_FIFO, mlockall) was requested but is not permitted."""
