"""hil/bench_realtime.py without timing: --axes builds N drives' scenarios (copies of axes 1 and 2)."""

from __future__ import annotations

import pytest

from drsc_rt import scenario as S
from hil import bench_realtime as B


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
