"""The central test: a lockstep HIL run over CAN equals the simulation with the frames' rounding, on every sample.

The reference (hil.simulate_reference) is drsc_rt's step and the plant's
kernels, unchanged, with the TPDO's 0.1 um position counts and the RPDO's
integer setpoint applied between them (drsc_rt.simulation.simulate_loop with the
codec's scaling, rounded by drsc_rt.quantise.to_counts as hil.codec is); the sensor
resolution is the frame's (0.0001 mm) in both runs.
"""

from __future__ import annotations

import json

import can
import numpy as np
import pytest

from drsc_rt import cli
from drsc_rt import scenario as S
from hil import codec as C
from hil.run import hil_summary, prepare, run_hil, simulate_reference
from hil.testing import no_bus_leak  # noqa: F401  (autouse)


@pytest.mark.parametrize("name", ["path1", "path2"])
def test_lockstep_hil_equals_simulation_on_every_sample(name):
    resolved = prepare(S.resolve(S.load(name)))
    assert all(t["sensor_resolution_mm"] == C.POSITION_LSB_MM for t in resolved["plant"].values())
    hil = run_hil(resolved)
    ref = simulate_reference(resolved)
    assert hil.fault is None
    assert hil.sim.x_mm.shape == ref.x_mm.shape == (3000, 2)
    np.testing.assert_allclose(hil.sim.x_mm, ref.x_mm, rtol=0, atol=1e-9)
    np.testing.assert_allclose(hil.sim.command_v, ref.command_v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(hil.sim.tau_s, ref.tau_s, rtol=0, atol=1e-12)
    c = hil.log.counters
    assert c["tpdo_fresh"] == 6000 and c["tpdo_missing"] == c["tpdo_stale"] == c["tpdo_bad"] == 0
    # and the run is the core's simulation up to the command's 0.5 mV steps: microns, not more
    plain = S.simulate(resolved)
    assert np.abs(plain.x_mm - hil.sim.x_mm).max() < 0.01
    s, p = hil_summary(hil), S.summary(plain)
    assert set(p) <= set(s)
    assert s["max_sync_error_mm"] == pytest.approx(p["max_sync_error_mm"], abs=0.01)


def test_lockstep_hil_equals_simulation_with_a_command_script():
    """path1_commands: the reference gives the script's commands (at_s and after_done) at the HIL's ticks."""
    resolved = prepare(S.resolve(S.load("path1_commands")))
    assert len(resolved["commands"]) == 6
    hil = run_hil(resolved)
    ref = simulate_reference(resolved)
    assert hil.fault is None
    assert hil.sim.x_mm.shape == ref.x_mm.shape == (6000, 2)
    np.testing.assert_allclose(hil.sim.x_mm, ref.x_mm, rtol=0, atol=1e-9)
    np.testing.assert_allclose(hil.sim.command_v, ref.command_v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.x_mm[-1], [-52.0, -52.0], atol=0.01)  # the buffered pair's last target
    # and the reference is drsc simulate's commanded run up to the frames' rounding: the 0.5 mV steps move
    # the DRSC delay tau by up to 12 ms, which the moving reference turns into up to 0.67 mm (0.0001 mm at the end)
    plain = S.simulate(resolved)
    assert np.abs(plain.x_mm - ref.x_mm).max() < 1.0
    assert np.abs(plain.x_mm[-1] - ref.x_mm[-1]).max() < 0.001


def test_the_command_rounding_is_modelled(scenarios):
    # the reference differs from the plain simulation only by the setpoint's 0.5 mV steps (positions are on
    # the 0.1 um grid in both): it must make a difference, or the reference would not model it
    r = prepare(scenarios.resolved("path1", duration_s=0.5))
    ref = simulate_reference(r)
    plain = S.simulate(r)
    assert 0 < np.abs(ref.x_mm - plain.x_mm).max() < 0.01


def test_hil_summary_keys_and_bus_load():
    r = prepare(S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.2)))
    s = hil_summary(run_hil(r))
    for key in (
        "cycles",
        "frames_tx",
        "frames_rx",
        "frames_lost",
        "deadline_misses",
        "lateness_us",
        "bus_load_percent",
        "max_sync_error_mm",
        "final_positions_mm",
        "fault",
        "hil_fault",
    ):
        assert key in s
    assert s["cycles"] == 200 and s["frames_lost"] == 0 and s["fault"] is None
    # per cycle: SYNC 1 + 2 RPDO sent, 2 TPDO received (+ heartbeats, configuration)
    assert s["frames_tx"] >= 600 and s["frames_rx"] >= 400
    assert s["bus_load_percent"] == pytest.approx(43.5, abs=2.0)


