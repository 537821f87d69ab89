"""Exceptions of varoffset.

Every message says what is wrong and what to do, separated by an em dash, so
the command line can print it as one line: ``varoffset: error: WHAT — WHAT TO DO``.
"""


class VarOffsetError(Exception):
    """Base class of the errors varoffset raises on purpose."""


class InputError(VarOffsetError, ValueError):
    """The input mesh or file cannot be used (missing, unreadable, no inside...)."""


class ParameterError(VarOffsetError, ValueError):
    """An option has a value outside its meaning."""


class MemoryBudgetError(VarOffsetError, MemoryError):
    """The run would need more memory than is allowed or available."""


class GeometryCheckError(VarOffsetError, RuntimeError):
    """The output failed one of the final checks (closed, oriented, no self-intersections, contains the part)."""


class Cancelled(VarOffsetError):
    """The progress callback asked to stop."""
