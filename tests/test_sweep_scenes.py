"""Sweep specs, scenes and the shared clearance measurement (pinavoid.sweep spec/scenes/measure)."""

from __future__ import annotations

import copy
import json
import math

import coal
import numpy as np
import pinocchio as pin
import pytest

from pinavoid.errors import SweepError
from pinavoid.obstacles import Sphere
from pinavoid.selfcollision import SelfCollisionScreen, brute_force_self_distances
from pinavoid.sweep.measure import Measure
from pinavoid.sweep.methods import METHOD_NAMES
from pinavoid.sweep.scenes import aim_capsules, cached_robot, make_scene, scene_to_dict
from pinavoid.sweep.spec import MAX_SCENES, load_spec, parse_spec, shipped_specs


def small_spec(**changes) -> dict:
    """A smoke-like spec document: 0.2 s scenes on the panda and the xArm7."""
    d = {
        "name": "t",
        "seed": 11,
        "scenes": 6,
        "tolerance": 0.01,
        "robots": ["panda", "xarm7"],
        "methods": ["default", "pinv"],
        "q0_noise": 0.05,
        "q0": {"xarm7": [0.0, -0.3, 0.0, 0.9, 0.0, 1.2, 0.0]},
        "task": {
            "families": ["hold", "reach", "line"],
            "kind": "pose",
            "duration": 0.2,
            "dt": 0.002,
            "feedback_gain": 10.0,
            "reach_distance": [0.02, 0.05],
            "reach_time": [0.1, 0.2],
            "line_speed": [0.02, 0.08],
        },
        "obstacles": {
            "count": [1, 3],
            "radius": [0.03, 0.07],
            "speed": [0.3, 0.6],
            "start_distance": [0.15, 0.3],
            "miss_distance": [0.0, 0.05],
            "start_clearance": 0.02,
        },
        "solver": {"d1": 0.08, "d2": 0.04},
    }
    for key, value in changes.items():
        section, _, k = key.partition(".")
        if k:
            d[section][k] = value
        else:
            d[section] = value
    return d


# ---------------------------------------------------------------------------- spec


@pytest.mark.parametrize("name", ["smoke", "arms_moving_spheres"])
def test_shipped_specs_parse_and_round_trip(name):
    spec = load_spec(shipped_specs()[name])
    assert spec.name == name
    again = parse_spec(json.loads(json.dumps(spec.to_dict(), allow_nan=False)))
    assert again == spec
    assert again.digest == spec.digest
    assert set(spec.methods) <= set(METHOD_NAMES)


def test_digest_is_sha256_of_canonical_json_and_tracks_every_value():
    import hashlib

    spec = parse_spec(small_spec())
    text = json.dumps(spec.to_dict(), sort_keys=True, separators=(",", ":"))
    assert spec.digest == hashlib.sha256(text.encode()).hexdigest()
    for key, value in [
        ("seed", 12),
        ("obstacles.speed", [0.3, 0.61]),
        ("solver", {"d1": 0.08, "d2": 0.03}),
        ("grid", {"escape_speed": [0.1]}),
    ]:
        other = parse_spec(small_spec(**{key: value}))
        assert other != spec and other.digest != spec.digest, key
    # the shape keys: in to_dict (and the digest) only when a shape other than the sphere
    # is drawn, so sphere-only specs keep the digest they had before shapes existed
    assert "shapes" not in spec.to_dict()["obstacles"]
    assert parse_spec(small_spec(**{"obstacles.shapes": ["sphere"]})).digest == spec.digest
    shaped = small_spec(**{"obstacles.shapes": ["sphere", "box", "capsule"]})
    shaped["obstacles"]["capsule_length"] = [0.0, 0.2]
    a = parse_spec(shaped)
    assert a.obstacles.shapes == ("sphere", "box", "capsule") and a.digest != spec.digest
    assert parse_spec(json.loads(json.dumps(a.to_dict()))) == a
    for key, value in [("capsule_length", [0.0, 0.21]), ("box_size", [0.05, 0.16])]:
        b = copy.deepcopy(shaped)
        b["obstacles"][key] = value
        assert parse_spec(b).digest != a.digest, key
    # a range given as one number is the range [v, v]
    fixed = parse_spec(small_spec(**{"obstacles.radius": 0.05}))
    assert fixed.obstacles.radius == (0.05, 0.05)
    assert fixed == parse_spec(small_spec(**{"obstacles.radius": [0.05, 0.05]}))


