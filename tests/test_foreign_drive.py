"""A CiA 408 drive that is not ours (issue 22 item 1): optional objects, position scaling, EMCY labels.

The drives here are python-canopen LocalNodes built from standard objects only (``ForeignDrive``), served by
canopen's own Network thread on a private virtual channel; nothing of hil/drive.py runs on their side.
"""

from __future__ import annotations

import struct
import threading
import time

import pytest

canopen = pytest.importorskip("canopen")
from canopen import objectdictionary as cod  # noqa: E402

from hil import codec as C  # noqa: E402
from hil.bus import close_bus, open_bus, parse_bus_spec  # noqa: E402
from hil.errors import NodeError  # noqa: E402
from hil.run import hil_summary, prepare, run_controller  # noqa: E402
from hil.supervisor import SupervisionSettings  # noqa: E402
from hil.testing import no_bus_leak  # noqa: E402, F401 - autouse

START_MM = -55.0  # path1's start: where every foreign axis stands
OPTIONAL = ("0x1014", "0x1029", "0x1401", "0x1801", "0x6314")
#: mm per count of each unit a foreign drive may count in, and its CiA 408 prefix (0x6601:03)
UNITS = {"0.1um": (1e-4, -7), "um": (1e-3, -6)}
OWN_HOLD = 4000  # a foreign drive's own hold setpoint (16384 = 100 %): where 0x6314 is missing, HOLD opens it


def write_eds(od, path) -> None:
    """``od`` as an EDS file, by canopen's writer with a dict of our own: export_od passes none, and canopen
    then fills its shared default ``file_info`` (tests/test_hil_files.py checks that default stays empty)."""
    from canopen.objectdictionary import eds

    with open(path, "w", encoding="utf-8") as f:
        eds.export_eds(od, f, file_info={})


def _var(index, sub, name, dtype, access="rw", default=0):
    v = cod.ODVariable(name, index, sub)
    v.data_type, v.access_type, v.default = dtype, access, default
    return v


def _record(index, name, *members, entries="ro"):
    r = cod.ODRecord(name, index)
    r.add_member(
        _var(index, 0, "Highest sub-index supported", cod.UNSIGNED8, entries, max(m.subindex for m in members))
    )
    for m in members:
        r.add_member(m)
    return r


def standard_od(lacking=(), scaling=None) -> cod.ObjectDictionary:
    """CiA 301 + CiA 408 objects only, none of hil/od.py: ``lacking`` leaves out optional objects (keys of
    OPTIONAL), ``scaling`` = (unit, prefix) adds CiA 408's 0x6601:02/03."""
    U8, U16, U32, I8, I16, I32 = (
        cod.UNSIGNED8,
        cod.UNSIGNED16,
        cod.UNSIGNED32,
        cod.INTEGER8,
        cod.INTEGER16,
        cod.INTEGER32,
    )
    od = cod.ObjectDictionary()
    od.add_object(_var(0x1000, 0, "Device type", U32, "ro", 408))
    od.add_object(_var(0x1001, 0, "Error register", U8, "ro"))
    od.add_object(_var(0x1005, 0, "COB-ID SYNC", U32, "rw", 0x80))
    od.add_object(_var(0x1006, 0, "Communication cycle period", U32))
    if "0x1014" not in lacking:  # its value 0x80 + node id: ForeignDrive sets it
        od.add_object(_var(0x1014, 0, "COB-ID EMCY", U32, "rw", 0x80))
    od.add_object(_record(0x1016, "Consumer heartbeat time", _var(0x1016, 1, "Consumer 1", U32)))
    od.add_object(_var(0x1017, 0, "Producer heartbeat time", U16))
    od.add_object(
        _record(
            0x1018, "Identity", *(_var(0x1018, k, f"sub {k}", U32, "ro", 0x1234 if k == 1 else 0) for k in (1, 2, 3, 4))
        )
    )
    if "0x1029" not in lacking:
        od.add_object(_record(0x1029, "Error behaviour", _var(0x1029, 1, "Communication error", U8)))
    pdos = [(0x1400, 0x1600, 0x200), (0x1800, 0x1A00, 0x180)]
    if "0x1401" not in lacking:
        pdos.append((0x1401, 0x1601, 0x300))
    if "0x1801" not in lacking:
        pdos.append((0x1801, 0x1A01, 0x280))
    for comm, mapping, cob in pdos:
        od.add_object(
            _record(
                comm,
                f"PDO communication 0x{comm:04X}",
                _var(comm, 1, "COB-ID", U32, "rw", 0x80000000 | cob),
                _var(comm, 2, "Transmission type", U8, "rw", 1),
                _var(comm, 5, "Event timer", U16),
            )
        )
        od.add_object(
            _record(
                mapping,
                f"PDO mapping 0x{mapping:04X}",
                *(_var(mapping, k, f"entry {k}", U32) for k in range(1, 9)),
                entries="rw",
            )
        )
    od.add_object(_var(0x6040, 0, "Control word", U16))
    od.add_object(_var(0x6041, 0, "Status word", U16, "ro"))
    od.add_object(_var(0x6042, 0, "Device mode", I8, "rw", 1))
    od.add_object(_var(0x6043, 0, "Control mode", I8, "rw", 2))
    od.add_object(_record(0x6300, "Spool setpoint", _var(0x6300, 1, "Setpoint", I16)))
    od.add_object(_record(0x6301, "Spool actual", _var(0x6301, 1, "Actual", I16, "ro")))
    if "0x6314" not in lacking:
        od.add_object(_record(0x6314, "Hold setpoint", _var(0x6314, 1, "Hold setpoint", I16)))
    position = [_var(0x6601, 1, "Axis position actual", I32, "ro")]
    if scaling is not None:
        position += [_var(0x6601, 2, "Unit", U8, "ro", scaling[0]), _var(0x6601, 3, "Prefix", I8, "ro", scaling[1])]
    od.add_object(_record(0x6601, "Axis position actual", *position))
    return od


