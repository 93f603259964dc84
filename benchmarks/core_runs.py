"""Every shipped scenario variant simulated with both backends: agreement and wall time.

python benchmarks/core_runs.py [scenario ...]
"""

import glob
import sys
import time
from pathlib import Path

import numpy as np

import pinavoid
from pinavoid.scenario import load_scenario
from pinavoid.simulate import simulate

ROOT = Path(pinavoid.__file__).parent / "scenarios"
total = {"python": 0.0, "core": 0.0}
names = sys.argv[1:] or [f.split("/")[-1][:-5] for f in sorted(glob.glob(str(ROOT / "*.toml")))]
for name in names:
    sc = load_scenario(str(ROOT / f"{name}.toml"))
    r = sc.load_robot()
    q0 = sc.initial_q(r)
    for v, o in sc.variants.items():
        out = {}
        for be in ("python", "core"):
            t0 = time.perf_counter()
            out[be] = simulate(r, sc.task, q0, sc.obstacles, o, backend=be)
            out[be + "_t"] = time.perf_counter() - t0
        qa, qb = out["python"].q, out["core"].q
        d = np.abs(qa - qb).max(axis=1)
        first = int(np.argmax(d > 1e-9)) if (d > 1e-9).any() else -1
        ma, mb = out["python"].mode, out["core"].mode
        total["python"] += out["python_t"]
        total["core"] += out["core_t"]
        print(
            f"{name:24s} {v:14s} steps {len(d) - 1:5d} max|q_py-q_core| {d.max():.1e} first>1e-9 at {first:5d}  modes-differ {int((ma != mb).sum()):4d}  t_py {out['python_t']:.2f}s t_core {out['core_t']:.2f}s",
            flush=True,
        )
print(f"total: python {total['python']:.2f} s, core {total['core']:.2f} s")
