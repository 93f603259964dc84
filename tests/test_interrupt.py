"""Interrupted runs lose nothing, and runs are bit-for-bit repeatable.

``pinavoid reproduce`` is started in a subprocess and stopped with SIGINT or SIGTERM once
its first run file exists: it must exit with status 130, say which complete files it
wrote, and leave only complete, loadable files (no temporary ones).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pinavoid.scenario import shipped_scenarios
from pinavoid.trajectory import SERIES, Trajectory

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


def _start(args: list[str], cwd: Path, stderr_path: Path) -> subprocess.Popen:
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "pinavoid.cli", *args],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=stderr_path.open("w"),
        env=env,
    )


def _wait_for(cond, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not cond():
        if proc.poll() is not None:
            pytest.fail(f"the run ended (status {proc.returncode}) before it could be interrupted")
        if time.monotonic() - t0 > timeout:
            proc.kill()
            pytest.fail("timed out waiting for the run to get going")
        time.sleep(0.01)


def _complete_npz(out: Path) -> list[Path]:
    return [p for p in out.glob("*.npz") if not p.name.startswith(".")]


def _listed_files(stderr: str) -> list[Path]:
    m = re.search(r"interrupted; (\d+) complete file\(s\) were written:\n", stderr)
    assert m, stderr
    lines = stderr[m.end() :].splitlines()[: int(m.group(1))]
    return [Path(ln.strip()) for ln in lines]


def _check_left_files(out: Path) -> list[Path]:
    files = sorted(p for p in out.iterdir())
    temporary = [p for p in files if p.name.startswith(".") or p.name.endswith(".tmp")]
    assert not temporary, temporary
    for p in files:
        if p.suffix == ".npz":
            traj = Trajectory.load(p)  # complete: every series, consistent lengths
            assert len(traj) > 0 and set(SERIES) <= set(traj.series)
        elif p.suffix == ".json":
            json.loads(p.read_text())
        else:
            pytest.fail(f"unexpected file {p}")
    return files


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_mid_run_leaves_only_complete_files(tmp_path, sig):
    out = tmp_path / "out"
    err = tmp_path / "stderr.txt"
    proc = _start(["reproduce", "--out", str(out), "--no-figures"], tmp_path, err)
    _wait_for(lambda: out.is_dir() and len(_complete_npz(out)) >= 1, proc)
    proc.send_signal(sig)
    assert proc.wait(timeout=60) == 130
    stderr = err.read_text()
    assert "Traceback" not in stderr, stderr
    listed = _listed_files(stderr)
    assert listed, stderr
    files = _check_left_files(out)
    assert "summary.json" not in {p.name for p in files}, "the run was not interrupted"
    assert {p.resolve() for p in listed} <= {p.resolve() for p in files}
    # a file whose rename had just finished when the signal arrived may be missing from
    # the list; it is complete all the same (checked above)
    assert len(files) - len(listed) <= 1, (files, listed)


def test_interrupt_before_any_file(tmp_path):
    out = tmp_path / "out"
    err = tmp_path / "stderr.txt"
    proc = _start(["reproduce", "--out", str(out), "--no-figures"], tmp_path, err)
    # the banner is printed once the SIGTERM handler is installed
    _wait_for(lambda: "reproducing" in err.read_text(), proc)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 130
    stderr = err.read_text()
    assert "Traceback" not in stderr, stderr
    if "no file was written" not in stderr:  # the first run finished in between
        _listed_files(stderr)
    if out.exists():
        _check_left_files(out)


def test_same_scenario_is_bit_identical_run_to_run(tmp_path):
    scenario = shipped_scenarios()["paper_moving_obstacle"]
    env = dict(os.environ, MPLBACKEND="Agg")
    outs = []
    for i in range(2):
        out = tmp_path / f"run{i}"
        proc = subprocess.run(
            [sys.executable, "-m", "pinavoid.cli", "run", str(scenario), "--out", str(out)]
            + ["--no-figures"],
            capture_output=True,
            text=True,
            timeout=300,
            env=env,
        )
        assert proc.returncode == 0, proc.stderr
        outs.append(out)
    names = sorted(p.name for p in outs[0].glob("*.npz"))
    assert names and names == sorted(p.name for p in outs[1].glob("*.npz"))
    for name in names:
        a, b = Trajectory.load(outs[0] / name), Trajectory.load(outs[1] / name)
        for key in SERIES:
            x, y = a.series[key], b.series[key]
            assert x.dtype == y.dtype and x.shape == y.shape, key
            # bit-identical, NaN included
            assert x.tobytes() == y.tobytes(), f"{name}: series {key!r} differs"
        sa = {k: v for k, v in a.meta["summary"].items() if "wall" not in k}
        sb = {k: v for k, v in b.meta["summary"].items() if "wall" not in k}
        assert sa == sb
    assert np.array_equal(
        Trajectory.load(outs[0] / names[0]).q, Trajectory.load(outs[1] / names[0]).q
    )
