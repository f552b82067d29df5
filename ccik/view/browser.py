"""Screenshots of the view with headless Chromium (the README's figure, the browser tests)."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from ..outputs import atomic_write_bytes

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
# WebGL without a GPU: ANGLE on SwiftShader, Chromium's software renderer (the only GL that works
# headless on a machine without a display or GPU).
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--hide-scrollbars", "--no-first-run", "--disable-extensions",
         "--disable-dev-shm-usage", "--mute-audio")


def find_chromium() -> str | None:
    """The path of a Chromium (or Chrome) executable, or None."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def screenshot(url: str, out, width: int = 1280, height: int = 800, budget_ms: int = 8000,
               timeout: float = 120.0, chromium: str | None = None) -> Path:
    """Load `url` in headless Chromium and write a PNG of width × height to `out` (a new file
    renamed into place). budget_ms: the page's virtual time before the picture (the page loads,
    connects its websocket and renders within it). RuntimeError if Chromium is missing, fails,
    or takes longer than `timeout` [s]."""
    exe = chromium or find_chromium()
    if exe is None:
        raise RuntimeError("no Chromium found (apt-get install chromium)")
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix="ccik-chromium-") as tmp:
        shot = Path(tmp) / "shot.png"
        cmd = [exe, *FLAGS, f"--user-data-dir={tmp}/profile", f"--window-size={width},{height}",
               f"--virtual-time-budget={budget_ms}", f"--screenshot={shot}", url]
        env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env,
                                  stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"Chromium took longer than {timeout:g} s for {url}") from None
        if proc.returncode != 0 or not shot.is_file():
            tail = " ".join(proc.stderr.strip().splitlines()[-2:])[:300]
            raise RuntimeError(f"Chromium failed (exit {proc.returncode}) for {url}: {tail}")
        atomic_write_bytes(out, shot.read_bytes())
    return out


def read_png(path):
    """(H, W, 3) uint8 pixels of a PNG (through imageio, which viser depends on)."""
    import imageio.v3 as iio
    import numpy as np

    a = np.asarray(iio.imread(path))
    return a[..., :3] if a.ndim == 3 else np.repeat(a[..., None], 3, axis=2)
