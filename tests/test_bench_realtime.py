"""hil/bench_realtime.py without timing: --axes builds N drives' scenarios (copies of axes 1 and 2)."""

from __future__ import annotations

import os
import shutil

import pytest

from drsc_rt import scenario as S
from hil import bench_realtime as B

#: --processes runs whose limits that act on time are off, so that a slow host cannot fault them: counts, not times
LIMITS_OFF = ["--max-lateness-ms", "0", "--max-misses", "1000000", "--rpdo-timeout-ms", "0", "--jump-margin", "0"]


def test_with_axes_copies_axes_one_and_two_in_turn_into_both_tables():
    data = S.load("path1")
    out = B.with_axes(data, 5)
    for table in ("controller", "plant"):
        assert [k for k in out[table] if k.startswith("axis")][-3:] == ["axis3", "axis4", "axis5"]
        assert out[table]["axis3"] == data[table]["axis1"] and out[table]["axis4"] == data[table]["axis2"]
        assert out[table]["axis5"] == data[table]["axis1"] and out[table]["axis5"] is not out[table]["axis1"]
    assert "axis3" not in data["plant"]  # the input is left as it was
    assert len(B.scenario_at_rate("path1", 1.0, 0.1, axes=4)["plant"]) == 4


def test_fewer_axes_than_the_scenario_has_is_one_line_naming_the_allowed(capsys):
    with pytest.raises(SystemExit):
        B.main(["--axes", "1", "--no-bare"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--axes 1" in err and "give 2 or more" in err


def test_a_route_without_processes_is_one_line_naming_where_it_belongs(capsys):
    with pytest.raises(SystemExit):
        B.main(["--route", "host", "--no-bare"])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.endswith("error: --route: only with --processes (the in-process bus has no route)"), err


def test_the_separate_process_bench_runs_every_cycle_over_udp_multicast_with_no_fault(capsys):
    """--processes: `drsc hil drive` and `drsc hil controller` over a private udp_multicast bus, 0.5 s at 1 kHz.

    Counts, not times: the limits that act on time (overrun, TPDO misses, the drives' RPDO event timer, and
    the position-jump check: a drive process that integrates a stalled period moves that far at once; with
    it on, 3 CPU hogs on this 2-core machine faulted 6 of 6 runs) are off, so a slow host cannot fault it;
    what is checked is that both processes ran every cycle and reported.
    """
    import json

    B.main(["--processes", "--duration", "0.5", "--priority", "0", "--no-bare", "--json", *LIMITS_OFF])
    (row,) = json.loads(capsys.readouterr().out)["runs"]
    assert row["processes"] and row["interface"] == "udp_multicast" and row["bus"].startswith("-i udp_multicast")
    assert row["hil_error"] is None and row["drive_error"] is None, row
    hil = row["hil"]
    assert hil["exit"] == 0 and hil["fault"] is None and hil["hil_fault"] is None, hil
    assert hil["cycles"] == hil["cycles_planned"] == 500
    # the drive process saw every SYNC: the run's 500 and the safe stop's, so 500 intervals between them
    assert row["drive"]["cycles"] == 500, row["drive"]
    assert [ln.split(",")[0] for ln in row["drive_lines"]] == [f"drive node {k}: 501 SYNC cycles" for k in (1, 2)]
    assert hil["cycle_time_us"]["p50"] > 0 and row["drive"]["p50"] > 0
    assert hil["cycle_cpu_us"]["p50"] > 0  # the controller's own CPU, beside its wall-time work
    assert "profile" not in row
    if os.geteuid() == 0 and shutil.which("ip"):  # CI's: a private namespace, multicast over lo (hil.netns)
        assert row["route"] == "lo" and row["route_error"] is None and row["route_dev"] is None, row


def test_the_separate_process_bench_on_the_host_route_prints_every_figure_and_the_route(capsys):
    """The default (text) output of --processes --route host: the rows, the shares of the period, the route."""
    B.main(["--processes", "--route", "host", "--duration", "0.3", "--priority", "0", "--no-bare", *LIMITS_OFF])
    out = capsys.readouterr().out
    for head in ("HIL SYNC lateness", "HIL cycle work", "drive process CPU/cycle", "controller CPU/cycle"):
        assert f"  {head} " in out, out
    assert "over the period 1000 us, p50 / p99: controller process work" in out, out
    (route,) = [ln for ln in out.splitlines() if "multicast" in ln and "route" in ln]
    assert route.startswith("  multicast on the host's route: "), route
    assert "300/300 cycles" in out, out


def test_the_separate_process_profile_counts_each_process_cyclic_part(capsys):
    """--processes --profile: both processes under cProfile (DRSC_HIL_PROFILE), per-cycle figures of each.

    The controller's profile spans its cyclic loop only (one wait_until per cycle: exactly the run's
    cycles), the drive process's from its first SYNC (one CpuPerCycle.mark per SYNC after it); both
    spend time in python-can's recv.
    """
    import json

    B.main(["--processes", "--profile", "--duration", "0.3", "--priority", "0", "--no-bare", "--json", *LIMITS_OFF])
    (row,) = json.loads(capsys.readouterr().out)["runs"]
    assert row["hil"]["cycles"] == 300, row["hil"]
    ctl, drv = row["profile"]["controller"], row["profile"]["drive"]
    assert ctl["cycles"] == 300 and drv["cycles"] == 300, (ctl["cycles"], drv["cycles"])
    for p in (ctl, drv):
        assert len(p["rows"]) == B.PROFILE_TOP and p["own_us_per_cycle"] > 0
        assert any("(recv)" in r["function"] for r in p["rows"]), p["rows"]
    assert "controller process under cProfile: 300 cycles" in B.format_process_profile(ctl, "controller")


def test_where_lo_is_not_possible_the_bench_runs_on_the_host_route_and_says_why(capsys, monkeypatch):
    """--route lo (the default) without a namespace (here: ip said to be missing): the host's route, the reason
    in the row and in the text."""

    def refused():
        raise B.HilError("no namespace here")

    monkeypatch.setattr(B, "loopback_multicast", refused)
    B.main(["--processes", "--duration", "0.3", "--priority", "0", "--no-bare", *LIMITS_OFF])
    out = capsys.readouterr().out
    (route,) = [ln for ln in out.splitlines() if "multicast" in ln and "route" in ln]
    assert route.startswith("  multicast on the host's route (--route lo: no namespace here): "), route
    assert "300/300 cycles" in out, out
