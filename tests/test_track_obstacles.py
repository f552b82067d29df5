"""Obstacles in files and on `ccik track`: the file formats in their declared units, errors
naming the field and the file, the clearance summary against an independent sampling of the
backbone, the bundled scenario, moving spheres, failed runs, and the figure."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ccik.cli import main
from ccik.control import ResolvedRateController, Trajectory, load_trajectory, track
from ccik.compiled import compiler
from ccik.control.obstacle_scene import Capsule, ObstacleScene, Plane, Sphere, load_obstacle_scene
from ccik.control.reference import Reference

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler: no compiled QP")
TOL = 1e-6  # m


def sampled_clearance(model, q, spheres, points=200):
    """Independent: per sphere (centre, radius) [m], min over `points` backbone samples per
    section of |x − c| − r."""
    P = model.backbone(q, points, allow_outside_limits=True)
    return np.array([float(np.min(np.sqrt(((P - np.asarray(c)) ** 2).sum(axis=1)))) - r for c, r in spheres])


# --- files -----------------------------------------------------------------------------------
def test_obstacle_file_in_its_declared_unit(tmp_path):
    f = tmp_path / "obs.toml"
    f.write_text('length_unit = "cm"\nmin_distance = 2\ngain = 0.25\nrobot = "octarm"\n'
                 '[[sphere]]\ncenter = [10, 0, 50]\nradius = 3\n'
                 '[[capsule]]\na = [0, 0, 80]\nb = [0, 10, 80]\nradius = 1\n'
                 '[[plane]]\npoint = [0, 0, 5]\nnormal = [0, 0, 3]\n')
    sc = load_obstacle_scene(f)
    assert sc.min_distance == pytest.approx(0.02) and sc.gain == 0.25 and sc.count == 3
    assert np.allclose(sc.spheres[0].center, [0.1, 0, 0.5]) and sc.spheres[0].radius == pytest.approx(0.03)
    assert np.allclose(sc.capsules[0].a, [0, 0, 0.8]) and np.allclose(sc.capsules[0].b, [0, 0.1, 0.8])
    assert sc.capsules[0].radius == pytest.approx(0.01)
    assert np.allclose(sc.planes[0].point, [0, 0, 0.05]) and np.allclose(sc.planes[0].normal, [0, 0, 1])
    assert sc.labels == ["obstacle 0 (sphere)", "obstacle 1 (capsule)", "obstacle 2 (plane)"]
    assert sc.info["robot"] == "octarm"
    limit = sc.limit()  # the controller's limit gets the same SI values, in its order
    assert np.allclose(limit.parameters, [0.1, 0, 0.5, 0.03, 0, 0, 0.8, 0, 0.1, 0.8, 0.01, 0, 0, 0.05, 0, 0, 1])
    assert limit.min_distance == pytest.approx(0.02)


def test_trajectory_obstacles_table_in_the_trajectory_unit(tmp_path):
    f = tmp_path / "tr.toml"
    f.write_text('kind = "line"\nlength_unit = "mm"\nstart = [-300, -60, 700]\nend = [-220, 30, 740]\n'
                 'duration = 4.0\n[obstacles]\nmin_distance = 15\n'
                 '[[obstacles.sphere]]\ncenter = [-100, 0, 600]\nradius = 25\n'
                 '[[obstacles.sphere]]\ntimes = [1.0, 3.0]\ncenters = [[0, 0, 500], [40, -20, 500]]\nradius = 10\n')
    tr = load_trajectory(f)
    sc = tr.obstacles
    assert sc.min_distance == pytest.approx(0.015) and sc.moving
    assert np.allclose(sc.spheres[0].center, [-0.1, 0, 0.6]) and sc.spheres[0].radius == pytest.approx(0.025)
    mover = sc.spheres[1]
    # linear between the waypoints, held outside them (hand-computed, in metres)
    assert np.allclose(mover.center_at(0.0), [0, 0, 0.5])
    assert np.allclose(mover.center_at(1.5), [0.01, -0.005, 0.5])
    assert np.allclose(mover.center_at(9.0), [0.04, -0.02, 0.5])
    assert load_trajectory("circle").obstacles is None


ONE = '[[sphere]]\ncenter = [0, 0, 1]\nradius = 1\n'


@pytest.mark.parametrize("body, match", [
    ('length_unit = "ft"\n', r"length_unit must be one of"),
    ('spheres = 1\n', r"unknown key\(s\) spheres"),
    ('[[sphere]]\ncenter = [0, 0, 1]\n', r"sphere\[0\]: missing key radius"),
    ('[[sphere]]\ncentre = [0, 0, 1]\nradius = 1\n', r"sphere\[0\]: unknown key\(s\) centre"),
    ('[[sphere]]\ncenter = [0, 0]\nradius = 1\n', r"sphere\[0\]\.center must be 3 finite numbers"),
    ('[[sphere]]\ncenter = [0, 0, 1]\nradius = -1\n', r"sphere\[0\]\.radius must be ≥ 0"),
    ('[[sphere]]\ncenter = [0, 0, 1]\ntimes = [0]\ncenters = [[0, 0, 1]]\nradius = 1\n', r"not both"),
    ('[[sphere]]\ntimes = [0, 0]\ncenters = [[0, 0, 1], [0, 0, 2]]\nradius = 1\n', r"times must be strictly increasing"),
    ('[[sphere]]\ntimes = [0, 1]\ncenters = [[0, 0, 1]]\nradius = 1\n', r"centers must hold one \[x, y, z\] per time"),
    ('[[capsule]]\na = [0, 0, 1]\nb = [0, 0, 1]\nradius = 1\n', r"capsule\[0\]: a and b must differ"),
    ('[[plane]]\npoint = [0, 0, 1]\nnormal = [0, 0, 0]\n', r"plane\[0\]\.normal must be non-zero"),
    ('gain = 2\n' + ONE, r"gain must be in \(0, 1\]"),
    ('min_distance = "1"\n' + ONE, r"min_distance must be a finite number"),
    ('segments_per_section = 1.5\n' + ONE, r"segments_per_section must be a finite whole number"),
    ('min_distance = 1\n', r"the file declares no obstacle"),
])
def test_bad_obstacle_file_names_the_file_and_field(tmp_path, body, match):
    f = tmp_path / "bad.toml"
    f.write_text(body)
    with pytest.raises(ValueError, match=match) as exc:
        load_obstacle_scene(f)
    assert str(f) in str(exc.value)


def test_bad_trajectory_obstacles_name_the_table_key(tmp_path):
    f = tmp_path / "tr.toml"
    head = 'kind = "line"\nstart = [0, 0, 1]\nend = [0, 0, 2]\nduration = 2.0\n'
    f.write_text(head + '[obstacles]\nlength_unit = "mm"\n')
    with pytest.raises(ValueError, match=r"unknown key\(s\) obstacles\.length_unit") as exc:
        load_trajectory(f)
    assert str(f) in str(exc.value)
    f.write_text(head + '[[obstacles.sphere]]\ncenter = [0, 0, 1]\nradius = "big"\n')
    with pytest.raises(ValueError, match=r"obstacles\.sphere\[0\]\.radius must be a finite number"):
        load_trajectory(f)


def test_unknown_obstacle_name_lists_the_bundled_ones():
    with pytest.raises(ValueError, match="circle_three_spheres"):
        load_obstacle_scene("no_such_scene")


# --- the clearance summary -------------------------------------------------------------------
def test_clearance_of_points_against_closed_forms(allen):
    """At rest octarm is straight along +z from 0 to L: distances to a sphere, a capsule and a
    plane in closed form."""
    robot = allen.robot
    q = robot.rest_lengths
    L = float(allen.backbone(q, 1)[-1, 2])
    sc = ObstacleScene(spheres=(Sphere(np.array([0.1, 0.0, 0.3]), 0.02),),
                       capsules=(Capsule(np.array([0.05, -1.0, L + 0.2]), np.array([0.05, 1.0, L + 0.2]), 0.01),),
                       planes=(Plane(np.array([0.0, 0.0, -0.1]), np.array([0.0, 0.0, 1.0])),))
    c = sc.clearances(allen, q)
    assert c[0] == pytest.approx(0.1 - 0.02, abs=1e-12)  # the point (0, 0, 0.3) lies on the backbone
    assert c[1] == pytest.approx(np.hypot(0.05, 0.2) - 0.01, abs=1e-12)  # from the tip (0, 0, L)
    assert c[2] == pytest.approx(0.1, abs=1e-12)  # from the base


def secant_reference(tr, t, dt):
    p = tr.reference(t).position
    return Reference(p, velocity=(tr.reference(min(t + dt, tr.duration)).position - p) / dt)


@pytest.mark.slow
@needs_cc
def test_bundled_scenario_from_the_command_line(allen, capsys):
    """`ccik track circle --obstacles circle_three_spheres --json`: exit 0; the summary's clearance
    agrees with an independent sampling and every state keeps min_distance − 1e-6 m."""
    assert main(["track", "circle", "--obstacles", "circle_three_spheres", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    ob = s["obstacles"]
    assert s["ok"] and ob["count"] == 3 and ob["violating_states"] == 0 and ob["sample_points_per_section"] >= 200
    assert ob["min_distance_m"] == pytest.approx(0.02)
    assert ob["limited_steps"] > 50 and all(o["limited_steps"] > 0 for o in ob["per_obstacle"])
    # the same run through the API, its states measured independently
    sc = load_obstacle_scene("circle_three_spheres")
    tr = load_trajectory("circle")
    limit = sc.limit()
    ctrl = ResolvedRateController(allen, tr.dt, constraints=[limit])
    res = track(allen, tr, ctrl, obstacles=sc, obstacle_limit=limit)
    spheres = [(s_.center, s_.radius) for s_ in sc.spheres]
    mine = np.array([sampled_clearance(allen, q, spheres, 250) for q in res.q])
    assert mine.min() >= sc.min_distance - TOL
    assert ob["min_clearance_m"] == pytest.approx(res.summary()["obstacles"]["min_clearance_m"], abs=1e-12)
    # 200 vs 250 samples per section: the minima agree to the samples' spacing (≤ 0.1 mm here)
    assert np.allclose(res.clearance.min(axis=0), mine.min(axis=0), atol=1e-4)
    # where no obstacle row is active, the step moves the tip as the default controller without
    # obstacles does from the same state (1e-9 m)
    free = ResolvedRateController(allen, tr.dt)
    compared = 0
    for k, t in enumerate(res.t):
        if res.obstacle_limited[k].any():
            continue
        f = free.step(res.q[k], secant_reference(tr, t, tr.dt))
        assert np.linalg.norm(allen.fk(f.q_next)[:3, 3] - allen.fk(res.q[k + 1])[:3, 3]) <= 1e-9
        compared += 1
    assert compared > 100


@pytest.mark.slow
@needs_cc
def test_far_obstacles_leave_the_tip_error_of_the_free_run(allen):
    """Obstacles that never bind: the run's tip errors equal the run without obstacles to 1e-9 m."""
    tr = load_trajectory("line")
    sc = ObstacleScene(spheres=(Sphere(np.array([1.0, 1.0, 0.2]), 0.05),), min_distance=0.02)
    limit = sc.limit()
    res = track(allen, tr, ResolvedRateController(allen, tr.dt, constraints=[limit]), obstacles=sc,
                obstacle_limit=limit)
    ref = track(allen, tr, ResolvedRateController(allen, tr.dt))
    assert not res.obstacle_limited.any()
    assert np.max(np.abs(res.error - ref.error)) <= 1e-9
    assert res.summary()["obstacles"]["violating_states"] == 0


