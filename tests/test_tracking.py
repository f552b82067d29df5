"""Trajectories and tracking: smoothness, the acceptance circle, zero violations everywhere."""

import json
import math

import numpy as np
import pytest

import ccik
from ccik.control import ResolvedRateController, Trajectory, bundled_trajectories, load_trajectory, track
from ccik.control.reference import so3_exp, so3_log

from conftest import ROOT
from test_control import TOL, independent_violation

TRAJECTORIES = ("circle", "line", "figure_eight", "helix", "pose_circle", "waypoints", "pose_waypoints")


def test_bundled_set():
    assert set(TRAJECTORIES) <= set(bundled_trajectories())
    assert load_trajectory("pose_circle").is_pose


@pytest.mark.parametrize("name", TRAJECTORIES)
def test_trajectory_is_smooth_and_consistent(name):
    tr = load_trajectory(name)
    h = 1e-5
    for t in np.linspace(0.01, tr.duration - 0.01, 57):
        r0, rm, rp = tr.reference(t), tr.reference(t - h), tr.reference(t + h)
        assert np.allclose((rp.position - rm.position) / (2 * h), r0.velocity, atol=1e-7)
        if tr.is_pose:
            w = so3_log(rp.orientation @ rm.orientation.T) / (2 * h)
            assert np.allclose(w, r0.angular_velocity, atol=1e-6)
    # starts and ends at rest, with continuous velocity at the ramp joints
    assert np.allclose(tr.reference(0).velocity, 0) and np.allclose(tr.reference(tr.duration).velocity, 0)
    for tj in (tr.ramp, tr.duration - tr.ramp):
        a, b = tr.reference(tj - 1e-9).velocity, tr.reference(tj + 1e-9).velocity
        assert np.allclose(a, b, atol=1e-7)


def test_circle_radius_and_speed():
    tr = load_trajectory("circle")
    c = np.array(tr.params["center"])
    for t in np.linspace(0, tr.duration, 40):
        r = tr.reference(t)
        assert np.linalg.norm(r.position - c) == pytest.approx(0.05, abs=1e-12)
    mid = tr.reference(tr.duration / 2)
    assert np.linalg.norm(mid.velocity) == pytest.approx(0.05, rel=1e-12)


def test_malformed_trajectory_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('kind = "circle"\nduration = 5\ncenter = [0, 0]\nradius = 0.05\nspeed = 0.05\n')
    with pytest.raises(ValueError, match="center"):
        load_trajectory(p)
    p.write_text('kind = "spiral"\nduration = 5\n')
    with pytest.raises(ValueError, match="kind"):
        load_trajectory(p)
    p.write_text('kind = "line"\nstart = [0,0,0]\nend=[0,0,1]\nduration = 5\nspeed = 3\n')
    with pytest.raises(ValueError, match="unknown key"):
        load_trajectory(p)
    with pytest.raises(ValueError, match="unknown trajectory"):
        load_trajectory("no_such_trajectory")


_COMPLETE = {
    "line": {"start": "[0, 0, 0.7]", "end": "[0, 0.01, 0.7]"},
    "circle": {"center": "[0, 0, 0.7]", "radius": "0.05", "speed": "0.05"},
    "figure_eight": {"center": "[0, 0, 0.7]", "size": "0.05", "speed": "0.05"},
    "helix": {"center": "[0, 0, 0.7]", "radius": "0.05", "speed": "0.05", "pitch": "0.01"},
    "waypoints": {"times": "[0, 1]", "positions": "[[0, 0, 0.7], [0, 0.01, 0.7]]"},
}


@pytest.mark.parametrize("kind", list(_COMPLETE))
def test_trajectory_file_missing_key_is_named(tmp_path, kind):
    """Each required key, left out, is reported as missing, with the file's name."""
    keys = {"kind": f'"{kind}"', **({} if kind == "waypoints" else {"duration": "5"}), **_COMPLETE[kind]}
    load_trajectory(_write(tmp_path / "full.toml", keys))  # complete: loads
    for key in keys:
        path = _write(tmp_path / f"no_{key}.toml", {k: v for k, v in keys.items() if k != key})
        with pytest.raises(ValueError) as exc:
            load_trajectory(path)
        assert f"missing key {key}" in str(exc.value) and str(path) in str(exc.value)