class ForeignDrive:
    """A CiA 408 drive built from python-canopen's LocalNode (SDO server, NMT slave, heartbeat) and standard
    objects only; canopen's Network thread serves it. Synchronous RPDO1 (0x6040, 0x6300:01) acts at the next
    SYNC, TPDO1 (0x6041, 0x6601:01, 0x6301:01) answers every SYNC, in OPERATIONAL only (CiA 301). Spool by
    state: ACTIVE the setpoint, HOLD the hold setpoint (0x6314:01 where it has one, else OWN_HOLD), else 0
    (fail-safe). ``switch_s``: a control word written by SDO shows in the status word only this much later (a
    valve's transition time); ``switch_syncs``: ACTIVE commanded by RPDO this many SYNCs later (the bus time of
    a lockstep run; HOLD at once: a lockstep stop sends one SYNC per attempt, 3 in all, so a drive counting
    its way back to HOLD in SYNCs would not get there in the stop; in realtime its windows are wall time).
    ``unit_mm``: mm per count of 0x6601:01. ``emcy_cob_id``: 0x1014 at power-on (None: 0x80 + node id)."""

    def __init__(self, network, node_id, od, *, unit_mm=1e-4, switch_s=0.0, switch_syncs=0, emcy_cob_id=None):
        self.node = network.create_node(node_id, od)
        if 0x1014 in od:
            cob_id = emcy_cob_id if emcy_cob_id is not None else 0x80 + node_id
            self.node.data_store[0x1014] = {0: struct.pack("<I", cob_id)}
        self.node_id, self.network, self.unit_mm, self.switch_s = node_id, network, unit_mm, switch_s
        self.has_hold = 0x6314 in od
        self.state, self.target, self.switch_at = C.INIT, C.INIT, None
        self.switch_syncs, self.syncs_left = switch_syncs, 0
        self.x_mm, self.spool, self.setpoint = START_MM, 0, 0
        self.rpdo, self.lock = None, threading.Lock()
        self.sdo_requests: list[tuple[int, int]] = []  # (index, sub) of every SDO request it got
        self.node.add_read_callback(self._read)
        self.node.add_write_callback(self._write)
        network.subscribe(0x80, self._on_sync)
        network.subscribe(0x200 + node_id, self._on_rpdo)
        network.subscribe(0x600 + node_id, self._on_sdo_request)
        self.node.nmt.state = "PRE-OPERATIONAL"

    @property
    def operational(self) -> bool:
        return self.node.nmt.state == "OPERATIONAL"

    def stored(self, index: int, sub: int) -> int:
        """An object's value as last written (its default before), past the read callback."""
        var = self.node.object_dictionary[index]
        var = var[sub] if not isinstance(var, cod.ODVariable) else var
        data = self.node.data_store.get(index, {}).get(sub)
        return var.decode_raw(data) if data is not None else var.default

    def hold_setpoint(self) -> int:
        return self.stored(0x6314, 1) if self.has_hold else OWN_HOLD

    def _settle(self) -> None:
        if self.switch_at is not None and time.monotonic() >= self.switch_at:
            self.state, self.switch_at = self.target, None
        self.spool = {C.ACTIVE: self.setpoint, C.HOLD: self.hold_setpoint()}.get(self.state, 0)

    @staticmethod
    def _target(cw: int) -> int:
        d, h, m = cw & C.CW_D, cw & C.CW_H, cw & C.CW_M
        return C.ACTIVE if d and h and m else C.HOLD if d and h else C.DISABLED if d else C.INIT

    def _read(self, index, subindex, od):
        with self.lock:
            self._settle()
            if index == 0x6041:
                return self.state
            if (index, subindex) == (0x6601, 1):
                return int(round(self.x_mm / self.unit_mm))
            if (index, subindex) == (0x6301, 1):
                return self.spool
        return None

    def _write(self, index, subindex, od, data):
        if index == 0x6040:
            (cw,) = struct.unpack("<H", data)
            with self.lock:
                self.target, self.switch_at = self._target(cw), time.monotonic() + self.switch_s
                self._settle()

    def _on_sdo_request(self, can_id, data, timestamp):
        self.sdo_requests.append(struct.unpack_from("<HB", data, 1))

    def _on_rpdo(self, can_id, data, timestamp):
        if self.operational and len(data) == 4:
            self.rpdo = struct.unpack("<Hh", data)

    def _on_sync(self, can_id, data, timestamp):
        if not self.operational:
            return
        with self.lock:
            if self.rpdo is not None:
                cw, self.setpoint = self.rpdo
                self.rpdo = None
                target = self._target(cw)
                if target != self.target:  # slow to open only: the way back to a safe state is at once
                    slow = self.switch_syncs if target == C.ACTIVE else 0
                    self.target, self.syncs_left, self.switch_at = target, slow, None
            if self.state != self.target and self.switch_at is None:
                if self.syncs_left <= 0:
                    self.state = self.target
                self.syncs_left -= 1
            self._settle()
            period_s = (self.stored(0x1006, 0) or 1000) * 1e-6
            self.x_mm += self.spool / C.SETPOINT_FULL_SCALE * 10.0 * period_s  # 10 mm/s at full opening
            frame = struct.pack("<HiH", self.state, int(round(self.x_mm / self.unit_mm)), self.spool & 0xFFFF)
        self.network.send_message(0x180 + self.node_id, frame)


