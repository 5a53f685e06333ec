"""A private network namespace whose multicast stays on the loopback interface, for processes on one host.

python-can's udp_multicast joins its group on the interface the routing
table gives the group (``INADDR_ANY``) and sends there. On a host whose
only route is the default one, that is the NIC: every frame is also
transmitted on the LAN, and in a virtual machine each send is a virtio
kick, an exit to the hypervisor (``perf`` on this project's machine:
``iowrite16`` and the softirqs it brings were a fifth of the drive
process's cycle, and a send cost 10-14 us against 6 us over ``lo``).
``loopback_multicast()`` moves this thread, and every process it starts,
into a new network namespace with ``lo`` up, multicast on it and
224.0.0.0/4 routed over it, and moves back when the block ends: the
host's network and its routing are not touched, and no frame leaves the
namespace. The same from a shell, for ``drsc hil drive`` and ``drsc hil
controller`` started by hand (both inside one namespace): docs/hil.md,
"Drives and controller in separate processes on a host without vcan".

Linux only; needs CAP_SYS_ADMIN (root) and iproute2's ``ip``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import shutil
import subprocess
from contextlib import contextmanager

from hil.errors import HilError

__all__ = ["loopback_multicast", "LO_SETUP"]

CLONE_NEWNET = 0x40000000

#: the ``ip`` commands run in the new namespace
LO_SETUP = (("link", "set", "lo", "up", "multicast", "on"), ("route", "add", "224.0.0.0/4", "dev", "lo"))


def _libc():
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    if not hasattr(libc, "unshare") or not hasattr(libc, "setns"):
        raise HilError("a private network namespace needs Linux's unshare(2) and setns(2); this libc has neither")
    return libc


@contextmanager
def loopback_multicast():
    """``with loopback_multicast():`` the block and the processes it starts in a new network namespace, multicast on lo.

    Raises HilError naming what is missing (not Linux, no CAP_SYS_ADMIN, no
    ``ip``, a setup command that failed); this thread is then back in its
    own namespace. Not RT-safe.
    """
    ip = shutil.which("ip")
    if ip is None:
        raise HilError("a private network namespace needs iproute2's `ip` (apt-get install iproute2)")
    libc = _libc()
    own = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    try:
        if libc.unshare(CLONE_NEWNET) != 0:
            err = ctypes.get_errno()
            raise HilError(f"unshare(CLONE_NEWNET) failed ({os.strerror(err)}): a private network namespace needs root")
        try:
            for args in LO_SETUP:
                r = subprocess.run([ip, *args], capture_output=True, text=True)
                if r.returncode != 0:
                    why = (r.stderr.strip().splitlines() or [f"exit {r.returncode}"])[-1]
                    raise HilError(f"`ip {' '.join(args)}` failed in the private network namespace: {why}")
            yield
        finally:
            if libc.setns(own, CLONE_NEWNET) != 0:  # back to the host's: the new one ends with its last process
                err = ctypes.get_errno()
                raise HilError(f"setns back to this process's network namespace failed ({os.strerror(err)})")
    finally:
        os.close(own)
