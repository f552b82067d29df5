"""`ccik batch-ik`, `ccik workspace` and `ccik bench batch` from the command line."""

import json

import numpy as np
import pytest

import ccik
from ccik import batch
from ccik.batch.workspace import sample_actuator_space
from ccik.cli import main


@pytest.fixture(scope="module")
def positions(octarm):
    model = ccik.make_model(octarm, "allen")
    P = model.fk_batch(sample_actuator_space(octarm, 40, seed=31, method="uniform"))[:, :3, 3]
    P[7] += [0, 0, 1.5]  # unreachable
    return P


def test_batch_ik_npz_in_mm_equals_the_api(octarm, positions, tmp_path, capsys):
    src = tmp_path / "t.npz"
    np.savez(src, positions=positions * 1000, length_unit="mm")
    out = tmp_path / "r.npz"
    rc = main(["batch-ik", str(src), "--out", str(out), "--json", "--no-progress", "--workers", "2"])
    assert rc == 3  # one target is unreachable: not silent
    summary = json.loads(capsys.readouterr().out)
    assert summary["targets"] == 40 and summary["solved"] == 39
    ref = batch.solve_ik(ccik.make_model(octarm, "allen"), positions * 1000 * 1e-3, progress=False)
    data = np.load(out)
    assert np.array_equal(data["q"], ref.q) and not data["success"][7]
    assert data["status_name"][7] in ("stalled", "max_iter")


def test_batch_ik_csv_and_never_overwrites(positions, tmp_path, capsys):
    src = tmp_path / "t.csv"
    src.write_text("x,y,z\n" + "\n".join(",".join(repr(float(v)) for v in p) for p in positions[:5]) + "\n")
    out = tmp_path / "r.npz"
    out.write_text("my data")
    assert main(["batch-ik", str(src), "--out", str(out), "--no-progress"]) == 1
    assert "exists" in capsys.readouterr().err and out.read_text() == "my data"
    assert main(["batch-ik", str(src), "--out", str(out), "--no-progress", "--force"]) == 0
    assert np.load(out)["q"].shape == (5, 9)


@pytest.mark.parametrize("content, match", [
    ("a,b,c\n1,2,3\n", "header"),
    ("x,y,z\n1,2,nope\n", "number"),
    ("x_furlong,y_furlong,z_furlong\n1,2,3\n", "unit"),
    ("x,y,z\n0.1,0,nan\n", "finite"),
    ("x,y,z\n", "no data rows"),
    ("x,y,z\n\n ,  ,\n", "no data rows"),
])
def test_batch_ik_malformed_csv(tmp_path, capsys, content, match):
    src = tmp_path / "t.csv"
    src.write_text(content)
    assert main(["batch-ik", str(src), "--out", str(tmp_path / "r.npz"), "--no-progress"]) == 1
    assert match in capsys.readouterr().err
    assert not (tmp_path / "r.npz").exists()


def test_batch_ik_pointing_npz(octarm, tmp_path, capsys):
    model = ccik.make_model(octarm, "allen")
    T = model.fk_batch(sample_actuator_space(octarm, 6, seed=32, method="uniform"))
    src = tmp_path / "p.npz"
    np.savez(src, positions=T[:, :3, 3], directions=T[:, :3, 2])
    assert main(["batch-ik", str(src), "--out", str(tmp_path / "r.npz"), "--no-progress"]) == 0
    singles = [ccik.solve_ik(model, ccik.PointingTarget(t[:3, 3], t[:3, 2])) for t in T]
    assert np.array_equal(np.load(tmp_path / "r.npz")["q"], np.array([s.q for s in singles]))