@pytest.fixture(scope="module")
def short(scenarios):
    return prepare(scenarios.resolved("path1", duration_s=0.1))


def run_foreign(resolved, drives_spec, **kw):
    """Two ForeignDrives (nodes 1, 2; ``drives_spec`` = one dict of ForeignDrive/standard_od keywords per
    drive) on a private virtual channel, the controller on its own handle: (result or the NodeError, drives)."""
    spec = parse_bus_spec("virtual")
    net = canopen.Network()
    net.connect(interface="virtual", channel=spec["channel"])
    bus = open_bus(spec)
    try:
        drives = []
        for nid, d in enumerate(drives_spec, start=1):
            od = standard_od(d.get("lacking", ()), d.get("scaling"))
            keys = {k: d[k] for k in ("unit_mm", "switch_s", "switch_syncs", "emcy_cob_id") if k in d}
            drives.append(ForeignDrive(net, nid, od, **keys))
        settings = SupervisionSettings(
            state_timeout_s=kw.pop("state_timeout_s", 1.0), start_hold_s=kw.pop("start_hold_s", 0.0)
        )
        try:
            result = run_controller(bus, resolved, node_ids=[1, 2], settings=settings, bus_config=spec, **kw)
        except NodeError as exc:
            result = exc
        time.sleep(0.05)  # canopen's thread takes in the last frames (the NMT pre-operational)
        return result, drives
    finally:
        close_bus(bus)
        net.disconnect()


def _stopped_safe(res, drives, disabled=()) -> None:
    """Every drive, from its own side: the safe state the stop commanded, spool 0, out of OPERATIONAL."""
    assert res.fault is None, res.fault.message()
    assert res.stop.unconfirmed == [] and sorted(res.stop.confirmed) == [1, 2]
    for d in drives:
        want = C.DISABLED if d.node_id in disabled else C.HOLD
        assert d.state == want, (d.node_id, C.DEVICE_STATE_NAMES.get(d.state))
        assert d.spool == 0
        assert d.node.nmt.state == "PRE-OPERATIONAL"


