"""Robot models: URDF or example-robot-data into Pinocchio, and one capsule per moving link.

A :class:`Robot` holds the Pinocchio kinematic model, its collision and visual geometry
models, the end-effector frame and one :class:`LinkCapsule` per moving link. The capsules
are what the distance screen and the solver see of the arm: taken as they are from the
URDF when a link's collision geometry is a single cylinder, capsule or sphere, otherwise
fitted around all of the link's collision geometry (meshes, boxes, ...), so that the
capsule always contains the link's real collision geometry.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from ._validate import finite_vector, positive
from .errors import ConfigurationError, FrameNotFound, InvalidInput, RobotNotFound, URDFError

__all__ = [
    "KNOWN_ARMS",
    "LinkCapsule",
    "Robot",
    "fit_capsule",
    "known_robots",
    "load_robot",
    "shipped_robots",
]


@dataclass(frozen=True)
class ArmDefaults:
    """Defaults applied when an example-robot-data robot is loaded by name.

    Attributes:
        ee_frame: end-effector frame name.
        locked_joints: joints locked at the reference configuration (grippers).
    """

    ee_frame: str
    locked_joints: tuple[str, ...] = ()


#: Defaults for the arms people use most; any other example-robot-data name loads too,
#: with the model's last body frame as end effector and nothing locked.
KNOWN_ARMS: dict[str, ArmDefaults] = {
    "planar_3r": ArmDefaults("ee"),
    "panda": ArmDefaults("panda_hand_tcp", ("panda_finger_joint1", "panda_finger_joint2")),
    "xarm7": ArmDefaults("link_eef"),
    "talos_arm": ArmDefaults("gripper_left_base_link", ("gripper_left_joint",)),
    "ur3": ArmDefaults("tool0"),
    "ur5": ArmDefaults("tool0"),
    "ur10": ArmDefaults("tool0"),
    "kinova": ArmDefaults("EE"),
    "z1": ArmDefaults("gripperStator"),
}


@dataclass(frozen=True)
class LinkCapsule:
    r"""The capsule that stands for one moving link.

    The capsule is the set of points within ``radius`` of the segment
    :math:`\{c + s\,u : |s| \le h\}` where the centre :math:`c` and unit axis :math:`u`
    are fixed in the frame of the link's parent joint.

    Attributes:
        link: link (body frame) name.
        frame_id: Pinocchio frame id of the link's body frame.
        joint_id: Pinocchio id of the joint that moves the link.
        center_in_joint: capsule centre in the parent joint frame, shape (3,) [m].
        axis_in_joint: unit capsule axis in the parent joint frame, shape (3,).
        half_length: half length of the axis segment, :math:`h` [m] (0 for a sphere).
        radius: capsule radius [m].
        origin: where it came from: ``"urdf-cylinder"``, ``"urdf-capsule"``,
            ``"urdf-sphere"``, ``"fitted"`` or ``"user"``.
        geometry_ids: indices in the collision model of the link's real geometry.
    """

    link: str
    frame_id: int
    joint_id: int
    center_in_joint: np.ndarray
    axis_in_joint: np.ndarray
    half_length: float
    radius: float
    origin: str
    geometry_ids: tuple[int, ...] = ()

    @property
    def rotation_in_joint(self) -> np.ndarray:
        """Rotation whose z column is the capsule axis, shape (3, 3)."""
        return _frame_from_axis(self.axis_in_joint)

    def endpoints_in_joint(self) -> tuple[np.ndarray, np.ndarray]:
        """The axis segment's two ends in the parent joint frame [m]."""
        d = self.half_length * self.axis_in_joint
        return self.center_in_joint - d, self.center_in_joint + d


