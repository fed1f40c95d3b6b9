"""The Gough-Stewart platform: six U-P-S legs with actuated prismatic joints.

``model`` is the reference (numpy and CasADi), ``_compiled`` its numba twin."""

from .model import GoughStewart

__all__ = ["GoughStewart"]