def test_a_foreign_drive_with_every_object_runs_without_warning(short, capsys):
    res, drives = run_foreign(short, [{}, {}])
    _stopped_safe(res, drives)
    assert "warning" not in capsys.readouterr().err
    objects = hil_summary(res)["drive_objects"]
    assert objects == {
        str(n): {"missing": [], "position_unit": "0.1um", "position_unit_from": "default"} for n in (1, 2)
    }
    assert res.sim.x_mm[0, 0] == pytest.approx(START_MM)


def test_an_emcy_cob_id_not_where_the_master_listens_is_written_at_configure(short, capsys):
    """0x1014 read at configure: EMCY switched off (bit 31) is switched on; EMCY on at another id is switched
    off, then on at 0x80 + node id (CiA 301 lets the id change only while off)."""
    res, drives = run_foreign(short, [{"emcy_cob_id": 0x80000081}, {"emcy_cob_id": 0x85}])
    _stopped_safe(res, drives)
    assert [d.stored(0x1014, 0) for d in drives] == [0x81, 0x82]
    assert "warning" not in capsys.readouterr().err


@pytest.mark.parametrize("lacking", OPTIONAL)
def test_a_foreign_drive_lacking_an_optional_object_is_run_and_stopped_safe(short, capsys, lacking):
    res, drives = run_foreign(short, [{"lacking": (lacking,)}, {}])
    disabled = (1,) if lacking == "0x6314" else ()
    _stopped_safe(res, drives, disabled)
    err = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert len(err) == 1 and err[0].startswith(f"drsc: warning: node 1 has no {lacking} ("), err
    if lacking == "0x6314":
        assert "the safe stop commands DISABLED" in err[0]
        assert drives[0].hold_setpoint() == OWN_HOLD  # its HOLD would have opened the valve: DISABLED closed it
    summary = hil_summary(res)
    assert summary["drive_objects"]["1"]["missing"] == [lacking]
    assert summary["drive_objects"]["2"]["missing"] == []
    assert summary["drives_after_stop"] == {"1": "DISABLED" if disabled else "HOLD", "2": "HOLD"}


def test_a_foreign_drive_lacking_every_optional_object(short, capsys):
    res, drives = run_foreign(short, [{"lacking": OPTIONAL}, {"lacking": OPTIONAL}])
    _stopped_safe(res, drives, disabled=(1, 2))
    err = [line for line in capsys.readouterr().err.splitlines() if "warning" in line]
    assert [line.split(" has no ")[0] for line in err] == ["drsc: warning: node 1", "drsc: warning: node 2"]
    assert hil_summary(res)["drive_objects"]["2"]["missing"] == list(OPTIONAL)


def test_a_mandatory_object_missing_is_refused_in_one_line(short):
    """A drive without the axis position 0x6601 (its scaling probe finds nothing either): exit 2's one line."""
    spec = parse_bus_spec("virtual")
    net = canopen.Network()
    net.connect(interface="virtual", channel=spec["channel"])
    bus = open_bus(spec)
    try:
        od = standard_od()
        del od[0x6601]
        ForeignDrive(net, 1, od)
        ForeignDrive(net, 2, standard_od())
        with pytest.raises(NodeError) as exc:
            run_controller(bus, short, node_ids=[1, 2], bus_config=spec)
        assert str(exc.value) == "node 1: SDO read 0x6601:1 aborted with 0x06020000 (object does not exist)"
    finally:
        close_bus(bus)
        net.disconnect()


def test_a_drive_in_um_with_cia408_scaling_reads_the_right_mm(short):
    res, drives = run_foreign(short, [{"unit_mm": 1e-3, "scaling": (0x01, -6)}, {}])
    _stopped_safe(res, drives)
    assert res.sim.x_mm[0, 0] == pytest.approx(START_MM) and res.drives[1]["position_mm"] == pytest.approx(START_MM)
    assert hil_summary(res)["drive_objects"]["1"] == {
        "missing": [],
        "position_unit": "um",
        "position_unit_from": "drive 0x6601:02/03",
    }


