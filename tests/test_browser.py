"""End to end in a real headless browser: Debian's Chromium driven by Playwright.

The exported HTML page is opened from disk (no server) and the live viewer from the
Meshcat server that :func:`pinavoid.viz.play` starts; in both, the scene graph and the
animation mixer are read through the ``viewer`` object Meshcat's page puts on ``window``.

Needs ``/usr/bin/chromium`` (``.ci/install_browser.sh``) and the ``playwright`` package
(the ``browser`` extra); never ``playwright install``. Without them the tests skip, except
under ``CI=true``, where they fail. ``PINAVOID_SCREENSHOT=docs/img/meshcat_3r.png`` writes
the README's screenshot there (default: pytest's temporary directory).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest

from pinavoid import load_robot
from pinavoid.obstacles import Sphere
from pinavoid.viz.meshcat_play import build_animation, play, save_html, stop_servers

pytestmark = pytest.mark.browser

CHROMIUM = os.environ.get("PINAVOID_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-default-apps",
    "--disable-extensions",
    "--disable-quic",
    "--disable-dev-shm-usage",
    "--no-first-run",
    "--no-default-browser-check",
]
VIEWPORT = {"width": 1280, "height": 720}
LOAD_TIMEOUT_MS = 30_000

#: JavaScript helpers injected in the page: a scene-tree lookup that never creates nodes
#: (``scene_tree.find`` does) and world positions in Meshcat's z-up frame.
HELPERS = """
window.__node = (path) => {
  let n = viewer.scene_tree;
  for (const p of path.split('/').filter(Boolean)) {
    n = n.children[p];
    if (n === undefined) return null;
  }
  return n;
};
window.__loaded = (path) => {
  const n = __node(path);
  const o = n && n.children['<object>'];
  return !!(o && (o.object.isMesh || o.object.isLine || o.object.isGroup && o.object.children.length));
};
window.__world = (path) => {
  const n = __node(path);
  if (n === null) return null;
  viewer.scene.updateMatrixWorld(true);
  const v = new MeshCat.THREE.Vector3();
  n.object.getWorldPosition(v);
  viewer.scene.worldToLocal(v);  // the scene root turns Meshcat's z-up world into y-up
  return [v.x, v.y, v.z];
};
window.__seek = (t) => {
  viewer.animator.pause();
  viewer.animator.seek(t);
  viewer.render();
  return viewer.animator.actions.map((a) => a.time);
};
"""


def _missing() -> str | None:
    missing = []
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing.append("the playwright package (pip install 'pinavoid[browser]')")
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        missing.append(f"Chromium at {CHROMIUM} (run .ci/install_browser.sh as root)")
    return " and ".join(missing) or None


class _NoBrowser:
    """Stands in for the browser under ``CI=true`` when it is missing: tests then fail."""

    def __init__(self, reason: str):
        self.reason = reason


@pytest.fixture(scope="module")
def browser():
    reason = _missing()
    if reason is not None:
        if os.environ.get("CI") == "true":
            yield _NoBrowser(reason)  # CI installs both: a missing one is a failure
            return
        pytest.skip(f"browser test needs {reason}")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture(scope="module")
def robot():
    return load_robot("planar_3r")


@pytest.fixture(scope="module")
def paper_run(robot):
    """The paper's moving-obstacle scene (scenario 3), with the safety-priority solver."""
    from pinavoid.simulate import Task, simulate
    from pinavoid.solver import SolverOptions

    obstacle = Sphere((0.085, 0.05, 0.0), 0.04, velocity=(0.045, 0.01, 0.0))
    task = Task("planar", velocity=[0.03, 0.0], duration=7.0, dt=2e-3)
    options = SolverOptions(safety_distance=0.005, multi="all")
    return simulate(robot, task, np.radians([60.0, -60.0, -120.0]), [obstacle], options)


def _open(browser, url):
    if isinstance(browser, _NoBrowser):
        pytest.fail(f"CI=true but the browser test cannot run: missing {browser.reason}")
    page = browser.new_page(viewport=VIEWPORT)
    errors = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))

    def on_console(msg):
        # the server has no favicon.ico; any other error counts
        if msg.type == "error" and not msg.location.get("url", "").endswith("/favicon.ico"):
            errors.append(f"{msg.text} ({msg.location.get('url', '')})")

    page.on("console", on_console)
    page.goto(url)
    page.wait_for_function("() => window.viewer !== undefined", timeout=LOAD_TIMEOUT_MS)
    page.evaluate(HELPERS)
    return page, errors


