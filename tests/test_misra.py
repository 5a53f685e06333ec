"""cppcheck and its MISRA C:2012 addon on the generated C: every finding is in the deviation record
(issue 23, item 6; docs/misra.md). Skipped, naming it, where cppcheck is not installed."""

from __future__ import annotations

import shutil

import pytest

from drsc_rt.export import misra_report


@pytest.fixture(scope="module")
def found():
    if shutil.which("cppcheck") is None:
        pytest.skip("cppcheck is not installed here (.ci/toolchains.sh installs it from Debian)")
    return misra_report.run()


def test_every_misra_finding_is_a_recorded_deviation(found):
    summary, problems = misra_report.check(found)
    assert problems == []
    assert summary["misra_findings"] > 0  # the addon ran: the record's layout checks are found
    assert summary["misra_by_rule"]["drsc_layout.h 2.3"] == misra_report.DEVIATIONS[("drsc_layout.h", "2.3")]


def test_the_check_fails_on_a_finding_the_record_does_not_hold(found):
    # the negative control: one early return more than the record holds, or a rule it has no row for
    extra = [{"file": "drsc_step.c", "line": "1", "severity": "style", "id": "misra-c2012-15.5", "rule": "15.5"}]
    extra.append({"file": "drsc_step.c", "line": "2", "severity": "style", "id": "misra-c2012-11.9", "rule": "11.9"})
    extra.append({"file": "drsc_step.c", "line": "3", "severity": "warning", "id": "uninitvar", "rule": None})
    _, problems = misra_report.check(found + extra)
    allowed = misra_report.DEVIATIONS[("drsc_step.c", "15.5")]
    assert any(f"rule 15.5: {allowed + 1} findings, the deviation record allows {allowed}" in p for p in problems)
    assert any("rule 11.9: 1 findings, the deviation record allows 0" in p for p in problems)
    assert any("cppcheck warning uninitvar" in p for p in problems)


def test_the_command_prints_its_verdict(found, capsys):
    assert misra_report.main([]) == 0
    out = capsys.readouterr().out
    assert "MISRA C:2012 findings" in out and "every one a recorded deviation (12 rows, docs/misra.md)" in out


def test_the_markdown_table_counts_what_was_found():
    # docs/misra.md's "after" row is this table (the docs test checks the page against the command's output)
    rows = [("drsc_step.c", "15.5")] * 3 + [("drsc_step.c", "8.7"), ("drsc_layout.h", "2.3"), ("drsc_layout.h", "2.3")]
    found = [{"file": f, "line": "1", "severity": "style", "id": f"misra-c2012-{r}", "rule": r} for f, r in rows]
    summary, _ = misra_report.check(found)
    text = misra_report.markdown(summary, "CMD")
    assert text.startswith("<!-- written by `CMD`: regenerate, do not edit -->\n")
    assert "| after (counted now) | 4: 15.5 x3, 8.7 | 2: 2.3 x2 | 6 |" in text
    step = sum(n for (f, _), n in misra_report.DEVIATIONS.items() if f == "drsc_step.c")
    assert f"| the deviation record allows | {step} | {sum(misra_report.DEVIATIONS.values()) - step} | " in text


def test_markdown_into_a_document_block(found, tmp_path, capsys):
    doc = tmp_path / "m.md"
    doc.write_text("a\n<!-- BEGIN misra after -->\nold\n<!-- END misra after -->\nb\n")
    assert misra_report.main(["--markdown", "--into", str(doc), "--block", "after"]) == 0
    text = doc.read_text()
    assert "old" not in text and text.startswith("a\n<!-- BEGIN misra after -->\n<!-- written by `python -m")
    assert f"| {sum(misra_report.DEVIATIONS.values())} |\n<!-- END misra after -->\nb\n" in text
