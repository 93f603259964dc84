"""Run scenario files and write their outputs: ``summary.json``, one ``.npz`` per run, figures, HTML.

This is what ``pinavoid reproduce`` (the paper's three scenarios) and ``pinavoid run``
(any scenario file) do. Every file is written atomically, so an interrupted run leaves
complete files or none.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

from .errors import OutputError
from .scenario import Scenario, load_scenario
from .simulate import simulate
from .trajectory import Trajectory, atomic_write_text, to_json

__all__ = ["format_table", "run_scenarios"]


def _check_out_dir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(str(out), exc.strerror or str(exc)) from exc
    if not os.access(out, os.W_OK | os.X_OK):
        raise OutputError(str(out), "directory is not writable")


def _fmt(x: float, scale: float = 1.0, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and math.isinf(x)):
        return "-"
    return f"{x * scale:.{digits}f}"


def format_table(rows: Sequence[dict]) -> str:
    """The summary table printed by ``reproduce``/``run`` (mm and rad/s, paper-facing)."""
    head = (
        f"{'scenario':<24s} {'variant':<13s} {'min clear':>10s} {'collided':>8s} {'min σ':>8s} "
        f"{'max |q̇|':>9s} {'max err':>9s} {'steps':>6s} {'wall':>6s}"
    )
    units = f"{'':<24s} {'':<13s} {'[mm]':>10s} {'':>8s} {'[m/rad]':>8s} {'[rad/s]':>9s} {'[mm]':>9s} {'':>6s} {'[s]':>6s}"
    lines = [head, units, "-" * len(head)]
    for r in rows:
        s = r["summary"]
        lines.append(
            f"{r['scenario']:<24s} {r['variant']:<13s} {_fmt(s['min_clearance_m'], 1e3):>10s} "
            f"{'yes' if s['collided'] else 'no':>8s} {s['min_sigma']:8.4f} {s['max_joint_speed']:9.2f} "
            f"{s['max_tracking_error_m'] * 1e3:9.2f} {s['steps']:6d} {s['wall_time_s']:6.2f}"
        )
    return "\n".join(lines)


def run_scenarios(
    scenarios: Sequence[str | os.PathLike | Scenario],
    out_dir: str | os.PathLike,
    figures: bool = True,
    html: bool = False,
    stream: TextIO | None = None,
    on_written: Callable[[Path], None] | None = None,
) -> dict:
    """Run every variant of every scenario and write the outputs to ``out_dir``.

    Args:
        scenarios: scenario files or parsed :class:`~pinavoid.scenario.Scenario` objects.
        out_dir: output folder (created if missing).
        figures: write the PNG figures (needs matplotlib, the ``plot`` extra).
        html: write a self-contained Meshcat HTML player per run.
        stream: where progress and the table go (stderr for progress, this for the
            table); ``None`` is silent.
        on_written: called with every file once it is complete.

    Returns:
        The summary dict that is written to ``summary.json``.
    """
    out = Path(out_dir)
    # parse every scenario first: a bad one must not leave an (empty) output folder
    parsed = [s if isinstance(s, Scenario) else load_scenario(s) for s in scenarios]
    _check_out_dir(out)
    written: list[Path] = []

    def done(p: Path) -> None:
        written.append(p)
        if on_written is not None:
            on_written(p)

    rows = []
    summary: dict = {"runs": {}, "files": []}
    wall0 = time.perf_counter()
    for sc in parsed:
        robot = sc.load_robot()
        q0 = sc.initial_q(robot)
        runs: dict[str, Trajectory] = {}
        for variant, opts in sc.variants.items():
            label = f"{sc.name}/{variant}"

            def progress(frac: float, label=label) -> None:
                if stream is not None:
                    bar = "#" * int(frac * 20)
                    print(
                        f"\r  {label:<40s} [{bar:<20s}] {frac * 100:5.1f}%",
                        end="",
                        file=sys.stderr,
                        flush=True,
                    )

            traj = simulate(
                robot,
                sc.task,
                q0,
                sc.obstacles,
                opts,
                progress=progress,
                meta={"scenario": sc.name, "variant": variant, "description": sc.description},
            )
            if stream is not None:
                print(file=sys.stderr)
            runs[variant] = traj
            npz = traj.save(out / f"{sc.name}_{variant}.npz")
            done(npz)
            s = dict(traj.meta["summary"])
            rows.append({"scenario": sc.name, "variant": variant, "summary": s})
            summary["runs"].setdefault(sc.name, {})[variant] = {
                **s,
                "options": opts.to_dict(),
                "task": sc.task.to_dict(),
            }
            if html:
                from .viz import save_html

                done(save_html(traj, out / f"{sc.name}_{variant}.html", robot=robot))
        if figures and "before" in runs:
            from .viz.figures import scenario_figures

            for variant, traj in runs.items():
                if variant == "before":
                    continue
                prefix = sc.name if variant == "after" else f"{sc.name}_{variant}"
                for p in scenario_figures(runs["before"], traj, out, prefix):
                    done(Path(p))

    summary["total_wall_time_s"] = time.perf_counter() - wall0
    summary["files"] = [p.name for p in written] + ["summary.json"]
    summary_path = out / "summary.json"
    atomic_write_text(summary_path, to_json(summary))
    done(summary_path)
    if stream is not None:
        print(format_table(rows), file=stream)
        print(f"\nwrote {len(written)} files to {out}", file=stream)
    return summary