@pytest.mark.slow
def test_workspace_cli_json_and_folder_rules(tmp_path, capsys):
    out = tmp_path / "ws"
    assert main(["workspace", "--samples", "2e3", "--out", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["samples"] == 2000 and s["volume_m3"] > 0 and len(s["convergence"]) == 3
    assert (out / "workspace.png").exists() and json.loads((out / "workspace.json").read_text())["samples"] == 2000
    assert main(["workspace", "--samples", "1e3", "--out", str(out)]) == 0  # its own folder: fine
    capsys.readouterr()
    (out / "notes.txt").write_text("mine")
    assert main(["workspace", "--samples", "1e3", "--out", str(out)]) == 1
    assert "notes.txt" in capsys.readouterr().err and (out / "notes.txt").read_text() == "mine"
    assert main(["workspace", "--samples", "0.5"]) == 1
    assert main(["workspace", "--samples", "1e3", "--robot", "tdcr2", "--no-progress"]) == 0


@pytest.mark.slow  # builds the generated C IK beside the batch
def test_bench_batch_quick(capsys):
    assert main(["bench", "batch", "--quick", "--n", "2000"]) == 0
    text = capsys.readouterr().out
    assert "identical workers 1 vs 2: True" in text and "identical to the loop: True" in text


@pytest.mark.parametrize("where", ["missing folder", "directory", "directory with --force", "read-only folder",
                                   "dangling link"])
def test_batch_ik_checks_the_out_path_before_solving(positions, tmp_path, capsys, monkeypatch, where):
    import os

    from ccik import batch as batch_pkg

    src = tmp_path / "t.npz"
    np.savez(src, positions=positions[:3])
    extra = []
    if where == "missing folder":
        out = tmp_path / "nodir" / "x.npz"
    elif where.startswith("directory"):
        out = tmp_path / "d.npz"
        out.mkdir()
        extra = ["--force"] if "force" in where else []
    elif where == "dangling link":
        out = tmp_path / "dl.npz"
        out.symlink_to(tmp_path / "nowhere.npz")
    else:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        if os.access(ro, os.W_OK):  # root ignores the mode
            pytest.skip("running as root: folder permissions are not enforced")
        out = ro / "x.npz"
    called = []
    monkeypatch.setattr(batch_pkg, "solve_ik", lambda *a, **k: called.append(1))
    assert main(["batch-ik", str(src), "--out", str(out), "--no-progress", *extra]) == 1
    err = capsys.readouterr().err
    assert "--out" in err and str(out) in err
    assert not called  # refused before any solving
    assert (out.is_dir() and not any(out.iterdir())) if where.startswith("directory") else not out.exists()
    assert out.is_symlink() == (where == "dangling link")


@pytest.mark.parametrize("arrays, match", [
    ({"positions": np.zeros((2, 3)) + 0.1, "q0": np.array(["a"] * 9)}, "'q0' must be numbers"),
    ({"positions": np.array([[0.1, 0, "x"]], dtype=object)}, "'positions' is not numeric"),
    ({"positions": np.array([["0.1", "0", "0.5"]])}, "'positions' must be numbers"),
])
def test_batch_ik_npz_with_non_numeric_arrays_names_file_and_array(tmp_path, capsys, arrays, match):
    src = tmp_path / "bad.npz"
    np.savez(src, **arrays)
    assert main(["batch-ik", str(src), "--out", str(tmp_path / "r.npz"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert match in err and str(src) in err and "Traceback" not in err
    assert not (tmp_path / "r.npz").exists()


def test_batch_ik_csv_with_byte_order_mark_and_nan_line(positions, tmp_path, capsys):
    rows = "\n".join(",".join(repr(float(v)) for v in p) for p in positions[:3])
    src = tmp_path / "bom.csv"
    src.write_bytes(b"\xef\xbb\xbf" + ("x,y,z\n" + rows + "\n").encode())
    assert main(["batch-ik", str(src), "--out", str(tmp_path / "r.npz"), "--no-progress"]) == 0
    assert np.array_equal(np.load(tmp_path / "r.npz")["q"].shape, (3, 9))
    nan = tmp_path / "nan.csv"
    nan.write_text("x,y,z\n\n0.1,0,0.5\n0.1,nan,0.5\n")  # the blank line 2 is skipped; NaN on line 4
    assert main(["batch-ik", str(nan), "--out", str(tmp_path / "s.npz"), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "line 4" in err and "finite" in err


def _csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in rows) + "\n")
    return path


@pytest.fixture(scope="module")
def poses(octarm):
    model = ccik.make_model(octarm, "allen")
    return model.fk_batch(sample_actuator_space(octarm, 6, seed=5, method="uniform"))


def test_batch_ik_pose_targets_from_csv_equal_the_api(octarm, poses, tmp_path, capsys):
    """x, y, z plus the nine entries of R (row by row), or a rotation vector in rad or deg: the
    same poses as the API's (N, 4, 4) targets, and the same solutions."""
    from scipy.spatial.transform import Rotation

    P, R = poses[:, :3, 3], poses[:, :3, :3]
    matrix = ["x", "y", "z", "r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33"]
    rv = Rotation.from_matrix(R).as_rotvec()  # independent of ccik's so3_log
    files = {
        "matrix": _csv(tmp_path / "m.csv", matrix, np.hstack([P, R.reshape(-1, 9)])),
        "rotvec": _csv(tmp_path / "v.csv", ["x_mm", "y_mm", "z_mm", "rx", "ry", "rz"], np.hstack([P * 1000, rv])),
        "degrees": _csv(tmp_path / "d.csv", ["x", "y", "z", "rx_deg", "ry_deg", "rz_deg"], np.hstack([P, np.degrees(rv)])),
    }
    ref = batch.solve_ik(ccik.make_model(octarm, "allen"), poses, progress=False)
    assert ref.success.all()
    for name, src in files.items():
        out = tmp_path / f"{name}.npz"
        assert main(["batch-ik", str(src), "--out", str(out), "--no-progress", "--json"]) == 0, name
        assert json.loads(capsys.readouterr().out)["solved"] == len(poses)
        q = np.load(out)["q"]
        if name == "matrix":  # the same floats: the same solutions
            assert np.array_equal(q, ref.q)
        tips = ccik.make_model(octarm, "allen").fk_batch(q)
        np.testing.assert_allclose(tips[:, :3, 3], P, atol=1e-4)
        np.testing.assert_allclose(tips[:, :3, :3], R, atol=2e-2)


def test_batch_ik_csv_bare_columns_are_in_the_robot_files_unit(tdcr2, tmp_path, capsys):
    """tdcr2's file is in mm: bare x, y, z columns are mm (as every other length on the command line)."""
    model = ccik.make_model(tdcr2, "allen")
    P = model.fk_batch(sample_actuator_space(tdcr2, 4, seed=2, method="uniform"))[:, :3, 3]
    src = _csv(tmp_path / "t.csv", ["x", "y", "z"], P * 1000)
    out = tmp_path / "r.npz"
    assert main(["batch-ik", str(src), "--robot", "tdcr2", "--out", str(out), "--no-progress"]) == 0
    np.testing.assert_allclose(model.fk_batch(np.load(out)["q"])[:, :3, 3], P, atol=1e-6)


@pytest.mark.parametrize("header, row, match", [
    ("x,y,z,r11,r12,r13,r21,r22,r23,r31,r32", [0.1] * 11, "missing r33"),
    ("x,y,z,rx,ry", [0.1] * 5, "needs all of rx, ry, rz"),
    ("x,y,z,rx,ry,rz,rx_deg,ry_deg,rz_deg", [0.1] * 9, "one way"),
    ("x,y,z,rx,ry,rz,zx,zy,zz", [0.1] * 9, "not both"),
    ("x,y,z,r11,r12,r13,r21,r22,r23,r31,r32,r33", [0.1, 0, 0.5, 1, 0, 0, 0, 1, 0, 0, 0, 2], "line 2: r11..r33 must be a rotation"),
    ("x,y,z,r11,r12,r13,r21,r22,r23,r31,r32,r33", [0.1, 0, 0.5, 1, 0, 0, 0, 1, 0, 0, 0, -1], "line 2: r11..r33 must be a rotation"),
])
def test_batch_ik_malformed_pose_csv(tmp_path, capsys, header, row, match):
    src = tmp_path / "t.csv"
    src.write_text(header + "\n" + ",".join(map(str, row)) + "\n")
    assert main(["batch-ik", str(src), "--out", str(tmp_path / "r.npz"), "--no-progress"]) == 1
    assert match in capsys.readouterr().err
    assert not (tmp_path / "r.npz").exists()
