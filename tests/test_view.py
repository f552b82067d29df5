"""ccik.view: the drawn geometry, run files, the Viewer and the `ccik view` command (no browser;
tests/test_view_browser.py loads the page in Chromium)."""

from __future__ import annotations

import json
import math
import os
import socket
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import ccik
from ccik.view.geometry import (ACTUATOR_STRIDE, arm_shape, binding, quaternion_wxyz, rotation_from_wxyz, tube_faces,
                                tube_vertices)
from ccik.view.run_file import load_run, run_from_result, write_run

ROOT = Path(__file__).resolve().parents[1]
HAS_VISER = __import__("importlib").util.find_spec("viser") is not None
needs_viser = pytest.mark.skipif(not HAS_VISER, reason="viser is not installed (pip install 'ccik[view]')")


@pytest.fixture(scope="module")
def tdcr():
    return ccik.make_model(ccik.load_robot("tdcr2"), "allen")


def _bent_octarm(robot):
    q = robot.rest_lengths.copy()
    hi = robot.feasible_length_bounds[:, 1]
    q[[0, 4, 8]] = hi[[0, 4, 8]]
    q[3] = 0.5 * (robot.rest_lengths[3] + hi[3])
    return q


def _bent_tdcr(robot):
    q = robot.rest_lengths.copy()
    d = 0.002
    q[:3] += [-d, d / 2, d / 2]
    q[3:] += [d / 2, -d, d / 2]
    return q


# --- geometry ----------------------------------------------------------------------------
def test_arm_shape_tip_and_backbone_are_the_models(allen):
    q = _bent_octarm(allen.robot)
    shape = arm_shape(allen, q)
    T = allen.fk(q)
    assert np.allclose(shape.backbone[-1], T[:3, 3], atol=1e-12)
    assert np.allclose(shape.tip, T, atol=1e-9)  # the frames' bend reproduces the model's tip rotation
    assert np.allclose(shape.backbone, allen.backbone(q, 100), atol=0)
    assert shape.backbone.shape == (1 + 3 * 100, 3)


def test_backbone_frames_are_tangent_rotations(allen):
    q = _bent_octarm(allen.robot)
    shape = arm_shape(allen, q)
    F = shape.frames
    assert np.allclose(np.einsum("mij,mik->mjk", F, F), np.eye(3), atol=1e-12)
    chord = np.diff(shape.backbone, axis=0)
    chord /= np.linalg.norm(chord, axis=1, keepdims=True)
    mid = F[:-1, :, 2] + F[1:, :, 2]  # the tangent halfway is the chord direction on an arc
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    assert np.max(np.abs(chord - mid)) < 1e-9


def test_muscle_paths_are_as_long_as_their_lengths(allen):
    """Each drawn muscle runs at radius d and angle psi_k: its polyline length is the actuator
    length l_k = s - theta d cos(psi_k - beta) (conventions), to the polyline's chord error."""
    robot = allen.robot
    q = _bent_octarm(robot)
    shape = arm_shape(allen, q)
    assert len(shape.actuators) == robot.n_actuators
    lengths = np.array([np.linalg.norm(np.diff(a, axis=0), axis=1).sum() for a in shape.actuators])
    # each muscle is an arc of angle theta (Allen's u, v; conventions) drawn as a polyline of K
    # equal chords: length l_k·sin(theta/2K)/(theta/2K)
    K = 100 // ACTUATOR_STRIDE
    expected = []
    for i, sec in enumerate(robot.sections):
        l1, l2, l3 = q[3 * i:3 * i + 3]
        u, v = (l2 - l3) / (sec.radius * math.sqrt(3)), ((l1 + l2 + l3) / 3 - l1) / sec.radius
        h = math.hypot(u, v) / (2 * K)
        expected += [l * math.sin(h) / h for l in (l1, l2, l3)]
    assert np.allclose(lengths, expected, rtol=1e-9, atol=0)
    assert not np.allclose(lengths, robot.rest_lengths, rtol=1e-3)  # the bend is visible in them


def test_muscles_sit_at_their_radius_and_angle(allen):
    robot = allen.robot
    q = _bent_octarm(robot)
    shape = arm_shape(allen, q)
    sec = robot.sections[0]
    for k, psi in enumerate(sec.actuator_angles):
        start = shape.actuators[k][0]  # at the base, in the base frame
        assert np.allclose(start, sec.radius * np.array([math.cos(psi), math.sin(psi), 0.0]), atol=1e-15)


