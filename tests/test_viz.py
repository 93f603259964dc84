"""Meshcat playback without a browser: the commands Meshcat receives, checked against the run.

Scenes are built in-process (``RecordingWindow``: Meshcat's own scene tree and static-HTML
writer, no sockets), and the animation is read back both from the recorded commands and
from the commands embedded in the static HTML page, then compared with the recorded run
and with the robot model's own forward kinematics.
"""

from __future__ import annotations

import base64
import os
import re
import socket
import time

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

import pinavoid.viz
from pinavoid import (
    InvalidInput,
    OutputError,
    RunFileError,
    ViewerError,
)
from pinavoid.obstacles import Box, Sphere, obstacle_to_dict
from pinavoid.trajectory import SERIES, Trajectory
from pinavoid.viz.meshcat_play import (
    DEFAULT_FPS,
    RecordingWindow,
    build_animation,
    frame_schedule,
    play,
    save_html,
    stop_servers,
    zones,
)
from references import closest_series

D1, D2 = 0.03, 0.015
Q0_DEG = (60.0, -60.0, -120.0)
#: the joint path swings the arm away from the obstacle: extreme -> dangerous -> safe
Q1_DEG = (120.0, 0.0, -30.0)


def make_run(robot, *, n=401, duration=4.0, kind="planar", obstacles=None, q1_deg=Q1_DEG):
    """A recorded-run look-alike: q linear in time, every series computed from the model."""
    if obstacles is None:
        obstacles = [Sphere((0.085, 0.05, 0.0), 0.04, velocity=(0.045, 0.01, 0.0))]
    t = np.linspace(0.0, duration, n)
    s = (t / duration)[:, None] if duration > 0 else np.zeros((n, 1))
    q0 = np.zeros(robot.nq)
    q1 = np.zeros(robot.nq)
    q0[:3], q1[:3] = np.radians(Q0_DEG), np.radians(q1_deg)
    q = (1 - s) * q0 + s * q1
    ee = np.array([robot.ee_position(qi) for qi in q])
    closest = closest_series(robot, t, q, obstacles)
    series = {
        "t": t,
        "q": q,
        "dq": np.gradient(q, t, axis=0) if n > 1 else np.zeros_like(q),
        "ee": ee,
        "ee_ref": ee + np.array([0.002, -0.001, 0.0]),
        **{
            k: closest[k]
            for k in ("clearance", "link_index", "obstacle_index", "point_s", "point_obstacle")
        },
        "sigma_min": np.ones(n),
        "damping": np.zeros(n),
        "gain_a": np.zeros(n),
        "gain_b": np.zeros(n),
        "mode": np.zeros(n, dtype=int),
        "obstacle_pos": closest["obstacle_pos"],
    }
    assert set(series) == set(SERIES)
    meta = {
        "robot": robot.spec,
        "task": {"kind": kind},
        "obstacles": [obstacle_to_dict(o) for o in obstacles],
        "options": {"d1": D1, "d2": D2},
    }
    return Trajectory(series, meta)


@pytest.fixture(scope="module")
def run(r3):
    return make_run(r3)


@pytest.fixture(scope="module")
def scene(run, r3):
    return build_animation(run, r3)


def clips(scene):
    """path -> {track name: (key times [s], values)} from the Animation object."""
    out = {}
    for path, clip in scene.animation.clips.items():
        out[path.lower()] = {
            name: (np.array(tr.frames) / clip.fps, tr.values) for name, tr in clip.tracks.items()
        }
    return out


def html_commands(html):
    """Decode the commands embedded in Meshcat's static HTML (base64 msgpack data URLs)."""
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', html)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


# --------------------------------------------------------------------- schedule and zones


def test_frame_schedule_keeps_duration_and_nearest_samples():
    t = np.linspace(0.0, 7.0, 7001)
    sched = frame_schedule(t, 30)
    assert len(sched) == 211  # 7 s at 30 fps, both ends
    assert sched.duration == pytest.approx(7.0)
    assert sched.sample_index[0] == 0 and sched.sample_index[-1] == len(t) - 1
    assert sched.times[-1] == pytest.approx(7.0)
    assert np.all(np.diff(sched.sample_index) > 0)
    # every key holds a recorded sample's own time, the nearest one to i / fps
    np.testing.assert_allclose(sched.times, t[sched.sample_index] - t[0])
    np.testing.assert_allclose(sched.times, np.arange(211) / 30, atol=0.5e-3 + 1e-12)


