"""The four constant-curvature forward models of the seed paper, one module each.

Each module defines `section_transform(l1, l2, l3, geometry, xi, **options)`: the symbolic
(CasADi SX) transform of one section at fraction xi of its length, in the section's base frame
with actuator 1 at angle 0. Everything else (chaining, Jacobians, batching, C code) is derived
from that one definition in `ccik.models.chain`.
"""

from . import allen, godage, jones, walker_frazelle

MODELS = {m.NAME: m for m in (jones, godage, allen, walker_frazelle)}

__all__ = ["MODELS"]
