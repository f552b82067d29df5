"""Robot descriptions: a chain of constant-curvature sections with three actuators each.

Frames and actuator angles follow docs/conventions.md: actuator k of a section sits at radius
`radius` and angle `offset + (k − 1)·2π/3` from the section base frame's +x axis.
All quantities are SI (m, rad, Pa, s).
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .actuators import Actuator, AffineActuator, PolynomialActuator
from .inputs import real_array
from .units import LENGTH_UNITS, PRESSURE_UNITS

ACTUATORS_PER_SECTION = 3
GEOMETRY_PER_SECTION = 4  # rest_length, radius, offset, n_disks: the models' parameter layout
PRESSURE_LENGTH_TOL = 1e-9  # [m]: lengths this close outside the pressure range are rounding
IMPLAUSIBLE_LENGTH = 10.0  # [m]: a continuum section longer than this suggests mm or cm given as m


def _real(name: str, value) -> float:
    """A real number (not bool, str or complex) as float, or ValueError starting with `name`."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    return float(value)


@dataclass(frozen=True)
class Section:
    """One constant-curvature section.

    rest_length: L0 [m], the actuators' length when unactuated (and the backbone's).
    radius: d [m], distance of the actuators from the backbone.
    offset: ψ0 [rad], angle of actuator 1 from the base frame's +x axis.
    extensible: False for tendon-driven sections whose arc length stays L0, which imposes
        l1 + l2 + l3 = 3·L0.
    length_limits: (min, max) [m] for each actuator, or three such pairs. Default: the image of
        the actuator's pressure limits; required when there is no pressure actuator.
    actuator: the pressure → length map shared by the three muscles, a sequence of three maps
        (muscle 1, 2, 3: each its own gain, reference pressure, limits, even model), or None
        for length-controlled actuators (tendons). Three equal maps are stored as the shared
        one; otherwise `actuator` is the tuple of the three. `actuators` always gives three.
    length_rate_limit: max |dl/dt| [m/s] per actuator (default: unlimited).
    n_disks: spacer-disk count of a tendon section (0: continuous backbone). Jones's model
        then uses the n-disk arc length.
    bending_stiffness: EI [N·m²] of the section's backbone, or None (unknown); used by the rod
        model ("cosserat"), ignored by the constant-curvature models.
    linear_weight: weight [N/m] per unit *rest* length, or None (unknown; the rod model then
        takes 0). Mass is conserved: an extended section keeps its total weight.
    """

    rest_length: float
    radius: float
    offset: float = 0.0
    extensible: bool = True
    length_limits: tuple | None = None
    actuator: Actuator | Sequence[Actuator] | None = None
    length_rate_limit: float = math.inf
    n_disks: int = 0
    name: str = ""
    bending_stiffness: float | None = None
    linear_weight: float | None = None

    def __post_init__(self):
        # Messages start with the field's name: the robot-file loader reports them under it.
        for attr in ("rest_length", "radius"):
            value = _real(attr, getattr(self, attr))
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{attr} must be positive and finite, got {getattr(self, attr)}")
            object.__setattr__(self, attr, value)
        offset = _real("offset", self.offset)
        if not math.isfinite(offset):
            raise ValueError(f"offset must be finite, got {self.offset}")
        object.__setattr__(self, "offset", offset)
        if not isinstance(self.extensible, (bool, np.bool_)):
            raise ValueError(f"extensible must be True or False, got {self.extensible!r}")
        object.__setattr__(self, "extensible", bool(self.extensible))
        if isinstance(self.n_disks, (bool, np.bool_)) or not (isinstance(self.n_disks, (int, np.integer))
                                                             and self.n_disks >= 0):
            raise ValueError(f"n_disks must be a non-negative integer, got {self.n_disks!r}")
        object.__setattr__(self, "n_disks", int(self.n_disks))
        rate = _real("length_rate_limit", self.length_rate_limit)
        if not rate > 0:
            raise ValueError(f"length_rate_limit must be positive, got {self.length_rate_limit}")
        object.__setattr__(self, "length_rate_limit", rate)
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a string, got {type(self.name).__name__} {self.name!r}")
        for attr, strict in (("bending_stiffness", True), ("linear_weight", False)):
            raw = getattr(self, attr)
            if raw is not None:
                value = _real(attr, raw)
                if not (math.isfinite(value) and (value > 0 if strict else value >= 0)):
                    raise ValueError(f"{attr} must be {'positive' if strict else 'non-negative'} and finite, got {raw}")
                object.__setattr__(self, attr, value)
        maps = _actuator_maps(self.actuator)
        # Three equal maps are the shared one: a Section has one description whichever way it was given.
        object.__setattr__(self, "actuator", None if maps is None else maps[0] if _all_equal(maps) else maps)
        object.__setattr__(self, "_maps", maps)
        images = None if maps is None else np.array(
            [[self.rest_length + float(a.extension(p)) for p in a.pressure_limits] for a in maps])
        limits = self.length_limits
        if limits is None:
            if maps is None:
                raise ValueError("length_limits is required for a section without a pressure actuator")
            limits = images  # each muscle's own image of its pressure limits
        try:
            limits = np.array(limits, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"length_limits must be (min, max) numbers or three such pairs, got {limits!r}") from None
        if limits.shape == (2,):
            limits = np.tile(limits, (ACTUATORS_PER_SECTION, 1))
        if limits.shape != (ACTUATORS_PER_SECTION, 2):
            raise ValueError(f"length_limits must be (min, max) or three such pairs, got shape {limits.shape}")
        if not np.all(np.isfinite(limits)):
            raise ValueError("length_limits must be finite")
        if np.any(limits[:, 0] <= 0):
            raise ValueError(f"length_limits must be positive, got min {limits[:, 0].min()}")
        if np.any(limits[:, 0] >= limits[:, 1]):
            raise ValueError(f"length_limits need min < max, got {limits.tolist()}")
        if np.any(limits[:, 0] > self.rest_length) or np.any(limits[:, 1] < self.rest_length):
            raise ValueError(
                f"rest_length {self.rest_length} m must lie within length_limits {limits.tolist()}"
            )
        object.__setattr__(self, "length_limits", tuple(tuple(float(v) for v in row) for row in limits))
        bounds = limits.copy()
        if maps is not None:
            bounds[:, 0] = np.maximum(bounds[:, 0], images[:, 0])
            bounds[:, 1] = np.minimum(bounds[:, 1], images[:, 1])
            bad = np.flatnonzero(bounds[:, 0] >= bounds[:, 1])
            if bad.size:
                k = int(bad[0])
                which = "the actuator's" if self.actuators_shared else f"muscle {k + 1}'s"
                raise ValueError(
                    f"length_limits {limits[k].tolist()} m and the lengths {which} pressure_limits "
                    f"produce, [{images[k, 0]:.6g}, {images[k, 1]:.6g}] m, do not overlap (or meet in one length only)"
                )
        if not self.extensible:
            lo, hi = bounds[:, 0].sum(), bounds[:, 1].sum()
            if not lo <= 3 * self.rest_length <= hi:
                raise ValueError(
                    f"extensible = false needs l1 + l2 + l3 = 3·rest_length = {3 * self.rest_length:.6g} m, "
                    f"outside what the limits allow, [{lo:.6g}, {hi:.6g}] m"
                )
        object.__setattr__(self, "_feasible", bounds)
        self._warn_if_implausible()

    def _warn_if_implausible(self):
        """One warning for SI values that look like another unit (mm, cm or degrees given as SI)."""
        odd = []
        if self.rest_length > IMPLAUSIBLE_LENGTH:
            odd.append(f"rest_length = {self.rest_length:g} m is longer than {IMPLAUSIBLE_LENGTH:g} m")
        if self.radius > self.rest_length:
            odd.append(f"radius = {self.radius:g} m is larger than rest_length = {self.rest_length:g} m")
        if abs(self.offset) > 2 * math.pi:
            odd.append(f"offset = {self.offset:g} rad is more than a full turn")
        if odd:
            warnings.warn(
                f"section {self.name or '(unnamed)'}: {'; '.join(odd)}. ccik works in SI units (m, rad, Pa): "
                "is a unit wrong (mm or cm given as m, degrees as rad)? Values built in code are SI; a robot "
                "file declares length_unit and angle_unit.", UserWarning, stacklevel=4)

    @property
    def actuators(self) -> tuple | None:
        """The three muscles' pressure → length maps (muscle 1, 2, 3; the shared map three
        times), or None for length-controlled actuators."""
        return self._maps

    @property
    def actuators_shared(self) -> bool:
        """True when the three muscles share one map (or there is none): `actuator` is that map.
        Otherwise `actuator` is the tuple of the three maps."""
        return not isinstance(self.actuator, tuple)

    @property
    def pressure_limits(self) -> np.ndarray:
        """(3, 2) [Pa], per muscle; (−inf, inf) for length-controlled actuators."""
        if self._maps is None:
            return np.tile([-np.inf, np.inf], (ACTUATORS_PER_SECTION, 1))
        return np.array([a.pressure_limits for a in self._maps], dtype=float)

    @property
    def actuator_angles(self) -> np.ndarray:
        """ψ_k = offset + (k − 1)·2π/3 [rad]."""
        return self.offset + np.arange(ACTUATORS_PER_SECTION) * (2 * math.pi / 3)