def _frame_from_axis(axis: np.ndarray) -> np.ndarray:
    """A rotation matrix whose third column is ``axis`` (unit)."""
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def fit_capsule(
    points: np.ndarray, point_radii: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, float, float]:
    r"""Fit a capsule that contains every ball :math:`B(p_i, \rho_i)`.

    For each candidate axis (the principal axis of the points and the three coordinate
    axes) the tightest capsule along it is exact: radius
    :math:`r = \max_i (\rho^\perp_i + \rho_i)` and segment ends
    :math:`t_{max} = \max_i\, t_i - \sqrt{(r-\rho_i)^2 - (\rho^\perp_i)^2}` (and
    symmetrically :math:`t_{min}`), :math:`t_i` the axial and :math:`\rho^\perp_i` the
    radial coordinate. The candidate of least volume wins.

    Args:
        points: shape (N, 3) [m].
        point_radii: shape (N,), radius of the ball at each point [m]; zeros if omitted.

    Returns:
        ``(center, axis, half_length, radius)``.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    rho = np.zeros(len(pts)) if point_radii is None else np.asarray(point_radii, dtype=float)
    if len(pts) == 0:
        raise InvalidInput("points", "cannot fit a capsule to no points")
    mean = pts.mean(axis=0)
    candidates = [np.eye(3)[i] for i in range(3)]
    if len(pts) >= 2:
        _, _, vt = np.linalg.svd(pts - mean, full_matrices=False)
        candidates.insert(0, vt[0])
    best = None
    for axis in candidates:
        axis = axis / np.linalg.norm(axis)
        basis = _frame_from_axis(axis)[:, :2]
        flat = (pts - mean) @ basis
        # Place the axis line at the centre of the smallest circle around the projected
        # balls (Badoiu-Clarkson iterations); the radius below is exact for that line.
        centre2 = flat.mean(axis=0)
        for k in range(1, 200):
            far = int(np.argmax(np.linalg.norm(flat - centre2, axis=1) + rho))
            centre2 = centre2 + (flat[far] - centre2) / (k + 1)
        origin = mean + basis @ centre2
        rel = pts - origin
        t = rel @ axis
        perp = np.linalg.norm(rel - np.outer(t, axis), axis=1)
        radius = float(np.max(perp + rho))
        slack = np.sqrt(np.maximum((radius - rho) ** 2 - perp**2, 0.0))
        t_max = float(np.max(t - slack))
        t_min = float(np.min(t + slack))
        if t_max < t_min:  # all balls fit in one sphere around the axis point
            t_mid = 0.5 * (t_max + t_min)
            t_max = t_min = t_mid
        half = 0.5 * (t_max - t_min)
        volume = math.pi * radius**2 * 2 * half + 4.0 / 3.0 * math.pi * radius**3
        if best is None or volume < best[0] - 1e-15:
            center = origin + 0.5 * (t_max + t_min) * axis
            best = (volume, center, axis, half, radius)
    assert best is not None
    return best[1], best[2], best[3], best[4]


def _geometry_balls(geom: Any, placement: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
    """Points and ball radii whose union's hull contains a Coal geometry, in the placement's frame."""
    R, p = placement.rotation, placement.translation
    if isinstance(geom, coal.Sphere):
        return p.reshape(1, 3), np.array([geom.radius])
    if isinstance(geom, coal.Capsule):
        ends = np.array([[0, 0, -geom.halfLength], [0, 0, geom.halfLength]])
        return ends @ R.T + p, np.full(2, geom.radius)
    if isinstance(geom, coal.Cylinder):
        # circumscribed 32-gons on both rims contain the rims exactly
        k = 32
        r = geom.radius / math.cos(math.pi / k)
        ang = np.arange(k) * 2 * math.pi / k
        ring = np.column_stack([r * np.cos(ang), r * np.sin(ang)])
        pts = np.vstack(
            [
                np.column_stack([ring, np.full(k, -geom.halfLength)]),
                np.column_stack([ring, np.full(k, geom.halfLength)]),
            ]
        )
        return pts @ R.T + p, np.zeros(len(pts))
    if isinstance(geom, coal.Box):
        hs = np.asarray(geom.halfSide)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return (corners * hs) @ R.T + p, np.zeros(8)
    verts = None
    if hasattr(geom, "vertices") and callable(geom.vertices):
        try:
            verts = np.asarray(geom.vertices(), dtype=float).reshape(-1, 3)
        except Exception:
            verts = None
    if verts is None or len(verts) == 0:
        geom.computeLocalAABB()
        lo, hi = np.asarray(geom.aabb_local.min_), np.asarray(geom.aabb_local.max_)
        verts = np.array(
            [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
        )
    return verts @ R.T + p, np.zeros(len(verts))


def _primitive_capsule(
    geom: Any, placement: pin.SE3
) -> tuple[np.ndarray, np.ndarray, float, float, str] | None:
    """Exact capsule of a single cylinder, capsule or sphere, in the placement's frame."""
    z = placement.rotation[:, 2].copy()
    if isinstance(geom, coal.Cylinder):
        return (
            placement.translation.copy(),
            z,
            float(geom.halfLength),
            float(geom.radius),
            "urdf-cylinder",
        )
    if isinstance(geom, coal.Capsule):
        return (
            placement.translation.copy(),
            z,
            float(geom.halfLength),
            float(geom.radius),
            "urdf-capsule",
        )
    if isinstance(geom, coal.Sphere):
        return (
            placement.translation.copy(),
            np.array([0.0, 0.0, 1.0]),
            0.0,
            float(geom.radius),
            "urdf-sphere",
        )
    return None