def test_tendons_run_from_the_base_and_disks_follow_the_backbone(tdcr):
    robot = tdcr.robot
    q = _bent_tdcr(robot)
    shape = arm_shape(tdcr, q)
    # the distal section's tendons start at the robot's base (they pass through section 1)
    s2 = robot.sections[1]
    start = shape.actuators[3][0]
    assert np.allclose(start, s2.radius * np.array([math.cos(s2.actuator_angles[0]), math.sin(s2.actuator_angles[0]), 0]))
    lengths = np.array([np.linalg.norm(np.diff(a, axis=0), axis=1).sum() for a in shape.actuators])
    # a distal tendon's path spans both sections: its own length plus the proximal section's
    # path at its radius and angle; a proximal tendon's is its own length
    assert np.allclose(lengths[:3], q[:3], rtol=1e-4)  # tendons bend little here: chord error < 1e-5
    assert shape.disks.shape[0] == 1 + sum(s.n_disks for s in robot.sections)
    assert np.allclose(shape.disks[-1], tdcr.fk(q), atol=1e-9)  # the last disk is at the tip
    assert np.allclose(shape.disks[0], np.eye(4))
    # every disk centre lies on the backbone polyline
    for T in shape.disks:
        assert np.min(np.linalg.norm(shape.backbone - T[:3, 3], axis=1)) < 0.5 * 0.04 / 100 + 1e-12


BENDY = """
name = "bendy"
length_unit = "mm"
angle_unit = "deg"
[[section]]
rest_length = 100
radius = 3
extensible = false
n_disks = 8
length_limits = [80, 120]
[[section]]
rest_length = 100
radius = RADIUS2
offset = 60
extensible = false
n_disks = 4
length_limits = [80, 120]
"""


def _bendy(tmp_path, radius2=3):
    path = tmp_path / "bendy.toml"
    path.write_text(BENDY.replace("RADIUS2", str(radius2)))
    return ccik.make_model(ccik.load_robot(path), "allen")


