r"""The link-frame distance screen (paper eqs. 1-7) with Coal as narrow phase.

For every link capsule (centre :math:`c`, unit axis :math:`u`, half length :math:`h`,
radius :math:`r`) and every obstacle (centre :math:`o`, bounding radius :math:`R`), the
obstacle is first expressed in the capsule's own frame (paper eq. 1):

.. math::

    o_L = R_{L}^\top (o - c) = (x, y, z), \qquad z \text{ along the link axis}.

The paper's slab test (eqs. 2-3), generalised to a 3-D capsule and an activation
distance :math:`w`, rejects the pair when

.. math::

    |z| > h + r + R + w \quad\text{or}\quad x^2 + y^2 > (r + R + w)^2 .

Both are necessary conditions for the surfaces to be within :math:`w` (the obstacle lies
in its bounding sphere and the link in its capsule), so the screen is conservative: it
never drops a pair that brute force finds within :math:`w`. Survivors go to Coal's exact
distance, which also gives the witness points and the normal. The witness point on the
link is the paper's mark point S.

For :func:`min_distance` (no activation distance) the screen becomes a branch and bound:
the exact point-to-segment lower bound
:math:`\sqrt{\max(|z|-h,0)^2 + x^2 + y^2} - r - R` orders the pairs, and Coal is called
in that order until the next bound exceeds the best distance found.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin

from .errors import InvalidInput
from .obstacles import Obstacle, ObstacleSet, as_obstacle_set
from .robot import Robot

__all__ = [
    "DistanceReport",
    "DistanceScreen",
    "PairDistance",
    "brute_force_distances",
    "distances",
    "min_distance",
]

GEOMETRY_MODES = ("capsule", "mesh")


class PairDistance(NamedTuple):
    """Exact distance between one link and one obstacle, with witness points.

    Attributes:
        distance: surface-to-surface distance [m]; negative (penetration depth) when
            they overlap.
        link: link name.
        link_index: index into ``robot.capsules``.
        joint_id: Pinocchio id of the joint that moves the link.
        obstacle_index: index of the obstacle in the list given.
        point_link: witness point on the link in the world, the mark point S, shape (3,) [m].
        point_link_local: the same point in the link's own frame, shape (3,) [m].
        point_obstacle: witness point on the obstacle in the world, shape (3,) [m].
        normal: unit vector in the world, from the obstacle towards the link: the
            direction in which S gains clearance, shape (3,).
        obstacle_velocity: the obstacle's velocity, shape (3,) [m/s].
    """

    distance: float
    link: str
    link_index: int
    joint_id: int
    obstacle_index: int
    point_link: np.ndarray
    point_link_local: np.ndarray
    point_obstacle: np.ndarray
    normal: np.ndarray
    obstacle_velocity: np.ndarray


class DistanceReport(NamedTuple):
    """All pairs found within the activation distance, closest first.

    Attributes:
        pairs: tuple of :class:`PairDistance`, sorted by distance.
        n_pairs: number of link-obstacle pairs considered (links x obstacles).
        n_screened_out: pairs the link-frame screen rejected without a Coal call.
        n_narrow_phase: Coal distance calls made.
        within: the activation distance used [m].
    """

    pairs: tuple[PairDistance, ...]
    n_pairs: int
    n_screened_out: int
    n_narrow_phase: int
    within: float

    @property
    def closest(self) -> PairDistance | None:
        """The closest pair, or ``None`` when no pair is within range."""
        return self.pairs[0] if self.pairs else None

    @property
    def min_distance(self) -> float:
        """The smallest distance found [m]; ``inf`` when none is within range."""
        return self.pairs[0].distance if self.pairs else math.inf


def _fallback_normal(axis: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to ``axis`` (used when the normal is undefined)."""
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    n = np.cross(axis, helper)
    return n / np.linalg.norm(n)