def test_trajectory_object_missing_parameter_is_named():
    with pytest.raises(ValueError, match="missing key radius"):
        Trajectory("c", "circle", 5.0, {"center": [0, 0, 0.7], "speed": 0.05})


def _write(path, keys: dict):
    path.write_text("".join(f"{k} = {v}\n" for k, v in keys.items()))
    return path


# --- waypoint trajectories ---------------------------------------------------------------
WP_TIMES = [0.0, 0.7, 2.0, 2.5, 4.0]
WP_POS = [[0.0, 0.0, 0.0], [0.03, -0.01, 0.02], [0.01, 0.04, -0.01], [-0.02, 0.02, 0.0], [0.0, 0.0, 0.01]]
WP_ROT = [[0.1, 0.0, 0.0], [0.3, -0.2, 0.1], [0.0, 0.5, -0.3], [-0.4, 0.1, 0.2], [0.2, 0.2, 0.2]]


def _waypoints(rotations=True):
    params = {"times": WP_TIMES, "positions": WP_POS}
    if rotations:
        params["rotation_vectors"] = WP_ROT
    return Trajectory("wp", "waypoints", WP_TIMES[-1], params)


def test_waypoint_spline_passes_through_the_waypoints_at_rest_at_the_ends():
    tr = _waypoints()
    for t, p, w in zip(WP_TIMES, WP_POS, WP_ROT):
        r = tr.reference(t)
        np.testing.assert_allclose(r.position, p, rtol=0, atol=1e-15)
        np.testing.assert_allclose(r.orientation, so3_exp(np.array(w)), rtol=0, atol=1e-14)
        np.testing.assert_allclose(r.angular_velocity, 0, atol=1e-15)  # smoothstep: rests at each
    for t in (0.0, WP_TIMES[-1]):
        np.testing.assert_allclose(tr.reference(t).velocity, 0, atol=1e-15)


def test_waypoint_spline_equals_scipy_clamped_cubic_spline():
    """Independent reference: scipy's CubicSpline with zero end derivatives."""
    interpolate = pytest.importorskip("scipy.interpolate")
    ref = interpolate.CubicSpline(WP_TIMES, WP_POS, bc_type="clamped")
    tr = _waypoints(rotations=False)
    for t in np.linspace(0, WP_TIMES[-1], 101):
        r = tr.reference(t)
        np.testing.assert_allclose(r.position, ref(t), rtol=0, atol=1e-14)
        np.testing.assert_allclose(r.velocity, ref(t, 1), rtol=0, atol=1e-13)


def test_waypoint_spline_is_c2_and_its_velocities_are_its_derivatives():
    """Finite differences: velocity = dp/dt and ω = d/dt of the orientation everywhere; at each
    interior waypoint the one-sided first and second differences of the position agree from
    the left and from the right (C¹ and C²)."""
    tr = _waypoints()
    pos = lambda t: tr.reference(t).position  # noqa: E731
    h = 1e-5
    for t in np.linspace(0.01, WP_TIMES[-1] - 0.01, 83):
        r0, rm, rp = tr.reference(t), tr.reference(t - h), tr.reference(t + h)
        np.testing.assert_allclose((rp.position - rm.position) / (2 * h), r0.velocity, atol=1e-8)
        w = so3_log(rp.orientation @ rm.orientation.T) / (2 * h)
        np.testing.assert_allclose(w, r0.angular_velocity, atol=1e-7)
    h = 1e-4
    for tk in WP_TIMES[1:-1]:
        v_left, v_right = (pos(tk) - pos(tk - h)) / h, (pos(tk + h) - pos(tk)) / h
        a_left = (pos(tk) - 2 * pos(tk - h) + pos(tk - 2 * h)) / h**2
        a_right = (pos(tk + 2 * h) - 2 * pos(tk + h) + pos(tk)) / h**2
        # one-sided differences are O(h) accurate: |a|·h for v, |a'|·3h for a (a' ~ 10 m/s³ here)
        np.testing.assert_allclose(v_left, v_right, atol=2 * h * (np.abs(a_left).max() + 1e-3))
        np.testing.assert_allclose(a_left, a_right, atol=1e-2 * max(1.0, np.abs(a_left).max()))
        assert np.abs(a_left).max() > 1e-3  # a real curve, not a flat spot


