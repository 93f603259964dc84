"""Every script in examples/ runs headless and exits 0 (so the examples never rot)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))


def test_examples_are_listed_in_the_readme():
    readme = (EXAMPLES / "README.md").read_text()
    assert SCRIPTS
    for script in SCRIPTS:
        assert script.name in readme


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_example_runs_headless(script, tmp_path):
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env.pop("DISPLAY", None)
    takes_out = '"--out"' in script.read_text()
    extra = ["--out", str(tmp_path)] if takes_out else []
    proc = subprocess.run(
        [sys.executable, str(script), *extra],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip()  # prints its numeric summary
    if takes_out:
        assert list(tmp_path.glob("*.npz"))