class DistanceScreen:
    """Reusable screen + narrow phase for one robot (holds Coal objects, no per-call setup).

    Args:
        robot: the robot.
        geometry: ``"capsule"`` (link capsules, default) or ``"mesh"`` (the links' real
            collision geometry; the capsules still do the screening, which stays
            conservative because each capsule contains its link's geometry).
    """

    def __init__(self, robot: Robot, geometry: str = "capsule"):
        if geometry not in GEOMETRY_MODES:
            raise InvalidInput(
                "geometry", f"expected one of {list(GEOMETRY_MODES)}, got {geometry!r}"
            )
        self.robot = robot
        self.geometry = geometry
        caps = robot.capsules
        self.n_links = len(caps)
        self.joint_ids = np.array([c.joint_id for c in caps], dtype=int)
        self.center_in_joint = np.array([c.center_in_joint for c in caps]).reshape(-1, 3)
        self.rot_in_joint = np.array([c.rotation_in_joint for c in caps]).reshape(-1, 3, 3)
        self.half = np.array([c.half_length for c in caps], dtype=float)
        self.radius = np.array([c.radius for c in caps], dtype=float)
        self._coal_caps = [coal.Capsule(c.radius, 2.0 * c.half_length) for c in caps]
        self._req = coal.DistanceRequest()
        self._res = coal.DistanceResult()
        self._res_spare = coal.DistanceResult()  # mesh mode: result of the closest geometry
        # Link frames are read once per distinct joint: ``H_joint[i] = oMi[joints[i]]``
        # (4x4), then every capsule frame is ``H_joint[slot] @ H_capsule_in_joint``.
        joints = sorted(set(self.joint_ids.tolist()))
        self._joints = joints
        self._slot = np.array([joints.index(j) for j in self.joint_ids.tolist()], dtype=int)
        H = np.tile(np.eye(4), (self.n_links, 1, 1))
        H[:, :3, :3] = self.rot_in_joint
        H[:, :3, 3] = self.center_in_joint
        self._H_capsule_in_joint = H
        # Coal placements, reused through setRotation/setTranslation (no per-call objects).
        self._T_link = coal.Transform3s()
        self._T_obstacle = coal.Transform3s()
        cm = robot.collision_model
        self._mesh_geoms = [
            [
                (cm.geometryObjects[g].geometry, cm.geometryObjects[g].placement)
                for g in c.geometry_ids
            ]
            for c in caps
        ]
        if geometry == "mesh":
            for c, g in zip(caps, self._mesh_geoms, strict=True):
                if not g:
                    raise InvalidInput(
                        "geometry", f"link {c.link!r} has no collision geometry for mesh mode"
                    )

    # ------------------------------------------------------------------ kinematics
    def link_frames(self, data: pin.Data) -> tuple[np.ndarray, np.ndarray]:
        r"""Capsule frames in the world from ``data.oMi`` (forward kinematics done).

        With :math:`H_{W J}` the joint placement and :math:`H_{J L}` the capsule's fixed
        placement in its joint frame (both 4x4 homogeneous), the capsule frame is
        :math:`H_{W L} = H_{W J} H_{J L}`, evaluated for all links in one stacked product.

        Returns:
            ``(centers, rotations)``, shapes (L, 3) and (L, 3, 3); rotation column 2 is
            the capsule axis.
        """
        oMi = data.oMi
        H_joint = np.array([oMi[j].homogeneous for j in self._joints])
        H_link = H_joint[self._slot] @ self._H_capsule_in_joint
        return H_link[:, :3, 3], H_link[:, :3, :3]

    @staticmethod
    def obstacle_in_link(
        centers: np.ndarray, rotations: np.ndarray, obstacle_centers: np.ndarray
    ) -> np.ndarray:
        """Obstacle centres in every capsule frame (paper eq. 1), shape (L, K, 3) [m]."""
        # row-vector form of R^T (o - c): (o - c)^T R, one stacked matmul over links
        return (obstacle_centers[None, :, :] - centers[:, None, :]) @ rotations

    def slab_mask(self, o_link: np.ndarray, bound_radii: np.ndarray, within: float) -> np.ndarray:
        """Paper eqs. 2-3 in 3-D: True where a pair may be within ``within``, shape (L, K)."""
        reach = self.radius[:, None] + bound_radii[None, :] + within
        axial_ok = np.abs(o_link[:, :, 2]) <= self.half[:, None] + reach
        xy = o_link[:, :, :2]
        radial_ok = np.einsum("lki,lki->lk", xy, xy) <= reach * reach
        return axial_ok & radial_ok

    def lower_bounds(self, o_link: np.ndarray, bound_radii: np.ndarray) -> np.ndarray:
        """Point-to-segment lower bound on every pair's distance, shape (L, K) [m]."""
        dz = np.maximum(np.abs(o_link[:, :, 2]) - self.half[:, None], 0.0)
        d_axis = np.sqrt(dz**2 + o_link[:, :, 0] ** 2 + o_link[:, :, 1] ** 2)
        return d_axis - self.radius[:, None] - bound_radii[None, :]

    # ------------------------------------------------------------------ narrow phase
    def _place(self, rot_link, center_link, obstacles: ObstacleSet, k: int, obstacle_center):
        """Set the reused Coal placements of the link capsule and of obstacle ``k``."""
        T_obs = self._T_obstacle
        T_obs.setRotation(obstacles.rotations[k])
        T_obs.setTranslation(obstacle_center)
        T_link = self._T_link
        T_link.setRotation(rot_link)
        T_link.setTranslation(center_link)
        return T_link, T_obs

    def _query(
        self,
        data: pin.Data,
        link_index: int,
        obstacles: ObstacleSet,
        k: int,
        center_link: np.ndarray,
        rot_link: np.ndarray,
        obstacle_center: np.ndarray,
    ) -> tuple[float, coal.DistanceResult]:
        """Coal's distance [m] and the ``DistanceResult`` holding its witness points.

        In mesh mode the link's geometries are queried in turn; two preallocated results
        are swapped so that the returned one belongs to the closest geometry (no copies).
        The result is valid until the next query.
        """
        T_link, T_obs = self._place(rot_link, center_link, obstacles, k, obstacle_center)
        geom_obs = obstacles.geometries[k]
        if self.geometry == "capsule":
            res = self._res
            res.clear()
            d = coal.distance(self._coal_caps[link_index], T_link, geom_obs, T_obs, self._req, res)
            return d, res
        best, spare = self._res, self._res_spare
        d = math.inf
        oMi = data.oMi[int(self.joint_ids[link_index])]
        for geom, placement in self._mesh_geoms[link_index]:
            M = oMi * placement
            T_link.setRotation(M.rotation)
            T_link.setTranslation(M.translation)
            spare.clear()
            di = coal.distance(geom, T_link, geom_obs, T_obs, self._req, spare)
            if di < d:
                d = di
                best, spare = spare, best
        return d, best

    def narrow_distance(
        self,
        data: pin.Data,
        link_index: int,
        obstacles: ObstacleSet,
        k: int,
        center_link: np.ndarray,
        rot_link: np.ndarray,
        obstacle_center: np.ndarray,
    ) -> float:
        """Coal's exact distance between link ``link_index`` and obstacle ``k`` [m], only.

        The same Coal query as :meth:`pair` (so the same value), without building the
        witness points, normal and :class:`PairDistance`.
        """
        return self._query(data, link_index, obstacles, k, center_link, rot_link, obstacle_center)[
            0
        ]

    def _record(
        self,
        data: pin.Data,
        link_index: int,
        k: int,
        d: float,
        res: coal.DistanceResult,
        rot_link: np.ndarray,
        obstacle_velocity: np.ndarray,
    ) -> PairDistance:
        """Build the :class:`PairDistance` of a query from its Coal result.

        The normal is Coal's (from the obstacle to the link); where Coal gives none, the
        direction between the witness points, and where those coincide, a unit vector
        perpendicular to the link axis (documented fallback).
        """
        p1 = np.array(res.getNearestPoint1())
        p2 = np.array(res.getNearestPoint2())
        nrm = -np.array(res.normal)
        nn = math.sqrt(float(nrm @ nrm))
        if not (nn > 1e-9 and math.isfinite(nn)):
            diff = p1 - p2
            nd = float(np.linalg.norm(diff))
            nrm = diff / nd if nd > 1e-9 else _fallback_normal(rot_link[:, 2])
        else:
            nrm = nrm / nn
        cap = self.robot.capsules[link_index]
        local = data.oMf[cap.frame_id].actInv(p1)
        return PairDistance(
            float(d),
            cap.link,
            link_index,
            cap.joint_id,
            k,
            p1,
            local,
            p2,
            nrm,
            np.array(obstacle_velocity, dtype=float),
        )

    def pair(
        self,
        data: pin.Data,
        link_index: int,
        obstacles: ObstacleSet,
        k: int,
        center_link: np.ndarray,
        rot_link: np.ndarray,
        obstacle_center: np.ndarray,
        obstacle_velocity: np.ndarray,
    ) -> PairDistance:
        """Exact Coal distance between link ``link_index`` and obstacle ``k``, with witnesses."""
        d, res = self._query(data, link_index, obstacles, k, center_link, rot_link, obstacle_center)
        return self._record(data, link_index, k, d, res, rot_link, obstacle_velocity)

    # ------------------------------------------------------------------ queries
    def _candidates(self, data: pin.Data, obstacles: ObstacleSet, t: float, within: float):
        """Link frames, obstacle positions and the pairs that survive the slab screen."""
        centers, rotations = self.link_frames(data)
        pos = obstacles.positions(t)
        o_link = self.obstacle_in_link(centers, rotations, pos)
        mask = self.slab_mask(o_link, obstacles.bounding_radii, within)
        li, ki = np.nonzero(mask)
        return centers, rotations, pos, li.tolist(), ki.tolist()

    def _winner(
        self,
        data,
        obstacles: ObstacleSet,
        t: float,
        link_index: int,
        k: int,
        centers,
        rotations,
        pos,
    ) -> PairDistance:
        """The full record of the pair that won a search (one more Coal query)."""
        return self.pair(
            data,
            link_index,
            obstacles,
            k,
            centers[link_index],
            rotations[link_index],
            pos[k],
            obstacles.velocities(t)[k],
        )

    def compute(
        self, data: pin.Data, obstacles: ObstacleSet, t: float, within: float
    ) -> DistanceReport:
        """All pairs within ``within`` [m] at the kinematic state in ``data``.

        ``data`` must hold forward kinematics and frame placements for the configuration
        (``pin.forwardKinematics`` + ``pin.updateFramePlacements``). One Coal query per
        pair that survives the screen; records are built only for pairs within range.
        """
        n_obs = len(obstacles)
        n_pairs = self.n_links * n_obs
        if n_pairs == 0:
            return DistanceReport((), 0, 0, 0, within)
        centers, rotations, pos, li, ki = self._candidates(data, obstacles, t, within)
        vel = obstacles.velocities(t)
        pairs = []
        for link_index, k in zip(li, ki, strict=True):
            R = rotations[link_index]
            d, res = self._query(data, link_index, obstacles, k, centers[link_index], R, pos[k])
            if d <= within:
                pairs.append(self._record(data, link_index, k, d, res, R, vel[k]))
        pairs.sort(key=lambda p: p.distance)
        return DistanceReport(tuple(pairs), n_pairs, n_pairs - len(li), len(li), within)

    def closest_within(
        self, data: pin.Data, obstacles: ObstacleSet, t: float, within: float
    ) -> PairDistance | None:
        """The closest pair within ``within`` [m], or ``None``: ``compute(...).closest``.

        Same screen and the same Coal queries as :meth:`compute`, but only the winner's
        :class:`PairDistance` is built (ties go to the first pair in link-major order,
        as after :meth:`compute`'s stable sort).
        """
        if self.n_links == 0 or len(obstacles) == 0:
            return None
        centers, rotations, pos, li, ki = self._candidates(data, obstacles, t, within)
        best_d, best = math.inf, -1
        for i, (link_index, k) in enumerate(zip(li, ki, strict=True)):
            d = self.narrow_distance(
                data, link_index, obstacles, k, centers[link_index], rotations[link_index], pos[k]
            )
            if d < best_d:
                best_d, best = d, i
        if best < 0 or not best_d <= within:
            return None
        return self._winner(data, obstacles, t, li[best], ki[best], centers, rotations, pos)

    def closest(
        self, data: pin.Data, obstacles: ObstacleSet, t: float
    ) -> tuple[PairDistance | None, int]:
        """The closest pair by branch and bound, and the number of Coal calls it took."""
        if self.n_links == 0 or len(obstacles) == 0:
            return None, 0
        centers, rotations = self.link_frames(data)
        pos = obstacles.positions(t)
        o_link = self.obstacle_in_link(centers, rotations, pos)
        flat = self.lower_bounds(o_link, obstacles.bounding_radii).reshape(-1)
        n_obs = len(obstacles)

        def exact(idx: int) -> float:
            link_index, k = divmod(idx, n_obs)
            return self.narrow_distance(
                data, link_index, obstacles, k, centers[link_index], rotations[link_index], pos[k]
            )

        # The pair with the smallest bound is called first; its distance d0 bounds the
        # answer, so only pairs with lb <= d0 can win: sort those alone (not all L x K).
        first = int(np.argmin(flat))
        best_d, best = exact(first), first
        calls = 1
        cand = np.flatnonzero(flat <= best_d)
        order = cand[np.argsort(flat[cand])].tolist()
        for idx, bound in zip(order, flat[order].tolist(), strict=True):
            if bound > best_d:
                break
            if idx == first:
                continue
            d = exact(idx)
            calls += 1
            if d < best_d:
                best_d, best = d, idx
        link_index, k = divmod(best, n_obs)
        return self._winner(data, obstacles, t, link_index, k, centers, rotations, pos), calls


