"""Exceptions raised by ccik."""

from __future__ import annotations


class CcikError(Exception):
    """Base class of ccik's own errors."""


class RobotFileError(CcikError, ValueError):
    """A robot description is malformed. The message names the file, the field and the problem."""

    def __init__(self, source: str, field: str, problem: str):
        self.source = source
        self.field = field
        self.problem = problem
        super().__init__(f"{source}: field '{field}': {problem}")


class SingularConfigurationError(CcikError, ArithmeticError):
    """A model's published formula is singular (not finite) at this configuration."""

    def __init__(self, model: str, section: int, what: str, suggestion: str = "allen"):
        self.model = model
        self.section = section
        self.what = what
        super().__init__(
            f"model '{model}' is singular at section {section} ({what}); its published formula "
            f"is not finite there (near-straight configuration). Use a non-singular model such "
            f"as '{suggestion}' or 'godage'."
        )