def test_cli_hil_run_json_check_and_capture(tmp_path, capsys):
    log = tmp_path / "capture.asc"
    code = cli.main(["hil", "run", "path1", "--duration", "0.3", "--json", "--check", "--log", str(log)])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert out["max_deviation_mm"] == 0.0 and out["cycles"] == 300 and out["mode"] == "lockstep"
    frames = list(can.LogReader(str(log)))
    syncs = [m for m in frames if m.arbitration_id == C.COB_SYNC]
    assert len(syncs) == 301 and bytes(syncs[0].data) == b"\x01"  # 300 cycles and the safe stop's SYNC
    tpdos = [m for m in frames if m.arbitration_id == C.COB_TPDO1 + 1]
    assert len(tpdos) == 301 and C.decode_tpdo1(tpdos[0].data)[1] == -550000


@pytest.mark.parametrize("suffix", [".asc", ".log", ".blf", ".trc"])
def test_a_lockstep_capture_is_the_wire_in_bus_time(tmp_path, suffix):
    """One channel, Tx and Rx in bus order, monotonic time, SYNC k at k dt: it replays at the simulated speed."""
    r = prepare(S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.3)))
    path = tmp_path / f"capture{suffix}"
    run_hil(r, capture_path=str(path))
    frames = list(can.LogReader(str(path)))
    assert len({m.channel for m in frames}) == 1
    stamps = np.array([m.timestamp for m in frames])
    assert np.all(np.diff(stamps) >= 0)
    syncs = [m for m in frames if m.arbitration_id == C.COB_SYNC]
    t = np.array([m.timestamp for m in syncs]) - syncs[0].timestamp
    np.testing.assert_allclose(t[:300], np.arange(300) * 1e-3, rtol=0, atol=2e-6)
    # in each cycle: SYNC (Tx) first, then both TPDOs (Rx), then both RPDOs (Tx)
    i = frames.index(syncs[10])
    cycle = [(m.arbitration_id, m.is_rx) for m in frames[i : i + 5]]
    assert cycle == [(0x80, False), (0x181, True), (0x182, True), (0x201, False), (0x202, False)]