def test_waypoint_file_forms_agree_in_their_declared_units(tmp_path):
    """Arrays (m, rad), [[waypoint]] tables (mm, deg) and a CSV beside the TOML (mm, quaternions)
    give the same references."""
    arrays = tmp_path / "a.toml"
    arrays.write_text(f'kind = "waypoints"\ntimes = {WP_TIMES}\npositions = {WP_POS}\nrotation_vectors = {WP_ROT}\n')
    tables = tmp_path / "b.toml"
    tables.write_text('kind = "waypoints"\nlength_unit = "mm"\nangle_unit = "deg"\n' + "".join(
        f"[[waypoint]]\nt = {t!r}\nposition = {[1000 * v for v in p]!r}\n"
        f"rotation_vector = {[math.degrees(v) for v in w]!r}\n" for t, p, w in zip(WP_TIMES, WP_POS, WP_ROT)))
    sub = tmp_path / "data"
    sub.mkdir()
    rows = []
    for t, p, w in zip(WP_TIMES, WP_POS, WP_ROT):
        th = np.linalg.norm(w)
        q = [math.cos(th / 2), *(np.sin(th / 2) * np.array(w) / th)]
        rows.append(",".join(repr(float(v)) for v in [t, *(1000 * np.array(p)), *q]))
    (sub / "wp.csv").write_text("# waypoints\nt,x,y,z,qw,qx,qy,qz\n" + "\n".join(rows) + "\n")
    csv_toml = sub / "c.toml"
    csv_toml.write_text('kind = "waypoints"\nlength_unit = "mm"\ncsv = "wp.csv"\n')
    a, b, c = load_trajectory(arrays), load_trajectory(tables), load_trajectory(csv_toml)
    assert a.is_pose and b.is_pose and c.is_pose and a.duration == WP_TIMES[-1]
    for t in np.linspace(0, WP_TIMES[-1], 41):
        ra = a.reference(t)
        for rb in (b.reference(t), c.reference(t)):
            for f in ("position", "velocity", "orientation", "angular_velocity"):
                np.testing.assert_allclose(getattr(rb, f), getattr(ra, f), rtol=0, atol=1e-12)


@pytest.mark.parametrize("body, match", [
    ('times = [0, 1, 1, 2]\npositions = [[0,0,0],[1,0,0],[2,0,0],[3,0,0]]', r"times must be strictly increasing.*times\[2\]"),
    ('times = [0]\npositions = [[0,0,0]]', "at least 2 waypoints"),
    ('times = [0, 1]\npositions = [[0,0,0],[1,0,0],[2,0,0]]', "positions must be 2 rows of 3"),
    ('times = [0, 1]\npositions = [[0,0,0],[1,0]]', "positions"),
    ('times = [0, 1]\npositions = [[0,0,0],[1,0,nan]]', r"positions\[1\]\[2\] must be finite"),
    ('times = [0, inf]\npositions = [[0,0,0],[1,0,0]]', r"times\[1\] must be finite"),
    ('times = [1, 2]\npositions = [[0,0,0],[1,0,0]]', "times must start at 0"),
    ('times = [0, 1]\npositions = [[0,0,0],[1,0,0]]\nrotation_vectors = [[0,0,0]]', "rotation_vectors must be 2 rows"),
    ('times = [0, 1]\npositions = [[0,0,0],[1,0,0]]\nrotation_vectors = [[0,0,0],[3.1414,0,0]]', "less than 180"),
    ('times = [0, 1]\npositions = [[0,0,0],[1,0,0]]\nquaternions = [[1,0,0,0],[0,0,0,0]]', r"quaternions\[1\] is zero"),
    ('times = [0, 1]', "missing key positions"),
    ('positions = [[0,0,0],[1,0,0]]', "missing key times"),
    ('times = [0, 1]\npositions = [[0,0,0],[1,0,0]]\nduration = 3', "must equal the last waypoint's time"),
    ('times = [0, 1]\npositions = [[0,0,0],[1,0,0]]\nramp = 0.5', "unknown key.*ramp.*no ramp"),
    ('csv = "nothere.csv"', "cannot read csv"),
    ('[[waypoint]]\nt = 0\nposition = [0,0,0]\n[[waypoint]]\nposition = [1,0,0]', r"waypoint\[1\]: missing key t"),
])
def test_bad_waypoint_files_name_the_field(tmp_path, body, match):
    p = tmp_path / "bad.toml"
    p.write_text('kind = "waypoints"\n' + body + "\n")
    with pytest.raises(ValueError, match=match) as exc:
        load_trajectory(p)
    assert str(p) in str(exc.value)


