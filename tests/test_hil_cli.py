"""``drsc hil run|controller|drive``: python-can's bus options and configuration, exit status, --log, --out, progress.

Every test runs ``drsc_rt.cli.main([...])`` in-process with python-can's
configuration isolated (no CAN_* variables, HOME a temporary folder, so no
~/.canrc) unless the test sets it. The runs are short lockstep runs on the
virtual bus; two realtime runs of 0.2 s and two of about 1 s (signals).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import io
import json
import os
import signal

import numpy as np
import pytest

from drsc_rt import cli
from hil import codec as C
from hil.bus import bus_config_from_args, capture_suffixes

SHORT = ["--duration", "0.1"]
CAN_VARS = ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG")


@pytest.fixture(autouse=True)
def no_can_config(monkeypatch, tmp_path):
    """No python-can configuration from the machine running the tests."""
    for name in CAN_VARS:
        monkeypatch.delenv(name, raising=False)
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    return home


def run_json(capsys, *argv) -> tuple[int, dict, str]:
    code = cli.main(["hil", *argv, "--json"])
    out, err = capsys.readouterr()
    return code, json.loads(out), err


def one_line_error(err: str) -> str:
    assert err.startswith("drsc: error:") and err.count("\n") == 1, err
    return err


# ----------------------------------------------------------------- bus configuration


def test_default_is_the_in_process_bus_at_a_nominal_bitrate(capsys):
    code, s, err = run_json(capsys, "run", "path1", *SHORT)
    assert code == 0 and err == ""
    assert s["interface"] == "drsc_inproc" and s["channel"].startswith("drsc-hil-")
    assert s["bitrate_nominal"] is True and s["bitrate_bit_s"] == 1e6


def test_environment_configures_the_bus_and_the_bus_load(capsys, monkeypatch):
    _, nominal, _ = run_json(capsys, "run", "path1", *SHORT)
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "x")
    monkeypatch.setenv("CAN_BITRATE", "500000")
    code, s, _ = run_json(capsys, "run", "path1", *SHORT)
    assert code == 0
    assert (s["interface"], s["channel"], s["bitrate_bit_s"], s["bitrate_nominal"]) == ("virtual", "x", 500000, False)
    # the same frames (lockstep is deterministic) on half the bitrate: twice the load
    assert s["frames_tx"] == nominal["frames_tx"]
    assert s["bus_load_percent"] == pytest.approx(2.0 * nominal["bus_load_percent"], rel=1e-12)
    # and the per-cycle frames' arithmetic (heartbeats and configuration frames come on top)
    per_cycle = C.bus_load(C.cycle_frames(2), 1e-3, 500000)["percent"]
    assert per_cycle <= s["bus_load_percent"] <= 1.05 * per_cycle


def test_options_win_over_the_environment(capsys, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "x")
    monkeypatch.setenv("CAN_BITRATE", "500000")
    code, s, _ = run_json(capsys, "run", "path1", *SHORT, "-i", "virtual", "-c", "y", "-b", "250000")
    assert code == 0 and (s["interface"], s["channel"], s["bitrate_bit_s"]) == ("virtual", "y", 250000)


def test_canrc_configures_the_bus_and_the_environment_wins_over_it(capsys, monkeypatch, no_can_config):
    (no_can_config / ".canrc").write_text("[default]\ninterface = virtual\nchannel = rc\nbitrate = 125000\n")
    code, s, _ = run_json(capsys, "run", "path1", *SHORT)
    assert code == 0 and (s["interface"], s["channel"], s["bitrate_bit_s"]) == ("virtual", "rc", 125000)
    monkeypatch.setenv("CAN_CHANNEL", "env")
    code, s, _ = run_json(capsys, "run", "path1", *SHORT)
    assert code == 0 and (s["channel"], s["bitrate_bit_s"]) == ("env", 125000)


def test_deprecated_bus_option_still_works_with_a_note(capsys):
    code, s, err = run_json(capsys, "run", "path1", *SHORT, "--bus", "virtual")
    assert code == 0 and s["interface"] == "virtual" and s["bitrate_nominal"] is True
    assert err.count("\n") == 1 and "--bus is deprecated" in err and "-i virtual" in err
    code, s, err = run_json(capsys, "run", "path1", *SHORT, "--bus", "virtual:shared,bitrate=500000")
    assert code == 0 and (s["channel"], s["bitrate_bit_s"]) == ("shared", 500000)
    assert "use -i virtual -c shared -b 500000" in err


def test_bus_config_keeps_python_cans_own_kwargs():
    """--bus-kwargs reach can.Bus as python-can's create_bus_from_namespace passes them (last, overriding)."""
    parser = cli.build_parser()
    args = parser.parse_args(
        ["hil", "run", "path1", "-i", "virtual", "-c", "k", "--bus-kwargs", "receive_own_messages=True", "x=5"]
    )
    config = bus_config_from_args(args, allow_virtual_default=True)
    assert config["receive_own_messages"] is True and config["x"] == 5 and config["single_handle"] is True
    assert (config["interface"], config["channel"]) == ("virtual", "k")


