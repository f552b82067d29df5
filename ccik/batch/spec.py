"""`ModelSpec`: a model described by value (robot + model kind + options), for other processes.

A `Model` holds pointers into compiled kernels; those cannot cross a process boundary. A spec
pickles the robot description and rebuilds the model on the other side, once per process (the
kernels are compiled or loaded from the cache at the first use in that process).
"""

from __future__ import annotations

import hashlib
import pickle
import threading
from dataclasses import dataclass

from ..model import make_model
from ..robot import Robot

_lock = threading.Lock()
_models: dict[str, object] = {}


@dataclass(frozen=True)
class ModelSpec:
    """What `make_model(robot, name, **options)` needs, picklable."""

    robot: Robot
    name: str
    options: tuple

    @classmethod
    def of(cls, model) -> "ModelSpec":
        return cls(model.robot, model.name, tuple(sorted(model.options.items())))

    @property
    def key(self) -> str:
        """Content hash: equal specs share one model per process."""
        return hashlib.sha256(pickle.dumps((self.robot, self.name, self.options))).hexdigest()[:24]

    def build(self):

        return make_model(self.robot, self.name, **dict(self.options))

    def model(self):
        """This process's model for the spec (built at first use, then reused). Batch kernels only
        read it (the C solvers get their own scratch), so threads may share it."""
        key = self.key
        with _lock:
            m = _models.get(key)
            if m is None:
                m = _models[key] = self.build()
            return m