def test_frame_schedule_slow_recording_keeps_every_sample_and_odd_duration():
    t = np.array([0.5, 1.0, 2.0, 2.345])
    sched = frame_schedule(t, 30)
    np.testing.assert_array_equal(sched.sample_index, [0, 1, 2, 3])
    assert sched.duration == pytest.approx(1.845)
    single = frame_schedule([3.0])
    assert len(single) == 1 and single.duration == 0.0 and single.fps == DEFAULT_FPS


@pytest.mark.parametrize(
    ("t", "fps"),
    [([], 30), ([0.0, 0.0, 1.0], 30), ([0.0, np.nan], 30), ([0.0, 1.0], 0), ([0.0, 1.0], -5)],
)
def test_frame_schedule_rejects_bad_input(t, fps):
    with pytest.raises(InvalidInput):
        frame_schedule(t, fps)


def test_zones_thresholds_and_missing_pairs():
    c = np.array([np.inf, 0.05, 0.03, 0.0299, 0.015, 0.0149, -0.01, np.nan])
    np.testing.assert_array_equal(zones(c, 0.03, 0.015), [0, 0, 0, 1, 1, 2, 2, -1])


# --------------------------------------------------------------------- the scene tree


def test_scene_tree_paths(scene, r3):
    cmds = scene.viewer.window.commands
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    for g in r3.visual_model.geometryObjects:
        assert f"/meshcat/robot/visuals/{g.name}" in objects
    expected = {
        "/meshcat/obstacles/obstacle_0",
        "/meshcat/obstacles/obstacle_0/zone_d1",
        "/meshcat/obstacles/obstacle_0/zone_d2",
        "/meshcat/paths/ee_ref",
        "/meshcat/paths/ee",
        "/meshcat/markers/ee_ref",
        "/meshcat/markers/ee",
        "/meshcat/distance/point_s",
        "/meshcat/distance/witness",
        "/meshcat/distance/segment/safe",
        "/meshcat/distance/segment/dangerous",
        "/meshcat/distance/segment/extreme",
        "/Cameras/default/rotated",
    }
    assert expected <= objects
    assert not any(p.startswith("/meshcat/robot/collisions/") for p in objects)  # capsules off
    groups = {"/meshcat/robot", "/meshcat/distance/segment"}  # nodes with children only
    assert set(scene.paths.values()) - groups <= objects
    # one animation, sent last, not a stream of transforms from a Python loop
    anims = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anims) == 1 and cmds[-1] is anims[0]
    assert anims[0]["options"] == {"play": True, "repetitions": 1}


def test_planar_run_gets_a_top_view(scene, run):
    (cam,) = [c for c in scene.viewer.window.commands if c["path"] == "/Cameras/default/rotated"]
    obj = cam["object"]["object"]
    assert scene.view == "top" and obj["type"] == "OrthographicCamera"
    M = np.array(obj["matrix"]).reshape(4, 4).T
    # in the camera parent's frame (world turned +90 deg about x): straight above the origin
    x, y_up, minus_world_y = M[:3, 3]
    assert y_up > 0.5 and abs(x) < 1e-9 and abs(minus_world_y) < 1e-3 * y_up
    # the frustum (screen right = world x, screen up = world y) frames the whole run
    pts = np.vstack([run.ee, run.obstacle_pos[:, 0], [[0.0, 0.0, 0.0]]])
    assert np.all((obj["left"] < pts[:, 0]) & (pts[:, 0] < obj["right"]))
    assert np.all((obj["bottom"] < pts[:, 1]) & (pts[:, 1] < obj["top"]))


