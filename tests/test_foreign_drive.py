"""A CiA 408 drive that is not ours (issue 22 item 1): optional objects, position scaling, EMCY labels.

The drives here are python-canopen LocalNodes built from standard objects only (``ForeignDrive``), served by
canopen's own Network thread on a private virtual channel; nothing of hil/drive.py runs on their side.
"""

from __future__ import annotations

import pytest

from hil import codec as C


@pytest.mark.parametrize(
    ("code", "text"),
    [
        (0x3100, "voltage: mains voltage"),  # the code, labelled "manufacturer-specific" before
        (0x2310, "current, device output side"),
        (0x4210, "temperature: device"),
        (0x5000, "device hardware"),
        (0x6320, "device software: data set"),
        (0x7000, "additional modules"),
        (0x8110, "CAN overrun (objects lost)"),
        (0x8120, "CAN in error passive mode"),
        (0x8130, "heartbeat / life guard error"),
        (0x8140, "recovered from bus off"),
        (0x8210, "PDO not processed due to length error"),
        (0x8250, "RPDO timeout"),
        (0x8111, "monitoring: communication"),
        (0x9000, "external error"),
        (0xF001, "additional functions"),
        (0xFF42, "device specific"),
        (0xA000, "reserved error code"),
    ],
)
def test_emcy_codes_are_labelled_from_the_cia301_table(code, text):
    assert C.emcy_text(code) == text


def test_emcy_classes_agree_with_canopen():
    """Each code's CiA 301 class (ours, finer) begins with python-canopen's EmcyError description of it."""
    from canopen.emcy import EmcyError

    for code in range(0, 0x10000, 0x10):
        theirs = EmcyError(code, 0, b"", 0.0).get_desc().lower()
        ours = next((label for value, mask, label in C.EMCY_CLASSES if code & mask == value), "")
        assert ours.startswith(theirs) if theirs else ours == "", (hex(code), ours, theirs)
