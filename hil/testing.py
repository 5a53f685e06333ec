"""Test helpers of hil/: a fixture that fails a test leaking a CAN bus.

Import it into a test module (``from hil.testing import no_bus_leak``) to
make it autouse there; tests/conftest.py already fails leaked threads.
"""

from __future__ import annotations

import pytest
from can.interfaces import virtual

from hil.bus import open_buses


@pytest.fixture(autouse=True)
def no_bus_leak():
    """Fail a test that leaves a bus opened by hil.bus.open_bus, or a virtual channel, open."""
    before = {id(b) for b in open_buses()}
    channels_before = set(virtual.channels)
    yield
    leaked = [b for b in open_buses() if id(b) not in before]
    stale = set(virtual.channels) - channels_before
    for b in leaked:
        b.shutdown()
    if leaked or stale:
        pytest.fail(
            f"test leaked {len(leaked)} bus(es) and virtual channel(s) {sorted(map(str, stale))}", pytrace=False
        )
