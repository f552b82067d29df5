"""The README's picture of `ccik view`: `python -m ccik.view.screenshot --out docs/figures/view.png`.

Serves the octarm view with the page's controls (as `ccik view` does), bends the arm with IK to
a target beside it, puts the gizmo there, and photographs the page with headless Chromium.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

# A target on the octarm's side [m], base frame: reachable, and the bend shows all three sections.
TARGET = (0.32, 0.18, 0.62)


def make(out, robot: str = "octarm", model: str = "allen", width: int = 1280, height: int = 800) -> str:
    from .. import load_robot, make_model
    from ..ik import solve_ik
    from .app import ViewApp
    from .browser import screenshot
    from .viewer import Viewer

    m = make_model(load_robot(robot), model)
    viewer = Viewer(m)
    app = None
    try:
        app = ViewApp(viewer)
        app.mode.value = "IK on release"  # the picture holds still: no controller thread moving the arm
        r = solve_ik(m, np.array(TARGET))
        viewer.show(r.q)
        viewer.target = np.array(TARGET)
        return str(screenshot(viewer.url, out, width=width, height=height))
    finally:
        if app is not None:
            app.close()
        viewer.close()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m ccik.view.screenshot", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--robot", default="octarm")
    p.add_argument("--model", default="allen")
    args = p.parse_args(argv)
    print(f"wrote {make(args.out, args.robot, args.model)}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