def _actuator_maps(value) -> tuple | None:
    """(map, map, map) from None, one map (shared) or a sequence of three; ValueError naming
    `actuator` otherwise."""
    kinds = (AffineActuator, PolynomialActuator)
    if value is None:
        return None
    if isinstance(value, kinds):
        return (value,) * ACTUATORS_PER_SECTION
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__") or not hasattr(value, "__iter__"):
        raise ValueError(f"actuator must be an AffineActuator, a PolynomialActuator, a sequence of three of "
                         f"them (one per muscle) or None, got {type(value).__name__}")
    maps = tuple(value)
    if len(maps) != ACTUATORS_PER_SECTION:
        raise ValueError(f"actuator: a per-muscle sequence needs exactly {ACTUATORS_PER_SECTION} maps "
                         f"(muscle 1, 2, 3), got {len(maps)}")
    if any(a is None for a in maps):
        if all(a is None for a in maps):
            return None
        raise ValueError("actuator: a section's muscles are all pressure-driven or all length-driven; "
                         f"got None mixed with maps ({', '.join(type(a).__name__ for a in maps)})")
    for k, a in enumerate(maps):
        if not isinstance(a, kinds):
            raise ValueError(f"actuator: muscle {k + 1}'s map must be an AffineActuator or a PolynomialActuator, "
                             f"got {type(a).__name__}")
    return maps


