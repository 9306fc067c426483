"""The report labels what it compares: a PID run's rows are the PID's, and the paper's column beside them is the
paper's learnt controller (the paper has no PID row); a learnt controller's run keeps the plain "Paper" column."""

from __future__ import annotations

import pytest

from harness.evaluate import FlightResult
from harness.report import CONFIG_NAMES, PAPER, table


def results(controller: str) -> list[FlightResult]:
    return [FlightResult("yaw_off", c, controller, 0, 0, 1, success=True, time_to_success_s=3.0,
                         final_position_error_cm=5.0) for c in ("mocapvel", "lidarvel")]  # fmt: skip


def header_and_rows(text: str) -> tuple[list[str], list[list[str]]]:
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in text.splitlines() if line.startswith("| ")]
    return rows[0], rows[1:]


@pytest.mark.parametrize("controller", ["pid", "explore"])
def test_a_pid_report_says_its_comparison_is_the_papers_learnt_controller(controller):
    head, rows = header_and_rows(table(results(controller), ["yaw_off"], ["mocapvel", "lidarvel"], controller))
    paper = head[5]
    assert "learnt" in paper and "not a PID" in paper
    for row, config in zip(rows, ("mocapvel", "lidarvel"), strict=True):
        assert row[0].startswith("PID") and CONFIG_NAMES[config] in row[0]  # not the bare configuration name
        assert row[0] != CONFIG_NAMES[config]
        assert row[5] == ", ".join(PAPER[("yaw_off", config)])


def test_a_learnt_controllers_report_keeps_the_paper_column_and_configuration_names():
    head, rows = header_and_rows(table(results("models/x.pt"), ["yaw_off"], ["mocapvel"], "models/x.pt"))
    assert head[5] == "Paper (rate, time, position, orientation)"
    assert rows[0][0] == "MocapVel"
