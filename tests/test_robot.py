"""Robot descriptions: loading, units, actuator maps and malformed files."""

import math
import textwrap

import numpy as np
import pytest

import ccik
from ccik.units import PRESSURE_UNITS

PSI = PRESSURE_UNITS["psi"]

GOOD = """
name = "test"
pressure_unit = "psi"
length_unit = "cm"
angle_unit = "deg"

[[section]]
rest_length = 30
radius = 4
offset = 30
length_limits = [30, 40.5]
[section.actuator]
model = "affine"
gain = 0.11666666666666667
pressure_limits = [0, 90]
pressure_rate_limit = 100
"""


def write(tmp_path, text, name="robot.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_bundled_robots(octarm, tdcr2):
    assert ccik.bundled_robots() == ["octarm", "tdcr2", "tdcr4"]
    assert octarm.n_sections == 3 and octarm.n_actuators == 9
    assert octarm.rest_lengths.shape == (9,)
    assert octarm.length_limits.shape == (9, 2) and octarm.pressure_limits.shape == (9, 2)
    assert np.allclose(octarm.pressure_limits[:, 1], 90 * PSI)
    assert all(s.extensible for s in octarm.sections)
    # about 35 % extension at 90 psi
    full = octarm.lengths_from_pressures(np.full(9, 90 * PSI))
    assert np.allclose(full / octarm.rest_lengths, 1.35)
    radii = [s.radius for s in octarm.sections]
    assert radii == sorted(radii, reverse=True)
    assert tdcr2.n_sections == 2 and not any(s.extensible for s in tdcr2.sections)
    assert all(s.rest_length == pytest.approx(0.04) and s.n_disks > 0 for s in tdcr2.sections)
    A, b = tdcr2.sum_constraints()
    assert A.shape == (2, 6) and np.allclose(A @ tdcr2.rest_lengths, b)


def test_octarm_bends_tip_over_90_degrees_at_78_psi(octarm):
    """Seed CFG 5: a single tip muscle at 78 psi. The exact arc's bending angle is
    θ = (2/(3d))·|Σ l_k e^{iψ_k}|, independent of any model."""
    tip = octarm.sections[2]
    l = octarm.lengths_from_pressures(np.r_[np.zeros(6), 0, 78 * PSI, 0])[6:]
    z = sum(lk * np.exp(1j * psi) for lk, psi in zip(l, tip.actuator_angles))
    theta = 2 / (3 * tip.radius) * abs(z)
    assert math.degrees(theta) > 90


def test_units_are_converted_to_si(tmp_path):
    robot = ccik.load_robot(write(tmp_path, GOOD))
    s = robot.sections[0]
    assert s.rest_length == pytest.approx(0.30) and s.radius == pytest.approx(0.04)
    assert s.offset == pytest.approx(math.pi / 6)
    assert s.actuator.pressure_limits[1] == pytest.approx(90 * PSI)
    assert s.actuator.pressure_rate_limit == pytest.approx(100 * PSI)
    p = np.array([0.0, 45.0, 90.0]) * PSI
    l = robot.lengths_from_pressures(p)
    assert np.allclose(l, [0.30, 0.3525, 0.405])
    assert np.allclose(robot.pressures_from_lengths(l), p)


def test_pressure_round_trip_and_limits(octarm):
    rng = np.random.default_rng(0)
    p = rng.random(9) * 90 * PSI
    assert np.allclose(octarm.pressures_from_lengths(octarm.lengths_from_pressures(p)), p, rtol=1e-12, atol=1e-6)
    with pytest.raises(ValueError, match=r"pressures\[2\] = 95 psi is outside its limits \[0, 90\] psi"):
        octarm.lengths_from_pressures(np.r_[0, 0, 95 * PSI, np.zeros(6)])
    with pytest.raises(ValueError, match="shape"):
        octarm.lengths_from_pressures(np.zeros(8))
    with pytest.raises(ValueError, match="finite"):
        octarm.lengths_from_pressures(np.r_[np.nan, np.zeros(8)])


def test_polynomial_actuator_inverse_and_derivative():
    act = ccik.PolynomialActuator(coefficients=(2e-7, 1e-13, -2e-20), pressure_limits=(0, 6e5))
    p = np.linspace(0, 6e5, 13)
    ext = act.extension(p)
    assert np.all(np.diff(ext) > 0)
    assert np.allclose(act.pressure(ext), p, rtol=0, atol=1e-6)
    h = 1e-2
    fd = (act.extension(p + h) - act.extension(p - h)) / (2 * h)
    assert np.allclose(act.slope(p), fd, rtol=1e-7)
    with pytest.raises(ValueError, match="not strictly increasing"):
        ccik.PolynomialActuator(coefficients=(1e-7, -1e-12), pressure_limits=(0, 1e6))


def test_robot_built_in_code():
    s = ccik.Section(rest_length=0.04, radius=0.005, extensible=False, length_limits=(0.035, 0.045))
    robot = ccik.Robot(sections=[s, s])
    assert robot.n_actuators == 6 and s.offset == 0.0 and s.actuator is None
    assert np.all(np.isinf(robot.pressure_limits))
    with pytest.raises(ValueError, match="no pressure actuator"):
        robot.lengths_from_pressures(np.zeros(6))
    with pytest.raises(ValueError, match="length_limits is required"):
        ccik.Section(rest_length=0.04, radius=0.005)
    with pytest.raises(ValueError, match="radius must be positive"):
        ccik.Section(rest_length=0.04, radius=0.0, length_limits=(0.03, 0.05))
    with pytest.raises(ValueError, match="min < max"):
        ccik.Section(rest_length=0.04, radius=0.005, length_limits=(0.05, 0.03))
    with pytest.raises(ValueError, match="at least one section"):
        ccik.Robot(sections=[])


@pytest.mark.parametrize(
    "edit, field, problem",
    [
        (lambda t: t.replace("rest_length = 30\n", ""), "section[0].rest_length", "missing"),
        (lambda t: t.replace("radius = 4", "radius = -4"), "section[0].radius", "positive"),
        (lambda t: t.replace("rest_length = 30", "rest_length = 0"), "section[0].rest_length", "positive"),
        (lambda t: t.replace("length_limits = [30, 40.5]", "length_limits = [40.5, 30]"),
         "section[0].length_limits", "min < max"),
        (lambda t: t.replace("pressure_limits = [0, 90]", "pressure_limits = [90, 90]"),
         "section[0].actuator.pressure_limits", "min < max"),
        (lambda t: t.replace('pressure_unit = "psi"', 'pressure_unit = "psia"'), "pressure_unit", "unknown pressure unit"),
        (lambda t: t.replace('length_unit = "cm"', 'length_unit = "furlong"'), "length_unit", "unknown length unit"),
        (lambda t: t.replace('model = "affine"', 'model = "spline"'), "section[0].actuator.model", "unknown actuator model"),
        (lambda t: t.replace('model = "affine"\ngain = 0.11666666666666667',
                             'model = "polynomial"\ncoefficients = [0.2, -0.01]'),
         "section[0].actuator.model", "not strictly increasing"),
        (lambda t: t.replace("radius = 4", "radius = 4\nradiu = 5"), "section[0].radiu", "unknown field"),
        (lambda t: t.replace("radius = 4", 'radius = "four"'), "section[0].radius", "must be a number"),
        (lambda t: t.replace("gain = 0.11666666666666667\n", ""), "section[0].actuator.gain", "missing"),
        (lambda t: t.replace("[[section]]", "[[sections]]"), "sections", "unknown field"),
        (lambda t: t + "\n[[", "<syntax>", "not valid TOML"),
    ],
)
def test_malformed_files_name_file_and_field(tmp_path, edit, field, problem):
    path = write(tmp_path, edit(GOOD))
    with pytest.raises(ccik.RobotFileError) as info:
        ccik.load_robot(path)
    msg = str(info.value)
    assert str(path) in msg and f"'{field}'" in msg and problem in msg, msg


def test_unknown_robot_name():
    with pytest.raises(ValueError, match="unknown robot 'nope'.*octarm"):
        ccik.load_robot("nope")


# --- missing units, load-time checks, code-built robots -------------------------------------

@pytest.mark.parametrize(
    "edit, field, user",
    [
        (lambda t: t.replace('angle_unit = "deg"\n', ""), "angle_unit", "section[0].offset"),
        (lambda t: t.replace('pressure_unit = "psi"\n', ""), "pressure_unit", "section[0].actuator."),
        (lambda t: t.replace('length_unit = "cm"\n', ""), "length_unit", "section[0].rest_length"),
    ],
)
def test_a_quantity_needs_its_unit(tmp_path, edit, field, user):
    """Without angle_unit, offset = 30 was 30 rad; without length_unit the arm was 30 m long."""
    path = write(tmp_path, edit(GOOD))
    with pytest.raises(ccik.RobotFileError) as info:
        ccik.load_robot(path)
    msg = str(info.value)
    assert str(path) in msg and f"field '{field}'" in msg and "missing" in msg and user in msg, msg


def test_units_only_needed_for_quantities_given(tmp_path):
    """A tendon robot without actuators or offsets needs no pressure or angle unit."""
    text = """
    length_unit = "mm"
    [[section]]
    rest_length = 40
    radius = 5
    extensible = false
    length_limits = [35, 45]
    """
    robot = ccik.load_robot(write(tmp_path, text))
    assert robot.sections[0].rest_length == pytest.approx(0.04)


@pytest.mark.parametrize(
    "edit, field, problem",
    [
        (lambda t: t.replace("pressure_rate_limit = 100", "pressure_rate_limit = 100\nreference_pressure = 95"),
         "section[0].actuator.reference_pressure", "within pressure_limits"),
        (lambda t: t.replace("pressure_rate_limit = 100", "pressure_rate_limit = 100\nreference_pressure = inf"),
         "section[0].actuator.reference_pressure", "finite"),
        # pressures 0..90 psi give 30..40.5 cm; limits 41..50 cm cannot be reached (rest moved too)
        (lambda t: t.replace("rest_length = 30", "rest_length = 30\nextensible = false")
                    .replace("length_limits = [30, 40.5]", "length_limits = [30, 40.5]")
                    .replace("pressure_limits = [0, 90]", "pressure_limits = [-90, 0]\nreference_pressure = 0"),
         "section[0].length_limits", "do not overlap"),
        (lambda t: t.replace("gain = 0.11666666666666667", "gain = 0.11666666666666667\ncoefficients = [1.0]"),
         "section[0].actuator.coefficients", "not used"),
        (lambda t: t.replace('name = "test"', "name = 5"), "name", "must be a string"),
        (lambda t: t.replace("rest_length = 30", 'rest_length = 30\nname = ["a"]'), "section[0].name", "string"),
        (lambda t: t.replace('length_unit = "cm"', 'length_unit = ["m"]'), "length_unit", "must be a string"),
        (lambda t: t.replace("offset = 30", 'offset = "north"'), "section[0].offset", "must be a number"),
        (lambda t: t.split("[[section]]")[0] + "section = 5\n", "section", "array of [[section]] tables"),
        (lambda t: t.replace('model = "affine"\ngain = 0.11666666666666667',
                             'model = "polynomial"\ncoefficients = [' + ", ".join(["0.1"] * 50) + "]"),
         "section[0].actuator.coefficients", "at most"),
    ],
)
def test_nonsense_is_refused_at_load_time(tmp_path, edit, field, problem):
    path = write(tmp_path, edit(GOOD))
    with pytest.raises(ccik.RobotFileError) as info:
        ccik.load_robot(path)
    msg = str(info.value)
    assert str(path) in msg and f"field '{field}'" in msg and problem in msg, msg
    assert msg.count(str(path)) == 1, f"doubled message: {msg}"


def test_inextensible_section_whose_sum_is_outside_its_limits(tmp_path):
    """Pressures 10..90 psi give lengths 31.2..40.5 cm, so l1 + l2 + l3 = 3·L0 = 90 cm is never
    reachable; on main this loaded and failed later in IK."""
    text = GOOD.replace("rest_length = 30", "rest_length = 30\nextensible = false").replace(
        "pressure_limits = [0, 90]", "pressure_limits = [10, 90]")
    with pytest.raises(ccik.RobotFileError, match=r"section\[0\]\.actuator\.reference_pressure.*within"):
        ccik.load_robot(write(tmp_path, text))


def test_reference_pressure_default_outside_the_limits(tmp_path):
    path = write(tmp_path, GOOD.replace("pressure_limits = [0, 90]", "pressure_limits = [10, 90]"))
    with pytest.raises(ccik.RobotFileError, match=r"reference_pressure'.*\[10, 90\], not given, so 0"):
        ccik.load_robot(path)


def test_utf8_byte_order_mark_is_fine(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + textwrap.dedent(GOOD).encode())
    assert ccik.load_robot(path).name == "test"


def test_non_utf8_file_is_a_robot_file_error(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(textwrap.dedent(GOOD).replace('"test"', '"t\xe9st"').encode("latin-1"))
    with pytest.raises(ccik.RobotFileError, match=r"field '<encoding>': not UTF-8.*0xe9") as info:
        ccik.load_robot(path)
    assert str(path) in str(info.value)


def test_implausible_si_values_in_code_give_one_warning():
    """rest_length = 40 (meant mm) is a 40 m section: one warning that names the likely mistake."""
    with pytest.warns(UserWarning, match="rest_length = 40 m.*mm or cm given as m") as record:
        ccik.Section(rest_length=40, radius=5, length_limits=(35, 45))
    assert len(record) == 1
    with pytest.warns(UserWarning, match="radius = 0.05 m is larger than rest_length"):
        ccik.Section(rest_length=0.04, radius=0.05, length_limits=(0.035, 0.045))
    with pytest.warns(UserWarning, match="offset = 60 rad"):
        ccik.Section(rest_length=0.04, radius=0.005, offset=60, length_limits=(0.035, 0.045))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ccik.load_robot("octarm"), ccik.load_robot("tdcr2")
        ccik.Section(rest_length=0.04, radius=0.005, offset=math.pi / 3, length_limits=(0.035, 0.045))


def test_code_built_section_refuses_non_numbers():
    for bad in ("0.04", True, 0.04 + 0j):
        with pytest.raises(ValueError, match="rest_length must be a real number"):
            ccik.Section(rest_length=bad, radius=0.005, length_limits=(0.035, 0.045))
    with pytest.raises(ValueError, match="reference_pressure"):
        ccik.AffineActuator(gain=1e-7, pressure_limits=(0, 1e5), reference_pressure=2e5)
    with pytest.raises(ValueError, match="at most"):
        ccik.PolynomialActuator(coefficients=(1e-7,) * 50, pressure_limits=(0, 1e5))


def test_pressures_from_lengths_checks_its_input(octarm):
    """Lengths the pressure limits cannot produce were mapped to -1.18e6 Pa without a word."""
    with pytest.raises(ValueError, match=r"lengths\[0\] = 0.1 m is outside \[0.3, 0.405\] m.*\[0, 90\] psi"):
        octarm.pressures_from_lengths(np.full(9, 0.1))
    with pytest.raises(ValueError, match=r"lengths must be an array of real numbers"):
        octarm.pressures_from_lengths(["0.3"] * 9)
    # extrapolation on request, exact inverse of the affine map (l − L0)/gain
    q = np.full(9, 0.1)
    p = octarm.pressures_from_lengths(q, allow_outside_limits=True)
    gains = np.repeat([s.actuator.gain for s in octarm.sections], 3)
    np.testing.assert_allclose(p, (q - octarm.rest_lengths) / gains, rtol=1e-12)
    # the limits themselves (and rounding just beyond) are fine
    b = octarm.feasible_length_bounds
    np.testing.assert_allclose(octarm.pressures_from_lengths(b[:, 1] + 1e-12), 90 * PSI, rtol=1e-6)


def test_repr_has_plain_numbers(octarm, tdcr2):
    for robot in (octarm, tdcr2):
        text = repr(robot)
        assert "np.float64" not in text and "array(" not in text, text
        assert "length_limits=((0.3, 0.405)" in repr(octarm)


def test_check_lengths_checks_inextensible_sums(tdcr2):
    with pytest.raises(ValueError, match=r"lengths\[0:3\] sum to 0.135 m.*inextensible.*0.12"):
        tdcr2.check_lengths(np.full(6, 0.045))
    tdcr2.check_lengths(tdcr2.rest_lengths)
