"""Loop-closure types: what "frame_a and frame_b coincide" means, one small class per type.

A closure relates two frames of the kinematic tree, ``frame_a`` and ``frame_b``; every closure type
is a function of their relative placement ``aMb = oMa^-1 oMb`` only. Each type states:

- ``dim``: the number of scalar equations;
- :meth:`LoopClosure.residual`: the residual ``r(aMb)``, zero when assembled;
- :meth:`LoopClosure.jacobian`: ``dr / dxi`` for a right perturbation ``aMb exp(xi)``, ``xi`` a
  twist of ``frame_b`` in its own (LOCAL) frame, linear first. The kinematics maps it to joint rates
  and the error model to placement errors; neither asks which type it holds;
- :attr:`LoopClosure.anchor_components`: which components of ``frame_b``'s own error twist the
  error model gives the closure (the ones the residual can see).

Types are registered by name (the ``type`` attribute of ``<loop_closure>``) with
:func:`register_closure`; :func:`closure_class` resolves a name. Adding a type is one subclass here
and its registration.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin

from .exceptions import UnknownNameError


@dataclass(frozen=True, eq=False)
class LoopClosure(ABC):
    """A loop closure: two frames of the tree constrained together in every assembled pose.

    Attributes:
        name: the closure's name in the URDF.
        frame_a, frame_b: link (frame) names; the error model gives frame_b its own error twist.
        frame_a_id, frame_b_id: their Pinocchio frame indices.
    """

    #: The name of the type in ``<loop_closure type="..">``.
    type: ClassVar[str]
    #: Number of scalar equations.
    dim: ClassVar[int]
    #: Indices (into ``vx, vy, vz, wx, wy, wz``) of frame_b's error twist that the residual sees.
    anchor_components: ClassVar[tuple[int, ...]]

    name: str
    frame_a: str
    frame_b: str
    frame_a_id: int
    frame_b_id: int

    @abstractmethod
    def residual(self, aMb: pin.SE3) -> np.ndarray:
        """(dim,) residual [m, rad], zero when the closure is assembled."""

    @abstractmethod
    def jacobian(self, aMb: pin.SE3) -> np.ndarray:
        """(dim, 6) derivative of :meth:`residual` for ``aMb -> aMb exp(xi)``, ``xi`` in frame_b."""

    def linearize(self, aMb: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`residual` and :meth:`jacobian` in one call."""
        return self.residual(aMb), self.jacobian(aMb)


_REGISTRY: dict[str, type[LoopClosure]] = {}


def register_closure(cls: type[LoopClosure]) -> type[LoopClosure]:
    """Class decorator: make a closure type loadable by its ``type`` name."""
    _REGISTRY[cls.type] = cls
    return cls


def closure_types() -> tuple[str, ...]:
    """The registered closure type names."""
    return tuple(_REGISTRY)


def closure_class(type_name: str) -> type[LoopClosure]:
    """The closure class of a type name.

    Raises:
        UnknownNameError: no such type is registered.
    """
    if type_name not in _REGISTRY:
        raise UnknownNameError("closure type", type_name, closure_types())
    return _REGISTRY[type_name]


@register_closure
@dataclass(frozen=True, eq=False)
class Closure6D(LoopClosure):
    """Full-pose (rigid, ``6d``) closure: the two frames coincide.

    .. math:: r = \\log_6(^aM_b) \\in \\mathbb{R}^6, \\quad
              \\frac{\\partial r}{\\partial \\xi} = J_{\\log_6}(^aM_b)

    The residual is a twist in frame_a (equivalently frame_b at the solution): linear [m], then
    angular [rad].
    """

    type: ClassVar[str] = "6d"
    dim: ClassVar[int] = 6
    anchor_components: ClassVar[tuple[int, ...]] = (0, 1, 2, 3, 4, 5)

    def residual(self, aMb: pin.SE3) -> np.ndarray:
        return pin.log6(aMb).vector

    def jacobian(self, aMb: pin.SE3) -> np.ndarray:
        return pin.Jlog6(aMb)

    def linearize(self, aMb: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
        return pin.log6(aMb).vector, pin.Jlog6(aMb)


__all__ = [
    "Closure6D",
    "LoopClosure",
    "closure_class",
    "closure_types",
    "register_closure",
]
