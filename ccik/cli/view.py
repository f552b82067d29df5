"""`ccik view`: a live 3-D view of a robot in the browser (viser; pip install 'ccik[view]').

The page shows the arm (backbone tube, spacer disks, actuator paths, base and tip frames), a target
gizmo the arm follows (resolved-rate controller at --rate Hz, or IK on release), FK sliders, and
the actuator lengths and pressures against their limits. --play replays a saved tracking run,
--compare overlays a second robot. Serves 127.0.0.1 (this machine) unless --host says otherwise.
"""

from __future__ import annotations

import ast
import signal
import sys
import threading
import time
from pathlib import Path

from .common import add_robot_model_args, model_options

MAX_SPEED = 1000.0  # the fastest replay (× real time) --speed takes (as Viewer.play)


def register(sub):
    p = sub.add_parser("view", help="live 3-D view in the browser (needs ccik[view])")
    add_robot_model_args(p)
    p.set_defaults(robot=None, model=None)  # octarm and allen, or the --play run's
    add_view_args(p)
    p.add_argument("--no-browser", action="store_true", help="do not open a browser tab; print the address")
    p.add_argument("--play", default=None, metavar="RUN.json",
                   help="replay a saved tracking run (the DIR/TRAJ.json of `ccik track TRAJ --out DIR`)")
    p.add_argument("--speed", type=_speed, default=1.0,
                   help=f"--play: replay speed (1 = real time; at most {MAX_SPEED:g})")
    p.add_argument("--compare", default=None, metavar="ROBOT",
                   help="overlay a second robot (bundled name or TOML), e.g. the nominal one under a fitted one")
    p.add_argument("--rate", type=_rate, default=50.0, metavar="HZ",
                   help="controller steps per second when the arm follows the target (default 50)")
    p.set_defaults(handler=run)


def add_view_args(p):
    """--host and --port (also for `ccik track --view` and `ccik workspace --view`)."""
    p.add_argument("--host", default="127.0.0.1",
                   help="address to serve the view on (default 127.0.0.1: this machine only; another address, "
                        "e.g. 0.0.0.0, lets every machine that reaches it see the view and move the arm)")
    p.add_argument("--port", type=_port, default=None, help="port (default: the first free one from 8080 up)")


def _port(text: str) -> int:
    import argparse

    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--port needs a whole number, got {text!r}") from None
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"--port must be within 1..65535, got {v}")
    return v


def _speed(text: str) -> float:
    import argparse
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed needs a number, got {text!r}") from None
    if not (math.isfinite(v) and 0 < v <= MAX_SPEED):
        raise argparse.ArgumentTypeError(f"--speed must be within (0, {MAX_SPEED:g}], got {text}")
    return v


def _rate(text: str) -> float:
    import argparse
    import math

    from ..view.app import MAX_RATE, MIN_RATE

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--rate needs a number [Hz], got {text!r}") from None
    if not (math.isfinite(v) and MIN_RATE <= v <= MAX_RATE):
        raise argparse.ArgumentTypeError(f"--rate must be within {MIN_RATE:g}..{MAX_RATE:g} Hz, got {text}")
    return v


def _model_of_run(text: str) -> tuple[str, dict]:
    """(name, options) of a run's controller model, as TrackingResult names it ("godage {'order': 4}")."""
    name, _, rest = text.strip().partition(" ")
    options = {}
    rest = rest.split(" [")[0].strip()
    if rest:
        try:
            options = ast.literal_eval(rest)
        except (ValueError, SyntaxError):
            options = {}
    return name, options if isinstance(options, dict) else {}


def start_viewer(model, args, what: str, announce: bool = True):
    """A Viewer on --host/--port, with the one line that says where (and what a non-local host
    exposes); announce=False: the caller prints it (announce_viewer) when the view is ready."""
    from ..view import Viewer

    viewer = Viewer(model, host=args.host, port=args.port)
    if announce:
        announce_viewer(viewer, args, what)
    return viewer


def announce_viewer(viewer, args, what: str) -> None:
    note = "" if args.host in ("127.0.0.1", "localhost", "::1") else (
        f" (bound to {args.host}: anyone who can reach this address sees the view and can move its controls)")
    print(f"ccik {what}: serving {viewer.url}{note}", flush=True)


def serve(viewer, what: str, until_tabs_close: bool = False) -> int:
    """Block until Ctrl-C (or SIGTERM); with until_tabs_close also until the last browser tab
    closes. A closed tab is one line on stderr, never a traceback; nothing after "stopped"."""
    closed = threading.Event()
    stopped = threading.Event()
    viewer._tab_line = None  # the streaming run's line (live_view) gives way to this one
    @viewer.server.on_client_disconnect
    def _(_client):
        if stopped.is_set():
            return
        left = len(viewer.server.get_clients())
        more = f"; still serving {viewer.url} (Ctrl-C to stop)" if not until_tabs_close else ""
        print(f"ccik {what}: a browser tab closed ({left} open){more}", file=sys.stderr, flush=True)
        if until_tabs_close and left == 0:
            closed.set()

    if until_tabs_close and not viewer.server.get_clients():
        closed.set()  # the last tab closed before we listened
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        while not closed.wait(0.2):
            pass
    except KeyboardInterrupt:
        stopped.set()
        print(f"ccik {what}: stopped", file=sys.stderr, flush=True)
    finally:
        stopped.set()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 0


def _interrupt(*_):
    raise KeyboardInterrupt


