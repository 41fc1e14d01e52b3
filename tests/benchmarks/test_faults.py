"""``benchmarks/faults.py``: a few of its fault cases, run through the CLI in this process."""

from __future__ import annotations

import pytest

SUBSET = ("missing chunk file", "two writers of one output", "--belief-scale 1000",
          "--overwrite onto the capture's truth", "a flipped byte in a chunk (check)",
          "--max-memory below the estimate", "--init-from a pickle that runs code", "non-finite joints (warned, empty)",
          "work folder of a killed run (removed)")


@pytest.fixture(scope="module")
def fixtures(faults_script, tmp_path_factory):
    return faults_script.build_fixtures(tmp_path_factory.mktemp("faults"), in_process=True)


def test_a_subset_of_the_fault_suite_passes(faults_script, fixtures):
    chosen = [c for c in faults_script.cases(fixtures) if c.name in SUBSET]
    assert [c.name for c in chosen] == list(SUBSET)
    outcomes = [faults_script.run_case(c, in_process=True) for c in chosen]
    report = faults_script.table(outcomes)
    assert all(o.passed for o in outcomes), report
    assert report.splitlines()[-1] == "pass rate: 9/9 (100 %)"
    lines = {o.name: o.line for o in outcomes}
    assert "being written by pid" in lines["two writers of one output"]
    assert "are not finite" in lines["non-finite joints (warned, empty)"]
    assert "rerun the stage that made it" in lines["a flipped byte in a chunk (check)"]
    assert "raise --max-memory" in lines["--max-memory below the estimate"]
    assert "which no longer runs" in lines["work folder of a killed run (removed)"]


def test_a_run_that_changes_its_input_or_succeeds_fails_its_case(faults_script, fixtures):
    out = fixtures.capture / "new.csv"  # a new file written into the capture
    case = faults_script.Case(name="writes into its input", inputs=(fixtures.capture,), output=out,
                              args=("export-joints", str(fixtures.result), "-o", str(out)))
    outcome = faults_script.run_case(case, in_process=True)
    assert outcome.exit_code == 0 and not outcome.passed
    assert not outcome.inputs_intact and not outcome.one_line and not outcome.no_output
    out.unlink()