@pytest.mark.parametrize("lengths", [[90, 105, 105], [80, 110, 110]])
def test_a_section_bent_past_half_a_turn_is_drawn_along_its_backbone(tmp_path, lengths):
    """90/105/105 mm on a 3 mm section bends it by about 3.3 rad (> pi), 80/110/110 by 6.7 rad
    (> 2 pi): the drawing must not fold the angle back into [0, pi] (the tip pose alone cannot
    tell θ from 2π − θ, nor count whole turns)."""
    model = _bendy(tmp_path)
    q = np.array(lengths + [100, 100, 100]) * 1e-3
    l1, l2, l3 = q[:3]
    d = 3e-3
    theta = math.hypot((l2 - l3) / (d * math.sqrt(3)), ((l1 + l2 + l3) / 3 - l1) / d)  # Allen's u, v
    assert theta > math.pi
    shape = arm_shape(model, q)
    lengths = np.array([np.linalg.norm(np.diff(a, axis=0), axis=1).sum() for a in shape.actuators[:3]])
    h = theta / (2 * (100 // ACTUATOR_STRIDE))
    assert np.allclose(lengths, q[:3] * math.sin(h) / h, rtol=1e-6)
    # every frame's z is the backbone's tangent (rings and disks square to the backbone)
    chord = np.diff(shape.backbone, axis=0)
    chord /= np.linalg.norm(chord, axis=1, keepdims=True)
    mid = shape.frames[:-1, :, 2] + shape.frames[1:, :, 2]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    assert np.max(np.abs(chord - mid)) < 1e-9
    assert np.allclose(shape.tip, model.fk(q, allow_outside_limits=True), atol=1e-9)
    for T in shape.disks[1:]:
        k = np.argmin(np.linalg.norm(shape.backbone - T[:3, 3], axis=1))
        assert T[:3, 2] @ shape.frames[k, :, 2] > 0.99


@needs_viser
def test_each_sections_disks_are_drawn_at_its_own_radius(tmp_path):
    from ccik.view import Viewer

    model = _bendy(tmp_path, radius2=1.5)
    v = Viewer(model)
    try:
        d = np.array([3e-3] * 9 + [1.5e-3] * 4)  # 1 + 8 disks on section 1, 4 on section 2
        mesh = np.asarray(v.arm.disks.vertices)
        unit = np.max(np.hypot(mesh[:, 0], mesh[:, 1]))
        scales = np.asarray(v.arm.disks.batched_scales).reshape(-1)
        assert np.allclose(unit * scales, 1.35 * d, rtol=1e-6)
    finally:
        v.close()


def test_tube_vertices_lie_at_the_radius_around_the_backbone(allen):
    q = _bent_octarm(allen.robot)
    s = arm_shape(allen, q)
    v = tube_vertices(s.backbone, s.frames, s.radii)
    M = s.backbone.shape[0]
    ring = v[:-2].reshape(M, -1, 3) - s.backbone[:, None, :]
    assert np.allclose(np.linalg.norm(ring, axis=2), s.radii[:, None], rtol=1e-12)
    assert np.allclose(np.einsum("msj,mj->ms", ring, s.frames[:, :, 2]), 0.0, atol=1e-12)  # across the tangent
    f = tube_faces(M)
    assert f.max() == v.shape[0] - 1 and f.min() == 0


def test_quaternion_round_trip():
    rng = np.random.default_rng(3)
    for _ in range(50):
        A = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        R = A * np.sign(np.linalg.det(A))
        assert np.allclose(rotation_from_wxyz(quaternion_wxyz(R)), R, atol=1e-12)
    assert np.allclose(quaternion_wxyz(np.diag([1.0, -1.0, -1.0])) ** 2, [0, 1, 0, 0])  # 180° about x


def test_binding_flags_limits(allen):
    robot = allen.robot
    q = _bent_octarm(robot)
    lb, pb = binding(robot, q)
    b = robot.feasible_length_bounds
    expect = np.isclose(q, b[:, 0]) | np.isclose(q, b[:, 1])
    assert lb.tolist() == expect.tolist() and expect.any() and not expect.all()
    assert pb.tolist() == expect.tolist()  # octarm's length limits are its pressure limits' image


# --- run files -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_run(allen):
    from ccik.control import ResolvedRateController, load_trajectory, track

    traj = load_trajectory("circle")
    c = ResolvedRateController(allen, 0.01)
    return track(allen, traj, c, transient=0.5)


def test_run_file_round_trip_keeps_the_series(short_run, tmp_path):
    path = write_run(short_run, tmp_path / "r.run.json", obstacles=[{"center": [0.1, 0.0, 0.5], "radius": 0.05}])
    run = load_run(path)
    assert np.array_equal(run.tip, short_run.tip) and np.array_equal(run.q, short_run.q)
    assert np.array_equal(run.t, short_run.t) and np.array_equal(run.error, short_run.error)
    assert run.robot == "octarm" and run.model.startswith("allen") and run.dt == short_run.dt
    assert len(run.obstacles) == 1 and run.obstacles[0].radius == 0.05
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("change, field", [
    (lambda d: d.pop("tip"), "tip"), (lambda d: d.__setitem__("q", d["q"][:-1]), "q"),
    (lambda d: d.__setitem__("obstacles", [{"center": [0, 0], "radius": 1}]), "obstacles[0]"),
    (lambda d: d.__setitem__("format", "x"), "format"), (lambda d: d.__setitem__("dt", -1), "dt"),
    (lambda d: d["error"].__setitem__(0, None), "error"),
    (lambda d: d.__setitem__("t", d["t"][::-1]), "t"), (lambda d: d.__setitem__("dt", 2 * d["dt"]), "t"),
    (lambda d: d.__setitem__("q", [[0.0] * len(r) for r in d["q"]]), "q"),
    (lambda d: d["q"][3].__setitem__(1, -0.1), "q"),
])
def test_bad_run_files_name_the_field(short_run, tmp_path, change, field):
    path = Path(write_run(short_run, tmp_path / "r.run.json"))
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        load_run(path)


def test_run_files_that_are_no_text_files_are_one_line_naming_them(tmp_path):
    binary = tmp_path / "bin.json"
    binary.write_bytes(b'{"format": "\xff\xfe"}')
    with pytest.raises(ValueError, match="bin.json: not a UTF-8 text file"):
        load_run(binary)
    with pytest.raises(ValueError, match=f"{tmp_path.name}: a directory"):
        load_run(tmp_path)
    if Path("/dev/zero").exists():  # endless: refused, not read
        with pytest.raises(ValueError, match="/dev/zero: not a regular file"):
            load_run("/dev/zero")


@pytest.mark.parametrize("argv, message", [
    (["--play", "x.json", "--speed", "1e308"], "--speed must be within"),
    (["--play", "x.json", "--speed", "nan"], "--speed must be within"),
    (["--rate", "0"], "--rate must be within"), (["--rate", "nan"], "--rate must be within"),
    (["--rate", "5000"], "--rate must be within"),
])
def test_view_speed_and_rate_are_checked_when_parsed(argv, message, capsys):
    from ccik.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["view", "--no-browser", *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "serving" not in err


@pytest.mark.slow
@needs_viser
def test_view_refuses_a_run_of_another_robot(short_run, tmp_path):
    path = write_run(short_run, tmp_path / "octarm_run.json")  # octarm: 9 actuators, as five.toml below
    robot = tmp_path / "other.toml"
    robot.write_text("name = \"other\"\nlength_unit = \"mm\"\n" + "".join(
        "[[section]]\nrest_length = 100\nradius = 10\nextensible = true\nlength_limits = [80, 120]\n"
        for _ in range(3)))
    p = subprocess.run([sys.executable, "-m", "ccik", "view", "--no-browser", "--play", str(path), "--robot",
                        str(robot)], capture_output=True, text=True, timeout=120, env=_env())
    assert p.returncode == 1, p.stderr
    assert "'octarm'" in p.stderr and "'other'" in p.stderr and "serving" not in p.stdout


def test_a_track_summary_without_a_run_is_refused_with_a_pointer(tmp_path):
    p = tmp_path / "circle.json"
    p.write_text(json.dumps({"trajectory": "circle", "verdict": "ok"}))
    with pytest.raises(ValueError, match="run it again"):
        load_run(p)


def test_add_run_keeps_the_summary_and_adds_the_series(short_run, tmp_path):
    from ccik.view.run_file import add_run

    p = tmp_path / "circle.json"
    summary = {"trajectory": "circle", "verdict": "ok", "rms_error_m": 1e-6}
    p.write_text(json.dumps(summary, indent=2))
    add_run(p, short_run)
    data = json.loads(p.read_text())
    assert {k: data[k] for k in summary} == summary
    run = load_run(p)
    assert np.array_equal(run.tip, short_run.tip) and np.array_equal(run.q, short_run.q)


def test_write_run_never_writes_through_a_link(short_run, tmp_path):
    target = tmp_path / "elsewhere.json"
    target.write_text("keep")
    link = tmp_path / "r.run.json"
    link.symlink_to(target)
    write_run(short_run, link)  # the link is replaced by a new file
    assert target.read_text() == "keep" and not link.is_symlink()
    assert np.array_equal(load_run(link).tip, short_run.tip)


# --- the Viewer (a server, no browser) ------------------------------------------------------
@pytest.fixture
def viewer(allen):
    from ccik.view import Viewer

    v = Viewer(allen)
    try:
        yield v
    finally:
        v.close()


@needs_viser
def test_viewer_shows_lengths_and_reads_and_writes_the_target(viewer, allen):
    q = _bent_octarm(allen.robot)
    viewer.show(q)
    assert np.allclose(viewer.tip, allen.fk(q), atol=1e-9)
    v = np.asarray(viewer.arm.backbone.vertices)
    assert np.allclose(v[-1], allen.fk(q)[:3, 3], atol=1e-6)  # the streamed mesh's tip cap (float32)
    viewer.target = [0.1, 0.2, 0.5]
    assert np.allclose(viewer.target[:3, 3], [0.1, 0.2, 0.5])
    T = allen.fk(q)
    viewer.target = T
    assert np.allclose(viewer.target, T, atol=1e-9)
    with pytest.raises(ValueError, match="shape"):
        viewer.show(q[:3])
    with pytest.raises(ValueError, match="finite and positive"):
        viewer.show(np.full(9, np.nan))
    assert viewer.url.startswith("http://127.0.0.1:")


@needs_viser
@pytest.mark.parametrize("value, message", [
    (np.diag([2.0, 1.0, 1.0, 1.0]), "rotation is not one"),  # scaled
    (np.diag([1.0, 1.0, -1.0, 1.0]), "rotation is not one"),  # a reflection (det −1)
    (np.vstack([np.hstack([np.eye(3), [[0], [0], [1e9]]]), [[0, 0, 0, 1]]]), "within"),
    (np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 1.0]]), "last row"),
    ([0.0, 0.0, 1e12], "within"), ("abc", "position"),
])
def test_viewer_target_must_be_a_rigid_transform(viewer, value, message):
    before = viewer.target
    with pytest.raises(ValueError, match=message):
        viewer.target = value
    assert np.array_equal(viewer.target, before)