CapsuleOverride = tuple[Sequence[float], Sequence[float], float]


class Robot:
    """A Pinocchio model with its geometry, end-effector frame and link capsules.

    Build one with :func:`load_robot` or, from models you already have, with
    :meth:`Robot.from_models`.

    Attributes:
        name: a label (robot name or URDF stem).
        model: the Pinocchio kinematic model.
        collision_model: Pinocchio collision geometry model.
        visual_model: Pinocchio visual geometry model.
        ee_frame: end-effector frame name.
        ee_frame_id: its Pinocchio frame id.
        capsules: one capsule per moving link, tuple of :class:`LinkCapsule`.
        q0: reference configuration, shape (nq,).
        source: where the model came from (path or name).
        spec: the :func:`load_robot` arguments that rebuild this robot (``None`` when
            built from models), stored in run files so a run can be replayed.
    """

    spec: dict | None = None

    def __init__(
        self,
        model: pin.Model,
        collision_model: pin.GeometryModel | None = None,
        visual_model: pin.GeometryModel | None = None,
        ee_frame: str | None = None,
        capsules: Mapping[str, CapsuleOverride | None] | None = None,
        q0: Any = None,
        name: str | None = None,
        source: str | None = None,
    ):
        if model.nv == 0:
            raise URDFError(source or name or "<model>", "the model has no movable joint")
        if model.nq != model.nv:
            raise InvalidInput(
                "model",
                "only joints with nq == nv (revolute, prismatic, fixed) are supported; "
                f"got nq={model.nq}, nv={model.nv}",
            )
        self.model = model
        self.collision_model = (
            collision_model if collision_model is not None else pin.GeometryModel()
        )
        self.visual_model = visual_model if visual_model is not None else pin.GeometryModel()
        self.name = name or model.name or "robot"
        self.source = source or self.name
        self.data = model.createData()
        if ee_frame is None:
            body_frames = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
            ee_frame = body_frames[-1] if body_frames else model.frames[len(model.frames) - 1].name
        self.ee_frame = ee_frame
        self.ee_frame_id = self.frame_id(ee_frame)
        if q0 is None:
            q0 = pin.neutral(model)
        self.q0 = self.check_q(q0, "q0")
        self.capsules: tuple[LinkCapsule, ...] = self._build_capsules(capsules or {})

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_models(
        cls,
        model: pin.Model,
        collision_model: pin.GeometryModel | None = None,
        visual_model: pin.GeometryModel | None = None,
        ee_frame: str | None = None,
        capsules: Mapping[str, CapsuleOverride | None] | None = None,
        q0: Any = None,
        name: str | None = None,
    ) -> Robot:
        """Wrap models you already have.

        Args:
            model: Pinocchio model.
            collision_model: its collision geometry (used to derive link capsules).
            visual_model: its visual geometry (used only for display).
            ee_frame: end-effector frame; the model's last body frame if omitted.
            capsules: per-link overrides ``{link: (p0, p1, radius)}`` with the segment
                ends in the link frame [m], or ``{link: None}`` to drop a link.
            q0: reference configuration, shape (nq,).
            name: a label.
        """
        return cls(model, collision_model, visual_model, ee_frame, capsules, q0, name)

    def _build_capsules(
        self, overrides: Mapping[str, CapsuleOverride | None]
    ) -> tuple[LinkCapsule, ...]:
        model = self.model
        by_frame: dict[int, list[int]] = {}
        for gid, geom in enumerate(self.collision_model.geometryObjects):
            if geom.parentJoint == 0:
                continue  # fixed to the world: cannot be moved away from anything
            by_frame.setdefault(int(geom.parentFrame), []).append(gid)
        link_names = {model.frames[fid].name for fid in by_frame}
        for name in overrides:
            if name not in link_names and not model.existFrame(name):
                raise FrameNotFound(name, sorted(link_names), what="link")
        caps: list[LinkCapsule] = []
        for fid, gids in by_frame.items():
            frame = model.frames[fid]
            if frame.name in overrides:
                continue
            joint_id = int(frame.parentJoint)
            if len(gids) == 1:
                g = self.collision_model.geometryObjects[gids[0]]
                prim = _primitive_capsule(g.geometry, g.placement)
                if prim is not None:
                    c, u, h, r, origin = prim
                    caps.append(
                        LinkCapsule(frame.name, fid, joint_id, c, u, h, r, origin, tuple(gids))
                    )
                    continue
            pts, radii = [], []
            for gid in gids:
                g = self.collision_model.geometryObjects[gid]
                p, rho = _geometry_balls(g.geometry, g.placement)
                pts.append(p)
                radii.append(rho)
            c, u, h, r = fit_capsule(np.vstack(pts), np.concatenate(radii))
            caps.append(LinkCapsule(frame.name, fid, joint_id, c, u, h, r, "fitted", tuple(gids)))
        for name, spec in overrides.items():
            if spec is None:
                continue
            fid = model.getFrameId(name)
            frame = model.frames[fid]
            try:
                p0, p1, radius = spec
            except (TypeError, ValueError) as exc:
                raise InvalidInput(f"capsules[{name!r}]", "expected (p0, p1, radius)") from exc
            p0 = finite_vector(f"capsules[{name!r}].p0", p0, 3)
            p1 = finite_vector(f"capsules[{name!r}].p1", p1, 3)
            radius = positive(f"capsules[{name!r}].radius", radius)
            if frame.parentJoint == 0:
                raise InvalidInput(f"capsules[{name!r}]", "link is fixed to the world")
            # link frame -> parent joint frame
            a = frame.placement.act(p0)
            b = frame.placement.act(p1)
            center = 0.5 * (a + b)
            length = float(np.linalg.norm(b - a))
            axis = (b - a) / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
            gids = tuple(by_frame.get(fid, ()))
            caps.append(
                LinkCapsule(
                    name,
                    fid,
                    int(frame.parentJoint),
                    center,
                    axis,
                    0.5 * length,
                    radius,
                    "user",
                    gids,
                )
            )
        # keep the kinematic order of the chain (by joint, then frame id)
        caps.sort(key=lambda c: (c.joint_id, c.frame_id))
        return tuple(caps)

    # ----------------------------------------------------------------- queries
    @property
    def nq(self) -> int:
        """Configuration size."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Number of joint velocities (degrees of freedom)."""
        return self.model.nv

    @property
    def frame_names(self) -> list[str]:
        """All frame names of the model."""
        return [f.name for f in self.model.frames]

    @property
    def link_names(self) -> list[str]:
        """Names of the links that have a capsule."""
        return [c.link for c in self.capsules]

    def frame_id(self, name: str) -> int:
        """Pinocchio id of frame ``name``.

        Raises:
            FrameNotFound: no such frame; the message lists the frames.
        """
        if not isinstance(name, str) or not self.model.existFrame(name):
            raise FrameNotFound(str(name), self.frame_names)
        return int(self.model.getFrameId(name))

    def check_q(self, q: Any, name: str = "q") -> np.ndarray:
        """Validate a configuration: a finite vector of size ``nq``.

        Raises:
            ConfigurationError: wrong size or not finite.
        """
        try:
            arr = np.array(q, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(name, f"expected {self.nq} numbers, got {q!r}") from exc
        if arr.ndim > 1:
            raise ConfigurationError(name, f"expected a 1-D vector, got shape {arr.shape}")
        arr = arr.reshape(-1)
        if arr.size != self.nq:
            raise ConfigurationError(
                name, f"expected {self.nq} entries for {self.name}, got {arr.size}"
            )
        if not np.all(np.isfinite(arr)):
            raise ConfigurationError(name, f"must be finite, got {arr.tolist()}")
        return arr

    def frame_placement(self, q: Any, frame: str | None = None) -> pin.SE3:
        """Placement of ``frame`` (default: end effector) in the world at ``q``."""
        q = self.check_q(q)
        fid = self.ee_frame_id if frame is None else self.frame_id(frame)
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, fid).copy()

    def ee_position(self, q: Any) -> np.ndarray:
        """End-effector position in the world, shape (3,) [m]."""
        return self.frame_placement(q).translation.copy()

    def frame_jacobian(
        self,
        q: Any,
        frame: str | None = None,
        reference: pin.ReferenceFrame = pin.LOCAL_WORLD_ALIGNED,
    ) -> np.ndarray:
        """Frame Jacobian, shape (6, nv), rows (linear, angular), default ``LOCAL_WORLD_ALIGNED``."""
        q = self.check_q(q)
        fid = self.ee_frame_id if frame is None else self.frame_id(frame)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, fid, reference).copy()

    def capsule_segments(self, q: Any) -> np.ndarray:
        """World segment ends of every capsule, shape (L, 2, 3) [m]."""
        q = self.check_q(q)
        pin.forwardKinematics(self.model, self.data, q)
        out = np.empty((len(self.capsules), 2, 3))
        for i, cap in enumerate(self.capsules):
            oMi = self.data.oMi[cap.joint_id]
            a, b = cap.endpoints_in_joint()
            out[i, 0] = oMi.act(a)
            out[i, 1] = oMi.act(b)
        return out

    @property
    def velocity_limits(self) -> np.ndarray:
        """URDF joint velocity limits, shape (nv,) [rad/s or m/s]; inf where none is given."""
        v = np.asarray(self.model.velocityLimit, dtype=float).copy()
        v[~(v > 0)] = np.inf
        return v

    @property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """URDF joint position limits (lower, upper), each shape (nq,)."""
        return (
            np.asarray(self.model.lowerPositionLimit, dtype=float).copy(),
            np.asarray(self.model.upperPositionLimit, dtype=float).copy(),
        )

    def describe(self) -> str:
        """A human-readable summary (what ``pinavoid info`` prints)."""
        lines = [
            f"robot        {self.name}",
            f"source       {self.source}",
            f"nq / nv      {self.nq} / {self.nv}",
            f"joints       {', '.join(self.model.names[1:])}",
            f"end effector {self.ee_frame} (frame {self.ee_frame_id})",
            f"q0           {np.array2string(self.q0, precision=4)}",
            f"ee at q0     {np.array2string(self.ee_position(self.q0), precision=4)} m",
            f"capsules     {len(self.capsules)}",
        ]
        for c in self.capsules:
            lines.append(
                f"  {c.link:<28s} joint {self.model.names[c.joint_id]:<22s} "
                f"radius {c.radius * 1e3:7.2f} mm  length {2 * c.half_length * 1e3:7.2f} mm  ({c.origin})"
            )
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, nv={self.nv}, ee_frame={self.ee_frame!r}, capsules={len(self.capsules)})"