def _prepare(robot: Robot, q, obstacles, t: float):
    q = robot.check_q(q)
    obs = as_obstacle_set(obstacles)
    try:
        t = float(t)
    except (TypeError, ValueError) as exc:
        raise InvalidInput("t", f"expected a time in seconds, got {t!r}") from exc
    if not math.isfinite(t):
        raise InvalidInput("t", f"must be finite, got {t}")
    data = robot.data
    pin.forwardKinematics(robot.model, data, q)
    pin.updateFramePlacements(robot.model, data)
    return data, obs, t


def distances(
    robot: Robot,
    q,
    obstacles: ObstacleSet | Sequence[Obstacle] | Obstacle | None,
    t: float = 0.0,
    within: float = 0.05,
    geometry: str = "capsule",
) -> DistanceReport:
    """Every link-obstacle pair within ``within`` [m] at configuration ``q`` and time ``t``.

    Args:
        robot: the robot.
        q: configuration, shape (nq,).
        obstacles: obstacles (a list, one obstacle, or an :class:`ObstacleSet`).
        t: time [s] at which moving obstacles are placed.
        within: activation distance [m], >= 0 (``inf`` for every pair).
        geometry: ``"capsule"`` or ``"mesh"`` (see :class:`DistanceScreen`).

    Returns:
        A :class:`DistanceReport`, closest pair first, with the screen's counts.
    """
    within = float(within)
    if not (within >= 0) or math.isnan(within):
        raise InvalidInput("within", f"must be >= 0, got {within}")
    data, obs, t = _prepare(robot, q, obstacles, t)
    return DistanceScreen(robot, geometry).compute(data, obs, t, within)