def test_bad_waypoint_csv_names_the_line(tmp_path):
    (tmp_path / "w.csv").write_text("t,x,y,z\n0,0,0,0\n1,0.1,zero,0\n")
    p = tmp_path / "w.toml"
    p.write_text('kind = "waypoints"\ncsv = "w.csv"\n')
    with pytest.raises(ValueError, match=r"w.csv line 3: not a number"):
        load_trajectory(p)
    (tmp_path / "w.csv").write_text("time,x,y,z\n0,0,0,0\n1,0.1,0,0\n")
    with pytest.raises(ValueError, match=r"header must be t,x,y,z"):
        load_trajectory(p)


def test_trajectory_file_in_declared_units(tmp_path):
    """mm and deg in the file give the same references as the SI file (speed in mm/s)."""
    common = 'kind = "helix"\naxis = [0, 0, 1]\nstart_direction = [1, 0, 0]\nduration = 6\nramp = 1\n'
    si = tmp_path / "si.toml"
    si.write_text(common + "center = [-0.25, 0.0, 0.7]\nradius = 0.04\nspeed = 0.05\npitch = 0.03\n"
                  "[orientation]\nrotation_vector = [0.2, -0.6, 0.0]\naxis = [1, 0, 0]\namplitude = 0.1\n"
                  "frequency = 0.2\n")
    mm = tmp_path / "mm.toml"
    mm.write_text('length_unit = "mm"\nangle_unit = "deg"\n' + common +
                  "center = [-250, 0, 700]\nradius = 40\nspeed = 50\npitch = 30\n"
                  f"[orientation]\nrotation_vector = [{math.degrees(0.2)!r}, {math.degrees(-0.6)!r}, 0]\n"
                  f"axis = [1, 0, 0]\namplitude = {math.degrees(0.1)!r}\nfrequency = 0.2\n")
    a, b = load_trajectory(si), load_trajectory(mm)
    for t in np.linspace(0, 6, 37):
        ra, rb = a.reference(t), b.reference(t)
        for f in ("position", "velocity", "orientation", "angular_velocity"):
            np.testing.assert_allclose(getattr(rb, f), getattr(ra, f), rtol=0, atol=1e-14)
    bad = tmp_path / "bad.toml"
    bad.write_text('length_unit = "furlong"\n' + common + "center = [0, 0, 1]\nradius = 1\nspeed = 1\npitch = 0\n")
    with pytest.raises(ValueError, match="length_unit must be one of m, cm, mm, in, got 'furlong'"):
        load_trajectory(bad)


@pytest.fixture(scope="module")
def runs(allen):
    out = {}
    for name in TRAJECTORIES:
        tr = load_trajectory(name)
        out[name] = track(allen, tr, ResolvedRateController(allen, tr.dt))
    return out