def test_a_drive_in_um_without_scaling_objects_needs_position_unit(short):
    res, drives = run_foreign(short, [{"unit_mm": 1e-3}, {}])
    assert isinstance(res, NodeError)  # read as 0.1 um: -5.5 mm, 49.5 mm from the start, refused
    assert str(res).startswith("node 1: the axis is at -5.500 mm")
    res, drives = run_foreign(short, [{"unit_mm": 1e-3}, {}], position_units=["um", None])
    _stopped_safe(res, drives)
    assert res.drives[1]["position_mm"] == pytest.approx(START_MM)
    assert hil_summary(res)["drive_objects"]["1"]["position_unit_from"] == "--position-unit"


def test_a_position_unit_that_contradicts_the_drive_is_refused(short):
    res, _ = run_foreign(short, [{"unit_mm": 1e-3, "scaling": (0x01, -6)}, {}], position_units=["mm", None])
    assert isinstance(res, NodeError)
    assert str(res) == "node 1: --position-unit mm but the drive counts 0x6601:01 in um (0x6601:02/03)"


def test_a_slow_drive_is_waited_for(short):
    """Its status word follows a control word written by SDO 20 ms later: configure waits (--state-timeout-ms)."""
    res, drives = run_foreign(short, [{"switch_s": 0.02}, {"switch_s": 0.02}])
    _stopped_safe(res, drives)
    res, _ = run_foreign(short, [{"switch_s": 0.02}, {}], state_timeout_s=0.005)
    assert isinstance(res, NodeError) and "within --state-timeout-ms 5" in str(res)


def test_a_drive_slow_to_go_active_needs_start_hold(short):
    """HOLD -> ACTIVE by RPDO takes it 20 SYNCs (20 ms at path1's 1 ms): past the 10 cycles in which HOLD is
    accepted at the start a fault (the stop still confirmed, HOLD, spool 0); with --start-hold-ms 30 a run."""
    res, drives = run_foreign(short, [{"switch_syncs": 20}, {}])
    assert res.fault is not None and res.fault.kind == "drive-state" and res.fault.node == 1
    assert res.fault.cycle == 10
    assert res.stop.unconfirmed == [] and all(d.state == C.HOLD and d.spool == 0 for d in drives)
    res, drives = run_foreign(short, [{"switch_syncs": 20}, {}], start_hold_s=0.03)
    _stopped_safe(res, drives)
    assert res.log.status_word[25, 0] & C.SW_STATE_MASK == C.ACTIVE


def test_with_its_eds_the_controller_does_not_probe(short, tmp_path, capsys):
    """--drive-eds: the object list from the drive's EDS (canopen's parser); no SDO to an object it lacks."""
    from hil.drive_objects import eds_objects

    path = tmp_path / "foreign.eds"
    write_eds(standard_od(("0x1029", "0x6314"), (0x01, -6)), path)
    listed = eds_objects(str(path), 1)
    res, drives = run_foreign(
        short,
        [{"lacking": ("0x1029", "0x6314"), "unit_mm": 1e-3, "scaling": (0x01, -6)}, {}],
        drive_eds={1: listed},
    )
    _stopped_safe(res, drives, disabled=(1,))
    asked = {index for index, _sub in drives[0].sdo_requests}
    assert 0x1029 not in asked and 0x6314 not in asked and 0x1401 in asked
    assert hil_summary(res)["drive_objects"]["1"] == {
        "missing": ["0x1029", "0x6314"],
        "position_unit": "um",
        "position_unit_from": "drive 0x6601:02/03",
    }
    assert len([ln for ln in capsys.readouterr().err.splitlines() if "warning" in ln]) == 1


def test_an_eds_without_a_mandatory_object_is_refused(tmp_path):
    from hil.drive_objects import eds_objects
    from hil.errors import HilError

    od = standard_od()
    del od[0x6301]
    path = tmp_path / "bad.eds"
    write_eds(od, path)
    with pytest.raises(HilError, match=r"lacks mandatory object\(s\) 0x6301:01 \(spool position actual\)$"):
        eds_objects(str(path), 1)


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


