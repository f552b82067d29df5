"""Output folders (ccik.outputs): a command writes only into a new or empty folder, or one it
wrote before, and refuses before any work when a user's file is there; --force writes beside
the user's files and never deletes one."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from ccik.cli import main
from ccik.outputs import STAMP, FolderNotOwnedError, OutputFolder

ROOT = Path(__file__).resolve().parent.parent


def test_folder_rules(tmp_path):
    out = tmp_path / "o"
    with OutputFolder(out, "ccik x") as d:  # new
        (d / "a.txt").write_text("1")
        (d / "sub").mkdir()
        (d / "sub" / "inner").write_text("i")
    stamp = json.loads((out / STAMP).read_text())
    assert stamp["files"].keys() == {"a.txt"} and stamp["folders"] == ["sub"]
    with OutputFolder(out, "ccik x") as d:  # its own: written beside the earlier run's files
        (d / "b.txt").write_text("2")
    assert (out / "a.txt").read_text() == "1" and (out / "sub" / "inner").read_text() == "i"
    assert json.loads((out / STAMP).read_text())["files"].keys() == {"a.txt", "b.txt"}
    with pytest.raises(FolderNotOwnedError, match="ccik y did not write"):
        OutputFolder(out, "ccik y")  # another command's folder
    (out / "b.txt").write_text("edited")  # ccik's file, edited by the user: now the user's
    (out / "mine.txt").write_text("user")
    with pytest.raises(FolderNotOwnedError, match=r"b\.txt, mine\.txt"):
        OutputFolder(out, "ccik x")
    with OutputFolder(out, "ccik x", force=True) as d:
        (d / "c.txt").write_text("3")
    assert (out / "mine.txt").read_text() == "user" and (out / "b.txt").read_text() == "edited"
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ValueError, match="is a file, not a folder"):
        OutputFolder(f, "ccik x")
    user = tmp_path / "user"
    user.mkdir()
    (user / "notes").mkdir()
    with pytest.raises(FolderNotOwnedError, match=r"notes/"):
        OutputFolder(user, "ccik x")


@pytest.mark.parametrize("argv, name", [
    (["compare", "--quick", "--orders", "0", "--model", "allen", "--jones-disks", "0"], "report.md"),
    (["track", "line", "--dt", "0.05"], "line.json"),
    (["workspace", "--samples", "300", "--no-progress"], "workspace.json"),
])
@pytest.mark.slow
def test_commands_refuse_a_users_folder_and_rerun_in_their_own(tmp_path, capsys, argv, name):
    user = tmp_path / "user"
    user.mkdir()
    (user / name).write_text("my own file")
    assert main([*argv, "--out", str(user)]) == 1
    err = capsys.readouterr().err
    assert "did not write there" in err and name in err and len(err.strip().splitlines()) == 1
    assert (user / name).read_text() == "my own file"
    own = tmp_path / "own"
    assert main([*argv, "--out", str(own)]) == 0, capsys.readouterr().err
    assert (own / name).exists()
    if argv[0] != "compare":  # (compare takes 5 s a run; the rules are the same code)
        assert main([*argv, "--out", str(own)]) == 0  # its own folder: rewritten
    (own / "notes.txt").write_text("user")
    assert main([*argv, "--out", str(own)]) == 1  # refused before the run
    if argv[0] != "compare":
        assert main([*argv, "--out", str(own), "--force"]) == 0
    assert (own / "notes.txt").read_text() == "user"


def test_compare_refuses_before_the_computation(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("x")
    assert main(["compare", "--out", str(f)]) == 1
    assert "is a file, not a folder" in capsys.readouterr().err
    assert main(["compare", "--calibrate"]) == 1
    assert "--calibrate needs measured tips" in capsys.readouterr().err


@pytest.mark.slow
def test_track_writes_inside_out_whatever_the_trajectory_name(tmp_path):
    src = (ROOT / "problems" / "trajectories" / "line.toml").read_text()
    t = tmp_path / "t.toml"
    t.write_text(src.replace('name = "line"', 'name = "../../victim"'))
    out = tmp_path / "a" / "b"
    assert main(["track", str(t), "--dt", "0.05", "--out", str(out)]) == 0
    assert [p for p in tmp_path.glob("**/victim*") if p.parent != out] == []
    assert sorted(p.name for p in out.iterdir()) == sorted([STAMP, "victim.json", "victim.png"])


def test_names_that_are_folders_or_links_are_refused_even_with_force(tmp_path):
    out = tmp_path / "o"
    (out / "report.png").mkdir(parents=True)
    with pytest.raises(ValueError, match="report.png there is a folder"):
        OutputFolder(out, "ccik x", force=True, names=("report.png",))
    OutputFolder(out, "ccik x", force=True)  # without names=: as before (the caller's business)
    link = tmp_path / "l"
    link.mkdir()
    (link / "report.json").symlink_to(tmp_path / "elsewhere.json")
    with pytest.raises(ValueError, match="symbolic link"):
        OutputFolder(link, "ccik x", force=True, names=("report.json",))
    with pytest.raises(ValueError, match="--out is empty"):
        OutputFolder("", "ccik x")
    ok = tmp_path / "ok"
    with OutputFolder(ok, "ccik x", names=("report.json",)) as d:  # a new folder: nothing to refuse
        (d / "report.json").write_text("{}")


@pytest.mark.parametrize("kind", ["symbolic", "hard"])
def test_force_does_not_write_beside_links(tmp_path, kind):
    """A link in the folder could point anywhere (a hard link: a file elsewhere too): a run
    writing a file of its name (track's line.json here) would change its target, so --force
    refuses such a folder."""
    precious = tmp_path / "precious.txt"
    precious.write_text("keep")
    out = tmp_path / "out"
    out.mkdir()
    link = out / "line.json"
    link.symlink_to(precious) if kind == "symbolic" else link.hardlink_to(precious)
    assert main(["track", "line", "--dt", "0.05", "--out", str(out), "--force"]) == 1
    assert precious.read_text() == "keep"


@pytest.mark.parametrize("kind", ["symbolic", "hard"])
@pytest.mark.parametrize("argv", [
    ["track", "line", "--dt", "0.05"],
    ["workspace", "--samples", "300", "--no-progress"],
    ["calibrate", "--measured", str(ROOT / "problems" / "calibration" / "octarm_synthetic.csv"), "--folds", "0"],
    ["compare", "--quick", "--orders", "0", "--model", "allen", "--jones-disks", "0"],
])
def test_a_stamp_that_is_a_link_is_refused_and_its_target_kept(tmp_path, capsys, kind, argv):
    """A stamp name linked to a user's file: writing the stamp would overwrite that file."""
    important = tmp_path / "important.txt"
    important.write_text("precious")
    out = tmp_path / "out"
    out.mkdir()
    stamp = out / STAMP
    stamp.symlink_to(important) if kind == "symbolic" else stamp.hardlink_to(important)
    for force in ((), ("--force",)):
        assert main([*argv, "--out", str(out), *force]) == 1
        err = capsys.readouterr().err
        assert STAMP in err and ("symbolic link" if kind == "symbolic" else "hard links") in err
        assert len(err.strip().splitlines()) == 1
        assert important.read_text() == "precious"
    assert sorted(p.name for p in out.iterdir()) == [STAMP]


def test_atomic_writes_replace_links_and_never_write_through_them(tmp_path):
    from ccik.outputs import atomic_write_bytes, atomic_write_text

    target = tmp_path / "target.txt"
    target.write_text("precious")
    sym, hard = tmp_path / "sym.txt", tmp_path / "hard.txt"
    sym.symlink_to(target)
    hard.hardlink_to(target)
    atomic_write_text(sym, "new")
    atomic_write_bytes(hard, b"new too")
    assert target.read_text() == "precious" and target.stat().st_nlink == 1
    assert not sym.is_symlink() and sym.read_text() == "new" and hard.read_text() == "new too"
    with pytest.raises(FileExistsError, match="exists"):
        atomic_write_text(target, "x", overwrite=False)
    dangling = tmp_path / "dangling"
    dangling.symlink_to(tmp_path / "nowhere")
    with pytest.raises(FileExistsError):
        atomic_write_text(dangling, "x", overwrite=False)
    assert not (tmp_path / "nowhere").exists()
    fresh = atomic_write_text(tmp_path / "fresh.txt", "x", overwrite=False)
    assert fresh.read_text() == "x" and oct(fresh.stat().st_mode & 0o777) != oct(0o600)  # umask, not mkstemp's 0600

    class Boom(Exception):
        pass

    def fail(f):
        f.write(b"half")
        raise Boom

    from ccik.outputs import _atomic

    with pytest.raises(Boom):
        _atomic(target, fail, overwrite=True)
    assert target.read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling", "fresh.txt", "hard.txt", "sym.txt", "target.txt"]


def test_an_interrupted_run_leaves_the_folder_as_it_was(tmp_path):
    out = tmp_path / "o"
    with OutputFolder(out, "ccik x") as d:
        (d / "a.txt").write_text("first")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(KeyboardInterrupt):
        with OutputFolder(out, "ccik x") as d:
            (d / "a.txt").write_text("second")
            (d / "b.txt").write_text("second")
            raise KeyboardInterrupt
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    new = tmp_path / "new"
    with pytest.raises(RuntimeError):
        with OutputFolder(new, "ccik x") as d:
            (d / "a.txt").write_text("x")
            raise RuntimeError("failed")
    assert not new.exists()  # all or nothing: not even the folder


@pytest.mark.slow
def test_track_keeps_the_files_of_each_trajectory_in_one_folder(tmp_path):
    out = tmp_path / "res"
    for name in ("circle", "line", "helix"):
        assert main(["track", name, "--dt", "0.05", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [STAMP] + [f"{n}.{ext}" for n in ("circle", "line", "helix") for ext in ("json", "png")])
    assert json.loads((out / "circle.json").read_text())["trajectory"] == "circle"
    stamp = json.loads((out / STAMP).read_text())
    assert sorted(stamp["files"]) == sorted(f"{n}.{ext}" for n in ("circle", "line", "helix") for ext in ("json", "png"))
    assert main(["track", "line", "--dt", "0.05", "--out", str(out)]) == 0  # stamp accumulates: still ours


@pytest.mark.slow
def test_workspace_plot_leaves_matplotlib_alone_and_gives_the_volume_in_cubic_metres(tmp_path, monkeypatch):
    import matplotlib
    import matplotlib.pyplot as plt

    import ccik
    from ccik import outputs
    from ccik.batch import workspace

    previous = matplotlib.get_backend()
    matplotlib.use("svg")  # a backend other than Agg, as a notebook has its own
    try:
        figures_before = plt.get_fignums()
        ws = workspace(ccik.make_model(ccik.load_robot("octarm"), "allen"), 300, progress=False)
        drawn = []
        real = outputs.save_figure
        # where Workspace.plot looks it up (the module, not the function `ccik.batch.workspace`)
        monkeypatch.setattr(sys.modules["ccik.batch.workspace"], "save_figure",
                            lambda fig, path, **kw: drawn.append(fig) or real(fig, path, **kw))
        ws.plot(tmp_path / "ws.png")
        assert matplotlib.get_backend() == "svg" and plt.get_fignums() == figures_before
        title = drawn[0].axes[0].get_title()
        assert f"{ws.volume:.4g} m³" in title and " L " not in title  # the unit `ccik workspace` prints
        with pytest.raises(FileExistsError):
            ws.plot(tmp_path / "ws.png")
    finally:
        matplotlib.use(previous)


def test_a_killed_runs_leftovers_are_cleared_and_not_taken_for_the_users(tmp_path):
    out = tmp_path / "o"
    with OutputFolder(out, "ccik x") as d:
        (d / "a.txt").write_text("1")
    (out / ".ccik-tmp-abcd1234.tmp").write_text("half")  # what a killed run leaves
    (out / ".ccik-staging-abcd1234").mkdir()
    (out / ".ccik-staging-abcd1234" / "b.txt").write_text("staged")
    with OutputFolder(out, "ccik x") as d:
        (d / "b.txt").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == [STAMP, "a.txt", "b.txt"]
    (out / ".ccik-tmp-mine").write_text("user")  # not a name ccik gives: the user's
    with pytest.raises(FolderNotOwnedError, match=r"\.ccik-tmp-mine"):
        OutputFolder(out, "ccik x")


def test_batch_results_and_bench_json_replace_links_instead_of_writing_through(tmp_path, monkeypatch):
    import types

    import numpy as np

    import ccik
    import ccik.batch

    model = ccik.make_model(ccik.load_robot("octarm"), "allen")
    target = model.fk(model.robot.rest_lengths)[:3, 3]
    result = ccik.batch.solve_ik(model, target[None, :], workers=1)
    precious = tmp_path / "precious.txt"
    precious.write_text("keep")
    link = tmp_path / "rows.npz"
    link.symlink_to(precious)
    with pytest.raises(FileExistsError):
        result.save(link)
    result.save(link, force=True)
    assert precious.read_text() == "keep" and not link.is_symlink()
    assert np.load(link)["q"].shape == (1, 9)
    with pytest.raises(ValueError, match="unknown result format"):
        result.save(tmp_path / "rows.csv")
    assert not (tmp_path / "rows.csv").exists()

    # `ccik bench --json FILE` through a hard link: the link's other name keeps its bytes
    import ccik.cli.bench as bench_cli

    fake = types.SimpleNamespace(run=lambda args: {"median_ns": 1.0})
    monkeypatch.setattr(bench_cli.importlib, "import_module", lambda name: fake)
    bench_json = tmp_path / "bench.json"
    bench_json.hardlink_to(precious)
    assert bench_cli.run(types.SimpleNamespace(name="fk", json_file=str(bench_json), force=True)) == 0
    assert precious.read_text() == "keep" and precious.stat().st_nlink == 1
    assert json.loads(bench_json.read_text()) == {"fk": {"median_ns": 1.0}}


_CONCURRENT_RUN = """
import sys, time
from ccik.outputs import OutputFolder
out, name = sys.argv[1], sys.argv[2]
folder = OutputFolder(out, "ccik x")
with folder as d:
    time.sleep(0.5)  # the other runs start (and clear leftovers) meanwhile
    (d / f"{name}.txt").write_text(name)
"""


@pytest.mark.slow
def test_runs_into_one_folder_at_the_same_time_keep_every_result(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "par"
    names = ["circle", "line", "helix", "figure_eight"]
    procs = [subprocess.Popen([sys.executable, "-c", _CONCURRENT_RUN, str(out), n], stderr=subprocess.PIPE, text=True)
             for n in names]
    for p in procs:
        _, err = p.communicate(timeout=60)
        assert p.returncode == 0, err
    assert sorted(p.name for p in out.iterdir()) == sorted([STAMP] + [f"{n}.txt" for n in names])
    assert sorted(json.loads((out / STAMP).read_text())["files"]) == sorted(f"{n}.txt" for n in names)
    for n in names:
        assert (out / f"{n}.txt").read_text() == n


def test_a_running_processs_staging_folder_is_not_cleared(tmp_path):
    import os

    out = tmp_path / "o"
    out.mkdir()
    live = out / f".ccik-staging-{os.getppid()}-abcd1234"  # a process that is alive
    live.mkdir()
    (live / "b.txt").write_text("staged")
    with OutputFolder(out, "ccik x") as d:
        (d / "a.txt").write_text("1")
    assert (live / "b.txt").read_text() == "staged"


def test_a_failed_run_keeps_the_good_runs_files(tmp_path):
    out = tmp_path / "o"
    with OutputFolder(out, "ccik x") as d:
        (d / "r.json").write_text("good")
    folder = OutputFolder(out, "ccik x")
    folder.failed = True
    with folder as d:
        (d / "r.json").write_text("bad")
        (d / "new.txt").write_text("bad too")  # no good file of that name: its own name
    assert (out / "r.json").read_text() == "good"
    assert (out / "r.failed.json").read_text() == "bad"
    assert (out / "new.txt").read_text() == "bad too"
    assert folder.kept == ["r.json"] and folder.moved["r.json"] == out / "r.failed.json"
    stamp = json.loads((out / STAMP).read_text())
    assert sorted(stamp["failed"]) == ["new.txt", "r.failed.json"]
    folder = OutputFolder(out, "ccik x")  # a second failed run: replaces the failed files only
    folder.failed = True
    with folder as d:
        (d / "r.json").write_text("bad 2")
        (d / "new.txt").write_text("bad 2")
    assert (out / "r.json").read_text() == "good" and (out / "r.failed.json").read_text() == "bad 2"
    assert (out / "new.txt").read_text() == "bad 2"
    with OutputFolder(out, "ccik x") as d:  # a good run replaces the good files, under their names
        (d / "r.json").write_text("good 2")
        (d / "new.txt").write_text("good 2")
    assert (out / "r.json").read_text() == "good 2" and (out / "new.txt").read_text() == "good 2"
    assert json.loads((out / STAMP).read_text())["failed"] == ["r.failed.json"]


@pytest.mark.slow
def test_a_failed_tracking_run_keeps_the_good_runs_files(tmp_path, capsys):
    out = tmp_path / "T"
    assert main(["track", "circle", "--dt", "0.05", "--out", str(out)]) == 0
    good = {n: (out / n).read_bytes() for n in ("circle.json", "circle.png")}
    capsys.readouterr()
    assert main(["track", "circle", "--dt", "0.05", "--error-threshold", "1e-12", "--out", str(out)]) == 1
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("ccik:")]  # (not the progress)
    assert len(err) == 1 and "kept the earlier good results" in err[0] and "circle.json" in err[0]
    assert {n: (out / n).read_bytes() for n in good} == good
    assert json.loads((out / "circle.failed.json").read_text())["ok"] is False


@pytest.mark.parametrize("argv", [["track", "line"], ["compare"], ["workspace"], ["demo"], ["codegen"]])
def test_a_dangling_link_as_out_is_refused_before_any_work(tmp_path, capsys, argv):
    link = tmp_path / "dl"
    link.symlink_to(tmp_path / "nowhere")
    assert main(argv + ["--out", str(link)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "link" in err[0]
    assert link.is_symlink() and not (tmp_path / "nowhere").exists()


@pytest.mark.slow
def test_comparison_figures_leave_matplotlib_alone(tmp_path):
    import matplotlib
    import matplotlib.pyplot as plt

    import ccik
    from ccik.compare import run_comparison
    from ccik.compare.figures import backbones

    robot = ccik.load_robot("octarm")
    result = run_comparison(robot, None, quick=True, cost=False, progress=lambda m: None)
    previous = matplotlib.get_backend()
    matplotlib.use("svg")  # a backend other than Agg, as a notebook has its own
    try:
        figures_before = plt.get_fignums()
        backbones(result, robot, tmp_path / "b.png")
        assert matplotlib.get_backend() == "svg" and plt.get_fignums() == figures_before
        assert (tmp_path / "b.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert [p.name for p in tmp_path.iterdir()] == ["b.png"]  # (no temporary file left)
    finally:
        matplotlib.use(previous)
