"""The README's statements about the program are true: its commands and flags exist, its API
snippet runs, its file-format examples load, its exit codes are what the CLI returns."""

import re
import sys

import numpy as np
import pytest

import ccik
from ccik.cli import SUBCOMMANDS, build_parser, main
from conftest import ROOT

README = (ROOT / "README.md").read_text()


def section(title: str) -> str:
    """The README text under `## title` up to the next `## `."""
    start = README.index(f"## {title}")
    end = README.find("\n## ", start + 3)
    return README[start:end if end > 0 else None]


def code_block(text: str, lang: str) -> str:
    match = re.search(rf"```{lang}\n(.*?)```", text, re.S)
    assert match, f"no ```{lang} block"
    return match.group(1)


def options(command: str) -> set[str]:
    parser = build_parser()
    if command is None:
        return {o for a in parser._actions for o in a.option_strings}
    sub = next(a for a in parser._actions if isinstance(a, type(parser._subparsers._group_actions[0])))
    return {o for a in sub.choices[command]._actions for o in a.option_strings}


def readme_commands():
    """(subcommand or None, [--flags]) for every `ccik ...` the README names in backticks or in
    an indented command line."""
    found = []
    spans = re.findall(r"`(ccik [^`]*)`", README)
    spans += re.findall(r"^ {4}\S*(ccik [^#\n]*)", README, re.M)
    for text in spans:
        words = text.split()
        command = words[1] if len(words) > 1 and words[1] in SUBCOMMANDS else None
        flags = sorted(set(re.findall(r"(--[a-z][a-z0-9-]*)", text)))
        found.append((text, command, flags))
    return found


@pytest.mark.slow
def test_readme_names_real_commands_and_flags():
    cases = readme_commands()
    assert len(cases) > 20  # the parsing works
    for text, command, flags in cases:
        if command is None:
            assert text.split()[1].startswith("--"), f"README names an unknown command: {text!r}"
        known = options(command)
        missing = [f for f in flags if f not in known]
        assert not missing, f"README's `{text}` uses {missing}, which `ccik {command or ''}` does not take"


def test_every_command_takes_robot_and_the_listed_ones_take_model():
    cli = section("Command line")
    assert "Every command takes `--robot NAME_OR_PATH`" in cli
    for command in SUBCOMMANDS:
        assert "--robot" in options(command), command
    sentence = re.search(r"Commands (.*?) take\s+`--model NAME`", cli, re.S).group(1)
    with_model = re.findall(r"`(\w+)`", sentence)
    assert {"demo", "fk", "ik", "track", "codegen"} <= set(with_model)
    for command in with_model:
        assert {"--model", "--order", "--span"} <= options(command), command


def test_no_abbreviated_options(capsys):
    """`--allow` must not be taken for `--allow-outside-limits` (nor `--order` for `--orders`)."""
    with pytest.raises(SystemExit) as info:
        main(["fk", "--allow"])
    assert info.value.code == 2
    assert "unrecognized arguments: --allow" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["compare", "--godage", "4"])  # was read as --godage-order 4
    assert info.value.code == 2
    assert "unrecognized arguments: --godage" in capsys.readouterr().err


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    out = capsys.readouterr().out.strip()
    import tomllib

    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert out == f"ccik {version}" == f"ccik {ccik.__version__}"


def test_exit_codes_are_documented_and_true(capsys):
    table = dict(re.findall(r"^\| (\d+) \| (.*?) \|$", section("Command line"), re.M))
    assert set(table) == {"0", "1", "2", "3"}
    assert "ccik ik" in table["3"]
    assert main(["fk"]) == 0
    assert main(["fk", "--lengths", *["0.2"] * 9]) == 1  # below the limits
    with pytest.raises(SystemExit) as info:
        main(["fk", "--no-such-option"])
    assert info.value.code == 2
    assert main(["ik", "--target", "5", "0", "0", "--restarts", "0"]) == 3  # 5 m away: unreachable
    capsys.readouterr()


