r"""The one clearance measurement every method's record uses.

Whatever a method computes internally (pinavoid's screen, pink's barrier, mink's
collision limit), its :class:`~pinavoid.sweep.types.RunRecord` is measured here, the same
way for all: at configuration :math:`q` and time :math:`t`,

.. math::

    c(q, t) = \min_{l, k} d_{Coal}(C_l(q), O_k(t)), \qquad
    s(q) = \min_{(a, b) \in P} d_{Coal}(C_a(q), C_b(q)),

with :math:`C_l` the robot's link capsules (``robot.capsules``), :math:`O_k(t)` the
obstacles placed at their position at :math:`t`, and :math:`P` the self-collision pairs
pinavoid's :class:`~pinavoid.selfcollision.SelfCollisionScreen` checks by default (the
same pairs the solver avoids: adjacent, SRDF-disabled and at-q0-overlapping pairs
excluded). Both are exact signed distances (negative: penetration depth) [m]; the
screens' lower bounds only order the Coal calls (branch and bound), they never drop the
minimum.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..distance import DistanceScreen
from ..obstacles import Obstacle, ObstacleSet, as_obstacle_set
from ..robot import Robot
from ..selfcollision import SelfCollisionScreen

__all__ = ["Measure"]

#: One self-collision screen per robot object and thread: building one fits the base's
#: capsule around its mesh and selects the pairs (~0.1 s for the xArm7), once per worker is
#: enough. A screen's Coal objects are scratch space, hence one per thread.
_LOCAL = threading.local()


def _self_screen(robot: Robot) -> SelfCollisionScreen:
    screens = getattr(_LOCAL, "screens", None)
    if screens is None:
        screens = _LOCAL.screens = weakref.WeakKeyDictionary()
    screen = screens.get(robot)
    if screen is None:
        screen = screens[robot] = SelfCollisionScreen(robot)
    return screen


class Measure:
    """Exact obstacle and self clearance of one robot among one scene's obstacles.

    Built once per (robot, scene); each call costs forward kinematics and a few Coal calls.

    Args:
        robot: the robot (its ``capsules``).
        obstacles: the scene's obstacles (a list, one, or an ObstacleSet) with their motion.
        self_collision: measure the self clearance (``nan`` when off or when the robot
            has no self-collision pair).

    Attributes:
        n_self_pairs: number of self-collision pairs measured (0 when off).
    """

    def __init__(
        self,
        robot: Robot,
        obstacles: ObstacleSet | Sequence[Obstacle] | Obstacle | None,
        self_collision: bool = True,
    ):
        self.robot = robot
        self.obstacles = as_obstacle_set(obstacles)
        self._data = robot.model.createData()
        self._screen = DistanceScreen(robot, "capsule")
        screen = _self_screen(robot) if self_collision else None
        self._self = screen if screen is not None and screen.n_pairs else None
        self.n_self_pairs = self._self.n_pairs if self._self is not None else 0

    def _kinematics(self, q) -> None:
        model, data = self.robot.model, self._data
        # the distances need the joint placements only (data.oMi)
        pin.forwardKinematics(model, data, np.asarray(q, dtype=float))

    def _obstacle_distance(self, t: float) -> float:
        if len(self.obstacles) == 0 or self._screen.n_links == 0:
            return math.inf
        pair, _ = self._screen.closest(self._data, self.obstacles, float(t))
        return float(pair.distance)

    def _self_distance(self) -> float:
        if self._self is None:
            return math.nan
        return float(self._self.closest(self._data).distance)

    def clearance(self, q, t: float) -> float:
        """Smallest capsule-obstacle distance at ``q`` (shape (nq,)) and ``t`` [s], in [m].

        ``inf`` without obstacles; negative: penetration depth.
        """
        self._kinematics(q)
        return self._obstacle_distance(t)

    def self_clearance(self, q) -> float:
        """Smallest distance over the checked self-collision pairs at ``q`` [m] (``nan`` when off)."""
        self._kinematics(q)
        return self._self_distance()

    def __call__(self, q, t: float) -> tuple[float, float]:
        """``(clearance, self_clearance)`` at ``q`` (shape (nq,)) and ``t`` [s], both [m]."""
        self._kinematics(q)
        return self._obstacle_distance(t), self._self_distance()

    def series(
        self, q: np.ndarray, t: np.ndarray, obstacles: bool = True, self_collision: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """Both clearances along a recorded run.

        Args:
            q: configurations, shape (N, nq).
            t: their times, shape (N,) [s].
            obstacles: measure the obstacle clearance (else ``nan`` everywhere).
            self_collision: measure the self clearance (else ``nan`` everywhere).

        Returns:
            ``(clearance, self_clearance)``, shapes (N,) and (N,) [m].
        """
        q = np.asarray(q, dtype=float)
        n = len(t)
        c = np.full(n, math.nan)
        s = np.full(n, math.nan)
        for i in range(n):
            self._kinematics(q[i])
            if obstacles:
                c[i] = self._obstacle_distance(float(t[i]))
            if self_collision:
                s[i] = self._self_distance()
        return c, s
