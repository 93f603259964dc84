"""pink+barrier with a new state per call vs the same state every call, one context.

pink's Barrier caches its distances and Jacobian keyed on q alone. `python benchmarks/pink_barrier_cache.py`
"""

from pinavoid.bench import arm_trajectory, interleaved
from pinavoid.bench.peer_pink import PinkPeer
from pinavoid.robot import load_robot

p = load_robot("panda")
tr = arm_trajectory(p)
moving, fixed = PinkPeer(p, tr, True, "quadprog"), PinkPeer(p, tr, True, "quadprog")
st = interleaved({"new state per call": moving, "same state every call": lambda k: fixed(0)}, 1000)
for n, s in st.items():
    print(f"{n:24s} median {s['median_us']:8.1f} µs  p95 {s['p95_us']:8.1f}")
