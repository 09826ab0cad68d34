"""The live meshcat view in a real browser: ``python -m evaluation.view --keep-open`` seen by headless Chromium.

The test screenshots the live page and, for comparison, a meshcat page with the same floor and camera but no
robot (a second meshcat server fed by :func:`sim.view.build_scene` with the robot deleted). Where the two
differ is what the robot draws: it must be a blob of a fair size, near the middle of the view, so that the
check fails both when the robot is missing and when the camera does not frame it. WebGL runs on SwiftShader
(software), so no GPU or display is needed; without a chromium binary the test is skipped.
"""

from __future__ import annotations

import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from urllib.parse import urlparse

import numpy as np
import pytest

meshcat = pytest.importorskip("meshcat")

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="no chromium or chromium-browser on PATH (Debian / Ubuntu: apt-get install chromium)")

REPO = Path(__file__).resolve().parents[1]
WIDTH, HEIGHT = 1000, 700
BUDGETS_MS = (3000, 6000, 12000)
"""Virtual time given to the page per try: it loads meshcat's script, then the scene arrives by websocket."""


def screenshot(url: str, path: Path, budget_ms: int) -> np.ndarray:
    """The page at ``url`` as an HxWx3 float array, rendered by headless Chromium (WebGL on SwiftShader)."""
    from PIL import Image

    profile = path.with_suffix(".profile")
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-dev-shm-usage", "--no-first-run",
           "--disable-extensions", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars",
           f"--user-data-dir={profile}", f"--window-size={WIDTH},{HEIGHT}", f"--virtual-time-budget={budget_ms}",
           f"--screenshot={path}", url]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        shutil.rmtree(profile, ignore_errors=True)
    assert path.exists(), f"chromium wrote no screenshot (exit {proc.returncode}):\n{out[-2000:]}"
    return np.asarray(Image.open(path).convert("RGB"), dtype=float)


def robot_blob(with_robot: np.ndarray, without: np.ndarray):
    """(fraction of the view, bounding box (top, bottom, left, right) in pixels) of what the robot draws."""
    from scipy import ndimage

    changed = np.abs(with_robot - without).max(axis=2) > 30
    # an opening drops thin slivers (a floor tile edge a pixel off); the robot's limbs are tens of pixels wide
    changed = ndimage.binary_opening(changed, structure=np.ones((5, 5), dtype=bool))
    if not changed.any():
        return 0.0, None
    rows, cols = np.nonzero(changed)
    return float(changed.mean()), (rows.min(), rows.max(), cols.min(), cols.max())


def framed(fraction: float, box) -> bool:
    """The robot is drawn, fills a fair part of the view's height, and sits near its middle."""
    if box is None or not 0.015 < fraction < 0.5:
        return False
    top, bottom, left, right = box
    centre_y, centre_x = (top + bottom) / 2 / HEIGHT, (left + right) / 2 / WIDTH
    return (bottom - top) / HEIGHT > 0.35 and abs(centre_y - 0.5) < 0.2 and abs(centre_x - 0.5) < 0.2


def port_open(url: str) -> bool:
    parsed = urlparse(url)
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex((parsed.hostname, parsed.port)) == 0


class LiveView:
    """``python -m evaluation.view --keep-open`` as a subprocess, its output read by a thread."""

    def __init__(self):
        self.lines: queue.Queue[str] = queue.Queue()
        self.log: list[str] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "evaluation.view", "--controller", "stand", "--speed", "0", "--duration", "0.3",
             "--keep-open"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
            # a shell's background job (e.g. `.ci/run &`) ignores SIGINT, and the child would inherit that
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line)
        self.lines.put("")  # end of output

    def wait_for(self, pattern: str, timeout_s: float = 60.0) -> re.Match:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            self.log.append(line)
            if (match := re.search(pattern, line)) is not None:
                return match
            if line == "":
                break
        raise AssertionError(f"evaluation.view never printed {pattern!r}:\n{''.join(self.log)}")

    def stop(self) -> int:
        """Ctrl-C, as a user ends ``--keep-open``; killed if it does not end."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


@pytest.fixture
def live_view():
    view = LiveView()
    try:
        yield view
    finally:
        view.stop()


@pytest.fixture
def empty_scene():
    """A meshcat server with the live view's floor and camera but no robot; yields its URL."""
    from sim.robot import load_model
    from sim.view import build_scene

    vis = meshcat.Visualizer()
    try:
        vis.delete()
        build_scene(vis, load_model())
        vis["robot"].delete()
        yield vis.url()
    finally:
        server = vis.window.server_proc
        server.kill()
        server.wait()


def test_live_view_draws_the_framed_robot_in_a_browser(live_view, empty_scene, tmp_path):
    url = live_view.wait_for(r"meshcat: (\S+)").group(1)
    live_view.wait_for(r"live view kept open")
    tries = []
    for attempt, budget in enumerate(BUDGETS_MS):
        robot_png, empty_png = tmp_path / f"live{attempt}.png", tmp_path / f"empty{attempt}.png"
        with_robot = screenshot(url, robot_png, budget)
        without = screenshot(empty_scene, empty_png, budget)
        assert without.std() > 10, f"the empty scene did not render (no WebGL in headless chromium?): {empty_png}"
        fraction, box = robot_blob(with_robot, without)
        tries.append(f"{budget} ms: robot covers {fraction:.1%}, box (top, bottom, left, right) {box}: "
                     f"{robot_png} vs {empty_png}")
        if framed(fraction, box):
            break
    else:
        pytest.fail("the robot is not drawn, or not framed, in the live view:\n" + "\n".join(tries))
    # Ctrl-C ends --keep-open cleanly, and meshcat's server process goes with it
    assert live_view.stop() == 0, "".join(live_view.log)
    deadline = time.monotonic() + 10
    while port_open(url) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not port_open(url), f"meshcat's server still serves {url} after the view ended"
