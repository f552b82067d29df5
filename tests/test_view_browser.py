"""The view in a real browser: headless Chromium (Debian's package; .ci/run installs it where apt
is available) loads the page, the screenshot shows the arm where the camera puts it, and after
the target moves (viser's server API; the arm follows with the controller) the arm has moved."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import ccik
from ccik.view.browser import find_chromium, read_png, screenshot

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(__import__("importlib").util.find_spec("viser") is None,
                       reason="viser is not installed (pip install 'ccik[view]')"),
    pytest.mark.skipif(find_chromium() is None,
                       reason="no Chromium: apt-get install chromium (.ci/run does where apt-get is available)"),
]

W, H = 1100, 760


def _amber(img: np.ndarray) -> np.ndarray:
    """Pixels of the backbone's amber (230, 140, 20) under the scene's shading (measured: from
    (175, 117, 63) in shade to (244, 204, 123) in highlight): red ahead of green ahead of blue,
    green 50–90 % of red, blue under 65 % of green. The frames' and gizmo's red, green and blue
    axes, the grid's greys, the pink of a muscle at its limit and the panel's blue are not."""
    r, g, b = (img[..., k].astype(float) for k in range(3))
    mask = (r > 120) & (g > 0.5 * r) & (g < 0.9 * r) & (b < 0.65 * g) & (r - b > 80)
    mask[:170, :330] = False  # Chromium's "software WebGL" notice (an orange bar)
    mask[:, W - 340:] = False  # the GUI panel
    return mask


def _project(points: np.ndarray, position, look_at, fov: float) -> np.ndarray:
    """Pixel coordinates (N, 2) (x right, y down) of world points under a perspective camera
    at `position` looking at `look_at`, +z up, vertical field of view `fov` [rad]."""
    C, A = np.asarray(position, float), np.asarray(look_at, float)
    f = (A - C) / np.linalg.norm(A - C)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = points - C
    x, y, z = d @ r, d @ u, d @ f
    t = math.tan(fov / 2)
    xn, yn = x / (z * t * (W / H)), y / (z * t)
    return np.stack([(xn + 1) / 2 * W, (1 - yn) / 2 * H], axis=1)


def _check_arm_drawn(img, backbone, camera):
    mask = _amber(img)
    ys, xs = np.nonzero(mask)
    assert xs.size > 300, f"only {xs.size} backbone-coloured pixels"
    px = _project(backbone, *camera)
    # where the arm is, there is amber: most centreline points have an amber pixel within 8 px
    near = [mask[max(0, int(y) - 8):int(y) + 9, max(0, int(x) - 8):int(x) + 9].any() for x, y in px[::5]]
    assert np.mean(near) > 0.8, f"amber along only {np.mean(near):.0%} of the projected backbone"
    # and the amber is on the arm: within 25 px of the projected centreline
    pts = np.stack([xs, ys], 1)[:: max(1, xs.size // 2000)]
    dist = np.min(np.linalg.norm(pts[:, None, :] - px[None, :, :], axis=2), axis=1)
    assert np.mean(dist < 25) > 0.95, f"{np.mean(dist >= 25):.0%} of the amber pixels are off the arm"
    return np.array([xs.mean(), ys.mean()])


def _rendered(url, path, tries: int = 3):
    """A screenshot once the scene is drawn: on a loaded machine the software-WebGL page can be
    captured before its first frame (a white page); up to `tries` captures, 2 s apart."""
    for k in range(tries):
        img = read_png(screenshot(url, path, width=W, height=H, timeout=240))
        if _amber(img).sum() > 300 or k == tries - 1:
            return img
        time.sleep(2.0)
    return img


def test_browser_shows_the_arm_and_it_follows_the_target(tmp_path):
    from ccik.view import Viewer
    from ccik.view.app import ViewApp

    model = ccik.make_model(ccik.load_robot("octarm"), "allen")
    viewer = Viewer(model)
    app = None
    try:
        cam = viewer.server.initial_camera
        camera = (np.array(cam.position), np.array(cam.look_at), float(cam.fov))
        first = _rendered(viewer.url, tmp_path / "one.png")
        straight = viewer.arm.shape.backbone.copy()
        c1 = _check_arm_drawn(first, straight, camera)

        app = ViewApp(viewer)  # the arm follows the target with the controller
        goal = np.array([0.30, 0.15, 0.62])
        viewer.target = goal  # the gizmo, moved through viser's server API
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and np.linalg.norm(viewer.tip[:3, 3] - goal) > 1e-3:
            time.sleep(0.1)
        assert np.linalg.norm(viewer.tip[:3, 3] - goal) <= 1e-3, "the arm did not reach the target"
        app.close()
        bent = viewer.arm.shape.backbone.copy()
        second = _rendered(viewer.url, tmp_path / "two.png")
        c2 = _check_arm_drawn(second, bent, camera)
    finally:
        if app is not None:
            app.close()
        viewer.close()
    # the arm moved in the picture, the way the projection says it should
    expected = _project(bent, *camera).mean(axis=0) - _project(straight, *camera).mean(axis=0)
    moved = c2 - c1
    assert np.linalg.norm(moved) > 30, f"the arm's pixels moved only {moved}"
    assert np.dot(moved, expected) / (np.linalg.norm(moved) * np.linalg.norm(expected)) > 0.8