# --- moving spheres, failed runs -------------------------------------------------------------
@pytest.mark.slow
@needs_cc
def test_moving_sphere_from_a_trajectory_file_keeps_the_clearance(allen, tmp_path):
    """A sphere moving at ~6 cm/s onto the free run's backbone (to 12 mm inside min_distance),
    declared in a trajectory file in mm: every state keeps min_distance from where the sphere is
    at that time, by independent sampling; without avoidance the run fails."""
    tr = load_trajectory("line")
    free = track(allen, tr, ResolvedRateController(allen, tr.dt))
    P = allen.backbone(free.q[200], 20)
    x, tangent = P[30], P[31] - P[29]
    u = np.cross(tangent, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    c0, c1 = (x + u * 0.12) * 1e3, (x + u * 0.032) * 1e3  # mm; radius 20 mm
    f = tmp_path / "line_moving.toml"
    f.write_text('kind = "line"\nlength_unit = "mm"\nstart = [-300, -60, 700]\nend = [-220, 30, 740]\n'
                 'duration = 4.0\n[obstacles]\nmin_distance = 20\n[[obstacles.sphere]]\ntimes = [0.5, 2.0]\n'
                 f'centers = [{c0.tolist()}, {c1.tolist()}]\nradius = 20\n')
    same, tr = tr, load_trajectory(f)
    assert np.allclose(tr.positions(), same.positions(), rtol=0, atol=1e-12)  # the same line, in mm
    sc = tr.obstacles
    limit = sc.limit()
    res = track(allen, tr, ResolvedRateController(allen, tr.dt, constraints=[limit]), obstacles=sc,
                obstacle_limit=limit)
    mine = np.array([sampled_clearance(allen, q, sc.spheres_at(k * tr.dt))[0] for k, q in enumerate(res.q)])
    assert mine.min() >= sc.min_distance - TOL
    assert res.obstacle_limited.sum() > 20
    assert res.summary()["ok"]
    unguarded = track(allen, tr, ResolvedRateController(allen, tr.dt), obstacles=sc)
    s = unguarded.summary()
    assert not s["ok"] and s["obstacles"]["violating_states"] > 0
    assert "closer than min_distance" in s["verdict"]


def test_obstacle_limit_needs_its_scene(allen):
    tr = load_trajectory("line")
    sc = ObstacleScene(spheres=(Sphere(np.zeros(3), 0.01, np.array([0.0, 1.0]), np.zeros((2, 3))),))
    with pytest.raises(ValueError, match="obstacles must be"):
        track(allen, tr, ResolvedRateController(allen, tr.dt), obstacles=[((0, 0, 1), 0.1)])
    with pytest.raises(ValueError, match="no sphere, capsule or plane"):
        track(allen, tr, ResolvedRateController(allen, tr.dt), obstacles=ObstacleScene())
    with pytest.raises(ValueError, match="obstacle_limit given without obstacles"):
        track(allen, tr, ResolvedRateController(allen, tr.dt), obstacle_limit=sc.limit())


@pytest.mark.slow
@needs_cc
def test_a_start_inside_min_distance_fails_the_run_with_exit_1(tmp_path, capsys):
    """A sphere around the base (the backbone always starts at the origin): every state is
    closer than min_distance; `ccik track` reports it and exits 1."""
    f = tmp_path / "base.toml"
    f.write_text('length_unit = "mm"\nmin_distance = 20\n[[sphere]]\ncenter = [0, 0, -25]\nradius = 10\n')
    short = tmp_path / "short.toml"
    short.write_text('kind = "line"\nrobot = "octarm"\nstart = [-0.30, -0.06, 0.70]\nend = [-0.29, -0.05, 0.70]\n'
                     'duration = 0.5\nramp = 0.2\n')
    assert main(["track", str(short), "--obstacles", str(f), "--json", "--transient", "0.1"]) == 1
    cap = capsys.readouterr()
    s = json.loads(cap.out)
    assert not s["ok"] and s["obstacles"]["violating_states"] == s["steps"] + 1
    assert s["obstacles"]["min_clearance_m"] == pytest.approx(0.015 - 0.0, abs=1e-9)  # |0 − (−25)| − 10 mm
    assert "closer than min_distance" in cap.err


def test_obstacle_file_for_another_robot_is_refused(tmp_path, capsys):
    f = tmp_path / "obs.toml"
    f.write_text('robot = "tdcr2"\n[[sphere]]\ncenter = [0, 0, 1]\nradius = 0.01\n')
    assert main(["track", "line", "--obstacles", str(f)]) != 0
    assert "is for robot 'tdcr2'" in capsys.readouterr().err


# --- the figure ------------------------------------------------------------------------------
@pytest.mark.slow
@needs_cc
def test_figure_with_obstacles(allen, tmp_path):
    pytest.importorskip("matplotlib")
    tr = Trajectory("short", "line", 0.6, {"start": [-0.30, -0.06, 0.70], "end": [-0.29, -0.05, 0.70]}, ramp=0.2)
    sc = ObstacleScene(spheres=(Sphere(np.array([0.0, 0.2, 0.4]), 0.03),),
                       capsules=(Capsule(np.array([0.1, 0.0, 0.2]), np.array([0.1, 0.1, 0.3]), 0.01),),
                       planes=(Plane(np.zeros(3), np.array([0.0, 0.0, 1.0])),),
                       min_distance=0.01)
    # measured, not avoided (static obstacles need no limit): the figure is the subject here
    res = track(allen, tr, ResolvedRateController(allen, tr.dt), obstacles=sc, transient=0.2)
    assert res.snapshot_backbones.shape[0] == len(res.snapshots) >= 2
    out = res.plot(tmp_path / "f.png", 0.2)
    data = (tmp_path / "f.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert height > 0.6 * width  # the 2 × 2 layout with the clearance panel (1 × 3 is 0.32)
    with pytest.raises(FileExistsError):
        res.plot(out, 0.2)


def test_readme_obstacles_example_loads(tmp_path):
    import re

    from conftest import ROOT

    text = (ROOT / "README.md").read_text()
    block = re.search(r"\*\*Obstacles\*\* \(optional.*?```toml\n(.*?)```", text, re.S).group(1)
    f = tmp_path / "tr.toml"
    f.write_text('kind = "line"\nlength_unit = "mm"\nstart = [-300, -60, 700]\nend = [-220, 30, 740]\n'
                 'duration = 4.0\n' + block)
    sc = load_trajectory(f).obstacles
    assert (len(sc.spheres), len(sc.capsules), len(sc.planes)) == (2, 1, 1) and sc.moving
    assert sc.min_distance == pytest.approx(0.02) and np.allclose(sc.spheres[1].center_at(2.0), [0.06, 0.0715, 0.45])


def test_obstacles_refuse_another_solver(capsys):
    assert main(["track", "line", "--obstacles", "circle_three_spheres", "--solver", "osqp"]) != 0
    assert "--solver osqp does not apply with obstacles" in capsys.readouterr().err


@pytest.mark.slow
@needs_cc
def test_no_avoidance_measures_the_default_run_and_fails_it(allen, capsys):
    """--no-avoidance: the default controller's run (the same tip errors as without obstacles),
    its clearance measured; the bundled spheres press on its sweep, so the run fails (exit 1)."""
    assert main(["track", "circle", "--json"]) == 0
    free = json.loads(capsys.readouterr().out)
    assert main(["track", "circle", "--obstacles", "circle_three_spheres", "--no-avoidance", "--json"]) == 1
    cap = capsys.readouterr()
    s = json.loads(cap.out)
    assert s["rms_error_m"] == free["rms_error_m"] and s["obstacles"]["limited_steps"] == 0
    assert s["obstacles"]["min_clearance_m"] < 0.02 - 0.005 and s["obstacles"]["violating_states"] > 0
    assert "closer than min_distance" in cap.err
    assert main(["track", "circle", "--no-avoidance"]) != 0
    assert "--no-avoidance needs obstacles" in capsys.readouterr().err
