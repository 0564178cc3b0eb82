"""Exceptions of prru_pin: one base class, values kept as attributes.

Every error raised on bad user input or on a solver failure derives from :class:`PrruError`, so a
caller (and the CLI) can catch the package's errors without catching programming errors.
"""

from __future__ import annotations

from collections.abc import Sequence


class PrruError(Exception):
    """Base class of every error raised by prru_pin."""


class UrdfError(PrruError):
    """A URDF or xacro source is missing, malformed, or breaks the declarations of prru_pin.

    Attributes:
        source: the file (or a short description of the string) that was read.
        reason: what is wrong with it.
    """

    def __init__(self, source: str, reason: str):
        self.source = str(source)
        self.reason = reason
        super().__init__(f"{self.source}: {reason}")


class UnknownNameError(PrruError):
    """A joint, frame or parameter name that the model does not have.

    Attributes:
        kind: what was looked up ("frame", "joint", "parameter", ...).
        name: the name given.
        valid: the valid names.
    """

    def __init__(self, kind: str, name: str, valid: Sequence[str]):
        self.kind = kind
        self.name = name
        self.valid = tuple(valid)
        shown = ", ".join(self.valid[:20]) + (", ..." if len(self.valid) > 20 else "")
        super().__init__(f"unknown {kind} {name!r}; valid: {shown}")


class InvalidValueError(PrruError):
    """A value given by the user is out of its valid range or of the wrong shape.

    Attributes:
        name: the quantity.
        value: the value given.
        valid: a description of the valid values.
    """

    def __init__(self, name: str, value: object, valid: str):
        self.name = name
        self.value = value
        self.valid = valid
        super().__init__(f"{name} = {value!r} is invalid; expected {valid}")


class ActuatorLimitError(PrruError):
    """Actuator positions outside their limits.

    Attributes:
        joint: the first offending actuated joint.
        value: its value [m or rad].
        lower, upper: its limits [m or rad].
    """

    def __init__(self, joint: str, value: float, lower: float, upper: float):
        self.joint = joint
        self.value = float(value)
        self.lower = float(lower)
        self.upper = float(upper)
        excess = max(self.lower - self.value, self.value - self.upper)
        super().__init__(  # repr: the digits that put the value outside
            f"actuator {joint} = {self.value!r} is outside its limits "
            f"[{self.lower!r}, {self.upper!r}] by {excess:.3g} (compared exactly: tolerance 0)"
        )


class ConvergenceError(PrruError):
    """A numerical solve (loop closure, inverse kinematics, identification) did not converge.

    Attributes:
        what: the problem that was solved.
        residual: the final residual norm (inf-norm, SI units) reached.
        iterations: the iterations spent.
        tolerance: the residual that was required.
    """

    def __init__(
        self, what: str, residual: float, iterations: int, tolerance: float, hint: str = ""
    ):
        self.what = what
        self.residual = float(residual)
        self.iterations = int(iterations)
        self.tolerance = float(tolerance)
        msg = (
            f"{what} did not converge: residual {self.residual:.3e} > tolerance "
            f"{self.tolerance:.1e} after {self.iterations} iterations"
        )
        super().__init__(msg + (f"; {hint}" if hint else ""))


class UnreachablePoseError(ConvergenceError):
    """An inverse-kinematics target that no assembled configuration reaches.

    A target that is reached only with actuators outside their limits raises
    :class:`ActuatorLimitError` instead.
    """


class AssemblyModeError(PrruError):
    """The loop-closure solution left the assembly mode (branch) of the initial guess.

    Attributes:
        det_guess: sign (+1, -1, 0) of the determinant of the passive closure Jacobian at the start.
        det_solution: the same at the solution.
        row: the index of the batch row that failed, or None for a single solve.
    """

    def __init__(self, det_guess: float, det_solution: float, row: int | None = None):
        self.det_guess = float(det_guess)
        self.det_solution = float(det_solution)
        self.row = row
        super().__init__(
            ("" if row is None else f"batch row {row}: ")
            + "the loop-closure solution is on another assembly mode than the guess "
            f"(sign of det of the passive closure Jacobian {self.det_guess:+.0f} -> "
            f"{self.det_solution:+.0f}); "
            "move in smaller steps or start from a configuration on the wanted branch"
        )


