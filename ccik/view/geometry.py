"""What the view draws, as plain arrays: the backbone, its frames, the actuator paths, the disks.

No viser here: these functions are the geometry the browser view shows, testable on their own.
Frames and angles follow docs/conventions.md: within a section, the frame at fraction ξ is the
section's base frame rotated by ξ·θ about the bending axis (−sin β, cos β, 0) (no twist about the
backbone), and actuator k sits at radius d and angle ψ_k = ψ0 + (k − 1)·2π/3 in that frame.
All lengths in metres, in the robot's base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

POINTS_PER_SECTION = 100  # backbone samples per section (the streaming load)
TUBE_SIDES = 10  # vertices around the backbone tube
ACTUATOR_STRIDE = 4  # actuator paths use every 4th backbone sample (they are thin: a smaller stream)
TUBE_RADIUS_FRACTION = 0.35  # backbone tube radius as a fraction of the section's actuator radius d
DISK_RADIUS_FRACTION = 1.35  # spacer-disk radius as a fraction of d (the tendons pass inside it)


@dataclass(frozen=True)
class ArmShape:
    """One configuration's drawing [m], base frame.

    backbone: (M, 3) points from the base (origin) to the tip, M = 1 + n_sections·P.
    frames: (M, 3, 3) the backbone frame at each point (columns x, y, z; z the tangent).
    radii: (M,) the tube radius at each point (the section's TUBE_RADIUS_FRACTION·d).
    actuators: list of (K, 3) polylines, one per actuator, in actuator order.
    disks: (D, 4, 4) spacer-disk poses (z along the backbone), D = 0 for continuous backbones.
    disk_radii: (D,) [m].
    tip: (4, 4) the tip pose (the last backbone frame and point).
    """

    backbone: np.ndarray
    frames: np.ndarray
    radii: np.ndarray
    actuators: list
    disks: np.ndarray
    disk_radii: np.ndarray
    tip: np.ndarray


def rotation_about(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rotations by `angles` (K,) [rad] about the unit `axis` (3,) (Rodrigues)."""
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def _bend(R: np.ndarray, points: np.ndarray) -> tuple[float, np.ndarray]:
    """(θ, axis) of a section's rotation R and its backbone samples `points` (K, 3), both in the
    section's own base frame. The tip tangent R[:, 2] = (sin θ cos β, sin θ sin β, cos θ) alone
    fixes θ only up to the fold θ ↔ 2π − θ (β ↔ β + π); the backbone's bending direction
    (cos β, sin β) ∝ the xy of its points (their x, y are (1 − cos ξθ)·r·(cos β, sin β), never of
    the other sign) removes it, and the backbone's turning counts whole turns; the axis is
    (−sin β, cos β, 0)."""
    xy = points[:, :2]
    k = int(np.argmax(np.hypot(xy[:, 0], xy[:, 1])))
    h = math.hypot(*xy[k])
    zx, zy, zz = R[:, 2]
    if h < 1e-12 * max(1.0, float(np.abs(points).max(initial=0.0))):
        if math.hypot(zx, zy) < 1e-12:  # straight (or no sample off the axis): no bend to draw
            return 0.0, np.array([0.0, 1.0, 0.0])
        c, s = zx / math.hypot(zx, zy), zy / math.hypot(zx, zy)
    else:
        c, s = xy[k] / h
    theta = math.atan2(zx * c + zy * s, zz)
    if theta < 0.0:
        theta += 2.0 * math.pi
    # Past a full turn the tangent repeats: the backbone's turning (the angles between its chords;
    # on an arc sampled at K + 1 points they add up to θ·(K − 1)/K) gives the number of turns.
    chords = np.diff(points, axis=0)
    norms = np.linalg.norm(chords, axis=1)
    chords = chords[norms > 0] / norms[norms > 0, None]
    if len(chords) > 1:
        K = len(chords)
        cosines = np.clip(np.einsum("ij,ij->i", chords[:-1], chords[1:]), -1.0, 1.0)
        turning = float(np.arccos(cosines).sum()) * K / (K - 1)
        theta += 2.0 * math.pi * round((turning - theta) / (2.0 * math.pi))
    return theta, np.array([-s, c, 0.0])


def arm_shape(model, q, points_per_section: int = POINTS_PER_SECTION) -> ArmShape:
    """The drawing of `model` at actuator lengths q (n,) [m]: the model's own backbone samples
    (Model.backbone) with the frames of each section's bend (Model.section_transforms).
    Lengths off an inextensible section's sum are drawn as given (a view shows, it does not
    refuse); non-finite or non-positive lengths raise ValueError as Model.fk does."""
    robot = model.robot
    pts = model.backbone(q, points_per_section, allow_outside_limits=True)
    local = model.section_transforms(q, allow_outside_limits=True)
    P, ns = points_per_section, robot.n_sections
    xi = np.arange(1, P + 1) / P
    frames = np.empty((1 + ns * P, 3, 3))
    frames[0] = np.eye(3)
    radii = np.empty(1 + ns * P)
    base = np.eye(3)
    section_frames = []  # (R at ξ = 0..1 in P + 1 steps) per section, base frame
    for i, sec in enumerate(robot.sections):
        # this section's samples in its own base frame (base pose: the previous section's tip)
        seg = (pts[i * P:(i + 1) * P + 1] - pts[i * P]) @ base
        theta, axis = _bend(local[i][:3, :3], seg)
        Rx = base @ rotation_about(axis, xi * theta)
        frames[1 + i * P:1 + (i + 1) * P] = Rx
        radii[1 + i * P:1 + (i + 1) * P] = TUBE_RADIUS_FRACTION * sec.radius
        section_frames.append(np.concatenate([base[None], Rx]))
        base = Rx[-1]
    radii[0] = radii[1]
    # Actuator paths. A tendon of an inextensible (tendon-driven) section runs from the robot's
    # base through every proximal section at its own radius and angle (no twist: the angle is the
    # same in every frame); a muscle of an extensible section spans its own section only.
    actuators = []
    for i, sec in enumerate(robot.sections):
        first = 0 if not sec.extensible else i
        idx = np.arange(first * P, (i + 1) * P + 1)  # backbone indices the path passes
        idx = np.unique(np.append(idx[::ACTUATOR_STRIDE], idx[-1]))
        F = frames[idx]
        for psi in sec.actuator_angles:
            offset = sec.radius * np.array([math.cos(psi), math.sin(psi), 0.0])
            actuators.append(pts[idx] + F @ offset)
    disks, disk_radii = [], []
    for i, sec in enumerate(robot.sections):
        for j in range(1 if i else 0, sec.n_disks + 1) if sec.n_disks else ():
            f = j / sec.n_disks
            k = f * P  # fractional backbone index within the section
            k0 = min(int(math.floor(k)), P - 1)
            w = k - k0
            p = (1 - w) * pts[i * P + k0] + w * pts[i * P + k0 + 1]
            R = section_frames[i][k0] if w < 0.5 else section_frames[i][k0 + 1]
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, p
            disks.append(T)
            disk_radii.append(DISK_RADIUS_FRACTION * sec.radius)
    tip = np.eye(4)
    tip[:3, :3], tip[:3, 3] = frames[-1], pts[-1]
    return ArmShape(pts, frames, radii, actuators, np.array(disks).reshape(-1, 4, 4), np.array(disk_radii), tip)


def tube_faces(n_points: int, sides: int = TUBE_SIDES) -> np.ndarray:
    """(F, 3) triangle indices of a tube of n_points rings of `sides` vertices, with end caps
    (the last two vertices are the cap centres)."""
    ring = np.arange(sides)
    nxt = (ring + 1) % sides
    faces = []
    for m in range(n_points - 1):
        a, b = m * sides + ring, m * sides + nxt
        c, d = a + sides, b + sides
        faces.append(np.stack([a, b, d], axis=1))
        faces.append(np.stack([a, d, c], axis=1))
    start, end = n_points * sides, n_points * sides + 1
    faces.append(np.stack([np.full(sides, start), nxt, ring], axis=1))
    last = (n_points - 1) * sides
    faces.append(np.stack([np.full(sides, end), last + ring, last + nxt], axis=1))
    return np.concatenate(faces).astype(np.uint32)


def tube_vertices(points: np.ndarray, frames: np.ndarray, radii: np.ndarray, sides: int = TUBE_SIDES) -> np.ndarray:
    """(M·sides + 2, 3) vertices of a tube around `points` (M, 3): rings in each frame's xy-plane
    of radius `radii` (M,), then the two cap centres (first and last point)."""
    a = np.arange(sides) * (2 * math.pi / sides)
    c, s = np.cos(a)[None, :, None], np.sin(a)[None, :, None]
    r = radii[:, None, None]
    ring = (r * frames[:, None, :, 0]) * c + (r * frames[:, None, :, 1]) * s  # (M, sides, 3)
    v = (points[:, None, :] + ring).reshape(-1, 3)
    return np.vstack([v, points[0], points[-1]])


def quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """(…, 4) unit quaternions (w, x, y, z) of rotations R (…, 3, 3)."""
    R = np.asarray(R, dtype=float)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        t = m[0, 0] + m[1, 1] + m[2, 2]
        if t > 0:
            s = 2.0 * math.sqrt(t + 1.0)
            out[i] = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
            out[i] = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
        elif m[1, 1] > m[2, 2]:
            s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
            out[i] = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
        else:
            s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
            out[i] = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out.reshape(R.shape[:-2] + (4,))


def rotation_from_wxyz(wxyz) -> np.ndarray:
    """(3, 3) rotation of a quaternion (w, x, y, z) (normalised first)."""
    w, x, y, z = np.asarray(wxyz, dtype=float) / np.linalg.norm(wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def cylinder_mesh(sides: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a unit-radius disk of thickness 1 centred at the origin, axis z."""
    a = np.arange(sides) * (2 * math.pi / sides)
    ring = np.stack([np.cos(a), np.sin(a), np.zeros(sides)], axis=1)
    v = np.vstack([ring + [0, 0, -0.5], ring + [0, 0, 0.5], [[0, 0, -0.5], [0, 0, 0.5]]])
    i, j = np.arange(sides), (np.arange(sides) + 1) % sides
    lo, hi = 2 * sides, 2 * sides + 1
    f = np.concatenate([
        np.stack([i, j, j + sides], 1), np.stack([i, j + sides, i + sides], 1),
        np.stack([np.full(sides, lo), j, i], 1), np.stack([np.full(sides, hi), i + sides, j + sides], 1),
    ])
    return v, f.astype(np.uint32)


def binding(robot, q, tol: float = 1e-6, pressures=None) -> tuple[np.ndarray, np.ndarray]:
    """(length_binding, pressure_binding) (n,) bool: actuators within tol of a length bound
    (as a fraction of the bound's span) or of a pressure limit. Pressure flags are False for
    length-controlled actuators. pressures: those of q [Pa] if already known."""
    q = np.asarray(q, dtype=float)
    b = robot.length_limits
    span = b[:, 1] - b[:, 0]
    length = (q - b[:, 0] <= tol * span) | (b[:, 1] - q <= tol * span)
    pressure = np.zeros(q.size, dtype=bool)
    if robot.has_pressure.all():
        p = robot.pressures_from_lengths(q, allow_outside_limits=True) if pressures is None else pressures
        pl = robot.pressure_limits
        ps = pl[:, 1] - pl[:, 0]
        pressure = (p - pl[:, 0] <= tol * ps) | (pl[:, 1] - p <= tol * ps)
    return length, pressure
