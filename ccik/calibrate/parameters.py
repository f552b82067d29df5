"""The calibration parameters of a robot: names, nominal values, scales, bounds, selection.

One flat vector θ holds every parameter a fit could touch, in SI units:

- per section i: ``rest_length[i]`` L0 [m], ``radius[i]`` d [m], ``offset[i]`` ψ0 [rad]; a
  section with m ≠ 3 actuators, actuator_angles, per-actuator radii or routed tendons has
  ``actuator_radius[j]`` d_j [m] per actuator (j = 0..n−1, section by section) in place of
  ``radius[i]`` (its d is their mean, as in a robot file);
- per section actuator map (shared by the section's three muscles, as in a robot file), only
  with pressure data: ``gain[i]`` [m/Pa] (affine) or ``coefficient[i][k]`` [m/Pa^k]
  (polynomial, k = 1..K), and ``reference_pressure[i]`` [Pa];
- per muscle (actuator j = 0..n−1, section by section), only with pressure data:
  ``muscle_gain[j]`` [m/Pa], ``muscle_coefficient[j][k]`` [m/Pa^k] and
  ``muscle_reference_pressure[j]`` [Pa]: each muscle's own map (McKibben muscles differ by
  several percent);
- the measurement frame: ``base_position[x|y|z]`` [m] and ``base_rotation[x|y|z]`` [rad] (a
  rotation vector applied after the initial base-pose guess), and ``marker_offset[x|y|z]`` [m],
  the tracked marker in the tip frame, and ``marker_rotation[x|y|z]`` [rad], the marker body's
  orientation in the tip frame (a rotation vector; only measured poses see it, so it is in the
  default set only for pose data).

The rod model ("cosserat") adds, in layouts built with model="cosserat":
``bending_stiffness[i]`` EI [N·m²], ``linear_weight[i]`` w [N/m of rest length],
``torsional_stiffness[i]`` the ratio GJ/EI [1], ``gravity_direction[a|b]`` [1] (the direction
in the *measurement* frame, normalise(g0 + a·e1 + b·e2) with e1, e2 ⟂ g0: the tracker's frame is
arbitrary and the base pose is fitted anyway) and ``tip_force[x|y|z]`` [N, base frame]. Its
default set adds bending_stiffness, linear_weight, torsional_stiffness and gravity_direction.
Without values in the robot file the nominal (initial guess) is w = ROD_GUESS_WEIGHT N/m per
section and EI = w·L³/ROD_GUESS_SAG_DIVISOR (L the arm's rest length: a lateral sag of 10 % of L
for a uniform cantilever), GJ/EI = 1/(1 + 0.3). Under self-weight alone the rod's shape depends
on the weights and EI only through their ratios (scaling every w and EI together changes
nothing), and a section's weight is w·L0 while an affine map gives its lengths through
L0 − gain·p_ref only: the identifiability analysis then fixes one linear_weight (the scale) and
the reference pressures (ranked last in a rod layout), and says so by name.

Groups select several at once: rest_length, radius, offset, gain, coefficient,
reference_pressure, muscle_gain, muscle_coefficient, muscle_reference_pressure, geometry,
actuators, muscles (the three muscle groups), base_position, base_rotation, base_pose,
marker_offset, marker_rotation, all (section-level maps).
``rest_length[1]`` selects one.

Section or muscle maps: a per-muscle parameter replaces the section-level one of the same kind
(the map: gain or coefficients; or the reference pressure) for its section. Selecting
``muscle_gain`` (or ``muscle_gain[4]``) fits each muscle of those sections its own gain; the
section-level ``gain[i]`` of those sections is then not a parameter, and a section-level group
(``gain``, ``actuators``) selects the muscle-level parameters that replace it. Naming both
``gain[1]`` and a ``muscle_gain[j]`` of section 1 is an error. A section whose muscles already
have different maps (a per-muscle robot file) has only the muscle-level parameters.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..robot import Robot

AXES = ("x", "y", "z")
SECTION_GROUPS = ("rest_length", "radius", "actuator_radius", "offset")
ACTUATOR_GROUPS = ("gain", "coefficient", "reference_pressure")
MUSCLE_GROUPS = ("muscle_gain", "muscle_coefficient", "muscle_reference_pressure")
# The two kinds of map parameter: a section uses section-level or per-muscle values for each.
_KIND = {"gain": "map", "coefficient": "map", "reference_pressure": "reference",
         "muscle_gain": "map", "muscle_coefficient": "map", "muscle_reference_pressure": "reference"}
FRAME_GROUPS = ("base_position", "base_rotation", "marker_offset", "marker_rotation")
ROD_GROUPS = ("bending_stiffness", "linear_weight", "torsional_stiffness", "gravity_direction", "tip_force")
ROD_DEFAULT = ("bending_stiffness", "linear_weight", "torsional_stiffness", "gravity_direction")
ROD_MODEL = "cosserat"
ROD_GUESS_WEIGHT = 10.0  # [N/m]: the rod model's nominal weight per rest length without a file value
ROD_GUESS_SAG_DIVISOR = 0.8  # EI = w·L³/0.8: wL⁴/(8·EI) = 10 % of L
# The rod's nominal mechanics are an uninformed guess (the sag rule above, when the robot file
# has no values), not a measured value: a section's EI or w determined to ±50 % and fixed at that
# guess biases everything else (the held-out error rises well above the noise), while fitting it
# costs only its own wide standard error. So they are fixed only when the data do not determine
# them at all (a standard error above their scale, the guess itself).
_ROD_WEAK = ("bending_stiffness", "linear_weight", "torsional_stiffness")
ROD_FIX_THRESHOLD = 1.0
GROUPS = {
    "geometry": SECTION_GROUPS,
    "actuators": ACTUATOR_GROUPS,
    "muscles": MUSCLE_GROUPS,
    "base_pose": ("base_position", "base_rotation"),
    "all": SECTION_GROUPS + ACTUATOR_GROUPS + FRAME_GROUPS,
    "mechanics": ROD_GROUPS,
}
DEFAULT_PARAMETERS = ("geometry", "actuators", "base_pose", "marker_offset")

# When the data cannot separate several parameters, the one latest in this order is fixed:
# the measurement frame absorbs what it can, the first section's ψ0 is the conventional gauge of
# the base frame's x axis, and a threshold pressure is what an extension at rest explains least.
_PRIORITY = ("base_position", "base_rotation", "marker_offset", "marker_rotation", "rest_length", "radius",
             "actuator_radius", "gain",
             "coefficient", "muscle_gain", "muscle_coefficient", "offset", "reference_pressure",
             "muscle_reference_pressure",
             # the rod's: gravity's direction and EI are kept before w (only w/EI is identifiable
             # under self-weight), GJ/EI and the tip force before w too
             "gravity_direction", "bending_stiffness", "torsional_stiffness", "tip_force", "linear_weight")
# The rod's mass is conserved (w per rest length): a section's weight is w·L0, while its
# lengths under an affine map depend on L0 − gain·p_ref only. So (L0, p_ref) are separated
# only through the weight, exactly as w is, and the reference pressure, not w, is the gauge:
# fixing w instead would leave L0 and p_ref to carry the weight, and with them EI's columns
# (only the ratios weight/EI are identifiable under self-weight) would be ill-determined.
_ROD_PRIORITY = tuple(g for g in _PRIORITY if g not in ("reference_pressure", "muscle_reference_pressure")) + \
    ("reference_pressure", "muscle_reference_pressure")


@dataclass(frozen=True)
class Parameter:
    """One scalar parameter: its name, group, section (or -1), nominal value [SI], the scale
    used to normalise it [SI] and its physical bounds [SI]."""

    name: str
    group: str
    section: int
    nominal: float
    scale: float
    lower: float
    upper: float
    unit: str
    index: int = 0  # axis or coefficient index
    actuator: int = -1  # the muscle (0..n−1) of a per-muscle parameter


@dataclass(frozen=True)
class ParameterLayout:
    """Every parameter of one robot for one kind of input ("pressures" or "lengths")."""

    parameters: tuple[Parameter, ...]
    inputs: str
    model: str | None = None  # "cosserat": the rod's parameters are in the layout
    gravity_declared: bool = False  # the data declare gravity's direction: it is not fitted

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    @property
    def nominal(self) -> np.ndarray:
        return np.array([p.nominal for p in self.parameters])

    @property
    def scales(self) -> np.ndarray:
        return np.array([p.scale for p in self.parameters])

    @property
    def lower(self) -> np.ndarray:
        return np.array([p.lower for p in self.parameters])

    @property
    def upper(self) -> np.ndarray:
        return np.array([p.upper for p in self.parameters])

    def __len__(self):
        return len(self.parameters)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def select(self, selection) -> np.ndarray:
        """Indices of the parameters named by `selection` (names or groups, a string or a
        sequence; None for the default set). ValueError naming an unknown one."""
        if selection is None:
            rod = tuple(g for g in ROD_DEFAULT if not (self.gravity_declared and g == "gravity_direction"))
            selection = DEFAULT_PARAMETERS + (rod if self.model == ROD_MODEL else ())
        if isinstance(selection, str):
            selection = [s.strip() for s in selection.split(",") if s.strip()]
        chosen: list[int] = []
        base_groups = SECTION_GROUPS + ACTUATOR_GROUPS + MUSCLE_GROUPS + FRAME_GROUPS + \
            (ROD_GROUPS if self.model == ROD_MODEL else ())
        for item in selection:
            if not isinstance(item, str):
                raise ValueError(f"parameters: expected names, got {item!r}")
            composite = item in GROUPS
            groups = GROUPS.get(item, (item,))
            # a section-level actuator group also takes the per-muscle parameters that replace it
            groups = tuple(groups) + tuple("muscle_" + g for g in groups if g in ACTUATOR_GROUPS)
            if "radius" in groups:  # a section with per-actuator radii has those in place of radius[i]
                groups += ("actuator_radius",)
            hits = [i for i, p in enumerate(self.parameters) if p.group in groups or p.name == item]
            if not hits and not composite:
                if item.split("[")[0] in ACTUATOR_GROUPS + MUSCLE_GROUPS and self.inputs == "lengths":
                    raise ValueError(f"parameters: {item!r} needs pressure data (these measurements give lengths)")
                if item in base_groups:
                    raise ValueError(f"parameters: this robot has no {item!r} parameter")
                raise ValueError(
                    f"parameters: unknown parameter {item!r}; known: {', '.join(self.names)}, "
                    f"or a group: {', '.join(base_groups + tuple(GROUPS))}"
                )
            if self.gravity_declared and any(self.parameters[h].group == "gravity_direction" for h in hits):
                raise ValueError(f"parameters: {item!r}: the measurements declare gravity's direction "
                                 "(Measurements(gravity_direction=...) or the CSV's '# gravity_direction' line), "
                                 "so it is not fitted; leave it out, or drop the declaration to fit it")
            chosen.extend(h for h in hits if h not in chosen)
        if not chosen:
            raise ValueError("parameters: the selection names no parameter of this robot")
        return np.array(sorted(chosen), dtype=int)

    def fix_thresholds(self, indices, threshold: float) -> np.ndarray:
        """Per parameter of `indices`, the scaled standard error above which a fit fixes it at
        its nominal value: `threshold`, or ROD_FIX_THRESHOLD for the rod's mechanics."""
        return np.array([max(threshold, ROD_FIX_THRESHOLD) if self.parameters[i].group in _ROD_WEAK else threshold
                         for i in indices])

    def priority(self, indices) -> list[int]:
        """`indices` ordered from the parameter to keep most to the one to fix first."""
        order = _ROD_PRIORITY if self.model == ROD_MODEL else _PRIORITY

        # Per-actuator radii of a section with m > 3 actuators span, to first order, the effect of
        # its offset (a rotation of the layout): keep the offset and fix a radius instead, or the
        # fit stays far from the data with every offset at its nominal value.
        per_actuator = any(p.group == "actuator_radius" for p in self.parameters)

        def key(i):
            p = self.parameters[i]
            rank = order.index(p.group)
            if per_actuator and p.group == "offset":
                rank = order.index("actuator_radius") - 0.5
            # ψ0 of section 0 last among the offsets: it is the base frame's gauge.
            sub = -p.section if p.group == "offset" else p.section
            return (rank, sub, p.actuator, p.index)
        return sorted(indices, key=key)


