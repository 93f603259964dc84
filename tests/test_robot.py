import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

import pinavoid
from pinavoid import ConfigurationError, FrameNotFound, RobotNotFound, URDFError, load_robot


def paper_fk(q):
    """Paper eq. 19 in metres."""
    t1, t12, t123 = q[0], q[0] + q[1], q[0] + q[1] + q[2]
    return 0.2 * np.array(
        [np.cos(t12) + np.cos(t1) + np.cos(t123), np.sin(t12) + np.sin(t1) + np.sin(t123)]
    )


def paper_jacobian(q):
    """Paper eq. 20 in metres."""
    t1, t12, t123 = q[0], q[0] + q[1], q[0] + q[1] + q[2]
    s1, s12, s123 = np.sin(t1), np.sin(t12), np.sin(t123)
    c1, c12, c123 = np.cos(t1), np.cos(t12), np.cos(t123)
    return 0.2 * np.array(
        [[-s1 - s12 - s123, -s12 - s123, -s123], [c1 + c12 + c123, c12 + c123, c123]]
    )


def test_paper_initial_pose(r3):
    q = np.deg2rad([60, -60, -120])
    np.testing.assert_allclose(r3.ee_position(q), [0.2, 0.0, 0.0], atol=1e-12)


def test_fk_and_jacobian_match_paper_eqs_19_20(r3, rng):
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 3)
        np.testing.assert_allclose(r3.ee_position(q)[:2], paper_fk(q), atol=1e-12)
        np.testing.assert_allclose(r3.frame_jacobian(q)[:2], paper_jacobian(q), atol=1e-12)
        assert abs(r3.ee_position(q)[2]) < 1e-12


def test_3r_capsules_come_from_urdf_cylinders(r3):
    assert [c.link for c in r3.capsules] == ["link1", "link2", "link3"]
    for c in r3.capsules:
        assert c.origin == "urdf-cylinder"
        assert c.radius == pytest.approx(0.005)
        assert 2 * c.half_length == pytest.approx(0.2)
    seg = r3.capsule_segments(np.zeros(3))
    np.testing.assert_allclose(seg[:, :, 0], [[0, 0.2], [0.2, 0.4], [0.4, 0.6]], atol=1e-12)


@pytest.mark.parametrize(
    "name,nv,ee",
    [
        ("panda", 7, "panda_hand_tcp"),
        ("xarm7", 7, "link_eef"),
        ("talos_arm", 6, "gripper_left_base_link"),
        ("ur5", 6, "tool0"),
    ],
)
def test_example_robot_data_arms_load_by_name(name, nv, ee):
    r = load_robot(name)
    assert r.nv == nv and r.ee_frame == ee
    assert len(r.capsules) >= nv - 1
    assert r.spec["source"] == name


def _geometry_points_in_joint(robot, gid):
    g = robot.collision_model.geometryObjects[gid]
    geom = g.geometry
    if hasattr(geom, "vertices") and callable(geom.vertices):
        pts = np.asarray(geom.vertices()).reshape(-1, 3)
    else:
        hs = np.asarray(geom.halfSide)
        pts = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * hs
    return pts @ g.placement.rotation.T + g.placement.translation


@pytest.mark.parametrize("name", ["panda", "xarm7", "ur5"])
def test_fitted_capsules_contain_all_collision_vertices(name):
    robot = load_robot(name)
    for cap in robot.capsules:
        a, b = cap.endpoints_in_joint()
        for gid in cap.geometry_ids:
            pts = _geometry_points_in_joint(robot, gid)
            ab = b - a
            s = np.clip(((pts - a) @ ab) / max(ab @ ab, 1e-300), 0, 1)
            d = np.linalg.norm(pts - (a + np.outer(s, ab)), axis=1)
            assert np.all(d <= cap.radius + 1e-9), (cap.link, d.max(), cap.radius)


def test_from_models_and_capsule_override(r3):
    m, c, v = r3.model, r3.collision_model, r3.visual_model
    r = pinavoid.Robot.from_models(
        m, c, v, ee_frame="ee", capsules={"link2": ([0, 0, 0], [0.1, 0, 0], 0.02), "link3": None}
    )
    names = {cap.link: cap for cap in r.capsules}
    assert set(names) == {"link1", "link2"}
    assert names["link2"].origin == "user" and names["link2"].radius == 0.02
    assert names["link2"].half_length == pytest.approx(0.05)
    assert r.spec is None


def test_unknown_robot_lists_known_names():
    with pytest.raises(RobotNotFound) as e:
        load_robot("pandaa")
    assert "panda" in str(e.value) and "planar_3r" in str(e.value)
    assert "panda" in e.value.known


def test_missing_urdf_names_the_file(tmp_path):
    with pytest.raises(URDFError, match="no such file") as e:
        load_robot(tmp_path / "nope.urdf")
    assert "nope.urdf" in str(e.value)


def test_malformed_urdf_gives_the_line(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text('<robot name="x">\n  <link name="a">\n  </linkk>\n</robot>\n')
    with pytest.raises(URDFError, match="line 3") as e:
        load_robot(p)
    assert "bad.urdf" in str(e.value)


def test_urdf_without_movable_joints(tmp_path):
    p = tmp_path / "fixed.urdf"
    p.write_text(
        '<robot name="x"><link name="a"/><link name="b"/>'
        '<joint name="j" type="fixed"><parent link="a"/><child link="b"/></joint></robot>'
    )
    with pytest.raises(URDFError, match="no movable joint"):
        load_robot(p)


def test_unknown_frame_lists_frames():
    with pytest.raises(FrameNotFound) as e:
        load_robot("planar_3r", ee_frame="tool")
    assert "'tool' not in" in str(e.value) and "'ee'" in str(e.value)


@pytest.mark.parametrize("q", [[0, 0], [0, 0, 0, 0], [0, np.nan, 0], [0, np.inf, 0], "abc"])
def test_wrong_q_is_a_configuration_error(r3, q):
    with pytest.raises(ConfigurationError):
        r3.ee_position(q)


def test_user_urdf_with_package_meshes(tmp_path, r3):
    # a copy of the shipped URDF in another folder loads the same way
    text = open(pinavoid.shipped_robots()["planar_3r"]).read()
    p = tmp_path / "my_arm.urdf"
    p.write_text(text)
    r = load_robot(p)
    assert r.name == "my_arm" and r.nv == 3
    q = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(r.ee_position(q), r3.ee_position(q))


def test_info_cli_from_any_directory(tmp_path):
    for name in ("planar_3r", "panda"):
        out = subprocess.run(
            [sys.executable, "-m", "pinavoid.cli", "info", name],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        assert "capsules" in out and name in out


def test_frame_jacobian_matches_finite_differences(panda, rng):
    q = panda.q0 + rng.normal(0, 0.3, panda.nq)
    J = panda.frame_jacobian(q)[:3]
    eps = 1e-6
    fd = np.zeros((3, panda.nv))
    for i in range(panda.nv):
        dq = np.zeros(panda.nv)
        dq[i] = eps
        fd[:, i] = (
            panda.ee_position(pin.integrate(panda.model, q, dq))
            - panda.ee_position(pin.integrate(panda.model, q, -dq))
        ) / (2 * eps)
    np.testing.assert_allclose(J, fd, atol=1e-7)
