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