class IdentifiabilityError(PrruError):
    """The data cannot identify the requested parameters.

    Attributes:
        rank: the numerical rank found.
        required: the rank that identification needs.
        directions: readable descriptions of the parameter directions the data cannot see.
    """

    def __init__(self, rank: int, required: int, directions: Sequence[str]):
        self.rank = int(rank)
        self.required = int(required)
        self.directions = tuple(directions)
        shown = "; ".join(self.directions[:8]) + ("; ..." if len(self.directions) > 8 else "")
        super().__init__(
            f"the poses identify only {self.rank} of {self.required} parameter directions; "
            f"unseen directions: {shown}"
        )


class MeasurementError(PrruError):
    """A measurement file or array is malformed.

    Attributes:
        source: the file or array description.
        reason: what is wrong, with the offending row or column.
    """

    def __init__(self, source: str, reason: str):
        self.source = str(source)
        self.reason = reason
        super().__init__(f"{self.source}: {reason}")


class RecordingError(MeasurementError):
    """A recording (a ROS 2 bag, a C3D motion-capture file, the joint CSV beside it) that cannot
    be turned into measurements: not such a file, a topic, label or column that is not there, a
    message type the importer does not read, no still window, clocks too far apart.

    Attributes:
        source: the recording.
        reason: what is wrong, with the valid options or the figures found.
    """


class OutputExistsError(PrruError):
    """An output file exists already and overwriting it was not allowed.

    Attributes:
        path: the existing file.
    """

    def __init__(self, path: str):
        self.path = str(path)
        super().__init__(f"{self.path} exists; pass force=True to overwrite it")


class OutputPathError(PrruError):
    """An output path that must not be written, whether overwriting is allowed or not.

    Raised for an output that is one of the run's inputs (the same file, also through a symlink
    or a hard link), two outputs that are one path, an existing target that is not a regular file
    (a folder, a device such as ``/dev/null``, a FIFO, a socket), a folder that does not exist or
    is not writable, and a write that fails. An existing regular file without permission to
    overwrite it is :class:`OutputExistsError` instead.

    Attributes:
        path: the output path, as given.
        reason: why it is refused.
    """

    def __init__(self, path: str, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"cannot write {self.path}: {reason}")


class ExportCheckError(PrruError):
    """An exported file, reloaded, does not reproduce the model it was written from (the file is
    not left behind), or the model cannot be written in that form.

    Attributes:
        kind: the export kind (``"urdf"``, ``"xacro-yaml"``, ...).
        path: the output path, as given.
        reason: what differs (the largest forward-kinematics difference and where), or why the
            model has no such form.
    """

    def __init__(self, kind: str, path: str, reason: str):
        self.kind = kind
        self.path = str(path)
        self.reason = reason
        super().__init__(f"export {kind} to {self.path}: {reason}")


class PrruWarning(UserWarning):
    """Base class of every warning issued by prru_pin."""


class CompiledSolverWarning(PrruWarning):
    """The compiled closure solver disagreed with Pinocchio on a model when it was built; the
    model's closure solves run in Python instead (correct, slower). Please report it.

    Attributes:
        deviation: largest difference found [m, rad, or per m or rad].
        tolerance: the agreement required.
    """

    def __init__(self, deviation: float, tolerance: float):
        self.deviation = deviation
        self.tolerance = tolerance
        super().__init__(
            f"the compiled closure solver disagrees with Pinocchio by {deviation:.3g} (allowed "
            f"{tolerance:g}); this model's closures are solved in Python"
        )


class RegistrationError(PrruError):
    """An extension class a registry refuses: not of the registry's base class, abstract members
    left (the required ones missing), a name that is no non-empty string, or a name another class
    holds already (without ``replace=True``).

    Attributes:
        registry: what the registry holds (``"measurement kind"``, ``"closure type"``, ...).
        name: the name the class registers under (as given, whatever its type).
        cls: the refused class.
        reason: what is wrong, with what is valid.
    """

    def __init__(self, registry: str, name: object, cls: type, reason: str):
        self.registry = registry
        self.name = name
        self.cls = cls
        self.reason = reason
        super().__init__(
            f"cannot register {cls.__module__}.{cls.__qualname__} as {registry} {name!r}: {reason}"
        )