# ---------------------------------------------------------------------- loading


def _robots_dir() -> Path:
    """Folder of the shipped URDFs: package data when installed, the repo's robots/ otherwise."""
    here = Path(__file__).resolve().parent
    for cand in (here / "_robots", here.parent.parent / "robots"):
        if cand.is_dir():
            return cand
    raise RobotNotFound("<shipped robots>", [])


def shipped_robots() -> dict[str, Path]:
    """Robots shipped with pinavoid: name -> URDF path."""
    return {p.stem: p for p in sorted(_robots_dir().glob("*.urdf"))}


def known_robots() -> list[str]:
    """Every name :func:`load_robot` accepts: shipped robots then example-robot-data's."""
    names = list(shipped_robots())
    try:
        import example_robot_data as erd

        names += sorted(erd.ROBOTS)
    except ImportError:  # pragma: no cover - it is a dependency
        pass
    return names


def _check_urdf_xml(path: Path) -> None:
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise URDFError(str(path), f"cannot be read ({exc.strerror or exc})") from exc
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line, col = exc.position
        raise URDFError(str(path), f"malformed XML at line {line}, column {col}: {exc}") from exc
    if root.tag != "robot":
        raise URDFError(str(path), f"root element is <{root.tag}>, expected <robot>")
    _check_urdf_values(path, root)


