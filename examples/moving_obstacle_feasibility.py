"""Why the paper's third scenario cannot be solved collision-free: a direct geometric check.

The obstacle of the paper's third scenario starts *inside* the closed loop formed by the
arm and the base-to-end-effector segment on the x axis (the arm encircles it), and its
lowest point stays above y = 0 (y >= 10 mm), so it can only leave the loop by passing
through a link. Staying collision-free therefore needs, at every instant, a configuration
with the end effector on its reference, no contact, and the obstacle still inside the
loop. This script scans the end effector's whole self-motion manifold (all q1, both
elbow branches of the remaining 2R) at each instant and reports when no such
configuration exists any more. It also prints how many of the sampled configurations
(q1, elbow branch) reach the end-effector point and how many of those touch no link:
reaching is never the problem; from 6.25 s thousands of configurations reach the point and
most of them are contact-free, but none keeps the obstacle inside the loop any more.

Run: ``python examples/moving_obstacle_feasibility.py``
"""

from __future__ import annotations

import argparse

import numpy as np

L = 0.2  # link length [m]
R_LINK = 0.005  # link capsule radius [m]
R_OBS = 0.04  # obstacle radius [m]


def _seg_dist(p, a, b):
    ab = b - a
    s = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + s * ab))


def _inside(p, poly):
    """Even-odd point-in-polygon test."""
    x, y = p
    inside = False
    n = len(poly)
    for i in range(n):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def best_enclosing_clearance(ee, obstacle, n_q1=3600):
    """Largest clearance over configurations that reach ``ee`` and keep the obstacle in the loop.

    Returns ``-inf`` when no configuration reaching ``ee`` encloses the obstacle.
    """
    best = -np.inf
    for q1 in np.linspace(-np.pi, np.pi, n_q1, endpoint=False):
        p1 = L * np.array([np.cos(q1), np.sin(q1)])
        d = ee - p1
        r = np.linalg.norm(d)
        if r > 2 * L or r < 1e-12:
            continue
        # the 2R from p1 to ee: the middle joint on either side of the chord
        h = np.sqrt(max(L * L - (r / 2) ** 2, 0.0))
        mid = p1 + d / 2
        perp = np.array([-d[1], d[0]]) / r
        for sign in (1.0, -1.0):
            p2 = mid + sign * h * perp
            pts = [np.zeros(2), p1, p2, ee]
            clear = min(_seg_dist(obstacle, pts[i], pts[i + 1]) for i in range(3)) - R_LINK - R_OBS
            if _inside(obstacle, pts):
                best = max(best, clear)
    return best


def reaching_configurations(ee, obstacle, n_q1=3600):
    """Reaching and contact-free counts among the ``2 * n_q1`` sampled configurations.

    The configurations are (q1, elbow branch of the remaining 2R); returns how many reach
    ``ee`` and how many of those touch no link (whether the obstacle is encircled or not).
    """
    reach = free = 0
    for q1 in np.linspace(-np.pi, np.pi, n_q1, endpoint=False):
        p1 = L * np.array([np.cos(q1), np.sin(q1)])
        d = ee - p1
        r = np.linalg.norm(d)
        if r > 2 * L or r < 1e-12:
            continue
        h = np.sqrt(max(L * L - (r / 2) ** 2, 0.0))
        mid, perp = p1 + d / 2, np.array([-d[1], d[0]]) / r
        for sign in (1.0, -1.0):
            pts = [np.zeros(2), p1, mid + sign * h * perp, ee]
            reach += 1
            clear = min(_seg_dist(obstacle, pts[i], pts[i + 1]) for i in range(3))
            free += bool(clear - R_LINK - R_OBS > 0)
    return reach, free


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, default=0.1, help="time step of the scan [s]")
    args = ap.parse_args(argv)
    ee0, v_ee = np.array([0.2, 0.0]), np.array([0.03, 0.0])
    c0, v_obs = np.array([0.085, 0.05]), np.array([0.045, 0.01])
    print(" t [s]   best clearance, obstacle encircled [mm]   reaching / contact-free of 7200")
    first_infeasible = None
    for t in np.arange(0.0, 7.0 + 1e-9, args.dt):
        ee = ee0 + v_ee * t
        best = best_enclosing_clearance(ee, c0 + v_obs * t)
        if best < 0 and first_infeasible is None:
            first_infeasible = t
        n_reach, n_free = reaching_configurations(ee, c0 + v_obs * t)
        clear = f"{best * 1e3:9.2f}" if np.isfinite(best) else "     none encircles the obstacle"
        print(f"{t:6.2f}   {clear:<32s}   {n_reach:5d} / {n_free:5d}")
    if first_infeasible is None:
        print("a collision-free configuration exists at every instant")
    else:
        print(
            f"from t = {first_infeasible:.2f} s on, every configuration on the end-effector "
            "reference touches the obstacle or lets it out through a link: contact is unavoidable"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
