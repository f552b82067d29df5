"""Robot descriptions: a chain of constant-curvature sections with m ≥ 3 actuators each.

Frames and actuator angles follow docs/conventions.md: by default actuator k of a section sits
at radius `radius` and angle `offset + (k − 1)·2π/m` from the section base frame's +x axis
(m = 3 unless the section says otherwise). A tendon routed from the base (`tendon_routing =
"base"`) runs through every proximal section at its angle and radius. All quantities are SI
(m, rad, Pa, s).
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

ACTUATORS_PER_SECTION = 3  # the default, and what the models' section formulas take
ROUTINGS = ("local", "base")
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
    relative_angles: Sequence[float] | None = None
    n_actuators: int | None = None
    tendon_routing: str = "local"
    # per-actuator radii [m] (from a `radius` list; then `radius` is their mean, the models' d)
    actuator_radii: Sequence[float] | None = None

    def __post_init__(self):
        # Messages start with the field's name: the robot-file loader reports them under it.
        self._check_radii()
        self._check_scalars()
        m = self._resolve_layout()
        maps = _actuator_maps(self.actuator, m)
        # Three equal maps are the shared one: a Section has one description whichever way it was given.
        object.__setattr__(self, "actuator", None if maps is None else maps[0] if _all_equal(maps) else maps)
        object.__setattr__(self, "_maps", maps)
        # (min, max) length of each muscle: a contracting muscle's is reversed from its pressure limits
        images = None if maps is None else np.sort(np.array(
            [[self.rest_length + float(a.extension(p)) for p in a.pressure_limits] for a in maps]), axis=1)
        limits = self._check_length_limits(m, maps, images)
        object.__setattr__(self, "_feasible", self._feasible_bounds(limits, maps, images))
        self._warn_if_implausible()

    def _check_radii(self) -> None:
        """radius: one number, or one per actuator (then `radius` is their mean)."""
        radii = None
        raw_radii = self.actuator_radii
        if not isinstance(self.radius, numbers.Real) and hasattr(self.radius, "__len__") \
                and not isinstance(self.radius, (str, bytes)):
            raw_radii = self.radius
        if raw_radii is not None:
            if isinstance(raw_radii, (str, bytes)) or not hasattr(raw_radii, "__len__"):
                raise ValueError(f"radius must be a number or one per actuator, got {raw_radii!r}")
            radii = tuple(_real("radius", r) for r in raw_radii)
            if not radii or not all(math.isfinite(r) and r > 0 for r in radii):
                raise ValueError(f"radius must be positive and finite (one number or one per actuator), got {self.radius}")
            # the section's reference radius (the models' d); the per-actuator radii enter by the actuator map
            object.__setattr__(self, "radius", float(np.mean(radii)))
        object.__setattr__(self, "actuator_radii", radii)

    def _check_scalars(self) -> None:
        """rest_length, radius, offset, extensible, n_disks, length_rate_limit, name and the rod's
        mechanical properties, checked and stored as plain Python numbers."""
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

    def _check_length_limits(self, m: int, maps, images) -> np.ndarray:
        """(m, 2) length limits [m] (default: each muscle's image of its pressure limits), checked
        and stored; `images` as __post_init__ computes them, None without pressure maps."""
        limits = self.length_limits
        if limits is None:
            if maps is None:
                raise ValueError("length_limits is required for a section without a pressure actuator")
            limits = images  # each muscle's own image of its pressure limits
        try:
            limits = np.array(limits, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"length_limits must be (min, max) numbers or {m} such pairs, got {limits!r}") from None
        if limits.shape == (2,):
            limits = np.tile(limits, (m, 1))
        if limits.shape != (m, 2):
            raise ValueError(f"length_limits must be (min, max) or {m} such pairs (one per actuator), "
                             f"got shape {limits.shape}")
        if not np.all(np.isfinite(limits)):
            raise ValueError("length_limits must be finite")
        if np.any(limits[:, 0] <= 0):
            raise ValueError(f"length_limits must be positive, got min {limits[:, 0].min()}")
        if np.any(limits[:, 0] >= limits[:, 1]):
            raise ValueError(f"length_limits need min < max, got {limits.tolist()}")
        # A tendon routed from the base is longer by the proximal sections' rest lengths: the Robot checks it.
        if self.tendon_routing == "local" and (np.any(limits[:, 0] > self.rest_length)
                                               or np.any(limits[:, 1] < self.rest_length)):
            raise ValueError(
                f"rest_length {self.rest_length} m must lie within length_limits {limits.tolist()}"
            )
        object.__setattr__(self, "length_limits", tuple(tuple(float(v) for v in row) for row in limits))
        return limits

    def _feasible_bounds(self, limits: np.ndarray, maps, images) -> np.ndarray:
        """(m, 2) [m]: the length limits intersected with the pressure limits' images; ValueError
        when they do not overlap, or an inextensible section's sum cannot be met."""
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
        if not self.extensible and self.standard_layout:
            lo, hi = bounds[:, 0].sum(), bounds[:, 1].sum()
            if not lo <= 3 * self.rest_length <= hi:
                raise ValueError(
                    f"extensible = false needs l1 + l2 + l3 = 3·rest_length = {3 * self.rest_length:.6g} m, "
                    f"outside what the limits allow, [{lo:.6g}, {hi:.6g}] m"
                )
        return bounds

    def _resolve_layout(self) -> int:
        """Check n_actuators, actuator_angles, radius list and tendon_routing; return m."""
        if self.tendon_routing not in ROUTINGS:
            raise ValueError(f"tendon_routing must be one of {', '.join(map(repr, ROUTINGS))}, got {self.tendon_routing!r}")
        counts = {}
        if self.n_actuators is not None:
            n = self.n_actuators
            if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 3:
                raise ValueError(f"n_actuators must be an integer ≥ 3, got {n!r}")
            object.__setattr__(self, "n_actuators", int(n))
            counts["n_actuators"] = int(n)
        angles = None
        if self.relative_angles is not None:
            raw = self.relative_angles
            if isinstance(raw, (str, bytes)) or not hasattr(raw, "__len__"):
                raise ValueError(f"actuator_angles must be a list of angles, got {raw!r}")
            angles = tuple(_real("actuator_angles", a) for a in raw)  # the file's name for them
            if not all(math.isfinite(a) for a in angles):
                raise ValueError(f"actuator_angles must be finite, got {raw}")
            if len(angles) < 3:
                raise ValueError(f"actuator_angles needs at least 3 angles, got {len(angles)}")
            object.__setattr__(self, "relative_angles", angles)
            counts["actuator_angles"] = len(angles)
        if self.actuator_radii is not None:
            counts["radius"] = len(self.actuator_radii)
        if len(set(counts.values())) > 1:
            raise ValueError(f"{next(iter(counts))}: the numbers of actuators disagree: "
                             + ", ".join(f"{k} gives {v}" for k, v in counts.items()))
        m = next(iter(counts.values())) if counts else ACTUATORS_PER_SECTION
        if m < 3:
            raise ValueError(f"radius: a section needs at least 3 actuators, got {m}")
        object.__setattr__(self, "_m", m)
        psi = np.array(angles) if angles is not None else np.arange(m) * (2 * math.pi / m)
        object.__setattr__(self, "_psi", psi)
        radii = np.array(self.actuator_radii, dtype=float) if self.actuator_radii is not None else np.ones(m)
        for k in range(m):
            for j in range(k):
                gap = abs(math.remainder(psi[k] - psi[j], 2 * math.pi))
                if gap < DUPLICATE_ANGLE_TOL and abs(radii[k] - radii[j]) <= 1e-9 * max(radii[k], radii[j]):
                    raise ValueError(f"actuator_angles: entry {k} duplicates entry {j} (the same angle modulo a "
                                     f"full turn, {math.degrees(gap):.3g}° apart, at the same radius): two actuators "
                                     "on one path; give each actuator its own angle")
        # The least-squares map from lengths to the arc: M = [1, ρ_k cos ψ_k, ρ_k sin ψ_k] (radii
        # over their mean). Its condition number is √2 for evenly spaced actuators; a large one
        # amplifies length errors (rounding, noise) into the arc by that factor.
        rho = radii / radii.mean()
        M = np.column_stack([np.ones(m), rho * np.cos(psi), rho * np.sin(psi)])
        cond = np.linalg.cond(M)
        if not cond <= MAX_LAYOUT_CONDITION:
            raise ValueError(f"actuator_angles: the layout is ill-conditioned (condition number {cond:.3g} of the "
                             f"least-squares length map, above {MAX_LAYOUT_CONDITION:g}; √2 when evenly spaced): the "
                             "actuators (nearly) lie on one line through the backbone, so their lengths barely fix "
                             "the arc; spread them around the backbone")
        # standard: the layout the section formulas are written for (no actuator map needed)
        object.__setattr__(self, "_standard", m == 3 and angles is None and self.actuator_radii is None
                           and self.tendon_routing == "local")
        if self.tendon_routing == "base" and self.actuator is not None:
            raise ValueError("tendon_routing = 'base' is for length-controlled tendons; a pressure "
                             "actuator acts on its own section only")
        return m

    @property
    def m(self) -> int:
        """The section's number of actuators."""
        return self._m

    @property
    def radii(self) -> np.ndarray:
        """(m,) [m] each actuator's distance from the backbone."""
        return np.array(self.actuator_radii) if self.actuator_radii is not None else np.full(self._m, self.radius)

    @property
    def standard_layout(self) -> bool:
        """Three actuators at offset + (k − 1)·2π/3, one radius, not routed: the models'
        section formulas take the lengths as they are."""
        return self._standard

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
        """The m muscles' pressure → length maps (muscle 1..m; the shared map m times), or
        None for length-controlled actuators."""
        return self._maps

    @property
    def actuators_shared(self) -> bool:
        """True when the three muscles share one map (or there is none): `actuator` is that map.
        Otherwise `actuator` is the tuple of the three maps."""
        return not isinstance(self.actuator, tuple)

    @property
    def pressure_limits(self) -> np.ndarray:
        """(m, 2) [Pa], per muscle; (−inf, inf) for length-controlled actuators."""
        if self._maps is None:
            return np.tile([-np.inf, np.inf], (self._m, 1))
        return np.array([a.pressure_limits for a in self._maps], dtype=float)

    @property
    def actuator_angles(self) -> np.ndarray:
        """(m,) ψ_k [rad] from the base frame's +x: offset + relative_angles, or
        offset + (k − 1)·2π/m."""
        return self.offset + self._psi


def _actuator_maps(value, m: int = ACTUATORS_PER_SECTION) -> tuple | None:
    """(map,)·m from None, one map (shared) or a sequence of m; ValueError naming `actuator`
    otherwise."""
    kinds = (AffineActuator, PolynomialActuator)
    if value is None:
        return None
    if isinstance(value, kinds):
        return (value,) * m
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__") or not hasattr(value, "__iter__"):
        raise ValueError(f"actuator must be an AffineActuator, a PolynomialActuator, a sequence of "
                         f"{'three' if m == 3 else m} of "
                         f"them (one per muscle) or None, got {type(value).__name__}")
    maps = tuple(value)
    if len(maps) != m:
        raise ValueError(f"actuator: a per-muscle sequence needs exactly {m} maps "
                         f"(one per actuator of the section), got {len(maps)}")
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
    q = (l_1,1, ..., l_1,m1, l_2,1, ...) [m]; a tendon routed from the base has its whole
    length from the robot's base (docs/conventions.md, "Sections with m actuators")."""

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
        starts = np.concatenate([[0], np.cumsum([s.m for s in sections])]).astype(int)
        object.__setattr__(self, "_starts", tuple(int(v) for v in starts))
        layout = _layout(sections, self._starts)
        object.__setattr__(self, "_layout", layout)
        object.__setattr__(self, "_rest", layout.routing @ np.repeat([s.rest_length for s in sections],
                                                                     [s.m for s in sections]))
        for i, s in enumerate(sections):
            if s.tendon_routing == "base":
                rows = self.section_slice(i)
                lim, rest = np.array(s.length_limits), self._rest[rows]
                if np.any(lim[:, 0] > rest) or np.any(lim[:, 1] < rest):
                    raise ValueError(f"length_limits of section {i} ({s.name or 'unnamed'}), routed from the base: "
                                     f"the rest lengths {rest.tolist()} m (the sum of the rest lengths of sections "
                                     f"0..{i}) must lie within {lim.tolist()}")
        object.__setattr__(self, "_feasible", np.vstack([s._feasible for s in sections]))
        self._feasible.setflags(write=False)

    @property
    def n_sections(self) -> int:
        return len(self.sections)

    @property
    def n_actuators(self) -> int:
        return self._starts[-1]

    def section_slice(self, i: int) -> slice:
        """The entries of q that are section i's actuators."""
        return slice(self._starts[i], self._starts[i + 1])

    @property
    def actuators_per_section(self) -> tuple:
        return tuple(s.m for s in self.sections)

    @property
    def standard_layout(self) -> bool:
        """Every section has three unrouted actuators at offset + (k − 1)·2π/3, one radius: the
        lengths are the models' inputs as they are (no actuator map)."""
        return self._layout.standard

    @property
    def routing_matrix(self) -> np.ndarray:
        """(n, n) R: routed lengths q = R·l of the per-section lengths l (identity when nothing
        is routed); exact on consistent lengths (docs/conventions.md)."""
        return self._layout.routing.copy()

    @property
    def model_map(self) -> np.ndarray | None:
        """(3·n_sections, n) P: the three standard-layout lengths the section formulas take,
        v = P·q, or None for a standard robot (v = q). Exact on the consistent subspace; off it,
        the least-squares projection of docs/conventions.md."""
        return None if self._layout.standard else self._layout.model_map.copy()

    def arc_parameters_map(self) -> np.ndarray:
        """(3·n_sections, n) X with x = X·q, x_i = (s_i, θ_i·cos β_i, θ_i·sin β_i) per section
        (s [m], θ [rad], β the bending direction in section i's base frame)."""
        return self._layout.arc_map.copy()

    def lengths_from_arcs(self, arcs) -> np.ndarray:
        """(n,) actuator lengths [m] of one constant-curvature arc per section, arcs = [(s_i [m],
        θ_i [rad], β_i [rad, bending direction in section i's base frame]), ...]; routed tendons
        get their whole length. Exact (q = G·x with X·G = I, C·G = 0)."""
        arcs = np.asarray(arcs, dtype=float)
        if arcs.shape != (self.n_sections, 3) or not np.all(np.isfinite(arcs)):
            raise ValueError(f"arcs must be finite (s, θ, β) per section, shape ({self.n_sections}, 3), "
                             f"got shape {arcs.shape}")
        x = np.column_stack([arcs[:, 0], arcs[:, 1] * np.cos(arcs[:, 2]), arcs[:, 1] * np.sin(arcs[:, 2])]).ravel()
        X, C = self._layout.arc_map, self._layout.consistency
        return np.linalg.solve(np.vstack([X, C]), np.concatenate([x, np.zeros(C.shape[0])]))


    def random_arc_lengths(self, rng: np.random.Generator) -> np.ndarray:
        """Consistent lengths (n,) [m] of one random arc per section: s_i = L0_i (uniform within
        ±10 % when extensible), θ_i area-uniform up to half section i's smallest length range over
        its reach and largest radius, β_i uniform (lengths_from_arcs, exact)."""
        b = self.feasible_length_bounds
        arcs = []
        for i, s in enumerate(self.sections):
            rows = self.section_slice(i)
            span = 0.5 * float(np.min(b[rows, 1] - b[rows, 0]))
            reach = i + 1 if s.tendon_routing == "base" else 1
            cap = span / (reach * float(np.max(s.radii)))
            theta, beta = cap * math.sqrt(rng.random()), rng.uniform(-math.pi, math.pi)
            arcs.append((s.rest_length * (1.0 if not s.extensible else rng.uniform(0.9, 1.1)), theta, beta))
        return self.lengths_from_arcs(arcs)
    def consistency_rows(self) -> np.ndarray:
        """(Σ (m_i − 3), n) C with C·q = 0 on every constant-curvature configuration."""
        return self._layout.consistency.copy()

    @property
    def rest_lengths(self) -> np.ndarray:
        """(n,) [m]; a tendon routed from the base: the sum of the rest lengths it runs through."""
        return self._rest.copy()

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
        return np.repeat([s.actuators is not None for s in self.sections], self.actuators_per_section)

    @property
    def actuators(self) -> tuple:
        """(n,) each actuator's pressure → length map, None for length-controlled ones."""
        return tuple(a for s in self.sections for a in (s.actuators or (None,) * s.m))

    @property
    def length_rate_limits(self) -> np.ndarray:
        """(n,) [m/s]."""
        return np.repeat([float(s.length_rate_limit) for s in self.sections], self.actuators_per_section)

    @property
    def pressure_rate_limits(self) -> np.ndarray:
        """(n,) [Pa/s]; inf where there is no pressure model or no limit."""
        return np.array([a.pressure_rate_limit if a is not None else math.inf for a in self.actuators])

    @property
    def feasible_length_bounds(self) -> np.ndarray:
        """(n, 2) [m]: length limits intersected with the image of the pressure limits.

        The actuator maps are strictly monotone, so a pressure box is exactly a length box.
        """
        return self._feasible.copy()

    @property
    def geometry(self) -> np.ndarray:
        """Model parameters, GEOMETRY_PER_SECTION per section: (L0, d, ψ0, n_disks)."""
        return np.array(
            [[s.rest_length, s.radius, s.offset, float(s.n_disks)] for s in self.sections], dtype=float
        ).ravel()

    def sum_constraints(self) -> tuple[np.ndarray, np.ndarray]:
        """Equality rows (A, b) with A·q = b that every configuration keeps: for a standard
        robot, l1 + l2 + l3 = 3·L0 for each inextensible section; otherwise also the
        consistency rows C·q = 0 of sections with m > 3, and an inextensible section's arc
        length s_i = L0 written as m·(row of X)·q = m·L0 (docs/conventions.md)."""
        if self._layout.standard:
            rows, rhs = [], []
            for i, s in enumerate(self.sections):
                if not s.extensible:
                    row = np.zeros(self.n_actuators)
                    row[3 * i : 3 * i + 3] = 1.0
                    rows.append(row)
                    rhs.append(3.0 * s.rest_length)
            return np.array(rows).reshape(-1, self.n_actuators), np.array(rhs)
        rows, rhs = [], []
        X = self._layout.arc_map
        for i, s in enumerate(self.sections):
            if not s.extensible:
                rows.append(s.m * X[3 * i])
                rhs.append(s.m * s.rest_length)
        C = self._layout.consistency
        A = np.vstack([np.array(rows).reshape(-1, self.n_actuators), C])
        return A, np.concatenate([rhs, np.zeros(C.shape[0])])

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
            rows = self.section_slice(i)
            if s.actuators_shared:
                out[rows] = f(s.actuator, x[rows])
            else:
                out[rows] = [float(f(a, x[rows.start + k])) for k, a in enumerate(s.actuators)]
        return out

    def _pressure_image(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (n,) [m]: the lengths the pressure limits produce."""
        image = np.sort(np.array([[float(a.extension(p)) for p in a.pressure_limits] for a in self.actuators]), axis=1)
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
        if self._layout.standard:
            for i, s in enumerate(self.sections):
                total = float(q[3 * i:3 * i + 3].sum())
                if not s.extensible and abs(total - 3 * s.rest_length) > max(tol, 1e-9):
                    raise ValueError(
                        f"lengths[{3 * i}:{3 * i + 3}] sum to {total:.9g} m, but section {i} is inextensible: "
                        f"l1 + l2 + l3 must equal 3·L0 = {3 * s.rest_length:.9g} m"
                    )
            return q
        message = equality_violation(self, q, max(tol, 1e-9), "lengths")
        if message:
            raise ValueError(message)
        return q


# Two actuators closer than this [rad] (modulo a full turn) at the same radius are one path.
DUPLICATE_ANGLE_TOL = 1e-6
# The largest condition number of a section's least-squares length map (radii over their mean)
# accepted [1]: √2 when evenly spaced, 29 for three actuators 30° apart, 1.1e3 for three 5°
# apart, where a length error moves the arc 800× more than for an even layout.
MAX_LAYOUT_CONDITION = 1e3

# Lengths may be off a section's (unit) consistency rows by up to max(CONSISTENCY_ABS_TOL,
# CONSISTENCY_REL_TOL × the section's longest tendon rest length) and are then evaluated at
# their least-squares projection (docs/conventions.md). Measured or rounded lengths are never
# exactly consistent: lengths rounded to an encoder resolution of 0.01 mm miss a unit row by
# 2.9 µm RMS and √m·5 µm at worst (≤ 20 µm for m ≤ 16), and a calibrated robot's own rows move
# by µm; a real inconsistency (a wrong angle, a slack tendon) is of millimetres.
CONSISTENCY_ABS_TOL = 20e-6  # [m]
CONSISTENCY_REL_TOL = 1e-4  # [1]: 20 µm for a 0.2 m tendon


def consistency_tolerances(robot: Robot, tol: float = 0.0) -> np.ndarray:
    """(rows of C,) [m]: how far C·q may be from 0 per consistency row: max(tol, CONSISTENCY_ABS_TOL,
    CONSISTENCY_REL_TOL × the longest rest length of the row's section's tendons, routed: summed)."""
    return np.array([section_row_tolerance(robot, i, tol) for i in robot._layout.consistency_section], dtype=float)


def section_row_tolerance(robot: Robot, i: int, tol: float = 0.0) -> float:
    """[m] max(tol, CONSISTENCY_ABS_TOL, CONSISTENCY_REL_TOL × section i's longest tendon rest
    length): how far section i's lengths may be off its consistency rows, and (inextensible) its
    least-squares arc length off L0, on a non-standard robot."""
    return max(tol, CONSISTENCY_ABS_TOL, CONSISTENCY_REL_TOL * float(robot.rest_lengths[robot.section_slice(i)].max()))


def equality_violation(robot: Robot, q: np.ndarray, tol: float, where: str, unit: str = "m",
                       hint: str = "pass allow_outside_limits=True to evaluate their least-squares projection"
                       ) -> str | None:
    """The message for the first equality row of a non-standard robot that q [m] misses: an
    inextensible arc length by more than tol [m], then a consistency row by more than
    consistency_tolerances (within it the models evaluate the least-squares projection), or None.
    Lengths in the message are in `unit` (a key of ccik.units.LENGTH_UNITS); `hint` ends it."""
    from .units import LENGTH_UNITS
    f = 1.0 / LENGTH_UNITS[unit]
    X = robot._layout.arc_map
    for i, s in enumerate(robot.sections):
        rows = robot.section_slice(i)
        if not s.extensible:
            arc = float(X[3 * i] @ q)
            if abs(arc - s.rest_length) > section_row_tolerance(robot, i, tol):
                return (f"{where}[{rows.start}:{rows.stop}] give section {i} the arc length {arc * f:.9g} {unit}, but "
                        f"it is inextensible: s must equal L0 = {s.rest_length * f:.9g} {unit} (off by "
                        f"{(arc - s.rest_length) * f:+.3g} {unit}); {hint}")
    C, owner = robot._layout.consistency, robot._layout.consistency_section
    if C.shape[0]:
        off = C @ q
        tols = consistency_tolerances(robot, tol)
        bad = np.flatnonzero(np.abs(off) > tols)
        if bad.size:
            k = int(bad[0])
            i = owner[k]
            rows = robot.section_slice(i)
            return (f"{where}[{rows.start}:{rows.stop}] are off the consistency rows of section {i} "
                    f"({robot.sections[i].m} actuators): no constant-curvature arc has these lengths (row {k} "
                    f"off by {off[k] * f:+.3g} {unit}, more than its tolerance {tols[k] * f:.3g} {unit}); {hint}")
    return None


@dataclass(frozen=True)
class _Layout:
    standard: bool
    routing: np.ndarray       # (n, n) R, q = R·l
    arc_map: np.ndarray       # (3·ns, n) X, x = X·q
    model_map: np.ndarray     # (3·ns, n) P, v = P·q
    consistency: np.ndarray   # (Σ(m_i − 3), n) C, C·q = 0
    consistency_section: tuple  # the section of each row of C


def _path_rows(angles, radii) -> np.ndarray:
    """(m, 3) M: the path lengths l_k = s − d_k·θ·cos(ψ_k − β) = M·(s, θ cos β, θ sin β)."""
    return np.column_stack([np.ones(len(angles)), -radii * np.cos(angles), -radii * np.sin(angles)])


def _layout(sections, starts) -> _Layout:
    n, ns = starts[-1], len(sections)
    M = [_path_rows(s.actuator_angles, s.radii) for s in sections]
    # Per section: x_i = M_i⁺·l_i (least squares, exact when l_i is consistent), and the rows of
    # the left null space of M_i (orthonormal, from the SVD): C_i·l_i = 0 exactly when consistent.
    pinv, null = [], []
    for s, Mi in zip(sections, M):
        if s.standard_layout:
            pinv.append(None)
            null.append(np.zeros((0, 3)))
            continue
        U, sv, _ = np.linalg.svd(Mi)
        pinv.append(np.linalg.pinv(Mi))
        null.append(U[:, 3:].T)
    R = np.eye(n)
    for i, s in enumerate(sections):
        if s.tendon_routing != "base":
            continue
        rows = slice(starts[i], starts[i + 1])
        for j in range(i):  # the tendon's path through section j, at its angle and radius
            Mj_pinv = pinv[j] if pinv[j] is not None else np.linalg.inv(M[j])
            R[rows, starts[j]:starts[j + 1]] = _path_rows(s.actuator_angles, s.radii) @ Mj_pinv
    standard = all(s.standard_layout for s in sections)
    Rinv = np.eye(n) if standard else np.linalg.inv(R)
    X, P = np.zeros((3 * ns, n)), np.zeros((3 * ns, n))
    Cs, owner = [], []
    for i, s in enumerate(sections):
        unroute = Rinv[starts[i]:starts[i + 1]]  # the per-section lengths l_i of q
        Mi_pinv = pinv[i] if pinv[i] is not None else np.linalg.inv(M[i])
        X[3 * i:3 * i + 3] = Mi_pinv @ unroute
        std = _path_rows(s.offset + np.arange(3) * (2 * math.pi / 3), np.full(3, s.radius))
        P[3 * i:3 * i + 3] = unroute if s.standard_layout else std @ Mi_pinv @ unroute
        if null[i].shape[0]:
            Cs.append(null[i] @ unroute)
            owner += [i] * null[i].shape[0]
    C = np.vstack(Cs) if Cs else np.zeros((0, n))
    for a in (R, X, P, C):
        # rounding-level entries (1e-17 where the exact value is 0) would join rows that are disjoint
        a[np.abs(a) < 1e-15 * max(1.0, np.abs(a).max(initial=0.0))] = 0.0
        a.setflags(write=False)
    return _Layout(standard, R, X, P, C, tuple(owner))
