"""The measurement model: commanded inputs and calibration parameters → the tracked marker's
position in the measurement frame, with its exact Jacobian with respect to the parameters.

    y = t_b + R_b · (p_tip(l, g) + R_tip(l, g) · m),   R_b = R_guess · exp([r]×)

l are the actuator lengths (given, or L0 + map(p − p_ref) from pressures), g the models' geometry
vector, (t_b, r) the base pose and m the marker offset. The forward kinematics is the model's own
symbolic function (`Model.parametric_function`), so every model name gets the same fit, and the
derivatives are CasADi's exact ones.
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from ..model import model_kind
from ..models.chain import Kind, build
from ..models.arc import arc_functions_of_square
from ..robot import ACTUATORS_PER_SECTION, Robot
from .parameters import ParameterLayout


def _skew(w):
    return ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0))


def rotation_of_vector(w) -> ca.SX:
    """exp([w]×), smooth at w = 0 (sin a/a and (1 − cos a)/a² as functions of a²)."""
    K = _skew(w)
    zeta, versine, _ = arc_functions_of_square(ca.dot(w, w))
    return ca.SX.eye(3) + zeta * K + versine * (K @ K)


def rotation_matrix(w) -> np.ndarray:
    """Numeric exp([w]×) for a rotation vector w [rad]."""
    w = np.asarray(w, dtype=float)
    a = float(np.linalg.norm(w))
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if a < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + np.sin(a) / a * K + (1 - np.cos(a)) / a**2 * K @ K


def _structure(robot: Robot, layout: ParameterLayout) -> tuple:
    """(per actuator its map's form, per section n_disks, per section its actuator layout or
    None for a standard section: (angles relative to the offset [rad], routed from the base))."""
    acts = []  # per muscle: its map's form (the layout's names say whose parameters it uses)
    for a in robot.actuators:
        acts.append(None if (a is None or layout.inputs == "lengths") else
                    ("affine",) if a.is_affine else ("polynomial", len(a.coefficients)))
    layouts = None if robot.standard_layout else tuple(
        None if s.standard_layout else (tuple(float(v) for v in s.actuator_angles - s.offset),
                                        s.tendon_routing == "base") for s in robot.sections)
    return tuple(acts), tuple(float(s.n_disks) for s in robot.sections), layouts


# The batch loop's sizes and names, defined before ccik/csrc/ccik_calibration_batch.c.
_WRAPPER_DEFINES = ("#define CAL_ARG {arg}\n#define CAL_RES {res}\n#define CAL_IW {iw}\n#define CAL_W {w}\n"
                    "#define CAL_NU {nu}\n#define CAL_P {p}\n#define CAL_FJ {fj}\n#define CAL_FY {fy}\n")
_compiled: dict = {}


def _compiled_batch(key: tuple, with_j: ca.Function, only_y: ca.Function):
    """ctypes entry of the batch loop compiled from the CasADi functions (cached on disk), or
    None without a C compiler (then CasADi's virtual machine evaluates them)."""
    import ctypes
    import os

    from ..compiled import CSRC, build_shared_library, casadi_source, compiler

    if key in _compiled:
        return _compiled[key]
    fn = None
    if compiler() is not None and not os.environ.get("CCIK_NO_COMPILE"):
        try:
            size = {k: max(getattr(with_j, f"sz_{k}")(), getattr(only_y, f"sz_{k}")()) for k in ("arg", "res", "iw", "w")}
            source = casadi_source([with_j, only_y]) + _WRAPPER_DEFINES.format(
                **size, nu=with_j.size1_in(0), p=with_j.size2_out(1), fj=with_j.name(), fy=only_y.name()) + \
                (CSRC / "ccik_calibration_batch.c").read_text()
            lib = ctypes.CDLL(str(build_shared_library(source, "ccik_calibration")))
            fn = lib.ccik_calibration_batch
            fn.argtypes = [ctypes.c_long] + [ctypes.c_void_p] * 5
            fn.restype = None
        except (RuntimeError, OSError):
            fn = None
    _compiled[key] = fn
    return fn


class MeasurementFunctions:
    """Numeric evaluation of y and ∂y/∂θ for N samples at once: compiled C (generated from the
    CasADi functions) when a compiler is available, else CasADi's virtual machine, mapped."""

    def __init__(self, robot: Robot, model: str, model_options: dict, layout: ParameterLayout):
        acts, disks, layouts = _structure(robot, layout)
        self.layout = layout
        self.n_parameters = len(layout)
        if model == "cosserat":
            if layouts is not None:
                raise ValueError(f"model 'cosserat': robot '{robot.name}' has sections with m ≠ 3 actuators, "
                                 "actuator_angles, per-actuator radii or routed tendons, which the rod model does not take")
            nodes, g0 = _rod_options(model_options, layout)
            structure = ("cosserat", robot.n_sections, nodes, g0, acts, disks, tuple(layout.names), layout.inputs)
            self._single, self._single_y, self._rotation = _build_rod(*structure[1:])
        else:
            kind = model_kind(robot, model, model_options)  # checks the model takes this robot
            # The constant actuator map of the Kind is the nominal geometry's; a calibration
            # builds it from the parameters instead (_standard_lengths), into the standard kind.
            kind = Kind(kind.model, kind.options, kind.n_sections)
            structure = (kind, acts, disks, tuple(layout.names), layout.inputs, layouts)
            self._single, self._single_y, self._rotation = _build(*structure)
        self._batch = _compiled_batch(structure, self._single, self._single_y)
        self._mapped: dict = {}

    def mapped(self, n: int, jacobian: bool):
        """The CasADi Function of n samples at once (inputs (k, n), θ, the rotation guess
        column-major) → positions (3, n) [m], with jacobian their ∂y/∂θ (3n, P) too."""
        key = (n, jacobian)
        if key not in self._mapped:
            if len(self._mapped) > 8:
                self._mapped.clear()
            self._mapped[key] = (self._single if jacobian else self._single_y).map(n, "serial")
        return self._mapped[key]

    def _c_eval(self, inputs, theta, rotation_guess, jacobian: bool):
        U = np.ascontiguousarray(inputs, dtype=float)
        th = np.ascontiguousarray(theta, dtype=float)
        rg = np.ascontiguousarray(rotation_guess.reshape(-1, order="F"), dtype=float)
        N = U.shape[0]
        y = np.empty((N, 3))
        J = np.empty((N, self.n_parameters, 3)) if jacobian else None
        self._batch(N, U.ctypes.data, th.ctypes.data, rg.ctypes.data, y.ctypes.data,
                    J.ctypes.data if jacobian else None)
        return y, (J.transpose(0, 2, 1) if jacobian else None)

    def positions(self, inputs: np.ndarray, theta: np.ndarray, rotation_guess: np.ndarray) -> np.ndarray:
        """(N, 3) marker positions [m] in the measurement frame."""
        if self._batch is not None:
            return self._c_eval(inputs, theta, rotation_guess, False)[0]
        N = inputs.shape[0]
        y = self.mapped(N, False)(inputs.T, theta, rotation_guess.reshape(-1, order="F"))
        return np.asarray(y).T.reshape(N, 3)

    def positions_and_jacobian(self, inputs, theta, rotation_guess) -> tuple[np.ndarray, np.ndarray]:
        """((N, 3) positions [m], (N, 3, P) ∂y/∂θ [SI])."""
        if self._batch is not None:
            return self._c_eval(inputs, theta, rotation_guess, True)
        N = inputs.shape[0]
        y, J = self.mapped(N, True)(inputs.T, theta, rotation_guess.reshape(-1, order="F"))
        y = np.asarray(y).T.reshape(N, 3)
        J = np.asarray(J).reshape(3, N, self.n_parameters).transpose(1, 0, 2)
        return y, J

    def orientations_and_jacobian(self, inputs, theta, rotation_guess) -> tuple[np.ndarray, np.ndarray]:
        """((N, 3, 3) marker-frame rotations in the measurement frame, (N, 3, 3, P) their
        derivatives), by CasADi's virtual machine (poses are the less common input)."""
        N = inputs.shape[0]
        key = (N, "rotation")
        if key not in self._mapped:
            self._mapped[key] = self._rotation.map(N, "serial")
        R, dR = self._mapped[key](inputs.T, theta, rotation_guess.reshape(-1, order="F"))
        R = np.asarray(R).T.reshape(N, 3, 3).transpose(0, 2, 1)  # column-major vec → matrix
        dR = np.asarray(dR).reshape(9, N, self.n_parameters).transpose(1, 0, 2)
        dR = dR.reshape(N, 3, 3, self.n_parameters).transpose(0, 2, 1, 3)
        return R, dR


@lru_cache(maxsize=32)
def _build(kind, acts, disks, names, inputs, layouts=None):
    ns = kind.n_sections
    n = len(acts)
    P = len(names)
    index = {name: i for i, name in enumerate(names)}
    theta = ca.SX.sym("theta", P)
    u = ca.SX.sym("inputs", n)
    rotation_guess = ca.SX.sym("rotation_guess", 9)  # column-major 3×3
    R_guess = ca.reshape(rotation_guess, 3, 3)
    lengths, geometry = _lengths_and_geometry(theta, u, index, acts, disks, ns, layouts)
    if layouts is not None:
        lengths = _standard_lengths(theta, index, lengths, layouts)
    T = build(kind).fk(ca.vertcat(*lengths), ca.vertcat(*geometry))
    base_t = ca.vertcat(*[theta[index[f"base_position[{a}]"]] for a in "xyz"])
    base_r = ca.vertcat(*[theta[index[f"base_rotation[{a}]"]] for a in "xyz"])
    marker = ca.vertcat(*[theta[index[f"marker_offset[{a}]"]] for a in "xyz"])
    R_b = R_guess @ rotation_of_vector(base_r)
    y = base_t + R_b @ (T[:3, 3] + T[:3, :3] @ marker)
    J = ca.densify(ca.jacobian(y, theta))  # dense, so that generated C writes every entry
    args, arg_names = [u, theta, rotation_guess], ["inputs", "theta", "rotation_guess"]
    with_j = ca.Function("calibration_measurement_jacobian", args, [y, J], arg_names, ["y", "dy_dtheta"])
    only_y = ca.Function("calibration_measurement", args, [y], arg_names, ["y"])
    # The marker frame's orientation (the tip frame turned by marker_rotation) and its derivative, for measured poses.
    marker_r = ca.vertcat(*[theta[index[f"marker_rotation[{a}]"]] for a in "xyz"])
    R_marker = ca.vec(R_b @ T[:3, :3] @ rotation_of_vector(marker_r))  # column-major
    dR = ca.densify(ca.jacobian(R_marker, theta))
    rotation = ca.Function("calibration_orientation_jacobian", args, [R_marker, dR], arg_names,
                           ["marker_rotation", "d_marker_rotation_dtheta"])
    return with_j, only_y, rotation


def _section_counts(layouts, ns) -> list[int]:
    return [ACTUATORS_PER_SECTION if layouts is None or layouts[i] is None else len(layouts[i][0]) for i in range(ns)]


def _section_radius(theta, index, layouts, i, start):
    """The models' d of section i: radius[i], or the mean of its per-actuator radii."""
    if layouts is None or layouts[i] is None:
        return theta[index[f"radius[{i}]"]]
    m = len(layouts[i][0])
    return sum(theta[index[f"actuator_radius[{start + k}]"]] for k in range(m)) / m


def _lengths_and_geometry(theta, u, index, acts, disks, ns, layouts=None):
    """(actuator lengths, geometry vector entries) as expressions of θ and the inputs u."""
    geometry, lengths = [], []
    counts = _section_counts(layouts, ns)
    start = 0
    for i in range(ns):
        L0 = theta[index[f"rest_length[{i}]"]]
        geometry += [L0, _section_radius(theta, index, layouts, i, start), theta[index[f"offset[{i}]"]], disks[i]]
        for k in range(counts[i]):
            j = start + k
            ui = u[j]
            if acts[j] is None:
                lengths.append(ui)
                continue

            def value(group, tail=""):
                # the muscle's own parameter where the layout has one, else its section's
                own = f"muscle_{group}[{j}]{tail}"
                return theta[index[own] if own in index else index[f"{group}[{i}]{tail}"]]

            x = ui - value("reference_pressure")
            if acts[j][0] == "affine":
                lengths.append(L0 + value("gain") * x)
            else:
                ext, power = 0, 1
                for c in range(1, acts[j][1] + 1):
                    power = power * x
                    ext = ext + value("coefficient", f"[{c}]") * power
                lengths.append(L0 + ext)
        start += counts[i]
    return lengths, geometry


def _path_rows(angles, radii):
    """(m, 3) M(θ): path lengths l_k = s − d_k·θ·cos(ψ_k − β) = M·(s, θ cos β, θ sin β)."""
    return ca.vertcat(*[ca.horzcat(1, -d * ca.cos(a), -d * ca.sin(a)) for a, d in zip(angles, radii)])


def _standard_lengths(theta, index, lengths, layouts):
    """The section formulas' three lengths per section from the actuators' lengths, with the
    actuator map built from the parameters (ccik.robot's _layout, symbolic in the offsets and
    per-actuator radii): routed lengths unrouted section by section, each section's arc
    x_i = M_i⁺·l_i (least squares, exact on consistent lengths), then the standard layout's
    lengths of that arc, M_std,i·x_i (docs/conventions.md)."""
    ns = len(layouts)
    counts = _section_counts(layouts, ns)
    starts = np.concatenate([[0], np.cumsum(counts)]).astype(int)
    angles, radii, pinv = [], [], []
    for i in range(ns):
        offset = theta[index[f"offset[{i}]"]]
        if layouts[i] is None:
            d = theta[index[f"radius[{i}]"]]
            angles.append([offset + k * 2 * math.pi / 3 for k in range(3)])
            radii.append([d] * 3)
        else:
            angles.append([offset + a for a in layouts[i][0]])
            radii.append([theta[index[f"actuator_radius[{starts[i] + k}]"]] for k in range(counts[i])])
        M = _path_rows(angles[i], radii[i])
        pinv.append(ca.solve(M.T @ M, M.T))  # (MᵀM)⁻¹Mᵀ: M has full column rank (three non-collinear actuators)
    arcs, out = [], []
    for i in range(ns):
        q_i = ca.vertcat(*lengths[starts[i]:starts[i + 1]])
        if layouts[i] is not None and layouts[i][1]:  # routed: minus its paths through sections 0..i−1
            for j in range(i):
                q_i = q_i - _path_rows(angles[i], radii[i]) @ arcs[j]
        x = pinv[i] @ q_i
        arcs.append(x)
        if layouts[i] is None:
            out += [q_i[k] for k in range(3)]
            continue
        d = _section_radius(theta, index, layouts, i, starts[i])
        offset = theta[index[f"offset[{i}]"]]
        std = _path_rows([offset + k * 2 * math.pi / 3 for k in range(3)], [d] * 3) @ x
        out += [std[k] for k in range(3)]
    return out


def _rod_options(model_options: dict, layout: ParameterLayout) -> tuple:
    """(nodes, nominal gravity direction in the measurement frame) of a rod calibration; the
    mechanics themselves are parameters (ccik.calibrate.parameters)."""
    from ..models import cosserat

    if layout.model != "cosserat":
        raise ValueError("model 'cosserat': the parameter layout has no rod parameters (build it with "
                         "layout_for(..., model='cosserat'))")
    allowed = {"nodes", "gravity_direction"}
    unknown = set(model_options) - allowed
    if unknown:
        raise ValueError(f"unknown option(s) {', '.join(sorted(unknown))} for calibrating model 'cosserat' (allowed: "
                         f"nodes, gravity_direction; the mechanics are parameters)")
    nodes = model_options.get("nodes", cosserat.DEFAULT_NODES)
    g0 = model_options.get("gravity_direction", (0.0, 0.0, -1.0))
    cosserat.check_options(nodes=nodes, gravity_direction=g0)
    g0 = np.asarray(g0, dtype=float)
    return int(nodes), tuple(float(v) for v in g0 / np.linalg.norm(g0))


def rod_gravity(layout: ParameterLayout, theta, model_options: dict) -> np.ndarray:
    """The rod calibration's gravity direction in the measurement frame (unit 3-vector) at θ."""
    _, g0 = _rod_options(model_options, layout)
    e1, e2 = _tangent_basis(g0)
    g = np.asarray(g0) + theta[layout.index("gravity_direction[a]")] * e1 + theta[layout.index("gravity_direction[b]")] * e2
    return g / np.linalg.norm(g)


def _tangent_basis(g0) -> tuple[np.ndarray, np.ndarray]:
    g0 = np.asarray(g0, dtype=float)
    helper = np.eye(3)[int(np.argmin(np.abs(g0)))]
    e1 = np.cross(g0, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(g0, e1)


@lru_cache(maxsize=16)
def _build_rod(ns, nodes, g0, acts, disks, names, inputs):
    """The measurement function of the rod model: the same y as _build, with the rod solved by
    its fixed-iteration Newton solve and ∂y/∂θ by implicit differentiation at the solution
    (∂m0/∂θ = −(∂r/∂m0)⁻¹·∂r/∂θ, r the tip moment)."""
    from ..models import cosserat
    from ..models.cosserat import MECHANICS_PER_SECTION, rod_functions, solve_moment

    n = ACTUATORS_PER_SECTION * ns
    index = {name: i for i, name in enumerate(names)}
    theta = ca.SX.sym("theta", len(names))
    u = ca.SX.sym("inputs", n)
    rotation_guess = ca.SX.sym("rotation_guess", 9)
    R_guess = ca.reshape(rotation_guess, 3, 3)
    lengths, geometry = _lengths_and_geometry(theta, u, index, acts, disks, ns)
    base_t = ca.vertcat(*[theta[index[f"base_position[{a}]"]] for a in "xyz"])
    base_r = ca.vertcat(*[theta[index[f"base_rotation[{a}]"]] for a in "xyz"])
    marker = ca.vertcat(*[theta[index[f"marker_offset[{a}]"]] for a in "xyz"])
    marker_r = ca.vertcat(*[theta[index[f"marker_rotation[{a}]"]] for a in "xyz"])
    R_b = R_guess @ rotation_of_vector(base_r)
    e1, e2 = _tangent_basis(g0)
    g = ca.DM(g0) + theta[index["gravity_direction[a]"]] * ca.DM(e1) + theta[index["gravity_direction[b]"]] * ca.DM(e2)
    g_base = R_b.T @ (g / ca.norm_2(g))  # gravity is a direction in the measurement frame
    mech = []
    for i in range(ns):
        mech += [theta[index[f"bending_stiffness[{i}]"]], theta[index[f"linear_weight[{i}]"]],
                 theta[index[f"torsional_stiffness[{i}]"]]]
    force = ca.vertcat(*[theta[index[f"tip_force[{a}]"]] for a in "xyz"])
    P = ca.vertcat(*geometry, *mech, g_base, force)
    pre = ca.Function("rod_calibration_inputs", [u, theta, rotation_guess],
                      [ca.vertcat(*lengths), P, base_t, ca.vec(R_b), marker, marker_r])
    assert P.numel() == cosserat.parameter_count(ns) and MECHANICS_PER_SECTION == 3

    f = rod_functions(ns, nodes)
    U, TH, RG, M0 = ca.MX.sym("inputs", n), ca.MX.sym("theta", len(names)), ca.MX.sym("rotation_guess", 9), \
        ca.MX.sym("m0", 3)
    q, Pm, t_b, Rb_vec, mk, mk_r = pre(U, TH, RG)
    Rb = ca.reshape(Rb_vec, 3, 3)
    T_vec, err, load = f.pose(M0, q, Pm)
    T = ca.reshape(T_vec, 4, 4).T
    r = f.residual(M0, q, Pm)
    y = t_b + Rb @ (T[:3, 3] + T[:3, :3] @ mk)
    dm = -_inverse3_mx(ca.jacobian(r, M0)) @ ca.jacobian(r, TH)
    J = ca.densify(ca.jacobian(y, TH) + ca.jacobian(y, M0) @ dm)
    R_marker = ca.vec(Rb @ T[:3, :3] @ _rotation_of_vector_mx(mk_r))
    dR = ca.densify(ca.jacobian(R_marker, TH) + ca.jacobian(R_marker, M0) @ dm)
    inner = ca.Function("rod_calibration_at", [M0, U, TH, RG], [y, J, R_marker, dR, err, load])
    q2, P2, *_ = pre(U, TH, RG)
    m = solve_moment(f, q2, P2, levels=cosserat.COMPILED_LEVELS, n_sections=ns,
                     intermediate_iterations=cosserat.INTERMEDIATE_ITERATIONS)
    y_, J_, Rm_, dR_, err_, load_ = inner(m, U, TH, RG)
    ok = ca.logic_and(err_ <= cosserat.TOLERANCE, load_ <= cosserat.DIRECT_LOAD_LIMIT)
    nan = ca.DM.nan(1, 1)
    y_ = ca.if_else(ok, y_, nan * ca.DM.ones(3, 1))
    J_ = ca.if_else(ok, J_, nan * ca.DM.ones(3, len(names)))
    args, arg_names = [U, TH, RG], ["inputs", "theta", "rotation_guess"]
    with_j = ca.Function("calibration_rod_measurement_jacobian", args, [y_, J_], arg_names, ["y", "dy_dtheta"])
    only_y = ca.Function("calibration_rod_measurement", args, [y_], arg_names, ["y"])
    rotation = ca.Function("calibration_rod_orientation_jacobian", args, [Rm_, dR_], arg_names,
                           ["marker_rotation", "d_marker_rotation_dtheta"])
    return with_j, only_y, rotation


def _inverse3_mx(A):
    from ..models.cosserat import inverse3

    return inverse3(A)


def _rotation_of_vector_mx(w):
    """exp([w]×) for an MX w (the marker rotation is small: the same series as rotation_of_vector)."""
    w_s = ca.SX.sym("w", 3)
    f = ca.Function("rotation_of_vector", [w_s], [rotation_of_vector(w_s)])
    return f(w)