def test_drsc_hil_controller_runs_a_foreign_drive_in_um(capsys, tmp_path):
    """The command line: --position-unit 1=um and --drive-eds 2=FILE (a drive without 0x1029), exit 0."""
    import json

    from drsc_rt import cli

    eds = tmp_path / "node2.eds"
    write_eds(standard_od(("0x1029",)), eds)
    spec = parse_bus_spec("virtual")
    net = canopen.Network()
    net.connect(interface="virtual", channel=spec["channel"])
    try:
        drives = [
            ForeignDrive(net, 1, standard_od(), unit_mm=1e-3),
            ForeignDrive(net, 2, standard_od(("0x1029",))),
        ]
        argv = ["hil", "controller", "path1", "-i", "virtual", "-c", spec["channel"], "--duration", "0.1"]
        code = cli.main([*argv, "--position-unit", "1=um", "--drive-eds", f"2={eds}", "--json"])
        out, err = capsys.readouterr()
        time.sleep(0.05)
    finally:
        net.disconnect()
    assert code == 0, err
    summary = json.loads(out)
    assert summary["drive_objects"] == {
        "1": {"missing": [], "position_unit": "um", "position_unit_from": "--position-unit"},
        "2": {"missing": ["0x1029"], "position_unit": "0.1um", "position_unit_from": "default"},
    }
    assert summary["drives"]["1"]["position_mm"] == pytest.approx(START_MM)
    assert summary["drives_after_stop"] == {"1": "HOLD", "2": "HOLD"}
    assert [ln for ln in err.splitlines() if "warning" in ln][0].startswith("drsc: warning: node 2 has no 0x1029")
    assert all(d.state == C.HOLD and d.spool == 0 and d.node.nmt.state == "PRE-OPERATIONAL" for d in drives)
    assert 0x1029 not in {index for index, _ in drives[1].sdo_requests}  # the EDS said so: not even probed


#: main()'s cases: (what the drive does, drive 1's ForeignDrive/standard_od keywords, run_foreign's keywords)
CASES = (
    *((f"no {key}", {"lacking": (key,)}, {}) for key in OPTIONAL),
    ("none of the optional objects", {"lacking": OPTIONAL}, {}),
    ("EMCY switched off at power-on (0x1014 = 0x80000081)", {"emcy_cob_id": 0x80000081}, {}),
    ("counts 0x6601:01 in um, says so in 0x6601:02/03", {"unit_mm": 1e-3, "scaling": (0x01, -6)}, {}),
    ("counts in um, no 0x6601:02/03", {"unit_mm": 1e-3}, {}),
    ("counts in um, no 0x6601:02/03, --position-unit 1=um", {"unit_mm": 1e-3}, {"position_units": ["um", None]}),
    ("its status word follows a control word 20 ms late", {"switch_s": 0.02}, {}),
    ("HOLD -> ACTIVE by RPDO 20 SYNCs late", {"switch_syncs": 20}, {}),
    ("HOLD -> ACTIVE 20 SYNCs late, --start-hold-ms 30", {"switch_syncs": 20}, {"start_hold_s": 0.03}),
)


def main() -> int:  # pragma: no cover - prints the foreign-drive table for docs/supervision.md
    import contextlib
    import io

    from drsc_rt import scenario as S

    resolved = prepare(S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.1)))
    print(
        "| drive 1 (a python-canopen LocalNode) | missing | warning line (stderr) | what the controller does instead "
        "| the run | drive 1 after the stop, from its side |"
    )
    print("|-----|---------|--------------|---------|---------|----------|")
    for what, spec, kw in CASES:
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            res, drives = run_foreign(resolved, [spec, {}], **kw)
        warning = next((ln for ln in err.getvalue().splitlines() if "warning" in ln), "-")
        warning, _, instead = warning.partition("): ")  # "...has no KEY (name): what it does instead"
        warning += ")" if instead else ""
        if isinstance(res, NodeError):
            print(f"| {what} | - | {warning} | - | refused (exit 2): {res} | never started |")
            continue
        f = res.fault
        run = f"{len(res.sim.x_mm)} cycles, " + (f"fault {f.kind} at cycle {f.cycle}" if f else "no fault")
        stop = res.stop.confirmed.get(1)
        run += f"; stop confirmed by {stop['via']} ({stop['state']})" if stop else "; stop NOT confirmed"
        d = drives[0]
        after = f"{C.DEVICE_STATE_NAMES.get(d.state)}, spool {d.spool}, {d.node.nmt.state}"
        missing = res.drive_objects[1]["missing"]
        if len(missing) > 1:  # one line for them all: each one's text, as in the rows above
            warning, instead = (
                f"drsc: warning: node 1 has no {', '.join(missing)} (...)",
                "each of the above, in one line",
            )
        print(f"| {what} | {', '.join(missing) or '-'} | {warning} | {instead or '-'} | {run} | {after} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