def _numbers(text: str | None) -> list[float] | None:
    try:
        return [float(v) for v in (text or "").split()]
    except ValueError:
        return None  # left to the URDF parser, whose message names the element


def _check_urdf_values(path: Path, root: ET.Element) -> None:
    """Reject what urdfdom accepts but pinavoid cannot use: zero joint axes, negative sizes."""
    for joint in root.iter("joint"):
        axis = joint.find("axis")
        if joint.get("type") in ("revolute", "continuous", "prismatic") and axis is not None:
            xyz = _numbers(axis.get("xyz"))
            if xyz is not None and len(xyz) == 3 and not np.linalg.norm(xyz) > 0:
                raise URDFError(
                    str(path),
                    f"joint {joint.get('name')!r}: axis must be finite and non-zero, got {xyz}",
                )
    for link in root.iter("link"):
        for geom in link.iter("geometry"):
            for shape in geom:
                for attr in ("radius", "length", "size"):
                    vals = _numbers(shape.get(attr))
                    if vals and any(v < 0 for v in vals):
                        raise URDFError(
                            str(path),
                            f"link {link.get('name')!r}: <{shape.tag} {attr}=...> must be >= 0, "
                            f"got {shape.get(attr)!r}",
                        )


class _CapturedStderr:
    """Capture what C++ code (urdfdom) prints on file descriptor 2, to put it in the error."""

    def __enter__(self):
        self.text = ""
        try:
            sys.stderr.flush()
            self._saved = os.dup(2)
            self._tmp = tempfile.TemporaryFile()
            os.dup2(self._tmp.fileno(), 2)
        except (OSError, ValueError, AttributeError):
            self._saved = None
        return self

    def __exit__(self, *exc):
        if self._saved is None:
            return False
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._tmp.seek(0)
        self.text = self._tmp.read().decode("utf-8", "replace")
        self._tmp.close()
        return False

    def first_error(self) -> str:
        """The parser's first error message, without its source-code location."""
        for line in self.text.splitlines():
            line = line.strip()
            if line.startswith("Error:"):
                return line[len("Error:") :].strip()
        return ""