def test_api_snippet_runs(tmp_path, monkeypatch):
    """The ten lines, as printed (they write out/octarm_c relative to the working folder)."""
    code = code_block(section("API in ten lines"), "python")
    names = set(re.findall(r"ccik\.(\w+)", code))
    assert names <= set(ccik.__all__) and names <= set(dir(ccik)), names - set(ccik.__all__)
    monkeypatch.chdir(tmp_path)
    scope = {}
    exec(compile(code, "README.md", "exec"), scope)
    assert scope["ik"].success and scope["step"].q_next.shape == (9,)
    assert scope["T"].shape == (4, 4) and scope["J"].shape == (6, 9)
    assert (tmp_path / "out" / "octarm_c" / "ccik.h").exists()


def test_readme_api_names_are_exported():
    for name in ("solve_ik", "ResolvedRateController", "track", "load_trajectory", "PointingTarget",
                 "PoseTarget", "IKResult", "codegen", "load_robot", "make_model"):
        assert name in ccik.__all__ and name in dir(ccik), name
        assert getattr(ccik, name) is not None


def test_robot_format_example_loads(tmp_path):
    text = code_block(section("Describe your own robot"), "toml")
    path = tmp_path / "my_arm.toml"
    path.write_text(text)
    robot = ccik.load_robot(path)
    s = robot.sections[0]
    assert robot.name == "my_arm" and robot.pressure_unit == "bar"
    assert s.rest_length == pytest.approx(0.2) and s.radius == pytest.approx(0.025)
    assert s.length_limits[0] == pytest.approx((0.2, 0.26))
    # gain 7.5 mm/bar: at 6 bar the muscle is 45 mm longer
    assert robot.lengths_from_pressures(np.full(3, 6e5))[0] == pytest.approx(0.245)
    # the units it states are required
    for key in ("length_unit", "pressure_unit", "angle_unit"):
        path.write_text(re.sub(rf"^{key} = .*$", "", text, flags=re.M))
        with pytest.raises(ccik.RobotFileError, match=f"'{key}': missing"):
            ccik.load_robot(path)


def test_trajectory_format_is_documented(tmp_path):
    from ccik.control.trajectory import _KEYS, _ORIENTATION_KEYS, KINDS

    doc = section("Describe a trajectory")
    for keys in _KEYS.values():
        for key in keys:
            assert f"`{key}`" in doc or f"\n{key} =" in doc or f"[{key}]" in doc, key
    for key in _ORIENTATION_KEYS:
        assert f"\n{key} =" in doc, key
    for kind in KINDS:
        assert f"| `{kind}` |" in doc, kind
    path = tmp_path / "my_circle.toml"
    path.write_text(code_block(doc, "toml"))
    traj = ccik.load_trajectory(path)
    assert traj.kind == "circle" and traj.is_pose
    start, end = traj.reference(0.0), traj.reference(traj.duration)
    assert np.linalg.norm(start.position - [-0.35, -0.05, 0.75]) < 1e-12  # centre + radius·start_direction
    assert np.linalg.norm(start.velocity) == 0 and np.linalg.norm(end.velocity) < 1e-12  # rest to rest
    waypoints = tmp_path / "my_waypoints.toml"
    waypoints.write_text(re.findall(r"```toml\n(.*?)```", doc, re.S)[1])
    assert ccik.load_trajectory(waypoints).kind == "waypoints"


@pytest.mark.slow
@pytest.mark.parametrize("block", [0, 1])
def test_trajectory_examples_are_tracked_on_the_octarm_they_name(tmp_path, capsys, block):
    """`ccik track` on each example of the trajectory section, as a user would save it."""
    path = tmp_path / f"example{block}.toml"
    path.write_text(re.findall(r"```toml\n(.*?)```", section("Describe a trajectory"), re.S)[block])
    assert 'robot = "octarm"' in path.read_text()
    assert main(["track", str(path), "--out", str(tmp_path / "out"), "--json"]) == 0, capsys.readouterr().err
    import json

    out = json.loads(capsys.readouterr().out)
    assert out["ok"], out


