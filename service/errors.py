"""The project's exception hierarchy: every error raised on purpose derives from `PhriError`."""

from __future__ import annotations


class PhriError(Exception):
    """Base class of every error the project raises on purpose."""


class ConfigError(PhriError):
    """A configuration file is missing, malformed or inconsistent.

    The message names the file, the key (dotted path) and the reason.
    """


class ModelError(PhriError):
    """A robot description cannot be loaded or does not match its configuration."""


class ShapeError(PhriError, ValueError):
    """An array has the wrong shape; the message states expected and actual shapes."""


class CommandRejected(PhriError):
    """A command was refused (non-finite, out of range, wrong size, wrong session)."""


class SimulationDiverged(PhriError):
    """The physics state became non-finite or exceeded sane bounds."""


class SolverError(PhriError):
    """A solver failed (infeasible QP, numerical breakdown)."""


class SafetyStop(PhriError):
    """A condition that requires the robot to stop was detected."""


def check_shape(name: str, array: object, shape: tuple[int, ...]) -> None:
    """Raise `ShapeError` if ``array`` is not a numpy array of exactly ``shape``.

    Args:
        name: Name of the quantity, used in the message.
        array: The value to check.
        shape: The expected shape.

    Raises:
        ShapeError: If the shape differs or the value has no shape.
    """
    actual = getattr(array, "shape", None)
    if actual != shape:
        raise ShapeError(f"{name}: expected shape {shape}, got {actual}")