def _parse_urdf(path: Path, call, failed: str):
    """Run a Pinocchio URDF call, turning a failure or a reported error into a URDFError.

    urdfdom prints its errors on stderr and drops some invalid elements (an empty
    ``<geometry>``, ...) without failing; a dropped collision element would leave a link
    unprotected, so a reported error fails too.
    """
    with _CapturedStderr() as err:
        try:
            out, failure = call(), None
        except Exception as exc:
            out, failure = None, exc
    reported = err.first_error()
    if failure is not None:
        detail = reported or " ".join(str(failure).split())
        raise URDFError(str(path), failed.format(detail=detail)) from failure
    if reported:
        raise URDFError(str(path), f"the URDF parser reported: {reported}")
    return out


def _build_from_urdf(path: Path, package_dirs: Sequence[str] | None):
    _check_urdf_xml(path)
    dirs = [str(d) for d in (package_dirs or [])]
    dirs.append(str(path.parent))
    model = _parse_urdf(
        path, lambda: pin.buildModelFromUrdf(str(path)), "Pinocchio could not parse it: {detail}"
    )
    geoms = []
    for kind, label in (
        (pin.GeometryType.COLLISION, "collision"),
        (pin.GeometryType.VISUAL, "visual"),
    ):
        geoms.append(
            _parse_urdf(
                path,
                lambda kind=kind: pin.buildGeomFromUrdf(model, str(path), kind, package_dirs=dirs),
                f"its {label} geometry could not be loaded ({{detail}}); "
                f"mesh paths are resolved through package_dirs={dirs}",
            )
        )
    return model, geoms[0], geoms[1]


