"""hil/inproc.py, python-can interface ``drsc_inproc``: python-can's ``virtual`` contract, without a deep copy.

The contract is python-can's (its own test/back2back_test.py and
test_interface_virtual.py check the same for ``virtual``): every bus on a
channel receives what the others send, in send order, each its own Message
(changing a received frame changes nobody else's); own frames only with
receive_own_messages; is_rx and channel set per receiver; recv with a
timeout wakes up for a frame sent from another thread; a shut-down bus
leaves the channel. Then the HIL on it: a lockstep run gives the same
frames and figures as on python-can's virtual bus.
"""

from __future__ import annotations

import threading
import time

import can
import pytest

from drsc_rt import cli
from hil.inproc import InprocBus


def _frame(i: int, data=(1, 2, 3)) -> can.Message:
    return can.Message(arbitration_id=i, data=bytes(data), is_extended_id=False)


@pytest.fixture
def buses():
    opened = []

    def make(channel="t-inproc", **kw):
        b = can.Bus(interface="drsc_inproc", channel=channel, **kw)
        opened.append(b)
        return b

    yield make
    for b in opened:
        b.shutdown()


def test_selected_through_python_cans_entry_point(buses):
    assert isinstance(buses(), InprocBus)
    assert can.interfaces.BACKENDS["drsc_inproc"] == ("hil.inproc", "InprocBus")


def test_every_other_bus_receives_each_frame_in_order_as_its_own_message(buses):
    a, b, c = buses(), buses(), buses()
    for i in range(1, 6):
        a.send(_frame(0x180 + i, [i] * 8))
    for rx in (b, c):
        got = [rx.recv(0) for _ in range(5)]
        assert [m.arbitration_id for m in got] == [0x181, 0x182, 0x183, 0x184, 0x185]
        assert [bytes(m.data) for m in got] == [bytes([i] * 8) for i in range(1, 6)]
        assert all(m.is_rx and m.channel == "t-inproc" and not m.is_extended_id for m in got)
        assert rx.recv(0) is None
    assert a.recv(0) is None  # not its own frames
    a.send(_frame(0x77F))
    mb, mc = b.recv(0), c.recv(0)
    assert mb is not mc and mb.data is not mc.data
    mb.data[0] = 0xFF
    mb.timestamp = 0.0
    assert mc.data[0] == 1 and mc.timestamp != 0.0  # a receiver changing its frame changes nobody else's
    sent = _frame(0x181, [7] * 8)
    a.send(sent)
    sent.data[0] = 0  # a sender reusing its buffer at once (the drives' TPDOs) changes nothing sent
    assert b.recv(0).data[0] == 7 and c.recv(0).data[0] == 7


def test_own_frames_only_when_asked_and_marked_as_sent(buses):
    a, b = buses(receive_own_messages=True), buses()
    a.send(_frame(0x601))
    own = a.recv(0)
    assert own is not None and own.arbitration_id == 0x601 and own.is_rx is False
    assert b.recv(0).is_rx is True


def test_timestamps_are_the_send_time_unless_preserved(buses):
    a, b = buses(), buses(preserve_timestamps=True)
    m = _frame(0x80)
    m.timestamp = 12.5
    before = time.time()
    a.send(m)
    assert before <= b.recv(0).timestamp <= time.time()
    b.send(m)
    assert a.recv(0).timestamp == 12.5


def test_channels_are_separate_and_a_shut_down_bus_leaves_its_channel(buses):
    a, b, other = buses("ch-a"), buses("ch-a"), buses("ch-b")
    a.send(_frame(0x181))
    assert other.recv(0) is None and b.recv(0) is not None
    b.shutdown()
    a.send(_frame(0x182))  # no receiver left on ch-a: nothing to deliver, no error
    with pytest.raises(can.CanOperationError):
        b.send(_frame(0x183))
    with pytest.raises(can.CanOperationError):
        b.recv(0)


def test_recv_waits_for_a_frame_from_another_thread_and_times_out_empty(buses):
    a, b = buses(), buses()
    assert b.recv(0.01) is None
    sender = threading.Timer(0.05, a.send, args=(_frame(0x281),))
    sender.start()
    try:
        got = b.recv(5.0)
    finally:
        sender.join()
    assert got is not None and got.arbitration_id == 0x281


