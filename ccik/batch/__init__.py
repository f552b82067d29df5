"""Batch evaluation at scale: IK, FK and Jacobians over many inputs, and workspace analysis.

One C call per chunk (a loop in C, the GIL released), `workers` threads on one machine, or a Dask
cluster (`client=`, optional extra `ccik[distributed]`). Results never depend on the chunking or
the number of workers: each row is what the single-call function returns for that row.
"""

from .evaluate import fk, jacobian
from .ik import PointingTargets, solve_ik
from .result import STATUS_NAMES, BatchIKResult
from .spec import ModelSpec
from .workspace import Workspace, sample_actuator_space, workspace

__all__ = ["solve_ik", "fk", "jacobian", "workspace", "sample_actuator_space", "BatchIKResult", "Workspace",
           "PointingTargets", "ModelSpec", "STATUS_NAMES"]
