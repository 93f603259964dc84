import numpy as np
import pytest

from pinavoid import InvalidInput
from pinavoid.obstacles import (
    Box,
    Capsule,
    ObstacleSet,
    Sphere,
    Waypoints,
    obstacle_from_dict,
    obstacle_to_dict,
)


def test_sphere_static_2d_center_gets_z0():
    s = Sphere((0.085, 0.05), 0.04)
    np.testing.assert_allclose(s.position(3.0), [0.085, 0.05, 0.0])
    np.testing.assert_allclose(s.velocity(3.0), 0)
    assert s.is_static


def test_constant_velocity():
    s = Sphere((0.085, 0.05), 0.04, velocity=(0.045, 0.01))
    np.testing.assert_allclose(s.position(2.0), [0.175, 0.07, 0.0])
    np.testing.assert_allclose(s.velocity(2.0), [0.045, 0.01, 0.0])


def test_waypoints_interpolate_and_hold():
    w = Waypoints([0.0, 1.0, 3.0], [[0, 0, 0], [1, 0, 0], [1, 2, 0]])
    s = Sphere(radius=0.1, motion=w)
    np.testing.assert_allclose(s.position(0.5), [0.5, 0, 0])
    np.testing.assert_allclose(s.position(2.0), [1, 1, 0])
    np.testing.assert_allclose(s.position(9.0), [1, 2, 0])
    np.testing.assert_allclose(s.velocity(2.0), [0, 1, 0])
    np.testing.assert_allclose(s.velocity(9.0), [0, 0, 0])


def test_obstacle_set_matches_individual_obstacles():
    obs = [
        Sphere((0, 0, 1), 0.1),
        Sphere((1, 0, 0), 0.2, velocity=(0, 1, 0)),
        Box((0, 1, 0), (0.1, 0.2, 0.3)),
        Capsule((0, 0, 0), 0.05, 0.3, axis=(1, 0, 0)),
        Sphere(radius=0.1, motion=Waypoints([0, 1], [[0, 0, 0], [0, 0, 1]])),
    ]
    s = ObstacleSet(obs)
    for t in (0.0, 0.4, 2.0):
        np.testing.assert_allclose(s.positions(t), [o.position(t) for o in obs])
        np.testing.assert_allclose(s.velocities(t), [o.velocity(t) for o in obs])
    np.testing.assert_allclose(
        s.bounding_radii, [0.1, 0.2, 0.5 * np.linalg.norm([0.1, 0.2, 0.3]), 0.2, 0.1]
    )


@pytest.mark.parametrize(
    "o",
    [
        Sphere((0, 0, 1), 0.1, velocity=(0, 1, 0)),
        Box((0, 1, 0), (0.1, 0.2, 0.3)),
        Capsule((0, 0, 0), 0.05, 0.3, axis=(1, 0, 0)),
        Sphere(radius=0.1, motion=Waypoints([0, 1], [[0, 0, 0], [0, 0, 1]])),
    ],
)
def test_dict_roundtrip(o):
    o2 = obstacle_from_dict(obstacle_to_dict(o))
    assert type(o2) is type(o)
    for t in (0.0, 0.5):
        np.testing.assert_allclose(o2.position(t), o.position(t))
    assert o2.bounding_radius == pytest.approx(o.bounding_radius)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(center=(0, 0, 0), radius=0.0), "radius"),
        (dict(center=(0, 0, 0), radius=-1), "radius"),
        (dict(center=(0, np.nan, 0), radius=0.1), "center"),
        (dict(center=(0, 0, 0), radius=0.1, velocity=(np.inf, 0, 0)), "velocity"),
        (dict(center=(0, 0, 0, 0), radius=0.1), "center"),
        (dict(radius=0.1), "center"),
    ],
)
def test_bad_sphere(kwargs, match):
    with pytest.raises(InvalidInput, match=match):
        Sphere(**kwargs)


def test_bad_waypoints():
    with pytest.raises(InvalidInput, match="increasing"):
        Waypoints([0, 0], [[0, 0, 0], [1, 1, 1]])
    with pytest.raises(InvalidInput, match="points"):
        Waypoints([0, 1], [[0, 0, 0]])


def test_obstacles_are_immutable():
    s = Sphere((0, 0, 0), 0.1)
    with pytest.raises(AttributeError):
        s.radius = 2.0
