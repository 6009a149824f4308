"""The browser viewer (``cotransport_env.report.view``): the replay data, its frame conversion, and
the served scene in headless Chromium.

The replay tests need only NumPy and SciPy.  The browser test needs the ``view`` extra (viser,
in its own venv: docs/viewer.md), selenium, and the Debian packages ``chromium`` and
``chromium-driver``; it skips cleanly without them (CI's ``.ci/run`` installs them and makes a
missing one a failure).
"""

import importlib.util
import io
import os
import shutil
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cotransport_env.config import load_config
from cotransport_env.envs.raster import FLIP
from cotransport_env.report.view import record_replay
from train.view import make_policy, parse_args


@pytest.fixture(scope="module")
def replay():
    cfg = load_config("cluttered")
    return record_replay(cfg, make_policy("residual", cfg), seed=0, steps=60, every=5)


def test_replay_keeps_every_kth_step_of_a_rigid_assembly(replay):
    cfg = load_config("cluttered")
    N = cfg.attachments.num_quadrotors
    assert replay.num_robots == N and replay.thrust.shape == (12, N, 4)
    assert np.allclose(replay.time, cfg.sim.control_dt * np.arange(5, 61, 5))
    assert replay.obstacles.shape == (len(cfg.obstacles), 2, 3)
    # Rigid: every pairwise robot distance equals that of the attachments, at every step.
    want = np.linalg.norm(replay.attach[:, None] - replay.attach[None], axis=-1)
    for j in range(len(replay.time)):
        c = replay.robot_positions(j)
        assert np.allclose(np.linalg.norm(c[:, None] - c[None], axis=-1), want, atol=1e-9)
    # Rotations are proper and the thrusts inside [0, f_max].
    assert np.allclose(np.linalg.det(replay.rotation), 1.0)
    assert (replay.thrust >= 0).all() and (replay.thrust <= replay.f_max + 1e-12).all()


def test_shown_pose_maps_body_points_to_flipped_world_points(replay):
    """A node at ``F p`` with rotation ``wxyz`` shows body point ``F b`` at ``F (p + R b)``."""
    from cotransport_env.report.view import _wxyz

    rng = np.random.default_rng(0)
    for j in (0, len(replay.time) - 1):
        p, R = replay.position[j], replay.rotation[j]
        w, x, y, z = _wxyz(R)
        shown = Rotation.from_quat([x, y, z, w])
        b = rng.normal(size=(5, 3))
        assert np.allclose(p * FLIP + shown.apply(b * FLIP), (p + b @ R.T) * FLIP, atol=1e-12)


def test_bad_policy_is_refused_by_name():
    with pytest.raises(SystemExit):
        parse_args(["--policy", "nope"])
    with pytest.raises(ValueError, match="every .*allowed: an integer >= 1"):
        record_replay(load_config("paper_8quad"), None, every=0)


def _browser_or_skip():
    """Chromium and its driver; without them a skip, or a failure under
    ``COTRANSPORT_REQUIRE_BROWSER=1`` (CI's ``.ci/run``, which installs them, so that the test
    cannot pass there by skipping)."""
    give_up = pytest.fail if os.environ.get("COTRANSPORT_REQUIRE_BROWSER") == "1" else pytest.skip
    for module in ("viser", "selenium", "PIL"):
        if importlib.util.find_spec(module) is None:
            give_up(f"{module} is not installed (the view extra: docs/viewer.md)")
    browser, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if browser is None or driver is None:
        give_up("headless Chromium needs the Debian packages chromium and chromium-driver")
    return browser, driver


def _screenshot(chrome, tries=12):
    """A PNG of the page; chromedriver gives up after 10 s when software WebGL keeps the
    renderer busy on a loaded machine, so try again."""
    from selenium.common.exceptions import TimeoutException

    for _ in range(tries - 1):
        try:
            return chrome.get_screenshot_as_png()
        except TimeoutException:
            time.sleep(2)
    return chrome.get_screenshot_as_png()


@pytest.mark.slow
def test_headless_chromium_shows_the_scene(replay, tmp_path):
    browser, driver = _browser_or_skip()
    from PIL import Image
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    from cotransport_env.report.view import serve

    scene = serve(replay, port=8097)
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for flag in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                 "--window-size=800,700", "--force-device-scale-factor=1",
                 "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--ignore-gpu-blocklist"):
        options.add_argument(flag)
    options.page_load_strategy = "none"  # the page keeps its websocket open
    chrome = webdriver.Chrome(service=Service(driver), options=options)
    chrome.set_script_timeout(300)
    chrome.set_page_load_timeout(300)  # chromedriver waits on a busy renderer this long
    try:
        chrome.get("http://127.0.0.1:8097")
        deadline = time.monotonic() + 120
        while not scene.server.get_clients() and time.monotonic() < deadline:
            time.sleep(0.5)
        assert scene.server.get_clients(), "the page connected to the server"
        scene.slider.value = len(replay.time) - 1  # pose at the end: the flown path is drawn
        time.sleep(8)  # the client builds the scene (WebGL through SwiftShader)
        png = _screenshot(chrome)
        page = chrome.execute_script("return document.body.innerText")
        inputs = chrome.execute_script(
            "return Array.from(document.querySelectorAll('input')).map(e => e.value)")
    finally:
        chrome.quit()
        names = scene.node_names()
        scene.server.stop()
    (tmp_path / "viewer.png").write_bytes(png)
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(float)
    assert img.shape[0] >= 300 and img.shape[1] >= 600
    # Not blank: a uniform page has zero variance; the scene has grid, boxes and bodies.
    assert img.std() > 5, f"pixel standard deviation {img.std():.2f}"
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50, "more than a few flat colours"
    bodies = {n for n in names if n.startswith("/bodies/") and n.count("/") == 2}
    want = {"/bodies/payload"} | {f"/bodies/robot_{i}" for i in range(replay.num_robots)}
    assert bodies == want and len(bodies) == replay.num_robots + 1
    boxes = {n for n in names if n.startswith("/obstacles/")}
    assert boxes == {f"/obstacles/box_{k}" for k in range(len(replay.obstacles))}
    assert {"/thrust", "/reference", "/flown", "/reference_now"} <= set(names)
    # The page shows the replay's controls, moved by the server to the last kept step.
    assert "Connected" in page and "step" in page and "play" in page, page
    assert str(len(replay.time) - 1) in inputs and f"{replay.time[-1]:.2f}" in inputs, inputs