def test_grid_points_are_the_cartesian_product_over_sorted_keys():
    spec = parse_spec(small_spec(grid={"gain_b": [1.0, 2.0], "escape_speed": [0.1, 0.2, 0.3]}))
    points = spec.grid_points()
    expected = [{"escape_speed": e, "gain_b": b} for e in (0.1, 0.2, 0.3) for b in (1.0, 2.0)]
    assert points == expected
    assert parse_spec(small_spec()).grid_points() == [{}]


@pytest.mark.parametrize(
    ("changes", "key", "words"),
    [
        ({"colour": 1}, "colour", ["valid keys", "robots"]),
        ({"methods": ["default", "rrt"]}, "methods[1]", ["rrt", "pink", "mink", "pinv"]),
        ({"methods": []}, "methods", ["default"]),
        ({"robots": ["pandaa"]}, "robots[0]", ["pandaa", "panda", "xarm7"]),
        ({"robots": ["missing/arm.urdf"]}, "robots[0]", ["does not exist"]),
        ({"scenes": 0}, "scenes", ["1 <= scenes"]),
        ({"scenes": MAX_SCENES + 1}, "scenes", [str(MAX_SCENES)]),
        ({"scenes": 2.5}, "scenes", ["integer"]),
        ({"seed": -1}, "seed", ["seed"]),
        ({"tolerance": 0.0}, "tolerance", ["> 0"]),
        ({"name": "../x"}, "name", ["file name"]),
        ({"obstacles.radius": [0.07, 0.03]}, "obstacles.radius", ["lo <= hi"]),
        ({"obstacles.radius": [-0.01, 0.03]}, "obstacles.radius", ["> 0"]),
        ({"obstacles.speed": [0.0, 0.3]}, "obstacles.speed", ["> 0"]),
        ({"obstacles.count": [0, 65]}, "obstacles.count", ["64"]),
        ({"obstacles.count": [1.0, 2]}, "obstacles.count", ["integer"]),
        ({"obstacles.aim": "elbow"}, "obstacles.aim", ["arm", "random"]),
        ({"obstacles.aim_joints": [0, 3]}, "obstacles.aim_joints", ["joint ids"]),
        ({"obstacles.shape": "box"}, "obstacles.shape", ["valid keys", "shapes"]),
        ({"obstacles.shapes": ["sphere", "cone"]}, "obstacles.shapes[1]", ["cone", "box"]),
        ({"obstacles.shapes": []}, "obstacles.shapes", ["capsule"]),
        ({"obstacles.shapes": ["box", "box"]}, "obstacles.shapes", ["more than once"]),
        ({"obstacles.shapes": "box"}, "obstacles.shapes", ["list"]),
        ({"obstacles.capsule_length": [0.1, 0.2]}, "obstacles.capsule_length", ["no effect"]),
        ({"obstacles.box_size": [0.1, 0.2]}, "obstacles.box_size", ["no effect"]),
        (
            {"obstacles.shapes": ["capsule"], "obstacles.capsule_length": [-0.1, 0.2]},
            "obstacles.capsule_length",
            [">= 0"],
        ),
        (
            {"obstacles.shapes": ["box"], "obstacles.box_size": [0.0, 0.2]},
            "obstacles.box_size",
            ["> 0"],
        ),
        (
            {"obstacles.shapes": ["box"], "obstacles.box_size": [0.2, 0.1]},
            "obstacles.box_size",
            ["lo <= hi"],
        ),
        ({"task.kind": "planar"}, "task.kind", ["pose", "position"]),
        ({"task.families": ["hold", "wave"]}, "task.families[1]", ["reach", "line"]),
        ({"task.dt": 0.5}, "task.dt", ["duration"]),
        ({"task.reach_time": [0.1, 0.3]}, "task.reach_time", ["duration"]),
        ({"task.duration": 1e5, "task.dt": 1e-5}, "task.duration", ["max_steps"]),
        ({"solver": {"method": "pinv"}}, "solver.method", ["method names"]),
        ({"solver": {"d1": "far"}}, "solver.d1", ["number"]),
        ({"solver": {"dd1": 0.1}}, "solver.dd1", ["valid keys", "escape_speed"]),
        ({"solver": {"d1": 0.03, "d2": 0.04}}, "solver.d2", ["d1"]),
        ({"grid": {"d2": [0.02, 0.09]}}, "grid.d2", ["d1", "0.09"]),
        ({"grid": {"escape": [0.1]}}, "grid.escape", ["valid keys"]),
        ({"grid": {"escape_speed": []}}, "grid.escape_speed", ["non-empty"]),
        ({"grid": {"escape_speed": [0.1, 0.1]}}, "grid.escape_speed", ["more than once"]),
        ({"q0": {"ur5": [0.0] * 6}}, "q0.ur5", ["not one of the spec's robots"]),
    ],
)
def test_bad_specs_name_the_key(changes, key, words):
    d = small_spec(**changes)
    with pytest.raises(SweepError) as info:
        parse_spec(d, "spec.toml")
    err = info.value
    assert err.key == key, str(err)
    for w in words:
        assert w in str(err), (w, str(err))


