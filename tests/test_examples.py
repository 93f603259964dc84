"""Every script in examples/ runs headless and exits 0 (so the examples never rot)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))
FOREIGN = Path(__file__).resolve().parent / "data" / "foreign"
#: a foreign URDF per vendor (tests/data/foreign/SOURCES.md): own_urdf.py arguments
FOREIGN_ARGS = {
    "kinova_gen3": [
        "--urdf",
        str(FOREIGN / "kinova_gen3" / "GEN3-7DOF-NOVISION_FOR_URDF_ARM_V12.urdf"),
        "--package-dirs",
        str(FOREIGN / "kinova_gen3"),
    ],
    "kuka_iiwa14": [
        "--urdf",
        str(FOREIGN / "kuka_iiwa14" / "iiwa14_spheres_collision.urdf"),
        "--ee-frame",
        "iiwa_link_ee",
    ],
    "ufactory_lite6": [
        "--urdf",
        str(FOREIGN / "ufactory_lite6" / "lite6.urdf"),
        "--package-dirs",
        str(FOREIGN / "ufactory_lite6"),
        "--ee-frame",
        "link_eef",
    ],
}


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


@pytest.mark.parametrize("arm", sorted(FOREIGN_ARGS))
def test_own_urdf_runs_on_foreign_urdfs(arm, tmp_path):
    """Any arm: the package dirs resolve its meshes, its own q0 is used (nq != 4 here)."""
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / "own_urdf.py"), *FOREIGN_ARGS[arm], "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    rows = {ln.split()[0]: ln.split()[1:] for ln in proc.stdout.splitlines()[-2:]}
    assert set(rows) == {"before", "after"}
    # the sphere is aimed 10 mm into the arm: the plain pseudo-inverse touches it
    assert float(rows["before"][0]) < 0.0
    assert float(rows["after"][0]) > float(rows["before"][0])
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == [
        "own_urdf_after.npz",
        "own_urdf_before.npz",
    ]


def test_mujoco_closed_loop_runs_on_a_foreign_urdf(tmp_path):
    """The physics loop on the KUKA iiwa 14 (revolute joints: what the MJCF export takes)."""
    proc = subprocess.run(
        [
            sys.executable,
            str(EXAMPLES / "mujoco_closed_loop.py"),
            *FOREIGN_ARGS["kuka_iiwa14"],
            "--seconds",
            "4",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    rows = {
        ln.split()[0]: [float(x) for x in ln.split()[1:]] for ln in proc.stdout.splitlines()[1:]
    }
    assert set(rows) == {"tracking", "avoiding"}
    # pinavoid's clearance and MuJoCo's own distance query agree (same capsules), and the
    # sphere, aimed 15 mm into the arm, touches it only without avoidance
    for clearance, mujoco_distance, *_ in rows.values():
        assert abs(clearance - mujoco_distance) < 3.0
    assert rows["tracking"][0] < 0.0 < rows["avoiding"][0]
