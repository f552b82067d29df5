"""`ObstacleAvoidance`: keep the whole continuous backbone at least min_distance from obstacles.

Obstacles (metres, base frame; positions and radii are runtime parameters, `set_obstacles`):
spheres (centre, radius), capsules (segment a–b, radius) and planes (point, normal; the free side
is where the normal points). The counts are fixed when the limit is built.

Rows. Each section i is sampled at N + 1 points x_k = x(i, k/N) (k = 0..N); for every obstacle
and every chord [x_k, x_{k+1}] the row's d is the exact distance from the chord to the obstacle
(sphere: centre to segment minus radius; capsule: segment to segment minus radius; plane: the
smaller of the endpoints' signed distances). The backbone between the samples is not the
chord; the gap is bounded by the sagitta:

    for a constant-curvature arc of length σ and curvature κ, every point of it is within
    ρ(1 − cos(σκ/2)) ≤ σ²κ/8 of its chord (ρ = 1/κ, 1 − cos x ≤ x²/2; for σκ ≤ π the arc's
    points project inside the chord, so this is the distance to the chord segment).

The inflation of chord k of section i is that bound written with the chord's own length c_k:
δ_ik = ρ − √(ρ² − (c_k/2)²) = (c_k/2)²κ / (1 + √(1 − (c_k κ/2)²)), with the section's curvature κ
from three of its samples (the circle through x_0, x_1, x_2: κ = 2|(x_1 − x_0) × (x_2 − x_0)| /
(|x_1 − x_0|·|x_2 − x_1|·|x_2 − x_0|)), so it holds for any bend up to Nπ (a section bent beyond π
included: each chord spans θ/N). So h = d − δ_ik − min_distance ≥ 0 proves that the continuous section keeps
min_distance. The stage driver evaluates h at the commanded q⁺ (δ at q⁺, not at q: no bound
over the step is needed, the check is at the commanded configuration itself) and tightens or
shortens the step until h(q⁺) ≥ 0 on every row (or ≥ h(q) where the start was already inside).
This assumes each section's backbone is a constant-curvature arc, as in every constant-curvature
model here (the point at fraction ξ is the arc with s → ξs, θ → ξθ). The rod model's loaded
sections are not arcs: there the bound is approximate, and building the limit warns.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from ..inputs import positive_number, real_array
from .assemble import ConfigurationLimit


def _clamp01(x):
    return ca.fmin(ca.fmax(x, 0.0), 1.0)


def point_segment_distance(c, A, B):
    """|c − closest point of segment AB| (CasADi); |B − A| > 0."""
    d = B - A
    t = _clamp01(ca.dot(c - A, d) / ca.dot(d, d))
    return ca.norm_2(c - (A + t * d))


def segment_segment_distance(A, B, a, b):
    """Distance between segments AB and ab (Ericson, Real-Time Collision Detection §5.1.9);
    both of positive length."""
    d1, d2, r = B - A, b - a, A - a
    a11, e, f = ca.dot(d1, d1), ca.dot(d2, d2), ca.dot(d2, r)
    c, bb = ca.dot(d1, r), ca.dot(d1, d2)
    den = a11 * e - bb * bb
    s = ca.if_else(den > 1e-14 * a11 * e, _clamp01((bb * f - c * e) / ca.fmax(den, 1e-300)), 0.0)
    t0 = (bb * s + f) / e
    s = ca.if_else(t0 < 0, _clamp01(-c / a11), ca.if_else(t0 > 1, _clamp01((bb - c) / a11), s))
    t = _clamp01(t0)
    return ca.norm_2(A + s * d1 - (a + t * d2))


def sagitta_bounds(chain, n_segments: int) -> list:
    """Per section i, per chord k, δ_ik [m] (module docstring), not differentiated. Warns where the
    model's sections are not arcs (model.sections_are_arcs), which the bound assumes."""
    if not getattr(chain.model, "sections_are_arcs", True):
        warnings.warn(
            f"ObstacleAvoidance: the inflation between backbone samples bounds the gap of a "
            f"constant-curvature section; model {chain.model.name!r} bends its sections unevenly under "
            f"load, so between the samples the clearance can fall short of min_distance by the sections' "
            f"deviation from arcs (tenths of a millimetre on OctArm under its own weight): add that margin "
            f"to min_distance, or raise segments_per_section (the gap shrinks with the chord squared)",
            RuntimeWarning, stacklevel=2)
    N = n_segments
    out = []
    for i in range(chain.n_sections):
        x = [chain.point(i, k / N) for k in range(N + 1)]
        u, w = x[1] - x[0], x[2] - x[0]
        kappa = 2.0 * ca.norm_2(ca.cross(u, w)) / ca.fmax(ca.norm_2(u) * ca.norm_2(x[2] - x[1]) * ca.norm_2(w), 1e-300)
        chords = []
        for k in range(N):
            half = 0.5 * ca.norm_2(x[k + 1] - x[k])
            chords.append(half * half * kappa / (1.0 + ca.sqrt(ca.fmax(1.0 - (half * kappa) ** 2, 0.0))))
        out.append(chords)
    return out