def test_spatial_run_gets_a_perspective_view_and_capsules(r3):
    run = make_run(r3, n=31, duration=1.0, kind="position")
    scene = build_animation(run, r3, show_capsules=True)
    assert scene.view == "perspective"
    (cam,) = [c for c in scene.viewer.window.commands if c["path"] == "/Cameras/default/rotated"]
    assert cam["object"]["object"]["type"] == "PerspectiveCamera"
    caps = [f"/meshcat/robot/collisions/capsule_{c.link}" for c in r3.capsules]
    objects = {c["path"] for c in scene.viewer.window.commands if c["type"] == "set_object"}
    assert set(caps) <= objects
    assert set(caps) <= set(scene.animated)
    # each drawn capsule follows its link: centre at the recorded configuration
    tracks = clips(scene)
    for k in range(len(r3.capsules)):
        pos = np.array(tracks[caps[k]]["position"][1])
        expected = [
            r3.capsule_segments(q)[k].mean(axis=0) for q in run.q[scene.schedule.sample_index]
        ]
        np.testing.assert_allclose(pos, expected, atol=1e-9)


# --------------------------------------------------------------------- the animation


def test_animation_frames_and_tracks(scene, run):
    n_frames = len(scene.schedule)
    assert n_frames == 121  # 4 s at 30 fps
    assert scene.duration == pytest.approx(run.duration)
    tracks = clips(scene)
    assert set(tracks) == set(scene.animated)
    for path, by_name in tracks.items():
        for name, (times, values) in by_name.items():
            assert len(times) == len(values) == n_frames, (path, name)
            np.testing.assert_allclose(times, run.t[scene.schedule.sample_index] - run.t[0])
            assert times[-1] == pytest.approx(run.duration)
    moving = [g.name for g in scene.visualizer.visual_model.geometryObjects if g.parentJoint != 0]
    for name in moving:
        assert set(tracks[f"/meshcat/robot/visuals/{name}"]) == {"position", "quaternion"}
    assert "/meshcat/robot/visuals/base_0" not in tracks  # fixed to the world: not animated
    assert set(tracks["/meshcat/obstacles/obstacle_0"]) == {"position"}
    assert set(tracks["/meshcat/distance/segment"]) == {"position", "quaternion", "scale"}
    for zone in ("safe", "dangerous", "extreme"):
        assert set(tracks[f"/meshcat/distance/segment/{zone}"]) == {"visible"}
    assert set(tracks["/meshcat/distance/point_s"]) == {"position", "visible"}


def test_animation_positions_match_the_run(scene, run, r3):
    idx = scene.schedule.sample_index
    tracks = clips(scene)
    np.testing.assert_allclose(
        tracks["/meshcat/obstacles/obstacle_0"]["position"][1], run.obstacle_pos[idx, 0], atol=1e-12
    )
    np.testing.assert_allclose(
        tracks["/meshcat/markers/ee"]["position"][1], run.ee[idx], atol=1e-12
    )
    np.testing.assert_allclose(
        tracks["/meshcat/markers/ee_ref"]["position"][1], run.ee_ref[idx], atol=1e-12
    )
    np.testing.assert_allclose(
        tracks["/meshcat/distance/point_s"]["position"][1], run.point_s[idx], atol=1e-12
    )
    # the robot's own geometry: the end-effector sphere sits on the recorded ee
    (ee_geom,) = [
        g.name for g in r3.visual_model.geometryObjects if g.parentFrame == r3.ee_frame_id
    ]
    np.testing.assert_allclose(
        tracks[f"/meshcat/robot/visuals/{ee_geom}"]["position"][1], run.ee[idx], atol=1e-9
    )


def test_robot_link_poses_match_forward_kinematics(scene, run, r3):
    """Every moving visual's (position, quaternion) key equals Pinocchio's oMg at that frame."""
    tracks = clips(scene)
    data = r3.model.createData()
    gdata = r3.visual_model.createData()
    for f, j in enumerate(scene.schedule.sample_index[::20]):
        pin.forwardKinematics(r3.model, data, run.q[j])
        pin.updateGeometryPlacements(r3.model, data, r3.visual_model, gdata)
        for gid, g in enumerate(r3.visual_model.geometryObjects):
            if g.parentJoint == 0:
                continue
            tr = tracks[f"/meshcat/robot/visuals/{g.name}"]
            k = f * 20
            np.testing.assert_allclose(tr["position"][1][k], gdata.oMg[gid].translation, atol=1e-12)
            x, y, z, w = tr["quaternion"][1][k]
            R = pin.Quaternion(w, x, y, z).toRotationMatrix()
            np.testing.assert_allclose(R, gdata.oMg[gid].rotation, atol=1e-9)


