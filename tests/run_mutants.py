"""Put each deliberate bug of issue 13 into a copy of ``src/`` and run the tests against it.

Not collected by pytest (no ``test_`` prefix). The working tree is never edited: every
mutant is a copy of ``src/`` (and ``robots/``) under ``--out``, imported first through
``PYTHONPATH``. A mutant is *killed* when at least one test fails.

Run: ``python tests/run_mutants.py [--out DIR] [test files ...]`` (default: the three
verification test files).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: name -> (file under src/, [(text, replacement), ...]); every text must occur.
MUTANTS = {
    "eq18_pinv_reference": (
        "pinavoid/solver.py",
        [
            (
                '        if o.nullspace_reference == "J1":\n            ref = N @ dq_task\n',
                '        if o.nullspace_reference == "J1":\n'
                "            ref = N @ (Vt.T @ (finv * utx))\n",
            ),
            (
                'ref = N @ dq_task if o.nullspace_reference == "J1" else',
                "ref = N @ (Vt.T @ (finv * utx)) if True else",
            ),
        ],
    ),
    "gain_a_ignored": (
        "pinavoid/solver.py",
        [("opts.gain_a", "1.0"), ("A = o.gain_a if o.gain_a > 0.0 else 1.0", "A = 1.0")],
    ),
    "point_target_sign": (
        "pinavoid/solver.py",
        [
            (
                "targets.extend((speed * p.normal[sel]).tolist())",
                "targets.extend((-speed * p.normal[sel]).tolist())",
            )
        ],
    ),
    "multi_all_weights_ignored": (
        "pinavoid/solver.py",
        [
            (
                "        if min(weights) < a_max:\n            M *= sw[:, None]",
                "        if False:\n            M *= sw[:, None]",
            )
        ],
    ),
    "blend_weights_ignored": (
        "pinavoid/solver.py",
        [("        sw = np.sqrt(a / A)\n", "        sw = np.ones_like(a)\n")],
    ),
    "tracking_error_x_only": (
        "pinavoid/simulate.py",
        [
            (
                'err = np.linalg.norm(s["ee"] - s["ee_ref"], axis=1)',
                'err = np.abs(s["ee"][:, 0] - s["ee_ref"][:, 0])',
            )
        ],
    ),
}

DEFAULT_TESTS = [
    "tests/test_mutations.py",
    "tests/test_paper_reference.py",
    "tests/test_summary_metrics.py",
]


def make_mutant(name: str, out: Path) -> Path:
    """Copy ``src/`` and ``robots/`` to ``out/name`` and apply the mutation; the src path."""
    rel, replacements = MUTANTS[name]
    d = out / name
    shutil.rmtree(d, ignore_errors=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info")
    shutil.copytree(ROOT / "src", d / "src", ignore=ignore)
    shutil.copytree(ROOT / "robots", d / "robots")
    f = d / "src" / rel
    text = f.read_text()
    for old, new in replacements:
        if old not in text:
            raise SystemExit(f"{name}: the code to mutate is gone from {rel}: {old!r}")
        text = text.replace(old, new)
    f.write_text(text)
    return d / "src"


def run_tests(src: Path | None, tests: list[str]) -> tuple[str, list[str]]:
    """Run pytest on ``tests`` importing pinavoid from ``src``; (last line, failed test ids)."""
    env = dict(os.environ)
    if src is not None:
        env["PYTHONPATH"] = str(src)
    cmd = [sys.executable, "-m", "pytest", *tests, "-q", "-p", "no:cacheprovider", "-rf"]
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    lines = r.stdout.strip().splitlines()
    failed = [ln.split(" ")[1] for ln in lines if ln.startswith("FAILED")]
    return (lines[-1] if lines else r.stderr.strip()[-200:]), failed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tests", nargs="*", default=DEFAULT_TESTS)
    ap.add_argument("--out", type=Path, default=None, help="folder for the mutants")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="pinavoid-mutants-"))
    survived = []
    for name in MUTANTS:
        summary, failed = run_tests(make_mutant(name, out), args.tests)
        print(f"{name}: {'killed' if failed else 'SURVIVED'} ({summary})")
        for test in failed:
            print(f"    fails: {test}")
        if not failed:
            survived.append(name)
        sys.stdout.flush()
    summary, failed = run_tests(None, args.tests)
    print(f"unmutated: {summary}")
    return 1 if survived or failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