def _png_pixels(png: bytes) -> np.ndarray:
    from PIL import Image  # a meshcat dependency

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def test_exported_html_plays_offline(browser, paper_run, robot, tmp_path):
    html = save_html(paper_run, tmp_path / "run.html", robot)
    scene = build_animation(paper_run, robot)  # the same scene, for the expected values
    groups = {"/meshcat/robot", "/meshcat/distance/segment"}
    objects = sorted(set(scene.paths.values()) - groups)
    visuals = [f"/meshcat/robot/visuals/{g.name}" for g in robot.visual_model.geometryObjects]
    expected = objects + visuals
    page, errors = _open(browser, html.as_uri())
    try:
        # wait until every mesh and line is loaded and the animation is bound
        page.wait_for_function(
            "([paths, n]) => paths.every(__loaded) && viewer.animator.actions.length === n",
            arg=[expected, len(scene.animated)],
            timeout=LOAD_TIMEOUT_MS,
        )
        state = page.evaluate(
            """() => {
              const canvas = document.querySelector('canvas');
              const gl = viewer.renderer.getContext();
              return {
                canvas: canvas !== null && canvas.width > 0 && canvas.height > 0,
                webgl: gl instanceof WebGLRenderingContext || gl instanceof WebGL2RenderingContext,
                drawing: canvas === viewer.renderer.domElement,
                duration: viewer.animator.duration,
                scrubber_max: viewer.animator.time_scrubber.__max,
                camera: viewer.camera.type,
                clip_durations: viewer.animator.actions.map((a) => a.getClip().duration),
              };
            }"""
        )
        assert state["canvas"] and state["webgl"] and state["drawing"]
        assert state["camera"] == "OrthographicCamera"  # top view of a planar run
        assert state["duration"] == pytest.approx(paper_run.duration, abs=1e-6)
        assert state["scrubber_max"] == pytest.approx(paper_run.duration, abs=1e-6)
        assert max(state["clip_durations"]) == pytest.approx(paper_run.duration, abs=1e-6)

        # seeking moves the robot's own end-effector geometry along the recorded path
        (ee_geom,) = [
            g.name for g in robot.visual_model.geometryObjects if g.parentFrame == robot.ee_frame_id
        ]
        sched = scene.schedule
        seen = []
        for f in (0, len(sched) // 3, 2 * len(sched) // 3, len(sched) - 1):
            times = page.evaluate("(t) => __seek(t)", float(sched.times[f]))
            assert times and all(t == pytest.approx(sched.times[f], abs=1e-6) for t in times)
            j = sched.sample_index[f]
            got = {
                name: np.array(page.evaluate("(p) => __world(p)", path))
                for name, path in (
                    ("ee", f"/meshcat/robot/visuals/{ee_geom}"),
                    ("marker", "/meshcat/markers/ee"),
                    ("obstacle", "/meshcat/obstacles/obstacle_0"),
                )
            }
            np.testing.assert_allclose(got["ee"], paper_run.ee[j], atol=1e-5)
            np.testing.assert_allclose(got["marker"], paper_run.ee[j], atol=1e-5)
            np.testing.assert_allclose(got["obstacle"], paper_run.obstacle_pos[j, 0], atol=1e-5)
            zone = int(scene.zones[f])
            visible = page.evaluate(
                """() => ['safe', 'dangerous', 'extreme'].map(
                     (z) => __node('/meshcat/distance/segment/' + z).object.visible)"""
            )
            assert visible == [z == zone for z in range(3)]
            seen.append(got["ee"])
        assert np.linalg.norm(seen[-1] - seen[0]) > 0.1  # the end effector travelled 0.2 m

        # what is drawn changes too: compare rendered pixels at the start and at the end
        page.evaluate("(t) => __seek(t)", 0.0)
        first = _png_pixels(page.screenshot())
        page.evaluate("(t) => __seek(t)", float(paper_run.duration))
        last = _png_pixels(page.screenshot())
        assert first.std() > 5.0  # not a blank canvas
        assert np.mean(np.any(first != last, axis=2)) > 0.002

        # the README picture: mid-run, as the arm gives way to the obstacle
        page.evaluate("(t) => __seek(t)", 0.45 * paper_run.duration)
        shot = Path(os.environ.get("PINAVOID_SCREENSHOT") or tmp_path / "meshcat_3r.png")
        shot.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(shot))
        assert shot.stat().st_size > 10_000
        assert not errors, errors
    finally:
        page.close()


def test_live_viewer_receives_the_animation(browser, paper_run, robot):
    try:
        url = play(paper_run, robot, fps=20)
        page, errors = _open(browser, url)
        try:
            page.wait_for_function(
                "() => viewer.animator.actions.length > 0 && __loaded('/meshcat/obstacles/obstacle_0')",
                timeout=LOAD_TIMEOUT_MS,
            )
            duration = page.evaluate("() => viewer.animator.duration")
            assert duration == pytest.approx(paper_run.duration, abs=1e-6)
            start = page.evaluate("() => (__seek(0), __world('/meshcat/markers/ee'))")
            end = page.evaluate("(t) => (__seek(t), __world('/meshcat/markers/ee'))", duration)
            np.testing.assert_allclose(start, paper_run.ee[0], atol=1e-5)
            np.testing.assert_allclose(end, paper_run.ee[-1], atol=1e-5)
            assert not errors, errors
        finally:
            page.close()
    finally:
        stop_servers()