def test_cli_realtime_short_run(capsys):
    code = cli.main(["hil", "run", "path1", "--duration", "0.05", "--mode", "realtime", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["cycles"] == 50
    assert set(out["lateness_us"]) == {"p50", "p99", "p99.9", "max", "over_period", "over_2_periods"}
    assert set(out["cycle_time_us"]) == set(out["lateness_us"])


def test_a_slow_garbage_collection_before_a_realtime_run_trips_no_watchdog(capsys, monkeypatch):
    """A realtime run collects before configure, where no drive watches this master yet: a full collection of a
    big process (0.4 s here, longer than the drives' 300 ms consumer heartbeat) after NMT start faulted every run
    late in the test suite (EMCY 0x8130 at cycle 0)."""
    import gc
    import time

    collect = gc.collect

    def slow_collect(*args):
        time.sleep(0.4)
        return collect(*args)

    monkeypatch.setattr(gc, "collect", slow_collect)
    code = cli.main(["hil", "run", "path1", "--duration", "0.05", "--mode", "realtime", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["cycles"] == 50, out["hil_fault"]


def test_lateness_counts_are_in_periods_not_a_fixed_millisecond():
    from hil.rt import lateness_stats

    late_s = np.array([0.0, 0.4e-3, 1.5e-3, 2.5e-3, 4.5e-3])
    at_1khz, at_500hz = lateness_stats(late_s, 1e-3), lateness_stats(late_s, 2e-3)
    assert (at_1khz["over_period"], at_1khz["over_2_periods"]) == (3, 2)
    assert (at_500hz["over_period"], at_500hz["over_2_periods"]) == (2, 1)
    assert at_1khz["max"] == pytest.approx(4500.0) and lateness_stats(late_s[:0], 1e-3) is None


def test_cli_errors_are_one_line(capsys):
    assert cli.main(["hil", "run", "path1", "--bus", "nosuchinterface:x", "--duration", "0.1"]) == 2
    assert "cannot open CAN bus" in capsys.readouterr().err
    assert cli.main(["hil", "drive", "path1", "--bus", "virtual"]) == 2
    assert "inside one process" in capsys.readouterr().err
    assert cli.main(["hil", "run", "path1", "--node-ids", "1,1"]) == 2
    assert "distinct" in capsys.readouterr().err
    assert cli.main(["hil", "run", "path1", "--inject", "3:stop=1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("drsc: error:") and err.count("\n") == 1


def test_busload_command(capsys):
    assert cli.main(["hil", "busload"]) == 0
    assert "435 bits" in capsys.readouterr().out


def test_controller_and_drive_halves_on_a_shared_bus():
    """run_controller and serve_drives, the halves of `drsc hil controller` / `drsc hil drive`, in two threads."""
    import threading

    from hil.bus import close_bus, open_bus, parse_bus_spec

    r = prepare(S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.3)))
    spec = parse_bus_spec("virtual")
    cbus, dbus = open_bus(spec), open_bus(spec)
    done = {}
    stop = threading.Event()

    def drives():
        from hil.run import serve_drives

        done["drives"] = serve_drives(dbus, r, [0, 1], stop=stop)

    t = threading.Thread(target=drives, name="drives")
    t.start()
    try:
        from hil.run import run_controller

        res = run_controller(cbus, r, wait_nodes_s=10.0)
    finally:
        stop.set()  # the drives stay on the bus after the run (pre-operational, holding) until stopped
        t.join(timeout=20.0)
        close_bus(cbus)
        close_bus(dbus)
    # 300 cycles and the safe stop's SYNC (it makes the final HOLD take effect)
    assert res.fault is None and [d.cycles for d in done["drives"]] == [301, 301]
    np.testing.assert_allclose(res.sim.x_mm, simulate_reference(r).x_mm, rtol=0, atol=1e-9)


def test_bus_from_python_can_configuration(monkeypatch):
    """--bus config: interface and channel from python-can's own configuration (here CAN_INTERFACE / CAN_CHANNEL)."""
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "drsc-hil-config-test")
    monkeypatch.setenv("CAN_CONFIG", "{}")
    r = prepare(S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.05)))
    res = run_hil(r, "config")
    assert res.fault is None and len(res.sim.x_mm) == 50
    np.testing.assert_allclose(res.sim.x_mm, simulate_reference(r).x_mm, rtol=0, atol=1e-9)


def test_rt_priority_is_checked_with_a_clear_error(capsys):
    from hil.errors import RealtimeError
    from hil.rt import RealtimeScope

    with pytest.raises(RealtimeError, match="outside SCHED_FIFO's range"):
        with RealtimeScope(1000):
            pass
    assert cli.main(["hil", "run", "path1", "--duration", "0.05", "--mode", "realtime", "--rt-priority", "1000"]) == 2
    assert "SCHED_FIFO" in capsys.readouterr().err


def test_bus_spec_parsing():
    from hil.bus import parse_bus_spec
    from hil.errors import BusError

    assert parse_bus_spec("socketcan:vcan0") == {"interface": "socketcan", "channel": "vcan0"}
    assert parse_bus_spec("pcan:PCAN_USBBUS1,bitrate=500000,fd=false") == {
        "interface": "pcan",
        "channel": "PCAN_USBBUS1",
        "bitrate": 500000,
        "fd": False,
    }
    assert parse_bus_spec("config") == {}
    a, b = parse_bus_spec("virtual"), parse_bus_spec("virtual")
    assert a["interface"] == "virtual" and a["channel"] != b["channel"]  # a private channel per run
    with pytest.raises(BusError):
        parse_bus_spec("socketcan:vcan0,bitrate")


def test_a_canopen_master_reads_the_drive_over_sdo():
    """canopen's own RemoteNode (SDO client, the shipped EDS) talks to the emulated drive (canopen LocalNode inside)."""
    import threading

    import canopen

    from hil.bus import close_bus, open_bus, parse_bus_spec
    from hil.drive import eds_path
    from hil.run import make_drives

    r = prepare(S.resolve(S.load("path1")))
    spec = parse_bus_spec("virtual")
    dbus = open_bus(spec)
    (drive,) = make_drives(dbus, r, [1, 2], [1])
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            drive.poll(0.01)

    t = threading.Thread(target=serve, name="drive-sdo")
    t.start()
    net = canopen.Network()
    try:
        net.connect(interface="virtual", channel=spec["channel"])
        node = net.add_node(2, eds_path())
        assert node.sdo[0x1000].raw & 0xFFFF == 408
        assert node.sdo[0x6601][1].raw == C.position_counts(-55.0)
        node.sdo[0x1017].raw = 250
        assert drive.heartbeat_ms == 250
        node.sdo[0x6314][1].raw = 120
        assert drive.hold_setpoint == 120
        with pytest.raises(canopen.SdoAbortedError):
            node.sdo[0x6314][1].raw = 20000  # beyond +/-100 %
        node.sdo[0x1006].raw = 2000  # a 2 ms master: any period in 100 us .. 100 ms (hil/od.py)
        assert node.sdo[0x1006].raw == 2000
        with pytest.raises(canopen.SdoAbortedError):
            node.sdo[0x1006].raw = 99  # below the documented range
        assert node.sdo[0x6041].raw & C.SW_STATE_MASK == C.INIT  # at power-on, until a master enables it
    finally:
        net.disconnect()
        stop.set()
        t.join(timeout=5.0)
        close_bus(dbus)


def test_controller_without_drives_says_what_to_run(capsys):
    assert cli.main(["hil", "controller", "path1", "--bus", "virtual", "--wait-nodes", "0.2"]) == 2
    assert "node 1 did not answer" in capsys.readouterr().err
