"""``drsc reproduce`` numbers every step of its work and says what is left (issue 18 item 8)."""

from __future__ import annotations

import re

from drsc_rt import cli
from drsc_rt.reproduce import paper, trade


def test_the_steps_are_the_runs_then_every_study_in_the_order_they_run():
    names = paper.step_names()
    assert names[: len(paper.CASES)] == [f"{c.scenario} {c.label}" for c in paper.CASES]
    assert names[len(paper.CASES) :] == [f"trade study {n}" for n in trade.study_names()]
    assert len(names) == len(paper.CASES) + trade.study_count() == len(paper.CASES) + 20
    assert len(paper.step_names(trade=False)) == len(paper.CASES)
    assert len(paper.step_names(robust=False)) == len(paper.CASES) + 10


def test_what_is_left_is_each_kind_at_its_own_mean_and_an_untimed_kind_is_named():
    names = ["a", "b", "trade study nominal p c", "trade study nominal p d", "trade study robust p c"]
    took = {"runs": [1.0, 3.0]}
    assert (
        cli._eta(took, names, 1) == "about 2 s left for what is known, then 2 nominal studies (not timed yet), "
        "1 robust studies (not timed yet)"
    )
    took["nominal studies"] = [10.0]
    assert cli._eta(took, names, 3).startswith("about 10 s left for what is known, then 1 robust studies")
    took["robust studies"] = [60.0]
    assert cli._eta(took, names, 4) == "about 60 s left"
    assert cli._eta(took, names, 5) == "done"


def test_reproduce_prints_numbered_steps_with_the_time_so_far(tmp_path, capsys):
    assert cli.main(["reproduce", "--out", str(tmp_path / "r"), "--no-trade-study"]) == 0
    err = capsys.readouterr().err.splitlines()
    steps = [ln for ln in err if ln.startswith("[")]
    n = len(paper.CASES)
    assert [int(re.match(r"\[ *(\d+)/(\d+)\]", ln).group(1)) for ln in steps] == list(range(1, n + 1))
    assert all(f"/{n}]" in ln and " so far, " in ln for ln in steps)
    assert steps[-1].endswith("so far, done") and "left" in steps[0]


def test_reproduce_json_lists_the_runs_and_the_files(tmp_path, capsys):
    import json

    assert cli.main(["reproduce", "--out", str(tmp_path / "r"), "--no-trade-study", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["label"] for r in out["runs"]] == [c.label for c in paper.CASES] and out["faulted"] == []
    assert "summary.json" in out["files"] and "report.md" in out["files"]
    assert all((tmp_path / "r" / f).is_file() for f in out["files"])