def test_timing_option_keeps_stdout_json(capsys):
    """python-can's --timing action prints the timing; with --json that goes to stderr, not into the JSON."""
    timing = ["f_clock=8000000", "brp=1", "tseg1=5", "tseg2=2", "sjw=1", "nof_samples=1"]  # 1 Mbit/s
    code, s, err = run_json(capsys, "run", "path1", *SHORT, "-i", "virtual", "--timing", *timing)
    assert code == 0 and s["interface"] == "virtual" and "BR: 1_000_000 bit/s" in err


@pytest.mark.parametrize("command", ["controller", "drive"])
def test_controller_and_drive_need_a_configured_bus(capsys, command):
    assert cli.main(["hil", command, "path1"]) == 2
    assert "no CAN bus configured" in one_line_error(capsys.readouterr().err)


def test_bus_errors_are_one_line(capsys, monkeypatch):
    assert cli.main(["hil", "run", "path1", "-c", "vcan0"]) == 2  # a channel but no interface
    assert "no interface" in one_line_error(capsys.readouterr().err)
    assert cli.main(["hil", "run", "path1", "--bus", "virtual", "-c", "x"]) == 2
    assert "python-can's options only" in one_line_error(capsys.readouterr().err)
    assert cli.main(["hil", "run", "path1", "-i", "nosuchinterface"]) == 2  # argparse: not one of the choices
    one_line_error(capsys.readouterr().err)
    monkeypatch.setenv("CAN_INTERFACE", "nosuchinterface")
    assert cli.main(["hil", "run", "path1"]) == 2
    assert "unknown interface 'nosuchinterface'" in one_line_error(capsys.readouterr().err)


# ----------------------------------------------------------------- --log


def _no_run(*args, **kwargs):
    raise AssertionError("the run started (a bus was opened) despite a bad --log")


@pytest.mark.parametrize("name", ["capture.mf4", "capture.xyz", "capture", "capture.blf.gz"])
def test_bad_log_suffix_is_refused_before_any_bus(capsys, monkeypatch, tmp_path, name):
    if name.endswith(".mf4") and importlib.util.find_spec("asammdf") is not None:
        pytest.skip("asammdf is installed: python-can writes .mf4 here")
    import hil.bus
    import hil.run

    monkeypatch.setattr(hil.run, "run_hil", _no_run)
    monkeypatch.setattr(hil.bus, "open_bus", _no_run)
    log = tmp_path / name
    assert cli.main(["hil", "run", "path1", *SHORT, "--log", str(log)]) == 2
    err = one_line_error(capsys.readouterr().err)
    assert f"--log {log}" in err and ".asc, " in err and ".blf" in err
    assert not log.exists()
    if name.endswith(".mf4"):
        assert "asammdf" in err and ".mf4" not in err.split("use one of")[1]


def test_every_suffix_offered_is_one_python_can_writes(tmp_path):
    import can

    for suffix in capture_suffixes():
        path = tmp_path / f"capture{suffix}"
        writer = can.Logger(str(path))
        writer.on_message_received(can.Message(arbitration_id=0x80, data=b"\x01", is_extended_id=False))
        writer.stop()
        assert path.stat().st_size > 0, suffix


