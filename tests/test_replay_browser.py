"""The HTML replay in a real headless browser: it renders, offline, and it animates.

Needs Chromium (Debian: ``apt-get install -y chromium``); skipped without it unless
``SOTSEQ_REQUIRE_BROWSER=1``, in which case a missing browser is an error. Set
``SOTSEQ_CHROMIUM`` to use another Chromium / Chrome binary.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from sotseq.outputs.browser import FLAGS as BROWSER_FLAGS
from sotseq.outputs.replay import ReplayObject, write_replay
from sotseq.robot.model import load_robot

pytestmark = pytest.mark.slow  # compiled kernels, Talos, optimizations

WIDTH, HEIGHT = 800, 600
DURATION = 1.2

FLAGS = [*BROWSER_FLAGS, f"--window-size={WIDTH},{HEIGHT}", "--virtual-time-budget=10000"]


@pytest.fixture(scope="module")
def replay(tmp_path_factory) -> Path:
    full = load_robot("talos")
    robot = load_robot("talos", [n for n in full.joint_names if n.startswith("leg")])
    n = 30
    times = np.linspace(0.0, DURATION, n)
    s = times / DURATION
    qs = np.repeat(robot.q_reference[None], n, axis=0)
    qs[:, robot.joint_index("arm_left_1_joint")] -= 1.2 * s
    qs[:, robot.joint_index("arm_left_4_joint")] -= 1.0 * s
    qs[:, robot.joint_index("torso_1_joint")] += 0.6 * s
    box = np.eye(4)
    box[:3, 3] = [0.7, 0.0, 0.8]
    can = np.repeat(np.eye(4)[None], n, axis=0)
    can[:, :3, 3] = np.column_stack([np.full(n, 0.6), 0.4 - 0.3 * s, np.full(n, 1.0)])
    objects = [
        ReplayObject("table", {"box": [0.4, 0.8, 0.05]}, box, (0.85, 0.55, 0.15, 1.0)),
        ReplayObject("can", {"cylinder": [0.04, 0.15]}, can, (0.9, 0.1, 0.1, 1.0)),
    ]
    path = tmp_path_factory.mktemp("replay") / "replay.html"
    return write_replay(path, robot, times, qs, objects)


def _run(chromium: str, workdir: Path, name: str, url: str, *args: str) -> str:
    profile = workdir / f"profile-{name}"
    cmd = [chromium, *FLAGS, f"--user-data-dir={profile}", *args, url]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=False)
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    if proc.returncode != 0:
        pytest.fail(f"{' '.join(cmd)} exited with {proc.returncode}:\n{proc.stderr[-3000:]}")
    return proc.stdout


def _screenshot(chromium: str, replay: Path, tmp_path: Path, t: float) -> np.ndarray:
    png = tmp_path / f"t{t:g}.png"
    url = f"{replay.as_uri()}#t={t:g}&gui=0"
    _run(chromium, tmp_path, f"t{t:g}", url, f"--screenshot={png}")
    assert png.is_file(), f"no screenshot written for {url}"
    image = imread(png)
    if image.dtype == np.uint8:
        image = image / 255.0
    return np.asarray(image[..., :3], dtype=float)


def _robot_pixels(image: np.ndarray) -> np.ndarray:
    """Light grey, unsaturated pixels: the robot (the background is a blue gradient)."""
    spread = image.max(axis=2) - image.min(axis=2)
    return (spread < 0.08) & (image.mean(axis=2) > 0.35)


def _red_pixels(image: np.ndarray) -> np.ndarray:
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return (r > 0.45) & (g < 0.25) & (b < 0.25)


def test_page_scripts_run_offline(chromium, replay, tmp_path):
    dom = _run(chromium, tmp_path, "dom", f"{replay.as_uri()}#t=0.5", "--dump-dom")
    # Set by the page once every MeshCat command ran and the animation is loaded.
    assert 'data-sotseq-ready="1"' in dom


def test_scene_renders_and_animates(chromium, replay, tmp_path):
    start = _screenshot(chromium, replay, tmp_path, 0.0)
    end = _screenshot(chromium, replay, tmp_path, DURATION)
    for image in (start, end):
        assert image.shape == (HEIGHT, WIDTH, 3)
        assert image.std() > 0.05, "blank screenshot (WebGL did not render?)"
        assert _robot_pixels(image).mean() > 0.02, "no robot in view"
        assert _red_pixels(image).sum() > 100, "the red cylinder is not in view"
    changed = np.abs(start - end).max(axis=2) > 0.1
    assert changed.mean() > 0.005, "the two animation times look the same"