def test_required_keys_and_unreadable_files(tmp_path):
    for k in ("name", "robots", "methods"):
        d = small_spec()
        del d[k]
        with pytest.raises(SweepError) as info:
            parse_spec(d)
        assert info.value.key == k
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed\n")
    with pytest.raises(SweepError, match="not valid TOML"):
        load_spec(bad)
    with pytest.raises(SweepError, match="cannot be read"):
        load_spec(tmp_path / "absent.toml")


def test_relative_urdf_robot_resolves_against_the_spec_folder(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text("<robot name='arm'/>")  # existence is what the parser checks
    spec = parse_spec(small_spec(robots=["arm.urdf"], q0={}), "s.toml", tmp_path)
    assert spec.robots == (str(urdf.resolve()),)


# ---------------------------------------------------------------------------- scenes


def test_scene_depends_on_seed_and_index_only():
    spec = parse_spec(small_spec())
    a = scene_to_dict(make_scene(spec, 3))
    make_scene(spec, 0)  # drawing another scene in between changes nothing
    assert scene_to_dict(make_scene(spec, 3)) == a
    bigger = parse_spec(small_spec(scenes=1000))  # nor does the scene count
    assert scene_to_dict(make_scene(bigger, 3)) == a
    # (seed, index) are mixed by a hash, not added: (11, 3) is neither (13, 1) nor (9, 5)
    for seed, index in [(13, 1), (9, 5)]:
        other = parse_spec(small_spec(seed=seed))
        b = scene_to_dict(make_scene(other, index))
        assert b["robot"] == a["robot"]
        assert b["q0"] != a["q0"] and b["obstacles"] != a["obstacles"]
    with pytest.raises(SweepError, match=r"not in 0 \.\. 5"):
        make_scene(spec, 6)


def test_first_draws_follow_the_documented_order():
    """Family then q0 perturbation, from np.random.default_rng([seed, index])."""
    spec = parse_spec(small_spec())
    for index in range(4):
        scene = make_scene(spec, index)
        robot = cached_robot(scene.robot)
        rng = np.random.default_rng([11, index])
        family = spec.task.families[int(rng.integers(3))]
        delta = rng.uniform(-0.05, 0.05, size=robot.nv)
        base = spec.q0_for(scene.robot)
        q_base = robot.q0 if base is None else np.array(base)
        q0 = np.clip(
            np.asarray(pin.integrate(robot.model, q_base, delta)),
            robot.model.lowerPositionLimit,
            robot.model.upperPositionLimit,
        )
        assert scene.family == family
        assert scene.robot == ("panda", "xarm7")[index % 2]
        np.testing.assert_allclose(scene.q0, q0, atol=1e-12)


def _quat_matrix(w, x, y, z) -> np.ndarray:
    """Rotation matrix of the unit quaternion (w, x, y, z) (the textbook formula)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _shapes_spec(**changes):
    d = small_spec(**{"obstacles.shapes": ["sphere", "capsule", "box"], "obstacles.count": [2, 4]})
    d["obstacles"].update(capsule_length=[0.0, 0.1], box_size=[0.03, 0.08])
    d["obstacles"]["start_distance"] = [0.25, 0.35]
    d["obstacles"].update(changes)
    return d


def test_shape_draws_follow_the_documented_order():
    """Shapes and sizes from the first child of SeedSequence([seed, i]); main stream untouched."""
    spec = parse_spec(_shapes_spec())
    spheres = parse_spec(
        small_spec(**{"obstacles.count": [2, 4], "obstacles.start_distance": [0.25, 0.35]})
    )
    od = spec.obstacles
    seen = set()
    for index in range(6):
        scene = make_scene(spec, index)
        rng = np.random.default_rng(np.random.SeedSequence([11, index]).spawn(1)[0])
        for o in scene.obstacles:
            shape = od.shapes[int(rng.integers(3))]
            seen.add(shape)
            assert type(o).__name__.lower() == shape
            if shape == "capsule":
                length = rng.uniform(*od.capsule_length)
                axis = rng.standard_normal(3)
                assert o.length == length
                np.testing.assert_allclose(
                    o.rotation[:, 2], axis / np.linalg.norm(axis), atol=1e-12
                )
                assert od.radius[0] <= o.radius <= od.radius[1]
            elif shape == "box":
                np.testing.assert_array_equal(o.size, rng.uniform(0.03, 0.08, size=3))
                d = rng.standard_normal(4)  # drawn in the order x, y, z, w
                x, y, z, w = d / np.linalg.norm(d)
                np.testing.assert_allclose(o.rotation, _quat_matrix(w, x, y, z), atol=1e-12)
        # the main stream does not see the shapes: same family, q0, count, first speed
        plain = make_scene(spheres, index)
        assert scene.family == plain.family and scene.params["n_obstacles"] == len(plain.obstacles)
        np.testing.assert_array_equal(scene.q0, plain.q0)
        np.testing.assert_array_equal(scene.obstacles[0].velocity(), plain.obstacles[0].velocity())
        assert scene.params["shapes"] == ",".join(type(o).__name__.lower() for o in scene.obstacles)
        assert "shapes" not in plain.params
    assert seen == {"sphere", "capsule", "box"}


def _coal_clearance(robot, q, obstacles, t: float) -> float:
    """Plain loop of coal.distance over every capsule x obstacle (any shape) pair."""
    segments = robot.capsule_segments(q)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    best = math.inf
    for cap, (a, b) in zip(robot.capsules, segments, strict=True):
        geom = coal.Capsule(cap.radius, 2.0 * cap.half_length)
        for o in obstacles:
            res.clear()
            T = coal.Transform3s(o.rotation, o.position(t))
            best = min(best, coal.distance(geom, _capsule_transform(a, b), o.geometry, T, req, res))
    return best


def test_shaped_obstacles_start_clear_and_measure_sees_their_shape():
    spec = parse_spec(_shapes_spec(start_clearance=0.03))
    for index in range(6):
        scene = make_scene(spec, index)
        robot = cached_robot(scene.robot)
        starts = [_coal_clearance(robot, scene.q0, [o], 0.0) for o in scene.obstacles]
        assert min(starts) >= 0.03 - 1e-9
        assert scene.params["min_start_clearance"] == pytest.approx(min(starts), abs=1e-9)
        sizes = [0.5 * min(o.size) if hasattr(o, "size") else o.radius for o in scene.obstacles]
        assert scene.params["min_obstacle_radius"] == pytest.approx(min(sizes))
        measure = Measure(robot, scene.obstacles, self_collision=False)
        for t in (0.0, 0.1, 0.2):
            q = robot.q_from_dof(np.asarray(scene.q0) + 0.1 * t)
            ref = _coal_clearance(robot, q, scene.obstacles, t)
            assert measure.clearance(q, t) == pytest.approx(ref, abs=1e-9)


def _capsule_transform(a: np.ndarray, b: np.ndarray) -> coal.Transform3s:
    """Coal placement of a capsule whose segment runs from a to b (axis z)."""
    z = (b - a) / np.linalg.norm(b - a)
    x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    return coal.Transform3s(R, 0.5 * (a + b))


def _segment_line_distance(a, b, p, v) -> float:
    """Distance between segment [a, b] and the line p + s v (sampled along the segment)."""
    u = v / np.linalg.norm(v)
    pts = a + np.linspace(0.0, 1.0, 201)[:, None] * (b - a)
    rel = pts - p
    return float(np.min(np.linalg.norm(rel - (rel @ u)[:, None] * u, axis=1)))


@pytest.mark.parametrize("miss", [0.0, 0.05])
def test_obstacles_start_clear_and_fly_at_the_aim_capsules(miss):
    spec = parse_spec(
        small_spec(**{"obstacles.miss_distance": [miss, miss], "obstacles.count": [2, 4]})
    )
    od = spec.obstacles
    lines = []
    for index in range(6):
        scene = make_scene(spec, index)
        robot = cached_robot(scene.robot)
        spheres = scene.obstacles
        assert od.count[0] <= len(spheres) <= od.count[1]
        assert scene.params["n_obstacles"] == len(spheres)
        speeds = [float(np.linalg.norm(s.velocity())) for s in spheres]
        assert scene.params["max_obstacle_speed"] == pytest.approx(max(speeds))
        assert scene.params["min_obstacle_radius"] == pytest.approx(min(s.radius for s in spheres))
        segs = robot.capsule_segments(scene.q0)
        aims = aim_capsules(robot, None)
        assert {robot.capsules[i].joint_id for i in aims} == {3, 4}
        for s, v in zip(spheres, speeds, strict=True):
            assert od.radius[0] <= s.radius <= od.radius[1]
            assert od.speed[0] <= v <= od.speed[1]
            # clear of the arm at t = 0 (brute force), and heading at the arm
            assert _coal_clearance(robot, scene.q0, [s], 0.0) >= od.start_clearance - 1e-9
            vel, p0 = s.velocity(), s.position(0.0)
            line = min(_segment_line_distance(*segs[i], p0, vel) for i in aims)
            assert line <= miss + 1e-3
            lines.append(line)
            assert min(float(np.dot(0.5 * (segs[i][0] + segs[i][1]) - p0, vel)) for i in aims) > 0
        # the task starts at the end-effector pose of q0
        M0 = robot.frame_placement(scene.q0)
        x_ref, R_ref, _ = scene.task.reference(0.0, M0.translation, M0.rotation)
        np.testing.assert_allclose(x_ref, M0.translation, atol=1e-12)
        lo, hi = robot.position_limits
        assert np.all(scene.q0 >= lo - 1e-12) and np.all(scene.q0 <= hi + 1e-12)
    # the lines pass the aim point at the miss distance (not through another capsule's axis)
    assert max(lines) > 0.5 * miss


def test_task_families_follow_their_ranges():
    spec = parse_spec(small_spec(scenes=30))
    seen = set()
    td = spec.task
    for index in range(30):
        scene = make_scene(spec, index)
        task = scene.task.to_dict()
        seen.add(scene.family)
        assert task["duration"] == td.duration and task["dt"] == td.dt
        v = np.array(task["velocity"])
        if scene.family == "reach":
            times, pts = task["waypoints"]["times"], np.array(task["waypoints"]["points"])
            assert td.reach_time[0] <= times[1] <= td.reach_time[1]
            dist = float(np.linalg.norm(pts[1] - pts[0]))
            assert td.reach_distance[0] - 1e-12 <= dist <= td.reach_distance[1] + 1e-12
            assert np.all(v == 0)
        elif scene.family == "line":
            assert td.line_speed[0] <= np.linalg.norm(v[:3]) <= td.line_speed[1]
            assert np.all(v[3:] == 0)
        else:
            assert np.all(v == 0) and "waypoints" not in task
    assert seen == {"hold", "reach", "line"}


def test_impossible_start_clearance_is_a_sweep_error():
    spec = parse_spec(small_spec(**{"obstacles.start_distance": [0.01, 0.01]}))
    with pytest.raises(SweepError) as info:
        make_scene(spec, 0)
    assert info.value.key == "obstacles.start_distance"
    spec = parse_spec(small_spec(**{"obstacles.aim_joints": [20, 30]}))
    with pytest.raises(SweepError) as info:
        make_scene(spec, 0)
    assert info.value.key == "obstacles.aim_joints"


# ---------------------------------------------------------------------------- measure


@pytest.mark.parametrize("name", ["panda", "xarm7"])
def test_measure_agrees_with_brute_force(name):
    robot = cached_robot(name)
    rng = np.random.default_rng(5)
    lo, hi = robot.dof_limits.lower, robot.dof_limits.upper
    screen = SelfCollisionScreen(robot)
    for _ in range(6):
        q = robot.q_from_dof(rng.uniform(lo, hi))
        x = robot.ee_position(q)
        spheres = [
            Sphere(
                center=x + rng.uniform(-0.4, 0.4, 3),
                velocity=rng.uniform(-0.3, 0.3, 3),
                radius=float(rng.uniform(0.02, 0.1)),
            )
            for _ in range(3)
        ]
        t = float(rng.uniform(0.0, 1.0))
        measure = Measure(robot, spheres, self_collision=True)
        clearance, self_clearance = measure(q, t)
        assert clearance == pytest.approx(_coal_clearance(robot, q, spheres, t), abs=1e-9)
        brute_self = brute_force_self_distances(robot, q, screen.pairs, screen.capsules)
        assert self_clearance == pytest.approx(float(np.min(brute_self)), abs=1e-9)
        c, s = measure.series(np.array([q, q]), np.array([t, t]))
        assert c.tolist() == [clearance] * 2 and s.tolist() == [self_clearance] * 2
    clearance, self_clearance = Measure(robot, [], self_collision=False)(robot.q0, 0.0)
    assert clearance == math.inf and math.isnan(self_clearance)


def test_scene_params_are_json():
    spec = parse_spec(small_spec())
    d = scene_to_dict(make_scene(spec, 1))
    assert json.loads(json.dumps(d)) == copy.deepcopy(d)
