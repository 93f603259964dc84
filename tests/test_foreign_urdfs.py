"""Foreign arm URDFs (tests/data/foreign, three vendors not in example-robot-data).

For each: it loads (continuous joints and ``package://`` meshes included), its capsules contain
every collision vertex / primitive of its links (checked point by point in the joint frame,
independently of the capsule fit), and its shipped scenario ``foreign_*.toml`` collides without
avoidance and keeps a positive clearance with it.
"""

from __future__ import annotations

from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

from pinavoid import load_robot
from pinavoid.scenario import load_scenario
from pinavoid.simulate import simulate

DATA = Path(__file__).resolve().parent / "data" / "foreign"

ARMS = {
    "kinova_gen3": ("kinova_gen3/GEN3-7DOF-NOVISION_FOR_URDF_ARM_V12.urdf", "kinova_gen3", 7, 11),
    "ufactory_lite6": ("ufactory_lite6/lite6.urdf", "ufactory_lite6", 6, 6),
    "kuka_iiwa14": ("kuka_iiwa14/iiwa14_spheres_collision.urdf", None, 7, 7),
}


def _load(key):
    path, pkg, _, _ = ARMS[key]
    return load_robot(DATA / path, package_dirs=[DATA / pkg] if pkg else None)


@pytest.mark.parametrize("key", sorted(ARMS))
def test_loads_with_its_sizes_and_licence(key):
    robot = _load(key)
    _, _, nv, nq = ARMS[key]
    assert (robot.nv, robot.nq) == (nv, nq)
    assert len(robot.capsules) == nv  # one per moving link
    assert (DATA / ARMS[key][0]).parent.joinpath("LICENSE").is_file()
    assert key in (DATA / "SOURCES.md").read_text()


def _balls_in_joint(robot, gid):
    """Points and radii whose union is (or densely samples) the geometry, in the joint frame."""
    g = robot.collision_model.geometryObjects[gid]
    geom = g.geometry
    if isinstance(geom, coal.Sphere):
        pts, rad = np.zeros((1, 3)), np.array([geom.radius])
    elif isinstance(geom, coal.Cylinder):
        ang = np.linspace(0, 2 * np.pi, 720, endpoint=False)
        ring = np.column_stack([geom.radius * np.cos(ang), geom.radius * np.sin(ang)])
        pts = np.vstack(
            [
                np.column_stack([ring, np.full(len(ang), z)])
                for z in (-geom.halfLength, geom.halfLength)
            ]
        )
        rad = np.zeros(len(pts))
    else:
        pts = np.asarray(geom.vertices(), dtype=float).reshape(-1, 3)
        rad = np.zeros(len(pts))
    return pts @ g.placement.rotation.T + g.placement.translation, rad


@pytest.mark.parametrize("key", sorted(ARMS))
def test_capsules_contain_every_collision_vertex(key):
    robot = _load(key)
    n_checked = 0
    for cap in robot.capsules:
        a, b = cap.endpoints_in_joint()
        ab = b - a
        for gid in cap.geometry_ids:
            pts, rad = _balls_in_joint(robot, gid)
            s = np.clip(((pts - a) @ ab) / max(ab @ ab, 1e-300), 0, 1)
            d = np.linalg.norm(pts - (a + np.outer(s, ab)), axis=1) + rad
            assert np.all(d <= cap.radius + 1e-9), (cap.link, d.max(), cap.radius)
            n_checked += len(pts)
    assert n_checked > 0


def test_the_gen3_meshes_come_through_package_uris():
    robot = _load("kinova_gen3")
    meshes = [
        g
        for g in robot.collision_model.geometryObjects
        if isinstance(g.geometry, coal.BVHModelBase)
    ]
    assert len(meshes) >= 7
    assert all("kortex_description" in g.meshPath for g in meshes)
    # continuous joints: the (cos, sin) pairs of joints 1, 3, 5, 7
    assert [robot.model.joints[j].nq for j in range(1, 8)] == [2, 1, 2, 1, 2, 1, 2]
    q = robot.q_from_dof(np.deg2rad([200.0, 10, -170, 40, 90, 20, -120]))
    assert pin.isNormalized(robot.model, q)


# beside their URDFs in the source tree (not in the wheel: the corpus is test data)
FOREIGN = {p.stem: p for p in sorted((DATA / "scenarios").glob("foreign_*.toml"))}


def test_every_arm_has_a_shipped_scenario():
    assert sorted(FOREIGN) == sorted(f"foreign_{k}" for k in ARMS)


@pytest.mark.parametrize("name", sorted(FOREIGN))
def test_scenario_collides_without_avoidance_and_keeps_clear_with_it(name):
    sc = load_scenario(FOREIGN[name])
    robot = sc.load_robot()
    q0 = sc.initial_q(robot)
    out = {}
    for variant in ("before", "after"):
        traj = simulate(robot, sc.task, q0, sc.obstacles, sc.variants[variant])
        out[variant] = traj.meta["summary"]
    assert out["before"]["collided"] and out["before"]["min_clearance_m"] < 0
    assert not out["after"]["collided"] and out["after"]["min_clearance_m"] > 0
    # the end effector holds its pose / position while it avoids (2 cm)
    assert out["after"]["max_tracking_error_m"] < 0.02


def test_playback_of_a_continuous_joint_run_matches_forward_kinematics():
    """Run files keep q (N, nq) and dq (N, nv); Meshcat playback poses the links from q."""
    from pinavoid.viz.meshcat_play import build_animation

    sc = load_scenario(FOREIGN["foreign_kinova_gen3"])
    robot = sc.load_robot()
    task = type(sc.task)(
        "pose", velocity=[0.0, 0.0, 0.0, 0.0, 0.0, 0.05], duration=0.5, dt=0.01, feedback_gain=2.0
    )
    traj = simulate(robot, task, sc.initial_q(robot), sc.obstacles, sc.variants["after"])
    q = traj.series["q"]
    assert q.shape == (51, 11) and traj.series["dq"].shape == (51, 7)
    scene = build_animation(traj, robot)
    clip = {p.lower(): c for p, c in scene.animation.clips.items()}
    data, gdata = robot.model.createData(), robot.visual_model.createData()
    gid = max(
        range(len(robot.visual_model.geometryObjects)),
        key=lambda i: robot.visual_model.geometryObjects[i].parentJoint,
    )
    g = robot.visual_model.geometryObjects[gid]
    track = clip[f"/meshcat/robot/visuals/{g.name}".lower()].tracks["position"]
    for k, j in enumerate(scene.schedule.sample_index):
        pin.forwardKinematics(robot.model, data, q[j])
        pin.updateGeometryPlacements(robot.model, data, robot.visual_model, gdata)
        np.testing.assert_allclose(track.values[k], gdata.oMg[gid].translation, atol=1e-9)
