"""Loop-closure types: what "frame_a and frame_b coincide" means, one small class per type.

A closure relates two frames of the kinematic tree, ``frame_a`` and ``frame_b``; every closure type
is a function of their relative placement ``aMb = oMa^-1 oMb`` only. Each type states:

- ``dim``: the number of scalar equations;
- :meth:`LoopClosure.residual`: the residual ``r(aMb)``, zero when assembled;
- :meth:`LoopClosure.jacobian`: ``dr / dxi`` for a right perturbation ``aMb exp(xi)``, ``xi`` a
  twist of ``frame_b`` in its own (LOCAL) frame, linear first. The kinematics maps it to joint rates
  and the error model to placement errors; neither asks which type it holds;
- :attr:`LoopClosure.anchor_components`: which components of ``frame_b``'s own error twist the
  error model gives the closure (the ones the residual can see);
- :attr:`LoopClosure.frame_a_components`: which components of ``frame_a``'s own error twist the
  error model gives it too: none for a rigid closure (an error of frame_a is one of frame_b), the
  ones a relative motion of the two frames keeps apart otherwise (a ball's centre in each body).

Types: ``6d`` (rigid: the frames coincide), ``3d`` (a ball joint, Pinocchio's CONTACT_3D: the
origins coincide) and ``revolute`` (a hinge: the origins and the z axes coincide).

Types are registered by name (the ``type`` attribute of ``<loop_closure>``) with
:func:`register_closure`, which checks the class (``type`` a non-empty string, ``dim``,
``anchor_components``, :meth:`LoopClosure.residual` and :meth:`LoopClosure.jacobian` defined) and
refuses a name another class holds unless ``replace=True``; :func:`closure_class` resolves a name.
Adding a type is one subclass and its registration; :func:`prru_pin.testing.check_closure_type`
checks its residual and Jacobian.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, TypeVar, overload

import numpy as np
import pinocchio as pin

from ._registry import Registry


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
    #: Indices of frame_a's error twist the error model adds (not absorbed by frame_b's).
    frame_a_components: ClassVar[tuple[int, ...]] = ()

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


_REGISTRY: Registry[type[LoopClosure]] = Registry(
    "closure type", "type", LoopClosure, required=("dim", "anchor_components")
)
_T = TypeVar("_T", bound=type[LoopClosure])


@overload
def register_closure(cls: _T, *, replace: bool = False) -> _T: ...
@overload
def register_closure(cls: None = None, *, replace: bool = False) -> Callable[[_T], _T]: ...
def register_closure(cls=None, *, replace=False):
    """Class decorator (``@register_closure`` or ``@register_closure(replace=True)``): make a
    closure type loadable by its ``type`` name.

    Raises:
        RegistrationError: not a :class:`LoopClosure`, a member left undefined, an empty
            ``type``, or a ``type`` another class holds (without ``replace=True``; the message
            names that class).
    """
    return _REGISTRY.decorator(cls, replace)


def closure_types() -> tuple[str, ...]:
    """The registered closure type names."""
    return tuple(_REGISTRY)


def closure_class(type_name: str) -> type[LoopClosure]:
    """The closure class of a type name.

    Raises:
        UnknownNameError: no such type is registered.
    """
    return _REGISTRY.lookup(type_name)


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


@register_closure
@dataclass(frozen=True, eq=False)
class Closure3D(LoopClosure):
    r"""Point (``3d``, ball joint) closure: the origins of the two frames coincide.

    .. math:: r = {}^a p_b \in \mathbb{R}^3, \quad
              \frac{\partial r}{\partial \xi} = [\, {}^aR_b \;\; 0 \,]

    The residual is frame_b's origin in frame_a [m]. Orientations are free, so frame_b's rotation
    errors are invisible; the ball's centre is a point of each body: translation blocks for both
    frames (a translation of frame_a is not one of frame_b once the two bodies turn).
    """

    type: ClassVar[str] = "3d"
    dim: ClassVar[int] = 3
    anchor_components: ClassVar[tuple[int, ...]] = (0, 1, 2)
    frame_a_components: ClassVar[tuple[int, ...]] = (0, 1, 2)

    def residual(self, aMb: pin.SE3) -> np.ndarray:
        return aMb.translation.copy()

    def jacobian(self, aMb: pin.SE3) -> np.ndarray:
        jac = np.zeros((3, 6))
        jac[:, :3] = aMb.rotation
        return jac


@register_closure
@dataclass(frozen=True, eq=False)
class ClosureRevolute(LoopClosure):
    r"""Hinge (``revolute``, 5-D) closure: the origins and the z axes of the two frames coincide.

    .. math:: r = \begin{bmatrix} {}^a p_b \\ e_x^T\, {}^aR_b e_z \\ e_y^T\, {}^aR_b e_z
              \end{bmatrix} \in \mathbb{R}^5, \quad
              \frac{\partial r}{\partial \xi} = \begin{bmatrix} {}^aR_b & 0 \\
              0 & -P_{xy}\, {}^aR_b [e_z]_\times \end{bmatrix}

    Linear rows [m], then the x and y components of frame_b's z axis in frame_a (sines of the
    axis misalignment). The rotation about the axis is free. frame_b's errors: every component but
    the rotation about z; frame_a's: those the free rotation keeps apart from frame_b's (the
    translation along the shared axis and the rotation about it are common to both).
    """

    type: ClassVar[str] = "revolute"
    dim: ClassVar[int] = 5
    anchor_components: ClassVar[tuple[int, ...]] = (0, 1, 2, 3, 4)
    frame_a_components: ClassVar[tuple[int, ...]] = (0, 1, 3, 4)

    def residual(self, aMb: pin.SE3) -> np.ndarray:
        R = aMb.rotation
        return np.r_[aMb.translation, R[0, 2], R[1, 2]]

    def jacobian(self, aMb: pin.SE3) -> np.ndarray:
        R = aMb.rotation
        jac = np.zeros((5, 6))
        jac[:3, :3] = R
        # d(R exp(w) e_z) = R (w x e_z) = R [w_y, -w_x, 0]: columns of R for w_x and w_y
        jac[3:, 3] = -R[:2, 1]
        jac[3:, 4] = R[:2, 0]
        return jac


__all__ = [
    "Closure3D",
    "Closure6D",
    "ClosureRevolute",
    "LoopClosure",
    "closure_class",
    "closure_types",
    "register_closure",
]