def test_distance_segment_and_zone_colours(scene, run):
    idx = scene.schedule.sample_index
    tracks = clips(scene)
    expected_zone = np.where(
        run.clearance[idx] >= D1, "safe", np.where(run.clearance[idx] >= D2, "dangerous", "extreme")
    )
    assert set(expected_zone) == {"safe", "dangerous", "extreme"}  # the run crosses every zone
    visible = {
        z: np.array(tracks[f"/meshcat/distance/segment/{z}"]["visible"][1])
        for z in ("safe", "dangerous", "extreme")
    }
    for z, flags in visible.items():
        np.testing.assert_array_equal(flags, expected_zone == z)
    s, w = run.point_s[idx], run.point_obstacle[idx]
    seg = tracks["/meshcat/distance/segment"]
    np.testing.assert_allclose(seg["position"][1], 0.5 * (s + w), atol=1e-12)
    length = np.linalg.norm(w - s, axis=1)
    np.testing.assert_allclose(np.array(seg["scale"][1])[:, 1], np.maximum(length, 1e-6), rtol=1e-9)
    # the cylinder's axis (y in Three.js) points from S to the witness point
    for k in range(0, len(idx), 10):
        x, y, z, qw = seg["quaternion"][1][k]
        axis = pin.Quaternion(qw, x, y, z).toRotationMatrix()[:, 1]
        np.testing.assert_allclose(axis, (w[k] - s[k]) / length[k], atol=1e-9)


def test_static_html_embeds_the_same_animation(scene, run):
    html = scene.static_html()
    assert "<script src=" not in html and "MeshCat.Viewer" in html  # self-contained
    cmds = html_commands(html)
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    by_path = {a["path"]: a["clip"] for a in anim["animations"]}
    assert set(by_path) == set(scene.animated)
    clip = by_path["/meshcat/markers/ee"]
    (pos,) = [tr for tr in clip["tracks"] if tr["name"] == ".position"]
    times = np.array([k["time"] for k in pos["keys"]]) / clip["fps"]
    values = np.array([k["value"] for k in pos["keys"]])
    assert len(times) == len(scene.schedule)
    assert times[-1] == pytest.approx(run.duration)
    np.testing.assert_allclose(values, run.ee[scene.schedule.sample_index], atol=1e-12)
    paths = {c["path"] for c in cmds if c["type"] == "set_object"}
    assert {"/meshcat/robot/visuals/link1_0", "/meshcat/obstacles/obstacle_0"} <= paths
    # the path lines hold the recorded points
    (ref_line,) = [
        c for c in cmds if c["type"] == "set_object" and c["path"] == "/meshcat/paths/ee_ref"
    ]
    geom = ref_line["object"]["geometries"][0]["data"]["attributes"]["position"]
    pts = np.frombuffer(geom["array"].data, dtype=np.float32).reshape(-1, 3)
    np.testing.assert_allclose(pts, run.ee_ref[scene.schedule.sample_index], atol=1e-6)


