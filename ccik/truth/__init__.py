"""Ground truth: independent implementations the models and the benchmarks are measured against.

- `exact_arc`: the exact constant-curvature arc and its derivatives in mpmath at 50 digits.
- `numpy_allen`: plain-numpy forward kinematics and a scipy IK ("what a researcher typically
  writes"), the benchmarks' baselines, independent of the CasADi models.
"""
