"""`ccik codegen --out L` with L a symbolic link: refused before anything is written, whether the
link points to a folder (ccik would write into its target) or to nothing."""

from __future__ import annotations

import pytest

import ccik
from ccik.cli import main as cli_main


@pytest.mark.parametrize("target_exists", [True, False], ids=["to_a_folder", "to_nothing"])
def test_out_that_is_a_link_is_refused_naming_out(tmp_path, capsys, monkeypatch, target_exists):
    monkeypatch.chdir(tmp_path)
    target = tmp_path / "target"
    if target_exists:
        target.mkdir()
    (tmp_path / "link").symlink_to(target)
    assert cli_main(["codegen", "--robot", "octarm", "--out", "link"]) == 1
    err = capsys.readouterr().err.strip()
    assert "--out" in err and "link" in err and "\n" not in err, err
    assert not target.exists() or list(target.iterdir()) == []
    assert (tmp_path / "link").is_symlink()


def test_generate_into_a_link_to_a_folder_is_refused(tmp_path):
    target = tmp_path / "target"
    target.mkdir()
    (tmp_path / "link").symlink_to(target)
    model = ccik.make_model(ccik.load_robot("octarm"), "allen")
    with pytest.raises(ValueError, match=r"out_dir \(--out\).*symbolic link"):
        ccik.codegen.generate(model, tmp_path / "link")
    assert list(target.iterdir()) == []


def test_a_folder_reached_through_a_linked_parent_is_still_written(tmp_path):
    """Only the named folder itself must not be a link (a linked parent such as /tmp is common)."""
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "parent").symlink_to(real)
    model = ccik.make_model(ccik.load_robot("octarm"), "allen")
    gen = ccik.codegen.generate(model, tmp_path / "parent" / "out")
    assert (real / "out" / "ccik.h").is_file() and gen.out_dir == tmp_path / "parent" / "out"
