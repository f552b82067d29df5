"""A wheel (`pip install .`, not editable) carries everything ccik reads at run time: every module,
the C sources, the codegen templates and the bundled problems (robots, configurations, IK sets,
trajectories); and ccik imported from the unpacked wheel loads the bundled robot."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def tracked(prefix: str) -> list[str]:
    out = subprocess.run(["git", "ls-files", prefix], cwd=ROOT, capture_output=True, text=True)
    if out.returncode:
        pytest.skip("not a git checkout")
    return [p for p in out.stdout.splitlines() if p]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # built from a copy of the tracked files (pip builds in the source tree and leaves build/ there)
    src = tmp_path_factory.mktemp("source")
    for p in tracked("."):
        if (ROOT / p).is_symlink() or (ROOT / p).is_file():
            (src / p).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / p, src / p, follow_symlinks=False)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(out), str(src)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (whl,) = out.glob("ccik-*.whl")
    return whl


@pytest.mark.slow
def test_wheel_has_every_runtime_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [p for p in tracked("ccik") if p != "ccik/bundled/data" and p.split("/")[-1] != ".gitignore"
               and p not in names]
    missing += [p for p in tracked("problems") if "ccik/bundled/data/" + p.removeprefix("problems/") not in names]
    assert not missing, f"not in the wheel: {missing}"


@pytest.mark.slow
def test_unpacked_wheel_loads_the_bundled_robot(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = ("import ccik, sys; r = ccik.load_robot('octarm'); "
            "from ccik.control import load_trajectory; t = load_trajectory('circle'); "
            "print(ccik.__file__); print(r.n_actuators, t.name)")
    env = {**os.environ, "PYTHONPATH": str(site)}
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    where, what = proc.stdout.splitlines()[-2:]
    assert Path(where).resolve().is_relative_to(site.resolve())  # not the checkout
    assert what == "9 circle"