@pytest.mark.slow
def test_acceptance_circle(octarm, runs):
    """RMS ≤ 0.1 mm after 1 s, with pressure limits active along the path."""
    res = runs["circle"]
    after = res.t >= 1.0
    rms = math.sqrt(np.mean(res.error[after] ** 2))
    assert rms <= 1e-4
    # independent: some muscle at exactly 0 psi (its lower pressure limit) at many steps
    P = np.array([octarm.pressures_from_lengths(q) for q in res.q])
    at_limit = np.any(np.abs(P - octarm.pressure_limits[:, 0]) <= 1e-6, axis=1)
    assert at_limit[:-1][after].mean() > 0.5


@pytest.mark.parametrize("name", TRAJECTORIES)
@pytest.mark.slow
def test_every_step_of_every_trajectory_within_limits(octarm, runs, name):
    res = runs[name]
    worst = max(independent_violation(octarm, res.q[k], res.q[k + 1], res.dt) for k in range(len(res.t)))
    assert worst <= TOL
    assert res.summary()["violation_count"] == 0
    # RMS ≤ 10 µm after the 1 s transient on every bundled trajectory (default settings),
    # RMS computed here from the recorded plant tip and the trajectory itself
    after = res.t >= 1.0
    ref = np.array([load_trajectory(name).reference(t).position for t in res.t])
    assert math.sqrt(np.mean(np.sum((res.tip[after] - ref[after]) ** 2, axis=1))) <= 10e-6
    assert res.ok and set(res.statuses) == {"solved"}


@pytest.mark.slow
def test_daqp_tracks_too(allen):
    tr = load_trajectory("line")
    res = track(allen, tr, ResolvedRateController(allen, tr.dt, solver="daqp"))
    assert res.summary()["violation_count"] == 0 and res.summary()["rms_error_m"] <= 1e-4