class ObstacleAvoidance(ConfigurationLimit):
    """Velocity-damper rows ∇d·δq ≥ −γ(d − δ − min_distance) keeping the backbone clear of
    spheres [(centre (3,), radius)], capsules [(a (3,), b (3,), radius)] and planes
    [(point (3,), normal (3,))] (metres, base frame). gain γ ∈ (0, 1]; segments_per_section N
    (more: a smaller inflation δ, more rows)."""

    name = "obstacles"

    def __init__(self, spheres=(), capsules=(), planes=(), min_distance: float = 0.0, gain: float = 0.5,
                 segments_per_section: int = 8):
        self.n_spheres, self.n_capsules, self.n_planes = len(spheres), len(capsules), len(planes)
        self.n_parameters = 4 * self.n_spheres + 7 * self.n_capsules + 6 * self.n_planes
        super().__init__(min_distance, gain)
        self.segments = positive_number("ObstacleAvoidance.segments_per_section", segments_per_section, integer=True)
        if self.segments < 2:
            raise ValueError(f"ObstacleAvoidance.segments_per_section must be ≥ 2, got {segments_per_section!r}")
        self.set_obstacles(spheres, capsules, planes)

    def set_obstacles(self, spheres=None, capsules=None, planes=None) -> None:
        """New positions / radii (same counts as built; None keeps a kind as it is)."""
        p = self.parameters.copy()
        off = 0
        for kind, items, per, count in (("spheres", spheres, 4, self.n_spheres), ("capsules", capsules, 7, self.n_capsules),
                                        ("planes", planes, 6, self.n_planes)):
            if items is not None:
                if len(items) != count:
                    raise ValueError(f"ObstacleAvoidance.{kind}: {len(items)} given, but the limit was built with "
                                     f"{count} (build a new controller to change the count)")
                for j, item in enumerate(items):
                    p[off + per * j:off + per * (j + 1)] = self._item(kind, j, item)
            off += per * count
        self.parameters = p

    @staticmethod
    def _item(kind, j, item):
        where = f"ObstacleAvoidance.{kind}[{j}]"
        try:
            parts = list(item)
        except TypeError:
            raise ValueError(f"{where} must be a tuple, got {item!r}") from None
        want = {"spheres": 2, "capsules": 3, "planes": 2}[kind]
        if len(parts) != want:
            raise ValueError(f"{where} must have {want} entries "
                             f"({'(centre, radius)' if kind == 'spheres' else '(a, b, radius)' if kind == 'capsules' else '(point, normal)'})")
        vecs = []
        for k, v in enumerate(parts[:2] if kind != "spheres" else parts[:1]):
            a = real_array(v, f"{where}[{k}]")
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise ValueError(f"{where}[{k}] must be a finite (3,) point [m], got {np.shape(v)}")
            vecs.append(a.astype(float))
        if kind == "spheres":
            r = positive_number(f"{where} radius", parts[1], allow_zero=True, unit="m")
            return np.concatenate([vecs[0], [r]])
        if kind == "capsules":
            if not np.linalg.norm(vecs[1] - vecs[0]) > 0:
                raise ValueError(f"{where}: a and b must differ (use a sphere for a point)")
            r = positive_number(f"{where} radius", parts[2], allow_zero=True, unit="m")
            return np.concatenate([vecs[0], vecs[1], [r]])
        nrm = float(np.linalg.norm(vecs[1]))
        if not nrm > 0:
            raise ValueError(f"{where} normal must be non-zero")
        return np.concatenate([vecs[0], vecs[1] / nrm])

    def item_kinds(self) -> list:
        """The obstacles as items of three kinds, all items of a kind alike (the assembler maps one
        compiled row function over them): [(count, parameters per item, rows_of_one, prefix)],
        rows_of_one(chain, p_item) -> (d, inflation, suffixes) for one obstacle, prefix(j) the
        start of the labels of item j of that kind; items follow each other in `parameters` in
        the order spheres, capsules, planes."""
        N = self.segments

        def chords(chain):
            out = []
            for i in range(chain.n_sections):
                pts = [chain.point(i, k / N) for k in range(N + 1)]
                out += [(i, k, pts[k], pts[k + 1]) for k in range(N)]
            return out

        def rows(distance):
            def rows_of_one(chain, p):
                delta = sagitta_bounds(chain, N)
                d, infl, suffixes = [], [], []
                for i, k, A, B in chords(chain):
                    d.append(distance(A, B, p))
                    infl.append(delta[i][k])
                    suffixes.append(f"section {i} segment {k}")
                return ca.vertcat(*d), ca.vertcat(*infl), suffixes
            return rows_of_one

        sphere = rows(lambda A, B, p: point_segment_distance(p[0:3], A, B) - p[3])
        capsule = rows(lambda A, B, p: segment_segment_distance(A, B, p[0:3], p[3:6]) - p[6])
        plane = rows(lambda A, B, p: ca.fmin(ca.dot(p[3:6], A - p[0:3]), ca.dot(p[3:6], B - p[0:3])))
        ns, nc = self.n_spheres, self.n_capsules
        return [(ns, 4, sphere, lambda j: f"obstacle {j} (sphere)"),
                (nc, 7, capsule, lambda j: f"obstacle {ns + j} (capsule)"),
                (self.n_planes, 6, plane, lambda j: f"obstacle {ns + nc + j} (plane)")]

    def margins(self, chain, p):
        d, infl, labels = [], [], []
        off = 0
        for count, size, rows_of_one, prefix in self.item_kinds():
            for j in range(count):
                dj, ij, suffixes = rows_of_one(chain, p[off:off + size])
                d.append(dj)
                infl.append(ij)
                labels += [f"{prefix(j)} {x}" for x in suffixes]
                off += size
        if not d:
            return ca.SX.zeros(0, 1), ca.SX.zeros(0, 1), []
        return ca.vertcat(*d), ca.vertcat(*infl), labels