def run(args) -> int:
    from ..model import make_model
    from ..robot_file import load_robot
    from ..view import load_run
    from ..view.app import ViewApp
    from ..view.server import open_browser

    run_data = load_run(args.play) if args.play else None
    robot_given = args.robot is not None
    if args.robot is None:
        source = run_data.robot_source if run_data is not None else None
        args.robot = source if source and source != "<code>" and Path(source).is_file() else (
            run_data.robot if run_data is not None else "octarm")
    options = model_options(args) if args.model is not None else {}
    if args.model is None:
        args.model, options = _model_of_run(run_data.model) if run_data is not None else ("allen", {})
    robot = load_robot(args.robot)
    if run_data is not None and robot_given and robot.name != run_data.robot:
        raise ValueError(f"--play {args.play}: the run is of robot {run_data.robot!r}, --robot {args.robot} is "
                         f"{robot.name!r}; leave --robot out to replay it on its own robot")
    model = make_model(robot, args.model, **options)
    other = make_model(load_robot(args.compare), args.model, **options) if args.compare else None
    if other is not None and other.n_actuators != model.n_actuators:
        raise ValueError(f"--compare {args.compare}: {other.robot.name} has {other.n_actuators} actuators, "
                         f"{robot.name} {model.n_actuators}: overlaid robots need the same actuators")
    viewer = start_viewer(model, args, "view", announce=False)
    app = None
    try:
        if other is not None:
            viewer.compare(other)
        if run_data is not None:
            viewer.play(run_data, speed=args.speed)
        else:
            app = ViewApp(viewer, rate=args.rate)  # its controller built (and compiled) first
        announce_viewer(viewer, args, "view")
        if not args.no_browser and not open_browser(viewer.url):
            print(f"ccik view: open {viewer.url} in a browser", file=sys.stderr, flush=True)
        return serve(viewer, "view")
    finally:
        if app is not None:
            app.close()
        viewer.close()


def wait_for_browser(viewer, what: str, timeout: float = 15.0) -> bool:
    """Open a tab (where a display allows) and wait for one to connect, at most `timeout` [s]."""
    from ..view.server import open_browser

    if not open_browser(viewer.url):
        print(f"ccik {what}: open {viewer.url} in a browser (starting in {timeout:g} s or when it connects)",
              file=sys.stderr, flush=True)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if viewer.server.get_clients():
            return True
        time.sleep(0.05)
    return False


def _tab_lines(viewer, what: str) -> None:
    """While a run streams: a closed tab is one line on stderr (the run goes on)."""
    def line(_client):
        if getattr(viewer, "_tab_line", None) is line and not viewer.closed:
            left = len(viewer.server.get_clients())
            print(f"ccik {what}: a browser tab closed ({left} open); the run goes on", file=sys.stderr, flush=True)

    viewer._tab_line = line
    viewer.server.on_client_disconnect(line)


def check_reachable(model, trajectory) -> None:
    """UnreachableTrajectoryError (as `track` raises it) before a view serves anything."""
    import math

    from ..control.tracking import UnreachableTrajectoryError, check_reach_details, default_reach_tol

    bad = check_reach_details(model, trajectory)
    if bad:
        t, p, d, _ = bad[0]
        tol = default_reach_tol(model.robot)
        where = (f"{d * 1e3:.3g} mm from the nearest reachable point (tolerance {tol * 1e3:.3g} mm)"
                 if math.isfinite(d) else "not finite")
        raise UnreachableTrajectoryError(
            f"trajectory {trajectory.name} leaves the reach of {model.robot.name}: {len(bad)} of 5 checked points "
            f"are out of reach, e.g. t = {t:g} s, ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m is " + where)


def _where(args):
    import argparse

    return argparse.Namespace(host=getattr(args, "host", "127.0.0.1"), port=getattr(args, "port", None))


def live_view(model, plant, trajectory, dt: float, args=None):
    """`ccik track --view`: (viewer, plant) where the plant draws each control step, paced in
    real time; the reference path is drawn first. Checks the trajectory's reach first, serves on
    args.host/args.port, and waits up to 15 s for a browser tab."""
    import numpy as np

    from ..view.live import LivePlant

    check_reachable(model, trajectory)
    viewer = start_viewer(model, _where(args), "track")
    try:
        _tab_lines(viewer, "track")
        times = trajectory.times(dt)
        viewer.path(np.array([trajectory.reference(float(t)).position for t in times]))
        wait_for_browser(viewer, "track")
    except BaseException:
        viewer.close()
        raise
    return viewer, LivePlant(plant if plant is not None else model, viewer, dt)


def hold_view(viewer, result, what: str) -> None:
    """After a streamed run: replay it (time slider) until Ctrl-C or the last tab closes."""
    try:
        if viewer.server.get_clients():
            print(f"ccik {what}: replaying the run at {viewer.url}; close the tab or press Ctrl-C to end",
                  file=sys.stderr, flush=True)
            viewer.play(result, start=False)
            serve(viewer, what, until_tabs_close=True)
    finally:
        viewer.close()


def show_points(model, points, what: str, max_points: int = 200_000, args=None) -> None:
    """`ccik workspace --view`: the point cloud (N, 3) [m] beside the arm at rest, served on
    args.host/args.port until Ctrl-C or the last tab closes (at most max_points points, evenly
    subsampled)."""
    import numpy as np

    pts = np.asarray(points, float).reshape(-1, 3)
    if len(pts) > max_points:
        pts = pts[np.linspace(0, len(pts) - 1, max_points).astype(int)]
    viewer = start_viewer(model, _where(args), what)
    try:
        viewer.points(pts, name="workspace")
        if wait_for_browser(viewer, what, timeout=60.0):
            print(f"ccik {what}: {len(pts)} points at {viewer.url}; close the tab or press Ctrl-C to end",
                  file=sys.stderr, flush=True)
            serve(viewer, what, until_tabs_close=True)
    finally:
        viewer.close()
