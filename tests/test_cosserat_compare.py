"""The gravity hypothesis section of `ccik compare`: the rod model sagging the unactuated arm."""

from __future__ import annotations

import numpy as np
import pytest

import ccik
from ccik.compare import configuration_lengths
from ccik.compare.configs import load_configurations
from ccik.compare.differences import PAPER_COLUMNS, PAPER_TABLE3_CM
from ccik.compare.gravity import STIFFNESS_RATIO, TARGETS_CM, gravity_lines, gravity_study


@pytest.fixture(scope="module")
def study():
    robot = ccik.load_robot("octarm")
    configs = load_configurations()
    lengths = configuration_lengths(robot, configs)
    allen = ccik.make_model(robot, "allen")
    arc = np.array([allen.fk(q)[:3, 3] for q in lengths])
    return robot, lengths, arc, gravity_study(robot, configs, lengths, arc,
                                              dict(zip(PAPER_COLUMNS, PAPER_TABLE3_CM["allen"])),
                                              list(PAPER_COLUMNS), directions=("+x",))


def test_found_stiffness_sags_the_unactuated_arm_by_the_target(study):
    robot, lengths, arc, st = study
    assert [c.target_cm for c in st.cases] == list(TARGETS_CM)
    for case in st.cases:
        rod = ccik.make_model(robot, "cosserat", bending_stiffness=case.stiffness, linear_weight=st.weights,
                              gravity_direction=(1, 0, 0))
        sag = np.linalg.norm(rod.fk(lengths[0])[:3, 3] - arc[0]) * 100
        assert sag == pytest.approx(case.target_cm, abs=1e-6)
        assert case.errors_cm["CFG1"] == pytest.approx(case.target_cm, abs=1e-6)
        assert np.allclose(np.array(case.stiffness) / case.stiffness[-1], STIFFNESS_RATIO)
    # a stiffer arm sags less
    assert st.cases[0].stiffness[0] > st.cases[1].stiffness[0]


def test_only_weight_over_stiffness_matters_under_self_weight(study):
    robot, lengths, _, st = study
    case = st.cases[0]
    a = ccik.make_model(robot, "cosserat", bending_stiffness=case.stiffness, linear_weight=st.weights,
                        gravity_direction=(1, 0, 0))
    b = ccik.make_model(robot, "cosserat", bending_stiffness=[2 * e for e in case.stiffness],
                        linear_weight=[2 * w for w in st.weights], gravity_direction=(1, 0, 0))
    for q in lengths:
        assert np.abs(a.fk(q) - b.fk(q)).max() < 1e-12


def test_gravity_along_the_arm_does_not_sag_it(study):
    assert study[3].axial_sag_cm < 1e-10


def test_report_section_states_the_hypothesis_with_its_numbers(study):
    st = study[3]
    text = "\n".join(gravity_lines(st))
    assert "hypothesis" in text and "plausibility" in text
    assert f"{st.cases[0].stiffness[0]:.2f}" in text
    assert "CFG 2-4: predicted" in text and "CFG 5-11: predicted" in text
    print(text)