def test_static_scene_shows_the_first_frame(scene, run):
    """Before the animation plays (autoplay off), every overlay node sits at frame 0."""
    static = {
        c["path"]: np.array(c["matrix"]).reshape(4, 4).T
        for c in scene.viewer.window.commands
        if c["type"] == "set_transform"
    }
    np.testing.assert_allclose(static["/meshcat/markers/ee"][:3, 3], run.ee[0], atol=1e-12)
    np.testing.assert_allclose(static["/meshcat/markers/ee_ref"][:3, 3], run.ee_ref[0], atol=1e-12)
    np.testing.assert_allclose(
        static["/meshcat/obstacles/obstacle_0"][:3, 3], run.obstacle_pos[0, 0], atol=1e-12
    )
    np.testing.assert_allclose(
        static["/meshcat/distance/point_s"][:3, 3], run.point_s[0], atol=1e-12
    )
    seg = static["/meshcat/distance/segment"]
    length = np.linalg.norm(run.point_obstacle[0] - run.point_s[0])
    np.testing.assert_allclose(np.linalg.norm(seg[:3, 1]), length, rtol=1e-9)  # scaled y axis
    visible = {
        c["path"]: c["value"]
        for c in scene.viewer.window.commands
        if c["type"] == "set_property" and c["property"] == "visible"
    }
    first = {0: "safe", 1: "dangerous", 2: "extreme"}[int(scene.zones[0])]
    for zone in ("safe", "dangerous", "extreme"):
        assert visible[f"/meshcat/distance/segment/{zone}"] is (zone == first)


def test_mesh_robot_in_3d(panda):
    run = make_run(panda, n=5, duration=0.5, kind="position")
    scene = build_animation(run, panda)
    objects = {c["path"] for c in scene.viewer.window.commands if c["type"] == "set_object"}
    for g in panda.visual_model.geometryObjects:
        assert f"/meshcat/robot/visuals/{g.name}" in objects
    assert scene.view == "perspective"
    tracks = clips(scene)
    data = panda.model.createData()
    gdata = panda.visual_model.createData()
    pin.forwardKinematics(panda.model, data, run.q[-1])
    pin.updateGeometryPlacements(panda.model, data, panda.visual_model, gdata)
    for gid, g in enumerate(panda.visual_model.geometryObjects):
        if g.parentJoint != 0:
            pos = tracks[f"/meshcat/robot/visuals/{g.name}"]["position"][1][-1]
            np.testing.assert_allclose(pos, gdata.oMg[gid].translation, atol=1e-12)


def test_fps_option_subsamples(run, r3):
    scene = build_animation(run, r3, fps=10, autoplay=False)
    assert len(scene.schedule) == 41 and scene.duration == pytest.approx(run.duration)
    (anim,) = [c for c in scene.viewer.window.commands if c["type"] == "set_animation"]
    assert anim["options"]["play"] is False and anim["options"]["repetitions"] >= 1
    assert all(a["clip"]["fps"] == 10 for a in anim["animations"])


def test_run_without_obstacles_has_no_distance_nodes(r3):
    run = make_run(r3, n=21, duration=1.0, obstacles=[])
    scene = build_animation(run, r3)
    assert not any(p.startswith("/meshcat/distance") for p in scene.animated)
    assert not any(p.startswith("/meshcat/obstacles") for p in scene.paths.values())
    assert (scene.zones == 0).all()


def test_single_sample_run(r3):
    scene = build_animation(make_run(r3, n=1, duration=0.0), r3)
    assert len(scene.schedule) == 1 and scene.duration == 0.0


def test_box_obstacle_and_robot_reloaded_from_the_run(r3):
    obstacles = [Box((0.3, 0.3, 0.0), size=(0.05, 0.08, 0.05)), Sphere((0.2, -0.2, 0.0), 0.03)]
    run = make_run(r3, n=11, duration=1.0, obstacles=obstacles)
    scene = build_animation(run)  # robot from meta["robot"]
    objects = {c["path"] for c in scene.viewer.window.commands if c["type"] == "set_object"}
    assert {"/meshcat/obstacles/obstacle_0", "/meshcat/obstacles/obstacle_1"} <= objects
    assert "/meshcat/obstacles/obstacle_0/zone_d1" not in objects  # no exact shell for boxes
    assert "/meshcat/obstacles/obstacle_1/zone_d1" in objects


def test_missing_thresholds_fall_back_to_solver_defaults(r3):
    from pinavoid.solver import SolverOptions

    run = make_run(r3, n=11, duration=1.0)
    run.meta = {k: v for k, v in run.meta.items() if k != "options"}
    scene = build_animation(run, r3)
    assert (scene.d1, scene.d2) == (SolverOptions().d1, SolverOptions().d2)


# --------------------------------------------------------------------- files and errors