@pytest.mark.skipif(sys.version_info < (3, 11), reason="tomllib")
def test_pyproject_license_is_an_spdx_string():
    """A license table makes setuptools print a deprecation warning on every install."""
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "MIT"


def test_docs_cite_the_seed_by_title_and_name_only_files_in_the_repo():
    for doc in (ROOT / "docs" / "conventions.md", ROOT / "README.md"):
        text = doc.read_text()
        assert "000_f20c9827d3411157" not in text and "seed/" not in text, doc
        for path in re.findall(r"`((?:ccik|docs|problems|tests|examples|benchmarks)/[\w./-]+\.\w+)`", text):
            assert (ROOT / path).exists(), f"{doc.name} names {path}, which is not in the repository"
    conventions = (ROOT / "docs" / "conventions.md").read_text()
    assert "*A Comparison of Constant Curvature Forward Kinematics for Multisection Continuum\nManipulators*" \
        in conventions


def _figures_tool():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_figures", ROOT / "docs" / "figures" / "make_figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_readme_figures_equal_the_regenerated_figures_file():
    """Every figure of the README's QUOTES table equals docs/figures/figures.json's (written by
    `make docs-figures`); the test time is test_time.txt's first line (`make test-timed`)."""
    tool = _figures_tool()
    figures = tool.load_figures()
    quoted = tool.quoted(README)
    assert len(quoted) >= 15
    wrong = {k: (v, figures.get(k, {}).get("text")) for k, v in quoted.items() if figures.get(k, {}).get("text") != v}
    assert not wrong, f"README figure ≠ docs/figures/figures.json (run make docs-figures): {wrong}"
    assert quoted["test_time"] == (ROOT / "docs" / "figures" / "test_time.txt").read_text().splitlines()[0]
    for key, fig in figures.items():
        assert fig["command"], key  # each figure says which command made it


def test_compare_txt_is_the_figures_files_run():
    """compare.txt (the text of the same `ccik compare` run) has the instruction counts that the
    figures file and the README quote."""
    figures = _figures_tool().load_figures()
    text = (ROOT / "docs" / "figures" / "compare.txt").read_text()
    row = re.search(r"^Walker-Frazelle\s+(\d+)\s+\S+\s+\S+ %\s+\d+\s+(\d+)\s+(\d+)", text, re.M)
    assert row and row.group(2) == figures["compare_ops_walker_frazelle"]["text"]
    assert row.group(1) == figures["compare_ns_walker_frazelle"]["text"]


def test_instruction_counts_in_the_figures_file_are_todays():
    """The machine-independent figures match today's code: the FK graphs' instruction counts."""
    figures = _figures_tool().load_figures()
    robot = ccik.load_robot("octarm")
    for key, name, options in (("godage", "godage", {}), ("allen", "allen", {}), ("jones", "jones", {}),
                               ("walker_frazelle", "walker_frazelle", {}),
                               ("shape_matrix", "godage", {"form": "shape_matrix"})):
        ops = ccik.make_model(robot, name, **options).symbolic.fk.n_instructions()
        assert figures[f"compare_ops_{key}"]["value"] == ops, key


def test_readme_figures_tool_round_trips():
    """The tool puts figures into the README's phrases (line breaks kept) and reads them back."""
    tool = _figures_tool()
    fake = {k: {"text": f"<{i}>"} for i, k in enumerate(tool.quoted(README))}
    rewritten = tool.rewrite_readme(README, fake)
    assert tool.quoted(rewritten) == {k: v["text"] for k, v in fake.items()}
    assert rewritten.count("\n") == README.count("\n")
    assert tool.rewrite_readme(README, {k: {"text": v} for k, v in tool.quoted(README).items()}) == README