def test_shutdown_wakes_a_waiting_receive(buses):
    b = buses()
    errors = []

    def wait():
        try:
            b.recv(5.0)
        except can.CanOperationError as exc:
            errors.append(exc)

    t = threading.Thread(target=wait)
    t.start()
    time.sleep(0.05)
    b.shutdown()
    t.join(5.0)
    assert not t.is_alive() and len(errors) == 1


def test_python_cans_filters_apply(buses):
    a = buses()
    b = buses(can_filters=[{"can_id": 0x180, "can_mask": 0x780}])
    a.send(_frame(0x701))
    a.send(_frame(0x181))
    assert b.recv(1.0).arbitration_id == 0x181  # the 0x701 before it is dropped by the filter
    assert b.recv(0) is None


def test_a_lockstep_hil_run_is_the_same_on_virtual_and_on_drsc_inproc(tmp_path, capsys):
    """The frames (ids, data, direction, order, timestamps within the run) and the figures are identical."""
    runs = {}
    for iface in ("virtual", "drsc_inproc"):
        cap = tmp_path / f"{iface}.log"
        code = cli.main(["hil", "run", "path1", "--duration", "0.3", "-i", iface, "--log", str(cap), "--json"])
        out, _ = capsys.readouterr()
        assert code == 0
        frames = list(can.LogReader(str(cap)))
        t0 = frames[0].timestamp
        runs[iface] = (
            [(m.arbitration_id, bytes(m.data), m.is_rx, round(m.timestamp - t0, 6)) for m in frames],
            __import__("json").loads(out),
        )
    (fv, sv), (fi, si) = runs["virtual"], runs["drsc_inproc"]
    assert len(fv) > 1000 and fv == fi
    for key in ("max_sync_error_mm", "final_positions_mm", "final_delay_s", "frames_tx", "frames_rx", "cycles"):
        assert sv[key] == si[key], key


def test_filters_act_on_arrival_so_a_poll_does_not_stop_at_a_dropped_frame(buses):
    a = buses()
    b = buses(can_filters=[{"can_id": 0x181, "can_mask": 0x7FF, "extended": False}])
    a.send(_frame(0x701))
    a.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=True))  # 29-bit: not accepted
    a.send(_frame(0x181))
    assert b.recv(0).arbitration_id == 0x181  # BusABC.recv(0) would return None at the dropped 0x701
    assert b.recv(0) is None
    b.set_filters(None)
    a.send(_frame(0x701))
    assert b.recv(0).arbitration_id == 0x701


def _sdo_write(bus, node, index, sub, value):
    data = bytes([0x23, index & 0xFF, index >> 8, sub]) + value.to_bytes(4, "little")
    bus.send(can.Message(arbitration_id=0x600 + node, data=data, is_extended_id=False))


def test_a_drive_on_its_own_bus_filters_what_it_consumes_and_follows_its_configuration(buses):
    from drsc_rt import scenario as S
    from hil.run import make_drives, prepare

    resolved = prepare(S.resolve(S.load("path1")))
    master = buses("t-filter", receive_own_messages=False)
    (drive,) = make_drives(buses("t-filter"), resolved, [1, 2], [0], filter_bus=True)
    consumed = {0x000, 0x080, 0x201, 0x601, 0x77F}  # NMT, SYNC, RPDO1, SDO request, the master's heartbeat
    assert drive.consumed_cob_ids() >= consumed
    assert {f["can_id"] for f in drive.bus.filters} == drive.consumed_cob_ids()
    assert 0x182 not in drive.consumed_cob_ids()  # another drive's TPDO never reaches it
    _sdo_write(master, 1, 0x1400, 1, 0x80000201)  # RPDO1 not valid, then valid on 0x250 (CiA 301 procedure)
    drive.poll()
    _sdo_write(master, 1, 0x1400, 1, 0x250)
    drive.poll()
    ids = {f["can_id"] for f in drive.bus.filters}
    assert 0x250 in ids and 0x201 not in ids and ids == drive.consumed_cob_ids()
    answers = [master.recv(0) for _ in range(3)]  # boot-up, then the two SDO answers (0x60: download done)
    assert [m.data[0] for m in answers if m is not None and m.arbitration_id == 0x581] == [0x60, 0x60]
    master.send(can.Message(arbitration_id=0x000, data=b"\x81\x01", is_extended_id=False))  # NMT reset node
    drive.poll()
    ids = {f["can_id"] for f in drive.bus.filters}
    assert 0x201 in ids and 0x250 not in ids  # the reset values again