@needs_viser
def test_a_closed_viewer_says_so_and_compare_needs_the_same_actuators(viewer, tdcr, short_run, recwarn):
    with pytest.raises(ValueError, match="same actuators"):
        viewer.compare(tdcr)
    viewer.play(short_run, start=False)
    with pytest.raises(ValueError, match="finite frame"):
        viewer.seek(math.nan)
    viewer.close()
    for call in (lambda: setattr(viewer, "target", [0.0, 0.0, 0.5]), lambda: viewer.points(np.zeros((3, 3))),
                 lambda: viewer.compare(viewer.model), lambda: viewer.play(short_run), lambda: viewer.seek(0),
                 lambda: viewer.show(viewer.q)):
        with pytest.raises(RuntimeError, match="the viewer is closed"):
            call()
    assert not [w for w in recwarn if "viser" in str(w.filename) or "viser" in str(w.message)]


@needs_viser
def test_the_probe_keeps_its_count_when_the_server_stops(allen):
    import threading

    from ccik.view import Viewer
    from ccik.view.probe import count_updates

    v = Viewer(allen)
    out = {}

    def tab():
        try:
            out["times"] = count_updates(v.url, seconds=30, connect_timeout=30)
        except BaseException as exc:  # noqa: BLE001 (what the test reports)
            out["error"] = exc

    t = threading.Thread(target=tab, daemon=True)
    t.start()
    try:
        assert v.wait_for_client(30)
        for k in range(5):
            v.show(_bent_octarm(allen.robot) * (1 - 0.01 * k) + 0.01 * k * allen.robot.rest_lengths)
            time.sleep(0.05)
    finally:
        v.close()
    t.join(30)
    assert "error" not in out, repr(out.get("error"))
    assert len(out["times"]) >= 1


