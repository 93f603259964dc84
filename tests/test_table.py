"""The plain-text tables (``pinavoid._table``) and the tables built on them."""

from __future__ import annotations

import math

from pinavoid._table import Column, text_table
from pinavoid.sweep.run import format_rows, format_summary

COLS = (
    Column("name", 6, lambda r: r[0], align="<"),
    Column("dist", 7, lambda r: f"{r[1]:.1f}", "[mm]"),
    Column("n", 3, lambda r: r[2]),
)


def test_heading_units_rule_and_rows():
    out = text_table(COLS, [("a", 1.25, 3), ("bb", -20.0, 12)])
    assert out.split("\n") == [
        "name      dist   n",
        "          [mm]",  # no trailing spaces
        "------------------",
        "a          1.2   3",
        "bb       -20.0  12",
    ]


def test_no_units_line_without_units_and_wide_cells_are_kept_whole():
    cols = (COLS[0], COLS[2])
    out = text_table(cols, [("a_long_name", 0.0, 1234)])
    assert out.split("\n") == ["name     n", "----------", "a_long_name 1234"]


def _row(**kw):
    row = dict(
        method="default",
        grid=0,
        success=True,
        collided=False,
        min_clearance_m=0.0123,
        min_self_clearance_m=float("nan"),
        max_tracking_error_m=0.001,
        max_joint_acceleration=12.345,
        solver_failures=0,
        steps=100,
        wall_time_s=0.5,
        status="ok",
        message="",
    )
    row.update(kw)
    return row


def test_scene_rows_show_millimetres_missing_values_and_messages():
    lines = format_rows(
        [
            _row(),
            _row(
                method="pink",
                success=False,
                max_joint_acceleration=math.inf,
                status="failed",
                message="QP infeasible",
            ),
        ]
    ).split("\n")
    assert lines[0].split() == [
        "method",
        "grid",
        "success",
        "collided",
        "min",
        "clear",
        "min",
        "self",
        "max",
        "err",
        "max",
        "|q̈|",
        "fails",
        "steps",
        "wall",
        "status",
    ]
    assert lines[3].split() == [
        "default",
        "0",
        "yes",
        "no",
        "12.3",
        "-",
        "1.0",
        "12.3",
        "0",
        "100",
        "0.500",
        "ok",
    ]
    assert lines[4].endswith("0.500  failed: QP infeasible")
    assert lines[4].split()[7] == "inf"
    assert len(lines[2]) == len(lines[0])


def test_sweep_summary_splits_grids_of_several_points():
    def group(n, rate):
        return {
            "n": n,
            "success_rate": rate,
            "success_ci95": (rate - 0.1, rate + 0.05),
            "collision_rate": 0.0,
            "collision_ci95": (0.0, 0.1),
        }

    summary = {
        "methods": {
            "default": dict(
                group(4, 0.5), grid=[dict(group(2, 0.5), index=0), dict(group(2, 0.25), index=1)]
            ),
            "pink": dict(group(4, 1.0), grid=[dict(group(4, 1.0), index=0)]),
        }
    }
    lines = format_summary(summary).split("\n")
    assert [ln.split()[:3] for ln in lines[2:]] == [
        ["default@0", "2", "50.0"],
        ["default@1", "2", "25.0"],
        ["pink", "4", "100.0"],
    ]
    assert lines[3].split()[3] == "15.0-30.0" and lines[3].split()[5] == "0.0-10.0"
