"""``drsc scenario show`` round-trips: valid TOML for any value, a comment on every key, byte-stable, runs.

The writer is drsc_rt.scenario.dumps (tomlkit, generated from the values and
the parameter tables). A user's cycle is show -> edit -> show -> simulate;
the tests below make every kind of edit (float, int, bool, a string with a
newline, quotes and a backslash, an array of tables) and check that the
second show prints what the first shown file parses to, unchanged by a third.
"""

from __future__ import annotations

import copy
import json
import re
import tomllib
from importlib import resources

import pytest
import tomlkit

from drsc_rt import scenario
from drsc_rt.cli import main
from drsc_rt.config import AXIS_FIELDS, Switch
from drsc_rt.controller import Controller
from drsc_rt.errors import ConfigError

SHORT_S = 0.3  # s: the move starts at 0.1 s; keeps every run fast

TRICKY = "Rig \"B\" \\ bay 3\nsecond line: tab\there, 'single' quotes, # not a comment, [not] a table, é ü 日本"


def show(capsys, name: str) -> str:
    assert main(["scenario", "show", name]) == 0
    out = capsys.readouterr()
    assert out.err == ""
    return out.out


def simulate_json(capsys, path) -> dict:
    rc = main(["simulate", str(path), "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    return json.loads(out.out)


@pytest.mark.parametrize("name", scenario.builtin_names())
def test_show_is_a_fixed_point(name, capsys, tmp_path):
    first = show(capsys, name)
    path = tmp_path / "shown.toml"
    path.write_text(first, encoding="utf-8")
    assert show(capsys, str(path)) == first
    assert scenario.resolve(tomllib.loads(first)) == scenario.resolve(scenario.load(name))


@pytest.mark.parametrize("name", scenario.builtin_names())
def test_every_table_and_every_key_has_its_comment(name, capsys):
    text = show(capsys, name)
    lines = text.splitlines()
    headers = [i for i, line in enumerate(lines) if line.startswith("[")]
    names = {lines[i] for i in headers}
    assert {"[scenario]", "[controller]", "[controller.axis1]", "[path]", "[[path.move]]", "[plant.axis1]"} <= names
    for i in headers:
        assert lines[i + 1].startswith("# "), f"{lines[i]} has no comment line"
    keys = [line for line in lines if re.match(r"^[a-z_0-9]+ = ", line)]
    assert len(keys) > 100
    for line in keys:
        key, _, rest = line.partition(" = ")
        assert "  # " in rest, f"{key} has no comment"
    # a number's comment starts with its unit and range, e.g. "k = 4.0  # 1/(mm^2 s), [0, 1e6]: ..."
    assert re.search(r"^k = 4\.0  # 1/\(mm\^2 s\), \[0, 1e6\]: DRSC gain", text, re.M)
    assert re.search(r"^duration_s = [0-9.]+  # s, \(0, 1e6\]: ", text, re.M)  # the move's: lower bound excluded
    assert re.search(r"^supply_pressure_bar = [0-9.]+  # bar gauge, ", text, re.M)


def test_switches_are_booleans_and_shipped_files_are_canonical(capsys):
    switches = [k for k, f in AXIS_FIELDS.items() if isinstance(f, Switch)]
    assert switches == ["gain_schedule"]  # every on/off parameter of the controller
    for name in scenario.builtin_names():
        text = show(capsys, name)
        assert "gain_schedule = true  # on/off: " in text
        shipped = scenario.resolve(scenario.load(name))
        assert shipped["controller"]["axis1"]["gain_schedule"] is True
        # the shipped file is its own show output after its header comments: nothing in it a show would change
        file_text = resources.files("drsc_rt.scenarios").joinpath(f"{name}.toml").read_text(encoding="utf-8")
        assert file_text.endswith(text)
        assert all(line.startswith("#") for line in file_text[: -len(text)].splitlines())


@pytest.mark.parametrize(("given", "expected"), [(True, True), (False, False), (1, True), (0, False), (1.0, True)])
def test_switch_accepts_booleans_and_0_1(given, expected):
    data = scenario.load("path1")
    data["controller"]["axis2"]["gain_schedule"] = given
    resolved = scenario.resolve(data)
    assert resolved["controller"]["axis2"]["gain_schedule"] is expected
    ctrl = Controller(resolved["controller"], resolved["path"], n_axes=2)
    assert ctrl.axis_params[1]["gain_schedule"] == int(expected)  # what the kernel reads
    assert ctrl.axis_params[0]["gain_schedule"] == 1


@pytest.mark.parametrize("bad", [2, 0.5, -1, "yes", "true"])
def test_switch_refuses_anything_else(bad):
    data = scenario.load("path1")
    data["controller"]["axis1"]["gain_schedule"] = bad
    with pytest.raises(ConfigError, match=r"controller\.axis1\.gain_schedule is a switch: true or false"):
        scenario.resolve(data)


def test_description_with_newline_and_quotes_is_valid_toml():
    resolved = scenario.resolve(scenario.load("path1"))
    resolved["scenario"]["description"] = TRICKY
    resolved["scenario"]["name"] = 'my "rig"'
    text = scenario.dumps(resolved)
    parsed = tomllib.loads(text)  # the hand-written writer of before produced invalid TOML here
    assert parsed["scenario"]["description"] == TRICKY
    assert parsed["scenario"]["name"] == 'my "rig"'
    assert scenario.dumps(scenario.resolve(parsed)) == text


def _edit(text: str) -> str:
    """A user's edit of a shown file: one value of every TOML type, through tomlkit (comments kept)."""
    doc = tomlkit.parse(text)
    sc = doc["scenario"]
    sc["description"] = TRICKY  # string with newline, quotes, backslash, non-ASCII
    sc["duration_s"] = SHORT_S  # float
    sc["seed"] = 7  # int
    sc["substeps"] = 12  # int
    doc["controller"]["k"] = 1  # an int where a float belongs: shown again as 1.0
    doc["controller"]["deadband_mm"] = 0.1
    doc["controller"]["axis2"]["gain_schedule"] = False  # bool
    doc["controller"]["axis1"]["gain_schedule"] = 1  # the old 0/1 spelling: shown again as true
    doc["plant"]["axis2"]["air_fraction_percent"] = 3.5
    moves = doc["path"]["move"]  # array of tables: change the first, add two
    moves[0]["to_mm"] = -20.0
    moves[0]["dwell_s"] = 0.05
    extra = tomlkit.table()
    extra["to_mm"] = -40.0
    extra["duration_s"] = 0.2
    moves.append(extra)
    moves.append({"to_mm": -35, "duration_s": 0.1, "accel_fraction": 0.5})
    return tomlkit.dumps(doc)


def test_show_edit_show_is_byte_stable_and_runs(capsys, tmp_path):
    first = show(capsys, "path1")
    edited = tmp_path / "edited.toml"
    edited.write_text(_edit(first), encoding="utf-8")

    second = show(capsys, str(edited))
    shown = tmp_path / "second.toml"
    shown.write_text(second, encoding="utf-8")
    third = show(capsys, str(shown))
    assert third == second  # byte-stable after the second round

    parsed = tomllib.loads(second)
    assert parsed["scenario"]["description"] == TRICKY
    assert parsed["scenario"]["seed"] == 7 and isinstance(parsed["scenario"]["seed"], int)
    assert parsed["scenario"]["substeps"] == 12
    assert parsed["scenario"]["duration_s"] == SHORT_S
    k = parsed["controller"]["k"]
    assert k == 1.0 and isinstance(k, float)
    assert parsed["controller"]["axis2"]["gain_schedule"] is False
    assert parsed["controller"]["axis1"]["gain_schedule"] is True
    assert "gain_schedule = false  # on/off: " in second
    assert [m["to_mm"] for m in parsed["path"]["move"]] == [-20.0, -40.0, -35.0]
    assert parsed["path"]["move"][1] == {"to_mm": -40.0, "duration_s": 0.2, "accel_fraction": 0.25, "dwell_s": 0.0}
    assert second.count("[[path.move]]") == 3
    assert "# move 3: " in second

    # the shown file runs exactly as the edited one, and the edits reached the run
    from_edit = simulate_json(capsys, edited)
    from_show = simulate_json(capsys, shown)
    assert from_show == from_edit
    assert from_show["duration_s"] == SHORT_S
    assert from_show["k"] == 1.0 and from_show["deadband_mm"] == 0.1
    assert from_show["target_mm"] == -35.0


def test_edit_changes_the_numbers(capsys, tmp_path):
    """The switch and the moves are not just printed: a run with them differs from one without."""
    base = scenario.resolve(scenario.load("path1"))
    base["scenario"]["duration_s"] = SHORT_S
    off = copy.deepcopy(base)
    off["controller"]["axis1"]["gain_schedule"] = False
    off["controller"]["axis2"]["gain_schedule"] = False
    on_path, off_path = tmp_path / "on.toml", tmp_path / "off.toml"
    on_path.write_text(scenario.dumps(base), encoding="utf-8")
    off_path.write_text(scenario.dumps(off), encoding="utf-8")
    on, no_schedule = simulate_json(capsys, on_path), simulate_json(capsys, off_path)
    assert on["max_abs_command_v"] != no_schedule["max_abs_command_v"]