def min_distance(
    robot: Robot,
    q,
    obstacles: ObstacleSet | Sequence[Obstacle] | Obstacle | None,
    t: float = 0.0,
    geometry: str = "capsule",
) -> PairDistance | None:
    """The closest link-obstacle pair at ``q`` and ``t`` (``None`` without obstacles).

    Exact: the screen's lower bounds only decide the order of Coal calls and when to stop.
    """
    data, obs, t = _prepare(robot, q, obstacles, t)
    return DistanceScreen(robot, geometry).closest(data, obs, t)[0]


def brute_force_distances(
    robot: Robot,
    q,
    obstacles: ObstacleSet | Sequence[Obstacle] | Obstacle | None,
    t: float = 0.0,
    geometry: str = "capsule",
) -> np.ndarray:
    """Reference: Coal distance of every link-obstacle pair, no screening, shape (L, K) [m].

    Geometry is placed through Pinocchio's own ``updateGeometryPlacements`` (capsule mode:
    a geometry model of the link capsules built here), independently of the screen's
    vectorised frames.
    """
    data, obs, t = _prepare(robot, q, obstacles, t)
    n_links = len(robot.capsules)
    out = np.full((n_links, len(obs)), math.inf)
    if geometry == "capsule":
        gm = pin.GeometryModel()
        for cap in robot.capsules:
            R = cap.rotation_in_joint
            gm.addGeometryObject(
                pin.GeometryObject(
                    f"{cap.link}_capsule",
                    cap.joint_id,
                    pin.SE3(R, cap.center_in_joint),
                    coal.Capsule(cap.radius, 2 * cap.half_length),
                )
            )
        groups = [[i] for i in range(n_links)]
    elif geometry == "mesh":
        gm = robot.collision_model
        groups = [list(c.geometry_ids) for c in robot.capsules]
    else:
        raise InvalidInput("geometry", f"expected one of {list(GEOMETRY_MODES)}, got {geometry!r}")
    gd = gm.createData()
    pin.updateGeometryPlacements(robot.model, data, gm, gd)
    pos = obs.positions(t)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    for li, gids in enumerate(groups):
        for k in range(len(obs)):
            T_obs = coal.Transform3s(obs.rotations[k], pos[k])
            for g in gids:
                M = gd.oMg[g]
                res.clear()
                d = coal.distance(
                    gm.geometryObjects[g].geometry,
                    coal.Transform3s(M.rotation, M.translation),
                    obs.geometries[k],
                    T_obs,
                    req,
                    res,
                )
                out[li, k] = min(out[li, k], d)
    return out