def _all_equal(maps) -> bool:
    return all(a == maps[0] for a in maps[1:])


@dataclass(frozen=True)
class Robot:
    """A chain of sections from base to tip. Actuator lengths are ordered section by section:
    q = (l_1,1, l_1,2, l_1,3, l_2,1, ...) [m]."""

    sections: Sequence[Section]
    name: str = "robot"
    description: str = ""
    pressure_unit: str = "Pa"  # the unit its file declared, for display; values stay SI
    source: str = field(default="<code>", compare=False)
    # the length unit its file declared: the command line reads and prints lengths in it (display
    # only, like source: robots equal in SI are equal)
    length_unit: str = field(default="m", compare=False)

    def __post_init__(self):
        sections = tuple(self.sections)
        if not sections:
            raise ValueError("a robot needs at least one section")
        for i, s in enumerate(sections):
            if not isinstance(s, Section):
                raise ValueError(f"sections[{i}] must be a ccik.Section, got {type(s).__name__}")
        object.__setattr__(self, "sections", sections)
        for attr in ("name", "description", "pressure_unit"):
            if not isinstance(getattr(self, attr), str):
                raise ValueError(f"{attr} must be a string, got {getattr(self, attr)!r}")
        if self.pressure_unit not in PRESSURE_UNITS:
            raise ValueError(f"pressure_unit must be one of {', '.join(PRESSURE_UNITS)}, got {self.pressure_unit!r}")
        if self.length_unit not in LENGTH_UNITS:
            raise ValueError(f"length_unit must be one of {', '.join(LENGTH_UNITS)}, got {self.length_unit!r}")
        object.__setattr__(self, "_feasible", np.vstack([s._feasible for s in sections]))
        self._feasible.setflags(write=False)

    @property
    def n_sections(self) -> int:
        return len(self.sections)

    @property
    def n_actuators(self) -> int:
        return ACTUATORS_PER_SECTION * len(self.sections)

    @property
    def rest_lengths(self) -> np.ndarray:
        """(n,) [m]."""
        return np.repeat([s.rest_length for s in self.sections], ACTUATORS_PER_SECTION)

    @property
    def length_limits(self) -> np.ndarray:
        """(n, 2) [m], the declared per-actuator length limits."""
        return np.vstack([np.array(s.length_limits) for s in self.sections])

    @property
    def pressure_limits(self) -> np.ndarray:
        """(n, 2) [Pa]; (−inf, inf) for actuators without a pressure model."""
        return np.vstack([s.pressure_limits for s in self.sections])

    @property
    def has_pressure(self) -> np.ndarray:
        """(n,) bool: which actuators have a pressure model."""
        return np.repeat([s.actuators is not None for s in self.sections], ACTUATORS_PER_SECTION)

    @property
    def actuators(self) -> tuple:
        """(n,) each actuator's pressure → length map, None for length-controlled ones."""
        return tuple(a for s in self.sections for a in (s.actuators or (None,) * ACTUATORS_PER_SECTION))

    @property
    def length_rate_limits(self) -> np.ndarray:
        """(n,) [m/s]."""
        return np.repeat([float(s.length_rate_limit) for s in self.sections], ACTUATORS_PER_SECTION)

    @property
    def pressure_rate_limits(self) -> np.ndarray:
        """(n,) [Pa/s]; inf where there is no pressure model or no limit."""
        return np.array([a.pressure_rate_limit if a is not None else math.inf for a in self.actuators])

    @property
    def feasible_length_bounds(self) -> np.ndarray:
        """(n, 2) [m]: length limits intersected with the image of the pressure limits.

        The actuator maps are strictly increasing, so a pressure box is exactly a length box.
        """
        return self._feasible.copy()

    @property
    def geometry(self) -> np.ndarray:
        """Model parameters, GEOMETRY_PER_SECTION per section: (L0, d, ψ0, n_disks)."""
        return np.array(
            [[s.rest_length, s.radius, s.offset, float(s.n_disks)] for s in self.sections], dtype=float
        ).ravel()

    def sum_constraints(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows (A, b) with A·q = b: l1 + l2 + l3 = 3·L0 for each inextensible section."""
        rows, rhs = [], []
        for i, s in enumerate(self.sections):
            if not s.extensible:
                row = np.zeros(self.n_actuators)
                row[3 * i : 3 * i + 3] = 1.0
                rows.append(row)
                rhs.append(3.0 * s.rest_length)
        return np.array(rows).reshape(-1, self.n_actuators), np.array(rhs)

    def _vector(self, name: str, x) -> np.ndarray:
        x = real_array(x, name, (self.n_actuators,))
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name} must be finite, got {x}")
        return x

    def _require_pressure(self):
        missing = [i for i, s in enumerate(self.sections) if s.actuators is None]
        if missing:
            raise ValueError(f"robot '{self.name}': sections {missing} have no pressure actuator model")

    def lengths_from_pressures(self, pressures) -> np.ndarray:
        """Actuator lengths [m] for pressures [Pa], shape (n,). Raises ValueError if a pressure
        is outside its limits."""
        p = self._vector("pressures", pressures)
        self._require_pressure()
        lim = self.pressure_limits
        bad = np.flatnonzero((p < lim[:, 0]) | (p > lim[:, 1]))
        if bad.size:
            i, unit = bad[0], self.pressure_unit
            f = PRESSURE_UNITS[unit]
            raise ValueError(
                f"pressures[{i}] = {p[i] / f:.12g} {unit} is outside its limits "
                f"[{lim[i, 0] / f:g}, {lim[i, 1] / f:g}] {unit}"
            )
        out = self._per_muscle(lambda a, x: a.extension(x), p) + self.rest_lengths
        # A pressure at its limit can land one rounding step outside the length limit it defines
        # (90 psi -> 0.37800000000000006 m); snap such values onto the limit so that they pass
        # check_lengths. Anything further out is a real conflict and is left for the checks.
        b = self._feasible
        for k in (0, 1):
            near = np.abs(out - b[:, k]) <= PRESSURE_LENGTH_TOL
            out[near] = b[near, k]
        return out

    def pressures_from_lengths(self, lengths, allow_outside_limits: bool = False) -> np.ndarray:
        """Pressures [Pa] that produce actuator lengths [m], shape (n,). Raises ValueError for a
        length the pressure limits cannot produce (beyond PRESSURE_LENGTH_TOL, rounding), unless
        allow_outside_limits: then the map is extrapolated (pressures outside their limits)."""
        q = self._vector("lengths", lengths)
        self._require_pressure()
        if not allow_outside_limits:
            lo, hi = self._pressure_image()
            bad = np.flatnonzero((q < lo - PRESSURE_LENGTH_TOL) | (q > hi + PRESSURE_LENGTH_TOL))
            if bad.size:
                i, unit = bad[0], self.pressure_unit
                f = PRESSURE_UNITS[unit]
                plim = self.pressure_limits[i] / f
                raise ValueError(
                    f"lengths[{i}] = {q[i]:.6g} m is outside [{lo[i]:.6g}, {hi[i]:.6g}] m, the lengths that "
                    f"pressure_limits [{plim[0]:g}, {plim[1]:g}] {unit} produce; pass allow_outside_limits=True "
                    f"to extrapolate"
                )
        return self._per_muscle(lambda a, x: a.pressure(x), q - self.rest_lengths)

    def _per_muscle(self, f, x: np.ndarray) -> np.ndarray:
        """f(map, x[rows]) for each section's rows: one call for a shared map, one per muscle otherwise."""
        out = np.empty_like(x)
        for i, s in enumerate(self.sections):
            rows = slice(3 * i, 3 * i + 3)
            if s.actuators_shared:
                out[rows] = f(s.actuator, x[rows])
            else:
                out[rows] = [float(f(a, x[3 * i + k])) for k, a in enumerate(s.actuators)]
        return out

    def _pressure_image(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (n,) [m]: the lengths the pressure limits produce."""
        image = np.array([[float(a.extension(p)) for p in a.pressure_limits] for a in self.actuators])
        image += self.rest_lengths[:, None]
        return image[:, 0], image[:, 1]

    def pressure_slopes(self, lengths) -> np.ndarray:
        """dp/dl [Pa/m] per actuator at lengths [m] (inf-free; 0 for length-controlled)."""
        q = self._vector("lengths", lengths)
        out = np.zeros_like(q)
        L0 = self.rest_lengths
        for j, a in enumerate(self.actuators):
            if a is not None:
                out[j] = 1.0 / float(a.slope(a.pressure(q[j] - L0[j])))
        return out

    def check_lengths(self, lengths, tol: float = 0.0) -> np.ndarray:
        """Validate lengths [m] against every limit (length and pressure limits, and each
        inextensible section's l1 + l2 + l3 = 3·L0 within max(tol, 1e-9 m)); raises ValueError
        naming the first violation."""
        q = self._vector("lengths", lengths)
        b = self._feasible
        bad = np.flatnonzero((q < b[:, 0] - tol) | (q > b[:, 1] + tol))
        if bad.size:
            i = bad[0]
            raise ValueError(
                f"lengths[{i}] = {q[i]:.12g} m is outside its limits [{b[i, 0]:.12g}, {b[i, 1]:.12g}] m "
                f"(by {max(b[i, 0] - q[i], q[i] - b[i, 1]):.3g} m)"
            )
        for i, s in enumerate(self.sections):
            total = float(q[3 * i:3 * i + 3].sum())
            if not s.extensible and abs(total - 3 * s.rest_length) > max(tol, 1e-9):
                raise ValueError(
                    f"lengths[{3 * i}:{3 * i + 3}] sum to {total:.9g} m, but section {i} is inextensible: "
                    f"l1 + l2 + l3 must equal 3·L0 = {3 * s.rest_length:.9g} m"
                )
        return q