def _expand(selection) -> list[str]:
    if selection is None:
        selection = DEFAULT_PARAMETERS
    if isinstance(selection, str):
        selection = [s.strip() for s in selection.split(",") if s.strip()]
    out = []
    for item in selection:
        if not isinstance(item, str):
            raise ValueError(f"parameters: expected names, got {item!r}")
        out.extend(GROUPS.get(item, (item,)))
    return out


_NAME = re.compile(r"^(gain|coefficient|reference_pressure|muscle_gain|muscle_coefficient|"
                   r"muscle_reference_pressure)\[(\d+)\](?:\[\d+\])?$")


def per_muscle_kinds(robot: Robot, selection=None) -> dict[int, set]:
    """{section: {"map", "reference"}}: which kinds of map parameter each section fits per muscle,
    for `selection` (see the module docstring). ValueError for a section-level name that a
    per-muscle one replaces."""
    n = robot.n_actuators
    modes: dict[int, set] = {i: set() for i in range(robot.n_sections)}
    for i, s in enumerate(robot.sections):
        if s.actuators is not None and not s.actuators_shared:
            modes[i] |= {"map", "reference"}  # no section-level map to fit
    items = _expand(selection)

    def has(i, group):
        maps = robot.sections[i].actuators
        return maps is not None and (group != "muscle_gain" or any(a.is_affine for a in maps)) and (
            group != "muscle_coefficient" or any(not a.is_affine for a in maps))

    for item in items:
        m = _NAME.match(item)
        if item in MUSCLE_GROUPS:
            for i in range(robot.n_sections):
                if has(i, item):
                    modes[i].add(_KIND[item])
        elif m and m.group(1).startswith("muscle_") and int(m.group(2)) < n:
            modes[section_of_actuator(robot, int(m.group(2)))].add(_KIND[m.group(1)])
    for item in items:
        m = _NAME.match(item)
        if m and not m.group(1).startswith("muscle_"):
            i = int(m.group(2))
            if i < robot.n_sections and _KIND[m.group(1)] in modes[i]:
                why = ("its muscles have their own maps" if not robot.sections[i].actuators_shared
                       else f"a per-muscle {_KIND[m.group(1)]} parameter of section {i} is selected too")
                rows = robot.section_slice(i)
                raise ValueError(f"parameters: {item!r} is not a parameter here: {why}; name the muscles' "
                                 f"own (muscle_{m.group(1)}[{rows.start}..{rows.stop - 1}]) instead")
    return modes