@pytest.mark.slow
def test_perturbed_plant_and_plot(octarm, allen, tmp_path):
    from ccik.control.plant import parse_plant

    tr = load_trajectory("circle")
    plant = parse_plant("allen:radius_scale=1.05", octarm)
    fb = track(allen, tr, ResolvedRateController(allen, tr.dt), plant)
    open_loop = track(allen, tr, ResolvedRateController(allen, tr.dt), plant, tip_feedback=False)
    # with tip feedback the loop corrects most of the model error; without, it cannot
    assert fb.summary()["rms_error_m"] < open_loop.summary()["rms_error_m"]
    assert fb.summary()["violation_count"] == 0
    png = fb.plot(tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 10_000 and png.endswith(".png")


def test_track_argument_errors(allen, octarm):
    tr = load_trajectory("line")
    other = ccik.make_model(octarm, "allen")
    with pytest.raises(ValueError, match="different model"):
        track(allen, tr, ResolvedRateController(other, 0.01))
    with pytest.raises(ValueError, match="trajectory"):
        track(allen, "line", ResolvedRateController(allen, 0.01))


@pytest.mark.slow
def test_cli_track_json(tmp_path, capsys):
    from ccik.cli import main

    assert main(["track", "line", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["violation_count"] == 0 and out["rms_error_m"] <= 1e-4
    assert (tmp_path / "line.png").exists()
    assert main(["track", "line", "--plant", "nosuch"]) == 1


# --- runs that report failure and CLI messages ---------------------------
@pytest.mark.parametrize("model", ["jones", "walker_frazelle"])
def test_cli_track_singular_model_fails_with_reason(model, capsys):
    from ccik.cli import main

    assert main(["track", "line", "--model", model]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ccik: tracking failed:")
    assert "model_error" in err[0] and "use --model allen or godage" in err[0]


@pytest.mark.slow
def test_tracking_result_ok_and_verdict(allen, octarm):
    tr = load_trajectory("line")
    res = track(allen, tr, ResolvedRateController(allen, tr.dt))
    s = res.summary()
    assert res.ok and s["ok"] and res.verdict.startswith("ok")
    assert s["statuses"] == {"solved": tr.times(tr.dt).size}
    jones = ccik.make_model(octarm, "jones")
    bad = track(jones, tr, ResolvedRateController(jones, tr.dt), check_reachable=False)
    assert not bad.ok and "model_error" in bad.verdict
    strict = track(allen, tr, ResolvedRateController(allen, tr.dt), error_threshold=1e-12)
    assert not strict.ok and "threshold" in strict.verdict


def test_out_of_reach_trajectory_is_refused_before_the_run(tmp_path, capsys):
    from ccik.cli import main

    src = (ROOT / "problems" / "trajectories" / "circle.toml").read_text()
    far = tmp_path / "far.toml"
    far.write_text(src.replace("center = [-0.25, 0.0, 0.75]", "center = [5.0, 5.0, 5.0]"))
    assert main(["track", str(far)]) == 1
    err = capsys.readouterr().err
    assert "out of reach" in err and "tracking refused" in err
    free = tmp_path / "free.toml"
    free.write_text(src.replace('robot = "octarm"', ""))
    assert main(["track", str(free), "--robot", "tdcr2"]) == 1
    assert "reach of tdcr2" in capsys.readouterr().err


def test_trajectory_robot_key_is_honoured_and_conflicts_refused(tmp_path, capsys):
    from ccik.cli import main

    src = (ROOT / "problems" / "trajectories" / "line.toml").read_text()
    t = tmp_path / "t.toml"
    t.write_text(src.replace('robot = "octarm"', 'robot = "tdcr2"'))
    assert main(["track", str(t), "--json"]) == 1  # runs on tdcr2 (octarm's line is out of its reach)
    assert "reach of tdcr2" in capsys.readouterr().err
    assert main(["track", "line", "--robot", "tdcr2"]) == 1
    assert "is for robot 'octarm'" in capsys.readouterr().err
    # the key as a path, absolute or beside the trajectory: the same robot as its bundled name
    octarm_file = ROOT / "problems" / "robots" / "octarm.toml"
    (tmp_path / "arm.toml").write_text(octarm_file.read_text())
    for key in (str(octarm_file), "arm.toml"):
        t.write_text(src.replace('robot = "octarm"', f'robot = "{key}"'))
        assert main(["track", str(t), "--robot", "octarm", "--json"]) == 0, capsys.readouterr().err
        assert main(["track", str(t), "--json"]) == 0, capsys.readouterr().err
        assert main(["track", str(t), "--robot", "tdcr2"]) == 1
        assert "is for robot" in capsys.readouterr().err
    # another robot under the same name (a different radius) is another robot
    other = tmp_path / "octarm.toml"
    other.write_text(octarm_file.read_text().replace("radius = 0.040", "radius = 0.044"))
    t.write_text(src)
    assert main(["track", str(t), "--robot", str(other)]) == 1
    assert "another robot" in capsys.readouterr().err


@pytest.mark.parametrize("args, message", [
    (["--plant", "godage:order=abc"], "order must be an integer, got 'abc'"),
    (["--plant", "allen:foo=1"], "allowed: radius_scale, rest_length_scale"),
    (["--transient", "100"], "shorter than the trajectory"),
])
def test_cli_track_argument_messages(args, message, capsys):
    from ccik.cli import main

    assert main(["track", "line", *args]) == 1
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_plot_leaves_matplotlib_alone_and_refuses_to_overwrite(tmp_path):
    """TrackingResult.plot switched the global backend to Agg (breaking a notebook's) and
    overwrote an existing file."""
    import matplotlib
    import matplotlib.pyplot as plt

    previous = matplotlib.get_backend()
    matplotlib.use("svg")  # a backend other than Agg
    try:
        model = ccik.make_model(ccik.load_robot("octarm"), "allen")
        run = track(model, load_trajectory("line"), ResolvedRateController(model, dt=0.05))
        figures_before = plt.get_fignums()
        precious = tmp_path / "precious.png"
        precious.write_bytes(b"user data")
        with pytest.raises(FileExistsError, match="overwrite=True"):
            run.plot(precious)
        assert precious.read_bytes() == b"user data"
        with open(run.plot(precious, overwrite=True), "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
        assert matplotlib.get_backend() == "svg" and plt.get_fignums() == figures_before
    finally:
        matplotlib.use(previous)