def test_log_in_a_missing_folder_is_refused(capsys, tmp_path):
    assert cli.main(["hil", "run", "path1", *SHORT, "--log", str(tmp_path / "nope" / "c.asc")]) == 2
    assert "does not exist" in one_line_error(capsys.readouterr().err)


# ----------------------------------------------------------------- --out

PLOTS = ["positions.png", "sync_error.png", "references.png", "commands.png", "tau_l.png", "delta_x.png"]


def test_out_writes_what_simulate_writes(capsys, tmp_path):
    out = tmp_path / "out"
    code, s, _ = run_json(capsys, "run", "path1", "--duration", "0.2", "--out", str(out))
    assert code == 0
    for name in ["timeseries.csv", "summary.json", *PLOTS]:
        assert (out / name).stat().st_size > 0, name
    assert not (out / "lateness.png").exists()  # lockstep: no wall-clock timing
    assert json.loads((out / "summary.json").read_text()) == s
    data = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True)
    assert len(data) == 200 and np.isnan(data["pa1_bar_abs"]).all()  # the pressures stay inside the drives
    np.testing.assert_allclose(data["x1_mm"][-1], s["final_positions_mm"][0], rtol=0, atol=1e-9)


def test_out_in_realtime_adds_the_timing_plots(capsys, tmp_path):
    out = tmp_path / "out"
    code, s, _ = run_json(capsys, "run", "path1", "--mode", "realtime", "--duration", "0.2", "--out", str(out))
    assert code == 0 and s["cycles"] == 200
    for name in ["timeseries.csv", "summary.json", *PLOTS, "lateness.png", "cycle_time.png"]:
        assert (out / name).stat().st_size > 0, name


def test_out_folder_is_checked_before_the_run(capsys, monkeypatch, tmp_path):
    import hil.run

    monkeypatch.setattr(hil.run, "run_hil", _no_run)
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cli.main(["hil", "run", "path1", *SHORT, "--out", str(blocker / "out")]) == 2
    assert "not writable" in one_line_error(capsys.readouterr().err)


def test_out_after_an_early_fault_writes_the_summary(capsys, tmp_path):
    out = tmp_path / "out"
    code, s, _ = run_json(capsys, "run", "path1", *SHORT, "--inject", "1:emcy=0", "--out", str(out))
    assert code == 1 and s["hil_fault"]["node"] == 1
    assert json.loads((out / "summary.json").read_text()) == s
    assert (out / "timeseries.csv").exists()


# ----------------------------------------------------------------- exit status


def test_a_latched_drive_fault_exits_1(capsys):
    code = cli.main(["hil", "run", "path1", "--duration", "0.2", "--inject", "2:emcy=50", "--json"])
    captured = capsys.readouterr()
    s = json.loads(captured.out)
    assert code == 1 and s["hil_fault"]["node"] == 2
    assert captured.err.startswith("drsc: fault latched:") and captured.err.count("\n") == 1


@pytest.fixture(scope="module")
def short_result():
    from drsc_rt import scenario as S
    from hil.run import prepare, run_hil

    return run_hil(prepare(S.resolve(S.apply_overrides(S.load("path1"), duration_s=0.05))))


@pytest.mark.parametrize(("kind", "status"), [("sigint", 130), ("sigterm", 143), ("internal-error", 3), ("emcy", 1)])
def test_fault_kinds_map_to_exit_codes_with_the_json_written(capsys, monkeypatch, tmp_path, short_result, kind, status):
    import hil.run
    from hil.controller import HilFault

    fault = HilFault(kind=kind, node=None, axis=None, cycle=20, t_s=0.02, reason=f"stopped: {kind}")
    monkeypatch.setattr(hil.run, "run_hil", lambda *a, **k: dataclasses.replace(short_result, fault=fault))
    out = tmp_path / "out"
    code = cli.main(["hil", "run", "path1", "--duration", "0.05", "--json", "--out", str(out)])
    captured = capsys.readouterr()
    s = json.loads(captured.out)
    assert code == status and s["hil_fault"]["kind"] == kind and "stopped" in s["fault"]
    assert json.loads((out / "summary.json").read_text()) == s
    assert captured.err.startswith("drsc: ") and captured.err.count("\n") == 1