def section_of_actuator(robot: Robot, j: int) -> int:
    """The section whose actuators include actuator j (0..n−1)."""
    return next(i for i in range(robot.n_sections) if j < robot.section_slice(i).stop)


def layout_for(robot: Robot, inputs: str, selection=None, model: str | None = None,
               gravity_declared: bool = False) -> ParameterLayout:
    """All parameters of `robot` for input kind "pressures" or "lengths". `selection` (the
    parameters to be fitted) decides which sections have per-muscle map parameters in place of
    section-level ones (see the module docstring); None: only sections whose muscles differ.
    model="cosserat" adds the rod's mechanical parameters; gravity_declared: the data declare
    gravity's direction, so gravity_direction is not in the default set (and naming it is an
    error)."""
    total = sum(s.rest_length for s in robot.sections)
    params: list[Parameter] = []
    for i, s in enumerate(robot.sections):
        params.append(Parameter(f"rest_length[{i}]", "rest_length", i, s.rest_length, s.rest_length,
                                0.5 * s.rest_length, 2.0 * s.rest_length, "m"))
        if s.standard_layout:
            params.append(Parameter(f"radius[{i}]", "radius", i, s.radius, s.radius,
                                    0.2 * s.radius, 5.0 * s.radius, "m"))
        else:  # each actuator its own distance from the backbone (a routed tendon: in every section it crosses)
            start = robot.section_slice(i).start
            params += [Parameter(f"actuator_radius[{start + k}]", "actuator_radius", i, d, d, 0.2 * d, 5.0 * d, "m",
                                 actuator=start + k) for k, d in enumerate(s.radii)]
        params.append(Parameter(f"offset[{i}]", "offset", i, s.offset, 1.0,
                                s.offset - math.pi, s.offset + math.pi, "rad"))
    if inputs == "pressures":
        modes = per_muscle_kinds(robot, selection)
        for i, s in enumerate(robot.sections):
            for kind in ("map", "reference"):
                if kind in modes[i]:
                    start = robot.section_slice(i).start
                    for k, a in enumerate(s.actuators):
                        params += _map_parameters(s, a, kind, "muscle_", f"{start + k}", i, start + k)
                else:
                    params += _map_parameters(s, s.actuators[0], kind, "", f"{i}", i, -1)
    for group, scale, bound, unit in (("base_position", 0.1 * total, 10.0 * total, "m"),
                                      ("base_rotation", 1.0, math.pi, "rad"),
                                      ("marker_offset", 0.1 * total, total, "m"),
                                      ("marker_rotation", 1.0, math.pi, "rad")):
        for k, axis in enumerate(AXES):
            params.append(Parameter(f"{group}[{axis}]", group, -1, 0.0, scale, -bound, bound, unit, index=k))
    if model == ROD_MODEL:
        params += rod_parameters(robot)
    return ParameterLayout(tuple(params), inputs, model if model == ROD_MODEL else None,
                           bool(gravity_declared) and model == ROD_MODEL)


