"""Controller schemes, each one module holding both halves (see :mod:`mmt.schemes.base`).

A new scheme is one new module here that builds a :class:`~mmt.schemes.base.Scheme` and
registers it, plus its import below.
"""

from mmt.schemes import admittance_ff, mmt, tdpa, wave  # noqa: F401  (each registers itself)
from mmt.schemes.base import ControllerKind, Scheme
from mmt.schemes.registry import get, names, register

__all__ = ["ControllerKind", "Scheme", "get", "names", "register"]