def test_an_unexpected_exception_is_one_line_exit_3(capsys, monkeypatch):
    import hil.run

    def boom(*args, **kwargs):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(hil.run, "run_hil", boom)
    assert cli.main(["hil", "run", "path1", *SHORT]) == 3
    err = capsys.readouterr().err
    assert err == "drsc: internal error: RuntimeError: boom second line (DRSC_TRACEBACK=1 shows where)\n"


def test_ctrl_c_outside_the_run_is_one_line_exit_130(capsys, monkeypatch):
    import hil.run

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(hil.run, "run_hil", interrupted)
    assert cli.main(["hil", "run", "path1", *SHORT]) == 130
    assert capsys.readouterr().err == "drsc: interrupted (SIGINT)\n"


def test_sigterm_outside_the_run_is_one_line_exit_143(capsys, monkeypatch):
    import time

    import hil.run

    def terminated(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5.0)  # the handler raises at once
        raise AssertionError("SIGTERM did not interrupt")

    monkeypatch.setattr(hil.run, "run_hil", terminated)
    before = signal.getsignal(signal.SIGTERM)
    assert cli.main(["hil", "run", "path1", *SHORT]) == 143
    assert capsys.readouterr().err == "drsc: terminated (SIGTERM)\n"
    assert signal.getsignal(signal.SIGTERM) is before  # restored


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_a_realtime_run_stops_it_safely(capsys, monkeypatch, tmp_path, signum, status):
    """The signal arrives from the progress callback (after about 1 s of cycles): safe stop, JSON, exit 128+N."""
    import hil.cli

    def progress_that_signals(args, resolved):
        return SignalOnce(signum)

    monkeypatch.setattr(hil.cli, "_progress", progress_that_signals)
    log = tmp_path / "c.asc"
    code = cli.main(["hil", "run", "path1", "--mode", "realtime", "--duration", "5", "--json", "--log", str(log)])
    s = json.loads(capsys.readouterr().out)
    assert code == status, s["hil_fault"]
    assert s["hil_fault"]["kind"] == signal.Signals(signum).name.lower() and 0 < s["cycles"] < 5000
    assert log.stat().st_size > 0


class SignalOnce:
    def __init__(self, signum):
        self.signum, self.sent = signum, False

    def __call__(self, p):
        if not self.sent:
            self.sent = True
            os.kill(os.getpid(), self.signum)

    def close(self):
        pass


# ----------------------------------------------------------------- options and progress


def test_run_options_reach_the_run(capsys, monkeypatch, short_result):
    import hil.run

    seen = {}

    def record(resolved, bus_config=None, **kwargs):
        seen.update(kwargs, bus_config=bus_config)
        return short_result

    monkeypatch.setattr(hil.run, "run_hil", record)
    argv = ["--rpdo-timeout-ms", "250", "--heartbeat-ms", "50", "--tpdo-timeout-ms", "2", "--max-misses", "5"]
    argv += ["--stop-timeout-ms", "120", "--nmt-broadcast", "--state-timeout-ms", "40", "--readback-ms", "5"]
    assert cli.main(["hil", "run", "path1", "--duration", "0.05", *argv, "--json"]) == 0
    capsys.readouterr()
    settings = seen["settings"]  # one SupervisionSettings record from the command line to the node
    assert (settings.rpdo_timeout_ms, settings.heartbeat_ms, settings.max_misses) == (250, 50, 5)
    assert settings.tpdo_timeout_s == pytest.approx(2e-3) and seen["progress"] is None
    assert settings.stop_timeout_s == pytest.approx(0.12) and settings.nmt_broadcast
    assert settings.state_timeout_s == pytest.approx(0.04) and settings.readback_period_s == pytest.approx(5e-3)
    assert seen["bus_config"]["interface"] == "drsc_inproc"


