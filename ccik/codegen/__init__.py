"""Code generation for embedded use: self-contained C99 for FK, Jacobian, IK and the controller.

    from ccik import codegen
    codegen.generate(model, "out/octarm_allen", what="fk,jacobian")
    lib = codegen.load("out/octarm_allen")      # ctypes bindings of the compiled folder
    T, J = lib.fk_jacobian(q)

`ccik codegen --robot octarm --model allen --out DIR` does the same from the shell. ccik writes
only into a missing or empty folder or one it generated before (`ccik.codegen.folder`); anything
else raises FolderNotOwnedError unless force=True.
"""

from .folder import FolderNotOwnedError
from .conventions import PARTS, Generated
from .generate import baked_functions, generate
from .load import GeneratedLibrary, load
from .tasks import generate_task_controller

__all__ = ["PARTS", "FolderNotOwnedError", "Generated", "GeneratedLibrary", "baked_functions", "generate", "generate_task_controller", "load"]
