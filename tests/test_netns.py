"""hil.netns.loopback_multicast: a private network namespace whose multicast stays on lo (needs root, as CI runs).

The bench's separate processes run in it (hil.bench_realtime --processes --route lo). What is checked:
inside, the group is routed over lo and python-can's udp_multicast carries a frame between two buses;
a bus outside on the same group and port does not hear it; afterwards this thread is back in its own
namespace and the host's routes are as they were; a process started inside is inside.
"""

from __future__ import annotations

import os
import shutil
import subprocess

import can
import pytest

from hil import netns
from hil.errors import HilError

needs_root = pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("ip") is None, reason="a network namespace needs root and iproute2's ip"
)
GROUP, PORT = "239.74.9.9", 47011


def _ns() -> int:
    return os.stat("/proc/thread-self/ns/net").st_ino


def _ip(*args: str) -> str:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=True).stdout


def _frame() -> can.Message:
    return can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False)


@needs_root
def test_inside_multicast_goes_over_lo_and_stays_there_and_afterwards_nothing_of_the_host_changed():
    ns0, routes0 = _ns(), _ip("route")
    assert " dev lo " not in _ip("route", "get", GROUP)  # the host's own route (its NIC here)
    with can.Bus(interface="udp_multicast", channel=GROUP, port=PORT) as outside:
        with netns.loopback_multicast():
            assert _ns() != ns0
            assert " dev lo " in _ip("route", "get", GROUP)
            child = subprocess.run(["readlink", "/proc/self/ns/net"], capture_output=True, text=True).stdout
            with (
                can.Bus(interface="udp_multicast", channel=GROUP, port=PORT) as a,
                can.Bus(interface="udp_multicast", channel=GROUP, port=PORT) as b,
            ):
                a.send(_frame())
                got = b.recv(2.0)
        heard = outside.recv(0.3)
    assert got is not None and got.arbitration_id == 0x181 and bytes(got.data) == b"\x01\x02", got
    assert heard is None, heard  # no frame left the namespace
    assert child.strip() != f"net:[{ns0}]" and child.startswith("net:[")
    assert _ns() == ns0 and _ip("route") == routes0


def test_without_ip_it_is_one_line_naming_the_package(monkeypatch):
    monkeypatch.setattr(netns.shutil, "which", lambda name: None)
    ns0 = _ns()
    with pytest.raises(HilError, match=r"needs iproute2's `ip` \(apt-get install iproute2\)"):
        with netns.loopback_multicast():
            pass
    assert _ns() == ns0


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to drop it")
def test_a_user_without_the_right_gets_one_line_saying_it_needs_root_and_stays_where_it_was():
    """A forked child drops to nobody (uid/gid 65534) and tries: the module is already loaded, so the child
    needs no access to the checkout (CI's clone may be in a folder only root can read)."""
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        try:
            os.setgroups([])
            os.setgid(65534)
            os.setuid(65534)
            n = _ns()
            try:
                netns.loopback_multicast().__enter__()
                said = "entered"
            except HilError as exc:
                said = f"HilError {exc} {_ns() == n}"
            os.write(write, said.encode())
        finally:
            os._exit(0)
    os.close(write)
    with os.fdopen(read) as f:
        said = f.read()
    os.waitpid(pid, 0)
    assert said == (
        "HilError unshare(CLONE_NEWNET) failed (Operation not permitted): a private network namespace needs root True"
    ), said


@needs_root
def test_a_setup_command_that_fails_is_one_line_and_this_thread_is_back_in_its_own_namespace(monkeypatch):
    monkeypatch.setattr(netns, "LO_SETUP", (("link", "set", "drsc-no-such-dev", "up"),))
    ns0 = _ns()
    with pytest.raises(HilError) as exc:
        with netns.loopback_multicast():
            pass
    msg = str(exc.value)
    assert msg.startswith("`ip link set drsc-no-such-dev up` failed in the private network namespace: "), msg
    assert "\n" not in msg
    assert _ns() == ns0