def test_help_documents_defaults_exit_codes_and_the_bus(capsys):
    assert cli.main(["hil", "run", "--help"]) == 0
    text = capsys.readouterr().out
    for needle in ("--rpdo-timeout-ms", "(default: 100)", "--interface", "--bus-kwargs", "CAN_INTERFACE", "~/.canrc"):
        assert needle in text, needle
    for code in ("130", "143", "  3 ", "  2 ", "  1 ", "  0 "):
        assert code in text, code


def test_progress_lines(monkeypatch):
    from hil.cli import _Progress

    p = {"elapsed_s": 1.0, "cycles": 1000, "n_cycles": 5000, "deadline_misses": 2, "worst_lateness_us": 812.4}
    pipe = io.StringIO()
    progress = _Progress(pipe, interval_s=0.0)
    progress(p)
    progress({**p, "elapsed_s": 2.0, "cycles": 2000})
    progress.close()
    assert pipe.getvalue().splitlines() == [
        "hil     1.0 s  1000/5000 cycles  2 deadline misses  worst lateness 812 us",
        "hil     2.0 s  2000/5000 cycles  2 deadline misses  worst lateness 812 us",
    ]

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    progress = _Progress(tty, interval_s=0.0)
    progress(p)
    progress({**p, "cycles": 2000})
    progress.close()
    assert tty.getvalue().count("\r") == 2 and tty.getvalue().endswith("\n") and tty.getvalue().count("\n") == 1


def test_progress_only_for_long_realtime_runs_without_json():
    from hil.cli import _progress

    parser = cli.build_parser()

    def resolved(duration_s):
        return {"scenario": {"duration_s": duration_s}}

    long_rt = parser.parse_args(["hil", "run", "path1", "--mode", "realtime"])
    assert _progress(long_rt, resolved(10.0)) is not None
    assert _progress(long_rt, resolved(2.0)) is None
    assert _progress(parser.parse_args(["hil", "run", "path1", "--mode", "realtime", "--json"]), resolved(10.0)) is None
    assert _progress(parser.parse_args(["hil", "run", "path1"]), resolved(10.0)) is None


# ----------------------------------------------------------------- default text output


def test_hil_run_prints_its_text_summary_and_exits_0(capsys):
    """The default output (no --json): the run's summary lines, then the bus line; no traceback."""
    code = cli.main(["hil", "run", "path1", *SHORT])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert err == ""
    lines = out.splitlines()
    assert lines[0].startswith("scenario path1: drsc")
    assert any(ln.lstrip().startswith("max sync error") for ln in lines)
    hil_line = next(ln for ln in lines if ln.lstrip().startswith("hil "))
    assert "lockstep" in hil_line and "100 cycles" in hil_line
    assert not any(ln.lstrip().startswith("cycle ") for ln in lines)  # a bus run's count is no learning cycle


def test_a_malformed_can_config_is_one_line_and_exit_2(capsys, monkeypatch):
    monkeypatch.setenv("CAN_CONFIG", "{bad json")
    code = cli.main(["hil", "run", "path1", *SHORT])
    _, err = capsys.readouterr()
    assert code == 2
    one_line_error(err)
    assert "CAN_CONFIG" in err and "JSON object" in err


@pytest.mark.parametrize(
    "argv",
    [
        ["hil", "drive", "path1", "-i", "udp_multicast", "--node", "1,2"],
        ["hil", "drive", "path1", "-i", "udp_multicast", "--node", "1", "--node", "2"],
        ["hil", "run", "path1", "--node-ids", "1", "--node-ids", "2"],
        ["hil", "files", "--out", "x", "--node-ids", "1,2"],
    ],
)
def test_node_ids_are_a_comma_list_or_a_repeated_option_everywhere(argv):
    from drsc_rt.cli import build_parser

    args = build_parser().parse_args(argv)
    assert (args.node if argv[1] == "drive" else args.node_ids) == [1, 2]


@pytest.mark.parametrize("option", ["--node", "--node-ids"])
def test_a_node_id_repeated_across_options_is_refused_in_one_line(option, capsys):
    from drsc_rt.cli import main

    assert main(["hil", "drive", "path1", "-i", "udp_multicast", option, "1,2", option, "2"]) == 2
    err = capsys.readouterr().err
    assert err == f"drsc: error: argument {option}: 2 is given twice (distinct node ids 1..126)\n"
