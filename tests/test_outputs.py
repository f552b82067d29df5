"""Output folders (ccik.outputs): a command writes only into a new or empty folder, or one it
wrote before, and refuses before any work when a user's file is there; --force writes beside
the user's files and never deletes one."""

from __future__ import annotations

import json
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
    with OutputFolder(out, "ccik x") as d:  # its own: the stale a.txt is removed, sub kept
        assert not (d / "a.txt").exists() and (d / "sub" / "inner").exists()
        (d / "b.txt").write_text("2")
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