def rod_parameters(robot: Robot) -> list[Parameter]:
    """The rod model's mechanical parameters (module docstring), nominal from the robot file or
    the documented initial guess."""
    total = sum(s.rest_length for s in robot.sections)
    out = []
    for i, s in enumerate(robot.sections):
        w = s.linear_weight if s.linear_weight is not None else ROD_GUESS_WEIGHT
        ei = s.bending_stiffness if s.bending_stiffness is not None else \
            max(w, ROD_GUESS_WEIGHT) * total ** 3 / ROD_GUESS_SAG_DIVISOR
        out.append(Parameter(f"bending_stiffness[{i}]", "bending_stiffness", i, ei, ei, 1e-3 * ei, 1e3 * ei, "N·m²"))
        w_scale = w if w > 0 else ROD_GUESS_WEIGHT
        out.append(Parameter(f"linear_weight[{i}]", "linear_weight", i, w, w_scale, 0.0, 100.0 * w_scale, "N/m"))
        out.append(Parameter(f"torsional_stiffness[{i}]", "torsional_stiffness", i, 1 / 1.3, 0.5, 0.05, 5.0, "1"))
    for k, axis in enumerate(("a", "b")):
        out.append(Parameter(f"gravity_direction[{axis}]", "gravity_direction", -1, 0.0, 0.5, -2.0, 2.0, "1", index=k))
    weight = sum((s.linear_weight if s.linear_weight is not None else ROD_GUESS_WEIGHT) * s.rest_length
                 for s in robot.sections)
    for k, axis in enumerate(AXES):
        out.append(Parameter(f"tip_force[{axis}]", "tip_force", -1, 0.0, 0.1 * weight, -10 * weight, 10 * weight, "N",
                             index=k))
    return out