def _lock(model, collision, visual, q_ref, locked: Sequence[str]):
    if not locked:
        return model, collision, visual, q_ref
    ids = []
    for name in locked:
        if not model.existJointName(name):
            raise FrameNotFound(name, list(model.names[1:]), what="joint")
        ids.append(model.getJointId(name))
    reduced, (rc, rv) = pin.buildReducedModel(model, [collision, visual], ids, q_ref)
    kept = [j for j in range(1, model.njoints) if j not in ids]
    q_red = np.concatenate([q_ref[model.idx_qs[j] : model.idx_qs[j] + model.nqs[j]] for j in kept])
    return reduced, rc, rv, q_red


def load_robot(
    source: str | os.PathLike,
    ee_frame: str | None = None,
    package_dirs: Sequence[str | os.PathLike] | None = None,
    capsules: Mapping[str, CapsuleOverride | None] | None = None,
    locked_joints: Sequence[str] | None = None,
) -> Robot:
    """Load a robot from a URDF path, a shipped name or an example-robot-data name.

    Args:
        source: a URDF file path; ``"planar_3r"`` (the paper's arm, shipped); or an
            example-robot-data name such as ``"panda"``, ``"xarm7"``, ``"talos_arm"``.
        ee_frame: end-effector frame; by default the arm's usual tool frame for known
            arms (:data:`KNOWN_ARMS`), else the model's last body frame.
        package_dirs: folders in which ``package://`` mesh URIs are resolved; the URDF's
            own folder is always searched.
        capsules: per-link capsule overrides, see :meth:`Robot.from_models`.
        locked_joints: joints to lock at the reference configuration; by default the
            grippers of known arms (:data:`KNOWN_ARMS`).

    Raises:
        RobotNotFound: ``source`` is neither a file nor a known name.
        URDFError: the URDF is missing, unreadable, malformed or has no movable joint.
        FrameNotFound: ``ee_frame`` or a locked joint is not in the model.
    """
    text = os.fspath(source)
    if text.startswith("example-robot-data:"):
        text = text.split(":", 1)[1]
    shipped = shipped_robots()
    path = None
    name = text
    defaults = KNOWN_ARMS.get(text)
    if text in shipped:
        path = shipped[text]
    elif os.path.sep in text or text.lower().endswith((".urdf", ".xml")) or os.path.exists(text):
        path = Path(text)
        name = path.stem
        if not path.is_file():
            raise URDFError(text, "no such file")
    if path is not None:
        model, collision, visual = _build_from_urdf(
            path, [os.fspath(d) for d in package_dirs or []]
        )
        q_ref = pin.neutral(model)
        src = str(path)
    else:
        import example_robot_data as erd

        if text not in erd.ROBOTS:
            raise RobotNotFound(text, known_robots())
        try:
            r = erd.load(text)
        except Exception as exc:
            raise URDFError(text, f"example-robot-data could not load it: {exc}") from exc
        model, collision, visual = r.model, r.collision_model, r.visual_model
        q_ref = np.asarray(getattr(r, "q0", pin.neutral(model)), dtype=float).copy()
        src = f"example-robot-data:{text}"
    locked = (
        list(locked_joints)
        if locked_joints is not None
        else list(defaults.locked_joints if defaults else ())
    )
    model, collision, visual, q_ref = _lock(model, collision, visual, q_ref, locked)
    if ee_frame is None and defaults is not None and model.existFrame(defaults.ee_frame):
        ee_frame = defaults.ee_frame
    robot = Robot(model, collision, visual, ee_frame, capsules, q_ref, name, src)
    robot.spec = {
        "source": str(path) if path is not None and text not in shipped else text,
        "ee_frame": robot.ee_frame,
        "package_dirs": [os.fspath(d) for d in package_dirs or []],
        "locked_joints": locked,
        "capsules": None
        if capsules is None
        else {
            k: None if v is None else [list(map(float, v[0])), list(map(float, v[1])), float(v[2])]
            for k, v in capsules.items()
        },
    }
    return robot