def test_save_html_writes_atomically(run, r3, tmp_path):
    out = save_html(run, tmp_path / "sub" / "run.html", r3)
    assert out == tmp_path / "sub" / "run.html"
    text = out.read_text(encoding="utf-8")
    assert any(c["type"] == "set_animation" for c in html_commands(text))
    assert os.listdir(out.parent) == ["run.html"]  # no temporary file left behind
    size = out.stat().st_size
    assert size < 3_000_000  # Meshcat's viewer (~0.9 MB) plus a small scene


def test_save_html_from_a_run_file(run, r3, tmp_path):
    path = run.save(tmp_path / "run.npz")
    out = save_html(path, tmp_path / "run.html", r3)
    assert any(c["type"] == "set_animation" for c in html_commands(out.read_text()))


def test_save_html_unwritable_path(run, r3, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(OutputError):
        save_html(run, blocker / "run.html", r3)


def test_non_run_files_raise_run_file_error(tmp_path):
    bogus = tmp_path / "notes.npz"
    bogus.write_text("not an npz")
    with pytest.raises(RunFileError):
        save_html(bogus, tmp_path / "out.html")
    with pytest.raises(RunFileError):
        play(tmp_path / "missing.npz")  # fails before any server starts
    assert not (tmp_path / "out.html").exists()


def test_run_that_does_not_fit_the_robot(run, panda):
    with pytest.raises(InvalidInput, match=r"trajectory\.q"):
        build_animation(run, panda)


def test_obstacle_positions_that_do_not_fit_the_obstacles(r3):
    run = make_run(r3, n=11, duration=1.0)
    run.series["obstacle_pos"] = np.zeros((11, 2, 3))
    with pytest.raises(InvalidInput, match="obstacle_pos"):
        build_animation(run, r3)


def test_recording_window_has_nothing_to_open():
    with pytest.raises(ViewerError):
        RecordingWindow().open()


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_no_server_at_zmq_url_is_a_timely_viewer_error(run, r3):
    t0 = time.perf_counter()
    with pytest.raises(ViewerError, match="no Meshcat server answered"):
        play(run, r3, zmq_url=f"tcp://127.0.0.1:{_free_port()}", timeout=0.5)
    assert time.perf_counter() - t0 < 3.0


def test_port_used_by_another_program_is_a_viewer_error(run, r3):
    with socket.socket() as other:
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        t0 = time.perf_counter()
        with pytest.raises(ViewerError, match="another program"):
            play(run, r3, zmq_url=f"tcp://127.0.0.1:{port}", timeout=0.5)
        assert time.perf_counter() - t0 < 3.0


@pytest.mark.parametrize("url", ["localhost:6000", "", "tcp://"])
def test_malformed_zmq_url(run, r3, url):
    with pytest.raises(ViewerError):
        play(run, r3, zmq_url=url, timeout=0.5)


def test_play_serves_the_animation_live(run, r3):
    from pinavoid.viz import meshcat_play

    try:
        url = play(run, r3, fps=15)
        assert url.startswith("http://127.0.0.1:")
        window = meshcat_play._LIVE[-1]
        proc = window.server_proc
        assert proc is not None and proc.poll() is None
        # a second playback attaches to the same server and replaces the scene
        assert play(run, r3, zmq_url=window.zmq_url, fps=10) == url
        html = meshcat_play._LIVE[-1].get_scene()
        (anim,) = [c for c in html_commands(html) if c["type"] == "set_animation"]
        clip = anim["animations"][0]["clip"]
        assert clip["fps"] == 10 and len(clip["tracks"][0]["keys"]) == 41
    finally:
        assert stop_servers() >= 1
    assert proc.wait(timeout=5) is not None


def test_public_names_import():
    for name in pinavoid.viz.__all__:
        assert getattr(pinavoid.viz, name) is getattr(pinavoid.viz.meshcat_play, name)
    for name in pinavoid.viz.meshcat_play.__all__:
        assert hasattr(pinavoid.viz.meshcat_play, name)
    with pytest.raises(AttributeError):
        _ = pinavoid.viz.no_such_name