def _map_parameters(s, a, kind, prefix, where, i, j) -> list[Parameter]:
    """The parameters of one actuator map `a` of section `s`: its gain or coefficients ("map") or
    its reference pressure ("reference"), named prefix + group + [where]."""
    lo, hi = a.pressure_limits
    span = hi - lo
    if kind == "reference":
        # A Robot's reference pressure must lie within its pressure limits (L0 is the length there).
        # Per-muscle thresholds and L0 meet only in l_j = L0 + e_j(p − p_ref,j) (affine: L0 − g_j·p_ref,j):
        # one of the four is fixed (a gauge), and the others may then need values beyond the limits;
        # the fitted robot moves L0 and them together (the same lengths) back within them.
        wide = j >= 0
        return [Parameter(f"{prefix}reference_pressure[{where}]", prefix + "reference_pressure", i,
                          a.reference_pressure, span, lo - span if wide else lo, hi + span if wide else hi,
                          "Pa", actuator=j)]
    if a.is_affine:
        # Bounds keep the gain's sign: an extending muscle stays extending, a contracting one contracting.
        g = a.gain
        return [Parameter(f"{prefix}gain[{where}]", prefix + "gain", i, g, abs(g), min(0.1 * g, 10.0 * g),
                          max(0.1 * g, 10.0 * g), "m/Pa", actuator=j)]
    out = []
    for k, c in enumerate(a.coefficients, start=1):
        scale = abs(c) if c != 0 else s.rest_length / span**k
        bound = 10.0 * max(abs(c), s.rest_length / span**k)
        signed = k == 1 and c != 0  # the linear term keeps its sign (extending or contracting)
        lower = min(0.1 * c, 10.0 * c) if signed else -bound
        upper = max(0.1 * c, 10.0 * c) if signed else bound
        out.append(Parameter(f"{prefix}coefficient[{where}][{k}]", prefix + "coefficient", i, c, scale, lower, upper,
                             f"m/Pa^{k}", index=k, actuator=j))
    return out