@needs_viser
def test_viewer_refuses_a_port_in_use_in_one_line(allen):
    from ccik.view import Viewer, ViewError

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ViewError, match=f"port {port} on 127.0.0.1 is in use"):
            Viewer(allen, port=port)


@needs_viser
def test_playback_frames_have_the_run_files_tips(viewer, short_run, tmp_path):
    run = load_run(write_run(short_run, tmp_path / "r.run.json"))
    played = viewer.play(tmp_path / "r.run.json", start=False)
    assert played.frames == run.frames
    for k in (0, 1, run.frames // 3, run.frames - 1):
        viewer.seek(k)
        assert viewer.frame == k
        assert np.allclose(viewer.tip[:3, 3], run.tip[k], atol=1e-12, rtol=0)  # the JSON's tip
        assert np.allclose(np.asarray(viewer.arm.backbone.vertices)[-1], run.tip[k], atol=1e-6)
        assert viewer.time_slider.value == pytest.approx(run.t[k])


@pytest.mark.slow
@needs_viser
def test_playback_plays_in_time(viewer, short_run):
    viewer.play(short_run, speed=4.0, loop=False)
    deadline = time.monotonic() + 10
    while viewer.playing.value and time.monotonic() < deadline:
        time.sleep(0.05)
    assert viewer.frame == short_run.t.size - 1


@needs_viser
def test_compare_overlays_a_second_robot(viewer, allen):
    import dataclasses

    from ccik.robot import Robot

    r = allen.robot  # a "fitted" robot: sections 2 % longer
    longer = Robot([dataclasses.replace(s, rest_length=1.02 * s.rest_length) for s in r.sections], name="fitted")
    other = ccik.make_model(longer, "allen")
    drawing = viewer.compare(other)
    q = _bent_octarm(r)
    viewer.show_compared(q)
    assert np.allclose(drawing.shape.tip, other.fk(q, allow_outside_limits=True), atol=1e-9)
    assert not np.allclose(drawing.shape.tip, viewer.tip, atol=1e-3)  # the two arms differ


# --- the command ---------------------------------------------------------------------------
def _env():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "BROWSER")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _wait_for_url(proc, timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if "serving http://" in line:
            return line.split("serving ", 1)[1].split()[0]
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f"no address printed within {timeout:g} s (exit {proc.poll()})")


def _stop(proc):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


@pytest.mark.slow
@needs_viser
def test_cli_refuses_a_port_in_use_in_one_line():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = subprocess.run([sys.executable, "-m", "ccik", "view", "--no-browser", "--port", str(port)],
                           capture_output=True, text=True, timeout=120, env=_env())
    assert p.returncode == 1
    assert p.stderr.strip().splitlines() == [
        f"ccik: error: port {port} on 127.0.0.1 is in use (another `ccik view`?); choose another with --port, "
        "or leave --port out to take a free one"]


@needs_viser
@pytest.mark.slow
def test_cli_closed_tab_is_one_line_and_sigterm_stops(tmp_path):
    from ccik.view.probe import first_frame

    proc = subprocess.Popen([sys.executable, "-m", "ccik", "view", "--no-browser"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env())
    try:
        url = _wait_for_url(proc, 120)
        assert url.startswith("http://127.0.0.1:")
        first = first_frame(url, timeout=30)  # a tab opens, receives the scene, and closes
        assert "/ccik/arm/backbone" in {m.get("name") for m in first}
        time.sleep(2.0)  # the server's disconnect callback prints the line
    finally:
        _stop(proc)
    err = proc.stderr.read()
    assert proc.returncode == 0
    assert "Traceback" not in err
    assert "ccik view: a browser tab closed (0 open); still serving" in err
    assert err.strip().splitlines()[-1] == "ccik view: stopped"


@pytest.mark.slow
@needs_viser
def test_cli_compare_needs_the_same_actuators():
    p = subprocess.run([sys.executable, "-m", "ccik", "view", "--no-browser", "--robot", "octarm",
                        "--compare", "tdcr2"], capture_output=True, text=True, timeout=120, env=_env())
    assert p.returncode == 1 and "same actuators" in p.stderr and "Traceback" not in p.stderr


@needs_viser
@pytest.mark.slow
def test_track_view_streams_at_least_30_updates_per_second():
    """`ccik track circle --view`: a websocket client (ccik.view.probe, viser's protocol) counts
    the backbone's scene updates it receives over 3 s of the run."""
    from ccik.view.probe import count_updates

    proc = subprocess.Popen([sys.executable, "-m", "ccik", "track", "circle", "--view"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env())
    try:
        url = _wait_for_url(proc, 120)
        times = count_updates(url, seconds=3.0, connect_timeout=60, start_after=0.5)
        out, err = proc.communicate(timeout=120)  # the run ends; the tab closed: the command ends
    finally:
        _stop(proc)
    assert len(times) / 3.0 >= 30, f"{len(times)} updates in 3 s"
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "verdict: ok" in out


@needs_viser
def test_playback_draws_the_runs_obstacles(viewer, short_run):
    from ccik.view import Obstacle, run_from_result

    run = run_from_result(short_run, obstacles=[Obstacle(np.array([0.1, 0.0, 0.5]), 0.05),
                                                {"center": [-0.1, 0.0, 0.4], "radius": 0.03}])
    viewer.play(run, start=False)
    from ccik.view.probe import first_frame

    messages = first_frame(viewer.url, timeout=30, linger=0.2)  # what a tab receives
    spheres = {m["name"]: m for m in messages if str(m.get("name", "")).startswith("/ccik/play/obstacle")}
    assert set(spheres) == {"/ccik/play/obstacle0", "/ccik/play/obstacle1"}
    assert "/ccik/play/reference" in {m.get("name") for m in messages}


# --- the page's behaviour (ViewApp), without a browser ---------------------------------------
@pytest.mark.slow
@needs_viser
def test_the_arm_follows_the_target_with_the_controller(viewer, allen):
    from ccik.view.app import ViewApp

    app = ViewApp(viewer, rate=50)
    try:
        goal = np.array([0.30, 0.15, 0.62])
        viewer.target = goal
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and np.linalg.norm(viewer.tip[:3, 3] - goal) > 1e-4:
            time.sleep(0.05)
        assert np.linalg.norm(viewer.tip[:3, 3] - goal) <= 1e-4
    finally:
        app.close()
    # tip and q read after the app stopped stepping: one state, not two moments of the motion
    assert np.allclose(viewer.tip, allen.fk(viewer.q), atol=1e-9)
    allen.robot.check_lengths(viewer.q, tol=1e-9)  # the controller kept every limit


@needs_viser
def test_a_tab_closed_while_a_run_streams_is_one_line(allen, capsys):
    from ccik.cli.view import _tab_lines
    from ccik.view import Viewer
    from ccik.view.probe import first_frame

    v = Viewer(allen)
    try:
        _tab_lines(v, "track")
        first_frame(v.url, timeout=30, linger=0.3)  # a tab opens and closes
        err, deadline = "", time.monotonic() + 10
        while time.monotonic() < deadline and "tab closed" not in err:
            time.sleep(0.05)
            err += capsys.readouterr().err
    finally:
        v.close()
    assert err.strip().splitlines() == ["ccik track: a browser tab closed (0 open); the run goes on"]


@pytest.mark.slow
@needs_viser
def test_nothing_is_printed_after_stopped(allen, capfd):
    import _thread
    import threading

    from ccik.cli.view import serve
    from ccik.view import Viewer
    from ccik.view.probe import count_updates

    v = Viewer(allen)
    tab = threading.Thread(target=lambda: count_updates(v.url, seconds=30, connect_timeout=30), daemon=True)
    # Ctrl-C as the command line gets it: Python's own SIGINT handler (interrupt_main does
    # nothing under another one, and serve would then wait for ever)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    returned = threading.Event()

    def ctrl_c():
        time.sleep(0.5)
        while not returned.is_set():  # again only if serve has not returned 10 s later
            _thread.interrupt_main()
            returned.wait(10)

    try:
        tab.start()  # a tab that stays open (it counts updates)
        assert v.wait_for_client(30)
        threading.Thread(target=ctrl_c, daemon=True).start()
        serve(v, "view")
        returned.set()
    finally:
        returned.set()
        signal.signal(signal.SIGINT, previous)
        v.close()  # the open tab is dropped as the server stops
    tab.join(30)
    assert not tab.is_alive()  # (the probe ends when the server stops, without a traceback)
    time.sleep(0.3)
    err = capfd.readouterr().err
    assert err.strip().splitlines()[-1] == "ccik view: stopped", err


@pytest.mark.slow
@needs_viser
def test_track_view_of_an_unreachable_trajectory_is_refused_before_serving(tmp_path):
    traj = tmp_path / "far.toml"
    traj.write_text('name = "far"\nrobot = "tdcr2"\nkind = "line"\nstart = [0.3, 0.0, 0.3]\n'
                    'end = [0.3, 0.1, 0.3]\nduration = 2.0\nramp = 0.5\ndt = 0.01\n')
    p = subprocess.run([sys.executable, "-m", "ccik", "track", str(traj), "--view"],
                       capture_output=True, text=True, timeout=120, env=_env())
    assert p.returncode == 1, p.stderr
    assert "tracking refused" in p.stderr and "leaves the reach of tdcr2" in p.stderr
    assert "serving" not in p.stdout and "Traceback" not in p.stderr


def test_track_and_workspace_view_take_host_and_port():
    from ccik.cli import build_parser

    parser = build_parser()
    for argv in (["track", "circle", "--view"], ["workspace", "--view"]):
        args = parser.parse_args(argv + ["--host", "0.0.0.0", "--port", "8123"])
        assert (args.host, args.port) == ("0.0.0.0", 8123)


@pytest.mark.slow
@needs_viser
def test_a_bad_gizmo_pose_is_ignored_and_following_goes_on(viewer, allen, capfd):
    from ccik.view.app import ViewApp

    app = ViewApp(viewer, rate=50)
    try:
        good = viewer.target
        viewer.gizmo.position = (math.nan, 0.0, 0.5)  # what a tab's bad message sets
        viewer.gizmo.wxyz = (0.0, 0.0, 0.0, 0.0)
        time.sleep(0.3)
        assert np.array_equal(viewer.target, good)  # the last good pose stands
        assert app._thread.is_alive()
        goal = np.array([0.30, 0.15, 0.62])
        viewer.gizmo.wxyz = (1.0, 0.0, 0.0, 0.0)
        viewer.target = goal
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and np.linalg.norm(viewer.tip[:3, 3] - goal) > 1e-3:
            time.sleep(0.05)
        assert np.linalg.norm(viewer.tip[:3, 3] - goal) <= 1e-3  # it still follows
    finally:
        app.close()
    assert "Traceback" not in capfd.readouterr().err


@needs_viser
def test_a_step_that_raises_does_not_end_following(viewer):
    from ccik.view.app import ViewApp

    app = ViewApp(viewer, rate=50)
    calls = []
    step = app.controller.step

    def flaky(q, ref):
        calls.append(1)
        if len(calls) < 3:
            raise ValueError("bad reference")
        return step(q, ref)

    app.controller.step = flaky
    try:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and len(calls) < 6:
            time.sleep(0.05)
        assert len(calls) >= 6 and app._thread.is_alive()
    finally:
        app.close()


@needs_viser
@pytest.mark.parametrize("name", ["jones", "walker_frazelle"])
def test_a_model_singular_at_the_straight_start_says_so_in_the_page(name):
    from ccik.view import Viewer
    from ccik.view.app import ViewApp

    model = ccik.make_model(ccik.load_robot("tdcr2"), name)
    v = Viewer(model)
    app = ViewApp(v, rate=50)
    try:
        goal = model.fk(_bent_tdcr(model.robot))[:3, 3]
        v.target = goal
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and np.linalg.norm(v.tip[:3, 3] - goal) > 1e-4:
            time.sleep(0.05)
        assert f"{name} is singular at the straight start" in app.status.content
        assert "allen" in app.status.content and "godage" in app.status.content
        assert np.linalg.norm(v.tip[:3, 3] - goal) <= 1e-4  # and, started bent, the arm follows
    finally:
        app.close()
        v.close()


@needs_viser
def test_ik_on_release_and_fk_sliders(tdcr):
    from ccik.view import Viewer
    from ccik.view.app import MODES, ViewApp

    v = Viewer(tdcr)
    app = ViewApp(v)
    try:
        app.mode.value = MODES[1]
        robot = tdcr.robot
        goal = tdcr.fk(_bent_tdcr(robot))[:3, 3]
        v.target = goal
        r = app.solve_ik()
        assert r.success and np.linalg.norm(v.tip[:3, 3] - goal) < 1e-5
        app.mode.value = MODES[2]
        app._sync_sliders()
        before = v.q.copy()
        app.sliders[0].value = before[0] * 1e3 - 1.0  # 1 mm shorter
        app._slider_moved(0)
        q = v.q
        assert q[0] == pytest.approx(before[0] - 1e-3, abs=1e-12)
        assert q[:3].sum() == pytest.approx(3 * robot.sections[0].rest_length, abs=1e-12)  # inextensible
        assert np.allclose(q[3:], before[3:])
    finally:
        app.close()
        v.close()


# --- run files from the command line, and the other commands' --view ---------------------------
@needs_viser
@pytest.mark.slow
def test_track_out_saves_the_run_that_view_play_serves(tmp_path):
    from ccik.view.probe import first_frame

    p = subprocess.run([sys.executable, "-m", "ccik", "track", "circle", "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=300, env=_env())
    assert p.returncode == 0, p.stderr
    run_path = tmp_path / "out" / "circle.json"
    run = load_run(run_path)
    summary = json.loads(run_path.read_text())
    assert sorted(p.name for p in (tmp_path / "out").iterdir() if not p.name.startswith(".")) == [
        "circle.json", "circle.png"]
    assert run.frames == summary["steps"]
    assert np.sqrt(np.mean(run.error[run.t >= 1.0] ** 2)) == pytest.approx(summary["rms_error_m"], rel=1e-12)
    proc = subprocess.Popen([sys.executable, "-m", "ccik", "view", "--no-browser", "--play", str(run_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    try:
        url = _wait_for_url(proc, 120)
        names = {m.get("name") for m in first_frame(url, timeout=30)}
        assert {"/ccik/play/reference", "/ccik/arm/backbone"} <= names
    finally:
        _stop(proc)
    err = proc.stderr.read()
    assert proc.returncode == 0 and "Traceback" not in err


@needs_viser
@pytest.mark.slow
def test_workspace_view_serves_the_point_cloud_until_the_tab_closes():
    from ccik.view.probe import first_frame

    proc = subprocess.Popen([sys.executable, "-m", "ccik", "workspace", "--samples", "500", "--no-progress",
                             "--view"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    try:
        url = _wait_for_url(proc, 300)
        names = {m.get("name") for m in first_frame(url, timeout=30)}
        assert "/ccik/workspace" in names
        out, err = proc.communicate(timeout=60)  # the tab closed: the command ends by itself
    finally:
        _stop(proc)
    assert proc.returncode == 0 and "Traceback" not in err
    assert "a browser tab closed (0 open)" in err


@needs_viser
def test_a_host_that_is_not_ours_is_one_line(allen):
    from ccik.view import Viewer, ViewError

    with pytest.raises(ViewError, match="not an address of this machine"):
        Viewer(allen, host="192.0.2.1")  # TEST-NET-1: never bound here (and nothing is sent)


def test_without_viser_the_view_says_how_to_install_it(monkeypatch, allen):
    import ccik.view.server as server
    from ccik.cli import main
    from ccik.view import Viewer, ViewError

    real = server.importlib.util.find_spec
    monkeypatch.setattr(server.importlib.util, "find_spec", lambda name, *a: None if name == "viser" else real(name, *a))
    with pytest.raises(ViewError, match=r"pip install 'ccik\[view\]'"):
        Viewer(allen)
    assert main(["view", "--no-browser"]) == 1


def test_workspace_view_and_json_are_refused_together(capsys):
    from ccik.cli import main

    assert main(["workspace", "--samples", "100", "--view", "--json"]) == 1
    assert "--view and --json cannot be combined" in capsys.readouterr().err
